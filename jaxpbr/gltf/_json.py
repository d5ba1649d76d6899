r"""Checked access to one glTF file.

The GLB container, strict JSON, typed fields (every number finite in float32),
indices, accessors (sparse and zero-filled included), buffer views, buffers and
images (``data:`` URIs and files inside the asset's folder only): any problem
raises ``ValueError`` naming the file and the JSON path. The limits on what one
file may make the loader allocate are here too.
"""

from __future__ import annotations

import base64
import dataclasses
import io as _stdio
import json
import math
import re
import struct
import tempfile
import urllib.parse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from jaxpbr import io as jio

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
