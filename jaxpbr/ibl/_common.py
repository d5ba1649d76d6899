r"""Checks and conversions shared by the modules of :mod:`jaxpbr.ibl`."""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike


def _choose(kind: str, name: str, valid: Any) -> None:
    if name not in valid:
        raise ValueError(f"unknown {kind} {name!r}; valid names: {', '.join(valid)}")


def _as_float(x: ArrayLike) -> Array:
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _is_power_of_two(n: int) -> bool:
    return n >= 1 and not n & (n - 1)
