r"""glTF materials -> the rows of :class:`jaxpbr.gltf.SceneMaterials`.

Metallic-roughness factors, every texture slot of :data:`TEXTURE_SLOTS` with its
texture coordinate set and KHR_texture_transform matrix, the alpha mode, and the
material extensions of :data:`SUPPORTED_EXTENSIONS`; glTF's default material is
the last row.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from jaxpbr.gltf._json import (
    _BOOL,
    _INDEX,
    _NON_NEGATIVE,
    _NUMBER,
    _OBJECT,
    _REQUIRED,
    _STRING,
    _TEXCOORD,
    _VEC2,
    _VEC3,
    _VEC4,
    _File,
    _finite32,
)
from jaxpbr.gltf._scene import (
    ALPHA_MODES,
    SUPPORTED_EXTENSIONS,
    TEXTURE_SLOTS,
    SceneMaterials,
)
from jaxpbr.raster import texture as tex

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
