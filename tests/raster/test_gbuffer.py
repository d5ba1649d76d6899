"""build_gbuffer: fields, renormalised normals, optional attributes."""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxpbr import raster


def _sphere(res=(24, 24)):
    v, f = raster.icosphere(subdivisions=2)
    mvp = raster.perspective(math.radians(45.0), 1.0, 0.5, 10.0) @ raster.look_at(
        jnp.array([0.0, 0.0, 3.0]), jnp.zeros(3), jnp.array([0.0, 1.0, 0.0])
    )
    tris = jnp.asarray(f)
    vis = raster.rasterize(
        raster.transform_points(mvp, jnp.asarray(v)), tris, resolution=res
    )
    return v, tris, vis


def test_fields_and_normals():
    v, tris, vis = _sphere()
    uv = jnp.asarray(v[:, :2] * 0.5 + 0.5)
    g = raster.build_gbuffer(
        vis,
        tris,
        jnp.asarray(v),
        normals=jnp.asarray(3 * v),
        uvs=uv,
        colors=jnp.ones((v.shape[0], 4)),
    )
    m = np.asarray(g.mask)
    assert m.any() and not m.all()
    n = np.asarray(g.normal)
    np.testing.assert_allclose(np.linalg.norm(n[m], axis=-1), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(n[~m], 0.0)
    np.testing.assert_allclose(np.asarray(g.color)[m], 1.0, rtol=1e-5)
    assert g.uv.shape == g.uv_dx.shape == g.uv_dy.shape == (24, 24, 2)
    # uv = xy / 2 + 1/2 of the surface point: d uv / dx has u growing to the right.
    assert np.median(np.asarray(g.uv_dx)[m][:, 0]) > 0
    assert np.median(np.asarray(g.uv_dy)[m][:, 1]) < 0  # rows go down, y up
    np.testing.assert_array_equal(np.asarray(g.depth), np.asarray(vis.depth))


def test_optional_fields_are_none_and_jit():
    v, tris, vis = _sphere()
    g = jax.jit(raster.build_gbuffer)(vis, tris, jnp.asarray(v))
    assert g.normal is None and g.uv is None and g.color is None
    assert len(jax.tree.leaves(g)) == 4


def test_gbuffer_holds_geometry_only():
    # The raster G-buffer knows nothing of materials (raster imports no shading):
    # its fields are the visibility buffer's and the interpolated attributes';
    # the material lives in jaxpbr.render.SceneGBuffer.
    names = [f.name for f in dataclasses.fields(raster.GBuffer)]
    assert names == [
        "mask",
        "triangle_id",
        "depth",
        "position",
        "normal",
        "uv",
        "uv_dx",
        "uv_dy",
        "color",
    ]


def test_scene_culling_is_independent_of_the_clip_scale():
    # A scene of extent 1e15 has clip coordinates near 1e16, whose products of
    # three (the orientation test of back-face culling) overflow float32.
    from jaxpbr import gltf
    from jaxpbr.cli import DEMO_SCENE
    from jaxpbr.render import deferred
    from jaxpbr.render.gbuffer import rasterize_scene

    scene = gltf.load_gltf(DEMO_SCENE)
    view, proj = deferred.orbit_scene(scene, num_views=1, aspect=1.0)
    clip = raster.transform_points(proj[0] @ view[0], scene.positions)
    scales = jnp.array([1.0, 1e16, 2.0**-100])
    vis = rasterize_scene(
        scales[:, None, None] * clip[None], scene, resolution=(16, 16)
    )
    tid = np.asarray(vis.triangle_id)
    assert (tid[0] >= 0).sum() > 20
    np.testing.assert_array_equal(tid[1], tid[0])
    np.testing.assert_array_equal(tid[2], tid[0])


def test_orbit_cameras_frame_scenes_of_any_scale():
    # Squared distances of a scene at 1e20 overflow float32; the bounds, the
    # camera matrices and the rasterised image must not depend on the scale.
    import dataclasses

    from jaxpbr import gltf
    from jaxpbr.cli import DEMO_SCENE
    from jaxpbr.render import deferred
    from jaxpbr.render.gbuffer import rasterize_scene

    scene = gltf.load_gltf(DEMO_SCENE)
    ids = []
    for scale in (1.0, 1e20, 1e30):
        big = dataclasses.replace(scene, positions=scene.positions * scale)
        centre, radius = deferred.scene_bounds(big)
        ref_centre, ref_radius = deferred.scene_bounds(scene)
        np.testing.assert_allclose(radius, ref_radius * scale, rtol=1e-6)
        np.testing.assert_allclose(centre, ref_centre * scale, rtol=1e-6, atol=1e-6)
        view, proj = deferred.orbit_scene(big, num_views=1, aspect=1.0)
        assert np.isfinite(view).all() and np.isfinite(proj).all()
        clip = raster.transform_points(proj[0] @ view[0], big.positions)
        ids.append(
            np.asarray(rasterize_scene(clip, big, resolution=(16, 16)).triangle_id)
        )
    assert (ids[0] >= 0).sum() > 20
    np.testing.assert_array_equal(ids[1], ids[0])
    np.testing.assert_array_equal(ids[2], ids[0])
