r"""Low-discrepancy sequences, direction samplers and their pdfs.

Conventions:
    * **Local frame.** Samplers work in a right-handed local shading frame whose
      ``z`` axis is the surface normal ``n``, ``x`` the tangent ``t`` and ``y`` the
      bitangent ``b``, so ``n_dot_x = x[..., 2]``. :func:`orthonormal_basis`,
      :func:`world_to_local` and :func:`local_to_world` convert. ``v`` (view),
      ``l`` (light) and ``h`` (half vector) are unit vectors pointing away from the
      surface, as in :mod:`jaxpbr.brdf`.
    * **Uniform numbers.** Every sampler is a deterministic warp of uniform numbers
      ``u`` in :math:`[0, 1)^2`, passed as the first argument with shape
      ``(*batch, 2)``; randomness enters only through :func:`uniform_2d`,
      :func:`cranley_patterson` or a low-discrepancy sequence. ``u[..., 0]`` drives
      the polar angle and ``u[..., 1]`` the azimuth :math:`\phi = 2\pi u_1` (the
      PBRT convention), except for the concentric disk map, which treats both
      alike.
    * **Measure.** Every pdf is a density with respect to solid angle, in
      :math:`\mathrm{sr}^{-1}`, on the unit sphere of directions.
    * **Dtype.** Outputs follow the floating dtype of the inputs (float32 by default,
      float64 under ``jax.enable_x64``); generators take a ``dtype`` option.
    * **Broadcasting.** Samplers and pdfs broadcast over the leading axes of all
      array arguments; ``vmap`` over a leading axis gives the same result.
    * **Programs.** The samplers, pdfs, inverses and frame changes are each one
      jitted program, compiled once per input shape and dtype, so an eager call
      does not compile each of its operations.

Each sampler's docstring states the density of its output, and a comment above the
code derives it. :func:`sample_material` samples a whole material (lobe selection
by approximate albedo) and returns the mixture pdf that Monte Carlo integrators
divide by.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray, UInt32

from . import _math, brdf
from .brdf import ndf_ggx, ndf_ggx_anisotropic

__all__ = [
    "MIN_LOBE_PROBABILITY",
    "cranley_patterson",
    "hammersley",
    "invert_cosine_hemisphere",
    "invert_ggx_ndf",
    "invert_uniform_hemisphere",
    "invert_uniform_sphere",
    "local_to_world",
    "orthonormal_basis",
    "pdf_cosine_hemisphere",
    "pdf_ggx_ndf",
    "pdf_ggx_ndf_anisotropic",
    "pdf_ggx_vndf",
    "pdf_material",
    "pdf_uniform_hemisphere",
    "pdf_uniform_sphere",
    "r2_sequence",
    "reflect",
    "reflect_pdf",
    "sample_cosine_hemisphere",
    "sample_ggx_ndf",
    "sample_ggx_ndf_anisotropic",
    "sample_ggx_vndf",
    "sample_material",
    "sample_uniform_hemisphere",
    "sample_uniform_sphere",
    "sobol_2d",
    "specular_probability",
    "uniform_2d",
    "world_to_local",
]

_TWO_PI = 2.0 * math.pi
_INV_PI = 1.0 / math.pi
_INV_TWO_PI = 1.0 / (2.0 * math.pi)
_INV_FOUR_PI = 1.0 / (4.0 * math.pi)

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


def _broadcast_batch(*args: tuple[ArrayLike, int]) -> list[Array]:
    """Broadcast ``(array, core_ndim)`` pairs to one common batch shape.

    Explicit broadcasting keeps every elementwise operation between arrays of equal
    rank, so the functions below also run under
    ``jax_numpy_rank_promotion="raise"`` (as the test-suite configures) when, say,
    one view direction of shape ``(3,)`` meets uniform numbers of shape ``(n, 2)``.
    """
    arrays = [(jnp.asarray(x), core) for x, core in args]
    batch = jnp.broadcast_shapes(*(x.shape[: x.ndim - core] for x, core in arrays))
    return [jnp.broadcast_to(x, batch + x.shape[x.ndim - core :]) for x, core in arrays]


def _normalize_consistently(x: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
    """``_math.safe_normalize`` of a vector that XLA must compute only once.

    Without the barrier, XLA's CPU backend duplicates the producer of ``x`` into
    both the fusion that forms ``1 / |x|`` and the one that scales ``x`` (seen in
    the compiled HLO), and the two copies need not round alike. Where ``x`` comes
    from a cancelling sum, as the VNDF half vector near the cap's rim does, jitted
    float32 results then had ``| |h| - 1 |`` up to 2e-5 instead of ~1e-7.
    """
    return _math.safe_normalize(jax.lax.optimization_barrier(x))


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


def _float_dtype(dtype: DTypeLike) -> np.dtype:
    # Canonicalise first: float64 without x64 becomes float32, and the mantissa
    # width used by the conversions below must be that of the dtype really used.
    canonical = jax.dtypes.canonicalize_dtype(dtype)
    if not jnp.issubdtype(canonical, jnp.floating):
        raise ValueError(f"dtype must be a floating dtype, got {canonical}.")
    return np.dtype(canonical)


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
    dtype = _float_dtype(dtype)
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
    dtype = _float_dtype(dtype)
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
    dtype = _float_dtype(dtype)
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
    """Independent uniform numbers in ``[0, 1)^2`` for the samplers of this module.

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
    return jax.random.uniform(key, (*shape, 2), dtype=_float_dtype(dtype))


# ---------------------------------------------------------------------------
# Frames and reflection.
# ---------------------------------------------------------------------------


@jax.jit
def orthonormal_basis(
    n: Float[ArrayLike, "*batch 3"],
) -> tuple[Float[Array, "*batch 3"], Float[Array, "*batch 3"]]:
    r"""Tangent and bitangent ``(t, b)`` completing a unit normal to a frame.

    For :math:`s = \operatorname{sign}(n_z)` (with :math:`s = 1` at
    :math:`n_z = \pm 0`), :math:`a = -1/(s + n_z)` and :math:`c = n_x n_y a`:

    .. math::

        t = (1 + s n_x^2 a,\ s c,\ -s n_x), \qquad b = (c,\ s + n_y^2 a,\ -n_y),

    so that :math:`(t, b, n)` is right-handed orthonormal (:math:`t \times b = n`).
    Branchless and exact for unit ``n``; the frame is continuous except across
    :math:`n_z = 0`.

    Args:
        n: Unit normal.

    Returns:
        ``(t, b)``, unit vectors orthogonal to ``n`` and to each other. Gradients
        flow to ``n`` everywhere except at :math:`n_z = 0` (the sign switch).

    References:
        Duff, Burgess, Christensen, Hery, Kensler, Liani, Villemin. "Building an
        Orthonormal Basis, Revisited". Journal of Computer Graphics Techniques
        6(1), 2017. https://jcgt.org/published/0006/01/01/

    Examples:
        >>> t, b = orthonormal_basis(jnp.array([0.0, 0.0, 1.0]))
        >>> t.tolist(), b.tolist()
        ([1.0, -0.0, -0.0], [-0.0, 1.0, -0.0])
    """
    return _math.orthonormal_basis(n)


@jax.jit
def world_to_local(
    x: Float[ArrayLike, "*#batch 3"], n: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch 3"]:
    r"""Coordinates of a world vector in the local frame :math:`(t, b, n)`.

    .. math:: x_\mathrm{local} = (x \cdot t,\ x \cdot b,\ x \cdot n),

    with :math:`(t, b)` from :func:`orthonormal_basis`.

    Args:
        x: World-space vector.
        n: Unit normal defining the frame.

    Returns:
        Local coordinates; ``x_local[..., 2]`` is :math:`n \cdot x`. Differentiable
        in ``x`` and ``n`` (see :func:`orthonormal_basis`).

    References:
        Duff et al. 2017, see :func:`orthonormal_basis`.

    Examples:
        >>> world_to_local(jnp.array([0.0, 0.0, -1.0]), jnp.array([0.0, 0.0, -1.0]))[2]
        Array(1., dtype=float32)
    """
    x, n = _broadcast_batch((x, 1), (n, 1))
    t, b = _math.orthonormal_basis(n)
    return _math.to_local(x, t, b, n)


@jax.jit
def local_to_world(
    x_local: Float[ArrayLike, "*#batch 3"], n: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch 3"]:
    r"""World vector whose coordinates in the frame :math:`(t, b, n)` are given.

    .. math:: x = x_0\, t + x_1\, b + x_2\, n,

    the inverse of :func:`world_to_local` for unit ``n``.

    Args:
        x_local: Local coordinates, for example a sampled direction.
        n: Unit normal defining the frame.

    Returns:
        World-space vector. Differentiable in ``x_local`` and ``n``.

    References:
        Duff et al. 2017, see :func:`orthonormal_basis`.

    Examples:
        >>> n = jnp.array([0.6, 0.0, 0.8])
        >>> local_to_world(jnp.array([0.0, 0.0, 1.0]), n).tolist()
        [0.6000000238418579, 0.0, 0.800000011920929]
    """
    x_local, n = _broadcast_batch((x_local, 1), (n, 1))
    t, b = _math.orthonormal_basis(n)
    return _math.from_local(x_local, t, b, n)


@jax.jit
def reflect(
    v: Float[ArrayLike, "*#batch 3"], h: Float[ArrayLike, "*#batch 3"]
) -> Float[Array, "*batch 3"]:
    r"""Mirror ``v`` about the unit vector ``h``.

    .. math:: l = 2 (v \cdot h)\, h - v.

    Args:
        v: Direction to reflect (pointing away from the surface).
        h: Unit mirror normal (for example a sampled half vector).

    Returns:
        The reflected direction, unit if ``v`` is; :math:`h` is then the half vector
        of ``v`` and ``l``. Linear in ``v``, differentiable in both arguments.

    Examples:
        >>> reflect(jnp.array([0.6, 0.0, 0.8]), jnp.array([0.0, 0.0, 1.0])).tolist()
        [-0.6000000238418579, 0.0, 0.800000011920929]
    """
    v, h = _broadcast_batch((v, 1), (h, 1))
    return 2.0 * _math.dot(v, h)[..., None] * h - v


@jax.jit
def reflect_pdf(
    pdf_h: Float[ArrayLike, "*#batch"], v_dot_h: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :math:`l = \operatorname{reflect}(v, h)` from that of ``h``.

    .. math::

        p(l) = p(h) \left| \frac{\partial \omega_h}{\partial \omega_l} \right|
             = \frac{p(h)}{4\, (v \cdot h)}, \qquad v \cdot h > 0,

    and 0 where :math:`v \cdot h \le 0` (``h`` faces away from ``v``; no valid
    reflection).

    Args:
        pdf_h: Solid-angle pdf of the half vector, :math:`\mathrm{sr}^{-1}`.
        v_dot_h: Cosine between the view direction and the half vector.

    Returns:
        Solid-angle pdf of the reflected direction, :math:`\mathrm{sr}^{-1}`.
        Gradients are finite everywhere and zero where :math:`v \cdot h \le 0`.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces", equation 14. Eurographics Symposium on Rendering 2007.
        https://doi.org/10.2312/EGWR/EGSR07/195-206

    Examples:
        >>> float(reflect_pdf(1.0, 0.5))
        0.5
    """
    pdf_h, v_dot_h = _broadcast_batch((pdf_h, 0), (v_dot_h, 0))
    positive = v_dot_h > 0
    den = jnp.where(positive, 4.0 * v_dot_h, jnp.zeros_like(v_dot_h))
    return _math.safe_div(pdf_h, den)


# ---------------------------------------------------------------------------
# Sphere and hemisphere samplers.
# ---------------------------------------------------------------------------


def _direction(
    cos_theta: Float[Array, "*batch"],
    sin_theta: Float[Array, "*batch"],
    phi: Float[Array, "*batch"],
) -> Float[Array, "*batch 3"]:
    return jnp.stack(
        [sin_theta * jnp.cos(phi), sin_theta * jnp.sin(phi), cos_theta], axis=-1
    )


@jax.jit
def sample_uniform_sphere(u: Float[ArrayLike, "*batch 2"]) -> Float[Array, "*batch 3"]:
    r"""Map ``u`` to a direction distributed uniformly on the unit sphere.

    .. math::

        \cos\theta = 1 - 2u_0, \quad \phi = 2\pi u_1, \qquad
        p(\omega) = \frac{1}{4\pi}.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.

    Returns:
        Unit direction; :math:`\cos\theta \in (-1, 1]`. Gradients with respect to
        ``u`` are finite (zero in :math:`\sin\theta` at the poles).

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.6.1. Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> sample_uniform_sphere(jnp.array([0.5, 0.0])).tolist()
        [1.0, 0.0, 0.0]
    """
    # Archimedes: the area of a spherical zone is 2 pi times its height, so
    # d omega = d(cos theta) d phi. With cos theta uniform on (-1, 1] (density 1/2)
    # and phi uniform on [0, 2 pi) (density 1 / (2 pi)), p(omega) = 1 / (4 pi).
    u = jnp.asarray(u)
    u0, u1 = u[..., 0], u[..., 1]
    cos_theta = 1.0 - 2.0 * u0
    # 1 - cos^2 = 4 u0 (1 - u0) without the cancellation of 1 - cos^2 near poles.
    sin_theta = 2.0 * _math.safe_sqrt(u0 * (1.0 - u0))
    return _direction(cos_theta, sin_theta, _TWO_PI * u1)


@jax.jit
def pdf_uniform_sphere(cos_theta: Float[ArrayLike, "*batch"]) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :func:`sample_uniform_sphere`, :math:`1 / (4\pi)`.

    Args:
        cos_theta: Cosine of the direction with the ``z`` axis (only its shape and
            dtype matter).

    Returns:
        :math:`1/(4\pi)\ \mathrm{sr}^{-1}`, broadcast to ``cos_theta``. Zero
        gradient.

    Examples:
        >>> round(float(pdf_uniform_sphere(0.3)), 6)
        0.079577
    """
    cos_theta = jnp.asarray(cos_theta)
    return jnp.full_like(cos_theta, _INV_FOUR_PI)


@jax.jit
def sample_uniform_hemisphere(
    u: Float[ArrayLike, "*batch 2"],
) -> Float[Array, "*batch 3"]:
    r"""Map ``u`` to a direction distributed uniformly on the upper hemisphere.

    .. math::

        \cos\theta = 1 - u_0, \quad \phi = 2\pi u_1, \qquad
        p(\omega) = \frac{1}{2\pi}, \quad \cos\theta > 0.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.

    Returns:
        Unit direction in the local frame with :math:`\cos\theta \in (0, 1]`
        (never exactly on the horizon for :math:`u_0 < 1`). Gradients with respect
        to ``u`` are finite.

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.6.1. Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> sample_uniform_hemisphere(jnp.array([0.0, 0.25])).tolist()
        [0.0, 0.0, 1.0]
    """
    # As for the sphere, d omega = d(cos theta) d phi; cos theta uniform on (0, 1]
    # (density 1) and phi uniform (density 1 / (2 pi)) give p(omega) = 1 / (2 pi).
    # Using 1 - u0 rather than u0 keeps samples off the horizon, where the pdf of
    # other strategies (cosine, GGX) vanishes.
    u = jnp.asarray(u)
    u0, u1 = u[..., 0], u[..., 1]
    cos_theta = 1.0 - u0
    # 1 - (1 - u0)^2 = u0 (2 - u0), free of cancellation near the pole.
    sin_theta = _math.safe_sqrt(u0 * (2.0 - u0))
    return _direction(cos_theta, sin_theta, _TWO_PI * u1)


@jax.jit
def pdf_uniform_hemisphere(
    cos_theta: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :func:`sample_uniform_hemisphere`.

    .. math:: p(\omega) = \frac{1}{2\pi} [\cos\theta > 0].

    Args:
        cos_theta: Cosine of the direction with the normal.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 on and below the horizon. Zero
        gradient.

    Examples:
        >>> round(float(pdf_uniform_hemisphere(0.3)), 6)
        0.159155
    """
    cos_theta = jnp.asarray(cos_theta)
    return jnp.where(
        cos_theta > 0,
        jnp.full_like(cos_theta, _INV_TWO_PI),
        jnp.zeros_like(cos_theta),
    )


@jax.jit
def sample_cosine_hemisphere(
    u: Float[ArrayLike, "*batch 2"],
) -> Float[Array, "*batch 3"]:
    r"""Map ``u`` to a cosine-distributed direction on the upper hemisphere.

    Malley's method: a uniform point on the unit disk (Shirley and Chiu's
    area-preserving concentric map of the square) lifted to the hemisphere,

    .. math::

        (x, y) = \mathrm{concentric}(u), \quad z = \sqrt{1 - x^2 - y^2},
        \qquad p(\omega) = \frac{\cos\theta}{\pi}.

    The concentric map keeps the stratification of ``u`` (low distortion), which
    the polar map :math:`r = \sqrt{u_0}` does not.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.

    Returns:
        Unit direction in the local frame, :math:`\cos\theta \in [0, 1]`. Points on
        the boundary of the square (:math:`u_0 = 0` or :math:`u_1 = 0`, such as the
        first Hammersley point) land on the horizon, where the pdf is 0; estimators
        dividing by the pdf must guard it (``_math.safe_div``). Gradients with
        respect to ``u`` are finite everywhere; the concentric map is only
        piecewise smooth, so they jump across the diagonals
        :math:`|2u_0 - 1| = |2u_1 - 1|`.

    References:
        Shirley, Chiu. "A Low Distortion Map Between Disk and Square". Journal of
        Graphics Tools 2(3), 1997.
        https://doi.org/10.1080/10867651.1997.10487479

        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., sections
        13.6.2 (concentric disk, Cline's variant) and 13.6.3 (Malley's method).
        Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> sample_cosine_hemisphere(jnp.array([0.5, 0.5])).tolist()
        [0.0, 0.0, 1.0]
    """
    # The concentric map is area preserving, so (x, y) has density 1 / pi on the
    # disk. Projecting the disk orthogonally onto the hemisphere, an area element
    # dA = cos theta d omega, hence p(omega) = p(x, y) dA / d omega
    # = cos theta / pi.
    u = jnp.asarray(u)
    x, y, r = _math.concentric_disk(u)
    # 1 - r^2 as (1 - r)(1 + r): exact for r = 1 and accurate near the horizon.
    z = _math.safe_sqrt((1.0 - r) * (1.0 + r))
    return jnp.stack([x, y, z], axis=-1)


@jax.jit
def pdf_cosine_hemisphere(
    cos_theta: Float[ArrayLike, "*batch"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :func:`sample_cosine_hemisphere`.

    .. math:: p(\omega) = \frac{\max(\cos\theta, 0)}{\pi}.

    Args:
        cos_theta: Cosine of the direction with the normal.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 on and below the horizon.
        Gradient :math:`1/\pi` above the horizon, 0 below.

    Examples:
        >>> round(float(pdf_cosine_hemisphere(0.5)), 6)
        0.159155
    """
    cos_theta = jnp.asarray(cos_theta)
    return jnp.maximum(cos_theta, 0.0) * _INV_PI


# ---------------------------------------------------------------------------
# GGX samplers.
# ---------------------------------------------------------------------------


@jax.jit
def sample_ggx_ndf_anisotropic(
    u: Float[ArrayLike, "*#batch 2"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 3"]:
    r"""Sample a half vector from the anisotropic GGX distribution of normals.

    .. math::

        h \propto \left(\alpha_x \sqrt{u_0} \cos\phi,\
                        \alpha_y \sqrt{u_0} \sin\phi,\ \sqrt{1 - u_0}\right),
        \quad \phi = 2\pi u_1, \qquad p(h) = D(h) \cos\theta_h,

    with :math:`D` the anisotropic GGX NDF
    (:func:`jaxpbr.brdf.ndf_ggx_anisotropic`); see
    :func:`pdf_ggx_ndf_anisotropic`. This samples the projected-area NDF, not the
    visible normals; :func:`sample_ggx_vndf` has far lower variance for
    reflection.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.
        alpha_x: GGX roughness along the tangent ``x``, :math:`\alpha \ge 0`
            (perceptual roughness squared).
        alpha_y: GGX roughness along the bitangent ``y``.

    Returns:
        Unit half vector in the local frame, :math:`\cos\theta_h > 0` for
        :math:`u_0 < 1`; exactly the normal for :math:`\alpha = 0`. Differentiable
        in ``u`` and the roughnesses (reparameterisation gradients); the gradient
        in :math:`u_0` is zero, not infinite, at :math:`u_0 = 0`.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces", equations 35-36. Eurographics Symposium on Rendering 2007.
        https://doi.org/10.2312/EGWR/EGSR07/195-206

        Heitz. "Understanding the Masking-Shadowing Function in Microfacet-Based
        BRDFs" (slope space). Journal of Computer Graphics Techniques
        3(2), 2014. https://jcgt.org/published/0003/02/03/

    Examples:
        >>> h = sample_ggx_ndf_anisotropic(jnp.array([0.5, 0.0]), 0.2, 0.6)
        >>> [round(x, 4) for x in h.tolist()]
        [0.1961, 0.0, 0.9806]
    """
    # Derivation. GGX is the distribution of slopes m = -(h_x, h_y) / h_z with
    #   P22(m) = 1 / (pi a_x a_y (1 + m_x^2 / a_x^2 + m_y^2 / a_y^2)^2)
    # and D(h) = P22(m) / cos^4 theta_h. Stretching m = (a_x s_x, a_y s_y) turns it
    # into the isotropic a = 1 density 1 / (pi (1 + |s|^2)^2), whose radius has
    # cdf |s|^2 / (1 + |s|^2) = u0 (inverted: |s|^2 = u0 / (1 - u0)) and whose
    # angle is uniform. Slope area maps to solid angle as dm = d omega / cos^3, so
    # the density of h is P22(m) / cos^3 theta_h = D(h) cos theta_h. Multiplying
    # h ~ (m_x, m_y, 1) by sqrt(1 - u0) gives the division-free form used here (the
    # sign of m is irrelevant: D is even in h_x and h_y).
    u, alpha_x, alpha_y = _broadcast_batch((u, 1), (alpha_x, 0), (alpha_y, 0))
    u0, u1 = u[..., 0], u[..., 1]
    phi = _TWO_PI * u1
    radius = _math.safe_sqrt(u0)
    h = jnp.stack(
        [
            alpha_x * radius * jnp.cos(phi),
            alpha_y * radius * jnp.sin(phi),
            _math.safe_sqrt(1.0 - u0),
        ],
        axis=-1,
    )
    return _math.safe_normalize(h)


@jax.jit
def sample_ggx_ndf(
    u: Float[ArrayLike, "*#batch 2"], alpha: Float[ArrayLike, "*#batch"]
) -> Float[Array, "*batch 3"]:
    r"""Sample a half vector from the isotropic GGX distribution of normals.

    .. math::

        \tan^2\theta_h = \frac{\alpha^2 u_0}{1 - u_0}, \quad \phi = 2\pi u_1,
        \qquad p(h) = D(h) \cos\theta_h,

    with :math:`D` the GGX NDF (:func:`jaxpbr.brdf.ndf_ggx`); see
    :func:`pdf_ggx_ndf`. This is :func:`sample_ggx_ndf_anisotropic` with
    :math:`\alpha_x = \alpha_y = \alpha`.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.
        alpha: GGX roughness :math:`\alpha \ge 0` (perceptual roughness squared).

    Returns:
        Unit half vector in the local frame (:math:`\cos\theta_h > 0` for
        :math:`u_0 < 1`); the normal for :math:`\alpha = 0`. Differentiable in
        ``u`` and ``alpha`` as :func:`sample_ggx_ndf_anisotropic`.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces", equations 35-36. Eurographics Symposium on Rendering 2007.
        https://doi.org/10.2312/EGWR/EGSR07/195-206

    Examples:
        >>> h = sample_ggx_ndf(jnp.array([0.5, 0.0]), 0.5)
        >>> [round(x, 4) for x in h.tolist()]
        [0.4472, 0.0, 0.8944]
    """
    # Same warp as the anisotropic sampler (derivation there); the isotropic
    # special case is tan^2 theta_h = alpha^2 u0 / (1 - u0), the inverse of the
    # cdf of D(h) cos theta_h in theta_h.
    return sample_ggx_ndf_anisotropic(u, alpha, alpha)


@jax.jit
def pdf_ggx_ndf(
    n_dot_h: Float[ArrayLike, "*#batch"],
    alpha: Float[ArrayLike, "*#batch"],
    *,
    sin2_theta_h: Float[ArrayLike, "*#batch"] | None = None,
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of the half vector from :func:`sample_ggx_ndf`.

    .. math::

        p(h) = D(h) \cos\theta_h
             = \frac{\alpha^2 \cos\theta_h}
                    {\pi \left(1 + (\alpha^2 - 1)\cos^2\theta_h\right)^2},
        \quad \cos\theta_h > 0.

    Args:
        n_dot_h: Cosine of the half vector with the normal.
        alpha: GGX roughness :math:`\alpha > 0` (perceptual roughness squared). At
            :math:`\alpha = 0` the pdf is a Dirac delta at the normal; callers
            treat that case as a perfect mirror.
        sin2_theta_h: Optional :math:`\sin^2\theta_h` passed to
            :func:`jaxpbr.brdf.ndf_ggx` (for a local ``h``,
            ``h[..., 0]**2 + h[..., 1]**2``), which avoids the cancellation of
            :math:`1 - \cos^2\theta_h` near the peak for small :math:`\alpha`.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 on and below the horizon. Gradients
        as those of :func:`jaxpbr.brdf.ndf_ggx`.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces", equations 35-36. Eurographics Symposium on Rendering
        2007. https://doi.org/10.2312/EGWR/EGSR07/195-206

    Examples:
        >>> round(float(pdf_ggx_ndf(1.0, 0.5)), 4)
        1.2732
    """
    n_dot_h, alpha = _broadcast_batch((n_dot_h, 0), (alpha, 0))
    d = ndf_ggx(n_dot_h, alpha, sin2_theta_h=sin2_theta_h)
    return d * jnp.maximum(n_dot_h, 0.0)


@jax.jit
def pdf_ggx_ndf_anisotropic(
    h_local: Float[ArrayLike, "*#batch 3"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of the half vector from :func:`sample_ggx_ndf_anisotropic`.

    .. math::

        p(h) = D(h)\, h_z = \frac{h_z}{\pi \alpha_x \alpha_y
            \left(h_x^2/\alpha_x^2 + h_y^2/\alpha_y^2 + h_z^2\right)^2},
        \quad h_z > 0.

    Args:
        h_local: Unit half vector in the local frame.
        alpha_x: GGX roughness along the tangent ``x``, :math:`\alpha_x > 0`.
        alpha_y: GGX roughness along the bitangent ``y``, :math:`\alpha_y > 0`.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 on and below the horizon. Gradients
        as those of :func:`jaxpbr.brdf.ndf_ggx_anisotropic`, zero below the
        horizon.

    References:
        Walter et al. 2007 and Heitz 2014, see :func:`sample_ggx_ndf_anisotropic`.

    Examples:
        >>> n = jnp.array([0.0, 0.0, 1.0])
        >>> round(float(pdf_ggx_ndf_anisotropic(n, 0.2, 0.6)), 4)
        2.6526
    """
    h_local, alpha_x, alpha_y = _broadcast_batch(
        (h_local, 1), (alpha_x, 0), (alpha_y, 0)
    )
    h_x, h_y, h_z = h_local[..., 0], h_local[..., 1], h_local[..., 2]
    d = ndf_ggx_anisotropic(h_z, h_x, h_y, alpha_x, alpha_y)
    above = h_z > 0
    return jnp.where(above, d * jnp.where(above, h_z, 0.0), 0.0)


@jax.jit
def sample_ggx_vndf(
    u: Float[ArrayLike, "*#batch 2"],
    v_local: Float[ArrayLike, "*#batch 3"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 3"]:
    r"""Sample a half vector from the GGX distribution of normals visible from ``v``.

    Dupuy and Benyoub's spherical-cap method: in the configuration stretched to
    :math:`\alpha = 1`, the visible normals of the hemisphere are the half vectors
    between :math:`v_s` and directions :math:`c` drawn uniformly on the spherical
    cap :math:`c_z > -v_{s,z}`:

    .. math::

        v_s = \frac{(\alpha_x v_x, \alpha_y v_y, v_z)}{\|\cdot\|}, \quad
        c_z = (1 - u_0)(1 + v_{s,z}) - v_{s,z}, \quad \phi_c = 2\pi u_1,

    .. math::

        h_s = c + v_s, \quad
        h = \frac{(\alpha_x h_{s,x}, \alpha_y h_{s,y}, h_{s,z})}{\|\cdot\|},
        \qquad
        p(h) = \frac{G_1(v)\, \max(v \cdot h, 0)\, D(h)}{n \cdot v},

    the visible normal distribution (VNDF) evaluated by :func:`pdf_ggx_vndf`.
    Reflecting ``v`` about ``h`` (:func:`reflect`) gives a light direction with pdf
    :func:`reflect_pdf`. The method is complete: for :math:`n \cdot v \le 0` it
    samples the normals of the upper microsurface visible from below, with the same
    pdf formula (see :func:`pdf_ggx_vndf`).

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`.
        v_local: Unit view direction in the local frame.
        alpha_x: GGX roughness along the tangent ``x``, :math:`\alpha_x \ge 0`.
        alpha_y: GGX roughness along the bitangent ``y``, :math:`\alpha_y \ge 0`.

    Returns:
        Unit half vector in the local frame with :math:`h_z \ge 0` and
        :math:`v \cdot h \ge 0` (up to rounding); the normal for :math:`\alpha = 0`
        and :math:`n \cdot v \ge 0`, and the zero vector for :math:`\alpha = 0`
        and :math:`n \cdot v < 0` (a flat surface shows no normal from below).
        Differentiable in ``u``, ``v_local`` and the roughnesses
        (reparameterisation gradients), finite at normal and grazing incidence and
        at :math:`\alpha = 0`.

    References:
        Dupuy, Benyoub. "Sampling Visible GGX Normals with Spherical Caps".
        Computer Graphics Forum 42(8) (High-Performance Graphics), 2023.
        https://doi.org/10.1111/cgf.14867

        Heitz. "Sampling the GGX Distribution of Visible Normals". Journal of
        Computer Graphics Techniques 7(4), 2018.
        https://jcgt.org/published/0007/04/01/

    Examples:
        At normal incidence the warp coincides with :func:`sample_ggx_ndf`:

        >>> v = jnp.array([0.0, 0.0, 1.0])
        >>> h = sample_ggx_vndf(jnp.array([0.5, 0.0]), v, 0.5, 0.5)
        >>> [round(x, 4) for x in h.tolist()]
        [0.4472, 0.0, 0.8944]
    """
    # Derivation. (1) With S = diag(a_x, a_y, 1), the GGX microsurface is the
    # ellipsoid S^-1(upper unit hemisphere) (Heitz 2018, section 3). Under that map
    # directions transform as v_s ~ S v and normals as h ~ S^-T h_s = S h_s, and
    # linear maps preserve the uniformity of projected area, so visible normals of
    # the hemisphere seen from v_s map to GGX visible normals seen from v.
    # (2) At a = 1 the NDF is 1 / pi on the hemisphere and the visible-normal pdf
    # is p(h_s) = (v_s . h_s)+ / A with projected area A = pi (1 + v_s,z) / 2.
    # Mirroring v_s about h_s gives c = 2 (v_s . h_s) h_s - v_s, with Jacobian
    # d omega_c / d omega_h = 4 (v_s . h_s), so p(c) = p(h_s) / (4 v_s . h_s)
    # = 1 / (2 pi (1 + v_s,z)): uniform on a cap of that solid angle, namely
    # c_z in (-v_s,z, 1] (h_s,z > 0 <=> c_z > -v_s,z). A uniform c_z on that
    # interval and a uniform phi_c sample the cap (Archimedes), and h_s = c + v_s
    # needs no normalisation before the unstretch.
    # (3) v . h has the sign of (S^-1 v_s) . (S h_s) = v_s . h_s = 1 + v_s . c >= 0.
    u, v_local, alpha_x, alpha_y = _broadcast_batch(
        (u, 1), (v_local, 1), (alpha_x, 0), (alpha_y, 0)
    )
    v_x, v_y, v_z = v_local[..., 0], v_local[..., 1], v_local[..., 2]
    v_std = _math.safe_normalize(
        jnp.stack([alpha_x * v_x, alpha_y * v_y, v_z], axis=-1)
    )
    u0, u1 = u[..., 0], u[..., 1]
    phi = _TWO_PI * u1
    # Cancellation-free forms. With k = 1 + v_s,z, the cap height is
    # c_z = (1 - u0) k - v_s,z, so h_s,z = c_z + v_s,z = (1 - u0) k and
    # 1 - c_z^2 = (1 - c_z)(1 + c_z) = u0 k (2 - u0 k); k itself is formed as
    # |v_s,xy|^2 / (1 - v_s,z) when v_s,z < 0. Below the horizon with small alpha
    # the cap is tiny (k -> 0) and the direct sums lose most of their bits, which
    # the unstretch then amplifies by 1 / alpha, tipping h past v.h = 0.
    v_std_z = v_std[..., 2]
    upper = v_std_z >= 0
    k = jnp.where(
        upper,
        1.0 + v_std_z,
        _math.safe_div(
            v_std[..., 0] ** 2 + v_std[..., 1] ** 2,
            jnp.where(upper, 1.0, 1.0 - v_std_z),
        ),
    )
    u0_k = u0 * k
    cap_sin = _math.safe_sqrt(u0_k * (2.0 - u0_k))
    h = jnp.stack(
        [
            alpha_x * (cap_sin * jnp.cos(phi) + v_std[..., 0]),
            alpha_y * (cap_sin * jnp.sin(phi) + v_std[..., 1]),
            (1.0 - u0) * k,
        ],
        axis=-1,
    )
    return _normalize_consistently(h)


@jax.jit
def pdf_ggx_vndf(
    v_local: Float[ArrayLike, "*#batch 3"],
    h_local: Float[ArrayLike, "*#batch 3"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of the half vector from :func:`sample_ggx_vndf`.

    The distribution of visible normals,

    .. math::

        D_v(h) = \frac{G_1(v)\, \max(v \cdot h, 0)\, D(h)}{n \cdot v}
               = \frac{2 \max(v \cdot h, 0)\, D(h)}
                      {v_z + \sqrt{v_z^2 + \alpha_x^2 v_x^2 + \alpha_y^2 v_y^2}},
        \quad h_z > 0,

    where :math:`G_1(v) = 2 v_z / (v_z + \sqrt{v_z^2 + \alpha_x^2 v_x^2 +
    \alpha_y^2 v_y^2})` is the Smith masking term of GGX (for isotropic roughness
    :func:`jaxpbr.brdf.g1_smith_ggx`) and :math:`D` the anisotropic GGX NDF. The
    right-hand form has no :math:`0/0` at grazing incidence and holds for
    :math:`n \cdot v \le 0` as well: its denominator is twice the projected area
    :math:`\int (v \cdot h)^+ D(h)\, d\omega_h` of the microsurface for every
    ``v``: the Smith area :math:`(1 + \Lambda(v))\, n \cdot v` above the horizon
    and :math:`\Lambda(v)\, |n \cdot v|` below it (Heitz 2014).

    Args:
        v_local: Unit view direction in the local frame.
        h_local: Unit half vector in the local frame.
        alpha_x: GGX roughness along the tangent ``x``, :math:`\alpha_x > 0`.
        alpha_y: GGX roughness along the bitangent ``y``, :math:`\alpha_y > 0`.

    Returns:
        The pdf in :math:`\mathrm{sr}^{-1}`; 0 where :math:`v \cdot h \le 0` or
        :math:`h_z \le 0`. Gradients are finite at grazing incidence and zero where
        the pdf is clamped to 0.

    References:
        Heitz. "Sampling the GGX Distribution of Visible Normals". Journal of
        Computer Graphics Techniques 7(4), 2018.
        https://jcgt.org/published/0007/04/01/

        Heitz. "Understanding the Masking-Shadowing Function in Microfacet-Based
        BRDFs". Journal of Computer Graphics Techniques 3(2), 2014.
        https://jcgt.org/published/0003/02/03/

    Examples:
        >>> v = jnp.array([0.0, 0.0, 1.0])
        >>> round(float(pdf_ggx_vndf(v, v, 0.5, 0.5)), 4)
        1.2732
    """
    # G1(v) / (n . v) = 2 / (v_z + sqrt(v_z^2 + a^2)) with a^2 = a_x^2 v_x^2 +
    # a_y^2 v_y^2 follows from G1 = 1 / (1 + Lambda), Lambda = (-1 + sqrt(1 +
    # a^2 / v_z^2)) / 2. Written through brdf.g1_smith_ggx it would be 0/0 at
    # v_z = 0 and zero for v_z < 0, so the closed form is used. For v_z < 0 the sum
    # cancels; its conjugate a^2 / (sqrt(v_z^2 + a^2) - v_z) does not.
    v_local, h_local, alpha_x, alpha_y = _broadcast_batch(
        (v_local, 1), (h_local, 1), (alpha_x, 0), (alpha_y, 0)
    )
    v_x, v_y, v_z = v_local[..., 0], v_local[..., 1], v_local[..., 2]
    h_x, h_y, h_z = h_local[..., 0], h_local[..., 1], h_local[..., 2]
    a2 = (alpha_x * v_x) ** 2 + (alpha_y * v_y) ** 2
    root = _math.safe_sqrt(v_z * v_z + a2)
    upper = v_z >= 0
    twice_area = jnp.where(
        upper, v_z + root, _math.safe_div(a2, jnp.where(upper, 1.0, root - v_z))
    )
    v_dot_h = _math.dot(v_local, h_local)
    d = ndf_ggx_anisotropic(h_z, h_x, h_y, alpha_x, alpha_y)
    visible = (v_dot_h > 0) & (h_z > 0)
    pdf = _math.safe_div(2.0 * jnp.where(visible, v_dot_h, 0.0) * d, twice_area)
    return jnp.where(visible, pdf, 0.0)


# ---------------------------------------------------------------------------
# Sampling a whole material.
# ---------------------------------------------------------------------------

#: Smallest probability of either lobe in :func:`sample_material`. The cosine lobe
#: keeps at least this share so that the mixture covers the whole hemisphere (the
#: clearcoat, sheen and transmission-free diffuse parts included), and the GGX
#: lobe keeps it so that a badly estimated albedo never starves the highlight.
MIN_LOBE_PROBABILITY = 0.05


def _material_batch(
    material: brdf.MetallicRoughnessMaterial | brdf.SpecularGlossinessMaterial,
    x: ArrayLike,
) -> tuple[brdf.MetallicRoughnessMaterial, Array]:
    # Broadcasts the material and a per-direction array to one batch shape (no
    # implicit rank promotion).
    if isinstance(material, brdf.SpecularGlossinessMaterial):
        material = material.to_metallic_roughness()
    x = jnp.asarray(x)
    batch = tuple(np.broadcast_shapes(material.batch_shape, x.shape))
    return material.broadcast_to(batch), jnp.broadcast_to(x, batch)


def specular_probability(
    material: brdf.MetallicRoughnessMaterial | brdf.SpecularGlossinessMaterial,
    n_dot_v: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch"]:
    r"""Probability of sampling the specular lobe, from approximate lobe albedos.

    .. math:: p_s = \mathrm{clamp}\left(\frac{\bar F}{\bar F + \bar c_{diff}},
       p_{min}, 1 - p_{min}\right),\quad \bar F = \mathrm{mean}_{rgb}\,
       F_{Schlick}(n\cdot v, f_0),\quad \bar c_{diff} = \mathrm{mean}_{rgb}\,
       c_{base} (1 - m)

    The Schlick Fresnel at ``n.v`` stands in for the specular albedo (it ignores
    the roughness loss) and the diffuse colour for the diffuse albedo; any value
    in ``(0, 1)`` gives an unbiased estimator, a good one a low variance.

    Args:
        material: The material (its batch broadcasts against ``n_dot_v``).
        n_dot_v: Cosine of the view direction.

    Returns:
        ``p_s`` in ``[MIN_LOBE_PROBABILITY, 1 - MIN_LOBE_PROBABILITY]``.

    Examples:
        >>> m = brdf.MetallicRoughnessMaterial(
        ...     base_color=[1.0, 1.0, 1.0], metallic=1.0, perceptual_roughness=0.5)
        >>> round(float(specular_probability(m, 1.0)), 2)
        0.95
    """
    material, mu = _material_batch(material, n_dot_v)
    m = material.metallic[..., None]
    f0 = brdf.f0_from_reflectance(material.reflectance)[..., None] * (1.0 - m)
    f0 = f0 + material.base_color * m
    mu = mu[..., None]
    spec = jnp.mean(brdf.fresnel_schlick(mu, f0), axis=-1)
    diff = jnp.mean(material.base_color * (1.0 - m), axis=-1)
    total = spec + diff
    p = _math.safe_div(spec, total)
    p = jnp.where(total > 0, p, 0.5)
    return jnp.clip(p, MIN_LOBE_PROBABILITY, 1.0 - MIN_LOBE_PROBABILITY)


def pdf_material(
    material: brdf.MetallicRoughnessMaterial | brdf.SpecularGlossinessMaterial,
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
    l: Float[ArrayLike, "*#batch 3"],
) -> Float[Array, "*batch"]:
    r"""Solid-angle pdf of :func:`sample_material`.

    .. math:: p(l) = p_s\,\frac{D_v(h)}{4\,v\cdot h} + (1 - p_s)\,
       \frac{\max(n\cdot l, 0)}{\pi},\quad h = \frac{v + l}{\lVert v + l\rVert}

    with ``p_s`` from :func:`specular_probability` and the GGX visible-normal
    density :func:`pdf_ggx_vndf` of the material's ``alpha``.

    Args:
        material: The material.
        n: Unit shading normal.
        v: Unit view direction.
        l: Unit sampled direction.

    Returns:
        The pdf in 1/sr (0 below the horizon).

    Examples:
        >>> m = brdf.MetallicRoughnessMaterial(
        ...     base_color=[0.5, 0.5, 0.5], metallic=0.0, perceptual_roughness=1.0)
        >>> z = jnp.array([0.0, 0.0, 1.0])
        >>> # p_s = 0.04 / 0.54; p_s (1/pi) / 4 + (1 - p_s) / pi
        >>> round(float(pdf_material(m, z, z, z)), 4)
        0.3006
    """
    n, v, l = _broadcast_batch((n, 1), (v, 1), (l, 1))
    material, _ = _material_batch(material, _math.dot(n, v))
    batch = material.batch_shape
    n, v, l = (jnp.broadcast_to(x, (*batch, 3)) for x in (n, v, l))
    t, b = _math.orthonormal_basis(n)
    v_local = _math.to_local(v, t, b, n)
    l_local = _math.to_local(l, t, b, n)
    h_local = _math.safe_normalize(v_local + l_local)
    alpha = brdf.perceptual_roughness_to_alpha(material.perceptual_roughness)
    p_s = specular_probability(material, v_local[..., 2])
    spec = reflect_pdf(
        pdf_ggx_vndf(v_local, h_local, alpha, alpha), _math.dot(v_local, h_local)
    )
    diffuse = pdf_cosine_hemisphere(l_local[..., 2])
    return p_s * spec + (1.0 - p_s) * diffuse


def sample_material(
    u: Float[ArrayLike, "*#batch 3"],
    material: brdf.MetallicRoughnessMaterial | brdf.SpecularGlossinessMaterial,
    n: Float[ArrayLike, "*#batch 3"],
    v: Float[ArrayLike, "*#batch 3"],
) -> tuple[Float[Array, "*batch 3"], Float[Array, "*batch"]]:
    r"""Sample a light direction for a material: lobe selection, then the lobe.

    With probability ``p_s`` (:func:`specular_probability`, ``u[..., 0] < p_s``)
    the direction is ``v`` reflected about a GGX visible normal
    (:func:`sample_ggx_vndf`); otherwise it is cosine-distributed
    (:func:`sample_cosine_hemisphere`). ``u[..., 1:]`` drives the chosen lobe. The
    returned pdf is the mixture density of :func:`pdf_material` (one-sample MIS
    with the balance heuristic, so ``f cos / pdf`` is the unbiased estimator),
    not the density of the lobe that was picked.

    Anisotropic materials are sampled with their isotropic ``alpha`` (still
    unbiased, since the mixture covers the hemisphere).

    Args:
        u: Uniform numbers in ``[0, 1)^3``.
        material: The material.
        n: Unit shading normal.
        v: Unit view direction.

    Returns:
        ``(l, pdf)``: the unit world-space direction (below the horizon, with a
        nonzero ``pdf`` only from the cosine part, when the GGX reflection leaves
        the hemisphere) and its mixture pdf in 1/sr.

    Examples:
        >>> m = brdf.MetallicRoughnessMaterial(
        ...     base_color=[0.5, 0.5, 0.5], metallic=0.0, perceptual_roughness=1.0)
        >>> z = jnp.array([0.0, 0.0, 1.0])
        >>> l, pdf = sample_material(jnp.array([0.99, 0.5, 0.5]), m, z, z)
        >>> [round(x, 4) for x in l.tolist()], round(float(pdf), 4)
        ([0.0, 0.0, 1.0], 0.3006)
    """
    u, n, v = _broadcast_batch((u, 1), (n, 1), (v, 1))
    material, _ = _material_batch(material, _math.dot(n, v))
    batch = material.batch_shape
    u = jnp.broadcast_to(u, (*batch, 3))
    n, v = (jnp.broadcast_to(x, (*batch, 3)) for x in (n, v))
    t, b = _math.orthonormal_basis(n)
    v_local = _math.to_local(v, t, b, n)
    alpha = brdf.perceptual_roughness_to_alpha(material.perceptual_roughness)
    p_s = specular_probability(material, v_local[..., 2])
    u_dir = u[..., 1:]
    h = sample_ggx_vndf(u_dir, v_local, alpha, alpha)
    l_spec = reflect(v_local, h)
    l_diff = sample_cosine_hemisphere(u_dir)
    choose_spec = (u[..., 0] < p_s)[..., None]
    l_local = jnp.where(choose_spec, l_spec, l_diff)
    l_world = _math.from_local(l_local, t, b, n)
    return l_world, pdf_material(material, n, v, l_world)


# ---------------------------------------------------------------------------
# Inverse warps: direction -> the uniform numbers that produce it.
# ---------------------------------------------------------------------------


def _safe_atan2(y: Array, x: Array) -> Array:
    # atan2 with a finite gradient at the pole x = y = 0 (value 0 there).
    pole = (x == 0) & (y == 0)
    return jnp.arctan2(jnp.where(pole, 0.0, y), jnp.where(pole, 1.0, x))


def _azimuth_fraction(y: Array, x: Array) -> Array:
    # phi / (2 pi) in [0, 1), the inverse of phi = 2 pi u1.
    t = _safe_atan2(y, x) / _TWO_PI
    return jnp.where(t < 0, t + 1.0, t)


@jax.jit
def invert_uniform_sphere(
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch 2"]:
    r"""The ``u`` that :func:`sample_uniform_sphere` maps to ``direction``.

    .. math:: u_0 = \frac{1 - \cos\theta}{2}, \quad u_1 = \frac{\phi}{2\pi}

    Args:
        direction: Unit direction in the local frame.

    Returns:
        ``u`` in :math:`[0, 1]^2`.

    Examples:
        >>> invert_uniform_sphere(jnp.array([1.0, 0.0, 0.0])).tolist()
        [0.5, 0.0]
    """
    d = jnp.asarray(direction)
    return jnp.stack(
        [0.5 * (1.0 - d[..., 2]), _azimuth_fraction(d[..., 1], d[..., 0])], axis=-1
    )


@jax.jit
def invert_uniform_hemisphere(
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch 2"]:
    r"""The ``u`` that :func:`sample_uniform_hemisphere` maps to ``direction``.

    .. math:: u_0 = 1 - \cos\theta, \quad u_1 = \frac{\phi}{2\pi}

    Args:
        direction: Unit direction in the upper local hemisphere.

    Returns:
        ``u`` in :math:`[0, 1]^2`.

    Examples:
        >>> invert_uniform_hemisphere(jnp.array([0.0, 0.0, 1.0])).tolist()
        [0.0, 0.0]
    """
    d = jnp.asarray(direction)
    return jnp.stack(
        [1.0 - d[..., 2], _azimuth_fraction(d[..., 1], d[..., 0])], axis=-1
    )


@jax.jit
def invert_cosine_hemisphere(
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch 2"]:
    r"""The ``u`` that :func:`sample_cosine_hemisphere` maps to ``direction``.

    Projects the direction to the disk, :math:`(x, y)`, and inverts the concentric
    map wedge by wedge: with :math:`\rho = \sqrt{x^2 + y^2}` and
    :math:`\psi = \operatorname{atan2}(y, x)`, the right wedge
    :math:`|\psi| \le \pi/4` came from :math:`a = \rho, b = 4\rho\psi/\pi`, the top
    wedge from :math:`b = \rho, a = 4\rho(\pi/2 - \psi)/\pi`, and the left and
    bottom wedges from the same with :math:`\rho \to -\rho`,
    :math:`\psi \to \psi \mp \pi`; then :math:`u = ((a + 1)/2, (b + 1)/2)`.

    Args:
        direction: Unit direction in the upper local hemisphere.

    Returns:
        ``u`` in :math:`[0, 1]^2`.

    References:
        Shirley, Chiu. "A Low Distortion Map Between Disk and Square". Journal of
        Graphics Tools 2(3), 1997.

    Examples:
        >>> invert_cosine_hemisphere(jnp.array([0.0, 0.0, 1.0])).tolist()
        [0.5, 0.5]
    """
    d = jnp.asarray(direction)
    x, y = d[..., 0], d[..., 1]
    rho = _math.safe_sqrt(x * x + y * y)
    psi = _safe_atan2(y, x)
    quarter = 0.25 * math.pi
    right = jnp.abs(psi) <= quarter
    top = (psi > quarter) & (psi <= 3.0 * quarter)
    bottom = (psi < -quarter) & (psi >= -3.0 * quarter)
    # Left wedge: psi near +-pi; fold it to (-pi/4, pi/4] with rho -> -rho.
    left_phi = jnp.where(psi > 0, psi - math.pi, psi + math.pi)
    a = jnp.where(
        right,
        rho,
        jnp.where(
            top,
            rho * (0.5 * math.pi - psi) / quarter,
            jnp.where(bottom, -rho * (0.5 * math.pi - (psi + math.pi)) / quarter, -rho),
        ),
    )
    b = jnp.where(
        right,
        rho * psi / quarter,
        jnp.where(top, rho, jnp.where(bottom, -rho, -rho * left_phi / quarter)),
    )
    return jnp.stack([0.5 * (a + 1.0), 0.5 * (b + 1.0)], axis=-1)


@jax.jit
def invert_ggx_ndf(
    h_local: Float[ArrayLike, "*#batch 3"],
    alpha_x: Float[ArrayLike, "*#batch"],
    alpha_y: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 2"]:
    r"""The ``u`` that :func:`sample_ggx_ndf_anisotropic` maps to ``h_local``.

    .. math:: t = \frac{(h_x/\alpha_x)^2 + (h_y/\alpha_y)^2}{h_z^2}, \quad
       u_0 = \frac{t}{1 + t}, \quad u_1 = \frac{1}{2\pi}\operatorname{atan2}
       \!\left(\frac{h_y}{\alpha_y}, \frac{h_x}{\alpha_x}\right)

    (the inverse of the stretched-slope cdf ``|s|^2 = u0 / (1 - u0)``, written
    without the division by ``1 - u0``). For the isotropic sampler pass
    ``alpha_x = alpha_y = alpha``.

    Args:
        h_local: Unit half vector in the upper local hemisphere.
        alpha_x: GGX roughness along ``x``, > 0.
        alpha_y: GGX roughness along ``y``, > 0.

    Returns:
        ``u`` in :math:`[0, 1]^2`.

    Examples:
        >>> h = sample_ggx_ndf(jnp.array([0.25, 0.125]), 0.3)
        >>> [round(x, 6) for x in invert_ggx_ndf(h, 0.3, 0.3).tolist()]
        [0.25, 0.125]
    """
    h_local, alpha_x, alpha_y = _broadcast_batch(
        (h_local, 1), (alpha_x, 0), (alpha_y, 0)
    )
    sx = h_local[..., 0] / alpha_x
    sy = h_local[..., 1] / alpha_y
    hz = h_local[..., 2]
    s2 = sx * sx + sy * sy
    # u0 = s2 / (s2 + hz^2): bounded by 1, no division by a vanishing 1 - u0.
    total = s2 + hz * hz
    u0 = _math.safe_div(s2, total)
    return jnp.stack([u0, _azimuth_fraction(sy, sx)], axis=-1)
