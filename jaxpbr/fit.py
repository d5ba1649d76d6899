r"""Fitting: the one module that uses a numerical solver.

Every fit in jaxpbr (tone curves, roughness remaps, LTC tables, and materials,
lights and poses through a render in :mod:`jaxpbr.inverse`) goes through
:func:`minimize` (a scalar loss, L-BFGS), :func:`minimize_with_history` (the
same, with a loss curve and progress) or :func:`least_squares` (a residual
vector, Levenberg-Marquardt or Gauss-Newton). They go through two private
functions, ``_solve`` and ``_lbfgs``, the only code that imports the solver
library (jaxopt, archived upstream). No jaxopt type appears in this module's
public API: results are :class:`FitResult`, options are plain Python, so the
backend can move to optax or optimistix without changing a caller.

Conventions:

- A loss (or residual function) is a pure function ``fun(params, *data)`` of a
  parameter pytree (a dict of scalars or arrays, a NamedTuple, ...) and the data
  arrays. It is a *static* argument of a jitted solve: pass the same function
  object on each call (a module-level function, or one built once), and a second
  solve with new data of the same shapes does not recompile. A lambda or
  ``functools.partial`` made anew on each call compiles anew on each call.
- :func:`minimize_with_history` runs the same L-BFGS in jitted chunks with the
  host in between, to record a loss curve and report progress of long fits.
- Constraints are reparameterisations (never clamping inside the loss): the
  solver works on unconstrained ``u`` and the loss sees ``p = g(u)``, with ``g``
  from :data:`CONSTRAINTS`: ``"real"`` (identity), ``"positive"``
  (``p = exp(u)``: scale-free, so a parameter of size 1e-3 and one of size 1e2
  move alike) and ``"unit_interval"`` (``p = 1 / (1 + exp(-u))``). Initial
  values must lie strictly inside the constraint's domain.
- Least squares minimises :math:`\tfrac12 \sum_i r_i^2` (the solver's
  convention); :attr:`FitResult.loss` reports that value.
- Convergence is a gradient norm (in ``u``) at or below ``tolerance``, by default
  ``sqrt(eps)`` of the parameters' dtype (3.5e-4 in float32, 1.5e-8 in float64):
  near a minimum the loss changes by about the square of the step, so a
  gradient below ``sqrt(eps)`` times the loss's curvature scale is as small as
  that precision can resolve (Nocedal and Wright 2006, section 2.2, and the
  ``sqrt(eps)`` rule of Gill, Murray and Wright 1981, section 8.2.3).

Gradient contract: a fit is differentiable with respect to its *data* by
implicit differentiation of the solver's optimality condition (jaxopt's default):
at a minimum ``u*`` of ``L(u, data)``, :math:`\nabla_u L(u^*, d) = 0`, so
:math:`\partial u^* / \partial d = -(\nabla^2_{uu} L)^{-1} \nabla^2_{ud} L`
(for least squares the condition is :math:`J^\top r = 0`). This holds at a
converged, non-degenerate minimum (positive-definite Hessian) and is checked
against finite differences in ``tests/test_fit.py``. Gradients with respect to
the initial parameters are zero.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple, TypeAlias

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from jaxpbr import brdf, tonemap
from jaxpbr._math import is_concrete

__all__ = [
    "CONSTRAINTS",
    "LEAST_SQUARES_SOLVERS",
    "MINIMIZE_SOLVERS",
    "FitHistory",
    "FitResult",
    "fit_beckmann_to_ggx",
    "fit_blinn_phong_to_beckmann",
    "fit_curve",
    "fit_separable_to_correlated",
    "fit_tone_curve",
    "least_squares",
    "minimize",
    "minimize_with_history",
]

#: A parameter pytree: a dict, tuple, NamedTuple, ... of floating arrays.
Params: TypeAlias = Any


class FitResult(NamedTuple):
    """What a fit returns (a pytree: it batches under ``jax.vmap``).

    Attributes:
        params: The fitted parameters, same structure as the initial ones, in
            the constrained space (what the loss sees).
        loss: The final objective: the loss for :func:`minimize`,
            ``0.5 * sum(residuals**2)`` for :func:`least_squares`.
        iterations: Solver iterations taken.
        converged: Whether the gradient norm in the unconstrained parameters fell
            to ``tolerance`` within ``max_iterations``.
        gradient_norm: That final gradient norm.
    """

    params: Params
    loss: Float[Array, ""]
    iterations: Int[Array, ""]
    converged: Bool[Array, ""]
    gradient_norm: Float[Array, ""]


class FitHistory(NamedTuple):
    """The path of a fit by :func:`minimize_with_history` (host arrays).

    Attributes:
        loss: The loss at the start and after each iteration taken,
            ``(iterations + 1,)``.
        gradient_norm: The gradient norm (in the unconstrained parameters) at
            the same points.
    """

    loss: Float[np.ndarray, " steps"]
    gradient_norm: Float[np.ndarray, " steps"]


def _logit(p: Array) -> Array:
    return jnp.log(p) - jnp.log1p(-p)


#: Constraint name -> (unconstrained -> constrained, constrained -> unconstrained).
CONSTRAINTS: dict[str, tuple[Callable[[Array], Array], Callable[[Array], Array]]] = {
    "real": (lambda u: u, lambda p: p),
    "positive": (jnp.exp, jnp.log),
    "unit_interval": (jax.nn.sigmoid, _logit),
}

#: Solvers of :func:`minimize` (a scalar loss).
MINIMIZE_SOLVERS = ("lbfgs",)
#: Solvers of :func:`least_squares` (a residual vector).
LEAST_SQUARES_SOLVERS = ("levenberg_marquardt", "gauss_newton")

# Open domains of the constraints, for the check of initial values.
_DOMAINS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "real": lambda p: np.isfinite(p),
    "positive": lambda p: np.isfinite(p) & (p > 0),
    "unit_interval": lambda p: (p > 0) & (p < 1),
}


def _constraint_names(constraints: Any, params: Params) -> tuple[str, ...]:
    """One constraint name per leaf of ``params`` (static, hashable)."""
    leaves, treedef = jax.tree_util.tree_flatten(params)
    if constraints is None:
        names = ["real"] * len(leaves)
    elif isinstance(constraints, str):
        names = [constraints] * len(leaves)
    else:
        try:
            # tree_map pairs each params leaf with the constraint at its place,
            # and raises if the structures differ.
            paired = jax.tree_util.tree_map(lambda _, c: c, params, constraints)
            names = jax.tree_util.tree_leaves(paired)
        except (ValueError, TypeError) as error:
            raise ValueError(
                "constraints must be None, one name, or a pytree of names with the "
                f"structure of params ({treedef}); got {constraints!r}"
            ) from error
    for name in names:
        if name not in CONSTRAINTS:
            raise ValueError(
                f"unknown constraint {name!r}; valid names: {sorted(CONSTRAINTS)}"
            )
    for index, (name, leaf) in enumerate(zip(names, leaves, strict=True)):
        if is_concrete(leaf) and not np.all(_DOMAINS[name](np.asarray(leaf))):
            raise ValueError(
                f"initial params leaf {index} ({np.asarray(leaf)!r}) is outside the "
                f"open domain of its constraint {name!r}"
            )
    return tuple(names)


def _map_leaves(
    params: Params, names: tuple[str, ...], which: int
) -> Params:  # which: 0 = to constrained, 1 = to unconstrained
    leaves, treedef = jax.tree_util.tree_flatten(params)
    mapped = [
        CONSTRAINTS[name][which](jnp.asarray(leaf))
        for name, leaf in zip(names, leaves, strict=True)
    ]
    return jax.tree_util.tree_unflatten(treedef, mapped)


def _tolerance(tolerance: float | None, params: Params) -> float:
    """The gradient-norm threshold: as given, or sqrt(eps) of the params' dtype."""
    if tolerance is not None:
        if not tolerance > 0:
            raise ValueError(f"tolerance must be > 0, got {tolerance!r}")
        return float(tolerance)
    leaves = jax.tree_util.tree_leaves(params)
    dtype = jnp.result_type(*leaves) if leaves else jnp.result_type(float)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    return float(np.sqrt(jnp.finfo(dtype).eps))


def _check_options(solver: str, valid: tuple[str, ...], max_iterations: int) -> None:
    if solver not in valid:
        raise ValueError(f"unknown solver {solver!r}; valid names: {list(valid)}")
    if not isinstance(max_iterations, int) or max_iterations < 1:
        raise ValueError(
            f"max_iterations must be a positive int, got {max_iterations!r}"
        )


@functools.partial(
    jax.jit,
    static_argnames=("fun", "solver", "names", "max_iterations", "tolerance"),
)
def _solve(
    fun: Callable[..., Array],
    params: Params,
    data: tuple[Any, ...],
    *,
    solver: str,
    names: tuple[str, ...],
    max_iterations: int,
    tolerance: float,
) -> FitResult:
    """The only call into the solver library (see the module docstring)."""
    # Imported here: jaxopt warns on import that it is unmaintained, and importing
    # jaxpbr must have no side effects.
    import jaxopt

    u0 = _map_leaves(params, names, 1)
    flat0, unravel = ravel_pytree(u0)

    def constrained(flat: Array) -> Params:
        return _map_leaves(unravel(flat), names, 0)

    def objective(flat: Array, *args: Any) -> Array:
        return fun(constrained(flat), *args)

    def residual(flat: Array, *args: Any) -> Array:
        return jnp.ravel(objective(flat, *args))

    def total_loss(flat: Array) -> Array:
        if solver in MINIMIZE_SOLVERS:
            return objective(flat, *data)
        r = residual(flat, *data)
        return 0.5 * jnp.sum(r * r)

    # jaxopt's own implicit differentiation is off: its Levenberg-Marquardt leaks a
    # tracer when a jitted solve is differentiated (JAX 0.10, jaxopt 0.8.5).
    # Instead the solve is a `lax.custom_root` of the optimality condition
    # grad L(u) = 0, which JAX differentiates by the implicit function theorem.
    options = {"maxiter": max_iterations, "tol": tolerance, "implicit_diff": False}
    if solver == "lbfgs":
        run = jaxopt.LBFGS(fun=objective, **options).run
    elif solver == "levenberg_marquardt":
        run = jaxopt.LevenbergMarquardt(
            residual_fun=residual,
            # A few parameters: the Jacobian is small, so form J^T J and factor
            # it instead of jaxopt's default matrix-free CG. LU, not Cholesky: a
            # degenerate fit (parameters that trade off exactly, like the common
            # scale of the rational tone curve's coefficients) makes J^T J
            # singular, and float32 Cholesky then returns NaN.
            materialize_jac=True,
            solver="lu",
            **options,
        ).run
    else:
        run = jaxopt.GaussNewton(residual_fun=residual, **options).run

    def solve(_: Callable[[Array], Array], start: Array) -> tuple[Array, Any]:
        flat, state = run(start, *data)
        # The count travels as a float: custom_root gives its auxiliary outputs
        # (zero) tangents, which an integer cannot carry.
        count = jnp.asarray(state.iter_num).astype(start.dtype)
        return flat, (count, jnp.asarray(state.error))

    def tangent_solve(g: Callable[[Array], Array], y: Array) -> Array:
        # g is linear (the Hessian of L at the minimum applied to a vector): form
        # its matrix, a few parameters square, and solve exactly.
        return jnp.linalg.solve(jax.jacobian(g)(y), y)

    flat, (iterations, error) = jax.lax.custom_root(
        jax.grad(total_loss), flat0, solve, tangent_solve, has_aux=True
    )
    return FitResult(
        params=constrained(flat),
        loss=total_loss(flat),
        iterations=iterations.astype(jnp.int32),
        converged=error <= tolerance,
        gradient_norm=error,
    )


def minimize(
    loss: Callable[..., Float[Array, ""]],
    params: Params,
    *data: Any,
    constraints: Any = None,
    solver: str = "lbfgs",
    max_iterations: int = 500,
    tolerance: float | None = None,
) -> FitResult:
    r"""Minimises a scalar loss of a parameter pytree.

    .. math:: p^* = g\big(\arg\min_u \mathcal{L}(g(u), \mathrm{data})\big)

    with ``g`` the constraint reparameterisation (module docstring).

    Args:
        loss: Pure function ``loss(params, *data) -> scalar``; static (the same
            object on each call avoids recompiling).
        params: Initial parameter pytree (floating leaves, inside their
            constraints' domains).
        *data: Arrays the loss reads (traced: new values do not recompile).
        constraints: ``None`` (all real), one name of :data:`CONSTRAINTS` for
            every leaf, or a pytree of names with the structure of ``params``.
        solver: A name in :data:`MINIMIZE_SOLVERS`.
        max_iterations: Iteration cap.
        tolerance: Gradient-norm threshold for convergence (in ``u``);
            ``None``: ``sqrt(eps)`` of the parameters' dtype (module docstring).

    Returns:
        A :class:`FitResult`.

    Raises:
        ValueError: For an unknown solver or constraint, a constraint pytree that
            does not match ``params``, or initial values outside a constraint.

    References:
        Nocedal, Wright. "Numerical Optimization", 2nd ed., Springer 2006,
        section 7.2 (L-BFGS).

    Examples:
        >>> def loss(p, target):
        ...     return jnp.sum((p["x"] - target) ** 2)
        >>> result = minimize(loss, {"x": jnp.array(1.0)}, jnp.array(3.0),
        ...                   constraints="positive")
        >>> round(float(result.params["x"]), 4), bool(result.converged)
        (3.0, True)
    """
    _check_options(solver, MINIMIZE_SOLVERS, max_iterations)
    names = _constraint_names(constraints, params)
    return _solve(
        loss,
        params,
        data,
        solver=solver,
        names=names,
        max_iterations=max_iterations,
        tolerance=_tolerance(tolerance, params),
    )


def _lbfgs(fun: Callable[..., Array], names: tuple[str, ...], tolerance: float) -> Any:
    """The L-BFGS solver of ``fun`` over unconstrained parameters (stepped by hand)."""
    import jaxopt  # see _solve

    # The loss is traced once per argument signature, not once per program: the
    # start (_history_start) and the chunk (_history_steps) each contain it, and
    # JAX's trace cache, keyed by the function, serves the second from the first.
    loss = jax.jit(fun)

    def objective(u: Params, *data: Any) -> Array:
        return loss(_map_leaves(u, names, 0), *data)

    # Backtracking to the strong Wolfe conditions, not jaxopt's default zoom search:
    # zoom traces the loss and its gradient in several places, so a fit through a
    # renderer compiled 1.4-1.7x longer (tests/test_inverse.py: 107 s against 74 s
    # for its five fits, each still converging; backtracking takes more, cheaper
    # iterations: 51 against 29 for the material factors).
    return jaxopt.LBFGS(
        fun=objective, tol=tolerance, implicit_diff=False, linesearch="backtracking"
    )


@functools.partial(jax.jit, static_argnames=("fun", "names", "tolerance"))
def _history_start(
    fun: Callable[..., Array],
    u: Params,
    data: tuple[Any, ...],
    *,
    names: tuple[str, ...],
    tolerance: float,
) -> Any:
    return _strongly_typed(_lbfgs(fun, names, tolerance).init_state(u, *data))


def _strongly_typed(tree: Any) -> Any:
    # The chunks return strongly typed leaves; a weakly typed one going in (a
    # Python scalar's, or jaxopt's initial iteration count) would make the second
    # chunk a new signature, and compile it again.
    return jax.tree.map(lambda x: jax.lax.convert_element_type(x, x.dtype), tree)


@functools.partial(
    jax.jit, static_argnames=("fun", "names", "tolerance", "max_iterations", "steps")
)
def _history_steps(
    fun: Callable[..., Array],
    u: Params,
    state: Any,
    data: tuple[Any, ...],
    *,
    names: tuple[str, ...],
    tolerance: float,
    max_iterations: int,
    steps: int,
) -> tuple[Params, Any, Array, Array]:
    solver = _lbfgs(fun, names, tolerance)

    def step(carry: tuple[Params, Any], _: None) -> tuple[Any, tuple[Array, Array]]:
        u, state = carry
        # Once converged (or out of iterations) the iterate stays: L-BFGS's
        # curvature pairs would be 0/0 at a zero step.
        done = (state.error <= tolerance) | (state.iter_num >= max_iterations)
        u_next, state_next = solver.update(u, state, *data)
        carry = jax.tree.map(
            lambda old, new: jnp.where(done, old, new), (u, state), (u_next, state_next)
        )
        return carry, (carry[1].value, carry[1].error)

    (u, state), (values, errors) = jax.lax.scan(step, (u, state), None, length=steps)
    return u, state, values, errors


def minimize_with_history(
    loss: Callable[..., Float[Array, ""]],
    params: Params,
    *data: Any,
    constraints: Any = None,
    max_iterations: int = 500,
    tolerance: float | None = None,
    report_every: int = 10,
    callback: Callable[[int, float, float], None] | None = None,
) -> tuple[FitResult, FitHistory]:
    r"""Minimises a scalar loss by L-BFGS, recording its path and reporting progress.

    The same problem and stopping rule as :func:`minimize` (L-BFGS, with a
    backtracking line search to the strong Wolfe conditions, which compiles
    faster than :func:`minimize`'s zoom search), run in
    jitted chunks of ``report_every`` iterations with the host in between: it
    records the loss after every iteration (for loss curves) and calls
    ``callback`` after every chunk (for progress, e.g. of a fit through a
    renderer that takes minutes). A chunk compiles once; the last one may run
    past convergence, where the iterate stays fixed.

    Args:
        loss: Pure function ``loss(params, *data) -> scalar``; static.
        params: Initial parameter pytree.
        *data: Arrays the loss reads (traced).
        constraints: As for :func:`minimize`.
        max_iterations: Iteration cap.
        tolerance: As for :func:`minimize`.
        report_every: Iterations per chunk (>= 1).
        callback: ``callback(iterations, loss, gradient_norm)`` after each chunk,
            on the host; ``None``: silent.

    Returns:
        ``(result, history)``: the :class:`FitResult` and the
        :class:`FitHistory`.

    Raises:
        ValueError: As :func:`minimize`, or for ``report_every < 1``.

    Gradient contract:
        None: the chunks leave the traced program, so the result is not
        differentiable w.r.t. ``data``; use :func:`minimize` for implicit
        gradients.

    Examples:
        >>> def loss(p, target):
        ...     return jnp.sum((p["x"] - target) ** 2)
        >>> result, history = minimize_with_history(
        ...     loss, {"x": jnp.array(1.0)}, jnp.array(3.0))
        >>> round(float(result.params["x"]), 4), history.loss[0].item()
        (3.0, 4.0)
    """
    _check_options("lbfgs", MINIMIZE_SOLVERS, max_iterations)
    if report_every < 1:
        raise ValueError(f"report_every must be >= 1, got {report_every!r}")
    names = _constraint_names(constraints, params)
    tol = _tolerance(tolerance, params)
    u = _strongly_typed(_map_leaves(params, names, 1))
    state = _history_start(loss, u, data, names=names, tolerance=tol)
    losses = [np.asarray(state.value)[None]]
    # jaxopt starts the error at inf; the history starts at the true norm.
    start_norm = jnp.sqrt(sum(jnp.sum(g * g) for g in jax.tree.leaves(state.grad)))
    norms = [np.asarray(start_norm)[None]]
    while not (state.error <= tol or state.iter_num >= max_iterations):
        u, state, values, errors = _history_steps(
            loss,
            u,
            state,
            data,
            names=names,
            tolerance=tol,
            max_iterations=max_iterations,
            steps=report_every,
        )
        losses.append(np.asarray(values))
        norms.append(np.asarray(errors))
        if callback is not None:
            callback(int(state.iter_num), float(state.value), float(state.error))
    taken = int(state.iter_num)
    history = FitHistory(
        loss=np.concatenate(losses)[: taken + 1],
        gradient_norm=np.concatenate(norms)[: taken + 1],
    )
    result = FitResult(
        params=_map_leaves(u, names, 0),
        loss=jnp.asarray(state.value),
        iterations=jnp.asarray(taken, jnp.int32),
        converged=jnp.asarray(state.error <= tol),
        gradient_norm=jnp.asarray(state.error),
    )
    return result, history


def least_squares(
    residuals: Callable[..., Float[Array, " ..."]],
    params: Params,
    *data: Any,
    constraints: Any = None,
    solver: str = "levenberg_marquardt",
    max_iterations: int = 200,
    tolerance: float | None = None,
) -> FitResult:
    r"""Non-linear least squares over a parameter pytree.

    .. math:: p^* = g\big(\arg\min_u \tfrac12 \sum_i r_i(g(u), \mathrm{data})^2\big)

    Args:
        residuals: Pure function ``residuals(params, *data) -> array`` (any
            shape; flattened); static.
        params: Initial parameter pytree.
        *data: Arrays the residuals read (traced).
        constraints: As for :func:`minimize`.
        solver: A name in :data:`LEAST_SQUARES_SOLVERS`.
        max_iterations: Iteration cap.
        tolerance: Threshold on the norm of the gradient ``J^T r`` (in ``u``);
            ``None``: ``sqrt(eps)`` of the parameters' dtype (module docstring).

    Returns:
        A :class:`FitResult` whose ``loss`` is ``0.5 * sum(r**2)``.

    Raises:
        ValueError: As :func:`minimize`.

    References:
        Madsen, Nielsen, Tingleff. "Methods for Non-Linear Least Squares
        Problems", 2nd ed., DTU 2004, section 3.2 (Levenberg-Marquardt).

    Examples:
        >>> def residuals(p, x, y):
        ...     return p["a"] * jnp.exp(p["b"] * x) - y
        >>> x = jnp.linspace(0.0, 1.0, 20)
        >>> result = least_squares(residuals, {"a": 1.0, "b": 0.0}, x,
        ...                        2.0 * jnp.exp(-1.5 * x))
        >>> [round(float(result.params[k]), 4) for k in ("a", "b")]
        [2.0, -1.5]
    """
    _check_options(solver, LEAST_SQUARES_SOLVERS, max_iterations)
    names = _constraint_names(constraints, params)
    return _solve(
        residuals,
        params,
        data,
        solver=solver,
        names=names,
        max_iterations=max_iterations,
        tolerance=_tolerance(tolerance, params),
    )


# --------------------------------------------------------------------------------------
# Curves: weighted least squares of a parametric function against samples


@functools.cache
def _curve_residuals(curve: Callable[..., Array]) -> Callable[..., Array]:
    """One residual function per curve (cached, so repeated fits reuse a compile)."""

    def residuals(params: Params, x: Array, y: Array, sqrt_w: Array) -> Array:
        return sqrt_w * (curve(x, **params) - y)

    return residuals


def fit_curve(
    curve: Callable[..., Float[Array, "*shape"]],
    params: Params,
    x: Float[ArrayLike, "*xshape"],
    y: Float[ArrayLike, "*shape"],
    *,
    weights: Float[ArrayLike, "*#shape"] | None = None,
    constraints: Any = None,
    solver: str = "levenberg_marquardt",
    max_iterations: int = 200,
    tolerance: float | None = None,
) -> FitResult:
    r"""Fits a parametric function to samples by weighted least squares.

    .. math:: p^* = \arg\min_p \tfrac12 \sum_i w_i \big(c(x_i; p) - y_i\big)^2

    Args:
        curve: ``curve(x, **params) -> array shaped like y``: every tonemapper of
            :data:`jaxpbr.tonemap.TONEMAPPERS` has this form, as does any term of
            :mod:`jaxpbr.brdf` taking keyword parameters. Static.
        params: Initial parameters, a dict of the curve's keyword arguments.
        x: Sample positions (what ``curve`` takes).
        y: Target values.
        weights: Non-negative weights ``w_i`` broadcasting to ``y``'s shape (a
            quadrature rule, or ``1 / sigma_i^2``); ``None``: all 1.
        constraints: As for :func:`minimize`.
        solver: A name in :data:`LEAST_SQUARES_SOLVERS`.
        max_iterations: Iteration cap.
        tolerance: Threshold on the norm of the gradient ``J^T r`` (in ``u``);
            ``None``: ``sqrt(eps)`` of the parameters' dtype (module docstring).

    Returns:
        A :class:`FitResult`.

    Raises:
        ValueError: If ``weights`` has a negative or non-finite entry, or as
            :func:`least_squares`.

    Examples:
        >>> def line(x, *, slope, offset):
        ...     return slope * x + offset
        >>> x = jnp.linspace(0.0, 1.0, 5)
        >>> fitted = fit_curve(line, {"slope": 0.0, "offset": 0.0}, x, 2.0 * x + 1.0)
        >>> {k: round(float(v), 4) for k, v in fitted.params.items()}
        {'offset': 1.0, 'slope': 2.0}
    """
    y = jnp.asarray(y)
    if weights is None:
        sqrt_w = jnp.ones((), y.dtype)
    else:
        w = jnp.asarray(weights, y.dtype)
        if is_concrete(w) and not np.all(np.isfinite(w) & (np.asarray(w) >= 0)):
            raise ValueError("weights must be finite and non-negative")
        sqrt_w = jnp.sqrt(w)
    return least_squares(
        _curve_residuals(curve),
        params,
        jnp.asarray(x),
        y,
        sqrt_w,
        constraints=constraints,
        solver=solver,
        max_iterations=max_iterations,
        tolerance=tolerance,
    )


@functools.cache
def _grey_axis(curve: Callable[..., Array]) -> Callable[..., Array]:
    """The tone curve on the grey axis: ``(N,)`` levels -> ``(N, 3)`` outputs."""

    def on_grey(x: Array, **params: Array) -> Array:
        return curve(jnp.broadcast_to(x[..., None], (*x.shape, 3)), **params)

    return on_grey


def fit_tone_curve(
    curve: str | Callable[..., Float[Array, "*batch 3"]],
    params: Params,
    x: Float[ArrayLike, " n"],
    y: Float[ArrayLike, " n *channels"],
    *,
    weights: Float[ArrayLike, " n"] | None = None,
    constraints: Any = "positive",
    solver: str = "levenberg_marquardt",
    max_iterations: int = 200,
    tolerance: float | None = None,
) -> FitResult:
    r"""Fits a tone curve's parameters to samples along the grey axis.

    .. math:: p^* = \arg\min_p \tfrac12 \sum_{i,c} w_i \big(T_c(x_i \mathbf{1}; p)
       - y_{i,c}\big)^2

    The curve is evaluated at the grey inputs ``(x_i, x_i, x_i)`` and compared
    channel by channel, so a target with one value per level (``y`` of shape
    ``(n,)``) or one per channel (``(n, 3)``, e.g. a per-channel 1D LUT from
    :func:`jaxpbr.io.read_cube_lut`) both work.

    Args:
        curve: A name in :data:`jaxpbr.tonemap.TONEMAPPERS` or a function
            ``curve(rgb, **params)`` of the same form. Static.
        params: Initial parameters, a dict of keyword options of the curve (e.g.
            a modified :func:`jaxpbr.tonemap.default_params`); options not given
            keep their published value and are not fitted.
        x: Scene-referred grey levels (after exposure).
        y: Target linear display values: ``(n,)`` or ``(n, 3)``.
        weights: Per-level weights (``None``: all 1).
        constraints: As for :func:`minimize`; default ``"positive"``, which
            every published parameter of the curves in jaxpbr is.
        solver: A name in :data:`LEAST_SQUARES_SOLVERS`.
        max_iterations: Iteration cap.
        tolerance: Threshold on the norm of the gradient ``J^T r`` (in ``u``);
            ``None``: ``sqrt(eps)`` of the parameters' dtype (module docstring).

    Returns:
        A :class:`FitResult`.

    Raises:
        ValueError: For an unknown curve name or option, a ``y`` that is not
            ``(n,)`` or ``(n, 3)``, or as :func:`fit_curve`.

    Examples:
        >>> x = jnp.linspace(0.0, 8.0, 64)
        >>> target = tonemap.reinhard_extended(jnp.stack([x, x, x], axis=-1),
        ...                                    white_point=6.0)
        >>> fitted = fit_tone_curve("reinhard_extended", {"white_point": 3.0}, x,
        ...                         target)
        >>> round(float(fitted.params["white_point"]), 3)
        6.0
    """
    if isinstance(curve, str):
        options = tonemap.default_params(curve)
        unknown = sorted(set(params) - set(options))
        if unknown:
            raise ValueError(
                f"params has options {unknown} that tonemapper {curve!r} does not "
                f"take; its options: {sorted(options)}"
            )
        curve = tonemap.TONEMAPPERS[curve]
    x = jnp.asarray(x)
    y = jnp.asarray(y)
    if x.ndim != 1 or y.shape not in ((x.shape[0],), (x.shape[0], 3)):
        raise ValueError(
            f"x must be (n,) and y (n,) or (n, 3); got {x.shape} and {y.shape}"
        )
    if y.ndim == 1:
        y = jnp.broadcast_to(y[:, None], (*y.shape, 3))
    w = None if weights is None else jnp.asarray(weights)[:, None]
    return fit_curve(
        _grey_axis(curve),
        params,
        x,
        y,
        weights=w,
        constraints=constraints,
        solver=solver,
        max_iterations=max_iterations,
        tolerance=tolerance,
    )


# --------------------------------------------------------------------------------------
# Roughness remaps: one lobe's parameter so that it matches another lobe


def _gauss_legendre(num_nodes: int, dtype: Any) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on ``(0, 1)`` (float64 NumPy, then cast)."""
    nodes, weights = np.polynomial.legendre.leggauss(num_nodes)
    return ((nodes + 1.0) / 2.0).astype(dtype), (weights / 2.0).astype(dtype)


def _half_angle_quadrature(alpha: Array, num_nodes: int) -> tuple[Array, Array]:
    r"""Nodes ``cos(theta_h)`` and weights of ``∫ . cos sin dtheta dphi`` for a lobe.

    The projected solid angle of the half vector, ``∫_0^{π/2} ∫_0^{2π} g(θ)
    cos θ sin θ dφ dθ``, after the substitution ``tan θ = α s / (1 - s)``
    (``s`` in ``(0, 1)``): the nodes follow the lobe's width ``α`` (half of them
    inside ``tan θ < α``) and reach its tail, so a fixed number of Gauss-Legendre
    nodes in ``s`` integrates lobes of any roughness.
    ``dθ = α / ((1 - s)^2 (1 + tan^2 θ)) ds``.
    """
    nodes, w = _gauss_legendre(num_nodes, alpha.dtype)
    a = alpha[..., None]
    s = jnp.asarray(nodes)[(None,) * alpha.ndim]  # rank of a: no rank promotion
    t = a * s / (1.0 - s)
    cos2 = 1.0 / (1.0 + t * t)
    cos = jnp.sqrt(cos2)
    sin = t * cos
    dtheta = a / ((1.0 - s) ** 2) * cos2
    return cos, 2.0 * math.pi * jnp.asarray(w)[
        (None,) * alpha.ndim
    ] * cos * sin * dtheta


def _relative_weights(w: Array, target: Array) -> Array:
    """``sqrt(w / sum(w target^2))``: residuals whose squared sum is a relative error.

    Dividing by the target's squared norm changes no argmin, but makes the loss
    (and so the gradient-norm tolerance) independent of the lobe's scale, which
    grows as ``alpha^-2``: without it a float32 fit of a narrow lobe stops early.
    """
    norm = jnp.sum(w * target * target, axis=-1, keepdims=True)
    return jnp.sqrt(w / norm)


def _blinn_phong_residuals(
    params: Params, cos: Array, target: Array, sqrt_w: Array
) -> Array:
    d = brdf.ndf_blinn_phong_exponent(cos, params["exponent"])
    return sqrt_w * (d - target)


def _beckmann_residuals(
    params: Params, cos: Array, target: Array, sqrt_w: Array
) -> Array:
    return sqrt_w * (brdf.ndf_beckmann(cos, params["alpha"]) - target)


def _check_alpha(alpha: ArrayLike, upper: float) -> Array:
    a = jnp.asarray(alpha)
    if not jnp.issubdtype(a.dtype, jnp.floating):
        a = a.astype(jnp.result_type(float))
    if is_concrete(a) and not np.all((np.asarray(a) > 0) & (np.asarray(a) <= upper)):
        raise ValueError(f"alpha must be in (0, {upper}], got {np.asarray(a)!r}")
    return a


def fit_blinn_phong_to_beckmann(
    alpha: Float[ArrayLike, "*batch"],
    *,
    num_nodes: int = 256,
    max_iterations: int = 100,
) -> FitResult:
    r"""The Blinn-Phong exponent whose NDF best matches Beckmann's, per ``alpha``.

    .. math:: n^*(\alpha) = \arg\min_n \int_{H^2} \big(D_{BP}(h; n) -
       D_B(h; \alpha)\big)^2 (n\cdot h)\, d\omega_h

    The error is measured in the projected solid angle of the half vector, the
    measure in which both NDFs are normalised (:math:`\int D (n\cdot h) d\omega =
    1`), by Gauss-Legendre quadrature adapted to the lobe's width. Walter et al.
    propose :math:`n = 2 \alpha^{-2} - 2`, which equates the two peaks
    :math:`D(0)`; the least-squares fit agrees with it within 1 % for
    ``alpha <= 0.15`` (0.6 % at 0.15) and departs above (about 1 % at 0.2, 3 % at
    0.3, 10 % at 0.5), where the small-angle expansion behind the relation fails.

    Args:
        alpha: Beckmann roughness in ``(0, 1]``.
        num_nodes: Quadrature nodes in the half-vector angle (static).
        max_iterations: Iteration cap per ``alpha``.

    Returns:
        A :class:`FitResult` batched over ``alpha``, ``params = {"exponent": n}``;
        ``loss`` is half the squared L2 error above relative to ``∫ D_B^2``.

    Raises:
        ValueError: If ``alpha`` is outside ``(0, 1]``.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces". EGSR 2007, section 5.2 (the Phong-Beckmann relation).
        https://doi.org/10.2312/EGWR/EGSR07/195-206

    Examples:
        >>> result = fit_blinn_phong_to_beckmann(jnp.array([0.05, 0.1]))
        >>> [round(float(n), 1) for n in result.params["exponent"]]
        [798.5, 198.5]
    """
    a = _check_alpha(alpha, 1.0)
    # Start from the peak-matching relation's leading term at half scale (the fit
    # must find the rest: the test starts it far from the answer on purpose).
    init = {"exponent": 1.0 / (a * a)}
    return _fit_ndf(
        _blinn_phong_residuals,
        brdf.ndf_beckmann,
        a,
        init,
        num_nodes=num_nodes,
        max_iterations=max_iterations,
    )


def _fit_ndf(
    residuals: Callable[..., Array],
    target_ndf: Callable[..., Array],
    alpha: Array,
    init: Params,
    *,
    num_nodes: int,
    max_iterations: int,
) -> FitResult:
    """Per ``alpha``, the parameters of ``residuals``' NDF closest to ``target_ndf``.

    The L2 error in the projected solid angle of the half vector (the quadrature of
    :func:`_half_angle_quadrature`), relative to the target's norm, every parameter
    positive.
    """
    cos, w = _half_angle_quadrature(alpha, num_nodes)
    target = target_ndf(cos, alpha[..., None])
    scale = _relative_weights(w, target)

    def one(p: Params, c: Array, t: Array, sw: Array) -> FitResult:
        return least_squares(
            residuals,
            p,
            c,
            t,
            sw,
            constraints="positive",
            max_iterations=max_iterations,
        )

    return _vmap_over_batch(one, alpha.shape, init, cos, target, scale)


def fit_beckmann_to_ggx(
    alpha: Float[ArrayLike, "*batch"],
    *,
    num_nodes: int = 256,
    max_iterations: int = 100,
) -> FitResult:
    r"""The Beckmann roughness whose NDF best matches GGX's, per GGX ``alpha``.

    .. math:: \alpha_B^*(\alpha) = \arg\min_{\alpha_B} \int_{H^2} \big(D_B(h;
       \alpha_B) - D_{GGX}(h; \alpha)\big)^2 (n\cdot h)\, d\omega_h

    Same measure and quadrature as :func:`fit_blinn_phong_to_beckmann`. GGX has a
    much longer tail than Beckmann, so no ``alpha_B`` matches it everywhere: the
    fit trades the peak against the tail (the peaks ``1 / (π α^2)`` agree when
    ``alpha_B = alpha``).

    Args:
        alpha: GGX roughness in ``(0, 1]``.
        num_nodes: Quadrature nodes (static).
        max_iterations: Iteration cap per ``alpha``.

    Returns:
        A :class:`FitResult` batched over ``alpha``, ``params = {"alpha": alpha_B}``.

    Raises:
        ValueError: If ``alpha`` is outside ``(0, 1]``.

    References:
        Walter, Marschner, Li, Torrance. "Microfacet Models for Refraction through
        Rough Surfaces". EGSR 2007 (both distributions).

    Examples:
        >>> result = fit_beckmann_to_ggx(jnp.array([0.1]))
        >>> round(float(result.params["alpha"][0]), 3)
        0.111
    """
    a = _check_alpha(alpha, 1.0)
    return _fit_ndf(
        _beckmann_residuals,
        brdf.ndf_ggx,
        a,
        {"alpha": 0.5 * a},
        num_nodes=num_nodes,
        max_iterations=max_iterations,
    )


def _g2(visibility: Array, n_dot_v: Array, n_dot_l: Array) -> Array:
    """Masking-shadowing ``G2 = 4 (n.v) (n.l) V`` from a visibility term."""
    return 4.0 * n_dot_v * n_dot_l * visibility


def _separable_residuals(
    params: Params, n_dot_v: Array, n_dot_l: Array, target: Array, sqrt_w: Array
) -> Array:
    v = brdf.visibility_smith_ggx_separable(n_dot_v, n_dot_l, params["alpha"])
    return sqrt_w * (_g2(v, n_dot_v, n_dot_l) - target)


def fit_separable_to_correlated(
    alpha: Float[ArrayLike, "*batch"],
    *,
    num_nodes: int = 32,
    max_iterations: int = 100,
) -> FitResult:
    r"""The roughness of separable Smith GGX that best matches height-correlated.

    .. math:: \alpha_s^*(\alpha) = \arg\min_{\alpha_s} \int_0^1\!\!\int_0^1
       \big(G_2^{sep}(\mu_v, \mu_l; \alpha_s) - G_2^{corr}(\mu_v, \mu_l;
       \alpha)\big)^2 d\mu_v\, d\mu_l

    ``G2 = 4 (n.v) (n.l) V`` is compared (it is bounded in ``[0, 1]``, where the
    visibility ``V`` is not), uniformly over the two cosines, by a tensor
    Gauss-Legendre rule. The separable form shadows more (it ignores the
    correlation of masking and shadowing by height), so the fit lowers the
    roughness: ``alpha_s < alpha``.

    Args:
        alpha: Height-correlated GGX roughness in ``(0, 1]``.
        num_nodes: Nodes per cosine (static).
        max_iterations: Iteration cap per ``alpha``.

    Returns:
        A :class:`FitResult` batched over ``alpha``, ``params = {"alpha": alpha_s}``.

    Raises:
        ValueError: If ``alpha`` is outside ``(0, 1]``.

    References:
        Heitz. "Understanding the Masking-Shadowing Function in Microfacet-Based
        BRDFs". JCGT 3(2), 2014, sections 5-6. https://jcgt.org/published/0003/02/03/

    Examples:
        >>> result = fit_separable_to_correlated(jnp.array([0.5]))
        >>> round(float(result.params["alpha"][0]), 3)
        0.47
    """
    a = _check_alpha(alpha, 1.0)
    s, w = _gauss_legendre(num_nodes, a.dtype)
    mu_v = jnp.asarray(np.repeat(s, num_nodes))
    mu_l = jnp.asarray(np.tile(s, num_nodes))
    weights = jnp.asarray(np.outer(w, w).ravel())
    lead = (None,) * a.ndim  # the nodes' axis goes last, at the rank of a[..., None]
    target = _g2(
        brdf.visibility_smith_ggx_correlated(mu_v[lead], mu_l[lead], a[..., None]),
        mu_v[lead],
        mu_l[lead],
    )
    init = {"alpha": 0.5 * a}
    shape = (*a.shape, mu_v.shape[0])

    def one(p: Params, t: Array) -> FitResult:
        return least_squares(
            _separable_residuals,
            p,
            mu_v,
            mu_l,
            t,
            jnp.sqrt(weights),
            constraints="unit_interval",
            max_iterations=max_iterations,
        )

    return _vmap_over_batch(one, a.shape, init, jnp.broadcast_to(target, shape))


def _vmap_over_batch(
    one: Callable[..., FitResult], batch: tuple[int, ...], init: Params, *data: Array
) -> FitResult:
    """Runs the per-cell fit ``one`` over every cell of ``batch`` (flattened)."""
    size = math.prod(batch)
    flat = [jnp.reshape(d, (size, *d.shape[len(batch) :])) for d in data]
    init_flat = jax.tree_util.tree_map(lambda x: jnp.reshape(x, (size,)), init)
    result = jax.vmap(one)(init_flat, *flat)
    return jax.tree_util.tree_map(
        lambda x: jnp.reshape(x, (*batch, *x.shape[1:])), result
    )
