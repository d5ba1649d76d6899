"""jaxpbr.gltf: load_gltf on the Khronos sample assets and on small synthetic files.

Each sample asset is loaded and rendered once per module (a front orthographic view
of its bounding box at RES), and each test asserts something about its G-buffer.
The assets are in the shared data (tests/_shared_data.py): without them those tests
skip, as each checks its own asset's content.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import struct
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _shared_data import gltf_asset, missing_asset_reason

from jaxpbr import raster
from jaxpbr.gltf import SUPPORTED_EXTENSIONS, TEXTURE_SLOTS, load_gltf
from jaxpbr.raster import texture as tex
from jaxpbr.render.gbuffer import build_scene_gbuffer, rasterize_scene

RES = (96, 96)  # every render shares this size (one G-buffer compilation per asset)
# Textures are box-downsampled to at most this size at load: the tests look at
# 96 x 96 pixels, and smaller chains load and compile faster.
MAX_TEXTURE = 256

_build = jax.jit(build_scene_gbuffer)


def front_view(scene: Any, margin: float = 1.05) -> jax.Array:
    """Orthographic view down -Z framing the scene's bounding box (x right, y up)."""
    lo = np.asarray(scene.positions.min(0))
    hi = np.asarray(scene.positions.max(0))
    c, half = (lo + hi) / 2, (hi - lo) / 2 * margin
    h, w = RES
    s = max(half[0], half[1] * w / h)
    view = raster.look_at(
        jnp.asarray(c + np.array([0.0, 0.0, half[2] + 1.0])),
        jnp.asarray(c),
        jnp.array([0.0, 1.0, 0.0]),
    )
    proj = raster.orthographic(-s, s, -s * h / w, s * h / w, 0.01, 2 * half[2] + 2)
    return proj @ view


def render(scene: Any) -> tuple[Any, raster.GBuffer]:
    clip = raster.transform_points(front_view(scene), scene.positions)
    vis = rasterize_scene(clip, scene, resolution=RES)
    return vis, _build(vis, scene, clip)


_CACHE: dict[str, tuple[Any, raster.GBuffer]] = {}


def asset(name: str) -> tuple[Any, raster.GBuffer]:
    """The loaded scene and its front G-buffer, once per module."""
    path = gltf_asset(name)
    if not path.is_file():
        pytest.skip(missing_asset_reason(path))
    if name not in _CACHE:
        scene = load_gltf(path, max_texture_size=MAX_TEXTURE)
        _CACHE[name] = (scene, render(scene)[1])
    return _CACHE[name]


def _material(scene: Any, name: str) -> int:
    return scene.info.material_names.index(name)


# --------------------------------------------------------------------------------------
# Sample assets


@pytest.mark.shared_data
def test_orientation_test_node_transforms() -> None:
    scene, g = asset("OrientationTest")
    base = np.asarray(scene.materials.base_color_factor)
    mid = np.asarray(g.material_id)
    h, w = RES
    # The centre of the front view is the blue arrow of the Z-rotation quaternion
    # test (MatZ1, baseColorFactor (0, 0, 0.8)), on the cube's +Z face.
    z1 = _material(scene, "MatZ1")
    assert mid[h // 2, w // 2] == z1
    np.testing.assert_allclose(
        np.asarray(g.material.base_color)[h // 2, w // 2], [0.0, 0.0, 0.8], atol=1e-6
    )
    np.testing.assert_allclose(
        np.asarray(g.geometric_normal)[h // 2, w // 2], [0.0, 0.0, 1.0], atol=1e-5
    )
    # The arrow leans left (towards its target, top left of the face): with the
    # rotation transposed it would lean right (the README's failure image).
    ys, xs = np.nonzero(mid == z1)
    top, bottom = ys < np.median(ys), ys > np.median(ys)
    assert xs[top].mean() < xs[bottom].mean() - 3
    # Elsewhere the face is BaseMaterial, its colour exactly.
    cube = mid == _material(scene, "BaseMaterial")
    assert cube.sum() > 0.5 * h * w
    np.testing.assert_allclose(
        np.asarray(g.material.base_color)[cube],
        base[0, :3][None].repeat(cube.sum(), 0),
        atol=1e-6,
    )
    assert np.asarray(g.front_facing)[np.asarray(g.geometry.mask)].all()


@pytest.mark.shared_data
def test_texture_coordinate_test_uv_orientation() -> None:
    scene, g = asset("TextureCoordinateTest")
    mid, uv = np.asarray(g.material_id), np.asarray(g.geometry.uv)
    h, w = RES
    quadrants = {
        "TopLeftMat": (slice(0, h // 2), slice(0, w // 2)),
        "TopRightMat": (slice(0, h // 2), slice(w // 2, w)),
        "BottomLeftMat": (slice(h // 2, h), slice(0, w // 2)),
        "BottomRightMat": (slice(h // 2, h), slice(w // 2, w)),
    }
    for name, (rows, cols) in quadrants.items():
        here = mid[rows, cols] == _material(scene, name)
        assert here.sum() > 100, name
        u, v = uv[rows, cols][here].T
        # The accessor TopLeft_TEXCOORD_0 spans [0, 0.4]^2: (0, 0) is the top-left
        # of the image, and v grows downwards on screen as it does in the image.
        top = name.startswith("Top")
        left = name.endswith("LeftMat")
        assert (u.max() < 0.45) == left and (v.max() < 0.45) == top, name
    u_dx = np.asarray(g.geometry.uv_dx)[..., 0]
    v_dy = np.asarray(g.geometry.uv_dy)[..., 1]
    quad = np.isin(mid, [_material(scene, n) for n in quadrants])
    assert (u_dx[quad] > 0).all() and (v_dy[quad] > 0).all()
    # Top-left quad: yellow factor (0.8, 0.8, 0) times a mostly white texture.
    rgb = np.asarray(g.material.base_color)[h // 4, w // 4]
    assert rgb[0] > 0.5 and rgb[1] > 0.5 and rgb[2] < 0.05


def _red(rgb: np.ndarray) -> np.ndarray:
    return (rgb[..., 0] > 0.3) & (rgb[..., 1] < 0.1) & (rgb[..., 2] < 0.1)


def _green(rgb: np.ndarray) -> np.ndarray:
    return (rgb[..., 1] > 0.3) & (rgb[..., 0] < 0.1) & (rgb[..., 2] < 0.1)


@pytest.mark.shared_data
def test_texture_settings_test_wrap_modes_and_double_sided() -> None:
    scene, g = asset("TextureSettingsTest")
    wraps = {lk.wrap for lk in scene.info.slot_lookups("base_color")}
    assert {
        ("repeat", "clamp_to_edge"),
        ("clamp_to_edge", "repeat"),
        ("repeat", "mirrored_repeat"),
        ("mirrored_repeat", "repeat"),
    } <= wraps
    rgb = np.asarray(g.material.base_color)
    # Every failure condition of the model is red; a correct render has none, and
    # green check marks / bars in both the "Test" and "Sample pass" columns.
    assert _red(rgb).sum() == 0
    assert _green(rgb).sum() > 200
    # Back faces: single-sided ones are culled (every single-sided pixel is a
    # front face); the double-sided test polygon is seen from behind, and its
    # normals are flipped towards the viewer (+z).
    raster.transform_points(front_view(scene), scene.positions)
    mid, front = np.asarray(g.material_id), np.asarray(g.front_facing)
    double = np.asarray(scene.materials.double_sided)[np.maximum(mid, 0)] & (mid >= 0)
    assert front[(mid >= 0) & ~double].all()
    back = double & ~front
    assert back.sum() > 20
    assert (np.asarray(g.geometric_normal)[back][:, 2] > 0.99).all()
    assert (np.asarray(g.shading_normal)[back][:, 2] > 0.9).all()


def _normal_map_mismatch(g: raster.GBuffer, shift: int | None = None) -> tuple:
    """Mean |n_mapped - n_geometry| between normal-mapped flat cells and the
    real-geometry cells ``shift`` pixels to their left (best shift if None)."""
    m = np.asarray(g.geometry.mask)
    n, ng = np.asarray(g.shading_normal), np.asarray(g.geometric_normal)
    flat = m & (np.abs(ng[..., 2]) > 0.999)
    best = (np.inf, 0)
    for s in [shift] if shift else range(5, RES[1] // 2):
        both = m[:, :-s] & ~flat[:, :-s] & flat[:, s:]
        if both.sum() > 200:
            err = float(np.abs(n[:, :-s] - n[:, s:])[both].mean())
            best = min(best, (err, s))
    return best


@pytest.mark.shared_data
@pytest.mark.parametrize("name", ["NormalTangentTest", "NormalTangentMirrorTest"])
def test_normal_tangent_tests_match_real_geometry(name: str) -> None:
    scene, g = asset(name)
    err, shift = _normal_map_mismatch(g)
    # The normal-mapped quads reproduce the shading normals of the real geometry
    # next to them (mean component error < 0.15; 0.08-0.10 measured at 96 x 96,
    # mostly from silhouette pixels) ...
    assert err < 0.15
    # ... and a flipped bitangent (the README's "flipped green channel" failure)
    # does not: the mismatch more than triples.
    flipped = dataclasses.replace(
        scene, tangents=scene.tangents * jnp.array([[1.0, 1.0, 1.0, -1.0]])
    )
    bad, _ = _normal_map_mismatch(render(flipped)[1], shift)
    assert bad > 3 * err
    n = np.asarray(g.shading_normal)[np.asarray(g.geometry.mask)]
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, rtol=1e-4)


@pytest.mark.shared_data
def test_generated_tangents_agree_with_supplied_ones() -> None:
    # NormalTangentMirrorTest supplies (MikkTSpace) tangents, mirrored UVs
    # included: ours, generated from the same mesh, agree in handedness
    # everywhere and in direction on nearly every vertex.
    scene, _ = asset("NormalTangentMirrorTest")
    ours = np.asarray(
        jax.jit(tex.generate_tangents)(
            scene.positions, scene.normals, scene.texcoords[0], scene.triangles
        )
    )
    theirs = np.asarray(scene.tangents)
    np.testing.assert_array_equal(ours[:, 3], theirs[:, 3])
    cos = np.sum(ours[:, :3] * theirs[:, :3], -1)
    assert np.mean(cos > 0.99) > 0.95 and np.median(cos) > 0.999


@pytest.mark.shared_data
def test_clearcoat_test_materials() -> None:
    scene, g = asset("ClearCoatTest")
    m = scene.materials
    coated = _material(scene, "Simple_Coated")
    # From the file: KHR_materials_clearcoat clearcoatFactor 1, roughness 0.03.
    assert float(m.clearcoat_factor[coated]) == 1.0
    np.testing.assert_allclose(float(m.clearcoat_roughness_factor[coated]), 0.03)
    assert float(m.clearcoat_factor[_material(scene, "Simple_Base")]) == 0.0
    assert "KHR_materials_clearcoat" in scene.info.extensions_used
    assert scene.info.slot_lookups("clearcoat_normal")
    here = np.asarray(g.material_id) == coated
    assert here.sum() > 50
    # Base colour factor (0.5, 0.02, 0.01), no texture; roughness factor 0.44.
    np.testing.assert_allclose(
        np.asarray(g.material.base_color)[here],
        np.broadcast_to([0.5, 0.02, 0.01], (here.sum(), 3)),
        atol=1e-6,
    )
    np.testing.assert_allclose(
        np.asarray(g.material.perceptual_roughness)[here], 0.44, atol=1e-6
    )


@pytest.mark.shared_data
def test_damaged_helmet_textures() -> None:
    scene, g = asset("DamagedHelmet")
    mask = np.asarray(g.geometry.mask)
    h, w = RES
    assert mask[h // 2, w // 2] and 0.3 < mask.mean() < 0.9
    occ = np.asarray(g.occlusion)[mask]
    assert 0.0 <= occ.min() and occ.max() <= 1.0 and np.mean(occ < 0.9) > 0.05
    emissive = np.asarray(g.emissive)[mask]
    # The emissive texture lights only the visor displays and a few details.
    assert emissive.max() > 0.5 and np.mean(emissive.max(-1) < 0.05) > 0.8
    metallic = np.asarray(g.material.metallic)[mask]
    assert metallic.min() < 0.2 and metallic.max() > 0.8
    # The normal map tilts the shading normal away from the vertex normal.
    n, nv = np.asarray(g.shading_normal)[mask], np.asarray(g.geometry.normal)[mask]
    tilt = np.sum(n * nv, -1)
    # (Slightly at 96 x 96: the trilinear lookup averages the fine detail.)
    assert np.mean(tilt < 0.9999) > 0.5 and tilt.min() < 0.99
    # Base colour at the centre: the sRGB-decoded texel at its uv, bilinear on a
    # level of the (independently decoded) image, within the mip blend.
    lk = scene.info.slot_lookups("base_color")[0]
    chain = scene.images[lk.chain]
    uv = np.asarray(g.geometry.uv)[h // 2, w // 2]
    texel = np.asarray(tex.texture(chain.level(0), uv))
    np.testing.assert_allclose(
        np.asarray(g.material.base_color)[h // 2, w // 2], texel[:3], atol=0.1
    )


@pytest.mark.shared_data
def test_metal_rough_spheres_grid() -> None:
    _scene, g = asset("MetalRoughSpheresNoTextures")
    mid = np.asarray(g.material_id)
    spheres = (mid >= 0) & (mid < 98)
    assert spheres.sum() > 0.2 * RES[0] * RES[1]
    metallic = np.asarray(g.material.metallic)[spheres]
    rough = np.asarray(g.material.perceptual_roughness)[spheres]
    # 7 x 7 factors in steps of 1/6 (PROVENANCE.md), all visible.
    np.testing.assert_allclose(metallic * 6, np.round(metallic * 6), atol=1e-4)
    np.testing.assert_allclose(rough * 6, np.round(rough * 6), atol=1e-4)
    assert set(np.round(metallic * 6).astype(int)) == set(range(7))
    assert set(np.round(rough * 6).astype(int)) == set(range(7))
    # One parameter per grid axis: metallic varies along one image axis only.
    rows, cols = np.nonzero(spheres)
    by_row = np.corrcoef(rows, metallic)[0, 1]
    by_col = np.corrcoef(cols, metallic)[0, 1]
    assert max(abs(by_row), abs(by_col)) > 0.9
    assert min(abs(by_row), abs(by_col)) < 0.1
    # Base colours are the two linear factors of PROVENANCE.md.
    grey = np.array([0.6038, 0.6038, 0.6038])
    gold = np.array([0.6038, 0.4397, 0.0123])
    rgb = np.asarray(g.material.base_color)[spheres]
    d = np.minimum(np.abs(rgb - grey).max(-1), np.abs(rgb - gold).max(-1))
    assert d.max() < 1e-3


# --------------------------------------------------------------------------------------
# Synthetic files


def _triangle_doc(**extra: Any) -> tuple[dict[str, Any], bytes]:
    """A one-triangle glTF document (positions, uvs, colours) and its buffer."""
    p = np.array([[-1, -1, 0], [1, -1, 0], [-1, 1, 0]], np.float32)
    uv = np.array([[0, 1], [1, 1], [0, 0]], np.float32)
    col = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255]], np.uint8)
    col = np.concatenate([col, np.zeros((3, 1), np.uint8)], 1)  # 4-byte aligned
    data = p.tobytes() + uv.tobytes() + col.tobytes()
    doc: dict[str, Any] = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [
            {
                "primitives": [
                    {"attributes": {"POSITION": 0, "TEXCOORD_0": 1, "COLOR_0": 2}}
                ]
            }
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3"},
            {
                "bufferView": 0,
                "byteOffset": 36,
                "componentType": 5126,
                "count": 3,
                "type": "VEC2",
            },
            {
                "bufferView": 1,
                "componentType": 5121,
                "normalized": True,
                "count": 3,
                "type": "VEC3",
                "byteOffset": 0,
            },
        ],
        "bufferViews": [
            {"buffer": 0, "byteLength": 60},
            {"buffer": 0, "byteOffset": 60, "byteLength": 12, "byteStride": 4},
        ],
        "buffers": [{"byteLength": len(data)}],
    }
    doc.update(extra)
    return doc, data


def _write_gltf(tmp_path: Path, doc: dict[str, Any], data: bytes) -> Path:
    doc = json.loads(json.dumps(doc))
    uri = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
    doc["buffers"][0]["uri"] = uri
    path = tmp_path / "asset.gltf"
    path.write_text(json.dumps(doc))
    return path


def _write_glb(tmp_path: Path, doc: dict[str, Any], data: bytes) -> Path:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    data += b"\0" * (-len(data) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    body += struct.pack("<II", len(data), 0x004E4942) + data
    path = tmp_path / "asset.glb"
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    return path


def test_gltf_and_glb_load_the_same(tmp_path: Path) -> None:
    doc, data = _triangle_doc()
    a = load_gltf(_write_gltf(tmp_path, doc, data))
    b = load_gltf(_write_glb(tmp_path, doc, data))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    # Flat normal (no NORMAL), normalised uint8 colours with alpha 1, default
    # material, generated tangent along +u.
    np.testing.assert_allclose(a.normals, np.tile([0.0, 0.0, 1.0], (3, 1)))
    np.testing.assert_allclose(a.colors[0], [1.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(a.tangents[0], [1.0, 0.0, 0.0, 1.0], atol=1e-6)
    assert a.info.material_names == ("(default)",)
    assert a.triangle_material.tolist() == [0]


def test_node_hierarchy_transforms_and_mirroring(tmp_path: Path) -> None:
    doc, data = _triangle_doc()
    q = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]  # 90 deg about z
    doc["nodes"] = [
        {"children": [1], "translation": [0.0, 0.0, -5.0], "rotation": q},
        {"mesh": 0, "matrix": [-1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 2, 0, 0, 1]},
    ]
    s = load_gltf(_write_gltf(tmp_path, doc, data))
    # Child: mirror x then translate x by 2 (column-major matrix); parent: rotate
    # 90 degrees about z then translate z by -5. Vertex (-1, -1, 0) -> (3, -1, 0)
    # -> (1, 3, -5).
    np.testing.assert_allclose(s.positions[0], [1.0, 3.0, -5.0], atol=1e-5)
    # The mirror reverses the winding so the face stays counter-clockwise towards
    # its (flat) normal, and flips the tangent handedness.
    p = np.asarray(s.positions)[np.asarray(s.triangles)[0]]
    n = np.cross(p[1] - p[0], p[2] - p[0])
    np.testing.assert_allclose(n / np.linalg.norm(n), s.normals[0], atol=1e-5)


def test_materials_extensions_lights_cameras(tmp_path: Path) -> None:
    doc, data = _triangle_doc()
    doc["extensionsUsed"] = [
        "KHR_materials_ior",
        "KHR_materials_specular",
        "KHR_materials_sheen",
        "KHR_materials_anisotropy",
        "KHR_materials_emissive_strength",
        "KHR_texture_transform",
        "KHR_lights_punctual",
        "KHR_materials_pbrSpecularGlossiness",
    ]
    doc["materials"] = [
        {
            "alphaMode": "MASK",
            "alphaCutoff": 0.25,
            "doubleSided": True,
            "emissiveFactor": [1.0, 0.5, 0.0],
            "pbrMetallicRoughness": {
                "baseColorFactor": [1, 1, 1, 0.5],
                "metallicFactor": 0.25,
                "baseColorTexture": {
                    "index": 0,
                    "extensions": {
                        "KHR_texture_transform": {"offset": [0.5, 0], "texCoord": 0}
                    },
                },
            },
            "extensions": {
                "KHR_materials_ior": {"ior": 1.33},
                "KHR_materials_specular": {
                    "specularFactor": 0.5,
                    "specularColorFactor": [1, 0.5, 0.25],
                },
                "KHR_materials_sheen": {"sheenColorFactor": [0.1, 0.2, 0.3]},
                "KHR_materials_anisotropy": {
                    "anisotropyStrength": 0.7,
                    "anisotropyRotation": 0.5,
                },
                "KHR_materials_emissive_strength": {"emissiveStrength": 4.0},
            },
        },
        {
            "alphaMode": "BLEND",
            "name": "glass",
            "extensions": {
                "KHR_materials_pbrSpecularGlossiness": {"glossinessFactor": 0.25}
            },
        },
    ]
    doc["meshes"][0]["primitives"][0]["material"] = 0
    image = base64.b64encode(
        _png_bytes(tmp_path, np.full((2, 2, 3), 0.5, np.float32))
    ).decode()
    doc["images"] = [{"uri": "data:image/png;base64," + image}]
    doc["samplers"] = [
        {"wrapS": 33071, "wrapT": 33648, "magFilter": 9728, "minFilter": 9985}
    ]
    doc["textures"] = [{"source": 0, "sampler": 0}]
    doc["cameras"] = [
        {"type": "perspective", "perspective": {"yfov": 1.0, "znear": 0.1}}
    ]
    doc["extensions"] = {
        "KHR_lights_punctual": {
            "lights": [
                {
                    "type": "spot",
                    "color": [1, 0, 0],
                    "intensity": 10.0,
                    "spot": {"outerConeAngle": 0.5},
                }
            ]
        }
    }
    doc["nodes"].append(
        {
            "camera": 0,
            "translation": [0, 0, 3],
            "extensions": {"KHR_lights_punctual": {"light": 0}},
        }
    )
    doc["scenes"][0]["nodes"] = [0, 1]
    s = load_gltf(_write_gltf(tmp_path, doc, data))
    m = s.materials
    assert m.alpha_mode.tolist()[:2] == [1, 2] and s.info.blend_materials == ("glass",)
    np.testing.assert_allclose(m.alpha_cutoff[0], 0.25)
    np.testing.assert_allclose(m.emissive_factor[0], [4.0, 2.0, 0.0])
    # JSON decimals stored as float32: half an ulp, 6e-8 relative; 1e-6 is 8 ulp.
    np.testing.assert_allclose(m.ior[:2], [1.33, 1.5], rtol=1e-6)
    np.testing.assert_allclose(m.specular_color_factor[0], [1, 0.5, 0.25])
    np.testing.assert_allclose(m.sheen_color_factor[0], [0.1, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(m.anisotropy_strength[0], 0.7, rtol=1e-6)
    assert m.specular_glossiness.tolist()[:2] == [False, True]
    np.testing.assert_allclose(m.glossiness_factor[1], 0.25)
    slot = list(TEXTURE_SLOTS).index("base_color")
    np.testing.assert_allclose(m.texture_transform[0, slot, :2, 2], [0.5, 0.0])
    (lk,) = s.info.slot_lookups("base_color")
    assert lk.wrap == ("clamp_to_edge", "mirrored_repeat")
    assert (lk.filter, lk.mag_filter, lk.mip_filter) == ("linear", "nearest", "nearest")
    # The base colour texture is sRGB 128/255 -> linear 0.215861 (IEC 61966-2-1;
    # alpha stays 1).
    np.testing.assert_allclose(
        s.images[0].level(0)[0, 0], [0.215861] * 3 + [1.0], rtol=1e-4
    )
    assert s.lights.kind.tolist() == [2]
    np.testing.assert_allclose(s.lights.position[0], [0, 0, 3])
    np.testing.assert_allclose(s.lights.direction[0], [0, 0, -1])
    np.testing.assert_allclose(s.lights.outer_cone_angle[0], 0.5)
    assert s.cameras.perspective.tolist() == [True]
    np.testing.assert_allclose(s.cameras.view[0][2, 3], -3.0)
    # The camera sees the triangle: G-buffer from the file's own camera, alpha 0.5
    # passes the 0.25 cutoff, base colour = 0.215861 x vertex colour.
    clip = raster.transform_points(
        s.cameras.projection[0] @ s.cameras.view[0], s.positions
    )
    g = _build(rasterize_scene(clip, s, resolution=RES), s, clip)
    inside = np.asarray(g.geometry.mask)
    assert inside.sum() > 10 and np.asarray(g.alpha_mask)[inside].all()
    np.testing.assert_allclose(np.asarray(g.alpha)[inside], 0.5, rtol=1e-6)
    np.testing.assert_allclose(
        np.asarray(g.material.base_color)[inside].sum(-1), 0.215861, rtol=1e-3
    )
    np.testing.assert_allclose(np.asarray(g.emissive)[inside][0], [4.0, 2.0, 0.0])
    np.testing.assert_allclose(np.asarray(g.material.metallic)[inside], 0.25)


def _png_bytes(tmp_path: Path, image: np.ndarray) -> bytes:
    from jaxpbr.io import write_png

    return Path(write_png(tmp_path / "t.png", image)).read_bytes()


def test_quantized_and_sparse_accessors(tmp_path: Path) -> None:
    doc, data = _triangle_doc()
    # KHR_mesh_quantization: int16 normalised positions, and a sparse override
    # of vertex 2.
    q = np.array(
        [[-32767, -32767, 0], [32767, -32767, 0], [-32767, 32767, 0]], np.int16
    )
    q = np.concatenate([q, np.zeros((3, 1), np.int16)], 1)  # 8-byte stride
    extra = q.tobytes() + np.array([2], np.uint16).tobytes() + b"\0\0"
    extra += np.array([0, 16384, 0, 0], np.int16).tobytes()
    start = len(data)
    data = data + extra
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_mesh_quantization"]
    doc["bufferViews"] += [
        {"buffer": 0, "byteOffset": start, "byteLength": 24, "byteStride": 8},
        {"buffer": 0, "byteOffset": start + 24, "byteLength": 4},
        {"buffer": 0, "byteOffset": start + 28, "byteLength": 8},
    ]
    doc["accessors"].append(
        {
            "bufferView": 2,
            "componentType": 5122,
            "normalized": True,
            "count": 3,
            "type": "VEC3",
            "sparse": {
                "count": 1,
                "indices": {"bufferView": 3, "componentType": 5123},
                "values": {"bufferView": 4},
            },
        }
    )
    doc["buffers"][0]["byteLength"] = len(data)
    doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 3
    s = load_gltf(_write_gltf(tmp_path, doc, data))
    # int16 normalised: 16384 / 32767 = 0.500015, half a code step (1 / 65534) from 0.5.
    np.testing.assert_allclose(
        s.positions, [[-1, -1, 0], [1, -1, 0], [0, 0.5, 0]], atol=1e-4
    )


def test_unsupported_extensions_are_reported_by_name(tmp_path: Path) -> None:
    doc, data = _triangle_doc(extensionsUsed=["KHR_materials_volume", "EXT_foo"])
    path = _write_gltf(tmp_path, doc, data)
    with pytest.warns(UserWarning, match="EXT_foo, KHR_materials_volume"):
        s = load_gltf(path)
    assert s.info.unsupported_extensions == ("EXT_foo", "KHR_materials_volume")
    with pytest.raises(ValueError, match="EXT_foo, KHR_materials_volume"):
        load_gltf(path, unsupported="error")
    doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    with pytest.raises(ValueError, match=r"requires.*KHR_draco_mesh_compression"):
        load_gltf(_write_gltf(tmp_path, doc, data))
    assert "KHR_texture_transform" in SUPPORTED_EXTENSIONS


def test_broken_files_raise_clear_errors(tmp_path: Path) -> None:
    doc, data = _triangle_doc()
    glb = _write_glb(tmp_path, doc, data).read_bytes()
    cases = {
        "truncated.glb": (glb[: len(glb) - 10], "truncated or padded GLB"),
        "tiny.glb": (glb[:10], "truncated GLB"),
        "magic.glb": (b"glTX" + glb[4:], "not a GLB file"),
        "json.glb": (glb[:20] + b"]" + glb[21:], "not valid JSON"),
        "bad.gltf": (b'{"asset": ', "not a valid glTF document"),
        "v1.gltf": (json.dumps({"asset": {"version": "1.0"}}).encode(), "not glTF 2"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.raises(ValueError, match=message):
            load_gltf(path)
    bad = json.loads(json.dumps(doc))
    bad["accessors"][0]["count"] = 30
    with pytest.raises(ValueError, match=r"accessors\[0\] reads bytes"):
        load_gltf(_write_gltf(tmp_path, bad, data))
    bad = json.loads(json.dumps(doc))
    bad["meshes"][0]["primitives"][0]["material"] = 3
    with pytest.raises(ValueError, match=r"materials?\W.*3"):
        load_gltf(_write_gltf(tmp_path, bad, data))
    with pytest.raises(ValueError, match=r"expected .gltf or .glb"):
        load_gltf(tmp_path / "asset.obj")
    with pytest.raises(FileNotFoundError):
        load_gltf(tmp_path / "missing.glb")
    with pytest.raises(ValueError, match="unsupported must be"):
        load_gltf(tmp_path / "asset.glb", unsupported="ignore")


@pytest.mark.parametrize(
    ("light", "message"),
    [
        ({"type": "point", "range": 0.0}, r"lights\[0\]: range must be a number > 0"),
        ({"type": "point", "range": -2}, "range must be"),
        ({"type": "point", "intensity": -1.0}, "intensity must be a number >= 0"),
        ({"type": "point", "color": [1, 2, 0]}, r"color must be 3 numbers in \[0, 1\]"),
        ({"type": "point", "color": [1, 1]}, "color must be"),
        ({"type": "area"}, "unknown light type 'area'"),
        (
            {"type": "spot", "spot": {"innerConeAngle": 0.6, "outerConeAngle": 0.5}},
            "0 <= innerConeAngle < outerConeAngle <= pi/2",
        ),
        ({"type": "spot", "spot": {"outerConeAngle": 2.0}}, "outerConeAngle <= pi/2"),
    ],
)
def test_invalid_punctual_lights_are_named(
    tmp_path: Path, light: dict, message: str
) -> None:
    # KHR_lights_punctual's schema: range > 0 when given, intensity >= 0, colour
    # in [0, 1], 0 <= inner < outer <= pi/2; each violation names the light.
    doc, data = _triangle_doc()
    doc["extensionsUsed"] = ["KHR_lights_punctual"]
    doc["extensions"] = {"KHR_lights_punctual": {"lights": [light]}}
    doc["nodes"].append({"extensions": {"KHR_lights_punctual": {"light": 0}}})
    doc["scenes"][0]["nodes"] = [0, 1]
    with pytest.raises(ValueError, match=message):
        load_gltf(_write_gltf(tmp_path, doc, data))
