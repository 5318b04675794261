"""A whole fit, composed: start values, the start search, Levenberg–Marquardt, standard errors, result.

:func:`fit` runs the parts in turn: :func:`~fitting.problem.start_values` and
:func:`~fitting.problem.unknowns` (the start), :func:`~fitting.search.search_start` (a log grid of
the saliva parameters), :class:`~fitting.solver.LevenbergMarquardt` through ``optimistix.least_squares``
with the streaming Jacobian (:func:`~fitting.jacobian.residual_function`), then
:func:`~fitting.covariance.standard_errors`, packed into a :class:`~fitting.result.FitResult`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from jaxlips.lips.parameters import PARAMETER_INFO

from .covariance import standard_errors
from .errors import FitError
from .jacobian import residual_function
from .problem import FitProblem, residuals, simulated_curves, start_values, unknowns, values_of
from .result import FitResult
from .search import search_start
from .solver import LevenbergMarquardt, final_residuals_and_jacobian, solve_message, termination_norm

__all__ = ["fit"]


def _interp_curves(problem: FitProblem, y) -> np.ndarray:
    times, curves = simulated_curves(problem, y)
    return np.stack([np.interp(np.asarray(problem.t), np.asarray(times), np.asarray(c)) for c in curves])


def _print_progress(entry: dict) -> None:
    pars = ", ".join(f"{n}={v:.5g}" for n, v in entry.items() if n not in ("iteration", "loss", "step_size"))
    print(f"  iter {entry['iteration']:3d}  loss {entry['loss']:.6e}  step size {entry['step_size']:.3g}  {pars}",
          file=sys.stderr, flush=True)


def fit(
    problem: FitProblem,
    start: dict[str, float] | None = None,
    *,
    max_steps: int = 30,
    rtol: float = 1e-3,
    atol: float = 1e-3,
    progress: bool | Callable[[dict], None] = True,
    search: bool = True,
) -> FitResult:
    """Fit ``problem.names`` by Levenberg–Marquardt; ``start`` (natural values by name) defaults to
    the scene's values (:func:`~fitting.problem.start_values`).

    ``rtol``/``atol``: optimistix's termination test on θ (log values) and the loss. 1e-3 is ~0.1–0.4 %
    on a parameter, far below its standard error; tighter tolerances chase the float32 noise floor of
    the loss (measured on the synthetic demo: ±1 % of the final loss between neighbouring θ), which
    makes LM reject step after step: the fit then stops once the trial step is within the tolerance
    (:class:`LevenbergMarquardt`). On a real video 1e-2 is enough (its standard errors are tens of
    per cent).

    ``search``: first pick the best point of a log grid around the start (:func:`search_start`;
    the glue strength and evaporation rate, 0.45x to 2.2x, then 0.82x to 1.22x), then run LM from there.

    Progress: one line per iteration on stderr (loss, step size, parameters), or a callable given
    each iteration's dict. A fit that does not converge within ``max_steps`` is returned with
    ``converged=False`` and optimistix's message (``throw=False``); one that produces NaN raises
    :class:`FitError`.
    """
    start = {**start_values(problem), **(start or {})}  # missing start values: the scene's (or defaults)
    # optimistix builds its damping terms in the default float type
    y0 = unknowns(problem, start, jnp.float64 if jax.config.jax_enable_x64 else None)
    report_to = progress if callable(progress) else (_print_progress if progress else None)
    counts = {"res": 0, "jac": 0}
    history: list[dict] = []

    def on_res():
        counts["res"] += 1

    def on_jac():
        counts["jac"] += 1

    def report(step, loss, step_size, y):
        entry = {"iteration": int(step), "loss": float(loss), "step_size": float(step_size), **values_of(y)}
        history.append(entry)
        if report_to is not None:
            report_to(entry)

    def verbose(**kw):
        jax.debug.callback(report, kw["num_steps"][1], kw["loss_this_step"][1], kw["step_size"][1], kw["y"][1])

    fn = residual_function(on_residual=on_res, on_jacobian=on_jac)
    solver = LevenbergMarquardt(rtol=rtol, atol=atol, norm=termination_norm, verbose=verbose)
    t0 = time.perf_counter()
    start_res = np.asarray(jax.jit(residuals)(y0, problem))
    if not np.all(np.isfinite(start_res)):
        raise FitError("the simulation at the start values produced NaN/inf; choose other start values")
    y_lm, n_search = y0, 0
    if search:
        def search_progress(i, n, loss):
            if progress is True and i % 5 == 0 and i < n:
                print(f"  start search: {i}/{n} simulations", file=sys.stderr, flush=True)

        known = 0.5 * float(np.sum(start_res.astype(np.float64) ** 2))  # θ0 ran already: not again
        y_lm, search_loss, n_search = search_start(problem, y0, progress=search_progress, start_loss=known)
        if n_search:
            history.append({"iteration": -1, "loss": search_loss, "step_size": float("nan"), **values_of(y_lm)})
            if progress is True:
                pars = ", ".join(f"{n}={v:.5g}" for n, v in values_of(y_lm).items())
                print(f"  start search: best of {n_search} simulations  loss {search_loss:.6e}  {pars}",
                      file=sys.stderr, flush=True)
            elif callable(progress):
                progress(history[-1])
    sol = optx.least_squares(
        fn, solver, y_lm, args=problem, options=dict(jac="fwd"), max_steps=max_steps, throw=False
    )
    y = sol.value
    if not all(np.isfinite(float(v)) for v in jax.tree_util.tree_leaves(y)):
        raise FitError(f"the fit diverged (parameters became non-finite: {values_of(y)})")
    res, jac = final_residuals_and_jacobian(sol)
    wall = time.perf_counter() - t0
    if not (np.all(np.isfinite(res)) and np.all(np.isfinite(jac))):
        raise FitError("the fit diverged: the residuals or their Jacobian are NaN/inf at the end")
    values = values_of(y)
    stderr, corr = standard_errors(jac, res, problem.names, values, lambda n: PARAMETER_INFO[n].positive)
    converged = bool(sol.result == optx.RESULTS.successful)
    return FitResult(
        names=problem.names,
        values=values,
        start=start,
        stderr=stderr,
        correlation=corr,
        converged=converged,
        message=solve_message(sol),
        iterations=int(sol.stats.get("num_steps", len(history))),
        n_residual_evals=counts["res"] + 1 + n_search,  # + the start and the search evaluations
        n_jacobian_evals=counts["jac"],
        wall_time=wall,
        loss=0.5 * float(np.sum(res**2)),
        start_loss=0.5 * float(np.sum(start_res**2)),
        t=np.asarray(problem.t),
        target=np.asarray(problem.target),
        fitted=_interp_curves(problem, y),
        start_curves=_interp_curves(problem, y0),
        residuals=res,
        history=history,
    )
