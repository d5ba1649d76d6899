r"""Inverse rendering: image losses, silhouettes and fits through the renderer.

Everything in :mod:`jaxpbr.render.deferred` is differentiable, so a parameter of a
render (a material factor, a texture's texels, a light, the environment's texels,
an exposure, a tone curve's constants, the camera, vertex positions) is recovered
from images by minimising a loss of the rendered image against the target. This
module holds the pieces such a fit needs and nothing scene-specific:

- :func:`image_loss`: the mean squared difference in linear, logarithmic or
  display (tone-mapped, sRGB-encoded) space, optionally weighted by a mask;
- :func:`silhouette`: a mesh's antialiased coverage, continuous in its vertex
  positions (:func:`jaxpbr.raster.antialias`), for pose fits;
- :func:`transform_scene`: a scene's vertices (or a subset: one object) moved by
  a model matrix such as :func:`jaxpbr.raster.rigid_transform`;
- :func:`fit_render`: L-BFGS over a parameter pytree of a user's ``render``
  function, with a loss curve and progress, through :mod:`jaxpbr.fit` (the only
  module that calls a solver).

**Which space to compare in.** Linear radiance is what the renderer computes and
the natural space of a physically based fit, but its squared error is dominated
by the brightest pixels (a highlight of 1e3 outweighs a million diffuse pixels of
0.1): use it when the scene is of moderate dynamic range. ``"log"`` compares
:math:`\log(1 + x)`, which weighs relative errors alike over many stops (the
"log-L2" of HDR image comparison). ``"display"`` compares what a viewer sees,
:math:`\mathrm{sRGB}(\mathrm{clip}_{[0,1]}\,T(k\,x))`, the space of a photograph or
of a tone curve's fit; its gradient is zero where :math:`T(k x)` clips (pixels
beyond white carry no information there).

Gradient contract: every function here is differentiable in its floating inputs
(in :func:`image_loss`, also w.r.t. ``exposure`` and ``tonemap_params``); the
silhouette's gradient w.r.t. vertex positions is that of
:func:`jaxpbr.raster.antialias` (the silhouette's motion, within a few per cent
of the area derivative at 64^2 pixels).

References:
    Laine, Hellsten, Karras, Seol, Lehtinen, Aila. "Modular Primitives for
    High-Performance Differentiable Rendering". ACM Transactions on Graphics
    39(6), 2020. https://doi.org/10.1145/3414685.3417861
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from collections.abc import Callable, Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxpbr import color, fit, gltf, tonemap
from jaxpbr._math import is_concrete, safe_normalize
from jaxpbr.raster.antialias import antialias
from jaxpbr.raster.rasterizer import rasterize

__all__ = [
    "IMAGE_SPACES",
    "fit_render",
    "image_loss",
    "silhouette",
    "transform_scene",
]

#: Spaces :func:`image_loss` compares images in.
IMAGE_SPACES = ("linear", "log", "display")


def _to_space(
    x: Array,
    space: str,
    exposure: Array,
    tonemapper: str,
    tonemap_params: Mapping[str, Any] | None,
) -> Array:
    if space == "linear":
        return x
    if space == "log":
        # log1p of a negative radiance (none in a render; possible in a user's
        # target) would be NaN below -1: clamp at 0 first.
        return jnp.log1p(jnp.maximum(x, 0.0))
    mapped = tonemap.tonemap(exposure * x, method=tonemapper, params=tonemap_params)
    return color.srgb_encode(jnp.clip(mapped, 0.0, 1.0))


def image_loss(
    image: Float[ArrayLike, "*batch height width channels"],
    target: Float[ArrayLike, " ..."],
    *,
    space: str = "linear",
    mask: Float[ArrayLike, " ..."] | None = None,
    exposure: Float[ArrayLike, ""] | float = 1.0,
    tonemapper: str = "agx",
    tonemap_params: Mapping[str, Any] | None = None,
) -> Float[Array, ""]:
    r"""Mean squared difference of two images in a chosen space.

    .. math:: \mathcal L = \frac{\sum_p w_p \sum_c (f(x_{pc}) - f(y_{pc}))^2}
        {C \sum_p w_p}

    with :math:`f` the identity (``"linear"``), :math:`\log(1 + x)` (``"log"``) or
    :math:`\mathrm{sRGB}(\mathrm{clip}_{[0,1]}\,T(k\,x))` (``"display"``: exposure
    :math:`k`, tone curve :math:`T` = ``tonemapper`` with ``tonemap_params``,
    :func:`jaxpbr.color.srgb_encode`), :math:`w` the mask (1 everywhere by
    default) and :math:`C` the number of channels. The module docstring says
    which space suits which fit.

    Args:
        image: The rendered image (linear radiance).
        target: The image to match, same shape, same space as ``image``.
        space: A name in :data:`IMAGE_SPACES` (static).
        mask: Per-pixel weights >= 0 (e.g. :attr:`Frame.mask
            <jaxpbr.render.deferred.Frame.mask>` or a silhouette); ``None``:
            all 1.
        exposure: ``k`` of the display space (ignored otherwise), > 0.
        tonemapper: A key of :data:`jaxpbr.tonemap.TONEMAPPERS`, for
            ``"display"``.
        tonemap_params: Options of that curve (:func:`jaxpbr.tonemap.tonemap`);
            may be traced, to fit the curve.

    Returns:
        The loss, a scalar.

    Raises:
        ValueError: If the shapes differ, ``space`` or ``tonemapper`` is
            unknown, the mask does not broadcast against the pixels, a concrete
            mask has no positive weight or a negative one, or a concrete
            exposure is not positive and finite.

    Gradient contract:
        Smooth in ``image``, ``exposure`` and ``tonemap_params`` except where
        the display space clips (zero there) and at 0 in the log space's clamp.

    Examples:
        >>> import jax.numpy as jnp
        >>> a, b = jnp.full((2, 2, 3), 0.5), jnp.full((2, 2, 3), 0.25)
        >>> float(image_loss(a, b))
        0.0625
        >>> mask = jnp.array([[1.0, 0.0], [0.0, 0.0]])
        >>> float(image_loss(a.at[1:].set(9.0), b.at[1:].set(0.0), mask=mask))
        0.0625
    """
    x, y = jnp.asarray(image), jnp.asarray(target)
    _check_loss_args(x.shape, y.shape, space, tonemapper, mask, exposure)
    k = jnp.asarray(exposure, x.dtype)
    d = _to_space(x, space, k, tonemapper, tonemap_params) - _to_space(
        y, space, k, tonemapper, tonemap_params
    )
    squared = jnp.sum(d * d, axis=-1)
    if mask is None:
        return jnp.mean(squared) / x.shape[-1]
    w = jnp.broadcast_to(jnp.asarray(mask, x.dtype), squared.shape)
    return jnp.sum(w * squared) / (x.shape[-1] * jnp.sum(w))


def _check_loss_args(
    image_shape: tuple[int, ...],
    target_shape: tuple[int, ...],
    space: str,
    tonemapper: str,
    mask: Any,
    exposure: Any,
) -> None:
    """:func:`image_loss`'s argument checks (also run by :func:`fit_render`)."""
    if image_shape != target_shape:
        raise ValueError(
            f"image and target must have the same shape, got {image_shape} and "
            f"{target_shape}"
        )
    if len(image_shape) < 3:
        raise ValueError(
            f"image must be (*batch, height, width, channels), got shape {image_shape}"
        )
    if space not in IMAGE_SPACES:
        raise ValueError(f"space must be one of {IMAGE_SPACES}, got {space!r}")
    if space == "display" and tonemapper not in tonemap.TONEMAPPERS:
        raise ValueError(
            f"unknown tonemapper {tonemapper!r}; valid names: "
            f"{sorted(tonemap.TONEMAPPERS)}"
        )
    if is_concrete(exposure) and not (
        np.isfinite(exposure) and float(np.asarray(exposure)) > 0
    ):
        raise ValueError(f"exposure must be finite and > 0, got {exposure!r}")
    if mask is None:
        return
    pixels = tuple(image_shape[:-1])
    try:
        broadcasts = np.broadcast_shapes(np.shape(mask), pixels) == pixels
    except ValueError:
        broadcasts = False
    if not broadcasts:
        raise ValueError(
            f"mask must broadcast against the pixels {pixels}, got shape "
            f"{np.shape(mask)}"
        )
    if is_concrete(mask):
        m = np.asarray(mask)
        if np.any(m < 0) or not np.any(m > 0):
            raise ValueError("mask must be >= 0 with at least one positive weight")


def silhouette(
    clip_positions: Float[ArrayLike, "*batch num_vertices 4"],
    triangles: Int[ArrayLike, "num_triangles 3"],
    *,
    resolution: tuple[int, int],
    topology: Int[ArrayLike, "num_triangles 3"] | None = None,
) -> Float[Array, "*batch height width"]:
    r"""Antialiased coverage of a mesh: 1 inside, 0 outside, fractional at edges.

    :func:`~jaxpbr.raster.rasterize` of the triangles, then
    :func:`~jaxpbr.raster.antialias` of the coverage indicator, so the image is
    continuous in the vertex positions and its gradient moves the silhouette.
    Silhouettes of several views (a batch of clip positions) constrain a pose
    in depth, which one view cannot.

    Args:
        clip_positions: Clip positions of the mesh's vertices, e.g.
            ``transform_points(projection @ view @ model, positions)``.
        triangles: Vertex indices, int32 ``(T, 3)``.
        resolution: ``(height, width)``.
        topology: :func:`~jaxpbr.raster.antialias_topology` of ``triangles``
            (computed here when ``None``; pass it when fitting, it is constant).

    Returns:
        The coverage, in [0, 1].

    Gradient contract:
        That of :func:`~jaxpbr.raster.antialias` w.r.t. ``clip_positions``.

    Examples:
        >>> import jax.numpy as jnp
        >>> clip = jnp.array([[-1.0, -1.0, 0.0, 1.0], [1.0, -1.0, 0.0, 1.0],
        ...                   [-1.0, 0.9, 0.0, 1.0]])
        >>> s = silhouette(clip, jnp.array([[0, 1, 2]], jnp.int32),
        ...                resolution=(4, 4))
        >>> s[1].round(3).tolist()  # row 1: the slanted edge, blended
        [1.0, 0.375, 0.0, 0.0]
    """
    clip = jnp.asarray(clip_positions)
    tris = jnp.asarray(triangles)
    vis = rasterize(clip, tris, resolution=resolution)
    covered = (vis.triangle_id >= 0)[..., None].astype(clip.dtype)
    out = antialias(covered, vis, clip, tris, topology=topology)
    return out[..., 0]


def transform_scene(
    scene: gltf.Scene,
    matrix: Float[ArrayLike, "4 4"],
    *,
    vertices: Bool[ArrayLike, " num_vertices"] | None = None,
) -> gltf.Scene:
    r"""The scene with (some of) its vertices moved by a model matrix.

    Positions by :math:`M`, normals by the inverse transpose of its upper 3x3
    (renormalised), tangents' directions by the 3x3 (renormalised, handedness
    kept), so an object posed by :func:`jaxpbr.raster.rigid_transform` shades
    as it should.

    Args:
        scene: The scene (:func:`jaxpbr.gltf.load_gltf`).
        matrix: Model matrix (affine; last row ``0 0 0 1``).
        vertices: Which vertices to move (e.g. one object's); ``None``: all.

    Returns:
        The scene with new positions, normals and tangents.

    Raises:
        ValueError: If ``matrix`` is not 4x4 or ``vertices`` does not have one
            entry per vertex.

    Gradient contract:
        Smooth in ``matrix`` where its 3x3 is invertible.

    Examples:
        >>> from jaxpbr.cli import DEMO_SCENE
        >>> from jaxpbr.raster import rigid_transform
        >>> scene = gltf.load_gltf(DEMO_SCENE)
        >>> m = rigid_transform(jnp.zeros(3), jnp.array([0.0, 1.0, 0.0]))
        >>> moved = transform_scene(scene, m)
        >>> float((moved.positions - scene.positions)[:, 1].min())
        1.0
    """
    m = jnp.asarray(matrix)
    if m.shape != (4, 4):
        raise ValueError(f"matrix must be 4x4, got shape {m.shape}")
    n = scene.positions.shape[0]
    if vertices is not None and np.shape(vertices) != (n,):
        raise ValueError(
            f"vertices must have one entry per vertex ({n},), got shape "
            f"{np.shape(vertices)}"
        )
    linear = m[:3, :3]
    positions = scene.positions @ linear.T + m[None, :3, 3]
    normals = safe_normalize(scene.normals @ jnp.linalg.inv(linear))
    directions = safe_normalize(scene.tangents[:, :3] @ linear.T)
    tangents = jnp.concatenate([directions, scene.tangents[:, 3:]], axis=-1)
    if vertices is not None:
        sel = jnp.asarray(vertices, bool)[:, None]
        positions = jnp.where(sel, positions, scene.positions)
        normals = jnp.where(sel, normals, scene.normals)
        tangents = jnp.where(sel, tangents, scene.tangents)
    return dataclasses.replace(
        scene, positions=positions, normals=normals, tangents=tangents
    )


# --------------------------------------------------------------------------------------
# Fits through a render


@functools.cache
def _render_loss(
    render: Callable[..., Array], space: str, tonemapper: str
) -> Callable[..., Array]:
    """One loss per (render, space, tone curve): repeated fits reuse a compile."""

    def loss(
        params: Any,
        target: Array,
        mask: Array | None,
        exposure: Array,
        tonemap_params: Any,
        *data: Any,
    ) -> Array:
        return image_loss(
            render(params, *data),
            target,
            space=space,
            mask=mask,
            exposure=exposure,
            tonemapper=tonemapper,
            tonemap_params=tonemap_params,
        )

    return loss


def _print_progress(
    max_iterations: int, stream: Any
) -> Callable[[int, float, float], None]:
    def report(iterations: int, loss: float, gradient_norm: float) -> None:
        stream.write(
            f"\rfit: iteration {iterations}/{max_iterations}  loss {loss:.4e}  "
            f"|grad| {gradient_norm:.2e}"
        )
        stream.flush()

    return report


def fit_render(
    render: Callable[..., Float[Array, "*batch height width channels"]],
    params: Any,
    target: Float[ArrayLike, "*batch height width channels"],
    *data: Any,
    space: str = "linear",
    mask: Float[ArrayLike, "*#batch height width"] | None = None,
    exposure: Float[ArrayLike, ""] | float = 1.0,
    tonemapper: str = "agx",
    tonemap_params: Mapping[str, Any] | None = None,
    constraints: Any = None,
    max_iterations: int = 200,
    tolerance: float | None = None,
    report_every: int = 10,
    progress: bool | Any = False,
) -> tuple[fit.FitResult, fit.FitHistory]:
    r"""Parameters of a render that reproduce a target image (L-BFGS).

    Minimises :func:`image_loss` of ``render(params, *data)`` against
    ``target`` by :func:`jaxpbr.fit.minimize_with_history`. ``render`` is any
    pure function of the parameter pytree (and of traced ``data``: a scene,
    lights, an environment) to a linear image, typically a closure over
    :func:`jaxpbr.render.deferred.render_scene` that puts the parameters into
    the scene. Pass the same ``render`` object on each call (it is a static
    argument: a new closure compiles anew), and the data as ``*data`` rather
    than closed over (a closed-over array is baked into the program).

    Args:
        render: ``render(params, *data) -> image`` (linear radiance).
        params: Initial parameter pytree (inside its constraints' domains).
        target: The image to reproduce (linear radiance, ``render``'s shape).
        *data: Further arguments of ``render`` (traced).
        space: As for :func:`image_loss`.
        mask: As for :func:`image_loss`.
        exposure: As for :func:`image_loss`.
        tonemapper: As for :func:`image_loss`.
        tonemap_params: As for :func:`image_loss`.
        constraints: As for :func:`jaxpbr.fit.minimize` (e.g. ``"unit_interval"``
            for roughness and metallic maps, ``"positive"`` for intensities).
        max_iterations: Iteration cap.
        tolerance: Gradient-norm threshold (:func:`jaxpbr.fit.minimize`).
        report_every: Iterations between progress reports (one compiled chunk).
        progress: ``True`` writes a progress line to ``sys.stderr``; a stream
            writes it there; ``False`` is silent.

    Returns:
        ``(result, history)`` of :func:`jaxpbr.fit.minimize_with_history`:
        the fitted parameters, final loss and convergence, and the loss curve.

    Raises:
        ValueError: As :func:`image_loss` and :func:`jaxpbr.fit.minimize`.

    Examples:
        >>> def render(p, base):  # a toy "renderer": a tinted image
        ...     return base * p["tint"][None, None, :]
        >>> base = jnp.ones((4, 4, 3))
        >>> target = base * jnp.array([[[0.2, 0.4, 0.8]]])
        >>> result, history = fit_render(
        ...     render, {"tint": jnp.array([0.5, 0.5, 0.5])}, target, base,
        ...     constraints="positive")
        >>> result.params["tint"].round(3).tolist()
        [0.2, 0.4, 0.8]
    """
    x = jnp.asarray(target)
    # The loss's checks of the space, mask and exposure, before tracing.
    _check_loss_args(x.shape, x.shape, space, tonemapper, mask, exposure)
    callback = None
    if progress:
        stream = sys.stderr if progress is True else progress
        callback = _print_progress(max_iterations, stream)
    loss = _render_loss(render, space, tonemapper)
    result, history = fit.minimize_with_history(
        loss,
        params,
        x,
        None if mask is None else jnp.asarray(mask),
        jnp.asarray(exposure, x.dtype),
        tonemap_params,
        *data,
        constraints=constraints,
        max_iterations=max_iterations,
        tolerance=tolerance,
        report_every=report_every,
        callback=callback,
    )
    if callback is not None:
        stream.write("\n")
        stream.flush()
    return result, history
