r"""Directions <-> texture coordinates of equirectangular and cube maps.

The mappings of the conventions stated in :mod:`jaxpbr.envmap` (world frame
+y up, equirectangular ``(u, v)``, OpenGL cube faces and their ``(s, t)``), and
the checks and dtype helpers the package's modules share.
"""

from __future__ import annotations

import math
from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from jaxpbr import _math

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
# Small helpers
# --------------------------------------------------------------------------------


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

    with the major axis :math:`m_a` and :math:`(s_c, t_c)` of the table in
    :mod:`jaxpbr.envmap` (ties between axes go to x, then y).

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
    table of :mod:`jaxpbr.envmap` assigns to :math:`s_c, t_c` (e.g. +X:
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
