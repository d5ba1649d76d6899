r"""Environment maps: loading, equirect and cube-map lookups, importance sampling.

Conventions (stated once here; every function of the module follows them):

* **World frame.** Right-handed, **+y up**, as in glTF 2.0 (section 3.4: "glTF uses
  a right-handed coordinate system ... +Y is up"), three.js and most real-time
  engines, so that environments, glTF scenes and cameras share one frame without a
  conversion. Directions point *from* the shading point *towards* the environment
  (the direction light arrives from). They need not be unit length: every mapping
  below depends on the direction only, not on its length (the zero vector maps to
  an arbitrary, finite texel).
* **Spherical angles.** The polar angle :math:`\theta \in [0, \pi]` is measured
  from +y (:math:`\cos\theta = y`); the azimuth is :math:`\phi = \operatorname{atan2}
  (z, x) \in (-\pi, \pi]`, zero towards +x and :math:`\pi/2` towards +z, so

  .. math:: \omega = (\sin\theta\cos\phi,\ \cos\theta,\ \sin\theta\sin\phi).

* **Equirectangular (latitude-longitude) images** are ``(height, width, channels)``
  arrays with ``width = 2 height`` (one texel spans the same angle
  :math:`\pi / \text{height}` in :math:`\theta` and :math:`\phi`). Row 0 is the top
  of the image, as :mod:`jaxpbr.io` reads it. The texture coordinates are

  .. math:: u = \frac{1}{2} + \frac{\phi}{2\pi}, \qquad v = \frac{\theta}{\pi},

  so ``u = 0`` (the left edge) looks along -x, the image centre ``u = 1/2`` along
  +x, ``u = 3/4`` along +z and ``u = 1/4`` along -z; ``u`` increases to the right,
  which seen from inside the sphere (looking along +x with +y up, +z is on the
  right) is not mirrored. ``v = 0`` (the top row) is +y, ``v = 1`` is -y. This is
  the mapping of three.js (``equirectUv``) and of the Khronos glTF Sample Viewer's
  panorama-to-cube-map filter, so Poly Haven maps appear as in those viewers.
* **Cube maps** are ``(6, size, size, channels)`` arrays in the OpenGL (and glTF
  ``EXT_lights_image_based``) face order +X, -X, +Y, -Y, +Z, -Z (:data:`CUBE_FACES`),
  indexed ``[face, t, s]``: axis 1 (rows) is ``t``, axis 2 (columns) is ``s``.
  The face of a direction is its major axis (ties go to x, then y), and its
  :math:`(s, t) \in [0, 1]^2` follow the OpenGL 4.6 specification, section 8.13,
  table 8.19 ("Selection of cube map images"):
  :math:`s = (s_c / |m_a| + 1) / 2`, :math:`t = (t_c / |m_a| + 1) / 2` with
  :math:`(s_c, t_c, m_a)` = +X: :math:`(-z, -y, x)`, -X: :math:`(+z, -y, x)`,
  +Y: :math:`(+x, +z, y)`, -Y: :math:`(+x, -z, y)`, +Z: :math:`(+x, -y, z)`,
  -Z: :math:`(-x, -y, z)`.
  Row 0 of the four side faces is their top (towards +y). Like every OpenGL cube
  map (the convention comes from RenderMan's left-handed frame), a face image
  displayed as stored looks mirrored when seen from inside the cube in this
  right-handed frame; it is the standard layout nonetheless, and the one cube-map
  files and GPU APIs expect.
* **Texel centres** are at half-integers: texel ``(i, j)`` (row, column) of an
  ``h x w`` image covers :math:`u \in [j/w, (j + 1)/w]`, :math:`v \in [i/h, (i +
  1)/h]` and its value belongs to the centre :math:`((j + 1/2)/w, (i + 1/2)/h)`;
  the same holds for :math:`(s, t)` on each cube face. Bilinear lookups therefore
  read a constant image exactly, and reproduce texel values at texel centres.
* **Values** are linear radiance (linear Rec.709 RGB, as :mod:`jaxpbr.color`), in
  the units of the file (relative radiance for Poly Haven maps); they must be
  finite and non-negative.
* **Dtype.** Outputs follow the floating dtype of the image (float32 by default,
  float64 under ``jax.enable_x64``); tables built from a size take a ``dtype``.
* **Broadcasting.** Lookups and samplers broadcast over the leading axes of the
  directions (or uniform numbers); ``vmap`` over a leading axis gives the same
  result. Image sizes are static (part of the array shapes).

**Filtering.** Equirectangular bilinear lookups wrap in ``u``. Across a pole, the
texel above row 0 is row 0 on the opposite meridian (column ``j + width / 2``;
likewise below the last row), so interpolation is continuous along every great
circle through the pole, instead of the half-texel constant cap that clamping
would leave. Cube-map lookups are seamless: each face gets a one-texel border
copied from the adjacent texels of its neighbouring faces (what OpenGL's
``GL_TEXTURE_CUBE_MAP_SEAMLESS`` fetches), and each border corner, where three
faces meet, is the mean of the three texels around the cube corner. Both faces
at an edge then interpolate the same values with the same weights, so the lookup
is continuous across every edge and corner. The copied texels sit up to half a
texel (near the cube corners) from the border positions they stand in for, an
error of at most that displacement times the gradient, within a half-texel of
the edges only.

**Solid angles.** A cube texel with corners :math:`(a_0, b_0), (a_1, b_1)` in face
coordinates :math:`a = 2s - 1`, :math:`b = 2t - 1` subtends

.. math:: \Omega = F(a_1, b_1) - F(a_0, b_1) - F(a_1, b_0) + F(a_0, b_0), \quad
   F(a, b) = \operatorname{atan2}\!\left(ab, \sqrt{a^2 + b^2 + 1}\right),

the integral of the face projection's area element :math:`(1 + a^2 + b^2)^{-3/2}`
(:func:`cube_texel_solid_angles`); an equirectangular texel of row ``i`` subtends
:math:`\Delta\phi\,(\cos\theta_i - \cos\theta_{i+1})`
(:func:`equirect_texel_solid_angles`). Both sum to :math:`4\pi`.

**Importance sampling** (:func:`environment_distribution`,
:func:`sample_environment`, :func:`pdf_environment`). The environment is treated
as piecewise constant per texel, with luminance :math:`Y_{ij}` (clamped at 0).
Texel :math:`(i, j)` is chosen with probability proportional to its luminous
power :math:`Y_{ij}\,\Delta\Omega_i` (which is proportional to :math:`Y_{ij}
\sin\theta_i` at the row centre, since :math:`\cos(\theta_c - \delta) -
\cos(\theta_c + \delta) = 2 \sin\theta_c \sin\delta`): a row from the marginal
distribution of the row sums, then a column from that row's conditional
distribution (the piecewise-constant 2D distribution of PBRT). Within the texel,
the direction is uniform in solid angle (:math:`\phi` uniform, :math:`\cos\theta`
uniform), so the density with respect to solid angle is

.. math:: p(\omega) = \frac{P_{ij}}{\Delta\Omega_i} =
   \frac{Y_{ij}}{\sum_{kl} Y_{kl}\,\Delta\Omega_k}, \qquad \omega \in
   \text{texel}\ (i, j),

proportional to the luminance itself: the estimator :math:`Y(\omega) /
p(\omega)` of :math:`\int Y\,d\omega` has zero variance for the piecewise-constant
map. An all-black map falls back to the uniform density :math:`1 / (4\pi)`.

**Gradient contract.** Lookups (:func:`lookup_equirect`, :func:`lookup_cube`,
:func:`lookup_cube_trilinear`) and the conversions are linear in the texel values:
their gradients with respect to the image are the interpolation weights, exact and
finite everywhere. With respect to the direction they are the derivatives of the
interpolant (piecewise smooth; kinks at texel centres, finite at the poles). The
texel solid angles are constants. The sampler's discrete texel choice has no
gradient: :func:`sample_environment` returns directions with zero gradient with
respect to the distribution (``stop_gradient``: moving a sample within its texel
is not a derivative of anything useful) and with respect to ``u`` only the
within-texel warp; the pdfs it and :func:`pdf_environment` return are
differentiable in the distribution's ``pdf`` table, and so through
:func:`environment_distribution` in the environment's texel values
(:math:`\partial p / \partial Y`, finite; zero where a texel's luminance clamps at
0).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike
from jaxtyping import Array, ArrayLike, Float, Int

from . import _math, color, io

__all__ = [
    "CUBE_FACES",
    "CubeMap",
    "EnvironmentDistribution",
    "build_cube_mips",
    "cube_texel_directions",
    "cube_texel_solid_angles",
    "cube_to_direction",
    "cube_to_equirect",
    "direction_to_cube",
    "direction_to_equirect_uv",
    "environment_distribution",
    "equirect_texel_directions",
    "equirect_texel_solid_angles",
    "equirect_to_cube",
    "equirect_uv_to_direction",
    "load_environment",
    "lookup_cube",
    "lookup_cube_trilinear",
    "lookup_equirect",
    "make_cube_map",
    "pdf_environment",
    "sample_environment",
]

#: Cube-map face order (OpenGL, glTF ``EXT_lights_image_based``): index -> face.
CUBE_FACES: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")

_PI = math.pi
_TWO_PI = 2.0 * math.pi

# Per face (in CUBE_FACES order), the unit vectors N (major axis), S and T with
# direction = N + s_c S + t_c T for s_c = 2 s - 1, t_c = 2 t - 1: OpenGL 4.6 table
# 8.19 solved for the direction (e.g. +X: s_c = -z, t_c = -y, so S = -z, T = -y).
_FACE_FRAMES = np.array(
    [
        [[1, 0, 0], [0, 0, -1], [0, -1, 0]],
        [[-1, 0, 0], [0, 0, 1], [0, -1, 0]],
        [[0, 1, 0], [1, 0, 0], [0, 0, 1]],
        [[0, -1, 0], [1, 0, 0], [0, 0, -1]],
        [[0, 0, 1], [1, 0, 0], [0, -1, 0]],
        [[0, 0, -1], [-1, 0, 0], [0, -1, 0]],
    ],
    dtype=np.float64,
)


# --------------------------------------------------------------------------------
# Pytrees
# --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CubeMap:
    r"""A cube map with its mip chain, ready for seamless lookups (a pytree).

    Build it with :func:`make_cube_map` (from faces or from a list of levels, such
    as prefiltered ones) rather than directly: ``padded`` must be derived from
    ``levels``. Both fields are leaves; sizes are static through the array shapes
    (a jitted function recompiles when they change).

    Attributes:
        levels: The mip levels, level 0 first, each ``(6, size_m, size_m,
            channels)`` in the face layout of the module docstring, with
            ``size_m = size_0 / 2^m``.
        padded: Every level with its one-texel seamless border (``(6, size_m + 2,
            size_m + 2, channels)``), flattened to texels and concatenated level
            after level: what the lookups read.
    """

    levels: tuple[Float[Array, "6 _ _ channels"], ...]
    padded: Float[Array, "num_texels channels"]

    @property
    def size(self) -> int:
        """Texels per face edge of level 0."""
        return int(self.levels[0].shape[1])

    @property
    def num_levels(self) -> int:
        """Number of mip levels."""
        return len(self.levels)

    @property
    def channels(self) -> int:
        """Channels per texel."""
        return int(self.levels[0].shape[-1])


_math.register_pytree(CubeMap)


@dataclasses.dataclass(frozen=True)
class EnvironmentDistribution:
    r"""Luminance-weighted texel distribution of an equirectangular map (a pytree).

    Built by :func:`environment_distribution` (the caller caches it); read by
    :func:`sample_environment` and :func:`pdf_environment`. All fields are leaves;
    the map's size is static through their shapes.

    Attributes:
        marginal_cdf: Inclusive cumulative probabilities of the rows, ``c_i =
            sum_{k <= i} P_k``, with ``c_{height - 1} = 1`` exactly.
        conditional_cdf: Per row, the inclusive cumulative probabilities of its
            columns given the row, each row ending in 1 exactly (uniform for a
            row of zero luminance, which is never chosen).
        pdf: Density with respect to solid angle of each texel, in 1/sr,
            :math:`Y_{ij} / \sum_{kl} Y_{kl} \Delta\Omega_k`.
    """

    marginal_cdf: Float[Array, " height"]
    conditional_cdf: Float[Array, "height width"]
    pdf: Float[Array, "height width"]

    @property
    def height(self) -> int:
        """Rows of the map."""
        return int(self.pdf.shape[0])

    @property
    def width(self) -> int:
        """Columns of the map."""
        return int(self.pdf.shape[1])


_math.register_pytree(EnvironmentDistribution)


# --------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------


def _float_dtype(dtype: DTypeLike) -> np.dtype:
    # Canonicalise first: float64 without x64 becomes float32.
    canonical = jax.dtypes.canonicalize_dtype(dtype)
    if not jnp.issubdtype(canonical, jnp.floating):
        raise ValueError(f"dtype must be a floating dtype, got {canonical}.")
    return np.dtype(canonical)


def _image_dtype(*arrays: Any) -> np.dtype:
    dtype = jnp.result_type(*arrays)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    return np.dtype(dtype)


def _check_size(name: str, value: int) -> int:
    if not isinstance(value, int | np.integer) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


def _check_equirect(image: Array) -> tuple[int, int, int]:
    if image.ndim != 3 or image.shape[1] != 2 * image.shape[0]:
        raise ValueError(
            "an equirectangular image must have shape (height, 2 * height, "
            f"channels), got {image.shape}"
        )
    return int(image.shape[0]), int(image.shape[1]), int(image.shape[2])


def _check_faces(faces: Array, what: str = "faces") -> int:
    if faces.ndim != 4 or faces.shape[0] != 6 or faces.shape[1] != faces.shape[2]:
        raise ValueError(
            f"{what} must have shape (6, size, size, channels), got {faces.shape}"
        )
    return int(faces.shape[1])


def _safe_atan2(y: Array, x: Array) -> Array:
    # atan2 with a finite gradient at x = y = 0 (value 0 there): double where.
    zero = (x == 0) & (y == 0)
    return jnp.where(
        zero,
        jnp.zeros_like(x),
        jnp.arctan2(jnp.where(zero, jnp.zeros_like(y), y), jnp.where(zero, 1.0, x)),
    )


def _lerp(a: Array, b: Array, t: Array) -> Array:
    # a + t (b - a), not (1 - t) a + t b: exact when a == b, so interpolating a
    # constant returns it bit for bit.
    return a + t[..., None] * (b - a)


def _below_one(x: Array) -> Array:
    largest_below_one = np.nextafter(np.array(1.0, x.dtype), np.array(0.0, x.dtype))
    return jnp.clip(x, 0.0, largest_below_one)


# --------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------


def load_environment(
    path: str | os.PathLike[str], *, dtype: DTypeLike = jnp.float32
) -> Float[Array, "height width 3"]:
    r"""Read an equirectangular environment map as linear RGB radiance.

    .. math:: L(\omega) = \text{image}[\lfloor v\,h \rfloor, \lfloor u\,w \rfloor],
       \quad w = 2h

    (the texel layout of the module docstring). The file is read by
    :func:`jaxpbr.io.read_image` (``.hdr``, ``.exr``; values as stored, linear),
    then checked: three channels, a 2:1 shape, finite and non-negative values.

    Args:
        path: Radiance ``.hdr`` or OpenEXR ``.exr`` file (``.png`` is read too,
            as stored: it is not linear unless written so).
        dtype: Floating dtype of the result.

    Returns:
        ``(height, 2 height, 3)`` linear radiance, row 0 the top (+y).

    Raises:
        FileNotFoundError: If ``path`` is not a file.
        ValueError: If the file cannot be read, has other than 3 channels, is not
            twice as wide as tall, or has non-finite or negative texels; the
            message names the path.

    References:
        Ward. "Real Pixels". Graphics Gems II, 1991 (the Radiance RGBE format).

        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (image infinite lights, equirectangular radiance maps). MIT Press,
        2023. https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

    Examples:
        >>> import tempfile
        >>> path = io.write_hdr(tempfile.mkdtemp() + "/sky.hdr", np.ones((2, 4, 3)))
        >>> env = load_environment(path)
        >>> env.shape, env.dtype, float(env[0, 0, 0])
        ((2, 4, 3), dtype('float32'), 1.0)
    """
    file = Path(path)
    dtype = _float_dtype(dtype)
    image = io.read_image(file)
    height, width, channels = image.shape
    if channels != 3:
        raise ValueError(
            f"{file}: an environment map needs 3 (RGB) channels, found {channels}"
        )
    if width != 2 * height:
        raise ValueError(
            f"{file}: an equirectangular environment map must be twice as wide as "
            f"tall (2:1), got height {height} x width {width}"
        )
    negative = int(np.count_nonzero(image < 0))
    if negative:
        raise ValueError(
            f"{file}: {negative} negative texel value(s) (min {float(image.min())}); "
            "radiance must be non-negative"
        )
    # device_put of the converted NumPy array: jnp.asarray would run (and first
    # compile) a program per shape.
    return jax.device_put(np.asarray(image, dtype=_float_dtype(dtype)))


# --------------------------------------------------------------------------------
# Direction <-> texture coordinates
# --------------------------------------------------------------------------------


def direction_to_equirect_uv(
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch 2"]:
    r"""Equirectangular texture coordinates ``(u, v)`` of a direction.

    .. math:: u = \frac{1}{2} + \frac{\operatorname{atan2}(z, x)}{2\pi}, \qquad
       v = \frac{1}{\pi}\operatorname{atan2}\!\left(\sqrt{x^2 + z^2},\ y\right)

    (``v`` through ``atan2`` rather than ``acos(y)``: accurate and with finite
    gradients at the poles, and independent of the direction's length).

    Args:
        direction: Direction, world frame (+y up); need not be unit length.

    Returns:
        ``(u, v)`` with ``u`` in :math:`[0, 1)` (``u = 0`` towards -x, increasing
        towards -z, +x, +z) and ``v`` in :math:`[0, 1]` (0 at +y).

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2. MIT Press, 2023.
        https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

    Examples:
        >>> direction_to_equirect_uv(jnp.array([0.0, 0.0, 1.0])).tolist()
        [0.75, 0.5]
    """
    d = jnp.asarray(direction)
    if not jnp.issubdtype(d.dtype, jnp.floating):
        d = d.astype(jnp.result_type(float))
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    phi = _safe_atan2(z, x)
    theta = _safe_atan2(_math.safe_sqrt(x * x + z * z), y)
    u = 0.5 + phi / _TWO_PI
    # atan2 returns pi for z = +0, x < 0: u = 1, which is u = 0 on the wrap.
    u = jnp.where(u >= 1.0, u - 1.0, u)
    return jnp.stack([u, theta / _PI], axis=-1)


def equirect_uv_to_direction(
    uv: Float[ArrayLike, "*batch 2"],
) -> Float[Array, "*batch 3"]:
    r"""Unit direction of equirectangular texture coordinates ``(u, v)``.

    .. math:: \phi = 2\pi u - \pi, \quad \theta = \pi v, \qquad
       \omega = (\sin\theta\cos\phi,\ \cos\theta,\ \sin\theta\sin\phi)

    Args:
        uv: ``(u, v)``; ``u`` is periodic (any real), ``v`` in :math:`[0, 1]`.

    Returns:
        Unit direction, world frame (+y up).

    Examples:
        >>> d = equirect_uv_to_direction(jnp.array([0.5, 0.25]))
        >>> [round(c, 4) for c in d.tolist()]
        [0.7071, 0.7071, 0.0]
    """
    uv = jnp.asarray(uv)
    if not jnp.issubdtype(uv.dtype, jnp.floating):
        uv = uv.astype(jnp.result_type(float))
    phi = _TWO_PI * uv[..., 0] - _PI
    theta = _PI * uv[..., 1]
    sin_theta = jnp.sin(theta)
    return jnp.stack(
        [sin_theta * jnp.cos(phi), jnp.cos(theta), sin_theta * jnp.sin(phi)], axis=-1
    )


def direction_to_cube(
    direction: Float[ArrayLike, "*batch 3"],
) -> tuple[Int[Array, "*batch"], Float[Array, "*batch"], Float[Array, "*batch"]]:
    r"""Cube face and face coordinates ``(s, t)`` of a direction (OpenGL mapping).

    .. math:: s = \frac{1}{2}\left(\frac{s_c}{|m_a|} + 1\right), \quad
       t = \frac{1}{2}\left(\frac{t_c}{|m_a|} + 1\right)

    with the major axis :math:`m_a` and :math:`(s_c, t_c)` of the table in the
    module docstring (ties between axes go to x, then y).

    Args:
        direction: Direction, world frame; need not be unit length.

    Returns:
        ``(face, s, t)``: the face index into :data:`CUBE_FACES` (int32) and
        :math:`s, t \in [0, 1]`. The zero vector gives face 0, ``s = t = 1/2``.

    References:
        Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
        Core Profile)", section 8.13, table 8.19. Khronos Group, 2022.
        https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    Examples:
        >>> face, s, t = direction_to_cube(jnp.array([0.0, 0.0, -2.0]))
        >>> int(face), float(s), float(t)
        (5, 0.5, 0.5)
    """
    d = jnp.asarray(direction)
    if not jnp.issubdtype(d.dtype, jnp.floating):
        d = d.astype(jnp.result_type(float))
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = jnp.abs(x), jnp.abs(y), jnp.abs(z)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    face = jnp.where(
        is_x,
        jnp.where(x >= 0, 0, 1),
        jnp.where(is_y, jnp.where(y >= 0, 2, 3), jnp.where(z >= 0, 4, 5)),
    ).astype(jnp.int32)
    # s_c and t_c of OpenGL's table, per face.
    sc = jnp.select([face == 0, face == 1, face == 5], [-z, z, -x], default=x)
    tc = jnp.select([face == 2, face == 3], [z, -z], default=-y)
    ma = jnp.where(is_x, ax, jnp.where(is_y, ay, az))
    s = 0.5 * (_math.safe_div(sc, ma) + 1.0)
    t = 0.5 * (_math.safe_div(tc, ma) + 1.0)
    return face, s, t


def cube_to_direction(
    face: Int[ArrayLike, "*#batch"],
    s: Float[ArrayLike, "*#batch"],
    t: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 3"]:
    r"""Unit direction of a point ``(s, t)`` on a cube face (OpenGL mapping).

    .. math:: \omega = \frac{N_f + s_c S_f + t_c T_f}{\lVert N_f + s_c S_f + t_c
       T_f \rVert}, \quad s_c = 2s - 1, \quad t_c = 2t - 1,

    with the face's major axis :math:`N_f` and the axes :math:`S_f, T_f` that the
    table of the module docstring assigns to :math:`s_c, t_c` (e.g. +X:
    :math:`S = -z`, :math:`T = -y`). Coordinates outside :math:`[0, 1]` continue
    the face's plane.

    Args:
        face: Face index into :data:`CUBE_FACES`, in ``0..5``.
        s: Face coordinate along the columns.
        t: Face coordinate along the rows.

    Returns:
        Unit direction, world frame (+y up).

    References:
        Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
        Core Profile)", section 8.13, table 8.19. Khronos Group, 2022.
        https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    Examples:
        >>> d = cube_to_direction(0, 0.0, 0.0)  # +X face, first texel corner
        >>> [round(c * 3**0.5, 6) for c in d.tolist()]
        [1.0, 1.0, 1.0]
    """
    face = jnp.asarray(face)
    s = jnp.asarray(s)
    t = jnp.asarray(t)
    dtype = _image_dtype(s, t)
    batch = jnp.broadcast_shapes(face.shape, s.shape, t.shape)
    face = jnp.broadcast_to(face, batch)
    sc = jnp.broadcast_to(2.0 * s.astype(dtype) - 1.0, batch)
    tc = jnp.broadcast_to(2.0 * t.astype(dtype) - 1.0, batch)
    frames = jnp.asarray(_FACE_FRAMES, dtype)[face]
    d = frames[..., 0, :] + sc[..., None] * frames[..., 1, :]
    d = d + tc[..., None] * frames[..., 2, :]
    return _math.safe_normalize(d)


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
        return jnp.asarray(_np_cube_directions(size), _float_dtype(dtype))
    return _cube_directions(size, _float_dtype(dtype))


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
        return jnp.asarray(_np_equirect_directions(height), _float_dtype(dtype))
    return _equirect_directions(height, _float_dtype(dtype))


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
    face = jnp.asarray(_np_cube_solid_angles(size)[0], _float_dtype(dtype))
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
    column = jnp.asarray(rows[:, None], _float_dtype(dtype))
    return jnp.broadcast_to(column, (height, 2 * height))


# --------------------------------------------------------------------------------
# Equirectangular lookup
# --------------------------------------------------------------------------------


def lookup_equirect(
    image: Float[ArrayLike, "height width channels"],
    direction: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch channels"]:
    r"""Bilinear lookup of an equirectangular map in a direction.

    With :math:`x = u w - 1/2`, :math:`y = v h - 1/2` (texel centres at integers),
    :math:`x_0 = \lfloor x \rfloor`, :math:`f_x = x - x_0` (and ``y`` alike),

    .. math:: L = \operatorname{lerp}\big(\operatorname{lerp}(L_{y_0 x_0},
       L_{y_0, x_0 + 1}, f_x),\ \operatorname{lerp}(L_{y_0 + 1, x_0},
       L_{y_0 + 1, x_0 + 1}, f_x),\ f_y\big),

    columns wrapping modulo ``w`` and the rows -1 and ``h`` read across the pole
    (row 0, resp. ``h - 1``, at column ``x + w/2``), as the module docstring
    explains.

    Args:
        image: ``(height, 2 height, channels)`` map in the module's layout.
        direction: Direction, world frame; need not be unit length.

    Returns:
        Interpolated values, the image's dtype. Linear in ``image`` (gradient: the
        four weights); piecewise smooth in ``direction``.

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        10.4.3 (bilinear image lookups). MIT Press, 2023.
        https://pbr-book.org/4ed/Textures_and_Materials/Image_Texture

    Examples:
        >>> image = jnp.arange(8.0).reshape(2, 4, 1)
        >>> lookup_equirect(image, jnp.array([1.0, 0.0, 0.0])).tolist()  # u = v = 1/2
        [3.5]
    """
    image = jnp.asarray(image)
    direction = jnp.asarray(direction)
    _check_equirect(image)
    return _lookup_equirect(image, direction)


# One program per shape, also when called eagerly (each operation of an eager
# call would otherwise compile on its own).
@jax.jit
def _lookup_equirect(image: Array, direction: Array) -> Array:
    dtype = _image_dtype(image, direction)
    image = image.astype(dtype)
    height, width, channels = image.shape
    flat = image.reshape(height * width, channels)
    uv = direction_to_equirect_uv(direction.astype(dtype))
    x = uv[..., 0] * width - 0.5
    y = uv[..., 1] * height - 0.5
    x0 = jnp.floor(x)
    y0 = jnp.clip(jnp.floor(y), -1.0, height - 1.0)
    fx = x - x0
    fy = jnp.clip(y - y0, 0.0, 1.0)
    c0 = jnp.mod(x0.astype(jnp.int32), width)
    c1 = jnp.mod(c0 + 1, width)
    r0 = y0.astype(jnp.int32)
    r1 = r0 + 1

    def fetch(r: Array, c: Array) -> Array:
        # Rows -1 and h are rows 0 and h - 1 on the opposite meridian.
        across = (r < 0) | (r >= height)
        row = jnp.where(r < 0, -1 - r, jnp.where(r >= height, 2 * height - 1 - r, r))
        col = jnp.where(across, jnp.mod(c + width // 2, width), c)
        return flat[row * width + col]

    # The four taps in one gather (one fused loop to compile, not four).
    taps = fetch(
        jnp.stack([r0, r0, r1, r1], axis=-1), jnp.stack([c0, c1, c0, c1], axis=-1)
    )
    top = _lerp(taps[..., 0, :], taps[..., 1, :], fx)
    bottom = _lerp(taps[..., 2, :], taps[..., 3, :], fx)
    return _lerp(top, bottom, fy)


# --------------------------------------------------------------------------------
# Cube maps: seamless borders, mips, lookups
# --------------------------------------------------------------------------------


def _padded_corners(size: int) -> list[tuple[int, int, int, int, int]]:
    """``(face, i, j, i_in, j_in)`` of the 24 corners of the padded faces.

    ``i, j``: the corner's row and column in the ``(size + 2)^2`` grid; ``i_in,
    j_in``: the face's own corner texel beside it.
    """
    p = size + 2
    return [
        (f, i, j, 1 if i == 0 else p - 2, 1 if j == 0 else p - 2)
        for f in range(6)
        for i, j in ((0, 0), (0, p - 1), (p - 1, 0), (p - 1, p - 1))
    ]


@functools.lru_cache(maxsize=32)
def _border_sources(size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gather indices building the padded faces from the flat ``6 size^2`` texels.

    Returns ``(source, corner_position, corner_sources)``: ``source[k]`` is the
    texel copied to padded texel ``k`` (of ``6 (size + 2)^2``); the 24 border
    corners ``corner_position`` are instead the mean of the three texels
    ``corner_sources`` around the cube corner (own corner texel first).
    """
    p = size + 2
    # Virtual texel centres of the padded grid, in face coordinates s_c, t_c.
    c = 2.0 * (np.arange(-1, size + 1, dtype=np.float64) + 0.5) / size - 1.0
    tc, sc = np.meshgrid(c, c, indexing="ij")
    d = (
        _FACE_FRAMES[:, None, None, 0, :]
        + sc[None, :, :, None] * _FACE_FRAMES[:, None, None, 1, :]
        + tc[None, :, :, None] * _FACE_FRAMES[:, None, None, 2, :]
    )
    face, s, t = (np.asarray(a) for a in _np_direction_to_cube(d))
    # A border centre lies within the neighbour's first texel row: the texel
    # containing its projection is the adjacent one (along the edge too: the
    # projection moves it by less than half a texel towards the edge's middle).
    col = np.clip(np.floor(s * size), 0, size - 1).astype(np.int64)
    row = np.clip(np.floor(t * size), 0, size - 1).astype(np.int64)
    source = (face * size + row) * size + col
    # Interior texels are their own source (exact indices, no rounding).
    own = np.arange(6)[:, None, None] * size * size
    ii, jj = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    source[:, 1:-1, 1:-1] = own + ii * size + jj
    corners = []
    corner_sources = []
    for f, i, j, ii_in, jj_in in _padded_corners(size):
        corners.append((f * p + i) * p + j)
        corner_sources.append(
            [source[f, ii_in, jj_in], source[f, i, jj_in], source[f, ii_in, j]]
        )
    return (
        source.reshape(-1),
        np.asarray(corners, dtype=np.int64),
        np.asarray(corner_sources, dtype=np.int64),
    )


def _np_direction_to_cube(d: np.ndarray) -> tuple[np.ndarray, ...]:
    # float64 NumPy twin of direction_to_cube, for the static border tables.
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ax, ay, az = np.abs(x), np.abs(y), np.abs(z)
    is_x = (ax >= ay) & (ax >= az)
    is_y = ~is_x & (ay >= az)
    face = np.where(
        is_x,
        np.where(x >= 0, 0, 1),
        np.where(is_y, np.where(y >= 0, 2, 3), np.where(z >= 0, 4, 5)),
    )
    sc = np.select([face == 0, face == 1, face == 5], [-z, z, -x], default=x)
    tc = np.select([face == 2, face == 3], [z, -z], default=-y)
    ma = np.where(is_x, ax, np.where(is_y, ay, az))
    return face, 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)


# The border texels of a padded face, by edge: padded (row, column) of the k-th
# border texel (k = 0 .. size - 1) of the top, bottom, left and right edge.
def _edge_texels(size: int, edge: int, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    last = size + 1
    fixed = np.full_like(k, (0, last, 0, last)[edge])
    return (fixed, k + 1) if edge < 2 else (k + 1, fixed)


# How a row or column index of a neighbour's texel follows k along an edge.
_EDGE_FORMS = ("first", "last", "along", "reverse")


def _edge_form(form: str, size: int, k: Any) -> Any:
    return {
        "first": 0 * k,
        "last": 0 * k + (size - 1),
        "along": k,
        "reverse": (size - 1) - k,
    }[form]


@functools.cache
def _edge_maps() -> tuple[tuple[int, int, int, str, str], ...]:
    """``(face, edge, neighbour, row form, column form)`` of the 24 face edges.

    The texel a border texel copies (:func:`_border_sources`, from the float64
    projection of its centre) is the neighbour face's first or last row or
    column, at ``k`` or ``size - 1 - k`` along the edge: the cube's adjacency,
    read off the projection at two sizes so that each index is one of
    :data:`_EDGE_FORMS` of ``k`` for every size.
    """
    maps = []
    for face in range(6):
        for edge in range(4):
            candidates = None
            for size in (4, 5):
                table = _border_sources(size)[0].reshape(6, size + 2, size + 2)
                k = np.arange(size)
                source = table[(face, *_edge_texels(size, edge, k))]
                neighbour, rest = np.divmod(source, size * size)
                row, col = np.divmod(rest, size)
                assert np.all(neighbour == neighbour[0])
                found = {
                    (int(neighbour[0]), r, c)
                    for r in _EDGE_FORMS
                    for c in _EDGE_FORMS
                    if np.array_equal(_edge_form(r, size, k), row)
                    and np.array_equal(_edge_form(c, size, k), col)
                }
                candidates = found if candidates is None else candidates & found
            assert candidates is not None and len(candidates) == 1
            ((neighbour_face, row_form, col_form),) = candidates
            maps.append((face, edge, neighbour_face, row_form, col_form))
    return tuple(maps)


# Offset and slope of each form: index = offset + slope k, offset in units of
# size - 1.
_FORM_COEFFICIENTS = {
    "first": (0, 0),
    "last": (1, 0),
    "along": (0, 1),
    "reverse": (1, -1),
}


# In the program, from iota and the 24 edge maps: no (6 (size + 2)^2,) index
# table is baked into every program that pads a cube (6.3 MB at 512^2 faces).
@functools.partial(jax.jit, static_argnames=("size",))
def _padded_sources(size: int) -> Array:
    k = jnp.arange(size, dtype=jnp.int32)[None, :]
    rows = np.zeros((4, 6, 5), np.int64)  # edge, face: neighbour, row, column
    for face, edge, neighbour, row_form, col_form in _edge_maps():
        rows[edge, face] = (neighbour, *_FORM_COEFFICIENTS[row_form], 0, 0)
        rows[edge, face, 3:] = _FORM_COEFFICIENTS[col_form]

    def edge_sources(edge: int) -> Array:
        # (6, size): the flat index of the texel each border texel of `edge` copies.
        n, ar, br, ac, bc = (
            np.asarray(rows[edge, :, m : m + 1], np.int32) for m in range(5)
        )
        last = size - 1
        return (n * size + ar * last + br * k) * size + ac * last + bc * k

    top, bottom, left, right = (edge_sources(e) for e in range(4))
    faces = jnp.arange(6, dtype=jnp.int32)[:, None, None]
    inner = jnp.arange(size, dtype=jnp.int32)
    own = (faces * size + inner[None, :, None]) * size + inner[None, None, :]
    middle = jnp.concatenate([left[:, :, None], own, right[:, :, None]], axis=2)
    # The corners are placeholders (texel 0): _pad_faces overwrites them.
    corner = jnp.zeros((6, 1), jnp.int32)
    top_row = jnp.concatenate([corner, top, corner], axis=1)[:, None, :]
    bottom_row = jnp.concatenate([corner, bottom, corner], axis=1)[:, None, :]
    table = jnp.concatenate([top_row, middle, bottom_row], axis=1)
    return table.reshape(-1)


@functools.cache
def _border_corners(size: int) -> tuple[np.ndarray, np.ndarray]:
    """``(corner_position, corner_sources)`` of :func:`_border_sources`, by the maps."""
    p = size + 2
    edges = {(f, e): (n, r, c) for f, e, n, r, c in _edge_maps()}

    def border(face: int, edge: int, k: int) -> int:
        neighbour, row_form, col_form = edges[(face, edge)]
        row = _edge_form(row_form, size, k)
        col = _edge_form(col_form, size, k)
        return (neighbour * size + row) * size + col

    corners = []
    corner_sources = []
    for f, i, j, ii_in, jj_in in _padded_corners(size):
        corners.append((f * p + i) * p + j)
        own = (f * size + ii_in - 1) * size + jj_in - 1
        along_row = border(f, 0 if i == 0 else 1, jj_in - 1)
        along_col = border(f, 2 if j == 0 else 3, ii_in - 1)
        corner_sources.append([own, along_row, along_col])
    return np.asarray(corners, np.int32), np.asarray(corner_sources, np.int32)


def _pad_faces(faces: Array) -> Array:
    """Faces with their seamless one-texel border, flattened: ``(6 (S+2)^2, C)``."""
    size = int(faces.shape[1])
    channels = int(faces.shape[-1])
    corner_position, corner_sources = _border_corners(size)
    flat = faces.reshape(6 * size * size, channels)
    if 6 * (size + 2) ** 2 <= _MAX_BAKED_TEXELS:
        # int32 whatever the x64 mode (the tables are cached across it).
        source = jnp.asarray(_border_sources(size)[0], jnp.int32)
    else:
        source = _padded_sources(size)
    padded = flat[source]
    c = flat[jnp.asarray(corner_sources, jnp.int32)]  # (24, 3, channels)
    # Mean of three as c0 + ((c1 - c0) + (c2 - c0)) / 3: exact for a constant.
    mean = c[:, 0] + ((c[:, 1] - c[:, 0]) + (c[:, 2] - c[:, 0])) / 3.0
    return padded.at[jnp.asarray(corner_position, jnp.int32)].set(mean)


def build_cube_mips(
    faces: Float[ArrayLike, "6 size size channels"], *, num_levels: int | None = None
) -> tuple[Float[Array, "6 _ _ channels"], ...]:
    r"""Mip chain of a cube map by 2x2 box filtering of each face.

    .. math:: L^{(m+1)}_{f,i,j} = \tfrac{1}{4}\big(L^{(m)}_{f,2i,2j} +
       L^{(m)}_{f,2i,2j+1} + L^{(m)}_{f,2i+1,2j} + L^{(m)}_{f,2i+1,2j+1}\big)

    Each face is filtered on its own (the box weights are texel-space, not
    solid-angle weights, as GPU mip generation does); lookups stay seamless
    because :func:`make_cube_map` pads every level.

    Args:
        faces: Level 0, ``(6, size, size, channels)``.
        num_levels: Number of levels including level 0, a static Python int;
            ``None`` (default) goes down to 1x1 and needs ``size`` a power of two.
            ``size`` must be divisible by :math:`2^{\text{num\_levels} - 1}`.

    Returns:
        The levels, level 0 (``faces`` itself) first; level ``m`` has size
        ``size / 2^m``. Linear in ``faces``.

    Raises:
        ValueError: If the shape is not a cube map's or the size cannot be halved
            ``num_levels - 1`` times.

    References:
        Williams. "Pyramidal Parametrics". SIGGRAPH 1983.
        https://doi.org/10.1145/964967.801126

    Examples:
        >>> levels = build_cube_mips(jnp.ones((6, 4, 4, 3)))
        >>> [level.shape[1] for level in levels], float(levels[-1][0, 0, 0, 0])
        ([4, 2, 1], 1.0)
    """
    faces = jnp.asarray(faces)
    if not jnp.issubdtype(faces.dtype, jnp.floating):
        faces = faces.astype(jnp.result_type(float))
    size = _check_faces(faces)
    if num_levels is None:
        if size & (size - 1):
            raise ValueError(
                f"a full mip chain needs a power-of-two face size, got {size}"
            )
        num_levels = size.bit_length()
    num_levels = _check_size("num_levels", num_levels)
    if size % (1 << (num_levels - 1)):
        raise ValueError(
            f"face size {size} cannot be halved {num_levels - 1} times "
            f"(num_levels={num_levels})"
        )
    levels = [faces]
    for _ in range(num_levels - 1):
        x = levels[-1]
        half = x.shape[1] // 2
        x = x.reshape(6, half, 2, half, 2, x.shape[-1])
        # Pairwise sums: exact for a constant (2c + 2c = 4c, times 1/4).
        a = x[:, :, 0, :, 0] + x[:, :, 0, :, 1]
        b = x[:, :, 1, :, 0] + x[:, :, 1, :, 1]
        levels.append(0.25 * (a + b))
    return tuple(levels)


def make_cube_map(
    levels: Float[ArrayLike, "6 size size channels"]
    | Sequence[Float[ArrayLike, "6 _ _ channels"]],
) -> CubeMap:
    r"""A :class:`CubeMap` from its faces or its mip levels, with seamless borders.

    .. math:: P_f = \begin{pmatrix} \bar c & B_{top} & \bar c \\ B_{left} & L_f &
       B_{right} \\ \bar c & B_{bottom} & \bar c \end{pmatrix}

    Each level ``L_f`` gets a border ``B`` of the adjacent texels of the four
    neighbouring faces and corners :math:`\bar c`, the mean of the three texels at
    the cube corner (see the module docstring). Use :func:`build_cube_mips` for a
    box-filtered chain, or pass prefiltered levels.

    Args:
        levels: One ``(6, size, size, channels)`` array (a single level) or a
            sequence of levels whose sizes halve from one to the next.

    Returns:
        The cube map, in the dtype of level 0. Linear in the texel values.

    Raises:
        ValueError: If a level is not ``(6, s, s, channels)``, the sizes do not
            halve, or the channel counts differ.

    References:
        Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
        Core Profile)", section 8.13.1 (seamless cube map filtering). Khronos
        Group, 2022. https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    Examples:
        >>> cube = make_cube_map(build_cube_mips(jnp.ones((6, 4, 4, 3))))
        >>> cube.num_levels, cube.padded.shape
        (3, (366, 3))
    """
    if isinstance(levels, jax.Array | np.ndarray) and np.ndim(levels) == 4:
        levels = [levels]
    arrays = [jnp.asarray(level) for level in levels]  # type: ignore[union-attr]
    if not arrays:
        raise ValueError("a cube map needs at least one level")
    dtype = _image_dtype(arrays[0])
    arrays = [a.astype(dtype) for a in arrays]
    size = _check_faces(arrays[0], "level 0")
    for m, a in enumerate(arrays[1:], start=1):
        want = size >> m
        if _check_faces(a, f"level {m}") != want or want << m != size:
            raise ValueError(
                f"level {m} must have size {size} / 2^{m}, got shape {a.shape} "
                f"(level 0 has size {size})"
            )
        if a.shape[-1] != arrays[0].shape[-1]:
            raise ValueError(
                f"level {m} has {a.shape[-1]} channels, level 0 has "
                f"{arrays[0].shape[-1]}"
            )
    padded = jnp.concatenate([_pad_faces(a) for a in arrays], axis=0)
    return CubeMap(levels=tuple(arrays), padded=padded)


def _cube_bilinear(
    padded: Array,
    face: Array,
    s: Array,
    t: Array,
    size: Array | int,
    offset: Array | int,
) -> Array:
    # Bilinear on one padded level: padded coordinates x = s S - 1/2 + 1 lie in
    # [1/2, S + 1/2], so the four taps stay inside the (S + 2)^2 padded face.
    size_f = jnp.asarray(size).astype(s.dtype)
    x = s * size_f + 0.5
    y = t * size_f + 0.5
    x0 = jnp.clip(jnp.floor(x), 0.0, size_f)
    y0 = jnp.clip(jnp.floor(y), 0.0, size_f)
    fx = jnp.clip(x - x0, 0.0, 1.0)
    fy = jnp.clip(y - y0, 0.0, 1.0)
    p = jnp.asarray(size) + 2
    base = offset + (face * p + y0.astype(jnp.int32)) * p + x0.astype(jnp.int32)
    # The four taps in one gather (one fused loop to compile, not four).
    taps = padded[jnp.stack([base, base + 1, base + p, base + p + 1], axis=-1)]
    top = _lerp(taps[..., 0, :], taps[..., 1, :], fx)
    bottom = _lerp(taps[..., 2, :], taps[..., 3, :], fx)
    return _lerp(top, bottom, fy)


def lookup_cube(
    cube: CubeMap, direction: Float[ArrayLike, "*batch 3"]
) -> Float[Array, "*batch channels"]:
    r"""Seamless bilinear lookup of a cube map's level 0 in a direction.

    With :math:`(f, s, t)` = :func:`direction_to_cube` and :math:`x = s\,S - 1/2`,
    :math:`y = t\,S - 1/2` (texel centres at integers),

    .. math:: L = \operatorname{lerp}\big(\operatorname{lerp}(P_{y_0 x_0},
       P_{y_0, x_0 + 1}, f_x),\ \operatorname{lerp}(P_{y_0 + 1, x_0},
       P_{y_0 + 1, x_0 + 1}, f_x),\ f_y\big)

    on the padded face :math:`P_f` of :func:`make_cube_map`, whose border makes the
    lookup continuous across every edge and corner.

    Args:
        cube: The cube map.
        direction: Direction, world frame; need not be unit length.

    Returns:
        Interpolated values, the cube map's dtype. Linear in the texel values;
        piecewise smooth in ``direction``.

    References:
        Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
        Core Profile)", sections 8.13-8.14. Khronos Group, 2022.
        https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    Examples:
        >>> faces = jnp.arange(6.0).reshape(6, 1, 1, 1)  # face index as value
        >>> cube = make_cube_map(faces)
        >>> lookup_cube(cube, jnp.array([0.0, -1.0, 0.0])).tolist()  # -Y centre
        [3.0]
    """
    return _lookup_cube(cube, jnp.asarray(direction))


# The lookups compile as one program per shape, also when called eagerly (each
# operation of an eager call would otherwise compile on its own).
@jax.jit
def _lookup_cube(cube: CubeMap, direction: Array) -> Array:
    dtype = cube.padded.dtype
    face, s, t = direction_to_cube(direction.astype(dtype))
    return _cube_bilinear(cube.padded, face, s, t, cube.size, 0)


def lookup_cube_trilinear(
    cube: CubeMap,
    direction: Float[ArrayLike, "*#batch 3"],
    level: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch channels"]:
    r"""Trilinear lookup: seamless bilinear in two mip levels, blended linearly.

    .. math:: L(\omega, \lambda) = \operatorname{lerp}\big(L_{m}(\omega),\
       L_{m+1}(\omega),\ \lambda - m\big), \quad m = \lfloor \lambda \rfloor,

    with :math:`\lambda` clamped to :math:`[0, M - 1]` for ``M`` levels and
    :math:`L_m` the bilinear lookup of level ``m`` (as :func:`lookup_cube`). Only the
    two levels needed are read, whatever ``M``.

    Args:
        cube: The cube map and its mips.
        direction: Direction, world frame; need not be unit length.
        level: Fractional mip level :math:`\lambda` (0 = finest).

    Returns:
        Interpolated values, the cube map's dtype. Linear in the texel values;
        piecewise smooth in ``direction`` and ``level`` (gradient in ``level``:
        the difference of the two levels, zero where it is clamped).

    References:
        Williams. "Pyramidal Parametrics". SIGGRAPH 1983.
        https://doi.org/10.1145/964967.801126

    Examples:
        >>> levels = [jnp.zeros((6, 2, 2, 1)), jnp.ones((6, 1, 1, 1))]
        >>> cube = make_cube_map(levels)
        >>> lookup_cube_trilinear(cube, jnp.array([0.0, 0.0, 1.0]), 0.25).tolist()
        [0.25]
    """
    return _lookup_cube_trilinear(cube, jnp.asarray(direction), jnp.asarray(level))


@jax.jit
def _lookup_cube_trilinear(cube: CubeMap, direction: Array, level: Array) -> Array:
    dtype = cube.padded.dtype
    direction = direction.astype(dtype)
    level = level.astype(dtype)
    batch = jnp.broadcast_shapes(direction.shape[:-1], level.shape)
    direction = jnp.broadcast_to(direction, (*batch, 3))
    level = jnp.broadcast_to(level, batch)
    face, s, t = direction_to_cube(direction)
    num = cube.num_levels
    sizes = [cube.size >> m for m in range(num)]
    offsets = np.cumsum([0] + [6 * (n + 2) ** 2 for n in sizes])[:-1]
    level = jnp.clip(level, 0.0, num - 1.0)
    m0 = jnp.clip(jnp.floor(level), 0.0, max(num - 2, 0)).astype(jnp.int32)
    m1 = jnp.minimum(m0 + 1, num - 1)
    frac = jnp.clip(level - m0.astype(dtype), 0.0, 1.0)
    size_table = jnp.asarray(sizes, jnp.int32)
    offset_table = jnp.asarray(offsets, jnp.int32)
    # Both levels along a new axis: their eight taps are one gather.
    both = _cube_bilinear(
        cube.padded,
        face[..., None],
        s[..., None],
        t[..., None],
        jnp.stack([size_table[m0], size_table[m1]], axis=-1),
        jnp.stack([offset_table[m0], offset_table[m1]], axis=-1),
    )
    return _lerp(both[..., 0, :], both[..., 1, :], frac)


# --------------------------------------------------------------------------------
# Conversions
# --------------------------------------------------------------------------------


def equirect_to_cube(
    image: Float[ArrayLike, "height width channels"], *, size: int
) -> Float[Array, "6 size size channels"]:
    r"""Resample an equirectangular map to cube faces (bilinear, at texel centres).

    .. math:: C_{f,i,j} = \text{lookup\_equirect}(\text{image},\ \omega_{f,i,j})

    at the cube texel centres :math:`\omega_{f,i,j}`
    (:func:`cube_texel_directions`). Point sampling: choose ``size`` near
    ``width / 4`` (the cube texel then matches the equirectangular one at the face
    centres); far smaller sizes alias, prefiltering is :mod:`jaxpbr.ibl`'s job.

    Args:
        image: ``(height, 2 height, channels)`` map.
        size: Texels per face edge, a static Python int.

    Returns:
        Faces in the module's layout, the image's dtype; a constant image gives
        the same constant exactly. Linear in ``image``.

    References:
        Greene. "Environment Mapping and Other Applications of World
        Projections". IEEE Computer Graphics and Applications 6(11), 1986.
        https://doi.org/10.1109/MCG.1986.276658

    Examples:
        >>> faces = equirect_to_cube(jnp.full((8, 16, 3), 0.5), size=4)
        >>> faces.shape, float(faces[3, 1, 2, 0])
        ((6, 4, 4, 3), 0.5)
    """
    image = jnp.asarray(image)
    dtype = _image_dtype(image)
    _check_equirect(image)
    size = _check_size("size", size)
    directions = cube_texel_directions(size, dtype=dtype)
    return lookup_equirect(image.astype(dtype), directions)


def cube_to_equirect(
    faces: Float[ArrayLike, "6 size size channels"], *, height: int
) -> Float[Array, "height width channels"]:
    r"""Resample cube faces to an equirectangular map (seamless bilinear).

    .. math:: E_{i,j} = \text{lookup\_cube}(\text{faces},\ \omega_{i,j})

    at the equirectangular texel centres :math:`\omega_{i,j}`
    (:func:`equirect_texel_directions`), ``width = 2 height``.

    Args:
        faces: ``(6, size, size, channels)`` cube map (level 0).
        height: Rows of the result, a static Python int.

    Returns:
        ``(height, 2 height, channels)`` map, the faces' dtype; constant faces
        give the same constant exactly. Linear in ``faces``.

    References:
        Greene. "Environment Mapping and Other Applications of World
        Projections". IEEE Computer Graphics and Applications 6(11), 1986.
        https://doi.org/10.1109/MCG.1986.276658

    Examples:
        >>> image = cube_to_equirect(jnp.full((6, 4, 4, 3), 2.0), height=8)
        >>> image.shape, float(image[0, 5, 1])
        ((8, 16, 3), 2.0)
    """
    faces = jnp.asarray(faces)
    dtype = _image_dtype(faces)
    faces = faces.astype(dtype)
    size = _check_faces(faces)
    height = _check_size("height", height)
    directions = equirect_texel_directions(height, dtype=dtype)
    face, s, t = direction_to_cube(directions)
    return _cube_bilinear(_pad_faces(faces), face, s, t, size, 0)


# --------------------------------------------------------------------------------
# Importance sampling
# --------------------------------------------------------------------------------


def _inclusive_cdf(weights: Array, total: Array) -> Array:
    # Cumulative sums over the last axis, normalised, the last entry exactly 1 (so
    # that every u < 1 finds an entry above it). Zero totals give a uniform cdf.
    n = weights.shape[-1]
    uniform = jnp.arange(1, n + 1, dtype=weights.dtype) / n
    ok = total > 0
    safe_total = jnp.where(ok, total, jnp.ones_like(total))
    cdf = jnp.cumsum(weights, axis=-1) / safe_total[..., None]
    cdf = jnp.where(ok[..., None], cdf, uniform)
    return jnp.concatenate(
        [jnp.minimum(cdf[..., :-1], 1.0), jnp.ones_like(cdf[..., -1:])], axis=-1
    )


def environment_distribution(
    image: Float[ArrayLike, "height width 3"],
) -> EnvironmentDistribution:
    r"""Precompute the luminance-weighted sampling distribution of an environment.

    .. math:: P_{ij} = \frac{Y_{ij}\,\Delta\Omega_i}{\sum_{kl} Y_{kl}\,
       \Delta\Omega_k}, \qquad P_i = \sum_j P_{ij}, \quad P_{j \mid i} =
       \frac{P_{ij}}{P_i}, \qquad p_{ij} = \frac{P_{ij}}{\Delta\Omega_i},

    with :math:`Y = \max(\text{luminance}, 0)` (:func:`jaxpbr.color.luminance`) and
    :math:`\Delta\Omega_i` the texel solid angle
    (:func:`equirect_texel_solid_angles`; :math:`\propto \sin\theta_i`). A black
    map gets the uniform density :math:`1 / (4\pi)`. Jittable; the caller caches
    the result.

    Args:
        image: ``(height, 2 height, 3)`` linear RGB environment.

    Returns:
        The marginal and conditional cdfs and the per-texel solid-angle pdf, in
        the image's dtype. Differentiable in ``image`` (see the gradient contract
        in the module docstring).

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (image infinite lights). MIT Press, 2023.
        https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.6.7 (piecewise-constant 2D distributions). Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> dist = environment_distribution(jnp.ones((2, 4, 3)))
        >>> round(float(dist.pdf[0, 0]) * 4 * math.pi, 5)  # uniform: 1 / (4 pi)
        1.0
    """
    image = jnp.asarray(image)
    dtype = _image_dtype(image)
    image = image.astype(dtype)
    height, _, channels = _check_equirect(image)
    if channels != 3:
        raise ValueError(f"the environment must be RGB (3 channels), got {channels}")
    omega = jnp.asarray(_np_equirect_row_solid_angles(height), dtype)
    lum = jnp.maximum(color.luminance(image), 0.0)
    weights = lum * omega[:, None]
    row_sums = jnp.sum(weights, axis=-1)
    total = jnp.sum(row_sums)
    black = total <= 0
    # A black map samples uniformly on the sphere: weights = solid angles.
    uniform = jnp.broadcast_to(omega[:, None], weights.shape)
    weights = jnp.where(black, uniform, weights)
    row_sums = jnp.where(black, jnp.sum(uniform, axis=-1), row_sums)
    total = jnp.where(black, jnp.sum(row_sums), total)
    conditional_cdf = _inclusive_cdf(weights, row_sums)
    marginal_cdf = _inclusive_cdf(row_sums, total)
    # p = P_ij / dOmega_i = Y_ij / total, without dividing by small solid angles.
    safe_total = jnp.where(total > 0, total, jnp.ones_like(total))
    pdf = jnp.where(black, jnp.full_like(lum, 1.0 / (4.0 * _PI)), lum / safe_total)
    return EnvironmentDistribution(
        marginal_cdf=marginal_cdf, conditional_cdf=conditional_cdf, pdf=pdf
    )


def _count_at_most(cdf: Array, offset: Array | int, n: int, u: Array) -> Array:
    """Number of entries ``<= u`` of the sorted ``cdf[offset : offset + n]``.

    Bisection with one gather per step (a static, unrolled loop), so that each
    sample reads its own row without materialising a ``(batch, width)`` array.
    """
    lo = jnp.zeros(u.shape, jnp.int32)
    hi = jnp.full(u.shape, n, jnp.int32)
    for _ in range(max(n, 1).bit_length() + 1):
        active = lo < hi
        mid = (lo + hi) // 2
        go_right = cdf[offset + jnp.minimum(mid, n - 1)] <= u
        lo = jnp.where(active & go_right, mid + 1, lo)
        hi = jnp.where(active & ~go_right, mid, hi)
    return lo


def sample_environment(
    u: Float[ArrayLike, "*batch 2"], distribution: EnvironmentDistribution
) -> tuple[Float[Array, "*batch 3"], Float[Array, "*batch"]]:
    r"""Map ``u`` to a direction distributed as the environment's luminance.

    The row ``i`` is the one with :math:`c_{i-1} \le u_0 < c_i` in the marginal
    cdf, the column ``j`` likewise in row ``i``'s conditional cdf with ``u_1``; the
    remainders :math:`u'_k \in [0, 1)` (e.g. :math:`u'_0 = (u_0 - c_{i-1}) / P_i`)
    place the direction uniformly in solid angle inside the texel:

    .. math:: \cos\theta = \cos\theta_i - u'_0\,(\cos\theta_i - \cos\theta_{i+1}),
       \quad \phi = \phi_j + u'_1\,\Delta\phi, \qquad p(\omega) =
       \frac{P_{ij}}{\Delta\Omega_i}.

    For random directions pass ``u = jaxpbr.sampling.uniform_2d(key, shape)``.

    Args:
        u: Uniform numbers in :math:`[0, 1)^2`; ``u[..., 0]`` picks the row
            (polar angle), ``u[..., 1]`` the column (azimuth).
        distribution: From :func:`environment_distribution`.

    Returns:
        ``(direction, pdf)``: unit directions (world frame) and their density with
        respect to solid angle, in 1/sr (the texel's entry of
        ``distribution.pdf``). Directions have no gradient with respect to the
        distribution (the texel choice is discrete); the pdf is differentiable in
        ``distribution.pdf``.

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (image infinite lights). MIT Press, 2023.
        https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

        Pharr, Jakob, Humphreys. "Physically Based Rendering", 3rd ed., section
        13.6.7 (piecewise-constant 2D distributions). Morgan Kaufmann, 2016.
        https://pbr-book.org/3ed-2018/Monte_Carlo_Integration/2D_Sampling_with_Multidimensional_Transformations

    Examples:
        >>> image = jnp.zeros((2, 4, 3)).at[0, 1].set(1.0)  # one bright texel
        >>> dist = environment_distribution(image)
        >>> d, pdf = sample_environment(jnp.array([0.5, 0.5]), dist)
        >>> [round(c, 4) for c in d.tolist()], round(float(pdf), 4)  # 1 / (pi / 2)
        ([0.6124, 0.5, -0.6124], 0.6366)
    """
    # Derivation. P(row i, column j) = (c_i - c_{i-1}) (c_{j|i} - c_{j-1|i}) =
    # P_i P_{j|i} = P_ij by inversion of the two discrete cdfs; u'_0 and u'_1 are
    # again independent and uniform on [0, 1) given (i, j) (the cdf inversion of a
    # uniform number leaves the remainder uniform). cos(theta) affine in u'_0 and
    # phi affine in u'_1 are uniform on the texel's ranges, and d omega =
    # d(cos theta) d(phi), so the density inside the texel is 1 / dOmega_i and
    # p(omega) = P_ij / dOmega_i.
    u = jnp.asarray(u)
    dist = jax.lax.stop_gradient(distribution)
    dtype = dist.pdf.dtype
    u = u.astype(dtype)
    height, width = distribution.height, distribution.width
    u0, u1 = u[..., 0], u[..., 1]
    marginal = dist.marginal_cdf
    row = jnp.minimum(_count_at_most(marginal, 0, height, u0), height - 1)
    lo0 = jnp.where(row > 0, marginal[jnp.maximum(row - 1, 0)], 0.0)
    r0 = _below_one(_math.safe_div(u0 - lo0, marginal[row] - lo0))
    conditional = dist.conditional_cdf.reshape(-1)
    base = row * width
    col = jnp.minimum(_count_at_most(conditional, base, width, u1), width - 1)
    lo1 = jnp.where(col > 0, conditional[base + jnp.maximum(col - 1, 0)], 0.0)
    r1 = _below_one(_math.safe_div(u1 - lo1, conditional[base + col] - lo1))
    # Inside the texel, with 1 - cos and 1 + cos each accumulated from the nearer
    # pole (2 sin^2(theta_i / 2), 2 cos^2(theta_{i+1} / 2)) so that neither cancels.
    row_f = row.astype(dtype)
    half_step = 0.5 * _PI / height
    theta0 = (2.0 * half_step) * row_f
    theta1 = theta0 + 2.0 * half_step
    delta = 2.0 * jnp.sin(theta0 + half_step) * math.sin(half_step)
    one_minus_cos = 2.0 * jnp.sin(0.5 * theta0) ** 2 + r0 * delta
    one_plus_cos = 2.0 * jnp.cos(0.5 * theta1) ** 2 + (1.0 - r0) * delta
    cos_theta = 0.5 * (one_plus_cos - one_minus_cos)
    sin_theta = _math.safe_sqrt(one_minus_cos * one_plus_cos)
    phi = (_TWO_PI / width) * (col.astype(dtype) + r1) - _PI
    direction = jnp.stack(
        [sin_theta * jnp.cos(phi), cos_theta, sin_theta * jnp.sin(phi)], axis=-1
    )
    pdf = distribution.pdf.reshape(-1)[base + col]
    return direction, pdf


def pdf_environment(
    distribution: EnvironmentDistribution, direction: Float[ArrayLike, "*batch 3"]
) -> Float[Array, "*batch"]:
    r"""Solid-angle density of :func:`sample_environment` in a direction.

    .. math:: p(\omega) = \frac{Y_{ij}}{\sum_{kl} Y_{kl}\,\Delta\Omega_k}, \quad
       (i, j) = (\lfloor v h \rfloor, \lfloor u w \rfloor)

    for the texel that contains :math:`\omega` (:func:`direction_to_equirect_uv`).

    Args:
        distribution: From :func:`environment_distribution`.
        direction: Direction, world frame; need not be unit length.

    Returns:
        The density in 1/sr, the distribution's dtype; differentiable in
        ``distribution.pdf``, zero gradient in ``direction`` (piecewise constant).

    References:
        Pharr, Jakob, Humphreys. "Physically Based Rendering", 4th ed., section
        12.5.2 (image infinite lights). MIT Press, 2023.
        https://pbr-book.org/4ed/Light_Sources/Infinite_Area_Lights

    Examples:
        >>> dist = environment_distribution(jnp.ones((4, 8, 3)))
        >>> round(float(pdf_environment(dist, jnp.array([0.0, 1.0, 0.0]))), 5)
        0.07958
    """
    dtype = distribution.pdf.dtype
    height, width = distribution.height, distribution.width
    uv = jax.lax.stop_gradient(direction_to_equirect_uv(jnp.asarray(direction)))
    uv = uv.astype(dtype)
    col = jnp.clip(jnp.floor(uv[..., 0] * width), 0, width - 1).astype(jnp.int32)
    row = jnp.clip(jnp.floor(uv[..., 1] * height), 0, height - 1).astype(jnp.int32)
    return distribution.pdf.reshape(-1)[row * width + col]
