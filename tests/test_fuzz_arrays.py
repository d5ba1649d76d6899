"""Random arrays through the public entry points: clear errors or sound results.

What each entry point guarantees for any array (docs/error_handling.md): a wrong
shape or dtype is a ``ValueError`` naming the argument (the refusals are checked
on the function itself, ``inspect.unwrap``-ped from the suite's jaxtyping hook,
which would raise its own ``TypeError`` first); otherwise the result has the documented
shape, NaN in an input shows as NaN where that input is used (never as a
plausible number), and finite inputs give finite results. The strategies mix
ordinary values with the edges: zero, tiny and huge magnitudes, negative ``w``,
NaN and infinities. Shapes come from short fixed lists so that the examples share
compiled programs. The examples are derandomised and bounded, 40 per test
(``JAXPBR_FUZZ_EXAMPLES``), by the suite's hypothesis profile (``tests/conftest.py``).
"""

from __future__ import annotations

import inspect
import os
import re

import hypothesis
import hypothesis.extra.numpy as hnp
import hypothesis.strategies as st
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpbr import brdf, color, exposure, raster, tonemap

# Values at the edges of float32 (its smallest normal and largest finite ones
# included), rounded to float32.
EDGE_VALUES = [
    float(np.float32(v))
    for v in (0.0, -0.0, 1e-30, -1e-30, 2e-38, 1e30, -1e30, 3e38, -3e38)
]
NON_FINITE = [np.nan, np.inf, -np.inf]


def floats(*, non_finite: bool, width: int = 32) -> st.SearchStrategy[float]:
    """Ordinary floats, mixed with edge values (and NaN and infinities)."""
    edges = EDGE_VALUES + (NON_FINITE if non_finite else [])
    return st.one_of(
        st.floats(-4.0, 4.0, width=width),
        st.sampled_from(edges),
    )


def arrays(shape: tuple[int, ...], *, non_finite: bool) -> st.SearchStrategy:
    return hnp.arrays(np.float32, shape, elements=floats(non_finite=non_finite))


def unhooked(fn):
    """The function itself, without the test suite's jaxtyping wrapper."""
    return inspect.unwrap(fn)


# ----------------------------------------------------------------------------------
# Colour and exposure: elementwise, NaN stays NaN


@hypothesis.given(
    x=st.sampled_from([(), (5,), (2, 3)]).flatmap(lambda s: arrays(s, non_finite=True)),
    which=st.sampled_from(["srgb_encode", "srgb_decode", "exposure_compensation"]),
)
def test_elementwise_curves_keep_shape_and_nan(x: np.ndarray, which: str) -> None:
    fn = {
        "srgb_encode": color.srgb_encode,
        "srgb_decode": color.srgb_decode,
        "exposure_compensation": exposure.exposure_compensation,
    }[which]
    y = np.asarray(fn(jnp.asarray(x)))
    assert y.shape == x.shape and y.dtype == np.float32
    np.testing.assert_array_equal(np.isnan(y), np.isnan(x))


@hypothesis.given(
    rgb=st.sampled_from([(3,), (4, 3), (2, 2, 3)]).flatmap(
        lambda s: arrays(s, non_finite=True)
    ),
)
def test_luminance_is_nan_exactly_where_a_channel_is(rgb: np.ndarray) -> None:
    y = np.asarray(color.luminance(jnp.asarray(rgb)))
    assert y.shape == rgb.shape[:-1]
    # Opposite infinities in one pixel make NaN too (inf - inf).
    mixed = np.isposinf(rgb).any(-1) & np.isneginf(rgb).any(-1)
    np.testing.assert_array_equal(np.isnan(y), np.isnan(rgb).any(-1) | mixed)
    ordinary = np.isfinite(rgb).all(-1) & (np.abs(rgb) < 1e30).all(-1)
    assert np.isfinite(y[ordinary]).all()


@hypothesis.given(
    shape=st.sampled_from([(2,), (3, 2), (4, 4), (1, 1, 2)]),
)
def test_colour_refuses_other_channel_counts(shape: tuple[int, ...]) -> None:
    x = jnp.ones(shape, jnp.float32)
    with pytest.raises(ValueError, match=r"^rgb must have 3 channels"):
        unhooked(color.luminance)(x)
    with pytest.raises(ValueError, match=r"^rgb must have 3 channels"):
        unhooked(color.convert_rgb)(x, target="rec2020")
    with pytest.raises(ValueError, match=r"^xyz must have 3 channels"):
        unhooked(color.xyz_to_rgb)(x)


# ----------------------------------------------------------------------------------
# The rasteriser


TRIANGLES = np.array([[0, 1, 2], [2, 1, 3], [3, 4, 5], [0, 4, 2]], np.int32)
RESOLUTIONS = [(4, 4), (3, 5)]


def _clip_vertices() -> st.SearchStrategy[np.ndarray]:
    """Six clip-space vertices: on screen, off screen, behind the eye, broken."""
    ordinary = hnp.arrays(
        np.float32,
        (6, 4),
        elements=st.floats(-2.0, 2.0, width=32),
    )
    scale = st.sampled_from([1.0, 1e-30, 1e30, 2.0**-100, 2.0**100])
    broken = st.lists(
        st.tuples(
            st.integers(0, 5), st.integers(0, 3), st.sampled_from([*NON_FINITE, 0.0])
        ),
        max_size=3,
    )

    def build(v: np.ndarray, s: float, edits: list) -> np.ndarray:
        v = v.copy()
        v[:, 3] = np.where(np.abs(v[:, 3]) < 0.05, 1.0, v[:, 3])  # mostly w != 0
        v = (v * np.float32(s)).astype(np.float32)
        for i, j, value in edits:
            v[i, j] = value
        return v

    return st.builds(build, ordinary, scale, broken)


# A vertex at w = inf (found by the fuzzer): its triangle must not be drawn.
_INFINITE_W = np.ones((6, 4), np.float32)
_INFINITE_W[1, 0] = 0.0
_INFINITE_W[0, 3] = np.inf


def _degenerate(clip: np.ndarray) -> np.ndarray:
    """Per triangle: det [x y w] of its vertices is zero to float32 rounding."""
    with np.errstate(all="ignore"):
        rows = clip[TRIANGLES][..., [0, 1, 3]].astype(np.float64)  # (T, 3, 3)
        det = np.linalg.det(np.nan_to_num(rows))
        bound = np.prod(np.linalg.norm(np.nan_to_num(rows), axis=-1), axis=-1)
        return np.abs(det) <= 1e-5 * bound


# Zero-area triangles on the diagonal x = y through pixel centres (found by the
# fuzzer): one with a vertex at w = 0, one of three distinct w.
_DIAGONAL_W0 = np.full((6, 4), 0.5, np.float32)
_DIAGONAL_W0[0, 3], _DIAGONAL_W0[1, 3] = 1.4375, 0.0
_DIAGONAL = np.full((6, 4), 0.49421674, np.float32)
_DIAGONAL[0, 3], _DIAGONAL[1, 3] = 2.0, 1.0


@hypothesis.example(clip=_INFINITE_W, resolution=(4, 4), cull=False)
@hypothesis.example(clip=_DIAGONAL_W0, resolution=(4, 4), cull=False)
@hypothesis.example(clip=_DIAGONAL, resolution=(4, 4), cull=False)
@hypothesis.given(
    clip=_clip_vertices(),
    resolution=st.sampled_from(RESOLUTIONS),
    cull=st.booleans(),
)
def test_rasterize_gives_a_sound_visibility_buffer(
    clip: np.ndarray, resolution: tuple[int, int], cull: bool
) -> None:
    vis = raster.rasterize(
        jnp.asarray(clip), TRIANGLES, resolution=resolution, cull_backfaces=cull
    )
    tid = np.asarray(vis.triangle_id)
    bary = np.asarray(vis.barycentrics)
    depth = np.asarray(vis.depth)
    assert tid.shape == resolution and bary.shape == (*resolution, 3)
    assert ((tid >= -1) & (tid < TRIANGLES.shape[0])).all()
    for leaf in (
        bary,
        np.asarray(vis.barycentrics_dx),
        np.asarray(vis.barycentrics_dy),
    ):
        assert np.isfinite(leaf).all()
    covered = tid >= 0
    # A triangle with a non-finite vertex is never drawn.
    broken = ~np.isfinite(clip[TRIANGLES]).all(axis=(1, 2))
    assert not broken[tid[covered]].any()
    # Barycentrics sum to 1 and are not negative, but for triangles of zero area
    # (collinear in screen space: det [x y w] zero to float32 rounding), which
    # may cover pixel centres on their line with finite, meaningless weights.
    good = covered & ~_degenerate(clip)[np.maximum(tid, 0)]
    np.testing.assert_allclose(bary[good].sum(-1), 1.0, atol=1e-4)
    assert (bary[good] >= -1e-4).all()
    assert np.isfinite(depth).all()
    assert ((depth[covered] >= -1e-6) & (depth[covered] <= 1.0 + 1e-6)).all()
    assert (depth[~covered] == 0.0).all() and (bary[~covered] == 0.0).all()


@hypothesis.given(
    shape=st.sampled_from([(6,), (6, 3), (6, 5), (2, 6, 2)]),
    tri_dtype=st.sampled_from([np.int32, np.int64, np.float32]),
    tri_shape=st.sampled_from([(4, 3), (4, 2), (12,)]),
)
def test_rasterize_refuses_wrong_shapes_and_dtypes(
    shape: tuple[int, ...], tri_dtype: type, tri_shape: tuple[int, ...]
) -> None:
    tris = np.resize(TRIANGLES.ravel(), tri_shape).astype(tri_dtype)
    with pytest.raises(ValueError, match=r"^(clip_positions|triangles) must"):
        unhooked(raster.rasterize)(
            jnp.ones(shape, jnp.float32), tris, resolution=(4, 4)
        )


# ----------------------------------------------------------------------------------
# Tone mapping and display

CURVES = sorted(tonemap.TONEMAPPERS)
# One program per (curve, shape): the display path, jitted as a user would.
_display = jax.jit(tonemap.display, static_argnames=("method", "bit_depth"))
_tonemap = jax.jit(tonemap.tonemap, static_argnames=("method",))


@hypothesis.given(
    hdr=st.sampled_from([(4, 3), (2, 2, 4)]).flatmap(
        lambda s: arrays(s, non_finite=True)
    ),
    method=st.sampled_from(CURVES),
)
def test_display_gives_codes_and_flags_nan(hdr: np.ndarray, method: str) -> None:
    codes = np.asarray(_display(jnp.asarray(hdr), method=method))
    assert codes.shape == hdr.shape and codes.dtype == np.uint8
    nan = np.isnan(hdr[..., :3]).any(-1)
    magenta = [255, 0, 255, 255][: hdr.shape[-1]]
    assert (codes[nan] == magenta).all()
    # Grey light: +inf and huge values are as bright as the curve goes, never
    # darker than a grey of 1 (a light of 1e20 is not black).
    grey = np.repeat(hdr[..., :1], 3, axis=-1)
    grey_codes = np.asarray(_display(jnp.asarray(grey), method=method))
    bright = grey[..., 0] >= 1.0
    reference = np.asarray(_display(jnp.ones((1, 3), jnp.float32), method=method))[0]
    assert (grey_codes[bright] >= reference).all()
    y = np.asarray(_tonemap(jnp.asarray(hdr), method=method))[..., :3]
    np.testing.assert_array_equal(np.isnan(y[~nan]), False)
    assert ((y[~nan] >= 0.0) & (y[~nan] <= 1.0)).all()


@hypothesis.given(shape=st.sampled_from([(), (2,), (4, 2), (4, 5)]))
def test_display_refuses_other_channel_counts(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match=r"^hdr must"):
        unhooked(tonemap.display)(jnp.ones(shape, jnp.float32))


# ----------------------------------------------------------------------------------
# Cameras: a ValueError or a finite matrix eagerly; a finite matrix under jit

# Camera parameters within 1e30: an orthographic extent such as far - near of
# values beyond the float range is not representable.
SCALAR = st.one_of(
    st.floats(-4.0, 4.0, width=32),
    st.sampled_from([v for v in EDGE_VALUES if abs(v) <= 1.1e30]),
)
# Points within 1e30 of the origin: a view matrix's translation, -s . eye, of an eye
# beyond the float range is not representable.
VECTOR = hnp.arrays(np.float32, (3,), elements=SCALAR)
_look_at = jax.jit(raster.look_at)
_perspective = jax.jit(raster.perspective)
_orthographic = jax.jit(raster.orthographic)


def _degenerate_vectors() -> st.SearchStrategy[tuple[np.ndarray, ...]]:
    """(eye, target, up), often with eye == target or up parallel to the view."""

    def build(e, t, u, kind):
        if kind == "same":
            t = e.copy()
        elif kind == "parallel":
            u = t * np.float32(0.5) - e * np.float32(0.5)  # no overflow
        elif kind == "zero-up":
            u = np.zeros(3, np.float32)
        return e, t, u

    return st.builds(
        build,
        VECTOR,
        VECTOR,
        VECTOR,
        st.sampled_from(["free", "same", "parallel", "zero-up"]),
    )


def _eager_or_refused(fn, *args) -> None:
    try:
        m = np.asarray(fn(*args))
    except ValueError as error:
        assert re.match(r"^[a-z_ -]+ must", str(error)), str(error)
        return
    assert np.isfinite(m).all()


@hypothesis.given(vectors=_degenerate_vectors())
def test_look_at_is_finite_or_refused(vectors: tuple[np.ndarray, ...]) -> None:
    eye, target, up = (jnp.asarray(v) for v in vectors)
    _eager_or_refused(raster.look_at, eye, target, up)
    assert np.isfinite(np.asarray(_look_at(eye, target, up))).all()


@hypothesis.given(args=st.tuples(SCALAR, SCALAR, SCALAR, SCALAR))
def test_perspective_is_finite_or_refused(args: tuple[float, ...]) -> None:
    values = [jnp.float32(a) for a in args]
    _eager_or_refused(raster.perspective, *values)
    assert np.isfinite(np.asarray(_perspective(*values))).all()


@hypothesis.given(args=st.tuples(*[SCALAR] * 6))
def test_orthographic_is_finite_or_refused(args: tuple[float, ...]) -> None:
    values = [jnp.float32(a) for a in args]
    _eager_or_refused(raster.orthographic, *values)
    assert np.isfinite(np.asarray(_orthographic(*values))).all()


# ----------------------------------------------------------------------------------
# The BRDF: unit, zero, NaN and wrong-length directions; materials at their ends


def _direction() -> st.SearchStrategy[np.ndarray]:
    """A unit vector (often grazing), zero, NaN, or one of another length."""
    angles = st.tuples(
        st.sampled_from([0.0, 1e-7, 1e-3, 0.5, 1.0]).flatmap(
            lambda c: st.just(c) | st.floats(-1.0, 1.0)
        ),
        st.floats(0.0, 2.0 * np.pi),
    )

    def unit(cos_phi: tuple[float, float]) -> np.ndarray:
        c, phi = cos_phi
        s = np.sqrt(max(0.0, 1.0 - c * c))
        return np.array([s * np.cos(phi), s * np.sin(phi), c], np.float32)

    return st.one_of(
        angles.map(unit),
        st.just(np.zeros(3, np.float32)),
        st.just(np.full(3, np.nan, np.float32)),
        st.tuples(angles.map(unit), st.sampled_from([2.0, 10.0, 0.5])).map(
            lambda t: (t[0] * np.float32(t[1])).astype(np.float32)
        ),
    )


_evaluate = jax.jit(brdf.evaluate)


@hypothesis.given(
    n=_direction(),
    v=_direction(),
    l=_direction(),
    roughness=st.sampled_from([0.0, 1e-4, 0.03, 0.5, 1.0]),
    metallic=st.sampled_from([0.0, 0.5, 1.0]),
    base=st.sampled_from([0.0, 0.5, 1.0]),
)
def test_evaluate_is_finite_nan_or_refused(n, v, l, roughness, metallic, base):
    m = brdf.MetallicRoughnessMaterial(
        base_color=jnp.full(3, base, jnp.float32),
        metallic=jnp.float32(metallic),
        perceptual_roughness=jnp.float32(roughness),
    )
    dirs = [jnp.asarray(d) for d in (n, v, l)]
    lengths = [float(np.linalg.norm(d)) for d in (n, v, l)]
    has_nan = any(np.isnan(d).any() for d in (n, v, l))
    # 4e-3: brdf's documented length tolerance for concrete directions (its docstring).
    wrong = any(abs(x - 1.0) > 4e-3 and x != 0.0 for x in lengths if x == x)
    try:
        f = np.asarray(brdf.evaluate(m, *dirs))
    except ValueError as error:
        assert wrong and re.match(r"^[nvl] must be a unit vector", str(error))
    else:
        assert not wrong
        assert np.isnan(f).all() if has_nan else np.isfinite(f).all()
    # Under jit nothing is checked; finite directions give finite values.
    g = np.asarray(_evaluate(m, *dirs))
    assert np.isnan(g).all() if has_nan else np.isfinite(g).all()


def test_the_hypothesis_profile_is_deterministic_and_bounded(
    pytestconfig: pytest.Config,
) -> None:
    # tests/conftest.py: the same examples on every machine and run, a bounded number
    # of them, and no timing-based failure (STYLE.md section 7, a CI run is not flaky).
    if pytestconfig.getoption("hypothesis_profile") not in (None, "jaxpbr"):
        pytest.skip("another hypothesis profile was asked for")
    profile = hypothesis.settings.default
    assert profile.derandomize and profile.database is None
    assert profile.max_examples == int(os.environ.get("JAXPBR_FUZZ_EXAMPLES", "40"))
    assert profile.deadline is None
    assert hypothesis.HealthCheck.too_slow in profile.suppress_health_check
