r"""Uniform and cosine-weighted samplers of the sphere and hemisphere.

Each warp's solid-angle pdf is derived in a comment above its code.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxpbr import _math
from jaxpbr.sampling._frames import _INV_FOUR_PI, _INV_PI, _INV_TWO_PI, _TWO_PI

# ---------------------------------------------------------------------------
# Sphere and hemisphere samplers.
# ---------------------------------------------------------------------------


def _direction(
    cos_theta: Float[Array, "*batch"],
    sin_theta: Float[Array, "*batch"],
    phi: Float[Array, "*batch"],
) -> Float[Array, "*batch 3"]:
    return jnp.stack(
        [sin_theta * jnp.cos(phi), sin_theta * jnp.sin(phi), cos_theta], axis=-1
    )


@jax.jit
def sample_uniform_sphere(u: Float[ArrayLike, "*batch 2"]) -> Float[Array, "*batch 3"]:
    r"""Map ``u`` to a direction distributed uniformly on the unit sphere.

    .. math::

        \cos\theta = 1 - 2u_0, \quad \phi = 2\pi u_1, \qquad
        p(\omega) = \frac{1}{4\pi}.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.

    Returns:
        Unit direction; :math:`\cos\theta \in (-1, 1]`. Gradients with respect to
        ``u`` are finite (zero in :math:`\sin\theta` at the poles).

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.6.1. Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> sample_uniform_sphere(jnp.array([0.5, 0.0])).tolist()
        [1.0, 0.0, 0.0]
    """
    # Archimedes: the area of a spherical zone is 2 pi times its height, so
    # d omega = d(cos theta) d phi. With cos theta uniform on (-1, 1] (density 1/2)
    # and phi uniform on [0, 2 pi) (density 1 / (2 pi)), p(omega) = 1 / (4 pi).
    u = jnp.asarray(u)
    u0, u1 = u[..., 0], u[..., 1]
    cos_theta = 1.0 - 2.0 * u0
    # 1 - cos^2 = 4 u0 (1 - u0) without the cancellation of 1 - cos^2 near poles.
    sin_theta = 2.0 * _math.safe_sqrt(u0 * (1.0 - u0))
    return _direction(cos_theta, sin_theta, _TWO_PI * u1)


@jax.jit
def pdf_uniform_sphere(cos_theta: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :func:`sample_uniform_sphere`, :math:`1 / (4\pi)`.

    Args:
        cos_theta: Cosine of the direction with the ``z`` axis (only its shape and
            dtype matter).

    Returns:
        :math:`1/(4\pi)\ \mathrm{sr}^{-1}`, broadcast to ``cos_theta``. Zero
        gradient.

    Examples:
        >>> round(float(pdf_uniform_sphere(0.3)), 6)
        0.079577
    """
    cos_theta = jnp.asarray(cos_theta)
    return jnp.full_like(cos_theta, _INV_FOUR_PI)


@jax.jit
def sample_uniform_hemisphere(
    u: Float[ArrayLike, "*batch 2"],
) -> Float[Array, "*batch 3"]:
    r"""Map ``u`` to a direction distributed uniformly on the upper hemisphere.

    .. math::

        \cos\theta = 1 - u_0, \quad \phi = 2\pi u_1, \qquad
        p(\omega) = \frac{1}{2\pi}, \quad \cos\theta > 0.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.

    Returns:
        Unit direction in the local frame with :math:`\cos\theta \in (0, 1]`
        (never exactly on the horizon for :math:`u_0 < 1`). Gradients with respect
        to ``u`` are finite.

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.6.1. Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> sample_uniform_hemisphere(jnp.array([0.0, 0.25])).tolist()
        [0.0, 0.0, 1.0]
    """
    # As for the sphere, d omega = d(cos theta) d phi; cos theta uniform on (0, 1]
    # (density 1) and phi uniform (density 1 / (2 pi)) give p(omega) = 1 / (2 pi).
    # Using 1 - u0 rather than u0 keeps samples off the horizon, where the pdf of
    # other strategies (cosine, GGX) vanishes.
    u = jnp.asarray(u)
    u0, u1 = u[..., 0], u[..., 1]
    cos_theta = 1.0 - u0
    # 1 - (1 - u0)^2 = u0 (2 - u0), free of cancellation near the pole.
    sin_theta = _math.safe_sqrt(u0 * (2.0 - u0))
    return _direction(cos_theta, sin_theta, _TWO_PI * u1)


@jax.jit
def pdf_uniform_hemisphere(
    cos_theta: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :func:`sample_uniform_hemisphere`.

    .. math:: p(\omega) = \frac{1}{2\pi} [\cos\theta > 0].

    Args:
        cos_theta: Cosine of the direction with the normal.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 on and below the horizon. Zero
        gradient.

    Examples:
        >>> round(float(pdf_uniform_hemisphere(0.3)), 6)
        0.159155
    """
    cos_theta = jnp.asarray(cos_theta)
    return jnp.where(
        cos_theta > 0,
        jnp.full_like(cos_theta, _INV_TWO_PI),
        jnp.zeros_like(cos_theta),
    )


@jax.jit
def sample_cosine_hemisphere(
    u: Float[ArrayLike, "*batch 2"],
) -> Float[Array, "*batch 3"]:
    r"""Map ``u`` to a cosine-distributed direction on the upper hemisphere.

    Malley's method: a uniform point on the unit disk (Shirley and Chiu's
    area-preserving concentric map of the square) lifted to the hemisphere,

    .. math::

        (x, y) = \mathrm{concentric}(u), \quad z = \sqrt{1 - x^2 - y^2},
        \qquad p(\omega) = \frac{\cos\theta}{\pi}.

    The concentric map keeps the stratification of ``u`` (low distortion), which
    the polar map :math:`r = \sqrt{u_0}` does not.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.

    Returns:
        Unit direction in the local frame, :math:`\cos\theta \in [0, 1]`. Points on
        the boundary of the square (:math:`u_0 = 0` or :math:`u_1 = 0`, such as the
        first Hammersley point) land on the horizon, where the pdf is 0; estimators
        dividing by the pdf must guard it (``_math.safe_div``). Gradients with
        respect to ``u`` are finite everywhere; the concentric map is only
        piecewise smooth, so they jump across the diagonals
        :math:`|2u_0 - 1| = |2u_1 - 1|`.

    References:
        Shirley, Chiu. "A Low Distortion Map Between Disk and Square". Journal of
        Graphics Tools 2(3), 1997.
        https://doi.org/10.1080/10867651.1997.10487479

        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., sections
        13.6.2 (concentric disk, Cline's variant) and 13.6.3 (Malley's method).
        Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> sample_cosine_hemisphere(jnp.array([0.5, 0.5])).tolist()
        [0.0, 0.0, 1.0]
    """
    # The concentric map is area preserving, so (x, y) has density 1 / pi on the
    # disk. Projecting the disk orthogonally onto the hemisphere, an area element
    # dA = cos theta d omega, hence p(omega) = p(x, y) dA / d omega
    # = cos theta / pi.
    u = jnp.asarray(u)
    x, y, r = _math.concentric_disk(u)
    # 1 - r^2 as (1 - r)(1 + r): exact for r = 1 and accurate near the horizon.
    z = _math.safe_sqrt((1.0 - r) * (1.0 + r))
    return jnp.stack([x, y, z], axis=-1)


@jax.jit
def pdf_cosine_hemisphere(
    cos_theta: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :func:`sample_cosine_hemisphere`.

    .. math:: p(\omega) = \frac{\max(\cos\theta, 0)}{\pi}.

    Args:
        cos_theta: Cosine of the direction with the normal.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 on and below the horizon.
        Gradient :math:`1/\pi` above the horizon, 0 below.

    Examples:
        >>> round(float(pdf_cosine_hemisphere(0.5)), 6)
        0.159155
    """
    cos_theta = jnp.asarray(cos_theta)
    return jnp.maximum(cos_theta, 0.0) * _INV_PI
