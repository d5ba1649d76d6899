"""Small glTF files written by tests: a textured quad."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import imageio.v3 as iio
import numpy as np

# glTF sampler constants (glTF 2.0 section 5.26).
NEAREST = 9728
CLAMP_TO_EDGE = 33071


def _png_uri(codes: np.ndarray) -> str:
    data = iio.imwrite("<bytes>", codes, extension=".png")
    return "data:image/png;base64," + base64.b64encode(data).decode()


def write_textured_quad(path: Path, size: int = 4) -> Path:
    """A 2 m square in y = 0 facing +y with base colour and metallic-roughness maps.

    Both textures are ``size`` x ``size`` mid-grey PNGs sampled nearest (each texel
    covers a square of the quad, so per-texel parameters do not mix), clamped at
    the edges. Texture coordinates run from (0, 0) at corner (-1, 0, -1) to (1, 1)
    at (1, 0, 1): texel row j covers z in ``[-1 + 2j/size, -1 + 2(j+1)/size]``,
    column i the same interval of x. The material's factors are 1.
    """
    pos = np.array([[-1, 0, -1], [-1, 0, 1], [1, 0, 1], [1, 0, -1]], np.float32)
    nrm = np.tile([0.0, 1.0, 0.0], (4, 1)).astype(np.float32)
    uv = np.array([[0, 0], [0, 1], [1, 1], [1, 0]], np.float32)
    tri = np.array([0, 1, 2, 0, 2, 3], np.uint32)  # counter-clockwise seen from +y
    blob, views, accessors = b"", [], []
    for arr, kind, ctype in (
        (pos, "VEC3", 5126),
        (nrm, "VEC3", 5126),
        (uv, "VEC2", 5126),
        (tri, "SCALAR", 5125),
    ):
        data = arr.tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
        accessor = {
            "bufferView": len(views) - 1,
            "componentType": ctype,
            "count": int(arr.shape[0]),
            "type": kind,
        }
        if not accessors:
            accessor["min"] = pos.min(0).tolist()
            accessor["max"] = pos.max(0).tolist()
        accessors.append(accessor)
        blob += data
    grey = np.full((size, size, 3), 128, np.uint8)
    attributes = {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2}
    doc = {
        "asset": {"version": "2.0"},
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": attributes, "indices": 3}]}],
        "materials": [
            {
                "pbrMetallicRoughness": {
                    "baseColorTexture": {"index": 0},
                    "metallicRoughnessTexture": {"index": 1},
                }
            }
        ],
        "samplers": [
            {
                "magFilter": NEAREST,
                "minFilter": NEAREST,
                "wrapS": CLAMP_TO_EDGE,
                "wrapT": CLAMP_TO_EDGE,
            }
        ],
        "textures": [{"source": 0, "sampler": 0}, {"source": 1, "sampler": 0}],
        "images": [{"uri": _png_uri(grey)}, {"uri": _png_uri(grey)}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [
            {
                "byteLength": len(blob),
                "uri": "data:application/octet-stream;base64,"
                + base64.b64encode(blob).decode(),
            }
        ],
    }
    doc["meshes"][0]["primitives"][0]["material"] = 0
    path.write_text(json.dumps(doc))
    return path
