r"""Cameras and transforms: 4x4 view and projection matrices, OpenGL conventions.

The matrices are those of the OpenGL fixed-function pipeline (``gluLookAt``,
``gluPerspective``, ``glOrtho``): right-handed eye space with the camera at the
origin looking down :math:`-z` and :math:`+y` up; projection into clip space
:math:`(x, y, z, w)` whose view volume is :math:`-w \le x, y, z \le w`, so the near
plane maps to normalised depth :math:`z/w = -1` and the far plane to :math:`+1`.
Matrices act on column vectors, :math:`p_\text{clip} = P\,V\,p_\text{world}`, and are
stored row-major (``m[..., row, column]``). The window conventions (pixel centres,
row 0 at the top) are stated once in :mod:`jaxpbr.raster`.

Arguments are checked where they can be: concrete ones (NumPy or JAX arrays,
Python numbers) outside a constructor's domain raise ``ValueError`` naming the
argument and its range. Traced ones (under ``jit``, ``vmap`` or ``grad``) cannot
be inspected; for them each constructor documents the finite matrix it returns
instead (a fallback camera), whose gradients are finite too.

References:
    Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
    Core Profile)", Khronos, 2019, section 13.6 (coordinate transformations).
    https://registry.khronos.org/OpenGL/specs/gl/glspec46.core.pdf

    The OpenGL Utility Library (GLU) 1.3 specification, sections 4.1
    (``gluPerspective``) and 4.2 (``gluLookAt``); ``glOrtho`` in the OpenGL 2.1
    reference pages.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float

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


# look_at treats up as parallel to the view direction f when the sine of their
# angle is at most this many machine epsilons: f carries about one eps of
# rounding per component from its normalisation, so below a few eps the side
# vector f x up is rounding noise, and its direction with it.
_PARALLEL_ULPS = 16.0

# perspective clamps the vertical field of view to [_MIN_FOV, pi - _MIN_FOV]
# radians. At 1e-6 rad (0.2 arcseconds, far narrower than any real lens) the
# focal factor cot(fov / 2) is 2e6 and its derivative 2e12, finite in float32;
# pi - 1e-6 is distinct from pi in float32, whose spacing there is 2.4e-7, so the
# factor stays positive (tan(5e-7) = 5e-7) and the matrix invertible.
_MIN_FOV = 1e-6

# perspective clamps the aspect ratio to [_MIN_ASPECT, 1 / _MIN_ASPECT]: a
# million to one is beyond any image, and keeps cot(fov / 2) / aspect (at most
# 2e12) and its derivative finite in float32.
_MIN_ASPECT = 1e-6

# far / near of perspective's fallback depth range (a power of two, so that the
# fallback planes are exact): 1024 is a common real-time ratio (0.1 to 100 m) and
# keeps window depth resolution near the far plane reasonable (it falls as n / s^2).
_FALLBACK_DEPTH_RATIO = 1024.0

# orthographic replaces a zero extent (right == left, top == bottom, far == near)
# by this width, centred on the given value: the [-1, 1] of normalised device
# coordinates, so that the fallback maps that axis with unit scale.
_FALLBACK_EXTENT = 2.0


def _stack_matrix(rows: list[list[Array]]) -> Array:
    return jnp.stack([jnp.stack(row, axis=-1) for row in rows], axis=-2)


def _floats(*arrays: ArrayLike) -> list[Array]:
    """The arrays broadcast against each other, in their common floating dtype."""
    dtype = jnp.result_type(*arrays, float)
    return list(jnp.broadcast_arrays(*(jnp.asarray(a, dtype) for a in arrays)))


def _concrete(*arrays: ArrayLike) -> bool:
    return all(_math.is_concrete(a) for a in arrays)


def _require(
    ok: ArrayLike, name: str, expected: str, shown: dict[str, ArrayLike]
) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``ok`` holds everywhere.

    The message shows the arguments in ``shown`` at the first failing batch index
    (their trailing axes, such as a vector's 3, are kept).
    """
    ok = np.asarray(ok)
    if ok.all():
        return
    index = tuple(int(i) for i in np.argwhere(~ok)[0])
    got = ", ".join(f"{k}={np.asarray(v)[index]}" for k, v in shown.items())
    where = f" at batch index {index}" if index else ""
    raise ValueError(f"{name} must be {expected}, got {got}{where}")


def _max_abs(v: Float[Array, "*batch 3"]) -> Float[Array, "*batch"]:
    return jnp.maximum(
        jnp.maximum(jnp.abs(v[..., 0]), jnp.abs(v[..., 1])), jnp.abs(v[..., 2])
    )


def _unit_scaled(
    v: Float[Array, "*batch 3"], fallback: Float[Array, "*batch 3"]
) -> tuple[Float[Array, "*batch 3"], Bool[Array, "*batch"]]:
    """``v`` divided by its largest absolute component, and whether ``v`` is zero.

    The result has length in ``[1, sqrt(3)]``, so normalising it neither
    underflows nor overflows for any finite ``v`` (its direction is ``v``'s, and
    so is the gradient of its normalisation). A zero ``v`` (up to subnormals,
    which the CPU may flush) is replaced by ``fallback`` (double-where).
    """
    scale = _max_abs(v)
    zero = scale < float(jnp.finfo(v.dtype).tiny)
    safe_scale = jnp.where(zero, jnp.ones_like(scale), scale)
    return jnp.where(zero[..., None], fallback, v / safe_scale[..., None]), zero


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
    direction, but must not be zero or parallel to it.

    Degenerate arguments. Called with concrete arrays, ``look_at`` raises
    ``ValueError`` for them. Under ``jit``, ``vmap`` or ``grad`` (traced
    arguments, which cannot be inspected) it returns a rigid matrix instead:

    - ``eye == target`` (every coordinate of ``target - eye`` zero or subnormal):
      the camera looks along world :math:`-z`, :math:`f = (0, 0, -1)`;
    - ``up`` zero or parallel to :math:`f` (the sine of their angle at most 16
      machine epsilons): :math:`s` and :math:`u'` are the tangent frame of Duff
      et al. (2017) about :math:`-f`; looking straight down world :math:`-y`,
      :math:`s = +x` and :math:`u' = -z`.

    NaN arguments give NaN entries.

    Args:
        eye: Camera position, world units.
        target: Point the camera looks at, world units (not equal to ``eye``).
        up: Approximate up direction, world space (not zero, not parallel to
            ``target - eye``).

    Returns:
        The view matrix (rigid: a rotation and a translation).

    Raises:
        ValueError: For concrete arguments that are not finite, ``eye ==
            target``, or ``up`` zero or parallel to ``target - eye``; the message
            names the argument and the first batch index.

    Gradient contract:
        Smooth in all arguments away from the degenerate cases. There the
        gradient is finite: what a fallback replaces has zero gradient (the
        view direction's with respect to ``eye`` and ``target`` when they are
        equal, leaving the translation column; ``up``'s when it is parallel).

    References:
        GLU 1.3 specification, section 4.2 (``gluLookAt``). Duff, Burgess,
        Christensen, Hery, Kensler, Liani, Villemin. "Building an Orthonormal
        Basis, Revisited". Journal of Computer Graphics Techniques 6(1), 2017.

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.raster import look_at
        >>> v = look_at(jnp.array([0.0, 0.0, 5.0]), jnp.zeros(3),
        ...             jnp.array([0.0, 1.0, 0.0]))
        >>> print(v[2])  # the origin is 5 units in front: eye-space z = -5
        [0. 0. 1. -5.]
    """
    eye, target, up = (jnp.asarray(a) for a in (eye, target, up))
    concrete = _concrete(eye, target, up)
    if concrete:
        for name, vector in (("eye", eye), ("target", target), ("up", up)):
            value = np.asarray(vector)
            _require(np.isfinite(value).all(axis=-1), name, "finite", {name: value})
    view, coincident, parallel = _look_at(eye, target, up)
    if concrete:
        e, t, u = np.broadcast_arrays(*(np.asarray(a) for a in (eye, target, up)))
        _require(
            ~np.asarray(coincident),
            "target",
            "different from eye",
            {"eye": e, "target": t},
        )
        _require(
            ~np.asarray(parallel),
            "up",
            "non-zero and not parallel to the view direction target - eye",
            {"up": u, "target - eye": t - e},
        )
    return view


# Camera set-up mostly runs eagerly, where each operation would be a program of
# its own (compiled once per shape); one program per function compiles once.
@jax.jit
def _look_at(eye: Array, target: Array, up: Array) -> tuple[Array, Array, Array]:
    """The view matrix, and where ``eye == target`` and where up is parallel."""
    eye, target, up = _floats(eye, target, up)
    dtype = eye.dtype
    minus_z = jnp.broadcast_to(jnp.asarray([0.0, 0.0, -1.0], dtype), eye.shape)
    direction, coincident = _unit_scaled(target - eye, minus_z)
    f = _math.safe_normalize(direction)
    # A zero up is replaced by f itself, so that it counts as parallel below.
    up_scaled, _ = _unit_scaled(up, f)
    side = _math.cross(f, up_scaled)
    sine = _PARALLEL_ULPS * float(jnp.finfo(dtype).eps)
    parallel = _math.squared_norm(side) <= sine * sine * _math.squared_norm(up_scaled)
    tangent, _ = _math.orthonormal_basis(-f)
    s = _math.safe_normalize(jnp.where(parallel[..., None], tangent, side))
    u = _math.cross(s, f)
    zero = jnp.zeros_like(f[..., 0])
    one = jnp.ones_like(zero)
    view = _stack_matrix(
        [
            [s[..., 0], s[..., 1], s[..., 2], -_math.dot(s, eye)],
            [u[..., 0], u[..., 1], u[..., 2], -_math.dot(u, eye)],
            [-f[..., 0], -f[..., 1], -f[..., 2], _math.dot(f, eye)],
            [zero, zero, zero, one],
        ]
    )
    return view, coincident, parallel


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

    Arguments out of range. Concrete ones raise ``ValueError``. Under ``jit``,
    ``vmap`` or ``grad`` (traced arguments) the matrix is finite all the same:

    - ``fov_y`` is clamped to :math:`[10^{-6}, \pi - 10^{-6}]` and ``aspect`` to
      :math:`[10^{-6}, 10^6]` (always: valid values that far out are clamped
      too);
    - a ``near`` that is not positive and finite becomes ``far / 1024`` (or
      ``1 / 1024`` when ``far`` is not positive and finite either);
    - then a ``far`` that is not greater than ``near`` and finite becomes
      ``1024 near``;
    - ``near`` is at most the dtype's largest value over 2048 and ``far`` over 4
      (:math:`1.7 \cdot 10^{35}` and :math:`8.5 \cdot 10^{37}` in float32; always,
      as for ``fov_y``), so that no entry overflows.

    NaN arguments give NaN entries.

    Args:
        fov_y: Full vertical field of view, radians, in :math:`(0, \pi)`.
        aspect: Width over height of the image (``width / height`` pixels for
            square pixels), positive.
        near: Distance to the near plane, world units, positive.
        far: Distance to the far plane, world units, finite and greater than
            ``near``.

    Returns:
        The projection matrix.

    Raises:
        ValueError: For a concrete argument outside its range under Args
            (``far`` is compared with ``near`` when both are concrete); the
            message names the argument, its range and the first batch index.

    Gradient contract:
        Smooth in all arguments inside their ranges; zero with respect to an
        argument where it is clamped or replaced.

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
    if _math.is_concrete(fov_y):
        v = np.asarray(fov_y)
        _require((v > 0) & (v < math.pi), "fov_y", "in (0, pi) radians", {"fov_y": v})
    for name, arg in (("aspect", aspect), ("near", near)):
        if _math.is_concrete(arg):
            v = np.asarray(arg)
            _require((v > 0) & np.isfinite(v), name, "positive and finite", {name: v})
    if _math.is_concrete(far):
        v = np.asarray(far)
        _require(np.isfinite(v), "far", "finite", {"far": v})
    if _concrete(near, far):
        n, f = np.broadcast_arrays(np.asarray(near), np.asarray(far))
        _require(f > n, "far", "greater than near", {"near": n, "far": f})
    return _perspective(*(jnp.asarray(a) for a in (fov_y, aspect, near, far)))


@jax.jit
def _perspective(fov_y: Array, aspect: Array, near: Array, far: Array) -> Array:
    fov_y, aspect, near, far = _floats(fov_y, aspect, near, far)
    fov_y = jnp.clip(fov_y, _MIN_FOV, math.pi - _MIN_FOV)
    aspect = jnp.clip(aspect, _MIN_ASPECT, 1.0 / _MIN_ASPECT)
    # The fallbacks test for the bad values (not for the good ones), so that NaN
    # passes through. The where-selects give a replaced argument a zero gradient.
    far_usable = (far > 0) & jnp.isfinite(far)
    near_fallback = jnp.where(far_usable, far, jnp.ones_like(far))
    near = jnp.where(
        (near <= 0) | jnp.isposinf(near), near_fallback / _FALLBACK_DEPTH_RATIO, near
    )
    largest = float(jnp.finfo(near.dtype).max)
    near_max = largest / (2.0 * _FALLBACK_DEPTH_RATIO)
    near = jnp.where(near > near_max, near_max, near)
    far = jnp.where(
        (far <= near) | jnp.isposinf(far), _FALLBACK_DEPTH_RATIO * near, far
    )
    # far + near below stays finite.
    far = jnp.where(far > largest / 4.0, largest / 4.0, far)
    c = 1.0 / jnp.tan(0.5 * fov_y)
    zero = jnp.zeros_like(c)
    return _stack_matrix(
        [
            [c / aspect, zero, zero, zero],
            [zero, c, zero, zero],
            [
                zero,
                zero,
                (far + near) / (near - far),
                2.0 * (near * (far / (near - far))),  # no overflow
            ],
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
    the cube :math:`[-1, 1]^3`, with :math:`w = 1`. Reversed bounds (``right <
    left``, ...) are allowed and mirror that axis.

    Degenerate arguments. Concrete ones raise ``ValueError``. Under ``jit``,
    ``vmap`` or ``grad`` (traced arguments) a zero extent (``right == left``,
    ``top == bottom`` or ``far == near``, up to subnormal differences) is
    replaced by the extent 2 centred on the given bounds (``[c - 1, c + 1]``
    with ``c = (l + r) / 2``), so that finite arguments always give a finite
    matrix. Infinite and NaN arguments give non-finite entries.

    Args:
        left: Eye-space :math:`x` at the left edge of the image.
        right: Eye-space :math:`x` at the right edge (not equal to ``left``).
        bottom: Eye-space :math:`y` at the bottom edge.
        top: Eye-space :math:`y` at the top edge (not equal to ``bottom``).
        near: Distance to the near plane (may be negative: behind the camera).
        far: Distance to the far plane (not equal to ``near``).

    Returns:
        The projection matrix.

    Raises:
        ValueError: For concrete arguments that are not finite, or a zero
            extent (``right == left``, ``top == bottom``, ``far == near``, when
            both bounds are concrete); the message names the argument.

    Gradient contract:
        Smooth in all arguments away from zero extents; there the replaced
        extent's gradient is zero and its centre's is kept.

    References:
        OpenGL 2.1 reference pages, ``glOrtho``; OpenGL 4.6 core specification,
        section 13.6.

    Examples:
        >>> from jaxpbr.raster import orthographic
        >>> p = orthographic(-2.0, 2.0, -1.0, 1.0, 0.0, 10.0)
        >>> print(p[0, 0], p[1, 1], p[2, 2], p[2, 3])
        0.5 1.0 -0.2 -1.0
    """
    names = ("left", "right", "bottom", "top", "near", "far")
    values = (left, right, bottom, top, near, far)
    dtype = jnp.result_type(*values, float)
    tiny = float(jnp.finfo(dtype).tiny)
    for name, value in zip(names, values, strict=True):
        if _math.is_concrete(value):
            array = np.asarray(value, dtype)
            _require(np.isfinite(array), name, "finite", {name: array})
    for i in range(0, 6, 2):
        if _concrete(values[i], values[i + 1]):
            lo, hi = np.broadcast_arrays(
                np.asarray(values[i], dtype), np.asarray(values[i + 1], dtype)
            )
            _require(
                np.abs(hi - lo) >= tiny,
                names[i + 1],
                f"different from {names[i]}",
                {names[i]: lo, names[i + 1]: hi},
            )
    return _orthographic(*(jnp.asarray(a) for a in values))


@jax.jit
def _orthographic(*values: Array) -> Array:
    l, r, b, t, n, f = _floats(*values)
    tiny = float(jnp.finfo(l.dtype).tiny)

    def extent(lo: Array, hi: Array) -> Array:
        # hi - lo, or the fallback extent where it is zero (or subnormal).
        width = hi - lo
        flat = jnp.abs(width) < tiny
        return jnp.where(flat, jnp.full_like(width, _FALLBACK_EXTENT), width)

    width, height, depth = extent(l, r), extent(b, t), extent(n, f)
    zero = jnp.zeros_like(l)
    one = jnp.ones_like(l)
    return _stack_matrix(
        [
            [2.0 / width, zero, zero, -(r + l) / width],
            [zero, 2.0 / height, zero, -(t + b) / height],
            [zero, zero, -2.0 / depth, -(f + n) / depth],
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
