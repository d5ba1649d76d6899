"""A G-buffer of vertex attributes: :func:`build_gbuffer` and its :class:`GBuffer`.

:func:`build_gbuffer` runs :func:`~jaxpbr.raster.interpolate` on each attribute of
a mesh over a visibility buffer and packs the results into named fields (no packed
channels). :func:`jaxpbr.render.build_scene_gbuffer` fills the material fields
from a glTF scene; shading is left to the caller.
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
        material_id: Material row (:class:`jaxpbr.gltf.SceneMaterials`) of the
            visible triangle, -1 for background (scene G-buffers only, like
            every field below; ``None`` otherwise).
        front_facing: Whether the visible triangle is counter-clockwise on
            screen (its front face is seen).
        geometric_normal: Unit normal of the visible triangle's plane, flipped
            on back faces of double-sided materials.
        tangent: Interpolated tangent and handedness ``(t, w)`` (not
            renormalised), flipped with the normal.
        shading_normal: The normal-mapped unit normal (the interpolated
            ``normal`` where the material has no normal texture).
        base_color: Linear base colour: factor x texture x vertex colour.
        alpha: Base-colour alpha (1 for ``OPAQUE`` materials).
        alpha_mask: ``mask`` and the alpha test: false where a ``MASK``
            material's alpha is below its ``alphaCutoff`` (such pixels are
            discarded, not replaced by what lies behind them).
        metallic: Metalness (factor x blue channel of the texture).
        perceptual_roughness: Perceptual roughness (factor x green channel).
        occlusion: Ambient occlusion, ``1 + strength (texel_r - 1)``.
        emissive: Linear emitted radiance: factor x strength x texture.
        ior: KHR_materials_ior index of refraction; like every field below it
            is set only when the scene uses its extension (else ``None``), and
            holds the extension's default on materials without it. Pixels of
            KHR_materials_pbrSpecularGlossiness materials hold ``inf`` here
            (f0 = 1, scaled by ``specular_color``: the exact conversion of
            :meth:`jaxpbr.brdf.SpecularGlossinessMaterial.to_metallic_roughness`).
        specular_factor: KHR_materials_specular ``specular`` (factor x alpha of
            its texture).
        specular_color: KHR_materials_specular colour (factor x texture), or the
            specular colour of a specular-glossiness material.
        clearcoat: KHR_materials_clearcoat factor x red channel.
        clearcoat_roughness: Clearcoat perceptual roughness (factor x green).
        sheen_color: KHR_materials_sheen colour (factor x texture).
        sheen_roughness: Sheen perceptual roughness (factor x alpha channel).
        anisotropy_strength: KHR_materials_anisotropy strength (factor x blue
            channel; the direction texture (red, green) is not sampled).
        anisotropy_rotation: ``anisotropyRotation``, radians.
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
    material_id: Int[Array, "*batch height width"] | None = None
    front_facing: Bool[Array, "*batch height width"] | None = None
    geometric_normal: Float[Array, "*batch height width 3"] | None = None
    tangent: Float[Array, "*batch height width 4"] | None = None
    shading_normal: Float[Array, "*batch height width 3"] | None = None
    base_color: Float[Array, "*batch height width 3"] | None = None
    alpha: Float[Array, "*batch height width"] | None = None
    alpha_mask: Bool[Array, "*batch height width"] | None = None
    metallic: Float[Array, "*batch height width"] | None = None
    perceptual_roughness: Float[Array, "*batch height width"] | None = None
    occlusion: Float[Array, "*batch height width"] | None = None
    emissive: Float[Array, "*batch height width 3"] | None = None
    ior: Float[Array, "*batch height width"] | None = None
    specular_factor: Float[Array, "*batch height width"] | None = None
    specular_color: Float[Array, "*batch height width 3"] | None = None
    clearcoat: Float[Array, "*batch height width"] | None = None
    clearcoat_roughness: Float[Array, "*batch height width"] | None = None
    sheen_color: Float[Array, "*batch height width 3"] | None = None
    sheen_roughness: Float[Array, "*batch height width"] | None = None
    anisotropy_strength: Float[Array, "*batch height width"] | None = None
    anisotropy_rotation: Float[Array, "*batch height width"] | None = None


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
