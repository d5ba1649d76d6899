"""Tests of jaxpbr.sampling: sequences, samplers, pdfs and frames (STYLE.md section 7).

The samplers are checked the way Mitsuba checks its own, with the suite's one
chi-square test (``tests/_chi_square.py``): directions are binned on a (theta, phi)
grid, the expected count of every bin is the float64 Gauss-Legendre integral of the
sampler's stated pdf over the bin, bins with an expected count below five are
pooled, and Pearson's chi-square statistic must not reject the pdf at significance
1e-3. All keys are fixed, so every run draws the same samples.

Most calls go through ``J``, which runs the jaxpbr function under ``jax.jit``: eager
dispatch compiles every primitive again for each new shape (~1 s per call on the
2-core CI machine), one jitted call compiles once (~0.1 s). ``test_jit_equals_eager``
checks that the two agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from decimal import Decimal, getcontext
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from _chi_square import (
    CHI2_NUM_SAMPLES,
    CHI2_THETA_BINS,
    assert_sphere_sampler_chi2,
    sphere_bin_probabilities,
    theta_edges_equal_solid_angle,
    theta_edges_ggx,
)
from _tolerances import atol, rtol
from jax.test_util import check_grads

from jaxpbr import brdf, sampling
from jaxpbr.sampling import _sequences

# --------------------------------------------------------------------------------
# Named constants
# --------------------------------------------------------------------------------

# The pdf of reflected directions also jumps (to zero where the half vector crosses
# the horizon, a curve across the l bins); eight nodes then err by up to ~5e-3 of
# the total, which the chi-square test does see at grazing incidence (p = 4e-19),
# sixteen by ~3e-4 (p = 0.27): a quadrature artefact, not a sampler error.
QUAD_ORDER_REFLECTED = 16
# Nodes of the integrate-to-one checks.
QUAD_ORDER_FINE = 24
# Tolerance of those checks on the sphere, hemisphere and NDF pdfs: smooth in each
# bin, so float64 Gauss-Legendre is accurate to ~1e-12.
QUAD_SMOOTH_ATOL = 1e-9
# The VNDF's kink along v.h = 0 limits the product rule to ~1e-6 (measured: worst
# 3e-7 over VNDF_CASES).
QUAD_KINKED_ATOL = 2e-6
# The reflected pdf's jump (see QUAD_ORDER_REFLECTED) limits it to ~1e-4 (measured
# 2.6e-5 for the case tested).
QUAD_JUMP_ATOL = 1e-4

# The VNDF guarantees v.h >= 0 and |h| = 1 in real arithmetic; in float32 both are
# the rounded results of a few operations on rounded unit vectors, wrong by a few
# ulp of 1.
FLOAT32_UNIT_ATOL = 8 * float(np.finfo(np.float32).eps)

# Points of the discrepancy tests: a power of two, so that Hammersley and Sobol'
# are complete (0, m, 2)-nets.
DISCREPANCY_NUM_POINTS = 256
DISCREPANCY_RANDOM_SETS = 16
# Each low-discrepancy set must beat every random set, and the median random set by
# this factor. Measured at N = 256: Hammersley 0.016, Sobol' 0.015, R2 0.026 (a
# Kronecker lattice, not a net), random sets 0.049-0.10 (median 0.074).
DISCREPANCY_FACTOR = 2.0

# --------------------------------------------------------------------------------
# Jitted access to the module under test
# --------------------------------------------------------------------------------

_STATIC_ARGNAMES: dict[str, tuple[str, ...]] = {
    "hammersley": ("num_samples", "dtype"),
    "sobol_2d": ("num_samples", "start", "dtype"),
    "r2_sequence": ("num_samples", "offset", "start", "dtype"),
    "uniform_2d": ("shape", "dtype"),
}


class _Jitted:
    """``J.f`` is ``jax.jit(jaxpbr.sampling.f)``, with its static options declared."""

    def __getattr__(self, name: str) -> Callable[..., Any]:
        fn = jax.jit(
            getattr(sampling, name), static_argnames=_STATIC_ARGNAMES.get(name, ())
        )
        setattr(self, name, fn)
        return fn


J = _Jitted()


# --------------------------------------------------------------------------------
# Samplers' pdfs and inputs for the chi-square tests (tests/_chi_square.py)
# --------------------------------------------------------------------------------


def float64_pdf(
    fn: Callable[[jax.Array], jax.Array],
) -> Callable[[np.ndarray], np.ndarray]:
    """A jaxpbr pdf of local directions, evaluated in float64 on NumPy input."""
    jitted = jax.jit(fn)

    def pdf(directions: np.ndarray) -> np.ndarray:
        with jax.enable_x64(True):
            return np.asarray(jitted(jnp.asarray(directions, jnp.float64)))

    return pdf


def uniform(seed: int, num: int = CHI2_NUM_SAMPLES) -> jax.Array:
    return J.uniform_2d(jax.random.key(seed), (num,))


def unit(x: list[float]) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    return a / np.linalg.norm(a)


def view(n_dot_v: float, phi: float = 0.0) -> np.ndarray:
    sin = math.sqrt(1.0 - n_dot_v**2)
    return np.array([sin * math.cos(phi), sin * math.sin(phi), n_dot_v])


def random_unit_vectors(seed: int, num: int, *, upper: bool) -> np.ndarray:
    x = np.random.default_rng(seed).normal(size=(num, 3))
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    if upper:
        x[:, 2] = np.abs(x[:, 2])
    return x


# --------------------------------------------------------------------------------
# Chi-square goodness of fit of every sampler
# --------------------------------------------------------------------------------


def test_chi2_uniform_sphere() -> None:
    samples = J.sample_uniform_sphere(uniform(1))
    edges = theta_edges_equal_solid_angle(CHI2_THETA_BINS, theta_max=math.pi)
    pdf = float64_pdf(lambda d: sampling.pdf_uniform_sphere(d[..., 2]))
    assert_sphere_sampler_chi2(samples, pdf, edges)


def test_chi2_uniform_hemisphere() -> None:
    samples = J.sample_uniform_hemisphere(uniform(2))
    assert bool((samples[..., 2] > 0).all())
    edges = theta_edges_equal_solid_angle(CHI2_THETA_BINS)
    pdf = float64_pdf(lambda d: sampling.pdf_uniform_hemisphere(d[..., 2]))
    assert_sphere_sampler_chi2(samples, pdf, edges)


def test_chi2_cosine_hemisphere() -> None:
    samples = J.sample_cosine_hemisphere(uniform(3))
    # alpha = 1 GGX bins are the equal-mass bins of the cosine pdf (sin^2 = k/K).
    pdf = float64_pdf(lambda d: sampling.pdf_cosine_hemisphere(d[..., 2]))
    assert_sphere_sampler_chi2(samples, pdf, theta_edges_ggx(1.0, CHI2_THETA_BINS))


@pytest.mark.parametrize("alpha", [0.1, 0.5, 1.0])
def test_chi2_ggx_ndf(alpha: float) -> None:
    samples = J.sample_ggx_ndf(uniform(4), alpha)
    pdf = float64_pdf(lambda d: sampling.pdf_ggx_ndf(d[..., 2], alpha))
    assert_sphere_sampler_chi2(samples, pdf, theta_edges_ggx(alpha, CHI2_THETA_BINS))


def test_chi2_ggx_ndf_anisotropic() -> None:
    alpha_x, alpha_y = 0.2, 0.6
    samples = J.sample_ggx_ndf_anisotropic(uniform(5), alpha_x, alpha_y)
    pdf = float64_pdf(lambda d: sampling.pdf_ggx_ndf_anisotropic(d, alpha_x, alpha_y))
    edges = theta_edges_ggx(math.sqrt(alpha_x * alpha_y), CHI2_THETA_BINS)
    assert_sphere_sampler_chi2(samples, pdf, edges)


# (alpha_x, alpha_y, n.v, phi_v): normal, oblique and grazing incidence, a wide and
# a narrow lobe, anisotropy with the view off the tangent axes, and a view below the
# horizon (the spherical-cap sampler is complete: it samples that case too).
VNDF_CASES = [
    pytest.param(0.5, 0.5, 1.0, 0.0, id="normal"),
    pytest.param(0.5, 0.5, 0.5, 0.0, id="60deg"),
    pytest.param(1.0, 1.0, 0.17, 1.0, id="80deg-alpha1"),
    pytest.param(0.5, 0.5, 0.05, 0.0, id="grazing"),
    pytest.param(0.1, 0.1, 0.05, 2.0, id="grazing-alpha0.1"),
    pytest.param(0.2, 0.6, 0.5, math.pi / 6, id="anisotropic"),
    pytest.param(0.5, 0.5, -0.3, 0.5, id="below-horizon"),
]


def vndf_pdf(
    v: np.ndarray, alpha_x: float, alpha_y: float
) -> Callable[[np.ndarray], np.ndarray]:
    return float64_pdf(
        lambda h: sampling.pdf_ggx_vndf(jnp.asarray(v), h, alpha_x, alpha_y)
    )


@pytest.mark.parametrize(("alpha_x", "alpha_y", "n_dot_v", "phi_v"), VNDF_CASES)
def test_chi2_ggx_vndf(
    alpha_x: float, alpha_y: float, n_dot_v: float, phi_v: float
) -> None:
    v = view(n_dot_v, phi_v)
    h = J.sample_ggx_vndf(uniform(6), jnp.asarray(v, jnp.float32), alpha_x, alpha_y)
    edges = theta_edges_ggx(math.sqrt(alpha_x * alpha_y), CHI2_THETA_BINS)
    assert_sphere_sampler_chi2(h, vndf_pdf(v, alpha_x, alpha_y), edges)


def reflected_pdf(
    v: np.ndarray, alpha_x: float, alpha_y: float
) -> Callable[[np.ndarray], np.ndarray]:
    """pdf of l = reflect(v, h), h ~ VNDF, written as a function of l."""

    def pdf_l(l: jax.Array) -> jax.Array:
        v_arr = jnp.broadcast_to(jnp.asarray(v), l.shape)
        h = l + v_arr
        h = h / jnp.linalg.norm(h, axis=-1, keepdims=True)
        v_dot_h = jnp.sum(v_arr * h, axis=-1)
        pdf_h = sampling.pdf_ggx_vndf(v_arr, h, alpha_x, alpha_y)
        return sampling.reflect_pdf(pdf_h, v_dot_h)

    return float64_pdf(pdf_l)


@pytest.mark.parametrize(
    ("alpha_x", "alpha_y", "n_dot_v", "phi_v"),
    [
        pytest.param(0.5, 0.5, 0.5, 0.0, id="isotropic"),
        pytest.param(0.3, 0.6, 0.7, 2.0, id="anisotropic"),
        pytest.param(0.5, 0.5, 0.05, 1.0, id="grazing"),
    ],
)
def test_chi2_reflected_direction(
    alpha_x: float, alpha_y: float, n_dot_v: float, phi_v: float
) -> None:
    # l = reflect(v, h) with h from the VNDF must follow reflect_pdf(pdf_h, v.h); l
    # covers the whole sphere (it may leave the upper hemisphere).
    v = view(n_dot_v, phi_v)
    v32 = jnp.asarray(v, jnp.float32)
    h = J.sample_ggx_vndf(uniform(7), v32, alpha_x, alpha_y)
    l = J.reflect(v32, h)
    edges = theta_edges_equal_solid_angle(CHI2_THETA_BINS, theta_max=math.pi)
    pdf = reflected_pdf(v, alpha_x, alpha_y)
    assert_sphere_sampler_chi2(l, pdf, edges, order=QUAD_ORDER_REFLECTED)


# --------------------------------------------------------------------------------
# pdfs integrate to one
# --------------------------------------------------------------------------------


def integral(pdf: Callable[[np.ndarray], np.ndarray], theta_edges: np.ndarray) -> float:
    return float(
        sphere_bin_probabilities(pdf, theta_edges, order=QUAD_ORDER_FINE).sum()
    )


@pytest.mark.parametrize(
    "pdf",
    [
        sampling.pdf_uniform_sphere,
        sampling.pdf_uniform_hemisphere,
        sampling.pdf_cosine_hemisphere,
    ],
    ids=lambda f: f.__name__,
)
def test_sphere_and_hemisphere_pdfs_integrate_to_one(
    pdf: Callable[[jax.Array], jax.Array],
) -> None:
    # Over the whole sphere: the hemisphere pdfs must vanish below the horizon.
    # Bins of equal solid angle put a bin edge on the horizon, where they jump.
    edges = theta_edges_equal_solid_angle(CHI2_THETA_BINS, theta_max=math.pi)
    total = integral(float64_pdf(lambda d: pdf(d[..., 2])), edges)
    assert abs(total - 1.0) < QUAD_SMOOTH_ATOL, total


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.5, 1.0])
def test_ggx_ndf_pdfs_integrate_to_one(alpha: float) -> None:
    edges = theta_edges_ggx(alpha, CHI2_THETA_BINS)
    total = integral(
        float64_pdf(lambda d: sampling.pdf_ggx_ndf(d[..., 2], alpha)), edges
    )
    assert abs(total - 1.0) < QUAD_SMOOTH_ATOL, total
    aniso = integral(
        float64_pdf(lambda d: sampling.pdf_ggx_ndf_anisotropic(d, alpha, 0.5 * alpha)),
        theta_edges_ggx(alpha / math.sqrt(2.0), CHI2_THETA_BINS),
    )
    assert abs(aniso - 1.0) < QUAD_SMOOTH_ATOL, aniso


@pytest.mark.parametrize(("alpha_x", "alpha_y", "n_dot_v", "phi_v"), VNDF_CASES)
def test_ggx_vndf_pdf_integrates_to_one(
    alpha_x: float, alpha_y: float, n_dot_v: float, phi_v: float
) -> None:
    v = view(n_dot_v, phi_v)
    edges = theta_edges_ggx(math.sqrt(alpha_x * alpha_y), CHI2_THETA_BINS)
    total = integral(vndf_pdf(v, alpha_x, alpha_y), edges)
    assert abs(total - 1.0) < QUAD_KINKED_ATOL, total


def test_reflected_pdf_integrates_to_one() -> None:
    # Every h with v.h > 0 reflects to exactly one l: the reflected pdf has mass 1.
    v = view(0.5, 0.3)
    edges = theta_edges_equal_solid_angle(2 * CHI2_THETA_BINS, theta_max=math.pi)
    total = integral(reflected_pdf(v, 0.5, 0.5), edges)
    assert abs(total - 1.0) < QUAD_JUMP_ATOL, total


# --------------------------------------------------------------------------------
# pdf values against independent formulas
# --------------------------------------------------------------------------------


def vndf_reference(v: np.ndarray, h: np.ndarray, ax: float, ay: float) -> np.ndarray:
    """The VNDF of Heitz 2018 with Heitz 2014's GGX Lambda (eq. 86), float64 NumPy.

    D_v(h) = G1(v) max(v.h, 0) D(h) / v_z, G1 = 1 / (1 + Lambda),
    Lambda = (-1 + sqrt(1 + (ax^2 vx^2 + ay^2 vy^2) / vz^2)) / 2.
    """
    tan2 = ((ax * v[:, 0]) ** 2 + (ay * v[:, 1]) ** 2) / v[:, 2] ** 2
    g1 = 1.0 / (1.0 + 0.5 * (-1.0 + np.sqrt(1.0 + tan2)))
    s = (h[:, 0] / ax) ** 2 + (h[:, 1] / ay) ** 2 + h[:, 2] ** 2
    d = 1.0 / (math.pi * ax * ay * s**2)
    return g1 * np.maximum(np.sum(v * h, axis=-1), 0.0) * d / v[:, 2]


def test_vndf_pdf_matches_heitz_formula(x64: None) -> None:
    v = random_unit_vectors(10, 64, upper=True)
    h = random_unit_vectors(11, 64, upper=True)
    for ax, ay in [(0.3, 0.3), (0.2, 0.7), (1.0, 0.05)]:
        got = J.pdf_ggx_vndf(v, h, ax, ay)
        np.testing.assert_allclose(got, vndf_reference(v, h, ax, ay), rtol=rtol(got))


def test_vndf_pdf_matches_brdf_terms(x64: None) -> None:
    # Isotropic: the closed form is brdf.g1_smith_ggx * (v.h)+ * brdf.ndf_ggx / n.v.
    v = random_unit_vectors(12, 64, upper=True)
    h = random_unit_vectors(13, 64, upper=True)
    alpha = 0.4
    v_dot_h = np.sum(v * h, axis=-1)
    want = (
        np.asarray(brdf.g1_smith_ggx(v[:, 2], alpha))
        * np.maximum(v_dot_h, 0.0)
        * np.asarray(brdf.ndf_ggx(h[:, 2], alpha))
        / v[:, 2]
    )
    got = J.pdf_ggx_vndf(v, h, alpha, alpha)
    np.testing.assert_allclose(got, want, rtol=rtol(got))


def test_ndf_pdfs_match_brdf_terms(x64: None) -> None:
    h = random_unit_vectors(14, 64, upper=False)
    alpha = 0.3
    want = np.asarray(brdf.ndf_ggx(h[:, 2], alpha)) * np.maximum(h[:, 2], 0.0)
    got = J.pdf_ggx_ndf(h[:, 2], alpha)
    np.testing.assert_allclose(got, want, rtol=rtol(got))
    # The sin^2 option is passed through to brdf.ndf_ggx.
    sin2 = h[:, 0] ** 2 + h[:, 1] ** 2
    got_sin2 = sampling.pdf_ggx_ndf(h[:, 2], alpha, sin2_theta_h=sin2)
    np.testing.assert_allclose(got_sin2, want, rtol=rtol(got))
    aniso = J.pdf_ggx_ndf_anisotropic(h, alpha, alpha)
    np.testing.assert_allclose(aniso, want, rtol=rtol(aniso), atol=atol(aniso))


def test_vndf_at_normal_incidence_is_the_ndf(x64: None) -> None:
    # G1(n) = 1 and v.h = n.h: the VNDF reduces to D(h) cos(theta_h), and the
    # spherical-cap warp to the NDF warp (same u, same h).
    u = np.asarray(uniform(15, 256), np.float64)
    n = np.array([0.0, 0.0, 1.0])
    h_vndf = J.sample_ggx_vndf(u, n, 0.3, 0.7)
    h_ndf = J.sample_ggx_ndf_anisotropic(u, 0.3, 0.7)
    np.testing.assert_allclose(h_vndf, h_ndf, rtol=rtol(h_ndf), atol=atol(h_ndf))
    np.testing.assert_allclose(
        J.pdf_ggx_vndf(n, h_ndf, 0.3, 0.7),
        J.pdf_ggx_ndf_anisotropic(h_ndf, 0.3, 0.7),
        rtol=rtol(h_ndf),
    )


def test_isotropic_ndf_sampler_is_the_anisotropic_one() -> None:
    u = uniform(16, 256)
    np.testing.assert_array_equal(
        J.sample_ggx_ndf(u, 0.4), J.sample_ggx_ndf_anisotropic(u, 0.4, 0.4)
    )


def test_simple_pdf_values() -> None:
    # Hand derivation: 1/(4 pi), 1/(2 pi), cos/pi, zero on and below the horizon;
    # reflect_pdf = pdf_h / (4 v.h), zero for v.h <= 0.
    c = jnp.array([-0.5, 0.0, 0.25, 1.0])
    quarter, half = 1 / (4 * math.pi), 1 / (2 * math.pi)
    np.testing.assert_allclose(J.pdf_uniform_sphere(c), [quarter] * 4, rtol=rtol(c))
    np.testing.assert_allclose(
        J.pdf_uniform_hemisphere(c), [0.0, 0.0, half, half], rtol=rtol(c)
    )
    np.testing.assert_allclose(
        J.pdf_cosine_hemisphere(c),
        [0.0, 0.0, 0.25 / math.pi, 1 / math.pi],
        rtol=rtol(c),
    )
    np.testing.assert_allclose(
        J.reflect_pdf(jnp.full(4, 2.0), c), [0.0, 0.0, 2.0, 0.5], rtol=rtol(c)
    )


# --------------------------------------------------------------------------------
# VNDF support, limits and reflection
# --------------------------------------------------------------------------------


@pytest.mark.parametrize("n_dot_v", [1.0, 0.5, 0.05, 1e-4, 0.0, -0.3])
@pytest.mark.parametrize(("alpha_x", "alpha_y"), [(0.05, 0.05), (0.5, 0.5), (1.0, 0.2)])
def test_vndf_samples_face_the_viewer(
    n_dot_v: float, alpha_x: float, alpha_y: float
) -> None:
    v = jnp.asarray(view(n_dot_v, 0.7), jnp.float32)
    h = J.sample_ggx_vndf(uniform(20, 20_000), v, alpha_x, alpha_y)
    assert bool(jnp.isfinite(h).all())
    np.testing.assert_allclose(jnp.linalg.norm(h, axis=-1), 1.0, atol=FLOAT32_UNIT_ATOL)
    assert float(jnp.min(h[..., 2])) >= 0.0
    assert float(jnp.min(h @ v)) >= -FLOAT32_UNIT_ATOL


def test_alpha_to_zero_samples_the_normal() -> None:
    u = uniform(21, 1000)
    n = np.broadcast_to(np.array([0.0, 0.0, 1.0], np.float32), (1000, 3))
    for v in (view(1.0), view(0.3, 1.0), view(0.0, 2.0)):
        h = J.sample_ggx_vndf(u, jnp.asarray(v, jnp.float32), 0.0, 0.0)
        np.testing.assert_allclose(h, n, atol=atol(h))
    np.testing.assert_allclose(J.sample_ggx_ndf(u, 0.0), n, atol=atol(u))
    # Continuity: for tiny alpha, tan(theta_h) <= alpha * 2^12 (float32 u0 is at
    # most 1 - 2^-24), so h stays within ~4e-3 rad of the normal for alpha = 1e-6.
    h = J.sample_ggx_vndf(u, jnp.asarray(view(0.3), jnp.float32), 1e-6, 1e-6)
    assert float(jnp.min(h[..., 2])) > 1.0 - 1e-4
    # Below the horizon a flat surface shows no normal: the zero vector (documented).
    h = J.sample_ggx_vndf(u, jnp.asarray(view(-0.3), jnp.float32), 0.0, 0.0)
    np.testing.assert_array_equal(h, np.zeros((1000, 3)))


def test_vndf_pdf_is_finite_at_grazing_and_below(x64: None) -> None:
    # At n.v = 0, G1(v) / n.v tends to 2 / |S v| = 2 / alpha: finite, not 0/0.
    h = unit([0.3, 0.1, 0.9])
    v = np.array([1.0, 0.0, 0.0])
    alpha = 0.5
    want = 2.0 * np.dot(v, h) * float(brdf.ndf_ggx(h[2], alpha)) / alpha
    got = J.pdf_ggx_vndf(v, h, alpha, alpha)
    np.testing.assert_allclose(got, want, rtol=rtol(got))
    # Across n.v = 0 the pdf is continuous (the conjugate form below the horizon
    # avoids the cancellation of v_z + sqrt(v_z^2 + a^2)).
    above = J.pdf_ggx_vndf(unit([1.0, 0.0, 1e-9]), h, alpha, alpha)
    below = J.pdf_ggx_vndf(unit([1.0, 0.0, -1e-9]), h, alpha, alpha)
    # The pdf changes by ~|d pdf / d v_z| 2e-9 ~ 1e-8 relative between the two.
    np.testing.assert_allclose(above, below, rtol=1e-7)


def test_reflect_properties() -> None:
    v = jnp.asarray(random_unit_vectors(22, 100, upper=True), jnp.float32)
    h = jnp.asarray(random_unit_vectors(23, 100, upper=True), jnp.float32)
    l = J.reflect(v, h)
    np.testing.assert_allclose(jnp.linalg.norm(l, axis=-1), 1.0, atol=FLOAT32_UNIT_ATOL)
    np.testing.assert_allclose(J.reflect(l, h), v, atol=FLOAT32_UNIT_ATOL)
    # h is the half vector of v and l where v.h > 0 (well away from 0, where
    # normalising v + l amplifies rounding).
    facing = np.sum(np.asarray(v) * np.asarray(h), axis=-1) > 0.1
    half = (v + l) / jnp.linalg.norm(v + l, axis=-1, keepdims=True)
    np.testing.assert_allclose(half[facing], h[facing], atol=10 * FLOAT32_UNIT_ATOL)
    # Mirroring about the normal flips the tangential components.
    flipped = np.asarray(v) * np.array([-1.0, -1.0, 1.0])
    n = jnp.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(J.reflect(v, n), flipped, atol=atol(v))


def test_cosine_sampler_boundary_lands_on_the_horizon() -> None:
    # The first Hammersley point (0, 0) maps to the horizon, where the pdf is 0
    # (documented); the direction is still a finite unit vector.
    d = J.sample_cosine_hemisphere(J.hammersley(4))
    np.testing.assert_allclose(jnp.linalg.norm(d, axis=-1), 1.0, atol=FLOAT32_UNIT_ATOL)
    assert float(d[0, 2]) == 0.0
    assert float(J.pdf_cosine_hemisphere(d[0, 2])) == 0.0
    assert bool((d[1:, 2] > 0).all())


# --------------------------------------------------------------------------------
# Low-discrepancy sequences
# --------------------------------------------------------------------------------


def test_hammersley_first_points() -> None:
    # By definition: (i / N, radical inverse of i in base 2), here N = 8.
    radical_inverse = [0.0, 0.5, 0.25, 0.75, 0.125, 0.625, 0.375, 0.875]
    want = [[i / 8, r] for i, r in enumerate(radical_inverse)]
    np.testing.assert_array_equal(J.hammersley(8), want)


def test_radical_inverse_matches_scipy_halton() -> None:
    # scipy.stats.qmc.Halton(d=1, scramble=False) is the base-2 van der Corput
    # sequence from index 0 (checked with scipy 1.17.1).
    num = 1024
    want = scipy.stats.qmc.Halton(d=1, scramble=False).random(num)[:, 0]
    np.testing.assert_array_equal(J.hammersley(num)[:, 1], want)


def test_sobol_matches_scipy() -> None:
    # scipy.stats.qmc.Sobol(d=2, scramble=False): Joe-Kuo direction numbers in Gray
    # code order (scipy 1.17.1), also after a fast-forward. The points are dyadic
    # rationals with at most 30 bits, exact in both float32 and float64.
    engine = scipy.stats.qmc.Sobol(d=2, scramble=False)
    np.testing.assert_array_equal(J.sobol_2d(1024), engine.random(1024))
    start = 2**20 + 3
    engine = scipy.stats.qmc.Sobol(d=2, scramble=False).fast_forward(start)
    with jax.enable_x64(True):
        got = J.sobol_2d(64, start=start, dtype=jnp.float64)
    np.testing.assert_array_equal(got, engine.random(64))


def plastic_number() -> Decimal:
    """Real root of g^3 = g + 1 to 80 digits (Newton's method)."""
    getcontext().prec = 80
    g = Decimal("1.3")
    for _ in range(100):  # Converges quadratically; 100 steps is generous.
        g = g - (g**3 - g - 1) / (3 * g * g - 1)
    return g


def r2_reference(n: int, offset: float = 0.5) -> tuple[float, float]:
    """x_n = frac(offset + n / g^k), k = 1, 2, in 80-digit decimal arithmetic."""
    g = plastic_number()
    return (
        float((Decimal(offset) + n / g) % 1),
        float((Decimal(offset) + n / g**2) % 1),
    )


def test_r2_constants_are_the_plastic_number() -> None:
    g = plastic_number()
    assert abs(g**3 - g - 1) < Decimal(10) ** -70
    for k, (w0, w1, w2) in enumerate(_sequences._R2_INCREMENTS, start=1):
        want = int((Decimal(2) ** 96 / g**k).to_integral_value())
        assert (w0 << 64) | (w1 << 32) | w2 == want


@pytest.mark.parametrize("start", [0, 2**24 - 3, 2**31 + 12345, 2**32 - 9])
def test_r2_matches_decimal_reference(start: int) -> None:
    # Every point is the exact value truncated to the dtype: within one unit of the
    # last place of 1 (2^-24 in float32, 2^-53 in float64, doubled for the rounding
    # of the float64 reference) of the 80-digit reference, at every index.
    want = np.array([r2_reference(start + 1 + i) for i in range(8)])
    got32 = J.r2_sequence(8, start=start)
    np.testing.assert_allclose(got32, want, rtol=0, atol=2.0**-24)
    with jax.enable_x64(True):
        got64 = J.r2_sequence(8, start=start, dtype=jnp.float64)
    assert got64.dtype == jnp.float64
    np.testing.assert_allclose(got64, want, rtol=0, atol=2.0**-52)


def test_r2_offset() -> None:
    a = np.asarray(J.r2_sequence(16, offset=0.0), np.float64)
    b = np.asarray(J.r2_sequence(16, offset=0.25), np.float64)
    # Each coordinate is truncated to 2^-24, so their difference is within 2^-23.
    np.testing.assert_allclose(np.mod(b - a, 1.0), 0.25, atol=2.0**-23)
    np.testing.assert_array_equal(J.r2_sequence(16, offset=1.5), J.r2_sequence(16))


def test_sequences_are_extensible() -> None:
    for fn in (J.sobol_2d, J.r2_sequence):
        whole = fn(64)
        parts = jnp.concatenate([fn(24), fn(40, start=24)])
        np.testing.assert_array_equal(whole, parts)


@pytest.mark.parametrize("name", ["hammersley", "sobol_2d", "r2_sequence"])
def test_sequences_lie_in_unit_square(name: str, float_dtype: type) -> None:
    points = getattr(J, name)(4096, dtype=float_dtype)
    assert points.shape == (4096, 2)
    assert points.dtype == float_dtype
    assert bool(((points >= 0) & (points < 1)).all())


def test_unit_float_conversion_stays_below_one() -> None:
    # The all-ones fraction 0.111...1 would round to 1.0 under round-to-nearest.
    ones = jnp.array([0xFFFFFFFF], jnp.uint32)
    assert float(_sequences._unit_float(ones, ones, np.dtype(np.float32))[0]) < 1.0
    with jax.enable_x64(True):
        value = _sequences._unit_float(ones, ones, np.dtype(np.float64))
        assert value.dtype == jnp.float64
        assert float(value[0]) == 1.0 - 2.0**-53


def test_mulhi_matches_python_integers() -> None:
    rng = np.random.default_rng(30)
    a = rng.integers(0, 2**32, size=1000, dtype=np.uint64)
    b = rng.integers(0, 2**32, size=1000, dtype=np.uint64)
    a[:2], b[:2] = 2**32 - 1, 2**32 - 1  # The largest product.
    got = _sequences._mulhi_u32(jnp.asarray(a, jnp.uint32), jnp.asarray(b, jnp.uint32))
    want = [(int(x) * int(y)) >> 32 for x, y in zip(a, b, strict=True)]
    np.testing.assert_array_equal(np.asarray(got, np.uint64), want)


def test_sequence_argument_checks() -> None:
    assert sampling.hammersley(0).shape == (0, 2)
    with pytest.raises(ValueError, match="below 2"):
        sampling.hammersley(-1)
    with pytest.raises(ValueError, match="below 2"):
        sampling.r2_sequence(10, start=2**32 - 10)
    with pytest.raises(ValueError, match="floating"):
        sampling.sobol_2d(4, dtype=jnp.int32)


def star_discrepancy(points: jax.Array | np.ndarray) -> float:
    """Exact star discrepancy of a 2D point set (boxes anchored at the origin).

    The supremum over boxes [0, a) x [0, b) is attained with a and b among the point
    coordinates and 1, counting the points with <= (closed box: count above volume)
    or < (open box: volume above count) (Niederreiter, "Random Number Generation
    and Quasi-Monte Carlo Methods", SIAM 1992, section 2.1).
    """
    p = np.asarray(points, np.float64)
    a = np.append(np.unique(p[:, 0]), 1.0)
    b = np.append(np.unique(p[:, 1]), 1.0)
    closed = (p[None, :, 0] <= a[:, None]).astype(np.int64) @ (
        p[None, :, 1] <= b[:, None]
    ).T.astype(np.int64)
    open_ = (p[None, :, 0] < a[:, None]).astype(np.int64) @ (
        p[None, :, 1] < b[:, None]
    ).T.astype(np.int64)
    volume = a[:, None] * b[None, :]
    num = len(p)
    return float(max((closed / num - volume).max(), (volume - open_ / num).max()))


def test_star_discrepancy_estimator() -> None:
    # Hand derivation for one point at (0.5, 0.5): the closed box [0, 0.5]^2 holds
    # it with volume 1/4, so D* = 3/4.
    assert star_discrepancy(np.array([[0.5, 0.5]])) == pytest.approx(0.75)
    # Brute force over a grid of open and closed boxes for a 2 x 2 grid of points.
    grid = np.array([[0.25, 0.25], [0.25, 0.75], [0.75, 0.25], [0.75, 0.75]])
    t = np.linspace(0.0, 1.0, 201)
    brute = max(
        max(
            abs(np.sum((grid[:, 0] < x) & (grid[:, 1] < y)) / 4 - x * y),
            abs(np.sum((grid[:, 0] <= x) & (grid[:, 1] <= y)) / 4 - x * y),
        )
        for x in t
        for y in t
    )
    # The same float64 maximum found two ways: pytest.approx's rel 1e-6 is generous.
    assert star_discrepancy(grid) == pytest.approx(brute)


def test_star_discrepancy_beats_random() -> None:
    num = DISCREPANCY_NUM_POINTS
    keys = jax.random.split(jax.random.key(40), DISCREPANCY_RANDOM_SETS)
    random = [star_discrepancy(J.uniform_2d(key, (num,))) for key in keys]
    sets = {
        "hammersley": J.hammersley(num),
        "sobol": J.sobol_2d(num),
        "r2": J.r2_sequence(num),
        "rotated hammersley": J.cranley_patterson(
            jax.random.key(50), J.hammersley(num)
        ),
    }
    for name, points in sets.items():
        d = star_discrepancy(points)
        assert d < min(random), (name, d, min(random))
        assert d * DISCREPANCY_FACTOR < np.median(random), (name, d, random)


def test_cranley_patterson_is_a_torus_shift(float_dtype: type) -> None:
    points = J.hammersley(64, dtype=float_dtype)
    key = jax.random.key(60)
    shifted = J.cranley_patterson(key, points)
    assert shifted.dtype == float_dtype
    assert bool(((shifted >= 0) & (shifted < 1)).all())
    # Every point moves by the same vector modulo 1 (up to rounding of the sum);
    # compare on the circle, where 0.999... and 0 are neighbours.
    delta = np.asarray(shifted, np.float64) - np.asarray(points, np.float64)
    spread = np.mod(delta - delta[0] + 0.5, 1.0) - 0.5
    np.testing.assert_allclose(spread, 0.0, atol=4 * atol(points))
    np.testing.assert_array_equal(shifted, J.cranley_patterson(key, points))
    other = J.cranley_patterson(jax.random.key(61), points)
    assert not np.allclose(shifted, other)


def test_uniform_2d(float_dtype: type) -> None:
    u = J.uniform_2d(jax.random.key(70), (3, 4), dtype=float_dtype)
    assert u.shape == (3, 4, 2)
    assert u.dtype == float_dtype
    assert bool(((u >= 0) & (u < 1)).all())
    # An int shape is one batch axis.
    shape = jax.eval_shape(lambda k: sampling.uniform_2d(k, 5), jax.random.key(70))
    assert shape.shape == (5, 2)


# --------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------


def frame_normals() -> np.ndarray:
    special = np.array(
        [
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
            [1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
            unit([1e-4, 0.0, -1.0]),
            unit([0.0, 1e-4, 1.0]),
            unit([1.0, 1.0, -1e-6]),
        ]
    )
    return np.concatenate([special, random_unit_vectors(80, 200, upper=False)])


def test_orthonormal_basis_is_right_handed_orthonormal(float_dtype: type) -> None:
    n = jnp.asarray(frame_normals(), float_dtype)
    t, b = J.orthonormal_basis(n)
    assert t.dtype == b.dtype == float_dtype
    # A frame from a division and square roots, then products: 10x the closed form.
    tol = 10 * atol(t)
    for x, y, want in [(t, t, 1), (b, b, 1), (t, b, 0), (t, n, 0), (b, n, 0)]:
        np.testing.assert_allclose(jnp.sum(x * y, axis=-1), want, atol=tol)
    np.testing.assert_allclose(jnp.cross(t, b), n, atol=tol)


def test_local_world_round_trip() -> None:
    n = jnp.asarray(frame_normals(), jnp.float32)
    x = jnp.asarray(random_unit_vectors(81, len(n), upper=False), jnp.float32)
    local = J.world_to_local(x, n)
    np.testing.assert_allclose(local[..., 2], jnp.sum(x * n, axis=-1), atol=atol(x))
    # world -> local -> world: two frame products, ten times the closed form.
    np.testing.assert_allclose(J.local_to_world(local, n), x, atol=10 * atol(x))
    z = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0]), n.shape)
    np.testing.assert_allclose(J.local_to_world(z, n), n, atol=atol(x))


def test_world_sampling_through_the_frame_keeps_the_cosine() -> None:
    # A local cosine sample mapped to the world has n.l equal to its local z.
    n = jnp.asarray(unit([0.3, -0.5, -0.8]), jnp.float32)
    local = J.sample_cosine_hemisphere(uniform(82, 512))
    world = J.local_to_world(local, n)
    np.testing.assert_allclose(world @ n, local[..., 2], atol=10 * atol(local))


# --------------------------------------------------------------------------------
# Transformations: jit, vmap, batch shapes, dtypes
# --------------------------------------------------------------------------------


def draw(kind: str, batch: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """An argument of one kind, in the function's domain, with a batch shape."""
    if kind == "u":
        return rng.uniform(size=(*batch, 2))
    if kind in ("dir", "up"):
        x = rng.normal(size=(*batch, 3))
        if kind == "up":  # Well above the horizon.
            x[..., 2] = np.abs(x[..., 2]) + 0.5
        return x / np.linalg.norm(x, axis=-1, keepdims=True)
    if kind == "alpha":
        return rng.uniform(0.05, 1.0, size=batch)
    if kind == "cos":
        return rng.uniform(-0.2, 1.0, size=batch)
    raise AssertionError(kind)


# Public array functions and the kinds of their arguments.
FUNCTIONS: dict[str, tuple[str, ...]] = {
    "sample_uniform_sphere": ("u",),
    "sample_uniform_hemisphere": ("u",),
    "sample_cosine_hemisphere": ("u",),
    "sample_ggx_ndf": ("u", "alpha"),
    "sample_ggx_ndf_anisotropic": ("u", "alpha", "alpha"),
    "sample_ggx_vndf": ("u", "up", "alpha", "alpha"),
    "pdf_uniform_sphere": ("cos",),
    "pdf_uniform_hemisphere": ("cos",),
    "pdf_cosine_hemisphere": ("cos",),
    "pdf_ggx_ndf": ("cos", "alpha"),
    "pdf_ggx_ndf_anisotropic": ("up", "alpha", "alpha"),
    "pdf_ggx_vndf": ("up", "up", "alpha", "alpha"),
    "reflect": ("dir", "up"),
    "reflect_pdf": ("alpha", "cos"),
    "orthonormal_basis": ("dir",),
    "world_to_local": ("dir", "dir"),
    "local_to_world": ("dir", "dir"),
}


def make_args(name: str, batch: tuple[int, ...], dtype: type) -> list[jax.Array]:
    rng = np.random.default_rng(sorted(FUNCTIONS).index(name))
    return [jnp.asarray(draw(kind, batch, rng), dtype) for kind in FUNCTIONS[name]]


def leaves(x: object) -> list[jax.Array]:
    return jax.tree_util.tree_leaves(x)


def test_every_public_array_function_is_covered() -> None:
    sequences = {"hammersley", "sobol_2d", "r2_sequence", "cranley_patterson"}
    # Whole-material sampling and the inverse warps have their own tests
    # (tests/test_sampling_material.py, tests/test_sampling_inverse.py).
    material = {
        "MIN_LOBE_PROBABILITY",
        "pdf_material",
        "sample_material",
        "specular_probability",
    }
    inverses = {name for name in sampling.__all__ if name.startswith("invert_")}
    assert set(sampling.__all__) == (
        set(FUNCTIONS) | sequences | {"uniform_2d"} | material | inverses
    )


# Shapes and dtypes are decided while tracing, so jax.eval_shape checks them (and
# runs the jaxtyping checks) without compiling; values are checked at one batch
# shape by test_jit_equals_eager.


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_batch_shapes_and_dtypes(name: str, float_dtype: type) -> None:
    fn = getattr(sampling, name)
    for batch in ((), (1,), (3, 1, 2)):
        out = jax.eval_shape(fn, *make_args(name, batch, float_dtype))
        for leaf in leaves(out):
            assert leaf.dtype == float_dtype
            # pdfs are scalars per batch element, the rest 3-vectors.
            assert leaf.shape == batch + (() if "pdf" in name else (3,))


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_python_float_options_keep_float32(name: str, x64: None) -> None:
    # Python-float roughness is weakly typed and must not promote float32 inputs,
    # even with x64 on.
    args: list[object] = list(make_args(name, (4,), jnp.float32))
    for i, kind in enumerate(FUNCTIONS[name]):
        if kind == "alpha" and i > 0:
            args[i] = 0.3
    for leaf in leaves(jax.eval_shape(getattr(sampling, name), *args)):
        assert leaf.dtype == jnp.float32


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_jit_equals_eager(name: str) -> None:
    args = make_args(name, (3, 1, 2), jnp.float32)
    eager = getattr(sampling, name)(*args)
    for got, want in zip(leaves(getattr(J, name)(*args)), leaves(eager), strict=True):
        assert bool(jnp.isfinite(want).all())
        np.testing.assert_allclose(got, want, rtol=rtol(want), atol=atol(want))


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_vmap_equals_broadcasting(name: str) -> None:
    fn = getattr(sampling, name)
    args = make_args(name, (5,), jnp.float32)
    mapped = jax.jit(jax.vmap(fn))(*args)
    for got, want in zip(leaves(mapped), leaves(getattr(J, name)(*args)), strict=True):
        np.testing.assert_allclose(got, want, rtol=rtol(want), atol=atol(want))


def test_one_view_broadcasts_against_many_samples() -> None:
    # One view direction (3,) against u of shape (16, 2): broadcast explicitly, not
    # by rank promotion (which the suite makes an error).
    u = uniform(90, 16)
    v = jnp.asarray(view(0.6, 0.2), jnp.float32)
    h = J.sample_ggx_vndf(u, v, 0.3, 0.3)
    assert h.shape == (16, 3)
    assert J.pdf_ggx_vndf(v, h, 0.3, 0.3).shape == (16,)
    assert J.reflect(v, h).shape == (16, 3)
    v_batch = jnp.broadcast_to(v, (16, 3))
    np.testing.assert_array_equal(h, J.sample_ggx_vndf(u, v_batch, 0.3, 0.3))


@pytest.mark.strict_promotion
def test_strict_dtype_promotion() -> None:
    # Promotion errors are raised while tracing: eval_shape is enough.
    for name in FUNCTIONS:
        jax.eval_shape(getattr(sampling, name), *make_args(name, (2,), jnp.float32))
    points = jax.eval_shape(lambda: sampling.hammersley(8))
    jax.eval_shape(sampling.cranley_patterson, jax.random.key(0), points)
    jax.eval_shape(lambda: sampling.sobol_2d(8, start=3))
    jax.eval_shape(lambda: sampling.r2_sequence(8, offset=0.1, start=3))


def test_jit_does_not_recompile() -> None:
    fn = jax.jit(sampling.sample_ggx_vndf)
    args = make_args("sample_ggx_vndf", (7,), jnp.float32)
    fn(*args)
    with jax.log_compiles(False):
        before = fn._cache_size()
        fn(*make_args("sample_ggx_vndf", (7,), jnp.float32))
        fn(args[0], args[1], 0.2, 0.9)  # New Python-float values, same weak type.
        fn(args[0], args[1], 0.4, 0.1)
    assert fn._cache_size() == before + 1


# --------------------------------------------------------------------------------
# Gradients
# --------------------------------------------------------------------------------


def test_gradients_match_finite_differences(x64: None) -> None:
    # Interior points, away from the concentric map's kinks on the diagonals
    # |2 u0 - 1| = |2 u1 - 1| and from the horizon. The uniform samplers, reflect
    # and the frame are covered by test_*_gradients_finite_at_edges.
    u = jnp.array([0.3, 0.8])
    v = jnp.asarray(unit([0.3, -0.2, 0.8]))
    h = jnp.asarray(unit([0.1, 0.2, 0.9]))
    kw: dict[str, Any] = dict(order=1, modes=("fwd", "rev"))
    check_grads(sampling.sample_ggx_vndf, (u, v, 0.4, 0.7), **kw)
    check_grads(sampling.sample_ggx_ndf_anisotropic, (u, 0.4, 0.7), **kw)
    check_grads(sampling.sample_cosine_hemisphere, (u,), **kw)
    check_grads(sampling.pdf_ggx_vndf, (v, h, 0.4, 0.7), **kw)
    check_grads(sampling.pdf_ggx_ndf, (h[2], 0.4), **kw)
    check_grads(sampling.reflect_pdf, (2.0, 0.4), **kw)


def grads_finite(fn: Callable[..., jax.Array], *args: jax.Array) -> bool:
    """Gradients of sum(fn) with respect to every argument are all finite.

    The functions are elementwise over the batch, so one call with a batch of edge
    cases checks each case's own gradient.
    """
    argnums = tuple(range(len(args)))
    grads = jax.jit(jax.grad(lambda *a: jnp.sum(fn(*a)), argnums=argnums))(*args)
    return all(bool(jnp.isfinite(g).all()) for g in grads)


def product(*axes: list[Any]) -> list[jax.Array]:
    """Every combination of the given values, one batch axis, one array per axis."""
    grids = np.meshgrid(*[np.arange(len(axis)) for axis in axes], indexing="ij")
    return [
        jnp.asarray(np.asarray(axis, np.float32)[grid.ravel()])
        for axis, grid in zip(axes, grids, strict=True)
    ]


# u on the corner, edges and centre of the square (the poles, the horizon and the
# disk's centre); the normal, grazing, below-horizon and straight-below views.
EDGE_U = [[0.0, 0.0], [0.5, 0.5], [0.0, 0.3], [1.0 - 2.0**-24, 0.2]]
EDGE_V = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.6, 0.0, -0.8], [0.0, 0.0, -1.0]]
EDGE_H = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [-0.6, 0.0, 0.8]]


def test_sampler_gradients_finite_at_edges() -> None:
    u = jnp.asarray(EDGE_U, jnp.float32)
    for fn in (
        sampling.sample_uniform_sphere,
        sampling.sample_uniform_hemisphere,
        sampling.sample_cosine_hemisphere,
    ):
        assert grads_finite(fn, u), fn
    u, alpha = product(EDGE_U, [0.0, 0.5])
    assert grads_finite(sampling.sample_ggx_ndf, u, alpha)
    u, v, alpha = product(EDGE_U, EDGE_V, [0.0, 0.5])
    assert grads_finite(sampling.sample_ggx_vndf, u, v, alpha, alpha)


def test_pdf_gradients_finite_at_edges() -> None:
    v, h = product(EDGE_V, EDGE_H)
    alpha = jnp.full(v.shape[:1], 0.5)
    assert grads_finite(sampling.pdf_ggx_vndf, v, h, alpha, alpha)
    c = jnp.array([-0.5, 0.0, 1.0])
    alpha = jnp.full_like(c, 0.5)
    assert grads_finite(sampling.pdf_cosine_hemisphere, c)
    assert grads_finite(sampling.pdf_uniform_hemisphere, c)
    assert grads_finite(sampling.pdf_ggx_ndf, c, alpha)
    assert grads_finite(sampling.reflect_pdf, jnp.ones_like(c), c)
    n = jnp.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    assert grads_finite(lambda n: sampling.orthonormal_basis(n)[1], n)
