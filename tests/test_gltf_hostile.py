"""jaxpbr.gltf.load_gltf on hostile and broken files.

What ``load_gltf`` guarantees for any file (docs/error_handling.md): it loads, or
raises ``ValueError`` (``FileNotFoundError`` for a missing asset) naming the file
and the JSON path of what is wrong; it reads only ``data:`` URIs and files inside
the asset's folder; its time and memory are bounded by the file's size and a few
documented limits. Each test below builds one broken file from a small valid one
(the textured quad of ``tests/_gltf_scenes.py``, the one-triangle document of
``tests/test_gltf.py``) and checks the message. The hypothesis tests at the end
mutate the package's demo scene (JSON values and indices, GLB bytes) and the quad's
URIs at random and check only the guarantee; ``JAXPBR_FUZZ_EXAMPLES`` sets their
number of examples (default 40 each), derandomised on every run by the suite's
hypothesis profile (``tests/conftest.py``).
"""

from __future__ import annotations

import base64
import json
import os
import re
import struct
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import hypothesis
import hypothesis.strategies as st
import numpy as np
import pytest
from _gltf_scenes import write_textured_quad
from test_gltf import _triangle_doc, _write_gltf

from jaxpbr.cli import DEMO_SCENE
from jaxpbr.gltf import Scene, load_gltf

# Any one load, broken or not, finishes within this (the demo scene, the largest
# file here, loads in about 0.4 s once its programs are compiled, 3 s before).
LOAD_SECONDS = 10.0
FUZZ_EXAMPLES = int(os.environ.get("JAXPBR_FUZZ_EXAMPLES", "40"))


def _refused(path: Path, pattern: str) -> str:
    """The ValueError message of loading ``path``: it names the file and matches."""
    start = time.perf_counter()
    with pytest.raises(ValueError) as info:
        load_gltf(path)
    assert time.perf_counter() - start < LOAD_SECONDS
    message = str(info.value)
    assert message.startswith(f"{path}: "), message
    assert re.search(pattern, message), message
    return message


def _quad(folder: Path) -> dict[str, Any]:
    """The textured quad's document, with its buffer and first image in files."""
    folder.mkdir(parents=True, exist_ok=True)
    doc = json.loads(write_textured_quad(folder / "quad.gltf").read_text())
    for item, name in ((doc["buffers"][0], "quad.bin"), (doc["images"][0], "a.png")):
        (folder / name).write_bytes(base64.b64decode(item["uri"].split(",", 1)[1]))
        item["uri"] = name
    doc["images"][0]["mimeType"] = "image/png"  # for URIs without a suffix
    return doc


def _write(folder: Path, doc: Any, name: str = "asset.gltf") -> Path:
    path = folder / name
    path.write_text(json.dumps(doc))
    return path


def _glb_parts(path: Path) -> tuple[dict[str, Any], bytes]:
    """The JSON document and BIN chunk of a GLB file."""
    data = path.read_bytes()
    (n,) = struct.unpack_from("<I", data, 12)
    (m,) = struct.unpack_from("<I", data, 20 + n)
    return json.loads(data[20 : 20 + n]), data[28 + n : 28 + n + m]


def _glb(doc: Any, blob: bytes) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    body += struct.pack("<II", len(blob), 0x004E4942) + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


DEMO_DOC, DEMO_BIN = _glb_parts(Path(str(DEMO_SCENE)))
DEMO_GLB = _glb(DEMO_DOC, DEMO_BIN)


# --------------------------------------------------------------------------------------
# Confinement: only data: URIs and files inside the asset's folder are read

# URIs outside the folder; "{secret}" is a valid copy of the buffer or image one
# folder up, so that only the confinement can refuse it.
OUTSIDE = {
    "absolute": ("/etc/hostname", "absolute path"),
    "proc": ("/proc/self/environ", "absolute path"),
    "absolute_secret": ("{secret}", "absolute path"),
    "parent": ("../secret", "outside the asset's folder"),
    "percent_encoded_parent": ("%2E%2E/secret", "outside the asset's folder"),
    "inner_parent": ("sub/../../secret", "outside the asset's folder"),
    "file_scheme": ("file://{secret}", "is a file: URI"),
    "http_scheme": ("http://example.com/secret", "is a http: URI"),
    "other_scheme": ("s3:bucket/secret", "is a s3: URI"),
    "network_path": ("//example.com/secret", "absolute path"),
    "symlink_out": ("link", "outside the asset's folder"),
}


@pytest.mark.parametrize("target", ["buffers", "images"])
@pytest.mark.parametrize("case", list(OUTSIDE))
def test_uris_outside_the_asset_folder_are_refused(
    tmp_path: Path, target: str, case: str
) -> None:
    folder = tmp_path / "asset"
    doc = _quad(folder)
    source = folder / ("quad.bin" if target == "buffers" else "a.png")
    secret = tmp_path / "secret"
    secret.write_bytes(source.read_bytes())
    (folder / "sub").mkdir()
    (folder / "link").symlink_to(secret)
    uri, reason = OUTSIDE[case]
    uri = uri.format(secret=secret)
    doc[target][0]["uri"] = uri
    message = _refused(_write(folder, doc), rf"{target}\[0\]\.uri '")
    assert repr(uri) in message and reason in message


@pytest.mark.parametrize("target", ["buffers", "images"])
def test_uris_inside_the_asset_folder_are_read(tmp_path: Path, target: str) -> None:
    # A subfolder, percent-encoding, a ".." that stays inside, and a symbolic link
    # inside the folder to a file inside it are all inside.
    folder = tmp_path / "asset"
    doc = _quad(folder)
    source = folder / ("quad.bin" if target == "buffers" else "a.png")
    (folder / "sub dir").mkdir()
    (folder / "sub dir" / source.name).write_bytes(source.read_bytes())
    (folder / "link").symlink_to(folder / "sub dir" / source.name)
    for uri in (f"sub%20dir/{source.name}", f"sub%20dir/../{source.name}", "link"):
        doc[target][0]["uri"] = uri
        scene = load_gltf(_write(folder, doc))
        assert scene.triangles.shape == (2, 3)


def test_missing_and_unreadable_uris(tmp_path: Path) -> None:
    folder = tmp_path / "asset"
    doc = _quad(folder)
    doc["buffers"][0]["uri"] = "nope.bin"
    _refused(_write(folder, doc), r"buffers\[0\]\.uri: file 'nope.bin' not found")
    (folder / "loop").symlink_to(folder / "loop")
    doc["buffers"][0]["uri"] = "loop"
    _refused(_write(folder, doc), r"buffers\[0\]\.uri 'loop'")
    doc["buffers"][0]["uri"] = "a%00b"
    _refused(_write(folder, doc), "NUL character")


# --------------------------------------------------------------------------------------
# The node hierarchy is a forest


def _nodes_doc(nodes: list[dict[str, Any]], roots: list[int]) -> tuple[dict, bytes]:
    doc, data = _triangle_doc()
    doc["nodes"] = nodes
    doc["scenes"] = [{"nodes": roots}]
    return doc, data


@pytest.mark.parametrize(
    ("nodes", "roots", "pattern"),
    [
        # The same child twice, 40 levels deep: 2**40 paths for a walk of the DAG.
        (
            [{"children": [k + 1, k + 1]} for k in range(40)] + [{"mesh": 0}],
            [0],
            r"nodes\[0\]\.children\[1\]: nodes\[1\] is already a child of the same",
        ),
        (
            [{"children": [2]}, {"children": [2]}, {"mesh": 0}],
            [0, 1],
            r"nodes\[1\]\.children\[0\]: nodes\[2\] is already a child of nodes\[0\]",
        ),
        (
            [{"children": [1]}, {"children": [0], "mesh": 0}],
            [],
            r"cycle: nodes\[0\] -> nodes\[1\] -> nodes\[0\]",
        ),
        (
            [{"mesh": 0}, {"children": [2]}, {"children": [3]}, {"children": [1]}],
            [0],
            r"cycle: nodes\[\d\] -> nodes\[\d\] -> nodes\[\d\] -> nodes\[\d\]",
        ),
        ([{"children": [0], "mesh": 0}], [0], r"nodes\[0\]\.children\[0\] is the node"),
        ([{"children": [7], "mesh": 0}], [0], r"nodes\[0\]\.children\[0\] is 7"),
        ([{"children": [-1], "mesh": 0}], [0], r"nodes\[0\]\.children must be"),
        ([{"mesh": 0}], [3], r"scenes\[0\]\.nodes\[0\] is 3: nodes\[3\] does not"),
        (
            [{"children": [1]}, {"mesh": 0}],
            [0, 1],
            r"scenes\[0\]\.nodes\[1\] is nodes\[1\], a child of nodes\[0\]",
        ),
        ([{"mesh": 0}], [0, 0], r"scenes\[0\]\.nodes\[1\]: nodes\[0\] is listed twice"),
    ],
    ids=[
        "child_twice_40_deep",
        "two_parents",
        "cycle",
        "cycle_of_three",
        "own_child",
        "child_out_of_range",
        "negative_child",
        "root_out_of_range",
        "root_is_a_child",
        "root_twice",
    ],
)
def test_node_graph_must_be_a_forest(
    tmp_path: Path, nodes: list[dict[str, Any]], roots: list[int], pattern: str
) -> None:
    doc, data = _nodes_doc(nodes, roots)
    _refused(_write_gltf(tmp_path, doc, data), pattern)


def test_deep_node_chain_loads(tmp_path: Path) -> None:
    # 2000 nested nodes, each 1 mm along z: deeper than Python's recursion limit.
    depth = 2000
    nodes = [
        {"children": [k + 1], "translation": [0.0, 0.0, 0.001]} for k in range(depth)
    ]
    doc, data = _nodes_doc([*nodes, {"mesh": 0}], [0])
    start = time.perf_counter()
    scene = load_gltf(_write_gltf(tmp_path, doc, data))
    assert time.perf_counter() - start < LOAD_SECONDS
    # The sum of 2000 float64 steps of 0.001 is 2 to 1e-12, then rounded to float32.
    np.testing.assert_allclose(scene.positions[:, 2], 2.0, rtol=1e-6)


# --------------------------------------------------------------------------------------
# Bounded memory: counts, offsets, lengths and strides


def _mutated(
    tmp_path: Path, change: Callable[[dict[str, Any]], object], **extra: Any
) -> Path:
    doc, data = _triangle_doc(**extra)
    change(doc)
    return _write_gltf(tmp_path, doc, data)


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    """A change that sets the dotted ``path`` (list indices as numbers) to ``value``."""
    keys: list[Any] = [int(k) if k.isdigit() else k for k in path.split(".")]

    def change(doc: dict[str, Any]) -> None:
        node: Any = doc
        for key in keys[:-1]:
            if isinstance(key, str) and key not in node:
                node[key] = {}
            node = node[key]
        node[keys[-1]] = value

    return change


@pytest.mark.parametrize(
    ("path", "value", "pattern"),
    [
        (
            "accessors.0.count",
            10**12,
            r"accessors\[0\] reads bytes \[0, 12000000000000",
        ),
        ("accessors.0.count", -3, r"accessors\[0\]\.count must be an integer >= 0"),
        ("accessors.0.count", 2.5, r"accessors\[0\]\.count must be an integer >= 0"),
        ("accessors.0.count", "3", r"accessors\[0\]\.count must be an integer >= 0"),
        ("accessors.0.byteOffset", -12, r"accessors\[0\]\.byteOffset must be"),
        ("accessors.1.byteOffset", 1e3, r"accessors\[1\] reads bytes \[1000, 1024\)"),
        ("bufferViews.0.byteLength", -1, r"bufferViews\[0\]\.byteLength must be"),
        ("bufferViews.0.byteLength", 10**9, r"bufferViews\[0\] spans bytes"),
        ("bufferViews.0.byteOffset", -4, r"bufferViews\[0\]\.byteOffset must be"),
        ("bufferViews.1.byteStride", 3, r"bufferViews\[1\]\.byteStride must be a mul"),
        ("bufferViews.1.byteStride", 256, r"bufferViews\[1\]\.byteStride must be"),
        ("bufferViews.0.byteStride", 8, r"bufferViews\[0\]\.byteStride 8 does not fit"),
        ("buffers.0.byteLength", 10**6, r"buffers\[0\] is truncated"),
        ("accessors.0.bufferView", -1, r"accessors\[0\]\.bufferView must be"),
        ("accessors.0.bufferView", 9, r"accessors\[0\]\.bufferView is 9: bufferViews"),
        ("accessors.0.componentType", 5124, r"accessors\[0\]\.componentType 5124"),
        ("accessors.0.type", "VEC5", r"accessors\[0\]\.type 'VEC5' is not one of"),
        ("accessors.0.normalized", "yes", r"accessors\[0\]\.normalized must be true"),
    ],
)
def test_accessor_and_buffer_view_fields_are_checked(
    tmp_path: Path, path: str, value: Any, pattern: str
) -> None:
    _refused(_mutated(tmp_path, _set(path, value)), pattern)


def test_zero_filled_accessors_are_bounded(tmp_path: Path) -> None:
    # An accessor without a bufferView is zeros (glTF 2.0 section 3.6.2.3); 3e8 VEC3
    # would be 3.6 GB of float32. The bound is 2**24 components per file.
    def zeros(count: int) -> Callable[[dict[str, Any]], None]:
        def change(doc: dict[str, Any]) -> None:
            del doc["accessors"][0]["bufferView"]
            doc["accessors"][0]["count"] = count

        return change

    _refused(_mutated(tmp_path, zeros(300_000_000)), r"accessors\[0\]\.count is 3000")

    # Within the bound, zeros load (three vertices at the origin; the attributes of
    # the primitive must have its count, so the others are made zeros too).
    def all_zeros(doc: dict[str, Any]) -> None:
        for acc in doc["accessors"]:
            del acc["bufferView"]
            acc.pop("byteOffset", None)

    scene = load_gltf(_mutated(tmp_path, all_zeros))
    assert np.all(np.asarray(scene.positions) == 0)


def test_instanced_geometry_is_bounded(tmp_path: Path) -> None:
    # 900 nodes instancing a 19998-vertex mesh: 18 million vertices, more than the
    # 2**24 of a scene. Refused before any instance is built.
    n = 19998
    doc, data = _triangle_doc()
    data = np.zeros((n, 3), np.float32).tobytes()
    doc["accessors"] = [
        {"bufferView": 0, "componentType": 5126, "count": n, "type": "VEC3"}
    ]
    doc["bufferViews"] = [{"buffer": 0, "byteLength": len(data)}]
    doc["buffers"] = [{"byteLength": len(data)}]
    doc["meshes"][0]["primitives"][0]["attributes"] = {"POSITION": 0}
    doc["nodes"] = [{"mesh": 0} for _ in range(900)]
    doc["scenes"] = [{"nodes": list(range(900))}]
    _refused(_write_gltf(tmp_path, doc, data), r"more than the 16777216 read")


def test_primitive_instances_are_bounded(tmp_path: Path) -> None:
    # 1100 nodes placing a mesh of 1000 point primitives: 1.1 million instances
    # (more than the 2**20 read), each costing a visit though it has no triangles.
    def change(doc: dict[str, Any]) -> None:
        point = {"attributes": {"POSITION": 0}, "mode": 0}
        doc["meshes"] = [{"primitives": [point] * 1000}]
        doc["nodes"] = [{"mesh": 0} for _ in range(1100)]
        doc["scenes"] = [{"nodes": list(range(1100))}]

    _refused(_mutated(tmp_path, change), r"more than the 1048576 primitive instances")


def test_sparse_accessors_are_checked(tmp_path: Path) -> None:
    sparse = {
        "count": 1,
        "indices": {"bufferView": 1, "componentType": 5121},
        "values": {"bufferView": 0},
    }
    for change, pattern in [
        ({"count": 10**9}, r"accessors\[0\]\.sparse\.indices reads bytes"),
        ({"count": -1}, r"accessors\[0\]\.sparse\.count must be an integer"),
        ({"indices": {"bufferView": 1, "componentType": 5126}}, r"not an unsigned"),
        ({"indices": {"componentType": 5121}}, r"sparse\.indices\.bufferView is req"),
        ({"values": None}, r"accessors\[0\]\.sparse\.values is required"),
    ]:
        path = _mutated(tmp_path, _set("accessors.0.sparse", {**sparse, **change}))
        _refused(path, pattern)


def test_texture_coordinate_sets_are_bounded(tmp_path: Path) -> None:
    # Each set is an array of every vertex of the scene: a set number is memory.
    _refused(
        _mutated(tmp_path, _set("meshes.0.primitives.0.attributes.TEXCOORD_9999", 1)),
        r"attributes\.TEXCOORD_9999: texture coordinate sets are TEXCOORD_0 to "
        "TEXCOORD_7",
    )
    _refused(
        _mutated(tmp_path, _set("meshes.0.primitives.0.attributes.TEXCOORD_01", 1)),
        r"TEXCOORD_01: texture coordinate sets",
    )
    path = _mutated(
        tmp_path,
        _set("materials", [{"emissiveTexture": {"index": 0, "texCoord": 10**9}}]),
        textures=[{"source": 0}],
        images=[{"uri": "a.png"}],
    )
    _refused(path, r"materials\[0\]\.emissiveTexture\.texCoord must be an integer in")


def test_image_sizes_are_bounded(tmp_path: Path) -> None:
    # A PNG header declaring 100000 x 100000 texels is refused before decoding.
    folder = tmp_path / "asset"
    doc = _quad(folder)
    png = bytearray((folder / "a.png").read_bytes())
    png[16:24] = struct.pack(">II", 100_000, 100_000)
    (folder / "a.png").write_bytes(bytes(png))
    _refused(_write(folder, doc), r"images\[0\] is 100000 x 100000 texels")


# --------------------------------------------------------------------------------------
# Malformed structures: a ValueError naming the JSON path

CAMERA_CASES = [
    ({"type": "perspective", "perspective": {"yfov": 0}}, r"\.perspective\.yfov must"),
    ({"type": "perspective", "perspective": {"yfov": -1}}, r"\.perspective\.yfov must"),
    ({"type": "perspective", "perspective": {"yfov": 4}}, r"\.perspective\.yfov must"),
    ({"perspective": {"yfov": 1, "znear": 0}}, r"\.perspective\.znear must be a fin"),
    ({"perspective": {"yfov": 1, "znear": -1}}, r"\.perspective\.znear must be"),
    (
        {"perspective": {"yfov": 1, "znear": 2, "zfar": 1}},
        r"\.perspective\.zfar 1\.0 must be greater than znear 2\.0",
    ),
    ({"perspective": {"yfov": 1, "aspectRatio": 0}}, r"\.perspective\.aspectRatio mu"),
    (
        {"type": "orthographic", "orthographic": {"xmag": 0, "ymag": 1, "zfar": 2}},
        r"\.orthographic\.xmag must be a finite number other than 0",
    ),
    (
        {"type": "orthographic", "orthographic": {"xmag": 1, "ymag": 0, "zfar": 2}},
        r"\.orthographic\.ymag must be",
    ),
    (
        {"type": "orthographic", "orthographic": {"znear": 3, "zfar": 2}},
        r"\.orthographic\.zfar 2\.0 must be greater than znear 3\.0",
    ),
    ({"type": "fisheye"}, r"\.type 'fisheye' is not"),
    ({"type": "perspective", "perspective": [1]}, r"\.perspective must be an object"),
    (
        {"perspective": {"yfov": 1e-38, "aspectRatio": 1e-38}},
        r": its view or projection matrix is not finite in float32",
    ),
]


@pytest.mark.parametrize(("camera", "pattern"), CAMERA_CASES)
def test_invalid_cameras_are_named(tmp_path: Path, camera: dict, pattern: str) -> None:
    # glTF 2.0 section 5.12-5.14: yfov > 0, znear > 0, zfar > znear, aspectRatio > 0
    # (perspective); xmag, ymag != 0, znear >= 0, zfar > znear (orthographic).
    def change(doc: dict[str, Any]) -> None:
        doc["cameras"] = [camera]
        doc["nodes"][0]["camera"] = 0

    _refused(_mutated(tmp_path, change), r"cameras\[0\]" + pattern)


# (dotted path, value, message pattern): each breaks the one-triangle document.
STRUCTURE_CASES = [
    ("accessors", {"0": {"count": 3}}, r"accessors must be an array, got \{"),
    ("accessors.0", [1, 2], r"accessors\[0\] must be an object"),
    ("meshes.0.primitives", {}, r"meshes\[0\]\.primitives must be an array"),
    ("meshes.0.primitives.0", 7, r"meshes\[0\]\.primitives\[0\] must be an object"),
    ("meshes.0.primitives.0.attributes", [0], r"primitives\[0\]\.attributes must be"),
    ("meshes.0.primitives.0.attributes.POSITION", "0", r"attributes\.POSITION must"),
    ("meshes.0.primitives.0.mode", 9, r"primitives\[0\]\.mode 9 is not a glTF"),
    ("meshes.0.primitives.0.material", True, r"primitives\[0\]\.material must be"),
    ("nodes.0.mesh", "0", r"nodes\[0\]\.mesh must be an integer >= 0, got \"0\""),
    ("nodes.0.mesh", 4, r"nodes\[0\]\.mesh is 4: meshes\[4\] does not exist"),
    ("nodes.0.name", 3, r"nodes\[0\]\.name must be a string"),
    ("nodes.0.matrix", [1, 0, 0], r"nodes\[0\]\.matrix must be an array of 16"),
    ("nodes.0.translation", [1, 2], r"nodes\[0\]\.translation must be an array of 3"),
    ("nodes.0.rotation", [0, 0, 0, "1"], r"nodes\[0\]\.rotation must be an array of 4"),
    ("nodes.0.rotation", [0, 0, 0, 0], r"nodes\[0\]\.rotation is \[0\.0, 0\.0, 0\.0"),
    ("nodes.0.scale", [1, 1, 1e39], r"nodes\[0\]\.scale must be an array of 3 finite"),
    ("nodes.0.extensions", [], r"nodes\[0\]\.extensions must be an object"),
    ("scenes.0.nodes", 0, r"scenes\[0\]\.nodes must be an array of integers"),
    ("scene", 2, r"scene is 2: scenes\[2\] does not exist"),
    ("asset", [], r"asset must be an object"),
    ("asset.version", 2, r"asset\.version must be a string"),
    ("extensionsUsed", "KHR_x", r"extensionsUsed must be an array of strings"),
    (
        "materials",
        [{"pbrMetallicRoughness": {"baseColorFactor": [1, 1]}}],
        r"materials\[0\]\.pbrMetallicRoughness\.baseColorFactor must be an array of 4",
    ),
    (
        "materials",
        [{"pbrMetallicRoughness": {"metallicFactor": "1"}}],
        r"materials\[0\]\.pbrMetallicRoughness\.metallicFactor must be a finite",
    ),
    (
        "materials",
        [{"emissiveFactor": [1, "a", 0]}],
        r"materials\[0\]\.emissiveFactor must be an array of 3 finite numbers",
    ),
    ("materials", [{"doubleSided": 1}], r"materials\[0\]\.doubleSided must be true"),
    ("materials", [{"alphaMode": "GLASS"}], r"materials\[0\]: unknown alphaMode"),
    (
        "materials",
        [{"normalTexture": {"index": "0"}}],
        r"materials\[0\]\.normalTexture\.index must be an integer",
    ),
    (
        "materials",
        [{"normalTexture": {"index": 3}}],
        r"materials\[0\]\.normalTexture\.index is 3: textures\[3\] does not exist",
    ),
    (
        "materials",
        [
            {
                "emissiveFactor": [1e38, 1, 1],
                "extensions": {
                    "KHR_materials_emissive_strength": {"emissiveStrength": 1e38}
                },
            }
        ],
        r"emissive_factor is not finite in float32",
    ),
    ("extensions.KHR_lights_punctual.lights", {}, r"KHR_lights_punctual\.lights must"),
]


@pytest.mark.parametrize(("path", "value", "pattern"), STRUCTURE_CASES)
def test_malformed_structures_are_named(
    tmp_path: Path, path: str, value: Any, pattern: str
) -> None:
    _refused(_mutated(tmp_path, _set(path, value)), pattern)


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        (b"[]", r"not a valid glTF document \(its JSON is list, not an object\)"),
        (b'"glTF"', r"its JSON is str"),
        (b'{"asset": {"version": "2.0"}, "extras": ' + b"[" * 100_000, "too deeply"),
        (
            b'{"asset": {"version": "2.0"}, "extras": ' + b"[" * 10**5 + b"]" * 10**5,
            "too deeply",
        ),
        (b'{"asset": {"version": "2.0"}, "scene": NaN}', "NaN is not a JSON number"),
        (b'{"asset": {"version": "2.0"}, "x": -Infinity}', "-Infinity is not a JSON"),
        (b'{"asset": {"version": "2.0"}, "x": 1' + b"0" * 5000 + b"}", "digits"),
        (b'\xff{"asset": {"version": "2.0"}}', "utf-8"),
    ],
    ids=[
        "list",
        "string",
        "deep_unclosed",
        "deep",
        "nan",
        "infinity",
        "digits",
        "utf8",
    ],
)
def test_malformed_json_is_named(tmp_path: Path, content: bytes, pattern: str) -> None:
    path = tmp_path / "asset.gltf"
    path.write_bytes(content)
    _refused(path, pattern)
    glb = tmp_path / "asset.glb"
    js = content + b" " * (-len(content) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js
    glb.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    _refused(glb, "GLB JSON chunk is not valid JSON|not a valid glTF document")


def test_numbers_outside_float32_are_named(tmp_path: Path) -> None:
    # 1e400 is parsed as inf; 1e39 is finite in float64 but not in float32, which
    # the scene is stored in; huge transforms composed down a hierarchy overflow.
    path = _mutated(tmp_path, _set("nodes.0.translation", [0, 0, "BIG"]))
    path.write_text(path.read_text().replace('"BIG"', "1e400"))
    _refused(path, r"nodes\[0\]\.translation must be an array of 3 finite numbers")

    def tower(doc: dict[str, Any]) -> None:
        doc["nodes"] = [
            {"children": [1], "scale": [1e30] * 3},
            {"children": [2], "scale": [1e30] * 3},
            {"mesh": 0},
        ]

    _refused(_mutated(tmp_path, tower), r"nodes\[1\]: its world transform is not fin")

    def far(doc: dict[str, Any]) -> None:
        doc["nodes"][0]["scale"] = [3e38] * 3
        doc["nodes"][0]["translation"] = [3e38] * 3

    _refused(_mutated(tmp_path, far), r"nodes\[0\]: world-space positions are not")


@pytest.mark.parametrize(
    ("path", "value"),
    [
        ("scenes.0.nodes", []),
        ("nodes.0", {}),
        ("scenes.0", {}),
        ("meshes.0.primitives", []),
    ],
)
def test_scenes_without_triangles_are_refused(
    tmp_path: Path, path: str, value: Any
) -> None:
    # Nothing to render is an error at load, not a NaN distance at render time.
    _refused(_mutated(tmp_path, _set(path, value)), r"no triangles to render")


def test_scenes_of_points_only_are_refused(tmp_path: Path) -> None:
    path = _mutated(tmp_path, _set("meshes.0.primitives.0.mode", 0))
    with pytest.warns(UserWarning, match=r"not applied: POINTS primitives"):
        _refused(path, r"no triangles to render")


def _binary_doc(
    positions: np.ndarray, indices: np.ndarray | None, ctype: int = 5123
) -> tuple[dict[str, Any], bytes]:
    """A one-mesh document of float32 positions and (optional) indices."""
    pos = positions.astype(np.float32).tobytes()
    data = pos
    doc, _ = _triangle_doc()
    doc["accessors"] = [
        {
            "bufferView": 0,
            "componentType": 5126,
            "count": len(positions),
            "type": "VEC3",
        }
    ]
    doc["bufferViews"] = [{"buffer": 0, "byteLength": len(pos)}]
    prim: dict[str, Any] = {"attributes": {"POSITION": 0}}
    if indices is not None:
        idx = indices.tobytes()
        data = pos + idx + b"\0" * (-len(idx) % 4)
        doc["bufferViews"].append(
            {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx)}
        )
        doc["accessors"].append(
            {
                "bufferView": 1,
                "componentType": ctype,
                "count": len(indices),
                "type": "SCALAR",
            }
        )
        prim["indices"] = 1
    doc["meshes"] = [{"primitives": [prim]}]
    doc["buffers"] = [{"byteLength": len(data)}]
    return doc, data


TRIANGLE = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_positions_are_named(tmp_path: Path, bad: float) -> None:
    pos = TRIANGLE.copy()
    pos[2, 1] = bad
    doc, data = _binary_doc(pos, None)
    _refused(
        _write_gltf(tmp_path, doc, data),
        r"meshes\[0\]\.primitives\[0\]\.attributes\.POSITION \(accessors\[0\]\) has "
        r"NaN or infinite values \(first at element 2\)",
    )


def test_out_of_range_and_signed_indices_are_named(tmp_path: Path) -> None:
    doc, data = _binary_doc(TRIANGLE, np.array([0, 1, 3], np.uint16))
    _refused(
        _write_gltf(tmp_path, doc, data),
        r"meshes\[0\]\.primitives\[0\]\.indices \(accessors\[1\]\) has index 3 at "
        r"element 2, out of range for the 3 vertices",
    )
    # Indices are unsigned (glTF 2.0 section 3.7.2.1): -1 as a signed byte is refused.
    doc, data = _binary_doc(TRIANGLE, np.array([0, 1, -1, 2], np.int8), ctype=5120)
    _refused(
        _write_gltf(tmp_path, doc, data),
        r"primitives\[0\]\.indices \(accessors\[1\]\) is SCALAR of componentType 5120",
    )
    doc, data = _binary_doc(TRIANGLE, np.array([0, 1], np.uint16))
    _refused(
        _write_gltf(tmp_path, doc, data), r"indices: 2 indices, not a multiple of 3"
    )


def test_attributes_must_match_their_primitive(tmp_path: Path) -> None:
    doc, data = _triangle_doc()
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    attrs["NORMAL"] = 1  # a VEC2 accessor
    _refused(_write_gltf(tmp_path, doc, data), r"attributes\.NORMAL \(accessors\[1\]\)")
    doc["accessors"][1]["count"] = 2
    del attrs["NORMAL"]
    _refused(
        _write_gltf(tmp_path, doc, data),
        r"attributes\.TEXCOORD_0 \(accessors\[1\]\) has 2 elements, POSITION has 3",
    )


# --------------------------------------------------------------------------------------
# Fuzzing: anything loads or raises ValueError / FileNotFoundError, quickly


def _load_or_refuse(path: Path) -> None:
    start = time.perf_counter()
    try:
        # The warning of content not applied (a mutated mode, a skin) is the only
        # one expected: any other, a NumPy overflow say, is still an error.
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", r".*: not applied: ", UserWarning)
            scene = load_gltf(path, unsupported="error")
    except (ValueError, FileNotFoundError) as error:
        assert str(path) in str(error), error
    else:
        assert isinstance(scene, Scene) and scene.triangles.shape[0] > 0
        assert np.isfinite(np.asarray(scene.positions)).all()
    assert time.perf_counter() - start < LOAD_SECONDS


def _json_paths(node: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Every path into a JSON document, containers included, except the root."""
    out = []
    items = (
        node.items()
        if isinstance(node, dict)
        else enumerate(node)
        if isinstance(node, list)
        else ()
    )
    for key, value in items:
        out.append((*prefix, key))
        out.extend(_json_paths(value, (*prefix, key)))
    return out


DEMO_PATHS = _json_paths(DEMO_DOC)
HOSTILE_VALUES = st.sampled_from(
    [
        -1,
        0,
        1,
        2,
        3,
        2**31,
        10**12,
        1e39,
        1e-39,
        -0.5,
        float("nan"),
        "x",
        "",
        True,
        None,
        [],
        {},
        [0],
        [1, 2],
        [0, 0, 0, 0],
        {"a": 1},
        "../x.bin",
        "/etc/hostname",
    ]
)
# A replacement value, a small integer (indices, counts, offsets) or a deletion.
MUTATION = st.tuples(
    st.sampled_from(DEMO_PATHS),
    st.one_of(HOSTILE_VALUES, st.integers(-2, 64), st.just("<delete>")),
)


def _mutate(doc: Any, path: tuple[Any, ...], value: Any) -> None:
    node = doc
    for key in path[:-1]:
        if isinstance(node, dict) and key in node:
            node = node[key]
        elif isinstance(node, list) and isinstance(key, int) and key < len(node):
            node = node[key]
        else:
            return  # an earlier mutation removed it
    key = path[-1]
    if isinstance(node, dict) and key in node:
        if value == "<delete>":
            del node[key]
        else:
            node[key] = value
    elif isinstance(node, list) and isinstance(key, int) and key < len(node):
        node[key] = None if value == "<delete>" else value


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@hypothesis.settings(max_examples=FUZZ_EXAMPLES)
@hypothesis.given(mutations=st.lists(MUTATION, min_size=1, max_size=3))
def test_fuzz_demo_scene_json(
    fuzz_dir: Path, mutations: list[tuple[tuple[Any, ...], Any]]
) -> None:
    doc = json.loads(json.dumps(DEMO_DOC))
    for path, value in mutations:
        _mutate(doc, path, value)
    path = fuzz_dir / "json.glb"
    # NaN is written as the non-JSON token NaN, which the loader refuses.
    path.write_bytes(_glb(doc, DEMO_BIN))
    _load_or_refuse(path)


@hypothesis.settings(max_examples=FUZZ_EXAMPLES)
@hypothesis.given(
    cut=st.one_of(st.none(), st.integers(0, len(DEMO_GLB))),
    flips=st.lists(
        st.tuples(st.integers(0, len(DEMO_GLB) - 1), st.integers(1, 255)), max_size=8
    ),
)
def test_fuzz_demo_scene_bytes(
    fuzz_dir: Path, cut: int | None, flips: list[tuple[int, int]]
) -> None:
    data = bytearray(DEMO_GLB)
    for at, mask in flips:
        data[at] ^= mask
    path = fuzz_dir / "bytes.glb"
    path.write_bytes(bytes(data[:cut]))
    _load_or_refuse(path)


URI_PARTS = st.sampled_from(
    [
        "..",
        ".",
        "/",
        "%2E",
        "%2F",
        "%00",
        "a.png",
        "quad.bin",
        "file:",
        "data:",
        "~",
        "http://h/",
        "C:",
        "\\",
        "sub",
        "%",
        "?",
        "#",
        "//",
        ";base64,",
        "AAAA",
    ]
)


@hypothesis.settings(max_examples=FUZZ_EXAMPLES)
@hypothesis.given(
    target=st.sampled_from(["buffers", "images"]),
    parts=st.lists(st.one_of(URI_PARTS, st.text(max_size=4)), max_size=6),
)
def test_fuzz_uris(fuzz_dir: Path, target: str, parts: list[str]) -> None:
    folder = fuzz_dir / "uris" / "asset"
    doc = _quad(folder)
    for name in ("quad.bin", "a.png"):  # valid files one folder up, to be refused
        (folder.parent / name).write_bytes((folder / name).read_bytes())
    doc[target][0]["uri"] = "".join(parts)
    _load_or_refuse(_write(folder, doc))
