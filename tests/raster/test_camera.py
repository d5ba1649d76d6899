"""Cameras against the GLU/OpenGL definitions (hand-derived values)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _tolerances import atol, rtol, transform_atol
from scipy.spatial.transform import Rotation

from jaxpbr import raster


def _apply(m, p):
    return np.asarray(raster.transform_points(m, jnp.asarray(p, jnp.float32)))


def test_look_at_is_rigid_and_maps_eye_and_target():
    eye = jnp.array([1.0, 2.0, 3.0])
    target = jnp.array([-1.0, 0.5, -2.0])
    v = raster.look_at(eye, target, jnp.array([0.0, 1.0, 0.0]))
    r = np.asarray(v)[:3, :3]
    # look_at normalises and crosses vectors (~30 float32 operations per entry) and
    # r @ r.T sums three products more: ten times the closed-form tolerance.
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
    assert out[0, 1] > 0.99 and abs(out[0, 0]) < atol(out)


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
    # Entries of order 1-10 through one float32 4x4 product: a few ulp of 1.
    np.testing.assert_allclose(
        _apply(p, corners), [[-1, -1, -1, 1], [1, 1, 1, 1]], atol=atol(np.float32)
    )


def test_batched_matrices_broadcast():
    fov = jnp.array([0.5, 1.0, 1.5])
    p = raster.perspective(fov, 1.0, 0.1, 10.0)
    assert p.shape == (3, 4, 4)
    for i in range(3):
        # To float32 rounding: the batched and the scalar matrix are separately
        # compiled programs (XLA may vectorise the divisions of one differently).
        np.testing.assert_allclose(
            np.asarray(p[i]),
            np.asarray(raster.perspective(fov[i], 1.0, 0.1, 10.0)),
            rtol=2.5e-7,
            atol=0,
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
    np.testing.assert_allclose(m, ref, atol=atol(m))
    eye = np.broadcast_to(np.eye(3), m.shape)
    np.testing.assert_allclose(m @ np.swapaxes(m, -1, -2), eye, atol=atol(m))
    np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=atol(m))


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
        # Central difference, float64, h = 1e-3: truncation h^2 max|R'''| / 6 <= 3.3e-7
        # (entries are sines and cosines of t, |R'''| <= 2), plus jacfwd's float32
        # rounding, a few ulp of 1 (~1e-6): within 1e-5 with a margin of ~7.
        np.testing.assert_allclose(d, np.asarray(fd), atol=1e-5)


def test_rigid_transform_rotates_then_translates_and_batches():
    r = jnp.array([[0.0, 0.0, math.pi / 2], [0.0, 0.0, 0.0]])
    t = jnp.array([1.0, 2.0, 3.0])
    m = raster.rigid_transform(r, t)
    assert m.shape == (2, 4, 4)
    # Coordinates of order 1-3 through one float32 4x4 product: a few ulp of 1.
    p = _apply(m, [[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(p[0, 0], [1.0, 3.0, 3.0, 1.0], atol=atol(np.float32))
    np.testing.assert_allclose(p[1, 0], [2.0, 2.0, 3.0, 1.0], atol=atol(np.float32))
    jitted = jax.jit(raster.rigid_transform)(r, t)
    np.testing.assert_allclose(
        np.asarray(jitted), np.asarray(m), atol=transform_atol(m)
    )
    vmapped = jax.vmap(raster.rigid_transform, in_axes=(0, None))(r, t)
    np.testing.assert_allclose(
        np.asarray(vmapped), np.asarray(m), atol=transform_atol(m)
    )


# --------------------------------------------------------------------------------------
# Degenerate arguments: ValueError when concrete, a finite fallback under jit

Z = [0.0, 0.0, 0.0]
Y = [0.0, 1.0, 0.0]


@pytest.mark.parametrize(
    ("eye", "target", "up", "message"),
    [
        ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], Y, r"target must be different from eye"),
        ([0.0, 5.0, 0.0], Z, Y, r"up must be non-zero and not parallel to the view"),
        ([0.0, 5.0, 0.0], Z, [0.0, -2.0, 0.0], r"up must be non-zero and not par"),
        ([0.0, 0.0, 5.0], Z, Z, r"up must be non-zero"),
        # (NumPy pads the printed array by its print options, which other tests set.)
        (
            [0.0, 0.0, math.nan],
            Z,
            Y,
            r"eye must be finite, got eye=\[ *0\. +0\. +nan\]",
        ),
        ([0.0, 0.0, 1.0], [math.inf, 0.0, 0.0], Y, r"target must be finite"),
        # Batched: the message gives the first failing index.
        ([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]], Z, Y, r"from eye.* at batch index \(1,\)"),
    ],
)
def test_look_at_rejects_degenerate_arguments(eye, target, up, message) -> None:
    with pytest.raises(ValueError, match=message):
        raster.look_at(jnp.asarray(eye), jnp.asarray(target), jnp.asarray(up))


def test_look_at_fallbacks_under_jit_are_rigid_with_finite_gradients() -> None:
    eye = jnp.asarray([[1.0, 2.0, 3.0], [0.0, 5.0, 0.0], [0.0, -5.0, 0.0], Z, Z])
    target = jnp.asarray([[1.0, 2.0, 3.0], Z, Z, Z, [0.0, 0.0, -1.0]])
    up = jnp.asarray([Y, Y, [0.0, -3.0, 0.0], [0.0, 0.0, 1.0], Z])

    def views_and_gradients(eye, target, up):
        def loss(e, t, u):
            return jnp.sum(raster.look_at(e, t, u) ** 2)

        return raster.look_at(eye, target, up), jax.grad(loss, (0, 1, 2))(
            eye, target, up
        )

    v, grads = jax.jit(views_and_gradients)(eye, target, up)
    v = np.asarray(v)
    assert np.isfinite(v).all()
    for g in grads:
        assert np.isfinite(np.asarray(g)).all()
    r = v[:, :3, :3]
    np.testing.assert_allclose(
        r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=atol(r)
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=atol(r))
    # eye == target: looks along -z with up +y (the identity rotation); the eye
    # is still mapped to the origin.
    np.testing.assert_allclose(r[0], np.eye(3), atol=1e-7)
    np.testing.assert_allclose(
        _apply(v[0], [[1.0, 2.0, 3.0]])[0], [0, 0, 0, 1], atol=1e-6
    )
    # Looking straight down with up +y (parallel): right is +x, up is -z (the
    # tangent frame of Duff et al. about +y); straight up with up -y: +x and +z.
    np.testing.assert_allclose(r[1], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-7)
    np.testing.assert_allclose(r[2], [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-7)
    # eye == target and up along the fallback direction -z: both fallbacks.
    np.testing.assert_allclose(r[3], np.eye(3), atol=1e-7)
    # A zero up: looking along -z, the same frame.
    np.testing.assert_allclose(r[4], np.eye(3), atol=1e-7)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((0.0, 1.0, 0.1, 10.0), r"fov_y must be in \(0, pi\) radians, got fov_y=0\.0"),
        ((math.pi, 1.0, 0.1, 10.0), r"fov_y must be in \(0, pi\)"),
        ((math.nan, 1.0, 0.1, 10.0), r"fov_y must be in \(0, pi\)"),
        ((1.0, 0.0, 0.1, 10.0), r"aspect must be positive and finite, got aspect=0"),
        ((1.0, 1.0, 0.0, 10.0), r"near must be positive and finite, got near=0"),
        ((1.0, 1.0, -1.0, 10.0), r"near must be positive"),
        ((1.0, 1.0, 1.0, 1.0), r"far must be greater than near, got near=1\.0, far="),
        ((1.0, 1.0, 2.0, 1.0), r"far must be greater than near"),
        ((1.0, 1.0, 0.1, math.inf), r"far must be finite"),
        ((jnp.array([1.0, 0.0]), 1.0, 0.1, 10.0), r"fov_y.* at batch index \(1,\)"),
    ],
)
def test_perspective_rejects_out_of_range_arguments(args, message) -> None:
    with pytest.raises(ValueError, match=message):
        raster.perspective(*args)


def test_perspective_fallbacks_under_jit_are_finite() -> None:
    inf = math.inf
    # (fov_y, aspect, near, far): one valid row, then one per fallback, then NaN.
    cases = np.array(
        [
            [1.0, 1.5, 0.5, 20.0],
            [0.0, 1.0, 0.5, 20.0],
            [math.pi, 1.0, 0.5, 20.0],
            [1.0, 0.0, 0.5, 20.0],
            [1.0, 1.0, 0.0, 10.0],
            [1.0, 1.0, -1.0, -1.0],
            [1.0, 1.0, 1.0, 1.0],
            [1.0, 1.0, 1.0, inf],
            [1.0, 1.0, inf, inf],
            [math.nan, 1.0, 0.5, 20.0],
        ],
        np.float32,
    )

    def matrices_and_gradients(c):
        args = (c[:, 0], c[:, 1], c[:, 2], c[:, 3])

        def loss(*a):
            p = raster.perspective(*a)
            return jnp.sum(jnp.where(jnp.isnan(p), 0.0, p))

        return raster.perspective(*args), jax.grad(loss, (0, 1, 2, 3))(*args)

    p, grads = jax.jit(matrices_and_gradients)(jnp.asarray(cases))
    p = np.asarray(p)
    assert np.isfinite(p[:-1]).all() and np.isnan(p[-1]).any()
    for g in grads:
        assert np.isfinite(np.asarray(g)[:-1]).all()
    # A valid camera is not changed.
    np.testing.assert_array_equal(p[0], raster.perspective(1.0, 1.5, 0.5, 20.0))

    def near_far(m):
        # From P[2, 2] = (f + n) / (n - f) and P[2, 3] = 2 f n / (n - f).
        a, b = np.float64(m[2, 2]), np.float64(m[2, 3])
        return b / (a - 1.0), b / (a + 1.0)

    # fov_y clamped to [1e-6, pi - 1e-6]: cot of half of it.
    np.testing.assert_allclose(p[1, 1, 1], 1.0 / math.tan(0.5e-6), rtol=1e-6)
    # At pi - 1e-6 (rounded to float32) the factor is still positive.
    assert 0.0 < p[2, 1, 1] < 1e-6
    # aspect clamped to 1e-6.
    np.testing.assert_allclose(p[3, 0, 0], p[3, 1, 1] * 1e6, rtol=1e-6)
    # near 0 becomes far / 1024; both bad: 1 / 1024 and 1; far not beyond near
    # (or infinite) becomes 1024 near.
    np.testing.assert_allclose(near_far(p[4]), (10.0 / 1024, 10.0), rtol=1e-5)
    np.testing.assert_allclose(near_far(p[5]), (1.0 / 1024, 1.0), rtol=1e-5)
    np.testing.assert_allclose(near_far(p[6]), (1.0, 1024.0), rtol=1e-5)
    np.testing.assert_allclose(near_far(p[7]), (1.0, 1024.0), rtol=1e-5)
    np.testing.assert_allclose(near_far(p[8]), (1.0 / 1024, 1.0), rtol=1e-5)


def test_orthographic_rejects_and_falls_back_on_zero_extents() -> None:
    with pytest.raises(ValueError, match=r"right must be different from left"):
        raster.orthographic(1.0, 1.0, -1.0, 1.0, 0.0, 10.0)
    with pytest.raises(ValueError, match=r"top must be different from bottom"):
        raster.orthographic(-1.0, 1.0, 2.0, 2.0, 0.0, 10.0)
    with pytest.raises(ValueError, match=r"far must be different from near, got"):
        raster.orthographic(-1.0, 1.0, -1.0, 1.0, 3.0, 3.0)
    with pytest.raises(ValueError, match=r"left must be finite"):
        raster.orthographic(-math.inf, 1.0, -1.0, 1.0, 0.0, 10.0)
    # Under jit each zero extent becomes 2, centred where it was: [c - 1, c + 1].
    bounds = jnp.asarray([[3.0, 3.0, -1.0, 1.0, 0.0, 10.0], [-1, 1, 2, 2, 5, 5]])

    def matrices_and_gradients(b):
        args = tuple(b[:, i] for i in range(6))

        def loss(*a):
            return jnp.sum(raster.orthographic(*a) ** 2)

        return raster.orthographic(*args), jax.grad(loss, tuple(range(6)))(*args)

    p, grads = jax.jit(matrices_and_gradients)(bounds)
    assert all(np.isfinite(np.asarray(g)).all() for g in grads)
    # Corners of order 1-10 through one float32 4x4 product: a few ulp of 1.
    np.testing.assert_allclose(
        _apply(p[0], [[2.0, -1.0, 0.0], [4.0, 1.0, -10.0]]),
        [[-1, -1, -1, 1], [1, 1, 1, 1]],
        atol=atol(np.float32),
    )
    np.testing.assert_allclose(
        _apply(p[1], [[-1.0, 1.0, -4.0], [1.0, 3.0, -6.0]]),
        [[-1, -1, -1, 1], [1, 1, 1, 1]],
        atol=atol(np.float32),
    )
