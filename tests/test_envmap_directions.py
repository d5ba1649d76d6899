"""Texel grids computed in-program: accuracy, and no constant baked in."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpbr import envmap
from jaxpbr.envmap import _lookup, _texels

# Unit-vector components computed in the working dtype from the texel index: a
# division, a square root (cube) or a sine and cosine (equirect), each within an
# ulp, and a product or two; measured against the float64 NumPy directions for
# the sizes below: at most 2.0 eps in float32 and 3.0 eps in float64 (height 3,
# whose texel centres (2 i + 1) / 3 - 1 are rounded).
_DIRECTION_ULPS = 4.0

# Up to 32768 texels the grids are the float64 ones rounded; 128 (cube) and 256
# (equirect) are computed in the program.
SIZES = (1, 3, 8, 64, 128, 256)


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize(
    "grid, reference",
    [
        (envmap.cube_texel_directions, _texels._np_cube_directions),
        (envmap.equirect_texel_directions, _texels._np_equirect_directions),
    ],
    ids=["cube", "equirect"],
)
def test_texel_directions_match_float64(grid, reference, size, float_dtype):
    got = np.asarray(grid(size, dtype=float_dtype))
    assert got.dtype == float_dtype
    want = reference(size)
    eps = np.finfo(float_dtype).eps
    np.testing.assert_array_less(np.abs(got - want), _DIRECTION_ULPS * eps)


def _lowered_bytes(fn, *args):
    return len(jax.jit(fn).lower(*args).as_text())


def test_conversions_bake_no_texel_constants():
    # Grids above 32768 texels are computed in the program: a (6, 128, 128, 3)
    # float32 constant alone would be 1.1 MiB of data, printed as about 2.4 MB
    # of hex in the lowered module; the in-program grids and border tables are a
    # few hundred operations.
    bound = 150_000
    image = jnp.ones((64, 128, 3))
    faces = jnp.ones((6, 128, 128, 3))
    assert _lowered_bytes(lambda x: envmap.equirect_to_cube(x, size=128), image) < (
        bound
    )
    assert _lowered_bytes(lambda f: envmap.cube_to_equirect(f, height=256), faces) < (
        bound
    )


@pytest.mark.parametrize("size", [*range(1, 18), 32, 64, 128])
def test_padded_border_indices_equal_the_float64_projection(size):
    # The in-program table (cube adjacency from 24 edge maps) against the border
    # sources found by projecting each border texel's centre in float64.
    source, corner_position, corner_sources = _lookup._border_sources(size)
    got = np.asarray(_lookup._padded_sources(size))
    # Corner texels are overwritten by the mean of their three sources.
    edges = np.ones(source.shape, bool)
    edges[corner_position] = False
    np.testing.assert_array_equal(got[edges], source[edges])
    position, sources = _lookup._border_corners(size)
    np.testing.assert_array_equal(position, corner_position)
    np.testing.assert_array_equal(sources, corner_sources)
