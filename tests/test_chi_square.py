"""Tests of the suite's chi-square test (``tests/_chi_square.py``).

It must accept a correct pdf at its stated significance (on multinomial counts its
false-rejection rate is the significance) and reject pdfs a few percent wrong at
the sample count the sampler tests use. Everything here is NumPy (no jaxpbr), with
fixed seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from _chi_square import (
    CHI2_NUM_SAMPLES,
    CHI2_SIGNIFICANCE,
    PHI_EDGES,
    assert_chi2,
    assert_sphere_sampler_chi2,
    chi2_pvalue,
    sphere_bin_probabilities,
    theta_edges_equal_solid_angle,
    theta_edges_ggx,
    theta_phi,
)
from _tolerances import MONTE_CARLO_SIGMAS

# Histograms drawn under the null hypothesis for the calibration test: the observed
# rejection rate at level a has binomial standard error sqrt(a (1 - a) / M), 1.4e-4
# at a = 1e-3 (measured deviations: 0.6, 1.0, 0.2 and 0.4 standard errors at
# 1e-3, 1e-2, 0.05, 0.5 for the seed below).
CALIBRATION_HISTOGRAMS = 50_000
CALIBRATION_SAMPLES = 20_000


def cosine_hemisphere_samples(seed: int, num: int) -> np.ndarray:
    """Directions of pdf cos(theta) / pi by inversion (Malley's method), float64."""
    u = np.random.default_rng(seed).random((num, 2))
    r, phi = np.sqrt(u[:, 0]), 2.0 * math.pi * u[:, 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - u[:, 0])], -1)


def cosine_pdf(d: np.ndarray) -> np.ndarray:
    return np.maximum(d[..., 2], 0.0) / math.pi


def test_pvalue_is_pearsons_without_pooling() -> None:
    # Every expected count >= 5: nothing is pooled, the p-value is scipy's.
    expected = np.array([10.0, 20.0, 30.0, 40.0])
    observed = np.array([14.0, 17.0, 25.0, 44.0])
    want = scipy.stats.chisquare(observed, expected).pvalue
    # Both evaluate the same float64 sum and survival function: ~1 ulp apart.
    np.testing.assert_allclose(chi2_pvalue(observed, expected), want, rtol=1e-12)


def test_pvalue_pools_the_sparse_bins() -> None:
    # Sorted, the expectations are 1, 2, 3, 8, 20, 66: bins 1 + 2 + 3 = 6 >= 5
    # form the pool; 4 cells are left, 3 degrees of freedom. Zero bins drop out.
    expected = np.array([20.0, 0.0, 3.0, 1.0, 66.0, 8.0, 2.0])
    observed = np.array([25.0, 0.0, 4.0, 3.0, 60.0, 6.0, 2.0])
    cells_e = np.array([6.0, 8.0, 20.0, 66.0])
    cells_o = np.array([9.0, 6.0, 25.0, 60.0])
    want = scipy.stats.chi2.sf(((cells_o - cells_e) ** 2 / cells_e).sum(), 3)
    np.testing.assert_allclose(chi2_pvalue(observed, expected), want, rtol=1e-12)
    # The pool keeps growing until it reaches five: 1 + 4.5 (not 1 alone).
    expected = np.array([1.0, 4.5, 10.0, 10.0])
    observed = np.array([2.0, 3.0, 12.0, 8.5])
    want = scipy.stats.chisquare([5.0, 12.0, 8.5], [5.5, 10.0, 10.0]).pvalue
    np.testing.assert_allclose(chi2_pvalue(observed, expected), want, rtol=1e-12)


def test_samples_where_the_pdf_is_zero_fail() -> None:
    with pytest.raises(AssertionError, match="1 samples in bins of zero probability"):
        chi2_pvalue(np.array([10.0, 9.0, 1.0]), np.array([10.0, 10.0, 0.0]))


def test_correct_pdfs_are_rejected_at_the_stated_rate() -> None:
    # Multinomial counts drawn from the expected ones: the p-value is then uniform
    # (to the chi-square approximation), so a level-a test rejects a fraction a.
    # Thirty-two bins over two decades of probability, three of them sparse (0.5
    # expected) so that pooling is exercised.
    rng = np.random.default_rng(1)
    p = np.geomspace(1.0, 200.0, 32)
    p /= p.sum()
    p[:3] = 0.5 / CALIBRATION_SAMPLES
    p /= p.sum()
    counts = rng.multinomial(CALIBRATION_SAMPLES, p, size=CALIBRATION_HISTOGRAMS)
    pvalues = chi2_pvalue(counts, CALIBRATION_SAMPLES * p)
    assert pvalues.shape == (CALIBRATION_HISTOGRAMS,)
    for level in (CHI2_SIGNIFICANCE, 1e-2, 0.05, 0.5):
        rate = float((pvalues <= level).mean())
        std = math.sqrt(level * (1.0 - level) / CALIBRATION_HISTOGRAMS)
        assert abs(rate - level) <= MONTE_CARLO_SIGMAS * std, (level, rate)


def test_accepts_the_right_pdf_and_rejects_wrong_ones() -> None:
    d = cosine_hemisphere_samples(2, CHI2_NUM_SAMPLES)
    edges = theta_edges_ggx(1.0, 16)  # equal-mass bins of the cosine pdf
    assert_sphere_sampler_chi2(d, cosine_pdf, edges)

    # Wrong pdfs, each normalised: a lobe 10 % too sharp in theta (cos^1.1; measured
    # p = 2e-34 at this seed, 5 % gives 9e-5), and one tilted by 5 % in phi
    # (measured p = 5e-11; 3 % gives 1e-3). Both sit far below the significance.
    def sharper(w: np.ndarray) -> np.ndarray:
        return 2.1 / (2.0 * math.pi) * np.maximum(w[..., 2], 0.0) ** 1.1

    def tilted(w: np.ndarray) -> np.ndarray:
        cos_phi = w[..., 0] / np.maximum(np.hypot(w[..., 0], w[..., 1]), 1e-300)
        return cosine_pdf(w) * (1.0 + 0.05 * cos_phi)

    for wrong in (sharper, tilted):
        # The perturbed pdfs integrate to one: float64 quadrature, measured error
        # 3.6e-7 for cos^1.1 (its sin(theta) cos^0.1 is not polynomial near the
        # horizon), 0 for the tilt.
        total = sphere_bin_probabilities(wrong, edges).sum()
        assert abs(total - 1.0) < 1e-6, total
        with pytest.raises(AssertionError, match="chi-square rejects the pdf"):
            assert_sphere_sampler_chi2(d, wrong, edges)


def test_samples_outside_the_binned_range_fail() -> None:
    d = cosine_hemisphere_samples(3, 1_000)
    d[0, 2] = -d[0, 2]  # one sample below the horizon, outside [0, pi / 2]
    with pytest.raises(AssertionError, match="1 samples outside the binned range"):
        assert_sphere_sampler_chi2(d, cosine_pdf, theta_edges_ggx(1.0, 4))


def test_bins_partition_the_sphere() -> None:
    # Equal-solid-angle bins over the sphere: each bin of a uniform pdf has the same
    # mass, 1 / (bins), to float64 quadrature accuracy (smooth integrand: ~1e-15).
    edges = theta_edges_equal_solid_angle(8, theta_max=math.pi)
    probabilities = sphere_bin_probabilities(
        lambda w: np.full(w.shape[:-1], 1.0 / (4.0 * math.pi)), edges
    )
    np.testing.assert_allclose(probabilities, 1.0 / probabilities.size, rtol=1e-12)
    theta, phi = theta_phi(np.array([[0.0, -2.0, 0.0], [0.0, 0.0, -1.0]]))
    np.testing.assert_allclose(theta, [math.pi / 2, math.pi], rtol=1e-15)
    np.testing.assert_allclose(phi, [1.5 * math.pi, 0.0], rtol=1e-15)
    assert PHI_EDGES[0] == 0.0 and PHI_EDGES[-1] == 2.0 * math.pi


def test_assert_chi2_reports_the_pvalue() -> None:
    with pytest.raises(AssertionError, match=r"p = "):
        assert_chi2(np.array([100.0, 0.0]), np.array([50.0, 50.0]))
