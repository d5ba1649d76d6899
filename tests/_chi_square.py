"""Goodness of fit of samplers: the one chi-square test of the suite (STYLE.md 7.3).

Mitsuba's test, done once for every sampler (``tests/test_sampling.py``,
``tests/test_sampling_material.py``, ``tests/test_envmap.py``):

1. Bin the samples: directions on a (theta, phi) grid (``theta_phi``,
   ``np.histogram2d``), or any other partition of the domain.
2. The expected count of each bin is ``num_samples`` times the integral of the
   sampler's stated pdf over the bin: ``sphere_bin_probabilities`` integrates a
   solid-angle pdf with a tensor Gauss-Legendre rule, all bins' nodes in one call
   of the pdf (so a jitted pdf compiles once per test).
3. ``chi2_pvalue``: Pearson's statistic, sum (O - E)^2 / E, is chi-square
   distributed with (bins - 1) degrees of freedom only when every expected count is
   at least ~5 (Cochran's rule; Mitsuba's ``min_exp_frequency``), so the sparsest
   bins are pooled into one of at least ``CHI2_MIN_EXPECTED``. A sample in a bin of
   zero probability is a failure on its own.
4. ``assert_chi2`` rejects the pdf when the p-value is at most
   ``CHI2_SIGNIFICANCE``.

The keys are fixed, so each test draws the same samples on every run: a correct
sampler that passes once passes always, and the significance is the probability
that a new correct sampler (or a new key) fails its test, 1e-3 per test.
``tests/test_chi_square.py`` checks that rate on multinomial counts and that the
test rejects pdfs a few percent wrong.

References:
    W. Jakob et al., Mitsuba 3, ``src/python/python/chi2.py`` (ChiSquareTest), 2022.
    W. G. Cochran, "Some methods for strengthening the common chi-square tests",
    Biometrics 10(4), 1954, doi:10.2307/3001616.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import scipy.stats

# Cochran's rule for the chi-square approximation of Pearson's statistic (and
# Mitsuba's min_exp_frequency): every (pooled) bin expects at least five samples.
CHI2_MIN_EXPECTED = 5.0
# A correct sampler fails one fixed-key test with probability 1e-3 (Mitsuba's
# significance level before its Sidak correction for several tests).
CHI2_SIGNIFICANCE = 1e-3
# Samples per test: with ~500 bins the typical expected count is ~400, and a bin
# whose probability is wrong by a relative e adds ~400 e^2 to the statistic, so
# errors of a few percent over a handful of bins are seen (tests/test_chi_square.py
# measures it).
CHI2_NUM_SAMPLES = 200_000
CHI2_THETA_BINS = 16
CHI2_PHI_BINS = 32

# Gauss-Legendre nodes per bin and axis for the expected counts. A relative error e
# in a bin of expected count E adds about E e^2 to the statistic, so e ~ 1e-2 would
# already be harmless (400 * 1e-4 = 0.04 per bin). Eight nodes reach ~1e-9 on
# smooth pdfs and ~1e-5 on the VNDF, whose kink along v.h = 0 crosses bins.
QUAD_ORDER = 8

HEMISPHERE = math.pi / 2
PHI_EDGES = np.linspace(0.0, 2.0 * math.pi, CHI2_PHI_BINS + 1)


def spherical(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit directions (z up) of polar angle ``theta`` and azimuth ``phi``."""
    theta, phi = np.broadcast_arrays(theta, phi)
    return np.stack(
        [np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)],
        axis=-1,
    )


def theta_phi(directions: object) -> tuple[np.ndarray, np.ndarray]:
    """(theta, phi in [0, 2 pi)) of directions (z up), normalised in float64."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    theta = np.arccos(np.clip(d[:, 2], -1.0, 1.0))
    phi = np.mod(np.arctan2(d[:, 1], d[:, 0]), 2.0 * math.pi)
    return theta, phi


def theta_edges_equal_solid_angle(
    num_bins: int, *, theta_max: float = HEMISPHERE
) -> np.ndarray:
    """Bins of equal solid angle in theta over [0, theta_max]."""
    cos_max = math.cos(theta_max)
    return np.arccos(1.0 - (1.0 - cos_max) * np.linspace(0.0, 1.0, num_bins + 1))


def theta_edges_ggx(alpha: float, num_bins: int) -> np.ndarray:
    """Bins of equal GGX-NDF mass: tan^2 theta = alpha^2 xi / (1 - xi), xi = k/K."""
    xi = np.linspace(0.0, 1.0, num_bins + 1)[:-1]
    edges = np.arctan(alpha * np.sqrt(xi / (1.0 - xi)))
    return np.append(edges, HEMISPHERE)


def sphere_bin_probabilities(
    pdf: Callable[[np.ndarray], np.ndarray],
    theta_edges: np.ndarray,
    phi_edges: np.ndarray = PHI_EDGES,
    *,
    order: int = QUAD_ORDER,
) -> np.ndarray:
    """Integral of a solid-angle pdf over each (theta, phi) bin, float64.

    d omega = sin(theta) d theta d phi, with a tensor Gauss-Legendre rule of
    ``order`` nodes per bin and axis. ``pdf`` maps directions ``[..., 3]`` to
    densities ``[...]`` and is called once, on the nodes of every bin.
    """
    x, w = np.polynomial.legendre.leggauss(order)
    t0, t1 = theta_edges[:-1, None], theta_edges[1:, None]
    theta = 0.5 * (t0 + t1) + 0.5 * (t1 - t0) * x
    w_theta = 0.5 * (t1 - t0) * w * np.sin(theta)
    p0, p1 = phi_edges[:-1, None], phi_edges[1:, None]
    phi = 0.5 * (p0 + p1) + 0.5 * (p1 - p0) * x
    w_phi = 0.5 * (p1 - p0) * w
    values = pdf(spherical(theta[:, :, None, None], phi[None, None, :, :]))
    return np.einsum("aibj,ai,bj->ab", values, w_theta, w_phi)


def chi2_pvalue(
    observed: np.ndarray,
    expected: np.ndarray,
    *,
    min_expected: float = CHI2_MIN_EXPECTED,
) -> np.ndarray:
    """Pearson's chi-square p-value of counts against expected counts.

    Bins of zero expectation are left out (a sample in one is an ``AssertionError``);
    the bins of smallest expectation are pooled into one of at least
    ``min_expected``; the degrees of freedom are the bins left, less one (the counts
    sum to the number of samples).

    Args:
        observed: Counts, ``[*batch, *bins]``: several histograms against the same
            expectation are tested at once.
        expected: Expected counts, ``[*bins]``, summing to each histogram's total.
        min_expected: The smallest expected count of a bin.

    Returns:
        The p-values, ``[*batch]`` (a 0-d array for one histogram).
    """
    expected = np.asarray(expected, np.float64)
    observed = np.asarray(observed, np.float64)
    batch = observed.shape[: observed.ndim - expected.ndim]
    assert observed.shape[len(batch) :] == expected.shape, (
        observed.shape,
        expected.shape,
    )
    expected = expected.ravel()
    observed = observed.reshape(-1, expected.size)
    impossible = (expected == 0) & (observed > 0)
    assert not impossible.any(), (
        f"{int(observed[impossible].sum())} samples in bins of zero probability"
    )
    possible = expected > 0
    order = np.argsort(expected[possible], kind="stable")
    e = expected[possible][order]
    o = observed[:, possible][:, order]
    # Pool the sparse bins, smallest first, then as many more as it takes for the
    # pool to reach min_expected (the bins are sorted, so the pool is a prefix).
    num_pooled = 0
    num_sparse = int(np.count_nonzero(e < min_expected))
    if num_sparse:
        reached = np.nonzero(np.cumsum(e) >= min_expected)[0]
        reached = reached[reached >= num_sparse - 1]
        num_pooled = int(reached[0]) + 1 if reached.size else e.size
    if num_pooled:
        e = np.concatenate([e[:num_pooled].sum(keepdims=True), e[num_pooled:]])
        o = np.concatenate(
            [o[:, :num_pooled].sum(axis=-1, keepdims=True), o[:, num_pooled:]], axis=-1
        )
    dof = e.size - 1
    assert dof >= 1, f"too few samples for a chi-square test: {e.size} bin"
    statistic = ((o - e) ** 2 / e).sum(axis=-1)
    return scipy.stats.chi2.sf(statistic, dof).reshape(batch)


def assert_chi2(
    observed: np.ndarray,
    expected: np.ndarray,
    *,
    significance: float = CHI2_SIGNIFICANCE,
) -> None:
    """Fail when the chi-square test rejects ``expected`` at ``significance``."""
    p = float(chi2_pvalue(observed, expected))
    assert p > significance, f"chi-square rejects the pdf: p = {p:.3g}"


def assert_sphere_sampler_chi2(
    directions: object,
    pdf: Callable[[np.ndarray], np.ndarray],
    theta_edges: np.ndarray,
    phi_edges: np.ndarray = PHI_EDGES,
    *,
    order: int = QUAD_ORDER,
    significance: float = CHI2_SIGNIFICANCE,
) -> None:
    """Chi-square test of sampled directions (z up) against their solid-angle pdf.

    Every direction must be finite and fall in the binned range of theta (outside
    it the test could not see it).
    """
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    assert np.isfinite(d).all(), "non-finite samples"
    observed, _, _ = np.histogram2d(*theta_phi(d), bins=[theta_edges, phi_edges])
    outside = len(d) - observed.sum()
    assert outside == 0, f"{int(outside)} samples outside the binned range"
    expected = len(d) * sphere_bin_probabilities(
        pdf, theta_edges, phi_edges, order=order
    )
    assert_chi2(observed, expected, significance=significance)
