r"""The bundled demo scene: generates ``jaxpbr/data/demo_scene.glb`` (glTF 2.0).

A rendering researcher's standard test scene, made here rather than taken from a
third party so that its licence is the project's (CC0, ``jaxpbr/data/PROVENANCE.md``)::

    python -m jaxpbr._demo_scene --output jaxpbr/data/demo_scene.glb [--subdivisions N]

**Content.** A textured ground plane and three rows of five spheres resting on it,
one small emissive sphere, a sun, a spot light and a camera:

- Ground: an 8 m square at :math:`y = 0`, tiled (0.5 m tiles) by three
  procedural 128 x 128 PNG textures repeated 4 x 4 times: an sRGB checker base
  colour, a tangent-space normal map of bevelled tiles with grout lines, and an
  occlusion-roughness-metallic texture (glTF's packing: R occlusion, G perceptual
  roughness, B metallic) that makes the grout rough and occluded. No ``TANGENT``
  is stored: :func:`jaxpbr.gltf.load_gltf` (and any glTF viewer) generates it,
  MikkTSpace-style, from the UVs; here it is exactly :math:`(1, 0, 0, 1)`.
- Spheres (:data:`SPHERES`), all one icosphere (:func:`jaxpbr.raster.icosphere`,
  smooth normals) instanced by scaled and translated nodes: at the back, metal
  (aluminium) at perceptual roughness 0.05, 0.25, 0.5, 0.75 and 1; in the
  middle, a grey dielectric at the same roughness values; in front, gold, copper,
  a red plastic, a blue paint under a KHR_materials_clearcoat coat (factor 1,
  roughness 0.05) and a KHR_materials_sheen velvet. A small sphere in front has
  an emissive material (KHR_materials_emissive_strength).
- KHR_lights_punctual: a directional sun (:data:`SUN_ILLUMINANCE` lux) from
  40 degrees above the horizon, behind and to the right, so that shadows fall
  towards the camera; a spot light (:data:`SPOT_INTENSITY` candela) from the
  front right onto the front row.
- A perspective camera (16:9) looking down at the spheres from 4 m up and
  7.4 m in front, about 28 degrees below the horizontal.

**Conventions.** glTF's: metres, right-handed, +Y up, cameras and lights look
down their node's local -Z; colours are linear Rec.709 (factors) or sRGB
(the base-colour texture).

The output is deterministic: the same file for the same ``subdivisions`` (the
PNG encoder's bytes depend on the installed Pillow version; the decoded pixels do
not).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from jaxtyping import Float, Int, UInt8

from jaxpbr.raster.meshes import icosphere

__all__ = [
    "DEFAULT_SUBDIVISIONS",
    "GROUND",
    "SPHERES",
    "SPOT_INTENSITY",
    "SUN_ILLUMINANCE",
    "DemoSphere",
    "build_demo_scene",
    "ground_textures",
    "main",
    "triangle_count",
]

# --------------------------------------------------------------------------------------
# Geometry

#: Icosphere subdivisions of the shipped file: 1280 triangles per sphere, whose
#: silhouettes stay smooth at 1080p, and a file well under 300 KB.
DEFAULT_SUBDIVISIONS = 3

# The icosphere has a vertex at exactly (0, -1, 0), so that a sphere touches the
# ground at one vertex, only from one subdivision on (the icosahedron has none).
_MIN_SUBDIVISIONS = 1

# Side of the ground square, metres, centred on the origin.
_GROUND_SIZE = 8.0
# Times the ground textures repeat along each side (wrap mode REPEAT): 4 x 4 tiles
# per texture and 4 repeats make 16 tiles of 0.5 m along each side.
_GROUND_UV_REPEATS = 4.0

# Sphere radius, metres, and spacing of the grid's columns and rows (centre to
# centre): a 0.2 m gap between neighbours in a row, 0.6 m between rows so that,
# seen from the camera, the front rows hide little of the rows behind.
_SPHERE_RADIUS = 0.4
_COLUMN_SPACING = 1.0
_ROW_SPACING = 1.4
# Radius of the small emissive sphere, and its position in front of the gap
# between the third and fourth spheres of the front row.
_LAMP_RADIUS = 0.15
_LAMP_X = 0.5
_LAMP_Z = 2.2

# Perceptual roughness of the metal (back) and dielectric (middle) rows: the
# endpoints of the range (0.05 rather than 0, a mirror, which no real surface is)
# and three even steps between.
_ROUGHNESS_SWEEP = (0.05, 0.25, 0.5, 0.75, 1.0)

# --------------------------------------------------------------------------------------
# Materials (linear Rec.709 factors)

# F0 of metals, linear, from Akenine-Moller, Haines and Hoffman, "Real-Time
# Rendering", 3rd edition, 2008, table 7.3 (the base colour of a metal is its F0).
_ALUMINIUM = (0.91, 0.92, 0.92)
_GOLD = (1.00, 0.71, 0.29)
_COPPER = (0.95, 0.64, 0.54)
# Perceptual roughness of the gold and copper spheres: polished, but not mirrors.
_GOLD_ROUGHNESS = 0.3
_COPPER_ROUGHNESS = 0.4
# A mid grey dielectric (linear 0.5 is sRGB 188), the roughness sweep's albedo.
_GREY = (0.5, 0.5, 0.5)
# Saturated diffuse albedos of the plastic, the clearcoat's paint and the velvet,
# kept below 0.8 so that no channel is brighter than real paints and dyes.
_RED_PLASTIC = (0.6, 0.04, 0.03)
_PLASTIC_ROUGHNESS = 0.4
_BLUE_PAINT = (0.02, 0.08, 0.4)
_PAINT_ROUGHNESS = 0.5
# The coat: the brief's factor 1 and perceptual roughness 0.05 (a lacquer).
_CLEARCOAT = 1.0
_CLEARCOAT_ROUGHNESS = 0.05
# Velvet: a dark plum base under a pink sheen (the KHR_materials_sheen sample's
# kind of fabric), rough base and mid sheen roughness.
_VELVET = (0.15, 0.01, 0.05)
_VELVET_ROUGHNESS = 0.9
_SHEEN_COLOR = (1.0, 0.45, 0.7)
_SHEEN_ROUGHNESS = 0.4
# The lamp: a warm orange emission. Its strength makes the emitted radiance
# (15 x 1 in red) about five times that of a white diffuse surface under the sun
# at normal incidence (10 lux / pi = 3.2), so it reads as a light source after
# exposure and tone mapping; KHR_materials_emissive_strength carries the factor
# above 1, which core glTF's emissiveFactor cannot.
_LAMP_BASE = (0.8, 0.8, 0.8)
_LAMP_EMISSIVE = (1.0, 0.45, 0.1)
_LAMP_STRENGTH = 15.0
_LAMP_ROUGHNESS = 0.5

# --------------------------------------------------------------------------------------
# Lights and camera

#: Illuminance of the sun at normal incidence, lux. The bundled environment
#: (``venice_sunset_256x128.exr``) gives a horizontal surface an irradiance of
#: 2.2 (its cosine-weighted integral over the upper hemisphere, in luminance);
#: this sun at 40 degrees elevation adds 10 sin 40 = 6.4, so under IBL a shadow
#: is about a quarter as bright as the lit ground next to it (2.2 / 8.6): clearly
#: visible after a log-like tone curve such as AgX, and not black. (With 3 lux,
#: half as bright, the shadows all but vanished under AgX.)
SUN_ILLUMINANCE = 10.0
# Sun elevation above the horizon and azimuth (from +x towards +z, the
# convention of jaxpbr.envmap), radians. The environment's own sun is at azimuth
# +36 degrees, at the horizon; this one is on the same side (+x) but mirrored
# behind the scene, and higher, so that shadows fall obliquely towards the camera
# (left and forward) instead of behind the spheres.
_SUN_ELEVATION = math.radians(40.0)
_SUN_AZIMUTH = math.radians(-36.0)
# A slightly warm white (afternoon sun), linear.
_SUN_COLOR = (1.0, 0.95, 0.88)

#: Luminous intensity of the spot light on its axis, candela: 40 cd at the 3.9 m
#: from the light to its target gives 2.7 lux across the beam, about the sun's,
#: so its pool of light roughly doubles the illumination where it falls.
SPOT_INTENSITY = 40.0
# Spot position and the point its axis aims at (the ground in front of the
# front row's clearcoat and sheen spheres), metres.
_SPOT_POSITION = (2.0, 3.0, 3.0)
_SPOT_TARGET = (1.0, 0.0, 0.8)
# Cone angles from the axis, radians: full intensity within 0.3 (17 degrees),
# zero beyond 0.45 (26 degrees); the cone meets the ground in a pool about 4.5 m
# across, over the right half of the grid.
_SPOT_INNER_CONE = 0.3
_SPOT_OUTER_CONE = 0.45
# Range, metres: past the farthest point of that pool (7 m from the light);
# KHR_lights_punctual's recommended window (1 - (d / range)^4)^2 is 0.96 at the
# target and 0.58 at the far end of the pool.
_SPOT_RANGE = 10.0
# A cool white against the warm sun, so its pool is distinguishable, linear.
_SPOT_COLOR = (0.85, 0.92, 1.0)

# Camera: eye and target (the middle of the sphere grid, a little forward and
# above the ground), metres, high enough that the back rows show above the front
# ones; vertical field of view, radians (29 degrees; the five columns fill about
# 75 % of the 16:9 frame's width); clip planes, metres (the far plane beyond the
# ground's far corners, 13 m away).
_CAMERA_EYE = (0.0, 4.0, 7.4)
_CAMERA_TARGET = (0.0, 0.2, 0.3)
_CAMERA_YFOV = 0.5
_CAMERA_ASPECT = 16.0 / 9.0
_CAMERA_ZNEAR = 0.1
_CAMERA_ZFAR = 50.0

# --------------------------------------------------------------------------------------
# Ground textures

# Texels per side of each ground texture, and tiles per side of the texture
# (32 texels per 0.5 m tile: 64 texels per metre).
_TEXTURE_SIZE = 128
_TEXTURE_TILES = 4
# Half width of a grout line and width of a tile's bevel, in texels.
_GROUT_HALF_WIDTH = 1.0
_BEVEL_WIDTH = 3.0
# Height of a tile above the grout, in texels: over the 3-texel bevel the mean
# slope is 1.5 / 3 = 0.5 (27 degrees) and the steepest, where the smoothstep's
# derivative peaks at 1.5, is 0.75 (37 degrees): visible, but gentle.
_TILE_HEIGHT = 1.5
# Checker colours, sRGB-encoded (sRGB 0.8 and 0.5 are linear 0.60 and 0.21), and
# the darker grout.
_LIGHT_TILE = (0.8, 0.8, 0.78)
_DARK_TILE = (0.5, 0.5, 0.52)
_GROUT = (0.3, 0.3, 0.3)
# Perceptual roughness of the light and dark tiles (a satin glaze) and of the grout.
_LIGHT_TILE_ROUGHNESS = 0.35
_DARK_TILE_ROUGHNESS = 0.55
_GROUT_ROUGHNESS = 0.9
# Ambient occlusion of the grout (1 on the tiles).
_GROUT_OCCLUSION = 0.6
# 8-bit code values.
_MAX_CODE = 255

# --------------------------------------------------------------------------------------
# glTF constants (glTF 2.0 specification, section 5)

_FLOAT = 5126
_UNSIGNED_SHORT = 5123
_UNSIGNED_INT = 5125
_ARRAY_BUFFER = 34962
_ELEMENT_ARRAY_BUFFER = 34963
_LINEAR_MIPMAP_LINEAR = 9987
_LINEAR = 9729
_REPEAT = 10497
# Buffer views start on 4-byte boundaries, the largest component size used
# (glTF 2.0 section 3.6.2.4: offsets are multiples of the component size).
_ALIGNMENT = 4
# Indices fit uint16 below this many vertices; above, uint32.
_UINT16_VERTICES = 2**16


class DemoSphere(NamedTuple):
    """One sphere of the demo scene.

    Attributes:
        name: Node, mesh and material name.
        centre: Centre, metres (its ``y`` is ``radius``: it rests on the ground).
        radius: Radius, metres.
        material: The glTF material (JSON), named ``name``.
    """

    name: str
    centre: tuple[float, float, float]
    radius: float
    material: dict[str, Any]


def _pbr(
    base_color: Sequence[float], metallic: float, perceptual_roughness: float
) -> dict[str, Any]:
    return {
        "baseColorFactor": [*base_color, 1.0],
        "metallicFactor": metallic,
        "roughnessFactor": perceptual_roughness,
    }


def _spheres() -> tuple[DemoSphere, ...]:
    out = []
    rows: list[list[tuple[str, dict[str, Any]]]] = [
        [
            (f"metal_r{r:.2f}", {"pbrMetallicRoughness": _pbr(_ALUMINIUM, 1.0, r)})
            for r in _ROUGHNESS_SWEEP
        ],
        [
            (f"dielectric_r{r:.2f}", {"pbrMetallicRoughness": _pbr(_GREY, 0.0, r)})
            for r in _ROUGHNESS_SWEEP
        ],
        [
            ("gold", {"pbrMetallicRoughness": _pbr(_GOLD, 1.0, _GOLD_ROUGHNESS)}),
            ("copper", {"pbrMetallicRoughness": _pbr(_COPPER, 1.0, _COPPER_ROUGHNESS)}),
            (
                "red_plastic",
                {"pbrMetallicRoughness": _pbr(_RED_PLASTIC, 0.0, _PLASTIC_ROUGHNESS)},
            ),
            (
                "clearcoat_paint",
                {
                    "pbrMetallicRoughness": _pbr(_BLUE_PAINT, 0.0, _PAINT_ROUGHNESS),
                    "extensions": {
                        "KHR_materials_clearcoat": {
                            "clearcoatFactor": _CLEARCOAT,
                            "clearcoatRoughnessFactor": _CLEARCOAT_ROUGHNESS,
                        }
                    },
                },
            ),
            (
                "sheen_velvet",
                {
                    "pbrMetallicRoughness": _pbr(_VELVET, 0.0, _VELVET_ROUGHNESS),
                    "extensions": {
                        "KHR_materials_sheen": {
                            "sheenColorFactor": list(_SHEEN_COLOR),
                            "sheenRoughnessFactor": _SHEEN_ROUGHNESS,
                        }
                    },
                },
            ),
        ],
    ]
    # Back (-z) to front (+z), columns left (-x) to right.
    for i, row in enumerate(rows):
        z = (i - (len(rows) - 1) / 2) * _ROW_SPACING
        for j, (name, material) in enumerate(row):
            x = (j - (len(row) - 1) / 2) * _COLUMN_SPACING
            centre = (x, _SPHERE_RADIUS, z)
            out.append(DemoSphere(name, centre, _SPHERE_RADIUS, material))
    lamp = {
        "pbrMetallicRoughness": _pbr(_LAMP_BASE, 0.0, _LAMP_ROUGHNESS),
        "emissiveFactor": list(_LAMP_EMISSIVE),
        "extensions": {
            "KHR_materials_emissive_strength": {"emissiveStrength": _LAMP_STRENGTH}
        },
    }
    out.append(
        DemoSphere(
            "emissive_lamp", (_LAMP_X, _LAMP_RADIUS, _LAMP_Z), _LAMP_RADIUS, lamp
        )
    )
    return tuple(out)


#: The spheres, back row first (see the module docstring), then the lamp.
SPHERES = _spheres()

#: Name of the ground's material and node.
GROUND = "ground"


def triangle_count(*, subdivisions: int = DEFAULT_SUBDIVISIONS) -> int:
    r"""Number of triangles: :math:`20 \cdot 4^s` per sphere, 2 for the ground.

    Args:
        subdivisions: Icosphere subdivisions ``s`` of every sphere, >= 1.

    Returns:
        The triangle count.

    Examples:
        >>> triangle_count(subdivisions=3)
        20482
    """
    return len(SPHERES) * 20 * 4 ** int(subdivisions) + 2


# --------------------------------------------------------------------------------------
# Textures


def _smoothstep(x: Float[np.ndarray, "*shape"]) -> Float[np.ndarray, "*shape"]:
    # C1 ramp from 0 at x <= 0 to 1 at x >= 1.
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _tile_fields() -> tuple[
    Float[np.ndarray, "size size"],
    Float[np.ndarray, "size size"],
    Int[np.ndarray, "size size"],
]:
    """Per texel: tile height in texels, tile coverage in [0, 1], checker parity."""
    tile = _TEXTURE_SIZE / _TEXTURE_TILES
    centres = np.arange(_TEXTURE_SIZE, dtype=np.float64) + 0.5
    # Distance of each texel centre to its tile's nearest edge, texels, per axis.
    within = centres % tile
    edge = np.minimum(within, tile - within)
    distance = np.minimum(edge[:, None], edge[None, :])
    cover = _smoothstep((distance - _GROUT_HALF_WIDTH) / _BEVEL_WIDTH)
    index = (centres // tile).astype(np.int64)
    parity = (index[:, None] + index[None, :]) % 2
    return _TILE_HEIGHT * cover, cover, parity


def _encode_png(codes: UInt8[np.ndarray, "height width channels"]) -> bytes:
    import imageio.v3 as iio

    return bytes(iio.imwrite("<bytes>", codes, extension=".png"))


def _to_codes(
    image: Float[np.ndarray, "height width channels"],
) -> UInt8[np.ndarray, "height width channels"]:
    return np.rint(np.clip(image, 0.0, 1.0) * _MAX_CODE).astype(np.uint8)


def ground_textures() -> dict[str, UInt8[np.ndarray, "size size 3"]]:
    r"""The ground's three textures as 8-bit RGB code values.

    The normal map is the tangent-space normal of the tile height field
    :math:`h` (texels), :math:`n \propto (-\partial h / \partial x,\
    \partial h / \partial y, 1)` with :math:`x` along the columns (+u) and
    :math:`y` along the rows (+v, down the image), central differences that wrap
    (the texture tiles). glTF's normal textures have +Y pointing up the image
    (against +v), hence the sign of the second component; encoded
    :math:`(n + 1) / 2`.

    Returns:
        ``"base_color"`` (sRGB), ``"normal"`` and ``"occlusion_roughness_metallic"``
        (linear; R occlusion, G perceptual roughness, B metallic 0).
    """
    height, cover, parity = _tile_fields()
    cover3 = cover[..., None]
    tile_color = np.where(parity[..., None] == 0, _LIGHT_TILE, _DARK_TILE)
    base = cover3 * tile_color + (1.0 - cover3) * np.asarray(_GROUT)
    dh_dx = (np.roll(height, -1, axis=1) - np.roll(height, 1, axis=1)) / 2.0
    dh_dy = (np.roll(height, -1, axis=0) - np.roll(height, 1, axis=0)) / 2.0
    normal = np.stack([-dh_dx, dh_dy, np.ones_like(height)], axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    tile_roughness = np.where(parity == 0, _LIGHT_TILE_ROUGHNESS, _DARK_TILE_ROUGHNESS)
    roughness = cover * tile_roughness + (1.0 - cover) * _GROUT_ROUGHNESS
    occlusion = cover + (1.0 - cover) * _GROUT_OCCLUSION
    orm = np.stack([occlusion, roughness, np.zeros_like(roughness)], axis=-1)
    return {
        "base_color": _to_codes(base),
        "normal": _to_codes(normal * 0.5 + 0.5),
        "occlusion_roughness_metallic": _to_codes(orm),
    }


# --------------------------------------------------------------------------------------
# The file


def _look_rotation(
    forward: Sequence[float], up: Sequence[float] = (0.0, 1.0, 0.0)
) -> list[float]:
    """Unit quaternion (x, y, z, w) turning a node's -Z to ``forward``, +Y upwards."""
    f = np.asarray(forward, np.float64)
    z = -f / np.linalg.norm(f)
    x = np.cross(np.asarray(up, np.float64), z)
    if np.linalg.norm(x) == 0.0:
        raise ValueError(f"forward {forward} is parallel to up {up}")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.stack([x, y, z], axis=1)  # columns: the node's axes in its parent
    # Rotation matrix to quaternion by Shepperd's method (J. Guidance and Control
    # 1(3), 1978): the trace formula while the trace is positive, else the one of
    # the largest diagonal element, so that no division is by a small number.
    trace = float(np.trace(m))
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [
            (m[2, 1] - m[1, 2]) / s,
            (m[0, 2] - m[2, 0]) / s,
            (m[1, 0] - m[0, 1]) / s,
            s / 4.0,
        ]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4.0
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = [*v, (m[k, j] - m[j, k]) / s]
    return [float(c) for c in q]


class _Blob:
    """The GLB's binary chunk, assembled buffer view by buffer view."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def view(self, payload: bytes, target: int | None = None) -> int:
        self.data.extend(b"\0" * (-len(self.data) % _ALIGNMENT))
        view: dict[str, Any] = {
            "buffer": 0,
            "byteOffset": len(self.data),
            "byteLength": len(payload),
        }
        if target is not None:
            view["target"] = target
        self.data.extend(payload)
        self.views.append(view)
        return len(self.views) - 1

    def accessor(self, array: np.ndarray, kind: str, *, target: int) -> int:
        component = {
            np.dtype(np.float32): _FLOAT,
            np.dtype(np.uint16): _UNSIGNED_SHORT,
            np.dtype(np.uint32): _UNSIGNED_INT,
        }[array.dtype]
        acc: dict[str, Any] = {
            "bufferView": self.view(np.ascontiguousarray(array).tobytes(), target),
            "componentType": component,
            "count": int(array.shape[0] if kind != "SCALAR" else array.size),
            "type": kind,
        }
        if kind == "VEC3" and component == _FLOAT:
            # POSITION requires min and max (glTF 2.0 section 3.7.2.1).
            acc["min"] = [float(v) for v in array.min(0)]
            acc["max"] = [float(v) for v in array.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def build_demo_scene(*, subdivisions: int = DEFAULT_SUBDIVISIONS) -> bytes:
    """The demo scene as the bytes of a GLB file (glTF 2.0 binary).

    Args:
        subdivisions: Icosphere subdivisions of the spheres, >= 1
            (:func:`triangle_count` gives the resulting triangle count).

    Returns:
        The GLB file's bytes.

    Raises:
        ValueError: If ``subdivisions`` is below 1.
    """
    if int(subdivisions) < _MIN_SUBDIVISIONS:
        raise ValueError(
            f"subdivisions must be >= {_MIN_SUBDIVISIONS} (the sphere then has a "
            f"vertex on the ground), got {subdivisions}"
        )
    import pygltflib  # A dependency of jaxpbr.gltf; only needed to write the file.

    blob = _Blob()

    # The unit icosphere, shared by every sphere's mesh; its normals are its
    # positions.
    vertices, faces = icosphere(subdivisions=int(subdivisions))
    index_dtype = np.uint16 if len(vertices) < _UINT16_VERTICES else np.uint32
    sphere_position = blob.accessor(vertices, "VEC3", target=_ARRAY_BUFFER)
    sphere_normal = blob.accessor(vertices, "VEC3", target=_ARRAY_BUFFER)
    sphere_indices = blob.accessor(
        faces.reshape(-1).astype(index_dtype), "SCALAR", target=_ELEMENT_ARRAY_BUFFER
    )

    # The ground: one quad, counter-clockwise seen from +y; u along +x, v along
    # +z, so the generated tangent is +x with handedness +1.
    half = _GROUND_SIZE / 2.0
    corners = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]], np.float64)
    ground_position = np.zeros((4, 3), np.float32)
    ground_position[:, 0], ground_position[:, 2] = (half * corners).T
    ground_uv = ((corners + 1.0) / 2.0 * _GROUND_UV_REPEATS).astype(np.float32)
    ground_normal = np.tile(np.array([0.0, 1.0, 0.0], np.float32), (4, 1))
    ground_indices = np.array([0, 1, 2, 0, 2, 3], index_dtype)
    ground_attributes = {
        "POSITION": blob.accessor(ground_position, "VEC3", target=_ARRAY_BUFFER),
        "NORMAL": blob.accessor(ground_normal, "VEC3", target=_ARRAY_BUFFER),
        "TEXCOORD_0": blob.accessor(ground_uv, "VEC2", target=_ARRAY_BUFFER),
    }
    ground_index_accessor = blob.accessor(
        ground_indices, "SCALAR", target=_ELEMENT_ARRAY_BUFFER
    )

    textures = ground_textures()
    images = [
        {
            "name": name,
            "mimeType": "image/png",
            "bufferView": blob.view(_encode_png(pixels)),
        }
        for name, pixels in textures.items()
    ]
    ground_material = {
        "name": GROUND,
        "pbrMetallicRoughness": {
            "baseColorTexture": {"index": 0},
            "metallicRoughnessTexture": {"index": 2},
        },
        "normalTexture": {"index": 1},
        "occlusionTexture": {"index": 2},
    }

    materials = [ground_material] + [{"name": s.name, **s.material} for s in SPHERES]
    meshes = [
        {
            "name": GROUND,
            "primitives": [
                {
                    "attributes": ground_attributes,
                    "indices": ground_index_accessor,
                    "material": 0,
                }
            ],
        }
    ] + [
        {
            "name": s.name,
            "primitives": [
                {
                    "attributes": {
                        "POSITION": sphere_position,
                        "NORMAL": sphere_normal,
                    },
                    "indices": sphere_indices,
                    "material": k + 1,
                }
            ],
        }
        for k, s in enumerate(SPHERES)
    ]
    nodes: list[dict[str, Any]] = [{"name": GROUND, "mesh": 0}] + [
        {
            "name": s.name,
            "mesh": k + 1,
            "translation": list(s.centre),
            "scale": [s.radius] * 3,
        }
        for k, s in enumerate(SPHERES)
    ]

    sun_towards = (
        math.cos(_SUN_ELEVATION) * math.cos(_SUN_AZIMUTH),
        math.sin(_SUN_ELEVATION),
        math.cos(_SUN_ELEVATION) * math.sin(_SUN_AZIMUTH),
    )
    spot_axis = [t - p for t, p in zip(_SPOT_TARGET, _SPOT_POSITION, strict=True)]
    view_axis = [t - e for t, e in zip(_CAMERA_TARGET, _CAMERA_EYE, strict=True)]
    lights = [
        {
            "name": "sun",
            "type": "directional",
            "color": list(_SUN_COLOR),
            "intensity": SUN_ILLUMINANCE,
        },
        {
            "name": "spot",
            "type": "spot",
            "color": list(_SPOT_COLOR),
            "intensity": SPOT_INTENSITY,
            "range": _SPOT_RANGE,
            "spot": {
                "innerConeAngle": _SPOT_INNER_CONE,
                "outerConeAngle": _SPOT_OUTER_CONE,
            },
        },
    ]
    nodes += [
        {
            # A directional light's position is irrelevant; this one is placed
            # up the sun's direction for viewers that draw light gizmos.
            "name": "sun",
            "translation": [3.0 * c for c in sun_towards],
            "rotation": _look_rotation([-c for c in sun_towards]),
            "extensions": {"KHR_lights_punctual": {"light": 0}},
        },
        {
            "name": "spot",
            "translation": list(_SPOT_POSITION),
            "rotation": _look_rotation(spot_axis),
            "extensions": {"KHR_lights_punctual": {"light": 1}},
        },
        {
            "name": "camera",
            "translation": list(_CAMERA_EYE),
            "rotation": _look_rotation(view_axis),
            "camera": 0,
        },
    ]
    camera = {
        "name": "camera",
        "type": "perspective",
        "perspective": {
            "yfov": _CAMERA_YFOV,
            "aspectRatio": _CAMERA_ASPECT,
            "znear": _CAMERA_ZNEAR,
            "zfar": _CAMERA_ZFAR,
        },
    }
    sampler = {
        "magFilter": _LINEAR,
        "minFilter": _LINEAR_MIPMAP_LINEAR,
        "wrapS": _REPEAT,
        "wrapT": _REPEAT,
    }
    doc = {
        "asset": {
            "version": "2.0",
            "generator": "jaxpbr._demo_scene",
            "copyright": "CC0 1.0 (public domain dedication), jaxpbr developers",
        },
        "extensionsUsed": [
            "KHR_lights_punctual",
            "KHR_materials_clearcoat",
            "KHR_materials_emissive_strength",
            "KHR_materials_sheen",
        ],
        "extensions": {"KHR_lights_punctual": {"lights": lights}},
        "scene": 0,
        "scenes": [{"name": "demo", "nodes": list(range(len(nodes)))}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "cameras": [camera],
        "images": images,
        "samplers": [sampler],
        "textures": [{"sampler": 0, "source": k} for k in range(len(images))],
        "accessors": blob.accessors,
        "bufferViews": blob.views,
        "buffers": [{"byteLength": len(blob.data)}],
    }
    gltf = pygltflib.GLTF2.from_json(json.dumps(doc))
    gltf.set_binary_blob(bytes(blob.data))
    return b"".join(gltf.save_to_bytes())


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: writes the demo scene's GLB file.

    Args:
        argv: Arguments (``sys.argv[1:]`` when ``None``).

    Returns:
        The exit status, 0.
    """
    parser = argparse.ArgumentParser(
        prog="python -m jaxpbr._demo_scene", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--output", required=True, type=Path, help="the .glb to write")
    parser.add_argument(
        "--subdivisions",
        type=int,
        default=DEFAULT_SUBDIVISIONS,
        help=f"icosphere subdivisions of the spheres, >= {_MIN_SUBDIVISIONS} "
        f"(default {DEFAULT_SUBDIVISIONS})",
    )
    args = parser.parse_args(argv)
    if args.subdivisions < _MIN_SUBDIVISIONS:
        parser.error(f"--subdivisions must be >= {_MIN_SUBDIVISIONS}")
    data = build_demo_scene(subdivisions=args.subdivisions)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_bytes(data)
    print(
        f"{args.output}: {len(data)} bytes, "
        f"{triangle_count(subdivisions=args.subdivisions)} triangles"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
