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
# # 02 · Tone mapping, display, and fitting curves
#
# The display end of the pipeline: linear HDR radiance is multiplied by an exposure,
# mapped by a tone curve of `jaxpbr.tonemap` to linear display-referred RGB, encoded
# with the sRGB transfer function and quantised (`jaxpbr.tonemap.display`). Then two
# uses of `jaxpbr.fit`: fitting tone curves (the rational ACES form to Hill's
# RRT+ODT fit, Hable's filmic curve to AgX) and fitting roughness remaps (Blinn-Phong
# exponent to Beckmann, Beckmann to GGX, separable to height-correlated Smith).
#
# Under the test suite (`JAXPBR_SMALL=1`) the HDR image is the package's small one
# and the sample counts are small.

# %%
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from jaxpbr import color, demo, exposure, fit, io, tonemap

SMALL = os.environ.get("JAXPBR_SMALL") == "1"
NUM_LEVELS = 401 if SMALL else 2001  # grey levels of the curve plots and fits
NUM_ALPHAS = 12 if SMALL else 40  # roughness values of the remap fits

plt.rcParams.update(
    {"figure.dpi": 100, "axes.grid": True, "grid.alpha": 0.3, "legend.fontsize": 8}
)
START = time.perf_counter()
NAMES = list(tonemap.TONEMAPPERS)
print(f"jax {jax.__version__}; SMALL = {SMALL}; curves: {NAMES}")

# %% [markdown]
# ## The curves side by side
#
# Each curve on the grey axis, from scene-referred input (after exposure) to the
# sRGB-encoded display value, on a log axis in stops around middle grey 0.18. Curves
# that reach 1 clip there; AgX, Reinhard and PBR Neutral approach it smoothly.

# %%
x = np.geomspace(2.0**-10 * 0.18, 2.0**7 * 0.18, NUM_LEVELS)
grey = jnp.asarray(np.repeat(x[:, None], 3, axis=1), jnp.float32)
fig, axes = plt.subplots(1, 2, figsize=(12, 4))
for name in NAMES:
    y = np.asarray(color.srgb_encode(tonemap.tonemap(grey, method=name)))[:, 0]
    axes[0].plot(np.log2(x / 0.18), y, label=name)
    axes[1].plot(x, y, label=name)
axes[0].set(xlabel="stops from 0.18", ylabel="sRGB-encoded display value")
axes[1].set(xlabel="scene value (linear)", xlim=(0, 4), ylabel="sRGB-encoded")
axes[0].legend(ncol=2)
plt.show()

# %% [markdown]
# AgX as ported here (Filament's and three.js's form) against Blender's own AgX view
# transform, which maps scene grey 0.18 to display code 0.461: the port differs, as
# `tests/test_tonemap.py::test_agx_middle_grey_against_blender` documents.

# %%
for name in ("agx", "agx_punchy", "agx_golden"):
    code = float(color.srgb_encode(tonemap.tonemap(jnp.full(3, 0.18), method=name))[0])
    print(f"{name:>11}: 0.18 -> display {code:.4f} (Blender's AgX: 0.461)")

# %% [markdown]
# ## A real HDR image through each curve
#
# An environment map from the shared data folder, `$JAXPBR_SHARED_DATA` or else
# `../shared/data` beside the repository (Poly Haven, CC0; see its PROVENANCE.md),
# read with `jaxpbr.io.read_image` as linear float32, exposed automatically from
# its log-average luminance (Reinhard et al. 2002, key 0.18) and shown through each
# curve with `tonemap.display`. Under the test suite, or without the shared data
# (as in a fresh clone), the package's 256 x 128 reduction of the same map
# (`jaxpbr/data`) stands in.

# %%
shared = Path(
    os.environ.get("JAXPBR_SHARED_DATA")
    or Path.cwd().resolve().parents[1] / "shared" / "data"
)
hdr_path = shared / "hdri_polyhaven_1k_threejs" / "venice_sunset_1k.hdr"
if SMALL or not hdr_path.exists():
    hdr_path = Path(str(demo.ENVIRONMENT))
hdr = jnp.asarray(io.read_image(hdr_path, channels=3))
k = exposure.auto_exposure(hdr)
print(
    f"{hdr_path.name}: {hdr.shape}, max {float(hdr.max()):.1f}, "
    f"auto exposure {float(k):.3f}"
)

fig, axes = plt.subplots(4, 3, figsize=(13, 9))
for ax, name in zip(axes.flat, ["linear clip", *NAMES], strict=False):
    if name == "linear clip":
        image = np.asarray(
            jnp.round(color.srgb_encode(jnp.clip(k * hdr, 0.0, 1.0)) * 255)
        ).astype(np.uint8)
    else:
        image = np.asarray(tonemap.display(hdr, exposure=k, method=name))
    ax.imshow(image)
    ax.set_title(name, fontsize=9)
for ax in axes.flat:
    ax.axis("off")
plt.tight_layout()
plt.show()

# %% [markdown]
# Quantising a dark, smooth gradient to 8 bits bands; triangular dither of one
# code value (`display_dithered`) trades the bands for fine noise, with the same mean.

# %%
ramp = jnp.broadcast_to(jnp.linspace(0.002, 0.02, 512)[None, :, None], (48, 512, 3))
plain = tonemap.display(ramp, method="agx")
dithered = tonemap.display_dithered(jax.random.key(0), ramp, method="agx")
fig, axes = plt.subplots(2, 1, figsize=(10, 2.6))
for ax, image, title in zip(
    axes, (plain, dithered), ("rounded", "dithered"), strict=True
):
    ax.imshow(np.asarray(image) * 8)  # x8 so that single codes are visible
    ax.set_title(f"{title} (codes x8)", fontsize=9)
    ax.axis("off")
plt.show()

# %% [markdown]
# ## Fitting tone curves
#
# `fit.fit_tone_curve` fits a curve's parameters to target samples on the grey
# axis by Levenberg-Marquardt, with every parameter kept positive by an `exp`
# reparameterisation. First Narkowicz's rational form
# `x (a x + b) / (x (c x + d) + e)` to Hill's ACES fit (RRT + sRGB ODT with its
# input and output matrices, `aces_hill2016`) over `[0, 16]`. Narkowicz published
# 0.0138 as his fit's largest error.

# %%
levels = jnp.linspace(0.0, 16.0, NUM_LEVELS)
grey_levels = jnp.stack([levels] * 3, axis=-1)
hill = tonemap.aces_hill2016(grey_levels)
rational = fit.fit_tone_curve(
    "aces_narkowicz2016", tonemap.default_params("aces_narkowicz2016"), levels, hill
)
fitted = tonemap.aces_narkowicz2016(grey_levels, **rational.params)
published = tonemap.aces_narkowicz2016(0.6 * grey_levels)  # his 0.6 pre-exposure
err_fit = float(jnp.max(jnp.abs(fitted - hill)))
err_published = float(jnp.max(jnp.abs(published - hill)))
print({k: round(float(v), 4) for k, v in rational.params.items()})
print(
    f"max |error| on [0, 16]: fitted {err_fit:.2e}, published (x 0.6) "
    f"{err_published:.2e}; converged {bool(rational.converged)} in "
    f"{int(rational.iterations)} iterations"
)
fig, axes = plt.subplots(1, 2, figsize=(12, 3.5))
axes[0].plot(levels, hill[:, 0], "k", label="Hill 2016 (target)")
axes[0].plot(levels, fitted[:, 0], "--", label="rational, fitted")
axes[0].plot(levels, published[:, 0], ":", label="Narkowicz 2016, 0.6 x")
axes[0].set(xlabel="scene value", ylabel="linear display value")
axes[0].legend()
axes[1].plot(levels, (fitted - hill)[:, 0], label="fitted")
axes[1].plot(levels, (published - hill)[:, 0], label="published")
axes[1].set(xlabel="scene value", ylabel="error")
axes[1].legend()
plt.show()

# %% [markdown]
# Hable's Uncharted 2 curve (six curve parameters, white point, exposure bias) fitted
# to the AgX base curve on the grey axis: a report of how close a filmic rational
# curve gets to AgX's sigmoid, not a published target.

# %%
agx = tonemap.agx(grey_levels)
hable = fit.fit_tone_curve("hable", tonemap.default_params("hable"), levels, agx)
hable_fitted = tonemap.hable(grey_levels, **hable.params)
hable_published = tonemap.hable(grey_levels)
print({k: round(float(v), 4) for k, v in hable.params.items()})
print(
    f"max |error|: fitted {float(jnp.max(jnp.abs(hable_fitted - agx))):.4f}, "
    f"published constants {float(jnp.max(jnp.abs(hable_published - agx))):.4f}"
)
plt.figure(figsize=(6, 3.5))
plt.plot(levels, agx[:, 0], "k", label="AgX (target)")
plt.plot(levels, hable_fitted[:, 0], "--", label="Hable, fitted")
plt.plot(levels, hable_published[:, 0], ":", label="Hable, published")
plt.xscale("symlog", linthresh=0.1)
plt.xlabel("scene value")
plt.ylabel("linear display value")
plt.legend()
plt.show()

# %% [markdown]
# ## Fitting roughness remaps
#
# `fit.fit_blinn_phong_to_beckmann` finds, for each Beckmann roughness, the
# Blinn-Phong exponent whose NDF is closest in the projected solid angle of the
# half vector (where both NDFs integrate to 1). Walter et al. 2007 give
# `n = 2 / alpha^2 - 2`, which equates the two peaks: the fit agrees within 1 %
# up to alpha = 0.15 and departs above, where the small-angle expansion behind the
# relation fails.

# %%
alphas = jnp.geomspace(0.02, 0.8, NUM_ALPHAS)
phong = fit.fit_blinn_phong_to_beckmann(alphas)
walter = 2.0 / alphas**2 - 2.0
departure = phong.params["exponent"] / walter - 1.0
beckmann = fit.fit_beckmann_to_ggx(alphas)
separable = fit.fit_separable_to_correlated(alphas)
fig, axes = plt.subplots(1, 3, figsize=(14, 3.5))
axes[0].semilogx(alphas, 100 * departure, "o-")
axes[0].axvline(0.15, color="k", lw=0.5)
axes[0].axhline(1.0, color="k", lw=0.5, ls=":")
axes[0].set(
    xlabel="Beckmann alpha", ylabel="fit / Walter - 1 (%)", title="Blinn-Phong exponent"
)
axes[1].plot(alphas, beckmann.params["alpha"], "o-", label="fitted")
axes[1].plot(alphas, alphas, "k:", label="identity")
axes[1].set(xlabel="GGX alpha", ylabel="Beckmann alpha", title="Beckmann to GGX")
axes[1].legend()
axes[2].plot(alphas, separable.params["alpha"], "o-", label="fitted")
axes[2].plot(alphas, alphas, "k:", label="identity")
axes[2].set(
    xlabel="correlated alpha",
    ylabel="separable alpha",
    title="separable to height-correlated Smith",
)
axes[2].legend()
plt.tight_layout()
plt.show()
small = np.asarray(alphas) <= 0.15
print(
    f"largest departure for alpha <= 0.15: {100 * float(jnp.max(jnp.abs(departure[small]))):.2f} %"
)
print(
    f"all converged: {bool(jnp.all(phong.converged & beckmann.converged & separable.converged))}"
)
print(f"total {time.perf_counter() - START:.1f} s")
