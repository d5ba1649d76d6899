r"""Analytic antialiasing of silhouettes (nvdiffrast's ``antialias``).

:func:`~jaxpbr.raster.rasterize` samples coverage at pixel centres, so an image
computed from its visibility buffer is piecewise constant in the vertex positions:
its gradient sees the shading inside triangles but not a silhouette moving across
pixels. :func:`antialias` blends the colours of neighbouring pixels across
silhouette edges by the coverage the edge's exact position implies (Laine et al.
2020, section 3.3), which makes the image continuous in the vertex positions and
gives their gradient the silhouette's motion.

**Conventions** are those of :mod:`jaxpbr.raster` (OpenGL clip space, row 0 at the
top, pixel centres at half-integers). Edges are handled in 2D homogeneous
coordinates :math:`(x, y, w)` of clip space (Olano and Greer 1997), never divided
by :math:`w`, so they are exact for triangles with a vertex behind the camera too.

**Edges in homogeneous coordinates.** With :math:`v_i = (x_i, y_i, w_i)` the clip
coordinates of a triangle's vertices and :math:`p = (X, Y, 1)` a point in NDC, the
edge function :math:`E_k(p) = (v_{k+1} \times v_{k+2}) \cdot p` vanishes on the
projected line of edge :math:`k` (it is linear in :math:`p`), and the
perspective-correct barycentrics are :math:`b_k = E_k / \sum_j E_j`. Since
:math:`\sum_k E_k(p)\, v_k = \det[v_0, v_1, v_2]\, p`, the surface point seen at
:math:`p` has :math:`w = \det / \sum_j E_j`; where it is in front of the eye
(:math:`w > 0`) and inside (:math:`b_k \ge 0`), every
:math:`g_k = \operatorname{sgn}(\det)\, E_k` is non-negative. So :math:`g_k \ge 0`
is "inside edge :math:`k`" for the visible part of the triangle, whatever the signs
of the vertices' :math:`w`. A neighbour across edge :math:`k` with third vertex
:math:`o` has its points next to the edge at :math:`q = e + \varepsilon (o - e)`
(:math:`e` on the edge, :math:`w_q > 0`), where :math:`g_k(q) \propto
\varepsilon\, m_k \cdot o` with :math:`m_k = \operatorname{sgn}(\det)\,
v_{k+1} \times v_{k+2}`: the neighbour lies on the side :math:`\operatorname{sgn}
(m_k \cdot o)` of the edge, again whatever the sign of :math:`w_o`.

**Topology.** An edge is a *silhouette* when no other triangle continues the
surface across it: it belongs to one triangle only, to three or more (non-manifold),
or its neighbour folds back onto the same side of it on screen. The neighbour of
each edge is what :func:`antialias_topology` precomputes (nvdiffrast's topology
hash): cache it when the triangles are fixed. It also lets :func:`antialias` follow
the surface across interior edges to the silhouette, where nvdiffrast looks at one
triangle only.

References:
    Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
    High-Performance Differentiable Rendering". ACM Transactions on Graphics
    39(6), 2020, section 3.3 (analytic antialiasing).
    https://doi.org/10.1145/3414685.3417861

    Olano, Greer. "Triangle scan conversion using 2D homogeneous coordinates".
    Graphics Hardware 1997. https://doi.org/10.1145/258694.258723
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Int

from jaxpbr.raster.rasterizer import Visibility

__all__ = ["antialias", "antialias_topology"]

# How far (in pixels, along the pixel-to-pixel segment) a silhouette crossing may lie
# outside the segment and still count, being then clamped onto it. The rasteriser
# evaluates its edge functions in window coordinates and this module in homogeneous
# NDC, so a pixel centre on an edge can be covered while its crossing is a few ulps
# outside the segment; nvdiffrast uses the same 1/16 pixel ("expect no more than
# 1/16 pixel inaccuracy", antialias.cu).
_CROSSING_SLACK = 1.0 / 16.0

# Interior edges a pixel-to-pixel segment may cross before reaching the silhouette.
# nvdiffrast looks at the near triangle's edges only (0 hops), which misses most of
# a coarse sphere's silhouette: there the last front-facing triangles are seen
# almost edge-on, sub-pixel thin, so the segment leaves the visible triangle
# through an interior edge first (an icosphere of 320 triangles at 48 x 48 blends
# 18 of its 72 horizontal background pairs with 0 hops, and the gradient of its
# image sum with respect to its scale is 759 against 2237 by finite differences;
# with 3 hops, 2235). Each hop costs one more evaluation of three edges per pair;
# more than 3 thin triangles within one pixel are rare at useful resolutions.
_MAX_HOPS = 3


def _degenerate_limit(dtype: jnp.dtype) -> float:
    """Least edge-function step per pixel treated as a crossing edge.

    Below it the edge is degenerate (its endpoints project onto one point, or its
    line passes through the eye) or exactly parallel to the segment. The crossing
    fraction :math:`t = g_A / (g_A - g_B)` has a gradient of order
    :math:`1 / (g_A - g_B)^2`; ``tiny ** (1/3)`` (2e-13 for float32, 3e-103 for
    float64) keeps that below ``tiny ** (-2/3)`` (1e25, 1e205), far from overflow,
    while lying far below any step of a real edge (of the order of the clip
    coordinates times the pixel size).
    """
    return float(jnp.finfo(dtype).tiny) ** (1.0 / 3.0)


def antialias_topology(
    triangles: Int[ArrayLike, "num_triangles 3"],
) -> Int[Array, "num_triangles 3"]:
    r"""The triangle across each edge: the mesh topology :func:`antialias` needs.

    Edge :math:`k` of triangle :math:`(i_0, i_1, i_2)` is the one opposite vertex
    :math:`i_k`, from :math:`i_{k+1}` to :math:`i_{k+2}` (indices mod 3). Its entry
    is the index of the one other triangle with the same two vertex indices (in
    either order), or -1 when there is none, when three or more triangles share
    the edge (non-manifold) or when the triangle repeats a vertex index; -1 edges
    are always silhouettes. The information of nvdiffrast's topology hash (which
    stores the neighbour's third vertex), found by sorting the
    :math:`3T` edges (:math:`O(T \log T)`, jit-compatible): compute it once per mesh
    and pass it to :func:`antialias`.

    Args:
        triangles: Vertex indices of each triangle, int32.

    Returns:
        Per triangle and edge, the index of the neighbouring triangle, int32, or
        -1.

    Raises:
        ValueError: On triangles that are not an int32 ``(T, 3)`` array.

    References:
        Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
        High-Performance Differentiable Rendering". ACM Transactions on Graphics
        39(6), 2020. https://doi.org/10.1145/3414685.3417861

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster.antialias import antialias_topology
        >>> # A quad as two triangles sharing the diagonal (0, 2).
        >>> tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)
        >>> antialias_topology(tris).tolist()
        [[-1, 1, -1], [-1, -1, 0]]
    """
    tris = _check_triangles(triangles)
    if tris.shape[0] == 0:
        return jnp.zeros((0, 3), jnp.int32)
    return _topology(tris)


@jax.jit
def _topology(tris: Array) -> Array:
    num = tris.shape[0]
    # Edge k of triangle t is (tris[t, k+1], tris[t, k+2]), opposite tris[t, k].
    a = jnp.stack([tris[:, 1], tris[:, 2], tris[:, 0]], axis=1).reshape(-1)
    b = jnp.stack([tris[:, 2], tris[:, 0], tris[:, 1]], axis=1).reshape(-1)
    index = jnp.arange(3 * num, dtype=jnp.int32)
    ok = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2])
    ok = ok & (tris[:, 2] != tris[:, 0])
    ok = jnp.repeat(ok, 3)
    # Canonical key (min, max); edges of triangles with repeated indices get
    # unique negative keys, so they never pair.
    lo = jnp.where(ok, jnp.minimum(a, b), -1 - index)
    hi = jnp.where(ok, jnp.maximum(a, b), -1)
    order = jnp.lexsort((lo, hi))  # by hi, then lo
    slo, shi = lo[order], hi[order]
    start = jnp.concatenate(
        [jnp.ones((1,), bool), (slo[1:] != slo[:-1]) | (shi[1:] != shi[:-1])]
    )
    group = jnp.cumsum(start.astype(jnp.int32)) - 1
    size = jax.ops.segment_sum(
        jnp.ones_like(group), group, num_segments=3 * num, indices_are_sorted=True
    )[group]
    first = jax.ops.segment_min(
        index, group, num_segments=3 * num, indices_are_sorted=True
    )[group]
    # In a group of two, the partner of sorted position j is the other position.
    partner = jnp.where(index == first, first + 1, first)
    partner = jnp.clip(partner, 0, 3 * num - 1)
    nb_sorted = jnp.where(size == 2, order[partner] // 3, -1).astype(jnp.int32)
    out = jnp.zeros((3 * num,), jnp.int32).at[order].set(nb_sorted)
    return out.reshape(num, 3)


def _check_triangles(triangles: ArrayLike) -> Array:
    tris = jnp.asarray(triangles)
    if tris.ndim != 2 or tris.shape[-1] != 3 or tris.dtype != jnp.int32:
        raise ValueError(
            f"triangles must be an int32 array of shape (T, 3), got {tris.dtype} "
            f"{tris.shape}"
        )
    return tris


def _cross(a: tuple[Array, ...], b: tuple[Array, ...]) -> tuple[Array, ...]:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def _edge_table(clip: Array, tris: Array, topology: Array) -> Array:
    r"""Per triangle, its oriented edge lines and silhouette flags, (T, 12).

    Columns ``3 k .. 3 k + 2`` hold :math:`m_k` with :math:`g_k(X, Y) = m_k \cdot
    (X, Y, 1)` positive inside (NDC :math:`X, Y`); columns ``9 + k`` are 1 for a
    silhouette edge :math:`k` (0 otherwise). See :func:`antialias` for the maths.
    """
    hom = jnp.stack([clip[:, 0], clip[:, 1], clip[:, 3]], axis=-1)  # (V, 3)
    corner = [hom[tris[:, k]] for k in range(3)]
    v = [tuple(c[:, q] for q in range(3)) for c in corner]
    n = [_cross(v[(k + 1) % 3], v[(k + 2) % 3]) for k in range(3)]
    det = v[0][0] * n[0][0] + v[0][1] * n[0][1] + v[0][2] * n[0][2]
    orient = jnp.sign(det)
    m = [tuple(orient * c for c in nk) for nk in n]
    cols: list[Array] = [c for mk in m for c in mk]
    for k in range(3):
        nb = topology[:, k]
        has = nb >= 0
        # The neighbour's third vertex: its index sum minus the edge's two.
        nb_tris = tris[jnp.where(has, nb, 0)]
        o_idx = nb_tris[:, 0] + nb_tris[:, 1] + nb_tris[:, 2]
        o_idx = o_idx - tris[:, (k + 1) % 3] - tris[:, (k + 2) % 3]
        o = hom[jnp.where(has, o_idx, 0)]
        side = m[k][0] * o[:, 0] + m[k][1] * o[:, 1] + m[k][2] * o[:, 2]
        # The neighbour's part next to the edge lies on the side sign(m . o) of
        # its line whatever the sign of o's w (module docstring); on the inside
        # side (or on the line, seen edge-on) it folds back: a silhouette. A
        # duplicate of the triangle itself has o = v_k, m . o = |det|: silhouette.
        # (The topology pairs only edges of two triangles, so o is in range.)
        silhouette = ~has | (side >= 0)
        cols.append(jax.lax.stop_gradient(silhouette.astype(clip.dtype)))
    return jnp.stack(cols, axis=-1)


def _pair_weights(
    table: Array,
    topology: Array,
    tid_a: Array,
    tid_b: Array,
    depth_a: Array,
    depth_b: Array,
    xa: Array,
    ya: Array,
    pixel: tuple[float, float],
    horizontal: bool,
    boost: Array,
) -> tuple[Array, Array]:
    """Blend weights of the pixel pairs (a, b): (weight of a, weight of b).

    ``b`` is the pixel right of ``a`` (``horizontal``) or below it; ``(xa, ya)``
    is ``a``'s centre in NDC and ``pixel`` the pixel size ``(2 / width, 2 /
    height)`` in NDC. The weight of ``a`` is the fraction of ``b``'s colour mixed
    into ``a``, and conversely.
    """
    dtype = table.dtype
    step = (pixel[0], 0.0) if horizontal else (0.0, -pixel[1])
    differ = tid_a != tid_b
    # nvdiffrast's choice: the covered pixel; of two covered ones the nearer.
    near_is_a = (tid_a >= 0) & ((tid_b < 0) | (depth_a < depth_b))
    tid = jnp.where(near_is_a, tid_a, tid_b)
    # Segment from the near pixel's centre A to the far one's B, in NDC.
    sign = jnp.where(near_is_a, 1.0, -1.0).astype(dtype)
    ax = jnp.where(near_is_a, xa, xa + step[0])
    ay = jnp.where(near_is_a, ya, ya + step[1])
    limit = _degenerate_limit(dtype)
    big = jnp.asarray(jnp.finfo(dtype).max, dtype)

    def hop(i: Array, carry: tuple[Array, ...]) -> tuple[Array, ...]:
        cur, active, hit, hit_t, hit_mx, hit_my = carry
        rows = table[cur]  # (..., 12)
        nbs = topology[cur]  # (..., 3)
        best_t = jnp.full(tid.shape, big, dtype)
        best_k = jnp.zeros(tid.shape, jnp.int32)
        for k in range(3):
            mx, my, mc = rows[..., 3 * k], rows[..., 3 * k + 1], rows[..., 3 * k + 2]
            g_a = mx * ax + my * ay + mc
            # g(A) - g(B), positive when the segment leaves the inside of edge k.
            drop = -sign * (mx * step[0] + my * step[1])
            ok = drop > limit
            t = jnp.where(ok, g_a / jnp.where(ok, drop, 1.0), big)
            better = t < best_t
            best_t = jnp.where(better, t, best_t)
            best_k = jnp.where(better, k, best_k)

        def pick(c0: int, c1: int, c2: int, src: Array = rows) -> Array:
            v0, v1, v2 = src[..., c0], src[..., c1], src[..., c2]
            return jnp.where(best_k == 0, v0, jnp.where(best_k == 1, v1, v2))

        silhouette = pick(9, 10, 11) > 0
        nxt = pick(0, 1, 2, nbs)
        inside = best_t < 1.0 + _CROSSING_SLACK
        go_on = active & ~silhouette & (nxt >= 0) & inside & (i < _MAX_HOPS)
        stop = active & ~go_on & silhouette & (best_t < big)
        return (
            jnp.where(go_on, nxt, cur),
            go_on,
            hit | stop,
            jnp.where(stop, best_t, hit_t),
            jnp.where(stop, pick(0, 3, 6), hit_mx),
            jnp.where(stop, pick(1, 4, 7), hit_my),
        )

    # Walk from the near triangle along the segment: while the exit edge is an
    # interior edge crossed before B, continue in the neighbour across it.
    start = differ & (tid >= 0)
    zeros = jnp.zeros(tid.shape, dtype)
    carry = (jnp.where(start, tid, 0), start, jnp.zeros(tid.shape, bool))
    carry = jax.lax.fori_loop(
        0, _MAX_HOPS + 1, hop, (*carry, jnp.full(tid.shape, big, dtype), zeros, zeros)
    )
    hit, best_t, mx, my = carry[2:]
    # Each edge is handled by one pair direction only: horizontal pairs take the
    # edges at least as steep as 45 degrees on screen, vertical pairs the others
    # (as nvdiffrast), so no edge's coverage is counted twice. In pixels the
    # line's normal is (mx * 2 / width, -my * 2 / height).
    ex = jnp.abs(mx) * pixel[0]
    ey = jnp.abs(my) * pixel[1]
    steep = ex >= ey if horizontal else ey > ex
    found = hit & steep
    found = found & (best_t > -_CROSSING_SLACK) & (best_t < 1.0 + _CROSSING_SLACK)
    t = jnp.clip(jnp.where(found, best_t, 0.5), 0.0, 1.0)
    # pos_gradient_boost scales the position gradient only; the value is t.
    t = t + (boost - 1.0) * (t - jax.lax.stop_gradient(t))
    alpha = 0.5 - t
    zero = jnp.zeros_like(alpha)
    w_near = jnp.where(found & (alpha > 0), alpha, zero)
    w_far = jnp.where(found & (alpha < 0), -alpha, zero)
    return jnp.where(near_is_a, w_near, w_far), jnp.where(near_is_a, w_far, w_near)


def _antialias_view(
    color: Array,
    tid: Array,
    depth: Array,
    clip: Array,
    tris: Array,
    topology: Array,
    boost: Array,
) -> Array:
    height, width = tid.shape
    dtype = color.dtype
    table = _edge_table(clip.astype(dtype), tris, topology)
    pixel = (2.0 / width, 2.0 / height)
    cols = (jnp.arange(width, dtype=dtype) + 0.5) * pixel[0] - 1.0
    rows = 1.0 - (jnp.arange(height, dtype=dtype) + 0.5) * pixel[1]
    X = jnp.broadcast_to(cols[None, :], (height, width))
    Y = jnp.broadcast_to(rows[:, None], (height, width))
    # Horizontal pairs (r, c) - (r, c + 1) and vertical pairs (r, c) - (r + 1, c).
    w_left, w_right = _pair_weights(
        table,
        topology,
        tid[:, :-1],
        tid[:, 1:],
        depth[:, :-1],
        depth[:, 1:],
        X[:, :-1],
        Y[:, :-1],
        pixel,
        True,
        boost,
    )
    w_top, w_bottom = _pair_weights(
        table,
        topology,
        tid[:-1],
        tid[1:],
        depth[:-1],
        depth[1:],
        X[:-1],
        Y[:-1],
        pixel,
        False,
        boost,
    )
    zc = jnp.zeros((height, 1), dtype)
    zr = jnp.zeros((1, width), dtype)
    # Per pixel, the weight towards each neighbour (0 past the border).
    to_right = jnp.concatenate([w_left, zc], axis=1)
    to_left = jnp.concatenate([zc, w_right], axis=1)
    to_down = jnp.concatenate([w_top, zr], axis=0)
    to_up = jnp.concatenate([zr, w_bottom], axis=0)
    c = color
    right = jnp.concatenate([c[:, 1:], c[:, -1:]], axis=1)
    left = jnp.concatenate([c[:, :1], c[:, :-1]], axis=1)
    down = jnp.concatenate([c[1:], c[-1:]], axis=0)
    up = jnp.concatenate([c[:1], c[:-1]], axis=0)
    total = to_right + to_left + to_down + to_up
    delta = (
        to_right[..., None] * (right - c)
        + to_left[..., None] * (left - c)
        + to_down[..., None] * (down - c)
        + to_up[..., None] * (up - c)
    )
    # Each weight is at most 1/2, so up to four of them could exceed 1 on a
    # sub-pixel feature; renormalising keeps the result a convex combination.
    scale = 1.0 / jnp.maximum(total, 1.0)
    blended = c + delta * scale[..., None]
    return jnp.where((total > 0)[..., None], blended, c)


@jax.jit
def _antialias_batch(
    color: Array,
    tid: Array,
    depth: Array,
    clip: Array,
    tris: Array,
    topology: Array | None,
    boost: Array,
) -> Array:
    if topology is None:
        topology = _topology(tris)
    batch = jnp.broadcast_shapes(color.shape[:-3], tid.shape[:-2], clip.shape[:-2])
    height, width, channels = color.shape[-3:]
    color = jnp.broadcast_to(color, (*batch, height, width, channels))
    tid = jnp.broadcast_to(tid, (*batch, height, width))
    depth = jnp.broadcast_to(depth, (*batch, height, width))
    clip = jnp.broadcast_to(clip, (*batch, *clip.shape[-2:]))
    out = jax.vmap(
        lambda c, i, d, p: _antialias_view(c, i, d, p, tris, topology, boost)
    )(
        color.reshape(-1, height, width, channels),
        tid.reshape(-1, height, width),
        depth.reshape(-1, height, width),
        clip.reshape(-1, *clip.shape[-2:]),
    )
    return out.reshape(*batch, height, width, channels)


def antialias(
    color: Float[ArrayLike, "*#batch height width channels"],
    visibility: Visibility,
    clip_positions: Float[ArrayLike, "*#batch num_vertices 4"],
    triangles: Int[ArrayLike, "num_triangles 3"],
    *,
    topology: Int[ArrayLike, "num_triangles 3"] | None = None,
    pos_gradient_boost: float | Float[ArrayLike, ""] = 1.0,
) -> Float[Array, "*batch height width channels"]:
    r"""Blend colours across silhouette edges by their exact position.

    For each pair of horizontally or vertically adjacent pixels :math:`A, B` whose
    ``triangle_id`` differ, the *near* pixel is the covered one (of two covered
    ones, the one of smaller depth); let :math:`A` be it, :math:`N` its triangle.
    The segment from :math:`A`'s centre to :math:`B`'s leaves :math:`N` through
    the edge :math:`k` of least crossing fraction

    .. math::

        t = \frac{g_k(A)}{g_k(A) - g_k(B)},\qquad
        g_k(P) = \operatorname{sgn}(\det[v_0, v_1, v_2])\,
        (v_{k+1} \times v_{k+2}) \cdot (X_P, Y_P, 1),

    with :math:`v_i = (x_i, y_i, w_i)` the clip coordinates of :math:`N`'s
    vertices and :math:`(X_P, Y_P)` the pixel centre in NDC (:math:`g_k \ge 0` on
    the visible part of :math:`N`). If that edge is an interior edge crossed
    before :math:`B`, the surface continues: the walk goes on in the neighbour
    across it, up to three hops (nvdiffrast stops at :math:`N`, which misses
    most silhouettes of coarse curved meshes, whose last front-facing triangles
    are sub-pixel thin). If the edge found is a silhouette (module docstring),
    :math:`t \in [-\tfrac1{16}, 1 + \tfrac1{16}]` (clamped to
    :math:`[0, 1]`) and the edge is steeper than 45 degrees on screen for a
    horizontal pair (flatter for a vertical one), the pair is blended by
    :math:`\alpha = |t - \tfrac12|`:

    .. math::

        c'_A \mathrel{+}= \alpha\,(c_B - c_A)\ \text{if } t < \tfrac12,\qquad
        c'_B \mathrel{+}= \alpha\,(c_A - c_B)\ \text{if } t > \tfrac12,

    i.e. the pixel the edge crosses into receives the other side's colour in
    proportion to the part of its width (along the segment) that the other side
    covers (nvdiffrast's rule). A pixel sums the blends of its up to four pairs;
    when their weights add up to more than 1 (sub-pixel slivers only) they are
    scaled to sum to 1, so the output is always a convex combination of a pixel
    and its four neighbours (a deviation from nvdiffrast, which does not clamp).

    **Contract.** Only pixels of a pair with different ``triangle_id`` change;
    every other pixel is returned bit for bit. The output approximates a
    box-filtered (area-sampled) image along silhouettes: per row (for steep edges)
    or column (for flat ones), the near surface covers the length it covers on the
    line through the pixel centres. It is continuous in the vertex positions while
    the pixel-pair topology is unchanged and also where a silhouette crosses a
    pixel centre (:math:`t \to 1` on one pair meets :math:`t \to 0` on the next).
    Discontinuities remain, as in nvdiffrast, where the exit edge changes between
    a silhouette and an interior edge (near vertices), where an edge passes 45
    degrees, at boundaries of the near-plane clipping (which are not antialiased)
    and at occlusions between intersecting surfaces (decided by pixel depths).
    Interior edges shared by two triangles facing the same way are never blended.

    Gradient contract (as nvdiffrast's): differentiable with respect to ``color``
    (weights :math:`1 - \sum \alpha` and :math:`\alpha`) and, through :math:`t`,
    to the ``clip_positions`` of the two endpoints of each blended silhouette edge
    (x, y and w); for a white-on-black image the gradient of the image sum with
    respect to a vertex is the sum over rows (or columns) of the motion of the
    silhouette's crossing: a one-sample-per-row (column) quadrature of the exact
    derivative of the covered area, :math:`\oint (\dot x \cdot \hat n)\,
    d\ell` over the silhouette (for a lone triangle, the derivative with respect
    to a vertex is half the perpendicular of the opposite edge). Its error is
    about one row per vertex: 5.5 % for a 25-pixel triangle, 1.3 % at 100
    pixels (see the tests). It is zero where :math:`t` is clamped,
    for unblended pairs and through ``visibility`` (its ``triangle_id`` and
    ``depth`` only select pairs; colours depending on barycentrics get their
    interior gradients through ``color``). ``pos_gradient_boost`` multiplies the
    position gradient (not the value, not the colour gradient). Degenerate or
    zero-area triangles, vertices at :math:`w = 0` or behind the camera, edges
    parallel to a pair's segment and background pairs give finite gradients.

    Args:
        color: Shaded image, e.g. from :func:`~jaxpbr.raster.interpolate` over
            ``visibility``; any number of channels, linear values.
        visibility: The visibility buffer of the same ``clip_positions`` and
            ``triangles`` (from :func:`~jaxpbr.raster.rasterize`).
        clip_positions: Clip-space vertex positions given to the rasteriser, one
            set per view over the leading axes (they broadcast against the
            image's batch axes).
        triangles: The triangles given to the rasteriser, int32.
        topology: :func:`antialias_topology` of ``triangles``; computed here when
            omitted (cache it for a fixed mesh).
        pos_gradient_boost: Factor on the gradient with respect to
            ``clip_positions`` (nvdiffrast's), e.g. to balance it against colour
            gradients in an optimisation; 1 is the true gradient.

    Returns:
        The antialiased image, of ``color``'s dtype, with the broadcast batch axes.

    Raises:
        ValueError: On triangles that are not an int32 ``(T, 3)`` array, clip
            positions without 4 coordinates, a ``color`` whose height and width
            differ from the visibility buffer's, or a ``topology`` that is not
            ``(T, 3)``.

    References:
        Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
        High-Performance Differentiable Rendering". ACM Transactions on Graphics
        39(6), 2020, section 3.3. https://doi.org/10.1145/3414685.3417861

        Olano, Greer. "Triangle scan conversion using 2D homogeneous coordinates".
        Graphics Hardware 1997. https://doi.org/10.1145/258694.258723

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster import rasterize
        >>> from jaxpbr.raster.antialias import antialias
        >>> # A white triangle whose right edge is the vertical x_ndc = 0.1: on a
        >>> # 1 x 4 image (pixel centres at x_ndc -0.75, -0.25, 0.25, 0.75) it
        >>> # covers a fifth of pixel 2 (x_ndc 0 to 0.5), not its centre.
        >>> clip = jnp.array([[-2.0, -3.0, 0.0, 1.0], [0.1, -3.0, 0.0, 1.0],
        ...                   [0.1, 3.0, 0.0, 1.0]])
        >>> tris = jnp.array([[0, 1, 2]], jnp.int32)
        >>> vis = rasterize(clip, tris, resolution=(1, 4))
        >>> vis.triangle_id.tolist()
        [[0, 0, -1, -1]]
        >>> white = (vis.triangle_id >= 0)[..., None].astype(jnp.float32)
        >>> out = antialias(white, vis, clip, tris)
        >>> [round(v, 4) for v in out[0, :, 0].tolist()]
        [1.0, 1.0, 0.2, 0.0]
    """
    tris = _check_triangles(triangles)
    c = jnp.asarray(color)
    if not jnp.issubdtype(c.dtype, jnp.floating):
        c = c.astype(jnp.result_type(float))
    clip = jnp.asarray(clip_positions)
    tid = jnp.asarray(visibility.triangle_id)
    depth = jnp.asarray(visibility.depth)
    if c.ndim < 3 or tid.ndim < 2 or c.shape[-3:-1] != tid.shape[-2:]:
        raise ValueError(
            f"color must be (*batch, height, width, channels) with the visibility "
            f"buffer's (height, width) = {tid.shape[-2:]}, got shape {c.shape}"
        )
    if clip.ndim < 2 or clip.shape[-1] != 4:
        raise ValueError(
            f"clip_positions must be (*batch, num_vertices, 4), got {clip.shape}"
        )
    topo = None
    if topology is not None:
        topo = jnp.asarray(topology).astype(jnp.int32)
        if topo.shape != tris.shape:
            raise ValueError(
                f"topology must be antialias_topology(triangles), of shape "
                f"{tris.shape}, got {topo.shape}"
            )
    if tris.shape[0] == 0:
        batch = jnp.broadcast_shapes(c.shape[:-3], tid.shape[:-2], clip.shape[:-2])
        return jnp.broadcast_to(c, (*batch, *c.shape[-3:]))
    boost = jnp.asarray(pos_gradient_boost, c.dtype)
    return _antialias_batch(c, tid, depth, clip, tris, topo, boost)
