r"""Meshes and nodes: primitives to triangles, node transforms, the node forest.

Indexed and non-indexed triangles, strips and fans become triangle lists with
their attributes; nodes' ``matrix`` or TRS give local transforms, and the node
hierarchy is checked to be a forest (walked iteratively, each node once).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxpbr.gltf._json import (
    _ARRAY,
    _INDEX,
    _INDEX_COMPONENT_TYPES,
    _INDICES,
    _MAT4,
    _MAX_TEXCOORD_SETS,
    _OBJECT,
    _REQUIRED,
    _TEXCOORD_NAME,
    _VEC3,
    _VEC4,
    _File,
)

# Primitive modes (glTF 2.0 section 3.7.2.1).
_TRIANGLES, _TRIANGLE_STRIP, _TRIANGLE_FAN = 4, 5, 6
_MODE_NAMES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP"}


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
