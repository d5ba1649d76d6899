# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 07 · Assets: glTF 2.0 scenes, textures and normal maps
#
# `jaxpbr.gltf.load_gltf` reads a `.gltf` or `.glb` file into a `Scene` pytree: one
# world-space triangle soup with a material index per triangle, the materials'
# factors and texture references, the textures as linear RGBA mip chains
# (`jaxpbr.raster.texture.build_mips`, colour textures sRGB-decoded first), lights and
# cameras. `jaxpbr.render.gbuffer.rasterize_scene` rasterises it (culling back
# faces of single-sided materials) and `build_scene_gbuffer` samples the
# textures (`jaxpbr.raster.texture.texture`, trilinear with the interpolated UV
# derivatives, the glTF sampler's wrap modes) into G-buffer channels: base
# colour, metallic, perceptual roughness, occlusion, emissive and the
# normal-mapped shading normal.
#
# The models are the Khronos sample assets in `gltf_sample_assets` of the shared
# data folder, `$JAXPBR_SHARED_DATA` or else `../shared/data` beside the repository
# (credits and licences in its `PROVENANCE.md`). Each is seen from the front
# (looking down -Z) by an orthographic camera framing its bounding box. Without
# them (as in a fresh clone) the notebook shows the package's demo scene
# (`jaxpbr/data/demo_scene.glb`: textured, normal-mapped ground, a clearcoat
# sphere) through its own camera. Under the test suite (`JAXPBR_SMALL=1`) images
# and textures are small.

# %%
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from jaxpbr import cli, color, raster
from jaxpbr.gltf import load_gltf
from jaxpbr.render import deferred
from jaxpbr.render.gbuffer import build_scene_gbuffer, rasterize_scene

SMALL = os.environ.get("JAXPBR_SMALL") == "1"
RES = (64, 64) if SMALL else (384, 384)  # (height, width) of the G-buffers
MAX_TEXTURE = 128 if SMALL else None  # textures box-downsampled to this size
# The shared data folder (the tests read the same variable: tests/_shared_data.py).
SHARED = Path(
    os.environ.get("JAXPBR_SHARED_DATA")
    or Path.cwd().resolve().parents[1] / "shared" / "data"
)
ASSETS = SHARED / "gltf_sample_assets"
NAMES = [
    "OrientationTest",
    "TextureCoordinateTest",
    "TextureSettingsTest",
    "NormalTangentTest",
    "NormalTangentMirrorTest",
    "ClearCoatTest",
    "DamagedHelmet",
    "MetalRoughSpheresNoTextures",
]
if SMALL:  # the test suite checks every asset; the notebook run shows three
    NAMES = ["OrientationTest", "NormalTangentMirrorTest", "DamagedHelmet"]
PATHS = {name: ASSETS / name / f"{name}.glb" for name in NAMES}
PATHS = {name: path for name, path in PATHS.items() if path.is_file()}
if len(PATHS) < len(NAMES):
    print(f"not found in {ASSETS}, skipped: {[n for n in NAMES if n not in PATHS]}")
if not PATHS:
    print("no sample assets: the package's demo scene instead")
    PATHS = {"demo scene": Path(str(cli.DEMO_SCENE))}
print(f"jax {jax.__version__}; SMALL = {SMALL}; assets {list(PATHS)}")
START = time.perf_counter()

# %% [markdown]
# ## 1. Loading, and the camera
#
# The camera is the usual pair of OpenGL matrices: `look_at` from in front of the
# bounding box, `orthographic` sized to it (the demo scene, a ground plane that
# this view would see edge-on, is seen by its own perspective camera,
# `deferred.scene_camera`). The G-buffer pass is jitted; its
# static settings (which textures each material slot samples, with which
# sampler) are static pytree metadata of the scene.

# %%
build = jax.jit(build_scene_gbuffer)


def front_view(scene, margin=1.05):
    lo, hi = np.asarray(scene.positions.min(0)), np.asarray(scene.positions.max(0))
    centre, half = (lo + hi) / 2, (hi - lo) / 2 * margin
    h, w = RES
    s = max(half[0], half[1] * w / h)
    eye = centre + np.array([0.0, 0.0, half[2] + 1.0])
    view = raster.look_at(
        jnp.asarray(eye), jnp.asarray(centre), jnp.array([0.0, 1.0, 0.0])
    )
    proj = raster.orthographic(-s, s, -s * h / w, s * h / w, 0.01, 2 * half[2] + 2.0)
    return proj @ view


def camera(name, scene):
    if name != "demo scene":
        return front_view(scene)
    view, proj = deferred.scene_camera(scene, aspect=RES[1] / RES[0])
    return proj @ view


buffers = {}
for name, path in PATHS.items():
    t0 = time.perf_counter()
    scene = load_gltf(path, max_texture_size=MAX_TEXTURE)
    clip = raster.transform_points(camera(name, scene), scene.positions)
    g = jax.block_until_ready(
        build(rasterize_scene(clip, scene, resolution=RES), scene, clip)
    )
    buffers[name] = (scene, g)
    slots = [slot for slot, _ in scene.info.lookups]
    print(
        f"{name}: {scene.triangles.shape[0]} triangles, "
        f"{len(scene.info.material_names) - 1} materials, {len(scene.images)} textures "
        f"{slots}, extensions {list(scene.info.extensions_used)}; "
        f"{time.perf_counter() - t0:.1f} s"
    )

# %% [markdown]
# ## 2. The G-buffer channels of each asset
#
# Base colour and emissive are linear and shown sRGB-encoded; normals map
# $[-1, 1]^3$ to RGB; metallic, perceptual roughness and occlusion are greys.
# Things to check: OrientationTest's arrows point at their targets;
# TextureCoordinateTest's "Top left" label is at the top left; TextureSettingsTest
# shows green marks only (the single-sided polygon in front is culled, clamp and
# mirror are respected); in both NormalTangent tests the normal-mapped cells (right
# of each pair) look like the real geometry (left); MetalRoughSpheres varies metallic
# along one axis and roughness along the other; the demo scene's ground shows its
# tiles' normal map in the shading normal and the grout in roughness and occlusion.

# %%
CHANNELS = [
    "base colour",
    "shading normal",
    "geometric normal",
    "metallic",
    "perceptual roughness",
    "occlusion",
    "emissive",
]


def panels(g):
    def show(x):
        return np.asarray(jnp.clip(color.srgb_encode(x), 0.0, 1.0))

    def normal(n):
        covered = np.asarray(g.geometry.mask)[..., None]
        return np.where(covered, np.asarray(n) * 0.5 + 0.5, 0.0)

    return [
        show(g.material.base_color),
        normal(g.shading_normal),
        normal(g.geometric_normal),
        np.asarray(g.material.metallic),
        np.asarray(g.material.perceptual_roughness),
        np.asarray(g.occlusion),
        show(g.emissive),
    ]


fig, axes = plt.subplots(
    len(buffers),
    len(CHANNELS),
    figsize=(2.0 * len(CHANNELS), 2.1 * len(buffers)),
    squeeze=False,
)
for row, (name, (_, g)) in enumerate(buffers.items()):
    for col, (title, image) in enumerate(zip(CHANNELS, panels(g), strict=True)):
        ax = axes[row, col]
        ax.imshow(image, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        if row == 0:
            ax.set_title(title, fontsize=9)
        if col == 0:
            ax.set_ylabel(name, fontsize=8)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## 3. Materials, per pixel
#
# The G-buffer's `material` is one `brdf.MetallicRoughnessMaterial` per pixel,
# textured, with the fields of every extension the scene uses (here
# KHR_materials_clearcoat: factor x texture); `material_id` indexes the scene's
# `SceneMaterials`, so any factor can be looked up per pixel too. Here the
# clearcoat of the first asset shown that has a coat (ClearCoatTest, or the demo
# scene's blue sphere), read both ways.

# %%
coated = [
    name
    for name, (scene, _) in buffers.items()
    if np.asarray(scene.materials.clearcoat_factor).max() > 0
]
if coated:
    scene, g = buffers[coated[0]]
    mid = np.asarray(g.material_id)
    coat = np.where(
        mid >= 0, np.asarray(scene.materials.clearcoat_factor)[np.maximum(mid, 0)], 0.0
    )
    assert g.material.clearcoat is not None  # the scene uses the extension
    fig, axes = plt.subplots(1, 3, figsize=(9, 3))
    axes[0].imshow(panels(g)[0])
    axes[0].set_title(f"{coated[0]}: base colour")
    axes[1].imshow(coat, cmap="gray", vmin=0, vmax=1)
    axes[1].set_title("clearcoat factor (material_id)")
    axes[2].imshow(np.asarray(g.material.clearcoat), cmap="gray", vmin=0, vmax=1)
    axes[2].set_title("material.clearcoat (x texture)")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    plt.show()
print(f"notebook time: {time.perf_counter() - START:.1f} s")
