r"""Image-based lighting: precomputed tables and their reference integrators.

Conventions: the local shading frame has the normal along ``+z`` and the view
direction in the ``xz`` plane, ``v = (sqrt(1 - mu^2), 0, mu)`` with ``mu = n.v``.
Directional albedos are in ``[0, 1]`` for energy-conserving lobes. Tables are
indexed by ``n.v`` and by the *perceptual* roughness (what users set); each texel
is evaluated at ``alpha = perceptual_roughness_to_alpha(perceptual_roughness)``,
the conversion (and minimum roughness) of :func:`jaxpbr.brdf.evaluate`, so a
table lookup and the BRDF always agree on the lobe. The lookups, compensation
terms and shading functions are each one jitted program (compiled once per input
shape and dtype, their string and level-count options static), so an eager call
does not compile each of its operations.

**Directional albedo (MIS).** For a material with BRDF ``f``,

.. math:: E(v) = \int_{H^2} f(v, l)\,(n\cdot l)\,d\omega_l .

:func:`directional_albedo` mixes two techniques: ``p_s``, reflection of ``v``
about a GGX visible normal (density :math:`D_v(h) / (4\,v\cdot h)`), and ``p_d``,
cosine sampling. With a weight ``w`` in ``(0, 1)`` and :math:`q = w p_s + (1 - w)
p_d`, ``N`` points from each technique weighted by the balance heuristic (Veach
1997, multi-sample MIS) give the unbiased estimator

.. math:: \hat E = \frac{1}{N}\sum_{i} \frac{w\,f(l^s_i)\cos_i}{q(l^s_i)} +
   \frac{1}{N}\sum_{i} \frac{(1 - w)\,f(l^d_i)\cos_i}{q(l^d_i)},

because :math:`E_{p_s}[w f \cos / q] + E_{p_d}[(1 - w) f \cos / q] = \int f\cos
(w p_s + (1 - w) p_d) / q = E`. ``w`` is the share of the specular lobe in an
approximate albedo, kept in ``[W_MIN, 1 - W_MIN]``.

**Split-sum DFG table (Karis 2013).** For the GGX lobe ``D V F`` with Schlick's
``F = f0 + (f90 - f0) F_c``, :math:`F_c = (1 - v\cdot h)^5`, the albedo is affine in
``f0`` and ``f90``:

.. math:: E = f_0 \underbrace{\int D V (1 - F_c)(n\cdot l)\,d\omega_l}_{\text{scale}}
   + f_{90} \underbrace{\int D V F_c\,(n\cdot l)\,d\omega_l}_{\text{bias}} .

Visible-normal sampling (:func:`jaxpbr.sampling.sample_ggx_vndf`) draws ``h`` with
density :math:`D_v(h) = G_1(v)\,(v\cdot h)^+ D(h) / (n\cdot v)`, and ``l =
reflect(v, h)`` has density :math:`D_v(h) / (4\,v\cdot h)`. With :math:`V = G_2 /
(4\,n\cdot v\,n\cdot l)` the estimator's weight is

.. math:: \frac{D V (n\cdot l)}{D_v(h) / (4\,v\cdot h)} = \frac{G_2(v, l)}{G_1(v)},

in ``[0, 1]`` and independent of ``D``, which is why VNDF samples converge so much
faster than NDF samples at grazing angles (the NDF estimator's weight
:math:`G_2\,(v\cdot h) / (n\cdot v\,n\cdot h)` is unbounded as ``n.v -> 0``). With
:math:`s(x) = \sqrt{x^2 (1 - \alpha^2) + \alpha^2}` (so that :math:`1 + \Lambda(x) =
(x + s(x)) / (2x)`) the ratio has no ``0/0`` anywhere, ``n.v = 0`` included:

.. math:: \text{correlated: } \frac{G_2}{G_1(v)} = \frac{(n\cdot l)\,(n\cdot v +
   s(n\cdot v))}{(n\cdot l)\,s(n\cdot v) + (n\cdot v)\,s(n\cdot l)},\qquad
   \text{separable: } G_1(l) = \frac{2\,n\cdot l}{n\cdot l + s(n\cdot l)} .

Samples with ``n.l <= 0`` contribute zero. ``scale`` and ``bias`` are the means of
:math:`(1 - F_c)\,G_2/G_1` and :math:`F_c\,G_2/G_1` over ``num_samples`` points of a
low-discrepancy set (Hammersley by default), whose error decreases like
:math:`\log N / N` instead of :math:`N^{-1/2}`.

**Sheen (Charlie) albedo.** The sheen lobe :math:`D_{Charlie} V_{Charlie}` of
:func:`jaxpbr.brdf.sheen_lobe` is broad and peaks at grazing ``l``, where a cosine
density vanishes; it is sampled uniformly on the hemisphere (:math:`p = 1 / (2\pi)`,
as Filament does) and :math:`\hat E = \frac{2\pi}{N} \sum_i D V (n\cdot l_i)`.

**Kulla-Conty multiple scattering (2017).** Single-scattering GGX loses the energy
:math:`1 - E(\mu)` (for ``f0 = 1``) that scatters more than once between
microfacets. The lobe

.. math:: f_{ms}(\mu_o, \mu_i) = \frac{(1 - E(\mu_o))(1 - E(\mu_i))}{\pi\,(1 -
   E_{avg})},\qquad E_{avg} = 2\int_0^1 E(\mu)\,\mu\,d\mu,

is reciprocal and has albedo :math:`\int f_{ms} \mu_i\,d\omega_i = (1 - E(\mu_o))\,
2\int_0^1 (1 - E)\mu\,d\mu / (1 - E_{avg}) = 1 - E(\mu_o)`, so ``f_ss + f_ms``
conserves energy exactly. Here ``E_avg`` is the integral of the *interpolated*
table (piecewise linear in ``mu``, as :func:`lookup_dfg` reads it), computed in
closed form, so the identity holds for the tabulated ``E`` too and the remaining
white-furnace error is the interpolation error of ``E`` alone. For a coloured
Fresnel, each bounce reflects the average Fresnel

.. math:: F_{avg} = 2\int_0^1 F(\mu)\,\mu\,d\mu = f_0 + \frac{f_{90} - f_0}{21}
   \quad\text{(Schlick: } 2\int_0^1 (1 - \mu)^5 \mu\,d\mu = 1/21\text{)},

and summing the geometric series of bounces (a fraction :math:`1 - E_{avg}` of
the energy scatters again each time) gives the tint of ``f_ms``:

.. math:: F_{ms} = \frac{F_{avg}^2\,E_{avg}}{1 - F_{avg}(1 - E_{avg})} .

**Filament's scaling.** Filament approximates the same compensation by scaling the
single-scattering lobe by :math:`1 + f_0\,(1 / E(\mu_o) - 1)` (exact for ``f0 = 1``
in the albedo, not in the shape of the lobe; Filament section 4.7.2).

**Reference integrators.** :func:`albedo_monte_carlo` estimates the albedo of any
lobe with a given point set and sampler; :func:`albedo_quadrature` is a
deterministic product Gauss-Legendre rule over :math:`(\theta_l, \phi_l)` whose
panels are graded geometrically around the mirror direction (widths from
``alpha n.v / 4`` doubling outwards), so it resolves lobes down to the minimum
roughness; in float64 it is the ground truth of the tests.

**Environment lighting: conventions.** The prefiltering, irradiance and split-sum
functions work in the world frame of :mod:`jaxpbr.envmap` (+y up, directions point
towards the environment), on its cube maps (:class:`jaxpbr.envmap.CubeMap`) and
equirectangular maps; radiance is linear RGB in the map's units and irradiance is
radiance times steradians.

**Prefiltered specular radiance (split sum).** Karis's split sum approximates the
specular integral by a product of two integrals,

.. math:: \int L(l)\,f(v, l)\,(n\cdot l)\,d\omega_l \approx \underbrace{\frac{\int
   L(l)\,D(h)\,(n\cdot l)^+\,d\omega_l}{\int D(h)\,(n\cdot l)^+\,d\omega_l}}_{
   \text{prefiltered } \bar L(R)}\ \underbrace{\int f(v, l)\,(n\cdot l)\,
   d\omega_l}_{f_0\,\mathrm{scale} + f_{90}\,\mathrm{bias}},

and tabulates :math:`\bar L` over directions by assuming **n = v = R** (the lobe
is evaluated as if the surface were seen head-on): it is then a function of the
direction alone and one cube map per roughness holds it. The price: at grazing
view the true lobe is stretched along the reflection (and its peak moves away
from the mirror direction, off-specular), which a rotationally symmetric kernel
cannot show, so reflections on rough surfaces seen at grazing angles are too
round and too short; the dominant-direction correction of :func:`shade_ibl`
recovers the peak's position, not the stretch. The kernel weights ``L`` by
:math:`D(h)\,(n\cdot l)^+` (Karis 2013: "weighting by cos theta_l" gives better
results than the unweighted NDF average). With ``h`` drawn from the GGX NDF
(:func:`jaxpbr.sampling.sample_ggx_ndf`, density :math:`D(h)\,(n\cdot h)`) and
``l = reflect(v, h)`` the density of ``l`` is :math:`p(l) = D(h)\,(n\cdot h) /
(4\,l\cdot h) = D(h) / 4` (``n = v`` makes :math:`l\cdot h = n\cdot h`), so

.. math:: \bar L(R) = \frac{E_p[L(l)\,(n\cdot l)^+]}{E_p[(n\cdot l)^+]} \approx
   \frac{\sum_i L(l_i)\,(n\cdot l_i)^+}{\sum_i (n\cdot l_i)^+},

a self-normalised estimator: exact for a constant environment at any sample
count, consistent (bias :math:`O(1/N)`) otherwise. **Filtered importance
sampling** (Krivanek and Colbert 2008) removes the fireflies that small bright
sources cause with few samples: sample ``i`` reads the source's box-filtered mip
chain at the level whose texel covers the sample's share of the sphere,

.. math:: \lambda_i = \max\!\Big(0,\ \tfrac{1}{2}\log_2\frac{\Omega_s}{\Omega_p}
   + b\Big), \qquad \Omega_s = \frac{1}{N\,p(l_i)} = \frac{4}{N\,D(h_i)},
   \qquad \Omega_p = \frac{4\pi}{6\,S^2},

(the half because a mip level halves the texel's edge, a quarter of its solid
angle; :math:`\Omega_p` is the mean texel solid angle of the ``S x S`` source
faces) with the bias ``b = 1`` of the paper (Filament's ``K = 4``). The filter
trades noise for a slight extra blur. All texels of a level share the same
sample set in their local frame (rotated by a Duff et al. frame about ``R``),
hence the same levels :math:`\lambda_i` and weights.

**Roughness <-> mip level.** One mapping, Filament's
``perceptualRoughnessToLod``, is used by the prefilter and by the lookup
(:func:`roughness_to_mip`, :func:`mip_to_roughness`).

**Irradiance.** The diffuse term needs :math:`E(n) = \int L(\omega)\,(n\cdot
\omega)^+\,d\omega`. The exact reference sums over the texels with their exact
solid angles, :math:`E(n) \approx \sum_k L_k\,(n\cdot\omega_k)^+\,\Delta\Omega_k`
(the texel-centre rule on the piecewise-constant map; its only error is the
clamp's kink inside the texels that straddle the horizon of ``n``). Ramamoorthi
and Hanrahan (2001) expand ``L`` in real spherical harmonics and use the
Funk-Hecke theorem: the clamped cosine is zonal, so convolving with it scales
each band ``l`` by :math:`\hat A_l` (:math:`\pi, 2\pi/3, \pi/4, 0, -\pi/24, ...`
for ``l = 0, 1, 2, 3, 4``), which falls fast enough that bands ``l <= 2`` (9
coefficients) capture irradiance to a few per cent,

.. math:: L_{lm} = \sum_k L_k\,Y_{lm}(\omega_k)\,\Delta\Omega_k, \qquad
   E(n) \approx \sum_{l \le 2} \hat A_l \sum_m L_{lm}\,Y_{lm}(n).

The truncation error is the missing band :math:`l = 4` (odd bands above 1 vanish
because the clamped cosine's odd harmonics do), at most :math:`\pi/24` of that
band's amplitude: small for skies, largest (and negative values appear: SH
rings) around a single small bright source.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, DTypeLike, Float, PRNGKeyArray

from jaxpbr import _math, brdf, color, envmap, io, sampling
from jaxpbr._math import dot, safe_normalize
from jaxpbr.brdf._dfg import (
    _FORMAT_VERSION,
    _MIN_ALBEDO,
    _TABLE_DATA,
    _TABLE_META,
    DFG_VISIBILITY,
    DFGTable,
    _e_avg_weights,
    _n_dot_v_nodes,
    _roughness_nodes,
    _unflatten_table,
    _with_channels,
    average_fresnel_schlick,
    energy_compensation_filament,
    kulla_conty_lobe,
    lookup_albedo,
    lookup_dfg,
    lookup_sheen_albedo,
    multiple_scattering_fresnel,
)
from jaxpbr.brdf._model import _dielectric_f0_f90
from jaxpbr.brdf._terms import _MIN_SHEEN_ALPHA, _charlie_lambda

__all__ = [
    "ALBEDO_SAMPLERS",
    "DFG_IMAGE_LAYOUTS",
    "DFG_N_DOT_V_AXES",
    "DFG_SAMPLING",
    "DFG_SEQUENCES",
    "DFG_VISIBILITY",
    "SHIPPED_DFG_SIZE",
    "DFGTable",
    "ReferenceEstimate",
    "SHLighting",
    "albedo_monte_carlo",
    "albedo_quadrature",
    "average_fresnel_schlick",
    "cached_dfg_lut",
    "dfg_lut",
    "dfg_reference",
    "directional_albedo",
    "energy_compensation_filament",
    "export_dfg_image",
    "horizon_occlusion",
    "import_dfg_image",
    "irradiance_cube",
    "irradiance_reference",
    "kulla_conty_lobe",
    "load_dfg",
    "lookup_albedo",
    "lookup_dfg",
    "lookup_sheen_albedo",
    "mip_to_roughness",
    "multiple_scattering_fresnel",
    "prefilter_specular",
    "render_reference",
    "roughness_to_mip",
    "save_dfg",
    "sh_basis",
    "sh_irradiance",
    "sh_project",
    "sh_project_with_lights",
    "shade_ibl",
    "shipped_dfg_table",
    "specular_albedo",
    "specular_dominant_direction",
    "specular_occlusion_lagarde2014",
]

#: Smallest weight of either sampling technique in the albedo estimator. Keeping
#: both above 5 % bounds the estimator's variance when the approximate lobe
#: albedos are off (the weight of a lobe that is sampled too rarely multiplies its
#: variance by at most 1 / W_MIN).
W_MIN = 0.05

# Samples evaluated at once; bounds the memory of the integrator to about
# (batch size) x _CHUNK x 3 floats per intermediate.
_CHUNK = 256

#: Placement of the texels on each axis of ``[0, 1]``: ``"edge"`` puts texel ``i``
#: of ``size`` at ``i / (size - 1)`` (the end points are texels, so nothing is
#: extrapolated); ``"centre"`` at ``(i + 1/2) / size`` (a GPU texture's texel
#: centres, read with clamp-to-edge outside ``[1/(2 size), 1 - 1/(2 size)]``).
DFG_SAMPLING = ("edge", "centre")

#: Parameterisation of the ``n.v`` axis: the table's coordinate ``u`` in ``[0, 1]``
#: is ``sqrt(n.v)`` for ``"sqrt"`` (texel ``u_i`` holds ``n.v = u_i^2``) and ``n.v``
#: itself for ``"linear"`` (Filament's and Unreal's textures). ``E(n.v)`` of a
#: low-roughness lobe has a boundary layer of width ``~alpha`` at grazing angles
#: (module docstring); ``"sqrt"`` puts texels ``h^2`` apart there (``h = 1 / (size
#: - 1)``) and resolves it, which the white furnace needs below ``n.v = 0.05``.
DFG_N_DOT_V_AXES = ("sqrt", "linear")

#: Low-discrepancy point sets a table can be built with (name -> function of
#: ``(num_samples, dtype=...)``).
DFG_SEQUENCES: dict[str, Callable[..., Array]] = {
    "hammersley": sampling.hammersley,
    "sobol": lambda n, dtype: sampling.sobol_2d(n, dtype=dtype),
}

#: Samplers of :func:`albedo_monte_carlo`: ``"vndf"`` (GGX visible normals, needs
#: ``alpha``), ``"cosine"`` and ``"uniform"`` (hemisphere).
ALBEDO_SAMPLERS = ("vndf", "cosine", "uniform")

#: A lobe for the reference integrators: ``lobe(v, l)`` -> BRDF value in 1/sr for
#: local-frame unit vectors ``(*batch, N, 3)``, with optional trailing channels.
Lobe = Callable[
    [Float[Array, "*batch num_samples 3"], Float[Array, "*batch num_samples 3"]],
    Float[Array, "*batch_samples_channels"],
]

# Table rows estimated per step of dfg_lut's loop: 4 rows of 128 texels x 1024
# points x 4 bytes = 2 MiB per intermediate, within the 4 MiB L2 cache of the CI
# machine (1 row is 3x slower, from per-step overhead; 16 rows 15 % slower).
_ROWS_PER_STEP = 4

# Panel levels of albedo_quadrature: the smallest panel is alpha mu / 4 wide
# and each level doubles it; 32 levels span pi / 2 from a width of 4e-10 up.
_QUADRATURE_LEVELS = 32

# Smallest n.v used to size albedo_quadrature's panels. The mirror peak of a
# lobe of width alpha is ~2 alpha n.v wide in l (|v + l| = 2 n.v there, and h
# moves 1 / |v + l| times slower than l); below n.v = 1e-4 the peak carries no
# energy that matters at the accuracy of the tests (it is ~1e-4 sr wide).
_QUADRATURE_MIN_COSINE = 1e-4


# --------------------------------------------------------------------------------
# Directional albedo of a material (MIS)
# --------------------------------------------------------------------------------


def _specular_weight(m: brdf.MetallicRoughnessMaterial, mu: Array) -> Array:
    f0 = 0.04 * (1.0 - m.metallic[..., None]) + m.base_color * m.metallic[..., None]
    spec = jnp.mean(brdf.fresnel_schlick(mu[..., None], f0), axis=-1)
    diff = jnp.mean(m.base_color * (1.0 - m.metallic[..., None]), axis=-1)
    total = spec + diff
    w = jnp.where(total > 0, spec / jnp.where(total > 0, total, 1.0), 0.5)
    return jnp.clip(w, W_MIN, 1.0 - W_MIN)


@functools.partial(
    jax.jit,
    static_argnames=("num_samples", "mixing", "diffuse", "multiple_scattering"),
)
def _albedo(
    m: brdf.MetallicRoughnessMaterial,
    mu: Array,
    dfg_table: DFGTable | None,
    *,
    num_samples: int,
    mixing: str,
    diffuse: str,
    multiple_scattering: str,
) -> Array:
    batch = m.batch_shape
    dtype = m.base_color.dtype
    zero = jnp.zeros(batch, dtype)
    sin = jnp.sqrt(jnp.maximum(1.0 - mu * mu, 0.0))
    v = jnp.stack([sin, zero, mu], axis=-1)
    n = jnp.stack([zero, zero, jnp.ones_like(mu)], axis=-1)
    t = jnp.stack([jnp.ones_like(mu), zero, zero], axis=-1)
    alpha = brdf.perceptual_roughness_to_alpha(m.perceptual_roughness)
    w = _specular_weight(m, mu)

    num_chunks = -(-num_samples // _CHUNK)
    chunk = min(num_samples, _CHUNK)
    points = sampling.hammersley(num_samples, dtype=dtype)
    pad = num_chunks * chunk - num_samples
    points = jnp.concatenate([points, jnp.full((pad, 2), 0.5, dtype)], axis=0)
    valid = (jnp.arange(num_chunks * chunk) < num_samples).astype(dtype)
    points = points.reshape(num_chunks, chunk, 2)
    valid = valid.reshape(num_chunks, chunk)

    expand = (slice(None),) * len(batch) + (None,)
    m_s = m[expand]  # batch + (1,)
    v_s, n_s, t_s = v[..., None, :], n[..., None, :], t[..., None, :]
    a_s, w_s = alpha[..., None], w[..., None]

    def pdf_specular(l: Array) -> Array:
        h = safe_normalize(v_s + l)
        pdf_h = sampling.pdf_ggx_vndf(v_s, h, a_s, a_s)
        return sampling.reflect_pdf(pdf_h, dot(v_s, h))

    def mixture(l: Array) -> Array:
        cos = l[..., 2]
        return w_s * pdf_specular(l) + (1.0 - w_s) * sampling.pdf_cosine_hemisphere(cos)

    def f_cos(l: Array) -> Array:
        return brdf.evaluate_cosine(
            m_s,
            n_s,
            v_s,
            l,
            tangent=t_s,
            mixing=mixing,
            diffuse=diffuse,
            multiple_scattering=multiple_scattering,
            dfg_table=dfg_table,
        )

    def body(total: Array, xs: tuple[Array, Array]) -> tuple[Array, None]:
        u, ok = xs
        shape = (*batch, chunk, 2)
        u = jnp.broadcast_to(u, shape)
        h = sampling.sample_ggx_vndf(
            u, jnp.broadcast_to(v_s, (*batch, chunk, 3)), a_s, a_s
        )
        l_s = sampling.reflect(v_s, h)
        l_d = sampling.sample_cosine_hemisphere(u)
        # Both techniques' samples go through one evaluation (half the program
        # to compile). Where q = 0 the sample has zero density under both
        # techniques (it lies below the horizon): it contributes zero, not 0/0.
        l = jnp.concatenate([l_s, l_d], axis=-2)
        weight = jnp.concatenate(
            [
                jnp.broadcast_to(w_s, (*batch, chunk)),
                jnp.broadcast_to(1.0 - w_s, (*batch, chunk)),
            ],
            axis=-1,
        )
        q = mixture(l)
        ok2 = jnp.broadcast_to(jnp.concatenate([ok, ok]), q.shape)
        ratio = jnp.where(q > 0, weight / jnp.where(q > 0, q, 1.0), 0.0) * ok2
        contribution = f_cos(l) * ratio[..., None]
        return total + jnp.sum(contribution, axis=-2), None

    total, _ = jax.lax.scan(body, jnp.zeros((*batch, 3), dtype), (points, valid))
    return total / num_samples


def directional_albedo(
    material: brdf.MetallicRoughnessMaterial | brdf.SpecularGlossinessMaterial,
    n_dot_v: Float[ArrayLike, "*#batch"],
    *,
    num_samples: int = 1024,
    mixing: str = "filament",
    diffuse: str = "lambert",
    multiple_scattering: str = "none",
    dfg_table: DFGTable | None = None,
) -> Float[Array, "*batch 3"]:
    r"""Directional albedo ``E(v) = ∫ f_r(v, l) (n.l) dω_l`` by Monte Carlo.

    The MIS estimator derived in the module docstring, with ``num_samples``
    Hammersley points for each of its two techniques. For a uniform environment
    of radiance ``L``, ``L E(v)`` is the exact reflected radiance.

    Args:
        material: Materials; their batch shape broadcasts against ``n_dot_v``.
            Anisotropic materials are evaluated with the tangent ``+x``.
        n_dot_v: Cosine of the view direction, in ``[0, 1]``.
        num_samples: Points per technique (static).
        mixing: Name in :data:`jaxpbr.brdf.MIXING_MODES`.
        diffuse: Name in :data:`jaxpbr.brdf.DIFFUSE_TERMS`.
        multiple_scattering: Name in :data:`jaxpbr.brdf.MULTIPLE_SCATTERING_MODES`.
        dfg_table: Table for the compensated modes (:func:`dfg_lut`).

    Returns:
        RGB albedo with the broadcast batch shape.

    Gradient contract:
        Differentiable in the material (the sample positions move with the
        roughness, a reparameterisation) and in ``n_dot_v``.

    References:
        Veach. "Robust Monte Carlo Methods for Light Transport Simulation". PhD
        thesis, Stanford, 1997, section 9.2 (balance heuristic).

    Examples:
        >>> white = brdf.MetallicRoughnessMaterial(
        ...     base_color=[1.0, 1.0, 1.0], metallic=0.0, perceptual_roughness=1.0,
        ...     reflectance=0.0)
        >>> round(float(directional_albedo(white, 0.5, num_samples=256)[0]), 3)
        1.0
    """
    if isinstance(material, brdf.SpecularGlossinessMaterial):
        material = material.to_metallic_roughness()
    if num_samples < 1:
        raise ValueError(f"num_samples must be positive, got {num_samples}")
    mu = jnp.asarray(n_dot_v)
    dtype = jnp.result_type(mu, material.base_color)
    batch = jnp.broadcast_shapes(mu.shape, material.batch_shape)
    m = jax.tree_util.tree_map(lambda x: x.astype(dtype), material.broadcast_to(batch))
    mu = jnp.broadcast_to(mu.astype(dtype), batch)
    return _albedo(
        m,
        mu,
        dfg_table,
        num_samples=num_samples,
        mixing=mixing,
        diffuse=diffuse,
        multiple_scattering=multiple_scattering,
    )


def _choose(kind: str, name: str, valid: Any) -> None:
    if name not in valid:
        raise ValueError(f"unknown {kind} {name!r}; valid names: {', '.join(valid)}")


def _g2_over_g1(mu: Array, n_dot_l: Array, alpha: Array, visibility: str) -> Array:
    # The VNDF estimator's weight G2 / G1(v) (module docstring), zero for
    # n.l <= 0. s(x) >= alpha > 0, so the denominators are positive wherever
    # n.l > 0 and alpha > 0; the double where keeps the other lanes finite.
    a2 = alpha * alpha
    front = n_dot_l > 0
    nl = jnp.where(front, n_dot_l, jnp.ones_like(n_dot_l))
    s_l = jnp.sqrt(nl * nl * (1.0 - a2) + a2)
    if visibility == "correlated":
        s_v = jnp.sqrt(mu * mu * (1.0 - a2) + a2)
        ratio = nl * (mu + s_v) / (nl * s_v + mu * s_l)
    else:
        ratio = 2.0 * nl / (nl + s_l)
    return jnp.where(front, ratio, jnp.zeros_like(ratio))


def _view(mu: Array) -> Array:
    # v = (sqrt(1 - mu^2), 0, mu); (1 - mu)(1 + mu) has no cancellation at mu ~ 1.
    sin = jnp.sqrt(jnp.maximum((1.0 - mu) * (1.0 + mu), 0.0))
    return jnp.stack([sin, jnp.zeros_like(mu), mu], axis=-1)


def _ggx_dfg(
    mu: Array, alpha: Array, points: Array, visibility: str
) -> tuple[Array, Array]:
    """(scale, bias) at cosines ``mu`` and widths ``alpha`` of one shape."""
    # sampling.sample_ggx_vndf (Dupuy-Benyoub spherical caps) specialised to an
    # isotropic alpha and v = (s, 0, mu) in the xz plane, written out by
    # component so that XLA fuses the whole estimator into one reduction (3.5x
    # faster than the general sampler, which handles v below the horizon and
    # anisotropy; tests check that both give the same table):
    #   v_s = (alpha s, 0, mu) / |.|,  k = 1 + v_s,z  (>= 1: mu >= 0),
    #   h_s = (c cos(phi) + v_s,x, c sin(phi), (1 - u0) k),  c = sqrt(u0 k (2 - u0 k)),
    #   h = (alpha h_s,x, alpha h_s,y, h_s,z) / |.|.
    # The azimuth's cos and sin depend on the point only: they are computed once.
    row = (1,) * mu.ndim + (-1,)  # points along a new last axis
    u0 = points[:, 0].reshape(row)
    phi = (2.0 * math.pi) * points[:, 1].reshape(row)
    cos_phi, sin_phi = jnp.cos(phi), jnp.sin(phi)
    s = jnp.sqrt(jnp.maximum((1.0 - mu) * (1.0 + mu), 0.0))
    # |(alpha s, 0, mu)| >= alpha > 0 (s = 1 where mu = 0): rsqrt is finite.
    inv_v = jax.lax.rsqrt(jnp.square(alpha * s) + mu * mu)
    vs_x = (alpha * s * inv_v)[..., None]
    k = (1.0 + mu * inv_v)[..., None]
    u0_k = u0 * k
    cap = jnp.sqrt(jnp.maximum(u0_k * (2.0 - u0_k), 0.0))
    a = alpha[..., None]
    hx = a * (cap * cos_phi + vs_x)
    hy = a * (cap * sin_phi)
    hz = (1.0 - u0) * k
    # |h|^2 >= hz^2 = ((1 - u0) k)^2 > 0 since u0 < 1 and k >= 1.
    inv_h = jax.lax.rsqrt(hx * hx + hy * hy + hz * hz)
    mu3 = mu[..., None]
    v_dot_h = jnp.clip((s[..., None] * hx + mu3 * hz) * inv_h, 0.0, 1.0)
    # n.l of l = reflect(v, h) = 2 (v.h) h - v, from the z components.
    n_dot_l = 2.0 * v_dot_h * (hz * inv_h) - mu3
    weight = _g2_over_g1(mu3, n_dot_l, a, visibility)
    fc = brdf.fresnel_schlick(v_dot_h, 0.0)
    scale = jnp.mean((1.0 - fc) * weight, axis=-1)
    bias = jnp.mean(fc * weight, axis=-1)
    return scale, bias


def _sheen_albedo(mu: Array, alpha: Array, points: Array) -> Array:
    """Albedo of the Charlie sheen lobe on a (roughness, n.v) grid.

    ``mu`` varies along axis 1 and ``alpha`` along axis 0 (as in the table).
    """
    # brdf.ndf_charlie x brdf.visibility_charlie (Estevez-Kulla's fitted Lambda)
    # written with their per-row and per-sample parts hoisted: uniform samples
    # l do not depend on the texel, so Lambda(l) is a (rows, N) array and
    # Lambda(v) a (rows, columns) one; only D(h) is evaluated per texel and
    # sample. f cos / p = D G2 / (4 mu n.l) n.l 2 pi = D G2 pi / (2 mu).
    l = sampling.sample_uniform_hemisphere(points)
    lx, ly = l[None, None, :, 0], l[None, None, :, 1]
    lz = l[:, 2]
    a = alpha[:, :1]  # (rows, 1)
    lam_l = _charlie_lambda(jnp.broadcast_to(lz, (a.shape[0], lz.shape[0])), a)
    front = mu > 0
    mu_safe = jnp.where(front, mu, jnp.ones_like(mu))
    lam_v = _charlie_lambda(mu_safe, alpha)
    s = jnp.sqrt(jnp.maximum((1.0 - mu) * (1.0 + mu), 0.0))[..., None]
    hx = s + lx
    hz = mu[..., None] + lz[None, None, :]
    cross2 = hx * hx + ly * ly
    len2 = cross2 + hz * hz
    # sin^2(theta_h) = |n x h|^2 / |h|^2; |h|^2 = 2 + 2 v.l > 0 above the horizon
    # except for v = -l, which the open hemisphere of l excludes.
    sin2 = cross2 / len2
    ok = sin2 > 0
    inv_a = (1.0 / a)[..., None]
    d = (
        (2.0 + inv_a)
        * (0.5 / math.pi)
        * jnp.exp(0.5 * inv_a * jnp.log(jnp.where(ok, sin2, jnp.ones_like(sin2))))
    )
    d = jnp.where(ok, d, jnp.zeros_like(d))
    g2 = 1.0 / (1.0 + lam_v[..., None] + lam_l[:, None, :])
    value = jnp.mean(d * g2, axis=-1) * (0.5 * math.pi) / mu_safe
    return jnp.where(front, value, jnp.zeros_like(value))


@functools.partial(
    jax.jit,
    static_argnames=(
        "size",
        "num_samples",
        "visibility",
        "texels",
        "sequence",
        "n_dot_v_axis",
        "sheen",
        "dtype",
    ),
)
def _build_dfg(
    points: Array,
    *,
    size: int,
    num_samples: int,
    visibility: str,
    texels: str,
    sequence: str,
    n_dot_v_axis: str,
    sheen: bool,
    dtype: str,
) -> DFGTable:
    # The points are an argument, not computed here: as a jit constant, XLA
    # folds them into every fusion and the build runs 4x slower (measured).
    nodes = jnp.asarray(_roughness_nodes(size, texels), dtype)
    mus = jnp.asarray(_n_dot_v_nodes(size, texels, n_dot_v_axis), dtype)
    alpha = brdf.perceptual_roughness_to_alpha(nodes)

    # Row by row (lax.map, _ROWS_PER_STEP rows at a time): XLA's CPU reduction
    # does not fuse with its producers, so each step materialises its per-sample
    # intermediates; a few rows of them stay in the L2 cache, a whole table's do
    # not (9x faster than one (size, size, num_samples) program, measured).
    rows = _ROWS_PER_STEP
    steps = -(-size // rows)

    def by_rows(fn: Callable[[Array], Any], values: Array) -> Any:
        # fn maps `rows` row values to (rows, size) results; the last step is
        # padded with copies of the last row, which are dropped.
        pad = jnp.broadcast_to(values[-1:], (steps * rows - size,))
        blocks = jnp.concatenate([values, pad]).reshape(steps, rows)
        out = jax.lax.map(fn, blocks)
        return jax.tree_util.tree_map(
            lambda x: x.reshape(steps * rows, size)[:size], out
        )

    def ggx_rows(a: Array) -> tuple[Array, Array]:
        mu = jnp.broadcast_to(mus[None, :], (rows, size))
        return _ggx_dfg(
            mu, jnp.broadcast_to(a[:, None], (rows, size)), points, visibility
        )

    scale, bias = by_rows(ggx_rows, alpha)
    weights = jnp.asarray(_e_avg_weights(size, texels, n_dot_v_axis), dtype)
    e_avg = jnp.sum((scale + bias) * weights[None, :], axis=-1)
    sheen_table = None
    if sheen:
        # The sheen width of brdf's model: alpha = max(r^2, the fit's minimum).
        sheen_alpha = jnp.maximum(jnp.square(nodes), _MIN_SHEEN_ALPHA)

        def sheen_rows(a: Array) -> Array:
            mu = jnp.broadcast_to(mus[None, :], (rows, size))
            return _sheen_albedo(mu, jnp.broadcast_to(a[:, None], (rows, size)), points)

        sheen_table = by_rows(sheen_rows, sheen_alpha)
    return _unflatten_table(
        (num_samples, visibility, texels, sequence, n_dot_v_axis),
        [scale, bias, e_avg, sheen_table],
    )


def dfg_lut(
    *,
    size: int = 128,
    num_samples: int = 1024,
    visibility: str = "correlated",
    sampling: str = "edge",
    sequence: str = "hammersley",
    n_dot_v_axis: str = "sqrt",
    sheen: bool = True,
    dtype: DTypeLike = jnp.float32,
) -> DFGTable:
    r"""Builds the split-sum DFG, Kulla-Conty and sheen tables of the GGX model.

    .. math:: \mathrm{scale} = \frac{1}{N}\sum_i (1 - F_c)\,\frac{G_2(v, l_i)}
       {G_1(v)},\quad \mathrm{bias} = \frac{1}{N}\sum_i F_c\,\frac{G_2(v, l_i)}
       {G_1(v)},\quad l_i = \mathrm{reflect}(v, h_i),\ h_i \sim D_v

    with :math:`F_c = (1 - v\cdot h_i)^5` and ``N`` low-discrepancy points, per
    texel (derivation in the module docstring); ``E_avg`` integrates ``scale +
    bias`` over ``n.v`` in closed form; the sheen channel is the Charlie lobe's
    albedo by uniform hemisphere sampling. One jitted program (compiled once per
    set of options); cache the result (:func:`cached_dfg_lut`).

    Args:
        size: Texels per axis (``>= 2``).
        num_samples: Points per texel.
        visibility: Key of :data:`DFG_VISIBILITY`.
        sampling: Texel placement, one of :data:`DFG_SAMPLING`.
        sequence: Key of :data:`DFG_SEQUENCES`.
        n_dot_v_axis: Column coordinate, one of :data:`DFG_N_DOT_V_AXES`
            (``"linear"`` for an engine that reads the texture at ``u = n.v``).
        sheen: Whether to build the sheen channel.
        dtype: Floating dtype of the table (float64 needs x64 mode).

    Returns:
        The table (layout in :class:`DFGTable`).

    Raises:
        ValueError: For an unknown name, ``size < 2`` or ``num_samples < 1``.

    References:
        Karis. "Real Shading in Unreal Engine 4". SIGGRAPH 2013 course "Physically
        Based Shading in Theory and Practice" (split sum).
        Guy, Agopian. "Physically Based Rendering in Filament", sections 5.3.4
        (DFG) and 4.7.2 (energy compensation).
        Kulla, Conty. "Revisiting Physically Based Shading at Imageworks".
        SIGGRAPH 2017 course "Physically Based Shading in Theory and Practice".
        Heitz. "Sampling the GGX Distribution of Visible Normals". JCGT 7(4), 2018.

    Examples:
        >>> table = dfg_lut(size=32, sheen=False)
        >>> scale, bias = lookup_dfg(table, 1.0, 1.0)
        >>> round(float(scale + bias), 3)  # white metal, roughness 1: 1 - ln 2
        0.307
    """
    _choose("visibility", visibility, DFG_VISIBILITY)
    _choose("sampling", sampling, DFG_SAMPLING)
    _choose("sequence", sequence, DFG_SEQUENCES)
    _choose("n_dot_v_axis", n_dot_v_axis, DFG_N_DOT_V_AXES)
    if size < 2:
        raise ValueError(f"size must be at least 2, got {size}")
    if num_samples < 1:
        raise ValueError(f"num_samples must be positive, got {num_samples}")
    name = jnp.dtype(dtype).name
    if not jnp.issubdtype(name, jnp.floating):
        raise ValueError(f"dtype must be floating, got {name}")
    name = jnp.dtype(jnp.zeros((), name).dtype).name  # float64 -> 32 without x64
    return _build_dfg(
        DFG_SEQUENCES[sequence](num_samples, dtype=name),
        size=size,
        num_samples=num_samples,
        visibility=visibility,
        texels=sampling,
        sequence=sequence,
        n_dot_v_axis=n_dot_v_axis,
        sheen=sheen,
        dtype=name,
    )


@functools.partial(jax.jit, static_argnames=("multiple_scattering",))
def specular_albedo(
    table: DFGTable,
    n_dot_v: Float[ArrayLike, "*#batch"],
    perceptual_roughness: Float[ArrayLike, "*#batch"],
    f0: Float[ArrayLike, "*#batch 3"],
    *,
    f90: Float[ArrayLike, "*#batch 3"] | float = 1.0,
    multiple_scattering: str = "none",
) -> Float[Array, "*batch 3"]:
    r"""Directional albedo of the GGX specular lobe: the split-sum IBL factor.

    .. math:: E_{spec} = f_0\,\mathrm{scale} + f_{90}\,\mathrm{bias}
       \ \ (\texttt{"none"}),\quad E_{spec}\,c\ \ (\texttt{"filament"}),\quad
       E_{spec} + F_{ms}(1 - E)\ \ (\texttt{"kulla\_conty2017"})

    Image-based lighting multiplies the prefiltered radiance by this factor
    (Karis's split sum); the two compensated forms are the albedos of the lobes
    that :func:`jaxpbr.brdf.evaluate` uses with the same ``multiple_scattering``
    option (``F_ms`` with Schlick's ``F_avg``).

    Args:
        table: From :func:`dfg_lut`.
        n_dot_v: Cosine of the view direction.
        perceptual_roughness: Perceptual roughness.
        f0: RGB reflectance at normal incidence.
        f90: RGB reflectance at grazing incidence.
        multiple_scattering: Name in :data:`jaxpbr.brdf.MULTIPLE_SCATTERING_MODES`.

    Returns:
        RGB albedo with the broadcast batch shape.

    Gradient contract:
        As :func:`lookup_dfg`; linear in ``f0`` and ``f90`` without compensation.

    References:
        Karis 2013; Filament section 4.7.2; Kulla and Conty 2017 (see
        :func:`dfg_lut`).

    Examples:
        >>> table = dfg_lut(size=32, num_samples=256, sheen=False)
        >>> e = specular_albedo(table, 0.5, 1.0, jnp.ones(3),
        ...                     multiple_scattering="kulla_conty2017")
        >>> round(float(e[0]), 3)
        1.0
    """
    _choose(
        "multiple scattering mode", multiple_scattering, brdf.MULTIPLE_SCATTERING_MODES
    )
    scale, bias = lookup_dfg(table, n_dot_v, perceptual_roughness)
    e, e_avg = lookup_albedo(table, n_dot_v, perceptual_roughness)
    f0, (scale, bias, e, e_avg) = _with_channels(f0, scale, bias, e, e_avg)
    f90 = jnp.broadcast_to(jnp.asarray(f90, f0.dtype), f0.shape)
    single = f0 * scale + f90 * bias
    if multiple_scattering == "filament":
        return single * (1.0 + f0 * (1.0 / jnp.maximum(e, _MIN_ALBEDO) - 1.0))
    if multiple_scattering == "kulla_conty2017":
        f_ms = multiple_scattering_fresnel(average_fresnel_schlick(f0, f90=f90), e_avg)
        return single + f_ms * (1.0 - e)
    return single


# --------------------------------------------------------------------------------
# Saving and loading
# --------------------------------------------------------------------------------


def save_dfg(table: DFGTable, path: str | os.PathLike[str]) -> Path:
    """Writes a table and its parameters to a ``.npz`` file, atomically.

    The arrays are stored under their field names and :attr:`DFGTable.parameters`
    as JSON under ``"parameters"``. The data goes to a temporary file in the
    destination folder, which replaces ``path`` (``os.replace``) only once it is
    complete: an interrupted run never leaves a truncated table behind.

    Args:
        table: From :func:`dfg_lut`.
        path: Destination; parent folders are created.

    Returns:
        The path written.

    Examples:
        >>> import tempfile
        >>> table = dfg_lut(size=4, num_samples=16)
        >>> path = save_dfg(table, tempfile.mkdtemp() + "/dfg.npz")
        >>> load_dfg(path, size=4).num_samples
        16
    """
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, Any] = {
        name: np.asarray(getattr(table, name))
        for name in _TABLE_DATA
        if getattr(table, name) is not None
    }
    arrays["parameters"] = np.array(json.dumps(table.parameters, sort_keys=True))
    _atomic_write(out, lambda f: np.savez(f, **arrays))
    return out


def _atomic_write(out: Path, write: Callable[[Any], None]) -> None:
    # The one atomic writer of the package (temporary file beside `out`, fsync,
    # os.replace, permissions of a normal new file), shared with the image files.
    io._atomic_write(out, write)


def load_dfg(
    path: str | os.PathLike[str],
    *,
    size: int | None = None,
    num_samples: int | None = None,
    visibility: str | None = None,
    sampling: str | None = None,
    sequence: str | None = None,
    n_dot_v_axis: str | None = None,
    sheen: bool | None = None,
    dtype: DTypeLike | None = None,
) -> DFGTable:
    """Reads a table written by :func:`save_dfg`, checking its parameters.

    Every option that is not ``None`` is an *expected* parameter: a file built
    with a different value (or an older file layout) is stale and **raises**
    ``ValueError``; it is never silently reused. :func:`cached_dfg_lut` is the
    variant that recomputes instead.

    Args:
        path: A ``.npz`` file from :func:`save_dfg`.
        size: Expected texels per axis.
        num_samples: Expected points per texel.
        visibility: Expected visibility (key of :data:`DFG_VISIBILITY`).
        sampling: Expected texel placement.
        sequence: Expected point set.
        n_dot_v_axis: Expected column coordinate.
        sheen: Whether a sheen channel is expected.
        dtype: Expected dtype.

    Returns:
        The table, with its arrays as JAX arrays.

    Raises:
        ValueError: If the file is stale (the message lists each mismatch) or not
            a table file.

    Examples:
        >>> import tempfile
        >>> table = dfg_lut(size=4, num_samples=16)
        >>> path = save_dfg(table, tempfile.mkdtemp() + "/t.npz")
        >>> try:
        ...     load_dfg(path, num_samples=1024)
        ... except ValueError as error:
        ...     print(str(error).splitlines()[1])
          num_samples: expected 1024, stored 16
    """
    with np.load(Path(path), allow_pickle=False) as data:
        if "parameters" not in data:
            raise ValueError(f"{path} is not a table written by save_dfg")
        stored = json.loads(str(data["parameters"]))
        arrays = {name: data[name] for name in _TABLE_DATA if name in data}
    _check_parameters(
        path,
        stored,
        size=size,
        num_samples=num_samples,
        visibility=visibility,
        sampling=sampling,
        sequence=sequence,
        n_dot_v_axis=n_dot_v_axis,
        sheen=sheen,
        dtype=None if dtype is None else np.dtype(dtype).name,
    )
    # device_put, not jnp.asarray, which would run (and first compile) a program
    # per shape outside a trace.
    children = [
        None if arrays.get(name) is None else jax.device_put(arrays[name])
        for name in _TABLE_DATA
    ]
    return _unflatten_table(tuple(stored[name] for name in _TABLE_META), children)


def _check_parameters(
    path: str | os.PathLike[str], stored: dict[str, Any], **expected: Any
) -> None:
    # The stale-file check of load_dfg and import_dfg_image: every expected value
    # that is not None must equal the stored one, and the format version always.
    expected = {"format": _FORMAT_VERSION, **expected}
    stale = [
        f"  {key}: expected {value!r}, stored {stored.get(key)!r}"
        for key, value in expected.items()
        if value is not None and stored.get(key) != value
    ]
    if stale:
        raise ValueError(f"stale table {path}:\n" + "\n".join(stale))


#: Channel layouts of :func:`export_dfg_image` (R, G, B): ``"filament"`` is
#: Filament's DFG texture (``dfg.x = bias``, ``dfg.y = scale + bias``, ``dfg.z =``
#: sheen albedo); ``"karis"`` is Unreal's split-sum texture (scale, bias, 0).
DFG_IMAGE_LAYOUTS: dict[str, tuple[str, str, str]] = {
    "filament": ("bias", "albedo", "sheen"),
    "karis": ("scale", "bias", "zero"),
}


def _sidecar(path: Path) -> Path:
    return path.with_name(path.name + ".json")


def export_dfg_image(
    table: DFGTable,
    path: str | os.PathLike[str],
    *,
    layout: str = "filament",
    bit_depth: int = 16,
    pixel_type: str = "half",
) -> Path:
    """Writes a table as the RGB texture engines load, with its parameters beside it.

    ``.png`` files are written by :func:`jaxpbr.io.write_png` with ``bit_depth``
    (16 by default: steps of 1.5e-5), ``.exr`` files by :func:`jaxpbr.io.write_exr`
    with ``pixel_type``. Row ``j`` of the image (row 0 at the top) is roughness
    texel ``j`` and column ``i`` is ``n.v`` texel ``i``, as in :class:`DFGTable`
    (a texture read with ``v = perceptual roughness`` from the first row). The
    parameters, the layout and the encoding go to ``path + ".json"``; both files
    are written atomically (the JSON last).

    Args:
        table: From :func:`dfg_lut`.
        path: Destination, ``.png`` or ``.exr``.
        layout: Key of :data:`DFG_IMAGE_LAYOUTS`.
        bit_depth: PNG bits per channel, 8 or 16.
        pixel_type: EXR pixel type, ``"half"`` or ``"float"``.

    Returns:
        The image path.

    Raises:
        ValueError: For an unknown layout or extension.

    Examples:
        >>> import tempfile
        >>> table = dfg_lut(size=4, num_samples=16)
        >>> path = export_dfg_image(table, tempfile.mkdtemp() + "/dfg.png")
        >>> back = import_dfg_image(path, size=4)
        >>> bool(jnp.abs(back.bias - table.bias).max() < 1e-4)
        True
    """
    _choose("layout", layout, DFG_IMAGE_LAYOUTS)
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in (".png", ".exr"):
        raise ValueError(f"the image must be .png or .exr, got {out.name!r}")
    planes = {
        "scale": np.asarray(table.scale, np.float64),
        "bias": np.asarray(table.bias, np.float64),
        "albedo": np.asarray(table.scale + table.bias, np.float64),
        "zero": np.zeros((table.size, table.size)),
        "sheen": np.zeros((table.size, table.size))
        if table.sheen is None
        else np.asarray(table.sheen, np.float64),
    }
    image = np.stack([planes[name] for name in DFG_IMAGE_LAYOUTS[layout]], axis=-1)
    if suffix == ".png":
        io.write_png(out, np.clip(image, 0.0, 1.0), bit_depth=bit_depth)
        encoding = f"png{bit_depth}"
    else:
        io.write_exr(out, image, pixel_type=pixel_type)
        encoding = f"exr-{pixel_type}"
    meta = {**table.parameters, "layout": layout, "encoding": encoding}
    text = json.dumps(meta, sort_keys=True).encode()
    _atomic_write(_sidecar(out), lambda f: f.write(text))
    return out


def import_dfg_image(
    path: str | os.PathLike[str],
    *,
    size: int | None = None,
    num_samples: int | None = None,
    visibility: str | None = None,
    sampling: str | None = None,
    sequence: str | None = None,
    n_dot_v_axis: str | None = None,
) -> DFGTable:
    """Reads a texture written by :func:`export_dfg_image` back into a table.

    The parameters come from the JSON file beside the image; as in
    :func:`load_dfg`, each option that is not ``None`` is an expected parameter,
    and a mismatch (or a missing JSON file) **raises** ``ValueError``. ``E_avg`` is
    recomputed from the decoded ``E``; values carry the image's quantisation.

    Args:
        path: A ``.png`` or ``.exr`` file from :func:`export_dfg_image`.
        size: Expected texels per axis.
        num_samples: Expected points per texel.
        visibility: Expected visibility.
        sampling: Expected texel placement.
        sequence: Expected point set.
        n_dot_v_axis: Expected column coordinate.

    Returns:
        The table (float32); without a sheen channel if none was exported.

    Raises:
        ValueError: If the JSON file is missing or the parameters do not match.
    """
    image_path = Path(path)
    sidecar = _sidecar(image_path)
    if not sidecar.is_file():
        raise ValueError(f"{sidecar} is missing: cannot check the table's parameters")
    stored = json.loads(sidecar.read_text())
    _check_parameters(
        path,
        stored,
        size=size,
        num_samples=num_samples,
        visibility=visibility,
        sampling=sampling,
        sequence=sequence,
        n_dot_v_axis=n_dot_v_axis,
    )
    image = io.read_image(image_path, channels=3).astype(np.float64)
    planes = dict(
        zip(DFG_IMAGE_LAYOUTS[stored["layout"]], np.moveaxis(image, -1, 0), strict=True)
    )
    if "albedo" in planes:
        bias, scale = planes["bias"], planes["albedo"] - planes["bias"]
    else:
        scale, bias = planes["scale"], planes["bias"]
    weights = _e_avg_weights(stored["size"], stored["sampling"], stored["n_dot_v_axis"])
    e_avg = (scale + bias) @ weights
    sheen = planes.get("sheen") if stored["sheen"] else None
    children = [
        None if x is None else jnp.asarray(x, jnp.float32)
        for x in (scale, bias, e_avg, sheen)
    ]
    return _unflatten_table(tuple(stored[name] for name in _TABLE_META), children)


def cached_dfg_lut(
    path: str | os.PathLike[str],
    *,
    size: int = 128,
    num_samples: int = 1024,
    visibility: str = "correlated",
    sampling: str = "edge",
    sequence: str = "hammersley",
    n_dot_v_axis: str = "sqrt",
    sheen: bool = True,
    dtype: DTypeLike = jnp.float32,
) -> DFGTable:
    """:func:`dfg_lut`, cached in a ``.npz`` file that is rebuilt when stale.

    Loads ``path`` if it holds a table with exactly these parameters; otherwise
    (missing, stale or unreadable file) **recomputes** the table and replaces the
    file atomically with :func:`save_dfg`.

    Args:
        path: Cache file.
        size: As :func:`dfg_lut`.
        num_samples: As :func:`dfg_lut`.
        visibility: As :func:`dfg_lut`.
        sampling: As :func:`dfg_lut`.
        sequence: As :func:`dfg_lut`.
        n_dot_v_axis: As :func:`dfg_lut`.
        sheen: As :func:`dfg_lut`.
        dtype: As :func:`dfg_lut`.

    Returns:
        The table.

    Examples:
        >>> import tempfile
        >>> path = tempfile.mkdtemp() + "/dfg.npz"
        >>> cached_dfg_lut(path, size=4, num_samples=16).size
        4
    """
    options: dict[str, Any] = {
        "size": size,
        "num_samples": num_samples,
        "visibility": visibility,
        "sampling": sampling,
        "sequence": sequence,
        "n_dot_v_axis": n_dot_v_axis,
        "sheen": sheen,
    }
    name = jnp.dtype(jnp.zeros((), dtype).dtype).name
    try:
        return load_dfg(path, dtype=name, **options)
    except (OSError, ValueError, KeyError):
        table = dfg_lut(dtype=name, **options)
        save_dfg(table, path)
        return table


#: Texels per axis of the table shipped in ``jaxpbr/data`` (:func:`shipped_dfg_table`).
SHIPPED_DFG_SIZE = 64
_SHIPPED_DFG = Path(__file__).resolve().parent / "data" / "dfg_ggx_64.npz"


@functools.cache
def shipped_dfg_table() -> DFGTable:
    """The 64 x 64 float32 table with sheen shipped in ``jaxpbr/data/dfg_ggx_64.npz``.

    :func:`dfg_lut` with ``size=64`` and its other defaults (1024 Hammersley
    points per texel, height-correlated Smith, edge-aligned texels, the
    ``sqrt`` n.v axis, the sheen channel), saved by :func:`save_dfg` and loaded
    with a check of those parameters (cached after the first call). Reading it
    takes milliseconds where building it compiles and runs a program for
    seconds; the renderer uses it when it needs a table and none is given.
    Remade from the repository's root by::

        from jaxpbr import ibl
        ibl.save_dfg(ibl.dfg_lut(size=64), "jaxpbr/data/dfg_ggx_64.npz")

    and tested to equal a fresh :func:`dfg_lut` to float32 rounding.

    Returns:
        The table.

    Examples:
        >>> table = shipped_dfg_table()
        >>> table.size, table.num_samples, table.sheen is not None
        (64, 1024, True)
    """
    # Eager even when first called inside a jit trace: the cache would otherwise
    # keep the trace's tracers (a leak at the next call).
    with jax.ensure_compile_time_eval():
        return load_dfg(
            _SHIPPED_DFG,
            size=SHIPPED_DFG_SIZE,
            num_samples=1024,
            visibility="correlated",
            sampling="edge",
            sequence="hammersley",
            n_dot_v_axis="sqrt",
            sheen=True,
            dtype="float32",
        )


# --------------------------------------------------------------------------------
# Reference integrators
# --------------------------------------------------------------------------------


def _weighted_sum(values: Array, weights: Array, axis: int) -> Array:
    # sum over `axis` of values * weights, weights broadcast over trailing
    # channel axes explicitly (rank promotion is an error in this package).
    extra = values.ndim - weights.ndim
    w = weights.reshape(weights.shape + (1,) * extra)
    return jnp.sum(values * w, axis=axis)


def albedo_monte_carlo(
    lobe: Lobe,
    n_dot_v: Float[ArrayLike, "*#batch"],
    points: Float[ArrayLike, "num_samples 2"],
    *,
    alpha: Float[ArrayLike, "*#batch"] | None = None,
    sampler: str = "cosine",
) -> Float[Array, "*batch_channels"]:
    r"""Directional albedo of any lobe by Monte Carlo with the given points.

    .. math:: \hat E(v) = \frac{1}{N}\sum_{i=1}^N \frac{f(v, l_i)\,(n\cdot l_i)}
       {p(l_i)},\quad l_i = T(u_i)

    with the warp ``T`` and density ``p`` of ``sampler``: ``"vndf"`` reflects
    ``v`` about GGX visible normals of width ``alpha`` (:math:`p = D_v(h) /
    (4\,v\cdot h)`), ``"cosine"`` (:math:`p = n\cdot l / \pi`), ``"uniform"``
    (:math:`p = 1 / (2\pi)`). Samples with ``p = 0`` or ``n.l <= 0`` contribute
    zero. Pass random points (``jax.random.uniform(key, (N, 2))``) for an unbiased
    estimate with :math:`N^{-1/2}` error, or a low-discrepancy set
    (:func:`jaxpbr.sampling.hammersley`, :func:`jaxpbr.sampling.sobol_2d`).

    Args:
        lobe: ``lobe(v, l)``: the BRDF in 1/sr for local-frame unit vectors of
            shape ``(*batch, N, 3)`` (normal ``+z``, ``v`` in the ``xz`` plane),
            returning ``(*batch, N)`` or ``(*batch, N, channels...)``.
        n_dot_v: Cosine of the view direction, in ``[0, 1]``.
        points: ``N`` points in ``[0, 1)^2``.
        alpha: GGX width of the ``"vndf"`` sampler.
        sampler: One of :data:`ALBEDO_SAMPLERS`.

    Returns:
        The albedo, with the batch shape of ``n_dot_v`` and ``alpha`` followed by
        the lobe's channel axes.

    Raises:
        ValueError: For an unknown sampler, or ``"vndf"`` without ``alpha``.

    Gradient contract:
        Differentiable in ``n_dot_v``, ``alpha`` and the lobe's parameters (the
        samples move with them: a reparameterisation); samples with zero density
        contribute zero value and zero gradient.

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.2 (the Monte Carlo estimator). Morgan Kaufmann, 2016.

    Examples:
        >>> lambert = lambda v, l: jnp.full(l.shape[:-1], 1.0 / jnp.pi)
        >>> e = albedo_monte_carlo(lambert, 0.5, sampling.hammersley(64))
        >>> round(float(e), 6)
        1.0
    """
    _choose("sampler", sampler, ALBEDO_SAMPLERS)
    if sampler == "vndf" and alpha is None:
        raise ValueError("the 'vndf' sampler needs alpha")
    mu = jnp.asarray(n_dot_v)
    pts = jnp.asarray(points)
    dtype = (
        jnp.result_type(mu, pts)
        if alpha is None
        else jnp.result_type(mu, pts, jnp.asarray(alpha))
    )
    a = None if alpha is None else jnp.asarray(alpha, dtype)
    batch = mu.shape if a is None else jnp.broadcast_shapes(mu.shape, a.shape)
    mu = jnp.broadcast_to(mu.astype(dtype), batch)
    shape = (*batch, pts.shape[0])
    v = jnp.broadcast_to(_view(mu)[..., None, :], (*shape, 3))
    u = jnp.broadcast_to(pts.astype(dtype), (*shape, 2))
    if sampler == "vndf":
        assert a is not None
        a_s = jnp.broadcast_to(a[..., None], shape)
        h = sampling.sample_ggx_vndf(u, v, a_s, a_s)
        l = sampling.reflect(v, h)
        pdf = sampling.reflect_pdf(sampling.pdf_ggx_vndf(v, h, a_s, a_s), dot(v, h))
    elif sampler == "cosine":
        l = sampling.sample_cosine_hemisphere(u)
        pdf = sampling.pdf_cosine_hemisphere(l[..., 2])
    else:
        l = sampling.sample_uniform_hemisphere(u)
        pdf = sampling.pdf_uniform_hemisphere(l[..., 2])
    ok = (pdf > 0) & (l[..., 2] > 0)
    ratio = jnp.where(ok, l[..., 2] / jnp.where(ok, pdf, jnp.ones_like(pdf)), 0.0)
    f = jnp.asarray(lobe(v, l))
    f = jnp.where(ok.reshape(ok.shape + (1,) * (f.ndim - ok.ndim)), f, 0.0)
    return _weighted_sum(f, ratio, len(batch)) / pts.shape[0]


def _gauss_legendre_panels(breaks: Array, order: int) -> tuple[Array, Array]:
    # Nodes and weights of an `order`-point Gauss-Legendre rule on each panel
    # [breaks[k], breaks[k + 1]] (zero-width panels get zero weight).
    x, w = np.polynomial.legendre.leggauss(order)
    lo, hi = breaks[..., :-1, None], breaks[..., 1:, None]
    half = 0.5 * (hi - lo)
    row = (1,) * (lo.ndim - 1) + (order,)
    nodes = lo + half * (1.0 + jnp.asarray(x, breaks.dtype).reshape(row))
    weights = half * jnp.asarray(w, breaks.dtype).reshape(row)
    flat = (*breaks.shape[:-1], -1)
    return nodes.reshape(flat), weights.reshape(flat)


def _graded_breaks(centre: Array, width: Array, lo: float, hi: float) -> Array:
    # Panel ends lo, centre -/+ width 2^k (k < _QUADRATURE_LEVELS), centre, hi,
    # clipped to [lo, hi] and sorted: panels grow geometrically away from the peak.
    k = jnp.asarray(2.0 ** np.arange(_QUADRATURE_LEVELS), centre.dtype)
    offsets = width[..., None] * k.reshape((1,) * width.ndim + (-1,))
    c = centre[..., None]
    ends = jnp.full_like(c, lo), jnp.full_like(c, hi)
    points = jnp.concatenate([ends[0], c - offsets, c, c + offsets, ends[1]], axis=-1)
    return jnp.sort(jnp.clip(points, lo, hi), axis=-1)


def albedo_quadrature(
    lobe: Lobe,
    n_dot_v: Float[ArrayLike, "*#batch"],
    *,
    alpha: Float[ArrayLike, "*#batch"] | float = 1.0,
    order: int = 8,
) -> Float[Array, "*batch_channels"]:
    r"""Directional albedo of an isotropic lobe by deterministic quadrature.

    .. math:: E(v) = 2\int_0^{\pi/2}\!\!\int_0^{\pi} f(v, l)\,\cos\theta_l
       \sin\theta_l\,d\phi_l\,d\theta_l

    (``f`` symmetric about the plane of incidence, so ``phi`` covers half the
    circle). A product rule of ``order``-point Gauss-Legendre panels, graded
    geometrically around the mirror direction :math:`(\theta_v, \pi)`: the
    smallest panels are ``alpha n.v / 4`` wide (the peak of a lobe of width
    ``alpha`` is ``~2 alpha n.v`` wide in ``l``) and each ring of panels doubles,
    which resolves the peak and the smooth remainder alike.
    Accurate to ~1e-7 in float64 for the GGX lobes of this package down to the
    minimum roughness (measured against a 4x finer rule in the tests); the ground
    truth of the table tests. About ``(2 L + 1)(L + 1) order^2`` evaluations per
    direction (``L = 32`` levels).

    Args:
        lobe: ``lobe(v, l)`` as in :func:`albedo_monte_carlo`, isotropic.
        n_dot_v: Cosine of the view direction, in ``[0, 1]``.
        alpha: Width of the lobe's peak, for the grading (any positive value
            works; the lobe's ``alpha`` gives the fastest convergence).
        order: Gauss-Legendre nodes per panel.

    Returns:
        The albedo, with the batch shape of ``n_dot_v`` and ``alpha`` followed by
        the lobe's channel axes.

    Gradient contract:
        Differentiable in the lobe's parameters and in ``n_dot_v``; the panel
        grading moves with ``n_dot_v`` and ``alpha`` (derivatives of a fixed-order
        rule, not of the exact integral).

    References:
        Davis, Rabinowitz. "Methods of Numerical Integration", 2nd ed., sections
        2.7 (Gauss-Legendre) and 6.2 (product rules). Academic Press, 1984.

    Examples:
        >>> lambert = lambda v, l: jnp.full(l.shape[:-1], 1.0 / jnp.pi)
        >>> round(float(albedo_quadrature(lambert, 0.3)), 6)
        1.0
    """
    mu = jnp.asarray(n_dot_v)
    a = jnp.asarray(alpha)
    # At least float32; float64 for float64 inputs, Python floats included under
    # x64 (a weakly typed float would give way to a float32 operand of
    # jnp.result_type).
    dtype = jnp.promote_types(jnp.result_type(mu, a), jnp.float32)
    batch = jnp.broadcast_shapes(mu.shape, a.shape)
    mu = jnp.broadcast_to(mu.astype(dtype), batch)
    width = (
        jnp.broadcast_to(a.astype(dtype), batch)
        * jnp.maximum(mu, _QUADRATURE_MIN_COSINE)
        / 4.0
    )
    theta_v = jnp.arccos(jnp.clip(mu, 0.0, 1.0))
    half_pi, pi = 0.5 * math.pi, math.pi
    t_nodes, t_weights = _gauss_legendre_panels(
        _graded_breaks(theta_v, width, 0.0, half_pi), order
    )
    p_nodes, p_weights = _gauss_legendre_panels(
        _graded_breaks(jnp.full_like(mu, pi), width, 0.0, pi), order
    )
    nt, np_ = t_nodes.shape[-1], p_nodes.shape[-1]
    theta = jnp.broadcast_to(t_nodes[..., :, None], (*batch, nt, np_))
    phi = jnp.broadcast_to(p_nodes[..., None, :], (*batch, nt, np_))
    weight = t_weights[..., :, None] * p_weights[..., None, :]
    sin_t = jnp.sin(theta)
    cos_t = jnp.cos(theta)
    l = jnp.stack([sin_t * jnp.cos(phi), sin_t * jnp.sin(phi), cos_t], axis=-1)
    l = l.reshape(*batch, nt * np_, 3)
    v = jnp.broadcast_to(_view(mu)[..., None, :], l.shape)
    f = jnp.asarray(lobe(v, l))
    jac = (2.0 * weight * cos_t * sin_t).reshape(*batch, nt * np_)
    return _weighted_sum(f, jac, len(batch))


def _white_specular_lobe(alpha: Array, visibility: str) -> Lobe:
    # (1 - F_c, F_c) x the GGX lobe D V of brdf.specular_lobe: the integrands of
    # the table's scale and bias (f0 = (1, 0), f90 = (0, 1)).
    def lobe(v: Array, l: Array) -> Array:
        h = safe_normalize(v + l)
        shape = (*v.shape[:-1], 3)
        f0 = jnp.broadcast_to(jnp.asarray([1.0, 0.0, 0.0], v.dtype), shape)
        f90 = jnp.broadcast_to(jnp.asarray([0.0, 1.0, 0.0], v.dtype), shape)
        a = jnp.broadcast_to(alpha[..., None], v.shape[:-1])
        f = brdf.specular_lobe(
            v[..., 2],
            l[..., 2],
            h[..., 2],
            dot(v, h),
            f0,
            a,
            f90=f90,
            sin2_theta_h=h[..., 0] ** 2 + h[..., 1] ** 2,
            visibility=DFG_VISIBILITY[visibility],
        )
        return f[..., :2]

    return lobe


def dfg_reference(
    n_dot_v: Float[ArrayLike, "*#batch"],
    perceptual_roughness: Float[ArrayLike, "*#batch"],
    *,
    visibility: str = "correlated",
    points: Float[ArrayLike, "num_samples 2"] | None = None,
) -> tuple[Float[Array, "*batch"], Float[Array, "*batch"]]:
    r"""Reference split-sum ``(scale, bias)`` from :func:`jaxpbr.brdf.specular_lobe`.

    .. math:: \mathrm{scale} = \int D V (1 - F_c)(n\cdot l)\,d\omega_l,\quad
       \mathrm{bias} = \int D V F_c\,(n\cdot l)\,d\omega_l

    computed independently of :func:`dfg_lut`'s estimator: through the public
    lobe, by :func:`albedo_quadrature` (``points=None``) or by
    :func:`albedo_monte_carlo` with VNDF sampling of the given points. Use float64
    (x64 mode) for ground truth. ``n.v = 0`` is evaluated at ``1e-9`` (the lobe
    is zero at exactly 0, the limit of its albedo is not).

    Args:
        n_dot_v: Cosine of the view direction, in ``[0, 1]``.
        perceptual_roughness: Perceptual roughness, in ``[0, 1]``.
        visibility: Key of :data:`DFG_VISIBILITY`.
        points: Monte Carlo points, or ``None`` for the quadrature.

    Returns:
        ``(scale, bias)`` with the broadcast batch shape.

    Examples:
        >>> scale, bias = dfg_reference(1.0, 1.0)
        >>> round(float(scale + bias), 4)  # 1 - ln 2
        0.3069
    """
    _choose("visibility", visibility, DFG_VISIBILITY)
    mu = jnp.asarray(n_dot_v)
    pr = jnp.asarray(perceptual_roughness)
    dtype = jnp.result_type(mu, pr, jnp.float32)
    batch = jnp.broadcast_shapes(mu.shape, pr.shape)
    # 1e-9: far below any texel spacing, far above underflow of the cosines.
    mu = jnp.maximum(jnp.broadcast_to(mu.astype(dtype), batch), 1e-9)
    alpha = brdf.perceptual_roughness_to_alpha(
        jnp.broadcast_to(pr.astype(dtype), batch)
    )
    # The quadrature's grading and the lobe take one alpha per direction: the
    # batch is flattened and evaluated direction by direction (lax.map).
    flat_mu, flat_alpha = mu.reshape(-1), alpha.reshape(-1)

    def one(x: tuple[Array, Array]) -> Array:
        m, a = x
        lobe = _white_specular_lobe(a, visibility)
        if points is None:
            return albedo_quadrature(lobe, m, alpha=a)
        return albedo_monte_carlo(lobe, m, points, alpha=a, sampler="vndf")

    out = jax.lax.map(one, (flat_mu, flat_alpha)).reshape(*batch, 2)
    return out[..., 0], out[..., 1]


# --------------------------------------------------------------------------------
# Environment lighting: roughness <-> mip, prefiltering, irradiance, split sum
# --------------------------------------------------------------------------------

# Texels prefiltered at once (one vmapped step of prefilter_specular's loop):
# 4096 texels x 64 samples x a dozen live float32 intermediates is ~12 MiB, so
# the full-resolution level streams through memory in a few steps instead of
# materialising ~300 MiB.
_PREFILTER_CHUNK = 4096

# Floats per intermediate of the exact irradiance sums (normals x source texels
# evaluated at once): 2^22 float32 are 16 MiB.
_IRRADIANCE_CHUNK_ELEMENTS = 1 << 22

# Smallest n.v of the split-sum lookups: Filament's MIN_N_DOT_V (clampNoV). It
# keeps the base of Lagarde's specular-occlusion power positive (a finite
# gradient at ao = 0, n.v = 0); the DFG tables are read at their n.v = 0 edge
# there anyway (1e-4 is within 1/100 of a texel of a 128-texel table).
_MIN_N_DOT_V = 1e-4

# Funk-Hecke coefficients of the clamped cosine for bands l = 0, 1, 2
# (Ramamoorthi and Hanrahan 2001, equation 8): pi, 2 pi / 3, pi / 4.
_COSINE_LOBE_BANDS = (math.pi, 2.0 * math.pi / 3.0, math.pi / 4.0)

# Material extensions shade_ibl does not light (their switching fields).
_IBL_UNSUPPORTED_EXTENSIONS = (
    "clearcoat",
    "sheen_color",
    "anisotropy_strength",
    "diffuse_transmission",
)


def _as_float(x: ArrayLike) -> Array:
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _is_power_of_two(n: int) -> bool:
    return n >= 1 and not n & (n - 1)


@functools.partial(jax.jit, static_argnames=("num_levels",))
def roughness_to_mip(
    perceptual_roughness: Float[ArrayLike, "*batch"], *, num_levels: int
) -> Float[Array, "*batch"]:
    r"""Mip level of a prefiltered chain for a perceptual roughness (Filament).

    .. math:: \lambda(r) = (M - 1)\,r\,(2 - r), \qquad r \in [0, 1],

    for a chain of ``M = num_levels`` levels: level 0 is the mirror (``r = 0``),
    level ``M - 1`` is ``r = 1``. This is Filament's ``perceptualRoughnessToLod``,
    and the only mapping of the package: :func:`prefilter_specular` fills level
    ``m`` for :math:`r = \lambda^{-1}(m)` (:func:`mip_to_roughness`) and
    :func:`shade_ibl` reads :math:`\lambda(r)`, so a lookup at the roughness of a
    level reads that level exactly. Why this curve and not the linear
    :math:`r\,(M - 1)`: each level halves the texel size, so the level whose
    texels match a lobe of angular width ``w`` is :math:`\log_2 w` + const, and the
    quadratic is Filament's finite-at-0 fit of :math:`\log_2 r + 4` for a
    5-level chain. It climbs twice as fast at small roughness (slope :math:`2(M -
    1)`) and flattens at 1, so moderate roughnesses use coarser levels than the
    linear map (``r = 0.5``: level :math:`0.75 (M - 1)` instead of :math:`0.5 (M -
    1)`), where the texels are about as large as the blur, and the cost of
    prefiltering (the texel count of a level) follows the lobe's width.

    Args:
        perceptual_roughness: Perceptual roughness, clamped to ``[0, 1]``.
        num_levels: Levels of the chain ``M`` (static Python int, ``>= 1``).

    Returns:
        The fractional level :math:`\lambda \in [0, M - 1]`.

    Gradient contract:
        :math:`2 (M - 1)(1 - r)` inside ``[0, 1]``, zero where ``r`` is clamped.

    References:
        Guy, Agopian. "Physically Based Rendering in Filament", section 5.3.4
        (image based lights), and ``shaders/src/light_indirect.fs``
        (``perceptualRoughnessToLod``). https://google.github.io/filament/Filament.html

    Examples:
        >>> float(roughness_to_mip(0.5, num_levels=8))
        5.25
    """
    if num_levels < 1:
        raise ValueError(f"num_levels must be at least 1, got {num_levels}")
    r = jnp.clip(_as_float(perceptual_roughness), 0.0, 1.0)
    return (num_levels - 1) * (r * (2.0 - r))


def _np_mip_to_roughness(level: int, num_levels: int) -> float:
    # Float64 twin of mip_to_roughness for the static levels of the prefilter.
    if num_levels == 1:
        return 0.0
    t = min(max(level / (num_levels - 1), 0.0), 1.0)
    return 1.0 - math.sqrt(1.0 - t)


@functools.partial(jax.jit, static_argnames=("num_levels",))
def mip_to_roughness(
    level: Float[ArrayLike, "*batch"], *, num_levels: int
) -> Float[Array, "*batch"]:
    r"""Perceptual roughness held by a mip level (inverse of :func:`roughness_to_mip`).

    .. math:: r(\lambda) = 1 - \sqrt{1 - \frac{\lambda}{M - 1}}, \qquad \lambda
       \in [0, M - 1]

    (``r = 0`` for a single-level chain, which holds only the mirror).

    Args:
        level: Fractional mip level, clamped to ``[0, M - 1]``.
        num_levels: Levels of the chain ``M`` (static Python int, ``>= 1``).

    Returns:
        The perceptual roughness in ``[0, 1]``.

    Gradient contract:
        :math:`1 / (2 (M - 1) \sqrt{1 - \lambda / (M - 1)})`, unbounded as
        :math:`\lambda \to M - 1`, zero at and beyond the clamps (a safe square
        root: never NaN).

    References:
        Guy, Agopian. "Physically Based Rendering in Filament", section 5.3.4.
        https://google.github.io/filament/Filament.html

    Examples:
        >>> float(mip_to_roughness(5.25, num_levels=8))
        0.5
    """
    if num_levels < 1:
        raise ValueError(f"num_levels must be at least 1, got {num_levels}")
    level = _as_float(level)
    if num_levels == 1:
        return jnp.zeros_like(level)
    t = jnp.clip(level / (num_levels - 1), 0.0, 1.0)
    return 1.0 - _math.safe_sqrt(1.0 - t)


def _source_faces(environment: Any) -> Array:
    # Level 0 of a CubeMap or a (6, S, S, C) array, floating, shape-checked.
    if isinstance(environment, envmap.CubeMap):
        faces = environment.levels[0]
    else:
        faces = _as_float(environment)
    shape = tuple(faces.shape)
    if len(shape) != 4 or shape[0] != 6 or shape[1] != shape[2]:
        raise ValueError(
            f"expected a CubeMap or cube faces of shape (6, size, size, channels), "
            f"got shape {shape}"
        )
    return faces


@functools.partial(jax.jit, static_argnames=("size", "num_levels", "num_samples"))
def _prefilter(
    faces: Array, lod_bias: Array, *, size: int, num_levels: int, num_samples: int
) -> envmap.CubeMap:
    dtype = faces.dtype
    source_size = int(faces.shape[1])
    chain = envmap.build_cube_mips(faces)
    source = envmap.make_cube_map(chain)
    # Level 0 is the mirror: the source itself, box-filtered down to `size`.
    levels = [chain[(source_size // size).bit_length() - 1]]
    points = sampling.hammersley(num_samples, dtype=dtype)
    # Mean solid angle of a source texel (Krivanek and Colbert's Omega_p).
    omega_p = 4.0 * math.pi / (6.0 * source_size * source_size)
    if num_levels == 1:
        return envmap.make_cube_map(levels)
    # Derivation (module docstring): with n = v = R, l = reflect(v, h) for h from
    # the GGX NDF has density p(l) = D(h) / 4 and n.l = 2 (n.h)^2 - 1; the
    # self-normalised estimate of the D (n.l)+ weighted mean of L is
    # sum_i L(l_i) (n.l_i)+ / sum_i (n.l_i)+. The sample set, its weights and its
    # filter levels are the same for every texel of a level: one table per level.
    alpha = jnp.asarray(
        [
            max(_np_mip_to_roughness(m, num_levels), brdf.MIN_PERCEPTUAL_ROUGHNESS) ** 2
            for m in range(1, num_levels)
        ],
        dtype,
    )[:, None]
    h = sampling.sample_ggx_ndf(points[None, :, :], alpha)
    hx, hy, n_dot_h = h[..., 0], h[..., 1], h[..., 2]
    n_dot_l = 2.0 * n_dot_h * n_dot_h - 1.0
    l_local = jnp.stack([2.0 * n_dot_h * hx, 2.0 * n_dot_h * hy, n_dot_l], axis=-1)
    weight = jnp.maximum(n_dot_l, 0.0)
    weight = weight / jnp.sum(weight, axis=-1, keepdims=True)
    d = brdf.ndf_ggx(n_dot_h, alpha, sin2_theta_h=hx * hx + hy * hy)
    # Filtered importance sampling: Omega_s = 1 / (N p(l)) = 4 / (N D).
    omega_s = 4.0 / (num_samples * d)
    lod = jnp.maximum(0.5 * jnp.log2(omega_s / omega_p) + lod_bias, 0.0)
    # Every texel of levels 1.. in one vectorised loop (one program body to
    # compile, whatever the number of levels), each with its level's table.
    sizes = [size >> m for m in range(1, num_levels)]
    directions = jnp.concatenate(
        [envmap.cube_texel_directions(s, dtype=dtype).reshape(-1, 3) for s in sizes]
    )
    table_index = jnp.asarray(
        np.repeat(np.arange(len(sizes)), [6 * s * s for s in sizes]), jnp.int32
    )

    def texel(args: tuple[Array, Array]) -> Array:
        n, i = args
        t, b = _math.orthonormal_basis(n)
        local = l_local[i]
        world = (
            local[:, :1] * t[None, :]
            + local[:, 1:2] * b[None, :]
            + local[:, 2:] * n[None, :]
        )
        return weight[i] @ envmap.lookup_cube_trilinear(source, world, lod[i])

    out = jax.lax.map(
        texel,
        (directions, table_index),
        batch_size=min(_PREFILTER_CHUNK, int(directions.shape[0])),
    )
    offsets = np.cumsum([0] + [6 * s * s for s in sizes])
    for s, start in zip(sizes, offsets[:-1], strict=True):
        levels.append(out[start : start + 6 * s * s].reshape(6, s, s, -1))
    return envmap.make_cube_map(levels)


def prefilter_specular(
    environment: envmap.CubeMap
    | Float[ArrayLike, "6 source_size source_size channels"],
    *,
    size: int = 128,
    num_levels: int | None = None,
    num_samples: int = 64,
    lod_bias: Float[ArrayLike, ""] | float = 1.0,
) -> envmap.CubeMap:
    r"""Prefiltered specular radiance: a mip chain convolved with GGX lobes.

    Level ``m`` holds, at its texel directions ``R``,

    .. math:: \bar L_m(R) = \frac{\int L(l)\,D_{\alpha_m}(h)\,(n\cdot l)^+\,
       d\omega_l}{\int D_{\alpha_m}(h)\,(n\cdot l)^+\,d\omega_l}\Bigg|_{n = v = R}
       \approx \frac{\sum_i L_{\lambda_i}(l_i)\,(n\cdot l_i)^+}{\sum_i (n\cdot
       l_i)^+},

    with :math:`\alpha_m` the GGX width of the perceptual roughness
    :math:`r_m` = :func:`mip_to_roughness` ``(m)`` (so :func:`roughness_to_mip`
    finds it again), estimated with ``num_samples`` Hammersley points mapped to
    GGX half vectors (:func:`jaxpbr.sampling.sample_ggx_ndf`), the samples
    weighted by ``n.l`` as Karis (2013) does, and each sample read trilinearly
    (:func:`jaxpbr.envmap.lookup_cube_trilinear`) from the source's box mip chain
    at the filtered-importance-sampling level :math:`\lambda_i = \max(0,
    \frac{1}{2}\log_2(\Omega_s / \Omega_p) + b)` of Krivanek and Colbert (2008)
    (derivation in the module docstring). Level 0 is the mirror: the source
    itself (box-filtered to ``size`` if larger). **Assumption n = v = R**: the
    kernel is the head-on lobe, rotationally symmetric about ``R``; it cannot
    reproduce the stretched, off-specular reflections of rough surfaces at
    grazing view (module docstring). Cost: one jitted program per set of options
    and source shape; ``num_samples`` trilinear lookups per texel of levels 1 and
    up (a third of level 0's texel count in all), vectorised over texels in
    chunks, the sample set shared by all texels of a level.

    Args:
        environment: The source cube map (its level 0 is used, its own mips are
            rebuilt by box filtering) or its ``(6, S, S, channels)`` faces; ``S``
            a power of two, ``>= size``.
        size: Face size of level 0 of the result, a power of two (static).
        num_levels: Levels of the result (static); ``None`` (default) is the full
            chain down to ``1 x 1`` (``log2(size) + 1`` levels).
        num_samples: GGX samples per texel (static).
        lod_bias: Bias ``b`` of the filtered-importance-sampling level, in mip
            levels (Krivanek and Colbert's 1; larger blurs more, 0 aliases more).

    Returns:
        A :class:`jaxpbr.envmap.CubeMap` with ``num_levels`` levels of sizes
        ``size / 2^m``, the source's dtype and channels. A constant environment
        gives the same constant at every level (the estimator is self-normalised).

    Raises:
        ValueError: For a source that is not a cube map, sizes that are not powers
            of two, ``S < size``, ``num_levels`` outside ``[1, log2(size) + 1]`` or
            ``num_samples < 1``.

    Gradient contract:
        Linear in the source texels (gradients are the sample weights times the
        trilinear weights, finite everywhere). ``lod_bias`` is traced (changing
        it does not recompile) and gets the trilinear blend's slope; the static
        options have none.

    References:
        Karis. "Real Shading in Unreal Engine 4". SIGGRAPH 2013 course "Physically
        Based Shading in Theory and Practice" (split sum, n = v = R, the n.l
        weight). https://blog.selfshadow.com/publications/s2013-shading-course/

        Krivanek, Colbert. "Real-time Shading with Filtered Importance Sampling".
        Computer Graphics Forum 27(4) (EGSR), 2008.
        https://doi.org/10.1111/j.1467-8659.2008.01253.x

        Guy, Agopian. "Physically Based Rendering in Filament", section 5.3.4.
        https://google.github.io/filament/Filament.html

    Examples:
        >>> cube = prefilter_specular(jnp.ones((6, 8, 8, 3)), size=8, num_samples=16)
        >>> cube.num_levels, [round(float(x.max()), 5) for x in cube.levels]
        (4, [1.0, 1.0, 1.0, 1.0])
    """
    faces = _source_faces(environment)
    source_size = int(faces.shape[1])
    if not _is_power_of_two(size):
        raise ValueError(f"size must be a power of two, got {size}")
    if not _is_power_of_two(source_size) or source_size < size:
        raise ValueError(
            f"the source face size must be a power of two >= size ({size}), got "
            f"{source_size}"
        )
    full = size.bit_length()
    if num_levels is None:
        num_levels = full
    if not 1 <= num_levels <= full:
        raise ValueError(
            f"num_levels must be in [1, {full}] for size {size}, got {num_levels}"
        )
    if num_samples < 1:
        raise ValueError(f"num_samples must be positive, got {num_samples}")
    # lod_bias is traced (one program for every bias), the sizes are static.
    return _prefilter(
        faces,
        jnp.asarray(lod_bias, faces.dtype),
        size=size,
        num_levels=num_levels,
        num_samples=num_samples,
    )


def _environment_texels(environment: Any) -> tuple[Array, Array, Array]:
    """``(directions (K, 3), solid angles (K,), values (K, C))`` of every texel.

    Accepts a :class:`jaxpbr.envmap.CubeMap` (level 0), cube faces ``(6, S, S,
    C)`` or an equirectangular map ``(H, 2 H, C)``.
    """
    if isinstance(environment, envmap.CubeMap):
        image = environment.levels[0]
    else:
        image = _as_float(environment)
    dtype = image.dtype
    shape = tuple(image.shape)
    if len(shape) == 4 and shape[0] == 6 and shape[1] == shape[2]:
        directions = envmap.cube_texel_directions(shape[1], dtype=dtype)
        weights = envmap.cube_texel_solid_angles(shape[1], dtype=dtype)
    elif len(shape) == 3 and shape[1] == 2 * shape[0]:
        directions = envmap.equirect_texel_directions(shape[0], dtype=dtype)
        weights = envmap.equirect_texel_solid_angles(shape[0], dtype=dtype)
    else:
        raise ValueError(
            "expected a CubeMap, cube faces (6, size, size, channels) or an "
            f"equirectangular map (height, 2 height, channels), got shape {shape}"
        )
    channels = shape[-1]
    return (
        directions.reshape(-1, 3),
        weights.reshape(-1),
        image.reshape(-1, channels),
    )


@jax.jit
def sh_basis(direction: Float[ArrayLike, "*batch 3"]) -> Float[Array, "*batch 9"]:
    r"""The 9 real spherical harmonics of bands ``l <= 2`` at unit directions.

    With :math:`(x, y, z)` the world coordinates of the direction, in the order
    ``k = l (l + 1) + m``:

    .. math:: Y_{00} = \tfrac{1}{2}\sqrt{\tfrac{1}{\pi}}, \quad (Y_{1,-1},
       Y_{10}, Y_{11}) = \sqrt{\tfrac{3}{4\pi}}\,(y, z, x), \quad (Y_{2,-2},
       Y_{2,-1}, Y_{21}) = \tfrac{1}{2}\sqrt{\tfrac{15}{\pi}}\,(xy, yz, xz),

    .. math:: Y_{20} = \tfrac{1}{4}\sqrt{\tfrac{5}{\pi}}\,(3z^2 - 1), \qquad
       Y_{22} = \tfrac{1}{4}\sqrt{\tfrac{15}{\pi}}\,(x^2 - y^2),

    orthonormal on the sphere (Ramamoorthi and Hanrahan's equation 3; their
    polar axis is ``z``). The basis is written in the world's Cartesian
    coordinates whatever the up axis (+y here): projection and evaluation share
    it, so irradiance does not depend on that choice.

    Args:
        direction: Unit direction, world frame.

    Returns:
        The 9 basis values, last axis in the order above.

    References:
        Ramamoorthi, Hanrahan. "An Efficient Representation for Irradiance
        Environment Maps". SIGGRAPH 2001. https://doi.org/10.1145/383259.383317

        Sloan. "Stupid Spherical Harmonics (SH) Tricks". GDC 2008, appendix A2.

    Examples:
        >>> [round(c, 4) for c in sh_basis(jnp.array([0.0, 0.0, 1.0])).tolist()]
        [0.2821, 0.0, 0.4886, 0.0, 0.0, 0.0, 0.6308, 0.0, 0.0]
    """
    return jnp.stack(_sh_terms(_as_float(direction)), axis=-1)


def _sh_terms(d: Array) -> list[Array]:
    # The 9 basis functions of sh_basis as separate arrays (see its formulas).
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    c0 = 0.5 * math.sqrt(1.0 / math.pi)
    c1 = math.sqrt(3.0 / (4.0 * math.pi))
    c2 = 0.5 * math.sqrt(15.0 / math.pi)
    c20 = 0.25 * math.sqrt(5.0 / math.pi)
    c22 = 0.25 * math.sqrt(15.0 / math.pi)
    return [
        jnp.full_like(x, c0),
        c1 * y,
        c1 * z,
        c1 * x,
        c2 * x * y,
        c2 * y * z,
        c20 * (3.0 * z * z - 1.0),
        c2 * x * z,
        c22 * (x * x - y * y),
    ]


def sh_project(
    environment: envmap.CubeMap
    | Float[ArrayLike, "6 size size channels"]
    | Float[ArrayLike, "height width channels"],
) -> Float[Array, "9 channels"]:
    r"""Projects an environment onto the 9 real spherical harmonics ``l <= 2``.

    .. math:: L_{lm} = \sum_k L_k\,Y_{lm}(\omega_k)\,\Delta\Omega_k

    over every texel ``k``, at its centre :math:`\omega_k`, weighted by its exact
    solid angle (:func:`jaxpbr.envmap.cube_texel_solid_angles`,
    :func:`jaxpbr.envmap.equirect_texel_solid_angles`): the projection of the
    piecewise-constant map up to the variation of :math:`Y_{lm}` inside a texel
    (:math:`O(\Delta\theta^2)`).

    Args:
        environment: A cube map (level 0), cube faces ``(6, S, S, C)`` or an
            equirectangular map ``(H, 2 H, C)``, linear radiance.

    Returns:
        Coefficients ``(9, channels)`` in the order of :func:`sh_basis`, the
        map's dtype.

    Gradient contract:
        Linear in the texel values; the directions and weights are constants.

    References:
        Ramamoorthi, Hanrahan. "An Efficient Representation for Irradiance
        Environment Maps". SIGGRAPH 2001. https://doi.org/10.1145/383259.383317

    Examples:
        >>> coefficients = sh_project(jnp.ones((16, 32, 3)))
        >>> round(float(coefficients[0, 0]), 4)  # 4 pi Y_00 = 2 sqrt(pi)
        3.5449
    """
    directions, weights, values = _environment_texels(environment)
    basis = sh_basis(directions) * weights[:, None]
    return jnp.einsum("kj,kc->jc", basis, values)


@dataclasses.dataclass(frozen=True)
class SHLighting:
    r"""Irradiance as 9 SH coefficients plus the brightest texels, exactly (a pytree).

    :func:`sh_project_with_lights` splits an environment ``L = L_b + L_r`` into
    its ``K`` brightest texels ``L_b`` and the rest ``L_r``; ``L_r`` is projected
    on spherical harmonics and each texel of ``L_b`` kept as a directional light
    of irradiance :math:`E_k = L_k\,\Delta\Omega_k` at normal incidence, so that

    .. math:: E(n) = \sum_{l \le 2} \hat A_l \sum_m L^r_{lm} Y_{lm}(n) + \sum_k
       E_k \max(n\cdot\omega_k, 0).

    The second sum is the exact texel sum of :func:`irradiance_reference` over
    those texels: the SH truncation error (the ringing around a sun's terminator)
    is left only on the dimmer rest of the map. All fields are leaves.

    Attributes:
        coefficients: SH coefficients of the rest, ``(9, channels)``.
        light_directions: Unit directions of the extracted texels, ``(K, 3)``.
        light_irradiance: Their irradiance at normal incidence, ``(K, channels)``.
    """

    coefficients: Float[Array, "9 channels"]
    light_directions: Float[Array, "num_lights 3"]
    light_irradiance: Float[Array, "num_lights channels"]


jax.tree_util.register_dataclass(
    SHLighting,
    data_fields=["coefficients", "light_directions", "light_irradiance"],
    meta_fields=[],
)


def sh_project_with_lights(
    environment: envmap.CubeMap
    | Float[ArrayLike, "6 size size channels"]
    | Float[ArrayLike, "height width channels"],
    *,
    num_lights: int = 32,
) -> SHLighting:
    r"""SH irradiance with the ``num_lights`` brightest texels taken out, exactly.

    The texels of largest power (Rec. 709 luminance of ``L_k`` times
    :math:`\Delta\Omega_k` for RGB maps, the channel mean otherwise) become
    directional lights and the remaining map is projected by :func:`sh_project`
    (:class:`SHLighting`). Nine coefficients cannot follow the sharp terminator
    that a sun or a lamp puts on the irradiance; on the maps in
    ``shared/data`` (64 x 32, 32 lights) this cuts the mean error relative to
    the mean irradiance from up to 12 % to under 1 % (docs/results.md). The
    texels are those of the map as given: at a high resolution a sun spans more
    texels, so project a downsampled map (irradiance is a low-pass quantity).

    Args:
        environment: A cube map (level 0), cube faces ``(6, S, S, C)`` or an
            equirectangular map ``(H, 2 H, C)``, linear radiance.
        num_lights: Texels ``K`` to extract (static; ``0 < K <`` texel count).

    Returns:
        The split lighting, for :func:`sh_irradiance` and :func:`shade_ibl`.

    Raises:
        ValueError: If ``num_lights`` is not in ``[1, number of texels)``.

    Gradient contract:
        Linear in the texel values for a fixed choice of texels; the choice
        (a top-k) carries no gradient.

    References:
        Ramamoorthi, Hanrahan. "An Efficient Representation for Irradiance
        Environment Maps". SIGGRAPH 2001. https://doi.org/10.1145/383259.383317

        Sloan. "Stupid Spherical Harmonics (SH) Tricks". GDC 2008, section 7
        (extracting a directional light from SH lighting).

    Examples:
        >>> sun = jnp.ones((16, 32, 3)).at[4, 10].set(500.0)
        >>> lighting = sh_project_with_lights(sun, num_lights=1)
        >>> lighting.light_directions.shape, lighting.coefficients.shape
        ((1, 3), (9, 3))
    """
    directions, weights, values = _environment_texels(environment)
    count = int(weights.shape[0])
    if not 0 < num_lights < count:
        raise ValueError(
            f"num_lights must be in [1, {count}) for this map, got {num_lights}"
        )
    if values.shape[-1] == 3:
        level = color.luminance(values)
    else:
        level = jnp.mean(values, axis=-1)
    _, index = jax.lax.top_k(jax.lax.stop_gradient(level * weights), num_lights)
    rest = values.at[index].set(0.0)
    basis = sh_basis(directions) * weights[:, None]
    return SHLighting(
        coefficients=jnp.einsum("kj,kc->jc", basis, rest),
        light_directions=directions[index],
        light_irradiance=values[index] * weights[index, None],
    )


@jax.jit
def sh_irradiance(
    coefficients: Float[ArrayLike, "9 channels"] | SHLighting,
    n: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch channels"]:
    r"""Irradiance from 9 spherical-harmonic coefficients (Ramamoorthi-Hanrahan).

    .. math:: E(n) = \sum_{l=0}^{2} \hat A_l \sum_{m=-l}^{l} L_{lm}\,Y_{lm}(n),
       \qquad \hat A_0 = \pi,\ \hat A_1 = \frac{2\pi}{3},\ \hat A_2 = \frac{\pi}{4},

    the clamped-cosine convolution of the band-limited environment (Funk-Hecke;
    module docstring), plus, for an :class:`SHLighting`, the exact sum over its
    extracted texels. Not clamped: ringing can make it negative behind a single
    bright source (:func:`shade_ibl` clamps at 0).

    Args:
        coefficients: From :func:`sh_project`, or an :class:`SHLighting` from
            :func:`sh_project_with_lights`.
        n: Unit normal, world frame.

    Returns:
        Irradiance (radiance times sr) per channel.

    Gradient contract:
        Linear in ``coefficients``, polynomial (degree 2) in ``n``.

    References:
        Ramamoorthi, Hanrahan. "An Efficient Representation for Irradiance
        Environment Maps", equations 7-8. SIGGRAPH 2001.
        https://doi.org/10.1145/383259.383317

    Examples:
        >>> coefficients = sh_project(jnp.ones((6, 8, 8, 3)))  # constant cube
        >>> e = sh_irradiance(coefficients, jnp.array([0.0, 1.0, 0.0]))
        >>> round(float(e[0]), 4)  # pi (exact: the cube's texels are symmetric)
        3.1416
    """
    lights = None
    if isinstance(coefficients, SHLighting):
        lights = coefficients
        coefficients = lights.coefficients
    coefficients = _as_float(coefficients)
    n = _as_float(n).astype(coefficients.dtype)
    bands = np.repeat(np.asarray(_COSINE_LOBE_BANDS), [1, 3, 5])
    scaled = coefficients * jnp.asarray(bands, coefficients.dtype)[:, None]
    # Nine multiply-adds per channel, not an einsum: XLA's CPU backend would
    # materialise the (pixels, 9) basis and call a skinny matrix product, 23x
    # slower on a 1024 x 1024 G-buffer (benchmarks/bench_ibl.py).
    unit = (1,) * (n.ndim - 1)
    e = sum(
        (
            t[..., None] * scaled[j].reshape(*unit, -1)
            for j, t in enumerate(_sh_terms(n))
        ),
        start=jnp.zeros((), coefficients.dtype),
    )
    if lights is not None:
        cosines = jnp.maximum(
            jnp.einsum("...i,ki->...k", n, lights.light_directions), 0.0
        )
        e = e + jnp.einsum("...k,kc->...c", cosines, lights.light_irradiance)
    return e


def _irradiance_sum(
    directions: Array, weights: Array, values: Array, n: Array
) -> Array:
    # E(n) = sum_k L_k max(n . w_k, 0) dOmega_k for (B, 3) normals, in chunks of
    # normals whose (chunk, K) cosine matrix stays within _IRRADIANCE_CHUNK_ELEMENTS.
    radiance = values * weights[:, None]

    def one(normal: Array) -> Array:
        return jnp.maximum(directions @ normal, 0.0) @ radiance

    count = int(n.shape[0])
    batch = max(1, min(count, _IRRADIANCE_CHUNK_ELEMENTS // int(directions.shape[0])))
    return jax.lax.map(one, n, batch_size=batch)


def irradiance_reference(
    environment: envmap.CubeMap
    | Float[ArrayLike, "6 size size channels"]
    | Float[ArrayLike, "height width channels"],
    n: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch channels"]:
    r"""Exact irradiance of a texel map: the direct sum over all texels.

    .. math:: E(n) = \sum_k L_k\,\max(n\cdot\omega_k, 0)\,\Delta\Omega_k

    with texel centres :math:`\omega_k` and exact solid angles
    :math:`\Delta\Omega_k`: the cosine convolution of the piecewise-constant map,
    up to the clamp's kink inside the texels that straddle the horizon of ``n``.
    The ground truth of :func:`sh_irradiance` and :func:`irradiance_cube`. Costs
    ``K`` multiply-adds per normal and channel (``K`` texels), in chunks; use a
    downsampled map (irradiance is a low-pass quantity, see
    :func:`irradiance_cube`) for many normals.

    Args:
        environment: A cube map (level 0), cube faces ``(6, S, S, C)`` or an
            equirectangular map ``(H, 2 H, C)``, linear radiance.
        n: Unit normal, world frame.

    Returns:
        Irradiance (radiance times sr) per channel, the map's dtype.

    Gradient contract:
        Linear in the texel values; piecewise linear in ``n`` (kinks where a texel
        centre crosses the horizon of ``n``).

    References:
        Ramamoorthi, Hanrahan. "An Efficient Representation for Irradiance
        Environment Maps" (the irradiance integral, equation 1). SIGGRAPH 2001.
        https://doi.org/10.1145/383259.383317

    Examples:
        >>> e = irradiance_reference(jnp.ones((32, 64, 3)), jnp.array([0.6, 0.8, 0.0]))
        >>> round(float(e[0]), 3)  # pi for a unit constant environment
        3.142
    """
    directions, weights, values = _environment_texels(environment)
    n = _as_float(n).astype(values.dtype)
    batch = n.shape[:-1]
    out = _irradiance_sum(directions, weights, values, n.reshape(-1, 3))
    return out.reshape(*batch, values.shape[-1])


def _downsample_equirect(image: Array, height: int) -> Array:
    # Solid-angle-weighted block average of an equirectangular map (rows of one
    # block have different solid angles, so a plain box filter would be biased
    # towards the poles).
    h, w, c = image.shape
    f = h // height
    row = envmap.equirect_texel_solid_angles(h, dtype=image.dtype)[:, 0]
    weighted = (image * row[:, None, None]).reshape(height, f, w // f, f, c)
    total = jnp.sum(row.reshape(height, f), axis=1) * f
    return jnp.sum(weighted, axis=(1, 3)) / total[:, None, None]


def irradiance_cube(
    environment: envmap.CubeMap
    | Float[ArrayLike, "6 source_size source_size channels"]
    | Float[ArrayLike, "height width channels"],
    *,
    size: int = 32,
    source_size: int = 32,
) -> envmap.CubeMap:
    r"""Cosine-convolved (irradiance) cube map, by exact summation over texels.

    .. math:: E_{f,i,j} = \sum_k \bar L_k\,\max(\omega_{f,i,j}\cdot\omega_k, 0)\,
       \Delta\Omega_k

    at the output texel centres :math:`\omega_{f,i,j}`, over the texels ``k`` of
    the environment first reduced to ``source_size`` (cube faces: box mips;
    equirectangular maps: solid-angle-weighted block means, to height
    ``source_size``). Exact summation rather than cosine importance sampling:
    deterministic and noise-free, exact for the reduced map, and cheap at these
    sizes (``6 size^2 x K`` multiply-adds, ``K = 6 source_size^2``). Reducing the
    source first barely changes the result because irradiance is a low-pass
    quantity: the clamped cosine's spherical-harmonic coefficients fall as
    :math:`l^{-5/2}` and a box of ``t`` radians attenuates band ``l`` by about
    :math:`1 - (l t)^2 / 24`, so the bands that matter (``l <= 4``) change by
    under 1 % for 32-texel faces (``t = pi / 64``).

    Args:
        environment: A cube map (level 0), cube faces ``(6, S, S, C)`` or an
            equirectangular map ``(H, 2 H, C)``, linear radiance. ``S`` (or ``H``)
            must be ``source_size`` times a power of two, or smaller than
            ``source_size`` (then used as it is).
        size: Face size of the result (static).
        source_size: Face size (cube) or height (equirectangular) the source is
            reduced to before summation (static).

    Returns:
        A one-level :class:`jaxpbr.envmap.CubeMap` of irradiance (radiance times
        sr), read with :func:`jaxpbr.envmap.lookup_cube`; the map's dtype.

    Raises:
        ValueError: For an unknown layout or sizes that cannot be reduced.

    Gradient contract:
        Linear in the texel values.

    References:
        Ramamoorthi, Hanrahan. "An Efficient Representation for Irradiance
        Environment Maps". SIGGRAPH 2001. https://doi.org/10.1145/383259.383317

        Guy, Agopian. "Physically Based Rendering in Filament", section 5.3.4.3
        (irradiance). https://google.github.io/filament/Filament.html

    Examples:
        >>> cube = irradiance_cube(jnp.ones((6, 64, 64, 3)), size=4)  # sums 32^2 faces
        >>> round(float(envmap.lookup_cube(cube, jnp.array([1.0, 0.0, 0.0]))[0]), 3)
        3.142
    """
    if size < 1 or source_size < 1:
        raise ValueError(
            f"size and source_size must be positive, got {size}, {source_size}"
        )
    if isinstance(environment, envmap.CubeMap):
        image = environment.levels[0]
    else:
        image = _as_float(environment)
    shape = tuple(image.shape)
    is_cube = len(shape) == 4 and shape[0] == 6
    extent = shape[1] if len(shape) in (3, 4) else 0
    if extent > source_size:
        factor = extent // source_size
        if extent % source_size or not _is_power_of_two(factor):
            raise ValueError(
                f"the source size {extent} must be source_size ({source_size}) "
                "times a power of two"
            )
        if is_cube:
            image = envmap.build_cube_mips(image, num_levels=factor.bit_length())[-1]
        elif len(shape) == 3 and shape[1] == 2 * shape[0]:
            image = _downsample_equirect(image, source_size)
    directions, weights, values = _environment_texels(image)
    out = _irradiance_sum(
        directions,
        weights,
        values,
        envmap.cube_texel_directions(size, dtype=values.dtype).reshape(-1, 3),
    )
    return envmap.make_cube_map(out.reshape(6, size, size, values.shape[-1]))


@jax.jit
def specular_dominant_direction(
    n: Float[ArrayLike, "*#batch 3"],
    r: Float[ArrayLike, "*#batch 3"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 3"]:
    r"""Filament's dominant direction: the reflection bent towards the normal.

    .. math:: R' = \frac{\operatorname{lerp}(R, n, \alpha^2)}{\lVert
       \operatorname{lerp}(R, n, \alpha^2)\rVert}

    Filament's ``getSpecularDominantDirection(n, r, roughness)`` = ``mix(r, n,
    roughness * roughness)`` with ``roughness`` = :math:`\alpha` (its
    ``pixel.roughness``, perceptual roughness squared), as ``getReflectedVector``
    calls it; normalised here (Filament leaves it to the cube-map lookup). The
    peak of :math:`f\,(n\cdot l)` moves from the mirror direction towards ``n``
    as the lobe widens (the off-specular peak, from masking and the cosine);
    Lagarde and de Rousiers fitted a similar lerp to that peak.

    Args:
        n: Unit normal.
        r: Unit mirror direction ``reflect(-v, n)``.
        alpha: GGX width (:func:`jaxpbr.brdf.perceptual_roughness_to_alpha`).

    Returns:
        Unit direction; ``R`` at :math:`\alpha = 0`, ``n`` at :math:`\alpha = 1`.

    Gradient contract:
        Smooth in all inputs (a safe normalisation: finite where the lerp is 0).

    References:
        Guy, Agopian. "Physically Based Rendering in Filament", section 5.3.4 and
        ``shaders/src/light_indirect.fs`` (``getSpecularDominantDirection``,
        ``getReflectedVector``). https://google.github.io/filament/Filament.html

        Lagarde, de Rousiers. "Moving Frostbite to Physically Based Rendering
        3.0" (the dominant direction of the specular lobe). SIGGRAPH 2014
        course notes.
        https://www.ea.com/frostbite/news/moving-frostbite-to-pb

    Examples:
        >>> n, r = jnp.array([0.0, 1.0, 0.0]), jnp.array([1.0, 0.0, 0.0])
        >>> [round(c, 4) for c in specular_dominant_direction(n, r, 0.5).tolist()]
        [0.9487, 0.3162, 0.0]
    """
    n = _as_float(n)
    r = _as_float(r)
    alpha = _as_float(alpha)
    batch = jnp.broadcast_shapes(n.shape[:-1], r.shape[:-1], alpha.shape)
    n = jnp.broadcast_to(n, (*batch, 3))
    r = jnp.broadcast_to(r, (*batch, 3))
    a2 = jnp.broadcast_to(alpha * alpha, batch)[..., None]
    return safe_normalize(r + a2 * (n - r))


@jax.jit
def horizon_occlusion(
    r: Float[ArrayLike, "*#batch 3"], n: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch"]:
    r"""Horizon fading of reflections that point below the surface (Russell).

    .. math:: h = \min(1 + R\cdot n, 1)^2

    Filament's listing for section 5.6.2.1: 1 for reflection directions above the
    tangent plane of ``n``, falling to 0 as ``R`` turns straight into the
    surface. With ``n`` the shading normal and ``R = reflect(-v, n)`` it fades the
    reflection of a normal-mapped surface viewed from behind its normal
    (``R . n = n . v < 0``); pass the geometric normal for the light leaking that
    Russell describes.

    Args:
        r: Unit reflection (or dominant) direction.
        n: Unit normal the horizon belongs to.

    Returns:
        The factor in ``[0, 1]``.

    Gradient contract:
        :math:`2 (1 + R\cdot n)` times the dot's gradient below the horizon, zero
        above (the ``min``).

    References:
        Russell. "Horizon Occlusion for Normal Mapped Reflections". Marmoset blog,
        2015. https://marmoset.co/posts/horizon-occlusion-for-normal-mapped-reflections/

        Guy, Agopian. "Physically Based Rendering in Filament", section 5.6.2.1
        (horizon specular occlusion). https://google.github.io/filament/Filament.html

    Examples:
        >>> r = jnp.array([0.8, -0.6, 0.0])
        >>> round(float(horizon_occlusion(r, jnp.array([0.0, 1.0, 0.0]))), 4)
        0.16
    """
    h = jnp.minimum(1.0 + dot(_as_float(r), _as_float(n)), 1.0)
    return h * h


@jax.jit
def specular_occlusion_lagarde2014(
    n_dot_v: Float[ArrayLike, "*#batch"],
    ambient_occlusion: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Lagarde and de Rousiers' specular occlusion derived from ambient occlusion.

    .. math:: s = \operatorname{saturate}\big((n\cdot v + a)^{2^{-16\alpha - 1}}
       - 1 + a\big)

    A fit that equals the ambient occlusion ``a`` for rough surfaces and lets
    smooth ones seen head-on reflect more (their narrow lobe escapes through the
    unoccluded cone); Filament's ``SpecularAO_Lagarde`` with ``roughness`` =
    :math:`\alpha`. ``a = 1`` gives 1 and ``a = 0`` gives 0 exactly.

    Args:
        n_dot_v: Cosine of the view direction, clamped to ``[1e-4, 1]``.
        ambient_occlusion: Ambient occlusion (visibility) in ``[0, 1]``.
        alpha: GGX width (perceptual roughness squared).

    Returns:
        The specular visibility in ``[0, 1]``.

    Gradient contract:
        Smooth inside ``(0, 1)``, zero where the saturate clamps; the clamp of
        ``n_dot_v`` keeps the power's base positive (finite everywhere).

    References:
        Lagarde, de Rousiers. "Moving Frostbite to Physically Based Rendering
        3.0" (specular occlusion from ambient occlusion). SIGGRAPH 2014 course
        notes.
        https://www.ea.com/frostbite/news/moving-frostbite-to-pb

        Guy, Agopian. "Physically Based Rendering in Filament", section 5.6.2
        (specular occlusion). https://google.github.io/filament/Filament.html

    Examples:
        >>> round(float(specular_occlusion_lagarde2014(1.0, 0.5, 0.25)), 4)
        0.5128
    """
    n_dot_v = jnp.clip(_as_float(n_dot_v), _MIN_N_DOT_V, 1.0)
    ao = _as_float(ambient_occlusion)
    alpha = _as_float(alpha)
    power = jnp.exp2(-16.0 * alpha - 1.0)
    # n.v >= 1e-4 and ao >= 0 keep the base positive.
    base = jnp.maximum(n_dot_v + ao, _MIN_N_DOT_V)
    return jnp.clip(base**power - 1.0 + ao, 0.0, 1.0)


def shade_ibl(
    material: brdf.MetallicRoughnessMaterial | brdf.SpecularGlossinessMaterial,
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
    *,
    prefiltered: envmap.CubeMap,
    irradiance: envmap.CubeMap | SHLighting | Float[ArrayLike, "9 3"],
    dfg_table: DFGTable,
    multiple_scattering: str = "none",
    dominant_direction: bool = True,
    horizon: bool = True,
    specular_occlusion: Float[ArrayLike, "*#batch"] | None = None,
    diffuse_occlusion: Float[ArrayLike, "*#batch"] | None = None,
) -> Float[Array, "*batch 3"]:
    r"""Outgoing radiance under an environment by the split-sum approximation.

    .. math:: L_o = \frac{c_{diff}}{\pi}\,E(n)\,o_d + \bar L\big(R',\ \lambda(r)
       \big)\,E_{spec}(n\cdot v, r)\,h(R', n)\,s(n\cdot v, a, \alpha)

    with the Filament mix of the material (:math:`c_{diff} = (1 - m)\,c`,
    :math:`f_0 = (1 - m) f_{0,diel} + m\,c`, :math:`f_{90} = (1 - m) f_{90,diel} +
    m`, as :func:`jaxpbr.brdf.evaluate` with ``mixing="filament"`` and the Lambert
    diffuse term); the irradiance :math:`E(n)` from SH coefficients
    (:func:`sh_irradiance`, clamped at 0) or an irradiance cube
    (:func:`irradiance_cube`); the prefiltered radiance :math:`\bar L`
    (:func:`prefilter_specular`) read trilinearly at :func:`roughness_to_mip`;
    :math:`E_{spec} = f_0\,\mathrm{scale} + f_{90}\,\mathrm{bias}`, compensated
    for multiple scattering as :func:`specular_albedo` (so that a white furnace
    gives :math:`L` times the albedo of the lobe ``brdf.evaluate`` uses with the
    same option); :math:`R'` = :func:`specular_dominant_direction` of
    :math:`R = \mathrm{reflect}(-v, n)` or ``R`` itself; :math:`h` =
    :func:`horizon_occlusion` or 1; :math:`s` =
    :func:`specular_occlusion_lagarde2014` of the ambient occlusion ``a`` or 1;
    :math:`o_d` the diffuse occlusion or 1.

    The split sum is exact for a constant environment (up to the tables'
    accuracy) and otherwise assumes ``n = v = R`` in the prefilter (see
    :func:`prefilter_specular`). Extensions (clearcoat, sheen, anisotropy,
    diffuse transmission) are not handled and raise ``ValueError``.

    Args:
        material: A metallic-roughness (or specular-glossiness, converted)
            material without extensions.
        n: Unit shading normal, world frame.
        v: Unit direction towards the viewer.
        prefiltered: From :func:`prefilter_specular` (RGB).
        irradiance: SH coefficients ``(9, 3)`` (:func:`sh_project`), an
            :class:`SHLighting` (:func:`sh_project_with_lights`) or an
            irradiance cube map (:func:`irradiance_cube`).
        dfg_table: From :func:`dfg_lut`.
        multiple_scattering: Name in :data:`jaxpbr.brdf.MULTIPLE_SCATTERING_MODES`.
        dominant_direction: Whether to bend the lookup towards ``n``.
        horizon: Whether to fade reflections below the horizon of ``n``.
        specular_occlusion: Ambient occlusion in ``[0, 1]`` from which Lagarde's
            specular occlusion is derived; ``None`` = unoccluded.
        diffuse_occlusion: Factor of the diffuse term in ``[0, 1]`` (usually the
            same ambient occlusion); ``None`` = 1.

    Returns:
        RGB outgoing radiance, in the units of the environment.

    Raises:
        ValueError: For an unknown ``multiple_scattering`` name, a material with
            extensions, or a prefiltered map that is not RGB.

    Gradient contract:
        Differentiable in the material (through the DFG lookups, the mip level and
        the dominant direction), in ``n`` and ``v`` (through the lookups:
        piecewise smooth), and linear in the prefiltered and irradiance data (so
        through :func:`prefilter_specular` and :func:`sh_project` in the
        environment). Zero where clamped: ``n.v`` below 1e-4, perceptual
        roughness below :data:`jaxpbr.brdf.MIN_PERCEPTUAL_ROUGHNESS` in the
        tables, negative SH irradiance.

    References:
        Karis. "Real Shading in Unreal Engine 4". SIGGRAPH 2013 course notes.
        https://blog.selfshadow.com/publications/s2013-shading-course/

        Guy, Agopian. "Physically Based Rendering in Filament", sections 5.3.4
        (image based lights) and 5.6 (occlusion).
        https://google.github.io/filament/Filament.html

        Lagarde, de Rousiers. "Moving Frostbite to Physically Based Rendering
        3.0". SIGGRAPH 2014 course notes.
        https://www.ea.com/frostbite/news/moving-frostbite-to-pb

        Ramamoorthi, Hanrahan. "An Efficient Representation for Irradiance
        Environment Maps". SIGGRAPH 2001. https://doi.org/10.1145/383259.383317

    Examples:
        >>> table = dfg_lut(size=32, num_samples=256, sheen=False)
        >>> prefiltered = prefilter_specular(jnp.ones((6, 8, 8, 3)), size=8)
        >>> white_metal = brdf.MetallicRoughnessMaterial(
        ...     base_color=[1.0, 1.0, 1.0], metallic=1.0, perceptual_roughness=0.5)
        >>> z = jnp.array([0.0, 0.0, 1.0])
        >>> out = shade_ibl(white_metal, z, z, prefiltered=prefiltered,
        ...                 irradiance=sh_project(jnp.ones((8, 16, 3))),
        ...                 dfg_table=table, multiple_scattering="kulla_conty2017")
        >>> round(float(out[0]), 3)  # a white furnace: all the light comes back
        1.0
    """
    _choose(
        "multiple scattering mode", multiple_scattering, brdf.MULTIPLE_SCATTERING_MODES
    )
    if isinstance(material, brdf.SpecularGlossinessMaterial):
        material = material.to_metallic_roughness()
    extensions = [
        name
        for name in _IBL_UNSUPPORTED_EXTENSIONS
        if getattr(material, name) is not None
    ]
    if extensions:
        raise ValueError(
            f"shade_ibl handles the base layer only; the material has "
            f"{', '.join(extensions)} set"
        )
    if prefiltered.channels != 3:
        raise ValueError(
            f"the prefiltered map must be RGB, it has {prefiltered.channels} channels"
        )
    return _shade_ibl(
        material,
        _as_float(n),
        _as_float(v),
        prefiltered,
        irradiance
        if isinstance(irradiance, envmap.CubeMap | SHLighting)
        else _as_float(irradiance),
        dfg_table,
        None if specular_occlusion is None else _as_float(specular_occlusion),
        None if diffuse_occlusion is None else _as_float(diffuse_occlusion),
        multiple_scattering=multiple_scattering,
        dominant_direction=bool(dominant_direction),
        horizon=bool(horizon),
    )


# One program per option set, also when called eagerly (each operation of an
# eager call would otherwise compile on its own).
@functools.partial(
    jax.jit, static_argnames=("multiple_scattering", "dominant_direction", "horizon")
)
def _shade_ibl(
    material: brdf.MetallicRoughnessMaterial,
    n: Array,
    v: Array,
    prefiltered: envmap.CubeMap,
    irradiance: envmap.CubeMap | SHLighting | Array,
    dfg_table: DFGTable,
    specular_occlusion: Array | None,
    diffuse_occlusion: Array | None,
    *,
    multiple_scattering: str,
    dominant_direction: bool,
    horizon: bool,
) -> Array:
    dtype = jnp.result_type(n, v, material.base_color)
    batch = jnp.broadcast_shapes(
        n.shape[:-1],
        v.shape[:-1],
        material.batch_shape,
        *(x.shape for x in (specular_occlusion, diffuse_occlusion) if x is not None),
    )
    m = jax.tree_util.tree_map(lambda x: x.astype(dtype), material.broadcast_to(batch))
    n = jnp.broadcast_to(n, (*batch, 3)).astype(dtype)
    v = jnp.broadcast_to(v, (*batch, 3)).astype(dtype)
    raw_n_dot_v = dot(n, v)
    n_dot_v = jnp.clip(raw_n_dot_v, _MIN_N_DOT_V, 1.0)
    pr = m.perceptual_roughness
    alpha = brdf.perceptual_roughness_to_alpha(pr)

    r = 2.0 * raw_n_dot_v[..., None] * n - v
    if dominant_direction:
        r = specular_dominant_direction(n, r, alpha)
    level = roughness_to_mip(pr, num_levels=prefiltered.num_levels)
    radiance = envmap.lookup_cube_trilinear(prefiltered, r, level).astype(dtype)

    diel_f0, diel_f90 = _dielectric_f0_f90(m)
    metallic = m.metallic[..., None]
    f0 = diel_f0 * (1.0 - metallic) + metallic * m.base_color
    f90 = jnp.broadcast_to(diel_f90 * (1.0 - metallic) + metallic, f0.shape)
    e_spec = specular_albedo(
        dfg_table,
        n_dot_v,
        pr,
        f0,
        f90=f90,
        multiple_scattering=multiple_scattering,
    )
    specular = radiance * e_spec.astype(dtype)
    if horizon:
        specular = specular * horizon_occlusion(r, n)[..., None]
    if specular_occlusion is not None:
        ao = jnp.broadcast_to(specular_occlusion.astype(dtype), batch)
        so = specular_occlusion_lagarde2014(n_dot_v, ao, alpha)
        specular = specular * so[..., None]

    if isinstance(irradiance, envmap.CubeMap):
        e = envmap.lookup_cube(irradiance, n)
    else:
        e = sh_irradiance(irradiance, n)
    e = jnp.maximum(e.astype(dtype), 0.0)
    diffuse = m.base_color * (1.0 - metallic) * e * (1.0 / math.pi)
    if diffuse_occlusion is not None:
        od = jnp.broadcast_to(diffuse_occlusion.astype(dtype), batch)
        diffuse = diffuse * od[..., None]
    return diffuse + specular


# ----------------------------------------------------------------------------------
# Ground truth: the rendering equation under an environment, by Monte Carlo


class ReferenceEstimate(NamedTuple):
    """A Monte Carlo estimate with its standard error (a pytree).

    Attributes:
        radiance: The estimate, linear RGB ``(..., 3)``.
        standard_error: Its standard error per channel (the sample standard
            deviation of the per-iteration estimates over ``sqrt(N)``), same shape.
    """

    radiance: Float[Array, "*batch 3"]
    standard_error: Float[Array, "*batch 3"]


def _dilate_equirect(image: Array) -> Array:
    """Per texel, the maximum over its 3 x 3 neighbourhood (wrapping in u).

    The bilinear lookup reads a texel's value up to one texel away, so a
    distribution built from the dilated map is positive wherever the looked-up
    radiance is. The first and last rows take their row pair's maximum over all
    columns: lookups there interpolate across the pole to the opposite meridian.
    """
    wrapped = jnp.concatenate([image[:, -1:], image, image[:, :1]], axis=1)
    cols = jnp.maximum(jnp.maximum(wrapped[:, :-2], wrapped[:, 1:-1]), wrapped[:, 2:])
    padded = jnp.concatenate([cols[:1], cols, cols[-1:]], axis=0)
    out = jnp.maximum(jnp.maximum(padded[:-2], padded[1:-1]), padded[2:])
    top = jnp.max(out[:2], axis=(0, 1), keepdims=True)
    bottom = jnp.max(out[-2:], axis=(0, 1), keepdims=True)
    width = out.shape[1]
    return jnp.concatenate(
        [
            jnp.broadcast_to(top, (1, width, 3)),
            out[1:-1],
            jnp.broadcast_to(bottom, (1, width, 3)),
        ],
        axis=0,
    )


# Iterations evaluated at once by the reference renderer: bounds its memory to about
# (batch size) x _REFERENCE_CHUNK x 3 floats per intermediate.
_REFERENCE_CHUNK = 64


@functools.partial(
    jax.jit,
    static_argnames=("num_samples", "mixing", "diffuse", "multiple_scattering"),
)
def _render_reference(
    key: Array,
    m: brdf.MetallicRoughnessMaterial,
    n: Array,
    v: Array,
    environment: Array,
    distribution: envmap.EnvironmentDistribution,
    *,
    num_samples: int,
    mixing: str,
    diffuse: str,
    multiple_scattering: str,
    dfg_table: DFGTable | None,
) -> tuple[Array, Array]:
    batch = n.shape[:-1]
    dtype = n.dtype
    chunk = min(num_samples, _REFERENCE_CHUNK)
    num_chunks = -(-num_samples // chunk)
    expand = (slice(None),) * len(batch) + (None,)
    m_s = m[expand]
    n_s, v_s = n[..., None, :], v[..., None, :]

    def radiance_over_pdfs(l: Array) -> Array:
        # f cos L / (p_m + p_e): the balance-heuristic weighted contribution of a
        # direction, whichever technique drew it (module docstring).
        f_cos = brdf.evaluate_cosine(
            m_s,
            n_s,
            v_s,
            l,
            mixing=mixing,
            diffuse=diffuse,
            multiple_scattering=multiple_scattering,
            dfg_table=dfg_table,
        )
        pdf = sampling.pdf_material(m_s, n_s, v_s, l) + envmap.pdf_environment(
            distribution, l
        )
        ok = pdf > 0
        ratio = jnp.where(ok, 1.0 / jnp.where(ok, pdf, 1.0), 0.0)
        return f_cos * envmap.lookup_equirect(environment, l) * ratio[..., None]

    def body(
        carry: tuple[Array, Array], xs: tuple[Array, Array]
    ) -> tuple[tuple[Array, Array], None]:
        total, total2 = carry
        k, valid = xs
        k_m, k_e = jax.random.split(k)
        shape = (*batch, chunk)
        u_m = jax.random.uniform(k_m, (*shape, 3), dtype)
        u_e = jax.random.uniform(k_e, (*shape, 2), dtype)
        l_m, _ = sampling.sample_material(u_m, m_s, n_s, v_s)
        l_e, _ = envmap.sample_environment(u_e, distribution)
        y = radiance_over_pdfs(l_m) + radiance_over_pdfs(l_e)  # one iteration each
        y = y * valid.reshape((1,) * len(batch) + (chunk, 1))
        return (total + jnp.sum(y, axis=-2), total2 + jnp.sum(y * y, axis=-2)), None

    keys = jax.random.split(key, num_chunks)
    valid = (jnp.arange(num_chunks * chunk) < num_samples).astype(dtype)
    zero = jnp.zeros((*batch, 3), dtype)
    (total, total2), _ = jax.lax.scan(
        body, (zero, zero), (keys, valid.reshape(num_chunks, chunk))
    )
    mean = total / num_samples
    var = jnp.maximum(total2 / num_samples - mean * mean, 0.0)
    return mean, jnp.sqrt(var / max(num_samples - 1, 1))


def render_reference(
    key: PRNGKeyArray,
    material: brdf.MetallicRoughnessMaterial | brdf.SpecularGlossinessMaterial,
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
    environment: Float[ArrayLike, "height width 3"],
    *,
    distribution: envmap.EnvironmentDistribution | None = None,
    num_samples: int = 1024,
    mixing: str = "filament",
    diffuse: str = "lambert",
    multiple_scattering: str = "none",
    dfg_table: DFGTable | None = None,
) -> ReferenceEstimate:
    r"""Ground truth of image-based lighting: the rendering equation by Monte Carlo.

    .. math:: L_o(v) = \int_{S^2} f_r(v, l)\,(n\cdot l)^+\,L_{env}(l)\,d\omega_l
       \approx \frac{1}{N}\sum_{i=1}^{N}\left[
       \frac{f\,c\,L(l^m_i)}{p_m(l^m_i) + p_e(l^m_i)} +
       \frac{f\,c\,L(l^e_i)}{p_m(l^e_i) + p_e(l^e_i)}\right]

    with ``l^m`` drawn from the material (:func:`jaxpbr.sampling.sample_material`,
    density ``p_m``) and ``l^e`` from the environment
    (:func:`jaxpbr.envmap.sample_environment`, density ``p_e``), one of each per
    iteration. This is multi-sample MIS with the balance heuristic (Veach 1997,
    section 9.2): the weight of a technique's sample is ``p_t / (p_m + p_e)``, so
    ``w_m f c L / p_m + w_e f c L / p_e`` reduces to the expression above, and
    each bracket is an unbiased estimate of ``L_o`` because the weights sum to 1
    wherever either density is positive (material sampling covers the upper
    hemisphere, environment sampling every lit texel). ``L`` is the bilinear
    :func:`jaxpbr.envmap.lookup_equirect` of the map: the same function of
    direction the split-sum path filters. No occlusion (the environment is at
    infinity and the surface sees all of it above its tangent plane).

    Args:
        key: A PRNG key.
        material: Materials; batch shape broadcasting with ``n`` and ``v``.
        n: Unit shading normal (world frame of :mod:`jaxpbr.envmap`, +y up).
        v: Unit direction towards the viewer.
        environment: Linear equirectangular map ``(h, 2h, 3)``.
        distribution: The environment-sampling distribution
            (:func:`jaxpbr.envmap.environment_distribution`). ``None``: built
            here from the map dilated by one texel (3 x 3 maximum), so that it is
            positive wherever the bilinear lookup is; the map's own distribution
            misses the bilinear spill of a small bright source into its
            neighbours, which material sampling alone then has to find (unbiased,
            but unconverged in practice: measured 44 % low for a one-texel sun).
        num_samples: Iterations ``N`` (each evaluates two directions); static.
        mixing: Name in :data:`jaxpbr.brdf.MIXING_MODES`.
        diffuse: Name in :data:`jaxpbr.brdf.DIFFUSE_TERMS`.
        multiple_scattering: Name in
            :data:`jaxpbr.brdf.MULTIPLE_SCATTERING_MODES`: the BRDF integrated is
            :func:`jaxpbr.brdf.evaluate_cosine` with this option, the reference
            for :func:`shade_ibl` with the same one.
        dfg_table: The table the compensation reads (needed unless
            ``multiple_scattering`` is ``"none"``).

    Returns:
        A :class:`ReferenceEstimate`: the outgoing radiance and its standard
        error, both ``(..., 3)``.

    Raises:
        ValueError: If ``num_samples < 1`` or ``environment`` is not ``(h, 2h, 3)``.

    Gradient contract:
        Not intended for differentiation: directions are drawn from densities
        that depend on the material and the environment, and the sample positions
        carry no gradient (``envmap.sample_environment`` stops it).

    References:
        Veach. "Robust Monte Carlo Methods for Light Transport Simulation". PhD
        thesis, Stanford, 1997, chapter 9. Pharr, Jakob, Humphreys. "Physically
        Based Rendering", 4th ed., 2023, sections 2.2.3 and 12.5.

    Examples:
        >>> white = brdf.MetallicRoughnessMaterial(
        ...     base_color=[1.0, 1.0, 1.0], metallic=0.0, perceptual_roughness=1.0,
        ...     reflectance=0.0)
        >>> up = jnp.array([0.0, 1.0, 0.0])
        >>> sky = jnp.full((16, 32, 3), 2.0)  # constant radiance 2
        >>> ref = render_reference(jax.random.key(0), white, up, up, sky,
        ...                        num_samples=256)
        >>> round(float(ref.radiance[0]), 2)  # 2 x albedo 1
        2.0
    """
    if num_samples < 1:
        raise ValueError(f"num_samples must be positive, got {num_samples}")
    env = jnp.asarray(environment)
    if env.ndim != 3 or env.shape[-1] != 3 or env.shape[1] != 2 * env.shape[0]:
        raise ValueError(
            f"environment must be an equirectangular (h, 2h, 3) map, got {env.shape}"
        )
    if isinstance(material, brdf.SpecularGlossinessMaterial):
        material = material.to_metallic_roughness()
    n = jnp.asarray(n)
    v = jnp.asarray(v)
    dtype = jnp.result_type(n, v, material.base_color)
    batch = jnp.broadcast_shapes(n.shape[:-1], v.shape[:-1], material.batch_shape)
    m = jax.tree_util.tree_map(lambda x: x.astype(dtype), material.broadcast_to(batch))
    n = jnp.broadcast_to(n.astype(dtype), (*batch, 3))
    v = jnp.broadcast_to(v.astype(dtype), (*batch, 3))
    env = env.astype(dtype)
    if distribution is None:
        distribution = envmap.environment_distribution(_dilate_equirect(env))
    mean, se = _render_reference(
        key,
        m,
        n,
        v,
        env,
        distribution,
        num_samples=num_samples,
        mixing=mixing,
        diffuse=diffuse,
        multiple_scattering=multiple_scattering,
        dfg_table=dfg_table,
    )
    return ReferenceEstimate(radiance=mean, standard_error=se)
