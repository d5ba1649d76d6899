"""interpolate: exact values, perspective correctness, analytic derivatives,
batching and gradients."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import jax.test_util
import numpy as np
import pytest
from _raster_scenes import ndc_to_clip, pixel_centres
from _tolerances import transform_atol, transform_rtol

from jaxpbr import raster

RES = (12, 16)


def _quad_scene():
    # A slanted quad in eye space seen in perspective (w varies over it).
    proj = raster.perspective(math.radians(60.0), RES[1] / RES[0], 0.5, 20.0)
    pts = np.array([[-2, -1, -1.5], [2, -1, -1.5], [2, 1, -5], [-2, 1, -5.0]])
    tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)
    clip = raster.transform_points(proj, jnp.asarray(pts, jnp.float32))
    return pts, tris, clip, raster.rasterize(clip, tris, resolution=RES)


def test_affine_attribute_is_exact_with_constant_derivatives():
    h, w = RES
    v = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    clip = jnp.asarray(ndc_to_clip(v), jnp.float32)
    tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)
    vis = raster.rasterize(clip, tris, resolution=RES)
    # Attribute (3 x_ndc + 1, -2 y_ndc): exact per pixel, dx = 3 (2 / w),
    # dy = -2 (-2 / h) (hand derivation; w = 1 so screen-affine).
    attr = jnp.asarray(np.stack([3 * v[:, 0] + 1, -2 * v[:, 1]], -1), jnp.float32)
    out = raster.interpolate(attr, vis, tris)
    X, Y = pixel_centres(h, w)
    # Exact in real arithmetic; float32 barycentrics of values up to 4 (ulp 4.8e-7).
    # Measured 2.4e-7 for the values, 6e-8 for the derivatives: 1e-5 is ~40x that.
    np.testing.assert_allclose(
        np.asarray(out.values), np.stack([3 * X + 1, -2 * Y], -1), atol=1e-5
    )
    np.testing.assert_allclose(
        np.asarray(out.dx), np.broadcast_to([6 / w, 0.0], (h, w, 2)), atol=1e-5
    )
    np.testing.assert_allclose(
        np.asarray(out.dy), np.broadcast_to([0.0, 4 / h], (h, w, 2)), atol=1e-5
    )


def test_perspective_correct_and_derivatives_match_analytic():
    pts, tris, _, vis = _quad_scene()
    out = raster.interpolate(jnp.asarray(pts, jnp.float32), vis, tris)
    covered = np.asarray(vis.triangle_id) >= 0
    assert covered.sum() > 40
    # Analytic eye-space point on the plane through the quad along each ray
    # (float64), as a function of window coordinates; derivatives by central
    # differences of that analytic function (step 1e-3 pixel).
    h, w = RES
    c = 1.0 / math.tan(math.radians(30.0))
    nrm = np.cross(pts[1] - pts[0], pts[3] - pts[0])

    def point(px, py):
        X, Y = 2 * px / w - 1, 1 - 2 * py / h
        d = np.stack([X * (w / h) / c, Y / c, -np.ones_like(X)], -1)
        t = (pts[0] @ nrm) / (d @ nrm)
        return d * t[..., None]

    px, py = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    eps = 1e-3
    want = point(px, py)
    want_dx = (point(px + eps, py) - point(px - eps, py)) / (2 * eps)
    # Against float64 ray-plane points: float32 perspective-correct barycentrics,
    # measured 3.8e-7 (margin 80); derivatives also carry the central difference's
    # h^2 f''' / 6 (h = 1e-3 px: negligible) and measure 4.5e-7 (margin 20 on atol).
    want_dy = (point(px, py + eps) - point(px, py - eps)) / (2 * eps)
    np.testing.assert_allclose(
        np.asarray(out.values)[covered], want[covered], atol=3e-5
    )
    np.testing.assert_allclose(
        np.asarray(out.dx)[covered], want_dx[covered], rtol=1e-3, atol=1e-5
    )
    np.testing.assert_allclose(
        np.asarray(out.dy)[covered], want_dy[covered], rtol=1e-3, atol=1e-5
    )
    np.testing.assert_array_equal(np.asarray(out.values)[~covered], 0.0)


def test_attributes_broadcast_over_views():
    pts, tris, clip, _ = _quad_scene()
    clip2 = jnp.stack([clip, clip * jnp.array([[1.0, 1.0, 1.0, 1.2]])])
    vis = raster.rasterize(clip2, tris, resolution=RES)
    shared = jnp.asarray(pts, jnp.float32)
    per_view = jnp.stack([shared, 2 * shared])
    a = raster.interpolate(shared, vis, tris)
    b = raster.interpolate(per_view, vis, tris)
    assert a.values.shape == b.values.shape == (2, *RES, 3)
    # A shared attribute and its per-view copy (or double, exact in binary) run the
    # same float32 program: measured equal; 1e-6 is 8 ulp.
    np.testing.assert_allclose(
        np.asarray(b.values[0]), np.asarray(a.values[0]), rtol=1e-6
    )
    np.testing.assert_allclose(
        np.asarray(b.values[1]), 2 * np.asarray(a.values[1]), rtol=1e-6
    )


@pytest.mark.slow
def test_gradients_wrt_attributes_and_barycentrics(x64):
    _, tris, clip, _ = _quad_scene()
    vis = raster.rasterize(clip.astype(jnp.float64), tris, resolution=RES)
    attr = jnp.asarray(np.random.default_rng(1).normal(size=(4, 2)))

    def f(a, b):
        v = raster.Visibility(
            triangle_id=vis.triangle_id, barycentrics=jnp.asarray(b),
            barycentrics_dx=vis.barycentrics_dx, barycentrics_dy=vis.barycentrics_dy,
            depth=vis.depth,
        )  # fmt: skip
        out = raster.interpolate(jnp.asarray(a), v, tris)
        return jnp.sum(out.values**2) + jnp.sum(out.dx * out.dy)

    # Jitted: eager, check_grads would run each operation on its own.
    jax.test_util.check_grads(
        jax.jit(f), (attr, vis.barycentrics), order=1, modes=("rev",)
    )


def test_jit_matches_eager():
    pts, tris, _, vis = _quad_scene()
    a = jnp.asarray(pts, jnp.float32)
    eager = raster.interpolate(a, vis, tris)
    jitted = jax.jit(raster.interpolate)(a, vis, tris)
    for x, y in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(
            np.asarray(x), np.asarray(y), rtol=transform_rtol(x), atol=transform_atol(x)
        )
