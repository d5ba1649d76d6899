r"""Area lights with linearly transformed cosines (LTC), fitted in the library.

Conventions: the local shading frame has the normal along ``+z`` and the view
direction in the ``xz`` plane, ``v = (sqrt(1 - mu^2), 0, mu)`` with ``mu = n.v``
(as in :mod:`jaxpbr.ibl`); the mirror direction then has ``x < 0``. Tables are
indexed like :class:`jaxpbr.ibl.DFGTable`: **axis 0 is the perceptual
roughness**, **axis 1 is n.v**, both on ``[0, 1]`` with edge-aligned texels
(texel ``i`` of ``size`` at ``i / (size - 1)``); each texel is fitted at ``alpha =
perceptual_roughness_to_alpha(perceptual_roughness)``, the conversion of
:func:`jaxpbr.brdf.evaluate`. Radiance is linear RGB in the light's units;
positions are in any consistent length unit. :func:`ltc_matrix`,
:func:`ltc_density`, :func:`lookup_ltc`, the polygon and ellipse integrals and
:func:`shade_area_light` are each one jitted program, compiled once per input
shape and dtype (and option set), so an eager call does not compile each of its
operations.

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

**Fitted lobe.** For the default specular lobe :math:`f = D_{GGX}\,V_{corr}\,F`
(GGX, height-correlated Smith, Schlick; :func:`jaxpbr.brdf.specular_lobe`) the
table holds, per cell,

* ``minv``: :math:`M^{-1}` of the LTC closest to the normalised lobe :math:`t(l)
  = D V (n\cdot l) / E` (``F = 1``),
* ``magnitude``: the directional albedo :math:`E = \int D V (n\cdot l)\,
  d\omega_l`,
* ``fresnel``: :math:`B = \int D V F_c (n\cdot l)\,d\omega_l` with :math:`F_c =
  (1 - v\cdot h)^5`, so that with Schlick's Fresnel the lobe's albedo is
  :math:`f_0 (E - B) + f_{90} B` (the split-sum scale and bias of
  :mod:`jaxpbr.ibl`),
* ``error``: the fit error :math:`\int_{H^2} |D(l) - t(l)|\,d\omega_l \in [0,
  2]`, which bounds the error of every light's integral: :math:`|\int_P (D -
  t)| \le` ``error`` (relative to the albedo).

A light of radiance ``L`` then reflects :math:`L\,(f_0 (E - B) + f_{90} B)
\int_P D\,d\omega` (the LTC shading of Heitz et al., section 5).

**Matrix form.** The lobe is symmetric about the plane of incidence, so ``M``
is (as in the paper's later fitting code) a rotation about ``y`` times a
scaled shear, :math:`M = R_y(\theta) \begin{pmatrix} m_{11} & 0 & m_{13} \\ 0 &
m_{22} & 0 \\ 0 & 0 & 1\end{pmatrix}`, with :math:`m_{11}, m_{22} > 0` (so
:math:`\det M > 0`, the orientation of polygons is kept) and ``theta``, ``m13``
real. The table stores the four non-zero entries of :math:`M^{-1}` other than
the middle one, after scaling it so that :math:`M^{-1}_{yy} = 1` (a scale of
``M`` does not change ``D``), ``minv = (a, b, c, d)``:

.. math:: M^{-1} = \begin{pmatrix} a & 0 & b \\ 0 & 1 & 0 \\ c & 0 & d
   \end{pmatrix}.

**Loss (and why not the paper's).** Heitz et al. minimise the cubed error
:math:`\int |D - t|^3` over the sphere with Nelder-Mead, estimated by importance
sampling both lobes; a cubed error weighs the peak (where :math:`D^3` is
largest) above everything else. Here the solver uses gradients
(Levenberg-Marquardt, :func:`jaxpbr.fit.least_squares`) on a loss evaluated by a
deterministic quadrature (fixed nodes, so the loss is a smooth function of the
parameters, which sampled estimates are not), the symmetric chi-square
(triangular) distance over the **upper hemisphere**,

.. math:: \mathcal{L}(M) = \int_{H^2} \frac{(D(l) - t(l))^2}{D(l) + t(l)}\,
   d\omega_l \approx \int_{H^2} t\,\delta^2\,d\omega_l\ \text{for}\ D = t (1 +
   \delta).

Why: (1) a light's LTC integral is wrong by :math:`\int_P t\,\delta`, so what
matters is the *relative* error :math:`\delta` weighted by the lobe's own mass,
which this distance is to second order; an L2 or L3 error weights
:math:`\delta` by :math:`t^2` or :math:`t^3` and leaves the tails (where large,
off-peak lights sit) unfitted. (2) Only the upper hemisphere is compared:
shading clips every polygon to the horizon, so mass of ``D`` below it is never
integrated and should not be matched. (3) It is a sum of squares of smooth
residuals, which Levenberg-Marquardt solves in a few iterations from a
neighbouring cell's solution.

**Fitting order.** As in the paper, each cell starts from a neighbour's
solution: first the column ``n.v = 1`` from roughness 1 (where the lobe is
nearly a cosine, ``M = I``) down to 0, each cell from the rougher one with
``m11, m22`` scaled by the ratio of the ``alpha`` (the lobe's width); then each
roughness row from ``n.v = 1`` down to 0 (rows in parallel under ``vmap``). Each
cell is fitted twice: with ``theta`` fixed at the lobe's average direction
(three parameters, the paper code's choice; well posed even for the narrowest
lobes, where a rotation and a shear move the peak alike), whose solution is
carried to the next cell; then with ``theta`` free as well, started there, with
the tiny regulariser :data:`_THETA_PRIOR` :math:`\times (\theta -
\theta_{avg})` added to the residuals so the normal equations stay regular.
The second fit is kept if its loss is lower (it is, by up to 30 % of the L1
error on rough, grazing cells).

**Quadrature.** A product Gauss-Legendre rule over :math:`(\theta_l, \phi_l)`
on the half hemisphere :math:`\phi \in [0, \pi]` (the lobes are symmetric),
panels graded geometrically around the mirror direction (widths from
:math:`\alpha \max(\mu, 1/16) / 4`, doubling), like
:func:`jaxpbr.ibl.albedo_quadrature`; it resolves the lobe down to the minimum
roughness. ``E`` and ``B`` use the same nodes; they agree with the float64
quadrature of :func:`jaxpbr.ibl.dfg_reference` to 7e-5.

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

**Reference.** :func:`area_light_reference` integrates the same light and lobe
(:func:`jaxpbr.brdf.specular_lobe`) by Monte Carlo, with multiple importance
sampling of the light's area and of the GGX visible normals (derivation above
the code).

**Accuracy** (shipped table; ``tests/test_ltc.py`` and notebook 05). The fit
error is small near normal incidence and grows at grazing views of rough
surfaces, where the GGX lobe's long asymmetric tail has no LTC shape (L1 error
median 0.066, max 0.30 over roughness and ``n.v >= 0.2``). Against the Monte
Carlo reference, over quads of edge 0.3, 1 and 3 at distance 2 centred on the
mirror direction, the zenith or off the plane of incidence, roughness 0.2-1 and
``n.v`` 0.2-1 (180 lights): median relative error 4.1 %, 61 % within 5 %,
max 3.2 (a small light far in the tail of a narrow grazing lobe, where the
radiance is 1e-4 of the peak's). Lights centred on the reflection with ``n.v >=
0.5``: median 1 %, max 6.5 %. **The plain LTC does not meet a 5 %
bound everywhere** in its region; the tests pin its measured accuracy. With
:func:`shade_area_light`'s ``shape_correction`` (the lobe-to-LTC ratio at the
mean direction of each of ``subdivisions^2`` cells of the light, not in the
paper): one cell, median 0.64 %, 85 % within 5 %, max 0.57; 8 cells per edge,
max 4.8 %, and 16, max 2.6 %: **every light within 5 %** (table in
:func:`shade_area_light`). Disks and spheres as polar cells: 4 rings of 16
cells, max 1.7 % over 40 of each.

**Why the plain LTC is not within 5 %** (the 180 lights against a
262144-sample reference, relative standard error <= 0.33 %, plus 64 random quads
per ``(n.v, roughness)``). Neither the lookup nor the solver is the cause: cells
re-fitted at each light's exact ``(n.v, roughness)`` give the table's numbers
(mean 12.0 %, max 3.13; ``E`` within 2.5e-4), and 12 random restarts lower the
loss of 2 of 20 cells by <= 4 % without changing any light's error. The LTC's
shape is: the matrix fitted directly to the integrals of the 9 lights of one
``(n.v, roughness)`` still misses one by 11-23 % at ``n.v = 0.2`` (roughness
0.2-0.75), and where it fits them (``n.v >= 0.5``: 98 % within 5 %) it is an
over-fit, with median 9 % on the random quads of the same cells (this fit: 3.6
%). Other losses (L2, L3, weighted log-ratio of the densities, the log-ratio of
integrals over random quads) move error between the tail and the peak without
improving the mean, median, p90 and max together. Lights that receive a large
part of the lobe are within the bound: :math:`\int_P t \ge 0.1` at ``n.v >=
0.8`` or :math:`\ge 0.3` at ``n.v >= 0.5``: max 5.0 % and 3.2 %. These numbers
are for ``f0 = f90 = 1``; for a dielectric (``f0 = 0.04``) the Fresnel split
(the lobe's mean Fresnel applied to every light) adds its own error where a
light's half-vectors are far from the peak's (65536-sample reference:
median 6.8 %, max 33x over the 180 lights; the shape correction evaluates the
Fresnel factor per cell: 16 cells per edge, max 4.9 % beyond the reference's
noise).

**Disk and sphere lights** (:class:`DiskLight`, :class:`SphereLight`). A linear
map sends a disk (an ellipse) to an ellipse, so the LTC integral over a disk is
the clamped cosine's integral over an elliptic cone: exact in closed form above
the horizon (the cone's vector form factor, Heitz and Hill 2017), and clipped
at the horizon by polygons on the two arcs of the cone's boundary
(:func:`ellipse_integral`; relative error median 2e-5, max 1.3e-3 on random
ellipses, against 180 % for Heitz and Hill's sphere-cap clipping). A sphere
subtends a circular cone, the same directions as the disk where the cone
touches it, so a sphere *is* that disk (no approximation beyond the disk's).
Against Monte Carlo the error of disks and spheres is the LTC fit's, as for
quads (``tests/test_ltc_disk.py``: median 4.5 % and 5.1 %).

**Textured lights** (:func:`shade_textured_area_light`, Heitz et al. 2016,
section 5.5): the polygon integral times a prefiltered texture
(:func:`prefilter_light_texture`), fetched where the transformed lobe's vector
form factor meets the light, at a blur level from the lobe's footprint; the
derivation and measured errors are in :mod:`jaxpbr._ltc_texture`.

Not included: line (tube) lights.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, DTypeLike, Float, PRNGKeyArray

from jaxpbr import brdf, fit, ibl, io, sampling
from jaxpbr._math import cross, dot, is_concrete, safe_div, safe_normalize, safe_sqrt

__all__ = [
    "DEFAULT_LOSS",
    "DEFAULT_SIZE",
    "LIGHT_TYPES",
    "LOSSES",
    "AreaLight",
    "DiskLight",
    "LTCTable",
    "LightTexture",
    "SphereLight",
    "area_light_reference",
    "disk_light",
    "ellipse_integral",
    "fit_ltc_cells",
    "fit_ltc_table",
    "fit_summary",
    "load_ltc",
    "lookup_ltc",
    "ltc_density",
    "ltc_matrix",
    "polygon_integral",
    "prefilter_light_texture",
    "quad_light",
    "save_ltc",
    "shade_area_light",
    "shade_textured_area_light",
    "shipped_table",
    "specular_lobe_cosine",
    "sphere_light",
    "textured_area_light_reference",
]

# --------------------------------------------------------------------------------
# Constants
# --------------------------------------------------------------------------------

# Version of the saved-table layout; part of the stored parameters.
_FORMAT_VERSION = 1

# Fitting quadrature: panel levels and Gauss-Legendre order. The smallest panel is
# alpha max(mu, 1/16) / 4 >= 3.2e-5 rad wide at the minimum roughness; 18
# doublings reach 8 rad > pi, so the panels span the hemisphere for every cell.
# Order 3 per panel: E is then within 7e-5 of the float64 quadrature of
# ibl.dfg_reference (tests), and the loss and the L1 error change by <= 3 % at
# order 6 (measured on three cells), at half the cost of order 4.
_QUADRATURE_LEVELS = 18
_QUADRATURE_ORDER = 3
_QUADRATURE_MIN_COSINE = 1.0 / 16.0

# Added to D + t under the square root of the chi-square residual: where both
# densities vanish (outside both supports) the residual is 0 / sqrt(1e-6) = 0
# with a finite gradient. Densities of interest are >= 1e-2 (a cosine lobe is
# 1/pi at its peak and the fitted lobes are narrower), so it changes no weight
# that matters.
_CHI2_FLOOR = 1e-6

# Weight of the residual (theta - theta_avg) in the 4-parameter fit. Its square,
# 1e-6, is ~1e-3 of the smallest fitted loss, so it moves no optimum that the data
# determine, but it keeps J^T J regular where rotation and shear are degenerate.
_THETA_PRIOR = 1e-3

# Levenberg-Marquardt iteration cap per fit (cells take 2-20 from a neighbour).
_MAX_ITERATIONS = 100

# Squared sine below which theta / sin(theta) of an edge uses its Taylor series
# 1 / cos (error ~ sin^2 / 3 < 3e-9): the sqrt of a zero-length edge would have an
# infinite derivative.
_TINY_SIN2 = 1e-8

# Smallest |p_i.z - p_j.z| treated as an edge crossing the horizon: below it the
# edge lies in the horizon plane and contributes as an unclipped edge.
_TINY_HEIGHT = 1e-30

# Bounds of the shape correction's ratio t / D (shade_area_light): the ratio is 0
# where the light's mean direction is below the horizon (t = 0); the bounds keep
# its logarithm finite.
_MIN_SHAPE_RATIO = 1e-6

# Fraction of the clamped cosine in the shape correction's density, (1 - eps) D +
# eps cos / pi (both integrate to 1): the LTC's support is a tilted hemisphere,
# and the lobe's mass outside it (<= 0.3 % of the lobe, but up to 6 % of a small
# light's integral in the tail) is reached only through the cosine. Measured on
# the acceptance quads (16 x 16 cells): max error 6.1 % (eps 0), 2.6 % (0.01),
# 3.4 % (0.05); one cell: 0.82, 0.57, 0.40 (median 0.5 %, 0.6 %, 1.1 %).
_SHAPE_MIXTURE = 0.01

#: Loss of the shipped table (a key of :data:`LOSSES`).
DEFAULT_LOSS = "chi2"

#: Default size of fitted tables (texels per axis).
DEFAULT_SIZE = 64

_SHIPPED = Path(__file__).resolve().parent / "data" / "ltc_ggx_64.npz"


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


def _params_density(p: dict[str, Array], l: Array) -> Array:
    # D(l) of M = R_y(theta) [[m11, 0, m13], [0, m22, 0], [0, 0, 1]]:
    # M^-1 l = S^-1 R^T l, det M^-1 = 1 / (m11 m22).
    c, s = jnp.cos(p["theta"]), jnp.sin(p["theta"])
    x = c * l[..., 0] - s * l[..., 2]
    z = s * l[..., 0] + c * l[..., 2]
    xx = (x - p["m13"] * z) / p["m11"]
    yy = l[..., 1] / p["m22"]
    r2 = xx * xx + yy * yy + z * z
    return jnp.maximum(z, 0.0) / (math.pi * p["m11"] * p["m22"] * r2 * r2)


def _params_to_minv(p: dict[str, Array]) -> Array:
    # (a, b, c, d) of M^-1 = S^-1 R_y(theta)^T scaled so that M^-1_yy = 1 (times
    # m22). Rows of S^-1: (1/m11, 0, -m13/m11), (0, 1/m22, 0), (0, 0, 1); R^T has
    # rows (cos, 0, -sin), (0, 1, 0), (sin, 0, cos).
    c, s = jnp.cos(p["theta"]), jnp.sin(p["theta"])
    k = p["m22"]
    a = k * (c - p["m13"] * s) / p["m11"]
    b = k * (-s - p["m13"] * c) / p["m11"]
    return jnp.stack([a, b, k * s, k * c], axis=-1)


def _minv_to_params(minv: Array) -> dict[str, Array]:
    # Inverse of _params_to_minv: M = inv(M^-1) (up to scale); theta from its
    # first column (cos, 0, -sin) m11 k, then k = (R e_z) . (third column).
    m = ltc_matrix(minv)
    mm = jnp.linalg.inv(m)
    theta = jnp.arctan2(-mm[..., 2, 0], mm[..., 0, 0])
    c, s = jnp.cos(theta), jnp.sin(theta)
    k = s * mm[..., 0, 2] + c * mm[..., 2, 2]
    return {
        "m11": jnp.hypot(mm[..., 0, 0], mm[..., 2, 0]) / k,
        "m22": mm[..., 1, 1] / k,
        "m13": (c * mm[..., 0, 2] - s * mm[..., 2, 2]) / k,
        "theta": theta,
    }


# --------------------------------------------------------------------------------
# Fitting
# --------------------------------------------------------------------------------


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


def _view(mu: Array) -> Array:
    s = safe_sqrt((1.0 - mu) * (1.0 + mu))
    return jnp.stack([s, jnp.zeros_like(mu), mu], axis=-1)


def _lobe(mu: Array, alpha: Array, l: Array) -> tuple[Array, Array]:
    """``D V (n.l)`` and ``D V F_c (n.l)`` of the default lobe at nodes ``l``."""
    v = jnp.broadcast_to(_view(mu), jnp.broadcast_shapes(l.shape, (*mu.shape, 3)))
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


def _chi2_residuals(p: dict[str, Array], l: Array, t: Array, sqrt_w: Array) -> Array:
    d = _params_density(p, l)
    return sqrt_w * (d - t) / jnp.sqrt(d + t + _CHI2_FLOOR)


def _l2_residuals(p: dict[str, Array], l: Array, t: Array, sqrt_w: Array) -> Array:
    return sqrt_w * (_params_density(p, l) - t)


def _l3_residuals(p: dict[str, Array], l: Array, t: Array, sqrt_w: Array) -> Array:
    # |r|^2 = |D - t|^3: the paper's cubed error, as a sum of squares.
    e = _params_density(p, l) - t
    a = jnp.abs(e)
    root = jnp.where(a > 0, jnp.sqrt(jnp.where(a > 0, a, 1.0)), 0.0)
    return sqrt_w * e * root


#: Losses of the fit: name -> residual function whose squared sum over the
#: quadrature is the loss (module docstring): ``"chi2"`` the symmetric chi-square
#: distance, ``"l2"`` the squared error, ``"l3"`` the paper's cubed error; all
#: over the upper hemisphere.
LOSSES = {"chi2": _chi2_residuals, "l2": _l2_residuals, "l3": _l3_residuals}


@functools.cache
def _residual_functions(loss: str) -> tuple[Any, Any]:
    """(3-parameter, 4-parameter) residual functions of a loss (cached: static)."""
    base = LOSSES[loss]

    def fixed_theta(
        p: dict[str, Array], theta: Array, l: Array, t: Array, sqrt_w: Array
    ) -> Array:
        return base({**p, "theta": theta}, l, t, sqrt_w)

    def free(
        p: dict[str, Array], theta0: Array, l: Array, t: Array, sqrt_w: Array
    ) -> Array:
        prior = _THETA_PRIOR * (p["theta"] - theta0)
        return jnp.concatenate([base(p, l, t, sqrt_w), prior[None]])

    return fixed_theta, free


_SHAPE_CONSTRAINTS = {"m11": "positive", "m22": "positive", "m13": "real"}
_FREE_CONSTRAINTS = {**_SHAPE_CONSTRAINTS, "theta": "real"}


def _fit_cell(
    start: dict[str, Array], mu: Array, alpha: Array, max_iterations: int, loss: str
) -> tuple[dict[str, Array], dict[str, Array]]:
    """One cell: (carried 3-parameter solution, outputs)."""
    fixed_theta, free = _residual_functions(loss)
    l, w = _quadrature(mu, alpha)
    f, f_fc = _lobe(mu, alpha, l)
    e = jnp.sum(w * f)
    t = f / e
    mean = jnp.sum((w * t)[:, None] * l, axis=0)
    theta0 = jnp.arctan2(mean[0], mean[2])
    sqrt_w = jnp.sqrt(w)
    r3 = fit.least_squares(
        fixed_theta,
        start,
        theta0,
        l,
        t,
        sqrt_w,
        constraints=_SHAPE_CONSTRAINTS,
        max_iterations=max_iterations,
    )
    p3 = {**r3.params, "theta": theta0}
    r4 = fit.least_squares(
        free,
        p3,
        theta0,
        l,
        t,
        sqrt_w,
        constraints=_FREE_CONSTRAINTS,
        max_iterations=max_iterations,
    )
    better = jnp.isfinite(r4.loss) & (r4.loss <= r3.loss)
    p = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), r4.params, p3)
    error = jnp.sum(w * jnp.abs(_params_density(p, l) - t))
    out = {
        "minv": _params_to_minv(p),
        "magnitude": e,
        "fresnel": jnp.sum(w * f_fc),
        "error": error,
        "converged": r3.converged & (r4.converged | ~better),
    }
    return r3.params, out


@functools.partial(jax.jit, static_argnames=("size", "max_iterations", "loss"))
def _fit_table(
    size: int, max_iterations: int, loss: str, dtype_probe: Array
) -> dict[str, Array]:
    dtype = dtype_probe.dtype
    nodes = jnp.asarray(np.linspace(0.0, 1.0, size), dtype)
    alphas = brdf.perceptual_roughness_to_alpha(nodes)
    one = jnp.ones((), dtype)
    cosine = {"m11": one, "m22": one, "m13": jnp.zeros((), dtype)}

    def column(carry: Any, alpha: Array) -> tuple[Any, Any]:
        p, previous = carry
        # The neighbour's solution scaled with the lobe's width.
        p = {
            **p,
            "m11": p["m11"] * alpha / previous,
            "m22": p["m22"] * alpha / previous,
        }
        p3, _ = _fit_cell(p, one, alpha, max_iterations, loss)
        return (p3, alpha), p3

    _, starts = jax.lax.scan(column, (cosine, one), alphas[::-1])
    starts = jax.tree_util.tree_map(lambda x: x[::-1], starts)

    def row(start: Any, alpha: Array) -> Any:
        def step(p: Any, mu: Array) -> tuple[Any, Any]:
            return _fit_cell(p, mu, alpha, max_iterations, loss)

        _, out = jax.lax.scan(step, start, nodes[::-1])
        return jax.tree_util.tree_map(lambda x: x[::-1], out)

    return jax.vmap(row)(starts, alphas)


@dataclasses.dataclass(frozen=True)
class LTCTable:
    r"""A fitted LTC table of the default specular lobe (a pytree).

    Layout: axis 0 is the perceptual roughness, axis 1 is n.v, edge-aligned on
    ``[0, 1]`` (module docstring). Read it through :func:`lookup_ltc`. The arrays
    are the leaves; the other fields are static metadata.

    Attributes:
        minv: Entries ``(a, b, c, d)`` of :math:`M^{-1}` (:func:`ltc_matrix`).
        magnitude: Directional albedo ``E`` of ``D V`` (``F = 1``).
        fresnel: :math:`\int D V (1 - v\cdot h)^5 (n\cdot l)`, the Schlick part.
        error: Fit error :math:`\int_{H^2} |D - t|` per cell, in ``[0, 2]``.
        converged: Whether the solver converged in the cell.
        max_iterations: Levenberg-Marquardt iteration cap used.
        loss: Name of the fitted loss in :data:`LOSSES`.
    """

    minv: Float[Array, "size size 4"]
    magnitude: Float[Array, "size size"]
    fresnel: Float[Array, "size size"]
    error: Float[Array, "size size"]
    converged: Bool[Array, "size size"]
    max_iterations: int
    loss: str

    @property
    def size(self) -> int:
        """Texels per axis."""
        return int(self.magnitude.shape[-1])

    @property
    def dtype(self) -> np.dtype:
        """Floating dtype of the arrays."""
        return np.dtype(self.magnitude.dtype)

    @property
    def parameters(self) -> dict[str, Any]:
        """Everything the data depends on; stored beside it by :func:`save_ltc`."""
        return {
            "format": _FORMAT_VERSION,
            "size": self.size,
            "lobe": "ggx_smith_correlated",
            "loss": self.loss,
            "quadrature": [_QUADRATURE_LEVELS, _QUADRATURE_ORDER],
            "max_iterations": self.max_iterations,
            "dtype": self.dtype.name,
        }


_LTC_DATA = ("minv", "magnitude", "fresnel", "error", "converged")


def _flatten(t: LTCTable) -> tuple[list[Any], tuple[int, str]]:
    return [getattr(t, n) for n in _LTC_DATA], (t.max_iterations, t.loss)


def _flatten_with_keys(t: LTCTable) -> tuple[list[tuple[Any, Any]], tuple[int, str]]:
    keys = [(jax.tree_util.GetAttrKey(n), getattr(t, n)) for n in _LTC_DATA]
    return keys, (t.max_iterations, t.loss)


def _unflatten(meta: tuple[int, str], children: Any) -> LTCTable:
    # Bypass __init__ (and its runtime shape checks) for tracers and vmap specs.
    obj: Any = object.__new__(LTCTable)
    for name, value in zip(_LTC_DATA, children, strict=True):
        object.__setattr__(obj, name, value)
    object.__setattr__(obj, "max_iterations", meta[0])
    object.__setattr__(obj, "loss", meta[1])
    return obj


jax.tree_util.register_pytree_with_keys(
    LTCTable, _flatten_with_keys, _unflatten, _flatten
)


def fit_ltc_table(
    *,
    size: int = DEFAULT_SIZE,
    max_iterations: int = _MAX_ITERATIONS,
    loss: str = DEFAULT_LOSS,
    dtype: DTypeLike = jnp.float32,
) -> LTCTable:
    r"""Fits the LTC table of the default specular lobe (one jitted program).

    .. math:: M^*(\mu, r) = \arg\min_M \int_{H^2} \frac{(D_M(l) - t(l))^2}
       {D_M(l) + t(l)}\,d\omega_l, \quad t = \frac{D\,V\,(n\cdot l)}{E}

    over the grid of ``size x size`` cells (axis 0 perceptual roughness, axis 1
    ``n.v``), each cell started from its neighbour's solution; the loss, its
    justification and the order are in the module docstring. The 64 x 64 table
    takes about 2-3 minutes on 2 CPU cores (``benchmarks/bench_ltc.py``).

    Args:
        size: Cells per axis (static), at least 2.
        max_iterations: Levenberg-Marquardt cap per fit (static).
        loss: A name in :data:`LOSSES` (static).
        dtype: Floating dtype of the fit and of the table.

    Returns:
        The table, with its per-cell fit error.

    Raises:
        ValueError: If ``size < 2`` or ``max_iterations < 1``.

    References:
        Heitz, Dupuy, Hill, Neubelt. "Real-Time Polygonal-Light Shading with
        Linearly Transformed Cosines". ACM TOG 35(4), 2016, section 4 and its
        fitting code. https://eheitzresearch.wordpress.com/415-2/

    Examples:
        Not run by the doctests (even a 2 x 2 fit compiles the whole program,
        ~20 s); :func:`fit_ltc_cells`' example runs the same per-cell fit.

        >>> table = fit_ltc_table(size=2)  # doctest: +SKIP
        >>> table.minv.shape, round(float(table.magnitude[1, 1]), 3)  # doctest: +SKIP
        ((2, 2, 4), 0.307)
    """
    if not isinstance(size, int) or size < 2:
        raise ValueError(f"size must be an int >= 2, got {size!r}")
    if not isinstance(max_iterations, int) or max_iterations < 1:
        raise ValueError(f"max_iterations must be an int >= 1, got {max_iterations!r}")
    _check_loss(loss)
    out = _fit_table(size, max_iterations, loss, jnp.zeros((), dtype))
    return LTCTable(
        minv=out["minv"],
        magnitude=out["magnitude"],
        fresnel=out["fresnel"],
        error=out["error"],
        converged=out["converged"],
        max_iterations=max_iterations,
        loss=loss,
    )


@functools.partial(jax.jit, static_argnames=("max_iterations", "loss"))
def _fit_cells(
    start: dict[str, Array], mu: Array, alpha: Array, max_iterations: int, loss: str
) -> dict[str, Array]:
    return jax.vmap(lambda p, m, a: _fit_cell(p, m, a, max_iterations, loss)[1])(
        start, mu, alpha
    )


def fit_ltc_cells(
    start_minv: Float[ArrayLike, "cells 4"],
    n_dot_v: Float[ArrayLike, " cells"],
    perceptual_roughness: Float[ArrayLike, " cells"],
    *,
    max_iterations: int = _MAX_ITERATIONS,
    loss: str = DEFAULT_LOSS,
) -> dict[str, Float[Array, "cells ..."] | Bool[Array, " cells"]]:
    """Fits a few cells, each started from a given ``M^{-1}`` (e.g. a neighbour's).

    The same two fits per cell as :func:`fit_ltc_table`; used to check a shipped
    table (re-fitting a cell from its neighbour's entry reproduces it) and to fit
    points off the grid. The start must overlap the lobe: for narrow lobes
    (perceptual roughness below ~0.15) a stored neighbour, whose rotation was
    fitted, can miss it, and the fit then fails (``error`` near 1); the table
    itself carries the 3-parameter solution from cell to cell for that reason.

    Args:
        start_minv: Starting ``(a, b, c, d)`` per cell.
        n_dot_v: Cosine of the view direction per cell, in ``[0, 1]``.
        perceptual_roughness: Per cell, in ``[0, 1]``.
        max_iterations: Levenberg-Marquardt cap per fit.
        loss: A name in :data:`LOSSES`.

    Returns:
        A dict of ``minv`` ``(cells, 4)``, ``magnitude``, ``fresnel``, ``error``
        and ``converged`` ``(cells,)``.

    Raises:
        ValueError: If a cosine or roughness is outside ``[0, 1]`` or the shapes
            differ.

    Examples:
        >>> out = fit_ltc_cells(jnp.array([[1.0, 0.0, 0.0, 1.0]]), jnp.array([1.0]),
        ...                     jnp.array([1.0]))
        >>> round(float(out["magnitude"][0]), 3)  # 1 - ln 2
        0.307
    """
    start = jnp.asarray(start_minv)
    mu = _checked_unit("n_dot_v", n_dot_v)
    pr = _checked_unit("perceptual_roughness", perceptual_roughness)
    if start.ndim != 2 or start.shape[-1] != 4 or mu.shape != (start.shape[0],):
        raise ValueError(
            "start_minv must be (cells, 4) and n_dot_v, perceptual_roughness "
            f"(cells,); got {start.shape}, {mu.shape}, {pr.shape}"
        )
    if pr.shape != mu.shape:
        raise ValueError(
            f"perceptual_roughness must have shape {mu.shape}, got {pr.shape}"
        )
    p = _minv_to_params(start)
    p3 = {k: p[k] for k in _SHAPE_CONSTRAINTS}
    dtype = jnp.result_type(start, jnp.float32)
    alpha = brdf.perceptual_roughness_to_alpha(pr.astype(dtype))
    _check_loss(loss)
    return _fit_cells(p3, mu.astype(dtype), alpha, max_iterations, loss)


def _check_loss(loss: str) -> None:
    if loss not in LOSSES:
        raise ValueError(f"unknown loss {loss!r}; valid names: {sorted(LOSSES)}")


def _checked_unit(name: str, x: ArrayLike) -> Array:
    a = jnp.asarray(x)
    if not jnp.issubdtype(a.dtype, jnp.floating):
        a = a.astype(jnp.result_type(float))
    if is_concrete(a) and not np.all((np.asarray(a) >= 0) & (np.asarray(a) <= 1)):
        raise ValueError(f"{name} must be in [0, 1], got {np.asarray(a)!r}")
    return a


def fit_summary(table: LTCTable) -> dict[str, float]:
    """Summary numbers of a table's fit error (the L1 distance per cell).

    Args:
        table: A fitted table.

    Returns:
        ``mean``, ``median``, ``p95`` and ``max`` of the error over all cells, the
        same over the cells with ``n.v >= 0.2`` and roughness ``>= 0.2``
        (suffix ``_accept``), and the fraction of converged cells.

    Examples:
        >>> round(fit_summary(shipped_table())["converged"], 2)
        0.97
    """
    err = np.asarray(table.error, np.float64)
    nodes = np.linspace(0.0, 1.0, table.size)
    accept = (nodes[:, None] >= 0.2) & (nodes[None, :] >= 0.2)
    out: dict[str, float] = {}
    for suffix, values in (("", err.ravel()), ("_accept", err[accept])):
        out[f"mean{suffix}"] = float(values.mean())
        out[f"median{suffix}"] = float(np.median(values))
        out[f"p95{suffix}"] = float(np.quantile(values, 0.95))
        out[f"max{suffix}"] = float(values.max())
    out["converged"] = float(np.mean(np.asarray(table.converged)))
    return out


# --------------------------------------------------------------------------------
# Saving, loading and the shipped table
# --------------------------------------------------------------------------------


def save_ltc(
    table: LTCTable,
    path: str | os.PathLike[str],
    *,
    report: dict[str, Any] | None = None,
) -> Path:
    """Writes a table and its parameters to a ``.npz`` file, atomically.

    Like :func:`jaxpbr.ibl.save_dfg`: the arrays under their field names,
    :attr:`LTCTable.parameters` as JSON under ``"parameters"`` (checked by
    :func:`load_ltc`), and an optional free-form ``report`` (e.g. the fitting
    time; never checked) as JSON under ``"report"``; a temporary file beside
    ``path`` replaces it only once complete.

    Args:
        table: From :func:`fit_ltc_table`.
        path: Destination; parent folders are created.
        report: JSON-serialisable notes stored beside the data.

    Returns:
        The path written.

    Examples:
        >>> import tempfile
        >>> path = save_ltc(shipped_table(), tempfile.mkdtemp() + "/ltc.npz")
        >>> load_ltc(path, size=64).size
        64
    """
    out = Path(path)
    arrays: dict[str, Any] = {n: np.asarray(getattr(table, n)) for n in _LTC_DATA}
    arrays["parameters"] = np.array(json.dumps(table.parameters, sort_keys=True))
    arrays["report"] = np.array(json.dumps(report or {}, sort_keys=True))
    io._atomic_write(out, lambda f: np.savez_compressed(f, **arrays))
    return out


def load_ltc(
    path: str | os.PathLike[str],
    *,
    size: int | None = None,
    max_iterations: int | None = None,
    loss: str | None = None,
    dtype: DTypeLike | None = None,
) -> LTCTable:
    """Reads a table written by :func:`save_ltc`, checking its parameters.

    The lobe, loss, quadrature and file layout of the file must be those of this
    version of the module, and every option that is not ``None`` is an expected
    parameter: a file that differs is stale and **raises** ``ValueError``.

    Args:
        path: A ``.npz`` file from :func:`save_ltc`.
        size: Expected cells per axis.
        max_iterations: Expected iteration cap.
        loss: Expected loss name.
        dtype: Expected dtype.

    Returns:
        The table, with its arrays as JAX arrays.

    Raises:
        ValueError: If the file is stale (the message lists each mismatch) or not
            an LTC table.

    Examples:
        >>> try:
        ...     load_ltc(_SHIPPED, size=32)
        ... except ValueError as error:
        ...     print(str(error).splitlines()[1])
          size: expected 32, stored 64
    """
    expected: dict[str, Any] = {
        "format": _FORMAT_VERSION,
        "lobe": "ggx_smith_correlated",
        "quadrature": [_QUADRATURE_LEVELS, _QUADRATURE_ORDER],
        "size": size,
        "loss": loss,
        "max_iterations": max_iterations,
        "dtype": None if dtype is None else np.dtype(dtype).name,
    }
    with np.load(Path(path), allow_pickle=False) as data:
        if "parameters" not in data or "minv" not in data:
            raise ValueError(f"{path} is not a table written by save_ltc")
        stored = json.loads(str(data["parameters"]))
        arrays = {name: data[name] for name in _LTC_DATA}
    stale = [
        f"  {key}: expected {value!r}, stored {stored.get(key)!r}"
        for key, value in expected.items()
        if value is not None and stored.get(key) != value
    ]
    if stale:
        raise ValueError(f"stale LTC table {path}:\n" + "\n".join(stale))
    # device_put, not jnp.asarray, which would run (and first compile) a program
    # per shape outside a trace.
    children = [jax.device_put(arrays[name]) for name in _LTC_DATA]
    meta = (int(stored["max_iterations"]), str(stored["loss"]))
    return _unflatten(meta, children)


@functools.cache
def shipped_table() -> LTCTable:
    """The 64 x 64 float32 table shipped in ``jaxpbr/data/ltc_ggx_64.npz``.

    Made by ``python -m jaxpbr.ltc jaxpbr/data/ltc_ggx_64.npz`` (that is,
    :func:`fit_ltc_table` with its defaults and :func:`save_ltc`), loaded with a
    check of its parameters (cached after the first call).

    Returns:
        The table.

    Examples:
        >>> shipped_table().size
        64
    """
    # Eager even when first called inside a jit trace: the cache would otherwise
    # keep the trace's tracers (a leak at the next call).
    with jax.ensure_compile_time_eval():
        return load_ltc(_SHIPPED, size=DEFAULT_SIZE, dtype=jnp.float32)


# --------------------------------------------------------------------------------
# Lookup
# --------------------------------------------------------------------------------


def _bilinear(data: Array, x: Array, y: Array) -> Array:
    # Edge-aligned bilinear read of data (size, size, ...) at roughness y (axis 0)
    # and n.v x (axis 1), both clamped to [0, 1].
    size = data.shape[0]

    def coordinate(u: Array) -> tuple[Array, Array]:
        s = jnp.clip(u, 0.0, 1.0) * (size - 1)
        i = jnp.clip(jnp.floor(s), 0, size - 2).astype(jnp.int32)
        return i, s - i.astype(s.dtype)

    i, fy = coordinate(y)
    j, fx = coordinate(x)
    extra = data.ndim - 2

    def w(f: Array) -> Array:
        return f.reshape(f.shape + (1,) * extra)

    top = data[i, j] * w(1.0 - fx) + data[i, j + 1] * w(fx)
    bottom = data[i + 1, j] * w(1.0 - fx) + data[i + 1, j + 1] * w(fx)
    return top * w(1.0 - fy) + bottom * w(fy)


@jax.jit
def lookup_ltc(
    table: LTCTable,
    n_dot_v: Float[ArrayLike, "*#batch"],
    perceptual_roughness: Float[ArrayLike, "*#batch"],
) -> tuple[Float[Array, "*batch 4"], Float[Array, "*batch"], Float[Array, "*batch"]]:
    """Bilinear lookup of ``M^{-1}``, the magnitude and the Fresnel term.

    Args:
        table: A fitted table.
        n_dot_v: Cosine of the view direction; clamped to ``[0, 1]``.
        perceptual_roughness: In ``[0, 1]``; clamped.

    Returns:
        ``(minv, magnitude, fresnel)``: ``(a, b, c, d)`` of :math:`M^{-1}`
        (:func:`ltc_matrix`), ``E`` and ``B`` (module docstring), in the dtype of
        the inputs.

    Gradient contract:
        Piecewise linear in both inputs (gradients of the bilinear interpolant;
        zero outside ``[0, 1]``); the table's leaves receive gradients too.

    Examples:
        >>> minv, e, b = lookup_ltc(shipped_table(), 1.0, 1.0)
        >>> round(float(e), 3)  # 1 - ln 2 at roughness 1, n.v = 1
        0.307
    """
    mu = jnp.asarray(n_dot_v)
    pr = jnp.asarray(perceptual_roughness)
    dtype = jnp.result_type(mu, pr, jnp.float32)
    batch = jnp.broadcast_shapes(mu.shape, pr.shape)
    mu = jnp.broadcast_to(mu.astype(dtype), batch)
    pr = jnp.broadcast_to(pr.astype(dtype), batch)
    minv = _bilinear(table.minv.astype(dtype), mu, pr)
    e = _bilinear(table.magnitude.astype(dtype), mu, pr)
    b = _bilinear(table.fresnel.astype(dtype), mu, pr)
    return minv, e, b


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


# --------------------------------------------------------------------------------
# Lights and shading
# --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class AreaLight:
    """A polygonal area light (a pytree of arrays; no static fields).

    Attributes:
        corners: World-space corners of a convex planar polygon, counter-clockwise
            around the normal of the emitting face, ``(..., num_corners, 3)``.
        radiance: Emitted radiance, linear RGB, uniform over the polygon.
        double_sided: Whether the back face emits too (per light).
    """

    corners: Float[Array, "*batch num_corners 3"]
    radiance: Float[Array, "*batch 3"]
    double_sided: Bool[Array, "*batch"]

    def __post_init__(self) -> None:
        """Checks the shapes (concrete inputs only)."""
        c = jnp.asarray(self.corners)
        if c.ndim < 2 or c.shape[-1] != 3 or c.shape[-2] < 3:
            raise ValueError(
                f"corners must have shape (..., num_corners >= 3, 3), got {c.shape}"
            )
        if jnp.shape(self.radiance)[-1:] != (3,):
            raise ValueError(
                f"radiance must have shape (..., 3), got {jnp.shape(self.radiance)}"
            )


def _register_light(cls: type, fields: tuple[str, ...]) -> None:
    def flatten(x: Any) -> tuple[list[Any], None]:
        return [getattr(x, n) for n in fields], None

    def flatten_with_keys(x: Any) -> tuple[list[tuple[Any, Any]], None]:
        return [(jax.tree_util.GetAttrKey(n), getattr(x, n)) for n in fields], None

    def unflatten(meta: None, children: Any) -> Any:
        del meta
        obj: Any = object.__new__(cls)
        for name, value in zip(fields, children, strict=True):
            object.__setattr__(obj, name, value)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)


_register_light(AreaLight, ("corners", "radiance", "double_sided"))


def quad_light(
    centre: Float[ArrayLike, "*#batch 3"],
    edge_u: Float[ArrayLike, "*#batch 3"],
    edge_v: Float[ArrayLike, "*#batch 3"],
    radiance: Float[ArrayLike, "*#batch 3"],
    *,
    double_sided: Bool[ArrayLike, "*#batch"] | bool = False,
) -> AreaLight:
    r"""A parallelogram light from its centre and two edge vectors.

    The corners are :math:`\mathrm{centre} \pm \tfrac12 u \pm \tfrac12 v` in
    counter-clockwise order around :math:`u \times v`, the normal of the
    emitting face.

    Args:
        centre: Centre of the light.
        edge_u: First edge vector (its length is the edge's).
        edge_v: Second edge vector.
        radiance: Linear RGB radiance.
        double_sided: Whether the back face emits too.

    Returns:
        The light.

    Examples:
        >>> light = quad_light(jnp.zeros(3), jnp.array([2.0, 0.0, 0.0]),
        ...                    jnp.array([0.0, 2.0, 0.0]), jnp.ones(3))
        >>> light.corners[0].tolist()
        [-1.0, -1.0, 0.0]
    """
    c, eu, ev, rad = (jnp.asarray(a) for a in (centre, edge_u, edge_v, radiance))
    flag = jnp.asarray(double_sided, bool)
    batch = jnp.broadcast_shapes(
        c.shape[:-1], eu.shape[:-1], ev.shape[:-1], rad.shape[:-1], flag.shape
    )
    dtype = jnp.result_type(c, eu, ev, jnp.float32)
    c, u, v = (jnp.broadcast_to(a.astype(dtype), (*batch, 3)) for a in (c, eu, ev))
    u, v = 0.5 * u, 0.5 * v
    corners = jnp.stack([c - u - v, c + u - v, c + u + v, c - u + v], axis=-2)
    flag = jnp.broadcast_to(flag, batch)
    return AreaLight(
        corners=jnp.broadcast_to(corners, (*batch, 4, 3)),
        radiance=jnp.broadcast_to(rad, (*batch, 3)),
        double_sided=flag,
    )


@dataclasses.dataclass(frozen=True)
class DiskLight:
    r"""An elliptical disk light (a pytree of arrays; no static fields).

    The disk is :math:`\{c + a\,u + b\,w : a^2 + b^2 \le 1\}`; a circle of radius
    ``r`` has perpendicular ``u``, ``w`` of length ``r`` (:func:`disk_light`).

    Attributes:
        centre: World-space centre ``c``.
        axis_u: First semi-diameter ``u``.
        axis_v: Second semi-diameter ``w``; the emitting face's normal is
            :math:`u \times w`.
        radiance: Emitted radiance, linear RGB, uniform over the disk.
        double_sided: Whether the back face emits too (per light).
    """

    centre: Float[Array, "*batch 3"]
    axis_u: Float[Array, "*batch 3"]
    axis_v: Float[Array, "*batch 3"]
    radiance: Float[Array, "*batch 3"]
    double_sided: Bool[Array, "*batch"]

    def __post_init__(self) -> None:
        """Checks the shapes (concrete inputs only)."""
        for name in ("centre", "axis_u", "axis_v", "radiance"):
            shape = jnp.shape(getattr(self, name))
            if shape[-1:] != (3,):
                raise ValueError(f"{name} must have shape (..., 3), got {shape}")


_register_light(DiskLight, ("centre", "axis_u", "axis_v", "radiance", "double_sided"))


@dataclasses.dataclass(frozen=True)
class SphereLight:
    """A spherical light (a pytree of arrays; no static fields).

    Attributes:
        centre: World-space centre.
        radius: Radius, ``> 0``, in the scene's length unit.
        radiance: Emitted radiance, linear RGB, uniform over the sphere.
    """

    centre: Float[Array, "*batch 3"]
    radius: Float[Array, "*batch"]
    radiance: Float[Array, "*batch 3"]

    def __post_init__(self) -> None:
        """Checks the shapes and, for concrete inputs, that the radius is > 0."""
        for name in ("centre", "radiance"):
            shape = jnp.shape(getattr(self, name))
            if shape[-1:] != (3,):
                raise ValueError(f"{name} must have shape (..., 3), got {shape}")
        if is_concrete(self.radius) and not bool(jnp.all(jnp.asarray(self.radius) > 0)):
            raise ValueError("radius must be > 0 for every sphere light")


_register_light(SphereLight, ("centre", "radius", "radiance"))

#: The light types :func:`shade_area_light` and :func:`area_light_reference` take.
LIGHT_TYPES = (AreaLight, DiskLight, SphereLight)


def disk_light(
    centre: Float[ArrayLike, "*#batch 3"],
    normal: Float[ArrayLike, "*#batch 3"],
    radius: Float[ArrayLike, "*#batch"],
    radiance: Float[ArrayLike, "*#batch 3"],
    *,
    double_sided: Bool[ArrayLike, "*#batch"] | bool = False,
) -> DiskLight:
    """A circular disk light emitting towards ``normal``.

    Args:
        centre: Centre of the disk.
        normal: Unit normal of the emitting face.
        radius: Radius of the disk.
        radiance: Linear RGB radiance.
        double_sided: Whether the back face emits too.

    Returns:
        The light, with ``axis_u, axis_v = radius (t, b)`` for the tangent frame
        ``(t, b, normal)`` of :func:`jaxpbr.sampling.orthonormal_basis`.

    Examples:
        >>> down = jnp.array([0.0, 0.0, -1.0])
        >>> disk = disk_light(jnp.zeros(3), down, 0.5, jnp.ones(3))
        >>> jnp.cross(disk.axis_u, disk.axis_v).tolist()
        [0.0, 0.0, -0.25]
    """
    c, nn, rad = (jnp.asarray(a) for a in (centre, normal, radiance))
    r = jnp.asarray(radius)
    flag = jnp.asarray(double_sided, bool)
    batch = jnp.broadcast_shapes(
        c.shape[:-1], nn.shape[:-1], r.shape, rad.shape[:-1], flag.shape
    )
    dtype = jnp.result_type(c, nn, r, jnp.float32)
    c, nn, rad = (jnp.broadcast_to(a.astype(dtype), (*batch, 3)) for a in (c, nn, rad))
    r = jnp.broadcast_to(r.astype(dtype), batch)[..., None]
    t, b = sampling.orthonormal_basis(nn)
    return DiskLight(
        centre=c,
        axis_u=r * t,
        axis_v=r * b,
        radiance=rad,
        double_sided=jnp.broadcast_to(flag, batch),
    )


def sphere_light(
    centre: Float[ArrayLike, "*#batch 3"],
    radius: Float[ArrayLike, "*#batch"],
    radiance: Float[ArrayLike, "*#batch 3"],
) -> SphereLight:
    """A sphere light, with its arguments broadcast to one batch shape.

    Args:
        centre: Centre of the sphere.
        radius: Radius, ``> 0``.
        radiance: Linear RGB radiance.

    Returns:
        The light.

    Raises:
        ValueError: If a (concrete) radius is not positive.

    Examples:
        >>> sphere_light(jnp.zeros(3), jnp.array([0.5, 1.0]), jnp.ones(3)).centre.shape
        (2, 3)
    """
    c, rad, r = (jnp.asarray(a) for a in (centre, radiance, radius))
    batch = jnp.broadcast_shapes(c.shape[:-1], r.shape, rad.shape[:-1])
    dtype = jnp.result_type(c, r, jnp.float32)
    return SphereLight(
        centre=jnp.broadcast_to(c.astype(dtype), (*batch, 3)),
        radius=jnp.broadcast_to(r.astype(dtype), batch),
        radiance=jnp.broadcast_to(rad.astype(dtype), (*batch, 3)),
    )


def _frame(n: Array, v: Array) -> tuple[Array, Array, Array]:
    """``(t, b, n)`` with ``v`` in the ``t n`` plane (``v.t >= 0``)."""
    t_raw = v - dot(n, v)[..., None] * n
    length2 = dot(t_raw, t_raw)
    # For v along n any tangent will do: the lobe is then rotationally symmetric.
    fallback = sampling.orthonormal_basis(n)[0]
    t = jnp.where((length2 > _TINY_SIN2)[..., None], safe_normalize(t_raw), fallback)
    return t, cross(n, t), n


def _local(x: Array, t: Array, b: Array, n: Array) -> Array:
    return jnp.stack([dot(x, t), dot(x, b), dot(x, n)], axis=-1)


# Trailing (non-batch) rank of each field of each light type.
_LIGHT_TRAILING: dict[type, dict[str, int]] = {
    AreaLight: {"corners": 2, "radiance": 1, "double_sided": 0},
    DiskLight: {
        "centre": 1,
        "axis_u": 1,
        "axis_v": 1,
        "radiance": 1,
        "double_sided": 0,
    },
    SphereLight: {"centre": 1, "radius": 0, "radiance": 1},
}


def _broadcast_inputs(
    light: Any, position: Any, n: Any, v: Any, pr: Any, f0: Any
) -> tuple[Any, Array, Array, Array, Array, Array, Any]:
    """Everything broadcast to one batch shape and one floating dtype."""
    arrays = [jnp.asarray(a) for a in (position, n, v, pr, f0)]
    trailing = _LIGHT_TRAILING[type(light)]
    fields = {k: jnp.asarray(getattr(light, k)) for k in trailing}
    floats = [a for k, a in fields.items() if k != "double_sided"]
    dtype = jnp.result_type(*arrays, *floats, jnp.float32)
    batch = jnp.broadcast_shapes(
        *(a.shape[: a.ndim - trailing[k]] for k, a in fields.items()),
        arrays[0].shape[:-1],
        arrays[1].shape[:-1],
        arrays[2].shape[:-1],
        arrays[3].shape,
        arrays[4].shape[:-1],
    )
    leaves = {}
    for k, a in fields.items():
        a = a.astype(bool) if k == "double_sided" else a.astype(dtype)
        shape = a.shape[a.ndim - trailing[k] :]
        leaves[k] = jnp.broadcast_to(a, (*batch, *shape))
    obj: Any = object.__new__(type(light))
    for k, a in leaves.items():
        object.__setattr__(obj, k, a)
    x, nn, vv, f0_ = (
        jnp.broadcast_to(a.astype(dtype), (*batch, 3))
        for a in (arrays[0], arrays[1], arrays[2], arrays[4])
    )
    return (
        obj,
        x,
        nn,
        vv,
        jnp.broadcast_to(arrays[3].astype(dtype), batch),
        f0_,
        dtype,
    )


# Largest sin^2 of a sphere light's angular radius: a shading point on or inside
# the sphere sees the hemisphere towards its centre (the limit from outside).
_MAX_SPHERE_SIN2 = 1.0 - 1e-6


def _sphere_as_disk(c: Array, radius: Array) -> tuple[Array, Array, Array]:
    r"""The disk of tangency of the cone from the origin to a sphere at ``c``.

    The directions to the sphere are the cone of half-angle ``sigma``,
    :math:`\sin\sigma = r / |c|`; the circle where it touches the sphere has
    centre :math:`c \cos^2\sigma` and radius :math:`|c| \cos\sigma \sin
    \sigma`, and the disk it bounds subtends the same cone. Returned as
    ``(centre, u, w)`` with :math:`u \times w` towards the origin.
    """
    d2 = dot(c, c)
    s2 = jnp.minimum(safe_div(radius * radius, d2), _MAX_SPHERE_SIN2)
    s2 = jnp.where(d2 > 0, s2, _MAX_SPHERE_SIN2)
    axis = safe_normalize(c)
    t, b = sampling.orthonormal_basis(-axis)
    r_disk = jnp.sqrt(d2 * s2 * (1.0 - s2))[..., None]
    return c * (1.0 - s2)[..., None], r_disk * t, r_disk * b


def _light_vector(
    light: Any, minv: Array, x: Array, t: Array, b: Array, n: Array
) -> Array:
    r"""Cosine-space vector form factor of a broadcast light from ``x`` (frame t b n).

    Clipped to the horizon and oriented so that its ``z`` is the LTC integral
    :math:`I \ge 0` (zero for a single-sided light seen from behind).
    """

    def local(y: Array) -> Array:
        lead = (Ellipsis,) + (None,) * (y.ndim - t.ndim) + (slice(None),)
        return _local(y, t[lead], b[lead], n[lead])

    if isinstance(light, AreaLight):
        corners = local(light.corners - x[..., None, :])
        # Front faces give a negative sum (polygon_integral): F = -sum / (2 pi);
        # a back face's F is the opposite, and seen only if double-sided.
        p = _apply(minv[..., None, :], corners)
        vector = -_clipped_vector_sum(p) / (2.0 * math.pi)
        front = vector[..., 2] >= 0
        vector = jnp.where(front[..., None], vector, -vector)
        return jnp.where((front | light.double_sided)[..., None], vector, 0.0)
    if isinstance(light, DiskLight):
        c = local(light.centre - x)
        u, w = local(light.axis_u), local(light.axis_v)
        return _ellipse_vector(minv, c, u, w, light.double_sided)
    centre, u, w = _sphere_as_disk(local(light.centre - x), light.radius)
    return _ellipse_vector(minv, centre, u, w, jnp.ones(centre.shape[:-1], bool))


def _mean_direction(minv: Array, vector: Array) -> Array:
    """``l* ~ M F``: the direction of a cosine-space vector form factor ``F``."""
    a, b, c, d = (minv[..., i] for i in range(4))
    det = a * d - b * c
    # M = adj(M^-1) / det; the scale does not matter for a direction.
    m_f = jnp.stack(
        [
            d * vector[..., 0] - b * vector[..., 2],
            det * vector[..., 1],
            -c * vector[..., 0] + a * vector[..., 2],
        ],
        axis=-1,
    )
    return safe_normalize(m_f)


def _shape_corrected(
    minv: Array,
    spec: Array,
    cosine: Array,
    mu: Array,
    pr: Array,
    e: Array,
    bias: Array,
) -> tuple[Array, Array]:
    r"""One cell's shape-corrected specular integral and Fresnel-weighted one.

    ``spec`` and ``cosine`` are the cell's vector form factors under ``M^{-1}``
    and the identity. The cell's integral of the mixture :math:`D_m = (1 -
    \epsilon) D + \epsilon \cos / \pi` is multiplied by :math:`r = t / (E D_m)`
    at the cell's mean direction, damped as :math:`r^{(1 - I)^2}`, and weighted
    by the Fresnel factor there, lerped to the table's mean ``B / E`` by the same
    damping; see :func:`shade_area_light`. Returns ``(J, J g)`` in the units of
    :math:`\int D`.
    """
    eps = _SHAPE_MIXTURE
    alpha = brdf.perceptual_roughness_to_alpha(pr)
    i_spec, i_cos = spec[..., 2], cosine[..., 2]
    i_mix = (1.0 - eps) * i_spec + eps * i_cos
    # The mixture's mean direction: the components' mean directions, weighted.
    l_star = safe_normalize(
        (1.0 - eps) * i_spec[..., None] * _mean_direction(minv, spec)
        + (eps * i_cos)[..., None] * safe_normalize(cosine)
    )
    lobe, lobe_fresnel = _lobe(mu, alpha, l_star)
    density = e * (
        (1.0 - eps) * ltc_density(minv, l_star)
        + eps * jnp.maximum(l_star[..., 2], 0.0) / math.pi
    )
    ok = density > 0
    ratio = jnp.where(ok, lobe / jnp.where(ok, density, 1.0), 1.0)
    ratio = jnp.clip(ratio, _MIN_SHAPE_RATIO, 1.0 / _MIN_SHAPE_RATIO)
    weight = (1.0 - jnp.clip(i_mix, 0.0, 1.0)) ** 2
    cell = i_mix * jnp.exp(weight * jnp.log(ratio))
    # Fresnel factor (1 - v.h)^5 of the cell's direction, and the table's mean.
    f_point = jnp.where(lobe > 0, lobe_fresnel / jnp.where(lobe > 0, lobe, 1.0), 0.0)
    f_mean = bias / jnp.where(e > 0, e, jnp.ones_like(e))
    fresnel = (1.0 - weight) * f_mean + weight * f_point
    return cell, cell * fresnel


@functools.cache
def _cell_weights(num_corners: int, subdivisions: int) -> np.ndarray:
    """Each cell's corners as weights of the polygon's, ``(cells, m, num_corners)``.

    A quad is split bilinearly into ``subdivisions^2`` quads (planar and convex
    for a planar convex quad); any other polygon into the fan of triangles
    around its vertex centroid, each split into ``subdivisions^2`` triangles
    ("up" and "down" ones of a barycentric grid). The cells keep the polygon's
    orientation and tile it.
    """
    s, k = subdivisions, num_corners
    if k == 4:
        g = np.arange(s + 1) / s

        def point(i: int, j: int) -> list[float]:
            u, w = g[i], g[j]
            return [(1 - u) * (1 - w), u * (1 - w), u * w, (1 - u) * w]

        cells = [
            [point(i, j), point(i + 1, j), point(i + 1, j + 1), point(i, j + 1)]
            for i in range(s)
            for j in range(s)
        ]
        return np.asarray(cells, np.float64)
    tris = []
    for i in range(s):
        for j in range(s - i):
            tris.append(((i, j), (i + 1, j), (i, j + 1)))
            if i + j < s - 1:
                tris.append(((i + 1, j), (i + 1, j + 1), (i, j + 1)))
    out = []
    for f in range(k):
        # Fan triangle (centroid, corner f, corner f + 1).
        for tri in tris:
            rows = []
            for i, j in tri:
                row = np.full(k, (1 - (i + j) / s) / k)
                row[f] += i / s
                row[(f + 1) % k] += j / s
                rows.append(row)
            out.append(rows)
    return np.asarray(out, np.float64)


@functools.cache
def _disk_cell_weights(subdivisions: int) -> np.ndarray:
    """Polar cells of a disk, ``(4 s^2, 4, 3)`` weights of (centre, c + u, c + w).

    ``s`` rings of equal width times ``4 s`` sectors; the corners lie on the
    disk (the innermost cells are triangles, their fourth corner repeating the
    centre), counter-clockwise around ``u x w``.
    """
    s = subdivisions
    radii = np.arange(s + 1) / s
    angles = 2.0 * math.pi * np.arange(4 * s + 1) / (4 * s)

    def point(i: int, j: int) -> list[float]:
        a, b = radii[i] * math.cos(angles[j]), radii[i] * math.sin(angles[j])
        return [1.0 - a - b, a, b]

    cells = [
        [point(i, j), point(i + 1, j), point(i + 1, j + 1), point(i, j + 1)]
        for i in range(s)
        for j in range(4 * s)
    ]
    return np.asarray(cells, np.float64)


def _polygon_cells(corners: Array, subdivisions: int) -> Array:
    """A convex polygon ``(..., k, 3)`` split into cells ``(..., cells, m, 3)``."""
    weights = _cell_weights(corners.shape[-2], subdivisions)
    return jnp.einsum("cmk,...kx->...cmx", weights.astype(corners.dtype), corners)


def _corrected_sums(
    light: Any,
    minv: Array,
    x: Array,
    t: Array,
    b: Array,
    n: Array,
    mu: Array,
    pr: Array,
    e: Array,
    bias: Array,
    subdivisions: int,
) -> tuple[Array, Array, Array]:
    """Sums over the light's cells of ``(J, J g, Lambert)``.

    The cells are made and shaded one at a time in a ``lax.scan`` whose step is
    rematerialised in the backward pass: memory of one cell, not of all.
    """
    identity = jnp.broadcast_to(jnp.asarray([1.0, 0.0, 0.0, 1.0], x.dtype), minv.shape)
    both_minv = jnp.stack([minv, identity])

    def vectors(cell: Any) -> Array:
        # The specular and the cosine integral as one vmapped integral.
        return jax.vmap(lambda m: _light_vector(cell, m, x, t, b, n))(both_minv)

    def mixture(both: Array) -> Array:
        return (1.0 - _SHAPE_MIXTURE) * both[0][..., 2] + _SHAPE_MIXTURE * both[1][
            ..., 2
        ]

    def terms(cell: Any) -> tuple[Array, Array, Array, Array]:
        both = vectors(cell)
        j, jg = _shape_corrected(minv, both[0], both[1], mu, pr, e, bias)
        return j, jg, both[1][..., 2], mixture(both)

    if subdivisions == 1:
        return terms(light)[:3]
    if isinstance(light, AreaLight):
        basis, double = light.corners, light.double_sided
        weights = _cell_weights(basis.shape[-2], subdivisions)
    else:
        # A disk (or a sphere's disk of tangency from x) as polar cells of the
        # basis (centre, centre + u, centre + w), their sum rescaled below to
        # the exact integral of the disk.
        if isinstance(light, DiskLight):
            centre, u, w = light.centre, light.axis_u, light.axis_v
            double = light.double_sided
        else:
            rel, u, w = _sphere_as_disk(light.centre - x, light.radius)
            centre = x + rel
            double = jnp.ones(centre.shape[:-1], bool)
        basis = jnp.stack([centre, centre + u, centre + w], axis=-2)
        weights = _disk_cell_weights(subdivisions)

    def step(acc: tuple[Array, ...], wt: Array) -> tuple[tuple[Array, ...], None]:
        cell: Any = object.__new__(AreaLight)
        object.__setattr__(cell, "corners", jnp.einsum("mk,...kx->...mx", wt, basis))
        object.__setattr__(cell, "radiance", light.radiance)
        object.__setattr__(cell, "double_sided", double)
        out = terms(cell)
        return tuple(a + o for a, o in zip(acc, out, strict=True)), None

    zero = jnp.zeros_like(mu)
    sums, _ = jax.lax.scan(
        jax.checkpoint(step), (zero,) * 4, jnp.asarray(weights, x.dtype)
    )
    j, jg, lambert, i_mix = sums
    if isinstance(light, AreaLight):
        return j, jg, lambert
    # The polygon of the cells misses the disk's rim (~0.6 % of the area at 8
    # rings): rescale to the exact integrals.
    exact = vectors(light)
    scale = jnp.clip(safe_div(mixture(exact), i_mix), 0.0, 2.0)
    return j * scale, jg * scale, exact[1][..., 2]


def _f0_with_option_batch(f0: Any, *options: Any) -> Array:
    """``f0`` broadcast over the batch axes of ``f90`` and ``diffuse_color`` too.

    :func:`_broadcast_inputs` broadcasts the shading point's arrays; the options
    are then broadcast to ``f0``'s shape, so ``f0`` must carry their batch axes.
    """
    f0 = jnp.asarray(f0)
    shapes = [f0.shape[:-1]]
    shapes += [jnp.shape(o)[:-1] for o in options if o is not None and jnp.ndim(o)]
    return jnp.broadcast_to(f0, (*jnp.broadcast_shapes(*shapes), f0.shape[-1]))


def _check_shading_inputs(
    light: Any,
    perceptual_roughness: ArrayLike,
    shape_correction: bool = False,
    subdivisions: int = 1,
) -> None:
    if not isinstance(light, LIGHT_TYPES):
        names = ", ".join(t.__name__ for t in LIGHT_TYPES)
        raise ValueError(f"light must be one of {names}, got {type(light).__name__}")
    _checked_unit("perceptual_roughness", perceptual_roughness)
    if (
        isinstance(subdivisions, bool)
        or not isinstance(subdivisions, (int, np.integer))
        or subdivisions < 1
    ):
        raise ValueError(f"subdivisions must be an integer >= 1, got {subdivisions!r}")
    if subdivisions > 1 and not shape_correction:
        raise ValueError(
            "subdivisions > 1 needs shape_correction=True (the plain LTC integral "
            "of the cells is the light's)"
        )


def shade_area_light(
    table: LTCTable,
    light: AreaLight | DiskLight | SphereLight,
    position: Float[ArrayLike, "*#batch 3"],
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
    perceptual_roughness: Float[ArrayLike, "*#batch"],
    f0: Float[ArrayLike, "*#batch 3"],
    *,
    f90: Float[ArrayLike, "*#batch 3"] | float = 1.0,
    diffuse_color: Float[ArrayLike, "*#batch 3"] | None = None,
    shape_correction: bool = False,
    subdivisions: int = 1,
) -> Float[Array, "*batch 3"]:
    r"""Radiance reflected from an area light, by LTC (Heitz et al. 2016).

    .. math:: L_o = L\,\big(f_0 (E - B) + f_{90} B\big) \int_P D_{M}\,d\omega
       \;+\; c_{diff}\,L \int_P \frac{n\cdot l}{\pi}\,d\omega

    with ``M^{-1}``, ``E`` and ``B`` from :func:`lookup_ltc` at ``(n.v,
    perceptual_roughness)``; the second integral (Lambert's) uses the identity.
    The integrals over the light: :func:`polygon_integral` for an
    :class:`AreaLight` (exact); :func:`ellipse_integral` for a
    :class:`DiskLight` (exact above the horizon, a polygon-corrected clip
    across it); for a :class:`SphereLight`, the same over the disk that
    subtends the sphere's cone of directions (:func:`_sphere_as_disk`; the same
    directions, so no further approximation). The light is in world space; the
    frame ``(t, b, n)`` puts ``v`` in its ``xz`` plane. Not included: line
    lights; textured lights are :func:`shade_textured_area_light`.

    **Shape correction** (``shape_correction=True``; not in Heitz et al.). The
    LTC ``D`` has the shape of the fitted lobe ``t`` only on average, and a light
    far in the lobe's tail receives :math:`\int_P D` where the lobe gives
    :math:`\int_P t`, off by their ratio there. The option splits the light into
    cells (``subdivisions`` per edge: ``subdivisions^2`` bilinear cells of a quad,
    or as many per fan triangle of another polygon; a disk, or a sphere's disk
    of tangency, ``subdivisions`` rings of ``4 subdivisions`` polar cells, whose
    sum is rescaled to the disk's exact integral) and multiplies each cell's
    integral by the ratio at the cell's mean direction :math:`l^* \propto M F`
    (``F`` its vector form factor in cosine space), damped by how much of the
    lobe the cell takes:

    .. math:: I' = \sum_j I_j\,\Big(\frac{t(l^*_j)}{E\,D_m(l^*_j)}\Big)^{(1 - I_j)^2},
       \qquad D_m = (1 - \epsilon) D + \epsilon\,\frac{\cos}{\pi},

    with :math:`I_j = \int_{P_j} D_m`. Each term is exact to first order for a
    small cell (:math:`\int_{P_j} t \approx t(l^*)\,\Omega_j`, :math:`I_j
    \approx E D_m(l^*)\,\Omega_j`), so the sum converges to the lobe's integral
    over the light as the cells shrink; a light that takes the whole lobe
    (:math:`I \to 1`) is left as it is. The mixture (:math:`\epsilon = 0.01`)
    reaches the lobe where the LTC is zero: its support is a tilted hemisphere.
    The Fresnel factor is evaluated the same way, at each cell's direction
    (lerped to the table's mean ``B / E`` by the same damping), so dielectrics
    converge too. Measured on the 180 quads of ``tests/test_ltc.py`` (roughness
    and ``n.v`` >= 0.2, 65536-sample reference, ``f0 = 1``):

    ============  ======  ======  ======  ======  ==========
    subdivisions  median  mean    p90     max     within 5 %
    ============  ======  ======  ======  ======  ==========
    plain LTC     4.1 %   12 %    23 %    3.2     61 %
    1             0.64 %  3.7 %   9.4 %   0.57    85 %
    2             0.19 %  1.2 %   2.0 %   0.22    92 %
    4             0.12 %  0.54 %  1.2 %   0.10    97 %
    8             0.09 %  0.25 %  0.45 %  4.8 %   100 %
    16            0.08 %  0.15 %  0.34 %  2.6 %   100 %
    ============  ======  ======  ======  ======  ==========

    For a dielectric (``f0 = 0.04``) the plain LTC's mean Fresnel is off by up to
    33x for lights away from the peak; corrected with 8 and 16 cells per edge:
    max 9.8 % and 5.9 %, 99 % within 5 %. The cost is two integrals (the LTC's
    and the cosine's) and one lobe evaluation per cell.

    Args:
        table: A fitted table (e.g. :func:`shipped_table`).
        light: The light (its batch broadcasts with the shading points').
        position: Shading point, world space.
        n: Unit shading normal.
        v: Unit direction towards the viewer; ``n.v`` is clamped to ``[0, 1]``.
        perceptual_roughness: In ``[0, 1]``.
        f0: RGB reflectance at normal incidence.
        f90: RGB reflectance at grazing incidence.
        diffuse_color: Optional Lambertian albedo (``base_color (1 - metallic)``);
            ``None``: specular only.
        shape_correction: Whether to correct the specular integral by the
            lobe-to-LTC ratio at the mean direction of each cell (above).
        subdivisions: Cells per edge of the light for the shape correction
            (``>= 1``; above 1 only with ``shape_correction``). Static: each
            value compiles its own program.

    Returns:
        Outgoing radiance, linear RGB in the light's units.

    Raises:
        ValueError: If ``light`` is not one of :data:`LIGHT_TYPES`, the
            roughness is outside ``[0, 1]`` (concrete inputs), or
            ``subdivisions`` is not an integer >= 1 or is above 1 without
            ``shape_correction``.

    Gradient contract:
        Differentiable in the light's geometry (corners; centre, semi-diameters;
        centre, radius) and radiance, the position, ``n``,
        ``v``, the roughness (through the bilinear lookup), ``f0``, ``f90`` and the
        table; finite everywhere, zero where the light is below the horizon or
        behind a single-sided light.

    References:
        Heitz, Dupuy, Hill, Neubelt. "Real-Time Polygonal-Light Shading with
        Linearly Transformed Cosines". ACM TOG 35(4), 2016.

    Examples:
        >>> light = quad_light(jnp.array([0.0, 0.0, 2.0]), jnp.array([0.0, 1.0, 0.0]),
        ...                    jnp.array([1.0, 0.0, 0.0]), jnp.ones(3))
        >>> rgb = shade_area_light(shipped_table(), light, jnp.zeros(3),
        ...                        jnp.array([0.0, 0.0, 1.0]),
        ...                        jnp.array([0.0, 0.0, 1.0]), 0.5, jnp.ones(3))
        >>> round(float(rgb[0]), 3)
        0.227
    """
    _check_shading_inputs(light, perceptual_roughness, shape_correction, subdivisions)
    return _shade_area_light(
        table,
        light,
        *(jnp.asarray(a) for a in (position, n, v, perceptual_roughness, f0, f90)),
        None if diffuse_color is None else jnp.asarray(diffuse_color),
        shape_correction=bool(shape_correction),
        subdivisions=int(subdivisions),
    )


# One program per option set and shapes, also when called eagerly (each operation
# of an eager call would otherwise compile on its own).
@functools.partial(jax.jit, static_argnames=("shape_correction", "subdivisions"))
def _shade_area_light(
    table: LTCTable,
    light: AreaLight | DiskLight | SphereLight,
    position: Array,
    n: Array,
    v: Array,
    perceptual_roughness: Array,
    f0: Array,
    f90: Array,
    diffuse_color: Array | None,
    *,
    shape_correction: bool,
    subdivisions: int,
) -> Array:
    f0 = _f0_with_option_batch(f0, f90, diffuse_color)
    light, x, n, v, pr, f0, dtype = _broadcast_inputs(
        light, position, n, v, perceptual_roughness, f0
    )
    t, b, nn = _frame(n, v)
    mu = jnp.clip(dot(nn, v), 0.0, 1.0)
    minv, e, bias = lookup_ltc(table, mu, pr)
    f90 = jnp.broadcast_to(jnp.asarray(f90, dtype), f0.shape)
    if shape_correction:
        spec, spec_fresnel, lambert = _corrected_sums(
            light, minv, x, t, b, nn, mu, pr, e, bias, subdivisions
        )
        scale = e[..., None] * (
            f0 * spec[..., None] + (f90 - f0) * spec_fresnel[..., None]
        )
    else:
        if diffuse_color is None:
            spec = _light_vector(light, minv, x, t, b, nn)[..., 2]
            lambert = jnp.zeros_like(mu)
        else:
            # The specular and the Lambert integral (the identity) as one
            # vmapped integral: one program for both, half the compile time.
            identity = jnp.broadcast_to(
                jnp.asarray([1.0, 0.0, 0.0, 1.0], dtype), minv.shape
            )
            both = jax.vmap(lambda m: _light_vector(light, m, x, t, b, nn))(
                jnp.stack([minv, identity])
            )
            spec, lambert = both[0][..., 2], both[1][..., 2]
        scale = (f0 * (e - bias)[..., None] + f90 * bias[..., None]) * spec[..., None]
    out = light.radiance * scale
    if diffuse_color is not None:
        albedo = jnp.broadcast_to(jnp.asarray(diffuse_color, dtype), f0.shape)
        out = out + light.radiance * albedo * lambert[..., None]
    return out


# --------------------------------------------------------------------------------
# Monte Carlo reference
# --------------------------------------------------------------------------------


def _polygon_normal(c: Array) -> tuple[Array, Array]:
    """Unit normal (right-handed in corner order) and area of a convex polygon."""
    c0 = c[..., :1, :]
    e1 = c[..., 1:-1, :] - c0
    e2 = c[..., 2:, :] - c0
    twice = jnp.sum(cross(e1, e2), axis=-2)
    area = 0.5 * jnp.sqrt(dot(twice, twice))
    return safe_normalize(twice), area


def area_light_reference(
    key: PRNGKeyArray,
    light: AreaLight | DiskLight | SphereLight,
    position: Float[ArrayLike, "*#batch 3"],
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
    perceptual_roughness: Float[ArrayLike, "*#batch"],
    f0: Float[ArrayLike, "*#batch 3"],
    *,
    f90: Float[ArrayLike, "*#batch 3"] | float = 1.0,
    num_samples: int = 4096,
) -> ibl.ReferenceEstimate:
    r"""Monte Carlo reference of the specular radiance from an area light.

    .. math:: L_o = \int_P L\,f(v, l)\,(n\cdot l)\,d\omega_l, \qquad
       f = D\,V\,F \ (\text{:func:`jaxpbr.brdf.specular_lobe`})

    Multiple importance sampling with the balance heuristic, one sample of each
    technique per iteration: ``p_a``, a point of the light: for a polygon, a
    uniform point ``y`` (a triangle of the fan chosen by area, then uniform in
    it), for a disk a uniform point (the concentric map), both of solid-angle
    density :math:`p_a(l) = \lVert y - x\rVert^2 / (A\,|n_L\cdot l|)`, and for
    a sphere a uniform direction of its cone, :math:`p_a = 1 / (2\pi (1 -
    \cos\sigma))`; and
    ``p_b``, reflection about a GGX visible normal
    (:func:`jaxpbr.sampling.sample_ggx_vndf`), density :math:`D_v(h) / (4\,v\cdot
    h)`, which hits the light or not. Each iteration's estimate

    .. math:: Y = \frac{L f(l_a) (n\cdot l_a)}{p_a(l_a) + p_b(l_a)} +
       \frac{[l_b \in P]\,L f(l_b) (n\cdot l_b)}{p_a(l_b) + p_b(l_b)}

    is unbiased (:math:`E[Y] = \int_P L f \cos\,(p_a + p_b) / (p_a + p_b)`), with
    the variance of the better technique wherever one is good: light sampling
    for small or distant lights, BRDF sampling for large lights and narrow lobes.
    Single-sided lights emit only towards their front (``(x - c_0)\cdot n_L >
    0``); a sphere emits towards every point outside it (``x`` must be).

    Args:
        key: PRNG key (the same uniform numbers serve every batch element).
        light: The light.
        position: Shading point.
        n: Unit shading normal.
        v: Unit direction towards the viewer (``n.v > 0``).
        perceptual_roughness: In ``[0, 1]``.
        f0: RGB reflectance at normal incidence.
        f90: RGB reflectance at grazing incidence.
        num_samples: Iterations (static); two directions each.

    Returns:
        A :class:`jaxpbr.ibl.ReferenceEstimate`: the radiance and its standard
        error (sample standard deviation of ``Y`` over ``sqrt(num_samples)``).

    Raises:
        ValueError: If ``num_samples < 2`` or as :func:`shade_area_light`.

    Examples:
        >>> light = quad_light(jnp.array([0.0, 0.0, 2.0]), jnp.array([0.0, 1.0, 0.0]),
        ...                    jnp.array([1.0, 0.0, 0.0]), jnp.ones(3))
        >>> ref = area_light_reference(jax.random.key(0), light, jnp.zeros(3),
        ...                            jnp.array([0.0, 0.0, 1.0]),
        ...                            jnp.array([0.0, 0.0, 1.0]), 0.5, jnp.ones(3))
        >>> round(float(ref.radiance[0]), 2)
        0.23
    """
    _check_shading_inputs(light, perceptual_roughness)
    if not isinstance(num_samples, int) or num_samples < 2:
        raise ValueError(f"num_samples must be an int >= 2, got {num_samples!r}")
    f0 = _f0_with_option_batch(f0, f90)
    return _reference(
        key, light, position, n, v, perceptual_roughness, f0, f90, num_samples
    )


# Each light's sampling technique "a" for the reference, in the local frame of
# the shading point (the origin), its geometry expanded over a sample axis:
# sample(u) -> (l, p_a(l), w) and pdf(l) -> (p_a(l), w) (zero where l misses the
# light), both solid-angle densities, w the radiance factor at l (1 here: the
# lights are uniform), and whether the light emits towards the origin.


def _polygon_technique(c: Array) -> tuple[Any, Any, Array]:
    # A triangle of the fan c0 ci ci+1 chosen by area, then a uniform point of it
    # (sqrt warp); p_a = |y|^2 / (A |n_L . l|) for the polygon's area A.
    n_light, area = _polygon_normal(c)
    c0 = c[..., 0, :]
    e1 = c[..., 1:-1, :] - c0[..., None, :]
    e2 = c[..., 2:, :] - c0[..., None, :]
    tri = 0.5 * jnp.sqrt(jnp.maximum(dot(cross(e1, e2), cross(e1, e2)), 0.0))
    cdf = jnp.cumsum(tri, axis=-1)

    def pdf_at(l: Array, d2: Array) -> Array:
        cos_l = jnp.abs(dot(n_light, l))
        return jnp.where(cos_l > 0, d2 / (area * jnp.where(cos_l > 0, cos_l, 1.0)), 0.0)

    def sample(u: Array) -> tuple[Array, Array, float]:
        target = u[..., 0:1] * cdf[..., -1:]
        index = jnp.minimum(
            jnp.sum((target >= cdf).astype(jnp.int32), axis=-1), tri.shape[-1] - 1
        )
        pick = jax.nn.one_hot(index, tri.shape[-1], dtype=c.dtype)
        lower = jnp.sum(pick * (cdf - tri), axis=-1)
        width = jnp.sum(pick * tri, axis=-1)
        u0 = jnp.clip((target[..., 0] - lower) / jnp.where(width > 0, width, 1.0), 0, 1)
        s = jnp.sqrt(u0)
        a1 = jnp.sum(pick[..., None] * e1, axis=-2)
        a2 = jnp.sum(pick[..., None] * e2, axis=-2)
        y = c0 + (s * (1.0 - u[..., 1]))[..., None] * a1
        y = y + (s * u[..., 1])[..., None] * a2
        return safe_normalize(y), pdf_at(safe_normalize(y), dot(y, y)), 1.0

    def pdf(l: Array) -> tuple[Array, float]:
        denom = dot(n_light, l)
        dist = jnp.where(
            denom != 0, dot(n_light, c0) / jnp.where(denom != 0, denom, 1.0), -1.0
        )
        hit_point = dist[..., None] * l
        edges = jnp.roll(c, -1, axis=-2) - c
        side = dot(cross(edges, hit_point[..., None, :] - c), n_light[..., None, :])
        hit = (dist > 0) & jnp.all(side >= 0, axis=-1)
        return jnp.where(hit, pdf_at(l, dist * dist), 0.0), 1.0

    return sample, pdf, -dot(c0, n_light) > 0


def _disk_technique(c: Array, u_axis: Array, w_axis: Array) -> tuple[Any, Any, Array]:
    # A uniform point of the ellipse c + x u + y w, (x, y) uniform in the unit
    # disk (the concentric map; an affine map keeps uniformity), area pi |u x w|;
    # p_a = |y|^2 / (A |n_L . l|).
    normal = cross(u_axis, w_axis)
    area = math.pi * jnp.sqrt(dot(normal, normal))
    n_light = safe_normalize(normal)
    g11, g12, g22 = dot(u_axis, u_axis), dot(u_axis, w_axis), dot(w_axis, w_axis)
    gram = g11 * g22 - g12 * g12

    def pdf_at(l: Array, d2: Array) -> Array:
        cos_l = jnp.abs(dot(n_light, l))
        return jnp.where(cos_l > 0, d2 / (area * jnp.where(cos_l > 0, cos_l, 1.0)), 0.0)

    def sample(u: Array) -> tuple[Array, Array, float]:
        dx, dy, _ = sampling._concentric_disk(u)
        y = c + dx[..., None] * u_axis + dy[..., None] * w_axis
        return safe_normalize(y), pdf_at(safe_normalize(y), dot(y, y)), 1.0

    def pdf(l: Array) -> tuple[Array, float]:
        denom = dot(n_light, l)
        dist = jnp.where(
            denom != 0, dot(n_light, c) / jnp.where(denom != 0, denom, 1.0), -1.0
        )
        q = dist[..., None] * l - c
        # (alpha, beta) with q = alpha u + beta w, from the 2 x 2 Gram system.
        qu, qw = dot(q, u_axis), dot(q, w_axis)
        safe = jnp.where(gram > 0, gram, 1.0)
        alpha = (g22 * qu - g12 * qw) / safe
        beta = (g11 * qw - g12 * qu) / safe
        hit = (dist > 0) & (alpha * alpha + beta * beta <= 1.0) & (gram > 0)
        return jnp.where(hit, pdf_at(l, dist * dist), 0.0), 1.0

    return sample, pdf, -dot(c, n_light) > 0


def _sphere_technique(c: Array, radius: Array) -> tuple[Any, Any, Array]:
    # A uniform direction of the cone to the sphere (half-angle sigma, sin sigma =
    # r / |c|): cos theta = 1 - u0 (1 - cos sigma), phi = 2 pi u1, of density
    # p_a = 1 / (2 pi (1 - cos sigma)) inside the cone; 1 - cos sigma is formed
    # as sin^2 sigma / (1 + cos sigma), without cancellation.
    d2 = dot(c, c)
    s2 = jnp.minimum(radius * radius / jnp.where(d2 > 0, d2, 1.0), 1.0)
    cos_max = jnp.sqrt(1.0 - s2)
    one_minus = s2 / (1.0 + cos_max)
    density = 1.0 / (2.0 * math.pi * jnp.where(one_minus > 0, one_minus, 1.0))
    axis = safe_normalize(c)
    t, b = sampling.orthonormal_basis(axis)

    def sample(u: Array) -> tuple[Array, Array, float]:
        one_minus_cos = u[..., 0] * one_minus
        cos_t = 1.0 - one_minus_cos
        sin_t = jnp.sqrt(jnp.maximum(one_minus_cos * (2.0 - one_minus_cos), 0.0))
        phi = 2.0 * math.pi * u[..., 1]
        l = (
            (sin_t * jnp.cos(phi))[..., None] * t
            + (sin_t * jnp.sin(phi))[..., None] * b
            + cos_t[..., None] * axis
        )
        return l, jnp.broadcast_to(density, cos_t.shape), 1.0

    def pdf(l: Array) -> tuple[Array, float]:
        return jnp.where(dot(l, axis) >= cos_max, density, 0.0), 1.0

    return sample, pdf, jnp.ones(d2.shape, bool)


def _reference_frame(
    light: Any, position: Any, n: Any, v: Any, pr: Any, f0: Any, f90: Any
) -> tuple[Any, ...]:
    """Broadcast inputs, the local view, alpha and ``local(world_vector)``.

    ``local`` maps the light's world vectors to the shading frame with a sample
    axis inserted after the batch axes (for the techniques above).
    """
    light, x, n, vw, pr, f0, dtype = _broadcast_inputs(light, position, n, v, pr, f0)
    t, b, nn = _frame(n, vw)
    v_loc = _local(vw, t, b, nn)
    alpha = brdf.perceptual_roughness_to_alpha(pr)
    f90 = jnp.broadcast_to(jnp.asarray(f90, dtype), f0.shape)

    def local(y: Array) -> Array:
        lead = (Ellipsis,) + (None,) * (y.ndim - t.ndim) + (slice(None),)
        out = _local(y, t[lead], b[lead], nn[lead])
        return jnp.expand_dims(out, t.ndim - 1)

    return light, x, v_loc, alpha, f0, f90, local


@functools.partial(jax.jit, static_argnames=("num_samples",))
def _reference(
    key: Array,
    light: Any,
    position: Any,
    n: Any,
    v: Any,
    perceptual_roughness: Any,
    f0: Any,
    f90: Any,
    num_samples: int,
) -> ibl.ReferenceEstimate:
    light, x, v_loc, alpha, f0, f90, local = _reference_frame(
        light, position, n, v, perceptual_roughness, f0, f90
    )
    if isinstance(light, AreaLight):
        sample, pdf_light, front = _polygon_technique(
            local(light.corners - x[..., None, :])
        )
        emits = front[..., 0] | light.double_sided
    elif isinstance(light, DiskLight):
        c = local(light.centre - x)
        sample, pdf_light, front = _disk_technique(
            c, local(light.axis_u), local(light.axis_v)
        )
        emits = front[..., 0] | light.double_sided
    else:
        sample, pdf_light, _ = _sphere_technique(
            local(light.centre - x), light.radius[..., None]
        )
        emits = jnp.ones(light.radius.shape, bool)

    return _mis_estimate(
        key,
        v_loc,
        alpha,
        f0,
        f90,
        sample,
        pdf_light,
        light.radiance * emits[..., None],
        num_samples,
    )


def _mis_estimate(
    key: Array,
    v_loc: Array,
    alpha: Array,
    f0: Array,
    f90: Array,
    sample: Any,
    pdf_light: Any,
    radiance: Array,
    num_samples: int,
) -> ibl.ReferenceEstimate:
    """The balance-heuristic estimate of :func:`area_light_reference`.

    ``sample(u) -> (l, p_a, w)`` and ``pdf_light(l) -> (p_a, w)`` are the light's
    technique (``w``: a per-direction radiance factor, e.g. a texture, ``(...,
    1)`` or ``(..., 3)``); ``radiance`` ``(*batch, 3)`` scales the result.
    """
    dtype = v_loc.dtype
    u = jax.random.uniform(key, (num_samples, 4), dtype)
    u = u[(None,) * (v_loc.ndim - 1)]  # samples go after the batch axes
    v_e = v_loc[..., None, :]
    a_e = alpha[..., None]

    # Technique a: a point of the light. Technique b: reflection about a GGX
    # visible normal, of density D_v(h) / (4 v.h).
    l_a, p_a, w_a = sample(u[..., 0:2])
    h_b = sampling.sample_ggx_vndf(u[..., 2:4], v_e, a_e, a_e)
    l_b = sampling.reflect(v_e, h_b)

    def pdf_brdf(l: Array) -> Array:
        h = safe_normalize(v_e + l)
        pdf_h = sampling.pdf_ggx_vndf(v_e, h, a_e, a_e)
        return sampling.reflect_pdf(pdf_h, dot(v_e, h))

    def lobe(l: Array) -> Array:
        h = safe_normalize(v_e + l)
        f = brdf.specular_lobe(
            v_e[..., 2],
            l[..., 2],
            h[..., 2],
            dot(l, h),
            f0[..., None, :],
            a_e,
            f90=f90[..., None, :],
            sin2_theta_h=h[..., 0] ** 2 + h[..., 1] ** 2,
        )
        return f * jnp.maximum(l[..., 2], 0.0)[..., None]

    den_a = p_a + pdf_brdf(l_a)
    term_a = lobe(l_a) * w_a / jnp.where(den_a > 0, den_a, 1.0)[..., None]
    p_a_b, w_b = pdf_light(l_b)
    den_b = p_a_b + pdf_brdf(l_b)
    ok_b = (p_a_b > 0) & (den_b > 0)
    term_b = jnp.where(
        ok_b[..., None], lobe(l_b) * w_b / jnp.where(ok_b, den_b, 1.0)[..., None], 0.0
    )
    sample_rgb = (term_a + term_b) * radiance[..., None, :]
    mean = jnp.mean(sample_rgb, axis=-2)
    std = jnp.std(sample_rgb, axis=-2, ddof=1)
    return ibl.ReferenceEstimate(
        radiance=mean, standard_error=std / math.sqrt(num_samples)
    )


# --------------------------------------------------------------------------------
# Command line: fit and save a table
# --------------------------------------------------------------------------------


def _main(argv: list[str] | None = None) -> None:
    """``python -m jaxpbr.ltc OUT.npz [--size 64]``: fits, reports, saves."""
    import argparse

    parser = argparse.ArgumentParser(description="Fit and save an LTC table.")
    parser.add_argument("out")
    parser.add_argument("--size", type=int, default=DEFAULT_SIZE)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    table = jax.block_until_ready(fit_ltc_table(size=args.size))
    seconds = time.perf_counter() - start
    summary = fit_summary(table)
    report = {
        "fit_seconds_including_compile": round(seconds, 1),
        "jax": jax.__version__,
        **{k: round(v, 5) for k, v in summary.items()},
    }
    save_ltc(table, args.out, report=report)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    _main()


# Textured lights live in a module of their own, re-exported here (it uses the
# helpers above, so it is imported last).
from jaxpbr._ltc_texture import (  # noqa: E402
    LightTexture as LightTexture,
)
from jaxpbr._ltc_texture import (  # noqa: E402
    prefilter_light_texture as prefilter_light_texture,
)
from jaxpbr._ltc_texture import (  # noqa: E402
    shade_textured_area_light as shade_textured_area_light,
)
from jaxpbr._ltc_texture import (  # noqa: E402
    textured_area_light_reference as textured_area_light_reference,
)
