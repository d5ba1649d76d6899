r"""The LTC distribution and its integrals over polygons and ellipses.

**Linearly transformed cosines** (Heitz, Dupuy, Hill, Neubelt 2016). A
distribution :math:`D_o(\omega_o) = \max(0, \omega_{o,z}) / \pi` (the clamped
cosine) and an invertible matrix ``M`` define :math:`D(\omega) = D_o(\omega_o)\,
\partial\omega_o/\partial\omega` with :math:`\omega_o = M^{-1}\omega /
\lVert M^{-1}\omega\rVert`, that is

.. math:: D(\omega) = \frac{\max(0, (M^{-1}\omega)_z)\,\det M^{-1}}
   {\pi\,\lVert M^{-1}\omega\rVert^4},

which integrates to 1 over the sphere for every ``M``. Its integral over a
polygon ``P`` is the integral of :math:`D_o` over the polygon :math:`M^{-1}P`
(a linear map sends planar polygons to planar polygons, and projected edges to
great arcs), which is the polygon's form factor,

.. math:: \int_P D\,d\omega = \int_{M^{-1}P} D_o\,d\omega_o =
   \frac{1}{2\pi}\sum_{i} \theta_i\,\frac{(p_i \times p_{i+1})_z}
   {\lVert p_i \times p_{i+1}\rVert}, \quad \theta_i = \operatorname{atan2}(
   \lVert p_i \times p_{i+1}\rVert,\ p_i\cdot p_{i+1}),

Lambert's edge formula (Arvo 1995, eq. 9) for the polygon's vertices :math:`p_i
= M^{-1}(c_i - x)` clipped to the upper hemisphere :math:`z \ge 0` (only there is
:math:`D_o` non-zero). The sum is invariant to scaling each :math:`p_i`, so no
vertex is normalised, and :math:`\theta / \lVert\cdot\rVert` is evaluated by its
Taylor series where the edge is shorter than :data:`_TINY_SIN2` (finite
gradients).

**Horizon clipping.** For a convex polygon, each edge ``p_i -> p_{i+1}`` is
clipped to :math:`z \ge 0`; where the polygon leaves the hemisphere (at
``x_out``) and re-enters (at ``x_in``) one closing edge ``x_out -> x_in`` along
the horizon is added. All of this is masks and ``where``: static shapes, no
branching on values, and a zero contribution (with zero gradient) for a
polygon entirely below the horizon.

**Orientation.** A light emits from its front face, the side its corners turn
counter-clockwise around (normal :math:`(c_1 - c_0) \times (c_2 - c_0)`). Seen
from a point in front, those corners turn clockwise, so the edge sum above is
negative there: :func:`polygon_integral` negates it, then a single-sided light
keeps :math:`\max(0, \cdot)` and a double-sided one the absolute value.

**Ellipses.** A linear map sends a disk (an ellipse) to an ellipse, so the LTC
integral over a disk is the clamped cosine's integral over an elliptic cone:
exact in closed form above the horizon (the cone's vector form factor, Heitz and
Hill 2017), and clipped at the horizon by polygons on the two arcs of the cone's
boundary (:func:`ellipse_integral`; its error against Heitz and Hill's
sphere-cap clipping is in ``docs/results.md``).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxpbr import sampling
from jaxpbr._math import cross, dot, safe_div, safe_normalize

# Squared sine below which theta / sin(theta) of an edge uses its Taylor series
# 1 / cos (error ~ sin^2 / 3 < 3e-9): the sqrt of a zero-length edge would have an
# infinite derivative.
_TINY_SIN2 = 1e-8

# Smallest |p_i.z - p_j.z| treated as an edge crossing the horizon: below it the
# edge lies in the horizon plane and contributes as an unclipped edge.
_TINY_HEIGHT = 1e-30


# --------------------------------------------------------------------------------
# The LTC distribution
# --------------------------------------------------------------------------------


@jax.jit
def ltc_matrix(
    minv: Float[ArrayLike, "*batch 4"],
) -> Float[Array, "*batch 3 3"]:
    r"""The matrix :math:`M^{-1}` from its four stored entries ``(a, b, c, d)``.

    .. math:: M^{-1} = \begin{pmatrix} a & 0 & b \\ 0 & 1 & 0 \\ c & 0 & d
       \end{pmatrix}

    Args:
        minv: Entries ``(a, b, c, d)``, e.g. from :func:`lookup_ltc`.

    Returns:
        The ``3 x 3`` inverse matrix (rows first).

    Examples:
        >>> ltc_matrix(jnp.array([1.0, 0.0, 0.0, 1.0])).tolist()
        [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    """
    m = jnp.asarray(minv)
    a, b, c, d = m[..., 0], m[..., 1], m[..., 2], m[..., 3]
    zero = jnp.zeros_like(a)
    one = jnp.ones_like(a)
    rows = [
        jnp.stack([a, zero, b], axis=-1),
        jnp.stack([zero, one, zero], axis=-1),
        jnp.stack([c, zero, d], axis=-1),
    ]
    return jnp.stack(rows, axis=-2)


def _apply(minv: Array, p: Array) -> Array:
    # M^-1 p for the sparse stored form, broadcasting minv (*b, 4) over p (*b, 3).
    a, b, c, d = (minv[..., i] for i in range(4))
    x = a * p[..., 0] + b * p[..., 2]
    return jnp.stack(
        [x, jnp.broadcast_to(p[..., 1], x.shape), c * p[..., 0] + d * p[..., 2]],
        axis=-1,
    )


@jax.jit
def ltc_density(
    minv: Float[ArrayLike, "*#batch 4"], l: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch"]:
    r"""The LTC distribution :math:`D(l)` of a stored ``M^{-1}``, in 1/sr.

    .. math:: D(l) = \frac{\max(0, (M^{-1} l)_z)\,\det M^{-1}}
       {\pi\,\lVert M^{-1} l\rVert^4}

    Args:
        minv: Entries ``(a, b, c, d)`` of :math:`M^{-1}` (see :func:`ltc_matrix`),
            with :math:`ad - bc > 0`.
        l: Unit directions in the local frame.

    Returns:
        The density; it integrates to 1 over the sphere.

    References:
        Heitz, Dupuy, Hill, Neubelt. "Real-Time Polygonal-Light Shading with
        Linearly Transformed Cosines". ACM TOG 35(4) (SIGGRAPH), 2016, eq. 1-3.
        https://doi.org/10.1145/2897824.2925895

    Examples:
        >>> identity = jnp.array([1.0, 0.0, 0.0, 1.0])
        >>> round(float(ltc_density(identity, jnp.array([0.0, 0.0, 1.0]))), 4)
        0.3183
    """
    m = jnp.asarray(minv)
    lv = jnp.asarray(l)
    p = _apply(m, lv)
    det = m[..., 0] * m[..., 3] - m[..., 1] * m[..., 2]
    r2 = dot(p, p)
    ok = r2 > 0
    r2_safe = jnp.where(ok, r2, jnp.ones_like(r2))
    z = jnp.maximum(p[..., 2], 0.0)
    return jnp.where(ok, z * det / (math.pi * r2_safe * r2_safe), jnp.zeros_like(r2))


# --------------------------------------------------------------------------------
# Polygon integrals
# --------------------------------------------------------------------------------


def _edge_vector(a: Array, b: Array) -> Array:
    """``theta (a x b) / |a x b|`` for the great arc from ``a`` to ``b``.

    Scale-invariant in ``a`` and ``b``; unit vectors keep the Taylor threshold
    meaningful. Summed over a closed polygon it is ``2 pi`` times the (negated,
    for a front face) vector form factor.
    """
    a = safe_normalize(a)
    b = safe_normalize(b)
    c = dot(a, b)
    axb = cross(a, b)
    s2 = dot(axb, axb)
    ok = s2 > _TINY_SIN2
    s = jnp.sqrt(jnp.where(ok, s2, jnp.ones_like(s2)))
    # theta / sin theta -> 1 / cos theta as sin -> 0 (for c > 0; an edge between
    # antipodal points, c -> -1, is undefined and only occurs for a shading point
    # on the light's edge, where the weight is bounded by pi / sqrt(_TINY_SIN2)).
    c_safe = jnp.where(c > 0, c, jnp.ones_like(c))
    small = jnp.where(c > 0, 1.0 / c_safe, math.pi / math.sqrt(_TINY_SIN2))
    ratio = jnp.where(ok, jnp.arctan2(s, c) / s, small)
    return ratio[..., None] * axb


def _clipped_vector_sum(p: Array) -> Array:
    """Sum of ``_edge_vector`` over the polygon ``p`` (*b, n, 3) clipped to z >= 0."""
    q = jnp.roll(p, -1, axis=-2)
    zp, zq = p[..., 2], q[..., 2]
    up_p, up_q = zp >= 0, zq >= 0
    crossing = up_p != up_q
    dz = zp - zq
    ok = crossing & (jnp.abs(dz) > _TINY_HEIGHT)
    t = jnp.where(ok, zp / jnp.where(ok, dz, jnp.ones_like(dz)), jnp.zeros_like(dz))
    x = p + t[..., None] * (q - p)
    # The horizon point has z = 0 exactly (the interpolation leaves rounding).
    x = jnp.concatenate([x[..., :2], jnp.zeros_like(x[..., 2:])], axis=-1)
    start = jnp.where(up_p[..., None], p, x)
    end = jnp.where(up_q[..., None], q, x)
    keep = (up_p | up_q)[..., None]
    edges = jnp.where(keep, _edge_vector(start, end), 0.0)
    # Closing edge along the horizon, from where the polygon leaves (x_out) to
    # where it re-enters (x_in); a convex polygon has at most one of each.
    leaving = (up_p & ~up_q)[..., None]
    entering = (~up_p & up_q)[..., None]
    x_out = jnp.sum(jnp.where(leaving, x, 0.0), axis=-2)
    x_in = jnp.sum(jnp.where(entering, x, 0.0), axis=-2)
    has = jnp.any(crossing, axis=-1)[..., None]
    closing = jnp.where(has, _edge_vector(x_out, x_in), 0.0)
    return jnp.sum(edges, axis=-2) + closing


def _clipped_edge_sum(p: Array) -> Array:
    """``z`` of :func:`_clipped_vector_sum` (the clipped polygon's edge sum)."""
    return _clipped_vector_sum(p)[..., 2]


@jax.jit
def polygon_integral(
    minv: Float[ArrayLike, "*#batch 4"],
    corners: Float[ArrayLike, "*#batch num_corners 3"],
    *,
    double_sided: Bool[ArrayLike, "*#batch"] | bool = False,
) -> Float[Array, "*batch"]:
    r"""Integral of the LTC over a convex polygon, clipped to the horizon.

    .. math:: I = \int_P D\,d\omega = \frac{1}{2\pi}\sum_i \theta_i\,
       \frac{(p_i \times p_{i+1})_z}{\lVert p_i \times p_{i+1}\rVert}

    for the vertices :math:`p_i = M^{-1} c_i` clipped to :math:`z \ge 0` (module
    docstring). With the identity (``minv = (1, 0, 0, 1)``) it is the form factor
    of the polygon: Lambertian irradiance over :math:`\pi L`.

    Args:
        minv: ``(a, b, c, d)`` of :math:`M^{-1}`; ``(1, 0, 0, 1)`` for a cosine.
        corners: Corners of a convex planar polygon **relative to the shading
            point**, in the local frame (normal ``+z``), ordered counter-clockwise
            around the emitting side's normal.
        double_sided: Whether the back face emits too.

    Returns:
        :math:`I \in [0, 1]`: zero for a polygon below the horizon, or seen from
        behind if single-sided.

    Gradient contract:
        Differentiable in ``minv`` and the corners; gradients are finite for a
        polygon crossing or below the horizon, of zero area, or seen edge-on (and
        zero where ``I`` is clamped to zero).

    References:
        Arvo. "Applications of Irradiance Tensors to the Simulation of
        Non-Lambertian Phenomena". SIGGRAPH 1995 (the edge integral).
        Heitz et al. 2016, section 5 (clipping, the LTC integral).

    Examples:
        >>> quad = jnp.array([[-1.0, -1.0, 1.0], [1.0, -1.0, 1.0],
        ...                   [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])
        >>> identity = jnp.array([1.0, 0.0, 0.0, 1.0])
        >>> round(float(polygon_integral(identity, quad[::-1])), 4)
        0.5541
    """
    m = jnp.asarray(minv)
    c = jnp.asarray(corners)
    if c.ndim < 2 or c.shape[-1] != 3 or c.shape[-2] < 3:
        raise ValueError(
            f"corners must have shape (..., num_corners >= 3, 3), got {c.shape}"
        )
    if m.shape[-1:] != (4,):
        raise ValueError(f"minv must have shape (..., 4), got {m.shape}")
    p = _apply(m[..., None, :], c)
    # Front faces give a negative sum (their corners turn clockwise as seen from
    # the shading point), hence the sign.
    signed = -_clipped_edge_sum(p) / (2.0 * math.pi)
    two = jnp.asarray(double_sided)
    return jnp.where(two, jnp.abs(signed), jnp.maximum(signed, 0.0))


# --------------------------------------------------------------------------------
# Ellipse integrals (disk and sphere lights)
# --------------------------------------------------------------------------------

# Newton steps (safeguarded by bisection) for the cone's negative eigenvalue, by
# precision: Newton usually converges in a few steps, but where its steps leave
# the bracket (seen for some cones under other float rounding, e.g. XLA's older
# CPU emitters) bisection alone must reach the precision: 2^-24 of the bracket in
# float32, 2^-56 in float64.
_CONE_ROOT_STEPS = {4: 24, 8: 56}

# Smallest |det(U', V', C')| / (|U'| |V'| |C'|) (the sine of the angle between the
# light's plane and the direction to it, about) for which a disk is not edge-on:
# below it the cone is flat and its form factor (< 1e-6 of the light's) is 0.
_TINY_EDGE_ON = 1e-6

# Segments of each arc polygon of _ellipse_integral (plus a polygon of every
# other vertex, for Richardson extrapolation). Over the 27 random ellipses
# crossing the horizon of tests/test_ltc_disk.py (float64), the relative error
# was median 3e-4 / max 6e-3 with 8 segments, 2e-5 / 1.3e-3 with 16 and 3e-6 /
# 1.1e-4 with 24.
_ARC_SEGMENTS = 16

# |cos| of the crossing angle beyond which an arc is taken as empty or full.
_ARC_FULL = 1.0 - 1e-9


@jax.custom_jvp
def _cone_root(t: Array, s: Array, d: Array, lo: Array, hi: Array) -> Array:
    """The positive root ``mu`` of ``q(mu) = mu^3 + t mu^2 + s mu + d`` in [lo, hi].

    ``q`` is negative on ``(0, mu)`` and positive beyond (one positive root), so
    Newton's steps are kept inside the bracket, which shrinks by the sign of ``q``
    at every step (bisection where a step leaves it).
    """

    def step(state: tuple[Array, Array, Array], _: None) -> tuple[Any, None]:
        x, a, b = state
        q = ((x + t) * x + s) * x + d
        a = jnp.where(q < 0, x, a)
        b = jnp.where(q < 0, b, x)
        dq = (3.0 * x + 2.0 * t) * x + s
        newton = x - q / jnp.where(dq > 0, dq, jnp.ones_like(dq))
        # Non-strict: at convergence the step lands on the bracket's end (x).
        inside = (dq > 0) & (newton >= a) & (newton <= b)
        return (jnp.where(inside, newton, 0.5 * (a + b)), a, b), None

    steps = _CONE_ROOT_STEPS.get(jnp.dtype(lo.dtype).itemsize, 24)
    (x, _, _), _ = jax.lax.scan(step, (lo, lo, hi), None, length=steps)
    return x


@_cone_root.defjvp
def _cone_root_jvp(
    primals: tuple[Array, ...], tangents: tuple[Array, ...]
) -> tuple[Array, Array]:
    # Implicit differentiation of q(mu; t, s, d) = 0 at a simple root (q' > 0):
    # dmu = -(mu^2 dt + mu ds + dd) / q'(mu). The bracket gets no gradient.
    t, s, d, lo, hi = primals
    dt, ds, dd, _, _ = tangents
    mu = _cone_root(t, s, d, lo, hi)
    dq = (3.0 * mu + 2.0 * t) * mu + s
    safe = jnp.where(dq > 0, dq, jnp.ones_like(dq))
    return mu, -(mu * mu * dt + mu * ds + dd) / safe


def _cone_form_factor(c: Array, u: Array, w: Array) -> tuple[Array, ...]:
    """Vector form factor of the cone over the ellipse ``c + u cos t + w sin t``.

    Returns ``(|F|, e, u_c, w_c, ok)``: the length of the (unclipped) vector form
    factor, the cone's unit axis ``e`` (towards ``c``), semi-diameters of the
    canonical ellipse ``e + u_c cos t + w_c sin t`` (the same cone, centred on
    its axis) and whether the ellipse is not edge-on. Derivation:
    :func:`ellipse_integral`.
    """
    # The cone and its form factor are invariant to a common scale of (c, u, w).
    scale = jnp.sqrt(dot(c, c) + dot(u, u) + dot(w, w))
    inv = 1.0 / jnp.where(scale > 0, scale, jnp.ones_like(scale))[..., None]
    c, u, w = c * inv, u * inv, w * inv
    r1, r2, r3 = cross(w, c), cross(c, u), cross(u, w)
    det = dot(c, r3)
    size = jnp.sqrt(dot(u, u) * dot(w, w) * dot(c, c))
    ok = jnp.abs(det) > _TINY_EDGE_ON * size
    # Q = r1 r1^T + r2 r2^T - r3 r3^T, whose quadratic form is <= 0 on the cone.
    outer = [r1[..., :, None] * r1[..., None, :], r2[..., :, None] * r2[..., None, :]]
    q = outer[0] + outer[1] - r3[..., :, None] * r3[..., None, :]
    tr = q[..., 0, 0] + q[..., 1, 1] + q[..., 2, 2]
    minors = (
        q[..., 0, 0] * q[..., 1, 1]
        - q[..., 0, 1] ** 2
        + q[..., 0, 0] * q[..., 2, 2]
        - q[..., 0, 2] ** 2
        + q[..., 1, 1] * q[..., 2, 2]
        - q[..., 1, 2] ** 2
    )
    # det Q = -det(r1, r2, r3)^2 = -det(u, w, c)^4 (r_i are the rows of adj B).
    d = -((det**2) ** 2)
    # Eigenvalues of Q: l1, l2 > 0 > -mu; mu is the positive root of
    # q(x) = -charpoly(-x) = x^3 + tr x^2 + minors x - det Q. Bracket: the
    # Rayleigh quotient at c, -det^2 / |c|^2, is >= -mu; |Q|_F >= mu.
    safe_c2 = jnp.where(ok, dot(c, c), jnp.ones_like(det))
    lo = jnp.where(ok, det**2 / safe_c2, jnp.zeros_like(det))
    hi = jnp.sqrt(jnp.sum(q * q, axis=(-2, -1))) + lo
    safe = [jnp.where(ok, a, b) for a, b in ((tr, 1.0), (minors, 1.0), (d, -1.0))]
    mu = _cone_root(*safe, jnp.where(ok, lo, 0.5), jnp.where(ok, hi, 2.0))
    dq = (3.0 * mu + 2.0 * safe[0]) * mu + safe[1]  # (l1 + mu)(l2 + mu) > 0
    length = jnp.where(ok, mu / jnp.sqrt(jnp.where(ok, dq, 1.0)), 0.0)
    # The axis spans the kernel of Q + mu I: adj(Q + mu I) = (l1+mu)(l2+mu) e e^T,
    # and adj(Q + mu I) c = (l1+mu)(l2+mu) (e.c) e points to c's side (e.c > 0
    # for every direction inside the cone).
    eye = jnp.eye(3, dtype=q.dtype)[(None,) * mu.ndim]
    a = q + mu[..., None, None] * eye
    rows = [a[..., i, :] for i in range(3)]
    axis = (
        cross(rows[1], rows[2]) * c[..., 0:1]
        + cross(rows[2], rows[0]) * c[..., 1:2]
        + cross(rows[0], rows[1]) * c[..., 2:3]
    )
    axis = safe_normalize(axis)
    # Canonical semi-diameters: on the plane e + x1 f1 + x2 f2 tangent to the
    # unit sphere at the axis, l^T Q l = 0 reads x^T G x = mu (G_ij = f_i^T Q f_j,
    # as Q e = -mu e), so x = sqrt(mu) G^(-1/2) (cos t, sin t). G^(1/2) of a 2 x 2
    # positive definite matrix is (G + sqrt(det G) I) / sqrt(tr G + 2 sqrt(det G))
    # (no eigenvectors: smooth where G is a multiple of I, a circular cone).
    # An edge-on ellipse (not ok) gets the circular cone of the z axis instead,
    # so that nothing below is evaluated at a singular point (its result is
    # discarded).
    flip = jnp.asarray([1.0, 1.0, -1.0], q.dtype)
    q = jnp.where(ok[..., None, None], q, jnp.diag(flip)[(None,) * mu.ndim])
    axis = jnp.where(ok[..., None], axis, jnp.asarray([0.0, 0.0, 1.0], q.dtype))
    mu = jnp.where(ok, mu, 1.0)
    f1, f2 = sampling.orthonormal_basis(axis)
    qf1, qf2 = (
        jnp.einsum("...ij,...j->...i", q, f1),
        jnp.einsum("...ij,...j->...i", q, f2),
    )
    g11, g12, g22 = dot(f1, qf1), dot(f1, qf2), dot(f2, qf2)
    root_det = jnp.sqrt(jnp.maximum(g11 * g22 - g12 * g12, 0.0))
    norm = jnp.sqrt(jnp.maximum(g11 + g22 + 2.0 * root_det, 0.0))
    s11, s12, s22 = g11 + root_det, g12, g22 + root_det
    det_s = s11 * s22 - s12 * s12
    k = jnp.where(ok, jnp.sqrt(mu) * norm / jnp.where(det_s > 0, det_s, 1.0), 0.0)
    # S^-1 = adj(S) / det S with S = G^(1/2) unnormalised by 1 / norm.
    h11, h12, h22 = k * s22, -k * s12, k * s11
    u_c = h11[..., None] * f1 + h12[..., None] * f2
    w_c = h12[..., None] * f1 + h22[..., None] * f2
    return length, axis, u_c, w_c, ok


@jax.jit
def ellipse_integral(
    minv: Float[ArrayLike, "*#batch 4"],
    centre: Float[ArrayLike, "*#batch 3"],
    axis_u: Float[ArrayLike, "*#batch 3"],
    axis_v: Float[ArrayLike, "*#batch 3"],
    *,
    double_sided: Bool[ArrayLike, "*#batch"] | bool = False,
) -> Float[Array, "*batch"]:
    r"""Integral of the LTC over an elliptical disk (Heitz and Hill 2017).

    The disk is :math:`\{c + a\,u + b\,w : a^2 + b^2 \le 1\}` (``u``, ``w``
    conjugate semi-diameters: perpendicular semi-axes, or any two of a
    parallelogram's inscribed ellipse), emitting towards :math:`u \times w`.

    **Exact part.** :math:`M^{-1}` maps the disk to another ellipse :math:`(c',
    u', w') = M^{-1}(c, u, w)` (linear maps keep ellipses), and the integral of
    :math:`D` to the integral of the clamped cosine over the cone of
    directions through it. With the rows :math:`r_1 = w' \times c'`,
    :math:`r_2 = c' \times u'`, :math:`r_3 = u' \times w'` of
    :math:`\operatorname{adj}(u'\,w'\,c')`, a direction ``l`` is in the cone iff
    :math:`l^\top Q\,l \le 0` (on the side of ``c'``), :math:`Q = r_1 r_1^\top +
    r_2 r_2^\top - r_3 r_3^\top`. ``Q`` has two positive eigenvalues
    :math:`\lambda_1, \lambda_2` and one negative, :math:`-\mu`, whose
    eigenvector ``e`` is the cone's axis; in that frame the cone is
    :math:`x^2/L_1^2 + y^2/L_2^2 \le z^2` with :math:`L_i^2 = \mu / \lambda_i`,
    and Lambert's boundary integral :math:`\frac{1}{2\pi}\oint \frac{p \times
    dp}{|p|^2}` over :math:`p = (L_1 \cos t, L_2 \sin t, 1)` gives its vector
    form factor :math:`F = e\,L_1 L_2 / \sqrt{(1 + L_1^2)(1 + L_2^2)} = e\,\mu /
    \sqrt{(\lambda_1 + \mu)(\lambda_2 + \mu)}`. Only ``mu`` is needed: it is the
    positive root of :math:`x^3 + \operatorname{tr}Q\,x^2 + m\,x - \det Q` (``m``
    the sum of the principal 2x2 minors), a simple root found by safeguarded
    Newton steps and differentiated implicitly, so circular cones (where
    :math:`\lambda_1 = \lambda_2` and an eigen-decomposition's gradient is
    infinite) are not special. The axis is :math:`\operatorname{adj}(Q + \mu
    I)\,c'` normalised. For a cone above the horizon the integral is
    :math:`F_z`, exactly.

    **Horizon clipping.** Heitz and Hill clip a cone crossing the horizon as
    the spherical cap of the same vector form factor, tabulated; that is exact
    for circular cones only and was off by up to 180 % on random elongated
    ellipses. Here the cone is split by the horizon and each part integrated
    as a polygon: in the canonical parametrisation :math:`e + u_c \cos t + w_c
    \sin t` of the same cone (on the plane tangent to the unit sphere at the
    axis, where the ellipse is :math:`x^\top G x = \mu`, :math:`G_{ij} =
    f_i^\top Q f_j`, so :math:`(u_c\ w_c) = \sqrt\mu\,G^{-1/2}` in a frame
    :math:`f_1, f_2` of that plane; the 2x2 square root in closed form), the
    horizon cuts the boundary where :math:`e_z + r\cos(t - \varphi) = 0`, and
    the parts above (``A``) and below (``B``) are the polygons through
    :data:`_ARC_SEGMENTS` equal steps of their arcs, closed along the horizon,
    Richardson-extrapolated with every other vertex (the :math:`O(h^2)` error of
    an inscribed polygon). Then, with :math:`A = F_z + B` exactly,

    .. math:: I = \lambda\,(F_z + B) + (1 - \lambda)\,A, \qquad \lambda =
       \frac{A}{A + B},

    each estimate weighted by the share of the other part, so the error is at
    most twice the polygons' relative error times :math:`\min(A, B)`: exact
    above the horizon (:math:`B = 0`), zero below it, and never the small
    difference of two large terms. Measured against a float64 area quadrature
    on 27 random ellipses crossing the horizon: median relative error 2e-5,
    max 1.3e-3. ``I`` is continuous in every input.

    Args:
        minv: ``(a, b, c, d)`` of :math:`M^{-1}`.
        centre: Centre of the disk **relative to the shading point**, local frame.
        axis_u: First semi-diameter (local frame).
        axis_v: Second semi-diameter; the emitting side is :math:`u \times w`.
        double_sided: Whether the back face emits too.

    Returns:
        :math:`I \in [0, 1]`.

    Gradient contract:
        Differentiable in all inputs, finite everywhere (zero for a disk
        edge-on, below the horizon or seen from behind if single-sided).

    References:
        Heitz, Hill. "Real-Time Line- and Disk-Light Shading with Linearly
        Transformed Cosines". SIGGRAPH 2017 course "Physically Based Shading in
        Theory and Practice".

    Examples:
        >>> identity = jnp.array([1.0, 0.0, 0.0, 1.0])
        >>> # A disk of radius 1 at height 1 facing down: sin^2(45 deg) = 1/2.
        >>> i = ellipse_integral(identity, jnp.array([0.0, 0.0, 1.0]),
        ...                      jnp.array([0.0, 1.0, 0.0]), jnp.array([1.0, 0.0, 0.0]))
        >>> round(float(i), 6)
        0.5
    """
    m, c, u, w = (jnp.asarray(a) for a in (minv, centre, axis_u, axis_v))
    for name, a in (("centre", c), ("axis_u", u), ("axis_v", w)):
        if a.shape[-1:] != (3,):
            raise ValueError(f"{name} must have shape (..., 3), got {a.shape}")
    if m.shape[-1:] != (4,):
        raise ValueError(f"minv must have shape (..., 4), got {m.shape}")
    return _ellipse_integral(m, c, u, w, jnp.asarray(double_sided))


def _arc_edge_sums(c: Array, u: Array, w: Array, arcs: Array) -> Array:
    """Vector edge sums of the polygons through c + u cos t + w sin t over ``arcs``.

    ``arcs`` is ``(*batch, k, 2)``: ``(t0, t1)`` per arc. Each polygon takes
    ``_ARC_SEGMENTS`` equal steps in ``t``, closed by the edge from the last point
    to the first, and is Richardson-extrapolated with the polygon of every other
    vertex (the inscribed polygon's error is O(h^2) in the step). All edges of
    all polygons go through one :func:`_edge_vector` call (one small program to
    compile, not four).
    """
    m = _ARC_SEGMENTS
    steps = jnp.asarray(np.linspace(0.0, 1.0, m + 1), c.dtype)
    t0, t1 = arcs[..., 0:1], arcs[..., 1:2]
    t = t0 + (t1 - t0) * steps[(None,) * (arcs.ndim - 1)]  # (*batch, k, m + 1)
    p = (
        c[..., None, None, :]
        + jnp.cos(t)[..., None] * u[..., None, None, :]
        + jnp.sin(t)[..., None] * w[..., None, None, :]
    )
    fine, coarse = p, p[..., ::2, :]
    starts = jnp.concatenate([fine, coarse], axis=-2)
    ends = jnp.concatenate(
        [jnp.roll(fine, -1, axis=-2), jnp.roll(coarse, -1, axis=-2)], axis=-2
    )
    e = _edge_vector(starts, ends)
    fine_sum = jnp.sum(e[..., : m + 1, :], axis=-2)
    coarse_sum = jnp.sum(e[..., m + 1 :, :], axis=-2)
    return (4.0 * fine_sum - coarse_sum) / 3.0


def _ellipse_integral(m: Array, c: Array, u: Array, w: Array, two: Array) -> Array:
    return _ellipse_vector(m, c, u, w, two)[..., 2]


def _ellipse_vector(m: Array, c: Array, u: Array, w: Array, two: Array) -> Array:
    """Vector form factor (cosine space) of the clipped cone; its ``z`` is ``I``."""
    cp, up, wp = _apply(m, c), _apply(m, u), _apply(m, w)
    length, axis, u_c, w_c, ok = _cone_form_factor(cp, up, wp)
    # det M^-1 > 0 keeps orientation: the point is in front iff c'.(u' x w') < 0.
    front = dot(cp, cross(up, wp)) < 0
    # The canonical ellipse crosses the horizon where z(t) = e_z + r cos(t - phi)
    # is zero; above it for |t - phi| < beta.
    uz, wz = u_c[..., 2], w_c[..., 2]
    r2 = uz * uz + wz * wz
    tilted = r2 > 0
    r = jnp.sqrt(jnp.where(tilted, r2, 1.0))
    phi = jnp.arctan2(jnp.where(tilted, wz, 0.0), jnp.where(tilted, uz, 1.0))
    x = -axis[..., 2] / r
    crossing = tilted & (jnp.abs(x) < _ARC_FULL)
    beta = jnp.where(
        crossing,
        jnp.arccos(jnp.where(crossing, x, 0.0)),
        jnp.where(axis[..., 2] >= 0, math.pi, 0.0),
    )
    arcs = jnp.stack(
        [
            jnp.stack([phi - beta, phi + beta], axis=-1),
            jnp.stack([phi + beta, phi + 2.0 * math.pi - beta], axis=-1),
        ],
        axis=-2,
    )
    sums = _arc_edge_sums(axis, u_c, w_c, arcs) / (2.0 * math.pi)
    # The sums' sign is the turning direction of (u_c, w_c) about the axis (both
    # arcs are traversed alike): the whole polygon's sum points along -+axis.
    turn = jnp.where(dot(sums[..., 0, :] + sums[..., 1, :], axis) < 0, -1.0, 1.0)
    part_a = sums[..., 0, :] * turn[..., None]  # above the horizon: z >= 0
    part_b = sums[..., 1, :] * turn[..., None]  # below: z <= 0
    above, below = jnp.abs(part_a[..., 2]), jnp.abs(part_b[..., 2])
    # F_A = F - F_B exactly; blend it with the direct estimate, weighting each by
    # the share of the other part (docstring of ellipse_integral).
    share = safe_div(above, above + below)[..., None]
    full = length[..., None] * axis
    vector = share * (full - part_b) + (1.0 - share) * part_a
    keep = ok & (front | two) & (vector[..., 2] > 0)
    return jnp.where(keep[..., None], vector, 0.0)
