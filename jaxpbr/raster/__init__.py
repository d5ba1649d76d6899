r"""Rasterisation primitives: cameras, clipping, visibility buffer, interpolation.

After nvdiffrast (Laine et al. 2020): a few orthogonal primitives, each taking the
previous one's outputs explicitly. :func:`rasterize` turns clip-space triangles
into a :class:`Visibility` buffer; :func:`interpolate` turns vertex attributes and
a visibility buffer into per-pixel attributes with screen-space derivatives;
:func:`build_gbuffer` does that for positions, normals, texture coordinates and colours;
:mod:`jaxpbr.raster.texture` samples textures (mip chains, filtering, normal maps);
:func:`antialias` blends silhouettes. Cameras (:func:`look_at`, :func:`perspective`,
:func:`orthographic`) and poses (:func:`rigid_transform`, :func:`axis_angle_matrix`)
only build matrices. Lights, materials, shading and assets stay outside: this package
imports none of them (:mod:`jaxpbr.render` builds a renderer on it).

**Conventions, stated once.**

- Clip space is OpenGL's: :math:`(x, y, z, w)` with the view volume
  :math:`-w \le x, y, z \le w`, normalised device coordinates (NDC)
  :math:`(x, y, z) / w`; the near plane is :math:`z = -w`. Triangles that are
  counter-clockwise in NDC are front facing (``glFrontFace(GL_CCW)``).
- Window coordinates: NDC :math:`x = -1` is the left edge of the image and
  :math:`y = +1` the top edge; ``x`` grows to the right and ``y`` downwards, so
  **row 0 is the top of the image** (as in every image file; OpenGL's window origin
  is bottom-left, so its images are flipped relative to these). Pixel
  ``[row, column]`` covers :math:`[\text{column}, \text{column} + 1) \times
  [\text{row}, \text{row} + 1)` and its **centre is at half-integers**
  :math:`(\text{column} + \tfrac12, \text{row} + \tfrac12)`, where coverage is
  sampled. Window depth is :math:`z_\text{ndc} / 2 + 1/2 \in [0, 1]`
  (``glDepthRange(0, 1)``); smaller is nearer.
- Images and buffers are ``(*batch, height, width, channels)``; resolutions are
  ``(height, width)``; triangles are ``(T, 3)`` int32 vertex indices shared by all
  views of a batch.
- Screen-space derivatives ``*_dx`` and ``*_dy`` are per pixel, along +x (to the
  right) and +y (down one row).

References:
    Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
    High-Performance Differentiable Rendering". ACM Transactions on Graphics 39(6),
    2020. https://doi.org/10.1145/3414685.3417861

    Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6 Core
    Profile)", Khronos, 2019, sections 13.6-13.8 (transformations, clipping) and
    14.6 (polygon rasterisation).
    https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf
"""

from jaxpbr.raster import texture as texture
from jaxpbr.raster.antialias import antialias as antialias
from jaxpbr.raster.antialias import antialias_topology as antialias_topology
from jaxpbr.raster.camera import axis_angle_matrix as axis_angle_matrix
from jaxpbr.raster.camera import look_at as look_at
from jaxpbr.raster.camera import orthographic as orthographic
from jaxpbr.raster.camera import perspective as perspective
from jaxpbr.raster.camera import rigid_transform as rigid_transform
from jaxpbr.raster.camera import transform_points as transform_points
from jaxpbr.raster.clip import ClippedTriangles as ClippedTriangles
from jaxpbr.raster.clip import clip_near_plane as clip_near_plane
from jaxpbr.raster.clip import clip_near_plane_indexed as clip_near_plane_indexed
from jaxpbr.raster.gbuffer import GBuffer as GBuffer
from jaxpbr.raster.gbuffer import build_gbuffer as build_gbuffer
from jaxpbr.raster.interpolation import Interpolated as Interpolated
from jaxpbr.raster.interpolation import interpolate as interpolate
from jaxpbr.raster.meshes import icosphere as icosphere
from jaxpbr.raster.rasterizer import Visibility as Visibility
from jaxpbr.raster.rasterizer import rasterize as rasterize

__all__ = [
    "ClippedTriangles",
    "GBuffer",
    "Interpolated",
    "Visibility",
    "antialias",
    "antialias_topology",
    "axis_angle_matrix",
    "build_gbuffer",
    "clip_near_plane",
    "clip_near_plane_indexed",
    "icosphere",
    "interpolate",
    "look_at",
    "orthographic",
    "perspective",
    "rasterize",
    "rigid_transform",
    "texture",
    "transform_points",
]
