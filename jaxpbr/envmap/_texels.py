r"""Texel centre directions and texel solid angles.

**Solid angles.** A cube texel with corners :math:`(a_0, b_0), (a_1, b_1)` in face
coordinates :math:`a = 2s - 1`, :math:`b = 2t - 1` subtends

.. math:: \Omega = F(a_1, b_1) - F(a_0, b_1) - F(a_1, b_0) + F(a_0, b_0), \quad
   F(a, b) = \operatorname{atan2}\!\left(ab, \sqrt{a^2 + b^2 + 1}\right),

the integral of the face projection's area element :math:`(1 + a^2 + b^2)^{-3/2}`
(:func:`cube_texel_solid_angles`); an equirectangular texel of row ``i`` subtends
:math:`\Delta\phi\,(\cos\theta_i - \cos\theta_{i+1})`
(:func:`equirect_texel_solid_angles`). Both sum to :math:`4\pi`.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike
from jaxtyping import Array, Float

from jaxpbr import _math
from jaxpbr.envmap._mappings import (
    _FACE_FRAMES,
    _PI,
    _TWO_PI,
    _check_size,
)

# --------------------------------------------------------------------------------
# Texel grids and solid angles (static functions of the size: float64 NumPy)
# --------------------------------------------------------------------------------


def _centres(n: int) -> np.ndarray:
    return (np.arange(n, dtype=np.float64) + 0.5) / n


def _np_cube_directions(size: int) -> np.ndarray:
    c = 2.0 * _centres(size) - 1.0
    tc, sc = np.meshgrid(c, c, indexing="ij")
    d = (
        _FACE_FRAMES[:, None, None, 0, :]
        + sc[None, :, :, None] * _FACE_FRAMES[:, None, None, 1, :]
        + tc[None, :, :, None] * _FACE_FRAMES[:, None, None, 2, :]
    )
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _np_equirect_directions(height: int) -> np.ndarray:
    theta = _PI * _centres(height)[:, None]
    phi = _TWO_PI * _centres(2 * height)[None, :] - _PI
    return np.stack(
        np.broadcast_arrays(
            np.sin(theta) * np.cos(phi), np.cos(theta), np.sin(theta) * np.sin(phi)
        ),
        axis=-1,
    )


def _texel_centres(n: int, dtype: np.dtype) -> Array:
    # (2 i + 1) / n - 1 in (-1, 1): exact in binary floating point for a
    # power-of-two n (an integer over a power of two), else within an ulp.
    i = jnp.arange(n, dtype=dtype)
    return (2.0 * i + 1.0) / n - 1.0


# Texel grids (directions, border-gather tables) of up to this many texels are
# baked into a traced caller as constants, which XLA folds into the operations
# that follow them: at this size that compiles and runs faster than computing
# them (a prefilter to 128^2 faces compiled in 15 s with its level grids baked,
# 22 s with them computed). Larger grids are computed in the program from iota:
# XLA folds constants through its slow HLO evaluator, and an equirect_to_cube to
# 512^2 faces compiled for 28 s with its grid baked, 1 s computed (measured under
# the same load).
_MAX_BAKED_TEXELS = 1 << 15


# Jitted with the size and dtype static, so that an eager call compiles one small
# program.
@functools.partial(jax.jit, static_argnames=("size", "dtype"))
def _cube_directions(size: int, dtype: np.dtype) -> Array:
    c = _texel_centres(size, dtype)
    sc = jnp.broadcast_to(c[None, :], (size, size))
    tc = jnp.broadcast_to(c[:, None], (size, size))
    # Each face frame is axis-aligned: every component of N + s_c S + t_c T is
    # one of +-1, +-s_c, +-t_c, and |N + s_c S + t_c T|^2 = 1 + s_c^2 + t_c^2.
    inv_length = 1.0 / jnp.sqrt(1.0 + sc * sc + tc * tc)
    terms = (jnp.ones_like(sc) * inv_length, sc * inv_length, tc * inv_length)
    faces = []
    for frame in _FACE_FRAMES:
        components = []
        for axis in range(3):
            (which,) = np.flatnonzero(frame[:, axis])
            components.append(float(frame[which, axis]) * terms[which])
        faces.append(jnp.stack(components, axis=-1))
    return jnp.stack(faces)


@functools.partial(jax.jit, static_argnames=("height", "dtype"))
def _equirect_directions(height: int, dtype: np.dtype) -> Array:
    # theta per row and phi per column: 3 h transcendentals, not 2 h^2 each.
    theta = (0.5 * math.pi) * (_texel_centres(height, dtype) + 1.0)
    phi = math.pi * _texel_centres(2 * height, dtype)
    sin_theta = jnp.sin(theta)[:, None]
    shape = (height, 2 * height)
    return jnp.stack(
        [
            sin_theta * jnp.cos(phi)[None, :],
            jnp.broadcast_to(jnp.cos(theta)[:, None], shape),
            sin_theta * jnp.sin(phi)[None, :],
        ],
        axis=-1,
    )


def cube_texel_directions(
    size: int, *, dtype: DTypeLike = jnp.float32
) -> Float[Array, "6 size size 3"]:
    r"""Unit direction of every cube texel centre.

    .. math:: \omega_{f,i,j} = \text{cube\_to\_direction}\left(f,\
       \frac{j + 1/2}{\text{size}},\ \frac{i + 1/2}{\text{size}}\right)

    Up to 32768 texels, the float64 directions rounded to ``dtype`` (a
    traced caller holds them as a constant); larger grids are computed in
    ``dtype`` from the texel indices inside the caller's program (within 2
    ulp of the float64 directions).

    Args:
        size: Texels per face edge, a static Python int.
        dtype: Floating dtype of the result.

    Returns:
        Directions indexed ``[face, t, s]`` like the cube-map texels.

    Examples:
        >>> cube_texel_directions(1)[2, 0, 0].tolist()  # the +Y face's only texel
        [0.0, 1.0, 0.0]
    """
    size = _check_size("size", size)
    if 6 * size * size <= _MAX_BAKED_TEXELS:
        return jnp.asarray(_np_cube_directions(size), _math.float_dtype(dtype))
    return _cube_directions(size, _math.float_dtype(dtype))


def equirect_texel_directions(
    height: int, *, dtype: DTypeLike = jnp.float32
) -> Float[Array, "height width 3"]:
    r"""Unit direction of every equirectangular texel centre (``width = 2 height``).

    .. math:: \omega_{i,j} = \text{equirect\_uv\_to\_direction}\left(\frac{j +
       1/2}{\text{width}},\ \frac{i + 1/2}{\text{height}}\right)

    Up to 32768 texels, the float64 directions rounded to ``dtype`` (a
    traced caller holds them as a constant); larger grids are computed in
    ``dtype`` from the texel indices inside the caller's program (sines and
    cosines per row and per column, within a few ulp of the float64
    directions).

    Args:
        height: Rows of the map, a static Python int.
        dtype: Floating dtype of the result.

    Returns:
        Directions indexed ``[row, column]``.

    Examples:
        >>> [round(c, 6) for c in equirect_texel_directions(1)[0, 1].tolist()]
        [0.0, 0.0, 1.0]
    """
    height = _check_size("height", height)
    if 2 * height * height <= _MAX_BAKED_TEXELS:
        return jnp.asarray(_np_equirect_directions(height), _math.float_dtype(dtype))
    return _equirect_directions(height, _math.float_dtype(dtype))


def _np_cube_solid_angles(size: int) -> np.ndarray:
    # Driscoll's closed form: the area element of the face plane z = 1 seen from
    # the origin is da db / (1 + a^2 + b^2)^(3/2), whose antiderivative in a and b
    # is F(a, b) = atan2(a b, sqrt(a^2 + b^2 + 1)).
    edges = np.linspace(-1.0, 1.0, size + 1)
    a, b = edges[None, :], edges[:, None]
    f = np.arctan2(a * b, np.sqrt(a * a + b * b + 1.0))
    omega = f[1:, 1:] - f[:-1, 1:] - f[1:, :-1] + f[:-1, :-1]
    return np.broadcast_to(omega, (6, size, size))


def _np_equirect_row_solid_angles(height: int) -> np.ndarray:
    # cos(theta_c - d) - cos(theta_c + d) = 2 sin(theta_c) sin(d), d = pi / (2 h):
    # no cancellation near the poles, and proportional to sin(theta_c) exactly.
    theta_c = _PI * _centres(height)
    half = 0.5 * _PI / height
    return (_TWO_PI / (2 * height)) * 2.0 * np.sin(theta_c) * math.sin(half)


def cube_texel_solid_angles(
    size: int, *, dtype: DTypeLike = jnp.float32
) -> Float[Array, "6 size size"]:
    r"""Exact solid angle of every cube texel, in steradians.

    .. math:: \Omega_{ij} = F(a_{j+1}, b_{i+1}) - F(a_j, b_{i+1}) - F(a_{j+1}, b_i)
       + F(a_j, b_i), \quad F(a, b) = \operatorname{atan2}\!\left(ab,
       \sqrt{a^2 + b^2 + 1}\right),

    with texel edges :math:`a_j = 2j / \text{size} - 1` (and :math:`b_i` alike):
    the integral over the texel of the face plane's area element :math:`(1 + a^2 +
    b^2)^{-3/2}\,da\,db`. The six faces are identical; the total is
    :math:`6 \cdot 4 F(1, 1) = 24 \arctan(1/\sqrt{3}) = 4\pi`.

    Args:
        size: Texels per face edge, a static Python int.
        dtype: Floating dtype of the result (computed in float64, then rounded).

    Returns:
        Solid angles indexed ``[face, t, s]`` like the texels.

    References:
        Driscoll. "Cubemap Texel Solid Angle". Blog post, 2012.
        https://www.rorydriscoll.com/2012/01/15/cubemap-texel-solid-angle/

        Isidoro. "AMD CubeMapGen". AMD, 2005-2008 (texel solid-angle weighting).
        https://gpuopen.com/archived/cubemapgen/

    Examples:
        >>> round(float(cube_texel_solid_angles(1).sum()), 5)  # 4 pi
        12.56637
    """
    size = _check_size("size", size)
    # Every face is the same: one face is the constant, broadcast in the program.
    face = jnp.asarray(_np_cube_solid_angles(size)[0], _math.float_dtype(dtype))
    return jnp.broadcast_to(face, (6, size, size))


def equirect_texel_solid_angles(
    height: int, *, dtype: DTypeLike = jnp.float32
) -> Float[Array, "height width"]:
    r"""Exact solid angle of every equirectangular texel (``width = 2 height``).

    .. math:: \Omega_i = \Delta\phi\,(\cos\theta_i - \cos\theta_{i+1}) =
       \frac{2\pi}{w}\, 2 \sin\theta_{i+1/2} \sin\frac{\pi}{2h}, \quad
       \theta_i = \frac{\pi i}{h},

    the area of a spherical-zone segment (Archimedes); the same for every column.

    Args:
        height: Rows :math:`h` of the map, a static Python int.
        dtype: Floating dtype of the result (computed in float64, then rounded).

    Returns:
        Solid angles indexed ``[row, column]``, in steradians.

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (the equirectangular map's Jacobian). MIT Press, 2023.
        https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

    Examples:
        >>> [round(x, 6) for x in equirect_texel_solid_angles(1)[0].tolist()]
        [6.283185, 6.283185]
    """
    height = _check_size("height", height)
    rows = _np_equirect_row_solid_angles(height)
    # Broadcast in the program: a traced caller holds the (height,) column as a
    # constant, not the (height, width) image of it.
    column = jnp.asarray(rows[:, None], _math.float_dtype(dtype))
    return jnp.broadcast_to(column, (height, 2 * height))
