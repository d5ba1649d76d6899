"""Named comparison tolerances, one per floating dtype (STYLE.md section 7).

Use ``rtol(x)`` / ``atol(x)`` (``x`` an array or a dtype) instead of literal
tolerances, so that one test body checks float32 and float64 alike::

    np.testing.assert_allclose(got, want, rtol=rtol(got), atol=atol(got))

The values are for closed-form expressions of a few dozen floating-point operations,
compared against a float64 reference: about a hundred units in the last place of the
dtype (float32 eps = 1.2e-7, float64 eps = 2.2e-16). A test whose error is
legitimately larger (iterative solvers, quadrature, Monte Carlo) states its own
named tolerance with a comment deriving it, e.g. from ``monte_carlo_atol``.

Besides these, two families recur and are named here: ``transform_rtol`` /
``transform_atol`` for one computation compared with itself under ``jax.jit``,
``jax.vmap`` or broadcasting, and ``eps`` for tolerances written as a count of units
in the last place. Any other literal tolerance in a test states its source beside
it: a float32 rounding argument, a Monte Carlo standard error, a paper's table, a
quadrature or finite-difference error bound, or a float64 measurement with its
margin.
"""

from __future__ import annotations

import math

import numpy as np

# Relative tolerance per dtype: ~100 ulp, see the module docstring.
RTOL: dict[np.dtype, float] = {
    np.dtype(np.float16): 1e-2,  # eps 9.8e-4: ~10 ulp; fp16 is only storage here.
    np.dtype(np.float32): 1e-5,
    np.dtype(np.float64): 1e-12,
}

# Absolute tolerance per dtype, for values that should be zero or cross zero, where a
# relative tolerance means nothing. Scaled to the magnitudes jaxpbr handles (BRDF
# values and cosines of order 1).
ATOL: dict[np.dtype, float] = {
    np.dtype(np.float16): 1e-3,
    np.dtype(np.float32): 1e-6,
    np.dtype(np.float64): 1e-13,
}

# One computation under jit, vmap or broadcasting against its eager form: the same
# operations, which XLA may fuse (an FMA rounds a*b + c once instead of twice) or
# reorder (a reduction summed in another order). Each such change moves a result of
# order one by about an ulp, and the functions compared chain a few of them: 8 ulp
# (float32: 8 x 1.19e-7 = 9.5e-7, written 1e-6; float64: 8 x 2.2e-16 = 1.8e-15,
# written 2e-15). The absolute one is for values that cross zero, scaled as ATOL.
TRANSFORM_RTOL: dict[np.dtype, float] = {
    np.dtype(np.float32): 1e-6,
    np.dtype(np.float64): 2e-15,
}
TRANSFORM_ATOL: dict[np.dtype, float] = {
    np.dtype(np.float32): 1e-7,
    np.dtype(np.float64): 2e-16,
}

# Two-sided five-sigma bound for a Monte Carlo mean: a correct estimator fails it
# with probability 5.7e-7, so a fixed-key test that fails points at a bug.
MONTE_CARLO_SIGMAS = 5.0


def _dtype(x: object) -> np.dtype:
    """The dtype of an array, or ``x`` itself read as a dtype (np/jnp type, name)."""
    if isinstance(x, (type, np.dtype, str)):
        return np.dtype(x)
    return np.dtype(x.dtype)


def rtol(x: object) -> float:
    """Relative tolerance for an array's dtype (or for a dtype)."""
    return RTOL[_dtype(x)]


def atol(x: object) -> float:
    """Absolute tolerance for an array's dtype (or for a dtype)."""
    return ATOL[_dtype(x)]


def eps(x: object) -> float:
    """Machine epsilon of an array's dtype (or of a dtype): 1 ulp at 1.0."""
    return float(np.finfo(_dtype(x)).eps)


def transform_rtol(x: object) -> float:
    """Relative tolerance of jit/vmap/broadcast against eager (``TRANSFORM_RTOL``)."""
    return TRANSFORM_RTOL[_dtype(x)]


def transform_atol(x: object) -> float:
    """Absolute tolerance of jit/vmap/broadcast against eager (``TRANSFORM_ATOL``)."""
    return TRANSFORM_ATOL[_dtype(x)]


def monte_carlo_atol(
    std: float, num_samples: int, *, sigmas: float = MONTE_CARLO_SIGMAS
) -> float:
    """Absolute tolerance of an ``num_samples``-sample mean whose summand has ``std``.

    The standard error of the mean is ``std / sqrt(num_samples)`` (central limit
    theorem); ``sigmas`` of it bound the estimator's error. ``std`` should itself be
    an upper bound (e.g. from the estimator's range) or a float64 estimate.
    """
    return sigmas * std / math.sqrt(num_samples)
