"""Near-plane clipping: every case of the table, winding, and shared-edge bits."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpbr import raster

_clip = jax.jit(raster.clip_near_plane)


def _poly_area(points):
    # Signed area of a 2D polygon (shoelace), float64.
    x, y = points[:, 0], points[:, 1]
    return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)


@pytest.mark.parametrize("num_inside", [0, 1, 2, 3])
def test_cases_of_the_table(num_inside):
    # Triangle in the (x, z) plane with w = 1: inside where z >= -1. Vertices
    # at z = 1 (in) or z = -3 (out), in every rotation.
    for rot in range(3):
        zs = np.array([1.0] * num_inside + [-3.0] * (3 - num_inside))
        zs = np.roll(zs, rot)
        xs = np.array([0.0, 2.0, 0.5])
        ys = np.array([0.0, 0.0, 2.0])
        c = np.stack([xs, ys, zs, np.ones(3)], -1)
        out = _clip(jnp.asarray(c, jnp.float32), jnp.array([[0, 1, 2]], jnp.int32))
        valid = np.asarray(out.valid)
        assert valid.sum() == {0: 0, 1: 1, 2: 2, 3: 1}[num_inside]
        p = np.asarray(out.clip_positions)
        wts = np.asarray(out.weights)
        # Each output vertex is its weights times the input vertices, and inside.
        np.testing.assert_allclose(np.einsum("nkj,jc->nkc", wts, c), p, atol=1e-6)
        np.testing.assert_allclose(wts.sum(-1), 1.0, atol=1e-6)
        assert (p[valid][..., 2] + p[valid][..., 3] >= -1e-6).all()
        # Winding kept: every valid output has the input's orientation in (x, y),
        # and together they cover the kept part of the triangle (area, float64).
        area_in = _poly_area(c[:, :2])
        areas = [_poly_area(p[k, :, :2]) for k in np.nonzero(valid)[0]]
        assert all(np.sign(a) == np.sign(area_in) for a in areas if abs(a) > 1e-9)
        # The kept part is the triangle cut by the line z = -1: area by sampling.
        u, v = np.meshgrid(np.linspace(0, 1, 401), np.linspace(0, 1, 401))
        keep = u + v <= 1
        z = zs[0] + u * (zs[1] - zs[0]) + v * (zs[2] - zs[0])
        frac = np.mean((z >= -1)[keep])
        np.testing.assert_allclose(sum(areas), frac * area_in, rtol=0.02, atol=1e-3)


def test_shared_clipped_edge_is_bit_identical():
    # Two triangles share the edge (0, 1), which crosses the near plane; they list
    # it in opposite orders. The clipped vertex on it must have the same bits.
    c = jnp.array(
        [[0.1, 0.2, -3.0, 1.0], [0.7, -0.3, 0.9, 1.0], [-0.5, 0.8, 0.2, 1.0],
         [0.9, 0.9, 0.4, 1.0]],
        jnp.float32,
    )  # fmt: skip
    tris = jnp.array([[0, 1, 2], [1, 0, 3]], jnp.int32)
    out = _clip(c, tris)
    p = np.asarray(out.clip_positions).reshape(-1, 4)
    on_plane = p[np.abs(p[:, 2] + p[:, 3]) < 1e-6]
    # Points on edge (0, 1) have x - 0.1 proportional to y - 0.2 (slope -1/0.6 ... )
    direction = np.array([0.6, -0.5])
    rel = on_plane[:, :2] - np.array([0.1, 0.2])
    on_edge = on_plane[
        np.abs(rel[:, 0] * direction[1] - rel[:, 1] * direction[0]) < 1e-5
    ]
    assert len(on_edge) >= 2
    assert (on_edge == on_edge[0]).all()


def test_batch_matches_single():
    rng = np.random.default_rng(0)
    c = jnp.asarray(rng.normal(size=(2, 6, 4)), jnp.float32)
    tris = jnp.array([[0, 1, 2], [3, 4, 5], [0, 2, 4]], jnp.int32)
    batched = _clip(c, tris)
    for i in range(2):
        one = _clip(c[i], tris)
        for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(batched), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i])


def test_indexed_clipping_matches_clip_near_plane():
    # The rasteriser's index form (new vertices on the plane, original vertices
    # kept by index) must describe the same triangles as the public function.
    rng = np.random.default_rng(3)
    c = jnp.asarray(rng.normal(size=(9, 4)) + np.array([0, 0, 0, 0.5]), jnp.float32)
    tris = jnp.asarray(rng.permuted(np.tile(np.arange(9), (12, 1)), axis=1)[:, :3])
    tris = tris.astype(jnp.int32)
    new, sub, valid = jax.jit(raster.clip_near_plane_indexed)(c, tris)
    public = _clip(c, tris)
    np.testing.assert_array_equal(np.asarray(valid), np.asarray(public.valid))
    positions = np.concatenate([np.asarray(c), np.asarray(new)])[np.asarray(sub)]
    v = np.asarray(valid)
    # The indexed and public paths interpolate the same clipped edges in float32:
    # 8 ulp relative, and ATOL-sized absolute for coordinates crossing zero.
    np.testing.assert_allclose(
        positions[v], np.asarray(public.clip_positions)[v], rtol=1e-6, atol=1e-6
    )
