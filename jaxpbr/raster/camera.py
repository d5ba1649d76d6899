r"""Cameras and transforms: 4x4 view and projection matrices, OpenGL conventions.

The matrices are those of the OpenGL fixed-function pipeline (``gluLookAt``,
``gluPerspective``, ``glOrtho``): right-handed eye space with the camera at the
origin looking down :math:`-z` and :math:`+y` up; projection into clip space
:math:`(x, y, z, w)` whose view volume is :math:`-w \le x, y, z \le w`, so the near
plane maps to normalised depth :math:`z/w = -1` and the far plane to :math:`+1`.
Matrices act on column vectors, :math:`p_\text{clip} = P\,V\,p_\text{world}`, and are
stored row-major (``m[..., row, column]``). The window conventions (pixel centres,
row 0 at the top) are stated once in :mod:`jaxpbr.raster`.

References:
    Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
    Core Profile)", Khronos, 2019, section 13.6 (coordinate transformations).
    https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    The OpenGL Utility Library (GLU) 1.3 specification, sections 4.1
    (``gluPerspective``) and 4.2 (``gluLookAt``); ``glOrtho`` in the OpenGL 2.1
    reference pages.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from jaxpbr import _math

__all__ = [
    "axis_angle_matrix",
    "look_at",
    "orthographic",
    "perspective",
    "rigid_transform",
    "transform_points",
]

# Below this squared angle (rad^2) the Rodrigues coefficients are evaluated by their
# Taylor series: the first omitted terms, theta^6/5040 and theta^6/40320, are below
# 1e-16 there, and sin(theta)/theta itself would lose float32 digits (and its
# gradient divide by zero at theta = 0).
_SERIES_THETA_SQUARED = 1e-4


def _stack_matrix(rows: list[list[Array]]) -> Array:
    return jnp.stack([jnp.stack(row, axis=-1) for row in rows], axis=-2)


def look_at(
    eye: Float[ArrayLike, "*#batch 3"],
    target: Float[ArrayLike, "*#batch 3"],
    up: Float[ArrayLike, "*#batch 3"],
) -> Float[Array, "*batch 4 4"]:
    r"""World-to-eye (view) matrix of a camera at ``eye`` looking at ``target``.

    With :math:`f = \widehat{t - e}`, :math:`s = \widehat{f \times u}` and
    :math:`u' = s \times f` (``gluLookAt``):

    .. math::

        V = \begin{pmatrix} s^T & -s\cdot e \\ u'^T & -u'\cdot e \\
            -f^T & f\cdot e \\ 0 & 1 \end{pmatrix}

    so the camera looks down :math:`-z` of eye space with :math:`u'` as
    :math:`+y`. ``up`` need not be unit length or orthogonal to the view
    direction, but must not be parallel to it.

    Args:
        eye: Camera position, world units.
        target: Point the camera looks at, world units (not equal to ``eye``).
        up: Approximate up direction, world space.

    Returns:
        The view matrix (rigid: a rotation and a translation).

    References:
        GLU 1.3 specification, section 4.2 (``gluLookAt``).

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster import look_at
        >>> v = look_at(jnp.array([0.0, 0.0, 5.0]), jnp.zeros(3),
        ...             jnp.array([0.0, 1.0, 0.0]))
        >>> print(v[2])  # the origin is 5 units in front: eye-space z = -5
        [0. 0. 1. -5.]
    """
    eye, target, up = jnp.broadcast_arrays(
        jnp.asarray(eye), jnp.asarray(target), jnp.asarray(up)
    )
    f = _math.safe_normalize(target - eye)
    s = _math.safe_normalize(_math.cross(f, up))
    u = _math.cross(s, f)
    zero = jnp.zeros_like(f[..., 0])
    one = jnp.ones_like(zero)
    return _stack_matrix(
        [
            [s[..., 0], s[..., 1], s[..., 2], -_math.dot(s, eye)],
            [u[..., 0], u[..., 1], u[..., 2], -_math.dot(u, eye)],
            [-f[..., 0], -f[..., 1], -f[..., 2], _math.dot(f, eye)],
            [zero, zero, zero, one],
        ]
    )


def perspective(
    fov_y: Float[ArrayLike, "*#batch"],
    aspect: Float[ArrayLike, "*#batch"],
    near: Float[ArrayLike, "*#batch"],
    far: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 4 4"]:
    r"""Perspective projection matrix (``gluPerspective``), eye to clip space.

    With :math:`c = \cot(\theta_y / 2)`:

    .. math::

        P = \begin{pmatrix} c/a & 0 & 0 & 0 \\ 0 & c & 0 & 0 \\
            0 & 0 & \frac{f + n}{n - f} & \frac{2 f n}{n - f} \\
            0 & 0 & -1 & 0 \end{pmatrix}

    so :math:`w_\text{clip} = -z_\text{eye}` (the distance in front of the
    camera) and normalised depth :math:`z/w` runs from -1 at the near plane to +1
    at the far plane.

    Args:
        fov_y: Full vertical field of view, radians, in :math:`(0, \pi)`.
        aspect: Width over height of the image (``width / height`` pixels for
            square pixels), positive.
        near: Distance to the near plane, world units, positive.
        far: Distance to the far plane, world units, greater than ``near``.

    Returns:
        The projection matrix.

    References:
        GLU 1.3 specification, section 4.1 (``gluPerspective``); OpenGL 4.6
        core specification, section 13.6.

    Examples:
        >>> import math
        >>> from jaxpbr.raster import perspective
        >>> p = perspective(math.pi / 2, 1.0, 1.0, 3.0)
        >>> print(p[2])  # near plane z_eye = -1 maps to z/w = -1, far -3 to +1
        [ 0. 0. -2. -3.]
    """
    fov_y = jnp.asarray(fov_y)
    aspect = jnp.asarray(aspect)
    near = jnp.asarray(near)
    far = jnp.asarray(far)
    fov_y, aspect, near, far = jnp.broadcast_arrays(fov_y, aspect, near, far)
    c = 1.0 / jnp.tan(0.5 * fov_y)
    zero = jnp.zeros_like(c)
    return _stack_matrix(
        [
            [c / aspect, zero, zero, zero],
            [zero, c, zero, zero],
            [zero, zero, (far + near) / (near - far), 2.0 * far * near / (near - far)],
            [zero, zero, -jnp.ones_like(c), zero],
        ]
    )


def orthographic(
    left: Float[ArrayLike, "*#batch"],
    right: Float[ArrayLike, "*#batch"],
    bottom: Float[ArrayLike, "*#batch"],
    top: Float[ArrayLike, "*#batch"],
    near: Float[ArrayLike, "*#batch"],
    far: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 4 4"]:
    r"""Orthographic projection matrix (``glOrtho``), eye to clip space.

    .. math::

        P = \begin{pmatrix} \frac{2}{r - l} & 0 & 0 & -\frac{r + l}{r - l} \\
            0 & \frac{2}{t - b} & 0 & -\frac{t + b}{t - b} \\
            0 & 0 & \frac{-2}{f - n} & -\frac{f + n}{f - n} \\
            0 & 0 & 0 & 1 \end{pmatrix}

    The view box :math:`[l, r] \times [b, t] \times [-f, -n]` of eye space maps to
    the cube :math:`[-1, 1]^3`, with :math:`w = 1`.

    Args:
        left: Eye-space :math:`x` at the left edge of the image.
        right: Eye-space :math:`x` at the right edge (not equal to ``left``).
        bottom: Eye-space :math:`y` at the bottom edge.
        top: Eye-space :math:`y` at the top edge (not equal to ``bottom``).
        near: Distance to the near plane (may be negative: behind the camera).
        far: Distance to the far plane (not equal to ``near``).

    Returns:
        The projection matrix.

    References:
        OpenGL 2.1 reference pages, ``glOrtho``; OpenGL 4.6 core specification,
        section 13.6.

    Examples:
        >>> from jaxpbr.raster import orthographic
        >>> p = orthographic(-2.0, 2.0, -1.0, 1.0, 0.0, 10.0)
        >>> print(p[0, 0], p[1, 1], p[2, 2], p[2, 3])
        0.5 1.0 -0.2 -1.0
    """
    arrays = jnp.broadcast_arrays(
        *(jnp.asarray(a) for a in (left, right, bottom, top, near, far))
    )
    l, r, b, t, n, f = arrays
    zero = jnp.zeros_like(l)
    one = jnp.ones_like(l)
    return _stack_matrix(
        [
            [2.0 / (r - l), zero, zero, -(r + l) / (r - l)],
            [zero, 2.0 / (t - b), zero, -(t + b) / (t - b)],
            [zero, zero, -2.0 / (f - n), -(f + n) / (f - n)],
            [zero, zero, zero, one],
        ]
    )


def transform_points(
    matrix: Float[ArrayLike, "*#batch 4 4"],
    points: Float[ArrayLike, "*#batch num_vertices 3"],
) -> Float[Array, "*batch num_vertices 4"]:
    r"""Homogeneous transform of 3D points, :math:`p' = M\,(x, y, z, 1)^T`.

    The usual way to get the clip positions :func:`jaxpbr.raster.rasterize`
    takes: ``transform_points(projection @ view @ model, positions)``.

    Args:
        matrix: Transform acting on column vectors, row-major.
        points: Points, one per vertex (world or object space).

    Returns:
        The transformed homogeneous points :math:`(x, y, z, w)`, not divided by
        :math:`w`.

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster import transform_points
        >>> m = jnp.eye(4).at[:3, 3].set(jnp.array([1.0, 2.0, 3.0]))
        >>> transform_points(m, jnp.zeros((1, 3))).tolist()
        [[1.0, 2.0, 3.0, 1.0]]
    """
    matrix = jnp.asarray(matrix)
    points = jnp.asarray(points)
    batch = jnp.broadcast_shapes(matrix.shape[:-2], points.shape[:-2])
    m = jnp.broadcast_to(matrix, (*batch, 4, 4))[..., None, :, :]
    p = jnp.broadcast_to(points, (*batch, *points.shape[-2:]))
    return (
        m[..., 0] * p[..., 0:1]
        + m[..., 1] * p[..., 1:2]
        + m[..., 2] * p[..., 2:3]
        + m[..., 3]
    )


def axis_angle_matrix(
    axis_angle: Float[ArrayLike, "*batch 3"],
) -> Float[Array, "*batch 3 3"]:
    r"""Rotation matrix of an axis-angle vector (Rodrigues' formula).

    For :math:`r = \theta\,\hat k` (direction: the axis, right-handed; length:
    the angle in radians) and :math:`K = [r]_\times` its cross-product matrix,

    .. math:: R = I + \frac{\sin\theta}{\theta} K
        + \frac{1 - \cos\theta}{\theta^2} K^2

    with both coefficients taken from their Taylor series near
    :math:`\theta = 0`, so the rotation and its gradient are smooth there (the
    natural parameterisation of a pose to fit: three unconstrained numbers,
    no normalisation).

    Args:
        axis_angle: The rotation vector :math:`r`, radians.

    Returns:
        The rotation matrix (acts on column vectors).

    Gradient contract:
        Smooth everywhere, including :math:`r = 0`.

    References:
        Murray, Li, Sastry. "A Mathematical Introduction to Robotic
        Manipulation", CRC Press 1994, section 2.2 (Rodrigues' formula).

    Examples:
        >>> import jax.numpy as jnp
        >>> r = axis_angle_matrix(jnp.array([0.0, 0.0, jnp.pi / 2]))
        >>> (r @ jnp.array([1.0, 0.0, 0.0])).round(6).tolist()
        [0.0, 1.0, 0.0]
    """
    r = jnp.asarray(axis_angle)
    if r.shape[-1:] != (3,):
        raise ValueError(f"axis_angle must have a last axis of 3, got shape {r.shape}")
    t2 = _math.dot(r, r)
    small = t2 < _SERIES_THETA_SQUARED
    t2_safe = jnp.where(small, 1.0, t2)
    theta = jnp.sqrt(t2_safe)
    a = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, jnp.sin(theta) / theta)
    b = jnp.where(
        small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - jnp.cos(theta)) / t2_safe
    )
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    zero = jnp.zeros_like(x)
    k = _stack_matrix([[zero, -z, y], [z, zero, -x], [-y, x, zero]])
    eye = jnp.broadcast_to(jnp.eye(3, dtype=k.dtype), k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def rigid_transform(
    axis_angle: Float[ArrayLike, "*#batch 3"],
    translation: Float[ArrayLike, "*#batch 3"],
) -> Float[Array, "*batch 4 4"]:
    r"""Model matrix of a rotation then a translation, :math:`p' = R\,p + t`.

    Args:
        axis_angle: The rotation as :func:`axis_angle_matrix` takes it, radians.
        translation: The translation :math:`t`, world units.

    Returns:
        The 4x4 matrix :math:`\begin{pmatrix} R & t \\ 0 & 1 \end{pmatrix}`.

    Gradient contract:
        Smooth in both arguments (:func:`axis_angle_matrix`).

    Examples:
        >>> import jax.numpy as jnp
        >>> m = rigid_transform(jnp.zeros(3), jnp.array([1.0, 2.0, 3.0]))
        >>> m[:3, 3].tolist(), m[3].tolist()
        ([1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0])
    """
    r, t = jnp.broadcast_arrays(jnp.asarray(axis_angle), jnp.asarray(translation))
    rot = axis_angle_matrix(r)
    top = jnp.concatenate([rot, t[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(
        jnp.array([0.0, 0.0, 0.0, 1.0], top.dtype), (*top.shape[:-2], 1, 4)
    )
    return jnp.concatenate([top, bottom], axis=-2)
