"""jaxpbr._math.register_pytree: the package's one pytree registration."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpbr._math import register_pytree


@dataclasses.dataclass(frozen=True)
class _Checked:
    values: jax.Array
    optional: jax.Array | None
    shape: tuple[int, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.values, jax.Array):
            raise TypeError("values must be an array")


register_pytree(_Checked, static=("shape",))


def _example() -> _Checked:
    return _Checked(jnp.arange(3.0), None, (3,))


def test_children_keys_and_static_metadata() -> None:
    obj = _example()
    leaves, treedef = jax.tree_util.tree_flatten(obj)
    # None is an empty subtree; the static field is not a leaf.
    assert len(leaves) == 1
    paths = [
        jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_leaves_with_path(obj)
    ]
    assert paths == [".values"]
    back = jax.tree_util.tree_unflatten(treedef, leaves)
    assert back.shape == (3,) and back.optional is None
    np.testing.assert_array_equal(back.values, obj.values)
    # Different static values are different tree structures (jit cache keys).
    other = _Checked(jnp.arange(3.0), None, (1, 3))
    assert jax.tree_util.tree_structure(other) != treedef


def test_unflatten_bypasses_validation() -> None:
    # vmap's axis specs rebuild the pytree with ints as leaves, which
    # __post_init__ would reject.
    batch = _Checked(jnp.ones((2, 3)), None, (3,))
    axes = jax.tree.map(lambda _: 0, batch)
    assert axes.values == 0
    out = jax.vmap(lambda o: o.values * 2.0, in_axes=(axes,))(batch)
    np.testing.assert_array_equal(out, np.full((2, 3), 2.0))
    rebuilt = jax.tree.map(lambda x: "sentinel", _example())
    assert rebuilt.values == "sentinel"


def test_jit_sees_static_fields_as_constants() -> None:
    @jax.jit
    def size(o: _Checked) -> jax.Array:
        return jnp.asarray(len(o.shape), jnp.int32) + o.values.sum()

    assert float(size(_example())) == 4.0


def test_unknown_static_field_raises() -> None:
    @dataclasses.dataclass(frozen=True)
    class Other:
        x: jax.Array

    with pytest.raises(ValueError, match="not fields"):
        register_pytree(Other, static=("y",))
