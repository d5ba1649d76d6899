r"""Lobes: the specular, diffuse, clearcoat and sheen lobes, composed of the terms."""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxpbr.brdf._terms import (
    _CLEARCOAT_F0,
    DIFFUSE_TERMS,
    MIXING_MODES,
    NDFS,
    VISIBILITY_TERMS,
    fresnel_schlick,
    ndf_charlie,
    ndf_ggx,
    sheen_directional_albedo,
    visibility_charlie,
    visibility_kelemen,
    visibility_smith_ggx_correlated,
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
