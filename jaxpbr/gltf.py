r"""glTF 2.0 assets: :func:`load_gltf` reads a glTF file into a :class:`Scene`.

The scene is a pytree of arrays that :func:`jaxpbr.raster.rasterize_scene` and
:func:`jaxpbr.raster.build_scene_gbuffer` consume directly: one triangle soup of
every mesh primitive instanced by the scene's node hierarchy, **world-space**
transforms applied (positions, normals, tangents), with a per-triangle material
index; per-material factors and texture references (:class:`SceneMaterials`);
textures as linear RGBA mip chains (:class:`jaxpbr.raster.texture.MipChain`, built once
at load); punctual lights (:class:`Lights`) and cameras (:class:`Cameras`) in world
space. Everything that is not an array (names, samplers, which textures each
material slot uses) is static metadata (:class:`SceneInfo`), so ``jax.jit`` of a
function of a scene retraces only for a different asset.

**Conventions.** glTF's: metres, right-handed, +Y up, a camera looks down its
local -Z, a light shines down its local -Z; texture coordinates have ``(0, 0)`` at
the top-left of the image (:mod:`jaxpbr.raster.texture`). Colours are linear Rec.709:
the base colour, emissive and other colour textures are sRGB-decoded once at load
by :func:`jaxpbr.color.decode_texture`, before their mip chains are built;
vertex colours and factors are linear already (glTF 2.0 section 3.9).

**What is read.** The default scene (or ``scene=``), nodes with ``matrix`` or
TRS, meshes and primitives (indexed or not; triangles, strips and fans), the
attributes ``POSITION``, ``NORMAL`` (flat normals when absent, as the
specification requires), ``TANGENT`` (generated with
:func:`jaxpbr.raster.texture.generate_tangents` when absent), ``TEXCOORD_n`` and
``COLOR_0``, any accessor component type, normalised or not (which is what
KHR_mesh_quantization allows), sparse accessors, metallic-roughness materials with
all their textures, texture coordinate sets and samplers, ``alphaMode`` and
``alphaCutoff``, ``doubleSided``, and the extensions in
:data:`SUPPORTED_EXTENSIONS`. ``BLEND`` materials are loaded with their alpha;
the G-buffer keeps the nearest surface (no blending), and
:attr:`SceneInfo.blend_materials` lists them. Skins, morph targets and animations
are not applied: a file that has them loads with a warning that names them.

**Errors.** An extension outside :data:`SUPPORTED_EXTENSIONS` is reported by name:
a ``ValueError`` if the file lists it in ``extensionsRequired``, otherwise a
``UserWarning`` (or a ``ValueError`` with ``unsupported="error"``), and it is
recorded in :attr:`SceneInfo.unsupported_extensions`. Any other problem of a
file, broken, truncated or hostile, raises ``ValueError`` naming the file and the
JSON path of what is wrong (``accessors[3].count must be an integer >= 0, got
-1``), never another exception: the GLB container; the JSON (strict: no NaN,
nested within Python's recursion limit); the type of every field read, numbers
finite in float32; every index; accessors and buffer views within their buffers;
the node hierarchy, which must be a forest (walked iteratively, each node once);
cameras (``0 < yfov < pi``, ``znear > 0``, ``zfar > znear``, ``xmag`` and
``ymag`` not 0); NaN or infinite vertex attributes; triangle indices out of range;
and a scene without triangles. Only ``data:`` URIs and relative paths that resolve
(symbolic links followed) inside the asset's folder are read. Beyond what the
file's bytes hold, a file makes the loader allocate at most ``2**24`` components of
zero-filled accessors, ``2**20`` primitive instances, ``2**24`` vertices and
triangles after instancing, ``2**28`` decoded texels and 8 texture coordinate sets
(docs/error_handling.md).

References:
    The Khronos Group. "glTF 2.0 Specification", version 2.0.1, 2021.
    https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html

    The Khronos Group. glTF 2.0 extensions KHR_materials_clearcoat, _sheen,
    _anisotropy, _ior, _specular, _emissive_strength, _pbrSpecularGlossiness,
    KHR_texture_transform, KHR_lights_punctual, KHR_mesh_quantization.
    https://github.com/KhronosGroup/glTF/tree/main/extensions/2.0
"""

from __future__ import annotations

import base64
import dataclasses
import io as _stdio
import json
import math
import os
import re
import struct
import tempfile
import urllib.parse
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxpbr import io as jio
from jaxpbr._math import register_pytree
from jaxpbr.raster import texture as tex

__all__ = [
    "ALPHA_MODES",
    "LIGHT_TYPES",
    "SUPPORTED_EXTENSIONS",
    "TEXTURE_SLOTS",
    "Cameras",
    "Lights",
    "Scene",
    "SceneInfo",
    "SceneMaterials",
    "TextureLookup",
    "load_gltf",
]

#: Extensions :func:`load_gltf` reads. Anything else is reported by name.
SUPPORTED_EXTENSIONS = (
    "KHR_lights_punctual",
    "KHR_materials_anisotropy",
    "KHR_materials_clearcoat",
    "KHR_materials_emissive_strength",
    "KHR_materials_ior",
    "KHR_materials_pbrSpecularGlossiness",
    "KHR_materials_sheen",
    "KHR_materials_specular",
    "KHR_mesh_quantization",
    "KHR_texture_transform",
)

#: ``alphaMode`` names; :attr:`SceneMaterials.alpha_mode` holds their index.
ALPHA_MODES = ("OPAQUE", "MASK", "BLEND")

#: KHR_lights_punctual types; :attr:`Lights.kind` holds their index.
LIGHT_TYPES = ("directional", "point", "spot")

#: Material texture slots, the second axis of :attr:`SceneMaterials.texture`,
#: with the JSON path of each and its encoding (``"srgb"`` colour textures are
#: decoded at load, ``"linear"`` data textures are not).
TEXTURE_SLOTS: dict[str, tuple[str, str]] = {
    "base_color": ("pbrMetallicRoughness.baseColorTexture", "srgb"),
    "metallic_roughness": ("pbrMetallicRoughness.metallicRoughnessTexture", "linear"),
    "normal": ("normalTexture", "linear"),
    "occlusion": ("occlusionTexture", "linear"),
    "emissive": ("emissiveTexture", "srgb"),
    "clearcoat": ("KHR_materials_clearcoat.clearcoatTexture", "linear"),
    "clearcoat_roughness": (
        "KHR_materials_clearcoat.clearcoatRoughnessTexture",
        "linear",
    ),
    "clearcoat_normal": ("KHR_materials_clearcoat.clearcoatNormalTexture", "linear"),
    "sheen_color": ("KHR_materials_sheen.sheenColorTexture", "srgb"),
    "sheen_roughness": ("KHR_materials_sheen.sheenRoughnessTexture", "linear"),
    "specular": ("KHR_materials_specular.specularTexture", "linear"),
    "specular_color": ("KHR_materials_specular.specularColorTexture", "srgb"),
    "anisotropy": ("KHR_materials_anisotropy.anisotropyTexture", "linear"),
    "diffuse": ("KHR_materials_pbrSpecularGlossiness.diffuseTexture", "srgb"),
    "specular_glossiness": (
        "KHR_materials_pbrSpecularGlossiness.specularGlossinessTexture",
        "srgb",
    ),
}

# jaxpbr.color.decode_texture semantic used for each encoding: its
# TEXTURE_ENCODING names base colour as the sRGB role and metallic-roughness as a
# linear one; the extension colour textures (sheen, specular colour, diffuse,
# specular-glossiness) are sRGB like the base colour (each extension's text says
# so), the other extension textures linear.
_DECODE_SEMANTIC = {"srgb": "base_color", "linear": "metallic_roughness"}

_GLB_MAGIC = b"glTF"
_GLB_JSON = 0x4E4F534A
_GLB_BIN = 0x004E4942

_COMPONENT_DTYPES = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_TYPE_SIZES = {
    "SCALAR": 1,
    "VEC2": 2,
    "VEC3": 3,
    "VEC4": 4,
    "MAT2": 4,
    "MAT3": 9,
    "MAT4": 16,
}
_WRAPS = {10497: "repeat", 33648: "mirrored_repeat", 33071: "clamp_to_edge"}
_MAG_FILTERS = {9728: "nearest", 9729: "linear"}
# minFilter -> (filter within a level, filter between levels).
_MIN_FILTERS = {
    9728: ("nearest", "none"),
    9729: ("linear", "none"),
    9984: ("nearest", "nearest"),
    9985: ("linear", "nearest"),
    9986: ("nearest", "linear"),
    9987: ("linear", "linear"),
}
# Primitive modes (glTF 2.0 section 3.7.2.1).
_TRIANGLES, _TRIANGLE_STRIP, _TRIANGLE_FAN = 4, 5, 6
_MODE_NAMES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP"}

# Far plane used for glTF's infinite perspective cameras (zfar absent): the
# rasteriser needs a finite far plane, and this keeps 24 bits of depth useful for
# scenes of a few hundred metres at a near plane of 1 cm.
_INFINITE_FAR_OVER_NEAR = 1e5


# The loader's calls, compiled once per shape (eager dispatch would compile each of
# their few dozen operations separately, seconds per asset).
_generate_tangents = jax.jit(tex.generate_tangents)
_build_mips = jax.jit(tex.build_mips, static_argnames=("semantic", "num_levels"))


# --------------------------------------------------------------------------------------
# Pytrees


@dataclasses.dataclass(frozen=True)
class SceneMaterials:
    """Per-material glTF parameters, one row per material (a pytree).

    Row ``num_materials - 1`` is glTF's default material (white, metallic 1,
    roughness 1), used by primitives without a material. Factors are as in the
    file (linear); extension parameters have their extension's default where the
    material does not use the extension (e.g. clearcoat 0, IOR 1.5).

    Attributes:
        base_color_factor: ``baseColorFactor``, linear RGBA.
        metallic_factor: ``metallicFactor``.
        roughness_factor: ``roughnessFactor`` (a perceptual roughness).
        emissive_factor: ``emissiveFactor`` times KHR_materials_emissive_strength.
        normal_scale: ``normalTexture.scale``.
        occlusion_strength: ``occlusionTexture.strength``.
        alpha_mode: Index into :data:`ALPHA_MODES`.
        alpha_cutoff: ``alphaCutoff`` (0.5 by default; used by ``MASK``).
        double_sided: ``doubleSided``.
        ior: KHR_materials_ior ``ior`` (1.5 by default).
        specular_factor: KHR_materials_specular ``specularFactor``.
        specular_color_factor: KHR_materials_specular ``specularColorFactor``.
        clearcoat_factor: KHR_materials_clearcoat ``clearcoatFactor``.
        clearcoat_roughness_factor: ``clearcoatRoughnessFactor``.
        sheen_color_factor: KHR_materials_sheen ``sheenColorFactor``.
        sheen_roughness_factor: ``sheenRoughnessFactor``.
        anisotropy_strength: KHR_materials_anisotropy ``anisotropyStrength``.
        anisotropy_rotation: ``anisotropyRotation``, radians.
        specular_glossiness: Whether the material uses
            KHR_materials_pbrSpecularGlossiness (then the three fields below
            apply and the metallic-roughness ones are glTF's defaults).
        diffuse_factor: ``diffuseFactor``, linear RGBA.
        sg_specular_factor: ``specularFactor`` of the specular-glossiness model.
        glossiness_factor: ``glossinessFactor``.
        texture: glTF texture index per slot of :data:`TEXTURE_SLOTS` (in that
            order), -1 for none.
        texcoord: Texture coordinate set per slot (after KHR_texture_transform's
            ``texCoord`` override).
        texture_transform: KHR_texture_transform matrix per slot
            (:func:`jaxpbr.raster.texture.texture_transform_matrix`; identity without
            the extension).
    """

    base_color_factor: Float[Array, "num_materials 4"]
    metallic_factor: Float[Array, " num_materials"]
    roughness_factor: Float[Array, " num_materials"]
    emissive_factor: Float[Array, "num_materials 3"]
    normal_scale: Float[Array, " num_materials"]
    occlusion_strength: Float[Array, " num_materials"]
    alpha_mode: Int[Array, " num_materials"]
    alpha_cutoff: Float[Array, " num_materials"]
    double_sided: Bool[Array, " num_materials"]
    ior: Float[Array, " num_materials"]
    specular_factor: Float[Array, " num_materials"]
    specular_color_factor: Float[Array, "num_materials 3"]
    clearcoat_factor: Float[Array, " num_materials"]
    clearcoat_roughness_factor: Float[Array, " num_materials"]
    sheen_color_factor: Float[Array, "num_materials 3"]
    sheen_roughness_factor: Float[Array, " num_materials"]
    anisotropy_strength: Float[Array, " num_materials"]
    anisotropy_rotation: Float[Array, " num_materials"]
    specular_glossiness: Bool[Array, " num_materials"]
    diffuse_factor: Float[Array, "num_materials 4"]
    sg_specular_factor: Float[Array, "num_materials 3"]
    glossiness_factor: Float[Array, " num_materials"]
    texture: Int[Array, "num_materials num_slots"]
    texcoord: Int[Array, "num_materials num_slots"]
    texture_transform: Float[Array, "num_materials num_slots 3 3"]


register_pytree(SceneMaterials)


@dataclasses.dataclass(frozen=True)
class Lights:
    """KHR_lights_punctual lights in world space, one row per light instance (a pytree).

    Attributes:
        kind: Index into :data:`LIGHT_TYPES`.
        color: Linear RGB colour.
        intensity: Candela (point, spot) or lux (directional).
        range: Range in metres, ``inf`` when unbounded.
        position: World position (meaningless for directional lights).
        direction: World direction the light shines towards (its node's -Z).
        inner_cone_angle: Spot inner cone angle, radians (0 otherwise).
        outer_cone_angle: Spot outer cone angle, radians (pi/4 otherwise).
    """

    kind: Int[Array, " num_lights"]
    color: Float[Array, "num_lights 3"]
    intensity: Float[Array, " num_lights"]
    range: Float[Array, " num_lights"]
    position: Float[Array, "num_lights 3"]
    direction: Float[Array, "num_lights 3"]
    inner_cone_angle: Float[Array, " num_lights"]
    outer_cone_angle: Float[Array, " num_lights"]


register_pytree(Lights)


@dataclasses.dataclass(frozen=True)
class Cameras:
    """glTF cameras, one row per camera instance in the node hierarchy (a pytree).

    ``projection @ view`` maps world space to OpenGL clip space, the input of
    :func:`jaxpbr.raster.transform_points`.

    Attributes:
        view: World-to-eye matrix (the inverse of the camera node's world
            transform, scale removed).
        projection: Eye-to-clip matrix; a perspective camera without
            ``aspectRatio`` uses 1, one without ``zfar`` a far plane 1e5 times
            its ``znear``.
        perspective: Whether the camera is perspective (else orthographic).
    """

    view: Float[Array, "num_cameras 4 4"]
    projection: Float[Array, "num_cameras 4 4"]
    perspective: Bool[Array, " num_cameras"]


register_pytree(Cameras)


@dataclasses.dataclass(frozen=True)
class TextureLookup:
    """One texture a material slot samples: which texture, set, chain and sampler.

    Attributes:
        texture: glTF texture index.
        texcoord: Texture coordinate set.
        chain: Index into :attr:`Scene.images` of the decoded mip chain.
        wrap: Wrap modes ``(s, t)`` (:data:`jaxpbr.raster.texture.WRAP_MODES`).
        filter: Minification filter within a level.
        mag_filter: Magnification filter.
        mip_filter: Filter between levels.
    """

    texture: int
    texcoord: int
    chain: int
    wrap: tuple[str, str]
    filter: str
    mag_filter: str
    mip_filter: str


@dataclasses.dataclass(frozen=True)
class SceneInfo:
    """Static (hashable, non-array) metadata of a loaded scene.

    Attributes:
        path: The file loaded.
        material_names: Name of each material (the default material last).
        node_names: Name of the node of each mesh primitive instance.
        lookups: Per slot of :data:`TEXTURE_SLOTS`, the texture lookups that
            materials make (slot name, tuple of :class:`TextureLookup`).
        num_single_sided: Triangles ``[0, num_single_sided)`` have single-sided
            materials (back faces culled), the rest double-sided ones.
        extensions_used: ``extensionsUsed`` of the file.
        unsupported_extensions: Extensions used but not supported (ignored).
        blend_materials: Names of the ``BLEND`` materials (rendered opaque with
            their alpha in the G-buffer).
        ignored: Other content not applied (skins, morph targets, animations,
            non-triangle primitives), by description.
    """

    path: str
    material_names: tuple[str, ...]
    node_names: tuple[str, ...]
    lookups: tuple[tuple[str, tuple[TextureLookup, ...]], ...]
    num_single_sided: int
    extensions_used: tuple[str, ...]
    unsupported_extensions: tuple[str, ...]
    blend_materials: tuple[str, ...]
    ignored: tuple[str, ...]

    def slot_lookups(self, slot: str) -> tuple[TextureLookup, ...]:
        """The lookups of one slot of :data:`TEXTURE_SLOTS`.

        Args:
            slot: A key of :data:`TEXTURE_SLOTS`.

        Returns:
            The texture lookups materials make in that slot (maybe empty).
        """
        return dict(self.lookups).get(slot, ())


@dataclasses.dataclass(frozen=True)
class Scene:
    """A glTF scene as a triangle soup in world space, ready to rasterise (a pytree).

    Attributes:
        positions: World-space vertex positions, metres.
        normals: World-space unit vertex normals (flat where the file had none).
        tangents: World-space unit tangents and handedness ``w`` (glTF's
            ``TANGENT``; generated where the file had none).
        texcoords: Texture coordinates, one ``(num_vertices, 2)`` set per
            ``TEXCOORD_n`` (zeros where a primitive lacks the set).
        colors: ``COLOR_0`` as linear RGBA (white where absent).
        triangles: Counter-clockwise (front-facing) triangles, int32;
            single-sided ones first (:attr:`SceneInfo.num_single_sided`).
        triangle_material: Material row of each triangle.
        materials: The materials.
        images: Linear RGBA mip chains of the textures, indexed by
            :attr:`TextureLookup.chain`.
        lights: The punctual lights.
        cameras: The cameras.
        info: Static metadata.
    """

    positions: Float[Array, "num_vertices 3"]
    normals: Float[Array, "num_vertices 3"]
    tangents: Float[Array, "num_vertices 4"]
    texcoords: Float[Array, "num_sets num_vertices 2"]
    colors: Float[Array, "num_vertices 4"]
    triangles: Int[Array, "num_triangles 3"]
    triangle_material: Int[Array, " num_triangles"]
    materials: SceneMaterials
    images: tuple[tex.MipChain, ...]
    lights: Lights
    cameras: Cameras
    info: SceneInfo


register_pytree(Scene, static=("info",))


# --------------------------------------------------------------------------------------
# File access

# What one file may make the loader allocate beyond what its own bytes hold. Stored
# accessors, buffer views and images are bounded by the bytes of the file and of
# its buffers; these bound the rest, far above any asset this renderer draws
# (docs/error_handling.md).
#: Components (``count`` times components per element) of all the accessors without
#: a ``bufferView`` that one file reads; the specification fills them with zeros.
_MAX_ZERO_FILLED = 2**24
#: Vertices, and separately triangles, of the scene after instancing.
_MAX_SCENE_ELEMENTS = 2**24
#: Mesh primitives placed by nodes (points and lines included).
_MAX_INSTANCES = 2**20
#: Texels of all the images decoded for one file, at their full resolution.
_MAX_TEXELS = 2**28
#: Texture coordinate sets: ``TEXCOORD_0`` to ``TEXCOORD_7`` (the specification
#: asks clients to support two).
_MAX_TEXCOORD_SETS = 8

# The scene is stored in float32: every number read must be a float32 value, and so
# must every transformed position and matrix, or the cast would make it infinite.
_FLOAT32_MAX = float(np.finfo(np.float32).max)
# Index componentTypes (glTF 2.0 section 3.7.2.1: unsigned byte, short, int).
_INDEX_COMPONENT_TYPES = (5121, 5123, 5125)
# glTF 2.0 section 3.6.2.1: byteStride is a multiple of 4 in [4, 252].
_MAX_BYTE_STRIDE = 252
_TEXCOORD_NAME = re.compile(r"TEXCOORD_(0|[1-9][0-9]*)")
# An RFC 3986 scheme: a letter, then letters, digits, "+", "-" or ".", then ":".
_URI_SCHEME = re.compile(r"([A-Za-z][A-Za-z0-9+.-]*):")
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclasses.dataclass(frozen=True)
class _Kind:
    """What a JSON value must be: ``convert`` returns it as Python, or None if not."""

    what: str
    convert: Callable[[Any], Any]


def _as_int(v: Any) -> int | None:
    # JSON has one number type: 3.0 is the integer 3 (as JSON Schema's "integer").
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return None


def _as_index(v: Any) -> int | None:
    i = _as_int(v)
    return i if i is not None and i >= 0 else None


def _as_number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    # An int is compared before float() converts it: float(10**400) overflows.
    if not abs(v) <= _FLOAT32_MAX:  # also false for NaN
        return None
    return float(v)


def _as_nonzero(v: Any) -> float | None:
    x = _as_number(v)
    return None if x is None or x == 0 else x


def _as_texcoord(v: Any) -> int | None:
    i = _as_index(v)
    return None if i is None or i >= _MAX_TEXCOORD_SETS else i


def _as_stride(v: Any) -> int | None:
    i = _as_int(v)
    return None if i is None or i % 4 or not 4 <= i <= _MAX_BYTE_STRIDE else i


def _bounded(lo: float, hi: float, what: str, *, open_lo: bool = False) -> _Kind:
    def convert(v: Any) -> float | None:
        x = _as_number(v)
        if x is None or x > hi or x < lo or (open_lo and x == lo):
            return None
        return x

    return _Kind(what, convert)


def _numbers(n: int) -> _Kind:
    def convert(v: Any) -> list[float] | None:
        if not isinstance(v, list) or len(v) != n:
            return None
        xs = [_as_number(x) for x in v]
        return None if None in xs else xs  # type: ignore[return-value]

    return _Kind(f"an array of {n} finite numbers", convert)


def _list_of(item: Callable[[Any], Any], what: str) -> _Kind:
    def convert(v: Any) -> list[Any] | None:
        if not isinstance(v, list):
            return None
        xs = [item(x) for x in v]
        return None if None in xs else xs

    return _Kind(what, convert)


def _is(t: type) -> Callable[[Any], Any]:
    return lambda v: v if isinstance(v, t) and not isinstance(v, bool) else None


_INDEX = _Kind("an integer >= 0", _as_index)
_NUMBER = _Kind("a finite number", _as_number)
_POSITIVE = _bounded(0.0, _FLOAT32_MAX, "a finite number > 0", open_lo=True)
_NON_NEGATIVE = _bounded(0.0, _FLOAT32_MAX, "a finite number >= 0")
_NONZERO = _Kind("a finite number other than 0", _as_nonzero)
_YFOV = _bounded(0.0, math.pi, "a number in (0, pi) (radians)", open_lo=True)
_BOOL = _Kind("true or false", lambda v: v if isinstance(v, bool) else None)
_STRING = _Kind("a string", _is(str))
_OBJECT = _Kind("an object", _is(dict))
_ARRAY = _Kind("an array", _is(list))
_VEC2, _VEC3, _VEC4, _MAT4 = (_numbers(n) for n in (2, 3, 4, 16))
_INDICES = _list_of(_as_index, "an array of integers >= 0")
_STRINGS = _list_of(_is(str), "an array of strings")
_TEXCOORD = _Kind(
    f"an integer in [0, {_MAX_TEXCOORD_SETS}) (the texture coordinate sets read)",
    _as_texcoord,
)
_STRIDE = _Kind(f"a multiple of 4 in [4, {_MAX_BYTE_STRIDE}]", _as_stride)
# A required field: File.get raises when it is absent.
_REQUIRED: Any = object()


def _show(v: Any) -> str:
    """A JSON value for a message, cut short."""
    text = json.dumps(v) if isinstance(v, (dict, list, str)) else repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _finite32(a: np.ndarray) -> bool:
    """Whether every value is finite and representable as float32."""
    return bool(np.all(np.abs(a) <= _FLOAT32_MAX))


def _parse_json(text: bytes) -> Any:
    """Strict JSON (RFC 8259): UTF-8, no NaN or Infinity; raises ValueError."""

    def constant(name: str) -> Any:
        raise ValueError(f"{name} is not a JSON number")

    try:
        return json.loads(text.decode("utf-8"), parse_constant=constant)
    except RecursionError as error:
        raise ValueError("nested too deeply") from error
    except ValueError as error:  # JSONDecodeError, UnicodeDecodeError, int digits
        raise ValueError(str(error)) from error


class _File:
    """The JSON document and binary buffers of one glTF file, with checked access.

    Every read of the document goes through :meth:`get` (a field, type-checked, with
    its JSON path for the message) or :meth:`item` (an element of a top-level
    array), so a malformed document raises ``ValueError`` naming the file and the
    JSON path, and nothing else.
    """

    def __init__(self, path: Path, *, max_texture_size: int | None) -> None:
        self.path = path
        self.max_texture_size = max_texture_size
        suffix = path.suffix.lower()
        if suffix not in (".gltf", ".glb"):
            raise ValueError(
                f"{path}: unsupported extension {path.suffix!r}; expected .gltf or .glb"
            )
        if not path.is_file():
            raise FileNotFoundError(f"no such glTF file: {path}")
        data = path.read_bytes()
        if suffix == ".glb":
            text, self.blob = self._check_glb(data)
            try:
                doc = _parse_json(text)
            except ValueError as error:
                raise self._fail(
                    f"GLB JSON chunk is not valid JSON ({error})"
                ) from error
        else:
            self.blob = None
            try:
                doc = _parse_json(data)
            except ValueError as error:
                raise self._fail(f"not a valid glTF document ({error})") from error
        if not isinstance(doc, dict):
            raise self._fail(
                f"not a valid glTF document (its JSON is {type(doc).__name__}, not an "
                "object)"
            )
        self.json: dict[str, Any] = doc
        asset = self.get(doc, "", "asset", _OBJECT, {})
        version = self.get(asset, "asset", "version", _STRING, "")
        if not version.startswith("2."):
            raise ValueError(f"{path}: asset.version is {version!r}, not glTF 2.x")
        self.buffers: dict[int, bytes] = {}
        self.zero_filled = 0  # components of zero-filled accessors read so far
        self.texels = 0  # texels of images decoded so far

    def _fail(self, what: str) -> ValueError:
        return ValueError(f"{self.path}: {what}")

    def _check_glb(self, data: bytes) -> tuple[bytes, bytes | None]:
        """Validates the GLB container: its JSON chunk and BIN chunk (or None)."""
        if len(data) < 20:
            raise self._fail(f"truncated GLB: {len(data)} bytes, less than a header")
        magic, version, length = struct.unpack_from("<4sII", data, 0)
        if magic != _GLB_MAGIC:
            raise self._fail(f"not a GLB file (magic {magic!r}, expected b'glTF')")
        if version != 2:
            raise self._fail(f"GLB version {version}, expected 2")
        if length != len(data):
            raise self._fail(
                f"truncated or padded GLB: header says {length} bytes, file has "
                f"{len(data)}"
            )
        offset, chunks = 12, []
        while offset < length:
            if offset + 8 > length:
                raise self._fail(f"truncated GLB chunk header at byte {offset}")
            size, kind = struct.unpack_from("<II", data, offset)
            if offset + 8 + size > length:
                raise self._fail(
                    f"GLB chunk at byte {offset} claims {size} bytes, past the end "
                    f"of the file ({length} bytes)"
                )
            chunks.append((kind, data[offset + 8 : offset + 8 + size]))
            offset += 8 + size
        if not chunks or chunks[0][0] != _GLB_JSON:
            raise self._fail("GLB has no JSON chunk first")
        for kind, payload in chunks[1:]:
            if kind == _GLB_BIN:
                return chunks[0][1], payload
        return chunks[0][1], None

    def get(
        self, obj: dict[str, Any] | None, path: str, key: str, kind: _Kind, default: Any
    ) -> Any:
        """``obj[key]`` checked to be ``kind``; ``default`` when absent (or null).

        ``path`` is the JSON path of ``obj`` (``""`` for the document), which the
        message names with ``key``. ``default`` may be ``_REQUIRED``.
        """
        where = f"{path}.{key}" if path else key
        value = None if obj is None else obj.get(key)
        if value is None:
            if default is _REQUIRED:
                raise self._fail(f"{where} is required")
            return default
        out = kind.convert(value)
        if out is None:
            raise self._fail(f"{where} must be {kind.what}, got {_show(value)}")
        return out

    def objects(
        self, obj: dict[str, Any] | None, path: str, key: str
    ) -> list[tuple[str, dict[str, Any]]]:
        """``obj[key]``, an array of objects (maybe absent), with their paths."""
        where = f"{path}.{key}" if path else key
        out = []
        for i, value in enumerate(self.get(obj, path, key, _ARRAY, [])):
            if not isinstance(value, dict):
                raise self._fail(f"{where}[{i}] must be an object, got {_show(value)}")
            out.append((f"{where}[{i}]", value))
        return out

    def count(self, kind: str) -> int:
        """The length of the top-level array ``kind`` (0 when absent)."""
        return len(self.get(self.json, "", kind, _ARRAY, []))

    def item(self, kind: str, index: Any, ref: str | None = None) -> dict[str, Any]:
        """Element ``index`` of the top-level array ``kind``, which ``ref`` names."""
        items = self.get(self.json, "", kind, _ARRAY, [])
        i = _as_index(index)
        if i is None or i >= len(items):
            where = f"{ref} is {_show(index)}: " if ref else ""
            raise self._fail(
                f"{where}{kind}[{_show(index)}] does not exist ({len(items)} defined)"
            )
        if not isinstance(items[i], dict):
            raise self._fail(f"{kind}[{i}] must be an object, got {_show(items[i])}")
        return items[i]

    def _uri_bytes(self, uri: str, what: str) -> bytes:
        """The bytes of a ``data:`` URI or of a file inside the asset's folder."""
        where = f"{what}.uri"
        scheme = _URI_SCHEME.match(uri)
        if scheme and scheme.group(1).lower() == "data":
            header, _, payload = uri.partition(",")
            if not header.endswith(";base64"):
                raise self._fail(f"{where}: data URI is not base64")
            try:
                return base64.b64decode(payload, validate=True)
            except ValueError as error:
                raise self._fail(f"{where}: bad base64 data URI ({error})") from error
        only = "only data: URIs and relative paths inside the asset's folder are read"
        if scheme:
            raise self._fail(f"{where} {uri!r} is a {scheme.group(1)}: URI; {only}")
        name = urllib.parse.unquote(uri)
        if "\0" in name:
            raise self._fail(f"{where} {uri!r} has a NUL character")
        if name.startswith(("/", "\\")) or Path(name).is_absolute():
            raise self._fail(f"{where} {uri!r} is an absolute path; {only}")
        try:
            # Symbolic links resolved, so that one inside the folder that points
            # out of it is refused too.
            folder = self.path.parent.resolve()
            file = (folder / name).resolve()
        except (OSError, RuntimeError) as error:  # RuntimeError: a symlink loop
            raise self._fail(f"{where} {uri!r} cannot be resolved ({error})") from error
        if not file.is_relative_to(folder):
            raise self._fail(
                f"{where} {uri!r} resolves to {file}, outside the asset's folder "
                f"{folder}; {only}"
            )
        try:
            if not file.is_file():
                raise self._fail(f"{where}: file {uri!r} not found next to the asset")
            return file.read_bytes()
        except OSError as error:
            raise self._fail(f"{where}: cannot read {uri!r} ({error})") from error

    def buffer(self, index: int, ref: str) -> bytes:
        if index not in self.buffers:
            b = self.item("buffers", index, ref)
            what = f"buffers[{index}]"
            uri = self.get(b, what, "uri", _STRING, None)
            need = self.get(b, what, "byteLength", _INDEX, 0)
            if uri is None:
                if index != 0 or self.blob is None:
                    raise self._fail(f"{what} has no uri and no GLB BIN chunk")
                data = self.blob
            else:
                data = self._uri_bytes(uri, what)
            if len(data) < need:
                raise self._fail(
                    f"{what} is truncated: {len(data)} bytes, byteLength is {need}"
                )
            self.buffers[index] = data
        return self.buffers[index]

    def buffer_view(self, index: int, ref: str) -> tuple[bytes, int, int, int | None]:
        """(buffer bytes, start, length, byteStride) of a buffer view, checked."""
        bv = self.item("bufferViews", index, ref)
        what = f"bufferViews[{index}]"
        data = self.buffer(self.get(bv, what, "buffer", _INDEX, _REQUIRED), what)
        start = self.get(bv, what, "byteOffset", _INDEX, 0)
        length = self.get(bv, what, "byteLength", _INDEX, _REQUIRED)
        if start + length > len(data):
            raise self._fail(
                f"{what} spans bytes [{start}, {start + length}) of a "
                f"{len(data)}-byte buffer"
            )
        return data, start, length, self.get(bv, what, "byteStride", _STRIDE, None)

    def layout(self, index: int, ref: str) -> tuple[str, int, bool]:
        """(type, componentType, normalized) of an accessor, checked."""
        acc = self.item("accessors", index, ref)
        what = f"accessors[{index}]"
        ctype = self.get(acc, what, "componentType", _INDEX, _REQUIRED)
        if ctype not in _COMPONENT_DTYPES:
            raise self._fail(
                f"{what}.componentType {ctype} is not one of "
                f"{', '.join(map(str, _COMPONENT_DTYPES))}"
            )
        kind = self.get(acc, what, "type", _STRING, _REQUIRED)
        if kind not in _TYPE_SIZES:
            raise self._fail(
                f"{what}.type {kind!r} is not one of {', '.join(_TYPE_SIZES)}"
            )
        normalized = self.get(acc, what, "normalized", _BOOL, False)
        if normalized and ctype in (5125, 5126):
            raise self._fail(
                f"{what}.normalized is true for componentType {ctype} (only 8- and "
                "16-bit integers are normalised)"
            )
        return kind, ctype, normalized

    def accessor(self, index: int, ref: str) -> np.ndarray:
        """An accessor as a float32/int array (count, components), normalised.

        ``ref`` is the JSON path that refers to it, for messages.
        """
        kind, ctype, normalized = self.layout(index, ref)
        acc = self.item("accessors", index, ref)
        what = f"accessors[{index}]"
        dtype: Any = _COMPONENT_DTYPES[ctype]
        size = _TYPE_SIZES[kind]
        count = self.get(acc, what, "count", _INDEX, _REQUIRED)
        itemsize = np.dtype(dtype).itemsize
        view = self.get(acc, what, "bufferView", _INDEX, None)
        if view is None:
            self.zero_filled += count * size
            if self.zero_filled > _MAX_ZERO_FILLED:
                raise self._fail(
                    f"{what}.count is {count}: accessors without a bufferView are "
                    f"zero-filled, and this file's need {self.zero_filled} "
                    f"components, more than the {_MAX_ZERO_FILLED} read"
                )
            out = np.zeros((count, size), dtype)
        else:
            data, start, length, stride = self.buffer_view(view, f"{what}.bufferView")
            offset = self.get(acc, what, "byteOffset", _INDEX, 0)
            element = size * itemsize
            if stride is None:
                stride = element
            elif stride < element or stride % itemsize:
                raise self._fail(
                    f"bufferViews[{view}].byteStride {stride} does not fit {what}: "
                    f"a stride must be at least the {element}-byte element and a "
                    f"multiple of the {itemsize}-byte component"
                )
            end = offset + stride * (count - 1) + element if count else offset
            if end > length:
                raise self._fail(
                    f"{what} reads bytes [{offset}, {end}) of bufferViews[{view}], "
                    f"which has {length} (count {count}, byteOffset {offset}, "
                    f"stride {stride})"
                )
            out = np.ndarray(
                (count, size),
                dtype,
                buffer=data,
                offset=start + offset,
                strides=(stride, itemsize),
            ).copy()
        sparse = self.get(acc, what, "sparse", _OBJECT, None)
        if sparse is not None:
            self._apply_sparse(out, sparse, f"{what}.sparse")
        if normalized:
            info = np.iinfo(dtype)
            # glTF 2.0 section 3.11: unsigned c / max, signed max(c / max, -1).
            return np.maximum(out.astype(np.float32) / info.max, -1.0)
        return out

    def _view_array(
        self, part: dict[str, Any], path: str, dtype: Any, n: int
    ) -> np.ndarray:
        """``n`` values of ``dtype`` at a (bufferView, byteOffset) of ``part``."""
        view = self.get(part, path, "bufferView", _INDEX, _REQUIRED)
        offset = self.get(part, path, "byteOffset", _INDEX, 0)
        data, start, length, _ = self.buffer_view(view, f"{path}.bufferView")
        end = offset + n * np.dtype(dtype).itemsize
        if end > length:
            raise self._fail(
                f"{path} reads bytes [{offset}, {end}) of bufferViews[{view}], which "
                f"has {length}"
            )
        return np.frombuffer(data, dtype, n, start + offset)

    def _apply_sparse(self, out: np.ndarray, sparse: dict[str, Any], path: str) -> None:
        """Substitutes a sparse accessor's values into ``out`` (glTF 2.0 3.6.2.3)."""
        count = self.get(sparse, path, "count", _INDEX, _REQUIRED)
        ind = self.get(sparse, path, "indices", _OBJECT, _REQUIRED)
        val = self.get(sparse, path, "values", _OBJECT, _REQUIRED)
        ctype = self.get(ind, f"{path}.indices", "componentType", _INDEX, _REQUIRED)
        if ctype not in _INDEX_COMPONENT_TYPES:
            raise self._fail(
                f"{path}.indices.componentType {ctype} is not an unsigned integer "
                f"type ({', '.join(map(str, _INDEX_COMPONENT_TYPES))})"
            )
        idx = self._view_array(
            ind, f"{path}.indices", _COMPONENT_DTYPES[ctype], count
        ).astype(np.int64)
        values = self._view_array(
            val, f"{path}.values", out.dtype, count * out.shape[1]
        ).reshape(count, out.shape[1])
        if count and idx.max() >= len(out):
            raise self._fail(
                f"{path}.indices: index {idx.max()} >= the accessor's count {len(out)}"
            )
        if np.any(np.diff(idx) <= 0):
            raise self._fail(f"{path}.indices are not strictly increasing")
        out[idx] = values

    def image(self, index: int, ref: str) -> np.ndarray:
        """Decoded image as float32 (height, width, 4) in [0, 1], not colour-decoded."""
        img = self.item("images", index, ref)
        what = f"images[{index}]"
        mime = self.get(img, what, "mimeType", _STRING, None)
        view = self.get(img, what, "bufferView", _INDEX, None)
        uri = self.get(img, what, "uri", _STRING, None)
        if view is not None:
            data, start, length, _ = self.buffer_view(view, f"{what}.bufferView")
            raw = data[start : start + length]
        elif uri is not None:
            if uri[:5].lower() == "data:":
                mime = uri[5:].split(";")[0].split(",")[0] or mime
            elif mime is None:
                mime = {
                    ".png": "image/png",
                    ".jpg": "image/jpeg",
                    ".jpeg": "image/jpeg",
                }.get(Path(urllib.parse.unquote(uri)).suffix.lower())
            raw = self._uri_bytes(uri, what)
        else:
            raise self._fail(f"{what} has neither bufferView nor uri")
        if mime not in ("image/png", "image/jpeg"):
            raise self._fail(f"{what}: unsupported image type {mime!r}")
        self._count_texels(raw, mime, what)
        if mime == "image/png":
            # PNG goes through jaxpbr.io.read_image (8 and 16 bits, the project's one
            # PNG reader); it reads files, so an embedded image is written out first.
            with tempfile.TemporaryDirectory() as tmp:
                file = Path(tmp) / "image.png"
                file.write_bytes(raw)
                try:
                    pixels = jio.read_image(file)
                except ValueError as error:
                    raise self._fail(f"{what}: {error}") from error
        else:
            # JPEG: jaxpbr.io.read_image has no JPEG reader; imageio's Pillow plugin
            # decodes 8-bit baseline and progressive JPEG.
            import imageio.v3 as iio

            try:
                pixels = np.asarray(iio.imread(_stdio.BytesIO(raw)), np.float32) / 255.0
            except Exception as error:  # Pillow raises OSError, SyntaxError, ...
                raise self._fail(f"{what}: cannot decode JPEG ({error})") from error
        if pixels.ndim == 2:
            pixels = pixels[:, :, None]
        if pixels.ndim != 3 or not 1 <= pixels.shape[-1] <= 4:
            raise self._fail(f"{what}: decoded to an array of shape {pixels.shape}")
        channels = pixels.shape[-1]
        if channels in (1, 2):
            grey = np.repeat(pixels[..., :1], 3, axis=-1)
            alpha = pixels[..., 1:2] if channels == 2 else np.ones_like(grey[..., :1])
            pixels = np.concatenate([grey, alpha], axis=-1)
        elif channels == 3:
            pixels = np.concatenate([pixels, np.ones_like(pixels[..., :1])], axis=-1)
        pixels = np.ascontiguousarray(pixels[..., :4], np.float32)
        limit = self.max_texture_size
        while limit is not None and max(pixels.shape[:2]) > limit:
            h, w = pixels.shape[:2]
            h2, w2 = h - h % 2, w - w % 2
            pixels = pixels[:h2, :w2].reshape(h2 // 2, 2, w2 // 2, 2, 4).mean((1, 3))
        return pixels

    def _count_texels(self, raw: bytes, mime: str, what: str) -> None:
        """Adds an image's declared size to the file's texels, before it is decoded."""
        if mime == "image/png":
            # The IHDR chunk comes first: its width and height follow the signature
            # and the chunk's length and type (PNG specification section 11.2.2).
            if len(raw) < 24 or not raw.startswith(_PNG_SIGNATURE):
                raise self._fail(f"{what}: not a PNG file (no signature and header)")
            width, height = struct.unpack_from(">II", raw, 16)
        else:
            from PIL import Image  # imageio's JPEG plugin; reads only the header here

            try:
                with Image.open(_stdio.BytesIO(raw)) as im:
                    width, height = im.size
            except Exception as error:  # Pillow raises OSError, SyntaxError, ...
                raise self._fail(f"{what}: cannot decode JPEG ({error})") from error
        self.texels += width * height
        if self.texels > _MAX_TEXELS:
            raise self._fail(
                f"{what} is {width} x {height} texels: the file's images would need "
                f"{self.texels} texels, more than the {_MAX_TEXELS} read"
            )


# --------------------------------------------------------------------------------------
# Transforms


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    # Unit quaternion (x, y, z, w), glTF's order, to a rotation matrix.
    x, y, z, w = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _local_matrix(f: _File, node: dict[str, Any], path: str) -> np.ndarray:
    matrix = f.get(node, path, "matrix", _MAT4, None)
    if matrix is not None:
        # glTF stores matrices column-major.
        return np.asarray(matrix, np.float64).reshape(4, 4).T
    m = np.eye(4)
    t = np.asarray(f.get(node, path, "translation", _VEC3, [0.0] * 3))
    r = np.asarray(f.get(node, path, "rotation", _VEC4, [0.0, 0.0, 0.0, 1.0]))
    s = np.asarray(f.get(node, path, "scale", _VEC3, [1.0] * 3))
    if not np.abs(r).max() > 0:
        raise f._fail(f"{path}.rotation is {r.tolist()}, not a unit quaternion")
    # Scaled first: the squares of components below 1e-154 would underflow to 0.
    r = r / np.abs(r).max()
    m[:3, :3] = _quat_matrix(r) * s[None, :]
    m[:3, 3] = t
    return m


# --------------------------------------------------------------------------------------
# Materials


def _texture_info(
    f: _File, mat: dict[str, Any], path: str, slot: str
) -> tuple[dict[str, Any], str] | None:
    """A material's textureInfo object at the dotted ``slot`` path, and its path."""
    node: dict[str, Any] | None = mat
    first, _, rest = slot.partition(".")
    if first.startswith("KHR_"):
        ext = f.get(mat, path, "extensions", _OBJECT, {})
        node = f.get(ext, f"{path}.extensions", first, _OBJECT, None)
        path, slot = f"{path}.extensions.{first}", rest
    for key in slot.split("."):
        if node is None:
            return None
        node, path = f.get(node, path, key, _OBJECT, None), f"{path}.{key}"
    return None if node is None else (node, path)


def _extension(
    f: _File, ext: dict[str, Any], path: str, name: str
) -> tuple[dict[str, Any] | None, str]:
    """Extension ``name`` of an object at ``path`` (None if absent), and its path."""
    return f.get(ext, f"{path}.extensions", name, _OBJECT, None), (
        f"{path}.extensions.{name}"
    )


def _materials(f: _File, report: set[str]) -> tuple[dict[str, np.ndarray], list[str]]:
    count = f.count("materials")
    rows: dict[str, list[Any]] = {k: [] for k in _MATERIAL_DEFAULTS}
    names = []
    slots = list(TEXTURE_SLOTS)
    for i in range(count + 1):
        if i < count:
            m, path = f.item("materials", i), f"materials[{i}]"
            names.append(f.get(m, path, "name", _STRING, f"material{i}"))
        else:
            m, path = {}, "(default material)"  # glTF's default material
            names.append("(default)")
        ext = f.get(m, path, "extensions", _OBJECT, {})
        for name in ext:
            if name not in SUPPORTED_EXTENSIONS:
                report.add(name)

        pbr = f.get(m, path, "pbrMetallicRoughness", _OBJECT, None)
        pp = f"{path}.pbrMetallicRoughness"
        row = dict(_MATERIAL_DEFAULTS)
        row["base_color_factor"] = f.get(pbr, pp, "baseColorFactor", _VEC4, [1.0] * 4)
        row["metallic_factor"] = f.get(pbr, pp, "metallicFactor", _NUMBER, 1.0)
        row["roughness_factor"] = f.get(pbr, pp, "roughnessFactor", _NUMBER, 1.0)
        es, ep = _extension(f, ext, path, "KHR_materials_emissive_strength")
        strength = f.get(es, ep, "emissiveStrength", _NON_NEGATIVE, 1.0)
        emissive = f.get(m, path, "emissiveFactor", _VEC3, [0.0] * 3)
        row["emissive_factor"] = [c * strength for c in emissive]
        normal = f.get(m, path, "normalTexture", _OBJECT, None)
        row["normal_scale"] = f.get(
            normal, f"{path}.normalTexture", "scale", _NUMBER, 1.0
        )
        occlusion = f.get(m, path, "occlusionTexture", _OBJECT, None)
        row["occlusion_strength"] = f.get(
            occlusion, f"{path}.occlusionTexture", "strength", _NUMBER, 1.0
        )
        mode = f.get(m, path, "alphaMode", _STRING, "OPAQUE")
        if mode not in ALPHA_MODES:
            raise f._fail(f"{path}: unknown alphaMode {mode!r}; valid: {ALPHA_MODES}")
        row["alpha_mode"] = ALPHA_MODES.index(mode)
        row["alpha_cutoff"] = f.get(m, path, "alphaCutoff", _NON_NEGATIVE, 0.5)
        row["double_sided"] = f.get(m, path, "doubleSided", _BOOL, False)
        ior, ip = _extension(f, ext, path, "KHR_materials_ior")
        row["ior"] = f.get(ior, ip, "ior", _NON_NEGATIVE, 1.5)
        spec, sp = _extension(f, ext, path, "KHR_materials_specular")
        row["specular_factor"] = f.get(spec, sp, "specularFactor", _NUMBER, 1.0)
        row["specular_color_factor"] = f.get(
            spec, sp, "specularColorFactor", _VEC3, [1.0] * 3
        )
        cc, cp = _extension(f, ext, path, "KHR_materials_clearcoat")
        row["clearcoat_factor"] = f.get(cc, cp, "clearcoatFactor", _NUMBER, 0.0)
        row["clearcoat_roughness_factor"] = f.get(
            cc, cp, "clearcoatRoughnessFactor", _NUMBER, 0.0
        )
        sh, shp = _extension(f, ext, path, "KHR_materials_sheen")
        row["sheen_color_factor"] = f.get(sh, shp, "sheenColorFactor", _VEC3, [0.0] * 3)
        row["sheen_roughness_factor"] = f.get(
            sh, shp, "sheenRoughnessFactor", _NUMBER, 0.0
        )
        an, ap = _extension(f, ext, path, "KHR_materials_anisotropy")
        row["anisotropy_strength"] = f.get(an, ap, "anisotropyStrength", _NUMBER, 0.0)
        row["anisotropy_rotation"] = f.get(an, ap, "anisotropyRotation", _NUMBER, 0.0)
        sg, sgp = _extension(f, ext, path, "KHR_materials_pbrSpecularGlossiness")
        row["specular_glossiness"] = sg is not None
        row["diffuse_factor"] = f.get(sg, sgp, "diffuseFactor", _VEC4, [1.0] * 4)
        row["sg_specular_factor"] = f.get(sg, sgp, "specularFactor", _VEC3, [1.0] * 3)
        row["glossiness_factor"] = f.get(sg, sgp, "glossinessFactor", _NUMBER, 1.0)
        texture, texcoord, transform = [], [], []
        for slot in slots:
            found = _texture_info(f, m, path, TEXTURE_SLOTS[slot][0])
            if found is None:
                texture.append(-1)
                texcoord.append(0)
                transform.append(np.eye(3))
                continue
            info, ipath = found
            index = f.get(info, ipath, "index", _INDEX, _REQUIRED)
            f.item("textures", index, f"{ipath}.index")  # checks the index
            info_ext = f.get(info, ipath, "extensions", _OBJECT, {})
            for name in info_ext:
                if name not in SUPPORTED_EXTENSIONS:
                    report.add(name)
            tt = f.get(
                info_ext, f"{ipath}.extensions", "KHR_texture_transform", _OBJECT, None
            )
            tp = f"{ipath}.extensions.KHR_texture_transform"
            coord = f.get(info, ipath, "texCoord", _TEXCOORD, 0)
            if tt is not None:
                coord = f.get(tt, tp, "texCoord", _TEXCOORD, coord)
                transform.append(
                    np.asarray(
                        tex.texture_transform_matrix(
                            offset=tuple(f.get(tt, tp, "offset", _VEC2, [0.0, 0.0])),
                            rotation=f.get(tt, tp, "rotation", _NUMBER, 0.0),
                            scale=tuple(f.get(tt, tp, "scale", _VEC2, [1.0, 1.0])),
                        ),
                        np.float64,
                    )
                )
            else:
                transform.append(np.eye(3))
            texture.append(index)
            texcoord.append(coord)
        row["texture"], row["texcoord"] = texture, texcoord
        row["texture_transform"] = transform
        for k in rows:
            rows[k].append(row[k])
    arrays = {}
    for k, v in rows.items():
        a = np.asarray(v)
        if a.dtype == np.float64:
            # Products (emissive strength times factor) may leave float32's range.
            if not _finite32(a):
                raise f._fail(f"a material's {k} is not finite in float32")
            a = a.astype(np.float32)
        elif a.dtype.kind == "i":
            a = a.astype(np.int32)
        arrays[k] = a
    return arrays, names


_MATERIAL_DEFAULTS: dict[str, Any] = {
    f.name: None for f in dataclasses.fields(SceneMaterials)
}


# --------------------------------------------------------------------------------------
# Geometry


def _triangulate(indices: np.ndarray, mode: int) -> np.ndarray:
    if mode == _TRIANGLES:
        return indices.reshape(-1, 3)
    n = len(indices) - 2
    if n <= 0:
        return np.zeros((0, 3), np.int64)
    k = np.arange(n)
    if mode == _TRIANGLE_STRIP:
        # Every other triangle swaps its first two vertices to keep the winding
        # (glTF 2.0 section 3.7.2.1).
        even = k % 2 == 0
        a = np.where(even, indices[k], indices[k + 1])
        b = np.where(even, indices[k + 1], indices[k])
        return np.stack([a, b, indices[k + 2]], -1)
    return np.stack([np.full(n, indices[0]), indices[k + 1], indices[k + 2]], -1)


def _mesh_primitives(
    f: _File, mesh_index: int, ref: str | None = None
) -> list[tuple[str, dict[str, Any]]]:
    """A mesh's primitives with their JSON paths."""
    mesh = f.item("meshes", mesh_index, ref)
    path = f"meshes[{mesh_index}]"
    f.get(mesh, path, "primitives", _ARRAY, _REQUIRED)
    return f.objects(mesh, path, "primitives")


def _texcoord_set(f: _File, name: str, path: str) -> int | None:
    """The set of a ``TEXCOORD_n`` attribute name (None for other attributes)."""
    if not name.startswith("TEXCOORD_"):
        return None
    match = _TEXCOORD_NAME.fullmatch(name)
    if match is None or int(match.group(1)) >= _MAX_TEXCOORD_SETS:
        raise f._fail(
            f"{path}.{name}: texture coordinate sets are TEXCOORD_0 to "
            f"TEXCOORD_{_MAX_TEXCOORD_SETS - 1}"
        )
    return int(match.group(1))


# Accessor types of the attributes read (glTF 2.0 section 3.7.2.1).
_ATTRIBUTE_TYPES = {
    "POSITION": ("VEC3",),
    "NORMAL": ("VEC3",),
    "TANGENT": ("VEC4",),
    "TEXCOORD": ("VEC2",),
    "COLOR_0": ("VEC3", "VEC4"),
}


def _primitive(
    f: _File, prim: dict[str, Any], path: str, num_sets: int, ignored: set[str]
) -> dict[str, np.ndarray] | None:
    mode = f.get(prim, path, "mode", _INDEX, _TRIANGLES)
    if mode > _TRIANGLE_FAN:
        raise f._fail(f"{path}.mode {mode} is not a glTF primitive mode (0 to 6)")
    if mode not in (_TRIANGLES, _TRIANGLE_STRIP, _TRIANGLE_FAN):
        ignored.add(f"{_MODE_NAMES[mode]} primitives (not triangles)")
        return None
    attrs = f.get(prim, path, "attributes", _OBJECT, _REQUIRED)
    apath = f"{path}.attributes"
    if f.get(prim, path, "targets", _ARRAY, None):
        ignored.add("morph targets")

    def attribute(name: str, count: int | None) -> np.ndarray | None:
        index = f.get(attrs, apath, name, _INDEX, None)
        if index is None:
            return None
        where = f"{apath}.{name}"
        a = f.accessor(index, where)
        kind = f.layout(index, where)[0]
        types = _ATTRIBUTE_TYPES["TEXCOORD" if name.startswith("TEXCOORD") else name]
        if kind not in types:
            raise f._fail(
                f"{where} (accessors[{index}]) is {kind}, not {' or '.join(types)}"
            )
        if count is not None and len(a) != count:
            raise f._fail(
                f"{where} (accessors[{index}]) has {len(a)} elements, POSITION "
                f"has {count}"
            )
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            raise f._fail(
                f"{where} (accessors[{index}]) has NaN or infinite values "
                f"(first at element {int(np.argmin(np.isfinite(a).all(-1)))})"
            )
        return a

    pos = attribute("POSITION", None)
    if pos is None:
        raise f._fail(f"{apath}.POSITION is required")
    count = len(pos)
    pos = pos.astype(np.float64)
    index = f.get(prim, path, "indices", _INDEX, None)
    if index is not None:
        where = f"{path}.indices"
        kind, ctype, normalized = f.layout(index, where)
        if kind != "SCALAR" or ctype not in _INDEX_COMPONENT_TYPES or normalized:
            raise f._fail(
                f"{where} (accessors[{index}]) is {kind} of componentType {ctype}"
                f"{' normalised' if normalized else ''}; indices are SCALAR unsigned "
                f"integers ({', '.join(map(str, _INDEX_COMPONENT_TYPES))})"
            )
        idx = f.accessor(index, where)[:, 0].astype(np.int64)
        if len(idx) and idx.max() >= count:
            raise f._fail(
                f"{where} (accessors[{index}]) has index {idx.max()} at element "
                f"{int(np.argmax(idx))}, out of range for the {count} vertices of "
                "POSITION"
            )
    else:
        where = f"{apath}.POSITION"
        idx = np.arange(count)
    if mode == _TRIANGLES and len(idx) % 3:
        what = "vertices" if index is None else "indices"
        raise f._fail(f"{where}: {len(idx)} {what}, not a multiple of 3 for TRIANGLES")
    tris = _triangulate(idx, mode)
    out: dict[str, Any] = {"positions": pos, "triangles": tris}
    normals = attribute("NORMAL", count)
    out["normals"] = None if normals is None else normals.astype(np.float64)
    tangents = attribute("TANGENT", count)
    out["tangents"] = None if tangents is None else tangents.astype(np.float64)
    sets = np.zeros((num_sets, count, 2))
    for s in range(num_sets):
        uv = attribute(f"TEXCOORD_{s}", count)
        if uv is not None:
            sets[s] = uv
    out["texcoords"] = sets
    colors = np.ones((count, 4))
    c = attribute("COLOR_0", count)
    if c is not None:
        colors[:, : c.shape[1]] = c
    out["colors"] = colors
    if out["normals"] is None:
        # Flat normals (required by the specification): one vertex per corner.
        flat = tris.reshape(-1)
        for key in ("positions", "colors"):
            out[key] = out[key][flat]
        out["texcoords"] = out["texcoords"][:, flat]
        if out["tangents"] is not None:
            out["tangents"] = out["tangents"][flat]
        p = out["positions"].reshape(-1, 3, 3)
        fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        fn /= np.maximum(np.linalg.norm(fn, axis=-1, keepdims=True), 1e-300)
        out["normals"] = np.repeat(fn, 3, axis=0)
        out["triangles"] = np.arange(len(flat)).reshape(-1, 3)
    return out


def _node_forest(f: _File) -> tuple[list[list[int]], list[int | None]]:
    """Each node's children and parent, checked to form a forest.

    glTF 2.0 section 3.5.1: the node hierarchy is a set of disjoint trees, so a
    node is the child of at most one node, listed once, and no node is its own
    ancestor. Checked for every node in one pass over the children lists (and a
    walk from the parentless nodes for cycles), so the depth-first walk of the
    scene visits each node once.
    """
    n = f.count("nodes")
    parent: list[int | None] = [None] * n
    children: list[list[int]] = []
    for i in range(n):
        path = f"nodes[{i}]"
        kids = f.get(f.item("nodes", i), path, "children", _INDICES, [])
        for j, c in enumerate(kids):
            where = f"{path}.children[{j}]"
            if c >= n:
                raise f._fail(
                    f"{where} is {c}: nodes[{c}] does not exist ({n} defined)"
                )
            if c == i:
                raise f._fail(f"{where} is the node itself")
            if parent[c] is not None:
                other = "the same node" if parent[c] == i else f"nodes[{parent[c]}]"
                raise f._fail(
                    f"{where}: nodes[{c}] is already a child of {other}; the node "
                    "hierarchy must be a forest (one parent per node)"
                )
            parent[c] = i
        children.append(kids)
    # With one parent per node, the nodes not reached from the parentless ones are
    # on (or below) a cycle.
    reached = [False] * n
    stack = [i for i in range(n) if parent[i] is None]
    while stack:
        i = stack.pop()
        reached[i] = True
        stack.extend(children[i])
    if not all(reached):
        i = reached.index(False)
        seen: dict[int, int] = {}  # node -> its position on the path up
        while i not in seen:
            seen[i] = len(seen)
            i = parent[i]  # type: ignore[assignment]
        # Parent to child, from the lowest index round to it again.
        cycle = list(seen)[seen[i] :][::-1]
        first = cycle.index(min(cycle))
        cycle = cycle[first:] + cycle[:first]
        names = " -> ".join(f"nodes[{k}]" for k in [*cycle, cycle[0]])
        raise f._fail(f"the node hierarchy has a cycle: {names}")
    return children, parent


# --------------------------------------------------------------------------------------
# The loader


def load_gltf(
    path: str | os.PathLike[str],
    *,
    scene: int | None = None,
    unsupported: str = "warn",
    max_texture_size: int | None = None,
) -> Scene:
    r"""Loads a ``.gltf`` or ``.glb`` file (glTF 2.0) into a :class:`Scene`.

    The container, the JSON document, buffers, accessors and images are parsed,
    checked and decoded here (see the module docstring for what is read and how
    errors are reported). Node transforms are composed down the hierarchy,
    :math:`M_\\text{world} = M_\\text{parent} M_\\text{local}`, with the local matrix
    either ``matrix`` or :math:`T R S`; positions are transformed by
    :math:`M`, normals by :math:`(M^{-1})^T` (then normalised), tangents by
    :math:`M` with their handedness multiplied by :math:`\\operatorname{sign}\\det M`,
    and a mirroring transform (:math:`\\det M < 0`) reverses the triangle winding
    (glTF 2.0 section 3.5.3), so front faces are always counter-clockwise.
    Missing tangents are generated per primitive from the texture coordinate set
    of its material's normal texture (:func:`jaxpbr.raster.texture.generate_tangents`).

    Args:
        path: The file, ``.gltf`` (with its buffers and images beside it or as
            data URIs) or ``.glb``.
        scene: Index of the scene to load; ``None`` takes the file's ``scene``
            (or scene 0).
        unsupported: What to do about extensions used but not supported:
            ``"warn"`` (a ``UserWarning`` naming them) or ``"error"``
            (``ValueError``). Unsupported *required* extensions always raise.
        max_texture_size: If given, textures larger than this many texels on a
            side are box-downsampled by 2 until they fit (to save memory and
            time); ``None`` keeps full resolution.

    Returns:
        The scene, in world space.

    Raises:
        FileNotFoundError: If ``path`` does not exist.
        ValueError: For a bad ``path`` extension or option, a broken, truncated,
            inconsistent or hostile file (the message names the file and the JSON
            path of what is wrong), a scene with no triangles, or unsupported
            extensions as described.

    References:
        The Khronos Group. "glTF 2.0 Specification", version 2.0.1, 2021.
        https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html

    Examples:
        >>> import json, struct, tempfile
        >>> from pathlib import Path
        >>> import numpy as np
        >>> from jaxpbr.gltf import load_gltf
        >>> p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32).tobytes()
        >>> doc = {"asset": {"version": "2.0"}, "scene": 0,
        ...        "scenes": [{"nodes": [0]}],
        ...        "nodes": [{"mesh": 0, "translation": [0, 0, -2]}],
        ...        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        ...        "accessors": [{"bufferView": 0, "componentType": 5126,
        ...                       "count": 3, "type": "VEC3"}],
        ...        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        ...        "buffers": [{"byteLength": 36}]}
        >>> js = json.dumps(doc).encode().ljust(4 * 80, b" ")
        >>> glb = (struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(js) + 8 + 36)
        ...        + struct.pack("<II", len(js), 0x4E4F534A) + js
        ...        + struct.pack("<II", 36, 0x004E4942) + p)
        >>> path = Path(tempfile.mkdtemp()) / "triangle.glb"
        >>> _ = path.write_bytes(glb)
        >>> s = load_gltf(path)
        >>> s.positions[:, 2].tolist(), s.normals[0].tolist(), s.triangles.tolist()
        ([-2.0, -2.0, -2.0], [0.0, 0.0, 1.0], [[0, 1, 2]])
    """
    if unsupported not in ("warn", "error"):
        raise ValueError(f"unsupported must be 'warn' or 'error', got {unsupported!r}")
    if max_texture_size is not None and max_texture_size < 1:
        raise ValueError(f"max_texture_size must be >= 1, got {max_texture_size}")
    if scene is not None and _as_index(scene) is None:
        raise ValueError(f"scene must be an integer >= 0 or None, got {scene!r}")
    f = _File(Path(path), max_texture_size=max_texture_size)
    doc = f.json
    used = tuple(f.get(doc, "", "extensionsUsed", _STRINGS, []))
    required = tuple(f.get(doc, "", "extensionsRequired", _STRINGS, []))
    bad_required = sorted(set(required) - set(SUPPORTED_EXTENSIONS))
    if bad_required:
        raise f._fail(
            f"requires unsupported extension(s) {', '.join(bad_required)}; supported: "
            f"{', '.join(SUPPORTED_EXTENSIONS)}"
        )
    report = {e for e in used if e not in SUPPORTED_EXTENSIONS}
    ignored: set[str] = set()
    animations = f.get(doc, "", "animations", _ARRAY, [])
    if animations:
        ignored.add(f"{len(animations)} animation(s)")
    mat_rows, mat_names = _materials(f, report)
    default_material = len(mat_names) - 1
    mesh_sets = [
        s
        for m in range(f.count("meshes"))
        for p, prim in _mesh_primitives(f, m)
        for name in f.get(prim, p, "attributes", _OBJECT, {})
        if (s := _texcoord_set(f, name, f"{p}.attributes")) is not None
    ]
    num_sets = 1 + max([int(c) for c in mat_rows["texcoord"].reshape(-1)] + mesh_sets)

    children, parent = _node_forest(f)
    num_scenes = f.count("scenes")
    which = _as_index(scene) if scene is not None else None
    if which is None:
        which = f.get(doc, "", "scene", _INDEX, None)
    if which is None and num_scenes:
        which = 0
    roots: list[int] = []
    spath = ""
    if which is not None:
        spath = f"scenes[{which}]"
        roots = f.get(
            f.item("scenes", which, "scene" if scene is None else "scene="),
            spath,
            "nodes",
            _INDICES,
            [],
        )
    listed: set[int] = set()
    for j, root in enumerate(roots):
        where = f"{spath}.nodes[{j}]"
        if root >= len(children):
            raise f._fail(
                f"{where} is {root}: nodes[{root}] does not exist ({len(children)} "
                "defined)"
            )
        if parent[root] is not None:
            raise f._fail(
                f"{where} is nodes[{root}], a child of nodes[{parent[root]}]; a "
                "scene lists root nodes"
            )
        if root in listed:
            raise f._fail(f"{where}: nodes[{root}] is listed twice")
        listed.add(root)

    # Primitive instances (data, world transform, material, node path), counted
    # against _MAX_INSTANCES and _MAX_SCENE_ELEMENTS before any is built.
    instances: list[tuple[dict[str, np.ndarray], np.ndarray, int, str]] = []
    num_vertices = num_triangles = num_instances = 0
    node_names: list[str] = []
    lights_out: list[dict[str, Any]] = []
    cameras_out: list[tuple[np.ndarray, np.ndarray, bool]] = []
    extensions = f.get(doc, "", "extensions", _OBJECT, None)
    punctual = f.get(extensions, "extensions", "KHR_lights_punctual", _OBJECT, None)
    light_defs = f.get(punctual, "extensions.KHR_lights_punctual", "lights", _ARRAY, [])
    prim_cache: dict[str, dict[str, np.ndarray] | None] = {}

    # Depth-first, children in order, iteratively (a hierarchy may be deeper than
    # Python's recursion limit); each node is visited once (_node_forest).
    stack = [(root, np.eye(4)) for root in reversed(roots)]
    while stack:
        index, parent_world = stack.pop()
        node = f.item("nodes", index)
        path = f"nodes[{index}]"
        node_ext = f.get(node, path, "extensions", _OBJECT, {})
        for name in node_ext:
            if name not in SUPPORTED_EXTENSIONS:
                report.add(name)
        with np.errstate(all="ignore"):
            world = parent_world @ _local_matrix(f, node, path)
        if not _finite32(world):
            raise f._fail(f"{path}: its world transform is not finite in float32")
        if f.get(node, path, "skin", _INDEX, None) is not None:
            ignored.add("skins")
        mesh_index = f.get(node, path, "mesh", _INDEX, None)
        if mesh_index is not None:
            for ppath, prim in _mesh_primitives(f, mesh_index, f"{path}.mesh"):
                num_instances += 1
                if num_instances > _MAX_INSTANCES:
                    raise f._fail(
                        f"{path} instances {ppath}: the scene would have more than "
                        f"the {_MAX_INSTANCES} primitive instances read"
                    )
                if ppath not in prim_cache:
                    prim_cache[ppath] = _primitive(f, prim, ppath, num_sets, ignored)
                data = prim_cache[ppath]
                if data is None:
                    continue
                mat = f.get(prim, ppath, "material", _INDEX, None)
                if mat is None:
                    mat = default_material
                elif mat >= default_material:
                    raise f._fail(
                        f"{ppath}.material is {mat}: materials[{mat}] does not "
                        f"exist ({default_material} defined)"
                    )
                num_vertices += len(data["positions"])
                num_triangles += len(data["triangles"])
                if max(num_vertices, num_triangles) > _MAX_SCENE_ELEMENTS:
                    raise f._fail(
                        f"{path} instances {ppath}: the scene would have "
                        f"{num_vertices} vertices and {num_triangles} triangles, "
                        f"more than the {_MAX_SCENE_ELEMENTS} read"
                    )
                instances.append((data, world, mat, path))
                node_names.append(f.get(node, path, "name", _STRING, f"node{index}"))
        cam = f.get(node, path, "camera", _INDEX, None)
        if cam is not None:
            cameras_out.append(_camera(f, cam, world, f"{path}.camera"))
        lp = f"{path}.extensions.KHR_lights_punctual"
        light = f.get(
            f.get(node_ext, f"{path}.extensions", "KHR_lights_punctual", _OBJECT, None),
            lp,
            "light",
            _INDEX,
            None,
        )
        if light is not None:
            if light >= len(light_defs):
                raise f._fail(
                    f"{lp}.light is {light}: KHR_lights_punctual lights[{light}] does "
                    f"not exist ({len(light_defs)} defined)"
                )
            problem = _light_problem(light_defs[light])
            if problem:
                raise f._fail(f"KHR_lights_punctual lights[{light}]: {problem}")
            lights_out.append(_light(light_defs[light], world))
        stack.extend((child, world) for child in reversed(children[index]))

    if report:
        names = ", ".join(sorted(report))
        message = (
            f"{f.path}: unsupported glTF extension(s) {names} (ignored); supported: "
            f"{', '.join(SUPPORTED_EXTENSIONS)}"
        )
        if unsupported == "error":
            raise ValueError(message)
        warnings.warn(message, UserWarning, stacklevel=2)
    if ignored:
        warnings.warn(
            f"{f.path}: not applied: {', '.join(sorted(ignored))}",
            UserWarning,
            stacklevel=2,
        )
    if num_triangles == 0:
        raise f._fail(
            f"no triangles to render: scene {which} instances no triangle mesh "
            "primitive with triangles"
        )

    parts = [
        _instance(f, data, world, mat, mat_rows, num_sets, node_path)
        for data, world, mat, node_path in instances
    ]
    geometry = _merge(parts, mat_rows["double_sided"], num_sets)
    images, lookups = _textures(f, mat_rows)
    blend = tuple(
        n for n, m in zip(mat_names, mat_rows["alpha_mode"], strict=True) if m == 2
    )
    info = SceneInfo(
        path=str(f.path),
        material_names=tuple(mat_names),
        node_names=tuple(node_names),
        lookups=lookups,
        num_single_sided=int(geometry.pop("num_single_sided")),
        extensions_used=used,
        unsupported_extensions=tuple(sorted(report)),
        blend_materials=blend,
        ignored=tuple(sorted(ignored)),
    )
    # jax.device_put, not jnp.asarray: outside a trace, jnp.asarray of a NumPy
    # array runs (and first compiles) a program per shape and dtype, 20-30 ms
    # each, which was most of the loading time of a small asset.
    materials = object.__new__(SceneMaterials)
    for k, v in mat_rows.items():
        object.__setattr__(materials, k, jax.device_put(v))
    out = object.__new__(Scene)
    for k, v in geometry.items():
        object.__setattr__(out, k, jax.device_put(v))
    object.__setattr__(out, "materials", materials)
    object.__setattr__(out, "images", images)
    object.__setattr__(out, "lights", _lights_pytree(lights_out))
    object.__setattr__(out, "cameras", _cameras_pytree(cameras_out))
    object.__setattr__(out, "info", info)
    return out


def _instance(
    f: _File,
    data: dict[str, np.ndarray],
    world: np.ndarray,
    material: int,
    mat_rows: dict[str, np.ndarray],
    num_sets: int,
    path: str,
) -> dict[str, np.ndarray]:
    """One primitive placed in the world: transformed attributes and triangles."""
    slot = list(TEXTURE_SLOTS).index("normal")
    coord = min(int(mat_rows["texcoord"][material, slot]), num_sets - 1)
    m3 = world[:3, :3]
    det = float(np.linalg.det(m3))
    # Normals transform by the inverse transpose, here |det M| (M^-1)^T: the
    # cofactor matrix (columns b x c, c x a, a x b of M's columns a, b, c) times
    # the sign of det M. The same direction once normalised, but without a
    # division, so a nearly singular M gives no infinities, and a singular one
    # still maps normals onto the plane it flattens a mesh into.
    a, b, c = m3.T
    normal_matrix = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], -1)
    normal_matrix *= -1.0 if det < 0 else 1.0
    with np.errstate(all="ignore"):
        pos = data["positions"] @ m3.T + world[:3, 3]
        nrm = data["normals"] @ normal_matrix.T
        nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-300)
    if not _finite32(pos):
        raise f._fail(f"{path}: world-space positions are not finite in float32")
    if not np.isfinite(nrm).all():
        raise f._fail(f"{path}: world-space normals are not finite")
    tangents = data["tangents"]
    if tangents is None:
        # Generated later, for the whole soup at once, in world space.
        tan4 = np.full((len(pos), 4), np.nan)
    else:
        with np.errstate(all="ignore"):
            tan = tangents[:, :3] @ m3.T
            tan /= np.maximum(np.linalg.norm(tan, axis=-1, keepdims=True), 1e-300)
        if not np.isfinite(tan).all():
            raise f._fail(f"{path}: world-space tangents are not finite")
        w = np.where(tangents[:, 3] < 0, -1.0, 1.0) * (1.0 if det >= 0 else -1.0)
        tan4 = np.concatenate([tan, w[:, None]], -1)
    tris = data["triangles"]
    if det < 0:
        tris = tris[:, [0, 2, 1]]
    return {
        "positions": pos,
        "normals": nrm,
        "tangents": tan4,
        "tangent_uv": data["texcoords"][coord],
        "texcoords": data["texcoords"],
        "colors": data["colors"],
        "triangles": tris,
        "material": np.full(len(tris), material),
    }


def _bucket(n: int) -> int:
    size = 1024
    while size < n:
        size *= 4
    return size


def _pad(a: np.ndarray, n: int) -> np.ndarray:
    return np.concatenate([a, np.zeros((n - len(a), *a.shape[1:]), a.dtype)])


def _merge(
    parts: list[dict[str, np.ndarray]], double_sided: np.ndarray, num_sets: int
) -> dict[str, Any]:
    """Concatenates instances; single-sided triangles first, then double-sided."""
    offsets = np.cumsum([0] + [len(p["positions"]) for p in parts[:-1]])
    tris = np.concatenate(
        [p["triangles"] + o for p, o in zip(parts, offsets, strict=False)]
    )
    mats = np.concatenate([p["material"] for p in parts])
    sided = double_sided[mats]
    order = np.argsort(sided, kind="stable")
    positions = np.concatenate([p["positions"] for p in parts]).astype(np.float32)
    normals = np.concatenate([p["normals"] for p in parts]).astype(np.float32)
    tangents = np.concatenate([p["tangents"] for p in parts])
    missing = np.isnan(tangents[:, 0])
    if missing.any():
        # One call for every primitive without TANGENT, on world-space positions
        # and normals (vertices are not shared between primitives, so the merged
        # soup gives each primitive its own tangents).
        uv = np.concatenate([p["tangent_uv"] for p in parts]).astype(np.float32)
        # Padded to a power of 4 vertices and triangles so that assets of similar
        # size share one compilation; padding triangles (0, 0, 0) have zero-length
        # edges, hence zero corner angles, and contribute nothing.
        nv, nt = _bucket(len(positions)), _bucket(len(tris))
        generated = np.asarray(
            _generate_tangents(
                _pad(positions, nv),
                _pad(normals, nv),
                _pad(uv, nv),
                _pad(tris.astype(np.int32), nt),
            )
        )[: len(positions)]
        tangents[missing] = generated[missing]
    return {
        "positions": positions,
        "normals": normals,
        "tangents": tangents.astype(np.float32),
        "texcoords": np.concatenate([p["texcoords"] for p in parts], 1).astype(
            np.float32
        ),
        "colors": np.concatenate([p["colors"] for p in parts]).astype(np.float32),
        "triangles": tris[order].astype(np.int32),
        "triangle_material": mats[order].astype(np.int32),
        "num_single_sided": int((~sided).sum()),
    }


def _textures(
    f: _File, mat_rows: dict[str, np.ndarray]
) -> tuple[tuple[tex.MipChain, ...], tuple[tuple[str, tuple[TextureLookup, ...]], ...]]:
    """Decoded mip chains (one per image and encoding) and each slot's lookups."""
    chains: list[tex.MipChain] = []
    chain_of: dict[tuple[int, str], int] = {}
    lookups = []
    for s, (slot, (_, encoding)) in enumerate(TEXTURE_SLOTS.items()):
        pairs = sorted(
            {
                (int(t), int(c))
                for t, c in zip(
                    mat_rows["texture"][:, s], mat_rows["texcoord"][:, s], strict=True
                )
                if t >= 0
            }
        )
        found = []
        for t, c in pairs:
            texture = f.item("textures", t)
            tpath = f"textures[{t}]"
            source = f.get(texture, tpath, "source", _INDEX, None)
            if source is None:
                raise f._fail(f"{tpath} has no source image")
            key = (source, encoding)
            if key not in chain_of:
                pixels = f.image(source, f"{tpath}.source")
                chain_of[key] = len(chains)
                chains.append(_build_mips(pixels, semantic=_DECODE_SEMANTIC[encoding]))
            index = f.get(texture, tpath, "sampler", _INDEX, None)
            sampler = (
                {} if index is None else f.item("samplers", index, f"{tpath}.sampler")
            )
            spath = f"samplers[{index}]"
            wrap = (
                _sampler_mode(f, sampler, spath, "wrapS", _WRAPS, 10497),
                _sampler_mode(f, sampler, spath, "wrapT", _WRAPS, 10497),
            )
            mag = _sampler_mode(f, sampler, spath, "magFilter", _MAG_FILTERS, 9729)
            # An undefined minFilter is implementation-defined: trilinear here.
            minf = _sampler_mode(f, sampler, spath, "minFilter", _MIN_FILTERS, 9987)
            found.append(
                TextureLookup(
                    texture=t,
                    texcoord=c,
                    chain=chain_of[key],
                    wrap=(str(wrap[0]), str(wrap[1])),
                    filter=minf[0],
                    mag_filter=mag,
                    mip_filter=minf[1],
                )
            )
        if found:
            lookups.append((slot, tuple(found)))
    return tuple(chains), tuple(lookups)


def _sampler_mode(
    f: _File,
    sampler: dict[str, Any],
    path: str,
    key: str,
    table: dict[int, Any],
    default: int,
) -> Any:
    """A sampler's wrap mode or filter, looked up in ``table``."""
    value = f.get(sampler, path, key, _INDEX, default)
    if value not in table:
        raise f._fail(
            f"{path}.{key} {value} is not one of {', '.join(map(str, table))}"
        )
    return table[value]


def _camera(
    f: _File, index: int, world: np.ndarray, ref: str
) -> tuple[np.ndarray, np.ndarray, bool]:
    cam = f.item("cameras", index, ref)
    path = f"cameras[{index}]"
    kind = f.get(cam, path, "type", _STRING, "perspective")
    if kind not in ("perspective", "orthographic"):
        raise f._fail(f"{path}.type {kind!r} is not 'perspective' or 'orthographic'")
    # The view matrix is the inverse of the node's rigid transform (glTF: camera
    # nodes should have no scale; it is removed by normalising the axes).
    rot = world[:3, :3] / np.maximum(np.linalg.norm(world[:3, :3], axis=0), 1e-300)
    view = np.eye(4)
    view[:3, :3] = rot.T
    view[:3, 3] = -rot.T @ world[:3, 3]
    proj = np.zeros((4, 4))
    p = f.get(cam, path, kind, _OBJECT, {})
    pp = f"{path}.{kind}"
    if kind == "orthographic":
        xm = f.get(p, pp, "xmag", _NONZERO, 1.0)
        ym = f.get(p, pp, "ymag", _NONZERO, 1.0)
        n = f.get(p, pp, "znear", _NON_NEGATIVE, 0.0)
        fa = f.get(p, pp, "zfar", _POSITIVE, 1.0)
        if not fa > n:
            raise f._fail(f"{pp}.zfar {fa} must be greater than znear {n}")
        proj[0, 0], proj[1, 1] = 1.0 / xm, 1.0 / ym
        proj[2, 2], proj[2, 3] = 2.0 / (n - fa), (fa + n) / (n - fa)
        proj[3, 3] = 1.0
    else:
        yfov = f.get(p, pp, "yfov", _YFOV, math.pi / 4)
        aspect = f.get(p, pp, "aspectRatio", _POSITIVE, 1.0)
        n = f.get(p, pp, "znear", _POSITIVE, 0.01)
        fa = f.get(p, pp, "zfar", _POSITIVE, n * _INFINITE_FAR_OVER_NEAR)
        if not fa > n:
            raise f._fail(f"{pp}.zfar {fa} must be greater than znear {n}")
        c = 1.0 / math.tan(0.5 * yfov)
        proj[0, 0], proj[1, 1] = c / aspect, c
        proj[2, 2], proj[2, 3] = (fa + n) / (n - fa), 2.0 * fa * n / (n - fa)
        proj[3, 2] = -1.0
    if not (_finite32(view) and _finite32(proj)):
        raise f._fail(f"{path}: its view or projection matrix is not finite in float32")
    return view, proj, kind == "perspective"


def _light_problem(light: Any) -> str | None:
    """What makes a KHR_lights_punctual light invalid (the extension's schema)."""
    if not isinstance(light, dict):
        return f"expected an object, got {type(light).__name__}"
    if light.get("type") not in LIGHT_TYPES:
        return f"unknown light type {light.get('type')!r}"

    def number(d: Any, key: str, default: float) -> float | None:
        if not isinstance(d, dict) or d.get(key) is None:
            return default
        return _as_number(d[key])

    color = light.get("color")
    if color is None:
        color = [1.0, 1.0, 1.0]
    if (
        not isinstance(color, list)
        or len(color) != 3
        or not all((c := _as_number(x)) is not None and 0 <= c <= 1 for x in color)
    ):
        return f"color must be 3 numbers in [0, 1], got {color!r}"
    intensity = number(light, "intensity", 1.0)
    if intensity is None or not intensity >= 0:
        return f"intensity must be a number >= 0, got {light.get('intensity')!r}"
    rng = number(light, "range", math.inf)
    if rng is None or not rng > 0:
        return f"range must be a number > 0 when given, got {light.get('range')!r}"
    if light["type"] == "spot":
        spot = light.get("spot")
        if spot is not None and not isinstance(spot, dict):
            return f"spot must be an object, got {_show(spot)}"
        spot = spot or {}
        inner = number(spot, "innerConeAngle", 0.0)
        outer = number(spot, "outerConeAngle", math.pi / 4)
        if inner is None or outer is None or not 0 <= inner < outer <= math.pi / 2:
            return (
                "spot cone angles must satisfy 0 <= innerConeAngle < "
                f"outerConeAngle <= pi/2, got {spot.get('innerConeAngle')!r}, "
                f"{spot.get('outerConeAngle')!r}"
            )
    return None


def _light(light: dict[str, Any], world: np.ndarray) -> dict[str, Any]:
    """A light placed in the world; ``light`` is valid (:func:`_light_problem`)."""

    def value(d: dict[str, Any] | None, key: str, default: Any) -> Any:
        v = None if d is None else d.get(key)
        return default if v is None else v

    d = -world[:3, 2]
    spot = light.get("spot")
    return {
        "kind": LIGHT_TYPES.index(light["type"]),
        "color": value(light, "color", [1.0, 1.0, 1.0]),
        "intensity": value(light, "intensity", 1.0),
        "range": value(light, "range", math.inf),
        "position": world[:3, 3],
        "direction": d / max(float(np.linalg.norm(d)), 1e-300),
        "inner_cone_angle": value(spot, "innerConeAngle", 0.0),
        "outer_cone_angle": value(spot, "outerConeAngle", math.pi / 4),
    }


def _lights_pytree(lights: list[dict[str, Any]]) -> Lights:
    shapes = {"color": (3,), "position": (3,), "direction": (3,)}
    out = object.__new__(Lights)
    for field in dataclasses.fields(Lights):
        name = field.name
        rows = [row[name] for row in lights]
        dtype = np.int32 if name == "kind" else np.float32
        a = np.asarray(rows, dtype).reshape(len(rows), *shapes.get(name, ()))
        object.__setattr__(out, name, jax.device_put(a))
    return out


def _cameras_pytree(cams: list[tuple[np.ndarray, np.ndarray, bool]]) -> Cameras:
    out = object.__new__(Cameras)
    n = len(cams)
    object.__setattr__(
        out,
        "view",
        jax.device_put(np.asarray([c[0] for c in cams], np.float32).reshape(n, 4, 4)),
    )
    object.__setattr__(
        out,
        "projection",
        jax.device_put(np.asarray([c[1] for c in cams], np.float32).reshape(n, 4, 4)),
    )
    object.__setattr__(
        out,
        "perspective",
        jax.device_put(np.asarray([c[2] for c in cams], bool).reshape(n)),
    )
    return out
