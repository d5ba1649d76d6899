r"""Inverse warps: a direction -> the uniform numbers that the samplers map to it."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxpbr import _math
from jaxpbr.sampling._frames import _TWO_PI, _broadcast_batch

# ---------------------------------------------------------------------------
# Inverse warps: direction -> the uniform numbers that produce it.
# ---------------------------------------------------------------------------


def _safe_atan2(y: Array, x: Array) -> Array:
    # atan2 with a finite gradient at the pole x = y = 0 (value 0 there).
    pole = (x == 0) & (y == 0)
    return jnp.arctan2(jnp.where(pole, 0.0, y), jnp.where(pole, 1.0, x))


def _azimuth_fraction(y: Array, x: Array) -> Array:
    # phi / (2 pi) in [0, 1), the inverse of phi = 2 pi u1.
    t = _safe_atan2(y, x) / _TWO_PI
    return jnp.where(t < 0, t + 1.0, t)


@jax.jit
def invert_uniform_sphere(
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch 2"]:
    r"""The ``u`` that :func:`sample_uniform_sphere` maps to ``direction``.

    .. math:: u_0 = \frac{1 - \cos\theta}{2}, \quad u_1 = \frac{\phi}{2\pi}

    Args:
        direction: Unit direction in the local frame.

    Returns:
        ``u`` in :math:`[0, 1]^2`.

    Examples:
        >>> invert_uniform_sphere(jnp.array([1.0, 0.0, 0.0])).tolist()
        [0.5, 0.0]
    """
    d = jnp.asarray(direction)
    return jnp.stack(
        [0.5 * (1.0 - d[..., 2]), _azimuth_fraction(d[..., 1], d[..., 0])], axis=-1
    )


@jax.jit
def invert_uniform_hemisphere(
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch 2"]:
    r"""The ``u`` that :func:`sample_uniform_hemisphere` maps to ``direction``.

    .. math:: u_0 = 1 - \cos\theta, \quad u_1 = \frac{\phi}{2\pi}

    Args:
        direction: Unit direction in the upper local hemisphere.

    Returns:
        ``u`` in :math:`[0, 1]^2`.

    Examples:
        >>> invert_uniform_hemisphere(jnp.array([0.0, 0.0, 1.0])).tolist()
        [0.0, 0.0]
    """
    d = jnp.asarray(direction)
    return jnp.stack(
        [1.0 - d[..., 2], _azimuth_fraction(d[..., 1], d[..., 0])], axis=-1
    )


@jax.jit
def invert_cosine_hemisphere(
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch 2"]:
    r"""The ``u`` that :func:`sample_cosine_hemisphere` maps to ``direction``.

    Projects the direction to the disk, :math:`(x, y)`, and inverts the concentric
    map wedge by wedge: with :math:`\rho = \sqrt{x^2 + y^2}` and
    :math:`\psi = \operatorname{atan2}(y, x)`, the right wedge
    :math:`|\psi| \le \pi/4` came from :math:`a = \rho, b = 4\rho\psi/\pi`, the top
    wedge from :math:`b = \rho, a = 4\rho(\pi/2 - \psi)/\pi`, and the left and
    bottom wedges from the same with :math:`\rho \to -\rho`,
    :math:`\psi \to \psi \mp \pi`; then :math:`u = ((a + 1)/2, (b + 1)/2)`.

    Args:
        direction: Unit direction in the upper local hemisphere.

    Returns:
        ``u`` in :math:`[0, 1]^2`.

    References:
        Shirley, Chiu. "A Low Distortion Map Between Disk and Square". Journal of
        Graphics Tools 2(3), 1997.

    Examples:
        >>> invert_cosine_hemisphere(jnp.array([0.0, 0.0, 1.0])).tolist()
        [0.5, 0.5]
    """
    d = jnp.asarray(direction)
    x, y = d[..., 0], d[..., 1]
    rho = _math.safe_sqrt(x * x + y * y)
    psi = _safe_atan2(y, x)
    quarter = 0.25 * math.pi
    right = jnp.abs(psi) <= quarter
    top = (psi > quarter) & (psi <= 3.0 * quarter)
    bottom = (psi < -quarter) & (psi >= -3.0 * quarter)
    # Left wedge: psi near +-pi; fold it to (-pi/4, pi/4] with rho -> -rho.
    left_phi = jnp.where(psi > 0, psi - math.pi, psi + math.pi)
    a = jnp.where(
        right,
        rho,
        jnp.where(
            top,
            rho * (0.5 * math.pi - psi) / quarter,
            jnp.where(bottom, -rho * (0.5 * math.pi - (psi + math.pi)) / quarter, -rho),
        ),
    )
    b = jnp.where(
        right,
        rho * psi / quarter,
        jnp.where(top, rho, jnp.where(bottom, -rho, -rho * left_phi / quarter)),
    )
    return jnp.stack([0.5 * (a + 1.0), 0.5 * (b + 1.0)], axis=-1)


@jax.jit
def invert_ggx_ndf(
    h_local: Float[ArrayLike, "*#batch 3"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 2"]:
    r"""The ``u`` that :func:`sample_ggx_ndf_anisotropic` maps to ``h_local``.

    .. math:: t = \frac{(h_x/\alpha_x)^2 + (h_y/\alpha_y)^2}{h_z^2}, \quad
       u_0 = \frac{t}{1 + t}, \quad u_1 = \frac{1}{2\pi}\operatorname{atan2}
       \!\left(\frac{h_y}{\alpha_y}, \frac{h_x}{\alpha_x}\right)

    (the inverse of the stretched-slope cdf ``|s|^2 = u0 / (1 - u0)``, written
    without the division by ``1 - u0``). For the isotropic sampler pass
    ``alpha_x = alpha_y = alpha``.

    Args:
        h_local: Unit half vector in the upper local hemisphere.
        alpha_x: GGX roughness along ``x``, > 0.
        alpha_y: GGX roughness along ``y``, > 0.

    Returns:
        ``u`` in :math:`[0, 1]^2`.

    Examples:
        >>> from jaxpbr.sampling import sample_ggx_ndf
        >>> h = sample_ggx_ndf(jnp.array([0.25, 0.125]), 0.3)
        >>> [round(x, 6) for x in invert_ggx_ndf(h, 0.3, 0.3).tolist()]
        [0.25, 0.125]
    """
    h_local, alpha_x, alpha_y = _broadcast_batch(
        (h_local, 1), (alpha_x, 0), (alpha_y, 0)
    )
    sx = h_local[..., 0] / alpha_x
    sy = h_local[..., 1] / alpha_y
    hz = h_local[..., 2]
    s2 = sx * sx + sy * sy
    # u0 = s2 / (s2 + hz^2): bounded by 1, no division by a vanishing 1 - u0.
    total = s2 + hz * hz
    u0 = _math.safe_div(s2, total)
    return jnp.stack([u0, _azimuth_fraction(sy, sx)], axis=-1)
