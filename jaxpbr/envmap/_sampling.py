r"""Importance sampling of an environment map.

**Importance sampling** (:func:`environment_distribution`,
:func:`sample_environment`, :func:`pdf_environment`). The environment is treated
as piecewise constant per texel, with luminance :math:`Y_{ij}` (clamped at 0).
Texel :math:`(i, j)` is chosen with probability proportional to its luminous
power :math:`Y_{ij}\,\Delta\Omega_i` (which is proportional to :math:`Y_{ij}
\sin\theta_i` at the row centre, since :math:`\cos(\theta_c - \delta) -
\cos(\theta_c + \delta) = 2 \sin\theta_c \sin\delta`): a row from the marginal
distribution of the row sums, then a column from that row's conditional
distribution (the piecewise-constant 2D distribution of PBRT). Within the texel,
the direction is uniform in solid angle (:math:`\phi` uniform, :math:`\cos\theta`
uniform), so the density with respect to solid angle is

.. math:: p(\omega) = \frac{P_{ij}}{\Delta\Omega_i} =
   \frac{Y_{ij}}{\sum_{kl} Y_{kl}\,\Delta\Omega_k}, \qquad \omega \in
   \text{texel}\ (i, j),

proportional to the luminance itself: the estimator :math:`Y(\omega) /
p(\omega)` of :math:`\int Y\,d\omega` has zero variance for the piecewise-constant
map. An all-black map falls back to the uniform density :math:`1 / (4\pi)`.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxpbr import _math, color
from jaxpbr.envmap._mappings import (
    _PI,
    _TWO_PI,
    _below_one,
    _check_equirect,
    _image_dtype,
    direction_to_equirect_uv,
)
from jaxpbr.envmap._texels import _np_equirect_row_solid_angles


@dataclasses.dataclass(frozen=True)
class EnvironmentDistribution:
    r"""Luminance-weighted texel distribution of an equirectangular map (a pytree).

    Built by :func:`environment_distribution` (the caller caches it); read by
    :func:`sample_environment` and :func:`pdf_environment`. All fields are leaves;
    the map's size is static through their shapes.

    Attributes:
        marginal_cdf: Inclusive cumulative probabilities of the rows, ``c_i =
            sum_{k <= i} P_k``, with ``c_{height - 1} = 1`` exactly.
        conditional_cdf: Per row, the inclusive cumulative probabilities of its
            columns given the row, each row ending in 1 exactly (uniform for a
            row of zero luminance, which is never chosen).
        pdf: Density with respect to solid angle of each texel, in 1/sr,
            :math:`Y_{ij} / \sum_{kl} Y_{kl} \Delta\Omega_k`.
    """

    marginal_cdf: Float[Array, " height"]
    conditional_cdf: Float[Array, "height width"]
    pdf: Float[Array, "height width"]

    @property
    def height(self) -> int:
        """Rows of the map."""
        return int(self.pdf.shape[0])

    @property
    def width(self) -> int:
        """Columns of the map."""
        return int(self.pdf.shape[1])


_math.register_pytree(EnvironmentDistribution)


# --------------------------------------------------------------------------------
# Importance sampling
# --------------------------------------------------------------------------------


def _inclusive_cdf(weights: Array, total: Array) -> Array:
    # Cumulative sums over the last axis, normalised, the last entry exactly 1 (so
    # that every u < 1 finds an entry above it). Zero totals give a uniform cdf.
    n = weights.shape[-1]
    uniform = jnp.arange(1, n + 1, dtype=weights.dtype) / n
    ok = total > 0
    safe_total = jnp.where(ok, total, jnp.ones_like(total))
    cdf = jnp.cumsum(weights, axis=-1) / safe_total[..., None]
    cdf = jnp.where(ok[..., None], cdf, uniform)
    return jnp.concatenate(
        [jnp.minimum(cdf[..., :-1], 1.0), jnp.ones_like(cdf[..., -1:])], axis=-1
    )


def environment_distribution(
    image: Float[ArrayLike, "height width 3"],
) -> EnvironmentDistribution:
    r"""Precompute the luminance-weighted sampling distribution of an environment.

    .. math:: P_{ij} = \frac{Y_{ij}\,\Delta\Omega_i}{\sum_{kl} Y_{kl}\,
       \Delta\Omega_k}, \qquad P_i = \sum_j P_{ij}, \quad P_{j \mid i} =
       \frac{P_{ij}}{P_i}, \qquad p_{ij} = \frac{P_{ij}}{\Delta\Omega_i},

    with :math:`Y = \max(\text{luminance}, 0)` (:func:`jaxpbr.color.luminance`) and
    :math:`\Delta\Omega_i` the texel solid angle
    (:func:`equirect_texel_solid_angles`; :math:`\propto \sin\theta_i`). A black
    map gets the uniform density :math:`1 / (4\pi)`. Jittable; the caller caches
    the result.

    Args:
        image: ``(height, 2 height, 3)`` linear RGB environment.

    Returns:
        The marginal and conditional cdfs and the per-texel solid-angle pdf, in
        the image's dtype. Differentiable in ``image`` (see the gradient contract
        in :mod:`jaxpbr.envmap`).

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (image infinite lights). MIT Press, 2023.
        https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.6.7 (piecewise-constant 2D distributions). Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> dist = environment_distribution(jnp.ones((2, 4, 3)))
        >>> round(float(dist.pdf[0, 0]) * 4 * math.pi, 5)  # uniform: 1 / (4 pi)
        1.0
    """
    image = jnp.asarray(image)
    dtype = _image_dtype(image)
    image = image.astype(dtype)
    height, _, channels = _check_equirect(image)
    if channels != 3:
        raise ValueError(f"the environment must be RGB (3 channels), got {channels}")
    omega = jnp.asarray(_np_equirect_row_solid_angles(height), dtype)
    lum = jnp.maximum(color.luminance(image), 0.0)
    weights = lum * omega[:, None]
    row_sums = jnp.sum(weights, axis=-1)
    total = jnp.sum(row_sums)
    black = total <= 0
    # A black map samples uniformly on the sphere: weights = solid angles.
    uniform = jnp.broadcast_to(omega[:, None], weights.shape)
    weights = jnp.where(black, uniform, weights)
    row_sums = jnp.where(black, jnp.sum(uniform, axis=-1), row_sums)
    total = jnp.where(black, jnp.sum(row_sums), total)
    conditional_cdf = _inclusive_cdf(weights, row_sums)
    marginal_cdf = _inclusive_cdf(row_sums, total)
    # p = P_ij / dOmega_i = Y_ij / total, without dividing by small solid angles.
    safe_total = jnp.where(total > 0, total, jnp.ones_like(total))
    pdf = jnp.where(black, jnp.full_like(lum, 1.0 / (4.0 * _PI)), lum / safe_total)
    return EnvironmentDistribution(
        marginal_cdf=marginal_cdf, conditional_cdf=conditional_cdf, pdf=pdf
    )


def _count_at_most(cdf: Array, offset: Array | int, n: int, u: Array) -> Array:
    """Number of entries ``<= u`` of the sorted ``cdf[offset : offset + n]``.

    Bisection with one gather per step (a static, unrolled loop), so that each
    sample reads its own row without materialising a ``(batch, width)`` array.
    """
    lo = jnp.zeros(u.shape, jnp.int32)
    hi = jnp.full(u.shape, n, jnp.int32)
    for _ in range(max(n, 1).bit_length() + 1):
        active = lo < hi
        mid = (lo + hi) // 2
        go_right = cdf[offset + jnp.minimum(mid, n - 1)] <= u
        lo = jnp.where(active & go_right, mid + 1, lo)
        hi = jnp.where(active & ~go_right, mid, hi)
    return lo


def sample_environment(
    u: Float[ArrayLike, "*batch 2"], distribution: EnvironmentDistribution
) -> tuple[Float[Array, "*batch 3"], Float[Array, "*batch"]]:
    r"""Map ``u`` to a direction distributed as the environment's luminance.

    The row ``i`` is the one with :math:`c_{i-1} \le u_0 < c_i` in the marginal
    cdf, the column ``j`` likewise in row ``i``'s conditional cdf with ``u_1``; the
    remainders :math:`u'_k \in [0, 1)` (e.g. :math:`u'_0 = (u_0 - c_{i-1}) / P_i`)
    place the direction uniformly in solid angle inside the texel:

    .. math:: \cos\theta = \cos\theta_i - u'_0\,(\cos\theta_i - \cos\theta_{i+1}),
       \quad \phi = \phi_j + u'_1\,\Delta\phi, \qquad p(\omega) =
       \frac{P_{ij}}{\Delta\Omega_i}.

    For random directions pass ``u = jaxpbr.sampling.uniform_2d(key, shape)``.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`; ``u[..., 0]`` picks the row
            (polar angle), ``u[..., 1]`` the column (azimuth).
        distribution: From :func:`environment_distribution`.

    Returns:
        ``(direction, pdf)``: unit directions (world frame) and their density with
        respect to solid angle, in 1/sr (the texel's entry of
        ``distribution.pdf``). Directions have no gradient with respect to the
        distribution (the texel choice is discrete); the pdf is differentiable in
        ``distribution.pdf``.

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (image infinite lights). MIT Press, 2023.
        https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.6.7 (piecewise-constant 2D distributions). Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> image = jnp.zeros((2, 4, 3)).at[0, 1].set(1.0)  # one bright texel
        >>> dist = environment_distribution(image)
        >>> d, pdf = sample_environment(jnp.array([0.5, 0.5]), dist)
        >>> [round(c, 4) for c in d.tolist()], round(float(pdf), 4)  # 1 / (pi / 2)
        ([0.6124, 0.5, -0.6124], 0.6366)
    """
    # Derivation. P(row i, column j) = (c_i - c_{i-1}) (c_{j|i} - c_{j-1|i}) =
    # P_i P_{j|i} = P_ij by inversion of the two discrete cdfs; u'_0 and u'_1 are
    # again independent and uniform on [0, 1) given (i, j) (the cdf inversion of a
    # uniform number leaves the remainder uniform). cos(theta) affine in u'_0 and
    # phi affine in u'_1 are uniform on the texel's ranges, and d omega =
    # d(cos theta) d(phi), so the density inside the texel is 1 / dOmega_i and
    # p(omega) = P_ij / dOmega_i.
    u = jnp.asarray(u)
    dist = jax.lax.stop_gradient(distribution)
    dtype = dist.pdf.dtype
    u = u.astype(dtype)
    height, width = distribution.height, distribution.width
    u0, u1 = u[..., 0], u[..., 1]
    marginal = dist.marginal_cdf
    row = jnp.minimum(_count_at_most(marginal, 0, height, u0), height - 1)
    lo0 = jnp.where(row > 0, marginal[jnp.maximum(row - 1, 0)], 0.0)
    r0 = _below_one(_math.safe_div(u0 - lo0, marginal[row] - lo0))
    conditional = dist.conditional_cdf.reshape(-1)
    base = row * width
    col = jnp.minimum(_count_at_most(conditional, base, width, u1), width - 1)
    lo1 = jnp.where(col > 0, conditional[base + jnp.maximum(col - 1, 0)], 0.0)
    r1 = _below_one(_math.safe_div(u1 - lo1, conditional[base + col] - lo1))
    # Inside the texel, with 1 - cos and 1 + cos each accumulated from the nearer
    # pole (2 sin^2(theta_i / 2), 2 cos^2(theta_{i+1} / 2)) so that neither cancels.
    row_f = row.astype(dtype)
    half_step = 0.5 * _PI / height
    theta0 = (2.0 * half_step) * row_f
    theta1 = theta0 + 2.0 * half_step
    delta = 2.0 * jnp.sin(theta0 + half_step) * math.sin(half_step)
    one_minus_cos = 2.0 * jnp.sin(0.5 * theta0) ** 2 + r0 * delta
    one_plus_cos = 2.0 * jnp.cos(0.5 * theta1) ** 2 + (1.0 - r0) * delta
    cos_theta = 0.5 * (one_plus_cos - one_minus_cos)
    sin_theta = _math.safe_sqrt(one_minus_cos * one_plus_cos)
    phi = (_TWO_PI / width) * (col.astype(dtype) + r1) - _PI
    direction = jnp.stack(
        [sin_theta * jnp.cos(phi), cos_theta, sin_theta * jnp.sin(phi)], axis=-1
    )
    pdf = distribution.pdf.reshape(-1)[base + col]
    return direction, pdf


def pdf_environment(
    distribution: EnvironmentDistribution, direction: Float[ArrayLike, "*batch 3"]
) -> Float[Array, "*batch"]:
    r"""Solid-angle density of :func:`sample_environment` in a direction.

    .. math:: p(\omega) = \frac{Y_{ij}}{\sum_{kl} Y_{kl}\,\Delta\Omega_k}, \quad
       (i, j) = (\lfloor v h \rfloor, \lfloor u w \rfloor)

    for the texel that contains :math:`\omega` (:func:`direction_to_equirect_uv`).

    Args:
        distribution: From :func:`environment_distribution`.
        direction: Direction, world frame; need not be unit length.

    Returns:
        The density in 1/sr, the distribution's dtype; differentiable in
        ``distribution.pdf``, zero gradient in ``direction`` (piecewise constant).

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (image infinite lights). MIT Press, 2023.
        https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

    Examples:
        >>> dist = environment_distribution(jnp.ones((4, 8, 3)))
        >>> round(float(pdf_environment(dist, jnp.array([0.0, 1.0, 0.0]))), 5)
        0.07958
    """
    dtype = distribution.pdf.dtype
    height, width = distribution.height, distribution.width
    uv = jax.lax.stop_gradient(direction_to_equirect_uv(jnp.asarray(direction)))
    uv = uv.astype(dtype)
    col = jnp.clip(jnp.floor(uv[..., 0] * width), 0, width - 1).astype(jnp.int32)
    row = jnp.clip(jnp.floor(uv[..., 1] * height), 0, height - 1).astype(jnp.int32)
    return distribution.pdf.reshape(-1)[row * width + col]
