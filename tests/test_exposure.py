"""Tests of jaxpbr.exposure: physical camera exposure and automatic exposure."""

from __future__ import annotations

import inspect
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _tolerances import atol, rtol
from jax.test_util import check_grads

from jaxpbr import color, exposure

# --------------------------------------------------------------------------------------
# EV100


def test_ev100_reference_values() -> None:
    # Hand computation of EV100 = log2(N^2 / t * 100 / S) (Lagarde and de Rousiers
    # 2014, section 5.1): f/1.4, 1/60 s, ISO 100 gives log2(1.96 * 60) = 6.8777;
    # f/16, 1/125 s, ISO 100 is the "sunny 16" daylight exposure log2(256 * 125)
    # = 14.966; the same f/16 and 1/125 s at ISO 400 is two stops less.
    assert float(exposure.ev100(1.4, 1.0 / 60.0, 100.0)) == pytest.approx(
        math.log2(1.96 * 60.0), rel=1e-6
    )
    assert float(exposure.ev100(1.4, 1.0 / 60.0, 100.0)) == pytest.approx(
        6.87774, abs=1e-5
    )
    # float32 log2 of exact products: a few ulp; rel 1e-6 is 8 (log2 values ~15).
    assert float(exposure.ev100(16.0, 1.0 / 125.0, 100.0)) == pytest.approx(
        math.log2(256.0 * 125.0), rel=1e-6
    )
    assert float(exposure.ev100(16.0, 1.0 / 125.0, 400.0)) == pytest.approx(
        math.log2(256.0 * 125.0) - 2.0, rel=1e-6
    )
    # f/1, 1 s, ISO 100 is EV 0 by definition.
    assert float(exposure.ev100(1.0, 1.0, 100.0)) == 0.0


def test_ev100_stops() -> None:
    # One stop per doubling of the shutter time (-1), of the ISO (-1), and per
    # factor sqrt(2) of the f-number (+1).
    base = float(exposure.ev100(2.8, 1.0 / 100.0, 200.0))
    assert float(exposure.ev100(2.8, 2.0 / 100.0, 200.0)) == pytest.approx(base - 1)
    assert float(exposure.ev100(2.8, 1.0 / 100.0, 400.0)) == pytest.approx(base - 1)
    assert float(exposure.ev100(2.8 * math.sqrt(2.0), 0.01, 200.0)) == pytest.approx(
        base + 1
    )


def test_ev100_integer_iso_and_broadcasting(float_dtype: type) -> None:
    n = jnp.asarray([1.4, 2.0, 8.0], float_dtype)
    got = exposure.ev100(n, jnp.asarray(1.0 / 60.0, float_dtype), 100)
    assert got.dtype == float_dtype and got.shape == (3,)
    want = np.log2(np.asarray([1.4, 2.0, 8.0]) ** 2 * 60.0)
    np.testing.assert_allclose(got, want, rtol=rtol(got), atol=atol(got))


@pytest.mark.parametrize(
    ("name", "args"),
    [
        ("aperture", (0.0, 0.01, 100.0)),
        ("shutter_time", (2.0, -0.01, 100.0)),
        ("iso", (2.0, 0.01, jnp.asarray([100.0, 0.0]))),
    ],
)
def test_ev100_validates_concrete_inputs(name: str, args: tuple[object, ...]) -> None:
    with pytest.raises(ValueError, match=f"{name} must be > 0"):
        exposure.ev100(*args)


def test_ev100_traced_invalid_is_nan_with_zero_gradient() -> None:
    value, grad = jax.jit(jax.value_and_grad(lambda t: exposure.ev100(2.0, t, 100.0)))(
        0.0
    )
    assert math.isnan(float(value))
    assert float(grad) == 0.0


def test_ev100_gradients() -> None:
    with jax.enable_x64(True):
        ev100 = jax.jit(exposure.ev100)  # check_grads calls it dozens of times.
        check_grads(ev100, (2.0, 0.25, 150.0), order=2, modes=("fwd", "rev"))


# --------------------------------------------------------------------------------------
# Exposure


def test_exposure_from_ev100_reference_values() -> None:
    # Hand computation of 1 / (1.2 * 2^EV100), 1.2 = 78 / (100 * 0.65) (saturation-
    # based sensitivity, q = 0.65; Lagarde and de Rousiers 2014, section 5.1).
    assert exposure.SATURATION_EXPOSURE_SCALE == pytest.approx(1.2, rel=1e-15)
    assert float(exposure.exposure_from_ev100(0.0)) == pytest.approx(1.0 / 1.2)
    ev = math.log2(1.96 * 60.0)
    assert float(exposure.exposure_from_ev100(ev)) == pytest.approx(
        1.0 / (1.2 * 1.96 * 60.0), rel=1e-6
    )
    # A scene at the saturation luminance L_max = 78 / (q S) N^2 / t maps to 1.
    n, t, s = 2.8, 1.0 / 50.0, 400.0
    l_max = 78.0 / (0.65 * s) * n * n / t
    h = exposure.exposure_from_ev100(exposure.ev100(n, t, s))
    assert float(h) * l_max == pytest.approx(1.0, rel=1e-5)


def test_exposure_monotonic_and_compensation(float_dtype: type) -> None:
    ev = jnp.linspace(-6.0, 18.0, 97, dtype=float_dtype)
    h = exposure.exposure_from_ev100(ev)
    assert h.dtype == float_dtype
    assert bool(jnp.all(jnp.diff(h) < 0))  # Brighter scenes need less exposure.
    assert bool(jnp.all(h > 0))
    # +1 stop of compensation doubles the exposure, in both spellings.
    up = exposure.exposure_from_ev100(ev, compensation_stops=1.0)
    np.testing.assert_allclose(up, 2.0 * h, rtol=rtol(h), atol=0)
    k = exposure.exposure_compensation(jnp.asarray(1.0, float_dtype))
    assert k.dtype == float_dtype and float(k) == 2.0
    np.testing.assert_allclose(up, h * k, rtol=rtol(h), atol=0)


def test_exposure_compensation_values_and_gradient() -> None:
    # 2^stops (hand computation); d/ds 2^s = 2^s ln 2.
    stops = jnp.asarray([-2.0, -1.0, 0.0, 0.5, 3.0])
    got = exposure.exposure_compensation(stops)
    np.testing.assert_allclose(got, [0.25, 0.5, 1.0, math.sqrt(2.0), 8.0], rtol=1e-6)
    g = jax.grad(lambda s: exposure.exposure_compensation(s))(1.0)
    assert float(g) == pytest.approx(2.0 * math.log(2.0), rel=1e-6)
    g = jax.grad(lambda e: exposure.exposure_from_ev100(e))(0.0)
    assert float(g) == pytest.approx(-math.log(2.0) / 1.2, rel=1e-6)


# --------------------------------------------------------------------------------------
# Auto exposure


def _grey(value: float, shape: tuple[int, ...], dtype: type = jnp.float32) -> jax.Array:
    return jnp.full((*shape, 3), value, dtype)


@pytest.mark.parametrize("level", [0.01, 0.18, 1.0, 40.0])
def test_auto_exposure_constant_image(level: float, float_dtype: type) -> None:
    # Grey (L, L, L) has luminance L (the Rec.709 weights sum to 1); the log-average
    # of a constant image is L + delta (Reinhard et al. 2002, eq. 1), so the exposure
    # is key / (L + delta), and key / L as delta -> 0.
    image = _grey(level, (5, 4), float_dtype)
    got = exposure.auto_exposure(image, key_value=0.18)
    assert got.dtype == float_dtype and got.shape == ()
    want = 0.18 / (level + exposure.LOG_AVERAGE_DELTA)
    # Five float ops plus a mean of 20 logs: a few ulp times the log's magnitude.
    tol = 1e-5 if float_dtype is jnp.float32 else 1e-12
    np.testing.assert_allclose(got, want, rtol=tol)
    tiny = exposure.auto_exposure(image, key_value=0.36, delta=1e-12)
    # The relative bias of delta = 1e-12 is 1e-12 / L.
    tol_tiny = max(tol, 2e-12 / level)
    np.testing.assert_allclose(tiny, 0.36 / level, rtol=tol_tiny)
    # The exposed image has log-average luminance key_value.
    exposed = color.luminance(image * tiny)
    np.testing.assert_allclose(exposed, 0.36, rtol=tol_tiny * 10)


def test_auto_exposure_log_average_against_numpy() -> None:
    # float64 NumPy evaluation of eq. 1 with the Rec.709 luminance weights.
    rng = np.random.default_rng(7)
    image = rng.uniform(0.0, 3.0, size=(2, 6, 5, 3)) ** 3  # a high dynamic range
    y = image @ np.asarray([0.2126, 0.7152, 0.0722])
    want = 0.18 / np.exp(np.mean(np.log(1e-4 + y), axis=(-2, -1)))
    with jax.enable_x64(True):
        got = exposure.auto_exposure(jnp.asarray(image))
    assert got.shape == (2,)
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_auto_exposure_is_scale_covariant() -> None:
    # Doubling the light halves the exposure (exactly, up to delta).
    rng = np.random.default_rng(3)
    image = jnp.asarray(rng.uniform(0.1, 2.0, size=(8, 8, 3)), jnp.float32)
    a = exposure.auto_exposure(image, delta=1e-9)
    b = exposure.auto_exposure(2.0 * image, delta=1e-9)
    np.testing.assert_allclose(b, a / 2.0, rtol=1e-5)


def test_auto_exposure_gradients_finite_including_black() -> None:
    black = jnp.zeros((4, 4, 3))
    value = exposure.auto_exposure(black)
    assert bool(jnp.isfinite(value))
    # Black: L_avg = delta, exposure = key / delta.
    assert float(value) == pytest.approx(0.18 / exposure.LOG_AVERAGE_DELTA, rel=1e-5)
    grad_fn = jax.jit(jax.grad(exposure.auto_exposure))
    for image in (black, -jnp.ones((4, 4, 3)), _grey(0.5, (4, 4))):
        grads = grad_fn(image)
        assert bool(jnp.all(jnp.isfinite(grads)))
    with jax.enable_x64(True):
        rng = np.random.default_rng(5)
        image = jnp.asarray(rng.uniform(0.1, 1.0, size=(3, 3, 3)))
        check_grads(
            jax.jit(exposure.auto_exposure), (image,), order=2, modes=("fwd", "rev")
        )


def test_auto_exposure_batch_jit_vmap(batch_shape: tuple[int, ...]) -> None:
    rng = np.random.default_rng(11)
    image = jnp.asarray(
        rng.uniform(0.0, 4.0, size=(*batch_shape, 3, 2, 3)), jnp.float32
    )
    got = exposure.auto_exposure(image)
    assert got.shape == batch_shape and got.dtype == jnp.float32
    jitted = jax.jit(exposure.auto_exposure)(image)
    np.testing.assert_allclose(jitted, got, rtol=rtol(got), atol=atol(got))
    flat = image.reshape(-1, 3, 2, 3)
    mapped = jax.vmap(exposure.auto_exposure)(flat)
    np.testing.assert_allclose(mapped, got.reshape(-1), rtol=rtol(got), atol=atol(got))


@pytest.mark.strict_promotion
def test_dtype_under_strict_promotion(float_dtype: type) -> None:
    image = _grey(0.5, (2, 2), float_dtype)
    assert exposure.auto_exposure(image).dtype == float_dtype
    ev = exposure.ev100(
        jnp.asarray(2.0, float_dtype), jnp.asarray(0.01, float_dtype), 100.0
    )
    assert ev.dtype == float_dtype
    assert exposure.exposure_from_ev100(ev).dtype == float_dtype


def test_auto_exposure_validation() -> None:
    with pytest.raises(ValueError, match=r"image must have shape \[\*batch, height"):
        exposure.auto_exposure(jnp.ones((4, 4, 4)))
    # Fewer than three axes is already rejected by the annotation under the
    # jaxtyping hook; the function's own check is what users without it get.
    raw = inspect.unwrap(exposure.auto_exposure)
    with pytest.raises(ValueError, match="image must have shape"):
        raw(jnp.ones((4, 3)))
    with pytest.raises(ValueError, match="key_value must be > 0"):
        exposure.auto_exposure(jnp.ones((2, 2, 3)), key_value=0.0)
    with pytest.raises(ValueError, match="delta must be > 0"):
        exposure.auto_exposure(jnp.ones((2, 2, 3)), delta=0.0)
