r"""Cube maps, bilinear and trilinear lookups, mips and conversions.

**Filtering.** Equirectangular bilinear lookups wrap in ``u``. Across a pole, the
texel above row 0 is row 0 on the opposite meridian (column ``j + width / 2``;
likewise below the last row), so interpolation is continuous along every great
circle through the pole, instead of the half-texel constant cap that clamping
would leave. Cube-map lookups are seamless: each face gets a one-texel border
copied from the adjacent texels of its neighbouring faces (what OpenGL's
``GL_TEXTURE_CUBE_MAP_SEAMLESS`` fetches), and each border corner, where three
faces meet, is the mean of the three texels around the cube corner. Both faces
at an edge then interpolate the same values with the same weights, so the lookup
is continuous across every edge and corner. The copied texels sit up to half a
texel (near the cube corners) from the border positions they stand in for, an
error of at most that displacement times the gradient, within a half-texel of
the edges only.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from jaxpbr import _math
from jaxpbr.envmap._mappings import (
    _FACE_FRAMES,
    _check_equirect,
    _check_faces,
    _check_size,
    _image_dtype,
    _lerp,
    direction_to_cube,
    direction_to_equirect_uv,
)
from jaxpbr.envmap._texels import (
    _MAX_BAKED_TEXELS,
    cube_texel_directions,
    equirect_texel_directions,
)


@dataclasses.dataclass(frozen=True)
class CubeMap:
    r"""A cube map with its mip chain, ready for seamless lookups (a pytree).

    Build it with :func:`make_cube_map` (from faces or from a list of levels, such
    as prefiltered ones) rather than directly: ``padded`` must be derived from
    ``levels``. Both fields are leaves; sizes are static through the array shapes
    (a jitted function recompiles when they change).

    Attributes:
        levels: The mip levels, level 0 first, each ``(6, size_m, size_m,
            channels)`` in the face layout of :mod:`jaxpbr.envmap`, with
            ``size_m = size_0 / 2^m``.
        padded: Every level with its one-texel seamless border (``(6, size_m + 2,
            size_m + 2, channels)``), flattened to texels and concatenated level
            after level: what the lookups read.
    """

    levels: tuple[Float[Array, "6 _ _ channels"], ...]
    padded: Float[Array, "num_texels channels"]

    @property
    def size(self) -> int:
        """Texels per face edge of level 0."""
        return int(self.levels[0].shape[1])

    @property
    def num_levels(self) -> int:
        """Number of mip levels."""
        return len(self.levels)

    @property
    def channels(self) -> int:
        """Channels per texel."""
        return int(self.levels[0].shape[-1])


_math.register_pytree(CubeMap)


# --------------------------------------------------------------------------------
# Equirectangular lookup
# --------------------------------------------------------------------------------


def lookup_equirect(
    image: Float[ArrayLike, "height width channels"],
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch channels"]:
    r"""Bilinear lookup of an equirectangular map in a direction.

    With :math:`x = u w - 1/2`, :math:`y = v h - 1/2` (texel centres at integers),
    :math:`x_0 = \lfloor x \rfloor`, :math:`f_x = x - x_0` (and ``y`` alike),

    .. math:: L = \operatorname{lerp}\big(\operatorname{lerp}(L_{y_0 x_0},
       L_{y_0, x_0 + 1}, f_x),\ \operatorname{lerp}(L_{y_0 + 1, x_0},
       L_{y_0 + 1, x_0 + 1}, f_x),\ f_y\big),

    columns wrapping modulo ``w`` and the rows -1 and ``h`` read across the pole
    (row 0, resp. ``h - 1``, at column ``x + w/2``), as the module docstring
    explains.

    Args:
        image: ``(height, 2 height, channels)`` map in the layout of
            :mod:`jaxpbr.envmap`.
        direction: Direction, world frame; need not be unit length.

    Returns:
        Interpolated values, the image's dtype. Linear in ``image`` (gradient: the
        four weights); piecewise smooth in ``direction``.

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        10.4.3 (bilinear image lookups). MIT Press, 2023.
        https://pbr-book.org/4ed/Textures_and_Materials/Image_Texture

    Examples:
        >>> image = jnp.arange(8.0).reshape(2, 4, 1)
        >>> lookup_equirect(image, jnp.array([1.0, 0.0, 0.0])).tolist()  # u = v = 1/2
        [3.5]
    """
    image = jnp.asarray(image)
    direction = jnp.asarray(direction)
    _check_equirect(image)
    return _lookup_equirect(image, direction)


# One program per shape, also when called eagerly (each operation of an eager
# call would otherwise compile on its own).
@jax.jit
def _lookup_equirect(image: Array, direction: Array) -> Array:
    dtype = _image_dtype(image, direction)
    image = image.astype(dtype)
    height, width, channels = image.shape
    flat = image.reshape(height * width, channels)
    uv = direction_to_equirect_uv(direction.astype(dtype))
    x = uv[..., 0] * width - 0.5
    y = uv[..., 1] * height - 0.5
    x0 = jnp.floor(x)
    y0 = jnp.clip(jnp.floor(y), -1.0, height - 1.0)
    fx = x - x0
    fy = jnp.clip(y - y0, 0.0, 1.0)
    c0 = jnp.mod(x0.astype(jnp.int32), width)
    c1 = jnp.mod(c0 + 1, width)
    r0 = y0.astype(jnp.int32)
    r1 = r0 + 1

    def fetch(r: Array, c: Array) -> Array:
        # Rows -1 and h are rows 0 and h - 1 on the opposite meridian.
        across = (r < 0) | (r >= height)
        row = jnp.where(r < 0, -1 - r, jnp.where(r >= height, 2 * height - 1 - r, r))
        col = jnp.where(across, jnp.mod(c + width // 2, width), c)
        return flat[row * width + col]

    # The four taps in one gather (one fused loop to compile, not four).
    taps = fetch(
        jnp.stack([r0, r0, r1, r1], axis=-1), jnp.stack([c0, c1, c0, c1], axis=-1)
    )
    top = _lerp(taps[..., 0, :], taps[..., 1, :], fx)
    bottom = _lerp(taps[..., 2, :], taps[..., 3, :], fx)
    return _lerp(top, bottom, fy)


# --------------------------------------------------------------------------------
# Cube maps: seamless borders, mips, lookups
# --------------------------------------------------------------------------------


def _padded_corners(size: int) -> list[tuple[int, int, int, int, int]]:
    """``(face, i, j, i_in, j_in)`` of the 24 corners of the padded faces.

    ``i, j``: the corner's row and column in the ``(size + 2)^2`` grid; ``i_in,
    j_in``: the face's own corner texel beside it.
    """
    p = size + 2
    return [
        (f, i, j, 1 if i == 0 else p - 2, 1 if j == 0 else p - 2)
        for f in range(6)
        for i, j in ((0, 0), (0, p - 1), (p - 1, 0), (p - 1, p - 1))
    ]


@functools.lru_cache(maxsize=32)
def _border_sources(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gather indices building the padded faces from the flat ``6 size^2`` texels.

    Returns ``(source, corner_position, corner_sources)``: ``source[k]`` is the
    texel copied to padded texel ``k`` (of ``6 (size + 2)^2``); the 24 border
    corners ``corner_position`` are instead the mean of the three texels
    ``corner_sources`` around the cube corner (own corner texel first).
    """
    p = size + 2
    # Virtual texel centres of the padded grid, in face coordinates s_c, t_c.
    c = 2.0 * (np.arange(-1, size + 1, dtype=np.float64) + 0.5) / size - 1.0
    tc, sc = np.meshgrid(c, c, indexing="ij")
    d = (
        _FACE_FRAMES[:, None, None, 0, :]
        + sc[None, :, :, None] * _FACE_FRAMES[:, None, None, 1, :]
        + tc[None, :, :, None] * _FACE_FRAMES[:, None, None, 2, :]
    )
    face, s, t = (np.asarray(a) for a in _np_direction_to_cube(d))
    # A border centre lies within the neighbour's first texel row: the texel
    # containing its projection is the adjacent one (along the edge too: the
    # projection moves it by less than half a texel towards the edge's middle).
    col = np.clip(np.floor(s * size), 0, size - 1).astype(np.int64)
    row = np.clip(np.floor(t * size), 0, size - 1).astype(np.int64)
    source = (face * size + row) * size + col
    # Interior texels are their own source (exact indices, no rounding).
    own = np.arange(6)[:, None, None] * size * size
    ii, jj = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    source[:, 1:-1, 1:-1] = own + ii * size + jj
    corners = []
    corner_sources = []
    for f, i, j, ii_in, jj_in in _padded_corners(size):
        corners.append((f * p + i) * p + j)
        corner_sources.append(
            [source[f, ii_in, jj_in], source[f, i, jj_in], source[f, ii_in, j]]
        )
    return (
        source.reshape(-1),
        np.asarray(corners, dtype=np.int64),
        np.asarray(corner_sources, dtype=np.int64),
    )


def _np_direction_to_cube(d: np.ndarray) -> tuple[np.ndarray, ...]:
    # float64 NumPy twin of direction_to_cube, for the static border tables.
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    face = np.where(
        is_x,
        np.where(x >= 0, 0, 1),
        np.where(is_y, np.where(y >= 0, 2, 3), np.where(z >= 0, 4, 5)),
    )
    sc = np.select([face == 0, face == 1, face == 5], [-z, z, -x], default=x)
    tc = np.select([face == 2, face == 3], [z, -z], default=-y)
    ma = np.where(is_x, ax, np.where(is_y, ay, az))
    return face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)


# The border texels of a padded face, by edge: padded (row, column) of the k-th
# border texel (k = 0 .. size - 1) of the top, bottom, left and right edge.
def _edge_texels(size: int, edge: int, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    last = size + 1
    fixed = np.full_like(k, (0, last, 0, last)[edge])
    return (fixed, k + 1) if edge < 2 else (k + 1, fixed)


# How a row or column index of a neighbour's texel follows k along an edge.
_EDGE_FORMS = ("first", "last", "along", "reverse")


def _edge_form(form: str, size: int, k: Any) -> Any:
    return {
        "first": 0 * k,
        "last": 0 * k + (size - 1),
        "along": k,
        "reverse": (size - 1) - k,
    }[form]


@functools.cache
def _edge_maps() -> tuple[tuple[int, int, int, str, str], ...]:
    """``(face, edge, neighbour, row form, column form)`` of the 24 face edges.

    The texel a border texel copies (:func:`_border_sources`, from the float64
    projection of its centre) is the neighbour face's first or last row or
    column, at ``k`` or ``size - 1 - k`` along the edge: the cube's adjacency,
    read off the projection at two sizes so that each index is one of
    :data:`_EDGE_FORMS` of ``k`` for every size.
    """
    maps = []
    for face in range(6):
        for edge in range(4):
            candidates = None
            for size in (4, 5):
                table = _border_sources(size)[0].reshape(6, size + 2, size + 2)
                k = np.arange(size)
                source = table[(face, *_edge_texels(size, edge, k))]
                neighbour, rest = np.divmod(source, size * size)
                row, col = np.divmod(rest, size)
                assert np.all(neighbour == neighbour[0])
                found = {
                    (int(neighbour[0]), r, c)
                    for r in _EDGE_FORMS
                    for c in _EDGE_FORMS
                    if np.array_equal(_edge_form(r, size, k), row)
                    and np.array_equal(_edge_form(c, size, k), col)
                }
                candidates = found if candidates is None else candidates & found
            assert candidates is not None and len(candidates) == 1
            ((neighbour_face, row_form, col_form),) = candidates
            maps.append((face, edge, neighbour_face, row_form, col_form))
    return tuple(maps)


# Offset and slope of each form: index = offset + slope k, offset in units of
# size - 1.
_FORM_COEFFICIENTS = {
    "first": (0, 0),
    "last": (1, 0),
    "along": (0, 1),
    "reverse": (1, -1),
}


# In the program, from iota and the 24 edge maps: no (6 (size + 2)^2,) index
# table is baked into every program that pads a cube (6.3 MB at 512^2 faces).
@functools.partial(jax.jit, static_argnames=("size",))
def _padded_sources(size: int) -> Array:
    k = jnp.arange(size, dtype=jnp.int32)[None, :]
    rows = np.zeros((4, 6, 5), np.int64)  # edge, face: neighbour, row, column
    for face, edge, neighbour, row_form, col_form in _edge_maps():
        rows[edge, face] = (neighbour, *_FORM_COEFFICIENTS[row_form], 0, 0)
        rows[edge, face, 3:] = _FORM_COEFFICIENTS[col_form]

    def edge_sources(edge: int) -> Array:
        # (6, size): the flat index of the texel each border texel of `edge` copies.
        n, ar, br, ac, bc = (
            np.asarray(rows[edge, :, m : m + 1], np.int32) for m in range(5)
        )
        last = size - 1
        return (n * size + ar * last + br * k) * size + ac * last + bc * k

    top, bottom, left, right = (edge_sources(e) for e in range(4))
    faces = jnp.arange(6, dtype=jnp.int32)[:, None, None]
    inner = jnp.arange(size, dtype=jnp.int32)
    own = (faces * size + inner[None, :, None]) * size + inner[None, None, :]
    middle = jnp.concatenate([left[:, :, None], own, right[:, :, None]], axis=2)
    # The corners are placeholders (texel 0): _pad_faces overwrites them.
    corner = jnp.zeros((6, 1), jnp.int32)
    top_row = jnp.concatenate([corner, top, corner], axis=1)[:, None, :]
    bottom_row = jnp.concatenate([corner, bottom, corner], axis=1)[:, None, :]
    table = jnp.concatenate([top_row, middle, bottom_row], axis=1)
    return table.reshape(-1)


@functools.cache
def _border_corners(size: int) -> tuple[np.ndarray, np.ndarray]:
    """``(corner_position, corner_sources)`` of :func:`_border_sources`, by the maps."""
    p = size + 2
    edges = {(f, e): (n, r, c) for f, e, n, r, c in _edge_maps()}

    def border(face: int, edge: int, k: int) -> int:
        neighbour, row_form, col_form = edges[(face, edge)]
        row = _edge_form(row_form, size, k)
        col = _edge_form(col_form, size, k)
        return (neighbour * size + row) * size + col

    corners = []
    corner_sources = []
    for f, i, j, ii_in, jj_in in _padded_corners(size):
        corners.append((f * p + i) * p + j)
        own = (f * size + ii_in - 1) * size + jj_in - 1
        along_row = border(f, 0 if i == 0 else 1, jj_in - 1)
        along_col = border(f, 2 if j == 0 else 3, ii_in - 1)
        corner_sources.append([own, along_row, along_col])
    return np.asarray(corners, np.int32), np.asarray(corner_sources, np.int32)


def _pad_faces(faces: Array) -> Array:
    """Faces with their seamless one-texel border, flattened: ``(6 (S+2)^2, C)``."""
    size = int(faces.shape[1])
    channels = int(faces.shape[-1])
    corner_position, corner_sources = _border_corners(size)
    flat = faces.reshape(6 * size * size, channels)
    if 6 * (size + 2) ** 2 <= _MAX_BAKED_TEXELS:
        # int32 whatever the x64 mode (the tables are cached across it).
        source = jnp.asarray(_border_sources(size)[0], jnp.int32)
    else:
        source = _padded_sources(size)
    padded = flat[source]
    c = flat[jnp.asarray(corner_sources, jnp.int32)]  # (24, 3, channels)
    # Mean of three as c0 + ((c1 - c0) + (c2 - c0)) / 3: exact for a constant.
    mean = c[:, 0] + ((c[:, 1] - c[:, 0]) + (c[:, 2] - c[:, 0])) / 3.0
    return padded.at[jnp.asarray(corner_position, jnp.int32)].set(mean)


def build_cube_mips(
    faces: Float[ArrayLike, "6 size size channels"], *, num_levels: int | None = None
) -> tuple[Float[Array, "6 _ _ channels"], ...]:
    r"""Mip chain of a cube map by 2x2 box filtering of each face.

    .. math:: L^{(m+1)}_{f,i,j} = \tfrac{1}{4}\big(L^{(m)}_{f,2i,2j} +
       L^{(m)}_{f,2i,2j+1} + L^{(m)}_{f,2i+1,2j} + L^{(m)}_{f,2i+1,2j+1}\big)

    Each face is filtered on its own (the box weights are texel-space, not
    solid-angle weights, as GPU mip generation does); lookups stay seamless
    because :func:`make_cube_map` pads every level.

    Args:
        faces: Level 0, ``(6, size, size, channels)``.
        num_levels: Number of levels including level 0, a static Python int;
            ``None`` (default) goes down to 1x1 and needs ``size`` a power of two.
            ``size`` must be divisible by :math:`2^{\text{num\_levels} - 1}`.

    Returns:
        The levels, level 0 (``faces`` itself) first; level ``m`` has size
        ``size / 2^m``. Linear in ``faces``.

    Raises:
        ValueError: If the shape is not a cube map's or the size cannot be halved
            ``num_levels - 1`` times.

    References:
        Williams. "Pyramidal Parametrics". SIGGRAPH 1983.
        https://doi.org/10.1145/964967.801126

    Examples:
        >>> levels = build_cube_mips(jnp.ones((6, 4, 4, 3)))
        >>> [level.shape[1] for level in levels], float(levels[-1][0, 0, 0, 0])
        ([4, 2, 1], 1.0)
    """
    faces = jnp.asarray(faces)
    if not jnp.issubdtype(faces.dtype, jnp.floating):
        faces = faces.astype(jnp.result_type(float))
    size = _check_faces(faces)
    if num_levels is None:
        if size & (size - 1):
            raise ValueError(
                f"a full mip chain needs a power-of-two face size, got {size}"
            )
        num_levels = size.bit_length()
    num_levels = _check_size("num_levels", num_levels)
    if size % (1 << (num_levels - 1)):
        raise ValueError(
            f"face size {size} cannot be halved {num_levels - 1} times "
            f"(num_levels={num_levels})"
        )
    levels = [faces]
    for _ in range(num_levels - 1):
        x = levels[-1]
        half = x.shape[1] // 2
        x = x.reshape(6, half, 2, half, 2, x.shape[-1])
        # Pairwise sums: exact for a constant (2c + 2c = 4c, times 1/4).
        a = x[:, :, 0, :, 0] + x[:, :, 0, :, 1]
        b = x[:, :, 1, :, 0] + x[:, :, 1, :, 1]
        levels.append(0.25 * (a + b))
    return tuple(levels)


def make_cube_map(
    levels: Float[ArrayLike, "6 size size channels"]
    | Sequence[Float[ArrayLike, "6 _ _ channels"]],
) -> CubeMap:
    r"""A :class:`CubeMap` from its faces or its mip levels, with seamless borders.

    .. math:: P_f = \begin{pmatrix} \bar c & B_{top} & \bar c \\ B_{left} & L_f &
       B_{right} \\ \bar c & B_{bottom} & \bar c \end{pmatrix}

    Each level ``L_f`` gets a border ``B`` of the adjacent texels of the four
    neighbouring faces and corners :math:`\bar c`, the mean of the three texels at
    the cube corner (see the module docstring). Use :func:`build_cube_mips` for a
    box-filtered chain, or pass prefiltered levels.

    Args:
        levels: One ``(6, size, size, channels)`` array (a single level) or a
            sequence of levels whose sizes halve from one to the next.

    Returns:
        The cube map, in the dtype of level 0. Linear in the texel values.

    Raises:
        ValueError: If a level is not ``(6, s, s, channels)``, the sizes do not
            halve, or the channel counts differ.

    References:
        Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
        Core Profile)", section 8.13.1 (seamless cube map filtering). Khronos
        Group, 2022. https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    Examples:
        >>> cube = make_cube_map(build_cube_mips(jnp.ones((6, 4, 4, 3))))
        >>> cube.num_levels, cube.padded.shape
        (3, (366, 3))
    """
    if isinstance(levels, jax.Array | np.ndarray) and np.ndim(levels) == 4:
        levels = [levels]
    arrays = [jnp.asarray(level) for level in levels]  # type: ignore[union-attr]
    if not arrays:
        raise ValueError("a cube map needs at least one level")
    dtype = _image_dtype(arrays[0])
    arrays = [a.astype(dtype) for a in arrays]
    size = _check_faces(arrays[0], "level 0")
    for m, a in enumerate(arrays[1:], start=1):
        want = size >> m
        if _check_faces(a, f"level {m}") != want or want << m != size:
            raise ValueError(
                f"level {m} must have size {size} / 2^{m}, got shape {a.shape} "
                f"(level 0 has size {size})"
            )
        if a.shape[-1] != arrays[0].shape[-1]:
            raise ValueError(
                f"level {m} has {a.shape[-1]} channels, level 0 has "
                f"{arrays[0].shape[-1]}"
            )
    padded = jnp.concatenate([_pad_faces(a) for a in arrays], axis=0)
    return CubeMap(levels=tuple(arrays), padded=padded)


def _cube_bilinear(
    padded: Array,
    face: Array,
    s: Array,
    t: Array,
    size: Array | int,
    offset: Array | int,
) -> Array:
    # Bilinear on one padded level: padded coordinates x = s S - 1/2 + 1 lie in
    # [1/2, S + 1/2], so the four taps stay inside the (S + 2)^2 padded face.
    size_f = jnp.asarray(size).astype(s.dtype)
    x = s * size_f + 0.5
    y = t * size_f + 0.5
    x0 = jnp.clip(jnp.floor(x), 0.0, size_f)
    y0 = jnp.clip(jnp.floor(y), 0.0, size_f)
    fx = jnp.clip(x - x0, 0.0, 1.0)
    fy = jnp.clip(y - y0, 0.0, 1.0)
    p = jnp.asarray(size) + 2
    base = offset + (face * p + y0.astype(jnp.int32)) * p + x0.astype(jnp.int32)
    # The four taps in one gather (one fused loop to compile, not four).
    taps = padded[jnp.stack([base, base + 1, base + p, base + p + 1], axis=-1)]
    top = _lerp(taps[..., 0, :], taps[..., 1, :], fx)
    bottom = _lerp(taps[..., 2, :], taps[..., 3, :], fx)
    return _lerp(top, bottom, fy)


def lookup_cube(
    cube: CubeMap, direction: Float[ArrayLike, "*batch 3"]
) -> Float[Array, "*batch channels"]:
    r"""Seamless bilinear lookup of a cube map's level 0 in a direction.

    With :math:`(f, s, t)` = :func:`direction_to_cube` and :math:`x = s\,S - 1/2`,
    :math:`y = t\,S - 1/2` (texel centres at integers),

    .. math:: L = \operatorname{lerp}\big(\operatorname{lerp}(P_{y_0 x_0},
       P_{y_0, x_0 + 1}, f_x),\ \operatorname{lerp}(P_{y_0 + 1, x_0},
       P_{y_0 + 1, x_0 + 1}, f_x),\ f_y\big)

    on the padded face :math:`P_f` of :func:`make_cube_map`, whose border makes the
    lookup continuous across every edge and corner.

    Args:
        cube: The cube map.
        direction: Direction, world frame; need not be unit length.

    Returns:
        Interpolated values, the cube map's dtype. Linear in the texel values;
        piecewise smooth in ``direction``.

    References:
        Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
        Core Profile)", sections 8.13-8.14. Khronos Group, 2022.
        https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    Examples:
        >>> faces = jnp.arange(6.0).reshape(6, 1, 1, 1)  # face index as value
        >>> cube = make_cube_map(faces)
        >>> lookup_cube(cube, jnp.array([0.0, -1.0, 0.0])).tolist()  # -Y centre
        [3.0]
    """
    return _lookup_cube(cube, jnp.asarray(direction))


# The lookups compile as one program per shape, also when called eagerly (each
# operation of an eager call would otherwise compile on its own).
@jax.jit
def _lookup_cube(cube: CubeMap, direction: Array) -> Array:
    dtype = cube.padded.dtype
    face, s, t = direction_to_cube(direction.astype(dtype))
    return _cube_bilinear(cube.padded, face, s, t, cube.size, 0)


def lookup_cube_trilinear(
    cube: CubeMap,
    direction: Float[ArrayLike, "*#batch 3"],
    level: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch channels"]:
    r"""Trilinear lookup: seamless bilinear in two mip levels, blended linearly.

    .. math:: L(\omega, \lambda) = \operatorname{lerp}\big(L_{m}(\omega),\
       L_{m+1}(\omega),\ \lambda - m\big), \quad m = \lfloor \lambda \rfloor,

    with :math:`\lambda` clamped to :math:`[0, M - 1]` for ``M`` levels and
    :math:`L_m` the bilinear lookup of level ``m`` (as :func:`lookup_cube`). Only the
    two levels needed are read, whatever ``M``.

    Args:
        cube: The cube map and its mips.
        direction: Direction, world frame; need not be unit length.
        level: Fractional mip level :math:`\lambda` (0 = finest).

    Returns:
        Interpolated values, the cube map's dtype. Linear in the texel values;
        piecewise smooth in ``direction`` and ``level`` (gradient in ``level``:
        the difference of the two levels, zero where it is clamped).

    References:
        Williams. "Pyramidal Parametrics". SIGGRAPH 1983.
        https://doi.org/10.1145/964967.801126

    Examples:
        >>> levels = [jnp.zeros((6, 2, 2, 1)), jnp.ones((6, 1, 1, 1))]
        >>> cube = make_cube_map(levels)
        >>> lookup_cube_trilinear(cube, jnp.array([0.0, 0.0, 1.0]), 0.25).tolist()
        [0.25]
    """
    return _lookup_cube_trilinear(cube, jnp.asarray(direction), jnp.asarray(level))


@jax.jit
def _lookup_cube_trilinear(cube: CubeMap, direction: Array, level: Array) -> Array:
    dtype = cube.padded.dtype
    direction = direction.astype(dtype)
    level = level.astype(dtype)
    batch = jnp.broadcast_shapes(direction.shape[:-1], level.shape)
    direction = jnp.broadcast_to(direction, (*batch, 3))
    level = jnp.broadcast_to(level, batch)
    face, s, t = direction_to_cube(direction)
    num = cube.num_levels
    sizes = [cube.size >> m for m in range(num)]
    offsets = np.cumsum([0] + [6 * (n + 2) ** 2 for n in sizes])[:-1]
    level = jnp.clip(level, 0.0, num - 1.0)
    m0 = jnp.clip(jnp.floor(level), 0.0, max(num - 2, 0)).astype(jnp.int32)
    m1 = jnp.minimum(m0 + 1, num - 1)
    frac = jnp.clip(level - m0.astype(dtype), 0.0, 1.0)
    size_table = jnp.asarray(sizes, jnp.int32)
    offset_table = jnp.asarray(offsets, jnp.int32)
    # Both levels along a new axis: their eight taps are one gather.
    both = _cube_bilinear(
        cube.padded,
        face[..., None],
        s[..., None],
        t[..., None],
        jnp.stack([size_table[m0], size_table[m1]], axis=-1),
        jnp.stack([offset_table[m0], offset_table[m1]], axis=-1),
    )
    return _lerp(both[..., 0, :], both[..., 1, :], frac)


# --------------------------------------------------------------------------------
# Conversions
# --------------------------------------------------------------------------------


def equirect_to_cube(
    image: Float[ArrayLike, "height width channels"], *, size: int
) -> Float[Array, "6 size size channels"]:
    r"""Resample an equirectangular map to cube faces (bilinear, at texel centres).

    .. math:: C_{f,i,j} = \text{lookup\_equirect}(\text{image},\ \omega_{f,i,j})

    at the cube texel centres :math:`\omega_{f,i,j}`
    (:func:`cube_texel_directions`). Point sampling: choose ``size`` near
    ``width / 4`` (the cube texel then matches the equirectangular one at the face
    centres); far smaller sizes alias, prefiltering is :mod:`jaxpbr.ibl`'s job.

    Args:
        image: ``(height, 2 height, channels)`` map.
        size: Texels per face edge, a static Python int.

    Returns:
        Faces in the layout of :mod:`jaxpbr.envmap`, the image's dtype; a constant
        image gives the same constant exactly. Linear in ``image``.

    References:
        Greene. "Environment Mapping and Other Applications of World
        Projections". IEEE Computer Graphics and Applications 6(11), 1986.
        https://doi.org/10.1109/MCG.1986.276658

    Examples:
        >>> faces = equirect_to_cube(jnp.full((8, 16, 3), 0.5), size=4)
        >>> faces.shape, float(faces[3, 1, 2, 0])
        ((6, 4, 4, 3), 0.5)
    """
    image = jnp.asarray(image)
    dtype = _image_dtype(image)
    _check_equirect(image)
    size = _check_size("size", size)
    directions = cube_texel_directions(size, dtype=dtype)
    return lookup_equirect(image.astype(dtype), directions)


def cube_to_equirect(
    faces: Float[ArrayLike, "6 size size channels"], *, height: int
) -> Float[Array, "height width channels"]:
    r"""Resample cube faces to an equirectangular map (seamless bilinear).

    .. math:: E_{i,j} = \text{lookup\_cube}(\text{faces},\ \omega_{i,j})

    at the equirectangular texel centres :math:`\omega_{i,j}`
    (:func:`equirect_texel_directions`), ``width = 2 height``.

    Args:
        faces: ``(6, size, size, channels)`` cube map (level 0).
        height: Rows of the result, a static Python int.

    Returns:
        ``(height, 2 height, channels)`` map, the faces' dtype; constant faces
        give the same constant exactly. Linear in ``faces``.

    References:
        Greene. "Environment Mapping and Other Applications of World
        Projections". IEEE Computer Graphics and Applications 6(11), 1986.
        https://doi.org/10.1109/MCG.1986.276658

    Examples:
        >>> image = cube_to_equirect(jnp.full((6, 4, 4, 3), 2.0), height=8)
        >>> image.shape, float(image[0, 5, 1])
        ((8, 16, 3), 2.0)
    """
    faces = jnp.asarray(faces)
    dtype = _image_dtype(faces)
    faces = faces.astype(dtype)
    size = _check_faces(faces)
    height = _check_size("height", height)
    directions = equirect_texel_directions(height, dtype=dtype)
    face, s, t = direction_to_cube(directions)
    return _cube_bilinear(_pad_faces(faces), face, s, t, size, 0)
