"""Tests of jaxpbr.color: the exact sRGB transfer functions."""

from __future__ import annotations

import colour
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _tolerances import atol, rtol

from jaxpbr import color

# colour-science (0.4.x) implements IEC 61966-2-1 independently: its sRGB inverse
# EOTF (encode) and EOTF (decode) are the reference values below.
GRID = np.linspace(0.0, 1.0, 1001)


def test_encode_matches_colour_science() -> None:
    want = colour.models.eotf_inverse_sRGB(GRID)
    got = np.asarray(color.srgb_encode(jnp.asarray(GRID, jnp.float32)))
    np.testing.assert_allclose(got, want, rtol=rtol(got), atol=atol(got))


def test_decode_matches_colour_science() -> None:
    want = colour.models.eotf_sRGB(GRID)
    got = np.asarray(color.srgb_decode(jnp.asarray(GRID, jnp.float32)))
    np.testing.assert_allclose(got, want, rtol=rtol(got), atol=atol(got))


def test_round_trip_and_dtype(float_dtype: type) -> None:
    x = jnp.asarray(np.linspace(-2.0, 4.0, 601), float_dtype)
    y = color.srgb_encode(x)
    assert y.dtype == float_dtype
    back = color.srgb_decode(y)
    np.testing.assert_allclose(back, x, rtol=rtol(back), atol=atol(back))


def test_odd_extension_and_monotonic() -> None:
    x = jnp.linspace(-3.0, 3.0, 2001)
    y = color.srgb_encode(x)
    np.testing.assert_array_equal(color.srgb_encode(-x), -y)
    assert bool(jnp.all(jnp.diff(y) > 0))
    assert bool(jnp.all(jnp.diff(color.srgb_decode(x)) > 0))


def test_continuous_at_the_threshold() -> None:
    # Both pieces meet at the threshold to within the rounding of the published
    # constants (IEC 61966-2-1 gives 0.0031308 and 0.04045, which agree to ~1e-7).
    t = color.SRGB_ENCODE_THRESHOLD
    below = 12.92 * t
    above = 1.055 * t ** (1.0 / 2.4) - 0.055
    assert abs(below - above) < 1e-6
    eps = 1e-7
    lo = float(color.srgb_encode(t - eps))
    hi = float(color.srgb_encode(t + eps))
    assert abs(hi - lo) < 1e-5


def test_gradient_finite_and_linear_at_zero() -> None:
    # d/dx of the linear segment is 12.92 (IEC 61966-2-1); at 0 the power branch
    # (whose derivative is infinite there) must not leak into the gradient.
    g = jax.grad(lambda x: color.srgb_encode(x))(0.0)
    assert float(g) == pytest.approx(12.92)
    g = jax.grad(lambda x: color.srgb_decode(x))(0.0)
    assert float(g) == pytest.approx(1.0 / 12.92)
    xs = jnp.linspace(-2.0, 2.0, 401)
    grads = jax.vmap(jax.grad(lambda x: color.srgb_encode(x)))(xs)
    assert bool(jnp.all(jnp.isfinite(grads)))


def test_jit_equals_eager() -> None:
    x = jnp.linspace(-1.0, 2.0, 97)
    got = jax.jit(color.srgb_encode)(x)
    # XLA may fuse and reorder the jitted power differently: a few ulp.
    np.testing.assert_allclose(
        got, color.srgb_encode(x), rtol=rtol(got), atol=atol(got)
    )


# --------------------------------------------------------------------------------------
# Pure 2.2 gamma


def test_gamma22_matches_power_law_and_round_trips(float_dtype: type) -> None:
    # Hand derivation: the pure power law x**(1/2.2), odd-extended.
    x = np.linspace(-2.0, 4.0, 601)
    got = color.gamma22_encode(jnp.asarray(x, float_dtype))
    assert got.dtype == float_dtype
    want = np.sign(x) * np.abs(x) ** (1.0 / 2.2)
    np.testing.assert_allclose(got, want, rtol=rtol(got), atol=atol(got))
    back = color.gamma22_decode(got)
    assert back.dtype == float_dtype
    np.testing.assert_allclose(back, x, rtol=rtol(back), atol=atol(back))


def test_gamma22_is_not_srgb() -> None:
    # The two curves differ most near black: 0.01 encodes to 0.0995 (sRGB) versus
    # 0.01**(1/2.2) = 0.1233 (hand computation); kept apart by name on purpose.
    assert (
        abs(float(color.srgb_encode(0.01)) - float(color.gamma22_encode(0.01))) > 0.02
    )


def test_gamma22_gradients_finite_including_zero() -> None:
    xs = jnp.concatenate([jnp.linspace(-2.0, 2.0, 401), jnp.zeros(1)])
    for fn in (color.gamma22_encode, color.gamma22_decode):
        grads = jax.vmap(jax.grad(lambda x, fn=fn: fn(x)))(xs)
        assert bool(jnp.all(jnp.isfinite(grads)))
    assert float(jax.grad(lambda x: color.gamma22_encode(x))(0.0)) == 0.0
    # d/dx x**2.2 = 2.2 x**1.2 (hand derivation) at x = 0.5.
    g = jax.grad(lambda x: color.gamma22_decode(x))(0.5)
    assert float(g) == pytest.approx(2.2 * 0.5**1.2, rel=1e-6)


# --------------------------------------------------------------------------------------
# Linear colour spaces
#
# References are colour-science 0.4.7's own conversions with the Bradford transform
# (`colour.RGB_to_RGB`, `colour.matrix_RGB_to_RGB`, `colour.RGB_to_XYZ`). jaxpbr takes
# each colourspace's published RGB-to-XYZ matrix and inverts it exactly, so that
# conversions round-trip. colour-science's colourspaces instead convert from XYZ with
# a separately published inverse (sRGB: the 4-decimal IEC 61966-2-1 matrix), so the
# exact comparisons use copies whose XYZ-to-RGB matrix is set to the exact inverse
# (`_colourspace`), and the stock colourspaces are compared within the rounding of
# the published inverses (PUBLISHED_INVERSE_ATOL).

COLOUR_NAMES = {
    "rec709": "sRGB",
    "rec2020": "ITU-R BT.2020",
    "acescg": "ACEScg",
    "aces2065_1": "ACES2065-1",
}
RGB_SPACES = sorted(COLOUR_NAMES)

# colour-science 0.4.7's published sRGB XYZ-to-RGB matrix (4 decimals) differs from
# the exact inverse of its RGB-to-XYZ one by up to 4e-5 per entry; summed over three
# columns of XYZ values <= 1.09 that is <= 1.3e-4 (observed: 1.7e-4 after the
# Bradford step, which adds the same rounding again); 5e-4 bounds it.
PUBLISHED_INVERSE_ATOL = 5e-4

# Linear colours in [0, 1] from a fixed seed, plus the primaries and white.
_rng = np.random.default_rng(1234)
COLOURS = np.concatenate([np.eye(3), np.ones((1, 3)), _rng.uniform(size=(32, 3))])


def _colourspace(name: str) -> object:
    space = colour.RGB_COLOURSPACES[COLOUR_NAMES[name]].copy()
    space.use_derived_matrix_XYZ_to_RGB = False
    space.matrix_XYZ_to_RGB = np.linalg.inv(space.matrix_RGB_to_XYZ)
    return space


@pytest.mark.parametrize("source", RGB_SPACES)
@pytest.mark.parametrize("target", RGB_SPACES)
def test_convert_rgb_matches_colour_science(source: str, target: str) -> None:
    with jax.enable_x64(True):
        got = np.asarray(
            color.convert_rgb(jnp.asarray(COLOURS), source=source, target=target)
        )
    want = colour.RGB_to_RGB(
        COLOURS,
        _colourspace(source),
        _colourspace(target),
        chromatic_adaptation_transform="Bradford",
    )
    # colour-science 0.4.7 in float64, the same matrices multiplied in another order:
    # RTOL's ~100 ulp, in absolute too for the components near zero.
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    stock = colour.RGB_to_RGB(
        COLOURS,
        COLOUR_NAMES[source],
        COLOUR_NAMES[target],
        chromatic_adaptation_transform="Bradford",
    )
    np.testing.assert_allclose(got, stock, atol=PUBLISHED_INVERSE_ATOL)


@pytest.mark.parametrize("source", RGB_SPACES)
def test_matrix_matches_colour_science(source: str) -> None:
    # colour-science 0.4.7: matrix_RGB_to_RGB with the Bradford transform.
    for target in RGB_SPACES:
        got = color.conversion_matrix(source=source, target=target)
        want = colour.matrix_RGB_to_RGB(
            _colourspace(source), _colourspace(target), "Bradford"
        )
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        assert got.dtype == np.float64
        assert not got.flags.writeable


@pytest.mark.parametrize("source", RGB_SPACES)
def test_rgb_to_xyz_matches_colour_science(source: str) -> None:
    d65 = colour.RGB_COLOURSPACES["sRGB"].whitepoint
    want = colour.RGB_to_XYZ(
        COLOURS, COLOUR_NAMES[source], d65, chromatic_adaptation_transform="Bradford"
    )
    with jax.enable_x64(True):
        xyz = color.rgb_to_xyz(jnp.asarray(COLOURS), source=source)
        back = color.xyz_to_rgb(xyz, target=source)
    # float64 3x3 products against colour-science's: ~100 ulp (RTOL), also absolute.
    np.testing.assert_allclose(xyz, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(back, COLOURS, rtol=1e-12, atol=1e-12)


def test_known_matrix_entries() -> None:
    # Published matrices to 4 decimals: Rec.709 to Rec.2020 of ITU-R BT.2087-0
    # (table 2: 0.6274 0.3293 0.0433 / 0.0691 0.9195 0.0114 / 0.0164 0.0880 0.8956),
    # and the Y row of the sRGB matrix of IEC 61966-2-1 (0.2126 0.7152 0.0722).
    m = color.conversion_matrix(source="rec709", target="rec2020")
    bt2087 = [
        [0.6274, 0.3293, 0.0433],
        [0.0691, 0.9195, 0.0114],
        [0.0164, 0.0880, 0.8956],
    ]
    np.testing.assert_allclose(m, bt2087, atol=1e-4)
    y = color.conversion_matrix(source="rec709", target="xyz")[1]
    np.testing.assert_allclose(y, [0.2126, 0.7152, 0.0722], atol=1e-15)


@pytest.mark.parametrize("source", [*RGB_SPACES, "xyz"])
def test_round_trips(source: str, float_dtype: type) -> None:
    x = jnp.asarray(COLOURS, float_dtype)
    # A 3x3 matrix and its inverse: 8 ulp of 1 in float32, RTOL in float64.
    tol = 1e-6 if float_dtype is jnp.float32 else 1e-12
    for target in [*RGB_SPACES, "xyz"]:
        y = color.convert_rgb(x, source=source, target=target)
        assert y.dtype == float_dtype
        back = color.convert_rgb(y, source=target, target=source)
        np.testing.assert_allclose(back, x, rtol=tol, atol=tol)


def test_white_maps_to_white() -> None:
    # Bradford adaptation maps the source white to the target white, so RGB (1, 1, 1)
    # stays (1, 1, 1). Exactly between the spaces whose matrices are derived from
    # their primaries; IEC 61966-2-1's 4-decimal sRGB matrix sends Rec.709 white to
    # XYZ (0.9505, 1, 1.0890) instead of D65 (0.950456, 1, 1.089058), 4e-5 off, which
    # becomes up to 1.8e-4 in another space's primaries (observed 1.7e-4).
    with jax.enable_x64(True):
        for source in RGB_SPACES:
            for target in RGB_SPACES:
                w = color.convert_rgb(jnp.ones(3), source=source, target=target)
                exact = "rec709" not in (source, target)
                np.testing.assert_allclose(w, np.ones(3), atol=1e-12 if exact else 3e-4)


def test_unknown_space_lists_valid_names() -> None:
    with pytest.raises(ValueError, match=r"unknown colour space 'srgb'.*acescg"):
        color.convert_rgb(jnp.ones(3), source="srgb")
    with pytest.raises(ValueError, match="valid names: aces2065_1, acescg"):
        color.conversion_matrix(source="rec709", target="p3")


def test_conversion_batch_shapes_jit_vmap(batch_shape: tuple[int, ...]) -> None:
    x = jnp.asarray(_rng.uniform(size=(*batch_shape, 3)), jnp.float32)
    want = color.convert_rgb(x, source="rec2020", target="acescg")
    assert want.shape == (*batch_shape, 3)
    got = jax.jit(color.convert_rgb, static_argnames=("source", "target"))(
        x, source="rec2020", target="acescg"
    )
    np.testing.assert_allclose(got, want, rtol=rtol(got), atol=atol(got))
    flat = x.reshape(-1, 3)
    mapped = jax.vmap(lambda c: color.convert_rgb(c, source="rec2020"))(flat)
    np.testing.assert_allclose(
        mapped, want.reshape(-1, 3), rtol=rtol(want), atol=atol(want)
    )
    y = color.luminance(x)
    assert y.shape == batch_shape and y.dtype == jnp.float32


@pytest.mark.strict_promotion
def test_conversion_dtype_under_strict_promotion(float_dtype: type) -> None:
    x = jnp.ones((2, 3), float_dtype)
    assert color.convert_rgb(x).dtype == float_dtype
    assert color.rgb_to_xyz(x).dtype == float_dtype
    assert color.luminance(x).dtype == float_dtype
    assert color.gamma22_encode(x).dtype == float_dtype


def test_conversion_gradient_is_the_matrix() -> None:
    with jax.enable_x64(True):
        jac = jax.jacobian(lambda c: color.convert_rgb(c, target="aces2065_1"))(
            jnp.asarray([0.2, 0.5, 0.8])
        )
    m = color.conversion_matrix(source="rec709", target="aces2065_1")
    # The Jacobian of a linear map is its float64 matrix, to rounding (RTOL).
    np.testing.assert_allclose(jac, m, rtol=1e-12, atol=1e-15)


def test_luminance() -> None:
    # White has Y = 1 and the weights are the Y row of colour-science 0.4.7's sRGB
    # RGB-to-XYZ matrix (= ITU-R BT.709: 0.2126, 0.7152, 0.0722).
    assert float(color.luminance(jnp.ones(3))) == pytest.approx(1.0, abs=1e-6)
    want = COLOURS @ colour.RGB_COLOURSPACES["sRGB"].matrix_RGB_to_XYZ[1]
    with jax.enable_x64(True):
        got = color.luminance(jnp.asarray(COLOURS))
    np.testing.assert_allclose(got, want, rtol=1e-14, atol=1e-15)


def test_import_does_not_import_colour_science() -> None:
    # Imports have no side effects and stay fast (STYLE.md section 2): the matrices
    # come from colour-science lazily, on first use.
    import subprocess
    import sys

    code = "import sys, jaxpbr.color, jaxpbr.exposure; print('colour' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"


# --------------------------------------------------------------------------------------
# Textures


def test_texture_encoding_follows_gltf() -> None:
    # glTF 2.0 section 3.9: base colour and emissive are sRGB; the rest are linear.
    assert color.TEXTURE_ENCODING == {
        "base_color": "srgb",
        "emissive": "srgb",
        "normal": "linear",
        "metallic_roughness": "linear",
        "occlusion": "linear",
    }


@pytest.mark.parametrize("semantic", ["base_color", "emissive"])
def test_decode_colour_texture(semantic: str, float_dtype: type) -> None:
    texels = jnp.asarray(_rng.uniform(size=(2, 5, 4)), float_dtype)
    got = color.decode_texture(texels, semantic=semantic)
    assert got.dtype == float_dtype and got.shape == texels.shape
    want_rgb = colour.models.eotf_sRGB(np.asarray(texels[..., :3], np.float64))
    np.testing.assert_allclose(got[..., :3], want_rgb, rtol=rtol(got), atol=atol(got))
    # Alpha is linear coverage: passed through bit for bit.
    np.testing.assert_array_equal(got[..., 3], texels[..., 3])
    rgb_only = color.decode_texture(texels[..., :3], semantic=semantic)
    np.testing.assert_array_equal(rgb_only, got[..., :3])


@pytest.mark.parametrize("semantic", ["normal", "metallic_roughness", "occlusion"])
def test_data_textures_pass_through(semantic: str) -> None:
    for channels in (1, 2, 3, 4):
        texels = jnp.asarray(_rng.uniform(size=(3, channels)), jnp.float32)
        got = color.decode_texture(texels, semantic=semantic)
        np.testing.assert_array_equal(got, texels)


def test_decode_texture_errors() -> None:
    with pytest.raises(ValueError, match=r"unknown texture semantic 'albedo'.*normal"):
        color.decode_texture(jnp.ones((2, 3)), semantic="albedo")
    with pytest.raises(ValueError, match="3 \\(RGB\\) or 4 \\(RGBA\\) channels"):
        color.decode_texture(jnp.ones((2, 2)), semantic="base_color")


def test_decode_texture_jit_and_gradient() -> None:
    texels = jnp.asarray([[0.0, 0.02, 0.5, 1.0]])
    fn = jax.jit(color.decode_texture, static_argnames="semantic")
    got = fn(texels, semantic="base_color")
    want = color.decode_texture(texels, semantic="base_color")
    np.testing.assert_allclose(got, want, rtol=rtol(got), atol=atol(got))
    grads = jax.grad(lambda t: color.decode_texture(t, semantic="base_color").sum())(
        texels
    )
    assert bool(jnp.all(jnp.isfinite(grads)))
    assert float(grads[0, 3]) == 1.0  # Alpha: identity.
