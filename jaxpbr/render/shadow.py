r"""Shadow maps for directional and spot lights: light cameras, depth maps, PCF.

A shadow map is the window depth of the nearest surface seen from the light
(Williams 1978), rendered with :func:`jaxpbr.raster.rasterize` through a *light
matrix* :math:`M = P\,V` (world to the light's OpenGL clip space). A point is lit
when it is not farther from the light than the stored depth. Three pure functions
and one pytree:

- :func:`directional_shadow_matrix` and :func:`spot_shadow_matrix` build :math:`M`
  (an orthographic camera framing the scene's bounding sphere; a perspective
  camera on the spot's cone);
- :func:`render_shadow_map` rasterises the scene into a :class:`ShadowMap`;
- :func:`shadow_visibility` looks points up with a bias and percentage-closer
  filtering (PCF, Reeves et al. 1987).

**Conventions** are :mod:`jaxpbr.raster`'s: OpenGL clip space, row 0 of the map is
the top (NDC :math:`y = +1`), texel ``[row, column]`` covers
:math:`[\text{column}, \text{column} + 1) \times [\text{row}, \text{row} + 1)` in
window coordinates with its centre at half-integers, and window depth is
:math:`z_\text{ndc}/2 + 1/2 \in [0, 1]`, smaller nearer. Light directions are
glTF's (KHR_lights_punctual, :class:`jaxpbr.gltf.Lights`): ``direction`` is where
the light travels (the light node's :math:`-z`). World units are the scene's.

**Everything is read from the light matrix.** :func:`shadow_visibility` needs, at a
point :math:`p`, the direction :math:`l` towards the light, the world size of a
shadow texel and the rate at which window depth grows along the light ray. For
clip coordinates :math:`(x, y, z, w) = M (p, 1)` with rows :math:`m_i` of
:math:`M` (their first three entries :math:`\bar m_i`), the gradients of the NDC
coordinates are

.. math::

    \nabla \frac{x}{w} = \frac{a}{w^2},\quad a = w\,\bar m_0 - x\,\bar m_3,\qquad
    \nabla \frac{y}{w} = \frac{b}{w^2},\quad b = w\,\bar m_1 - y\,\bar m_3,\qquad
    \nabla \frac{z}{w} = \frac{g}{w^2},\quad g = w\,\bar m_2 - z\,\bar m_3.

The light ray through :math:`p` is the line on which :math:`x/w` and :math:`y/w`
are constant, so its direction is :math:`\pm\,\widehat{a \times b}`, signed so
that depth grows away from the light: :math:`l = -\operatorname{sign}((a \times b)
\cdot g)\,\widehat{a \times b}`. One texel is :math:`2/W` in NDC :math:`x`, and
:math:`a \perp l`, so its world size across the ray is :math:`t_x = 2 w^2 / (W
|a|)` (likewise :math:`t_y` with :math:`b` and :math:`H`); :math:`t = \max(t_x,
t_y)`. Window depth grows along the ray at :math:`\partial z_\text{win} /
\partial s = |g \cdot l| / (2 w^2)` per world unit. For an orthographic light
these are constants (:math:`t = 2r/W` for :func:`directional_shadow_matrix`, and
:math:`1/(2r)`); for a perspective light :math:`l = \widehat{e - p}` (:math:`e` the
light position), :math:`t = 2 d \tan(\theta_y / 2) / H` at distance :math:`d`
along the axis. The same formulas hold for any projective light matrix with
:math:`w > 0` in front of the light.

**Bias model.** A receiver on a plane whose normal :math:`n` makes the angle
:math:`\theta` with :math:`l` is compared against depths stored at texel centres
up to a lateral distance :math:`L` (world units) from its own light ray; the plane's
depth varies by up to :math:`L \tan\theta` over that distance, so without a bias
about half the comparisons fail ("shadow acne"). Lifting the receiver by
:math:`h` along :math:`n` makes it nearer than the plane along its ray by
:math:`h / \cos\theta`, and a depth bias :math:`\beta` (world units along the ray)
adds to that. There is no acne when :math:`h / \cos\theta + \beta \ge L
\tan\theta`. :func:`shadow_visibility` uses

.. math::

    p' = p + \nu\, t \sin\theta\; \hat n,\qquad
    z_\text{cmp} = z_\text{win}(p') - \beta_c
        - \beta_s\, t \min(\tan\theta, \tau_\text{max})\,
          \frac{\partial z_\text{win}}{\partial s},

with ``normal_offset`` :math:`\nu` and ``slope_bias`` :math:`\beta_s` in shadow
texels and ``constant_bias`` :math:`\beta_c` in window-depth units; the point is
lit by a texel of depth :math:`d` when :math:`z_\text{cmp} \le d`. Both
angle-dependent terms are zero on faces turned away from the light
(:math:`\cos\theta \le 0`): they are unlit by the cosine term anyway, and a
closed mesh's far side must stay in its near side's shadow (there the normal
offset would push lookups sideways out of the silhouette, and the clamped slope
bias would add ten texels of depth). The normal
offset (Holbert 2011) is scaled by :math:`\sin\theta`, the least that works: its
depth margin :math:`\nu t \tan\theta` has the same form as the slope-scaled bias
(Direct3D's ``SlopeScaledDepthBias``, a receiver-side ``glPolygonOffset``
factor), so a plane is free of acne when

.. math:: \nu + \beta_s \ge L / t = \sqrt 2\,(r + \tfrac12)

for PCF radius :math:`r` (the farthest texel centre a lookup compares with is
:math:`r + \tfrac12` texels away along each axis). The normal offset moves the
receiver by at most :math:`\nu t` whatever the angle, so it does not blow up at
grazing angles, but it shifts the lookup sideways by :math:`\nu t \sin^2\theta`
(on the receiver plane, :math:`\nu t \sin\theta\tan\theta`), which moves shadow
boundaries on oblique receivers; the slope-scaled depth bias moves nothing
sideways but detaches shadows from their casters at grazing angles ("peter
panning"), hence its clamp :math:`\tau_\text{max}`. The defaults split the
:math:`\sqrt 2 \cdot 1.5 = 2.12` texels needed at the default ``pcf_radius=1``
with a margin into :math:`\nu = 1.5` and :math:`\beta_s = 1`. The constant bias
:math:`\beta_c = 10^{-5}` covers float32 rounding of the map's interpolated depth
and of the receiver's transformed one (a few ulps of window depth, about
:math:`10^{-7}`, each) where the slope terms vanish (:math:`\theta = 0`). For
perspective maps window depth is not linear in distance: :math:`\beta_c`
corresponds to :math:`\beta_c / (\partial z_\text{win} / \partial s)` world units,
larger far from the light.

**Filtering.** With :math:`(u, v)` the window coordinates of :math:`p'` in the map,
the visibility is the average of the depth test over the square
:math:`[u - r, u + r] \times [v - r, v + r]`, the test being constant on each
texel (its centre's depth):

.. math::

    V = \sum_{i, j} \omega_i(u)\,\omega_j(v)\,[z_\text{cmp} \le d_{ij}],\qquad
    \omega_k(u) = \frac{|[u - r, u + r] \cap [k, k + 1)|}{2r},

i.e. the :math:`(2r + 1)^2` texels under the square with bilinear (area) weights;
it equals the mean of :math:`(2r)^2` hardware 2 x 2 bilinear depth comparisons
(``GL_COMPARE_REF_TO_TEXTURE`` with linear filtering) at half-texel offsets. The
visibility ramps from 0 to 1 over :math:`2r` texels across a straight shadow edge
(plus the edge's own quantisation to texel centres, up to one texel); ``r = 0`` is
the plain nearest-texel test, exactly 0 or 1. Texels outside the map count as lit
(a border of depth 1), and points outside the light's frustum (:math:`w \le 0`,
NDC :math:`x` or :math:`y` outside :math:`[-1, 1]`, window depth outside
:math:`[0, 1]`) are lit.

References:
    Williams. "Casting curved shadows on curved surfaces". SIGGRAPH 1978.
    https://doi.org/10.1145/965139.807402

    Reeves, Salesin, Cook. "Rendering antialiased shadows with depth maps".
    SIGGRAPH 1987. https://doi.org/10.1145/37402.37435

    Holbert. "Saying 'Goodbye' to Shadow Acne" (normal offset shadows). Game
    Developers Conference 2011, poster.

    Microsoft. "Depth Bias" (``DepthBias``, ``SlopeScaledDepthBias``,
    ``DepthBiasClamp``), Direct3D 11 documentation.
    https://learn.microsoft.com/en-us/windows/win32/direct3d11/d3d10-graphics-programming-guide-output-merger-stage-depth-bias

    Segal, Akeley. "The OpenGL Graphics System: A Specification (Version 4.6
    Core Profile)", Khronos, 2019, sections 8.23 (texture comparison modes) and
    14.6.5 (depth offset).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxpbr import _math
from jaxpbr._math import register_pytree
from jaxpbr.raster.camera import look_at, orthographic, transform_points
from jaxpbr.raster.camera import perspective as _perspective_matrix
from jaxpbr.raster.rasterizer import rasterize

__all__ = [
    "ShadowMap",
    "directional_shadow_matrix",
    "render_shadow_map",
    "shadow_visibility",
    "spot_shadow_matrix",
]

# Default depth bias in window-depth units: float32 window depth near 1 has an ulp
# of 6e-8, and the map's interpolated depth and the receiver's transformed one
# each carry a few ulps of rounding, so 1e-5 is ~100x that error while being only
# 1e-5 of the depth range (2e-4 world units for a 20-unit orthographic frustum).
DEFAULT_CONSTANT_BIAS = 1e-5

# Default slope-scaled depth bias, in shadow texels of depth change along the
# steepest slope, and default normal offset, in shadow texels: together 2.5 >=
# sqrt(2) (r + 1/2) = 2.12, the acne-free bound of the module docstring at the
# default pcf_radius r = 1. The normal offset takes the larger share because its
# displacement stays bounded at grazing angles.
DEFAULT_SLOPE_BIAS = 1.0
DEFAULT_NORMAL_OFFSET = 1.5

# Clamp of tan(theta) in the slope-scaled bias (Direct3D's DepthBiasClamp idea):
# theta <= 84.3 degrees, where n.l < 0.1 and the cosine term already darkens the
# surface to a tenth; an unbounded bias would detach shadows at grazing angles.
_MAX_TAN_SLOPE = 10.0
_MIN_COS_SLOPE = 1.0 / math.sqrt(1.0 + _MAX_TAN_SLOPE**2)

# When the light direction is within acos(0.999) = 2.6 degrees of the world's +y
# (glTF's up), the camera's up vector switches to -z: the cross product with the
# up vector then has length >= 0.045, far from cancellation in float32 (relative
# error ~3e-6 in the frame). A light shining straight down gets world +x to the
# right of its map and -z at the top.
_UP_SWITCH_COS = 0.999

# Widest spot cone a single perspective map covers: the half-angle is clamped to
# 85 degrees (tan = 11.4), since at 90 degrees (allowed by glTF) the projection is
# singular; a wider spot needs a cube map. Parts of the cone beyond it are lit.
_MAX_SPOT_HALF_ANGLE = math.radians(85.0)


@register_pytree
@dataclasses.dataclass(frozen=True)
class ShadowMap:
    r"""A shadow map: depth of the nearest occluder seen from a light (a pytree).

    Every field is a leaf, so maps of several lights stack along leading axes
    (``jax.tree_util.tree_map(jnp.stack, ...)`` or :func:`render_shadow_map` with a
    batch of light matrices) and ``jax.vmap`` maps over them.

    Attributes:
        depth: Window depth (:math:`z_\text{ndc}/2 + 1/2`, in ``[0, 1]``) of the
            nearest surface at each texel centre; 1 (the far plane) where nothing
            is hit. Row 0 is the top of the light's image (NDC :math:`y = +1`).
        light_matrix: World to light clip space, ``projection @ view``.
        perspective: Whether the light camera is perspective (clip :math:`w`
            depends on the position, a spot light) rather than orthographic (a
            directional light). Informational: :func:`shadow_visibility` derives
            everything it needs from ``light_matrix``.
    """

    depth: Float[Array, "*batch height width"]
    light_matrix: Float[Array, "*batch 4 4"]
    perspective: Bool[Array, "*batch"]


def _check_vectors(name: str, x: Array) -> None:
    if x.ndim < 1 or x.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (..., 3), got {x.shape}")


def _check_direction(name: str, x: Array) -> None:
    """Shape always; concrete directions finite and non-zero."""
    _check_vectors(name, x)
    if _math.is_concrete(x):
        host = np.asarray(x)
        if not np.isfinite(host).all() or (np.abs(host).max(axis=-1) == 0).any():
            raise ValueError(f"{name} must be a finite, non-zero vector, got {host}")


def _result_float_dtype(*xs: Array) -> jnp.dtype:
    dtype = jnp.result_type(*xs)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    return dtype


def _lead(x: Array, ndim: int) -> Array:
    """``x`` with leading size-1 axes up to ``ndim`` axes (explicit broadcasting)."""
    return x.reshape((1,) * (ndim - x.ndim) + x.shape)


def _light_frame_up(d: Array) -> Array:
    # World +y, or -z for a light (anti)parallel to it (see _UP_SWITCH_COS).
    vertical = jnp.abs(d[..., 1]) > _UP_SWITCH_COS
    zero = jnp.zeros_like(d[..., 0])
    one = jnp.ones_like(zero)
    return jnp.stack(
        [zero, jnp.where(vertical, zero, one), jnp.where(vertical, -one, zero)], -1
    )


def directional_shadow_matrix(
    direction: Float[ArrayLike, "*#batch 3"],
    center: Float[ArrayLike, "*#batch 3"],
    radius: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 4 4"]:
    r"""Light matrix of a directional light framing a bounding sphere.

    An orthographic camera at the sphere's centre :math:`c` looking along the
    light's travel direction :math:`\hat d`, whose view box is the cube
    circumscribing the sphere, :math:`[-r, r]^2` across and depths
    :math:`[-r, r]` around :math:`c` (near and far planes tangent to the sphere):

    .. math:: M = O(-r, r, -r, r, -r, r)\; V(c, c + \hat d, u),

    with :math:`O` :func:`jaxpbr.raster.orthographic` and :math:`V`
    :func:`jaxpbr.raster.look_at`; the up vector :math:`u` is world :math:`+y`,
    or :math:`-z` when :math:`\hat d` is within 2.6 degrees of :math:`\pm y`. A
    point at signed distance :math:`s` along :math:`\hat d` from the centre has
    window depth :math:`(s + r) / (2r)`, and a texel is :math:`2r / W` world units
    wide.

    Gradient contract: smooth in all inputs (through ``look_at`` and
    ``orthographic``) except where the up vector switches.

    Args:
        direction: Direction the light travels (glTF's light ``direction``), any
            non-zero length.
        center: Centre of a sphere containing every shadow caster and receiver,
            world units.
        radius: Its radius, world units, positive.

    Returns:
        The light matrix, world to clip space (``projection @ view``).

    Raises:
        ValueError: If ``direction`` or ``center`` is not ``(..., 3)``, or, for
            concrete arguments, ``direction`` is zero or not finite or
            ``radius`` not positive.

    References:
        Williams. "Casting curved shadows on curved surfaces". SIGGRAPH 1978.
        https://doi.org/10.1145/965139.807402

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.render.shadow import directional_shadow_matrix
        >>> m = directional_shadow_matrix(jnp.array([0.0, -1.0, 0.0]),
        ...                               jnp.zeros(3), 2.0)
        >>> # Straight down: world x to the right, -z up the map; the top of the
        >>> # sphere (y = 2) is on the near plane (z_ndc = -1), the bottom far.
        >>> (m @ jnp.array([1.0, 2.0, 0.0, 1.0]) + 0.0).round(6).tolist()
        [0.5, 0.0, -1.0, 1.0]
        >>> (m @ jnp.array([0.0, -2.0, -1.0, 1.0]) + 0.0).round(6).tolist()
        [0.0, 0.5, 1.0, 1.0]
    """
    direction = jnp.asarray(direction)
    center = jnp.asarray(center)
    radius = jnp.asarray(radius)
    _check_direction("direction", direction)
    _check_vectors("center", center)
    if _math.is_concrete(radius) and not bool(jnp.all(radius > 0)):
        raise ValueError(f"radius must be positive, got {radius}")
    dtype = _result_float_dtype(direction, center, radius)
    batch = jnp.broadcast_shapes(direction.shape[:-1], center.shape[:-1], radius.shape)
    d = _math.safe_normalize(jnp.broadcast_to(direction, (*batch, 3)).astype(dtype))
    c = jnp.broadcast_to(center, (*batch, 3)).astype(dtype)
    r = jnp.broadcast_to(radius, batch).astype(dtype)
    view = look_at(c, c + d, _light_frame_up(d))
    proj = orthographic(-r, r, -r, r, -r, r)
    return jnp.matmul(proj, view)


def spot_shadow_matrix(
    position: Float[ArrayLike, "*#batch 3"],
    direction: Float[ArrayLike, "*#batch 3"],
    outer_cone_angle: Float[ArrayLike, "*#batch"],
    *,
    near: Float[ArrayLike, "*#batch"],
    far: Float[ArrayLike, "*#batch"],
) -> Float[Array, "*batch 4 4"]:
    r"""Light matrix of a spot light: a perspective camera on its cone.

    .. math::

        M = P\big(2 \min(\theta_o, 85^\circ),\ 1,\ n,\ f\big)\;
            V(e, e + \hat d, u),

    with :math:`P` :func:`jaxpbr.raster.perspective` (vertical field of view
    twice the outer cone angle :math:`\theta_o`, aspect 1, so the square map's
    inscribed cone is the spot's) and :math:`V` :func:`jaxpbr.raster.look_at`
    from the light position :math:`e` along the travel direction :math:`\hat d`;
    the up vector is world :math:`+y`, or :math:`-z` when :math:`\hat d` is
    within 2.6 degrees of :math:`\pm y`. Half-angles above 85 degrees are clamped
    (glTF allows up to 90, where one perspective map is singular): points beyond
    the clamped cone are outside the map and lit.

    Gradient contract: smooth in all inputs except at the up-vector switch and
    the clamp.

    Args:
        position: Light position, world units.
        direction: Direction the light travels (glTF's spot ``direction``), any
            non-zero length.
        outer_cone_angle: glTF's ``outerConeAngle``, radians, in
            :math:`(0, \pi/2]`.
        near: Near-plane distance, world units, positive; casters nearer than
            this are clipped and cast no shadow.
        far: Far-plane distance, world units, greater than ``near``; keep
            ``far / near`` moderate (window depth resolution near the far plane
            falls as :math:`n / s^2`).

    Returns:
        The light matrix, world to clip space (``projection @ view``).

    Raises:
        ValueError: If ``position`` or ``direction`` is not ``(..., 3)``; for
            concrete arguments, if ``direction`` is zero or not finite,
            ``outer_cone_angle`` not in :math:`(0, \pi/2]`, or ``near`` and
            ``far`` outside :func:`jaxpbr.raster.perspective`'s domain.

    References:
        Williams. "Casting curved shadows on curved surfaces". SIGGRAPH 1978.
        https://doi.org/10.1145/965139.807402

        The Khronos Group. "KHR_lights_punctual" glTF extension, 2018 (spot
        cone angles). https://github.com/KhronosGroup/glTF/tree/main/extensions/2.0/Khronos/KHR_lights_punctual

    Examples:
        >>> import math
        >>> import jax.numpy as jnp
        >>> from jaxpbr.render.shadow import spot_shadow_matrix
        >>> m = spot_shadow_matrix(jnp.array([0.0, 4.0, 0.0]),
        ...                        jnp.array([0.0, -1.0, 0.0]), math.pi / 4,
        ...                        near=1.0, far=4.0)
        >>> # A 90-degree cone: the ground point (4, 0, 0) is on the right edge
        >>> # of the map and on its far plane.
        >>> clip = m @ jnp.array([4.0, 0.0, 0.0, 1.0])
        >>> (clip[:3] / clip[3] + 0.0).round(6).tolist()
        [1.0, 0.0, 1.0]
    """
    position = jnp.asarray(position)
    direction = jnp.asarray(direction)
    _check_vectors("position", position)
    _check_direction("direction", direction)
    angle = jnp.asarray(outer_cone_angle)
    if _math.is_concrete(angle):
        host = np.asarray(angle)
        if not ((host > 0) & (host <= 0.5 * math.pi)).all():
            raise ValueError(
                f"outer_cone_angle must be in (0, pi/2] radians, got {host}"
            )
    near = jnp.asarray(near)
    far = jnp.asarray(far)
    dtype = _result_float_dtype(position, direction, angle, near, far)
    batch = jnp.broadcast_shapes(
        position.shape[:-1], direction.shape[:-1], angle.shape, near.shape, far.shape
    )
    e = jnp.broadcast_to(position, (*batch, 3)).astype(dtype)
    d = _math.safe_normalize(jnp.broadcast_to(direction, (*batch, 3)).astype(dtype))
    half = jnp.minimum(
        jnp.broadcast_to(angle, batch).astype(dtype), _MAX_SPOT_HALF_ANGLE
    )
    view = look_at(e, e + d, _light_frame_up(d))
    proj = _perspective_matrix(
        2.0 * half,
        jnp.ones_like(half),
        jnp.broadcast_to(near, batch).astype(dtype),
        jnp.broadcast_to(far, batch).astype(dtype),
    )
    return jnp.matmul(proj, view)


def _check_light_matrix(light_matrix: Array) -> None:
    if light_matrix.ndim < 2 or light_matrix.shape[-2:] != (4, 4):
        raise ValueError(
            f"light_matrix must have shape (..., 4, 4), got {light_matrix.shape}"
        )


def render_shadow_map(
    light_matrix: Float[ArrayLike, "*batch 4 4"],
    positions: Float[ArrayLike, "*#batch num_vertices 3"],
    triangles: Int[ArrayLike, "num_triangles 3"],
    *,
    resolution: tuple[int, int],
    cull_backfaces: bool = False,
) -> ShadowMap:
    r"""Shadow map of a triangle mesh seen through a light matrix.

    Transforms the world positions to the light's clip space,
    :math:`M (p, 1)`, rasterises them with :func:`jaxpbr.raster.rasterize` and
    keeps the window depth of the nearest triangle at each texel centre, 1 (the
    far plane) where there is none. Faces are not culled by default, so that
    single-sided geometry (a ground quad, leaves) casts shadows from either side;
    culling front faces instead ("second-depth" maps) is not offered.

    Gradient contract: ``depth`` is differentiable as :func:`jaxpbr.raster.rasterize`'s
    (with respect to ``positions`` and ``light_matrix``, coverage held fixed; the
    background value 1 is constant). :func:`shadow_visibility` does not propagate
    it.

    Args:
        light_matrix: World to light clip space, e.g. from
            :func:`directional_shadow_matrix` or :func:`spot_shadow_matrix`; a
            batch of them renders one map per light.
        positions: World-space vertex positions, shared by all lights or one set
            per light.
        triangles: Vertex indices, int32.
        resolution: Map size ``(height, width)`` in texels, each in
            ``[1, 32768]``.
        cull_backfaces: Skip triangles facing away from the light (clockwise in
            its NDC).

    Returns:
        The shadow map, with ``depth`` of shape ``(*batch, height, width)``.

    Raises:
        ValueError: If ``light_matrix`` is not ``(..., 4, 4)``, ``positions`` not
            ``(..., V, 3)``, ``resolution`` not two integers in ``[1, 32768]``, or
            ``triangles`` not an int32 ``(T, 3)`` array.

    References:
        Williams. "Casting curved shadows on curved surfaces". SIGGRAPH 1978.
        https://doi.org/10.1145/965139.807402

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.render.shadow import (directional_shadow_matrix,
        ...                                   render_shadow_map)
        >>> m = directional_shadow_matrix(jnp.array([0.0, -1.0, 0.0]),
        ...                               jnp.zeros(3), 2.0)
        >>> # A horizontal square at height 1 over x, z in [-1, 1].
        >>> quad = jnp.array([[-1.0, 1.0, -1.0], [1.0, 1.0, -1.0],
        ...                   [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])
        >>> tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)
        >>> smap = render_shadow_map(m, quad, tris, resolution=(4, 4))
        >>> depth = smap.depth.round(6).tolist()  # (1 + 2) / 4 = 0.25 under it
        >>> depth[0], depth[3]  # around the square
        ([1.0, 1.0, 1.0, 1.0], [1.0, 1.0, 1.0, 1.0])
        >>> depth[1], depth[2]
        ([1.0, 0.25, 0.25, 1.0], [1.0, 0.25, 0.25, 1.0])
    """
    matrix = jnp.asarray(light_matrix)
    _check_light_matrix(matrix)
    pos = jnp.asarray(positions)
    if pos.ndim < 2 or pos.shape[-1] != 3:
        raise ValueError(f"positions must have shape (..., V, 3), got {pos.shape}")
    height, width = _math.check_resolution(resolution)
    dtype = _result_float_dtype(matrix, pos)
    clip = transform_points(matrix.astype(dtype), pos.astype(dtype))
    vis = rasterize(
        clip,
        triangles,
        resolution=(height, width),
        cull_backfaces=cull_backfaces,
    )
    depth = jnp.where(vis.triangle_id >= 0, vis.depth, jnp.ones_like(vis.depth))
    batch = clip.shape[:-2]
    m = jnp.broadcast_to(matrix.astype(dtype), (*batch, 4, 4))
    is_perspective = (m[..., 3, 0] != 0) | (m[..., 3, 1] != 0) | (m[..., 3, 2] != 0)
    return ShadowMap(depth=depth, light_matrix=m, perspective=is_perspective)


def _check_bias(name: str, value: Array) -> None:
    if _math.is_concrete(value) and not bool(jnp.all(value >= 0)):
        raise ValueError(f"{name} must be non-negative, got {value}")


def shadow_visibility(
    shadow_map: ShadowMap,
    position: Float[ArrayLike, "*#batch 3"],
    normal: Float[ArrayLike, "*#batch 3"],
    *,
    constant_bias: Float[ArrayLike, "*#batch"] = DEFAULT_CONSTANT_BIAS,
    slope_bias: Float[ArrayLike, "*#batch"] = DEFAULT_SLOPE_BIAS,
    normal_offset: Float[ArrayLike, "*#batch"] = DEFAULT_NORMAL_OFFSET,
    pcf_radius: int = 1,
) -> Float[Array, "*#out"]:
    r"""Fraction of a light's shadow-map footprint that sees a point (1 = lit).

    The point is moved along its normal and its window depth biased (the bias
    model of :mod:`jaxpbr.render.shadow`), then compared with the map's depths over a
    square of half-width ``pcf_radius`` texels with bilinear (area) weights:

    .. math::

        V = \sum_{i, j} \omega_i(u)\,\omega_j(v)\,[z_\text{cmp} \le d_{ij}],
        \qquad
        z_\text{cmp} = z_\text{win}(p + \nu t \sin\theta\,\hat n) - \beta_c
            - \beta_s\, t \min(\tan\theta, 10)\,
              \frac{\partial z_\text{win}}{\partial s},

    where :math:`\theta` is the angle between the normal and the direction
    towards the light (both derived from ``light_matrix``, see the module
    docstring), :math:`t` the world size of a shadow texel at the point and
    :math:`\partial z_\text{win} / \partial s` the window-depth change per world
    unit along the light ray. A zero normal gets no normal offset and no slope
    bias (:math:`\theta = 0`); nor does a surface facing away from the light
    (:math:`\cos\theta \le 0`), unlit by the cosine term, whose far side must
    stay in its near side's shadow. Points outside the light's frustum (behind a
    spot
    light, outside its map, before its near or past its far plane) are lit, and
    so are the parts of the filter square outside the map.

    Broadcasting: the map's batch shape, the points' and the biases' broadcast
    together (numpy rules, aligned on the right). A G-buffer ``(H, W, 3)`` against
    one map gives ``(H, W)``; against ``L`` stacked maps pass
    ``position[..., None, :]`` (and the normal likewise) for ``(H, W, L)``, or
    ``jax.vmap`` over the maps for ``(L, H, W)``.

    Gradient contract: the depth test is discrete, and this function is treated
    as such: every input (``position``, ``normal``, the biases and the map) is
    wrapped in ``stop_gradient``, so the visibility has zero gradient with
    respect to all of them, never NaN. (The PCF weights do vary continuously with
    the position inside the penumbra; that derivative is deliberately not
    exposed.) Values are finite for zero normals, points on the far plane, behind
    or level with a spot light and at infinity.

    Args:
        shadow_map: The light's map, e.g. from :func:`render_shadow_map`.
        position: World positions of the receivers.
        normal: Their surface normals, world space, any length (zero allowed).
        constant_bias: Depth bias in window-depth units, non-negative.
        slope_bias: Slope-scaled depth bias, in shadow texels of depth change
            along the receiver's steepest slope, non-negative.
        normal_offset: Offset along the normal, in shadow texels (scaled by
            :math:`\sin\theta`), non-negative.
        pcf_radius: Half-width of the filter square in texels, a static
            non-negative int: ``(2 r + 1)^2`` texels are compared; 0 is the plain
            nearest-texel 0/1 test. Wider kernels need ``normal_offset +
            slope_bias >= sqrt(2) (pcf_radius + 1/2)`` to stay free of acne.

    Returns:
        The visibility in ``[0, 1]``, with the broadcast batch shape and the
        floating dtype of the inputs.

    Raises:
        ValueError: If ``position`` or ``normal`` is not ``(..., 3)``, the map's
            ``light_matrix`` is not ``(..., 4, 4)`` or its ``depth`` has no image
            axes, ``pcf_radius`` is not a non-negative int, or a concrete bias is
            negative.

    References:
        Reeves, Salesin, Cook. "Rendering antialiased shadows with depth maps".
        SIGGRAPH 1987. https://doi.org/10.1145/37402.37435

        Holbert. "Saying 'Goodbye' to Shadow Acne" (normal offset shadows). GDC
        2011, poster.

        Microsoft. "Depth Bias", Direct3D 11 documentation (slope-scaled bias).

    Examples:
        >>> import jax.numpy as jnp
        >>> from jaxpbr.render.shadow import (directional_shadow_matrix,
        ...                            render_shadow_map, shadow_visibility)
        >>> m = directional_shadow_matrix(jnp.array([0.0, -1.0, 0.0]),
        ...                               jnp.zeros(3), 2.0)
        >>> quad = jnp.array([[-1.0, 1.0, -1.0], [1.0, 1.0, -1.0],
        ...                   [1.0, 1.0, 1.0], [-1.0, 1.0, 1.0]])
        >>> tris = jnp.array([[0, 1, 2], [0, 2, 3]], jnp.int32)
        >>> smap = render_shadow_map(m, quad, tris, resolution=(16, 16))
        >>> # Ground points under the square, at its edge and beyond it.
        >>> p = jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.5, 0.0, 0.0]])
        >>> up = jnp.array([0.0, 1.0, 0.0])
        >>> vis = shadow_visibility(smap, p, jnp.broadcast_to(up, p.shape))
        >>> (vis + 0.0).round(6).tolist()
        [0.0, 0.5, 1.0]
    """
    if not isinstance(shadow_map, ShadowMap):
        raise ValueError(
            f"shadow_map must be a ShadowMap, got {type(shadow_map).__name__}"
        )
    if (
        isinstance(pcf_radius, bool)
        or not isinstance(pcf_radius, int)
        or pcf_radius < 0
    ):
        raise ValueError(f"pcf_radius must be a non-negative int, got {pcf_radius!r}")
    depth = jnp.asarray(shadow_map.depth)
    matrix = jnp.asarray(shadow_map.light_matrix)
    _check_light_matrix(matrix)
    if depth.ndim < 2 or depth.shape[:-2] != matrix.shape[:-2]:
        raise ValueError(
            "shadow_map.depth must be (*batch, height, width) with the batch of its "
            f"light_matrix {matrix.shape[:-2]}, got {depth.shape}"
        )
    p = jnp.asarray(position)
    n = jnp.asarray(normal)
    _check_vectors("position", p)
    _check_vectors("normal", n)
    biases = {
        "constant_bias": jnp.asarray(constant_bias),
        "slope_bias": jnp.asarray(slope_bias),
        "normal_offset": jnp.asarray(normal_offset),
    }
    for name, value in biases.items():
        _check_bias(name, value)
    dtype = _result_float_dtype(p, n, depth, matrix)
    map_batch = matrix.shape[:-2]
    batch = jnp.broadcast_shapes(
        map_batch,
        p.shape[:-1],
        n.shape[:-1],
        *(b.shape for b in biases.values()),
    )
    nd = len(batch)
    sg = jax.lax.stop_gradient

    def vec(x: Array) -> tuple[Array, Array, Array]:
        x = _lead(sg(x).astype(dtype), nd + 1)
        return x[..., 0], x[..., 1], x[..., 2]

    def scalar(x: Array) -> Array:
        return _lead(sg(x).astype(dtype), nd)

    m = _lead(sg(matrix).astype(dtype), nd + 2)
    rows = [[m[..., i, j] for j in range(4)] for i in range(4)]
    px, py, pz = vec(p)
    height, width = depth.shape[-2:]

    def to_clip(x: Array, y: Array, z: Array) -> list[Array]:
        return [r[0] * x + r[1] * y + r[2] * z + r[3] for r in rows]

    # Light ray, texel size and depth slope at p (module docstring derivation).
    cx, cy, cz, cw = to_clip(px, py, pz)
    m0, m1, m2, m3 = (jnp.stack(r[:3], -1) for r in rows)

    def grad_row(mi: Array, ci: Array) -> Array:
        return cw[..., None] * mi - ci[..., None] * m3

    a = grad_row(m0, cx)
    b = grad_row(m1, cy)
    g = grad_row(m2, cz)
    ray = _math.safe_normalize(_math.cross(a, b))
    away = jnp.where(_math.dot(ray, g) >= 0, 1.0, -1.0).astype(dtype)
    to_light = -away[..., None] * ray
    w2 = cw * cw
    texel = jnp.maximum(
        _math.safe_div(2.0 * w2, width * _math.safe_sqrt(_math.squared_norm(a))),
        _math.safe_div(2.0 * w2, height * _math.safe_sqrt(_math.squared_norm(b))),
    )
    dz_ds = _math.safe_div(0.5 * jnp.abs(_math.dot(g, ray)), w2)

    # Angle between the normal and the light; a zero normal counts as facing it.
    n_hat = _math.safe_normalize(jnp.stack(vec(n), -1))
    # safe_normalize gives a unit or an exactly zero vector: 0.5 separates them.
    has_normal = _math.squared_norm(n_hat) > 0.5
    cos = jnp.where(has_normal, jnp.clip(_math.dot(n_hat, to_light), -1.0, 1.0), 1.0)
    sin = _math.safe_sqrt(1.0 - cos * cos)
    # Faces turned away from the light (n.l <= 0) get no slope bias: the cosine
    # term leaves them unlit anyway, and a closed mesh's far side must stay in the
    # shadow of its near side (the clamped bias would be 10 texels of depth).
    tan = jnp.where(
        cos > 0,
        jnp.minimum(sin / jnp.maximum(cos, _MIN_COS_SLOPE), _MAX_TAN_SLOPE),
        0.0,
    )

    # The normal offset only on faces towards the light: on a face turned away it
    # would push the lookup sideways out of the caster's silhouette (light leaking
    # onto the far side of a closed mesh), where no offset is needed anyway.
    lift = jnp.where(cos > 0, sin, 0.0)
    offset = (scalar(biases["normal_offset"]) * texel * lift)[..., None] * n_hat
    qx, qy, qz, qw = to_clip(
        px + offset[..., 0], py + offset[..., 1], pz + offset[..., 2]
    )
    inv_w = _math.safe_div(jnp.ones_like(qw), qw)
    x_ndc, y_ndc, z_ndc = qx * inv_w, qy * inv_w, qz * inv_w
    z_win = 0.5 * z_ndc + 0.5
    z_cmp = (
        z_win
        - scalar(biases["constant_bias"])
        - scalar(biases["slope_bias"]) * texel * tan * dz_ds
    )
    inside = (
        (qw > 0)
        & (jnp.abs(x_ndc) <= 1)
        & (jnp.abs(y_ndc) <= 1)
        & (z_win >= 0)
        & (z_win <= 1)
        & jnp.isfinite(z_cmp)
    )

    # Window coordinates of the filter square's corner (x right, y down). Clamping
    # keeps the int conversion in range; clamped points are outside, hence lit.
    r = pcf_radius
    u = jnp.where(inside, (0.5 * x_ndc + 0.5) * width, 0.0) - r
    v = jnp.where(inside, (0.5 - 0.5 * y_ndc) * height, 0.0) - r
    u0 = jnp.floor(u)
    v0 = jnp.floor(v)
    fu = u - u0
    fv = v - v0
    col0 = u0.astype(jnp.int32)
    row0 = v0.astype(jnp.int32)

    def weight(k: int, f: Array) -> Array:
        # Overlap of [u - r, u + r] with the k-th texel from its first, in texels
        # (normalised below); for r = 0 the single texel containing the point.
        if r == 0 or 0 < k < 2 * r:
            return jnp.ones_like(f)
        return 1.0 - f if k == 0 else f

    num_maps = math.prod(map_batch)
    flat = sg(depth).astype(dtype).reshape(num_maps * height * width)
    base = _lead(
        jnp.arange(num_maps, dtype=jnp.int32).reshape(map_batch) * (height * width),
        nd,
    )
    # All (2 r + 1)^2 taps along a last axis, read by one gather (one fused loop
    # to compile, not one per tap), then summed tap by tap in row-major order.
    taps = [(i, j) for i in range(2 * r + 1) for j in range(2 * r + 1)]
    tap_shape = (1,) * nd + (len(taps),)
    row = row0[..., None] + jnp.asarray([i for i, _ in taps], jnp.int32).reshape(
        tap_shape
    )
    col = col0[..., None] + jnp.asarray([j for _, j in taps], jnp.int32).reshape(
        tap_shape
    )
    in_map = (row >= 0) & (row < height) & (col >= 0) & (col < width)
    index = jnp.where(in_map, base[..., None] + row * width + col, 0)
    d = jnp.where(in_map, flat[index], 1.0)
    # Lit weight over total weight (rather than over 1): the weights' rounding
    # cancels, so a fully lit point is exactly 1 and a fully shadowed one 0.
    lit = jnp.zeros(batch, dtype)
    total = jnp.zeros(batch, dtype)
    for k, (i, j) in enumerate(taps):
        w = weight(i, fv) * weight(j, fu)
        lit = lit + jnp.where(z_cmp <= d[..., k], w, 0.0)
        total = total + w
    vis = jnp.clip(_math.safe_div(lit, total), 0.0, 1.0)
    return jnp.where(inside, vis, jnp.ones_like(vis))
