r"""Interpolation of vertex attributes over a visibility buffer (nvdiffrast's).

For a pixel whose visible triangle has vertices :math:`(i_0, i_1, i_2)` and
perspective-correct barycentrics :math:`b`, an attribute :math:`a` given per vertex
interpolates to

.. math::

    a(p) = \sum_{k=0}^{2} b_k\,a_{i_k},\qquad
    \frac{\partial a}{\partial x} = \sum_k \frac{\partial b_k}{\partial x}\,a_{i_k},
    \qquad
    \frac{\partial a}{\partial y} = \sum_k \frac{\partial b_k}{\partial y}\,a_{i_k},

the derivatives being analytic (from :class:`~jaxpbr.raster.Visibility`'s
``barycentrics_dx`` and ``barycentrics_dy``), per pixel to the right and one row
down: what a texture lookup needs to choose its mip level, without finite
differences across triangle edges.

References:
    Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
    High-Performance Differentiable Rendering". ACM Transactions on Graphics
    39(6), 2020, section 4.2 (interpolation). https://doi.org/10.1145/3414685.3417861
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from jaxpbr._math import register_pytree
from jaxpbr.raster.rasterizer import Visibility

__all__ = ["Interpolated", "interpolate"]


@register_pytree
@dataclasses.dataclass(frozen=True)
class Interpolated:
    """Per-pixel attributes and their screen-space derivatives.

    Background pixels are zero in every field.

    Attributes:
        values: The interpolated attributes.
        dx: Their derivative along +x (per pixel, to the right).
        dy: Their derivative along +y (per pixel, one row down).
    """

    values: Float[Array, "*batch height width channels"]
    dx: Float[Array, "*batch height width channels"]
    dy: Float[Array, "*batch height width channels"]


def _gather_corners(
    attributes: Array, triangles: Array, triangle_id: Array
) -> tuple[Array, Array]:
    """Attributes of each pixel's three vertices, (*batch, H, W, 3, C), and mask."""
    covered = triangle_id >= 0
    tid = jnp.where(covered, triangle_id, 0)
    channels = attributes.shape[-1]
    a_batch = attributes.shape[:-2]
    v_batch = triangle_id.shape[:-2]
    if not a_batch:
        table = attributes[triangles].reshape(triangles.shape[0], 3 * channels)
        corners = table[tid]
    else:
        batch = jnp.broadcast_shapes(a_batch, v_batch)
        a = jnp.broadcast_to(attributes, (*batch, *attributes.shape[-2:]))
        t = jnp.broadcast_to(tid, (*batch, *tid.shape[-2:]))
        a = a.reshape(-1, *a.shape[-2:])
        t = t.reshape(-1, *t.shape[-2:])

        def one(av: Array, tv: Array) -> Array:
            table = av[triangles].reshape(triangles.shape[0], 3 * channels)
            return table[tv]

        corners = jax.vmap(one)(a, t).reshape(*batch, *tid.shape[-2:], 3 * channels)
    corners = corners.reshape(*corners.shape[:-1], 3, channels)
    return corners, covered


def interpolate(
    attributes: Float[ArrayLike, "*#batch num_vertices channels"],
    visibility: Visibility,
    triangles: Int[ArrayLike, "num_triangles 3"],
) -> Interpolated:
    r"""Perspective-correct vertex attributes at every pixel, with derivatives.

    :math:`a(p) = \sum_k b_k\,a_{i_k}` with the barycentrics :math:`b` of
    :func:`jaxpbr.raster.rasterize`, and the same sum over their derivatives for
    :math:`\partial a / \partial x` and :math:`\partial a / \partial y` (see the
    module docstring). The attributes broadcast against the visibility buffer's
    batch axes (one set for all views, or one per view).

    Gradient contract (as nvdiffrast's): differentiable with respect to
    ``attributes`` and to ``visibility.barycentrics`` (``values``) and
    ``visibility.barycentrics_dx`` / ``_dy`` (``dx`` / ``dy``), hence through
    :func:`~jaxpbr.raster.rasterize` to the clip positions; ``triangle_id`` is
    discrete (no gradient). Background pixels are zero with zero gradient.

    Args:
        attributes: One value per vertex (positions, normals, texture
            coordinates, colours, ...), any number of channels.
        visibility: The visibility buffer of the same triangles.
        triangles: The triangles given to :func:`~jaxpbr.raster.rasterize`, int32.

    Returns:
        The interpolated attributes and their screen-space derivatives.

    References:
        Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
        High-Performance Differentiable Rendering". ACM Transactions on Graphics
        39(6), 2020. https://doi.org/10.1145/3414685.3417861

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster import interpolate, rasterize
        >>> clip = jnp.array([[-1.0, -1.0, 0.0, 1.0], [1.0, -1.0, 0.0, 1.0],
        ...                   [-1.0, 1.0, 0.0, 1.0]])
        >>> tris = jnp.array([[0, 1, 2]], jnp.int32)
        >>> vis = rasterize(clip, tris, resolution=(4, 4))
        >>> # The attribute u = (x_ndc + 1) / 2 grows by 1/4 per pixel.
        >>> out = interpolate(jnp.array([[0.0], [1.0], [0.0]]), vis, tris)
        >>> out.values[3, :3, 0].tolist()
        [0.125, 0.375, 0.625]
        >>> float(out.dx[3, 0, 0]), float(out.dy[3, 0, 0])
        (0.25, 0.0)
    """
    a = jnp.asarray(attributes)
    tris = jnp.asarray(triangles)
    corners, covered = _gather_corners(a, tris, visibility.triangle_id)
    mask = covered[..., None]

    def weigh(b: Array) -> Array:
        out = (
            b[..., 0:1] * corners[..., 0, :]
            + b[..., 1:2] * corners[..., 1, :]
            + b[..., 2:3] * corners[..., 2, :]
        )
        return jnp.where(mask, out, jnp.zeros_like(out))

    return Interpolated(
        values=weigh(visibility.barycentrics),
        dx=weigh(visibility.barycentrics_dx),
        dy=weigh(visibility.barycentrics_dy),
    )
