"""jaxpbr._demo_scene and the demo scene it made, jaxpbr/data/demo_scene.glb.

The shipped file is loaded once per module (about 2 s, tangent generation and mip
chains compiled included); the suite turns warnings into errors, so loading it at
all checks that it uses no unsupported extension and nothing the loader ignores.
"""

from __future__ import annotations

import importlib.resources
import math
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from jaxpbr import _demo_scene as demo_scene
from jaxpbr.gltf import LIGHT_TYPES, TEXTURE_SLOTS, Scene, load_gltf

SHIPPED = importlib.resources.files("jaxpbr") / "data" / "demo_scene.glb"
# Positions are stored as float32 unit vectors and placed by float64 node
# transforms, then rounded to float32: a radius is exact to a few float32 ulps of
# the coordinates (|x| < 4 m, ulp 2.4e-7 m at 2 to 4 m).
RADIUS_ATOL = 2e-6
# Spheres rest on the ground to 10 micrometres (the south pole vertex, at
# y = radius - radius, is exactly 0 in practice).
GROUND_ATOL = 1e-5
# The shipped file must stay small (it is in the wheel and in git): 300 KB.
MAX_BYTES = 300_000

_CACHE: dict[str, Scene] = {}


def shipped() -> Scene:
    if "scene" not in _CACHE:
        with importlib.resources.as_file(SHIPPED) as path:
            _CACHE["scene"] = load_gltf(path)
    return _CACHE["scene"]


def _material_rows(scene: Scene) -> dict[str, int]:
    return {name: k for k, name in enumerate(scene.info.material_names)}


def test_shipped_file_is_small_and_loads_without_warnings() -> None:
    assert SHIPPED.is_file()
    assert len(SHIPPED.read_bytes()) < MAX_BYTES
    s = shipped()
    assert s.info.unsupported_extensions == () and s.info.ignored == ()
    assert set(s.info.extensions_used) == {
        "KHR_lights_punctual",
        "KHR_materials_clearcoat",
        "KHR_materials_emissive_strength",
        "KHR_materials_sheen",
    }
    assert s.triangles.shape[0] == demo_scene.triangle_count()


def test_materials() -> None:
    s = shipped()
    # The ground, one material per sphere, and the loader's default material last.
    names = (demo_scene.GROUND, *(sp.name for sp in demo_scene.SPHERES), "(default)")
    assert s.info.material_names == names
    rows, m = _material_rows(s), s.materials
    for sphere in demo_scene.SPHERES:
        pbr = sphere.material["pbrMetallicRoughness"]
        k = rows[sphere.name]
        np.testing.assert_allclose(m.base_color_factor[k], pbr["baseColorFactor"])
        np.testing.assert_allclose(m.metallic_factor[k], pbr["metallicFactor"])
        np.testing.assert_allclose(m.roughness_factor[k], pbr["roughnessFactor"])
    roughness = np.asarray(m.roughness_factor)
    metallic = np.asarray(m.metallic_factor)
    sphere_rows = [rows[sp.name] for sp in demo_scene.SPHERES]
    # The metallic-roughness model is spanned: metals and dielectrics, each from
    # near-mirror to fully rough.
    for value in (0.0, 1.0):
        sweep = roughness[sphere_rows][metallic[sphere_rows] == value]
        assert sweep.min() <= 0.05 and sweep.max() == 1.0
    cc = rows["clearcoat_paint"]
    np.testing.assert_allclose(m.clearcoat_factor[cc], 1.0)
    np.testing.assert_allclose(m.clearcoat_roughness_factor[cc], 0.05)
    assert np.count_nonzero(np.asarray(m.clearcoat_factor)) == 1
    assert np.count_nonzero(np.asarray(m.sheen_color_factor).max(-1)) == 1
    assert float(m.sheen_color_factor[rows["sheen_velvet"]].max()) > 0.0
    emissive = np.asarray(m.emissive_factor).max(-1)
    assert np.flatnonzero(emissive).tolist() == [rows["emissive_lamp"]]
    assert emissive[rows["emissive_lamp"]] > 1.0  # KHR_materials_emissive_strength


def test_ground_textures() -> None:
    s = shipped()
    ground = _material_rows(s)[demo_scene.GROUND]
    slots = list(TEXTURE_SLOTS)
    used = {
        slot: int(s.materials.texture[ground, slots.index(slot)])
        for slot in ("base_color", "metallic_roughness", "normal", "occlusion")
    }
    assert used == {
        "base_color": 0,
        "metallic_roughness": 2,
        "normal": 1,
        "occlusion": 2,
    }
    # Three images, one chain each (metallic-roughness and occlusion share one).
    assert len(s.images) == 3
    size = demo_scene._TEXTURE_SIZE
    assert all(chain.level(0).shape == (size, size, 4) for chain in s.images)
    # The normal map decodes to unit tangent-space normals facing +Z.
    (normal,) = s.info.slot_lookups("normal")
    n = np.asarray(s.images[normal.chain].level(0))[..., :3] * 2.0 - 1.0
    # 8-bit quantisation of each component: half a code step, 1/255.
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=3 / 255)
    assert n[..., 2].min() > 0.8
    # Tangents were generated (TANGENT is not stored): +x, handedness +1, the
    # frame the normal map was made for (u along +x, v along +z).
    tris = np.asarray(s.triangles)[np.asarray(s.triangle_material) == ground]
    np.testing.assert_allclose(
        np.asarray(s.tangents)[tris.reshape(-1)], [[1.0, 0.0, 0.0, 1.0]] * tris.size
    )


def test_lights_and_camera() -> None:
    s = shipped()
    lights = s.lights
    assert [LIGHT_TYPES[k] for k in lights.kind.tolist()] == ["directional", "spot"]
    np.testing.assert_allclose(
        lights.intensity, [demo_scene.SUN_ILLUMINANCE, demo_scene.SPOT_INTENSITY]
    )
    sun, spot = np.asarray(lights.direction)
    # The sun shines downwards and obliquely (40 degrees above the horizon),
    # so that shadows are visible and stretched.
    np.testing.assert_allclose(-sun[1], math.sin(math.radians(40.0)), rtol=1e-6)
    # The spot light's -Z axis aims at its target.
    to_target = np.subtract(demo_scene._SPOT_TARGET, demo_scene._SPOT_POSITION)
    np.testing.assert_allclose(spot, to_target / np.linalg.norm(to_target), atol=1e-6)
    np.testing.assert_allclose(lights.position[1], demo_scene._SPOT_POSITION)
    assert 0.0 < float(lights.inner_cone_angle[1]) < float(lights.outer_cone_angle[1])
    assert math.isfinite(float(lights.range[1])) and math.isinf(float(lights.range[0]))
    assert s.cameras.perspective.tolist() == [True]
    # Every sphere is inside the camera's view volume, top and bottom included:
    # nothing is clipped.
    clip_from_world = np.asarray(s.cameras.projection[0] @ s.cameras.view[0])
    for sphere in demo_scene.SPHERES:
        for dy in (-sphere.radius, sphere.radius):
            p = np.array([*sphere.centre, 1.0]) + np.array([0.0, dy, 0.0, 0.0])
            q = clip_from_world @ p
            assert q[3] > 0 and np.all(np.abs(q[:3] / q[3]) < 1.0), sphere.name


def _sphere_vertices(scene: Scene, name: str) -> np.ndarray:
    k = _material_rows(scene)[name]
    tris = np.asarray(scene.triangles)[np.asarray(scene.triangle_material) == k]
    return np.asarray(scene.positions)[np.unique(tris)]


def test_spheres_have_their_radius_and_rest_on_the_ground() -> None:
    s = shipped()
    per_sphere = 10 * 4**demo_scene.DEFAULT_SUBDIVISIONS + 2  # icosphere vertices
    for sphere in demo_scene.SPHERES:
        p = _sphere_vertices(s, sphere.name)
        assert len(p) == per_sphere
        np.testing.assert_allclose(
            np.linalg.norm(p - np.asarray(sphere.centre), axis=-1),
            sphere.radius,
            atol=RADIUS_ATOL,
        )
        assert abs(float(p[:, 1].min())) <= GROUND_ATOL, sphere.name
    # The ground is the square at y = 0.
    ground = _sphere_vertices(s, demo_scene.GROUND)
    half = demo_scene._GROUND_SIZE / 2
    np.testing.assert_array_equal(ground[:, 1], 0.0)
    np.testing.assert_array_equal(np.abs(ground[:, [0, 2]]), half)


def test_regenerating_gives_the_shipped_scene(tmp_path: Path) -> None:
    out = tmp_path / "demo_scene.glb"
    assert demo_scene.main(["--output", str(out)]) == 0
    fresh, s = load_gltf(out), shipped()
    for field in ("positions", "normals", "tangents", "texcoords", "triangles"):
        np.testing.assert_array_equal(getattr(fresh, field), getattr(s, field))
    np.testing.assert_array_equal(fresh.triangle_material, s.triangle_material)
    assert fresh.info.material_names == s.info.material_names
    for a, b in zip(
        (fresh.materials, fresh.lights, fresh.cameras),
        (s.materials, s.lights, s.cameras),
        strict=True,
    ):
        for name in a.__dataclass_fields__:
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    for a, b in zip(fresh.images, s.images, strict=True):
        np.testing.assert_array_equal(a.level(0), b.level(0))


def _glb_triangles(path: Path) -> int:
    doc = pygltflib.GLTF2.load(str(path))
    assert doc is not None
    count = 0
    for node in doc.nodes:
        if node.mesh is None:
            continue
        for prim in doc.meshes[node.mesh].primitives:
            count += doc.accessors[prim.indices].count // 3
    return count


@pytest.mark.parametrize("subdivisions", [1, 2])
def test_subdivisions_scale_the_triangle_count(
    tmp_path: Path, subdivisions: int
) -> None:
    out = tmp_path / f"demo_scene_{subdivisions}.glb"
    demo_scene.main(["--output", str(out), "--subdivisions", str(subdivisions)])
    expected = len(demo_scene.SPHERES) * 20 * 4**subdivisions + 2
    assert demo_scene.triangle_count(subdivisions=subdivisions) == expected
    assert _glb_triangles(out) == expected
    # Each subdivision multiplies the spheres' triangles by 4.
    shipped_count = demo_scene.triangle_count()
    factor = 4 ** (demo_scene.DEFAULT_SUBDIVISIONS - subdivisions)
    assert shipped_count - 2 == factor * (expected - 2)


def test_subdivisions_below_one_are_rejected() -> None:
    with pytest.raises(ValueError, match="subdivisions"):
        demo_scene.build_demo_scene(subdivisions=0)
