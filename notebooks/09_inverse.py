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
# # 09 · Inverse rendering: materials from a render, a pose from silhouettes
#
# Every stage of `jaxpbr.render.deferred.render_scene` is differentiable, so the
# parameters of a render can be recovered from its image by minimising a loss
# between a render and the target. `jaxpbr.inverse` holds the pieces:
# `image_loss` (the mean squared difference in linear, log or display space),
# `silhouette` (a mesh's antialiased coverage, whose gradient moves its
# outline), `transform_scene` (an object posed by a model matrix) and
# `fit_render`, which runs L-BFGS (`jaxpbr.fit.minimize_with_history`) over a
# parameter pytree of a user's render function and returns the fit and its loss
# after every iteration.
#
# Two recoveries, each from a synthetic target rendered with known parameters
# (noise-free, float32), so that the recovered values can be compared with the
# truth:
#
# 1. the base colour, metallic and perceptual roughness factors of five spheres
#    of the package's demo scene, lit by the bundled Venice Sunset environment,
#    starting from 0.5 everywhere;
# 2. the rotation and translation of an asymmetric mesh (an "egg") from its
#    silhouettes in three views, starting from the identity.
#
# Each fit compiles its render once (tens of seconds here, most of the
# notebook's time); the iterations themselves take milliseconds to a fraction of
# a second. Under the test suite (`JAXPBR_SMALL=1`) images and the prefiltered
# environment are small and the material fit is capped at fewer iterations.

# %%
import dataclasses
import math
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from jaxpbr import cli, demo, envmap, gltf, inverse, raster, tonemap
from jaxpbr.render import deferred
from jaxpbr.render.gbuffer import rasterize_scene

SMALL = os.environ.get("JAXPBR_SMALL") == "1"
RES = (32, 48) if SMALL else (150, 200)  # (height, width) of the material renders
SIL_RES = (32, 32) if SMALL else (128, 128)  # silhouettes
MAX_TEXTURE = 128 if SMALL else 1024
# Prefiltered cube face, GGX samples per texel and DFG table size.
PREFILTER = {"prefilter_size": 16, "num_samples": 16, "dfg_size": 32} if SMALL else {}
# A multiple of the fit's report_every (25): the last chunk runs to its end.
MATERIAL_ITERATIONS = 50 if SMALL else 500
plt.rcParams.update({"figure.dpi": 100})
print(f"jax {jax.__version__}; SMALL = {SMALL}")
START = time.perf_counter()


def show(radiance):
    """Linear HDR radiance to a displayable sRGB array in [0, 1]."""
    return np.asarray(tonemap.display(radiance, method="agx")) / 255


def no_ticks(ax):
    ax.set_xticks([])
    ax.set_yticks([])


# %% [markdown]
# ## 1. Material recovery
#
# The demo scene's spheres each have their own material (an entry of the
# `scene.materials` arrays). The unknowns are the base colour (RGB), metallic
# and perceptual roughness factors of five of them (gold, copper, red plastic,
# clear-coated paint and the mid-roughness dielectric): 25 numbers. The light
# is image-based only (the scene's sun and spot light are left out: on this
# 2-core machine they add about 7 s to every compile of the render and its
# gradient, and a fit compiles several). The camera, geometry and environment
# are known, so the scene is rasterised once, outside the fit, and the render
# reuses that visibility buffer (`render_scene(visibility=...)`): each
# iteration only rebuilds the G-buffer's materials and shades.
#
# **Loss space.** The setting sun of the environment, reflected by the metal
# and glossy spheres, makes highlights far brighter than the diffuse pixels
# that pin a base colour; in linear space their squared error dominates the
# loss (`docs/inverse.md`). The loss here is `space="log"`, the squared
# difference of `log(1 + radiance)`, which weighs relative errors alike over
# many stops. (We did not compare the spaces on this scene; the tests show the
# texel-map fit needing it.) The factors are kept in
# [0, 1] by `constraints="unit_interval"` (a sigmoid reparameterisation in
# `jaxpbr.fit`).

# %%
t0 = time.perf_counter()
scene = gltf.load_gltf(Path(str(cli.DEMO_SCENE)), max_texture_size=MAX_TEXTURE)
view, projection = deferred.scene_camera(scene, aspect=RES[1] / RES[0])
environment = deferred.prepare_environment(
    envmap.load_environment(Path(str(demo.ENVIRONMENT))), **PREFILTER
)
clip = raster.transform_points(projection @ view, scene.positions)
visibility = rasterize_scene(clip, scene, resolution=RES)

names = scene.info.material_names
FIT = ["gold", "copper", "red_plastic", "clearcoat_paint", "dielectric_r0.50"]
fit_index = jnp.array([names.index(n) for n in FIT])
triangle_id = np.asarray(visibility.triangle_id)
pixel_material = np.where(
    triangle_id >= 0,
    np.asarray(scene.triangle_material)[np.maximum(triangle_id, 0)],
    -1,
)
for n in FIT:
    print(f"{n}: {(pixel_material == names.index(n)).sum()} pixels")
print(f"scene, environment and visibility: {time.perf_counter() - t0:.1f} s")


def render_materials(p, scene, view, projection, lights, environment, visibility):
    """The demo scene with the fitted spheres' factors taken from ``p``."""
    m = scene.materials
    m = dataclasses.replace(
        m,
        base_color_factor=m.base_color_factor.at[fit_index, :3].set(p["base_color"]),
        metallic_factor=m.metallic_factor.at[fit_index].set(p["metallic"]),
        roughness_factor=m.roughness_factor.at[fit_index].set(p["roughness"]),
    )
    return deferred.render_scene(
        dataclasses.replace(scene, materials=m),
        view,
        projection,
        resolution=RES,
        lights=lights,
        environment=environment,
        visibility=visibility,
    ).radiance


data = (scene, view, projection, None, environment, visibility)
truth = {
    "base_color": scene.materials.base_color_factor[fit_index, :3],
    "metallic": scene.materials.metallic_factor[fit_index],
    "roughness": scene.materials.roughness_factor[fit_index],
}
start = {k: jnp.full_like(v, 0.5) for k, v in truth.items()}
render_jit = jax.jit(render_materials)
target = render_jit(truth, *data)

t0 = time.perf_counter()
result, history = inverse.fit_render(
    render_materials,
    start,
    target,
    *data,
    space="log",
    constraints="unit_interval",
    max_iterations=MATERIAL_ITERATIONS,
    tolerance=1e-9,
    report_every=25,
)
errors = {k: np.abs(np.asarray(result.params[k] - truth[k])) for k in truth}
print(
    f"fit: {int(result.iterations)} iterations, converged = "
    f"{bool(result.converged)}, loss {history.loss[0]:.2e} -> {float(result.loss):.2e}"
    f", {time.perf_counter() - t0:.1f} s (compilation included)"
)
for k, e in errors.items():
    print(f"largest error in {k}: {e.max():.1e}")

# %% [markdown]
# Target, start and recovered renders (AgX, exposure 1), the absolute
# difference of the recovered render from the target (same tone mapping, scaled
# up 10x), and the loss curve.

# %%
images = {
    "target": target,
    "start (all 0.5)": render_jit(start, *data),
    "recovered": render_jit(result.params, *data),
}
fig, axes = plt.subplots(1, 4, figsize=(13, 2.6))
for ax, (title, image) in zip(axes, images.items(), strict=False):
    ax.imshow(show(image), interpolation="nearest")
    ax.set_title(title, fontsize=9)
    no_ticks(ax)
difference = np.abs(show(images["recovered"]) - show(target))
axes[3].imshow(np.clip(10 * difference, 0, 1), interpolation="nearest")
axes[3].set_title(f"|recovered - target| x 10 (max {difference.max():.1e})", fontsize=9)
no_ticks(axes[3])
fig.tight_layout()
plt.show()

fig, ax = plt.subplots(figsize=(5, 3))
ax.semilogy(history.loss)
ax.set_xlabel("L-BFGS iteration")
ax.set_ylabel("log-space loss")
ax.set_title("material fit", fontsize=9)
ax.grid(True, which="both", alpha=0.3)
fig.tight_layout()
plt.show()

# %% [markdown]
# True (bars) and recovered (dots) factors per sphere, and the same as a table.

# %%
labels = ["R", "G", "B", "metallic", "roughness"]


def columns(p):
    return np.concatenate(
        [
            np.asarray(p["base_color"]),
            np.asarray(p["metallic"])[:, None],
            np.asarray(p["roughness"])[:, None],
        ],
        axis=1,
    )


true_table, fitted_table = columns(truth), columns(result.params)
fig, axes = plt.subplots(1, len(FIT), figsize=(13, 2.6), sharey=True)
x = np.arange(len(labels))
for ax, n, t, f in zip(axes, FIT, true_table, fitted_table, strict=True):
    ax.bar(x, t, color="0.75", label="true")
    ax.plot(x, f, "o", color="C3", label="recovered")
    ax.set_xticks(x)
    ax.set_xticklabels(labels, rotation=60, fontsize=8)
    ax.set_title(n, fontsize=9)
axes[0].set_ylim(0, 1.05)
axes[0].legend(fontsize=7)
fig.tight_layout()
plt.show()

print(f"{'sphere':18s}" + "".join(f"{c:>20s}" for c in labels))
for n, t, f in zip(FIT, true_table, fitted_table, strict=True):
    cells = "".join(f"{a:9.3f} -> {b:7.4f} " for a, b in zip(t, f, strict=True))
    print(f"{n:18s}{cells}")
print(
    f"largest error over all 25 factors: {np.abs(fitted_table - true_table).max():.1e}"
)

# %% [markdown]
# ## 2. Pose recovery from silhouettes
#
# An ellipsoid swollen on one side (no symmetry a pose could hide behind) is
# posed by `raster.rigid_transform(axis_angle, translation)`: a rotation of 17,
# 23 and 11 degrees about x, y and z and a translation of about 0.2 m. Three
# cameras (front, side, top) see its silhouette, `inverse.silhouette`: the
# rasterised coverage passed through `raster.antialias`, so that the image is
# continuous in the vertex positions and its gradient moves the outline. One
# view cannot pin the depth; three pin all six degrees of freedom. The
# antialiasing topology (`raster.antialias_topology`, which triangles share each
# edge) depends only on the mesh, so it is computed once. The loss is linear
# (the silhouettes are in [0, 1]), and the fit starts from the identity pose.

# %%
v, faces = raster.icosphere(subdivisions=2 if SMALL else 3)
vertices = jnp.asarray(v) * jnp.array([[1.0, 0.6, 0.35]])
vertices = vertices * (1.0 + 0.4 * jnp.maximum(vertices[:, :1], 0.0))
triangles = jnp.asarray(faces, jnp.int32)
topology = raster.antialias_topology(triangles)
eyes = jnp.array([[0.0, 0.5, 4.0], [4.0, 1.0, 0.5], [0.5, 4.0, 1.0]])
ups = jnp.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
views = raster.look_at(eyes, jnp.zeros(3), ups)
sil_projection = raster.perspective(math.radians(40.0), 1.0, 0.5, 10.0)
print(f"egg: {vertices.shape[0]} vertices, {triangles.shape[0]} triangles")


def render_silhouettes(p, vertices, triangles, topology, views, projection):
    """Silhouettes, ``(views, h, w, 1)``, of the mesh posed by ``p``."""
    model = raster.rigid_transform(p["rotation"], p["translation"])
    clip = raster.transform_points(projection @ views @ model, vertices)
    s = inverse.silhouette(clip, triangles, resolution=SIL_RES, topology=topology)
    return s[..., None]


pose_data = (vertices, triangles, topology, views, sil_projection)
pose_truth = {
    "rotation": jnp.array([0.3, -0.4, 0.2]),
    "translation": jnp.array([0.1, -0.05, 0.15]),
}
pose_start = {"rotation": jnp.zeros(3), "translation": jnp.zeros(3)}
silhouettes = jax.jit(render_silhouettes)
pose_target = silhouettes(pose_truth, *pose_data)

t0 = time.perf_counter()
pose, pose_history = inverse.fit_render(
    render_silhouettes, pose_start, pose_target, *pose_data, tolerance=1e-5
)
rotation_error = float(
    jnp.max(jnp.abs(pose.params["rotation"] - pose_truth["rotation"]))
)
translation_error = float(
    jnp.max(jnp.abs(pose.params["translation"] - pose_truth["translation"]))
)
# The angle of the rotation taking the recovered orientation to the true one,
# from ||R - I||_F = 2 sqrt(2) sin(angle / 2) (precise at small angles, where
# the trace formula's arccos is not in float32).
r_true = raster.axis_angle_matrix(pose_truth["rotation"])
r_fit = raster.axis_angle_matrix(pose.params["rotation"])
chord = jnp.linalg.norm(r_true.T @ r_fit - jnp.eye(3)) / (2.0 * math.sqrt(2.0))
angle_error = float(2.0 * jnp.arcsin(jnp.clip(chord, 0.0, 1.0)))
print(
    f"fit: {int(pose.iterations)} iterations, converged = {bool(pose.converged)}, "
    f"loss {pose_history.loss[0]:.2e} -> {float(pose.loss):.2e}, "
    f"{time.perf_counter() - t0:.1f} s (compilation included)"
)
print(f"recovered rotation {np.round(np.asarray(pose.params['rotation']), 5)} rad")
print(f"recovered translation {np.round(np.asarray(pose.params['translation']), 5)} m")
print(
    f"largest error: rotation vector {rotation_error:.1e} rad, translation "
    f"{translation_error:.1e} m; angle between true and recovered orientations "
    f"{angle_error:.1e} rad"
)

# %% [markdown]
# Each view's target silhouette in red over the start's (top row) or the
# recovered one's (bottom row) in cyan: overlap is white, target only red, model
# only cyan. Then the loss curve.


# %%
def overlay(model, target):
    """Target in red, model in green and blue."""
    m, t = np.asarray(model[..., 0]), np.asarray(target[..., 0])
    return np.stack([t, m, m], axis=-1)


rows = {
    "start (identity)": silhouettes(pose_start, *pose_data),
    "recovered": silhouettes(pose.params, *pose_data),
}
fig, axes = plt.subplots(2, 3, figsize=(7.5, 5.2))
for row, (title, model) in enumerate(rows.items()):
    for col, view_name in enumerate(["front", "side", "top"]):
        ax = axes[row, col]
        ax.imshow(overlay(model[col], pose_target[col]), interpolation="nearest")
        no_ticks(ax)
        if row == 0:
            ax.set_title(view_name, fontsize=9)
        if col == 0:
            ax.set_ylabel(title, fontsize=9)
fig.tight_layout()
plt.show()

fig, ax = plt.subplots(figsize=(5, 3))
ax.semilogy(pose_history.loss)
ax.set_xlabel("L-BFGS iteration")
ax.set_ylabel("silhouette loss (linear)")
ax.set_title("pose fit", fontsize=9)
ax.grid(True, which="both", alpha=0.3)
fig.tight_layout()
plt.show()
print(f"notebook time: {time.perf_counter() - START:.1f} s")
