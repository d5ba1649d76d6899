r"""Fitting the LTC table to the default specular lobe.

**Loss (and why not the paper's).** Heitz et al. minimise the cubed error
:math:`\int |D - t|^3` over the sphere with Nelder-Mead, estimated by importance
sampling both lobes; a cubed error weighs the peak (where :math:`D^3` is
largest) above everything else. Here the solver uses gradients
(Levenberg-Marquardt, :func:`jaxpbr.fit.least_squares`) on a loss evaluated by a
deterministic quadrature (fixed nodes, so the loss is a smooth function of the
parameters, which sampled estimates are not), the symmetric chi-square
(triangular) distance over the **upper hemisphere**,

.. math:: \mathcal{L}(M) = \int_{H^2} \frac{(D(l) - t(l))^2}{D(l) + t(l)}\,
   d\omega_l \approx \int_{H^2} t\,\delta^2\,d\omega_l\ \text{for}\ D = t (1 +
   \delta).

Why: (1) a light's LTC integral is wrong by :math:`\int_P t\,\delta`, so what
matters is the *relative* error :math:`\delta` weighted by the lobe's own mass,
which this distance is to second order; an L2 or L3 error weights
:math:`\delta` by :math:`t^2` or :math:`t^3` and leaves the tails (where large,
off-peak lights sit) unfitted. (2) Only the upper hemisphere is compared:
shading clips every polygon to the horizon, so mass of ``D`` below it is never
integrated and should not be matched. (3) It is a sum of squares of smooth
residuals, which Levenberg-Marquardt solves in a few iterations from a
neighbouring cell's solution.

**Fitting order.** As in the paper, each cell starts from a neighbour's
solution: first the column ``n.v = 1`` from roughness 1 (where the lobe is
nearly a cosine, ``M = I``) down to 0, each cell from the rougher one with
``m11, m22`` scaled by the ratio of the ``alpha`` (the lobe's width); then each
roughness row from ``n.v = 1`` down to 0 (rows in parallel under ``vmap``). Each
cell is fitted twice: with ``theta`` fixed at the lobe's average direction
(three parameters, the paper code's choice; well posed even for the narrowest
lobes, where a rotation and a shear move the peak alike), whose solution is
carried to the next cell; then with ``theta`` free as well, started there, with
the tiny regulariser :data:`_THETA_PRIOR` :math:`\times (\theta -
\theta_{avg})` added to the residuals so the normal equations stay regular.
The second fit is kept if its loss is lower (it is, by up to 30 % of the L1
error on rough, grazing cells).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, DTypeLike, Float

from jaxpbr import brdf, fit
from jaxpbr._math import is_concrete
from jaxpbr.ltc._integrals import ltc_matrix
from jaxpbr.ltc._lobe import _lobe, _quadrature
from jaxpbr.ltc._table import DEFAULT_SIZE, LTCTable

# Added to D + t under the square root of the chi-square residual: where both
# densities vanish (outside both supports) the residual is 0 / sqrt(1e-6) = 0
# with a finite gradient. Densities of interest are >= 1e-2 (a cosine lobe is
# 1/pi at its peak and the fitted lobes are narrower), so it changes no weight
# that matters.
_CHI2_FLOOR = 1e-6

# Weight of the residual (theta - theta_avg) in the 4-parameter fit. Its square,
# 1e-6, is ~1e-3 of the smallest fitted loss, so it moves no optimum that the data
# determine, but it keeps J^T J regular where rotation and shear are degenerate.
_THETA_PRIOR = 1e-3

# Levenberg-Marquardt iteration cap per fit (cells take 2-20 from a neighbour).
_MAX_ITERATIONS = 100

#: Loss of the shipped table (a key of :data:`LOSSES`).
DEFAULT_LOSS = "chi2"


def _params_density(p: dict[str, Array], l: Array) -> Array:
    # D(l) of M = R_y(theta) [[m11, 0, m13], [0, m22, 0], [0, 0, 1]]:
    # M^-1 l = S^-1 R^T l, det M^-1 = 1 / (m11 m22).
    c, s = jnp.cos(p["theta"]), jnp.sin(p["theta"])
    x = c * l[..., 0] - s * l[..., 2]
    z = s * l[..., 0] + c * l[..., 2]
    xx = (x - p["m13"] * z) / p["m11"]
    yy = l[..., 1] / p["m22"]
    r2 = xx * xx + yy * yy + z * z
    return jnp.maximum(z, 0.0) / (math.pi * p["m11"] * p["m22"] * r2 * r2)


def _params_to_minv(p: dict[str, Array]) -> Array:
    # (a, b, c, d) of M^-1 = S^-1 R_y(theta)^T scaled so that M^-1_yy = 1 (times
    # m22). Rows of S^-1: (1/m11, 0, -m13/m11), (0, 1/m22, 0), (0, 0, 1); R^T has
    # rows (cos, 0, -sin), (0, 1, 0), (sin, 0, cos).
    c, s = jnp.cos(p["theta"]), jnp.sin(p["theta"])
    k = p["m22"]
    a = k * (c - p["m13"] * s) / p["m11"]
    b = k * (-s - p["m13"] * c) / p["m11"]
    return jnp.stack([a, b, k * s, k * c], axis=-1)


def _minv_to_params(minv: Array) -> dict[str, Array]:
    # Inverse of _params_to_minv: M = inv(M^-1) (up to scale); theta from its
    # first column (cos, 0, -sin) m11 k, then k = (R e_z) . (third column).
    m = ltc_matrix(minv)
    mm = jnp.linalg.inv(m)
    theta = jnp.arctan2(-mm[..., 2, 0], mm[..., 0, 0])
    c, s = jnp.cos(theta), jnp.sin(theta)
    k = s * mm[..., 0, 2] + c * mm[..., 2, 2]
    return {
        "m11": jnp.hypot(mm[..., 0, 0], mm[..., 2, 0]) / k,
        "m22": mm[..., 1, 1] / k,
        "m13": (c * mm[..., 0, 2] - s * mm[..., 2, 2]) / k,
        "theta": theta,
    }


def _chi2_residuals(p: dict[str, Array], l: Array, t: Array, sqrt_w: Array) -> Array:
    d = _params_density(p, l)
    return sqrt_w * (d - t) / jnp.sqrt(d + t + _CHI2_FLOOR)


def _l2_residuals(p: dict[str, Array], l: Array, t: Array, sqrt_w: Array) -> Array:
    return sqrt_w * (_params_density(p, l) - t)


def _l3_residuals(p: dict[str, Array], l: Array, t: Array, sqrt_w: Array) -> Array:
    # |r|^2 = |D - t|^3: the paper's cubed error, as a sum of squares.
    e = _params_density(p, l) - t
    a = jnp.abs(e)
    root = jnp.where(a > 0, jnp.sqrt(jnp.where(a > 0, a, 1.0)), 0.0)
    return sqrt_w * e * root


#: Losses of the fit: name -> residual function whose squared sum over the
#: quadrature is the loss (module docstring): ``"chi2"`` the symmetric chi-square
#: distance, ``"l2"`` the squared error, ``"l3"`` the paper's cubed error; all
#: over the upper hemisphere.
LOSSES = {"chi2": _chi2_residuals, "l2": _l2_residuals, "l3": _l3_residuals}


@functools.cache
def _residual_functions(loss: str) -> tuple[Any, Any]:
    """(3-parameter, 4-parameter) residual functions of a loss (cached: static)."""
    base = LOSSES[loss]

    def fixed_theta(
        p: dict[str, Array], theta: Array, l: Array, t: Array, sqrt_w: Array
    ) -> Array:
        return base({**p, "theta": theta}, l, t, sqrt_w)

    def free(
        p: dict[str, Array], theta0: Array, l: Array, t: Array, sqrt_w: Array
    ) -> Array:
        prior = _THETA_PRIOR * (p["theta"] - theta0)
        return jnp.concatenate([base(p, l, t, sqrt_w), prior[None]])

    return fixed_theta, free


_SHAPE_CONSTRAINTS = {"m11": "positive", "m22": "positive", "m13": "real"}
_FREE_CONSTRAINTS = {**_SHAPE_CONSTRAINTS, "theta": "real"}


def _fit_cell(
    start: dict[str, Array], mu: Array, alpha: Array, max_iterations: int, loss: str
) -> tuple[dict[str, Array], dict[str, Array]]:
    """One cell: (carried 3-parameter solution, outputs)."""
    fixed_theta, free = _residual_functions(loss)
    l, w = _quadrature(mu, alpha)
    f, f_fc = _lobe(mu, alpha, l)
    e = jnp.sum(w * f)
    t = f / e
    mean = jnp.sum((w * t)[:, None] * l, axis=0)
    theta0 = jnp.arctan2(mean[0], mean[2])
    sqrt_w = jnp.sqrt(w)
    r3 = fit.least_squares(
        fixed_theta,
        start,
        theta0,
        l,
        t,
        sqrt_w,
        constraints=_SHAPE_CONSTRAINTS,
        max_iterations=max_iterations,
    )
    p3 = {**r3.params, "theta": theta0}
    r4 = fit.least_squares(
        free,
        p3,
        theta0,
        l,
        t,
        sqrt_w,
        constraints=_FREE_CONSTRAINTS,
        max_iterations=max_iterations,
    )
    better = jnp.isfinite(r4.loss) & (r4.loss <= r3.loss)
    p = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), r4.params, p3)
    error = jnp.sum(w * jnp.abs(_params_density(p, l) - t))
    out = {
        "minv": _params_to_minv(p),
        "magnitude": e,
        "fresnel": jnp.sum(w * f_fc),
        "error": error,
        "converged": r3.converged & (r4.converged | ~better),
    }
    return r3.params, out


@functools.partial(jax.jit, static_argnames=("size", "max_iterations", "loss"))
def _fit_table(
    size: int, max_iterations: int, loss: str, dtype_probe: Array
) -> dict[str, Array]:
    dtype = dtype_probe.dtype
    nodes = jnp.asarray(np.linspace(0.0, 1.0, size), dtype)
    alphas = brdf.perceptual_roughness_to_alpha(nodes)
    one = jnp.ones((), dtype)
    cosine = {"m11": one, "m22": one, "m13": jnp.zeros((), dtype)}

    def column(carry: Any, alpha: Array) -> tuple[Any, Any]:
        p, previous = carry
        # The neighbour's solution scaled with the lobe's width.
        p = {
            **p,
            "m11": p["m11"] * alpha / previous,
            "m22": p["m22"] * alpha / previous,
        }
        p3, _ = _fit_cell(p, one, alpha, max_iterations, loss)
        return (p3, alpha), p3

    _, starts = jax.lax.scan(column, (cosine, one), alphas[::-1])
    starts = jax.tree_util.tree_map(lambda x: x[::-1], starts)

    def row(start: Any, alpha: Array) -> Any:
        def step(p: Any, mu: Array) -> tuple[Any, Any]:
            return _fit_cell(p, mu, alpha, max_iterations, loss)

        _, out = jax.lax.scan(step, start, nodes[::-1])
        return jax.tree_util.tree_map(lambda x: x[::-1], out)

    return jax.vmap(row)(starts, alphas)


def fit_ltc_table(
    *,
    size: int = DEFAULT_SIZE,
    max_iterations: int = _MAX_ITERATIONS,
    loss: str = DEFAULT_LOSS,
    dtype: DTypeLike = jnp.float32,
) -> LTCTable:
    r"""Fits the LTC table of the default specular lobe (one jitted program).

    .. math:: M^*(\mu, r) = \arg\min_M \int_{H^2} \frac{(D_M(l) - t(l))^2}
       {D_M(l) + t(l)}\,d\omega_l, \quad t = \frac{D\,V\,(n\cdot l)}{E}

    over the grid of ``size x size`` cells (axis 0 perceptual roughness, axis 1
    ``n.v``), each cell started from its neighbour's solution; the loss, its
    justification and the order are in the module docstring. The 64 x 64 table
    takes about 2-3 minutes on 2 CPU cores (``benchmarks/bench_ltc.py``).

    Args:
        size: Cells per axis (static), at least 2.
        max_iterations: Levenberg-Marquardt cap per fit (static).
        loss: A name in :data:`LOSSES` (static).
        dtype: Floating dtype of the fit and of the table.

    Returns:
        The table, with its per-cell fit error.

    Raises:
        ValueError: If ``size < 2`` or ``max_iterations < 1``.

    References:
        Heitz, Dupuy, Hill, Neubelt. "Real-Time Polygonal-Light Shading with
        Linearly Transformed Cosines". ACM TOG 35(4), 2016, section 4 and its
        fitting code. https://eheitzresearch.wordpress.com/415-2/

    Examples:
        Not run by the doctests (even a 2 x 2 fit compiles the whole program,
        ~20 s); :func:`fit_ltc_cells`' example runs the same per-cell fit.

        >>> table = fit_ltc_table(size=2)  # doctest: +SKIP
        >>> table.minv.shape, round(float(table.magnitude[1, 1]), 3)  # doctest: +SKIP
        ((2, 2, 4), 0.307)
    """
    if not isinstance(size, int) or size < 2:
        raise ValueError(f"size must be an int >= 2, got {size!r}")
    if not isinstance(max_iterations, int) or max_iterations < 1:
        raise ValueError(f"max_iterations must be an int >= 1, got {max_iterations!r}")
    _check_loss(loss)
    out = _fit_table(size, max_iterations, loss, jnp.zeros((), dtype))
    return LTCTable(
        minv=out["minv"],
        magnitude=out["magnitude"],
        fresnel=out["fresnel"],
        error=out["error"],
        converged=out["converged"],
        max_iterations=max_iterations,
        loss=loss,
    )


@functools.partial(jax.jit, static_argnames=("max_iterations", "loss"))
def _fit_cells(
    start: dict[str, Array], mu: Array, alpha: Array, max_iterations: int, loss: str
) -> dict[str, Array]:
    return jax.vmap(lambda p, m, a: _fit_cell(p, m, a, max_iterations, loss)[1])(
        start, mu, alpha
    )


def fit_ltc_cells(
    start_minv: Float[ArrayLike, "cells 4"],
    n_dot_v: Float[ArrayLike, " cells"],
    perceptual_roughness: Float[ArrayLike, " cells"],
    *,
    max_iterations: int = _MAX_ITERATIONS,
    loss: str = DEFAULT_LOSS,
) -> dict[str, Float[Array, "cells ..."] | Bool[Array, " cells"]]:
    """Fits a few cells, each started from a given ``M^{-1}`` (e.g. a neighbour's).

    The same two fits per cell as :func:`fit_ltc_table`; used to check a shipped
    table (re-fitting a cell from its neighbour's entry reproduces it) and to fit
    points off the grid. The start must overlap the lobe: for narrow lobes
    (perceptual roughness below ~0.15) a stored neighbour, whose rotation was
    fitted, can miss it, and the fit then fails (``error`` near 1); the table
    itself carries the 3-parameter solution from cell to cell for that reason.

    Args:
        start_minv: Starting ``(a, b, c, d)`` per cell.
        n_dot_v: Cosine of the view direction per cell, in ``[0, 1]``.
        perceptual_roughness: Per cell, in ``[0, 1]``.
        max_iterations: Levenberg-Marquardt cap per fit.
        loss: A name in :data:`LOSSES`.

    Returns:
        A dict of ``minv`` ``(cells, 4)``, ``magnitude``, ``fresnel``, ``error``
        and ``converged`` ``(cells,)``.

    Raises:
        ValueError: If a cosine or roughness is outside ``[0, 1]`` or the shapes
            differ.

    Examples:
        >>> out = fit_ltc_cells(jnp.array([[1.0, 0.0, 0.0, 1.0]]), jnp.array([1.0]),
        ...                     jnp.array([1.0]))
        >>> round(float(out["magnitude"][0]), 3)  # 1 - ln 2
        0.307
    """
    start = jnp.asarray(start_minv)
    mu = _checked_unit("n_dot_v", n_dot_v)
    pr = _checked_unit("perceptual_roughness", perceptual_roughness)
    if start.ndim != 2 or start.shape[-1] != 4 or mu.shape != (start.shape[0],):
        raise ValueError(
            "start_minv must be (cells, 4) and n_dot_v, perceptual_roughness "
            f"(cells,); got {start.shape}, {mu.shape}, {pr.shape}"
        )
    if pr.shape != mu.shape:
        raise ValueError(
            f"perceptual_roughness must have shape {mu.shape}, got {pr.shape}"
        )
    p = _minv_to_params(start)
    p3 = {k: p[k] for k in _SHAPE_CONSTRAINTS}
    dtype = jnp.result_type(start, jnp.float32)
    alpha = brdf.perceptual_roughness_to_alpha(pr.astype(dtype))
    _check_loss(loss)
    return _fit_cells(p3, mu.astype(dtype), alpha, max_iterations, loss)


def _check_loss(loss: str) -> None:
    if loss not in LOSSES:
        raise ValueError(f"unknown loss {loss!r}; valid names: {sorted(LOSSES)}")


def _checked_unit(name: str, x: ArrayLike) -> Array:
    a = jnp.asarray(x)
    if not jnp.issubdtype(a.dtype, jnp.floating):
        a = a.astype(jnp.result_type(float))
    if is_concrete(a) and not np.all((np.asarray(a) >= 0) & (np.asarray(a) <= 1)):
        raise ValueError(f"{name} must be in [0, 1], got {np.asarray(a)!r}")
    return a


def fit_summary(table: LTCTable) -> dict[str, float]:
    """Summary numbers of a table's fit error (the L1 distance per cell).

    Args:
        table: A fitted table.

    Returns:
        ``mean``, ``median``, ``p95`` and ``max`` of the error over all cells, the
        same over the cells with ``n.v >= 0.2`` and roughness ``>= 0.2``
        (suffix ``_accept``), and the fraction of converged cells.

    Examples:
        >>> from jaxpbr.ltc import shipped_table
        >>> round(fit_summary(shipped_table())["converged"], 2)
        0.97
    """
    err = np.asarray(table.error, np.float64)
    nodes = np.linspace(0.0, 1.0, table.size)
    accept = (nodes[:, None] >= 0.2) & (nodes[None, :] >= 0.2)
    out: dict[str, float] = {}
    for suffix, values in (("", err.ravel()), ("_accept", err[accept])):
        out[f"mean{suffix}"] = float(values.mean())
        out[f"median{suffix}"] = float(np.median(values))
        out[f"p95{suffix}"] = float(np.quantile(values, 0.95))
        out[f"max{suffix}"] = float(values.max())
    out["converged"] = float(np.mean(np.asarray(table.converged)))
    return out
