r"""Low-discrepancy and random sequences on the unit square.

Points are in :math:`[0, 1)^2`, in the requested dtype; the index arithmetic is
exact integer (or fixed-point) arithmetic, so every index of a 32-bit sequence is
exact.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray, UInt32

from jaxpbr import _math

# Largest number of points the 32-bit index arithmetic below can address.
_MAX_NUM_SAMPLES = 2**32

# Roberts' R2 increments (1/g, 1/g^2), g the plastic number (real root of
# x^3 = x + 1, g = 1.32471795724474602596...), as 96-bit binary fractions in three
# 32-bit words, most significant first: round(2^96 / g) and round(2^96 / g^2),
# computed with 80-digit decimal arithmetic (Newton's method on x^3 - x - 1) and
# checked in tests/test_sampling.py. Fixed point instead of floats keeps every index
# exact: in float32, n * (1/g) keeps no fractional bit once n reaches 2^24. With 96
# bits, n * increment is off by at most n 2^-97 < 2^-65 for every uint32 index, below
# float64's resolution 2^-53.
_R2_INCREMENTS = (
    (0xC13FA9A9, 0x02A6328F, 0x434FF71B),
    (0x91E10DA5, 0xC79E7B1C, 0xD438A0A9),
)


def _sobol_dim1_directions() -> tuple[int, ...]:
    v = 1 << 31
    out = []
    for _ in range(32):
        out.append(v)
        v ^= v >> 1
    return tuple(out)


# Direction numbers of the second Sobol' dimension (primitive polynomial x + 1,
# m_1 = 1): v_0 = 2^31 and v_k = v_{k-1} xor (v_{k-1} >> 1), i.e. the rows of the
# Pascal matrix mod 2. The first dimension's v_k = 2^(31 - k) is a bit reversal.
_SOBOL_DIM1_DIRECTIONS = _sobol_dim1_directions()


# ---------------------------------------------------------------------------
# Integer helpers for the sequences.
# ---------------------------------------------------------------------------


def _sequence_indices(
    num_samples: int, start: int, first: int = 0
) -> UInt32[Array, " num_samples"]:
    """Indices ``start + first, ..., start + first + num_samples - 1`` as uint32."""
    num_samples = operator.index(num_samples)
    start = operator.index(start)
    end = start + first + num_samples
    if num_samples < 0 or start < 0 or end > _MAX_NUM_SAMPLES:
        raise ValueError(
            "Sequence indices must stay below 2**32: got num_samples="
            f"{num_samples}, start={start}."
        )
    index = jnp.arange(num_samples, dtype=jnp.uint32)
    if num_samples == 0:
        return index
    return index + np.uint32(start + first)


def _below_one(x: Float[Array, "*batch"]) -> Float[Array, "*batch"]:
    """Clamp to the largest float of ``x.dtype`` below 1, keeping ``[0, 1)``."""
    largest_below_one = np.nextafter(np.array(1.0, x.dtype), np.array(0.0, x.dtype))
    return jnp.minimum(x, largest_below_one)


def _reverse_bits_u32(x: UInt32[Array, "*batch"]) -> UInt32[Array, "*batch"]:
    """Reverse the 32 bits of each word (swap halves, bytes, nibbles, pairs, bits)."""
    # Warren, "Hacker's Delight", 2nd ed., section 7-1.
    x = ((x >> 1) & np.uint32(0x55555555)) | ((x & np.uint32(0x55555555)) << 1)
    x = ((x >> 2) & np.uint32(0x33333333)) | ((x & np.uint32(0x33333333)) << 2)
    x = ((x >> 4) & np.uint32(0x0F0F0F0F)) | ((x & np.uint32(0x0F0F0F0F)) << 4)
    x = ((x >> 8) & np.uint32(0x00FF00FF)) | ((x & np.uint32(0x00FF00FF)) << 8)
    return (x >> 16) | (x << 16)


def _mulhi_u32(
    a: UInt32[Array, "*#batch"], b: UInt32[Array, "*#batch"]
) -> UInt32[Array, "*batch"]:
    """High 32 bits of the 64-bit product of two uint32 words, without uint64."""
    # Schoolbook multiplication on 16-bit halves (Warren, "Hacker's Delight", 2nd
    # ed., section 8-2, mulhu); no partial sum below exceeds 2^32 - 1.
    mask = np.uint32(0xFFFF)
    a0, a1 = a & mask, a >> 16
    b0, b1 = b & mask, b >> 16
    t = a1 * b0 + ((a0 * b0) >> 16)
    w1 = (t & mask) + a0 * b1
    return a1 * b1 + (t >> 16) + (w1 >> 16)


def _add_with_carry(
    a: UInt32[Array, "*batch"], b: UInt32[Array, "*batch"]
) -> tuple[UInt32[Array, "*batch"], UInt32[Array, "*batch"]]:
    """``(a + b) mod 2^32`` and its carry bit."""
    total = a + b
    return total, (total < a).astype(jnp.uint32)


def _fraction_times_index(
    n: UInt32[Array, " num"], words: tuple[int, int, int]
) -> tuple[UInt32[Array, " num"], UInt32[Array, " num"], UInt32[Array, " num"]]:
    """Fractional part of ``n * 0.w0 w1 w2`` (binary, 96 bits) as three words.

    The integer part (the high word of ``n * w0``) is dropped: uint32 wrap-around is
    the "mod 1".
    """
    w0, w1, w2 = (jnp.full_like(n, w) for w in words)
    r2 = n * w2
    r1, carry = _add_with_carry(_mulhi_u32(n, w2), n * w1)
    r0 = n * w0 + _mulhi_u32(n, w1) + carry
    return r0, r1, r2


def _unit_float(
    hi: UInt32[Array, "*batch"], lo: UInt32[Array, "*batch"] | None, dtype: np.dtype
) -> Float[Array, "*batch"]:
    """The binary fraction ``0.hi lo`` (64 bits) truncated to the dtype's precision.

    Only the leading ``p`` bits are kept (``p`` = 24 for float32, 53 for float64), so
    the conversion is exact and the result is strictly below 1; rounding to nearest
    would map ``0.111...1`` to 1.0.
    """
    bits = int(jnp.finfo(dtype).nmant) + 1
    if bits <= 32 or lo is None:
        bits = min(bits, 32)
        return (hi >> (32 - bits)).astype(dtype) * (2.0**-bits)
    return hi.astype(dtype) * (2.0**-32) + (lo >> (64 - bits)).astype(dtype) * (
        2.0**-bits
    )


# ---------------------------------------------------------------------------
# Low-discrepancy sequences and randomisation.
# ---------------------------------------------------------------------------


def hammersley(
    num_samples: int, *, dtype: DTypeLike = jnp.float32
) -> Float[Array, "num_samples 2"]:
    r"""The 2D Hammersley point set of ``num_samples`` points.

    .. math::

        x_i = \left(\frac{i}{N},\ \Phi_2(i)\right), \quad
        \Phi_2\Big(\sum_k d_k 2^k\Big) = \sum_k d_k 2^{-k-1}, \quad i = 0, \dots, N-1,

    where :math:`\Phi_2` is the base-2 radical inverse (van der Corput sequence),
    computed exactly by reversing the bits of a uint32 index. The point set has
    star discrepancy :math:`O(\log N / N)`. It is not extensible: changing ``N``
    changes every first coordinate (use :func:`sobol_2d` or :func:`r2_sequence` for
    progressive sampling).

    Args:
        num_samples: Number of points :math:`N`, a static Python int in
            :math:`[0, 2^{32}]`.
        dtype: Floating dtype of the result.

    Returns:
        Points in :math:`[0, 1)^2`; column 0 is :math:`i/N`, column 1 is
        :math:`\Phi_2(i)`. No gradients (integer construction).

    Raises:
        ValueError: If ``num_samples`` is out of range or ``dtype`` not floating.

    References:
        Hammersley, Handscomb. "Monte Carlo Methods". Methuen, 1964.
        https://doi.org/10.1007/978-94-009-5819-7

        Warren. "Hacker's Delight", 2nd ed., section 7-1 (bit reversal).
        Addison-Wesley, 2012.

    Examples:
        >>> hammersley(4).tolist()
        [[0.0, 0.0], [0.25, 0.5], [0.5, 0.25], [0.75, 0.75]]
    """
    index = _sequence_indices(num_samples, 0)
    dtype = _math.float_dtype(dtype)
    # i / N rounds to 1.0 for i = N - 1 once N exceeds 2^p (p the mantissa width).
    first = _below_one(index.astype(dtype) / jnp.asarray(num_samples, dtype))
    second = _unit_float(_reverse_bits_u32(index), None, dtype)
    return jnp.stack([first, second], axis=-1)


def sobol_2d(
    num_samples: int, *, start: int = 0, dtype: DTypeLike = jnp.float32
) -> Float[Array, "num_samples 2"]:
    r"""``num_samples`` consecutive points of the unscrambled 2D Sobol' sequence.

    .. math::

        x_{i,j} = \bigoplus_{k} g_k(i)\, v_{j,k}\, 2^{-32}, \quad
        g(i) = i \oplus \lfloor i/2 \rfloor,

    with :math:`g_k(i)` the bits of the Gray code of :math:`i` (Antonov-Saleev
    ordering) and direction numbers :math:`v_{0,k} = 2^{31-k}` (van der Corput) and
    :math:`v_{1,0} = 2^{31}`, :math:`v_{1,k} = v_{1,k-1} \oplus (v_{1,k-1} \gg 1)`
    (primitive polynomial :math:`x + 1`). It is a (0, 2)-sequence in base 2: every
    aligned block of :math:`2^m` points puts exactly one point in each dyadic box
    of area :math:`2^{-m}`. Same points and order as
    ``scipy.stats.qmc.Sobol(d=2, scramble=False)``.

    Args:
        num_samples: Number of points, a static Python int.
        start: Index :math:`i` of the first point, a static Python int, so that a
            long sequence can be generated in consecutive batches;
            ``start + num_samples`` must not exceed :math:`2^{32}`.
        dtype: Floating dtype of the result.

    Returns:
        Points :math:`x_{start}, \dots, x_{start + N - 1}` in :math:`[0, 1)^2`. No
        gradients (integer construction).

    Raises:
        ValueError: If the indices leave :math:`[0, 2^{32})` or ``dtype`` is not
            floating.

    References:
        Sobol'. "On the distribution of points in a cube and the approximate
        evaluation of integrals". USSR Computational Mathematics and Mathematical
        Physics 7(4), 1967. https://doi.org/10.1016/0041-5553(67)90144-9

        Antonov, Saleev. "An economic method of computing LP_tau-sequences". USSR
        Computational Mathematics and Mathematical Physics 19(1), 1979.
        https://doi.org/10.1016/0041-5553(79)90085-5

    Examples:
        >>> sobol_2d(4).tolist()
        [[0.0, 0.0], [0.5, 0.5], [0.75, 0.25], [0.25, 0.75]]
    """
    index = _sequence_indices(num_samples, start)
    dtype = _math.float_dtype(dtype)
    gray = index ^ (index >> 1)
    first = _reverse_bits_u32(gray)
    second = jnp.zeros_like(gray)
    # Static 32-step unrolled xor over the bits of the Gray code.
    for k, direction in enumerate(_SOBOL_DIM1_DIRECTIONS):
        bit = (gray >> k) & np.uint32(1)
        second = second ^ (bit * np.uint32(direction))
    return jnp.stack(
        [_unit_float(first, None, dtype), _unit_float(second, None, dtype)], axis=-1
    )


def r2_sequence(
    num_samples: int,
    *,
    offset: float = 0.5,
    start: int = 0,
    dtype: DTypeLike = jnp.float32,
) -> Float[Array, "num_samples 2"]:
    r"""``num_samples`` consecutive points of Roberts' R2 sequence.

    .. math::

        x_n = \left\{ s_0 + n \left(\tfrac{1}{g}, \tfrac{1}{g^2}\right) \right\},
        \quad n = 1, \dots, N, \qquad g^3 = g + 1,\ g \approx 1.3247179572,

    a Kronecker (additive recurrence) sequence on the plastic number :math:`g`;
    :math:`\{\cdot\}` is the fractional part. It is extensible (each prefix is a
    good point set) and covers the square evenly for every :math:`N`. The
    recurrence is evaluated in 96-bit fixed point with uint32 words, so every point
    is exact to the dtype's precision (truncated) for every index, whereas a float32
    evaluation of :math:`n/g` keeps no fractional bit once :math:`n \ge 2^{24}`.

    Args:
        num_samples: Number of points :math:`N`, a static Python int.
        offset: Seed :math:`s_0`, a static Python float added to both coordinates
            (taken modulo 1); Roberts recommends 0.5.
        start: Number of points to skip, a static Python int (the first point
            returned is :math:`x_{start + 1}`), so that a long sequence can be
            generated in consecutive batches; ``start + num_samples`` must be below
            :math:`2^{32}`.
        dtype: Floating dtype of the result.

    Returns:
        Points :math:`x_{start + 1}, \dots, x_{start + N}` in :math:`[0, 1)^2`. No
        gradients (integer construction).

    Raises:
        ValueError: If the indices leave :math:`[1, 2^{32})` or ``dtype`` is not
            floating.

    References:
        Roberts. "The Unreasonable Effectiveness of Quasirandom Sequences". Blog
        post, 2018.
        http://extremelearning.com.au/unreasonable-effectiveness-of-quasirandom-sequences/

    Examples:
        >>> [round(x, 6) for x in r2_sequence(2)[0].tolist()]
        [0.254878, 0.06984]
    """
    n = _sequence_indices(num_samples, start, first=1)
    dtype = _math.float_dtype(dtype)
    # offset mod 1 rounded to a 96-bit binary fraction (error at most 2^-97).
    seed = round((Fraction(float(offset)) % 1) * 2**96) % 2**96
    seed_words = [np.uint32((seed >> shift) & 0xFFFFFFFF) for shift in (64, 32, 0)]
    coords = []
    for increment in _R2_INCREMENTS:
        # x_n = frac(seed + n * increment) in 96-bit fixed point, carries propagated
        # from the least significant word up.
        r0, r1, r2 = _fraction_times_index(n, increment)
        _, carry2 = _add_with_carry(r2, jnp.full_like(r2, seed_words[2]))
        r1, carry1a = _add_with_carry(r1, jnp.full_like(r1, seed_words[1]))
        r1, carry1b = _add_with_carry(r1, carry2)
        r0 = r0 + seed_words[0] + carry1a + carry1b
        coords.append(_unit_float(r0, r1, dtype))
    return jnp.stack(coords, axis=-1)


@jax.jit
def cranley_patterson(
    key: PRNGKeyArray, points: Float[ArrayLike, "*batch dim"]
) -> Float[Array, "*batch dim"]:
    r"""Randomly shift a point set on the torus (Cranley-Patterson rotation).

    .. math::

        x_i' = \{ x_i + \Delta \}, \qquad \Delta \sim \mathcal{U}[0, 1)^d,

    with one shift :math:`\Delta` shared by all points. Each shifted point is
    uniform on :math:`[0, 1)^d`, so estimators built on the shifted set are
    unbiased, while the set keeps its structure (the toroidal discrepancy is
    unchanged). Split the key to rotate independent point sets (for example one
    per pixel).

    Args:
        key: PRNG key.
        points: Points in :math:`[0, 1)^d`, for example from :func:`hammersley`.

    Returns:
        Shifted points in :math:`[0, 1)^d`, same dtype as ``points``. Gradients with
        respect to ``points`` are the identity (except at the wrap-around).

    References:
        Cranley, Patterson. "Randomization of Number Theoretic Methods for Multiple
        Integration". SIAM Journal on Numerical Analysis 13(6), 1976.
        https://doi.org/10.1137/0713071

    Examples:
        >>> import jax
        >>> p = cranley_patterson(jax.random.key(0), hammersley(4))
        >>> bool(((p >= 0) & (p < 1)).all())
        True
    """
    points = jnp.asarray(points)
    shift = jax.random.uniform(key, points.shape[-1:], dtype=points.dtype)
    shifted = points + jnp.broadcast_to(shift, points.shape)
    # For x, shift in [0, 1) the subtraction is exact (Sterbenz); the clamp only
    # guards inputs that are not in [0, 1) to begin with.
    return _below_one(shifted - jnp.floor(shifted))


def uniform_2d(
    key: PRNGKeyArray,
    shape: int | Sequence[int],
    *,
    dtype: DTypeLike = jnp.float32,
) -> Float[Array, "*shape 2"]:
    """Independent uniform numbers in ``[0, 1)^2`` for the samplers of this package.

    Args:
        key: PRNG key.
        shape: Batch shape; the result has shape ``(*shape, 2)``.
        dtype: Floating dtype of the result.

    Returns:
        Uniform numbers in :math:`[0, 1)^2` (``jax.random.uniform``).

    Examples:
        >>> import jax
        >>> uniform_2d(jax.random.key(0), (5,)).shape
        (5, 2)
    """
    if isinstance(shape, int):
        shape = (shape,)
    return jax.random.uniform(key, (*shape, 2), dtype=_math.float_dtype(dtype))
