"""A G-buffer of vertex attributes: :func:`build_gbuffer` and its :class:`GBuffer`.

:func:`build_gbuffer` runs :func:`~jaxpbr.raster.interpolate` on each attribute of
a mesh over a visibility buffer and packs the results into named fields (no packed
channels). It holds geometry only: :func:`jaxpbr.render.build_scene_gbuffer` nests
one in a :class:`jaxpbr.render.SceneGBuffer` beside the material of a glTF scene;
shading is left to the caller.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxpbr import _math
from jaxpbr._math import register_pytree
from jaxpbr.raster.interpolation import interpolate
from jaxpbr.raster.rasterizer import Visibility

__all__ = ["GBuffer", "build_gbuffer"]


@register_pytree
@dataclasses.dataclass(frozen=True)
class GBuffer:
    """Per-pixel surface attributes of the visible triangles.

    Background pixels have ``mask`` false and zeros in every other field. Fields
    whose vertex attribute was not given are ``None`` (and cost nothing under
    ``jit``).

    Attributes:
        mask: Whether a triangle covers the pixel (``triangle_id >= 0``).
        triangle_id: Index of the visible triangle, -1 for background.
        depth: Window depth in ``[0, 1]``.
        position: Interpolated vertex positions (in the space they were given,
            e.g. world space).
        normal: Interpolated vertex normals, renormalised to unit length (the
            interpolated vector is shorter than 1 inside a triangle); ``None``
            without vertex normals.
        uv: Interpolated texture coordinates; ``None`` without them.
        uv_dx: Derivative of ``uv`` along +x (per pixel), for mip selection.
        uv_dy: Derivative of ``uv`` along +y (per pixel, one row down).
        color: Interpolated vertex colours; ``None`` without them.
    """

    mask: Bool[Array, "*batch height width"]
    triangle_id: Int[Array, "*batch height width"]
    depth: Float[Array, "*batch height width"]
    position: Float[Array, "*batch height width 3"]
    normal: Float[Array, "*batch height width 3"] | None = None
    uv: Float[Array, "*batch height width 2"] | None = None
    uv_dx: Float[Array, "*batch height width 2"] | None = None
    uv_dy: Float[Array, "*batch height width 2"] | None = None
    color: Float[Array, "*batch height width channels"] | None = None


def build_gbuffer(
    visibility: Visibility,
    triangles: Int[ArrayLike, "num_triangles 3"],
    positions: Float[ArrayLike, "*#batch num_vertices 3"],
    *,
    normals: Float[ArrayLike, "*#batch num_vertices 3"] | None = None,
    uvs: Float[ArrayLike, "*#batch num_vertices 2"] | None = None,
    colors: Float[ArrayLike, "*#batch num_vertices channels"] | None = None,
) -> GBuffer:
    r"""G-buffer of a mesh's vertex attributes over its visibility buffer.

    Each field is :func:`~jaxpbr.raster.interpolate` of the matching vertex
    attribute; the normal is then renormalised,
    :math:`\hat n = \sum_k b_k n_k / \lVert \sum_k b_k n_k \rVert` (Phong
    interpolation of normals), with a zero vector (and zero gradient) where the
    sum vanishes.

    Gradient contract: that of :func:`~jaxpbr.raster.interpolate` for every
    field; ``mask``, ``triangle_id`` and ``depth`` come from the visibility
    buffer unchanged.

    Args:
        visibility: Output of :func:`~jaxpbr.raster.rasterize` for ``triangles``.
        triangles: The mesh's triangles, int32.
        positions: Vertex positions (world space for shading).
        normals: Vertex normals (need not be unit length), or ``None``.
        uvs: Vertex texture coordinates, or ``None``.
        colors: Vertex colours (linear Rec.709 RGB, or any channels), or
            ``None``.

    Returns:
        The G-buffer.

    References:
        Phong. "Illumination for computer generated pictures". Communications of
        the ACM 18(6), 1975. https://doi.org/10.1145/360825.360839

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster import build_gbuffer, rasterize
        >>> clip = jnp.array([[-1.0, -1.0, 0.0, 1.0], [1.0, -1.0, 0.0, 1.0],
        ...                   [-1.0, 1.0, 0.0, 1.0]])
        >>> tris = jnp.array([[0, 1, 2]], jnp.int32)
        >>> vis = rasterize(clip, tris, resolution=(4, 4))
        >>> g = build_gbuffer(vis, tris, clip[:, :3],
        ...                   normals=jnp.array([[0.0, 0.0, 2.0]] * 3))
        >>> g.mask[3].tolist(), g.normal[3, 0].tolist(), g.position[3, 0].tolist()
        ([True, True, True, False], [0.0, 0.0, 1.0], [-0.75, -0.75, 0.0])
    """
    tris = jnp.asarray(triangles)
    positions_px = interpolate(positions, visibility, tris)
    normal = None
    if normals is not None:
        normal = _math.safe_normalize(interpolate(normals, visibility, tris).values)
    uv = uv_dx = uv_dy = None
    if uvs is not None:
        uv_px = interpolate(uvs, visibility, tris)
        uv, uv_dx, uv_dy = uv_px.values, uv_px.dx, uv_px.dy
    color = None
    if colors is not None:
        color = interpolate(colors, visibility, tris).values
    return GBuffer(
        mask=visibility.triangle_id >= 0,
        triangle_id=visibility.triangle_id,
        depth=visibility.depth,
        position=positions_px.values,
        normal=normal,
        uv=uv,
        uv_dx=uv_dx,
        uv_dy=uv_dy,
        color=color,
    )
