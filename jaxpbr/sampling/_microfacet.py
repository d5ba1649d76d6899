r"""GGX samplers and their half-vector pdfs.

The normal distribution (isotropic and anisotropic) and the distribution of
visible normals, each derived in a comment above its code.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxpbr import _math
from jaxpbr.brdf import ndf_ggx, ndf_ggx_anisotropic
from jaxpbr.sampling._frames import _TWO_PI, _broadcast_batch


def _normalize_consistently(x: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """``_math.safe_normalize`` of a vector that XLA must compute only once.

    Without the barrier, XLA's CPU backend duplicates the producer of ``x`` into
    both the fusion that forms ``1 / |x|`` and the one that scales ``x`` (seen in
    the compiled HLO), and the two copies need not round alike. Where ``x`` comes
    from a cancelling sum, as the VNDF half vector near the cap's rim does, jitted
    float32 results then had ``| |h| - 1 |`` up to 2e-5 instead of ~1e-7.
    """
    return _math.safe_normalize(jax.lax.optimization_barrier(x))


# ---------------------------------------------------------------------------
# GGX samplers.
# ---------------------------------------------------------------------------


@jax.jit
def sample_ggx_ndf_anisotropic(
    u: Float[ArrayLike, "*#batch 2"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 3"]:
    r"""Sample a half vector from the anisotropic GGX distribution of normals.

    .. math::

        h \propto \left(\alpha_x \sqrt{u_0} \cos\phi,\
                        \alpha_y \sqrt{u_0} \sin\phi,\ \sqrt{1 - u_0}\right),
        \quad \phi = 2\pi u_1, \qquad p(h) = D(h) \cos\theta_h,

    with :math:`D` the anisotropic GGX NDF
    (:func:`jaxpbr.brdf.ndf_ggx_anisotropic`); see
    :func:`pdf_ggx_ndf_anisotropic`. This samples the projected-area NDF, not the
    visible normals; :func:`sample_ggx_vndf` has far lower variance for
    reflection.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.
        alpha_x: GGX roughness along the tangent ``x``, :math:`\alpha \ge 0`
            (perceptual roughness squared).
        alpha_y: GGX roughness along the bitangent ``y``.

    Returns:
        Unit half vector in the local frame, :math:`\cos\theta_h > 0` for
        :math:`u_0 < 1`; exactly the normal for :math:`\alpha = 0`. Differentiable
        in ``u`` and the roughnesses (reparameterisation gradients); the gradient
        in :math:`u_0` is zero, not infinite, at :math:`u_0 = 0`.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces", equations 35-36. Eurographics Symposium on Rendering 2007.
        https://doi.org/10.2312/EGWR/EGSR07/195-206

        Heitz. "Understanding the Masking-Shadowing Function in Microfacet-Based
        BRDFs" (slope space). Journal of Computer Graphics Techniques
        3(2), 2014. https://jcgt.org/published/0003/02/03/

    Examples:
        >>> h = sample_ggx_ndf_anisotropic(jnp.array([0.5, 0.0]), 0.2, 0.6)
        >>> [round(x, 4) for x in h.tolist()]
        [0.1961, 0.0, 0.9806]
    """
    # Derivation. GGX is the distribution of slopes m = -(h_x, h_y) / h_z with
    #   P22(m) = 1 / (pi a_x a_y (1 + m_x^2 / a_x^2 + m_y^2 / a_y^2)^2)
    # and D(h) = P22(m) / cos^4 theta_h. Stretching m = (a_x s_x, a_y s_y) turns it
    # into the isotropic a = 1 density 1 / (pi (1 + |s|^2)^2), whose radius has
    # cdf |s|^2 / (1 + |s|^2) = u0 (inverted: |s|^2 = u0 / (1 - u0)) and whose
    # angle is uniform. Slope area maps to solid angle as dm = d omega / cos^3, so
    # the density of h is P22(m) / cos^3 theta_h = D(h) cos theta_h. Multiplying
    # h ~ (m_x, m_y, 1) by sqrt(1 - u0) gives the division-free form used here (the
    # sign of m is irrelevant: D is even in h_x and h_y).
    u, alpha_x, alpha_y = _broadcast_batch((u, 1), (alpha_x, 0), (alpha_y, 0))
    u0, u1 = u[..., 0], u[..., 1]
    phi = _TWO_PI * u1
    radius = _math.safe_sqrt(u0)
    h = jnp.stack(
        [
            alpha_x * radius * jnp.cos(phi),
            alpha_y * radius * jnp.sin(phi),
            _math.safe_sqrt(1.0 - u0),
        ],
        axis=-1,
    )
    return _math.safe_normalize(h)


@jax.jit
def sample_ggx_ndf(
    u: Float[ArrayLike, "*#batch 2"], alpha: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch 3"]:
    r"""Sample a half vector from the isotropic GGX distribution of normals.

    .. math::

        \tan^2\theta_h = \frac{\alpha^2 u_0}{1 - u_0}, \quad \phi = 2\pi u_1,
        \qquad p(h) = D(h) \cos\theta_h,

    with :math:`D` the GGX NDF (:func:`jaxpbr.brdf.ndf_ggx`); see
    :func:`pdf_ggx_ndf`. This is :func:`sample_ggx_ndf_anisotropic` with
    :math:`\alpha_x = \alpha_y = \alpha`.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.
        alpha: GGX roughness :math:`\alpha \ge 0` (perceptual roughness squared).

    Returns:
        Unit half vector in the local frame (:math:`\cos\theta_h > 0` for
        :math:`u_0 < 1`); the normal for :math:`\alpha = 0`. Differentiable in
        ``u`` and ``alpha`` as :func:`sample_ggx_ndf_anisotropic`.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces", equations 35-36. Eurographics Symposium on Rendering 2007.
        https://doi.org/10.2312/EGWR/EGSR07/195-206

    Examples:
        >>> h = sample_ggx_ndf(jnp.array([0.5, 0.0]), 0.5)
        >>> [round(x, 4) for x in h.tolist()]
        [0.4472, 0.0, 0.8944]
    """
    # Same warp as the anisotropic sampler (derivation there); the isotropic
    # special case is tan^2 theta_h = alpha^2 u0 / (1 - u0), the inverse of the
    # cdf of D(h) cos theta_h in theta_h.
    return sample_ggx_ndf_anisotropic(u, alpha, alpha)


@jax.jit
def pdf_ggx_ndf(
    n_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    sin2_theta_h: Float[ArrayLike, "*#batch"] | None = None,
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of the half vector from :func:`sample_ggx_ndf`.

    .. math::

        p(h) = D(h) \cos\theta_h
             = \frac{\alpha^2 \cos\theta_h}
                    {\pi \left(1 + (\alpha^2 - 1)\cos^2\theta_h\right)^2},
        \quad \cos\theta_h > 0.

    Args:
        n_dot_h: Cosine of the half vector with the normal.
        alpha: GGX roughness :math:`\alpha > 0` (perceptual roughness squared). At
            :math:`\alpha = 0` the pdf is a Dirac delta at the normal; callers
            treat that case as a perfect mirror.
        sin2_theta_h: Optional :math:`\sin^2\theta_h` passed to
            :func:`jaxpbr.brdf.ndf_ggx` (for a local ``h``,
            ``h[..., 0]**2 + h[..., 1]**2``), which avoids the cancellation of
            :math:`1 - \cos^2\theta_h` near the peak for small :math:`\alpha`.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 on and below the horizon. Gradients
        as those of :func:`jaxpbr.brdf.ndf_ggx`.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces", equations 35-36. Eurographics Symposium on Rendering
        2007. https://doi.org/10.2312/EGWR/EGSR07/195-206

    Examples:
        >>> round(float(pdf_ggx_ndf(1.0, 0.5)), 4)
        1.2732
    """
    n_dot_h, alpha = _broadcast_batch((n_dot_h, 0), (alpha, 0))
    d = ndf_ggx(n_dot_h, alpha, sin2_theta_h=sin2_theta_h)
    return d * jnp.maximum(n_dot_h, 0.0)


@jax.jit
def pdf_ggx_ndf_anisotropic(
    h_local: Float[ArrayLike, "*#batch 3"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of the half vector from :func:`sample_ggx_ndf_anisotropic`.

    .. math::

        p(h) = D(h)\, h_z = \frac{h_z}{\pi \alpha_x \alpha_y
            \left(h_x^2/\alpha_x^2 + h_y^2/\alpha_y^2 + h_z^2\right)^2},
        \quad h_z > 0.

    Args:
        h_local: Unit half vector in the local frame.
        alpha_x: GGX roughness along the tangent ``x``, :math:`\alpha_x > 0`.
        alpha_y: GGX roughness along the bitangent ``y``, :math:`\alpha_y > 0`.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 on and below the horizon. Gradients
        as those of :func:`jaxpbr.brdf.ndf_ggx_anisotropic`, zero below the
        horizon.

    References:
        Walter et al. 2007 and Heitz 2014, see :func:`sample_ggx_ndf_anisotropic`.

    Examples:
        >>> n = jnp.array([0.0, 0.0, 1.0])
        >>> round(float(pdf_ggx_ndf_anisotropic(n, 0.2, 0.6)), 4)
        2.6526
    """
    h_local, alpha_x, alpha_y = _broadcast_batch(
        (h_local, 1), (alpha_x, 0), (alpha_y, 0)
    )
    h_x, h_y, h_z = h_local[..., 0], h_local[..., 1], h_local[..., 2]
    d = ndf_ggx_anisotropic(h_z, h_x, h_y, alpha_x, alpha_y)
    above = h_z > 0
    return jnp.where(above, d * jnp.where(above, h_z, 0.0), 0.0)


@jax.jit
def sample_ggx_vndf(
    u: Float[ArrayLike, "*#batch 2"],
    v_local: Float[ArrayLike, "*#batch 3"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 3"]:
    r"""Sample a half vector from the GGX distribution of normals visible from ``v``.

    Dupuy and Benyoub's spherical-cap method: in the configuration stretched to
    :math:`\alpha = 1`, the visible normals of the hemisphere are the half vectors
    between :math:`v_s` and directions :math:`c` drawn uniformly on the spherical
    cap :math:`c_z > -v_{s,z}`:

    .. math::

        v_s = \frac{(\alpha_x v_x, \alpha_y v_y, v_z)}{\|\cdot\|}, \quad
        c_z = (1 - u_0)(1 + v_{s,z}) - v_{s,z}, \quad \phi_c = 2\pi u_1,

    .. math::

        h_s = c + v_s, \quad
        h = \frac{(\alpha_x h_{s,x}, \alpha_y h_{s,y}, h_{s,z})}{\|\cdot\|},
        \qquad
        p(h) = \frac{G_1(v)\, \max(v \cdot h, 0)\, D(h)}{n \cdot v},

    the visible normal distribution (VNDF) evaluated by :func:`pdf_ggx_vndf`.
    Reflecting ``v`` about ``h`` (:func:`reflect`) gives a light direction with pdf
    :func:`reflect_pdf`. The method is complete: for :math:`n \cdot v \le 0` it
    samples the normals of the upper microsurface visible from below, with the same
    pdf formula (see :func:`pdf_ggx_vndf`).

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.
        v_local: Unit view direction in the local frame.
        alpha_x: GGX roughness along the tangent ``x``, :math:`\alpha_x \ge 0`.
        alpha_y: GGX roughness along the bitangent ``y``, :math:`\alpha_y \ge 0`.

    Returns:
        Unit half vector in the local frame with :math:`h_z \ge 0` and
        :math:`v \cdot h \ge 0` (up to rounding); the normal for :math:`\alpha = 0`
        and :math:`n \cdot v \ge 0`, and the zero vector for :math:`\alpha = 0`
        and :math:`n \cdot v < 0` (a flat surface shows no normal from below).
        Differentiable in ``u``, ``v_local`` and the roughnesses
        (reparameterisation gradients), finite at normal and grazing incidence and
        at :math:`\alpha = 0`.

    References:
        Dupuy, Benyoub. "Sampling Visible GGX Normals with Spherical Caps".
        Computer Graphics Forum 42(8) (High-Performance Graphics), 2023.
        https://doi.org/10.1111/cgf.14867

        Heitz. "Sampling the GGX Distribution of Visible Normals". Journal of
        Computer Graphics Techniques 7(4), 2018.
        https://jcgt.org/published/0007/04/01/

    Examples:
        At normal incidence the warp coincides with :func:`sample_ggx_ndf`:

        >>> v = jnp.array([0.0, 0.0, 1.0])
        >>> h = sample_ggx_vndf(jnp.array([0.5, 0.0]), v, 0.5, 0.5)
        >>> [round(x, 4) for x in h.tolist()]
        [0.4472, 0.0, 0.8944]
    """
    # Derivation. (1) With S = diag(a_x, a_y, 1), the GGX microsurface is the
    # ellipsoid S^-1(upper unit hemisphere) (Heitz 2018, section 3). Under that map
    # directions transform as v_s ~ S v and normals as h ~ S^-T h_s = S h_s, and
    # linear maps preserve the uniformity of projected area, so visible normals of
    # the hemisphere seen from v_s map to GGX visible normals seen from v.
    # (2) At a = 1 the NDF is 1 / pi on the hemisphere and the visible-normal pdf
    # is p(h_s) = (v_s . h_s)+ / A with projected area A = pi (1 + v_s,z) / 2.
    # Mirroring v_s about h_s gives c = 2 (v_s . h_s) h_s - v_s, with Jacobian
    # d omega_c / d omega_h = 4 (v_s . h_s), so p(c) = p(h_s) / (4 v_s . h_s)
    # = 1 / (2 pi (1 + v_s,z)): uniform on a cap of that solid angle, namely
    # c_z in (-v_s,z, 1] (h_s,z > 0 <=> c_z > -v_s,z). A uniform c_z on that
    # interval and a uniform phi_c sample the cap (Archimedes), and h_s = c + v_s
    # needs no normalisation before the unstretch.
    # (3) v . h has the sign of (S^-1 v_s) . (S h_s) = v_s . h_s = 1 + v_s . c >= 0.
    u, v_local, alpha_x, alpha_y = _broadcast_batch(
        (u, 1), (v_local, 1), (alpha_x, 0), (alpha_y, 0)
    )
    v_x, v_y, v_z = v_local[..., 0], v_local[..., 1], v_local[..., 2]
    v_std = _math.safe_normalize(
        jnp.stack([alpha_x * v_x, alpha_y * v_y, v_z], axis=-1)
    )
    u0, u1 = u[..., 0], u[..., 1]
    phi = _TWO_PI * u1
    # Cancellation-free forms. With k = 1 + v_s,z, the cap height is
    # c_z = (1 - u0) k - v_s,z, so h_s,z = c_z + v_s,z = (1 - u0) k and
    # 1 - c_z^2 = (1 - c_z)(1 + c_z) = u0 k (2 - u0 k); k itself is formed as
    # |v_s,xy|^2 / (1 - v_s,z) when v_s,z < 0. Below the horizon with small alpha
    # the cap is tiny (k -> 0) and the direct sums lose most of their bits, which
    # the unstretch then amplifies by 1 / alpha, tipping h past v.h = 0.
    v_std_z = v_std[..., 2]
    upper = v_std_z >= 0
    k = jnp.where(
        upper,
        1.0 + v_std_z,
        _math.safe_div(
            v_std[..., 0] ** 2 + v_std[..., 1] ** 2,
            jnp.where(upper, 1.0, 1.0 - v_std_z),
        ),
    )
    u0_k = u0 * k
    cap_sin = _math.safe_sqrt(u0_k * (2.0 - u0_k))
    h = jnp.stack(
        [
            alpha_x * (cap_sin * jnp.cos(phi) + v_std[..., 0]),
            alpha_y * (cap_sin * jnp.sin(phi) + v_std[..., 1]),
            (1.0 - u0) * k,
        ],
        axis=-1,
    )
    return _normalize_consistently(h)


@jax.jit
def pdf_ggx_vndf(
    v_local: Float[ArrayLike, "*#batch 3"],
    h_local: Float[ArrayLike, "*#batch 3"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of the half vector from :func:`sample_ggx_vndf`.

    The distribution of visible normals,

    .. math::

        D_v(h) = \frac{G_1(v)\, \max(v \cdot h, 0)\, D(h)}{n \cdot v}
               = \frac{2 \max(v \cdot h, 0)\, D(h)}
                      {v_z + \sqrt{v_z^2 + \alpha_x^2 v_x^2 + \alpha_y^2 v_y^2}},
        \quad h_z > 0,

    where :math:`G_1(v) = 2 v_z / (v_z + \sqrt{v_z^2 + \alpha_x^2 v_x^2 +
    \alpha_y^2 v_y^2})` is the Smith masking term of GGX (for isotropic roughness
    :func:`jaxpbr.brdf.g1_smith_ggx`) and :math:`D` the anisotropic GGX NDF. The
    right-hand form has no :math:`0/0` at grazing incidence and holds for
    :math:`n \cdot v \le 0` as well: its denominator is twice the projected area
    :math:`\int (v \cdot h)^+ D(h)\, d\omega_h` of the microsurface for every
    ``v``: the Smith area :math:`(1 + \Lambda(v))\, n \cdot v` above the horizon
    and :math:`\Lambda(v)\, |n \cdot v|` below it (Heitz 2014).

    Args:
        v_local: Unit view direction in the local frame.
        h_local: Unit half vector in the local frame.
        alpha_x: GGX roughness along the tangent ``x``, :math:`\alpha_x > 0`.
        alpha_y: GGX roughness along the bitangent ``y``, :math:`\alpha_y > 0`.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 where :math:`v \cdot h \le 0` or
        :math:`h_z \le 0`. Gradients are finite at grazing incidence and zero where
        the pdf is clamped to 0.

    References:
        Heitz. "Sampling the GGX Distribution of Visible Normals". Journal of
        Computer Graphics Techniques 7(4), 2018.
        https://jcgt.org/published/0007/04/01/

        Heitz. "Understanding the Masking-Shadowing Function in Microfacet-Based
        BRDFs". Journal of Computer Graphics Techniques 3(2), 2014.
        https://jcgt.org/published/0003/02/03/

    Examples:
        >>> v = jnp.array([0.0, 0.0, 1.0])
        >>> round(float(pdf_ggx_vndf(v, v, 0.5, 0.5)), 4)
        1.2732
    """
    # G1(v) / (n . v) = 2 / (v_z + sqrt(v_z^2 + a^2)) with a^2 = a_x^2 v_x^2 +
    # a_y^2 v_y^2 follows from G1 = 1 / (1 + Lambda), Lambda = (-1 + sqrt(1 +
    # a^2 / v_z^2)) / 2. Written through brdf.g1_smith_ggx it would be 0/0 at
    # v_z = 0 and zero for v_z < 0, so the closed form is used. For v_z < 0 the sum
    # cancels; its conjugate a^2 / (sqrt(v_z^2 + a^2) - v_z) does not.
    v_local, h_local, alpha_x, alpha_y = _broadcast_batch(
        (v_local, 1), (h_local, 1), (alpha_x, 0), (alpha_y, 0)
    )
    v_x, v_y, v_z = v_local[..., 0], v_local[..., 1], v_local[..., 2]
    h_x, h_y, h_z = h_local[..., 0], h_local[..., 1], h_local[..., 2]
    a2 = (alpha_x * v_x) ** 2 + (alpha_y * v_y) ** 2
    root = _math.safe_sqrt(v_z * v_z + a2)
    upper = v_z >= 0
    twice_area = jnp.where(
        upper, v_z + root, _math.safe_div(a2, jnp.where(upper, 1.0, root - v_z))
    )
    v_dot_h = _math.dot(v_local, h_local)
    d = ndf_ggx_anisotropic(h_z, h_x, h_y, alpha_x, alpha_y)
    visible = (v_dot_h > 0) & (h_z > 0)
    pdf = _math.safe_div(2.0 * jnp.where(visible, v_dot_h, 0.0) * d, twice_area)
    return jnp.where(visible, pdf, 0.0)
