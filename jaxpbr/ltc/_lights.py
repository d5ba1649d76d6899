r"""The area lights: polygons, disks and spheres (pytrees), and their local frame.

An :class:`AreaLight` is a convex planar polygon that emits from its front face,
the side its corners turn counter-clockwise around (the orientation of
:mod:`jaxpbr.ltc._integrals`); :func:`quad_light` builds a parallelogram. A
:class:`DiskLight` is an elliptical disk (:func:`disk_light` builds a circle),
integrated by :func:`jaxpbr.ltc.ellipse_integral`. A :class:`SphereLight`
subtends a circular cone, the same directions as the disk where the cone touches
it, so a sphere *is* that disk (no approximation beyond the disk's).
:data:`LIGHT_TYPES` lists the three types and :data:`LIGHT_FIELD_RANKS` the rank of
each of their fields without its batch axes.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float

from jaxpbr import sampling
from jaxpbr._math import cross, dot, is_concrete, safe_div, safe_normalize
from jaxpbr.ltc._integrals import (
    _TINY_SIN2,
    _apply,
    _clipped_vector_sum,
    _ellipse_vector,
)


@dataclasses.dataclass(frozen=True)
class AreaLight:
    """A polygonal area light (a pytree of arrays; no static fields).

    Attributes:
        corners: World-space corners of a convex planar polygon, counter-clockwise
            around the normal of the emitting face, ``(..., num_corners, 3)``.
        radiance: Emitted radiance, linear RGB, uniform over the polygon.
        double_sided: Whether the back face emits too (per light).
    """

    corners: Float[Array, "*batch num_corners 3"]
    radiance: Float[Array, "*batch 3"]
    double_sided: Bool[Array, "*batch"]

    def __post_init__(self) -> None:
        """Checks the shapes (concrete inputs only)."""
        c = jnp.asarray(self.corners)
        if c.ndim < 2 or c.shape[-1] != 3 or c.shape[-2] < 3:
            raise ValueError(
                f"corners must have shape (..., num_corners >= 3, 3), got {c.shape}"
            )
        if jnp.shape(self.radiance)[-1:] != (3,):
            raise ValueError(
                f"radiance must have shape (..., 3), got {jnp.shape(self.radiance)}"
            )


def _register_light(cls: type, fields: tuple[str, ...]) -> None:
    def flatten(x: Any) -> tuple[list[Any], None]:
        return [getattr(x, n) for n in fields], None

    def flatten_with_keys(x: Any) -> tuple[list[tuple[Any, Any]], None]:
        return [(jax.tree_util.GetAttrKey(n), getattr(x, n)) for n in fields], None

    def unflatten(meta: None, children: Any) -> Any:
        del meta
        obj: Any = object.__new__(cls)
        for name, value in zip(fields, children, strict=True):
            object.__setattr__(obj, name, value)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)


_register_light(AreaLight, ("corners", "radiance", "double_sided"))


def quad_light(
    centre: Float[ArrayLike, "*#batch 3"],
    edge_u: Float[ArrayLike, "*#batch 3"],
    edge_v: Float[ArrayLike, "*#batch 3"],
    radiance: Float[ArrayLike, "*#batch 3"],
    *,
    double_sided: Bool[ArrayLike, "*#batch"] | bool = False,
) -> AreaLight:
    r"""A parallelogram light from its centre and two edge vectors.

    The corners are :math:`\mathrm{centre} \pm \tfrac12 u \pm \tfrac12 v` in
    counter-clockwise order around :math:`u \times v`, the normal of the
    emitting face.

    Args:
        centre: Centre of the light.
        edge_u: First edge vector (its length is the edge's).
        edge_v: Second edge vector.
        radiance: Linear RGB radiance.
        double_sided: Whether the back face emits too.

    Returns:
        The light.

    Examples:
        >>> light = quad_light(jnp.zeros(3), jnp.array([2.0, 0.0, 0.0]),
        ...                    jnp.array([0.0, 2.0, 0.0]), jnp.ones(3))
        >>> light.corners[0].tolist()
        [-1.0, -1.0, 0.0]
    """
    c, eu, ev, rad = (jnp.asarray(a) for a in (centre, edge_u, edge_v, radiance))
    flag = jnp.asarray(double_sided, bool)
    batch = jnp.broadcast_shapes(
        c.shape[:-1], eu.shape[:-1], ev.shape[:-1], rad.shape[:-1], flag.shape
    )
    dtype = jnp.result_type(c, eu, ev, jnp.float32)
    c, u, v = (jnp.broadcast_to(a.astype(dtype), (*batch, 3)) for a in (c, eu, ev))
    u, v = 0.5 * u, 0.5 * v
    corners = jnp.stack([c - u - v, c + u - v, c + u + v, c - u + v], axis=-2)
    flag = jnp.broadcast_to(flag, batch)
    return AreaLight(
        corners=jnp.broadcast_to(corners, (*batch, 4, 3)),
        radiance=jnp.broadcast_to(rad, (*batch, 3)),
        double_sided=flag,
    )


@dataclasses.dataclass(frozen=True)
class DiskLight:
    r"""An elliptical disk light (a pytree of arrays; no static fields).

    The disk is :math:`\{c + a\,u + b\,w : a^2 + b^2 \le 1\}`; a circle of radius
    ``r`` has perpendicular ``u``, ``w`` of length ``r`` (:func:`disk_light`).

    Attributes:
        centre: World-space centre ``c``.
        axis_u: First semi-diameter ``u``.
        axis_v: Second semi-diameter ``w``; the emitting face's normal is
            :math:`u \times w`.
        radiance: Emitted radiance, linear RGB, uniform over the disk.
        double_sided: Whether the back face emits too (per light).
    """

    centre: Float[Array, "*batch 3"]
    axis_u: Float[Array, "*batch 3"]
    axis_v: Float[Array, "*batch 3"]
    radiance: Float[Array, "*batch 3"]
    double_sided: Bool[Array, "*batch"]

    def __post_init__(self) -> None:
        """Checks the shapes (concrete inputs only)."""
        for name in ("centre", "axis_u", "axis_v", "radiance"):
            shape = jnp.shape(getattr(self, name))
            if shape[-1:] != (3,):
                raise ValueError(f"{name} must have shape (..., 3), got {shape}")


_register_light(DiskLight, ("centre", "axis_u", "axis_v", "radiance", "double_sided"))


@dataclasses.dataclass(frozen=True)
class SphereLight:
    """A spherical light (a pytree of arrays; no static fields).

    Attributes:
        centre: World-space centre.
        radius: Radius, ``> 0``, in the scene's length unit.
        radiance: Emitted radiance, linear RGB, uniform over the sphere.
    """

    centre: Float[Array, "*batch 3"]
    radius: Float[Array, "*batch"]
    radiance: Float[Array, "*batch 3"]

    def __post_init__(self) -> None:
        """Checks the shapes and, for concrete inputs, that the radius is > 0."""
        for name in ("centre", "radiance"):
            shape = jnp.shape(getattr(self, name))
            if shape[-1:] != (3,):
                raise ValueError(f"{name} must have shape (..., 3), got {shape}")
        if is_concrete(self.radius) and not bool(jnp.all(jnp.asarray(self.radius) > 0)):
            raise ValueError("radius must be > 0 for every sphere light")


_register_light(SphereLight, ("centre", "radius", "radiance"))

#: The light types :func:`shade_area_light` and :func:`area_light_reference` take.
LIGHT_TYPES = (AreaLight, DiskLight, SphereLight)


def disk_light(
    centre: Float[ArrayLike, "*#batch 3"],
    normal: Float[ArrayLike, "*#batch 3"],
    radius: Float[ArrayLike, "*#batch"],
    radiance: Float[ArrayLike, "*#batch 3"],
    *,
    double_sided: Bool[ArrayLike, "*#batch"] | bool = False,
) -> DiskLight:
    """A circular disk light emitting towards ``normal``.

    Args:
        centre: Centre of the disk.
        normal: Unit normal of the emitting face.
        radius: Radius of the disk.
        radiance: Linear RGB radiance.
        double_sided: Whether the back face emits too.

    Returns:
        The light, with ``axis_u, axis_v = radius (t, b)`` for the tangent frame
        ``(t, b, normal)`` of :func:`jaxpbr.sampling.orthonormal_basis`.

    Examples:
        >>> down = jnp.array([0.0, 0.0, -1.0])
        >>> disk = disk_light(jnp.zeros(3), down, 0.5, jnp.ones(3))
        >>> jnp.cross(disk.axis_u, disk.axis_v).tolist()
        [0.0, 0.0, -0.25]
    """
    c, nn, rad = (jnp.asarray(a) for a in (centre, normal, radiance))
    r = jnp.asarray(radius)
    flag = jnp.asarray(double_sided, bool)
    batch = jnp.broadcast_shapes(
        c.shape[:-1], nn.shape[:-1], r.shape, rad.shape[:-1], flag.shape
    )
    dtype = jnp.result_type(c, nn, r, jnp.float32)
    c, nn, rad = (jnp.broadcast_to(a.astype(dtype), (*batch, 3)) for a in (c, nn, rad))
    r = jnp.broadcast_to(r.astype(dtype), batch)[..., None]
    t, b = sampling.orthonormal_basis(nn)
    return DiskLight(
        centre=c,
        axis_u=r * t,
        axis_v=r * b,
        radiance=rad,
        double_sided=jnp.broadcast_to(flag, batch),
    )


def sphere_light(
    centre: Float[ArrayLike, "*#batch 3"],
    radius: Float[ArrayLike, "*#batch"],
    radiance: Float[ArrayLike, "*#batch 3"],
) -> SphereLight:
    """A sphere light, with its arguments broadcast to one batch shape.

    Args:
        centre: Centre of the sphere.
        radius: Radius, ``> 0``.
        radiance: Linear RGB radiance.

    Returns:
        The light.

    Raises:
        ValueError: If a (concrete) radius is not positive.

    Examples:
        >>> sphere_light(jnp.zeros(3), jnp.array([0.5, 1.0]), jnp.ones(3)).centre.shape
        (2, 3)
    """
    c, rad, r = (jnp.asarray(a) for a in (centre, radiance, radius))
    batch = jnp.broadcast_shapes(c.shape[:-1], r.shape, rad.shape[:-1])
    dtype = jnp.result_type(c, r, jnp.float32)
    return SphereLight(
        centre=jnp.broadcast_to(c.astype(dtype), (*batch, 3)),
        radius=jnp.broadcast_to(r.astype(dtype), batch),
        radiance=jnp.broadcast_to(rad.astype(dtype), (*batch, 3)),
    )


def _frame(n: Array, v: Array) -> tuple[Array, Array, Array]:
    """``(t, b, n)`` with ``v`` in the ``t n`` plane (``v.t >= 0``)."""
    t_raw = v - dot(n, v)[..., None] * n
    length2 = dot(t_raw, t_raw)
    # For v along n any tangent will do: the lobe is then rotationally symmetric.
    fallback = sampling.orthonormal_basis(n)[0]
    t = jnp.where((length2 > _TINY_SIN2)[..., None], safe_normalize(t_raw), fallback)
    return t, cross(n, t), n


def _local(x: Array, t: Array, b: Array, n: Array) -> Array:
    return jnp.stack([dot(x, t), dot(x, b), dot(x, n)], axis=-1)


#: The rank of each field of each light type without its batch axes, in the order
#: of the fields (e.g. an :class:`AreaLight`'s ``corners`` are ``(..., n, 3)``: 2).
LIGHT_FIELD_RANKS: dict[type, dict[str, int]] = {
    AreaLight: {"corners": 2, "radiance": 1, "double_sided": 0},
    DiskLight: {
        "centre": 1,
        "axis_u": 1,
        "axis_v": 1,
        "radiance": 1,
        "double_sided": 0,
    },
    SphereLight: {"centre": 1, "radius": 0, "radiance": 1},
}


def _broadcast_inputs(
    light: Any, position: Any, n: Any, v: Any, pr: Any, f0: Any
) -> tuple[Any, Array, Array, Array, Array, Array, Any]:
    """Everything broadcast to one batch shape and one floating dtype."""
    arrays = [jnp.asarray(a) for a in (position, n, v, pr, f0)]
    trailing = LIGHT_FIELD_RANKS[type(light)]
    fields = {k: jnp.asarray(getattr(light, k)) for k in trailing}
    floats = [a for k, a in fields.items() if k != "double_sided"]
    dtype = jnp.result_type(*arrays, *floats, jnp.float32)
    batch = jnp.broadcast_shapes(
        *(a.shape[: a.ndim - trailing[k]] for k, a in fields.items()),
        arrays[0].shape[:-1],
        arrays[1].shape[:-1],
        arrays[2].shape[:-1],
        arrays[3].shape,
        arrays[4].shape[:-1],
    )
    leaves = {}
    for k, a in fields.items():
        a = a.astype(bool) if k == "double_sided" else a.astype(dtype)
        shape = a.shape[a.ndim - trailing[k] :]
        leaves[k] = jnp.broadcast_to(a, (*batch, *shape))
    obj: Any = object.__new__(type(light))
    for k, a in leaves.items():
        object.__setattr__(obj, k, a)
    x, nn, vv, f0_ = (
        jnp.broadcast_to(a.astype(dtype), (*batch, 3))
        for a in (arrays[0], arrays[1], arrays[2], arrays[4])
    )
    return (
        obj,
        x,
        nn,
        vv,
        jnp.broadcast_to(arrays[3].astype(dtype), batch),
        f0_,
        dtype,
    )


# Largest sin^2 of a sphere light's angular radius: a shading point on or inside
# the sphere sees the hemisphere towards its centre (the limit from outside).
_MAX_SPHERE_SIN2 = 1.0 - 1e-6


def _sphere_as_disk(c: Array, radius: Array) -> tuple[Array, Array, Array]:
    r"""The disk of tangency of the cone from the origin to a sphere at ``c``.

    The directions to the sphere are the cone of half-angle ``sigma``,
    :math:`\sin\sigma = r / |c|`; the circle where it touches the sphere has
    centre :math:`c \cos^2\sigma` and radius :math:`|c| \cos\sigma \sin
    \sigma`, and the disk it bounds subtends the same cone. Returned as
    ``(centre, u, w)`` with :math:`u \times w` towards the origin.
    """
    d2 = dot(c, c)
    s2 = jnp.minimum(safe_div(radius * radius, d2), _MAX_SPHERE_SIN2)
    s2 = jnp.where(d2 > 0, s2, _MAX_SPHERE_SIN2)
    axis = safe_normalize(c)
    t, b = sampling.orthonormal_basis(-axis)
    r_disk = jnp.sqrt(d2 * s2 * (1.0 - s2))[..., None]
    return c * (1.0 - s2)[..., None], r_disk * t, r_disk * b


def _light_vector(
    light: Any, minv: Array, x: Array, t: Array, b: Array, n: Array
) -> Array:
    r"""Cosine-space vector form factor of a broadcast light from ``x`` (frame t b n).

    Clipped to the horizon and oriented so that its ``z`` is the LTC integral
    :math:`I \ge 0` (zero for a single-sided light seen from behind).
    """

    def local(y: Array) -> Array:
        lead = (Ellipsis,) + (None,) * (y.ndim - t.ndim) + (slice(None),)
        return _local(y, t[lead], b[lead], n[lead])

    if isinstance(light, AreaLight):
        corners = local(light.corners - x[..., None, :])
        # Front faces give a negative sum (polygon_integral): F = -sum / (2 pi);
        # a back face's F is the opposite, and seen only if double-sided.
        p = _apply(minv[..., None, :], corners)
        vector = -_clipped_vector_sum(p) / (2.0 * math.pi)
        front = vector[..., 2] >= 0
        vector = jnp.where(front[..., None], vector, -vector)
        return jnp.where((front | light.double_sided)[..., None], vector, 0.0)
    if isinstance(light, DiskLight):
        c = local(light.centre - x)
        u, w = local(light.axis_u), local(light.axis_v)
        return _ellipse_vector(minv, c, u, w, light.double_sided)
    centre, u, w = _sphere_as_disk(local(light.centre - x), light.radius)
    return _ellipse_vector(minv, centre, u, w, jnp.ones(centre.shape[:-1], bool))
