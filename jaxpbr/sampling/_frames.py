r"""The local shading frame and mirror reflection.

The frame has the normal along ``+z`` (:func:`orthonormal_basis`,
:func:`world_to_local`, :func:`local_to_world`); :func:`reflect_pdf` is the
Jacobian that turns a half-vector pdf into a light-direction pdf.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxpbr import _math

_TWO_PI = 2.0 * math.pi
_INV_PI = 1.0 / math.pi
_INV_TWO_PI = 1.0 / (2.0 * math.pi)
_INV_FOUR_PI = 1.0 / (4.0 * math.pi)


def _broadcast_batch(*args: tuple[ArrayLike, int]) -> list[Array]:
    """Broadcast ``(array, core_ndim)`` pairs to one common batch shape.

    Explicit broadcasting keeps every elementwise operation between arrays of equal
    rank, so the package's functions also run under
    ``jax_numpy_rank_promotion="raise"`` (as the test-suite configures) when, say,
    one view direction of shape ``(3,)`` meets uniform numbers of shape ``(n, 2)``.
    """
    arrays = [(jnp.asarray(x), core) for x, core in args]
    batch = jnp.broadcast_shapes(*(x.shape[: x.ndim - core] for x, core in arrays))
    return [jnp.broadcast_to(x, batch + x.shape[x.ndim - core :]) for x, core in arrays]


# ---------------------------------------------------------------------------
# Frames and reflection.
# ---------------------------------------------------------------------------


@jax.jit
def orthonormal_basis(
    n: Float[ArrayLike, "*batch 3"],
) -> tuple[Float[Array, "*batch 3"], Float[Array, "*batch 3"]]:
    r"""Tangent and bitangent ``(t, b)`` completing a unit normal to a frame.

    For :math:`s = \operatorname{sign}(n_z)` (with :math:`s = 1` at
    :math:`n_z = \pm 0`), :math:`a = -1/(s + n_z)` and :math:`c = n_x n_y a`:

    .. math::

        t = (1 + s n_x^2 a,\ s c,\ -s n_x), \qquad b = (c,\ s + n_y^2 a,\ -n_y),

    so that :math:`(t, b, n)` is right-handed orthonormal (:math:`t \times b = n`).
    Branchless and exact for unit ``n``; the frame is continuous except across
    :math:`n_z = 0`.

    Args:
        n: Unit normal.

    Returns:
        ``(t, b)``, unit vectors orthogonal to ``n`` and to each other. Gradients
        flow to ``n`` everywhere except at :math:`n_z = 0` (the sign switch).

    References:
        Duff, Burgess, Christensen, Hery, Kensler, Liani, Villemin. "Building an
        Orthonormal Basis, Revisited". Journal of Computer Graphics Techniques
        6(1), 2017. https://jcgt.org/published/0006/01/01/

    Examples:
        >>> t, b = orthonormal_basis(jnp.array([0.0, 0.0, 1.0]))
        >>> t.tolist(), b.tolist()
        ([1.0, -0.0, -0.0], [-0.0, 1.0, -0.0])
    """
    return _math.orthonormal_basis(n)


@jax.jit
def world_to_local(
    x: Float[ArrayLike, "*#batch 3"], n: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch 3"]:
    r"""Coordinates of a world vector in the local frame :math:`(t, b, n)`.

    .. math:: x_\mathrm{local} = (x \cdot t,\ x \cdot b,\ x \cdot n),

    with :math:`(t, b)` from :func:`orthonormal_basis`.

    Args:
        x: World-space vector.
        n: Unit normal defining the frame.

    Returns:
        Local coordinates; ``x_local[..., 2]`` is :math:`n \cdot x`. Differentiable
        in ``x`` and ``n`` (see :func:`orthonormal_basis`).

    References:
        Duff et al. 2017, see :func:`orthonormal_basis`.

    Examples:
        >>> world_to_local(jnp.array([0.0, 0.0, -1.0]), jnp.array([0.0, 0.0, -1.0]))[2]
        Array(1., dtype=float32)
    """
    x, n = _broadcast_batch((x, 1), (n, 1))
    t, b = _math.orthonormal_basis(n)
    return _math.to_local(x, t, b, n)


@jax.jit
def local_to_world(
    x_local: Float[ArrayLike, "*#batch 3"], n: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch 3"]:
    r"""World vector whose coordinates in the frame :math:`(t, b, n)` are given.

    .. math:: x = x_0\, t + x_1\, b + x_2\, n,

    the inverse of :func:`world_to_local` for unit ``n``.

    Args:
        x_local: Local coordinates, for example a sampled direction.
        n: Unit normal defining the frame.

    Returns:
        World-space vector. Differentiable in ``x_local`` and ``n``.

    References:
        Duff et al. 2017, see :func:`orthonormal_basis`.

    Examples:
        >>> n = jnp.array([0.6, 0.0, 0.8])
        >>> local_to_world(jnp.array([0.0, 0.0, 1.0]), n).tolist()
        [0.6000000238418579, 0.0, 0.800000011920929]
    """
    x_local, n = _broadcast_batch((x_local, 1), (n, 1))
    t, b = _math.orthonormal_basis(n)
    return _math.from_local(x_local, t, b, n)


@jax.jit
def reflect(
    v: Float[ArrayLike, "*#batch 3"], h: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch 3"]:
    r"""Mirror ``v`` about the unit vector ``h``.

    .. math:: l = 2 (v \cdot h)\, h - v.

    Args:
        v: Direction to reflect (pointing away from the surface).
        h: Unit mirror normal (for example a sampled half vector).

    Returns:
        The reflected direction, unit if ``v`` is; :math:`h` is then the half vector
        of ``v`` and ``l``. Linear in ``v``, differentiable in both arguments.

    Examples:
        >>> reflect(jnp.array([0.6, 0.0, 0.8]), jnp.array([0.0, 0.0, 1.0])).tolist()
        [-0.6000000238418579, 0.0, 0.800000011920929]
    """
    v, h = _broadcast_batch((v, 1), (h, 1))
    return 2.0 * _math.dot(v, h)[..., None] * h - v


@jax.jit
def reflect_pdf(
    pdf_h: Float[ArrayLike, "*#batch"], v_dot_h: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :math:`l = \operatorname{reflect}(v, h)` from that of ``h``.

    .. math::

        p(l) = p(h) \left| \frac{\partial \omega_h}{\partial \omega_l} \right|
             = \frac{p(h)}{4\, (v \cdot h)}, \qquad v \cdot h > 0,

    and 0 where :math:`v \cdot h \le 0` (``h`` faces away from ``v``; no valid
    reflection).

    Args:
        pdf_h: Solid-angle pdf of the half vector, :math:`\mathrm{sr}^{-1}`.
        v_dot_h: Cosine between the view direction and the half vector.

    Returns:
        Solid-angle pdf of the reflected direction, :math:`\mathrm{sr}^{-1}`.
        Gradients are finite everywhere and zero where :math:`v \cdot h \le 0`.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces", equation 14. Eurographics Symposium on Rendering 2007.
        https://doi.org/10.2312/EGWR/EGSR07/195-206

    Examples:
        >>> float(reflect_pdf(1.0, 0.5))
        0.5
    """
    pdf_h, v_dot_h = _broadcast_batch((pdf_h, 0), (v_dot_h, 0))
    positive = v_dot_h > 0
    den = jnp.where(positive, 4.0 * v_dot_h, jnp.zeros_like(v_dot_h))
    return _math.safe_div(pdf_h, den)
