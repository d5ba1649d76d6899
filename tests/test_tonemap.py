"""Tests of jaxpbr.tonemap: reference points, properties, gradients, transformations.

Reference values are evaluated by hand from each curve's definition in
``/work/shared/reference/tonemappers.md`` (section named per case); the arithmetic
is written next to each literal.
"""

from __future__ import annotations

import functools
import inspect
import math
import re
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _tolerances import atol, rtol
from conftest import BATCH_SHAPES
from jax.test_util import check_grads

from jaxpbr import color, tonemap

NAMES = sorted(tonemap.TONEMAPPERS)

# Rec.709 luma weights (ITU-R BT.709), for the exposure-monotonicity check.
LUMA = np.array([0.2126, 0.7152, 0.0722])

# Scene values below which Filament's 7th-order AgX sigmoid is not monotonic: its
# minimum on [0, 1] is at u = 0.0254 (found by a float64 grid search of the
# polynomial), i.e. 2 ** (-12.47393 + 0.0254 * 16.499999) = 2.35e-4 scene-linear.
AGX_TOE = 2.4e-4

# Curves whose output is clipped to, or bounded by, [0, 1] by definition: all of them.
BOUNDED = NAMES

# Largest fall of AgX Golden's display luma below its running maximum as the exposure
# of a colour rises: measured 0.0077 (float64, the colours and exposures of
# test_monotonic_under_exposure, worst near exposure 75), bound with a small margin.
GOLDEN_LUMA_DIP = 0.01

# Blender's own AgX view transform maps scene grey 0.18 to 0.461 (sRGB-encoded), as
# stated by the brief; the ported formula is compared against it below.
BLENDER_AGX_GREY = 0.461


def grey(v: float, dtype: type = jnp.float64) -> jax.Array:
    return jnp.full((3,), v, dtype)


# --------------------------------------------------------------------------------------
# Reference points


# (name, kwargs, input, expected), all evaluated by hand in float64.
REFERENCE_POINTS = [
    # Section 6: 1 / (1 + 1) = 0.5; 3 / 4 = 0.75.
    ("reinhard", {}, [1.0, 3.0, 0.0], [0.5, 0.75, 0.0]),
    # Reinhard 2002 eq. 4 with L_w = 4: 2 (1 + 2/16) / 3 = 0.75; 1 (1 + 1/16) / 2 =
    # 0.53125; at L_w the value is 4 (1 + 1/4) / 5 = 1.
    ("reinhard_extended", {"white_point": 4.0}, [2.0, 1.0, 4.0], [0.75, 0.53125, 1.0]),
    # Section 3 at x = 1: (2.51 + 0.03) / (2.43 + 0.59 + 0.14) = 2.54 / 3.16.
    ("aces_narkowicz2016", {}, [1.0, 1.0, 1.0], [2.54 / 3.16] * 3),
    # Section 3 at x = 0.18: 0.18 (0.4518 + 0.03) / (0.18 (0.4374 + 0.59) + 0.14)
    # = 0.086724 / 0.324932 = 0.266899.
    ("aces_narkowicz2016", {}, [0.18] * 3, [0.086724 / 0.324932] * 3),
    # Section 2 at grey 0.18: rows of M_in sum to 1, so v = 0.18; numerator
    # 0.18 * 0.2045786 - 0.000090537 = 0.036733611, denominator
    # 0.18 (0.983729 * 0.18 + 0.432951) + 0.238081 = 0.347885000; M_out rows sum to
    # 1, 1 and 0.99999.
    (
        "aces_hill2016",
        {},
        [0.18] * 3,
        [
            0.036733611 / 0.3478850,
            0.036733611 / 0.3478850,
            0.99999 * 0.036733611 / 0.3478850,
        ],
    ),
    # Section 5 at 0.18 with bias 2: h(0.36) = 0.04144 / 0.25944 - 0.02 / 0.3,
    # h(11.2) = 19.38 / 24.476 - 0.02 / 0.3.
    (
        "hable",
        {},
        [0.18] * 3,
        [(0.04144 / 0.25944 - 0.02 / 0.3) / (19.38 / 24.476 - 0.02 / 0.3)] * 3,
    ),
    # Section 5: the white point maps to 1 (5.6 * bias 2 = W = 11.2).
    ("hable", {}, [5.6] * 3, [1.0] * 3),
    # Section 6 at 0.18: c = 0.176, 0.176 * 1.5912 / (0.176 * 2.7912 + 0.06), ^2.2.
    ("hejl_burgess_dawson", {}, [0.18] * 3, [(0.2800512 / 0.5512512) ** 2.2] * 3),
    # Section 6: inputs up to the 0.004 black offset map to exactly 0.
    ("hejl_burgess_dawson", {}, [0.004, 0.002, 0.0], [0.0, 0.0, 0.0]),
    # Section 1: min 0.1 > 0.08 so f = 0.04; peak 0.46 <= Ks = 0.76: c - 0.04.
    ("pbr_neutral", {}, [0.5, 0.2, 0.1], [0.46, 0.16, 0.06]),
    # Section 1 toe: min 0.04 <= 0.08, f = 0.04 - 6.25 * 0.0016 = 0.03.
    ("pbr_neutral", {}, [0.3, 0.1, 0.04], [0.27, 0.07, 0.01]),
    # Section 1 shoulder, grey 1: c - f = 0.96, pn = 1 - 0.0576 / 0.44; a grey stays
    # grey, so the result is pn.
    ("pbr_neutral", {}, [1.0] * 3, [1.0 - 0.0576 / 0.44] * 3),
    # Section 1 shoulder, colour (2, 1, 0.5): c - f = (1.96, 0.96, 0.46), p = 1.96,
    # pn = 1 - 0.0576 / 1.44 = 0.96, g = 1 / (0.15 (1.96 - 0.96) + 1) = 1 / 1.15;
    # out = (c - f) (0.96 / 1.96) g + 0.96 (1 - g).
    (
        "pbr_neutral",
        {},
        [2.0, 1.0, 0.5],
        [
            c * (0.96 / 1.96) / 1.15 + 0.96 * (1.0 - 1.0 / 1.15)
            for c in (1.96, 0.96, 0.46)
        ],
    ),
]


@pytest.mark.parametrize(
    ("name", "kwargs", "x", "want"),
    REFERENCE_POINTS,
    ids=[f"{c[0]}-{i}" for i, c in enumerate(REFERENCE_POINTS)],
)
def test_reference_points(
    x64: None, name: str, kwargs: dict[str, float], x: list[float], want: list[float]
) -> None:
    got = tonemap.TONEMAPPERS[name](jnp.asarray(x, jnp.float64), **kwargs)
    # The hand values carry 6-7 significant digits (e.g. 0.036733611).
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-9)


def _agx_grey_reference(
    v: float, look_power: float = 1.0, look_saturation: float = 1.0
) -> float:
    """Section 7 along the grey axis, in float64: every matrix has unit row sums.

    The rounded Rec.709 <-> Rec.2020 matrix does not (rows sum to 1.0001, 1.0,
    0.9999), so the check below allows 1e-4 relatively.
    """
    u = (np.log2(v) + 12.47393) / (4.026069 + 12.47393)
    u = np.clip(u, 0.0, 1.0)
    coeffs = [-17.86, 78.01, -126.7, 92.06, -28.72, 4.361, -0.1718, 0.002857]
    s = np.polyval(coeffs, u)
    # The look's luma is taken before the CDL power (Filament's agxLook), so on a
    # grey the saturation step is s + sat (s^power - s), not the identity.
    s = s + look_saturation * (s**look_power - s)
    return float(s**2.2)


@pytest.mark.parametrize("v", [0.01, 0.18, 1.0, 10.0, 1e3])
def test_agx_grey_axis_matches_definition(x64: None, v: float) -> None:
    got = np.asarray(tonemap.agx(grey(v)))
    # The rounded matrix's 1e-4 off grey (docstring above): measured 1.0e-4, margin 2.
    np.testing.assert_allclose(got, _agx_grey_reference(v), rtol=2e-4)
    # Punchy on grey (section 7): power 1.35, saturation 1.4.
    got = np.asarray(tonemap.agx_punchy(grey(v)))
    # 1e-3: the rounded matrix of section 7 is off-grey by 1e-4, amplified by the look.
    np.testing.assert_allclose(got, _agx_grey_reference(v, 1.35, 1.4), rtol=1e-3)


def test_agx_middle_grey_against_blender(x64: None) -> None:
    # Measured: the port maps scene grey 0.18 to 0.5009 sRGB-encoded (documented in
    # agx's docstring); Blender's AgX LUT gives 0.461, so the port is ~0.040 brighter.
    encoded = np.asarray(color.srgb_encode(tonemap.agx(grey(0.18))))
    np.testing.assert_allclose(encoded, 0.5009, atol=1e-4)
    assert 0.035 < float(encoded.mean()) - BLENDER_AGX_GREY < 0.045


def test_agx_deep_toe_is_documented(x64: None) -> None:
    # The 7th-order fit dips below its value at 0 in the deep toe (scene < 2.4e-4):
    # by at most 2.4e-6 display-linear, as agx's docstring states.
    x = jnp.asarray(np.geomspace(1e-8, AGX_TOE, 400))
    y = np.asarray(tonemap.agx(jnp.stack([x, x, x], axis=-1)))[:, 1]
    assert y.max() - y.min() < 2.4e-6
    assert abs(y[0] - 0.002857**2.2) < 1e-8


# --------------------------------------------------------------------------------------
# Properties


@pytest.mark.parametrize("name", NAMES)
def test_zero_maps_to_black(name: str) -> None:
    # AgX's fit is 0.002857 at 0, 0.002857^2.2 = 2.5e-6 display-linear; with the golden
    # look 6.2e-5 (measured, float32); the other curves give 0 exactly.
    y = tonemap.TONEMAPPERS[name](jnp.zeros(3))
    assert float(jnp.max(jnp.abs(y))) <= 1e-3


@pytest.mark.parametrize("name", NAMES)
def test_monotonic_along_grey_axis(x64: None, name: str) -> None:
    x = jnp.asarray(np.geomspace(AGX_TOE, 1e6, 2000))
    y = np.asarray(tonemap.TONEMAPPERS[name](jnp.stack([x, x, x], axis=-1)))
    if name == "agx_golden":
        # The Golden look halves blue and then saturates away from the luma, so its
        # blue channel falls (to 0 at white, which maps to (1, 0.719, 0)); its luma
        # does not (documented in agx_golden).
        y = (y @ LUMA)[:, None]
    # Non-decreasing to rounding (clipped curves are flat past white).
    assert np.all(np.diff(y, axis=0) >= -1e-12), name
    assert np.all(y[-1] > y[0])


@pytest.mark.parametrize("name", NAMES)
def test_monotonic_under_exposure(x64: None, name: str) -> None:
    colours = jax.random.uniform(jax.random.key(0), (64, 3), jnp.float64, 0.02, 1.0)
    exposures = jnp.asarray(np.geomspace(1e-2, 1e4, 300))
    scaled = exposures[:, None, None] * colours[None, :, :]
    y = np.asarray(tonemap.TONEMAPPERS[name](scaled))
    luma = y @ LUMA
    if name == "agx_golden":
        # Golden's blue falls with exposure and clips at 0 in Rec.709 first, so for
        # colours its luma can dip once bright; the dip below the running maximum
        # is bounded (see GOLDEN_LUMA_DIP and agx_golden's docstring).
        dip = np.maximum.accumulate(luma, axis=0) - luma
        assert float(dip.max()) < GOLDEN_LUMA_DIP, float(dip.max())
        return
    # Display luma never decreases as the exposure rises.
    assert np.all(np.diff(luma, axis=0) >= -1e-12), name


@pytest.mark.parametrize("name", BOUNDED)
def test_bounded_to_unit_interval(name: str) -> None:
    key = jax.random.key(1)
    x = jnp.exp(jax.random.uniform(key, (4096, 3), minval=-12.0, maxval=14.0))
    x = jnp.concatenate([x, jnp.zeros((1, 3)), jnp.full((1, 3), 1e6)])
    y = tonemap.TONEMAPPERS[name](x)
    assert bool(jnp.all(jnp.isfinite(y)))
    assert float(y.min()) >= 0.0 and float(y.max()) <= 1.0


def test_pbr_neutral_is_offset_in_its_linear_range(x64: None) -> None:
    # Spec (section 1): output = input - 0.04 exactly when all channels are in
    # [0.08, 0.8].
    x = jax.random.uniform(jax.random.key(2), (256, 3), jnp.float64, 0.08, 0.8)
    np.testing.assert_allclose(tonemap.pbr_neutral(x), x - 0.04, rtol=0, atol=1e-15)


def test_reinhard_extended_tends_to_reinhard(x64: None) -> None:
    # The white point's term x / w^2 is below 1e-14 relative for x <= 100, w = 1e8.
    x = jnp.repeat(jnp.asarray(np.geomspace(1e-3, 1e2, 64))[:, None], 3, axis=-1)
    np.testing.assert_allclose(
        tonemap.reinhard_extended(x, white_point=1e8), tonemap.reinhard(x), rtol=1e-12
    )


def test_hable_options_reach_the_curve(x64: None) -> None:
    # Without bias the white point itself maps to 1; above it, the clip holds.
    np.testing.assert_allclose(
        tonemap.hable(grey(11.2), exposure_bias=1.0), np.ones(3), rtol=1e-12
    )
    np.testing.assert_allclose(
        tonemap.hable(grey(3.0), white_point=6.0), np.ones(3), rtol=1e-12
    )
    a = tonemap.hable(grey(0.5), shoulder_strength=0.3)
    b = tonemap.hable(grey(0.5))
    assert float(jnp.abs(a - b).max()) > 1e-3


# --------------------------------------------------------------------------------------
# Inverses


def test_reinhard_round_trip(float_dtype: type) -> None:
    x = jnp.asarray(np.geomspace(1e-4, 1e2, 97), float_dtype)[:, None].repeat(
        3, axis=-1
    )
    back = tonemap.reinhard_inverse(tonemap.reinhard(x))
    assert back.dtype == float_dtype
    # float32: y = x / (1 + x) near 1 loses log2(1 + x) bits, ~100 x eps at x = 100.
    tol = 1e-4 if float_dtype is jnp.float32 else 1e-11
    np.testing.assert_allclose(back, x, rtol=tol, atol=atol(float_dtype))


def test_narkowicz_round_trip(float_dtype: type) -> None:
    # Up to x = 7.2, below where the clipped curve reaches 1 (7.2417, the positive
    # root of 0.08 x^2 - 0.56 x - 0.14, solved by hand).
    x = jnp.asarray(np.linspace(0.0, 7.2, 145), float_dtype)[:, None].repeat(3, axis=-1)
    back = tonemap.aces_narkowicz2016_inverse(tonemap.aces_narkowicz2016(x))
    assert back.dtype == float_dtype
    # The slope of the curve falls to ~0.004 at x = 7.2: errors grow by 1/slope.
    tol = 2e-3 if float_dtype is jnp.float32 else 1e-9
    np.testing.assert_allclose(back, x, rtol=tol, atol=10 * atol(float_dtype))


def test_narkowicz_inverse_of_one_is_where_the_curve_clips(x64: None) -> None:
    x1 = tonemap.aces_narkowicz2016_inverse(jnp.ones(3))
    np.testing.assert_allclose(
        tonemap.aces_narkowicz2016(x1), np.ones(3), rtol=rtol(np.float64)
    )


# Peak below which test_pbr_neutral_round_trip compares absolutely (the black row).
PEAK_FLOOR = 1e-3


def test_pbr_neutral_round_trip(float_dtype: type) -> None:
    key = jax.random.key(3)
    # Toe, linear part and shoulder: channels from 0 to 20 (peak up to ~0.99).
    x = jnp.exp(jax.random.uniform(key, (512, 3), float_dtype, -6.0, 3.0))
    x = jnp.concatenate(
        [x, jnp.zeros((1, 3), float_dtype), jnp.ones((1, 3), float_dtype)]
    )
    back = tonemap.pbr_neutral_inverse(tonemap.pbr_neutral(x))
    assert back.dtype == float_dtype
    # The shoulder compresses p = 20 into 1 - pn ~ 3e-3: errors grow by the inverse
    # slope (p - 0.52)^2 / 0.0576 ~ 6.6e3 there, relative to the peak channel.
    # The all-black row is compared absolutely (PEAK_FLOOR).
    peak = np.maximum(np.asarray(x).max(-1, keepdims=True), PEAK_FLOOR)
    err = np.abs(np.asarray(back) - np.asarray(x)) / peak
    assert float(err.max()) < (1e-2 if float_dtype is jnp.float32 else 1e-10)


def test_pbr_neutral_inverse_below_shoulder_is_exact(x64: None) -> None:
    # A float64 quadratic and its root: ~50 ulp of values <= 1 (2.2e-16 each).
    y = jax.random.uniform(jax.random.key(4), (256, 3), jnp.float64, 0.0, 0.76)
    np.testing.assert_allclose(
        tonemap.pbr_neutral(tonemap.pbr_neutral_inverse(y)), y, rtol=0, atol=1e-14
    )


# --------------------------------------------------------------------------------------
# Gradients

FUNCTIONS: dict[str, Callable[..., jax.Array]] = {
    **tonemap.TONEMAPPERS,
    "reinhard_inverse": tonemap.reinhard_inverse,
    "aces_narkowicz2016_inverse": tonemap.aces_narkowicz2016_inverse,
    "pbr_neutral_inverse": tonemap.pbr_neutral_inverse,
}


@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_gradients_finite_at_edges(name: str) -> None:
    f = FUNCTIONS[name]
    points = [0.0, 1e-6, 0.18, 0.5, 1.0, 1e4, 1e6]
    if name.endswith("_inverse"):
        points = [0.0, 1e-6, 0.18, 0.5, 0.76, 0.99, 1.0]
    # Rows are independent, so the gradient of the sum is each row's own gradient.
    grad = jax.jit(jax.grad(lambda x: jnp.sum(f(x))))
    x = jnp.asarray([row for v in points for row in ([v, v, v], [v, 0.5 * v, 0.0])])
    g = grad(x)
    assert bool(jnp.all(jnp.isfinite(g))), (name, g)


@pytest.mark.parametrize("name", NAMES)
def test_check_grads_interior(x64: None, name: str) -> None:
    # Away from clips and branch switches (pbr_neutral's min channel stays 0.3 >
    # 0.08; the peak 0.9 is in the shoulder).
    x = jnp.asarray([0.9, 0.5, 0.3])
    check_grads(jax.jit(tonemap.TONEMAPPERS[name]), (x,), order=1, modes=["fwd", "rev"])


# --------------------------------------------------------------------------------------
# Transformations


@pytest.mark.parametrize("name", NAMES)
def test_transformations(name: str, float_dtype: type) -> None:
    # One test per curve and dtype, looping over the batch shapes. Inputs come from
    # NumPy and vmap runs under jit: eager JAX compiles every primitive per shape,
    # which would dominate the file's runtime.
    f = tonemap.TONEMAPPERS[name]
    jitted = jax.jit(f)
    # jit may fuse and reorder: a few ulp (plus the log2/pow of AgX).
    tol = 10 * rtol(float_dtype)
    rng = np.random.default_rng(5)
    for shape in BATCH_SHAPES:
        x = jnp.asarray(np.exp(rng.uniform(-5.0, 5.0, (*shape, 3))), float_dtype)
        y = f(x)
        assert y.shape == x.shape and y.dtype == float_dtype, shape
        got = jitted(x)
        assert got.dtype == float_dtype
        np.testing.assert_allclose(got, y, rtol=tol, atol=atol(float_dtype))
    # vmap over the flattened batch equals broadcasting over it.
    flat = x.reshape(-1, 3)
    np.testing.assert_allclose(
        jax.jit(jax.vmap(f))(flat), y.reshape(-1, 3), rtol=tol, atol=atol(float_dtype)
    )


def test_dispatch_matches_direct_call() -> None:
    # Shape (3,) float32, as in test_zero_maps_to_black, so eager reuses its compiles.
    x = jnp.asarray([0.1, 0.5, 2.0])
    for name in NAMES:
        np.testing.assert_array_equal(
            tonemap.tonemap(x, method=name), tonemap.TONEMAPPERS[name](x)
        )
    np.testing.assert_array_equal(
        tonemap.tonemap(x, method="reinhard_extended", params={"white_point": 2.0}),
        tonemap.reinhard_extended(x, white_point=2.0),
    )
    jitted = jax.jit(functools.partial(tonemap.tonemap, method="hable"))
    np.testing.assert_allclose(jitted(x), tonemap.hable(x), rtol=rtol(x))


def test_default_method_is_agx() -> None:
    x = jnp.asarray([0.2, 0.4, 0.8])
    np.testing.assert_array_equal(tonemap.tonemap(x), tonemap.agx(x))


def test_unknown_method_lists_valid_names() -> None:
    with pytest.raises(ValueError, match="unknown tonemapper 'filmic'") as info:
        tonemap.tonemap(jnp.ones(3), method="filmic")
    for name in NAMES:
        assert name in str(info.value)


def test_registry_has_the_required_curves() -> None:
    required = {
        "reinhard",
        "reinhard_extended",
        "aces_narkowicz2016",
        "aces_hill2016",
        "agx",
        "agx_punchy",
        "agx_golden",
        "hable",
        "pbr_neutral",
        "hejl_burgess_dawson",
    }
    assert required <= set(tonemap.TONEMAPPERS)


# --------------------------------------------------------------------------------------
# Parameters and display


def test_default_params_are_the_keyword_defaults() -> None:
    assert tonemap.default_params("reinhard") == {}
    # Narkowicz 2016 blog post coefficients.
    assert tonemap.default_params("aces_narkowicz2016") == {
        "a": 2.51,
        "b": 0.03,
        "c": 2.43,
        "d": 0.59,
        "e": 0.14,
    }
    hable = tonemap.default_params("hable")
    assert hable["white_point"] == 11.2 and hable["exposure_bias"] == 2.0
    x = jnp.broadcast_to(jnp.linspace(0.0, 8.0, 30)[:, None], (30, 3))
    for name in NAMES:
        # Passed, the parameters are traced arguments of the curve's program;
        # left out, they are constants XLA may fold: equal to float32 rounding.
        np.testing.assert_allclose(
            tonemap.tonemap(x, method=name, params=tonemap.default_params(name)),
            tonemap.tonemap(x, method=name),
            rtol=rtol(np.float32),
            atol=atol(np.float32),
        )


def test_params_can_be_traced() -> None:
    # Under jit and grad, as a fit uses them: the derivative of Reinhard-extended
    # at x = 1 in the white point L: d/dL [(1 + 1/L^2) / 2] = -1 / L^3 = -1/8 at L = 2.
    def y(white_point: jax.Array) -> jax.Array:
        out = tonemap.tonemap(
            jnp.ones(3), method="reinhard_extended", params={"white_point": white_point}
        )
        return out[0]

    np.testing.assert_allclose(
        jax.jit(jax.grad(y))(2.0), -1.0 / 8.0, rtol=rtol(np.float32)
    )


def test_unknown_param_is_named() -> None:
    with pytest.raises(ValueError, match=r"\['white'\].*'reinhard_extended'"):
        tonemap.tonemap(jnp.ones(3), method="reinhard_extended", params={"white": 2.0})


@pytest.mark.parametrize("bit_depth", [8, 16])
def test_display_is_expose_tonemap_encode_round(bit_depth: int) -> None:
    hdr = jnp.asarray(
        np.random.default_rng(1).lognormal(0.0, 2.0, (4, 5, 3)), jnp.float32
    )
    codes = tonemap.display(hdr, exposure=0.5, method="hable", bit_depth=bit_depth)
    top = 2**bit_depth - 1
    want = np.rint(
        np.clip(np.asarray(color.srgb_encode(tonemap.hable(0.5 * hdr))), 0, 1) * top
    )
    assert codes.dtype == tonemap.BIT_DEPTHS[bit_depth]
    assert codes.shape == hdr.shape
    np.testing.assert_array_equal(np.asarray(codes, np.float64), want)


def test_display_reaches_both_ends_of_the_code_range() -> None:
    codes = tonemap.display(
        jnp.array([[0.0] * 3, [1e9] * 3]), method="reinhard_extended"
    )
    assert codes.tolist() == [[0, 0, 0], [255, 255, 255]]


def test_dither_is_unbiased_and_reproducible() -> None:
    # The unquantised code of grey 0.18 through Reinhard is 108.871 (float64,
    # srgb_encode(0.18 / 1.18) * 255). TPDF dither of two uniforms has variance 1/6,
    # plus the rounding error's 1/12: a mean of n codes has standard error
    # sqrt(1/4 / n); with n = 3 * 20000, five sigmas are 0.0102.
    hdr = jnp.full((20000, 3), 0.18)
    key = jax.random.key(7)
    codes = tonemap.display_dithered(key, hdr, method="reinhard")
    mean = float(np.asarray(codes, np.float64).mean())
    assert abs(mean - 108.871) < 5.0 * np.sqrt(0.25 / codes.size)
    # Without dither every pixel gets 109: the mean is off by 0.129.
    assert int(tonemap.display(hdr[:1], method="reinhard")[0, 0]) == 109
    # Noise spans (-1, 1) code: only 108, 109 and 110 occur.
    assert set(np.unique(np.asarray(codes)).tolist()) <= {107, 108, 109, 110}
    np.testing.assert_array_equal(
        codes, tonemap.display_dithered(key, hdr, method="reinhard")
    )


def test_display_jit_and_vmap() -> None:
    hdr = jnp.asarray(
        np.random.default_rng(2).lognormal(0.0, 1.0, (3, 4, 3)), jnp.float32
    )
    eager = tonemap.display(hdr, exposure=2.0)
    np.testing.assert_array_equal(
        jax.jit(lambda x: tonemap.display(x, exposure=2.0))(hdr), eager
    )
    np.testing.assert_array_equal(
        jax.vmap(lambda x: tonemap.display(x, exposure=2.0))(hdr), eager
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"bit_depth": 10}, r"bit_depth must be one of \[8, 16\], got 10"),
        ({"exposure": -1.0}, "exposure must be finite and >= 0"),
        ({"exposure": float("nan")}, "exposure must be finite and >= 0"),
        ({"method": "filmic"}, "unknown tonemapper 'filmic'"),
    ],
)
def test_display_rejects_bad_arguments(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        tonemap.display(jnp.ones((2, 3)), **kwargs)


# --------------------------------------------------------------------------------------
# Inputs outside the physical range, and channels

# The curves whose shoulder ends below white (module docstring): their white is
# their value at any grey past AgX's 2^6.5 * 0.18 = 16.3 ceiling, e.g. 1e4.
AGX_FAMILY = [name for name in NAMES if name.startswith("agx")]


def _every_curve(x: jax.Array) -> jax.Array:
    """All curves at once, so that one program (one compilation) serves a test."""
    return jnp.stack([tonemap.TONEMAPPERS[name](x) for name in NAMES])


def test_huge_infinite_and_negative_inputs(float_dtype: type) -> None:
    # Grey rows: 1e4 (past every shoulder), then 1e20, the dtype's largest and +inf
    # (all above the saturation input 16 / eps: 1.3e8 in float32, 7.2e16 in
    # float64), then 0, -1 and -inf; then a pure red, huge and infinite.
    largest = float(np.finfo(float_dtype).max)
    grey = [1e4, 1e20, largest, math.inf, 0.0, -1.0, -math.inf]
    rows = [[v] * 3 for v in grey] + [[1e20, 0.0, 0.0], [math.inf, 0.0, 0.0]]
    y = jax.jit(_every_curve)(jnp.asarray(rows, float_dtype))
    assert y.dtype == float_dtype
    y = np.asarray(y)
    assert np.isfinite(y).all()
    for i, name in enumerate(NAMES):
        white = y[i, 0] if name in AGX_FAMILY else np.ones(3)
        # +inf and huge values are the curve's white, exactly.
        np.testing.assert_array_equal(y[i, 1:4], np.stack([white] * 3), err_msg=name)
        # Negative light is black: as 0.
        np.testing.assert_array_equal(y[i, 5:7], np.stack([y[i, 4]] * 2), err_msg=name)
        np.testing.assert_array_equal(y[i, 8], y[i, 7], err_msg=name)


def test_nan_propagates_through_every_curve() -> None:
    nan = math.nan
    x = jnp.asarray(
        [[nan, nan, nan], [nan, 0.5, 0.5], [0.5, nan, 2.0], [0.5, 0.4, 0.3]]
    )
    y = np.asarray(jax.jit(_every_curve)(x))
    nan_in = np.isnan(np.asarray(x))
    for i, name in enumerate(NAMES):
        assert np.isnan(y[i][nan_in]).all(), (name, y[i])
        assert np.isfinite(y[i, 3]).all(), name


def test_gradients_finite_for_huge_and_infinite_inputs(float_dtype: type) -> None:
    # Around the saturation input 16 / eps, and beyond it up to +-inf; rows are
    # independent, so each row's gradient is its own. Reverse and forward mode.
    saturation = 16.0 / float(np.finfo(float_dtype).eps)
    largest = float(np.finfo(float_dtype).max)
    points = [1e6, 0.5 * saturation, saturation, 2.0 * saturation, 1e30, largest]
    points += [math.inf, -math.inf]
    x = jnp.asarray(
        [row for v in points for row in ([v, v, v], [v, 0.5, 0.0])], float_dtype
    )
    curves = [tonemap.TONEMAPPERS[name] for name in NAMES]

    def derivatives(x: jax.Array) -> tuple[jax.Array, jax.Array]:
        rev = [jax.grad(lambda v, f=f: jnp.sum(f(v)))(x) for f in curves]
        fwd = [jax.jvp(f, (x,), (jnp.ones_like(x),))[1] for f in curves]
        return jnp.stack(rev), jnp.stack(fwd)

    rev, fwd = jax.jit(derivatives)(x)
    for i, name in enumerate(NAMES):
        assert np.isfinite(np.asarray(rev[i])).all(), (name, rev[i])
        assert np.isfinite(np.asarray(fwd[i])).all(), (name, fwd[i])


def test_display_saturates_infinity_and_paints_nan_magenta() -> None:
    inf, nan = math.inf, math.nan
    hdr = jnp.asarray(
        [
            [inf] * 3,
            [1e30] * 3,
            [-inf] * 3,
            [-1.0] * 3,
            [nan, 0.5, 0.5],
            [0.5, 0.5, nan],
        ]
    )
    # AgX's white is 251 (its 0.961 ceiling, sRGB-encoded); the others reach 255.
    for method, white in (("reinhard", 255), ("aces_hill2016", 255), ("agx", 251)):
        codes = tonemap.display(hdr, method=method).tolist()
        magenta = [255, 0, 255]
        assert codes == [[white] * 3] * 2 + [[0] * 3] * 2 + [magenta] * 2, method
    # Dither does not hide NaN either.
    dithered = tonemap.display_dithered(jax.random.key(0), hdr, method="reinhard")
    assert dithered[4:].tolist() == [[255, 0, 255]] * 2
    # At exposure 0 infinity is black (0 * inf would be NaN).
    assert tonemap.display(hdr[:2], exposure=0.0).tolist() == [[0, 0, 0]] * 2
    # RGBA: NaN in colour or alpha makes the pixel opaque magenta, at 16 bits too.
    rgba = jnp.asarray([[nan, 0.0, 0.0, 0.5], [0.0, 0.0, 0.0, nan], [inf] * 3 + [0.5]])
    top = 65535
    assert tonemap.display(rgba, method="reinhard", bit_depth=16).tolist() == [
        [top, 0, top, top],
        [top, 0, top, top],
        [top, top, top, 32768],
    ]


def test_alpha_bypasses_the_curve() -> None:
    rng = np.random.default_rng(6)
    alpha = np.array([-0.5, 0.0, 0.3, 1.0, 2.0])
    rgb = rng.lognormal(0.0, 2.0, (5, 3))
    rgba = jnp.asarray(np.concatenate([rgb, alpha[:, None]], axis=-1), jnp.float32)
    y = tonemap.tonemap(rgba, method="hable")
    assert y.shape == rgba.shape
    np.testing.assert_array_equal(y[:, :3], tonemap.hable(rgba[:, :3]))
    np.testing.assert_array_equal(y[:, 3], np.clip(alpha, 0.0, 1.0).astype(np.float32))
    codes = tonemap.display(rgba, method="hable", bit_depth=16)
    assert codes.shape == rgba.shape
    np.testing.assert_array_equal(
        codes[:, :3], tonemap.display(rgba[:, :3], method="hable", bit_depth=16)
    )
    # Linear, not sRGB-encoded, and not exposed.
    want = np.rint(np.clip(alpha, 0.0, 1.0) * 65535)
    np.testing.assert_array_equal(np.asarray(codes[:, 3], np.float64), want)
    # No dither on alpha.
    dithered = tonemap.display_dithered(
        jax.random.key(3), rgba, exposure=4.0, method="hable", bit_depth=16
    )
    np.testing.assert_array_equal(dithered[:, 3], codes[:, 3])


@pytest.mark.parametrize("shape", [(2,), (4, 5), ()], ids=["2", "5", "scalar"])
def test_channel_count_is_checked(shape: tuple[int, ...]) -> None:
    x = jnp.ones(shape)
    got = re.escape(f"got shape {shape}")
    rgba = rf"3 \(RGB\) or 4 \(RGBA\) channels on its last axis, {got}"
    for function, arg in ((tonemap.display, "hdr"), (tonemap.tonemap, "x")):
        raw = inspect.unwrap(function)  # without the suite's jaxtyping checks
        with pytest.raises(ValueError, match=f"{arg} must have {rgba}"):
            raw(x)
        # Shapes are static: the check runs under jit too.
        with pytest.raises(ValueError, match=f"{arg} must have {rgba}"):
            jax.jit(raw)(x)
        # The annotation rejects a scalar first under the jaxtyping hook.
        with pytest.raises((ValueError, TypeError), match=f"parameter '{arg}'|{rgba}"):
            function(x)
    # The curves themselves take exactly 3 channels.
    for function, arg in ((tonemap.reinhard, "x"), (tonemap.reinhard_inverse, "y")):
        with pytest.raises(ValueError, match=rf"{arg} must have 3 \(RGB\) channels"):
            inspect.unwrap(function)(jnp.ones(4))
