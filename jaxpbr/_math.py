"""Private safe maths and frames shared by every module.

Everything here is elementwise on the last axis of size 3 and broadcasts over the
leading axes. Dot and cross products are written component by component instead of
``jnp.sum(a * b, axis=-1)``: on the XLA CPU backend a reduction over a size-3 axis
compiles into a separate, poorly vectorised fusion, while three multiplies and two
adds fuse with their neighbours (see ``benchmarks/README.md``).

The safe functions use the double-``where`` pattern (make the input safe, compute,
then select) so that their gradients are finite where the naive form has a zero
division or a square root of zero.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

# Squared length below which a vector is treated as zero by ``safe_normalize``. It
# is far below the squared length of any direction built from unit vectors in
# float32 (the shortest meaningful one, ``v + l`` for nearly opposite unit vectors,
# has squared length >= ~1e-14 before it is numerically indistinguishable from
# zero), yet keeps ``1/sqrt`` well away from float32 overflow.
_TINY_SQUARED_LENGTH = 1e-30

_T = TypeVar("_T")


def register_pytree(cls: type[_T], static: tuple[str, ...] = ()) -> type[_T]:
    """Registers a frozen dataclass as a pytree; fields in ``static`` are metadata.

    The one pytree registration of the package. Unflattening bypasses ``__init__``
    (and with it validation in ``__post_init__`` and the runtime shape checks the
    jaxtyping hook adds in tests): JAX rebuilds pytrees with tracers, ``None`` or
    sentinel objects as leaves (vmap's axis specs, for instance), which are not
    arrays of the annotated shapes. ``jax.tree_util.register_dataclass`` calls
    the constructor, so it cannot serve here. A field that is ``None`` is an empty
    subtree: an absent optional attribute costs nothing in a traced program.
    Static fields must be hashable; they are part of a jitted function's cache key.
    """
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = set(static) - set(names)
    if unknown:
        raise ValueError(f"static fields {sorted(unknown)} are not fields of {cls}")
    children = [n for n in names if n not in static]

    def flatten_with_keys(obj: Any) -> tuple[list[tuple[Any, Any]], tuple[Any, ...]]:
        keyed = [(jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in children]
        return keyed, tuple(getattr(obj, n) for n in static)

    def flatten(obj: Any) -> tuple[list[Any], tuple[Any, ...]]:
        return [getattr(obj, n) for n in children], tuple(
            getattr(obj, n) for n in static
        )

    def unflatten(aux: tuple[Any, ...], values: Any) -> Any:
        obj = object.__new__(cls)
        for name, value in zip(children, values, strict=True):
            object.__setattr__(obj, name, value)
        for name, value in zip(static, aux, strict=True):
            object.__setattr__(obj, name, value)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


def dot(
    a: Float[ArrayLike, "*#batch 3"], b: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch"]:
    """Dot product over the last axis, written as three products and two sums."""
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def cross(
    a: Float[ArrayLike, "*#batch 3"], b: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch 3"]:
    """Cross product over the last axis, written component by component."""
    a = jnp.asarray(a)
    b = jnp.asarray(b)
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return jnp.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def squared_norm(a: Float[ArrayLike, "*#batch 3"]) -> Float[Array, "*batch"]:
    """Squared Euclidean length over the last axis."""
    return dot(a, a)


def safe_sqrt(x: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    """``sqrt(max(x, 0))`` with a zero (not infinite) gradient at ``x <= 0``."""
    x = jnp.asarray(x)
    positive = x > 0
    safe_x = jnp.where(positive, x, jnp.ones_like(x))
    return jnp.where(positive, jnp.sqrt(safe_x), jnp.zeros_like(x))


def direction_from_cos(mu: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch 3"]:
    """The unit vector ``(sqrt(1 - mu^2), 0, mu)`` at polar cosine ``mu`` (xz-plane).

    The local frame's view direction of the tables and their references (the normal
    is +z). ``(1 - mu)(1 + mu)`` has no cancellation near ``mu = 1``, and the
    square root's gradient is zero, not infinite, at ``|mu| = 1``.
    """
    mu = jnp.asarray(mu)
    sin = safe_sqrt((1.0 - mu) * (1.0 + mu))
    return jnp.stack([sin, jnp.zeros_like(mu), mu], axis=-1)


def safe_normalize(a: Float[ArrayLike, "*#batch 3"]) -> Float[Array, "*batch 3"]:
    """Unit vector along ``a``; the zero vector maps to zero with a zero gradient.

    Like optax's ``safe_norm``: the division happens only where the length is
    representable, so neither the value nor the gradient is NaN at zero length.
    """
    a = jnp.asarray(a)
    length2 = squared_norm(a)
    ok = length2 > _TINY_SQUARED_LENGTH
    safe_length2 = jnp.where(ok, length2, jnp.ones_like(length2))
    inv = jnp.where(ok, 1.0 / jnp.sqrt(safe_length2), jnp.zeros_like(length2))
    return a * inv[..., None]


def safe_div(
    num: Float[ArrayLike, "*#batch"], den: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    """``num / den`` where ``den != 0``, else 0, with finite gradients."""
    num = jnp.asarray(num)
    den = jnp.asarray(den)
    ok = den != 0
    safe_den = jnp.where(ok, den, jnp.ones_like(den))
    return jnp.where(ok, num / safe_den, jnp.zeros_like(num / safe_den))


@jax.custom_jvp
def quotient(
    num: Float[ArrayLike, "*#batch"], den: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    """``num / den`` whose derivative is formed as ``(d num - q d den) / den``.

    JAX differentiates ``num / den`` as ``d num / den - num * den**-2 * d den``:
    ``den**2`` underflows (and its reciprocal overflows) once ``|den|`` is below the
    square root of the smallest normal number (``~1.1e-19`` in float32), even where
    the quotient ``q`` and its derivative are representable, and the infinity then
    meets a zero (``0 * inf = NaN``) or reaches the gradient. With ``q`` formed first
    the tangent stays finite wherever ``q / den`` is. The value is the plain
    quotient; the caller keeps ``den`` away from zero (double-where).
    """
    return jnp.asarray(num) / jnp.asarray(den)


@quotient.defjvp
def _quotient_jvp(primals: tuple[Any, Any], tangents: tuple[Any, Any]) -> Any:
    num, den = primals
    d_num, d_den = tangents
    q = quotient(num, den)
    # quotient again, so that higher derivatives take the same form.
    return q, quotient(d_num - q * d_den, den)


def orthonormal_basis(
    n: Float[ArrayLike, "*batch 3"],
) -> tuple[Float[Array, "*batch 3"], Float[Array, "*batch 3"]]:
    """Tangent and bitangent ``(t, b)`` with ``(t, b, n)`` right-handed orthonormal.

    Branchless construction of Duff et al., continuous everywhere except across the
    plane ``n_z = 0`` where ``sign(n_z)`` flips; exact for unit ``n`` (no
    normalisation, no division by a small number).

    References:
        Duff, Burgess, Christensen, Hery, Kensler, Liani, Villemin. "Building an
        Orthonormal Basis, Revisited". Journal of Computer Graphics Techniques
        6(1), 2017. https://jcgt.org/published/0006/01/01/
    """
    n = jnp.asarray(n)
    nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
    # copysign(1, nz) with +1 at nz = +-0, as in the paper's listing 3.
    sign = jnp.where(nz >= 0, jnp.ones_like(nz), -jnp.ones_like(nz))
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    t = jnp.stack([1.0 + sign * nx * nx * a, sign * b, -sign * nx], axis=-1)
    bt = jnp.stack([b, sign + ny * ny * a, -ny], axis=-1)
    return t, bt


def concentric_disk(
    u: Float[Array, "*batch 2"],
) -> tuple[Float[Array, "*batch"], Float[Array, "*batch"], Float[Array, "*batch"]]:
    """Shirley-Chiu concentric map of ``u`` to the unit disk: ``(x, y, radius)``.

    Area preserving (a uniform ``u`` on the unit square gives a uniform point on the
    disk) and continuous; used by the cosine-hemisphere sampler and by samplers of
    disk lights.

    References:
        Shirley, Chiu. "A Low Distortion Map Between Disk and Square". Journal of
        Graphics Tools 2(3), 1997. https://doi.org/10.1080/10867651.1997.10487479
    """
    a = 2.0 * u[..., 0] - 1.0
    b = 2.0 * u[..., 1] - 1.0
    # Wedges |a| > |b| (left/right) and |a| <= |b| (top/bottom). Each ratio is
    # only used where its denominator is the larger coordinate; safe_div keeps the
    # other branch (and the centre a = b = 0) finite for value and gradient.
    horizontal = jnp.abs(a) > jnp.abs(b)
    r = jnp.where(horizontal, a, b)
    phi = jnp.where(
        horizontal,
        (0.25 * math.pi) * safe_div(b, a),
        (0.5 * math.pi) - (0.25 * math.pi) * safe_div(a, b),
    )
    return r * jnp.cos(phi), r * jnp.sin(phi), jnp.abs(r)


def inverse_4x4(m: Float[ArrayLike, "*batch 4 4"]) -> Float[Array, "*batch 4 4"]:
    """Inverse of 4x4 matrices by cofactors: the adjugate over the determinant.

    The closed form of real-time engines (as GLM's ``inverse``): a few hundred
    multiply-adds in one fused loop, against ``jnp.linalg.inv``'s pivoted LU
    factorisation, which XLA compiles to a dozen separate loops for one camera
    matrix. Meant for well-conditioned transforms (cameras, rigid and
    projective matrices); a singular matrix gives infinities or NaN.
    """
    a = jnp.asarray(m)
    e = [[a[..., i, j] for j in range(4)] for i in range(4)]

    def cofactor(row: int, col: int) -> Array:
        # (-1)^(row + col) times the 3x3 minor without `row` and `col`, expanded
        # along its first row.
        (r0, r1, r2) = [r for r in range(4) if r != row]
        (c0, c1, c2) = [c for c in range(4) if c != col]
        minor = (
            e[r0][c0] * (e[r1][c1] * e[r2][c2] - e[r1][c2] * e[r2][c1])
            - e[r0][c1] * (e[r1][c0] * e[r2][c2] - e[r1][c2] * e[r2][c0])
            + e[r0][c2] * (e[r1][c0] * e[r2][c1] - e[r1][c1] * e[r2][c0])
        )
        return minor if (row + col) % 2 == 0 else -minor

    cofactors = [[cofactor(i, j) for j in range(4)] for i in range(4)]
    # The determinant by the first row's cofactors, so that m @ adj(m) / det is
    # the identity to rounding.
    det = (
        e[0][0] * cofactors[0][0]
        + e[0][1] * cofactors[0][1]
        + e[0][2] * cofactors[0][2]
        + e[0][3] * cofactors[0][3]
    )
    # inverse[i][j] = cofactor(j, i) / det: the transposed cofactor matrix.
    rows = [jnp.stack([cofactors[j][i] for j in range(4)], axis=-1) for i in range(4)]
    return jnp.stack(rows, axis=-2) * (1.0 / det)[..., None, None]


def to_local(
    x: Float[ArrayLike, "*#batch 3"],
    t: Float[ArrayLike, "*#batch 3"],
    b: Float[ArrayLike, "*#batch 3"],
    n: Float[ArrayLike, "*#batch 3"],
) -> Float[Array, "*batch 3"]:
    """Coordinates of ``x`` in the frame ``(t, b, n)``."""
    return jnp.stack([dot(x, t), dot(x, b), dot(x, n)], axis=-1)


def from_local(
    x: Float[ArrayLike, "*#batch 3"],
    t: Float[ArrayLike, "*#batch 3"],
    b: Float[ArrayLike, "*#batch 3"],
    n: Float[ArrayLike, "*#batch 3"],
) -> Float[Array, "*batch 3"]:
    """World vector whose coordinates in the frame ``(t, b, n)`` are ``x``."""
    x = jnp.asarray(x)
    return (
        x[..., 0:1] * jnp.asarray(t)
        + x[..., 1:2] * jnp.asarray(b)
        + x[..., 2:3] * jnp.asarray(n)
    )


# --------------------------------------------------------------------------------
# Error-free transformations (compensated arithmetic)
# --------------------------------------------------------------------------------
#
# a + b = s + e and a * b = p + e exactly in floating point, with (s, p) the rounded
# results and e the rounding error (Knuth's TwoSum; Dekker's TwoProduct with
# Veltkamp's split, which needs no fused multiply-add). They rely on the compiler
# neither reassociating nor simplifying floating-point expressions: XLA does
# neither unless fast math is enabled (it is off by default), and
# tests/test_brdf_precision.py checks the result under jit.
#
# References: Knuth, TAOCP vol. 2, 4.2.2; Dekker, "A floating-point technique for
# extending the available precision", Numer. Math. 18, 1971; Ogita, Rump, Oishi,
# "Accurate sum and dot product", SIAM J. Sci. Comput. 26(6), 2005 (Dot2).


def _split_factor(x: Array) -> float:
    # Veltkamp's splitting constant 2^s + 1 with s = ceil(p / 2) for p mantissa
    # bits: 2^12 + 1 for float32 (p = 24), 2^27 + 1 for float64 (p = 53).
    return 4097.0 if jnp.finfo(x.dtype).nmant < 30 else 134217729.0


def two_sum(a: Array, b: Array) -> tuple[Array, Array]:
    """``(s, e)`` with ``s = fl(a + b)`` and ``a + b = s + e`` exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def two_prod(a: Array, b: Array) -> tuple[Array, Array]:
    """``(p, e)`` with ``p = fl(a b)`` and ``a b = p + e`` exactly (Dekker)."""
    p = a * b
    factor = _split_factor(p)
    ca = factor * a
    a_hi = ca - (ca - a)
    a_lo = a - a_hi
    cb = factor * b
    b_hi = cb - (cb - b)
    b_lo = b - b_hi
    return p, ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo


def dot_compensated(a: Array, b: Array) -> Array:
    """Dot product over the last axis, compensated (Ogita, Rump and Oishi's Dot2).

    As accurate as if computed in twice the working precision and rounded once.
    """
    p, s = two_prod(a[..., 0], b[..., 0])
    for i in (1, 2):
        h, r = two_prod(a[..., i], b[..., i])
        p, q = two_sum(p, h)
        s = s + (q + r)
    return p + s


def _diff_of_products(a: Array, b: Array, c: Array, d: Array) -> Array:
    # a b - c d with the products' and the difference's rounding errors kept.
    p1, e1 = two_prod(a, b)
    p2, e2 = two_prod(c, d)
    s, e = two_sum(p1, -p2)
    return s + (e + (e1 - e2))


def add_compensated(a: Array, b: Array) -> tuple[Array, Array]:
    """``a + b`` over the last axis as an unevaluated sum ``hi + lo`` (exact)."""
    return two_sum(a, b)


def cross_compensated(n: Array, hi: Array, lo: Array) -> Array:
    """``n x (hi + lo)`` with the rounding errors of ``n x hi`` compensated.

    ``lo`` is tiny (the rounding error of ``hi``), so ``n x lo`` needs no care.
    """
    nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
    hx, hy, hz = hi[..., 0], hi[..., 1], hi[..., 2]
    ex, ey, ez = lo[..., 0], lo[..., 1], lo[..., 2]
    return jnp.stack(
        [
            _diff_of_products(ny, hz, nz, hy) + (ny * ez - nz * ey),
            _diff_of_products(nz, hx, nx, hz) + (nz * ex - nx * ez),
            _diff_of_products(nx, hy, ny, hx) + (nx * ey - ny * ex),
        ],
        axis=-1,
    )


def float_dtype(dtype: Any) -> np.dtype:
    """The floating dtype JAX uses for ``dtype`` (float64 is float32 without x64).

    Raises:
        ValueError: If ``dtype`` is not a floating dtype.
    """
    canonical = jax.dtypes.canonicalize_dtype(dtype)
    if not jnp.issubdtype(canonical, jnp.floating):
        raise ValueError(f"dtype must be a floating dtype, got {canonical}.")
    return np.dtype(canonical)


def is_concrete(x: Any) -> bool:
    """Whether ``x`` has a value now (not a tracer), so its range can be checked.

    Argument checks that need values (ranges, finiteness) run only on concrete
    inputs, before tracing; under ``jit`` they are skipped (use checkify there).
    """
    return not isinstance(x, jax.core.Tracer)


# Largest image side the rasteriser and the renderer accept. With it, a pixel's
# flat index (height * width + 1 slots) and a triangle's tile count stay far inside
# int32 (the rasteriser's counters), and one float32 image plane is at most 4 GiB.
MAX_RESOLUTION = 32768


def check_resolution(resolution: Any, name: str = "resolution") -> tuple[int, int]:
    """``(height, width)`` as two Python ints in ``[1, MAX_RESOLUTION]``, or raise.

    Raises:
        ValueError: Naming ``name``, when ``resolution`` is not a pair of positive
            integers (bools and floats included) of at most ``MAX_RESOLUTION``.
    """
    ok = (
        isinstance(resolution, (tuple, list))
        and len(resolution) == 2
        and all(
            isinstance(s, (int, np.integer)) and not isinstance(s, bool)
            for s in resolution
        )
    )
    if ok:
        height, width = (int(s) for s in resolution)
        if 1 <= height <= MAX_RESOLUTION and 1 <= width <= MAX_RESOLUTION:
            return height, width
    raise ValueError(
        f"{name} must be (height, width), two ints in [1, {MAX_RESOLUTION}], "
        f"got {resolution!r}"
    )


# Exponent range of clip coordinates that normalize_homogeneous leaves alone.
_HOMOGENEOUS_RANGE = 16


def normalize_homogeneous(
    points: Float[ArrayLike, "*batch n 4"],
) -> Float[Array, "*batch n 4"]:
    """Homogeneous points, rescaled by a power of two when their magnitude is extreme.

    Projective points are unchanged by a common positive factor, and a power of two
    changes no bit of any ratio. When the largest finite magnitude of a set of ``n``
    points (the trailing two axes) lies outside :math:`[2^{-16}, 2^{16})` the set is
    scaled to bring it near 1 (into :math:`[1, 2)`; for the largest floats
    :math:`[1, 4)`), so that products of three clip coordinates (edge functions,
    orientation determinants) neither overflow nor underflow at any scene scale
    within the float range; sets of ordinary magnitude are returned unchanged.
    Non-finite entries stay as they are; the factor carries no gradient.
    """
    p = jnp.asarray(points)
    finite = jnp.where(jnp.isfinite(p), jnp.abs(p), 0.0)
    largest = jax.lax.stop_gradient(jnp.max(finite, axis=(-2, -1), keepdims=True))
    # The binary exponents read and written through the bits (a few integer ops,
    # where frexp and ldexp handle subnormals in many).
    info = jnp.finfo(p.dtype)
    bits = jnp.dtype(f"int{info.bits}")
    mantissa = info.nmant
    bias = info.maxexp - 1
    exponent = (jax.lax.bitcast_convert_type(largest, bits) >> mantissa) - bias
    extreme = (largest > 0) & (jnp.abs(exponent) > _HOMOGENEOUS_RANGE)
    # Factors between 2^-(bias - 1) and 2^(bias - 1) are normal numbers.
    shift = jnp.where(extreme, jnp.clip(exponent, 1 - bias, bias - 1), 0)
    factor = jax.lax.bitcast_convert_type((bias - shift) << mantissa, p.dtype)
    return p * factor
