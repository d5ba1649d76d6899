r"""The lobe the LTC table is fitted to, and the quadrature over it.

The lobe is the default specular lobe :math:`f = D_{GGX}\,V_{corr}\,F` (GGX,
height-correlated Smith, Schlick; :func:`jaxpbr.brdf.specular_lobe`) times the
cosine, :func:`specular_lobe_cosine`, in the local frame of :mod:`jaxpbr.ltc`.

**Quadrature.** A product Gauss-Legendre rule over :math:`(\theta_l, \phi_l)`
on the half hemisphere :math:`\phi \in [0, \pi]` (the lobes are symmetric),
panels graded geometrically around the mirror direction (widths from
:math:`\alpha \max(\mu, 1/16) / 4`, doubling), like
:func:`jaxpbr.ibl.albedo_quadrature`; it resolves the lobe down to the minimum
roughness. ``E`` and ``B`` use the same nodes; they agree with the float64
quadrature of :func:`jaxpbr.ibl.dfg_reference` to 7e-5.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxpbr import brdf
from jaxpbr._math import direction_from_cos, dot, safe_normalize

# Fitting quadrature: panel levels and Gauss-Legendre order. The smallest panel is
# alpha max(mu, 1/16) / 4 >= 3.2e-5 rad wide at the minimum roughness; 18
# doublings reach 8 rad > pi, so the panels span the hemisphere for every cell.
# Order 3 per panel: E is then within 7e-5 of the float64 quadrature of
# ibl.dfg_reference (tests), and the loss and the L1 error change by <= 3 % at
# order 6 (measured on three cells), at half the cost of order 4.
_QUADRATURE_LEVELS = 18
_QUADRATURE_ORDER = 3
_QUADRATURE_MIN_COSINE = 1.0 / 16.0


def _gl_panels(breaks: Array, order: int) -> tuple[Array, Array]:
    x, w = np.polynomial.legendre.leggauss(order)
    lo, hi = breaks[:-1, None], breaks[1:, None]
    half = 0.5 * (hi - lo)
    nodes = lo + half * (1.0 + jnp.asarray(x, breaks.dtype)[None, :])
    weights = half * jnp.asarray(w, breaks.dtype)[None, :]
    return nodes.reshape(-1), weights.reshape(-1)


def _quadrature(mu: Array, alpha: Array) -> tuple[Array, Array]:
    """Nodes ``l`` (N, 3) and weights (N,) of ``∫_{H^2} g dω`` for a symmetric g.

    Graded product Gauss-Legendre rule (module docstring); ``phi`` covers
    ``[0, pi]`` and the weights carry the factor 2 of the mirrored half.
    """
    dtype = mu.dtype
    width = alpha * jnp.maximum(mu, _QUADRATURE_MIN_COSINE) / 4.0
    k = jnp.asarray(2.0 ** np.arange(_QUADRATURE_LEVELS), dtype) * width
    centre = jnp.arccos(jnp.clip(mu, 0.0, 1.0))
    zero = jnp.zeros((1,), dtype)
    half_pi, pi = jnp.full((1,), math.pi / 2, dtype), jnp.full((1,), math.pi, dtype)
    t_breaks = jnp.concatenate([zero, centre - k, centre[None], centre + k, half_pi])
    t_breaks = jnp.sort(jnp.clip(t_breaks, 0.0, math.pi / 2))
    p_breaks = jnp.sort(jnp.clip(jnp.concatenate([zero, math.pi - k, pi]), 0.0, pi[0]))
    tn, tw = _gl_panels(t_breaks, _QUADRATURE_ORDER)
    pn, pw = _gl_panels(p_breaks, _QUADRATURE_ORDER)
    theta = jnp.broadcast_to(tn[:, None], (tn.shape[0], pn.shape[0]))
    phi = jnp.broadcast_to(pn[None, :], theta.shape)
    sin_t = jnp.sin(theta)
    weights = 2.0 * tw[:, None] * pw[None, :] * sin_t
    l = jnp.stack([sin_t * jnp.cos(phi), sin_t * jnp.sin(phi), jnp.cos(theta)], -1)
    return l.reshape(-1, 3), weights.reshape(-1)


def _lobe(mu: Array, alpha: Array, l: Array) -> tuple[Array, Array]:
    """``D V (n.l)`` and ``D V F_c (n.l)`` of the default lobe at nodes ``l``."""
    v = jnp.broadcast_to(
        direction_from_cos(mu), jnp.broadcast_shapes(l.shape, (*mu.shape, 3))
    )
    h = safe_normalize(v + l)
    d = brdf.ndf_ggx(h[..., 2], alpha, sin2_theta_h=h[..., 0] ** 2 + h[..., 1] ** 2)
    vis = brdf.visibility_smith_ggx_correlated(mu, l[..., 2], alpha)
    f_c = brdf.fresnel_schlick(jnp.clip(dot(v, h), 0.0, 1.0), 0.0, f90=1.0)
    f = jnp.where(l[..., 2] > 0, d * vis * l[..., 2], 0.0)
    return f, f * f_c


def specular_lobe_cosine(
    l: Float[ArrayLike, "*#batch 3"],
    n_dot_v: Float[ArrayLike, "*#batch"],
    perceptual_roughness: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""The lobe the tables fit: :math:`D\,V\,(n\cdot l)` of the default lobe.

    The Fresnel factor is 1 (the table's ``fresnel`` channel carries Schlick's).

    In the local frame of the module docstring (``v`` in the ``xz`` plane, ``x >=
    0``); divided by the table's ``magnitude`` it is the target ``t`` of the fit.

    Args:
        l: Unit light directions in the local frame.
        n_dot_v: Cosine of the view direction, in ``[0, 1]``.
        perceptual_roughness: In ``[0, 1]``.

    Returns:
        :math:`D V (n\cdot l)` in 1/sr (zero below the horizon).

    Examples:
        >>> round(float(specular_lobe_cosine(jnp.array([0.0, 0.0, 1.0]), 1.0, 1.0)), 4)
        0.0796
    """
    lv = jnp.asarray(l)
    mu = jnp.asarray(n_dot_v)
    pr = jnp.asarray(perceptual_roughness)
    dtype = jnp.result_type(lv, mu, pr, jnp.float32)
    batch = jnp.broadcast_shapes(lv.shape[:-1], mu.shape, pr.shape)
    lv = jnp.broadcast_to(lv.astype(dtype), (*batch, 3))
    mu = jnp.broadcast_to(mu.astype(dtype), batch)
    alpha = brdf.perceptual_roughness_to_alpha(pr.astype(dtype))
    return _lobe(mu, alpha, lv)[0]
