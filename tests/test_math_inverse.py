"""The closed-form 4x4 inverse of jaxpbr._math against LU (NumPy, float64)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import BATCH_SHAPES
from jax.test_util import check_grads

from jaxpbr._math import inverse_4x4
from jaxpbr.raster import look_at, perspective

# Cofactor products have about 4 roundings each, the determinant a 4-term sum:
# against np.linalg.inv, measured 1.7e-13 (float64, random matrices with
# condition numbers up to ~50) and 1.6e-5 relative to the largest entry (float32
# camera matrix, near 0.01, far 100; LU in float32 was 2.8e-5 off).
_TOLERANCE = {np.float64: 1e-11, np.float32: 5e-5}


def _well_conditioned(shape, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(*shape, 4, 4)) + 3.0 * np.eye(4)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_inverse_matches_numpy(shape, float_dtype):
    m = _well_conditioned(shape)
    got = np.asarray(inverse_4x4(jnp.asarray(m, float_dtype)))
    assert got.shape == m.shape and got.dtype == float_dtype
    want = np.linalg.inv(m)
    scale = np.abs(want).max()
    assert np.abs(got - want).max() / scale < _TOLERANCE[float_dtype]


def test_inverse_of_a_camera_matrix_in_float32():
    view = look_at(jnp.array([3.0, 2.0, 5.0]), jnp.zeros(3), jnp.array([0.0, 1.0, 0.0]))
    vp = perspective(0.8, 1.5, 0.01, 100.0) @ view
    want = np.linalg.inv(np.asarray(vp, np.float64))
    got = np.asarray(jax.jit(inverse_4x4)(vp), np.float64)
    assert np.abs(got - want).max() / np.abs(want).max() < _TOLERANCE[np.float32]


def test_inverse_gradients(x64):
    del x64
    m = jnp.asarray(_well_conditioned((2,), seed=1))
    check_grads(inverse_4x4, (m,), order=2, modes=("fwd", "rev"))
