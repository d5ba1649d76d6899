r"""Clipping of triangles against the near plane, in homogeneous clip space.

A triangle is clipped against the near plane :math:`z = -w` (OpenGL clip space,
inside where :math:`d = z + w \ge 0`) before the division by :math:`w`, so a
triangle with vertices behind the camera renders as the part in front of it and
never wraps around through infinity. Cutting a triangle by a plane leaves a
triangle or a quadrilateral, so each input triangle ``t`` of ``T`` becomes exactly
two output triangles, ``t`` and ``T + t`` (fixed shapes under ``jit``), the second
one marked invalid unless the cut left a quadrilateral:

=======================  ===============================  ===================
vertices with d >= 0     output t                         output T + t
=======================  ===============================  ===================
3                        the triangle itself              invalid
2 (A outside; B, C in)   (B, C, CA)                       (B, CA, AB)
1 (A inside)             (A, AB, AC)                      invalid
0                        invalid                          invalid
=======================  ===============================  ===================

where :math:`A, B, C` are the vertices in their cyclic order starting from the odd
one out (so the winding, hence the facing, is kept) and :math:`XY` is the point of
edge :math:`XY` on the plane. Only the near plane is clipped against: the side
planes are handled by the rasteriser's screen bounds (a guard band) and the far
plane by its per-pixel depth test, which select the same pixels. Matrices for
which :math:`w \le 0` in front of the near plane (none of :mod:`.camera`'s) get
such triangles culled by :func:`jaxpbr.raster.rasterize`.

A new vertex is computed from its edge's two endpoints taken in the order of
their vertex indices, so the two triangles sharing a clipped edge get bit-identical
vertices there, which the watertight coverage rule of
:func:`jaxpbr.raster.rasterize` needs.

References:
    Sutherland, Hodgman. "Reentrant polygon clipping". Communications of the ACM
    17(1), 1974. https://doi.org/10.1145/360767.360802

    Blinn, Newell. "Clipping using homogeneous coordinates". SIGGRAPH 1978.
    https://doi.org/10.1145/800248.807398

    Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
    Core Profile)", Khronos, 2019, section 13.7 (primitive clipping).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxpbr._math import register_pytree

__all__ = ["ClippedTriangles", "clip_near_plane", "clip_near_plane_indexed"]


@register_pytree
@dataclasses.dataclass(frozen=True)
class ClippedTriangles:
    """Triangles after near-plane clipping: two outputs per input triangle.

    Outputs ``t`` and ``T + t`` come from input triangle ``t`` of ``T``.

    Attributes:
        clip_positions: Clip-space vertices of each output triangle.
        weights: Each output vertex as barycentric weights of the input
            triangle's three vertices (rows sum to 1), for mapping barycentrics
            of an output triangle back to its input triangle.
        valid: Whether the output triangle exists (invalid ones are degenerate
            copies, to be skipped).
    """

    clip_positions: Float[Array, "*batch num_out 3 4"]
    weights: Float[Array, "*batch num_out 3 3"]
    valid: Bool[Array, "*batch num_out"]


def _intersect(
    c_i: Array,
    c_j: Array,
    e_i: Array,
    e_j: Array,
    d_i: Array,
    d_j: Array,
    g_i: Array,
    g_j: Array,
) -> tuple[Array, Array]:
    # Point of edge (i, j) on the plane d = 0, computed from the endpoint with the
    # lower vertex index so that both triangles of a shared edge get the same bits.
    swap = g_j < g_i
    c_lo = jnp.where(swap[..., None], c_j, c_i)
    c_hi = jnp.where(swap[..., None], c_i, c_j)
    e_lo = jnp.where(swap[..., None], e_j, e_i)
    e_hi = jnp.where(swap[..., None], e_i, e_j)
    d_lo = jnp.where(swap, d_j, d_i)
    d_hi = jnp.where(swap, d_i, d_j)
    den = d_lo - d_hi
    # Nonzero where the result is used (one endpoint in, one out); elsewhere any
    # finite value will do (double-where keeps gradients finite).
    ok = den != 0
    t = jnp.where(ok, d_lo / jnp.where(ok, den, jnp.ones_like(den)), 0.0)
    t = t[..., None]
    return c_lo + t * (c_hi - c_lo), e_lo + t * (e_hi - e_lo)


def _rotate(r: Array, x0: Array, x1: Array, x2: Array) -> tuple[Array, Array, Array]:
    # (x_r, x_{r+1}, x_{r+2}) by selects (no gathers), r in {0, 1, 2}.
    rr = r.reshape(r.shape + (1,) * (x0.ndim - r.ndim))
    a = jnp.where(rr == 0, x0, jnp.where(rr == 1, x1, x2))
    b = jnp.where(rr == 0, x1, jnp.where(rr == 1, x2, x0))
    c = jnp.where(rr == 0, x2, jnp.where(rr == 1, x0, x1))
    return a, b, c


def clip_near_plane(
    clip_positions: Float[ArrayLike, "*batch num_vertices 4"],
    triangles: Int[ArrayLike, "num_triangles 3"],
) -> ClippedTriangles:
    r"""Clips triangles against the near plane :math:`z = -w` in clip space.

    Every vertex :math:`p` of an output triangle is a convex combination
    :math:`p = \sum_i \beta_i c_i` of its input triangle's clip positions
    :math:`c_i` (``weights`` holds :math:`\beta`), with :math:`z + w \ge 0`; a new
    vertex on edge :math:`c_i c_j` is :math:`c_i + t\,(c_j - c_i)` with
    :math:`t = d_i / (d_i - d_j)` and :math:`d = z + w`. See the module docstring
    for the case table.

    Args:
        clip_positions: Clip-space vertex positions :math:`(x, y, z, w)`.
        triangles: Vertex indices of each triangle, int32, in
            ``[0, num_vertices)``.

    Returns:
        Two output triangles per input triangle (``t`` and ``T + t``).

    References:
        Blinn, Newell. "Clipping using homogeneous coordinates". SIGGRAPH 1978.
        https://doi.org/10.1145/800248.807398

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster import clip_near_plane
        >>> # One vertex behind the near plane (z + w = -1): a quadrilateral is
        >>> # left, so both outputs are valid.
        >>> c = jnp.array([[0.0, 0.0, -2.0, 1.0], [1.0, 0.0, 0.0, 1.0],
        ...                [0.0, 1.0, 0.0, 1.0]])
        >>> out = clip_near_plane(c, jnp.array([[0, 1, 2]], jnp.int32))
        >>> print(out.valid)
        [ True  True]
        >>> print(out.clip_positions[1, 2])  # on edge (0, 1), z + w = 0
        [ 0.5  0.  -1.   1. ]
    """
    c_all = jnp.asarray(clip_positions)
    tris = jnp.asarray(triangles)
    c = c_all[..., tris, :]  # (*batch, T, 3, 4)
    dtype = c.dtype
    batch = c.shape[:-3]
    g = jnp.broadcast_to(tris, (*batch, *tris.shape))
    d = c[..., 2] + c[..., 3]  # (*batch, T, 3)
    inside = d >= 0
    n_in = jnp.sum(inside.astype(jnp.int32), axis=-1)
    # The odd vertex out: the inside one when one is in, the outside one when two
    # are; vertex 0 otherwise (no rotation).
    odd = jnp.where(
        n_in == 1,
        jnp.argmax(inside, axis=-1),
        jnp.where(n_in == 2, jnp.argmin(inside, axis=-1), 0),
    ).astype(jnp.int32)
    eye = jnp.eye(3, dtype=dtype)
    unit = [jnp.broadcast_to(eye[k], (*c.shape[:-2], 3)) for k in range(3)]
    a, b, cc = _rotate(odd, c[..., 0, :], c[..., 1, :], c[..., 2, :])
    ea, eb, ec = _rotate(odd, *unit)
    da, db, dc = _rotate(odd, d[..., 0], d[..., 1], d[..., 2])
    ga, gb, gc = _rotate(odd, g[..., 0], g[..., 1], g[..., 2])
    ab, eab = _intersect(a, b, ea, eb, da, db, ga, gb)
    ac, eac = _intersect(a, cc, ea, ec, da, dc, ga, gc)

    def pick(sel: Array, x: Array, y: Array) -> Array:
        return jnp.where(sel[..., None], x, y)

    one = n_in == 1
    two = n_in == 2
    # Output t: (A, B, C) when all are in (A is vertex 0 then), (A, AB, AC) when
    # one is in, (B, C, AC) when two are.
    p0 = jnp.stack([pick(two, b, a), pick(one, ab, pick(two, cc, b)),
                    pick(one | two, ac, cc)], axis=-2)  # fmt: skip
    w0 = jnp.stack([pick(two, eb, ea), pick(one, eab, pick(two, ec, eb)),
                    pick(one | two, eac, ec)], axis=-2)  # fmt: skip
    # Output T + t: (B, AC, AB), the second half of the quadrilateral.
    p1 = jnp.stack([b, ac, ab], axis=-2)
    w1 = jnp.stack([eb, eac, eab], axis=-2)
    return ClippedTriangles(
        clip_positions=jnp.concatenate([p0, p1], axis=-3),
        weights=jnp.concatenate([w0, w1], axis=-3),
        valid=jnp.concatenate([n_in >= 1, two], axis=-1),
    )


def clip_near_plane_indexed(
    clip_positions: Float[ArrayLike, "num_vertices 4"],
    triangles: Int[ArrayLike, "num_triangles 3"],
) -> tuple[Float[Array, "_ 4"], Int[Array, "_ 3"], Bool[Array, " _"]]:
    """Near-plane clipping as vertex indices: :func:`clip_near_plane` for a mesh.

    The same cases as :func:`clip_near_plane` (one view, unbatched), but output
    triangle vertices are indices into ``[clip_positions; new]``, where ``new``
    holds, for triangle ``t``, the plane points of its edges AB (row ``t``) and AC
    (row ``T + t``): unclipped triangles keep their original vertex indices, so
    shared vertices stay shared (and equal floats, which keeps a mesh watertight).
    :func:`jaxpbr.raster.rasterize` clips with it.

    Args:
        clip_positions: Clip-space vertex positions :math:`(x, y, z, w)`.
        triangles: Vertex indices of each triangle, int32, in
            ``[0, num_vertices)``.

    Returns:
        ``(new, indices, valid)``: the ``2T`` new vertices (rows of ``new`` that
        no valid triangle uses are arbitrary), output triangle vertex indices
        (``2T``, 3) into the ``num_vertices + 2T`` rows of ``[clip_positions;
        new]``, and whether each output triangle exists.

    Gradient contract:
        As :func:`clip_near_plane`: the new vertices are differentiable in the
        clip positions; indices and validity are discrete.

    Examples:
        >>> import jax.numpy as jnp
        >>> c = jnp.array([[0.0, 0.0, -2.0, 1.0], [1.0, 0.0, 0.0, 1.0],
        ...                [0.0, 1.0, 0.0, 1.0], [1.0, 1.0, 0.0, 1.0]])
        >>> new, idx, valid = clip_near_plane_indexed(
        ...     c, jnp.array([[1, 2, 3], [0, 1, 2]], jnp.int32))
        >>> idx[0].tolist(), valid.tolist()  # the first triangle keeps its indices
        ([1, 2, 3], [True, True, False, True])
    """
    clip = jnp.asarray(clip_positions)
    tris = jnp.asarray(triangles)
    num_v = clip.shape[0]
    num = tris.shape[0]
    g = [tris[:, k] for k in range(3)]
    # Gathered once: XLA would otherwise repeat the gathers in every consumer.
    c = jax.lax.optimization_barrier([clip[gk] for gk in g])  # 3 x (T, 4)
    d = [ck[:, 2] + ck[:, 3] for ck in c]
    inside = [dk >= 0 for dk in d]
    i0, i1, i2 = (x.astype(jnp.int32) for x in inside)
    n_in = i0 + i1 + i2
    # The odd vertex out (inside one of one, outside one of two), else vertex 0.
    first_in = jnp.where(inside[0], 0, jnp.where(inside[1], 1, 2))
    first_out = jnp.where(~inside[0], 0, jnp.where(~inside[1], 1, 2))
    odd = jnp.where(n_in == 1, first_in, jnp.where(n_in == 2, first_out, 0))
    a, b, cc = _rotate(odd, *c)
    da, db, dc = _rotate(odd, *d)
    ga, gb, gc = _rotate(odd, *g)
    eye = jnp.zeros((num, 3), clip.dtype)  # weights are not needed here
    ab, _ = _intersect(a, b, eye, eye, da, db, ga, gb)
    ac, _ = _intersect(a, cc, eye, eye, da, dc, ga, gc)
    t = jnp.arange(num, dtype=jnp.int32)
    n_ab = num_v + t
    n_ac = num_v + num + t
    one = n_in == 1
    two = n_in == 2
    primary = jnp.stack(
        [
            jnp.where(two, gb, ga),
            jnp.where(one, n_ab, jnp.where(two, gc, gb)),
            jnp.where(one | two, n_ac, gc),
        ],
        axis=-1,
    )
    secondary = jnp.stack([gb, n_ac, n_ab], axis=-1)
    return (
        jnp.concatenate([ab, ac]),
        jnp.concatenate([primary, secondary]),
        jnp.concatenate([n_in >= 1, two]),
    )
