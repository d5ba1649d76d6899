"""Cameras against the GLU/OpenGL definitions (hand-derived values)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from _tolerances import atol, rtol
from scipy.spatial.transform import Rotation

from jaxpbr import raster


def _apply(m, p):
    return np.asarray(raster.transform_points(m, jnp.asarray(p, jnp.float32)))


def test_look_at_is_rigid_and_maps_eye_and_target():
    eye = jnp.array([1.0, 2.0, 3.0])
    target = jnp.array([-1.0, 0.5, -2.0])
    v = raster.look_at(eye, target, jnp.array([0.0, 1.0, 0.0]))
    r = np.asarray(v)[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=10 * atol(v))
    np.testing.assert_allclose(np.linalg.det(r), 1.0, rtol=10 * rtol(v))
    out = _apply(v, np.stack([eye, target]))
    np.testing.assert_allclose(out[0], [0, 0, 0, 1], atol=10 * atol(v))
    # The target is straight ahead: on -z, at its distance.
    dist = float(jnp.linalg.norm(target - eye))
    np.testing.assert_allclose(out[1], [0, 0, -dist, 1], atol=1e-5)


def test_look_at_up_is_plus_y():
    v = raster.look_at(
        jnp.array([0.0, 0.0, 5.0]), jnp.zeros(3), jnp.array([0.0, 2.0, 0.3])
    )
    out = _apply(v, np.array([[0.0, 1.0, 0.0]]))
    assert out[0, 1] > 0.99 and abs(out[0, 0]) < 1e-6


def test_perspective_maps_near_far_and_fov():
    fov, aspect, n, f = math.radians(60.0), 1.5, 0.5, 20.0
    p = raster.perspective(fov, aspect, n, f)
    t = math.tan(fov / 2)
    pts = np.array(
        [[0, 0, -n], [0, 0, -f], [0, t * 3.0, -3.0], [aspect * t * 2.0, 0, -2.0]]
    )
    c = _apply(p, pts)
    ndc = c[:, :3] / c[:, 3:]
    np.testing.assert_allclose(c[:, 3], [n, f, 3.0, 2.0], rtol=1e-6)  # w = -z_eye
    np.testing.assert_allclose(ndc[0, 2], -1.0, atol=1e-6)
    np.testing.assert_allclose(ndc[1, 2], 1.0, atol=1e-6)
    np.testing.assert_allclose(ndc[2, 1], 1.0, atol=1e-6)  # top edge of the image
    np.testing.assert_allclose(ndc[3, 0], 1.0, atol=1e-6)  # right edge


def test_orthographic_maps_box_to_cube():
    p = raster.orthographic(-2.0, 4.0, -1.0, 3.0, 1.0, 11.0)
    corners = np.array([[-2, -1, -1.0], [4, 3, -11.0]])
    np.testing.assert_allclose(
        _apply(p, corners), [[-1, -1, -1, 1], [1, 1, 1, 1]], atol=1e-6
    )


def test_batched_matrices_broadcast():
    fov = jnp.array([0.5, 1.0, 1.5])
    p = raster.perspective(fov, 1.0, 0.1, 10.0)
    assert p.shape == (3, 4, 4)
    for i in range(3):
        np.testing.assert_array_equal(
            np.asarray(p[i]), np.asarray(raster.perspective(fov[i], 1.0, 0.1, 10.0))
        )
    pts = jnp.ones((5, 3))
    assert raster.transform_points(p, pts).shape == (3, 5, 4)
    eyes = jnp.array([[0.0, 0.0, 3.0], [3.0, 0.0, 0.0]])
    assert raster.look_at(eyes, jnp.zeros(3), jnp.array([0.0, 1.0, 0.0])).shape == (
        2,
        4,
        4,
    )


def test_jit_and_dtype(float_dtype):
    p = jax.jit(raster.perspective)(
        jnp.asarray(1.0, float_dtype), jnp.asarray(1.0, float_dtype),
        jnp.asarray(0.1, float_dtype), jnp.asarray(10.0, float_dtype),
    )  # fmt: skip
    assert p.dtype == float_dtype
    eager = raster.perspective(
        jnp.asarray(1.0, float_dtype), jnp.asarray(1.0, float_dtype),
        jnp.asarray(0.1, float_dtype), jnp.asarray(10.0, float_dtype),
    )  # fmt: skip
    np.testing.assert_allclose(np.asarray(p), np.asarray(eager), rtol=rtol(p))


def test_axis_angle_matrix_matches_scipy_and_is_a_rotation():
    # Reference: scipy 1.17 Rotation.from_rotvec, in float64; angles from 0 and
    # below the series threshold up to nearly pi.
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(32, 3))
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = np.concatenate([[0.0, 1e-6, 5e-3, 0.02], rng.uniform(0.0, 3.1, 28)])
    r = axes * angles[:, None]
    m = np.asarray(raster.axis_angle_matrix(jnp.asarray(r, jnp.float32)))
    ref = Rotation.from_rotvec(r).as_matrix()
    np.testing.assert_allclose(m, ref, atol=1e-6)
    eye = np.broadcast_to(np.eye(3), m.shape)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), eye, atol=1e-6)
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-6)


def test_axis_angle_gradient_is_smooth_through_zero():
    # d R / d r at r = 0 is the cross-product generator: d R / d r_x = [e_x]_x.
    jac = jax.jacfwd(raster.axis_angle_matrix)(jnp.zeros(3))
    generators = np.array(
        [
            [[0, 0, 0], [0, 0, -1], [0, 1, 0]],
            [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
            [[0, -1, 0], [1, 0, 0], [0, 0, 0]],
        ],
        np.float32,
    )
    np.testing.assert_allclose(np.moveaxis(np.asarray(jac), -1, 0), generators)
    # Either side of the series threshold (theta^2 = 1e-4) the two branches agree
    # in value and derivative, to float32 rounding.
    axis = jnp.array([0.6, -0.8, 0.0])
    f = jax.jacfwd(lambda t: raster.axis_angle_matrix(t * axis))
    for t in (0.0099999, 0.0100001, 0.3):
        d = np.asarray(f(jnp.asarray(t)))
        h = 1e-3
        with jax.enable_x64(True):
            a64 = jnp.asarray(axis, jnp.float64)
            fd = (
                raster.axis_angle_matrix((t + h) * a64)
                - raster.axis_angle_matrix((t - h) * a64)
            ) / (2 * h)
        np.testing.assert_allclose(d, np.asarray(fd), atol=1e-5)


def test_rigid_transform_rotates_then_translates_and_batches():
    r = jnp.array([[0.0, 0.0, math.pi / 2], [0.0, 0.0, 0.0]])
    t = jnp.array([1.0, 2.0, 3.0])
    m = raster.rigid_transform(r, t)
    assert m.shape == (2, 4, 4)
    p = _apply(m, [[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(p[0, 0], [1.0, 3.0, 3.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(p[1, 0], [2.0, 2.0, 3.0, 1.0], atol=1e-6)
    jitted = jax.jit(raster.rigid_transform)(r, t)
    np.testing.assert_allclose(np.asarray(jitted), np.asarray(m), atol=1e-7)
    vmapped = jax.vmap(raster.rigid_transform, in_axes=(0, None))(r, t)
    np.testing.assert_allclose(np.asarray(vmapped), np.asarray(m), atol=1e-7)
