"""Tests of jaxpbr.raster.rasterize against exact answers.

Reference values are hand derivations (noted at each literal) or float64 NumPy
evaluations of the defining formulas at pixel centres.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import jax.test_util
import numpy as np
import pytest
from _raster_scenes import grid_mesh, ndc_to_clip, pixel_centres, signed_area
from _tolerances import atol, rtol

from jaxpbr import raster
from jaxpbr._math import check_resolution
from jaxpbr.raster import rasterizer


def _setup(clip, tris, height, width, cull):
    # The binning set-up alone (its per-triangle tile counts), jitted: eager it
    # would compile each of its operations separately.
    return jax.jit(rasterizer._setup, static_argnums=(2, 3, 4))(
        clip, tris, height, width, cull
    )


# Barycentrics from float32 clip coordinates of order 1: the cross products and
# one division lose a few ulps of the inputs' magnitude (~1e-7 each).
BARY_ATOL_F32 = 2e-6


def _tri(dtype=jnp.float32):
    # Right triangle over NDC (-1,-1), (1,-1), (-1,1) at z = 0.5 (depth 0.75).
    return jnp.asarray(
        ndc_to_clip(np.array([[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]]), 0.5), dtype
    ), jnp.array([[0, 1, 2]], jnp.int32)


def test_single_triangle_exact_barycentrics():
    h, w = 8, 10
    clip, tris = _tri()
    vis = raster.rasterize(clip, tris, resolution=(h, w))
    X, Y = pixel_centres(h, w)
    # Hand derivation: p = b0 (-1,-1) + b1 (1,-1) + b2 (-1,1) gives
    # b1 = (X + 1) / 2, b2 = (Y + 1) / 2, b0 = -(X + Y) / 2.
    b = np.stack([-(X + Y) / 2, (X + 1) / 2, (Y + 1) / 2], -1)
    inside = X + Y < 0  # strictly inside; X + Y = 0 is a right edge (excluded)
    np.testing.assert_array_equal(np.asarray(vis.triangle_id), np.where(inside, 0, -1))
    got = np.asarray(vis.barycentrics)
    np.testing.assert_allclose(got[inside], b[inside], atol=BARY_ATOL_F32)
    np.testing.assert_array_equal(got[~inside], 0.0)
    # Depth: z_ndc = 0.5 everywhere, window depth 0.75.
    np.testing.assert_allclose(np.asarray(vis.depth)[inside], 0.75, rtol=rtol(got))
    # Derivatives, per pixel: d b1 / dx = (1/2) (2 / w), d b2 / dy = (1/2)(-2 / h).
    np.testing.assert_allclose(
        np.asarray(vis.barycentrics_dx)[inside],
        [[-1 / w, 1 / w, 0.0]] * inside.sum(),
        atol=BARY_ATOL_F32,
    )
    np.testing.assert_allclose(
        np.asarray(vis.barycentrics_dy)[inside],
        [[1 / h, 0.0, -1 / h]] * inside.sum(),
        atol=BARY_ATOL_F32,
    )
    assert vis.triangle_id.dtype == jnp.int32
    assert vis.barycentrics.dtype == jnp.float32


def test_full_screen_quad_covers_each_pixel_once():
    h, w = 6, 9
    v = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)
    clip = jnp.asarray(ndc_to_clip(v), jnp.float32)
    vis = raster.rasterize(clip, tris, resolution=(h, w))
    X, Y = pixel_centres(h, w)
    tid = np.asarray(vis.triangle_id)
    assert (tid >= 0).all()
    # Diagonal y = x: below it (Y < X) triangle 0, above it triangle 1. On it the
    # diagonal runs up-right; for triangle 0 (oriented so the inside is positive in
    # y-down window coordinates) it points up: a left edge, so triangle 0 wins.
    np.testing.assert_array_equal(tid, np.where(Y <= X, 0, 1))
    # Hand derivation: triangle 0 = (-1,-1), (1,-1), (1,1): b0 = (1 - X) / 2,
    # b1 = (X - Y) / 2, b2 = (1 + Y) / 2; triangle 1 = (-1,-1), (1,1), (-1,1):
    # b0 = (1 - Y) / 2, b1 = (1 + X) / 2, b2 = (Y - X) / 2.
    b_0 = np.stack([(1 - X) / 2, (X - Y) / 2, (1 + Y) / 2], -1)
    b_1 = np.stack([(1 - Y) / 2, (1 + X) / 2, (Y - X) / 2], -1)
    want = np.where((tid == 0)[..., None], b_0, b_1)
    np.testing.assert_allclose(np.asarray(vis.barycentrics), want, atol=BARY_ATOL_F32)


def test_perspective_correct_barycentrics_on_a_slanted_quad():
    # A quad in eye space from z = -1 (bottom) to z = -5 (top), seen through a
    # perspective camera; the interpolated eye-space position must lie on the
    # pixel's ray (float64 NumPy ray-plane intersection as the reference).
    h, w = 16, 16
    proj = raster.perspective(math.radians(60.0), 1.0, 0.5, 20.0)
    eye_pts = np.array([[-2, -1, -1], [2, -1, -1], [2, 1, -5], [-2, 1, -5.0]])
    tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)
    clip = raster.transform_points(proj, jnp.asarray(eye_pts, jnp.float32))
    vis = raster.rasterize(clip, tris, resolution=(h, w))
    tid = np.asarray(vis.triangle_id)
    b = np.asarray(vis.barycentrics, np.float64)
    corners = eye_pts[np.asarray(tris)[np.maximum(tid, 0)]]  # (h, w, 3, 3)
    p = np.einsum("hwk,hwkc->hwc", b, corners)
    X, Y = pixel_centres(h, w)
    c = 1.0 / math.tan(math.radians(30.0))
    d = np.stack([X / c, Y / c, -np.ones_like(X)], -1)  # ray directions, z = -1
    # Plane through the quad: normal (0, 4, 2) / |.|, passing through (0, -1, -1).
    nrm = np.array([0.0, 4.0, 2.0])
    t = np.dot(np.array([0.0, -1.0, -1.0]), nrm) / (d @ nrm)
    want = d * t[..., None]
    covered = tid >= 0
    assert covered.sum() > 50
    np.testing.assert_allclose(p[covered], want[covered], rtol=2e-5, atol=2e-5)
    # Window depth of the hit point, from the projection (float64).
    z_e = want[..., 2]
    z_ndc = ((20.5 / -19.5) * z_e + (2 * 20 * 0.5 / -19.5)) / -z_e
    np.testing.assert_allclose(
        np.asarray(vis.depth)[covered], (0.5 * z_ndc + 0.5)[covered], atol=1e-6
    )


def _count_coverage(clip, tris, resolution):
    # Rasterise each triangle on its own (vmap over the triangle list) and count
    # the hits per pixel: a coverage count independent of the depth test. Under
    # vmap the pass temporaries are per triangle, hence the small pass size.
    def one(t):
        vis = raster.rasterize(clip, t[None], resolution=resolution, items_per_pass=64)
        return (vis.triangle_id >= 0).astype(jnp.int32)

    return np.asarray(jnp.sum(jax.vmap(one)(tris), axis=0))


@pytest.mark.parametrize(
    ("n", "jitter", "resolution"),
    [
        (8, 0.0, (32, 32)),  # vertices on pixel corners: edges through centres
        (16, 0.0, (32, 32)),  # vertices exactly on pixel centres: vertex ties
        pytest.param(
            11, 0.2, (37, 29), marks=pytest.mark.slow
        ),  # jittered vertices, odd sizes
    ],
    ids=["aligned-edges", "vertices-on-centres", "jittered"],
)
def test_dense_mesh_is_watertight(n, jitter, resolution):
    v, tris = grid_mesh(n, jitter=jitter, seed=n)
    assert (signed_area(v, tris) > 0).all()
    clip = jnp.asarray(ndc_to_clip(v), jnp.float32)
    count = _count_coverage(clip, jnp.asarray(tris), resolution)
    assert count.min() == 1 and count.max() == 1, np.unique(count, return_counts=True)
    vis = raster.rasterize(clip, jnp.asarray(tris), resolution=resolution)
    assert (np.asarray(vis.triangle_id) >= 0).all()


def test_dense_mesh_with_pixel_centre_fan_is_watertight():
    # A fan of 12 triangles around a vertex that sits on a pixel centre, with
    # edges through pixel centres in horizontal, vertical and diagonal directions.
    h = w = 16
    centre = np.array([0.5 * (2 * 7.5 / w - 1) * 2 / 2, 1 - 2 * 7.5 / h])
    angles = np.arange(12) * (2 * np.pi / 12)
    ring = centre + 3.0 * np.stack([np.cos(angles), np.sin(angles)], -1)
    v = np.concatenate([centre[None], ring])
    tris = np.array([[0, 1 + i, 1 + (i + 1) % 12] for i in range(12)], np.int32)
    clip = jnp.asarray(ndc_to_clip(v), jnp.float32)
    count = _count_coverage(clip, jnp.asarray(tris), (h, w))
    assert count.max() == 1 and count.min() == 1


def test_near_plane_crossing_ground_plane():
    # A ground quad y = -1 from z = +10 (behind the camera) to z = -40, camera at
    # the origin looking down -z: pixels below the horizon see the plane at the
    # ray-plane intersection; pixels above it see nothing (no wrap-around).
    h, w = 24, 24
    proj = raster.perspective(math.radians(90.0), 1.0, 0.25, 100.0)
    pts = np.array([[-30, -1, 10], [30, -1, 10], [30, -1, -40], [-30, -1, -40.0]])
    tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)
    clip = raster.transform_points(proj, jnp.asarray(pts, jnp.float32))
    assert (np.asarray(clip)[:2, 3] < 0).all()  # two vertices behind the camera
    vis = raster.rasterize(clip, tris, resolution=(h, w))
    X, Y = pixel_centres(h, w)
    d = np.stack([X, Y, -np.ones_like(X)], -1)  # fov 90: tan(45) = 1
    t = -1.0 / d[..., 1]
    hit = (Y < 0) & (-t * 1.0 > -40) & (np.abs(t * X) < 30)
    tid = np.asarray(vis.triangle_id)
    np.testing.assert_array_equal(tid >= 0, hit)
    b = np.asarray(vis.barycentrics, np.float64)
    corners = pts[np.asarray(tris)[np.maximum(tid, 0)]]
    p = np.einsum("hwk,hwkc->hwc", b, corners)
    want = d * t[..., None]
    np.testing.assert_allclose(p[hit], want[hit], rtol=1e-4, atol=1e-4)


def test_triangle_entirely_behind_camera_is_empty():
    pts = np.array([[-1, -1, 2.0], [1, -1, 2.0], [0, 1, 2.0]])  # z_eye = +2
    proj = raster.perspective(math.radians(90.0), 1.0, 0.5, 10.0)
    clip = raster.transform_points(proj, jnp.asarray(pts, jnp.float32))
    tris = jnp.array([[0, 1, 2]], jnp.int32)
    vis = raster.rasterize(clip, tris, resolution=(8, 8))
    assert (np.asarray(vis.triangle_id) == -1).all()
    _, _, counts = _setup(clip, tris, 8, 8, False)
    assert int(counts.sum()) == 0


def test_backface_culling():
    clip, tris = _tri()
    flipped = tris[:, ::-1]
    for t, front in ((tris, True), (flipped, False)):
        vis = raster.rasterize(clip, t, resolution=(4, 4), cull_backfaces=True)
        assert ((np.asarray(vis.triangle_id) >= 0).any()) == front
        vis = raster.rasterize(clip, t, resolution=(4, 4))
        assert (np.asarray(vis.triangle_id) >= 0).any()


def test_degenerate_and_offscreen_triangles_cost_nothing():
    clip, tris = _tri()
    extra = np.array(
        [
            [[-1, -1], [0, 0], [1, 1]],  # collinear
            [[0.2, 0.2], [0.2, 0.2], [0.2, 0.2]],  # a point
            [[3, 3], [5, 3], [3, 5]],  # off screen
            [[-0.5, -0.5], [0.5, -0.5], [0, 0.5]],  # beyond the far plane
        ]
    )
    z = np.array([0.0, 0.0, 0.0, 1.5])[:, None] * np.ones(3)
    extra_clip = ndc_to_clip(extra.reshape(-1, 2), z.reshape(-1))
    all_clip = jnp.concatenate([clip, jnp.asarray(extra_clip, jnp.float32)])
    all_tris = jnp.concatenate([tris, jnp.arange(3, 15, dtype=jnp.int32).reshape(4, 3)])
    a = raster.rasterize(clip, tris, resolution=(8, 8))
    b = raster.rasterize(all_clip, all_tris, resolution=(8, 8))
    np.testing.assert_array_equal(np.asarray(a.triangle_id), np.asarray(b.triangle_id))
    _, _, counts = _setup(all_clip, all_tris, 8, 8, False)
    # Rows t and T + t are triangle t's two clipped parts. The first three extra
    # triangles have no work items, the far one is binned (its depth is tested per
    # pixel), and nothing is clipped.
    np.testing.assert_array_equal(np.asarray(counts)[1:4], 0)
    np.testing.assert_array_equal(np.asarray(counts)[5:], 0)


def _overflow_scene(num=96, seed=0):
    # num screen-filling triangles at distinct constant depths, in random order,
    # plus a coplanar duplicate of the nearest one (a depth tie: lower index wins).
    rng = np.random.default_rng(seed)
    z = rng.permutation(np.linspace(-0.9, 0.9, num))
    big = np.array([[-3.0, -3.0], [3.0, -3.0], [0.0, 3.0]])
    v = np.concatenate([ndc_to_clip(big, zi) for zi in z])
    nearest = int(np.argmin(z))
    v = np.concatenate([v, v[3 * nearest : 3 * nearest + 3]])
    tris = np.arange(3 * (num + 1), dtype=np.int32).reshape(-1, 3)
    return jnp.asarray(v, jnp.float32), jnp.asarray(tris), nearest


def test_overflow_scene_is_rendered_completely():
    clip, tris, nearest = _overflow_scene()
    res = (16, 24)
    _, _, counts = _setup(clip, tris, *res, False)
    total = int(counts.sum())
    assert total == 97 * (16 // 4) * (24 // 4)
    items_per_pass = 37  # many passes, boundaries inside triangles' tile lists
    assert total > 50 * items_per_pass
    small = raster.rasterize(clip, tris, resolution=res, items_per_pass=items_per_pass)
    one = raster.rasterize(clip, tris, resolution=res, items_per_pass=total)
    # The default pass is sized to the image: here 256 items, so ten passes.
    assert rasterizer._default_items_per_pass(*res) == 256
    default = raster.rasterize(clip, tris, resolution=res)
    np.testing.assert_array_equal(np.asarray(small.triangle_id), nearest)
    for other in (one, default):
        for a, b in zip(jax.tree.leaves(small), jax.tree.leaves(other), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_default_pass_is_sized_to_the_image():
    # Four items per 4 x 4 tile, rounded up to a power of two in [2^8, 2^16].
    assert rasterizer._default_items_per_pass(4, 4) == 256
    assert rasterizer._default_items_per_pass(32, 32) == 256  # 4 * 64
    assert rasterizer._default_items_per_pass(64, 64) == 1024  # exactly 4 * 256
    assert rasterizer._default_items_per_pass(64, 68) == 2048  # 4 * 272
    assert rasterizer._default_items_per_pass(512, 512) == 1 << 16
    assert rasterizer._default_items_per_pass(1024, 1024) == 1 << 16


def test_clip_coordinates_of_any_magnitude_give_the_same_image():
    # Homogeneous points scaled by a common factor are the same points: products
    # of three clip coordinates at 2^100 (1e30) overflow float32 and at 2^-100
    # underflow unless the rasteriser rescales them first.
    v, f = raster.icosphere(subdivisions=2)
    proj = raster.perspective(math.radians(45.0), 1.0, 0.5, 10.0)
    view = raster.look_at(
        jnp.array([2.0, 1.0, 2.0]), jnp.zeros(3), jnp.array([0.0, 1.0, 0.0])
    )
    clip = raster.transform_points(proj @ view, jnp.asarray(v))
    scales = jnp.array([1.0, 2.0**100, 2.0**-100, 2.0**60, 3.0e25])
    vis = raster.rasterize(
        scales[:, None, None] * clip[None],
        jnp.asarray(f),
        resolution=(16, 16),
        cull_backfaces=True,
    )
    tid = np.asarray(vis.triangle_id)
    assert (tid[0] >= 0).sum() > 50
    for k in range(1, scales.shape[0]):
        np.testing.assert_array_equal(tid[k], tid[0])
        for leaf in jax.tree.leaves(vis)[1:]:
            # Clip coordinates scaled by k are the same points: equal in real
            # arithmetic; float32 edge functions of scaled inputs: the closed form's.
            np.testing.assert_allclose(
                np.asarray(leaf)[k],
                np.asarray(leaf)[0],
                rtol=rtol(np.float32),
                atol=atol(np.float32),
            )


def test_segments_of_the_tile_list_match_one_segment():
    # The tile list cut into segments of at most 50 tiles (about 60 segments, most
    # ending inside a triangle's run of 24 tiles or on a culled slot) gives the
    # same visibility as one segment, bit for bit.
    clip, tris, nearest = _overflow_scene(num=60)
    res = (16, 24)
    verts, sub, counts = _setup(clip, tris, *res, False)
    coverage = jax.jit(rasterizer._coverage, static_argnums=(3, 4, 5, 6, 7))
    one = coverage(verts, sub, counts, *res, 37, False, rasterizer._SEGMENT_TILES)
    many = coverage(verts, sub, counts, *res, 37, False, 50)
    np.testing.assert_array_equal(np.asarray(many), np.asarray(one))
    np.testing.assert_array_equal(np.asarray(one), nearest)


def test_tile_counts_beyond_int32_are_segmented_exactly():
    # 33,000 screen-spanning slivers at 1024 x 1024 are 33,000 * 256^2 tiles,
    # about 2.16e9 > 2^31 - 1: one int32 prefix sum overflows (the rasteriser drew
    # nothing). The segments cover every triangle once, each segment's exact int32
    # sum stays below 2^31, and the segment sums add to the Python-int total.
    num, side = 33_000, 1024
    rng = np.random.default_rng(1)
    # Slivers along the diagonal from the top-left to the bottom-right corner,
    # their third vertex 0.05 to 0.5 px off it (perpendicular).
    a = np.array([[-1.0, 1.0]])
    b = np.array([[1.0, -1.0]])
    off = rng.uniform(0.1, 1.0, (num, 1, 1)) * np.array([[[1.0, 1.0]]]) / side
    pts = np.concatenate(
        [np.broadcast_to(a, (num, 1, 2)), np.broadcast_to(b, (num, 1, 2)), b + off],
        axis=1,
    )
    clip = jnp.asarray(ndc_to_clip(pts.reshape(-1, 2), 0.0), jnp.float32)
    tris = jnp.arange(3 * num, dtype=jnp.int32).reshape(-1, 3)
    _, _, counts = _setup(clip, tris, side, side, False)
    host = np.asarray(counts).astype(np.int64)
    assert host.sum() == num * (side // 4) ** 2 > 2**31
    segment = jax.jit(rasterizer._segment, static_argnums=2)
    start, total, segments = 0, 0, 0
    while start < host.size:
        stop, ends = segment(counts, jnp.int32(start), rasterizer._SEGMENT_TILES)
        stop, ends = int(stop), np.asarray(ends)
        assert stop > start
        assert ends[-1] == host[start:stop].sum() < 2**31
        assert ends[-1] <= rasterizer._SEGMENT_TILES or stop == start + 1
        total, start, segments = total + int(ends[-1]), stop, segments + 1
    assert total == host.sum()
    assert segments == 3


def test_out_of_range_indices_raise_eagerly_and_are_not_drawn_under_jit():
    clip, tris = _tri()
    for bad in ([[0, 1, 3]], [[-1, 1, 2]]):
        with pytest.raises(
            ValueError, match=r"triangles must index vertices in \[0, 3\)"
        ):
            raster.rasterize(clip, jnp.array(bad, jnp.int32), resolution=(4, 4))
    # Under jit the indices are not known: such a triangle is not drawn (neither
    # clamped to the last vertex nor wrapped around as NumPy's -1 would be).
    draw = jax.jit(lambda t: raster.rasterize(clip, t, resolution=(4, 4)).triangle_id)
    good = np.asarray(draw(tris))
    assert (good == 0).any()
    for bad in ([[0, 1, 3]], [[-1, 1, 2]], [[0, 1, 2**30]]):
        ids = np.asarray(draw(jnp.array(bad, jnp.int32)))
        np.testing.assert_array_equal(ids, -1)


@pytest.mark.slow
def test_overflow_matches_default_on_icosphere():
    v, f = raster.icosphere(subdivisions=3)
    mvp = raster.perspective(math.radians(45.0), 1.0, 0.5, 10.0) @ raster.look_at(
        jnp.array([0.3, 0.4, 3.0]), jnp.zeros(3), jnp.array([0.0, 1.0, 0.0])
    )
    clip = raster.transform_points(mvp, jnp.asarray(v))
    a = raster.rasterize(clip, jnp.asarray(f), resolution=(40, 48))
    b = raster.rasterize(clip, jnp.asarray(f), resolution=(40, 48), items_per_pass=50)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def _sphere_view(subdivisions, h, w):
    v, f = raster.icosphere(subdivisions=subdivisions)
    eye = np.array([0.0, 0.0, 3.0])
    fov = math.radians(45.0)
    mvp = raster.perspective(fov, w / h, 0.5, 10.0) @ raster.look_at(
        jnp.asarray(eye, jnp.float32), jnp.zeros(3), jnp.array([0.0, 1.0, 0.0])
    )
    clip = raster.transform_points(mvp, jnp.asarray(v))
    return v, f, eye, fov, clip


def test_unit_sphere_against_ray_sphere_intersection():
    h, w = 48, 64
    v, f, eye, fov, clip = _sphere_view(3, h, w)
    tris = jnp.asarray(f)
    vis = raster.rasterize(clip, tris, resolution=(h, w), cull_backfaces=True)
    g = raster.build_gbuffer(vis, tris, jnp.asarray(v), normals=jnp.asarray(v))
    # Rays through pixel centres (camera at (0, 0, 3) looking at the origin).
    X, Y = pixel_centres(h, w)
    c = 1.0 / math.tan(fov / 2)
    d = np.stack([X * (w / h) / c, Y / c, -np.ones_like(X)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    bq = np.einsum("hwc,c->hw", d, eye)
    disc = bq**2 - (eye @ eye - 1.0)
    sphere = disc > 0
    t_s = -bq - np.sqrt(np.maximum(disc, 0))
    s = eye + t_s[..., None] * d  # hit point = outward normal
    # Tessellation bound (derived): every face lies in a plane at distance cos(rho)
    # from the centre, rho the largest angle between a face's centroid direction
    # and its vertices; the mesh lies between radii cos(rho) and 1, so along a ray
    # at incidence angle i the mesh hit is behind the sphere hit by at most
    # gap / cos(i) with gap = 1 - cos(rho) (to first order). For the unit sphere
    # the interpolated normal is the direction of the mesh point p (normals =
    # positions), so its angle to the true normal is at most |p - s| sin(i) /
    # |p| <= (gap / cos i) sin(i) / cos(rho).
    a, b_, c_ = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cen = (a + b_ + c_) / 3
    cen /= np.linalg.norm(cen, axis=1, keepdims=True)
    cos_rho = np.min(np.sum(cen * a, 1))
    gap = 1.0 - cos_rho
    cos_i = np.clip(-np.einsum("hwc,hwc->hw", d, s), 1e-3, 1)
    sin_i = np.sqrt(1 - cos_i**2)
    core = sphere & (cos_i > 0.3)  # away from the silhouette
    mask = np.asarray(g.mask)
    assert mask[core].all()
    assert not mask[~sphere].any() or np.max(disc[mask & ~sphere]) > -0.05
    p = np.asarray(g.position, np.float64)
    t_p = np.einsum("hwc,hwc->hw", p - eye, d)
    # The mesh point is on the ray (to float32 precision) ...
    off_ray = np.linalg.norm(p - (eye + t_p[..., None] * d), axis=-1)
    assert off_ray[core].max() < 1e-5
    # ... behind the sphere's hit by at most the bound (1e-5: float32 rounding).
    dt = (t_p - t_s)[core]
    assert dt.min() > -1e-5
    np.testing.assert_array_less(dt, (1.05 * gap / cos_i)[core] + 1e-5)
    n = np.asarray(g.normal, np.float64)
    angle = np.arccos(np.clip(np.einsum("hwc,hwc->hw", n, s), -1, 1))
    bound = 1.05 * (gap / cos_i) * sin_i / cos_rho + 1e-3
    np.testing.assert_array_less(angle[core], bound[core])


def test_jit_matches_eager():
    _, f, _, _, clip = _sphere_view(2, 20, 24)
    eager = raster.rasterize(clip, jnp.asarray(f), resolution=(20, 24))
    jitted = jax.jit(
        lambda c: raster.rasterize(c, jnp.asarray(f), resolution=(20, 24))
    )(clip)
    for a, b in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_batch_of_views_matches_loop_and_vmap():
    v, f = raster.icosphere(subdivisions=2)
    tris = jnp.asarray(f)
    eyes = jnp.array([[0.0, 0.0, 3.0], [2.0, 1.0, 2.0], [0.0, -3.0, 0.5]])
    proj = raster.perspective(math.radians(45.0), 1.0, 0.5, 10.0)
    views = raster.look_at(eyes, jnp.zeros(3), jnp.array([0.0, 1.0, 0.0]))
    clip = raster.transform_points(proj @ views, jnp.asarray(v))  # (3, V, 4)
    assert clip.shape == (3, v.shape[0], 4)
    batched = raster.rasterize(clip, tris, resolution=(16, 16))
    mapped = jax.vmap(lambda c: raster.rasterize(c, tris, resolution=(16, 16)))(clip)
    assert batched.barycentrics.shape == (3, 16, 16, 3)
    for i in range(3):
        one = raster.rasterize(clip[i], tris, resolution=(16, 16))
        np.testing.assert_array_equal(
            np.asarray(one.triangle_id), np.asarray(batched.triangle_id)[i]
        )
        np.testing.assert_array_equal(
            np.asarray(one.triangle_id), np.asarray(mapped.triangle_id)[i]
        )
        # The floats agree to rounding: the three are separately compiled programs
        # (XLA may fuse and contract them differently). Barycentrics are ratios of
        # edge functions whose rounding is relative to values of order one, so a
        # small coordinate carries an absolute error of some ten float32 ulp of 1;
        # their derivatives (differences of such ratios) some twenty relative ulp.
        for a, b, c in zip(
            jax.tree.leaves(one),
            jax.tree.leaves(batched),
            jax.tree.leaves(mapped),
            strict=True,
        ):
            np.testing.assert_allclose(np.asarray(b)[i], a, rtol=3e-6, atol=2e-6)
            np.testing.assert_allclose(np.asarray(c)[i], a, rtol=3e-6, atol=2e-6)
    # A (1, 3) batch keeps its shape (traced only: no extra compilation).
    nested = jax.eval_shape(
        lambda c: raster.rasterize(c, tris, resolution=(16, 16)), clip[None]
    )
    assert nested.depth.shape == (1, 3, 16, 16)


def test_dtype_is_preserved(float_dtype):
    clip, tris = _tri(float_dtype)
    vis = raster.rasterize(clip, tris, resolution=(4, 4))
    assert vis.barycentrics.dtype == float_dtype
    assert vis.depth.dtype == float_dtype
    assert vis.triangle_id.dtype == jnp.int32
    X, Y = pixel_centres(4, 4)
    inside = X + Y < 0
    want = np.stack([-(X + Y) / 2, (X + 1) / 2, (Y + 1) / 2], -1)
    got = np.asarray(vis.barycentrics)
    # Edge functions over their sum: a few float32 operations, with cancellation at
    # pixel centres near an edge: ten times the closed-form tolerance.
    np.testing.assert_allclose(got[inside], want[inside], atol=10 * atol(got))


@pytest.mark.slow
def test_gradients_of_barycentrics_and_depth(x64):
    # Fixed coverage near the interior of a perspective triangle: barycentrics and
    # depth are smooth functions of the clip positions there.
    clip = jnp.array(
        [[-0.9, -0.8, 0.1, 1.0], [0.9, -0.7, 0.3, 1.3], [-0.2, 0.9, -0.2, 0.8]],
        jnp.float64,
    )
    tris = jnp.array([[0, 1, 2]], jnp.int32)
    weights = jnp.asarray(np.random.default_rng(0).normal(size=(8, 8, 3)))
    mask = np.asarray(raster.rasterize(clip, tris, resolution=(8, 8)).triangle_id) >= 0

    def f(c):
        vis = raster.rasterize(c, tris, resolution=(8, 8))
        m = jnp.asarray(mask)
        return (
            jnp.sum(jnp.where(m[..., None], vis.barycentrics * weights, 0.0))
            + jnp.sum(jnp.where(m[..., None], vis.barycentrics_dx * weights, 0.0))
            + jnp.sum(jnp.where(m, vis.depth, 0.0))
        )

    f = jax.jit(f)  # eager, check_grads would run each operation on its own
    jax.test_util.check_grads(f, (clip,), order=1, modes=("rev",), eps=1e-6)
    g = jax.grad(f)(clip)
    assert np.isfinite(np.asarray(g)).all()


@pytest.mark.slow
def test_gradient_is_finite_with_background_and_clipping():
    pts = np.array([[-30, -1, 10], [30, -1, 10], [30, -1, -40], [-30, -1, -40.0]])
    proj = raster.perspective(math.radians(90.0), 1.0, 0.25, 100.0)
    tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)

    def f(p):
        vis = raster.rasterize(
            raster.transform_points(proj, p), tris, resolution=(8, 8)
        )
        return jnp.sum(vis.barycentrics**2) + jnp.sum(vis.depth)

    g = jax.grad(f)(jnp.asarray(pts, jnp.float32))
    assert np.isfinite(np.asarray(g)).all()


def test_bad_arguments_raise():
    clip, tris = _tri()
    for res in [(0, 4), (4, 32769), (-1, 4)]:
        with pytest.raises(ValueError, match="resolution"):
            raster.rasterize(clip, tris, resolution=res)
    # Wrong types: the suite's jaxtyping hook rejects some of them before the body
    # does, so the check itself is called here.
    for res in [(4,), 16, (4.0, 4), (2.7, 3.2), (True, 4), (4, 4, 4), None]:
        with pytest.raises(ValueError, match=r"^shape must be \(height, width\)"):
            check_resolution(res, "shape")
    assert check_resolution([np.int64(3), 5]) == (3, 5)
    # The jaxtyping hook of the test suite rejects shape and dtype before the
    # function body does (a TypeError); without it the body raises ValueError.
    with pytest.raises((ValueError, TypeError), match="clip_positions"):
        raster.rasterize(clip[:, :3], tris, resolution=(4, 4))
    with pytest.raises((ValueError, TypeError), match=r"int32|triangles"):
        raster.rasterize(clip, tris.astype(jnp.float32), resolution=(4, 4))
    with pytest.raises(ValueError, match="items_per_pass"):
        raster.rasterize(clip, tris, resolution=(4, 4), items_per_pass=0)
    with pytest.raises(ValueError, match="items_per_pass"):
        raster.rasterize(clip, tris, resolution=(4, 4), items_per_pass=2**24 + 1)


def test_empty_triangle_list():
    clip, _ = _tri()
    vis = raster.rasterize(clip, jnp.zeros((0, 3), jnp.int32), resolution=(3, 5))
    assert (np.asarray(vis.triangle_id) == -1).all()
    assert vis.barycentrics.shape == (3, 5, 3)
