r"""glTF 2.0 assets: :func:`load_gltf` reads a glTF file into a :class:`Scene`.

The scene is a pytree of arrays that :func:`jaxpbr.render.rasterize_scene` and
:func:`jaxpbr.render.build_scene_gbuffer` consume directly: one triangle soup of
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

**Where things are** (the layers in import order; every public name is
re-exported here):

* ``_scene``: the scene pytree and its parts (:class:`Scene`,
  :class:`SceneMaterials`, :class:`Lights`, :class:`Cameras`,
  :class:`TextureLookup`, :class:`SceneInfo`) and what the loader reads
  (:data:`SUPPORTED_EXTENSIONS`, :data:`ALPHA_MODES`, :data:`LIGHT_TYPES`,
  :data:`TEXTURE_SLOTS`);
* ``_json``: checked access to one file (the GLB container, strict JSON, typed
  fields, accessors, buffer views, images) and the allocation limits;
* ``_materials``: the material table (factors, texture slots, extensions);
* ``_meshes``: primitives to triangles with their attributes, node transforms and
  the node forest;
* ``_load``: :func:`load_gltf`, which instances the primitives into one triangle
  soup and builds the textures, lights and cameras.

References:
    The Khronos Group. "glTF 2.0 Specification", version 2.0.1, 2021.
    https://registry.khronos.org/glTF/specs/2.0/glTF-2.0.html

    The Khronos Group. glTF 2.0 extensions KHR_materials_clearcoat, _sheen,
    _anisotropy, _ior, _specular, _emissive_strength, _pbrSpecularGlossiness,
    KHR_texture_transform, KHR_lights_punctual, KHR_mesh_quantization.
    https://github.com/KhronosGroup/glTF/tree/main/extensions/2.0
"""

from jaxpbr.gltf._scene import (
    ALPHA_MODES,
    LIGHT_TYPES,
    SUPPORTED_EXTENSIONS,
    TEXTURE_SLOTS,
    Cameras,
    Lights,
    Scene,
    SceneInfo,
    SceneMaterials,
    TextureLookup,
)

# isort: split
from jaxpbr.gltf._load import (
    load_gltf,
)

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
