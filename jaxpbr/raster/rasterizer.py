r"""The rasteriser: triangles in clip space to a visibility buffer.

:func:`rasterize` finds, for every pixel centre, the nearest triangle covering it,
and returns its index, the perspective-correct barycentrics of the pixel centre in
it (with their screen-space derivatives) and its window depth, as a
:class:`Visibility` pytree. The conventions (clip space, pixel centres, rows) are
those of :mod:`jaxpbr.raster`.

**Coverage.** A pixel centre :math:`p` is covered by a triangle when each of its
three edge functions (Pineda 1988)

.. math:: E_{ab}(p) = (b_x - a_x)(p_y - a_y) - (b_y - a_y)(p_x - a_x),

oriented to be positive inside, is positive, or zero on a *top* or *left* edge
(Direct3D's and OpenGL's usual tie rule, see the OpenGL 4.6 specification, section
14.6.1). In the image's y-down coordinates an oriented edge direction
:math:`(d_x, d_y)` is left when :math:`d_y < 0` and top when :math:`d_y = 0,\
d_x > 0`; of the two triangles sharing an edge exactly one sees it as top or left.
Each edge function is evaluated from its two endpoints in a canonical order
(lexicographic in :math:`(x, y)`) and then negated as needed (negation is exact
and rounding symmetric), so the two triangles sharing an edge compute values of
exactly opposite sign at every pixel: a pixel centre on a shared edge is drawn
exactly once, whatever the rounding, and a mesh is watertight. This needs the
shared endpoints to be the same floats: vertices are transformed to window
coordinates once per vertex (not per triangle), and a vertex made by clipping is
computed from its edge's endpoints in index order. Pixels farther than the far
plane (window depth above 1) are not covered; the near plane is clipped in
homogeneous space first, with the cases of :func:`jaxpbr.raster.clip_near_plane`.

**Binning, and why the cost is pixels + triangles.** Nothing of size pixels x
triangles is formed. Each (clipped) triangle's pixel bounding box, clamped to the
image, is cut into square tiles of ``4 x 4`` pixels anchored at the box's corner;
an off-screen, culled or degenerate triangle has no tiles. The (triangle, tile)
pairs form a work list, enumerated by a prefix sum of the per-triangle tile counts
(item :math:`j` belongs to the triangle found by binary search in the prefix sum),
so it has no fixed capacity: it is processed in passes of ``items_per_pass`` items,
as many passes as the scene needs (a ``lax.while_loop``). A pass evaluates its
``items_per_pass x 16`` candidate pixels in one vectorised fusion and merges them
into the depth and triangle-id buffers by two scatter-mins: the depth first, then
among the candidates at the new minimum the lowest (clipped) triangle index, so
the result is deterministic and independent of the pass size. The work is the
number of tiles, about the number of triangles plus their covered area over 16.

**Any number of triangles.** The prefix sum is an int32, so the triangles are
taken in segments of at most :math:`2^{30}` tiles each: a scene of any size is
drawn completely, one segment after another (33,000 screen-filling slivers at
1024 x 1024, 2.2e9 tiles, are three).
Memory is set by the image (a depth and an id buffer of ``height * width + 1``
entries, the resolve's planes) and by ``items_per_pass`` (the temporaries of one
pass), never by the number of triangles beyond their own arrays. Image sides are
at most :data:`jaxpbr._math.MAX_RESOLUTION` (32768), which keeps pixel indices
and one triangle's tile count inside int32.

**Any scale.** Each view's clip coordinates are rescaled by a power of two when
their magnitude is extreme (:func:`jaxpbr._math.normalize_homogeneous`), so the
products of three coordinates in the edge functions stay finite for scenes of
any size in the float range; ordinary magnitudes are left exactly as they are.

References:
    Pineda. "A parallel algorithm for polygon rasterization". SIGGRAPH 1988.
    https://doi.org/10.1145/54852.378457

    Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
    High-Performance Differentiable Rendering". ACM Transactions on Graphics
    39(6), 2020. https://doi.org/10.1145/3414685.3417861

    Olano, Greer. "Triangle scan conversion using 2D homogeneous coordinates".
    Graphics Hardware 1997. https://doi.org/10.1145/258694.258723

    Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
    Core Profile)", Khronos, 2019, sections 13.7 (clipping), 13.8 (coordinate
    transformations), 14.6 (polygons; 14.6.1 basic polygon rasterization).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from jaxpbr._math import (
    check_resolution,
    is_concrete,
    normalize_homogeneous,
    register_pytree,
)
from jaxpbr.raster.clip import clip_near_plane_indexed

__all__ = ["Visibility", "rasterize"]

# Side of the square pixel tiles triangles are binned into. 4 x 4 wastes least on
# the small triangles of real assets (a 6 x 6 box is 4 tiles, 64 candidates, as
# with one 8 x 8 tile; a 2 x 2 box is 16 candidates instead of 64), while larger
# triangles cost one work item per 16 pixels (see benchmarks/README.md).
_TILE = 4

# Most (triangle, tile) work items per pass by default: 2^16 items are 2^20
# candidate pixels, whose temporaries (about ten float32/int32 arrays) take some
# 40 MiB; more passes cost little (one O(pixels) merge each), so this bounds
# memory, never correctness. A smaller image gets a pass sized to it (see
# _default_items_per_pass), at least _MIN_ITEMS_PER_PASS items.
_ITEMS_PER_PASS = 1 << 16
_MIN_ITEMS_PER_PASS = 1 << 8

# Tiles enumerated by one int32 prefix sum (a segment of the triangles): a scene
# with more is processed in several segments. Half of int32's range, so that a
# segment's sums stay exact up to one triangle past it (see _segment).
_SEGMENT_TILES = 1 << 30

# Upper bound on items_per_pass: its candidate pixels (16 per item) and their
# flat indices stay well inside int32, and its temporaries near 10 GiB.
_MAX_ITEMS_PER_PASS = 1 << 24

# Triangle-id buffer value for "no triangle": above any clipped triangle index.
_NO_TRIANGLE = jnp.iinfo(jnp.int32).max


@register_pytree
@dataclasses.dataclass(frozen=True)
class Visibility:
    r"""A visibility buffer: which triangle each pixel sees, and where in it.

    Background pixels have ``triangle_id == -1`` and zeros elsewhere. For a
    covered pixel, ``barycentrics`` are the perspective-correct weights
    :math:`(b_0, b_1, b_2)` of the vertices ``triangles[triangle_id]`` (in that
    order) at the pixel centre: the surface point is
    :math:`\sum_k b_k x_k` for any vertex attribute :math:`x`, and
    :math:`\sum_k b_k = 1`. They are not clamped: float rounding may take a weight
    a few ulps outside ``[0, 1]`` on an edge.

    Attributes:
        triangle_id: Index of the visible triangle, int32; -1 for background.
        barycentrics: Perspective-correct barycentrics of the pixel centre.
        barycentrics_dx: Their derivative along +x (one pixel to the right).
        barycentrics_dy: Their derivative along +y (one pixel down, the next
            row).
        depth: Window depth in ``[0, 1]`` (0 at the near plane, 1 at the far
            plane; ``z_ndc / 2 + 1/2``), 0 for background.
    """

    triangle_id: Int[Array, "*batch height width"]
    barycentrics: Float[Array, "*batch height width 3"]
    barycentrics_dx: Float[Array, "*batch height width 3"]
    barycentrics_dy: Float[Array, "*batch height width 3"]
    depth: Float[Array, "*batch height width"]


def _cross3(a: tuple[Array, ...], b: tuple[Array, ...]) -> tuple[Array, ...]:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def _safe_reciprocal(x: Array) -> tuple[Array, Array]:
    ok = x != 0
    return ok, jnp.where(ok, 1.0 / jnp.where(ok, x, jnp.ones_like(x)), 0.0)


def _geometry(
    v: Array, height: int, width: int, cull_backfaces: bool
) -> dict[str, Array]:
    """Pixel box, tile count and validity of triangles from window coordinates.

    ``v`` is (N, 3, 4): per vertex (x, y, z, w_ok) with x right, y down and z the
    window depth. Written on (N,) arrays: reductions over a size-3 axis compile to
    slow, poorly vectorised loops on the XLA CPU backend (see jaxpbr._math). The
    set-up and every work item call this on the same stored values, so they agree
    bit for bit on the box and the tile count.
    """
    xs = [v[:, k, 0] for k in range(3)]
    ys = [v[:, k, 1] for k in range(3)]
    x0, x1, x2 = xs
    y0, y1, y2 = ys
    area2 = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    valid = (v[:, 0, 3] > 0) & (v[:, 1, 3] > 0) & (v[:, 2, 3] > 0)
    valid = valid & jnp.isfinite(area2) & (area2 != 0)
    if cull_backfaces:
        # Counter-clockwise in NDC (y up) is front facing (glFrontFace(GL_CCW));
        # with y down that is a negative area.
        valid = valid & (area2 < 0)
    # Pixel box: columns j with j + 1/2 in [min x, max x], clamped to the image.
    # Clamping the floats first keeps the int conversion in range.
    big_w, big_h = float(width + 1), float(height + 1)
    xmin = jnp.clip(jnp.minimum(x0, jnp.minimum(x1, x2)), -1.0, big_w)
    xmax = jnp.clip(jnp.maximum(x0, jnp.maximum(x1, x2)), -1.0, big_w)
    ymin = jnp.clip(jnp.minimum(y0, jnp.minimum(y1, y2)), -1.0, big_h)
    ymax = jnp.clip(jnp.maximum(y0, jnp.maximum(y1, y2)), -1.0, big_h)
    j0 = jnp.maximum(jnp.ceil(xmin - 0.5).astype(jnp.int32), 0)
    j1 = jnp.minimum(jnp.floor(xmax - 0.5).astype(jnp.int32), width - 1)
    i0 = jnp.maximum(jnp.ceil(ymin - 0.5).astype(jnp.int32), 0)
    i1 = jnp.minimum(jnp.floor(ymax - 0.5).astype(jnp.int32), height - 1)
    nx = jnp.maximum(j1 - j0 + _TILE, 0) // _TILE
    ny = jnp.maximum(i1 - i0 + _TILE, 0) // _TILE
    return {
        "area2": area2,
        "count": jnp.where(valid, nx * ny, 0),
        "j0": j0,
        "i0": i0,
        "j1": j1,
        "i1": i1,
        "nx": jnp.maximum(nx, 1),
    }


def _setup(
    clip: Array, tris: Array, height: int, width: int, cull_backfaces: bool
) -> tuple[Array, Array, Array]:
    """Window vertices (V + 2T, 4), clipped triangles (2T, 3) and tile counts (2T,).

    Clipped triangles ``t`` and ``T + t`` are the two parts of triangle ``t``;
    their vertices index the original vertices and the 2T new ones on the near
    plane (see ``clip_near_plane_indexed``), so shared vertices stay shared.
    """
    clip = jax.lax.stop_gradient(clip)
    new, sub, valid = clip_near_plane_indexed(clip, tris)
    # A triangle with an index outside [0, V) or a non-finite vertex is not drawn
    # (see rasterize).
    in_range = jnp.all((tris >= 0) & (tris < clip.shape[0]), axis=-1)
    finite = jnp.all(jnp.isfinite(clip), axis=-1)[tris].all(axis=-1)
    drawable = in_range & finite
    valid = valid & jnp.concatenate([drawable, drawable])
    allc = jnp.concatenate([clip, new])
    w = allc[:, 3]
    ok = w > 0
    inv_w = jnp.where(ok, 1.0 / jnp.where(ok, w, 1.0), 0.0)
    # Window coordinates: x right, y down (row 0 at the top), pixel centres at
    # half-integers; depth z_ndc / 2 + 1/2 (glDepthRange(0, 1)).
    x = (0.5 * allc[:, 0] * inv_w + 0.5) * width
    y = (0.5 - 0.5 * allc[:, 1] * inv_w) * height
    z = 0.5 * allc[:, 2] * inv_w + 0.5
    finite = jnp.isfinite(x) & jnp.isfinite(y) & jnp.isfinite(z)
    verts = jnp.stack([x, y, z, (ok & finite).astype(x.dtype)], axis=-1)
    # Materialised once, so that the counts here and the work items read the
    # same bits.
    verts = jax.lax.optimization_barrier(verts)
    geo = _geometry(
        jax.lax.optimization_barrier(verts[sub]), height, width, cull_backfaces
    )
    counts = jnp.where(valid, geo["count"], 0)
    return verts, sub, counts


def _segment(counts: Array, start: Array, limit: int) -> tuple[Array, Array]:
    """The next segment of clipped triangles, ``[start, stop)``, and its tile ends.

    The segment is the longest run from ``start`` with at most ``limit`` tiles,
    and ``ends`` the inclusive prefix sum of its counts (zero before ``start``,
    constant from ``stop`` on). One int32 prefix sum serves both: integer sums
    wrap modulo ``2^32``, and up to the first slot past ``limit`` the true sums
    stay below ``limit`` plus one triangle's count (at most ``2^26`` at the
    largest resolution), far below ``2^31``, so they are exact there, whatever
    the sum does after. Every segment holds at least one triangle.
    """
    num_slots = counts.shape[0]
    slot = jnp.arange(num_slots, dtype=jnp.int32)
    sums = jnp.cumsum(jnp.where(slot >= start, counts, 0))
    over = sums > limit
    stop = jnp.where(jnp.any(over), jnp.argmax(over), num_slots).astype(jnp.int32)
    stop = jnp.maximum(stop, start + 1)  # progress even past ``limit``
    ends = jnp.where(slot < stop, sums, sums[stop - 1])
    return stop, ends


def _coverage(
    verts: Array,
    sub: Array,
    counts: Array,
    height: int,
    width: int,
    items_per_pass: int,
    cull_backfaces: bool,
    segment_tiles: int = _SEGMENT_TILES,
) -> Array:
    """Per pixel, the index of the nearest covering clipped triangle (or sentinel)."""
    dtype = verts.dtype
    num_pixels = height * width
    num_slots = counts.shape[0]
    offset = jnp.arange(_TILE * _TILE, dtype=jnp.int32)
    ox = (offset % _TILE)[None, :]
    oy = (offset // _TILE)[None, :]
    item = jnp.arange(items_per_pass, dtype=jnp.int32)

    def one_pass(
        ends: Array, total: Array, state: tuple[Array, Array, Array]
    ) -> tuple[Array, Array, Array]:
        k, zbuf, idbuf = state
        j = k * items_per_pass + item
        live = j < total
        t = jnp.searchsorted(ends, j, side="right").astype(jnp.int32)
        t = jnp.minimum(t, num_slots - 1)
        v = jax.lax.optimization_barrier(verts[sub[t]])  # (C, 3, 4), gathered once
        geo = _geometry(v, height, width, cull_backfaces)
        local = j - (ends[t] - counts[t])
        wy = local // geo["nx"]
        wx = local - wy * geo["nx"]
        xs = [v[:, q, 0] for q in range(3)]
        ys = [v[:, q, 1] for q in range(3)]
        zs = [v[:, q, 2] for q in range(3)]
        orient = jnp.where(geo["area2"] > 0, 1.0, -1.0).astype(dtype)
        edges = []
        for i in range(3):
            ax, ay = xs[(i + 1) % 3], ys[(i + 1) % 3]
            bx, by = xs[(i + 2) % 3], ys[(i + 2) % 3]
            # Canonical endpoint P (lexicographically first) and direction D,
            # oriented by s = +-1 so that the edge function is positive inside.
            # Negation is exact and rounding symmetric, so a neighbour sharing the
            # edge (same P, opposite s) computes exactly the negated value.
            a_first = (ax < bx) | ((ax == bx) & (ay <= by))
            sign = orient * jnp.where(a_first, 1.0, -1.0).astype(dtype)
            edges += [
                jnp.where(a_first, ax, bx),
                jnp.where(a_first, ay, by),
                sign * jnp.where(a_first, bx - ax, ax - bx),
                sign * jnp.where(a_first, by - ay, ay - by),
            ]
        # Depth plane through the three vertices, anchored at vertex 0.
        _, inv_area2 = _safe_reciprocal(geo["area2"])
        x0, x1, x2 = xs
        y0, y1, y2 = ys
        z0, z1, z2 = zs
        gx = ((z1 - z0) * (y2 - y0) - (y1 - y0) * (z2 - z0)) * inv_area2
        gy = ((x1 - x0) * (z2 - z0) - (z1 - z0) * (x2 - x0)) * inv_area2
        left = geo["j0"] + _TILE * wx
        top = geo["i0"] + _TILE * wy
        # Per-item values materialised once (XLA would otherwise recompute them
        # for each of the item's 16 candidate pixels).
        per_item = jax.lax.optimization_barrier(
            (edges, x0, y0, z0, gx, gy, left, top, geo["j1"], geo["i1"], live)
        )
        edges, x0, y0, z0, gx, gy, left, top, j1, i1, live = (
            per_item[0],
            *(a[:, None] for a in per_item[1:]),
        )
        col = left + ox  # (C, 16)
        row = top + oy
        hit = live & (col <= j1) & (row <= i1)
        fx = col.astype(dtype) + 0.5
        fy = row.astype(dtype) + 0.5
        for i in range(3):
            px, py, dx, dy = (e[:, None] for e in edges[4 * i : 4 * i + 4])
            edge = dx * (fy - py) - dy * (fx - px)
            # Top-left: the oriented direction points up (y down) or exactly right.
            tie = (dy < 0) | ((dy == 0) & (dx > 0))
            hit = hit & ((edge > 0) | ((edge == 0) & tie))
        z = z0 + gx * (fx - x0) + gy * (fy - y0)
        hit = hit & (z <= 1)
        flat = jnp.where(hit, row * width + col, num_pixels)
        new_z = zbuf.at[flat].min(z, mode="promise_in_bounds")
        # A pixel whose depth decreased lost its previous triangle.
        idbuf = jnp.where(new_z < zbuf, _NO_TRIANGLE, idbuf)
        at_min = hit & (new_z[flat] == z)
        ids = jnp.broadcast_to(t[:, None], flat.shape)
        idbuf = idbuf.at[jnp.where(at_min, flat, num_pixels)].min(
            ids, mode="promise_in_bounds"
        )
        return k + 1, new_z, idbuf

    def segment(state: tuple[Array, Array, Array]) -> tuple[Array, Array, Array]:
        start, zbuf, idbuf = state
        stop, ends = _segment(counts, start, segment_tiles)
        total = ends[-1]
        num_passes = (total + (items_per_pass - 1)) // items_per_pass
        _, zbuf, idbuf = jax.lax.while_loop(
            lambda s: s[0] < num_passes,
            functools.partial(one_pass, ends, total),
            (jnp.int32(0), zbuf, idbuf),
        )
        return stop, zbuf, idbuf

    # One slot past the image absorbs the candidates that miss.
    zbuf = jnp.full((num_pixels + 1,), jnp.inf, dtype)
    idbuf = jnp.full((num_pixels + 1,), _NO_TRIANGLE, jnp.int32)
    _, _, idbuf = jax.lax.while_loop(
        lambda s: s[0] < num_slots, segment, (jnp.int32(0), zbuf, idbuf)
    )
    return idbuf[:num_pixels]


def _resolve(
    clip: Array, tris: Array, sub_id: Array, height: int, width: int
) -> Visibility:
    r"""Barycentrics, derivatives and depth of each pixel's triangle (differentiable).

    For the triangle's clip-space vertices :math:`c_k` and the pixel centre
    :math:`(X, Y)` in NDC, the point :math:`\sum_k b_k c_k` projects onto the pixel
    when :math:`\sum_k b_k u_k = \sum_k b_k v_k = 0` with :math:`u_k = x_k - X w_k`
    and :math:`v_k = y_k - Y w_k`, so :math:`b = (u \times v) / \sum (u \times v)`
    (2D homogeneous rasterisation, Olano and Greer 1997): exact for triangles
    crossing the near plane too, without the clipped vertices.
    """
    dtype = clip.dtype
    sub_id = sub_id.reshape(height, width)
    covered = sub_id != _NO_TRIANGLE
    num = tris.shape[0]
    tid = jnp.where(covered, jnp.where(sub_id >= num, sub_id - num, sub_id), 0)
    # One row per triangle (its three clip-space vertices), one gather per pixel.
    table = clip[tris].reshape(num, 12)
    g = table[tid]  # (H, W, 12): x, y, z, w of vertex 0, then of 1 and 2
    xs, ys, zs, ws = (tuple(g[..., 4 * k + q] for k in range(3)) for q in range(4))
    cols = jnp.arange(width, dtype=dtype)[None, :] + 0.5
    rows = jnp.arange(height, dtype=dtype)[:, None] + 0.5
    X = 2.0 * cols / width - 1.0  # (1, W)
    Y = 1.0 - 2.0 * rows / height  # (H, 1)
    u = tuple(xs[k] - X * ws[k] for k in range(3))
    v = tuple(ys[k] - Y * ws[k] for k in range(3))
    minus_w = tuple(-wk for wk in ws)
    n = _cross3(u, v)
    n_dx = _cross3(minus_w, v)  # d(u x v)/dX
    n_dy = _cross3(u, minus_w)  # d(u x v)/dY
    s = n[0] + n[1] + n[2]
    ok, inv_s = _safe_reciprocal(s)
    ok = ok & covered
    b = tuple(nk * inv_s for nk in n)
    s_dx = n_dx[0] + n_dx[1] + n_dx[2]
    s_dy = n_dy[0] + n_dy[1] + n_dy[2]
    # d/dpx = 2 / width d/dX; d/dpy = -2 / height d/dY (rows go down).
    b_dx = tuple((n_dx[k] - b[k] * s_dx) * inv_s * (2.0 / width) for k in range(3))
    b_dy = tuple((n_dy[k] - b[k] * s_dy) * inv_s * (-2.0 / height) for k in range(3))
    zc = b[0] * zs[0] + b[1] * zs[1] + b[2] * zs[2]
    wc = b[0] * ws[0] + b[1] * ws[1] + b[2] * ws[2]
    ok_w, inv_w = _safe_reciprocal(wc)
    ok = ok & ok_w
    depth = jnp.clip(0.5 * zc * inv_w + 0.5, 0.0, 1.0)

    # Each channel as an (H, W) plane of its own first: an interleaved (H, W, 3)
    # output computed directly runs about 6x slower on the XLA CPU backend (its
    # loop re-evaluates and fails to vectorise the shared expression per channel).
    planes = jax.lax.optimization_barrier(
        tuple(jnp.where(ok, p, 0.0) for p in (*b, *b_dx, *b_dy))
    )

    def image(parts: tuple[Array, ...]) -> Array:
        return jnp.stack(parts, axis=-1)

    return Visibility(
        triangle_id=jnp.where(covered, tid, -1),
        barycentrics=image(planes[0:3]),
        barycentrics_dx=image(planes[3:6]),
        barycentrics_dy=image(planes[6:9]),
        depth=jnp.where(ok, depth, 0.0),
    )


def _rasterize_view(
    clip: Array,
    tris: Array,
    height: int,
    width: int,
    cull_backfaces: bool,
    items_per_pass: int,
) -> Visibility:
    clip = normalize_homogeneous(clip)
    verts, sub, counts = _setup(clip, tris, height, width, cull_backfaces)
    sub_id = _coverage(
        verts, sub, counts, height, width, items_per_pass, cull_backfaces
    )
    return _resolve(clip, tris, sub_id, height, width)


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5))
def _rasterize_batch(
    clip: Array,
    tris: Array,
    height: int,
    width: int,
    cull_backfaces: bool,
    items_per_pass: int,
) -> Visibility:
    batch = clip.shape[:-2]
    flat = clip.reshape(-1, *clip.shape[-2:])
    # Views one after another (lax.map), not vmapped: each view runs only the
    # passes it needs and the pass temporaries are not multiplied by the batch
    # size. (A user's jax.vmap of rasterize does batch them: set items_per_pass
    # accordingly.)
    out = jax.lax.map(
        lambda cv: _rasterize_view(
            cv, tris, height, width, cull_backfaces, items_per_pass
        ),
        flat,
    )
    return jax.tree_util.tree_map(lambda a: a.reshape(*batch, *a.shape[1:]), out)


def _default_items_per_pass(height: int, width: int) -> int:
    """Four items per tile of the image, a power of two in [2^8, 2^16].

    A pass then holds about the covered tiles of a typical frame (its area with
    depth complexity and the boxes' margins, a few times the image's tiles);
    a scene with more items takes more passes, each with no more empty
    candidates than the image has pixels. The size depends on the image only,
    so a scene's program does not change with its triangle count.
    """
    tiles = -(-height // _TILE) * -(-width // _TILE)
    items = 1 << max(4 * tiles - 1, 1).bit_length()
    return min(max(items, _MIN_ITEMS_PER_PASS), _ITEMS_PER_PASS)


def rasterize(
    clip_positions: Float[ArrayLike, "*batch num_vertices 4"],
    triangles: Int[ArrayLike, "num_triangles 3"],
    *,
    resolution: tuple[int, int],
    cull_backfaces: bool = False,
    items_per_pass: int | None = None,
) -> Visibility:
    r"""Visibility buffer of triangles given in clip space (nvdiffrast's rasterize).

    For each pixel centre :math:`p` (at half-integer window coordinates), the
    covering triangle with the least window depth wins (ties: the lower index),
    after clipping against the near plane; coverage follows the top-left rule, so
    a watertight mesh covers each pixel it spans exactly once. The barycentrics are
    perspective-correct (exact in clip space, also for triangles crossing the near
    plane) and their screen-space derivatives are analytic:

    .. math::

        b = \frac{u \times v}{\mathbf 1 \cdot (u \times v)},\quad
        u_k = x_k - X w_k,\ v_k = y_k - Y w_k,

    with :math:`(X, Y)` the pixel centre in NDC and :math:`(x_k, y_k, w_k)` the
    clip coordinates of vertex :math:`k`; the window depth is
    :math:`\tfrac12 (\sum_k b_k z_k) / (\sum_k b_k w_k) + \tfrac12`. See the module
    docstring for the tie rule and the binning.

    Gradient contract (as nvdiffrast's): ``triangle_id`` (which triangle covers
    which pixel) is discrete and has no gradient; ``barycentrics``, their
    derivatives and ``depth`` are differentiable with respect to
    ``clip_positions`` of the visible triangle's vertices, with the coverage held
    fixed, and are zero (with zero gradient) on background pixels. Gradients from
    visibility changes at silhouettes would need an antialiasing primitive, which
    this is not.

    Args:
        clip_positions: Clip-space vertex positions :math:`(x, y, z, w)`
            (e.g. from :func:`jaxpbr.raster.transform_points`), one set per view
            over the leading axes.
        triangles: Vertex indices of each triangle, int32, in
            ``[0, num_vertices)``, shared by all views. Concrete indices out of
            that range raise; under ``jit`` (traced indices) a triangle with
            an index out of range is not drawn. Nor is a triangle with a
            non-finite vertex coordinate.
        resolution: Image size ``(height, width)`` in pixels, each in
            ``[1, 32768]``.
        cull_backfaces: Skip triangles that are clockwise in NDC (seen from
            behind, with OpenGL's default ``glFrontFace(GL_CCW)``).
        items_per_pass: (triangle, 4 x 4 tile) work items evaluated per pass; a
            memory/speed trade-off only: any scene is rendered completely, in as
            many passes as it needs. ``None``: four per 4 x 4 tile of the image,
            rounded up to a power of two in :math:`[2^8, 2^{16}]`.

    Returns:
        The visibility buffer, with image axes ``(*batch, height, width)``.

    Raises:
        ValueError: On a bad resolution or ``items_per_pass`` (at most
            :math:`2^{24}`), on ``clip_positions`` not of shape ``(..., V, 4)``,
            on triangles that are not an int32 ``(T, 3)`` array, or on concrete
            triangle indices outside ``[0, V)``.

    References:
        Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
        High-Performance Differentiable Rendering". ACM Transactions on Graphics
        39(6), 2020. https://doi.org/10.1145/3414685.3417861

        Pineda. "A parallel algorithm for polygon rasterization". SIGGRAPH 1988.
        https://doi.org/10.1145/54852.378457

        OpenGL 4.6 core specification, sections 13.7 and 14.6.1.

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster import rasterize
        >>> # A right triangle over the lower-left half of NDC, depth 0 (z = 0).
        >>> clip = jnp.array([[-1.0, -1.0, 0.0, 1.0], [1.0, -1.0, 0.0, 1.0],
        ...                   [-1.0, 1.0, 0.0, 1.0]])
        >>> vis = rasterize(clip, jnp.array([[0, 1, 2]], jnp.int32),
        ...                 resolution=(2, 2))
        >>> # Row 0 is the top. The centres (0.5, 0.5) and (1.5, 1.5) lie on the
        >>> # hypotenuse, a right edge of this triangle: not covered (tie rule).
        >>> print(vis.triangle_id)
        [[-1 -1]
         [ 0 -1]]
        >>> vis.barycentrics[1, 0].tolist()  # pixel centre (0.5, 1.5): NDC (-1/2, -1/2)
        [0.5, 0.25, 0.25]
        >>> print(vis.depth[1, 0])
        0.5
    """
    height, width = check_resolution(resolution)
    if items_per_pass is None:
        items_per_pass = _default_items_per_pass(height, width)
    if not 1 <= int(items_per_pass) <= _MAX_ITEMS_PER_PASS:
        raise ValueError(
            f"items_per_pass must be in [1, {_MAX_ITEMS_PER_PASS}], got "
            f"{items_per_pass}"
        )
    tris = jnp.asarray(triangles)
    if tris.ndim != 2 or tris.shape[-1] != 3 or tris.dtype != jnp.int32:
        raise ValueError(
            f"triangles must be an int32 array of shape (T, 3), got {tris.dtype} "
            f"{tris.shape}"
        )
    clip = jnp.asarray(clip_positions)
    if clip.ndim < 2 or clip.shape[-1] != 4:
        raise ValueError(
            f"clip_positions must have shape (..., V, 4), got {clip.shape}"
        )
    num_vertices = clip.shape[-2]
    if is_concrete(tris) and tris.size:
        host = np.asarray(tris)
        lo, hi = int(host.min()), int(host.max())
        if lo < 0 or hi >= num_vertices:
            raise ValueError(
                f"triangles must index vertices in [0, {num_vertices}) (the "
                f"vertices of clip_positions), got indices in [{lo}, {hi}]"
            )
    if not jnp.issubdtype(clip.dtype, jnp.floating):
        clip = clip.astype(jnp.result_type(float))
    if tris.shape[0] == 0:
        batch = clip.shape[:-2]
        zeros = jnp.zeros((*batch, height, width, 3), clip.dtype)
        return Visibility(
            triangle_id=jnp.full((*batch, height, width), -1, jnp.int32),
            barycentrics=zeros,
            barycentrics_dx=zeros,
            barycentrics_dy=zeros,
            depth=zeros[..., 0],
        )
    return _rasterize_batch(
        clip, tris, height, width, bool(cull_backfaces), int(items_per_pass)
    )
