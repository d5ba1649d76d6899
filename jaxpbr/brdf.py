r"""The microfacet BRDF: terms, lobes and models.

Conventions (stated once, here, and used by the whole package):

* Directions ``n, v, l, h`` are **unit** vectors of shape ``(..., 3)`` that point
  **away** from the surface: ``n`` the shading normal, ``v`` towards the viewer,
  ``l`` towards the light, ``h = normalize(v + l)`` the half vector. They broadcast
  over their leading axes; nothing here normalises its inputs (see the domain of
  the models below).
* Cosines are named after their vectors: ``n_dot_v``, ``n_dot_l``, ``n_dot_h``,
  ``l_dot_h`` (``= v_dot_h``), with shape ``(...)``.
* ``perceptual_roughness`` in ``[0, 1]`` is what users set; ``alpha =
  perceptual_roughness**2`` (Burley 2012) is what every term takes.
  :func:`perceptual_roughness_to_alpha` is the one conversion, and it applies the
  minimum :data:`MIN_PERCEPTUAL_ROUGHNESS`.
* Colours are linear Rec.709 RGB, shape ``(..., 3)``. A BRDF value ``f_r`` is in
  units of 1/sr and excludes the cosine ``n.l``.
* The dtype follows the inputs (float32 by default; float64 works with x64 on).
* Terms are elementwise: for an RGB Fresnel pass ``v_dot_h[..., None]``.

Layers (STYLE.md, principle 2): **terms** (NDFs ``D``, visibility ``V =
G2 / (4 n.v n.l)``, Fresnel ``F``, diffuse) are small named functions; **lobes**
(:func:`specular_lobe`, :func:`diffuse_lobe`, :func:`clearcoat_lobe`,
:func:`sheen_lobe`) combine terms; **models** (:func:`evaluate`,
:func:`shade_punctual`) combine lobes for a material.

The default model is Filament's standard model,

.. math:: f_r = \frac{c_{base} (1 - m)}{\pi} + D(h)\,V(v, l)\,F(v, h),\quad
   f_0 = 0.16\,\mathrm{reflectance}^2 (1 - m) + c_{base}\,m,

with GGX ``D``, height-correlated Smith ``V`` and Schlick ``F``; glTF 2.0's
Fresnel-weighted mix (Appendix B) is the option ``mixing="gltf"``.

Domain of the models (:func:`evaluate`, :func:`evaluate_cosine`,
:func:`shade_punctual`): unit (or zero) directions, material fields in their
documented ranges, a finite light radiance ``>= 0``, every option. Over all of it
their values and gradients are finite, in float32 too. At its edges:

* Directions are used as given, **not normalised** (normalising inside would cost
  the default model much of its throughput; docs/error_handling.md). Concrete
  ``n``, ``v``, ``l`` and ``clearcoat_normal`` whose length is neither 1 (within
  4e-3) nor 0 raise ``ValueError``; traced ones cannot be checked, and a vector of
  another length there describes another configuration and gives a wrong value.
* A zero ``n``, ``v`` or ``l`` gives exactly 0 with an exactly zero gradient, as
  does any ``v`` or ``l`` below the horizon (``n.v <= 0`` or ``n.l <= 0``; the
  diffuse transmission is the one lobe for ``l`` below). A zero
  ``clearcoat_normal`` switches the clearcoat lobe off and leaves the base
  unattenuated. A zero ``tangent``, or one parallel to ``n``, leaves the
  anisotropy frame undefined: the value is finite but meaningless.
* A NaN in any direction (``n``, ``v``, ``l``, ``clearcoat_normal``, and the
  ``tangent`` of an anisotropic material) makes every channel of the result NaN.
* Towards the grazing mirror configuration (``v`` and ``l`` both at the horizon,
  ``h = n``) the visibility grows like ``1 / (alpha (n.v + n.l))`` without bound.
  The terms of the models therefore see ``n.v`` and ``n.l`` clamped to at least
  ``1e-6`` (and the half vector moved to match), which keeps ``f_r`` below
  ``~1e13`` /sr (``~1e17`` with the clearcoat of ``mixing="filament"``, whose
  Kelemen visibility ``1 / (4 (l.h)^2)`` is bounded by a minimum ``|v + l|`` of
  1e-6 instead) and its float32 gradients far inside float32's range; the clamp
  only lowers ``V``, within 1e-6 rad of the horizon. The cosine factors of
  :func:`evaluate_cosine` and :func:`shade_punctual` are not clamped.
* Perceptual roughness below :data:`MIN_PERCEPTUAL_ROUGHNESS` is raised to it, with
  a zero gradient.

The public terms and lobes take their cosines as given and state their own domains.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify
from jaxtyping import Array, ArrayLike, Float

from jaxpbr._math import (
    add_compensated,
    cross,
    cross_compensated,
    dot,
    dot_compensated,
    quotient,
    safe_div,
    safe_normalize,
    safe_sqrt,
    squared_norm,
)

__all__ = [
    "DIFFUSE_TERMS",
    "MIN_PERCEPTUAL_ROUGHNESS",
    "MIXING_MODES",
    "MULTIPLE_SCATTERING_MODES",
    "NDFS",
    "PRECISION_MODES",
    "VISIBILITY_TERMS",
    "MetallicRoughnessMaterial",
    "SpecularGlossinessMaterial",
    "alpha_to_perceptual_roughness",
    "anisotropic_alphas",
    "check_material",
    "clearcoat_lobe",
    "diffuse_burley",
    "diffuse_lambert",
    "diffuse_lobe",
    "diffuse_oren_nayar",
    "evaluate",
    "evaluate_cosine",
    "f0_from_ior",
    "f0_from_reflectance",
    "fresnel_conductor",
    "fresnel_dielectric",
    "fresnel_schlick",
    "g1_smith_beckmann",
    "g1_smith_ggx",
    "ior_from_f0",
    "lambda_beckmann",
    "lambda_ggx",
    "ndf_beckmann",
    "ndf_blinn_phong",
    "ndf_blinn_phong_exponent",
    "ndf_charlie",
    "ndf_ggx",
    "ndf_ggx_anisotropic",
    "perceptual_roughness_to_alpha",
    "shade_punctual",
    "sheen_directional_albedo",
    "sheen_lobe",
    "specular_lobe",
    "visibility_charlie",
    "visibility_kelemen",
    "visibility_neubelt",
    "visibility_smith_beckmann_correlated",
    "visibility_smith_ggx_anisotropic_correlated",
    "visibility_smith_ggx_correlated",
    "visibility_smith_ggx_correlated_hammon2017",
    "visibility_smith_ggx_separable",
]

# --------------------------------------------------------------------------------
# Constants
# --------------------------------------------------------------------------------

#: Smallest perceptual roughness the model uses (Filament's MIN_PERCEPTUAL_ROUGHNESS).
#: ``alpha = 0.045**2 = 2.025e-3`` keeps the GGX peak ``1 / (pi alpha^2) ~ 7.8e4``
#: finite and its float32 evaluation accurate (the cancellation-free form below has
#: a relative error that grows like ``eps / alpha``), and keeps a point-light
#: highlight wider than a texel. Below it a surface is a mirror, which this
#: punctual-light model cannot represent.
MIN_PERCEPTUAL_ROUGHNESS = 0.045

# Dielectric reflectance at normal incidence of Filament's default reflectance 0.5
# and of glTF's default IOR 1.5: 0.16 * 0.5**2 = ((1.5 - 1) / (1.5 + 1))**2 = 0.04.
_DEFAULT_DIELECTRIC_F0 = 0.04

# Clearcoat is a fixed IOR 1.5 layer (KHR_materials_clearcoat; Filament).
_CLEARCOAT_F0 = 0.04

# Estevez and Kulla clamp the sheen roughness from below before their Lambda fit,
# which was fitted for r in [0.07, 1] only (Dassault Enterprise PBR 2021x, sheen).
_MIN_SHEEN_ALPHA = 0.07

# Smallest cosine n.v or n.l that the terms of the model (evaluate and friends) see
# above the horizon; the public terms themselves take their cosines as given, and
# the cosine factor of evaluate_cosine is never clamped. Towards the grazing mirror
# configuration (v and l both at the horizon, h = n) the visibility grows like
# 1 / (alpha (n.v + n.l)) and its derivatives like the square of that, without bound;
# from 1e-6 on, D V stays below ~1e13 /sr and every float32 derivative of the
# model (through the intermediate quantities of reverse mode) below ~1e30, with a
# margin of ~1e8 under float32's 3.4e38 for the cotangents a caller multiplies in.
# It is ~1e-6 rad from the horizon, below the resolution of any normal map, and
# only lowers V (reciprocally: both cosines are clamped alike).
_MIN_COSINE = 1e-6

# Smallest squared length of the half vector used in l.h = |v + l| / 2 and in
# 1/|v + l| (of the lifted half vector, see _shading_frame, whose length is >=
# 2 _MIN_COSINE above the horizon). It acts where both directions lie within 1e-6
# of the horizon, where it moves Schlick's weight (1 - l.h)^5 by < 3e-6 and bounds
# Kelemen's clearcoat visibility 1 / (4 (l.h)^2) by 1e12, and below the horizon,
# where the values are masked out: it keeps the derivatives of the
# sqrt and the rsqrt (~ |v + l|^-3 = 1e18) finite in float32 for those lanes,
# whose zero cotangent would otherwise meet an infinity (0 * inf = NaN) at v = -l.
_MIN_HALF_VECTOR_LENGTH2 = 1e-12

# Common factor 2^100 of the numerator and the denominator of the default model's
# D V quotient (exact: a power of two). At the grazing mirror configuration and the
# minimum roughness the unscaled denominator pi (alpha^2 (n.hv)^2 + |n x hv|^2)^2 V_den
# falls to ~3e-42, below float32's smallest normal number (1.2e-38, flushed to zero
# on the CPU); scaled it spans [~4e-12, ~5e32], inside float32's range, and so does
# the numerator ([~40, ~1e31]). Formats with a narrower exponent range (float16) are
# left unscaled.
_DV_SCALE = 2.0**100

# Largest exponent tan^2(theta_h) / alpha^2 for which the Beckmann NDF is evaluated;
# beyond it the NDF is set to zero. Its value there, exp(-t) t^2 alpha^2 / (pi
# sin^4) <= 1.2e-40 /sr at t = 100, is below float32's smallest normal number (the
# CPU flushes such results to zero anyway) and far below any float64 quantity of
# interest.
_BECKMANN_MAX_EXPONENT = 100.0

# Smallest |sin(theta)| for which tan(theta) is formed in the Beckmann Lambda; below
# it the direction is the normal, Lambda = 0 and the formula's 1/sin is avoided.
_MIN_SIN_THETA = 1e-12

_INV_PI = 1.0 / math.pi


# --------------------------------------------------------------------------------
# Roughness and reflectance conversions
# --------------------------------------------------------------------------------


def perceptual_roughness_to_alpha(
    perceptual_roughness: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch"]:
    r"""Alpha (GGX width) from perceptual roughness, with the minimum roughness.

    .. math:: \alpha = \mathrm{clamp}(r, r_{min}, 1)^2

    Args:
        perceptual_roughness: Perceptual roughness ``r`` in ``[0, 1]``; values
            below :data:`MIN_PERCEPTUAL_ROUGHNESS` are raised to it (its gradient is
            then zero).

    Returns:
        ``alpha`` in ``[MIN_PERCEPTUAL_ROUGHNESS**2, 1]``.

    References:
        Burley. "Physically-Based Shading at Disney". SIGGRAPH 2012 course notes.
        Guy, Agopian. "Physically Based Rendering in Filament", section 4.8.3.3.
        https://google.github.io/filament/Filament.html

    Examples:
        >>> float(perceptual_roughness_to_alpha(0.5))
        0.25
    """
    r = jnp.clip(jnp.asarray(perceptual_roughness), MIN_PERCEPTUAL_ROUGHNESS, 1.0)
    return r * r


def alpha_to_perceptual_roughness(
    alpha: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch"]:
    r"""Inverse of :func:`perceptual_roughness_to_alpha` on its range: ``sqrt(alpha)``.

    Args:
        alpha: GGX width in ``[0, 1]``.

    Returns:
        Perceptual roughness ``sqrt(alpha)``.

    Examples:
        >>> float(alpha_to_perceptual_roughness(0.25))
        0.5
    """
    return safe_sqrt(jnp.asarray(alpha))


def f0_from_reflectance(
    reflectance: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch"]:
    r"""Dielectric f0 from Filament's perceptual reflectance: ``0.16 reflectance^2``.

    Maps reflectance 0.5 to f0 = 4 % (IOR 1.5) and 1 to 16 % (IOR ~2.33).

    Args:
        reflectance: Filament's reflectance in ``[0, 1]``.

    Returns:
        Reflectance at normal incidence ``f0`` in ``[0, 0.16]``.

    References:
        Guy, Agopian. "Physically Based Rendering in Filament", section 4.8.3.2.

    Examples:
        >>> round(float(f0_from_reflectance(0.5)), 6)
        0.04
    """
    r = jnp.asarray(reflectance)
    return 0.16 * r * r


def f0_from_ior(
    ior: Float[ArrayLike, "*batch"], *, outside_ior: float = 1.0
) -> Float[Array, "*batch"]:
    r"""Reflectance at normal incidence of a dielectric interface.

    .. math:: f_0 = \left(\frac{\eta - \eta_o}{\eta + \eta_o}\right)^2

    Written as ``((1 - eta_o/eta) / (1 + eta_o/eta))^2`` so that ``ior = inf``
    (the glTF trick that makes f0 = 1, used to convert specular-glossiness) is
    exact.

    Args:
        ior: Index of refraction of the material, ``>= 1`` (``inf`` allowed).
        outside_ior: Index of refraction of the outside medium (air: 1).

    Returns:
        ``f0`` in ``[0, 1]``.

    References:
        Khronos. KHR_materials_ior, glTF 2.0 extension specification.

    Examples:
        >>> round(float(f0_from_ior(1.5)), 6)
        0.04
    """
    r = outside_ior / jnp.asarray(ior)
    x = (1.0 - r) / (1.0 + r)
    return x * x


def ior_from_f0(f0: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    r"""Index of refraction (against air) of a dielectric with the given f0.

    .. math:: \eta = \frac{1 + \sqrt{f_0}}{1 - \sqrt{f_0}}

    Args:
        f0: Reflectance at normal incidence in ``[0, 1)``.

    Returns:
        IOR ``>= 1`` (``inf`` at f0 = 1).

    Examples:
        >>> round(float(ior_from_f0(0.04)), 6)
        1.5
    """
    s = safe_sqrt(jnp.asarray(f0))
    return (1.0 + s) / (1.0 - s)


# --------------------------------------------------------------------------------
# Normal distribution functions
# --------------------------------------------------------------------------------


def _sin2_from_cos(cos_theta: Array) -> Array:
    # (1 - c)(1 + c) is exact to rounding where 1 - c^2 is not (for c near 1 the
    # subtraction 1 - c^2 loses the bits of c^2 that a product keeps).
    return jnp.maximum((1.0 - cos_theta) * (1.0 + cos_theta), 0.0)


def ndf_ggx(
    n_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    sin2_theta_h: Float[ArrayLike, "*#batch"] | None = None,
) -> Float[Array, "*batch"]:
    r"""GGX / Trowbridge-Reitz normal distribution function (isotropic).

    .. math:: D(h) = \frac{\chi^+(n\cdot h)\,\alpha^2}
       {\pi\,(\alpha^2 \cos^2\theta_h + \sin^2\theta_h)^2}

    The textbook denominator ``(n.h)^2 (alpha^2 - 1) + 1`` equals the one above but
    computes ``1 - (n.h)^2`` by cancellation; near the peak in float32 it loses up
    to 3e-2 relative at ``alpha = 2e-3``. Callers that have the vectors pass
    ``sin2_theta_h = |n x h|^2``, which has no cancellation (Filament does the same).

    Args:
        n_dot_h: Cosine between normal and half vector.
        alpha: GGX width (``perceptual_roughness**2``), in ``(0, 1]``.
        sin2_theta_h: Optional ``sin^2(theta_h)``, e.g. ``|n x h|^2``; defaults to
            ``(1 - n.h)(1 + n.h)``.

    Returns:
        ``D`` in 1/sr; ``∫ D(h) (n.h) dω_h = 1`` over the hemisphere.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces". EGSR 2007, eq. 33.
        Trowbridge, Reitz. "Average irregularity representation of a rough surface
        for ray reflection". JOSA 65(5), 1975.

    Examples:
        >>> round(float(ndf_ggx(1.0, 0.5)), 4)  # 1 / (pi alpha^2) at the peak
        1.2732
    """
    c = jnp.asarray(n_dot_h)
    s2 = _sin2_from_cos(c) if sin2_theta_h is None else jnp.asarray(sin2_theta_h)
    num, den = _ndf_ggx_ratio(c, jnp.asarray(alpha), s2)
    # den >= pi alpha^4 > 0 whenever alpha > 0; the where keeps the lower
    # hemisphere at exactly zero with a zero gradient.
    positive = c > 0
    den_safe = jnp.where(positive, den, jnp.ones_like(den))
    return jnp.where(positive, num / den_safe, jnp.zeros_like(den))


def _ndf_ggx_ratio(
    c: Array,
    alpha: Array,
    s2: Array,
    *,
    length2: Array | None = None,
    scale: float = 1.0,
) -> tuple[Array, Array]:
    # GGX as numerator and denominator: the model multiplies the denominators of
    # D and V and divides once (one division per sample instead of two, which
    # also lets XLA fuse the whole specular term into one loop). With `length2`,
    # c = n.(v + l) and s2 = |n x (v + l)|^2 belong to the unnormalised half
    # vector of squared length `length2`: numerator and denominator are then both
    # scaled by length2^2, and no 1/|v + l| is needed at all. Both are multiplied
    # by `scale`, first, so that no partial product is tiny: reverse mode gives a
    # factor x of a quotient q the cotangent ~q / x, which overflows for x ~1e-29
    # (a2 length2^2 at the grazing mirror configuration).
    a2 = alpha * alpha
    d = a2 * c * c + s2
    num = a2 * scale if length2 is None else (a2 * scale) * length2 * length2
    return num, (math.pi * scale) * d * d


def ndf_ggx_anisotropic(
    n_dot_h: Float[ArrayLike, "*#batch"],
    t_dot_h: Float[ArrayLike, "*#batch"],
    b_dot_h: Float[ArrayLike, "*#batch"],
    alpha_t: Float[ArrayLike, "*#batch"],
    alpha_b: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Anisotropic GGX normal distribution function.

    .. math:: D(h) = \frac{\chi^+(n\cdot h)}{\pi \alpha_t \alpha_b
       \left((t\cdot h)^2/\alpha_t^2 + (b\cdot h)^2/\alpha_b^2 + (n\cdot h)^2
       \right)^2}

    All three squares are positive, so this form has no cancellation.

    Args:
        n_dot_h: Cosine between normal and half vector.
        t_dot_h: Cosine between tangent and half vector.
        b_dot_h: Cosine between bitangent and half vector.
        alpha_t: Width along the tangent, in ``(0, 1]``.
        alpha_b: Width along the bitangent, in ``(0, 1]``.

    Returns:
        ``D`` in 1/sr; integrates like :func:`ndf_ggx`.

    References:
        Heitz. "Understanding the Masking-Shadowing Function in Microfacet-Based
        BRDFs". JCGT 3(2), 2014, eq. 85.

    Examples:
        >>> round(float(ndf_ggx_anisotropic(1.0, 0.0, 0.0, 0.5, 0.5)), 4)
        1.2732
    """
    c = jnp.asarray(n_dot_h)
    at = jnp.asarray(alpha_t)
    ab = jnp.asarray(alpha_b)
    x = jnp.asarray(t_dot_h) / at
    y = jnp.asarray(b_dot_h) / ab
    d = x * x + y * y + c * c
    positive = c > 0
    d_safe = jnp.where(positive, d, jnp.ones_like(d))
    return jnp.where(
        positive, 1.0 / (math.pi * at * ab * d_safe * d_safe), jnp.zeros_like(d)
    )


def ndf_beckmann(
    n_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    sin2_theta_h: Float[ArrayLike, "*#batch"] | None = None,
) -> Float[Array, "*batch"]:
    r"""Beckmann normal distribution function.

    .. math:: D(h) = \frac{\chi^+(n\cdot h)}{\pi \alpha^2 \cos^4\theta_h}
       \exp\left(-\frac{\tan^2\theta_h}{\alpha^2}\right)

    Args:
        n_dot_h: Cosine between normal and half vector.
        alpha: RMS slope, in ``(0, 1]``.
        sin2_theta_h: Optional ``sin^2(theta_h)`` (see :func:`ndf_ggx`).

    Returns:
        ``D`` in 1/sr, normalised like :func:`ndf_ggx`; exactly zero (with a zero
        gradient) where ``tan^2(theta_h) / alpha^2 > 100``, where it is below
        ``1.2e-40``.

    References:
        Beckmann, Spizzichino. "The Scattering of Electromagnetic Waves from Rough
        Surfaces". Pergamon, 1963. Walter et al. 2007, eq. 25.

    Examples:
        >>> round(float(ndf_beckmann(1.0, 0.5)), 4)
        1.2732
    """
    c = jnp.asarray(n_dot_h)
    a2 = jnp.square(jnp.asarray(alpha))
    s2 = _sin2_from_cos(c) if sin2_theta_h is None else jnp.asarray(sin2_theta_h)
    # Double-where: the lower hemisphere, and the directions far enough from the
    # peak that the exponential underflows (tan^2 / alpha^2 above the cutoff,
    # tested without dividing), are computed at h = n and replaced by zero. There
    # the denominator's c^4 can be so small (cos(theta_h) ~ 1e-6 at grazing angles)
    # that the derivative of the quotient overflows and meets the exponential's
    # zero (0 * inf = NaN).
    keep = (c > 0) & (s2 < _BECKMANN_MAX_EXPONENT * a2 * (c * c))
    c2 = jnp.where(keep, c * c, jnp.ones_like(c))
    s2 = jnp.where(keep, s2, jnp.zeros_like(s2))
    value = jnp.exp(-s2 / (c2 * a2)) / (math.pi * a2 * c2 * c2)
    return jnp.where(keep, value, jnp.zeros_like(value))


def ndf_blinn_phong(
    n_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Normalised Blinn-Phong NDF with Walter's exponent ``s = 2/alpha^2 - 2``.

    .. math:: D(h) = \chi^+(n\cdot h)\,\frac{s + 2}{2\pi} (n\cdot h)^s

    The exponent makes it match Beckmann of the same ``alpha`` closely.

    Args:
        n_dot_h: Cosine between normal and half vector.
        alpha: Beckmann-equivalent width, in ``(0, 1]``.

    Returns:
        ``D`` in 1/sr, normalised like :func:`ndf_ggx`.

    References:
        Blinn. "Models of light reflection for computer synthesized pictures".
        SIGGRAPH 1977. Walter et al. 2007, section 5.2 (eq. 30 and the alpha_p
        mapping).

    Examples:
        >>> round(float(ndf_blinn_phong(1.0, 1.0)), 4)  # s = 0: uniform 1/pi
        0.3183
    """
    a = jnp.asarray(alpha)
    return ndf_blinn_phong_exponent(n_dot_h, 2.0 / (a * a) - 2.0)


def ndf_blinn_phong_exponent(
    n_dot_h: Float[ArrayLike, "*#batch"],
    exponent: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Normalised Blinn-Phong NDF of a given exponent.

    .. math:: D(h) = \chi^+(n\cdot h)\,\frac{s + 2}{2\pi} (n\cdot h)^s

    :func:`ndf_blinn_phong` is this with Walter's ``s = 2/alpha^2 - 2``;
    :func:`jaxpbr.fit.fit_blinn_phong_to_beckmann` fits ``s`` to Beckmann.

    Args:
        n_dot_h: Cosine between normal and half vector.
        exponent: Specular exponent ``s >= 0``.

    Returns:
        ``D`` in 1/sr, normalised like :func:`ndf_ggx`.

    References:
        Blinn. "Models of light reflection for computer synthesized pictures".
        SIGGRAPH 1977. Walter et al. 2007, eq. 30 (normalisation).

    Examples:
        >>> round(float(ndf_blinn_phong_exponent(1.0, 98.0)), 3)  # 100 / 2 pi
        15.915
    """
    c = jnp.asarray(n_dot_h)
    s = jnp.asarray(exponent)
    positive = c > 0
    c_safe = jnp.where(positive, c, jnp.ones_like(c))
    # Exponentiate through log so that the gradient in ``s`` is finite (``c**s``
    # has d/ds = log(c) c**s, which JAX forms as -inf * 0 at c = 0).
    value = (s + 2.0) / (2.0 * math.pi) * jnp.exp(s * jnp.log(c_safe))
    return jnp.where(positive, value, jnp.zeros_like(value))


def ndf_charlie(
    n_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    sin2_theta_h: Float[ArrayLike, "*#batch"] | None = None,
) -> Float[Array, "*batch"]:
    r"""The "Charlie" sheen distribution of Estevez and Kulla.

    .. math:: D(h) = \frac{(2 + 1/\alpha)\,\sin^{1/\alpha}\theta_h}{2\pi}

    An inverted, sine-power lobe for retro-reflective fabric sheen (it is not
    restricted to the upper hemisphere of ``h``).

    Args:
        n_dot_h: Cosine between normal and half vector.
        alpha: Sheen width ``sheen_perceptual_roughness**2``, in ``(0, 1]``.
        sin2_theta_h: Optional ``sin^2(theta_h)`` (see :func:`ndf_ggx`).

    Returns:
        ``D`` in 1/sr; ``∫ D(h) |n.h| dω_h = 1`` over the hemisphere.

    References:
        Estevez, Kulla. "Production Friendly Microfacet Sheen BRDF". SIGGRAPH 2017
        course "Physically Based Shading in Theory and Practice".
        Khronos. KHR_materials_sheen, glTF 2.0 extension specification.

    Examples:
        >>> round(float(ndf_charlie(0.0, 1.0)), 4)  # (2 + 1) / (2 pi) at grazing
        0.4775
    """
    c = jnp.asarray(n_dot_h)
    a = jnp.asarray(alpha)
    s2 = _sin2_from_cos(c) if sin2_theta_h is None else jnp.asarray(sin2_theta_h)
    positive = s2 > 0
    s2_safe = jnp.where(positive, s2, jnp.ones_like(s2))
    value = (2.0 + 1.0 / a) / (2.0 * math.pi) * jnp.exp(0.5 / a * jnp.log(s2_safe))
    return jnp.where(positive, value, jnp.zeros_like(value))


NDFS: dict[str, Callable[..., Array]] = {
    "ggx": ndf_ggx,
    "beckmann": ndf_beckmann,
    "blinn_phong": ndf_blinn_phong,
}
"""Isotropic NDFs selectable by name in :func:`specular_lobe` and :func:`evaluate`."""


# --------------------------------------------------------------------------------
# Smith masking-shadowing
# --------------------------------------------------------------------------------


def _cos_lambda_ggx(c: Array, a2: Array) -> Array:
    # cos(theta) * Lambda(theta) for GGX, finite at cos = 0 (where Lambda is not):
    # Lambda = (sqrt(1 + a^2 tan^2) - 1) / 2, so c Lambda = (sqrt(c^2 + a^2 s^2) - c)/2
    # and c^2 + a^2 s^2 = c^2 (1 - a^2) + a^2.
    return 0.5 * (jnp.sqrt(c * c * (1.0 - a2) + a2) - c)


def lambda_ggx(
    n_dot_x: Float[ArrayLike, "*#batch"], alpha: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Smith Lambda of the GGX distribution.

    .. math:: \Lambda(\theta) = \frac{-1 + \sqrt{1 + \alpha^2\tan^2\theta}}{2}

    Args:
        n_dot_x: Cosine of the direction with the normal, in ``(0, 1]``.
        alpha: GGX width.

    Returns:
        ``Lambda >= 0``; ``+inf`` at ``n.x <= 0``.

    References:
        Heitz. "Understanding the Masking-Shadowing Function in Microfacet-Based
        BRDFs". JCGT 3(2), 2014, eq. 86.

    Examples:
        >>> float(lambda_ggx(1.0, 0.5))
        0.0
    """
    c = jnp.asarray(n_dot_x)
    a2 = jnp.square(jnp.asarray(alpha))
    positive = c > 0
    c_safe = jnp.where(positive, c, jnp.ones_like(c))
    value = _cos_lambda_ggx(c_safe, a2) / c_safe
    return jnp.where(positive, value, jnp.full_like(value, jnp.inf))


def g1_smith_ggx(
    n_dot_x: Float[ArrayLike, "*#batch"], alpha: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Smith masking function of GGX.

    .. math:: G_1 = \frac{1}{1 + \Lambda} = \frac{2 \cos\theta}{\cos\theta +
       \sqrt{\alpha^2 + (1 - \alpha^2)\cos^2\theta}}

    Args:
        n_dot_x: Cosine of the direction with the normal.
        alpha: GGX width.

    Returns:
        ``G1`` in ``[0, 1]``, zero for ``n.x <= 0``.

    References:
        Heitz 2014, eq. 43 and 86. Walter et al. 2007, eq. 34.

    Examples:
        >>> float(g1_smith_ggx(1.0, 0.5))
        1.0
    """
    c = jnp.asarray(n_dot_x)
    a2 = jnp.square(jnp.asarray(alpha))
    cp = jnp.maximum(c, 0.0)
    return 2.0 * cp / (cp + jnp.sqrt(a2 + (1.0 - a2) * cp * cp))


def _cos_lambda_beckmann(c: Array, alpha: Array) -> Array:
    # cos(theta) * Lambda(theta) for Beckmann, finite at cos = 0. With
    # a = cot(theta) / alpha = c / (alpha s):
    #   Lambda = (erf(a) - 1) / 2 + exp(-a^2) / (2 a sqrt(pi))
    #   c Lambda = -c erfc(a) / 2 + alpha s exp(-a^2) / (2 sqrt(pi)).
    # At s -> 0 (the normal), a -> inf and c Lambda -> 0; the where keeps 1/s out.
    s = safe_sqrt(_sin2_from_cos(c))
    tiny = s < _MIN_SIN_THETA
    s_safe = jnp.where(tiny, jnp.ones_like(s), s)
    a = c / (alpha * s_safe)
    value = -0.5 * c * jax.scipy.special.erfc(a) + alpha * s_safe * jnp.exp(-a * a) / (
        2.0 * math.sqrt(math.pi)
    )
    return jnp.where(tiny, jnp.zeros_like(value), value)


def lambda_beckmann(
    n_dot_x: Float[ArrayLike, "*#batch"], alpha: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Smith Lambda of the Beckmann distribution (exact, with ``erf``).

    .. math:: \Lambda = \frac{\mathrm{erf}(a) - 1}{2} + \frac{e^{-a^2}}{2a\sqrt\pi},
       \quad a = \frac{1}{\alpha\tan\theta}

    Args:
        n_dot_x: Cosine of the direction with the normal, in ``(0, 1]``.
        alpha: Beckmann RMS slope.

    Returns:
        ``Lambda >= 0``; ``+inf`` at ``n.x <= 0``.

    References:
        Walter et al. 2007, eq. 27 (G1) and Heitz 2014, eq. 80.

    Examples:
        >>> float(lambda_beckmann(1.0, 0.5))
        0.0
    """
    c = jnp.asarray(n_dot_x)
    alpha = jnp.asarray(alpha)
    positive = c > 0
    c_safe = jnp.where(positive, c, jnp.ones_like(c))
    value = _cos_lambda_beckmann(c_safe, alpha) / c_safe
    return jnp.where(positive, value, jnp.full_like(value, jnp.inf))


def g1_smith_beckmann(
    n_dot_x: Float[ArrayLike, "*#batch"], alpha: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Smith masking function of Beckmann: ``G1 = 1 / (1 + Lambda)``.

    Computed as ``c / (c + c Lambda)`` with the finite product ``c Lambda``.

    Args:
        n_dot_x: Cosine of the direction with the normal.
        alpha: Beckmann RMS slope.

    Returns:
        ``G1`` in ``[0, 1]``, zero for ``n.x <= 0``.

    References:
        Walter et al. 2007, eq. 27.

    Examples:
        >>> float(g1_smith_beckmann(1.0, 0.5))
        1.0
    """
    c = jnp.asarray(n_dot_x)
    alpha = jnp.asarray(alpha)
    positive = c > 0
    c_safe = jnp.where(positive, c, jnp.ones_like(c))
    value = c_safe / (c_safe + _cos_lambda_beckmann(c_safe, alpha))
    return jnp.where(positive, value, jnp.zeros_like(value))


def visibility_smith_ggx_correlated(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Height-correlated Smith visibility of GGX (exact).

    .. math:: V = \frac{G_2}{4\,n\cdot v\,n\cdot l} = \frac{0.5}{n\cdot l
       \sqrt{(n\cdot v)^2 (1 - \alpha^2) + \alpha^2} + n\cdot v \sqrt{(n\cdot l)^2
       (1 - \alpha^2) + \alpha^2}}

    with ``G2 = 1 / (1 + Lambda(v) + Lambda(l))``.

    Args:
        n_dot_v: Cosine of the view direction, ``>= 0`` (clamped).
        n_dot_l: Cosine of the light direction, ``>= 0`` (clamped).
        alpha: GGX width in ``(0, 1]``.

    Returns:
        ``V`` (``G2`` over the microfacet Jacobian denominator); 0 when both
        cosines are 0.

    References:
        Heitz 2014, eq. 99. Lagarde, de Rousiers. "Moving Frostbite to Physically
        Based Rendering 3.0". SIGGRAPH 2014 course notes, listing 2.

    Examples:
        >>> float(visibility_smith_ggx_correlated(1.0, 1.0, 0.5))
        0.25
    """
    nv = jnp.maximum(jnp.asarray(n_dot_v), 0.0)
    nl = jnp.maximum(jnp.asarray(n_dot_l), 0.0)
    num, denom = _visibility_smith_ggx_correlated_ratio(nv, nl, jnp.asarray(alpha))
    ok = denom > 0
    denom_safe = jnp.where(ok, denom, jnp.ones_like(denom))
    return jnp.where(ok, num / denom_safe, jnp.zeros_like(denom))


def _visibility_smith_ggx_correlated_ratio(
    nv: Array, nl: Array, alpha: Array
) -> tuple[Array, Array]:
    # See _ndf_ggx_ratio. Cosines already clamped to >= 0.
    a2 = alpha * alpha
    gv = nl * jnp.sqrt(nv * nv * (1.0 - a2) + a2)
    gl = nv * jnp.sqrt(nl * nl * (1.0 - a2) + a2)
    return jnp.full_like(gv, 0.5), gv + gl


def visibility_smith_ggx_correlated_hammon2017(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Hammon's linear approximation of the height-correlated GGX visibility.

    .. math:: V \approx \frac{0.5}{\mathrm{lerp}(2\,n\cdot l\,n\cdot v,\;
       n\cdot l + n\cdot v,\; \alpha)}

    Args:
        n_dot_v: Cosine of the view direction, ``>= 0`` (clamped).
        n_dot_l: Cosine of the light direction, ``>= 0`` (clamped).
        alpha: GGX width in ``(0, 1]``.

    Returns:
        Approximate ``V``; 0 when both cosines are 0.

    References:
        Hammon. "PBR Diffuse Lighting for GGX+Smith Microsurfaces". GDC 2017.
        Filament, ``V_SmithGGXCorrelated_Fast``.

    Examples:
        >>> float(visibility_smith_ggx_correlated_hammon2017(1.0, 1.0, 0.5))
        0.25
    """
    nv = jnp.maximum(jnp.asarray(n_dot_v), 0.0)
    nl = jnp.maximum(jnp.asarray(n_dot_l), 0.0)
    a = jnp.asarray(alpha)
    denom = 2.0 * nl * nv * (1.0 - a) + (nl + nv) * a
    ok = denom > 0
    denom_safe = jnp.where(ok, denom, jnp.ones_like(denom))
    return jnp.where(ok, 0.5 / denom_safe, jnp.zeros_like(denom))


def visibility_smith_ggx_separable(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Separable (uncorrelated) Smith visibility of GGX.

    .. math:: V = \frac{G_1(v) G_1(l)}{4\,n\cdot v\,n\cdot l} =
       \frac{1}{(n\cdot v + \sqrt{\alpha^2 + (1-\alpha^2)(n\cdot v)^2})
       (n\cdot l + \sqrt{\alpha^2 + (1-\alpha^2)(n\cdot l)^2})}

    Args:
        n_dot_v: Cosine of the view direction, ``>= 0`` (clamped).
        n_dot_l: Cosine of the light direction, ``>= 0`` (clamped).
        alpha: GGX width in ``(0, 1]``.

    Returns:
        ``V`` (always finite for ``alpha > 0``).

    References:
        Heitz 2014, eq. 98. Walter et al. 2007, eq. 34.

    Examples:
        >>> float(visibility_smith_ggx_separable(1.0, 1.0, 0.5))
        0.25
    """
    nv = jnp.maximum(jnp.asarray(n_dot_v), 0.0)
    nl = jnp.maximum(jnp.asarray(n_dot_l), 0.0)
    a2 = jnp.square(jnp.asarray(alpha))
    return 1.0 / (
        (nv + jnp.sqrt(a2 + (1.0 - a2) * nv * nv))
        * (nl + jnp.sqrt(a2 + (1.0 - a2) * nl * nl))
    )


def visibility_smith_beckmann_correlated(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Height-correlated Smith visibility of Beckmann (exact, with ``erf``).

    .. math:: V = \frac{1}{4 (n\cdot v\,n\cdot l + n\cdot l\,m_v + n\cdot v\,m_l)},
       \quad m_x = (n\cdot x)\,\Lambda(x)

    which is ``G2 / (4 n.v n.l)`` with ``G2 = 1 / (1 + Lambda_v + Lambda_l)``,
    rewritten with the finite products ``m``.

    Args:
        n_dot_v: Cosine of the view direction, ``>= 0`` (clamped).
        n_dot_l: Cosine of the light direction, ``>= 0`` (clamped).
        alpha: Beckmann RMS slope.

    Returns:
        ``V``; 0 when both cosines are 0.

    References:
        Heitz 2014, eq. 99 with the Beckmann Lambda (eq. 80).

    Examples:
        >>> float(visibility_smith_beckmann_correlated(1.0, 1.0, 0.5))
        0.25
    """
    nv = jnp.maximum(jnp.asarray(n_dot_v), 0.0)
    nl = jnp.maximum(jnp.asarray(n_dot_l), 0.0)
    alpha = jnp.asarray(alpha)
    denom = 4.0 * (
        nv * nl
        + nl * _cos_lambda_beckmann(nv, alpha)
        + nv * _cos_lambda_beckmann(nl, alpha)
    )
    ok = denom > 0
    denom_safe = jnp.where(ok, denom, jnp.ones_like(denom))
    return jnp.where(ok, 1.0 / denom_safe, jnp.zeros_like(denom))


def visibility_smith_ggx_anisotropic_correlated(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    t_dot_v: Float[ArrayLike, "*#batch"],
    b_dot_v: Float[ArrayLike, "*#batch"],
    t_dot_l: Float[ArrayLike, "*#batch"],
    b_dot_l: Float[ArrayLike, "*#batch"],
    alpha_t: Float[ArrayLike, "*#batch"],
    alpha_b: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Height-correlated Smith visibility of anisotropic GGX.

    .. math:: V = \frac{0.5}{n\cdot l\,\lVert(\alpha_t\,t\cdot v,\ \alpha_b\,b\cdot v,
       \ n\cdot v)\rVert + n\cdot v\,\lVert(\alpha_t\,t\cdot l,\ \alpha_b\,b\cdot l,
       \ n\cdot l)\rVert}

    Args:
        n_dot_v: Cosine of the view direction, ``>= 0`` (clamped).
        n_dot_l: Cosine of the light direction, ``>= 0`` (clamped).
        t_dot_v: Tangent component of ``v``.
        b_dot_v: Bitangent component of ``v``.
        t_dot_l: Tangent component of ``l``.
        b_dot_l: Bitangent component of ``l``.
        alpha_t: Width along the tangent.
        alpha_b: Width along the bitangent.

    Returns:
        ``V``; reduces to :func:`visibility_smith_ggx_correlated` when
        ``alpha_t = alpha_b``.

    References:
        Heitz 2014, eq. 99 with the anisotropic Lambda (eq. 86). Filament,
        ``V_SmithGGXCorrelated_Anisotropic``.

    Examples:
        >>> float(visibility_smith_ggx_anisotropic_correlated(
        ...     1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.2))
        0.25
    """
    nv = jnp.maximum(jnp.asarray(n_dot_v), 0.0)
    nl = jnp.maximum(jnp.asarray(n_dot_l), 0.0)
    at = jnp.asarray(alpha_t)
    ab = jnp.asarray(alpha_b)
    tv = at * jnp.asarray(t_dot_v)
    bv = ab * jnp.asarray(b_dot_v)
    tl = at * jnp.asarray(t_dot_l)
    bl = ab * jnp.asarray(b_dot_l)
    lv = nl * safe_sqrt(tv * tv + bv * bv + nv * nv)
    ll = nv * safe_sqrt(tl * tl + bl * bl + nl * nl)
    denom = lv + ll
    ok = denom > 0
    denom_safe = jnp.where(ok, denom, jnp.ones_like(denom))
    return jnp.where(ok, 0.5 / denom_safe, jnp.zeros_like(denom))


def visibility_kelemen(l_dot_h: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    r"""Kelemen's visibility approximation, used for the clearcoat layer.

    .. math:: V = \frac{1}{4 (l\cdot h)^2}

    Args:
        l_dot_h: Cosine between light and half vector, ``> 0``.

    Returns:
        ``V``; 0 where ``l.h <= 0``.

    References:
        Kelemen, Szirmay-Kalos. "A Microfacet Based Coupled Specular-Matte BRDF
        Model with Importance Sampling". Eurographics 2001. Filament section 4.9.2.

    Examples:
        >>> float(visibility_kelemen(1.0))
        0.25
    """
    c = jnp.asarray(l_dot_h)
    positive = c > 0
    c_safe = jnp.where(positive, c, jnp.ones_like(c))
    return jnp.where(positive, 0.25 / (c_safe * c_safe), jnp.zeros_like(c))


def visibility_neubelt(
    n_dot_v: Float[ArrayLike, "*#batch"], n_dot_l: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Neubelt and Pettineo's cloth visibility (Ashikhmin's denominator).

    .. math:: V = \frac{1}{4 (n\cdot l + n\cdot v - n\cdot l\,n\cdot v)}

    Args:
        n_dot_v: Cosine of the view direction, ``>= 0`` (clamped).
        n_dot_l: Cosine of the light direction, ``>= 0`` (clamped).

    Returns:
        ``V``; 0 when both cosines are 0.

    References:
        Neubelt, Pettineo. "Crafting a Next-Gen Material Pipeline for The Order:
        1886". SIGGRAPH 2013 course notes. Ashikhmin, Premoze. "Distribution-based
        BRDFs". 2007. KHR_materials_sheen, "sheen visibility" (the simple form).

    Examples:
        >>> float(visibility_neubelt(1.0, 1.0))
        0.25
    """
    nv = jnp.maximum(jnp.asarray(n_dot_v), 0.0)
    nl = jnp.maximum(jnp.asarray(n_dot_l), 0.0)
    denom = 4.0 * (nl + nv - nl * nv)
    ok = denom > 0
    denom_safe = jnp.where(ok, denom, jnp.ones_like(denom))
    return jnp.where(ok, 1.0 / denom_safe, jnp.zeros_like(denom))


def _charlie_l(x: Array, alpha: Array) -> Array:
    # Estevez and Kulla's fit of log(Lambda) for the Charlie distribution, table 1:
    # the five coefficients are interpolated in t = (1 - alpha)^2 between the fits
    # at alpha = 1 (t = 0) and alpha ~ 0 (t = 1).
    t = jnp.square(1.0 - alpha)
    a = 21.5473 + (25.3245 - 21.5473) * t
    b = 3.82987 + (3.32435 - 3.82987) * t
    c = 0.19823 + (0.16801 - 0.19823) * t
    d = -1.97760 + (-1.27393 + 1.97760) * t
    e = -4.32054 + (-4.85967 + 4.32054) * t
    x_safe = jnp.maximum(x, jnp.finfo(jnp.result_type(x)).tiny)
    return a / (1.0 + b * jnp.exp(c * jnp.log(x_safe))) + d * x + e


def _charlie_lambda(c: Array, alpha: Array) -> Array:
    # Lambda(theta) = exp(L(cos)) for cos < 0.5, mirrored about 0.5 above it so that
    # the fit stays well-behaved near the normal (Estevez and Kulla, section 3).
    low = jnp.exp(_charlie_l(c, alpha))
    high = jnp.exp(
        2.0 * _charlie_l(jnp.full_like(c, 0.5), alpha) - _charlie_l(1.0 - c, alpha)
    )
    return jnp.where(c < 0.5, low, high)


def visibility_charlie(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Height-correlated Smith visibility of the Charlie sheen distribution.

    .. math:: V = \frac{1}{(1 + \Lambda(v) + \Lambda(l))\,4\,n\cdot v\,n\cdot l}

    with Estevez and Kulla's fitted ``Lambda``; ``alpha`` is clamped below at 0.07,
    the smallest value of the fit.

    Args:
        n_dot_v: Cosine of the view direction, ``> 0``.
        n_dot_l: Cosine of the light direction, ``> 0``.
        alpha: Sheen width ``sheen_perceptual_roughness**2``.

    Returns:
        ``V``; 0 where either cosine is ``<= 0``.

    References:
        Estevez, Kulla. "Production Friendly Microfacet Sheen BRDF". SIGGRAPH 2017.
        KHR_materials_sheen, "sheen visibility".

    Examples:
        >>> round(float(visibility_charlie(1.0, 1.0, 0.5)), 4)
        0.2499
    """
    nv = jnp.asarray(n_dot_v)
    nl = jnp.asarray(n_dot_l)
    a = jnp.maximum(jnp.asarray(alpha), _MIN_SHEEN_ALPHA)
    ok = (nv > 0) & (nl > 0)
    nv_s = jnp.where(ok, nv, jnp.ones_like(nv))
    nl_s = jnp.where(ok, nl, jnp.ones_like(nl))
    g2 = 1.0 / (1.0 + _charlie_lambda(nv_s, a) + _charlie_lambda(nl_s, a))
    value = g2 / (4.0 * nv_s * nl_s)
    return jnp.where(ok, value, jnp.zeros_like(value))


def sheen_directional_albedo(
    n_dot_v: Float[ArrayLike, "*#batch"], alpha: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Analytic fit of the Charlie sheen lobe's directional albedo.

    .. math:: E(\mu) \approx 0.65584461 (1 - \mu)^3 +
       \frac{1}{4.16526551 + \exp(-7.97291361 \sqrt{\alpha} + 6.33516894)}

    Used to attenuate the layers under sheen (``1 - max(sheen_color) E``). Its error
    against a float64 integration of :func:`sheen_lobe` is measured in the tests.

    Args:
        n_dot_v: Cosine of the direction, in ``[0, 1]`` (clamped).
        alpha: Sheen width ``sheen_perceptual_roughness**2``.

    Returns:
        Directional albedo of the sheen lobe with white sheen colour.

    References:
        Dassault Systemes. "Enterprise PBR Shading Model", 2021x, section
        "Sheen" (albedo-scaling fit of the Estevez-Kulla lobe).
        https://dassaultsystemes-technology.github.io/EnterprisePBRShadingModel/

    Examples:
        >>> round(float(sheen_directional_albedo(1.0, 1.0)), 4)
        0.2294
    """
    mu = jnp.clip(jnp.asarray(n_dot_v), 0.0, 1.0)
    a = jnp.maximum(jnp.asarray(alpha), _MIN_SHEEN_ALPHA)
    c = 1.0 - mu
    return 0.65584461 * c * c * c + 1.0 / (
        4.16526551 + jnp.exp(-7.97291361 * jnp.sqrt(a) + 6.33516894)
    )


VISIBILITY_TERMS: dict[str, Callable[..., Array]] = {
    "smith_ggx_correlated": visibility_smith_ggx_correlated,
    "smith_ggx_correlated_hammon2017": visibility_smith_ggx_correlated_hammon2017,
    "smith_ggx_separable": visibility_smith_ggx_separable,
    "smith_beckmann_correlated": visibility_smith_beckmann_correlated,
}
"""Visibility terms ``V(n_dot_v, n_dot_l, alpha)`` selectable by name."""


# --------------------------------------------------------------------------------
# Fresnel
# --------------------------------------------------------------------------------


def fresnel_schlick(
    v_dot_h: Float[ArrayLike, "*#batch"],
    f0: Float[ArrayLike, "*#batch"],
    *,
    f90: Float[ArrayLike, "*#batch"] | float = 1.0,
) -> Float[Array, "*batch"]:
    r"""Schlick's Fresnel approximation with an explicit grazing reflectance.

    .. math:: F = f_0 + (f_{90} - f_0)(1 - v\cdot h)^5

    Elementwise: for RGB ``f0`` of shape ``(..., 3)`` pass ``v_dot_h[..., None]``.

    Args:
        v_dot_h: Cosine of the incident angle on the microfacet, clamped to
            ``[0, 1]``.
        f0: Reflectance at normal incidence.
        f90: Reflectance at grazing incidence (1 for physical interfaces).

    Returns:
        ``F`` between ``f0`` and ``f90``.

    References:
        Schlick. "An Inexpensive BRDF Model for Physically-based Rendering".
        Computer Graphics Forum 13(3), 1994.

    Examples:
        >>> round(float(fresnel_schlick(0.0, 0.04)), 6)
        1.0
    """
    c = jnp.clip(jnp.asarray(v_dot_h), 0.0, 1.0)
    x = 1.0 - c
    x2 = x * x
    f0 = jnp.asarray(f0)
    return f0 + (jnp.asarray(f90) - f0) * (x2 * x2 * x)


def fresnel_dielectric(
    cos_theta_i: Float[ArrayLike, "*#batch"], eta: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Exact unpolarised Fresnel reflectance of a dielectric interface.

    .. math:: F = \frac{1}{2}\left(\frac{c_i - \eta c_t}{c_i + \eta c_t}\right)^2 +
       \frac{1}{2}\left(\frac{\eta c_i - c_t}{\eta c_i + c_t}\right)^2,\quad
       c_t = \sqrt{1 - (1 - c_i^2)/\eta^2}

    with total internal reflection (``F = 1``) where ``c_t^2 < 0``.

    Args:
        cos_theta_i: Cosine of the incident angle, in ``[0, 1]`` (``|.|`` taken).
        eta: Relative IOR ``eta_t / eta_i`` (> 0; < 1 from the dense side).

    Returns:
        ``F`` in ``[0, 1]``.

    References:
        Born, Wolf. "Principles of Optics", 7th ed., section 1.5.2. Walter et al.
        2007, eq. 22.

    Examples:
        >>> round(float(fresnel_dielectric(1.0, 1.5)), 6)
        0.04
    """
    ci = jnp.clip(jnp.abs(jnp.asarray(cos_theta_i)), 0.0, 1.0)
    # Written with r = 1 / eta (numerators and denominators divided by eta), so
    # that eta = inf (a perfect mirror, F = 1; the IOR glTF uses to convert
    # specular-glossiness) gives r = 0 instead of inf / inf.
    r = 1.0 / jnp.asarray(eta)
    ct2 = 1.0 - (1.0 - ci * ci) * (r * r)
    tir = ct2 <= 0
    ct = jnp.sqrt(jnp.where(tir, jnp.ones_like(ct2), ct2))
    rs = (r * ci - ct) / (r * ci + ct)
    rp = (ci - r * ct) / (ci + r * ct)
    value = 0.5 * (rs * rs + rp * rp)
    return jnp.where(tir, jnp.ones_like(value), value)


def fresnel_conductor(
    cos_theta_i: Float[ArrayLike, "*#batch"],
    eta: Float[ArrayLike, "*#batch"],
    k: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Exact unpolarised Fresnel reflectance of a conductor with IOR ``eta + i k``.

    .. math:: R_s = \frac{a^2 + b^2 - 2 a c + c^2}{a^2 + b^2 + 2 a c + c^2},\quad
       R_p = R_s \frac{(a^2 + b^2) c^2 - 2 a c s^2 + s^4}
       {(a^2 + b^2) c^2 + 2 a c s^2 + s^4}

    with ``a^2 + b^2 = sqrt((eta^2 - k^2 - s^2)^2 + 4 eta^2 k^2)`` and
    ``a = sqrt((a^2 + b^2 + eta^2 - k^2 - s^2) / 2)``, ``c = cos``, ``s = sin``.

    Args:
        cos_theta_i: Cosine of the incident angle, in ``[0, 1]``.
        eta: Real part of the relative IOR (per channel for RGB).
        k: Extinction coefficient (imaginary part).

    Returns:
        ``F = (R_s + R_p) / 2`` in ``[0, 1]``.

    References:
        Lagarde. "Memo on Fresnel equations". 2013.
        https://seblagarde.wordpress.com/2013/04/29/memo-on-fresnel-equations/

    Examples:
        >>> round(float(fresnel_conductor(1.0, 1.5, 0.0)), 6)
        0.04
    """
    c = jnp.clip(jnp.asarray(cos_theta_i), 0.0, 1.0)
    eta = jnp.asarray(eta)
    k = jnp.asarray(k)
    c2 = c * c
    s2 = 1.0 - c2
    t0 = eta * eta - k * k - s2
    a2b2 = jnp.sqrt(t0 * t0 + 4.0 * eta * eta * k * k)
    a = safe_sqrt(0.5 * (a2b2 + t0))
    t1 = a2b2 + c2
    t2 = 2.0 * a * c
    # t1 + t2 = 0 only for identical media (eta = 1, k = 0) at grazing incidence,
    # where the reflectance is 0.
    rs = safe_div(t1 - t2, t1 + t2)
    t3 = a2b2 * c2 + s2 * s2
    t4 = t2 * s2
    rp = rs * (t3 - t4) / (t3 + t4)
    return 0.5 * (rs + rp)


FRESNEL_MODES = ("schlick", "dielectric")

# --------------------------------------------------------------------------------
# Diffuse
# --------------------------------------------------------------------------------


def diffuse_lambert(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    l_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Lambertian diffuse factor ``1 / pi`` (multiplies the diffuse colour).

    The arguments are unused; they give every diffuse term one signature.

    Args:
        n_dot_v: Cosine of the view direction.
        n_dot_l: Cosine of the light direction.
        l_dot_h: Cosine between light and half vector.
        alpha: GGX width.

    Returns:
        ``1 / pi`` broadcast to the arguments' shape.

    References:
        Lambert. "Photometria". 1760.

    Examples:
        >>> round(float(diffuse_lambert(1.0, 1.0, 1.0, 0.5)), 6)
        0.31831
    """
    shape = jnp.broadcast_shapes(
        jnp.shape(n_dot_v), jnp.shape(n_dot_l), jnp.shape(l_dot_h), jnp.shape(alpha)
    )
    dtype = jnp.result_type(n_dot_v, n_dot_l, l_dot_h, alpha, float)
    return jnp.full(shape, _INV_PI, dtype=dtype)


def diffuse_burley(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    l_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Burley's (Disney) diffuse factor.

    .. math:: f_d = \frac{1}{\pi} F_S(n\cdot l)\,F_S(n\cdot v),\quad
       F_S(\mu) = 1 + (f_{90} - 1)(1 - \mu)^5,\quad f_{90} = 0.5 + 2\alpha
       (l\cdot h)^2

    Following Filament, ``f90`` uses ``alpha``; Burley's listing uses the
    perceptual roughness there. Not energy conserving (it is Burley's point
    that rough surfaces brighten at grazing angles).

    Args:
        n_dot_v: Cosine of the view direction, clamped to ``[0, 1]``.
        n_dot_l: Cosine of the light direction, clamped to ``[0, 1]``.
        l_dot_h: Cosine between light and half vector.
        alpha: GGX width.

    Returns:
        The factor multiplying the diffuse colour, in 1/sr.

    References:
        Burley. "Physically-Based Shading at Disney". SIGGRAPH 2012, section 5.3.
        Filament, ``Fd_Burley``.

    Examples:
        >>> round(float(diffuse_burley(1.0, 1.0, 1.0, 0.25)), 6)
        0.31831
    """
    lh = jnp.asarray(l_dot_h)
    f90 = 0.5 + 2.0 * jnp.asarray(alpha) * lh * lh
    light = fresnel_schlick(n_dot_l, 1.0, f90=f90)
    view = fresnel_schlick(n_dot_v, 1.0, f90=f90)
    return light * view * _INV_PI


def diffuse_oren_nayar(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    v_dot_l: Float[ArrayLike, "*#batch"],
    sigma: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Oren-Nayar's qualitative rough-diffuse factor.

    .. math:: f_d = \frac{1}{\pi}\left(A + B\,\frac{\max(0,\ v\cdot l - n\cdot v\,
       n\cdot l)}{\max(n\cdot v, n\cdot l)}\right),\quad A = 1 - \frac{0.5\sigma^2}
       {\sigma^2 + 0.33},\quad B = \frac{0.45\sigma^2}{\sigma^2 + 0.09}

    The quotient is ``max(0, cos(phi_i - phi_r)) sin(alpha) tan(beta)`` of the
    paper, written with dot products.

    Args:
        n_dot_v: Cosine of the view direction, ``> 0``.
        n_dot_l: Cosine of the light direction, ``> 0``.
        v_dot_l: Cosine between view and light directions.
        sigma: Standard deviation of the facet slope angle, in radians.

    Returns:
        The factor multiplying the diffuse albedo, in 1/sr (``1/pi`` at
        ``sigma = 0``).

    References:
        Oren, Nayar. "Generalization of Lambert's Reflectance Model". SIGGRAPH
        1994, eq. 30.

    Examples:
        >>> round(float(diffuse_oren_nayar(1.0, 1.0, 1.0, 0.0)), 6)
        0.31831
    """
    nv = jnp.asarray(n_dot_v)
    nl = jnp.asarray(n_dot_l)
    s2 = jnp.square(jnp.asarray(sigma))
    a = 1.0 - 0.5 * s2 / (s2 + 0.33)
    b = 0.45 * s2 / (s2 + 0.09)
    s = jnp.maximum(jnp.asarray(v_dot_l) - nv * nl, 0.0)
    t = jnp.maximum(jnp.maximum(nv, nl), jnp.finfo(jnp.result_type(nv, nl)).tiny)
    return (a + b * s / t) * _INV_PI


DIFFUSE_TERMS: dict[str, Callable[..., Array]] = {
    "lambert": diffuse_lambert,
    "burley": diffuse_burley,
}
"""Diffuse terms ``(n_dot_v, n_dot_l, l_dot_h, alpha)`` selectable by name."""


MIXING_MODES = ("filament", "gltf")
"""How the diffuse and specular lobes combine: Filament's sum, or glTF Appendix B."""

PRECISION_MODES = ("fast", "compensated")
"""Arithmetic of the shading geometry in :func:`evaluate`: ``"fast"`` (plain
float ops; relative error within ``4 eps (1 + 2/alpha + 1/(n.v + n.l))``) or
``"compensated"`` (the dot products, ``v + l`` and ``n x (v + l)`` in
compensated arithmetic: within ``1e-5`` of float64 everywhere, about 30 % slower
on the CPU; see docs/derivations.md)."""

#: Multiple-scattering compensation of the specular lobe (opt-in, needs a table
#: from :func:`jaxpbr.ibl.dfg_lut`): ``"none"`` (single scattering, the default),
#: ``"filament"`` (the lobe scaled by ``1 + f0 (1 / E(n.v) - 1)``) and
#: ``"kulla_conty2017"`` (Kulla and Conty's lobe added, tinted by ``F_ms``); see
#: :mod:`jaxpbr.ibl`.
MULTIPLE_SCATTERING_MODES = ("none", "filament", "kulla_conty2017")


# --------------------------------------------------------------------------------
# Materials
# --------------------------------------------------------------------------------


def _is_concrete(x: Any) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _as_float_array(name: str, value: Any, dtype: Any) -> Array:
    try:
        arr = jnp.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise TypeError(
            f"{name} must be a real array, got {type(value).__name__}"
        ) from err
    return arr


def _field_dtype(values: list[Any]) -> Any:
    # The dtype comes from the fields given as arrays; Python scalars, lists and
    # tuples (and the defaults) are weakly typed and take it, as JAX's own
    # promotion does, so defaults never promote a float32 material to float64.
    arrays = [v for v in values if isinstance(v, jax.Array | np.ndarray | np.generic)]
    dtype = jnp.result_type(*arrays) if arrays else jnp.result_type(float)
    if jnp.issubdtype(dtype, jnp.integer) or dtype == jnp.bool_:
        dtype = jnp.result_type(float)
    if not jnp.issubdtype(dtype, jnp.floating):
        raise TypeError(f"material parameters must be real numbers, got dtype {dtype}")
    return dtype


@dataclasses.dataclass(frozen=True)
class _Spec:
    rgb: bool
    low: float
    high: float
    # Only the IOR may be +inf (glTF's way of saying f0 = 1); every other field
    # must be finite even where its range is unbounded.
    allow_inf: bool = False


def _validate_fields(cls_name: str, obj: Any, specs: dict[str, _Spec]) -> None:
    """Converts fields to arrays, checks shapes always and ranges when concrete."""
    dtype = _field_dtype([getattr(obj, f) for f in specs])
    batch_shapes = []
    for name, spec in specs.items():
        value = getattr(obj, name)
        if value is None:
            continue
        arr = _as_float_array(f"{cls_name}.{name}", value, dtype)
        if spec.rgb:
            if arr.ndim == 0 or arr.shape[-1] != 3:
                raise ValueError(
                    f"{cls_name}.{name} must have a trailing RGB axis of size 3, "
                    f"got shape {arr.shape}"
                )
            batch_shapes.append((name, arr.shape[:-1]))
        else:
            batch_shapes.append((name, arr.shape))
        object.__setattr__(obj, name, arr)
        if _is_concrete(arr):
            host = np.asarray(arr)
            bad = np.isnan(host) if spec.allow_inf else ~np.isfinite(host)
            if bad.any():
                raise ValueError(
                    f"{cls_name}.{name} must be finite, got {host[bad][:3]}"
                )
            if (host < spec.low).any() or (host > spec.high).any():
                raise ValueError(
                    f"{cls_name}.{name} must lie in [{spec.low}, {spec.high}], got "
                    f"values from {host.min()} to {host.max()}"
                )
    try:
        np.broadcast_shapes(*(s for _, s in batch_shapes))
    except ValueError:
        desc = ", ".join(f"{n}: {s}" for n, s in batch_shapes)
        raise ValueError(
            f"{cls_name} fields have batch shapes that do not broadcast ({desc})"
        ) from None


def _batch_shape(obj: Any, specs: dict[str, _Spec]) -> tuple[int, ...]:
    shapes = []
    for name, spec in specs.items():
        value = getattr(obj, name)
        if value is not None:
            shapes.append(value.shape[:-1] if spec.rgb else value.shape)
    return tuple(np.broadcast_shapes(*shapes))


def _broadcast_batch(obj: Any, specs: dict[str, _Spec], batch: tuple[int, ...]) -> Any:
    fields = {}
    for name, spec in specs.items():
        value = getattr(obj, name)
        if value is not None:
            value = jnp.broadcast_to(value, (*batch, 3) if spec.rgb else batch)
        fields[name] = value
    return _unchecked(type(obj), fields)


def _index_batch(obj: Any, specs: dict[str, _Spec], index: Any) -> Any:
    items = index if isinstance(index, tuple) else (index,)
    if any(i is Ellipsis for i in items):
        raise IndexError("material indexing does not support '...'")
    full = _broadcast_batch(obj, specs, _batch_shape(obj, specs))
    return jax.tree_util.tree_map(lambda x: x[index], full)


def _register(cls: type) -> type:
    """Registers a frozen dataclass as a pytree whose unflatten skips validation.

    JAX rebuilds pytrees with tracers, ``None`` or sentinel objects as leaves (in
    vmap's axis specs, for instance), so validation must run only when a user
    constructs the object, not when JAX does.
    """
    names = [f.name for f in dataclasses.fields(cls)]

    def flatten_with_keys(obj: Any) -> tuple[list[tuple[Any, Any]], None]:
        return [(jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in names], None

    def flatten(obj: Any) -> tuple[list[Any], None]:
        return [getattr(obj, n) for n in names], None

    def unflatten(_: None, children: Any) -> Any:
        return _unchecked(cls, dict(zip(names, children, strict=True)))

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


def _unchecked(cls: type, fields: dict[str, Any]) -> Any:
    """Builds a material from already validated arrays, skipping __post_init__."""
    obj: Any = object.__new__(cls)
    for name, value in fields.items():
        object.__setattr__(obj, name, value)
    return obj


_MR_SPECS = {
    "base_color": _Spec(True, 0.0, 1.0),
    "metallic": _Spec(False, 0.0, 1.0),
    "perceptual_roughness": _Spec(False, 0.0, 1.0),
    "reflectance": _Spec(False, 0.0, 1.0),
    "ior": _Spec(False, 1.0, math.inf, allow_inf=True),
    "specular_factor": _Spec(False, 0.0, 1.0),
    "specular_color": _Spec(True, 0.0, math.inf),
    "clearcoat": _Spec(False, 0.0, 1.0),
    "clearcoat_perceptual_roughness": _Spec(False, 0.0, 1.0),
    "anisotropy_strength": _Spec(False, 0.0, 1.0),
    "anisotropy_rotation": _Spec(False, -math.inf, math.inf),
    "sheen_color": _Spec(True, 0.0, 1.0),
    "sheen_perceptual_roughness": _Spec(False, 0.0, 1.0),
    "diffuse_transmission": _Spec(False, 0.0, 1.0),
    "diffuse_transmission_color": _Spec(True, 0.0, 1.0),
}

# Parameters that switch an extension on, and the companions that get a default
# when the extension is on (the glTF extension's default value).
_EXTENSION_DEFAULTS: dict[str, dict[str, Any]] = {
    "clearcoat": {"clearcoat_perceptual_roughness": 0.0},
    "anisotropy_strength": {"anisotropy_rotation": 0.0},
    "sheen_color": {"sheen_perceptual_roughness": 0.0},
    "diffuse_transmission": {"diffuse_transmission_color": (1.0, 1.0, 1.0)},
}


@_register
@dataclasses.dataclass(frozen=True, init=False)
class MetallicRoughnessMaterial:
    r"""A metallic-roughness material (glTF 2.0 core plus its PBR extensions).

    All fields are arrays that broadcast against each other (RGB fields have a
    trailing axis of 3). Extensions are off when their switching field is
    ``None`` and then cost nothing: the pytree structure, and so the traced
    program, has no trace of them.

    Shape and dtype are checked at construction; ranges and finiteness are
    checked when the values are concrete (not under ``jit``), raising
    ``ValueError`` that names the field. Under ``jit`` use :func:`check_material`
    with ``jax.experimental.checkify``.

    Attributes:
        base_color: Linear base colour (``baseColorFactor``), in ``[0, 1]``.
        metallic: Metalness in ``[0, 1]``.
        perceptual_roughness: Perceptual roughness in ``[0, 1]``.
        reflectance: Filament's dielectric reflectance in ``[0, 1]``; f0 =
            ``0.16 reflectance^2`` (0.04 at the default 0.5).
        ior: KHR_materials_ior index of refraction in ``[1, inf]``; when set it
            replaces ``reflectance`` (f0 = ``((ior - 1) / (ior + 1))^2``).
        specular_factor: KHR_materials_specular ``specularFactor`` in ``[0, 1]``:
            scales the dielectric f0 and sets the dielectric f90.
        specular_color: KHR_materials_specular ``specularColorFactor`` (>= 0):
            tints the dielectric f0 (``min(f0 * specular_color, 1)``); ``None``
            (the default) is white and keeps the dielectric Fresnel one scalar
            per sample instead of three.
        clearcoat: KHR_materials_clearcoat factor in ``[0, 1]``; ``None`` = off.
        clearcoat_perceptual_roughness: Clearcoat roughness (default 0).
        anisotropy_strength: KHR_materials_anisotropy strength in ``[0, 1]``;
            ``None`` = off (needs ``tangent`` in :func:`evaluate`).
        anisotropy_rotation: Anisotropy direction, radians counter-clockwise from
            the tangent in the tangent plane (default 0).
        sheen_color: KHR_materials_sheen colour in ``[0, 1]``; ``None`` = off.
        sheen_perceptual_roughness: Sheen roughness (default 0).
        diffuse_transmission: KHR_materials_diffuse_transmission factor in
            ``[0, 1]``; ``None`` = off.
        diffuse_transmission_color: Colour of the transmitted diffuse light
            (default white).

    Examples:
        >>> gold = MetallicRoughnessMaterial(
        ...     base_color=[1.0, 0.766, 0.336], metallic=1.0, perceptual_roughness=0.3)
        >>> gold.base_color.shape
        (3,)
    """

    base_color: Float[Array, "*#batch 3"]
    metallic: Float[Array, "*#batch"]
    perceptual_roughness: Float[Array, "*#batch"]
    reflectance: Float[Array, "*#batch"]
    ior: Float[Array, "*#batch"] | None
    specular_factor: Float[Array, "*#batch"]
    specular_color: Float[Array, "*#batch 3"] | None
    clearcoat: Float[Array, "*#batch"] | None
    clearcoat_perceptual_roughness: Float[Array, "*#batch"] | None
    anisotropy_strength: Float[Array, "*#batch"] | None
    anisotropy_rotation: Float[Array, "*#batch"] | None
    sheen_color: Float[Array, "*#batch 3"] | None
    sheen_perceptual_roughness: Float[Array, "*#batch"] | None
    diffuse_transmission: Float[Array, "*#batch"] | None
    diffuse_transmission_color: Float[Array, "*#batch 3"] | None

    def __init__(
        self,
        base_color: Float[ArrayLike, "*#batch 3"] | Sequence[float],
        metallic: Float[ArrayLike, "*#batch"],
        perceptual_roughness: Float[ArrayLike, "*#batch"],
        *,
        reflectance: Float[ArrayLike, "*#batch"] = 0.5,
        ior: Float[ArrayLike, "*#batch"] | None = None,
        specular_factor: Float[ArrayLike, "*#batch"] = 1.0,
        specular_color: Float[ArrayLike, "*#batch 3"] | Sequence[float] | None = None,
        clearcoat: Float[ArrayLike, "*#batch"] | None = None,
        clearcoat_perceptual_roughness: Float[ArrayLike, "*#batch"] | None = None,
        anisotropy_strength: Float[ArrayLike, "*#batch"] | None = None,
        anisotropy_rotation: Float[ArrayLike, "*#batch"] | None = None,
        sheen_color: Float[ArrayLike, "*#batch 3"] | Sequence[float] | None = None,
        sheen_perceptual_roughness: Float[ArrayLike, "*#batch"] | None = None,
        diffuse_transmission: Float[ArrayLike, "*#batch"] | None = None,
        diffuse_transmission_color: Float[ArrayLike, "*#batch 3"]
        | Sequence[float]
        | None = None,
    ) -> None:
        """Fills extension defaults, converts to arrays and validates.

        Args:
            base_color: See the class attributes.
            metallic: See the class attributes.
            perceptual_roughness: See the class attributes.
            reflectance: See the class attributes.
            ior: See the class attributes.
            specular_factor: See the class attributes.
            specular_color: See the class attributes.
            clearcoat: See the class attributes.
            clearcoat_perceptual_roughness: See the class attributes.
            anisotropy_strength: See the class attributes.
            anisotropy_rotation: See the class attributes.
            sheen_color: See the class attributes.
            sheen_perceptual_roughness: See the class attributes.
            diffuse_transmission: See the class attributes.
            diffuse_transmission_color: See the class attributes.
        """
        values = dict(locals())
        for name in _MR_SPECS:
            object.__setattr__(self, name, values[name])
        for switch, companions in _EXTENSION_DEFAULTS.items():
            on = getattr(self, switch) is not None
            for name, default in companions.items():
                if on and getattr(self, name) is None:
                    object.__setattr__(self, name, default)
                elif not on and getattr(self, name) is not None:
                    raise ValueError(
                        f"MetallicRoughnessMaterial.{name} is set but {switch} is "
                        f"None: set {switch} to enable the extension"
                    )
        _validate_fields("MetallicRoughnessMaterial", self, _MR_SPECS)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The broadcast batch shape of all fields."""
        return _batch_shape(self, _MR_SPECS)

    def broadcast_to(self, batch_shape: tuple[int, ...]) -> MetallicRoughnessMaterial:
        """Broadcasts every field to ``batch_shape`` (RGB fields keep their 3)."""
        return _broadcast_batch(self, _MR_SPECS, tuple(batch_shape))

    def __getitem__(self, index: Any) -> MetallicRoughnessMaterial:
        """Indexes the batch axes like NumPy (RGB channel axes are kept).

        Fields are first broadcast to :attr:`batch_shape`, so ``index`` may use
        integers, slices, arrays and ``None`` on the batch axes (not ``...``).
        """
        return _index_batch(self, _MR_SPECS, index)


_SG_SPECS = {
    "diffuse": _Spec(True, 0.0, 1.0),
    "specular": _Spec(True, 0.0, 1.0),
    "glossiness": _Spec(False, 0.0, 1.0),
}

# Perceived-brightness weights of the Khronos specular-glossiness converter.
_PERCEIVED_BRIGHTNESS_WEIGHTS = (0.299, 0.587, 0.114)

# The converter divides by metallic and by 1 - metallic where they may be zero; the
# value only matters where the matching lerp weight is nonzero.
_CONVERTER_EPSILON = 1e-6

CONVERSION_METHODS = ("exact", "khronos")


@_register
@dataclasses.dataclass(frozen=True, init=False)
class SpecularGlossinessMaterial:
    r"""A specular-glossiness material (KHR_materials_pbrSpecularGlossiness).

    Its BRDF is ``c_diff / pi + D V F(f0 = specular)``, with the diffuse colour
    ``c_diff = diffuse (1 - max(specular))`` and perceptual roughness
    ``1 - glossiness``. :func:`evaluate` accepts it and evaluates its exact
    metallic-roughness equivalent.

    Attributes:
        diffuse: Linear diffuse colour in ``[0, 1]``.
        specular: Linear specular colour (f0) in ``[0, 1]``.
        glossiness: Glossiness in ``[0, 1]``.

    Examples:
        >>> sg = SpecularGlossinessMaterial(
        ...     diffuse=[0.5, 0.5, 0.5], specular=[0.04, 0.04, 0.04], glossiness=0.7)
        >>> round(float(sg.to_metallic_roughness().perceptual_roughness), 6)
        0.3
    """

    diffuse: Float[Array, "*#batch 3"]
    specular: Float[Array, "*#batch 3"]
    glossiness: Float[Array, "*#batch"]

    def __init__(
        self,
        diffuse: Float[ArrayLike, "*#batch 3"] | Sequence[float],
        specular: Float[ArrayLike, "*#batch 3"] | Sequence[float],
        glossiness: Float[ArrayLike, "*#batch"],
    ) -> None:
        """Converts to arrays and validates.

        Args:
            diffuse: See the class attributes.
            specular: See the class attributes.
            glossiness: See the class attributes.
        """
        object.__setattr__(self, "diffuse", diffuse)
        object.__setattr__(self, "specular", specular)
        object.__setattr__(self, "glossiness", glossiness)
        _validate_fields("SpecularGlossinessMaterial", self, _SG_SPECS)

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """The broadcast batch shape of all fields."""
        return _batch_shape(self, _SG_SPECS)

    def broadcast_to(self, batch_shape: tuple[int, ...]) -> SpecularGlossinessMaterial:
        """Broadcasts every field to ``batch_shape`` (RGB fields keep their 3)."""
        return _broadcast_batch(self, _SG_SPECS, tuple(batch_shape))

    def __getitem__(self, index: Any) -> SpecularGlossinessMaterial:
        """Indexes the batch axes like NumPy (see MetallicRoughnessMaterial)."""
        return _index_batch(self, _SG_SPECS, index)

    def to_metallic_roughness(
        self, *, method: Literal["exact", "khronos"] = "exact"
    ) -> MetallicRoughnessMaterial:
        r"""Converts to a metallic-roughness material.

        ``"exact"`` gives the same BRDF under ``mixing="filament"``: metallic 0,
        ``base_color = diffuse (1 - max(specular))``, ``ior = inf`` (f0 = 1) and
        ``specular_color = specular`` (KHR_materials_specular), as the
        KHR_materials_specular specification recommends. ``"khronos"`` is the
        approximation of the Khronos sample converter for plain glTF without
        extensions: metallic solved from perceived brightness, base colour
        blended from the diffuse and specular estimates; exact only for pure
        dielectrics with f0 = 0.04 and pure metals.

        Args:
            method: ``"exact"`` or ``"khronos"``.

        Returns:
            The metallic-roughness material.

        References:
            Khronos. KHR_materials_specular, section "Conversions". Khronos.
            KHR_materials_pbrSpecularGlossiness, example "convert-between-
            workflows" (three.pbrUtilities.js).
        """
        if method not in CONVERSION_METHODS:
            raise ValueError(
                f"method must be one of {CONVERSION_METHODS}, got {method!r}"
            )
        roughness = 1.0 - self.glossiness
        max_spec = jnp.max(self.specular, axis=-1)
        if method == "exact":
            return MetallicRoughnessMaterial(
                base_color=self.diffuse * (1.0 - max_spec)[..., None],
                metallic=jnp.zeros_like(self.glossiness),
                perceptual_roughness=roughness,
                ior=jnp.full_like(self.glossiness, jnp.inf),
                specular_color=self.specular,
            )
        d = _DEFAULT_DIELECTRIC_F0
        w = jnp.asarray(_PERCEIVED_BRIGHTNESS_WEIGHTS, dtype=self.diffuse.dtype)
        diffuse_b = safe_sqrt(jnp.sum(w * self.diffuse * self.diffuse, axis=-1))
        specular_b = safe_sqrt(jnp.sum(w * self.specular * self.specular, axis=-1))
        one_minus_s = 1.0 - max_spec
        # Solve d m^2 + b m + c = 0 for metallic m (the converter's quadratic).
        b = diffuse_b * one_minus_s / (1.0 - d) + specular_b - 2.0 * d
        c = d - specular_b
        disc = jnp.maximum(b * b - 4.0 * d * c, 0.0)
        metallic = jnp.clip((-b + safe_sqrt(disc)) / (2.0 * d), 0.0, 1.0)
        metallic = jnp.where(specular_b < d, jnp.zeros_like(metallic), metallic)
        from_diffuse = (
            self.diffuse
            * (
                one_minus_s
                / (1.0 - d)
                / jnp.maximum(1.0 - metallic, _CONVERTER_EPSILON)
            )[..., None]
        )
        from_specular = (self.specular - d * (1.0 - metallic)[..., None]) / jnp.maximum(
            metallic, _CONVERTER_EPSILON
        )[..., None]
        t = (metallic * metallic)[..., None]
        base = jnp.clip(from_diffuse + (from_specular - from_diffuse) * t, 0.0, 1.0)
        return MetallicRoughnessMaterial(
            base_color=base, metallic=metallic, perceptual_roughness=roughness
        )


Material = MetallicRoughnessMaterial | SpecularGlossinessMaterial


def check_material(material: Material) -> None:
    """Checks a (possibly traced) material's ranges with ``checkify``.

    Construction checks concrete values eagerly; under ``jit`` the values are
    tracers, so call this inside the jitted function and wrap it with
    ``jax.experimental.checkify.checkify`` to get the error out.

    Args:
        material: The material to check.

    Examples:
        >>> from jax.experimental import checkify
        >>> @jax.jit
        ... def f(r):
        ...     m = MetallicRoughnessMaterial(
        ...         base_color=[0.5, 0.5, 0.5], metallic=0.0, perceptual_roughness=r)
        ...     check_material(m)
        ...     return m.perceptual_roughness
        >>> err, _ = checkify.checkify(f)(1.5)
        >>> "perceptual_roughness" in str(err.get())
        True
    """
    specs = _MR_SPECS if isinstance(material, MetallicRoughnessMaterial) else _SG_SPECS
    cls_name = type(material).__name__
    for name, spec in specs.items():
        value = getattr(material, name)
        if value is None:
            continue
        ok = (value >= spec.low) & (value <= spec.high)
        ok = ok & (~jnp.isnan(value) if spec.allow_inf else jnp.isfinite(value))
        finite = "not NaN" if spec.allow_inf else "finite"
        checkify.check(
            jnp.all(ok),
            f"{cls_name}.{name} must lie in [{spec.low}, {spec.high}] and be {finite}",
        )


# --------------------------------------------------------------------------------
# Lobes
# --------------------------------------------------------------------------------


def _above_horizon(n_dot_v: Array, n_dot_l: Array) -> Array:
    # n.v > 0 and n.l > 0, written as "not min(n.v, n.l) <= 0": the minimum
    # propagates NaN, so a NaN cosine counts as above the horizon whatever the
    # other one is, and the NaN reaches the result instead of being replaced by
    # the lower hemisphere's zero.
    return ~(jnp.minimum(n_dot_v, n_dot_l) <= 0)


def _choose(kind: str, name: str, table: dict[str, Any] | tuple[str, ...]) -> Any:
    if name not in table:
        valid = ", ".join(sorted(table))
        raise ValueError(f"unknown {kind} {name!r}; valid names: {valid}")
    return table[name] if isinstance(table, dict) else name


def specular_lobe(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    n_dot_h: Float[ArrayLike, "*#batch"],
    l_dot_h: Float[ArrayLike, "*#batch"],
    f0: Float[ArrayLike, "*#batch 3"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    f90: Float[ArrayLike, "*#batch 3"] | float = 1.0,
    sin2_theta_h: Float[ArrayLike, "*#batch"] | None = None,
    ndf: str = "ggx",
    visibility: str = "smith_ggx_correlated",
) -> Float[Array, "*batch 3"]:
    r"""The single-scattering specular microfacet lobe ``D V F``.

    .. math:: f_s = D(h)\,V(v, l)\,F(v\cdot h), \quad V = \frac{G_2}{4\,n\cdot v\,
       n\cdot l}

    Args:
        n_dot_v: Cosine of the view direction.
        n_dot_l: Cosine of the light direction.
        n_dot_h: Cosine of the half vector.
        l_dot_h: Cosine between light (or view) and half vector.
        f0: RGB reflectance at normal incidence.
        alpha: Width of the NDF.
        f90: RGB reflectance at grazing incidence.
        sin2_theta_h: Optional cancellation-free ``|n x h|^2``.
        ndf: Name in :data:`NDFS`.
        visibility: Name in :data:`VISIBILITY_TERMS`.

    Returns:
        RGB specular BRDF in 1/sr (zero below the horizon).

    References:
        Cook, Torrance. "A Reflectance Model for Computer Graphics". ACM TOG 1(1),
        1982. Walter et al. 2007, eq. 20.

    Examples:
        >>> f = specular_lobe(1.0, 1.0, 1.0, 1.0, jnp.ones(3), 0.5)
        >>> round(float(f[0]), 4)  # D(peak) V = 1.2732 * 0.25
        0.3183
    """
    ndf_fn = _choose("ndf", ndf, NDFS)
    vis_fn = _choose("visibility", visibility, VISIBILITY_TERMS)
    if ndf == "blinn_phong":
        D = ndf_fn(n_dot_h, alpha)
    else:
        D = ndf_fn(n_dot_h, alpha, sin2_theta_h=sin2_theta_h)
    V = vis_fn(n_dot_v, n_dot_l, alpha)
    F = fresnel_schlick(jnp.asarray(l_dot_h)[..., None], f0, f90=f90)
    front = _above_horizon(jnp.asarray(n_dot_v), jnp.asarray(n_dot_l))
    return jnp.where(front, D * V, 0.0)[..., None] * F


def diffuse_lobe(
    diffuse_color: Float[ArrayLike, "*#batch 3"],
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    l_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    diffuse: str = "lambert",
) -> Float[Array, "*batch 3"]:
    r"""The diffuse lobe: the diffuse colour times a diffuse term.

    .. math:: f_d = c_{diff}\,\mathrm{term}(n\cdot v, n\cdot l, l\cdot h, \alpha)

    Args:
        diffuse_color: RGB diffuse albedo (``base_color (1 - metallic)``).
        n_dot_v: Cosine of the view direction.
        n_dot_l: Cosine of the light direction.
        l_dot_h: Cosine between light and half vector.
        alpha: GGX width (used by Burley).
        diffuse: Name in :data:`DIFFUSE_TERMS`.

    Returns:
        RGB diffuse BRDF in 1/sr (zero below the horizon).

    Examples:
        >>> f = diffuse_lobe(jnp.ones(3), 1.0, 1.0, 1.0, 0.5)
        >>> round(float(f[1]), 6)
        0.31831
    """
    term = _choose("diffuse term", diffuse, DIFFUSE_TERMS)
    value = term(n_dot_v, n_dot_l, l_dot_h, alpha)
    front = _above_horizon(jnp.asarray(n_dot_v), jnp.asarray(n_dot_l))
    return jnp.where(front, value, 0.0)[..., None] * jnp.asarray(diffuse_color)


def clearcoat_lobe(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    n_dot_h: Float[ArrayLike, "*#batch"],
    l_dot_h: Float[ArrayLike, "*#batch"],
    clearcoat: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    sin2_theta_h: Float[ArrayLike, "*#batch"] | None = None,
    mixing: str = "filament",
) -> tuple[Float[Array, "*batch"], Float[Array, "*batch"]]:
    r"""The clearcoat layer: its lobe and the attenuation of what lies below.

    Filament: ``F_c = clearcoat F_Schlick(0.04, 1, l.h)``, lobe ``D V_Kelemen F_c``,
    base attenuated by ``1 - F_c``. glTF (KHR_materials_clearcoat): ``F_c =
    clearcoat F_Schlick(0.04, 1, n_c.v)``, lobe ``F_c D V_SmithGGXCorrelated``,
    base attenuated by ``1 - F_c``. Cosines are taken with the clearcoat normal.

    Args:
        n_dot_v: Cosine of the view direction with the clearcoat normal.
        n_dot_l: Cosine of the light direction with the clearcoat normal.
        n_dot_h: Cosine of the half vector with the clearcoat normal.
        l_dot_h: Cosine between light and half vector.
        clearcoat: Clearcoat strength in ``[0, 1]``.
        alpha: Clearcoat GGX width.
        sin2_theta_h: Optional cancellation-free ``|n_c x h|^2``.
        mixing: ``"filament"`` or ``"gltf"``.

    Returns:
        ``(lobe, attenuation)``: the scalar clearcoat BRDF (1/sr) and the factor
        for the base layer.

    References:
        Filament section 4.9 ("Clear coat model"). Khronos.
        KHR_materials_clearcoat, glTF 2.0 extension specification.

    Examples:
        >>> lobe, att = clearcoat_lobe(1.0, 1.0, 1.0, 1.0, 1.0, 0.5)
        >>> round(float(att), 6)
        0.96
    """
    _choose("mixing mode", mixing, MIXING_MODES)
    cc = jnp.asarray(clearcoat)
    D = ndf_ggx(n_dot_h, alpha, sin2_theta_h=sin2_theta_h)
    front = _above_horizon(jnp.asarray(n_dot_v), jnp.asarray(n_dot_l))
    if mixing == "filament":
        Fc = cc * fresnel_schlick(l_dot_h, _CLEARCOAT_F0)
        V = visibility_kelemen(l_dot_h)
    else:
        Fc = cc * fresnel_schlick(n_dot_v, _CLEARCOAT_F0)
        V = visibility_smith_ggx_correlated(n_dot_v, n_dot_l, alpha)
    lobe = jnp.where(front, D * V * Fc, 0.0)
    return lobe, 1.0 - Fc


def sheen_lobe(
    n_dot_v: Float[ArrayLike, "*#batch"],
    n_dot_l: Float[ArrayLike, "*#batch"],
    n_dot_h: Float[ArrayLike, "*#batch"],
    sheen_color: Float[ArrayLike, "*#batch 3"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    sin2_theta_h: Float[ArrayLike, "*#batch"] | None = None,
) -> tuple[Float[Array, "*batch 3"], Float[Array, "*batch"]]:
    r"""The sheen layer (KHR_materials_sheen): its lobe and the base scaling.

    .. math:: f_{sheen} = c_{sheen}\,D_{Charlie}(h)\,V_{Charlie}(v, l),\quad
       s = \min(1 - \max(c_{sheen}) E(n\cdot v),\ 1 - \max(c_{sheen}) E(n\cdot l))

    where ``E`` is :func:`sheen_directional_albedo`; the base layers are scaled by
    ``s`` so that sheen adds no energy.

    Args:
        n_dot_v: Cosine of the view direction.
        n_dot_l: Cosine of the light direction.
        n_dot_h: Cosine of the half vector.
        sheen_color: RGB sheen colour.
        alpha: Sheen width ``sheen_perceptual_roughness**2``.
        sin2_theta_h: Optional cancellation-free ``|n x h|^2``.

    Returns:
        ``(lobe, scaling)``: RGB sheen BRDF (1/sr) and the base-layer scaling.

    References:
        Khronos. KHR_materials_sheen, "Albedo-scaling technique". Estevez, Kulla
        2017.

    Examples:
        >>> lobe, s = sheen_lobe(1.0, 1.0, 1.0, jnp.zeros(3), 0.25)
        >>> float(s)
        1.0
    """
    D = ndf_charlie(n_dot_h, alpha, sin2_theta_h=sin2_theta_h)
    V = visibility_charlie(n_dot_v, n_dot_l, alpha)
    sheen_color = jnp.asarray(sheen_color)
    strength = jnp.max(sheen_color, axis=-1)
    scaling = jnp.minimum(
        1.0 - strength * sheen_directional_albedo(n_dot_v, alpha),
        1.0 - strength * sheen_directional_albedo(n_dot_l, alpha),
    )
    return (D * V)[..., None] * sheen_color, scaling


def anisotropic_alphas(
    alpha: Float[ArrayLike, "*#batch"], strength: Float[ArrayLike, "*#batch"]
) -> tuple[Float[Array, "*batch"], Float[Array, "*batch"]]:
    r"""Tangent and bitangent widths of KHR_materials_anisotropy.

    .. math:: \alpha_t = \mathrm{lerp}(\alpha, 1, s^2),\quad \alpha_b = \alpha

    Args:
        alpha: Isotropic GGX width.
        strength: Anisotropy strength in ``[0, 1]``.

    Returns:
        ``(alpha_t, alpha_b)``.

    References:
        Khronos. KHR_materials_anisotropy, "Implementation".

    Examples:
        >>> [float(a) for a in anisotropic_alphas(0.25, 1.0)]
        [1.0, 0.25]
    """
    a = jnp.asarray(alpha)
    s = jnp.asarray(strength)
    at = a + (1.0 - a) * s * s
    return at, jnp.broadcast_to(a, at.shape)


# --------------------------------------------------------------------------------
# Models
# --------------------------------------------------------------------------------


def _check_direction(name: str, x: Any) -> Array:
    x = jnp.asarray(x)
    if x.ndim == 0 or x.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got shape {x.shape}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        raise TypeError(f"{name} must be a float array, got dtype {x.dtype}")
    return x


# Largest |length - 1| of a direction accepted as a unit vector: float16's
# rounding of a normalised vector is about 1e-3; a direction of the wrong length
# (2 n, 10 v) is far outside.
_UNIT_TOLERANCE = 4e-3


def _check_unit(name: str, x: Array) -> None:
    """Refuses a concrete direction that is neither unit length nor zero.

    NaN and zero-length vectors pass (they have a documented result); traced
    directions cannot be inspected and are used as given.
    """
    if not _is_concrete(x):
        return
    length = np.sqrt(np.sum(np.square(np.asarray(x, np.float64)), axis=-1))
    bad = np.abs(length - 1.0) > _UNIT_TOLERANCE
    bad &= (length != 0.0) & ~np.isnan(length)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f" at index {index}" if index else ""
        raise ValueError(
            f"{name} must be a unit vector (or zero), got length "
            f"{float(length[index]):.6g}{where}"
        )


def _check_broadcast(
    names_shapes: list[tuple[str, tuple[int, ...]]],
) -> tuple[int, ...]:
    try:
        return tuple(np.broadcast_shapes(*(s for _, s in names_shapes)))
    except ValueError:
        desc = ", ".join(f"{n}: {s}" for n, s in names_shapes)
        raise ValueError(f"batch shapes do not broadcast ({desc})") from None


@dataclasses.dataclass(frozen=True)
class _Layers:
    """Per-layer parts of the BRDF, before the cosine factors are applied."""

    base: Array  # reflection of the base layers (diffuse + specular [+ sheen])
    coat: Array | None  # clearcoat lobe, w.r.t. its own normal
    coat_n_dot_l: Array | None
    transmission: Array | None  # diffuse transmission (l below the surface)


def _companion(x: Array | None) -> Array:
    # Companion fields of an enabled extension are filled at construction.
    assert x is not None
    return x


def _shading_frame(
    n: Array, v: Array, l: Array, mask: Array, *, compensated: bool = False
) -> dict[str, Array]:
    # Cosines of the half vector without normalising h: with hv = v + l,
    #   n.h = (n.v + n.l) / |hv|,  l.h = (1 + v.l) / |hv| = |hv| / 2,
    #   sin^2(theta_h) = |n x hv|^2 / |hv|^2   (no cancellation near the peak).
    # Double-where (STYLE.md section 5): the cosines are computed from the raw
    # vectors, whose values and derivatives are finite everywhere (|hv|^2 is kept
    # above _MIN_HALF_VECTOR_LENGTH2), and replaced outside `mask` by those of
    # n = v = l = +z, where every term is smooth; the caller selects its result
    # to zero there. Neither the value nor the gradient is then NaN at n.v = 0,
    # n.l <= 0, v = -l or zero-length vectors. `mask` is also true where a cosine
    # is NaN, which then reaches the result. Substituting the scalars rather
    # than the vectors keeps XLA from materialising three (..., 3) copies.
    # compensated=True (precision="compensated"): the two dot products, v + l and
    # n x (v + l) are computed with error-free transformations (jaxpbr._math), as
    # if in twice the precision; those are the roundings the model's conditioning
    # amplifies (by 2/alpha near the peak, by 1/(n.v + n.l) at grazing angles).
    # |v + l|^2 itself only gives l.h = |v + l| / 2 to the Fresnel term, which is
    # well conditioned, and is formed plainly in both modes.
    if compensated:
        n_dot_v = dot_compensated(n, v)
        n_dot_l = dot_compensated(n, l)
        hv, hv_lo = add_compensated(v, l)
        cross2 = squared_norm(cross_compensated(n, hv, hv_lo))
    else:
        n_dot_v = dot(n, v)
        n_dot_l = dot(n, l)
        hv = v + l
        cross2 = squared_norm(cross(n, hv))
    len2 = squared_norm(hv)
    # The terms see the cosines clamped to _MIN_COSINE, and the half vector lifted
    # along n to match: hv' = hv + delta n (delta the sum of the two clamps, zero
    # where none acts), so that n.hv' = n.v' + n.l', n x hv' = n x hv and, n being
    # a unit vector, |hv'|^2 = |n x hv|^2 + (n.hv')^2 describe one vector. Above
    # the horizon |hv'| >= n.hv' >= 2 _MIN_COSINE, so h' = hv' / |hv'| is a unit
    # vector however small |v + l| is. Formed from its two components, the length
    # also costs fewer operations than |v + l|^2, and it keeps GGX's ratio exact at
    # the peak (|n x hv| = 0 gives D = 1 / (pi alpha^2) however v + l rounded).
    c_v = jnp.maximum(n_dot_v, _MIN_COSINE)
    c_l = jnp.maximum(n_dot_l, _MIN_COSINE)
    c_hv = c_v + c_l
    len2_c = cross2 + c_hv * c_hv
    inv_len = jax.lax.rsqrt(jnp.maximum(len2_c, _MIN_HALF_VECTOR_LENGTH2))
    one = jnp.ones_like(n_dot_v)
    # What a caller does not use is removed by XLA (the default model uses the
    # unnormalised n_dot_hv, cross2_hv and len2_hv, and no 1/|v + l|).
    return {
        "n_dot_v": jnp.where(mask, c_v, one),
        "n_dot_l": jnp.where(mask, c_l, one),
        "n_dot_h": jnp.where(mask, c_hv * inv_len, one),
        # Finite everywhere (len2 is clamped), so it needs no mask: leaving it
        # unmasked keeps n out of the Fresnel term's inputs.
        "l_dot_h": 0.5 * jnp.sqrt(jnp.maximum(len2, _MIN_HALF_VECTOR_LENGTH2)),
        "sin2_theta_h": jnp.where(mask, cross2 * (inv_len * inv_len), 0.0 * one),
        "n_dot_hv": jnp.where(mask, c_hv, one),
        "cross2_hv": jnp.where(mask, cross2, 0.0 * one),
        "len2_hv": jnp.where(mask, len2_c, one),
        "hv": hv,
        "inv_len": inv_len,
    }


def _dielectric_f0_f90(m: MetallicRoughnessMaterial) -> tuple[Array, Array]:
    base_f0 = (
        f0_from_reflectance(m.reflectance) if m.ior is None else f0_from_ior(m.ior)
    )
    # Shape (..., 1) for a white specular colour, (..., 3) for a tinted one.
    f0 = base_f0[..., None]
    if m.specular_color is not None:
        f0 = f0 * m.specular_color
    f0 = jnp.minimum(f0, 1.0)
    return f0 * m.specular_factor[..., None], m.specular_factor[..., None]


def _layers(
    m: MetallicRoughnessMaterial,
    n: Array,
    v: Array,
    l: Array,
    tangent: Array | None,
    clearcoat_normal: Array | None,
    *,
    ndf: str,
    visibility: str,
    fresnel: str,
    diffuse: str,
    mixing: str,
    precision: str,
    multiple_scattering: str = "none",
    dfg_table: ibl.DFGTable | None = None,
) -> _Layers:
    raw_n_dot_v = dot(n, v)
    raw_n_dot_l = dot(n, l)
    compensated = precision == "compensated"
    if compensated:
        raw_n_dot_v = dot_compensated(n, v)
        raw_n_dot_l = dot_compensated(n, l)
    front = _above_horizon(raw_n_dot_v, raw_n_dot_l)
    g = _shading_frame(n, v, l, front, compensated=compensated)
    alpha = perceptual_roughness_to_alpha(m.perceptual_roughness)

    diel_f0, diel_f90 = _dielectric_f0_f90(m)
    metallic = m.metallic[..., None]
    base_color = m.base_color

    # Specular D V with the lobe's f0/f90 kept apart for the two mixing modes.
    if m.anisotropy_strength is not None:
        if ndf != "ggx" or visibility != "smith_ggx_correlated":
            raise ValueError(
                "anisotropy is implemented for ndf='ggx' with "
                "visibility='smith_ggx_correlated' only"
            )
        assert tangent is not None
        t0 = tangent - n * dot(tangent, n)[..., None]
        t0 = safe_normalize(t0)
        b0 = cross(n, t0)
        rotation = _companion(m.anisotropy_rotation)
        cr = jnp.cos(rotation)[..., None]
        sr = jnp.sin(rotation)[..., None]
        t = cr * t0 + sr * b0
        b = cr * b0 - sr * t0
        at, ab = anisotropic_alphas(alpha, m.anisotropy_strength)
        inv_len = g["inv_len"]
        hv = g["hv"]
        zero = jnp.zeros_like(inv_len)

        def masked(x: Array) -> Array:
            return jnp.where(front, x, zero)

        D = ndf_ggx_anisotropic(
            g["n_dot_h"],
            masked(dot(t, hv) * inv_len),
            masked(dot(b, hv) * inv_len),
            at,
            ab,
        )
        V = visibility_smith_ggx_anisotropic_correlated(
            g["n_dot_v"],
            g["n_dot_l"],
            masked(dot(t, v)),
            masked(dot(b, v)),
            masked(dot(t, l)),
            masked(dot(b, l)),
            at,
            ab,
        )
        signed_dv = jnp.where(front, D * V, -jnp.ones_like(D))
        # The terms' own masks would replace a NaN by zero: NaN directions, and a
        # NaN tangent below the horizon too, are made to propagate here.
        nan_in = jnp.isnan(jnp.minimum(raw_n_dot_v, raw_n_dot_l))
        nan_in = nan_in | jnp.isnan(squared_norm(tangent))
        signed_dv = jnp.where(nan_in, jnp.full_like(D, jnp.nan), signed_dv)
    else:
        ndf_fn = _choose("ndf", ndf, NDFS)
        vis_fn = _choose("visibility", visibility, VISIBILITY_TERMS)
        # D V as one quotient where the terms have a ratio form (the default
        # GGX + height-correlated Smith): the front mask guarantees a positive
        # denominator, so the model divides once, by a safe denominator. The GGX
        # ratio is scaled by _DV_SCALE to keep it inside float32's range.
        d_num: Array
        d_den: Array | float
        v_num: Array
        v_den: Array | float
        if ndf == "ggx":
            scale = _DV_SCALE if jnp.finfo(alpha.dtype).maxexp >= 128 else 1.0
            d_num, d_den = _ndf_ggx_ratio(
                g["n_dot_hv"],
                alpha,
                g["cross2_hv"],
                length2=g["len2_hv"],
                scale=scale,
            )
        elif ndf == "blinn_phong":
            d_num, d_den = ndf_fn(g["n_dot_h"], alpha), 1.0
        else:
            d_num = ndf_fn(g["n_dot_h"], alpha, sin2_theta_h=g["sin2_theta_h"])
            d_den = 1.0
        if visibility == "smith_ggx_correlated":
            v_num, v_den = _visibility_smith_ggx_correlated_ratio(
                g["n_dot_v"], g["n_dot_l"], alpha
            )
        else:
            v_num, v_den = vis_fn(g["n_dot_v"], g["n_dot_l"], alpha), 1.0
        den = jnp.asarray(d_den * v_den)
        num = d_num * v_num
        # One division, last: see the note below on the sign of D V. The
        # quotient's derivative is formed from the quotient (_math.quotient):
        # JAX's num / den**2 underflows at the grazing mirror configuration.
        signed_dv = quotient(
            jnp.where(front, num, -jnp.ones_like(num)),
            jnp.where(front, den, jnp.ones_like(den)),
        )
        if ndf != "ggx" and visibility != "smith_ggx_correlated":
            # Both terms are evaluated by their public functions, whose masks
            # replace a NaN cosine by zero; elsewhere a NaN direction reaches
            # D V by arithmetic alone.
            nan_in = jnp.isnan(jnp.minimum(raw_n_dot_v, raw_n_dot_l))
            signed_dv = jnp.where(nan_in, jnp.full_like(num, jnp.nan), signed_dv)

    # The front mask is carried by the sign of D V from here on (D V >= 0 in
    # front, -1 outside), so that the final per-channel combination reads one
    # per-sample array instead of the three direction arrays again to recompute
    # n.v and n.l: XLA materialises the result of the division (an expensive op)
    # and recomputes cheap ops such as this mask in the consumer, so the mask must
    # be inside the division. Worth ~20 % of the default model's throughput
    # (benchmarks/README.md); values and gradients are unchanged. A NaN D V (from
    # a NaN direction) counts as in front, so that it propagates.
    front = ~(signed_dv < 0)
    fm = front[..., None]
    DV = jnp.where(front, signed_dv, jnp.zeros_like(signed_dv))

    lh = g["l_dot_h"][..., None]
    if fresnel == "schlick":
        F_diel = fresnel_schlick(lh, diel_f0, f90=diel_f90)
    else:
        # Exact dielectric Fresnel, rescaled so that it still meets the tinted f0
        # and f90 of the specular extension: F = f0 + (f90 - f0) (F_eta - F_eta(0))
        # / (1 - F_eta(0)) (exact when specular_color = specular_factor = 1).
        eta = (
            ior_from_f0(jnp.minimum(f0_from_reflectance(m.reflectance), 1.0))
            if (m.ior is None)
            else m.ior
        )
        eta = eta[..., None]
        fe = fresnel_dielectric(lh, eta)
        fe0 = f0_from_ior(eta)
        # At eta -> inf the exact curve is flat (F = 1 at every angle) and carries
        # no angular shape to rescale: the Schlick weight takes over there.
        span = 1.0 - fe0
        shaped = span > jnp.finfo(fe.dtype).eps
        w = jnp.where(
            shaped,
            (fe - fe0) / jnp.where(shaped, span, jnp.ones_like(span)),
            fresnel_schlick(lh, 0.0),
        )
        F_diel = diel_f0 + (diel_f90 - diel_f0) * w
    # The metal's Schlick Fresnel is affine in the base colour: F_metal = fw +
    # base_color (1 - fw), with the Schlick weight fw = F(f0 = 0, f90 = 1).
    fw = fresnel_schlick(lh, 0.0)

    term = _choose("diffuse term", diffuse, DIFFUSE_TERMS)
    kd = term(g["n_dot_v"], g["n_dot_l"], g["l_dot_h"], alpha)[..., None]
    dt = m.diffuse_transmission
    if dt is not None:
        kd = kd * (1.0 - dt[..., None])

    # The whole base layer is written as A + B base_color, with A and B one
    # scalar per sample when the specular colour is white: XLA then materialises
    # two per-sample arrays instead of several per-channel ones (see
    # benchmarks/README.md). Filament:
    #   (1 - m) c kd + DV (F_diel (1 - m) + F_metal m)
    # glTF Appendix B (the diffuse attenuated by 1 - max(F_diel)):
    #   (1 - m) (c kd (1 - max F_diel) + F_diel DV) + m F_metal DV
    DV1 = DV[..., None]
    if mixing == "filament":
        diffuse_weight = (1.0 - metallic) * kd
    else:
        diffuse_weight = (
            (1.0 - metallic) * kd * (1.0 - jnp.max(F_diel, axis=-1, keepdims=True))
        )
    A = DV1 * (F_diel * (1.0 - metallic) + metallic * fw)
    B = diffuse_weight + DV1 * metallic * (1.0 - fw)
    if multiple_scattering == "none":
        base = A + B * base_color
    else:
        # Opt-in compensation (a separate branch: the default program above is
        # unchanged). The specular part is split from the diffuse one; its f0 and
        # f90 are those of the Filament/glTF mix of the dielectric and the metal.
        assert dfg_table is not None
        specular = A + DV1 * metallic * (1.0 - fw) * base_color
        f0_mix = diel_f0 * (1.0 - metallic) + metallic * base_color
        f90_mix = diel_f90 * (1.0 - metallic) + metallic
        pr = m.perceptual_roughness
        if multiple_scattering == "filament":
            specular = specular * ibl.energy_compensation_filament(
                dfg_table, g["n_dot_v"], pr, f0_mix
            )
        else:
            e_avg = ibl.lookup_albedo(dfg_table, g["n_dot_v"], pr)[1]
            f_ms = ibl.multiple_scattering_fresnel(
                ibl.average_fresnel_schlick(f0_mix, f90=f90_mix), e_avg[..., None]
            )
            lobe_ms = ibl.kulla_conty_lobe(dfg_table, g["n_dot_v"], g["n_dot_l"], pr)
            specular = specular + f_ms * lobe_ms[..., None]
        base = diffuse_weight * base_color + specular

    if m.sheen_color is not None:
        sheen_alpha = jnp.square(_companion(m.sheen_perceptual_roughness))
        sheen_rgb, scaling = sheen_lobe(
            g["n_dot_v"],
            g["n_dot_l"],
            g["n_dot_h"],
            m.sheen_color,
            jnp.maximum(sheen_alpha, _MIN_SHEEN_ALPHA),
            sin2_theta_h=g["sin2_theta_h"],
        )
        base = base * scaling[..., None] + sheen_rgb
    base = jnp.where(fm, base, 0.0)

    coat = coat_nl = None
    if m.clearcoat is not None:
        nc = n if clearcoat_normal is None else clearcoat_normal
        c_nv = dot(nc, v)
        c_nl = dot(nc, l)
        c_front = _above_horizon(c_nv, c_nl)
        gc = _shading_frame(nc, v, l, c_front, compensated=compensated)
        cc_alpha = perceptual_roughness_to_alpha(
            _companion(m.clearcoat_perceptual_roughness)
        )
        lobe, attenuation = clearcoat_lobe(
            gc["n_dot_v"],
            gc["n_dot_l"],
            gc["n_dot_h"],
            gc["l_dot_h"],
            m.clearcoat,
            cc_alpha,
            sin2_theta_h=gc["sin2_theta_h"],
            mixing=mixing,
        )
        # The lobe's NDF replaces a NaN cosine by zero: propagate it.
        c_nan = jnp.isnan(jnp.minimum(c_nv, c_nl))
        lobe = jnp.where(c_nan, jnp.full_like(lobe, jnp.nan), lobe)
        base = base * jnp.where(c_front, attenuation, 1.0)[..., None]
        coat = jnp.broadcast_to(jnp.where(c_front, lobe, 0.0)[..., None], base.shape)
        coat_nl = jnp.where(c_front, c_nl, 0.0)

    transmission = None
    if dt is not None:
        # Diffuse transmission (KHR_materials_diffuse_transmission): a Lambertian
        # BTDF for l in the lower hemisphere, v in the upper one. In glTF mode it
        # is attenuated by the dielectric Fresnel of the mirrored light direction
        # l' = l - 2 (n.l) n, as the diffuse reflection would be.
        back = (raw_n_dot_v > 0) & (raw_n_dot_l < 0)
        bm = back[..., None]
        l_mirror = l - 2.0 * raw_n_dot_l[..., None] * n
        gt = _shading_frame(n, v, l_mirror, back, compensated=compensated)
        btdf = (
            (1.0 - metallic)
            * dt[..., None]
            * _companion(m.diffuse_transmission_color)
            * _INV_PI
        )
        if mixing == "gltf":
            # Schlick in both Fresnel modes: only its maximum over RGB is used, as
            # an energy split, not as a reflectance.
            Ft = fresnel_schlick(gt["l_dot_h"][..., None], diel_f0, f90=diel_f90)
            btdf = btdf * (1.0 - jnp.max(Ft, axis=-1, keepdims=True))
        if m.sheen_color is not None:
            sheen_alpha = jnp.maximum(
                jnp.square(_companion(m.sheen_perceptual_roughness)), _MIN_SHEEN_ALPHA
            )
            strength = jnp.max(m.sheen_color, axis=-1)
            btdf = (
                btdf
                * (
                    1.0
                    - strength * sheen_directional_albedo(gt["n_dot_v"], sheen_alpha)
                )[..., None]
            )
        transmission = jnp.where(bm, btdf, 0.0)

    return _Layers(
        base=base, coat=coat, coat_n_dot_l=coat_nl, transmission=transmission
    )


def _prepare(
    material: Material,
    n: Any,
    v: Any,
    l: Any,
    tangent: Any,
    clearcoat_normal: Any,
    options: dict[str, str],
) -> tuple[MetallicRoughnessMaterial, Array, Array, Array, Array | None, Array | None]:
    if isinstance(material, SpecularGlossinessMaterial):
        material = material.to_metallic_roughness(method="exact")
    if not isinstance(material, MetallicRoughnessMaterial):
        raise TypeError(
            "material must be a MetallicRoughnessMaterial or "
            f"SpecularGlossinessMaterial, got {type(material).__name__}"
        )
    _choose("ndf", options["ndf"], NDFS)
    _choose("visibility", options["visibility"], VISIBILITY_TERMS)
    _choose("fresnel mode", options["fresnel"], FRESNEL_MODES)
    _choose("diffuse term", options["diffuse"], DIFFUSE_TERMS)
    _choose("mixing mode", options["mixing"], MIXING_MODES)
    _choose("precision mode", options["precision"], PRECISION_MODES)
    n = _check_direction("n", n)
    v = _check_direction("v", v)
    l = _check_direction("l", l)
    shapes = [("n", n.shape[:-1]), ("v", v.shape[:-1]), ("l", l.shape[:-1])]
    shapes.append(("material", material.batch_shape))
    if material.anisotropy_strength is not None:
        if tangent is None:
            raise ValueError(
                "tangent is required when the material has anisotropy_strength"
            )
    if tangent is not None:
        tangent = _check_direction("tangent", tangent)
        shapes.append(("tangent", tangent.shape[:-1]))
    if clearcoat_normal is not None:
        clearcoat_normal = _check_direction("clearcoat_normal", clearcoat_normal)
        shapes.append(("clearcoat_normal", clearcoat_normal.shape[:-1]))
    batch = _check_broadcast(shapes)
    for name, direction in (("n", n), ("v", v), ("l", l)):
        _check_unit(name, direction)
    if clearcoat_normal is not None:
        _check_unit("clearcoat_normal", clearcoat_normal)
    dtype = jnp.result_type(n, v, l, material.base_color)

    # Everything is broadcast to one batch shape up front, so that no operation
    # below relies on implicit rank promotion (free under jit: XLA fuses it).
    def vec(x: Array) -> Array:
        return jnp.broadcast_to(x.astype(dtype), (*batch, 3))

    def opt(x: Array | None) -> Array | None:
        return None if x is None else vec(x)

    mr: MetallicRoughnessMaterial = jax.tree_util.tree_map(
        lambda x: x.astype(dtype), material.broadcast_to(batch)
    )
    return mr, vec(n), vec(v), vec(l), opt(tangent), opt(clearcoat_normal)


def _check_multiple_scattering(
    mode: str, table: ibl.DFGTable | None, ndf: str, visibility: str
) -> None:
    _choose("multiple scattering mode", mode, MULTIPLE_SCATTERING_MODES)
    if mode == "none":
        if table is not None:
            raise ValueError(
                "dfg_table is only used with multiple_scattering in "
                f"{MULTIPLE_SCATTERING_MODES[1:]}"
            )
        return
    if table is None:
        raise ValueError(f"multiple_scattering={mode!r} needs a dfg_table")
    if ndf != "ggx":
        raise ValueError(f"multiple_scattering={mode!r} is for ndf='ggx' only")
    if ibl.DFG_VISIBILITY[table.visibility] != visibility:
        raise ValueError(
            f"the dfg_table was built for visibility "
            f"{ibl.DFG_VISIBILITY[table.visibility]!r}, not {visibility!r}"
        )


def evaluate(
    material: Material,
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
    l: Float[ArrayLike, "*#batch 3"],
    *,
    tangent: Float[ArrayLike, "*#batch 3"] | None = None,
    clearcoat_normal: Float[ArrayLike, "*#batch 3"] | None = None,
    ndf: str = "ggx",
    visibility: str = "smith_ggx_correlated",
    fresnel: str = "schlick",
    diffuse: str = "lambert",
    mixing: str = "filament",
    precision: str = "fast",
    multiple_scattering: str = "none",
    dfg_table: ibl.DFGTable | None = None,
) -> Float[Array, "*batch 3"]:
    r"""The material's BRDF ``f_r(v, l)`` in 1/sr, without the cosine.

    Default (Filament's standard model):

    .. math:: f_r = \frac{c_{base}(1 - m)}{\pi} + D V \left(F_{diel}(1 - m)
       + F_{metal}\,m\right)

    ``mixing="gltf"`` uses glTF 2.0 Appendix B instead: the dielectric is
    ``mix(diffuse, D V, F)`` with the diffuse attenuated by ``1 - max(F)``.
    Extensions layer on top: sheen scales the base by its albedo and adds its
    lobe; clearcoat attenuates everything below by ``1 - F_c`` and adds its lobe,
    evaluated with ``clearcoat_normal`` (defaults to ``n``); diffuse transmission
    returns a Lambertian BTDF for ``l`` below the surface. Zero whenever
    ``n.v <= 0`` or ``n.l <= 0`` (except the transmission).

    Multiple scattering (opt-in, ``ndf="ggx"`` only): ``"kulla_conty2017"`` adds
    :math:`F_{ms} f_{ms}` (:func:`jaxpbr.ibl.kulla_conty_lobe`, with Schlick's
    average Fresnel of the lobe's ``f0`` and ``f90``) to the specular lobe;
    ``"filament"`` multiplies it by :math:`1 + f_0 (1 / E(n\cdot v) - 1)`
    (:func:`jaxpbr.ibl.energy_compensation_filament`). The diffuse lobe and the
    other layers are unchanged; anisotropic lobes are compensated with their
    isotropic table entry (an approximation).

    With a separate ``clearcoat_normal`` the coat's cosine factor differs from
    ``n.l``: use :func:`evaluate_cosine` or :func:`shade_punctual` for the
    layer-exact ``f_r cos``.

    Args:
        material: A metallic-roughness or specular-glossiness material.
        n: Unit shading normal, or zero (the result is then 0). Not normalised:
            see the domain of the models in the module docstring.
        v: Unit direction towards the viewer, or zero (the result is then 0).
        l: Unit direction towards the light, or zero (the result is then 0).
        tangent: Tangent (needed for anisotropy, unused otherwise); any length,
            it is orthogonalised against ``n`` and normalised.
        clearcoat_normal: Unit normal of the clearcoat layer (defaults to ``n``);
            zero switches the clearcoat lobe off.
        ndf: Name in :data:`NDFS`.
        visibility: Name in :data:`VISIBILITY_TERMS`.
        fresnel: ``"schlick"`` or ``"dielectric"`` (exact dielectric Fresnel).
        diffuse: Name in :data:`DIFFUSE_TERMS`.
        mixing: Name in :data:`MIXING_MODES`.
        precision: Name in :data:`PRECISION_MODES`: ``"fast"`` or
            ``"compensated"`` (float32 within 1e-5 of float64 everywhere).
        multiple_scattering: Name in :data:`MULTIPLE_SCATTERING_MODES`: the
            specular lobe's energy compensation, ``"none"`` by default.
        dfg_table: Table from :func:`jaxpbr.ibl.dfg_lut` (built with this
            ``visibility``), needed by the compensated modes.

    Returns:
        RGB ``f_r``; its dtype is the common float dtype of the inputs. Finite
        over the whole domain (module docstring), up to ``~1e13`` (``~1e17``
        with a Filament clearcoat) at the grazing mirror configuration of the
        smoothest material; exactly 0 below the horizon and for zero
        directions; NaN (every channel) if a direction holds a NaN.

    Gradient contract:
        Differentiable in every material field and direction, the directions as
        given (a gradient along ``v`` changes its length too; project it out for
        a unit-sphere parameterisation). Exactly zero gradient where the value is
        clamped to zero (below the horizon, zero directions), in perceptual
        roughness below :data:`MIN_PERCEPTUAL_ROUGHNESS`, and in ``n.v`` or
        ``n.l`` below the ``1e-6`` clamp of the terms; finite everywhere in the
        domain, in float32 too, including grazing mirror configurations, ``v =
        -l`` and zero-length vectors.

    References:
        Guy, Agopian. "Physically Based Rendering in Filament", section 4.
        Khronos. glTF 2.0 specification, Appendix B.

    Examples:
        >>> m = MetallicRoughnessMaterial(
        ...     base_color=[0.8, 0.8, 0.8], metallic=0.0, perceptual_roughness=0.5)
        >>> z = jnp.array([0.0, 0.0, 1.0])
        >>> f = evaluate(m, z, z, z)
        >>> round(float(f[0]), 4)  # 0.8 / pi + D V f0 = 0.2546 + 5.093 * 0.25 * 0.04
        0.3056
    """
    options = {
        "ndf": ndf,
        "visibility": visibility,
        "fresnel": fresnel,
        "diffuse": diffuse,
        "mixing": mixing,
        "precision": precision,
    }
    m, n, v, l, tangent, clearcoat_normal = _prepare(
        material, n, v, l, tangent, clearcoat_normal, options
    )
    _check_multiple_scattering(multiple_scattering, dfg_table, ndf, visibility)
    layers = _layers(
        m,
        n,
        v,
        l,
        tangent,
        clearcoat_normal,
        **options,
        multiple_scattering=multiple_scattering,
        dfg_table=dfg_table,
    )
    f = layers.base
    if layers.coat is not None:
        f = f + layers.coat
    if layers.transmission is not None:
        f = f + layers.transmission
    return f


def evaluate_cosine(
    material: Material,
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
    l: Float[ArrayLike, "*#batch 3"],
    *,
    tangent: Float[ArrayLike, "*#batch 3"] | None = None,
    clearcoat_normal: Float[ArrayLike, "*#batch 3"] | None = None,
    ndf: str = "ggx",
    visibility: str = "smith_ggx_correlated",
    fresnel: str = "schlick",
    diffuse: str = "lambert",
    mixing: str = "filament",
    precision: str = "fast",
    multiple_scattering: str = "none",
    dfg_table: ibl.DFGTable | None = None,
) -> Float[Array, "*batch 3"]:
    r"""The BRDF times its cosine, each layer with its own normal.

    .. math:: f_r\cos = f_{base} \max(n\cdot l, 0) + f_{coat} \max(n_c\cdot l, 0)
       + f_{t}\,|n\cdot l|

    This is the integrand of the rendering equation (per unit incident radiance
    and solid angle); it equals ``evaluate(...) * max(n.l, 0)`` when there is no
    separate clearcoat normal and no diffuse transmission.

    Args:
        material: A metallic-roughness or specular-glossiness material.
        n: Unit shading normal, or zero (see :func:`evaluate`).
        v: Unit direction towards the viewer, or zero.
        l: Unit direction towards the light, or zero.
        tangent: Tangent (needed for anisotropy).
        clearcoat_normal: Unit normal of the clearcoat layer, or zero (no coat).
        ndf: Name in :data:`NDFS`.
        visibility: Name in :data:`VISIBILITY_TERMS`.
        fresnel: ``"schlick"`` or ``"dielectric"``.
        diffuse: Name in :data:`DIFFUSE_TERMS`.
        mixing: Name in :data:`MIXING_MODES`.
        precision: Name in :data:`PRECISION_MODES`.
        multiple_scattering: Name in :data:`MULTIPLE_SCATTERING_MODES` (see
            :func:`evaluate`).
        dfg_table: Table from :func:`jaxpbr.ibl.dfg_lut`, needed by the
            compensated modes.

    Returns:
        RGB ``f_r cos`` in 1/sr: finite over the whole domain, 0 and NaN as
        :func:`evaluate`.

    Gradient contract:
        As :func:`evaluate`; the cosine factors are clamped with a zero gradient
        below the horizon (and not clamped above it).

    Examples:
        >>> m = MetallicRoughnessMaterial(
        ...     base_color=[0.8, 0.8, 0.8], metallic=0.0, perceptual_roughness=0.5)
        >>> z = jnp.array([0.0, 0.0, 1.0])
        >>> round(float(evaluate_cosine(m, z, z, z)[0]), 4)
        0.3056
    """
    options = {
        "ndf": ndf,
        "visibility": visibility,
        "fresnel": fresnel,
        "diffuse": diffuse,
        "mixing": mixing,
        "precision": precision,
    }
    m, n, v, l, tangent, clearcoat_normal = _prepare(
        material, n, v, l, tangent, clearcoat_normal, options
    )
    _check_multiple_scattering(multiple_scattering, dfg_table, ndf, visibility)
    layers = _layers(
        m,
        n,
        v,
        l,
        tangent,
        clearcoat_normal,
        **options,
        multiple_scattering=multiple_scattering,
        dfg_table=dfg_table,
    )
    n_dot_l = dot(n, l)
    out = layers.base * jnp.maximum(n_dot_l, 0.0)[..., None]
    if layers.coat is not None:
        assert layers.coat_n_dot_l is not None
        out = out + layers.coat * layers.coat_n_dot_l[..., None]
    if layers.transmission is not None:
        out = out + layers.transmission * jnp.maximum(-n_dot_l, 0.0)[..., None]
    return out


def shade_punctual(
    material: Material,
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
    l: Float[ArrayLike, "*#batch 3"],
    light_radiance: Float[ArrayLike, "*#batch 3"],
    *,
    tangent: Float[ArrayLike, "*#batch 3"] | None = None,
    clearcoat_normal: Float[ArrayLike, "*#batch 3"] | None = None,
    ndf: str = "ggx",
    visibility: str = "smith_ggx_correlated",
    fresnel: str = "schlick",
    diffuse: str = "lambert",
    mixing: str = "filament",
    precision: str = "fast",
    multiple_scattering: str = "none",
    dfg_table: ibl.DFGTable | None = None,
) -> Float[Array, "*batch 3"]:
    r"""Outgoing radiance from one punctual (directional, point or spot) light.

    .. math:: L_o = f_r(v, l)\,E_\perp \max(n\cdot l, 0)

    (with each layer's own cosine, see :func:`evaluate_cosine`). A light behind
    the surface gives exactly zero, with a zero gradient (unless the material
    has diffuse transmission, which is what it is for).

    Args:
        material: A metallic-roughness or specular-glossiness material.
        n: Unit shading normal, or zero (see :func:`evaluate`).
        v: Unit direction towards the viewer, or zero.
        l: Unit direction towards the light, or zero.
        light_radiance: The light's radiance integrated over its (delta) solid
            angle: the RGB irradiance ``E_perp`` it delivers at normal incidence
            (for a point light, intensity times attenuation ``1/d^2``); finite
            and ``>= 0``.
        tangent: Tangent (needed for anisotropy).
        clearcoat_normal: Unit normal of the clearcoat layer, or zero (no coat).
        ndf: Name in :data:`NDFS`.
        visibility: Name in :data:`VISIBILITY_TERMS`.
        fresnel: ``"schlick"`` or ``"dielectric"``.
        diffuse: Name in :data:`DIFFUSE_TERMS`.
        mixing: Name in :data:`MIXING_MODES`.
        precision: Name in :data:`PRECISION_MODES`.
        multiple_scattering: Name in :data:`MULTIPLE_SCATTERING_MODES` (see
            :func:`evaluate`).
        dfg_table: Table from :func:`jaxpbr.ibl.dfg_lut`, needed by the
            compensated modes.

    Returns:
        RGB outgoing radiance in the units of ``light_radiance`` per sr; finite,
        0 and NaN as :func:`evaluate_cosine` (times the radiance).

    Gradient contract:
        As :func:`evaluate`, and linear in ``light_radiance``.

    References:
        Lagarde, de Rousiers. "Moving Frostbite to Physically Based Rendering
        3.0", section 4.4 (punctual lights).

    Examples:
        >>> m = MetallicRoughnessMaterial(
        ...     base_color=[1.0, 1.0, 1.0], metallic=0.0, perceptual_roughness=1.0)
        >>> z = jnp.array([0.0, 0.0, 1.0])
        >>> below = jnp.array([0.0, 0.0, -1.0])
        >>> float(shade_punctual(m, z, z, below, jnp.ones(3))[0])
        0.0
    """
    radiance = jnp.asarray(light_radiance)
    if radiance.ndim == 0 or radiance.shape[-1] != 3:
        raise ValueError(
            f"light_radiance must have shape (..., 3), got shape {radiance.shape}"
        )
    f_cos = evaluate_cosine(
        material,
        n,
        v,
        l,
        tangent=tangent,
        clearcoat_normal=clearcoat_normal,
        ndf=ndf,
        visibility=visibility,
        fresnel=fresnel,
        diffuse=diffuse,
        mixing=mixing,
        precision=precision,
        multiple_scattering=multiple_scattering,
        dfg_table=dfg_table,
    )
    try:
        shape = jnp.broadcast_shapes(f_cos.shape, radiance.shape)
    except ValueError:
        raise ValueError(
            f"light_radiance of shape {radiance.shape} does not broadcast against "
            f"the shading batch {f_cos.shape}"
        ) from None
    return jnp.broadcast_to(f_cos, shape) * jnp.broadcast_to(radiance, shape)


# Imported last: jaxpbr.ibl builds on this module (its tables compensate the
# model above), and this module's options take its table type. By the time ibl
# runs `from jaxpbr import brdf`, everything it uses here is defined.
from jaxpbr import ibl  # noqa: E402
