r"""The scene pytree :func:`jaxpbr.gltf.load_gltf` returns, and what it reads.

Arrays are leaves (world-space geometry, material factors, mip chains, lights,
cameras); everything else (names, samplers, which texture each slot uses) is the
static :class:`SceneInfo`.
"""

from __future__ import annotations

import dataclasses

from jaxtyping import Array, Bool, Float, Int

from jaxpbr._math import register_pytree
from jaxpbr.raster import texture as tex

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
