"""Tests of jaxpbr.envmap: mappings, lookups, conversions, solid angles, sampling.

Interpolation tolerances are derived, not tuned: tensor-product linear
interpolation on a grid of spacings (h_x, h_y) errs by at most (h_x^2 max|g_xx| +
h_y^2 max|g_yy|) / 8 for a smooth g (the one-dimensional bound h^2 max|g''| / 8
applied per axis); the second derivatives of the test function along the map's
parameters are measured in float64 by finite differences on a fine grid. The cube
map's copied border texels add at most (their measured displacement) x max|grad g|.
Monte Carlo checks use the exact variance of the estimator (computed from the
texel tables) and MONTE_CARLO_SIGMAS standard errors; chi-square tests use the
suite's one test, tests/_chi_square.py (pool bins below 5 expected, significance
1e-3). All keys
are fixed. Calls go through ``jax.jit`` (eager dispatch would compile every
primitive again per shape).
"""

from __future__ import annotations

import functools
import itertools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxtyping
import numpy as np
import pytest
from _chi_square import CHI2_NUM_SAMPLES, assert_chi2
from _shared_data import HDR_MAPS, hdr_map_params
from _tolerances import atol, monte_carlo_atol, rtol, transform_rtol
from jax.test_util import check_grads

from jaxpbr import color, demo, envmap, io, sampling
from jaxpbr.envmap import _lookup, _mappings, _texels

# The smallest real map of the shared data (512 x 256) but the synthetic spot map,
# whose 3 lit texels make a single chi-square bin; without the shared data, the map
# the package ships (256 x 128).
_SAMPLED_MAPS = sorted(
    (p for p in HDR_MAPS if "spot" not in p.stem.lower()),
    key=lambda p: p.stat().st_size,
)[:1]

MC_NUM_SAMPLES = 100_000

# A round trip (direction -> map coordinates -> direction, or back) chains two
# closed forms of ~20 float32 operations each, with atan2 and a square root in them:
# ten times the closed-form tolerance of either.
ROUND_TRIP = 10

# Rounding slack added to a derived interpolation bound: a few dozen float32 ulps of
# values of order one (the lookups do ~20 operations per result).
ROUNDING_SLACK = {np.dtype(np.float32): 1e-5, np.dtype(np.float64): 1e-12}

lookup_equirect = jax.jit(envmap.lookup_equirect)
lookup_cube = jax.jit(envmap.lookup_cube)
lookup_cube_trilinear = jax.jit(envmap.lookup_cube_trilinear)
equirect_to_cube = jax.jit(envmap.equirect_to_cube, static_argnames="size")
cube_to_equirect = jax.jit(envmap.cube_to_equirect, static_argnames="height")
environment_distribution = jax.jit(envmap.environment_distribution)
sample_environment = jax.jit(envmap.sample_environment)
pdf_environment = jax.jit(envmap.pdf_environment)
make_cube_map = jax.jit(envmap.make_cube_map)
build_cube_mips = jax.jit(envmap.build_cube_mips, static_argnames="num_levels")
sample_uniform_sphere = jax.jit(sampling.sample_uniform_sphere)
direction_to_cube = jax.jit(envmap.direction_to_cube)
cube_to_direction = jax.jit(envmap.cube_to_direction)
direction_to_equirect_uv = jax.jit(envmap.direction_to_equirect_uv)
equirect_uv_to_direction = jax.jit(envmap.equirect_uv_to_direction)


# --------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------


def smooth(d: np.ndarray) -> np.ndarray:
    """A smooth RGB function of direction (unit d), float64, values in ~[0.3, 2]."""
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack(
        [1.0 + 0.5 * x + 0.25 * y * z, 1.0 - 0.3 * y + 0.2 * x * x, 1.2 + 0.4 * z * x],
        axis=-1,
    )


def spherical(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    theta, phi = np.broadcast_arrays(theta, phi)
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), np.cos(theta), s * np.sin(phi)], axis=-1)


def random_directions(seed: int, num: int) -> np.ndarray:
    d = np.random.default_rng(seed).normal(size=(num, 3))
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def equirect_bound(height: int) -> float:
    """Bilinear error bound of ``smooth`` on a (height, 2 height) map."""
    # g(phi, theta) over theta in [-h, pi + h] (the extension across the poles is
    # f on the opposite meridian, smooth), second differences with step 1e-3.
    step = 1e-3
    theta = np.linspace(-0.2, math.pi + 0.2, 241)[:, None]
    phi = np.linspace(-math.pi, math.pi, 241)[None, :]

    def g(t: np.ndarray, p: np.ndarray) -> np.ndarray:
        return smooth(spherical(t, p))

    g_pp = (g(theta, phi + step) - 2 * g(theta, phi) + g(theta, phi - step)) / step**2
    g_tt = (g(theta + step, phi) - 2 * g(theta, phi) + g(theta - step, phi)) / step**2
    h_theta = math.pi / height
    h_phi = 2.0 * math.pi / (2 * height)
    return float(
        (h_phi**2 * np.abs(g_pp).max() + h_theta**2 * np.abs(g_tt).max()) / 8.0
    )


def _face_plane_points(face: int, s: np.ndarray, t: np.ndarray) -> np.ndarray:
    n, sv, tv = _mappings._FACE_FRAMES[face]
    sc, tc = 2 * s - 1, 2 * t - 1
    return n + sc[..., None] * sv + tc[..., None] * tv


@functools.cache
def cube_derivative_bounds() -> tuple[float, float]:
    """max |g_ss| + max |g_tt| and max |grad_(s,t) g| of ``smooth`` on the faces.

    Over the faces extended to (s, t) in [-0.1, 1.1]^2 (the border texels' range),
    by float64 finite differences.
    """
    step = 1e-4
    grid = np.linspace(-0.1, 1.1, 121)
    t, s = np.meshgrid(grid, grid, indexing="ij")
    g_ss = g_tt = grad = 0.0
    for face in range(6):

        def g(ss: np.ndarray, tt: np.ndarray, face: int = face) -> np.ndarray:
            return smooth(_face_plane_points(face, ss, tt))

        g0 = g(s, t)
        g_ss = max(g_ss, np.abs(g(s + step, t) - 2 * g0 + g(s - step, t)).max())
        g_tt = max(g_tt, np.abs(g(s, t + step) - 2 * g0 + g(s, t - step)).max())
        ds = (g(s + step, t) - g(s - step, t)) / (2 * step)
        dt = (g(s, t + step) - g(s, t - step)) / (2 * step)
        grad = max(grad, np.sqrt(ds**2 + dt**2).max())
    return float((g_ss + g_tt) / step**2), float(grad)


def cube_interior_bound(size: int) -> float:
    """Plain bilinear bound of ``smooth`` on faces of ``size`` texels."""
    second, _ = cube_derivative_bounds()
    return second / (8.0 * size * size)


def cube_bound(size: int) -> float:
    """Error bound of the seamless cube lookup of ``smooth`` at face size ``size``.

    The bilinear bound plus the copied border's displacement (measured from the
    border tables) times max |grad_(s,t) g|.
    """
    _, grad = cube_derivative_bounds()
    return cube_interior_bound(size) + grad * border_displacement(size)


@functools.cache
def border_displacement(size: int) -> float:
    """Error weight of the copied border, in (s, t) units, for ``size >= 2``.

    An edge border texel stands in for its virtual centre with the value of a
    neighbouring texel centre up to ``edge`` away (measured on the face's extended
    plane); a corner border texel is the mean of three texels up to ``corner``
    away. A lookup gives edge border texels a total weight <= 1 and a corner one a
    weight <= 1/4 (it is read only within half a texel of the corner), so the
    border adds at most ``(edge + corner / 4) max |grad g|``.
    """
    source, corner_position, corner_sources = _lookup._border_sources(size)
    p = size + 2
    centres = _texels._np_cube_directions(size).reshape(-1, 3)
    c = (np.arange(-1, size + 1) + 0.5) / size
    t, s = np.meshgrid(c, c, indexing="ij")
    corners = dict(zip(corner_position.tolist(), corner_sources, strict=True))
    edge = corner = 0.0
    for face in range(6):
        n, sv, tv = _mappings._FACE_FRAMES[face]
        for i in range(p):
            for j in range(p):
                if 0 < i < p - 1 and 0 < j < p - 1:
                    continue
                k = (face * p + i) * p + j
                for src in corners.get(k, [source[k]]):
                    q = centres[src] / np.dot(centres[src], n)
                    dist = math.hypot(
                        0.5 * (np.dot(q, sv) + 1) - s[i, j],
                        0.5 * (np.dot(q, tv) + 1) - t[i, j],
                    )
                    if k in corners:
                        corner = max(corner, dist)
                    else:
                        edge = max(edge, dist)
    return edge + corner / 4.0


def equirect_image(height: int, dtype: type = np.float32) -> jax.Array:
    return jnp.asarray(smooth(_texels._np_equirect_directions(height)), dtype)


def cube_faces(size: int, dtype: type = np.float32) -> jax.Array:
    return jnp.asarray(smooth(_texels._np_cube_directions(size)), dtype)


def texel_of(directions: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(row, column) of each direction in a (height, 2 height) map, float64."""
    d = np.asarray(directions, np.float64)
    theta = np.arccos(np.clip(d[..., 1] / np.linalg.norm(d, axis=-1), -1, 1))
    phi = np.arctan2(d[..., 2], d[..., 0])
    u = np.mod(0.5 + phi / (2 * math.pi), 1.0)
    row = np.clip(np.floor(theta / math.pi * height), 0, height - 1).astype(int)
    col = np.clip(np.floor(u * 2 * height), 0, 2 * height - 1).astype(int)
    return row, col


def synthetic_environment(height: int, seed: int = 0) -> np.ndarray:
    """A smooth sky plus a bright 'sun' texel and a black band, float64."""
    image = smooth(_texels._np_equirect_directions(height))
    image *= np.random.default_rng(seed).uniform(0.5, 1.5, size=image.shape)
    image[height // 4, height // 3] = [40.0, 30.0, 20.0]
    image[-1] = 0.0
    return image


# --------------------------------------------------------------------------------
# Mappings
# --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("direction", "uv"),
    [
        # Hand derivation from u = 1/2 + atan2(z, x) / (2 pi), v = theta / pi.
        ([1.0, 0.0, 0.0], [0.5, 0.5]),
        ([0.0, 0.0, 1.0], [0.75, 0.5]),
        ([0.0, 0.0, -1.0], [0.25, 0.5]),
        ([-1.0, 0.0, 0.0], [0.0, 0.5]),
        ([0.0, 1.0, 0.0], [0.5, 0.0]),
        ([0.0, -1.0, 0.0], [0.5, 1.0]),
        ([0.0, 3.0, 3.0], [0.75, 0.25]),
    ],
)
def test_equirect_uv_of_known_directions(
    direction: list[float], uv: list[float]
) -> None:
    got = direction_to_equirect_uv(jnp.array(direction))
    np.testing.assert_allclose(got, uv, atol=atol(got))


def test_equirect_round_trips(float_dtype: type) -> None:
    d = jnp.asarray(random_directions(1, 1000), float_dtype)
    uv = direction_to_equirect_uv(d)
    assert uv.dtype == float_dtype
    assert bool(((uv >= 0) & (uv < 1.0 + 1e-15)).all())
    back = equirect_uv_to_direction(uv)
    assert back.dtype == float_dtype
    np.testing.assert_allclose(back, d, atol=ROUND_TRIP * atol(d))
    np.testing.assert_allclose(
        direction_to_equirect_uv(back), uv, atol=ROUND_TRIP * atol(d)
    )


# The OpenGL 4.6 table 8.19, written out independently of the module: per face,
# (s_c, t_c, m_a) as functions of the direction.
OPENGL_TABLE = [
    lambda x, y, z: (-z, -y, x),
    lambda x, y, z: (z, -y, x),
    lambda x, y, z: (x, z, y),
    lambda x, y, z: (x, -z, y),
    lambda x, y, z: (x, -y, z),
    lambda x, y, z: (-x, -y, z),
]


def test_cube_mapping_matches_opengl_table() -> None:
    d = random_directions(2, 3000)
    face, s, t = (np.asarray(a) for a in direction_to_cube(jnp.asarray(d)))
    major = np.argmax(np.abs(d), axis=-1)
    np.testing.assert_array_equal(face // 2, major)
    np.testing.assert_array_equal(face % 2, (d[np.arange(len(d)), major] < 0))
    for f in range(6):
        sel = face == f
        sc, tc, ma = OPENGL_TABLE[f](*d[sel].T)
        # A float32 division and a multiply-add on values of order one: ATOL.
        np.testing.assert_allclose(
            s[sel], 0.5 * (sc / np.abs(ma) + 1), atol=atol(np.float32)
        )
        np.testing.assert_allclose(
            t[sel], 0.5 * (tc / np.abs(ma) + 1), atol=atol(np.float32)
        )


@pytest.mark.parametrize(
    ("face", "centre", "first_texel_corner"),
    [
        # Face centre = major axis; (s, t) = (0, 0) is N - S - T (hand derivation).
        (0, [1, 0, 0], [1, 1, 1]),
        (1, [-1, 0, 0], [-1, 1, -1]),
        (2, [0, 1, 0], [-1, 1, -1]),
        (3, [0, -1, 0], [-1, -1, 1]),
        (4, [0, 0, 1], [-1, 1, 1]),
        (5, [0, 0, -1], [1, 1, -1]),
    ],
)
def test_cube_face_orientation(
    face: int, centre: list[int], first_texel_corner: list[int]
) -> None:
    # Face centres are +-1 and 0 (exact through the normalisation): under 1 ulp of 1.
    np.testing.assert_allclose(cube_to_direction(face, 0.5, 0.5), centre, atol=1e-7)
    want = np.asarray(first_texel_corner) / math.sqrt(3.0)
    np.testing.assert_allclose(
        cube_to_direction(face, 0.0, 0.0), want, atol=atol(np.float32)
    )


def test_cube_round_trips(float_dtype: type) -> None:
    d = jnp.asarray(random_directions(3, 1000), float_dtype)
    face, s, t = direction_to_cube(d)
    assert face.dtype == jnp.int32 and s.dtype == float_dtype
    back = cube_to_direction(face, s, t)
    assert back.dtype == float_dtype
    np.testing.assert_allclose(back, d, atol=ROUND_TRIP * atol(d))
    rng = np.random.default_rng(4)
    f = jnp.asarray(rng.integers(0, 6, 500))
    s0, t0 = (jnp.asarray(rng.uniform(0.01, 0.99, 500), float_dtype) for _ in "st")
    f1, s1, t1 = direction_to_cube(cube_to_direction(f, s0, t0))
    np.testing.assert_array_equal(f1, f)
    np.testing.assert_allclose(s1, s0, atol=ROUND_TRIP * atol(s0))
    np.testing.assert_allclose(t1, t0, atol=ROUND_TRIP * atol(t0))


def test_texel_directions_are_texel_centres() -> None:
    size, height = 3, 4
    d = envmap.cube_texel_directions(size)
    face, s, t = direction_to_cube(d)
    # Texel centres through float32 closed forms of a few operations: ATOL.
    np.testing.assert_array_equal(face, np.arange(6)[:, None, None] + 0 * d[..., 0])
    centres = (np.arange(size) + 0.5) / size
    np.testing.assert_allclose(
        s, np.broadcast_to(centres, s.shape), atol=atol(np.float32)
    )
    np.testing.assert_allclose(
        t, np.broadcast_to(centres[:, None], t.shape), atol=atol(np.float32)
    )
    uv = direction_to_equirect_uv(envmap.equirect_texel_directions(height))
    np.testing.assert_allclose(
        uv[0, :, 0], (np.arange(8) + 0.5) / 8, atol=atol(np.float32)
    )
    np.testing.assert_allclose(
        uv[:, 0, 1], (np.arange(4) + 0.5) / 4, atol=atol(np.float32)
    )


def test_mapping_gradients_are_finite_at_poles_and_zero() -> None:
    for d in ([0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 0.0]):
        g = jax.jit(jax.jacfwd(envmap.direction_to_equirect_uv))(jnp.array(d))
        assert bool(jnp.isfinite(g).all()), d
        g = jax.jit(jax.jacfwd(lambda x: jnp.stack(envmap.direction_to_cube(x)[1:])))(
            jnp.array(d)
        )
        assert bool(jnp.isfinite(g).all()), d


# --------------------------------------------------------------------------------
# Solid angles
# --------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [1, 3, 16, 128])
def test_cube_solid_angles_sum_to_four_pi(size: int, float_dtype: type) -> None:
    omega = envmap.cube_texel_solid_angles(size, dtype=float_dtype)
    assert omega.shape == (6, size, size) and omega.dtype == float_dtype
    assert bool((omega > 0).all())
    total = float(np.sum(np.asarray(omega, np.float64)))
    # Each texel is rounded once from float64: the sum errs by <= n eps / 2 * 4 pi.
    np.testing.assert_allclose(total, 4 * math.pi, rtol=rtol(omega))


@pytest.mark.parametrize("height", [1, 4, 256])
def test_equirect_solid_angles_sum_to_four_pi(height: int, float_dtype: type) -> None:
    omega = envmap.equirect_texel_solid_angles(height, dtype=float_dtype)
    assert omega.shape == (height, 2 * height) and omega.dtype == float_dtype
    total = float(np.sum(np.asarray(omega, np.float64)))
    np.testing.assert_allclose(total, 4 * math.pi, rtol=rtol(omega))


def test_cube_solid_angles_match_quadrature() -> None:
    # Reference: float64 Gauss-Legendre (24 nodes per axis) of the area element
    # (1 + a^2 + b^2)^(-3/2) over each texel of a 4x4 face.
    size = 4
    x, w = np.polynomial.legendre.leggauss(24)
    edges = np.linspace(-1, 1, size + 1)
    want = np.empty((size, size))
    for i in range(size):
        for j in range(size):
            a = 0.5 * (edges[j] + edges[j + 1]) + 0.5 * (edges[j + 1] - edges[j]) * x
            b = 0.5 * (edges[i] + edges[i + 1]) + 0.5 * (edges[i + 1] - edges[i]) * x
            f = (1 + a[None, :] ** 2 + b[:, None] ** 2) ** -1.5
            want[i, j] = (w[:, None] * w[None, :] * f).sum() * (1 / size) ** 2
    with jax.enable_x64(True):
        got = envmap.cube_texel_solid_angles(size, dtype=jnp.float64)
        np.testing.assert_allclose(got[2], want, rtol=rtol(np.float64))


def test_solid_angles_agree_with_monte_carlo() -> None:
    # Uniform directions fall into each texel with probability omega / (4 pi).
    d = np.asarray(
        sample_uniform_sphere(
            sampling.uniform_2d(jax.random.key(5), (CHI2_NUM_SAMPLES,))
        )
    )
    size = 4
    face, s, t = (np.asarray(a) for a in direction_to_cube(jnp.asarray(d)))
    idx = (face * size + np.minimum((t * size).astype(int), size - 1)) * size
    idx += np.minimum((s * size).astype(int), size - 1)
    observed = np.bincount(idx, minlength=6 * size * size)
    omega = np.asarray(envmap.cube_texel_solid_angles(size), np.float64)
    assert_chi2(observed, len(d) * omega.ravel() / (4 * math.pi))
    height = 4
    row, col = texel_of(d, height)
    observed = np.bincount(row * 2 * height + col, minlength=2 * height * height)
    omega = np.asarray(envmap.equirect_texel_solid_angles(height), np.float64)
    assert_chi2(observed, len(d) * omega.ravel() / (4 * math.pi))


# --------------------------------------------------------------------------------
# Equirectangular lookups
# --------------------------------------------------------------------------------


def test_equirect_lookup_reads_texel_centres_and_constants(float_dtype: type) -> None:
    height = 4
    image = jnp.asarray(
        np.random.default_rng(6).uniform(0, 2, (height, 2 * height, 3)), float_dtype
    )
    got = lookup_equirect(
        image, envmap.equirect_texel_directions(height, dtype=float_dtype)
    )
    assert got.dtype == float_dtype
    np.testing.assert_allclose(got, image, atol=ROUND_TRIP * atol(image))
    constant = jnp.full((height, 2 * height, 2), 0.7, float_dtype)
    d = jnp.asarray(random_directions(7, 500), float_dtype)
    np.testing.assert_array_equal(lookup_equirect(constant, d), 0.7 + 0 * d[..., :2])


def test_equirect_lookup_wraps_and_crosses_poles() -> None:
    with jax.enable_x64(True):
        height = 8
        image = jnp.asarray(
            np.random.default_rng(8).uniform(0, 1, (height, 2 * height, 1))
        )
        eps = 1e-9
        # Across u = 0 (the -x meridian).
        for theta in np.linspace(0.1, 3.0, 7):
            a = spherical(np.array(theta), np.array(math.pi - eps))
            b = spherical(np.array(theta), np.array(-math.pi + eps))
            diff = lookup_equirect(image, jnp.asarray(a)) - lookup_equirect(
                image, jnp.asarray(b)
            )
            assert abs(float(diff[0])) < 1e-6
        # Over each pole along a meridian: theta = +-eps on opposite sides.
        for phi in np.linspace(-3.0, 3.0, 9):
            for pole in (0.0, math.pi):
                a = spherical(np.array(pole + eps), np.array(phi))
                b = spherical(np.array(abs(pole - eps)), np.array(phi + math.pi))
                diff = lookup_equirect(image, jnp.asarray(a)) - lookup_equirect(
                    image, jnp.asarray(b)
                )
                assert abs(float(diff[0])) < 1e-6, (phi, pole)


def test_equirect_lookup_of_smooth_function_within_bound() -> None:
    height = 16
    image = equirect_image(height)
    d = random_directions(9, 4000)
    err = np.abs(
        np.asarray(lookup_equirect(image, jnp.asarray(d, jnp.float32))) - smooth(d)
    )
    bound = equirect_bound(height) + ROUNDING_SLACK[np.dtype(np.float32)]
    assert err.max() <= bound, (err.max(), bound)


# --------------------------------------------------------------------------------
# Conversions
# --------------------------------------------------------------------------------


def test_conversions_of_constants_are_exact(float_dtype: type) -> None:
    image = jnp.full((8, 16, 3), 1.0 / 3.0, float_dtype)
    faces = equirect_to_cube(image, size=5)
    assert faces.shape == (6, 5, 5, 3) and faces.dtype == float_dtype
    np.testing.assert_array_equal(faces, jnp.full_like(faces, 1.0 / 3.0))
    back = cube_to_equirect(faces, height=7)
    assert back.shape == (7, 14, 3) and back.dtype == float_dtype
    np.testing.assert_array_equal(back, jnp.full_like(back, 1.0 / 3.0))


def test_conversion_round_trips_of_smooth_function() -> None:
    height, size = 32, 16
    e_bound = equirect_bound(height) + ROUNDING_SLACK[np.dtype(np.float32)]
    c_bound = cube_bound(size) + ROUNDING_SLACK[np.dtype(np.float32)]
    faces = equirect_to_cube(equirect_image(height), size=size)
    err_cube = np.abs(np.asarray(faces) - smooth(_texels._np_cube_directions(size)))
    assert err_cube.max() <= e_bound, (err_cube.max(), e_bound)
    image = cube_to_equirect(cube_faces(size), height=height)
    err_equi = np.abs(
        np.asarray(image) - smooth(_texels._np_equirect_directions(height))
    )
    assert err_equi.max() <= c_bound, (err_equi.max(), c_bound)
    # Both ways: the lookups are convex combinations, so the bounds add.
    round_trip = cube_to_equirect(faces, height=height)
    err_rt = np.abs(
        np.asarray(round_trip) - smooth(_texels._np_equirect_directions(height))
    )
    assert err_rt.max() <= e_bound + c_bound, (err_rt.max(), e_bound + c_bound)


# --------------------------------------------------------------------------------
# Cube maps: seams, mips, trilinear
# --------------------------------------------------------------------------------


def _edge_points(num: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """For every face edge: edge points, and unit steps across it (in, out)."""
    out = []
    b = np.linspace(0.02, 0.98, num)
    for face in range(6):
        n, sv, tv = _mappings._FACE_FRAMES[face]
        for fixed, axis in ((0.0, "s"), (1.0, "s"), (0.0, "t"), (1.0, "t")):
            s, t = (np.full(num, fixed), b) if axis == "s" else (b, np.full(num, fixed))
            p = _face_plane_points(face, s, t)
            inward = (sv if axis == "s" else tv) * (1.0 if fixed == 0.0 else -1.0)
            out.append((p, inward, n))
    return out


def test_cube_lookup_is_seamless_across_edges_and_corners(x64: None) -> None:
    del x64
    size = 8
    faces = jnp.asarray(
        np.random.default_rng(10).uniform(0, 1, (6, size, size, 2)), jnp.float64
    )
    cube = make_cube_map(faces)
    eps = 1e-9
    # Lipschitz bound of a bilinear lookup: texel differences <= 1 over half a face
    # coordinate unit 1 / size in s, and d s / d(direction) <= 1 on the face plane.
    lip = 2.0 * size
    for p, inward, _ in _edge_points(9):
        a = lookup_cube(cube, jnp.asarray(p + eps * inward))
        b = lookup_cube(cube, jnp.asarray(p - eps * inward))
        assert float(jnp.abs(a - b).max()) <= lip * 2 * eps * 10, float(
            jnp.abs(a - b).max()
        )
    for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
        values = [
            lookup_cube(cube, jnp.asarray(corner + eps * corner * np.eye(3)[k]))
            for k in range(3)
        ]
        for v in values[1:]:
            assert float(jnp.abs(v - values[0]).max()) <= lip * 4 * eps * 10


def test_cube_lookup_of_smooth_function_within_bound() -> None:
    size = 8
    cube = make_cube_map(cube_faces(size))
    d = random_directions(11, 4000)
    # Also directions right at the edges and corners, where the border is used.
    edge = np.concatenate([p for p, _, _ in _edge_points(17)])
    d = np.concatenate(
        [d, edge, np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)]
    )
    err = np.abs(np.asarray(lookup_cube(cube, jnp.asarray(d, jnp.float32))) - smooth(d))
    bound = cube_bound(size) + ROUNDING_SLACK[np.dtype(np.float32)]
    assert err.max() <= bound, (err.max(), bound)
    # The face interior, away from the border, obeys the plain bilinear bound.
    _face, s, t = (np.asarray(a) for a in direction_to_cube(jnp.asarray(d)))
    inner = (np.minimum(s, t) > 0.5 / size) & (np.maximum(s, t) < 1 - 0.5 / size)
    interior = cube_interior_bound(size) + ROUNDING_SLACK[np.dtype(np.float32)]
    assert err[inner].max() <= interior, (err[inner].max(), interior)


def test_border_displacement_is_small() -> None:
    # Edge texels are copied from about half a texel away, corners average texels
    # up to sqrt(2) texels away: measured (0.5 + sqrt(2) / 4 + O(1 / size)) / size.
    for size in (8, 32):
        assert border_displacement(size) <= 1.0 / size


def test_mip_chain(float_dtype: type) -> None:
    faces = jnp.asarray(
        np.random.default_rng(12).uniform(0, 1, (6, 8, 8, 3)), float_dtype
    )
    levels = build_cube_mips(faces)
    assert [lv.shape for lv in levels] == [(6, n, n, 3) for n in (8, 4, 2, 1)]
    assert all(lv.dtype == float_dtype for lv in levels)
    for fine, coarse in itertools.pairwise(levels):
        f = np.asarray(fine, np.float64)
        want = 0.25 * (
            f[:, ::2, ::2] + f[:, 1::2, ::2] + f[:, ::2, 1::2] + f[:, 1::2, 1::2]
        )
        np.testing.assert_allclose(coarse, want, rtol=rtol(coarse))
    constant = build_cube_mips(jnp.full((6, 4, 4, 1), 0.3, float_dtype))
    for lv in constant:
        np.testing.assert_array_equal(lv, jnp.full_like(lv, 0.3))
    assert len(build_cube_mips(faces, num_levels=2)) == 2
    with pytest.raises(ValueError, match="power-of-two"):
        build_cube_mips(jnp.ones((6, 6, 6, 3)))
    with pytest.raises(ValueError, match="cannot be halved"):
        build_cube_mips(jnp.ones((6, 6, 6, 3)), num_levels=3)
    with pytest.raises(ValueError, match="must have size"):
        make_cube_map([jnp.ones((6, 4, 4, 3)), jnp.ones((6, 3, 3, 3))])


def test_trilinear_lookup() -> None:
    faces = jnp.asarray(
        np.random.default_rng(13).uniform(0, 1, (6, 8, 8, 3)), jnp.float32
    )
    levels = build_cube_mips(faces)
    cube = make_cube_map(levels)
    d = jnp.asarray(random_directions(14, 300), jnp.float32)
    # Level 0 alone, to float32 rounding: the two are separately compiled programs,
    # which XLA may contract (fused multiply-add) differently.
    np.testing.assert_allclose(
        lookup_cube_trilinear(cube, d, 0.0), lookup_cube(cube, d), rtol=4e-7
    )
    per_level = [lookup_cube(make_cube_map(lv), d) for lv in levels]
    for m, want in enumerate(per_level):
        np.testing.assert_allclose(
            lookup_cube_trilinear(cube, d, float(m)), want, atol=atol(want)
        )
    mixed = lookup_cube_trilinear(cube, d, 1.25)
    # 0.75 a + 0.25 b of float32 lookups: two products and a sum more, 4 x ATOL.
    np.testing.assert_allclose(
        mixed, 0.75 * per_level[1] + 0.25 * per_level[2], atol=4 * atol(mixed)
    )
    # Clamped outside [0, num_levels - 1] (to rounding, as at level 0 above);
    # per-direction levels broadcast.
    for level, want in ((9.0, per_level[-1]), (-1.0, per_level[0])):
        np.testing.assert_allclose(
            lookup_cube_trilinear(cube, d, level), want, rtol=4e-7
        )
    levels_per_d = jnp.linspace(0.0, 3.0, d.shape[0])
    got = lookup_cube_trilinear(cube, d, levels_per_d)
    one_by_one = jax.jit(jax.vmap(lambda x, lv: lookup_cube_trilinear(cube, x, lv)))(
        d, levels_per_d
    )
    np.testing.assert_allclose(got, one_by_one, atol=atol(got))
    constant = make_cube_map(build_cube_mips(jnp.full((6, 4, 4, 3), 0.9)))
    np.testing.assert_array_equal(
        lookup_cube_trilinear(constant, d, levels_per_d), jnp.full((300, 3), 0.9)
    )


# --------------------------------------------------------------------------------
# Importance sampling
# --------------------------------------------------------------------------------


def test_pdf_integrates_to_one(float_dtype: type) -> None:
    height = 16
    image = jnp.asarray(synthetic_environment(height), float_dtype)
    dist = environment_distribution(image)
    assert dist.pdf.dtype == float_dtype
    omega = np.asarray(envmap.equirect_texel_solid_angles(height, dtype=jnp.float64))
    # The sum over texels of pdf x solid angle is the integral (pdf is constant on
    # each texel): 1 up to float rounding of the pdf table.
    np.testing.assert_allclose(
        (np.asarray(dist.pdf, np.float64) * omega).sum(), 1.0, rtol=rtol(dist.pdf)
    )
    # Monte Carlo over uniform directions: E[pdf / (1 / 4 pi)] = 1.
    d = sample_uniform_sphere(
        sampling.uniform_2d(jax.random.key(15), (MC_NUM_SAMPLES,))
    )
    ratio = np.asarray(pdf_environment(dist, d), np.float64) * 4 * math.pi
    std = math.sqrt(
        (np.asarray(dist.pdf, np.float64) ** 2 * omega).sum() * 4 * math.pi - 1.0
    )
    assert abs(ratio.mean() - 1.0) <= monte_carlo_atol(std, MC_NUM_SAMPLES)


def _bin_probabilities(
    pdf: np.ndarray, theta_edges: np.ndarray, phi_edges: np.ndarray
) -> np.ndarray:
    """Exact probability of each (theta, phi) bin of a piecewise-constant pdf."""
    height, width = pdf.shape
    t_edges = np.linspace(0, math.pi, height + 1)
    p_edges = np.linspace(-math.pi, math.pi, width + 1)
    out = np.zeros((len(theta_edges) - 1, len(phi_edges) - 1))
    for a in range(len(theta_edges) - 1):
        for i in range(height):
            lo = max(theta_edges[a], t_edges[i])
            hi = min(theta_edges[a + 1], t_edges[i + 1])
            if hi <= lo:
                continue
            dcos = math.cos(lo) - math.cos(hi)
            for b in range(len(phi_edges) - 1):
                plo = np.maximum(phi_edges[b], p_edges[:-1])
                phi_ = np.minimum(phi_edges[b + 1], p_edges[1:])
                overlap = np.clip(phi_ - plo, 0, None)
                out[a, b] += dcos * (overlap * pdf[i]).sum()
    return out


def test_chi2_sample_environment() -> None:
    # A 4 x 8 map binned 13 x 19 in (theta, phi): bins straddle texel edges, so the
    # test sees the within-texel (uniform solid angle) distribution too.
    height = 4
    image = synthetic_environment(height)
    dist = environment_distribution(jnp.asarray(image, jnp.float32))
    u = sampling.uniform_2d(jax.random.key(16), (CHI2_NUM_SAMPLES,))
    d, pdf = sample_environment(u, dist)
    d = np.asarray(d, np.float64)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(
        pdf, pdf_environment(dist, jnp.asarray(d, jnp.float32)), rtol=1e-6
    )
    theta_edges = np.linspace(0, math.pi, 14)
    phi_edges = np.linspace(-math.pi, math.pi, 20)
    theta = np.arccos(np.clip(d[:, 1], -1, 1))
    phi = np.arctan2(d[:, 2], d[:, 0])
    observed, _, _ = np.histogram2d(theta, phi, bins=[theta_edges, phi_edges])
    expected = CHI2_NUM_SAMPLES * _bin_probabilities(
        np.asarray(dist.pdf, np.float64), theta_edges, phi_edges
    )
    assert_chi2(observed, expected)


def _exact_integral_and_std(
    image: np.ndarray, pdf: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact sum L dOmega per channel and the std of L / p under p (nearest texel)."""
    height = image.shape[0]
    omega = np.asarray(envmap.equirect_texel_solid_angles(height, dtype=jnp.float64))[
        ..., None
    ]
    integral = (image * omega).sum(axis=(0, 1))
    p = pdf[..., None]
    safe = np.where(p > 0, p, 1.0)
    second = np.where(p > 0, image**2 / safe * omega, 0.0).sum(axis=(0, 1))
    return integral, np.sqrt(np.maximum(second - integral**2, 0.0))


def _check_monte_carlo_integral(image: np.ndarray, seed: int) -> np.ndarray:
    height = image.shape[0]
    dist = environment_distribution(jnp.asarray(image, jnp.float32))
    u = sampling.uniform_2d(jax.random.key(seed), (MC_NUM_SAMPLES,))
    d, pdf = sample_environment(u, dist)
    row, col = texel_of(np.asarray(d), height)
    estimate = (image[row, col] / np.asarray(pdf, np.float64)[:, None]).mean(axis=0)
    integral, std = _exact_integral_and_std(image, np.asarray(dist.pdf, np.float64))
    # float32 directions: a sample within a few ulps (4 eps in angle) of a texel
    # edge may be binned into the neighbouring texel by the float64 lookup here; the
    # fraction of such samples is at most 4 edges x 4 eps / (pi / height) of the
    # texel's width, each moving its contribution by at most its own value.
    misbinned = 16.0 * float(np.finfo(np.float32).eps) * height / math.pi
    noise = np.array([monte_carlo_atol(s, MC_NUM_SAMPLES) for s in std])
    tol = noise + (misbinned + 1e-6) * integral
    assert (np.abs(estimate - integral) <= tol).all(), (estimate, integral, tol)
    # Luminance is sampled exactly proportionally: its estimator has no variance.
    lum = np.asarray(color.luminance(jnp.asarray(image)), np.float64)
    lum_est = lum[row, col] / np.asarray(pdf, np.float64)
    lum_int = (
        lum * np.asarray(envmap.equirect_texel_solid_angles(height, dtype=jnp.float64))
    ).sum()
    exact = np.abs(lum_est - lum_int) <= 1e-5 * lum_int
    # The misbinned fraction is a rate; the count of a finite sample has Poisson
    # noise (at 1e-5 of 1e5 samples, one sample more than the expected 0.97 was
    # seen under XLA -O0, whose rounding of the directions differs): three
    # samples of slack.
    assert exact.mean() >= 1.0 - misbinned - 3.0 / exact.size, exact.mean()
    return (
        np.abs(estimate - integral) / np.maximum(std, 1e-30) * math.sqrt(MC_NUM_SAMPLES)
    )


def test_monte_carlo_integral_matches_texel_sum() -> None:
    _check_monte_carlo_integral(synthetic_environment(16), seed=17)


def test_one_bright_texel_samples_only_it() -> None:
    height = 8
    image = np.zeros((height, 2 * height, 3))
    image[2, 5] = [1.0, 2.0, 3.0]
    dist = environment_distribution(jnp.asarray(image, jnp.float32))
    u = sampling.uniform_2d(jax.random.key(18), (20_000,))
    d, pdf = sample_environment(u, dist)
    row, col = texel_of(np.asarray(d), height)
    assert (row == 2).all() and (col == 5).all()
    omega = float(envmap.equirect_texel_solid_angles(height, dtype=jnp.float64)[2, 5])
    # A float32 pdf (a normalised table divided by a solid angle): ~100 ulp (RTOL).
    np.testing.assert_allclose(pdf, 1.0 / omega, rtol=rtol(np.float32))
    assert float(pdf_environment(dist, jnp.array([0.0, -1.0, 0.0]))) == 0.0


def test_black_environment_samples_uniformly() -> None:
    dist = environment_distribution(jnp.zeros((4, 8, 3)))
    # 1 / (4 pi) in float32 after normalising a 32-texel table: 8 ulp.
    np.testing.assert_allclose(dist.pdf, 1.0 / (4 * math.pi), rtol=1e-6)
    u = sampling.uniform_2d(jax.random.key(19), (CHI2_NUM_SAMPLES,))
    d, pdf = sample_environment(u, dist)
    np.testing.assert_allclose(pdf, 1.0 / (4 * math.pi), rtol=1e-6)
    row, col = texel_of(np.asarray(d), 4)
    observed = np.bincount(row * 8 + col, minlength=32)
    omega = np.asarray(envmap.equirect_texel_solid_angles(4, dtype=jnp.float64)).ravel()
    assert_chi2(observed, CHI2_NUM_SAMPLES * omega / (4 * math.pi))


def test_sampling_dtype_jit_and_batch_shapes(
    float_dtype: type, batch_shape: tuple[int, ...]
) -> None:
    image = jnp.asarray(synthetic_environment(4), float_dtype)
    dist = environment_distribution(image)
    u = sampling.uniform_2d(jax.random.key(20), batch_shape, dtype=float_dtype)
    d, pdf = sample_environment(u, dist)
    assert d.shape == (*batch_shape, 3) and pdf.shape == batch_shape
    assert d.dtype == float_dtype and pdf.dtype == float_dtype
    if batch_shape == (3, 1, 2) and float_dtype == jnp.float32:  # eager: slow, once
        de, pe = envmap.sample_environment(u, dist)
        np.testing.assert_allclose(de, d, atol=atol(d))
        np.testing.assert_allclose(pe, pdf, rtol=rtol(pdf))
    flat = u.reshape(-1, 2)
    vmapped = jax.jit(jax.vmap(envmap.sample_environment, in_axes=(0, None)))
    dv, _pv = vmapped(flat, dist)
    np.testing.assert_allclose(dv, d.reshape(-1, 3), atol=atol(d))
    q = pdf_environment(dist, d)
    assert q.shape == batch_shape and q.dtype == float_dtype


def test_sampling_gradient_contract() -> None:
    image = jnp.asarray(synthetic_environment(4), jnp.float32)
    u = jnp.array([[0.3, 0.7], [0.9, 0.1]], jnp.float32)

    def direction_sum(img: jax.Array) -> jax.Array:
        return envmap.sample_environment(u, envmap.environment_distribution(img))[
            0
        ].sum()

    def pdf_sum(img: jax.Array) -> jax.Array:
        return envmap.sample_environment(u, envmap.environment_distribution(img))[
            1
        ].sum()

    g_dir = jax.jit(jax.grad(direction_sum))(image)
    assert bool((g_dir == 0).all())
    g_pdf = jax.jit(jax.grad(pdf_sum))(image)
    assert bool(jnp.isfinite(g_pdf).all()) and bool((g_pdf != 0).any())
    black = jax.jit(jax.grad(pdf_sum))(jnp.zeros_like(image))
    assert bool(jnp.isfinite(black).all())


# --------------------------------------------------------------------------------
# Transformations and gradients of the lookups
# --------------------------------------------------------------------------------


def test_lookups_dtype_jit_vmap_batch(
    float_dtype: type, batch_shape: tuple[int, ...]
) -> None:
    image = jnp.asarray(synthetic_environment(4), float_dtype)
    cube = make_cube_map(build_cube_mips(equirect_to_cube(image, size=4)))
    d = jnp.asarray(random_directions(21, max(1, math.prod(batch_shape))), float_dtype)
    d = d.reshape(*batch_shape, 3)
    level = jnp.full(batch_shape, 0.6, float_dtype)
    for fn, args in (
        (envmap.lookup_equirect, (image, d)),
        (envmap.lookup_cube, (cube, d)),
        (envmap.lookup_cube_trilinear, (cube, d, level)),
    ):
        eager = jax.jit(fn)(*args)
        assert eager.shape == (*batch_shape, 3) and eager.dtype == float_dtype
        if batch_shape == (3, 1, 2) and float_dtype == jnp.float32:  # eager: slow, once
            np.testing.assert_allclose(fn(*args), eager, atol=atol(eager))
        flat_args = [
            a.reshape(-1, *a.shape[len(batch_shape) :])
            if isinstance(a, jax.Array) and a is not image
            else a
            for a in args
        ]
        in_axes = tuple(
            0 if isinstance(a, jax.Array) and a is not image else None for a in args
        )
        mapped = jax.jit(jax.vmap(fn, in_axes=in_axes))(*flat_args)
        np.testing.assert_allclose(mapped, eager.reshape(-1, 3), atol=atol(eager))


def test_vmap_over_environments() -> None:
    images = jnp.asarray(
        np.stack([synthetic_environment(4, seed=s) for s in range(3)]), jnp.float32
    )
    d = jnp.asarray(random_directions(22, 50), jnp.float32)
    mapped = jax.jit(jax.vmap(envmap.lookup_equirect, in_axes=(0, None)))(images, d)
    for k in range(3):
        np.testing.assert_allclose(
            mapped[k], lookup_equirect(images[k], d), rtol=transform_rtol(np.float32)
        )
    cubes = jax.jit(
        jax.vmap(lambda im: envmap.make_cube_map(envmap.equirect_to_cube(im, size=4)))
    )(images)
    looked = jax.jit(jax.vmap(envmap.lookup_cube, in_axes=(0, None)))(cubes, d)
    for k in range(3):
        want = lookup_cube(make_cube_map(equirect_to_cube(images[k], size=4)), d)
        np.testing.assert_allclose(looked[k], want, rtol=transform_rtol(np.float32))


def test_lookup_gradients(x64: None) -> None:
    del x64
    image = jnp.asarray(synthetic_environment(4))
    faces = equirect_to_cube(image, size=4)
    d = jnp.asarray(random_directions(23, 5))
    check_grads(
        jax.jit(lambda im: envmap.lookup_equirect(im, d)),
        (image,),
        order=1,
        modes=("fwd", "rev"),
    )
    check_grads(
        jax.jit(lambda f: envmap.lookup_cube(envmap.make_cube_map(f), d)),
        (faces,),
        order=1,
        modes=("fwd", "rev"),
    )
    cube = make_cube_map(build_cube_mips(faces))
    check_grads(
        jax.jit(lambda x: envmap.lookup_cube_trilinear(cube, x, 0.5)),
        (d,),
        order=1,
        modes=("fwd", "rev"),
        eps=1e-6,
    )
    check_grads(
        jax.jit(lambda x: envmap.lookup_equirect(image, x)),
        (d,),
        order=1,
        modes=("fwd", "rev"),
        eps=1e-6,
    )
    poles = jnp.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 0.0]])
    for fn in (
        lambda x: envmap.lookup_equirect(image, x),
        lambda x: envmap.lookup_cube(cube, x),
    ):
        g = jax.jit(jax.jacrev(lambda x, fn=fn: fn(x).sum()))(poles)
        assert bool(jnp.isfinite(g).all())


def test_pytrees_flatten_and_pass_through_jit() -> None:
    cube = make_cube_map(build_cube_mips(jnp.ones((6, 4, 4, 3))))
    leaves, treedef = jax.tree_util.tree_flatten(cube)
    assert len(leaves) == 4  # three levels and the packed padded texels
    rebuilt = jax.tree_util.tree_unflatten(treedef, leaves)
    assert rebuilt.num_levels == 3 and rebuilt.size == 4 and rebuilt.channels == 3
    dist = environment_distribution(jnp.ones((2, 4, 3)))
    assert len(jax.tree_util.tree_leaves(dist)) == 3
    assert jax.jit(lambda x: x)(dist).height == 2


# --------------------------------------------------------------------------------
# Loading, on the real maps and on bad files
# --------------------------------------------------------------------------------


@pytest.mark.parametrize("path", hdr_map_params())
def test_load_real_environment(path: Path) -> None:
    env = envmap.load_environment(path)
    h, w, c = env.shape
    assert c == 3 and w == 2 * h and 256 <= h <= 512 and env.dtype == jnp.float32
    host = np.asarray(env)
    assert np.isfinite(host).all() and (host >= 0).all() and host.max() > 0


@pytest.mark.parametrize(
    "path", hdr_map_params(_SAMPLED_MAPS, fallback=Path(str(demo.ENVIRONMENT)))
)
def test_sampling_a_real_environment(path: Path) -> None:
    # The texel-sum integral by environment sampling, and a chi-square test over
    # 16 x 32 blocks of texels (16 x 16 of a 512 x 256 map).
    image = np.asarray(envmap.load_environment(path), np.float64)
    height = image.shape[0]
    _check_monte_carlo_integral(image, seed=24)
    dist = environment_distribution(jnp.asarray(image, jnp.float32))
    u = sampling.uniform_2d(jax.random.key(25), (CHI2_NUM_SAMPLES,))
    d, _ = sample_environment(u, dist)
    row, col = texel_of(np.asarray(d), height)
    blocks = height // 16
    observed = np.bincount((row // blocks) * 32 + col // blocks, minlength=512)
    omega = np.asarray(envmap.equirect_texel_solid_angles(height, dtype=jnp.float64))
    mass = np.asarray(dist.pdf, np.float64) * omega
    expected = mass.reshape(16, blocks, 32, blocks).sum(axis=(1, 3)) * CHI2_NUM_SAMPLES
    assert_chi2(observed, expected.ravel())


def test_load_environment_errors(tmp_path: Path) -> None:
    rgb = np.ones((4, 8, 3), np.float32)
    with pytest.raises(FileNotFoundError):
        envmap.load_environment(tmp_path / "missing.hdr")
    path = io.write_exr(tmp_path / "grey.exr", np.ones((4, 8, 1)), pixel_type="float")
    with pytest.raises(ValueError, match=r"grey\.exr.*3 \(RGB\) channels, found 1"):
        envmap.load_environment(path)
    path = io.write_hdr(tmp_path / "square.hdr", np.ones((5, 5, 3)))
    with pytest.raises(ValueError, match=r"square\.hdr.*2:1.*height 5 x width 5"):
        envmap.load_environment(path)
    bad = rgb.copy()
    bad[1, 2, 0] = np.nan
    path = tmp_path / "nan.exr"
    _write_raw_exr(path, bad)
    with pytest.raises(ValueError, match=r"nan\.exr.*non-finite"):
        envmap.load_environment(path)
    negative = rgb.copy()
    negative[0, 0, 1] = -0.5
    path = io.write_exr(tmp_path / "negative.exr", negative, pixel_type="float")
    with pytest.raises(ValueError, match=r"negative\.exr.*1 negative texel"):
        envmap.load_environment(path)
    path = io.write_exr(tmp_path / "ok.exr", rgb, pixel_type="float")
    with jax.enable_x64(True):
        assert envmap.load_environment(path, dtype=jnp.float64).dtype == jnp.float64


def _write_raw_exr(path: Path, image: np.ndarray) -> None:
    # io.write_exr refuses non-finite values; write the NaN texel with OpenEXR.
    import OpenEXR

    channels = {name: image[..., k].copy() for k, name in enumerate("RGB")}
    with OpenEXR.File(
        {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
        channels,
    ) as f:
        f.write(str(path))


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match=r"\(height, 2 \* height, channels\)"):
        envmap.lookup_equirect(jnp.ones((4, 4, 3)), jnp.ones(3))
    # Under the test suite's jaxtyping hook the annotation rejects it first.
    with pytest.raises((ValueError, jaxtyping.TypeCheckError)):
        envmap.cube_to_equirect(jnp.ones((5, 4, 4, 3)), height=4)
    with pytest.raises(ValueError, match="positive int"):
        envmap.equirect_to_cube(jnp.ones((4, 8, 3)), size=0)
