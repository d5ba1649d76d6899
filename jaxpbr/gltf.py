r"""glTF 2.0 assets: :func:`load_gltf` reads a glTF file into a :class:`Scene`.

The scene is a pytree of arrays that :func:`jaxpbr.raster.rasterize_scene` and
:func:`jaxpbr.raster.build_scene_gbuffer` consume directly: one triangle soup of
every mesh primitive instanced by the scene's node hierarchy, **world-space**
transforms applied (positions, normals, tangents), with a per-triangle material
index; per-material factors and texture references (:class:`SceneMaterials`);
textures as linear RGBA mip chains (:class:`jaxpbr.texture.MipChain`, built once
at load); punctual lights (:class:`Lights`) and cameras (:class:`Cameras`) in world
space. Everything that is not an array (names, samplers, which textures each
material slot uses) is static metadata (:class:`SceneInfo`), so ``jax.jit`` of a
function of a scene retraces only for a different asset.

**Conventions.** glTF's: metres, right-handed, +Y up, a camera looks down its
local -Z, a light shines down its local -Z; texture coordinates have ``(0, 0)`` at
the top-left of the image (:mod:`jaxpbr.texture`). Colours are linear Rec.709:
the base colour, emissive and other colour textures are sRGB-decoded once at load
by :func:`jaxpbr.color.decode_texture`, before their mip chains are built;
vertex colours and factors are linear already (glTF 2.0 section 3.9).

**What is read.** The default scene (or ``scene=``), nodes with ``matrix`` or
TRS, meshes and primitives (indexed or not; triangles, strips and fans), the
attributes ``POSITION``, ``NORMAL`` (flat normals when absent, as the
specification requires), ``TANGENT`` (generated with
:func:`jaxpbr.texture.generate_tangents` when absent), ``TEXCOORD_n`` and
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
recorded in :attr:`SceneInfo.unsupported_extensions`. A broken file (bad GLB
header or chunk, invalid JSON, an accessor or buffer view outside its buffer, an
index out of range, a missing buffer or image) raises ``ValueError`` naming the
file and what is wrong.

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
import struct
import tempfile
import urllib.parse
import warnings
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from jaxpbr import io as jio
from jaxpbr import texture as tex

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


def _register(cls: type, static: tuple[str, ...] = ()) -> type:
    """Pytree registration: array fields are children, ``static`` ones metadata."""
    names = [f.name for f in dataclasses.fields(cls)]
    children = [n for n in names if n not in static]

    def flatten_with_keys(obj: Any) -> tuple[list[tuple[Any, Any]], Any]:
        return [
            (jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in children
        ], tuple(getattr(obj, n) for n in static)

    def flatten(obj: Any) -> tuple[list[Any], Any]:
        return [getattr(obj, n) for n in children], tuple(
            getattr(obj, n) for n in static
        )

    def unflatten(aux: Any, values: Any) -> Any:
        # Bypasses __init__ (and the runtime shape checks of the test hook): JAX
        # rebuilds pytrees with tracers, None or sentinels as leaves.
        obj: Any = object.__new__(cls)
        for name, value in zip(children, values, strict=True):
            object.__setattr__(obj, name, value)
        for name, value in zip(static, aux, strict=True):
            object.__setattr__(obj, name, value)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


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
            (:func:`jaxpbr.texture.texture_transform_matrix`; identity without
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


_register(SceneMaterials)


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


_register(Lights)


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


_register(Cameras)


@dataclasses.dataclass(frozen=True)
class TextureLookup:
    """One texture a material slot samples: which texture, set, chain and sampler.

    Attributes:
        texture: glTF texture index.
        texcoord: Texture coordinate set.
        chain: Index into :attr:`Scene.images` of the decoded mip chain.
        wrap: Wrap modes ``(s, t)`` (:data:`jaxpbr.texture.WRAP_MODES`).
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


_register(Scene, static=("info",))


# --------------------------------------------------------------------------------------
# File access


def _val(d: dict[str, Any] | None, key: str, default: Any) -> Any:
    if d is None:
        return default
    v = d.get(key)
    return default if v is None else v


class _File:
    """The JSON document and binary buffers of one glTF file, with checked access."""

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
        blob = self._check_glb(data) if suffix == ".glb" else None
        import pygltflib  # A dependency of this module only; imported when used.

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                if suffix == ".glb":
                    doc = pygltflib.GLTF2.load_from_bytes(data)
                else:
                    doc = pygltflib.GLTF2.from_json(data.decode("utf-8"))
        except (ValueError, KeyError, TypeError, UnicodeDecodeError) as error:
            raise ValueError(f"{path}: not a valid glTF document ({error})") from error
        if doc is None:
            raise ValueError(f"{path}: not a valid glTF document")
        self.json: dict[str, Any] = json.loads(doc.to_json())
        version = str(_val(self.json.get("asset"), "version", ""))
        if not version.startswith("2."):
            raise ValueError(f"{path}: asset.version is {version!r}, not glTF 2.x")
        self.blob = blob
        self.buffers: dict[int, bytes] = {}

    def _fail(self, what: str) -> ValueError:
        return ValueError(f"{self.path}: {what}")

    def _check_glb(self, data: bytes) -> bytes | None:
        """Validates the GLB container and returns its BIN chunk (or None)."""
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
        try:
            json.loads(chunks[0][1].decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise self._fail(f"GLB JSON chunk is not valid JSON ({error})") from error
        for kind, payload in chunks[1:]:
            if kind == _GLB_BIN:
                return payload
        return None

    def item(self, kind: str, index: Any) -> dict[str, Any]:
        items = self.json.get(kind) or []
        if not isinstance(index, int) or not 0 <= index < len(items):
            raise self._fail(f"{kind}[{index}] does not exist ({len(items)} defined)")
        return items[index]

    def _uri_bytes(self, uri: str, what: str) -> bytes:
        if uri.startswith("data:"):
            header, _, payload = uri.partition(",")
            if not header.endswith(";base64"):
                raise self._fail(f"{what}: data URI is not base64")
            try:
                return base64.b64decode(payload, validate=True)
            except ValueError as error:
                raise self._fail(f"{what}: bad base64 data URI ({error})") from error
        file = self.path.parent / urllib.parse.unquote(uri)
        if not file.is_file():
            raise self._fail(f"{what}: file {uri!r} not found next to the asset")
        return file.read_bytes()

    def buffer(self, index: int) -> bytes:
        if index not in self.buffers:
            b = self.item("buffers", index)
            uri = b.get("uri")
            if uri is None:
                if index != 0 or self.blob is None:
                    raise self._fail(
                        f"buffers[{index}] has no uri and no GLB BIN chunk"
                    )
                data = self.blob
            else:
                data = self._uri_bytes(uri, f"buffers[{index}]")
            need = int(_val(b, "byteLength", 0))
            if len(data) < need:
                raise self._fail(
                    f"buffers[{index}] is truncated: {len(data)} bytes, byteLength "
                    f"is {need}"
                )
            self.buffers[index] = data
        return self.buffers[index]

    def buffer_view(self, index: int) -> tuple[bytes, int, int, int | None]:
        """(buffer bytes, start, length, byteStride) of a buffer view, checked."""
        bv = self.item("bufferViews", index)
        data = self.buffer(int(_val(bv, "buffer", -1)))
        start = int(_val(bv, "byteOffset", 0))
        length = int(_val(bv, "byteLength", 0))
        if start + length > len(data):
            raise self._fail(
                f"bufferViews[{index}] spans bytes [{start}, {start + length}) of a "
                f"{len(data)}-byte buffer"
            )
        return data, start, length, bv.get("byteStride")

    def accessor(self, index: int) -> np.ndarray:
        """An accessor as a float32/int array (count, components), normalised."""
        acc = self.item("accessors", index)
        what = f"accessors[{index}]"
        dtype: Any = _COMPONENT_DTYPES.get(int(_val(acc, "componentType", 0)))
        size = _TYPE_SIZES.get(str(acc.get("type")))
        if dtype is None or size is None:
            raise self._fail(
                f"{what}: unknown componentType {acc.get('componentType')} or type "
                f"{acc.get('type')!r}"
            )
        count = int(_val(acc, "count", 0))
        itemsize = np.dtype(dtype).itemsize
        if acc.get("bufferView") is None:
            out = np.zeros((count, size), dtype)
        else:
            data, start, length, stride = self.buffer_view(acc["bufferView"])
            offset = int(_val(acc, "byteOffset", 0))
            element = size * itemsize
            stride = int(stride or element)
            end = offset + stride * (count - 1) + element if count else offset
            if end > length:
                raise self._fail(
                    f"{what} reads bytes [{offset}, {end}) of bufferViews"
                    f"[{acc['bufferView']}], which has {length}"
                )
            out = np.ndarray(
                (count, size),
                dtype,
                buffer=data,
                offset=start + offset,
                strides=(stride, itemsize),
            ).copy()
        sparse = acc.get("sparse")
        if sparse is not None:
            out = self._apply_sparse(out, sparse, what, size)
        if acc.get("normalized"):
            if dtype == np.float32 or dtype == np.uint32:
                raise self._fail(f"{what}: normalized with componentType {dtype}")
            info = np.iinfo(dtype)
            # glTF 2.0 section 3.11: unsigned c / max, signed max(c / max, -1).
            return np.maximum(out.astype(np.float32) / info.max, -1.0)
        return out

    def _apply_sparse(
        self, out: np.ndarray, sparse: dict[str, Any], what: str, size: int
    ) -> np.ndarray:
        count = int(sparse.get("count", 0))
        ind, val = sparse.get("indices") or {}, sparse.get("values") or {}
        idt = _COMPONENT_DTYPES.get(int(_val(ind, "componentType", 0)))
        if idt is None or ind.get("bufferView") is None:
            raise self._fail(f"{what}: sparse indices are malformed")
        arrays = []
        for part, dt, comps in ((ind, idt, 1), (val, out.dtype, size)):
            data, start, length, _ = self.buffer_view(part["bufferView"])
            off = int(_val(part, "byteOffset", 0))
            nbytes = count * comps * np.dtype(dt).itemsize
            if off + nbytes > length:
                raise self._fail(f"{what}: sparse data past its buffer view")
            arrays.append(
                np.frombuffer(data, dt, count * comps, start + off).reshape(
                    count, comps
                )
            )
        idx = arrays[0][:, 0].astype(np.int64)
        if count and (idx.max() >= out.shape[0]):
            raise self._fail(f"{what}: sparse index {idx.max()} >= count")
        out = out.copy()
        out[idx] = arrays[1]
        return out

    def image(self, index: int) -> np.ndarray:
        """Decoded image as float32 (height, width, 4) in [0, 1], not colour-decoded."""
        img = self.item("images", index)
        what = f"images[{index}]"
        mime = img.get("mimeType")
        if img.get("bufferView") is not None:
            data, start, length, _ = self.buffer_view(img["bufferView"])
            raw = data[start : start + length]
        elif img.get("uri") is not None:
            uri = img["uri"]
            if uri.startswith("data:"):
                mime = uri[5:].split(";")[0].split(",")[0] or mime
            elif mime is None:
                mime = {
                    ".png": "image/png",
                    ".jpg": "image/jpeg",
                    ".jpeg": "image/jpeg",
                }.get(Path(uri).suffix.lower())
            raw = self._uri_bytes(uri, what)
        else:
            raise self._fail(f"{what} has neither bufferView nor uri")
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
        elif mime == "image/jpeg":
            # JPEG: jaxpbr.io.read_image has no JPEG reader; imageio's Pillow plugin
            # decodes 8-bit baseline and progressive JPEG.
            import imageio.v3 as iio

            try:
                pixels = np.asarray(iio.imread(_stdio.BytesIO(raw)), np.float32) / 255.0
            except Exception as error:  # Pillow raises OSError, SyntaxError, ...
                raise self._fail(f"{what}: cannot decode JPEG ({error})") from error
        else:
            raise self._fail(f"{what}: unsupported image type {mime!r}")
        if pixels.ndim == 2:
            pixels = pixels[:, :, None]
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


def _local_matrix(node: dict[str, Any]) -> np.ndarray:
    if node.get("matrix") is not None:
        # glTF stores matrices column-major.
        return np.asarray(node["matrix"], np.float64).reshape(4, 4).T
    m = np.eye(4)
    t = np.asarray(_val(node, "translation", [0.0, 0.0, 0.0]), np.float64)
    r = np.asarray(_val(node, "rotation", [0.0, 0.0, 0.0, 1.0]), np.float64)
    s = np.asarray(_val(node, "scale", [1.0, 1.0, 1.0]), np.float64)
    m[:3, :3] = _quat_matrix(r) * s[None, :]
    m[:3, 3] = t
    return m


# --------------------------------------------------------------------------------------
# Materials


def _texture_info(mat: dict[str, Any], path: str) -> dict[str, Any] | None:
    node: Any = mat
    first, _, rest = path.partition(".")
    if first.startswith("KHR_"):
        node = (mat.get("extensions") or {}).get(first)
        path = rest
    for key in path.split("."):
        node = None if node is None else node.get(key)
    return node


def _materials(f: _File, report: set[str]) -> tuple[dict[str, np.ndarray], list[str]]:
    mats = list(f.json.get("materials") or [])
    names = [str(_val(m, "name", f"material{i}")) for i, m in enumerate(mats)]
    mats.append({})  # glTF's default material
    names.append("(default)")
    rows: dict[str, list[Any]] = {k: [] for k in _MATERIAL_DEFAULTS}
    slots = list(TEXTURE_SLOTS)
    for m in mats:
        ext = m.get("extensions") or {}
        for name in ext:
            if name not in SUPPORTED_EXTENSIONS:
                report.add(name)
        pbr = m.get("pbrMetallicRoughness") or {}
        row = dict(_MATERIAL_DEFAULTS)
        row["base_color_factor"] = _val(pbr, "baseColorFactor", [1.0] * 4)
        row["metallic_factor"] = _val(pbr, "metallicFactor", 1.0)
        row["roughness_factor"] = _val(pbr, "roughnessFactor", 1.0)
        strength = _val(
            ext.get("KHR_materials_emissive_strength"), "emissiveStrength", 1.0
        )
        row["emissive_factor"] = [
            c * strength for c in _val(m, "emissiveFactor", [0.0] * 3)
        ]
        row["normal_scale"] = _val(m.get("normalTexture"), "scale", 1.0)
        row["occlusion_strength"] = _val(m.get("occlusionTexture"), "strength", 1.0)
        mode = _val(m, "alphaMode", "OPAQUE")
        if mode not in ALPHA_MODES:
            raise f._fail(f"unknown alphaMode {mode!r}; valid: {ALPHA_MODES}")
        row["alpha_mode"] = ALPHA_MODES.index(mode)
        row["alpha_cutoff"] = _val(m, "alphaCutoff", 0.5)
        row["double_sided"] = bool(_val(m, "doubleSided", False))
        row["ior"] = _val(ext.get("KHR_materials_ior"), "ior", 1.5)
        spec = ext.get("KHR_materials_specular")
        row["specular_factor"] = _val(spec, "specularFactor", 1.0)
        row["specular_color_factor"] = _val(spec, "specularColorFactor", [1.0] * 3)
        cc = ext.get("KHR_materials_clearcoat")
        row["clearcoat_factor"] = _val(cc, "clearcoatFactor", 0.0)
        row["clearcoat_roughness_factor"] = _val(cc, "clearcoatRoughnessFactor", 0.0)
        sh = ext.get("KHR_materials_sheen")
        row["sheen_color_factor"] = _val(sh, "sheenColorFactor", [0.0] * 3)
        row["sheen_roughness_factor"] = _val(sh, "sheenRoughnessFactor", 0.0)
        an = ext.get("KHR_materials_anisotropy")
        row["anisotropy_strength"] = _val(an, "anisotropyStrength", 0.0)
        row["anisotropy_rotation"] = _val(an, "anisotropyRotation", 0.0)
        sg = ext.get("KHR_materials_pbrSpecularGlossiness")
        row["specular_glossiness"] = sg is not None
        row["diffuse_factor"] = _val(sg, "diffuseFactor", [1.0] * 4)
        row["sg_specular_factor"] = _val(sg, "specularFactor", [1.0] * 3)
        row["glossiness_factor"] = _val(sg, "glossinessFactor", 1.0)
        texture, texcoord, transform = [], [], []
        for slot in slots:
            info = _texture_info(m, TEXTURE_SLOTS[slot][0])
            if info is None:
                texture.append(-1)
                texcoord.append(0)
                transform.append(np.eye(3))
                continue
            index = info.get("index")
            f.item("textures", index)  # checks the index
            assert isinstance(index, int)
            for name in info.get("extensions") or {}:
                if name not in SUPPORTED_EXTENSIONS:
                    report.add(name)
            tt = (info.get("extensions") or {}).get("KHR_texture_transform")
            coord = int(_val(info, "texCoord", 0))
            if tt is not None:
                coord = int(_val(tt, "texCoord", coord))
                transform.append(
                    np.asarray(
                        tex.texture_transform_matrix(
                            offset=tuple(float(x) for x in _val(tt, "offset", [0, 0])),
                            rotation=float(_val(tt, "rotation", 0.0)),
                            scale=tuple(float(x) for x in _val(tt, "scale", [1, 1])),
                        ),
                        np.float64,
                    )
                )
            else:
                transform.append(np.eye(3))
            texture.append(int(index))
            texcoord.append(coord)
        row["texture"], row["texcoord"] = texture, texcoord
        row["texture_transform"] = transform
        for k in rows:
            rows[k].append(row[k])
    arrays = {}
    for k, v in rows.items():
        a = np.asarray(v)
        if a.dtype == np.float64:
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
        return indices[: len(indices) // 3 * 3].reshape(-1, 3)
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


def _primitive(
    f: _File, prim: dict[str, Any], mesh_index: int, num_sets: int, ignored: set[str]
) -> dict[str, np.ndarray] | None:
    attrs = prim.get("attributes") or {}
    mode = int(_val(prim, "mode", _TRIANGLES))
    if mode not in (_TRIANGLES, _TRIANGLE_STRIP, _TRIANGLE_FAN):
        ignored.add(f"{_MODE_NAMES.get(mode, mode)} primitives (not triangles)")
        return None
    if "POSITION" not in attrs or attrs["POSITION"] is None:
        raise f._fail(f"meshes[{mesh_index}] has a primitive without POSITION")
    if prim.get("targets"):
        ignored.add("morph targets")
    pos = f.accessor(attrs["POSITION"]).astype(np.float64)
    count = len(pos)
    if prim.get("indices") is not None:
        idx = f.accessor(prim["indices"])[:, 0].astype(np.int64)
        if len(idx) and (idx.max() >= count or idx.min() < 0):
            raise f._fail(
                f"meshes[{mesh_index}]: index {idx.max()} out of range for {count} "
                "vertices"
            )
    else:
        idx = np.arange(count)
    tris = _triangulate(idx, mode)
    out: dict[str, Any] = {"positions": pos, "triangles": tris}
    out["normals"] = (
        f.accessor(attrs["NORMAL"]).astype(np.float64)
        if attrs.get("NORMAL") is not None
        else None
    )
    out["tangents"] = (
        f.accessor(attrs["TANGENT"]).astype(np.float64)
        if attrs.get("TANGENT") is not None
        else None
    )
    sets = np.zeros((num_sets, count, 2))
    for s in range(num_sets):
        key = f"TEXCOORD_{s}"
        if attrs.get(key) is not None:
            sets[s] = f.accessor(attrs[key])[:, :2]
    out["texcoords"] = sets
    colors = np.ones((count, 4))
    if attrs.get("COLOR_0") is not None:
        c = f.accessor(attrs["COLOR_0"]).astype(np.float64)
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

    The container and JSON are parsed by pygltflib; buffers, accessors and images
    are decoded and checked here (see the module docstring for what is read and
    how errors are reported). Node transforms are composed down the hierarchy,
    :math:`M_\\text{world} = M_\\text{parent} M_\\text{local}`, with the local matrix
    either ``matrix`` or :math:`T R S`; positions are transformed by
    :math:`M`, normals by :math:`(M^{-1})^T` (then normalised), tangents by
    :math:`M` with their handedness multiplied by :math:`\\operatorname{sign}\\det M`,
    and a mirroring transform (:math:`\\det M < 0`) reverses the triangle winding
    (glTF 2.0 section 3.5.3), so front faces are always counter-clockwise.
    Missing tangents are generated per primitive from the texture coordinate set
    of its material's normal texture (:func:`jaxpbr.texture.generate_tangents`).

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
        ValueError: For a bad ``path`` extension or option, a broken, truncated or
            inconsistent file (the message names the part), or unsupported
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
    f = _File(Path(path), max_texture_size=max_texture_size)
    doc = f.json
    used = tuple(doc.get("extensionsUsed") or ())
    required = tuple(doc.get("extensionsRequired") or ())
    bad_required = sorted(set(required) - set(SUPPORTED_EXTENSIONS))
    if bad_required:
        raise f._fail(
            f"requires unsupported extension(s) {', '.join(bad_required)}; supported: "
            f"{', '.join(SUPPORTED_EXTENSIONS)}"
        )
    report = {e for e in used if e not in SUPPORTED_EXTENSIONS}
    ignored: set[str] = set()
    if doc.get("animations"):
        ignored.add(f"{len(doc['animations'])} animation(s)")
    mat_rows, mat_names = _materials(f, report)
    default_material = len(mat_names) - 1
    num_sets = 1 + max(
        [int(c) for c in mat_rows["texcoord"].reshape(-1)]
        + [
            int(k.split("_")[1])
            for m in doc.get("meshes") or []
            for p in m.get("primitives") or []
            for k in (p.get("attributes") or {})
            if k.startswith("TEXCOORD_")
        ]
    )

    scenes = doc.get("scenes") or []
    which = scene if scene is not None else _val(doc, "scene", 0)
    roots = f.item("scenes", which).get("nodes") or [] if scenes else []

    parts: list[dict[str, np.ndarray]] = []
    node_names: list[str] = []
    lights_out: list[dict[str, Any]] = []
    cameras_out: list[tuple[np.ndarray, np.ndarray, bool]] = []
    light_defs = ((doc.get("extensions") or {}).get("KHR_lights_punctual") or {}).get(
        "lights"
    ) or []
    prim_cache: dict[tuple[int, int], dict[str, np.ndarray] | None] = {}

    def visit(index: int, parent: np.ndarray, depth: int) -> None:
        if depth > len(doc.get("nodes") or []):
            raise f._fail("the node hierarchy has a cycle")
        node = f.item("nodes", index)
        for name in node.get("extensions") or {}:
            if name not in SUPPORTED_EXTENSIONS:
                report.add(name)
        world = parent @ _local_matrix(node)
        if node.get("skin") is not None:
            ignored.add("skins")
        if node.get("mesh") is not None:
            mesh_index = node["mesh"]
            mesh = f.item("meshes", mesh_index)
            for k, prim in enumerate(mesh.get("primitives") or []):
                key = (mesh_index, k)
                if key not in prim_cache:
                    prim_cache[key] = _primitive(f, prim, mesh_index, num_sets, ignored)
                data = prim_cache[key]
                if data is None:
                    continue
                mat = prim.get("material")
                if mat == default_material:
                    raise f._fail(f"meshes[{mesh_index}] uses material {mat}: none")
                mat = default_material if mat is None else mat
                if not isinstance(mat, int) or not 0 <= mat <= default_material:
                    raise f._fail(f"meshes[{mesh_index}] uses material {mat}: none")
                parts.append(_instance(data, world, mat, mat_rows, num_sets))
                node_names.append(str(_val(node, "name", f"node{index}")))
        cam = node.get("camera")
        if cam is not None:
            cameras_out.append(_camera(f.item("cameras", cam), world))
        light = ((node.get("extensions") or {}).get("KHR_lights_punctual") or {}).get(
            "light"
        )
        if light is not None:
            if not isinstance(light, int) or not 0 <= light < len(light_defs):
                raise f._fail(f"nodes[{index}] uses KHR_lights_punctual light {light}")
            problem = _light_problem(light_defs[light])
            if problem:
                raise f._fail(f"KHR_lights_punctual lights[{light}]: {problem}")
            lights_out.append(_light(light_defs[light], world))
        for child in node.get("children") or []:
            visit(child, world, depth + 1)

    for root in roots:
        visit(root, np.eye(4), 0)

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
    data: dict[str, np.ndarray],
    world: np.ndarray,
    material: int,
    mat_rows: dict[str, np.ndarray],
    num_sets: int,
) -> dict[str, np.ndarray]:
    """One primitive placed in the world: transformed attributes and triangles."""
    slot = list(TEXTURE_SLOTS).index("normal")
    coord = min(int(mat_rows["texcoord"][material, slot]), num_sets - 1)
    m3 = world[:3, :3]
    det = float(np.linalg.det(m3))
    normal_matrix = np.linalg.inv(m3).T if det != 0 else m3
    pos = data["positions"] @ m3.T + world[:3, 3]
    nrm = data["normals"] @ normal_matrix.T
    nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-300)
    tangents = data["tangents"]
    if tangents is None:
        # Generated later, for the whole soup at once, in world space.
        tan4 = np.full((len(pos), 4), np.nan)
    else:
        tan = tangents[:, :3] @ m3.T
        tan /= np.maximum(np.linalg.norm(tan, axis=-1, keepdims=True), 1e-300)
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
    if not parts:
        empty = np.zeros((0, 3))
        return {
            "positions": empty,
            "normals": empty,
            "tangents": np.zeros((0, 4)),
            "texcoords": np.zeros((num_sets, 0, 2)),
            "colors": np.zeros((0, 4)),
            "triangles": np.zeros((0, 3), np.int32),
            "triangle_material": np.zeros((0,), np.int32),
            "num_single_sided": 0,
        }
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
            source = texture.get("source")
            if source is None:
                raise f._fail(f"textures[{t}] has no source image")
            key = (int(source), encoding)
            if key not in chain_of:
                pixels = f.image(int(source))
                chain_of[key] = len(chains)
                chains.append(_build_mips(pixels, semantic=_DECODE_SEMANTIC[encoding]))
            sampler = (
                f.item("samplers", texture["sampler"])
                if texture.get("sampler") is not None
                else {}
            )
            wrap = (
                _WRAPS.get(_val(sampler, "wrapS", 10497)),
                _WRAPS.get(_val(sampler, "wrapT", 10497)),
            )
            if None in wrap:
                raise f._fail(f"samplers of textures[{t}]: unknown wrap mode")
            mag = _MAG_FILTERS.get(_val(sampler, "magFilter", 9729))
            # An undefined minFilter is implementation-defined: trilinear here.
            minf = _MIN_FILTERS.get(_val(sampler, "minFilter", 9987))
            if mag is None or minf is None:
                raise f._fail(f"samplers of textures[{t}]: unknown filter")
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


def _camera(
    cam: dict[str, Any], world: np.ndarray
) -> tuple[np.ndarray, np.ndarray, bool]:
    # The view matrix is the inverse of the node's rigid transform (glTF: camera
    # nodes should have no scale; it is removed by normalising the axes).
    rot = world[:3, :3] / np.maximum(np.linalg.norm(world[:3, :3], axis=0), 1e-300)
    view = np.eye(4)
    view[:3, :3] = rot.T
    view[:3, 3] = -rot.T @ world[:3, 3]
    proj = np.zeros((4, 4))
    if cam.get("type") == "orthographic":
        o = cam.get("orthographic") or {}
        xm, ym = float(_val(o, "xmag", 1.0)), float(_val(o, "ymag", 1.0))
        n, fa = float(_val(o, "znear", 0.0)), float(_val(o, "zfar", 1.0))
        proj[0, 0], proj[1, 1] = 1.0 / xm, 1.0 / ym
        proj[2, 2], proj[2, 3] = 2.0 / (n - fa), (fa + n) / (n - fa)
        proj[3, 3] = 1.0
        return view, proj, False
    p = cam.get("perspective") or {}
    yfov = float(_val(p, "yfov", math.pi / 4))
    aspect = float(_val(p, "aspectRatio", 1.0))
    n = float(_val(p, "znear", 0.01))
    fa = float(_val(p, "zfar", n * _INFINITE_FAR_OVER_NEAR))
    c = 1.0 / math.tan(0.5 * yfov)
    proj[0, 0], proj[1, 1] = c / aspect, c
    proj[2, 2], proj[2, 3] = (fa + n) / (n - fa), 2.0 * fa * n / (n - fa)
    proj[3, 2] = -1.0
    return view, proj, True


def _light_problem(light: Any) -> str | None:
    """What makes a KHR_lights_punctual light invalid (the extension's schema)."""
    if not isinstance(light, dict):
        return f"expected an object, got {type(light).__name__}"
    if light.get("type") not in LIGHT_TYPES:
        return f"unknown light type {light.get('type')!r}"

    def number(d: dict[str, Any], key: str, default: float) -> float | None:
        v = _val(d, key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return None
        return float(v)

    color = _val(light, "color", [1.0, 1.0, 1.0])
    if (
        not isinstance(color, list)
        or len(color) != 3
        or not all(isinstance(c, (int, float)) and 0 <= c <= 1 for c in color)
    ):
        return f"color must be 3 numbers in [0, 1], got {color!r}"
    intensity = number(light, "intensity", 1.0)
    if intensity is None or not intensity >= 0:
        return f"intensity must be a number >= 0, got {light.get('intensity')!r}"
    rng = number(light, "range", math.inf)
    if rng is None or not rng > 0:
        return f"range must be a number > 0 when given, got {light.get('range')!r}"
    if light["type"] == "spot":
        spot = light.get("spot") or {}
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
    kind = light.get("type")
    if kind not in LIGHT_TYPES:
        raise ValueError(f"KHR_lights_punctual: unknown light type {kind!r}")
    d = -world[:3, 2]
    spot = light.get("spot") or {}
    return {
        "kind": LIGHT_TYPES.index(kind),
        "color": _val(light, "color", [1.0, 1.0, 1.0]),
        "intensity": _val(light, "intensity", 1.0),
        "range": _val(light, "range", math.inf),
        "position": world[:3, 3],
        "direction": d / max(float(np.linalg.norm(d)), 1e-300),
        "inner_cone_angle": _val(spot, "innerConeAngle", 0.0),
        "outer_cone_angle": _val(spot, "outerConeAngle", math.pi / 4),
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
