r""":func:`load_gltf`: a glTF file -> a :class:`jaxpbr.gltf.Scene`.

Primitives instanced by the scene's nodes are merged into one world-space
triangle soup (mirroring transforms re-wound, tangents generated when absent),
textures decoded and mip-mapped once, lights and cameras placed in world space.
"""

from __future__ import annotations

import dataclasses
import math
import os
import warnings
from pathlib import Path
from typing import Any

import jax
import numpy as np

from jaxpbr.gltf._json import (
    _ARRAY,
    _INDEX,
    _INDICES,
    _MAX_INSTANCES,
    _MAX_SCENE_ELEMENTS,
    _NON_NEGATIVE,
    _NONZERO,
    _OBJECT,
    _POSITIVE,
    _STRING,
    _STRINGS,
    _YFOV,
    _as_index,
    _as_number,
    _File,
    _finite32,
    _show,
)
from jaxpbr.gltf._materials import _materials
from jaxpbr.gltf._meshes import (
    _local_matrix,
    _mesh_primitives,
    _node_forest,
    _primitive,
    _texcoord_set,
)
from jaxpbr.gltf._scene import (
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
from jaxpbr.raster import texture as tex

# jaxpbr.color.decode_texture semantic used for each encoding: its
# TEXTURE_ENCODING names base colour as the sRGB role and metallic-roughness as a
# linear one; the extension colour textures (sheen, specular colour, diffuse,
# specular-glossiness) are sRGB like the base colour (each extension's text says
# so), the other extension textures linear.
_DECODE_SEMANTIC = {"srgb": "base_color", "linear": "metallic_roughness"}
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

# Far plane used for glTF's infinite perspective cameras (zfar absent): the
# rasteriser needs a finite far plane, and this keeps 24 bits of depth useful for
# scenes of a few hundred metres at a near plane of 1 cm.
_INFINITE_FAR_OVER_NEAR = 1e5


# The loader's calls, compiled once per shape (eager dispatch would compile each of
# their few dozen operations separately, seconds per asset).
_generate_tangents = jax.jit(tex.generate_tangents)
_build_mips = jax.jit(tex.build_mips, static_argnames=("semantic", "num_levels"))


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
    checked and decoded here (see :mod:`jaxpbr.gltf` for what is read and how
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
