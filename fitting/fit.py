"""Levenberg–Marquardt fit of the saliva parameters (optimistix), with forward-mode Jacobians."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._errors import FitError
from .objective import (
    PARAMETERS,
    FitProblem,
    start_values,
    from_theta,
    residual_function,
    residuals,
    simulated_curves,
    to_theta,
)
from .result import FitResult

__all__ = ["fit", "covariance", "search_start", "LevenbergMarquardt", "termination_norm", "SEARCH_LEVELS", "SEARCHED"]

#: Factors tried for each searched parameter before Levenberg–Marquardt: a coarse log grid around the
#: start (0.45x to 2.2x, steps of ~1.5x), then a finer one around the coarse grid's best point (steps of
#: ~1.22x; see :func:`search_start`). No product of the factors is within 9 % of 0.5 or 2, so from a
#: start 2x off the search does not land on the answer by construction: LM does the last ~10 %.
SEARCH_LEVELS = ((0.45, 0.67, 1.0, 1.5, 2.2), (0.82, 1.0, 1.22))
#: How much looser the termination test is on the residuals (RMS) than on θ (see :func:`termination_norm`).
F_TOLERANCE_FACTOR = 10.0
#: The parameters the start search varies (the physical ones; nuisances stay at their start).
SEARCHED = ("glue_strength", "evaporation_rate")


class LevenbergMarquardt(optx.LevenbergMarquardt):
    """optimistix's Levenberg–Marquardt with MINPACK's step test added (its ``xtol``): the fit has
    converged when, after a rejected step, the next trial step is itself within the tolerance on θ.

    optimistix tests convergence on accepted steps only. Near the optimum of a float32 simulation
    (or of a real video, whose loss is flat and noisy there) every step within the loss's noise floor
    is rejected, the trust region shrinks towards zero, and the solve runs to ``max_steps`` although θ
    can no longer move by more than the tolerance — which is what convergence on θ means.

    Also, no stop on the first step: optimistix's first step only evaluates the start (θ does not
    move, and the residuals are compared with zeros), so its test passes whenever the start's
    residuals are small against the tolerance — with :func:`termination_norm` an RMS below 1 % —
    and a fit from a good search point stopped there, 10 % off (paper mesh, before this guard).
    """

    def terminate(self, fn, y, args, options, state, tags):
        done, result = super().terminate(fn, y, args, options, state, tags)
        done = done & (state.num_accepted_steps > 1)
        trial_step = state.y_eval - y
        scale = self.atol + self.rtol * jnp.abs(y)
        stalled = (state.num_steps_since_acceptance > 0) & (self.norm(trial_step / scale) < 1)
        return done | stalled, result


def termination_norm(n_par: int) -> Callable:
    """The norm of the termination test, for θ (P values) and for the residuals.

    optimistix uses one norm for the change of θ and of the residuals; the residuals are steep in θ
    on the frames where a zipper stage starts (a 1e-4 change of log glue moves them by ~1e-2), so the
    max norm never lets a float32 fit stop. θ: max norm; residuals: RMS over frames, with a 10x
    looser tolerance (an average change below ~1 % of the metric scales).
    """

    def norm(x):
        if x.size == n_par:
            return optx.max_norm(x)
        return optx.rms_norm(x) / F_TOLERANCE_FACTOR

    return norm


def covariance(jac: np.ndarray, res: np.ndarray) -> np.ndarray:
    """Gauss–Newton covariance s² (JᵀJ)⁺ of the parameters, s² = Σr²/(M − P)."""
    m, p = jac.shape
    dof = max(m - p, 1)
    s2 = float(np.sum(res**2)) / dof
    return s2 * np.linalg.pinv(jac.T @ jac)


def search_start(problem: FitProblem, theta0, levels=SEARCH_LEVELS, searched=SEARCHED, *, progress=None,
                 start_loss=None):
    """The best point of nested log grids around θ0: at each level, each searched parameter times
    each factor of the level (all combinations; the others as they are), centred on the best point so
    far. Why: the loss of a sticky mouth is V-shaped around the optimum and not convex far from it —
    a wrong glue/evaporation pair opens the lips in other frames and the zipper's stages (columns
    breaking in bursts) give it plateaus and local minima; measured on the synthetic target (60 fps),
    the loss along the glue strength is monotone within ±30 % of the optimum, so LM is started from
    a point of the finer grid (steps of 22 %).

    The points run one after the other through the residual function the fit compiles anyway (no
    compilation of its own): a batch of simulations under ``vmap`` was slower than the same runs in
    turn on XLA CPU (coarse mouth, 8 points: 11.2 s against 7.4 s; on the paper mouth the batch of 25
    had not finished after 45 min, ~4x its serial time). ``progress(i, n, loss)`` is called after
    each point. ``start_loss``: the loss at θ0 if known (the fit has it), so that θ0 is not run again.
    Returns (θ, loss at θ, number of simulations).
    """
    idx = [i for i, n in enumerate(problem.names) if n in searched and PARAMETERS[n].log]
    if not idx or not levels:
        return theta0, None, 0
    res = jax.jit(residuals)
    best = np.asarray(theta0, dtype=np.float64)
    best_loss, n_sims = start_loss, 0
    grids_per_level = []
    for factors in levels:
        logs = np.log(np.asarray(factors, dtype=np.float64))
        grids_per_level.append(np.meshgrid(*([logs] * len(idx)), indexing="ij"))
    n_total = sum(g[0].size for g in grids_per_level) - len(levels) + (start_loss is None)  # known centres
    for grids in grids_per_level:
        pts = np.repeat(best[None], grids[0].size, axis=0)
        for g, i in zip(grids, idx):
            pts[:, i] += g.ravel()
        if best_loss is not None:  # the centre is known already
            pts = pts[np.any(np.abs(pts - best[None]) > 1e-12, axis=1)]
        losses = np.empty(len(pts))
        for k, pt in enumerate(pts):
            r = np.asarray(res(jnp.asarray(pt, theta0.dtype), problem), dtype=np.float64)
            losses[k] = 0.5 * np.sum(r**2) if np.all(np.isfinite(r)) else np.inf
            n_sims += 1
            if progress is not None:
                progress(n_sims, n_total, losses[k])
        k = int(np.argmin(losses))
        if best_loss is None or losses[k] < best_loss:
            best, best_loss = pts[k], float(losses[k])
    return jnp.asarray(best, theta0.dtype), best_loss, n_sims


def _interp_curves(problem: FitProblem, theta) -> np.ndarray:
    times, curves = simulated_curves(problem, theta)
    return np.stack([np.interp(np.asarray(problem.t), np.asarray(times), np.asarray(c)) for c in curves])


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
    """Fit ``problem.names`` by Levenberg–Marquardt; ``start`` defaults to the scene's values.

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
    theta0 = to_theta(problem, start)
    if jax.config.jax_enable_x64:  # optimistix builds its damping terms in the default float type
        theta0 = theta0.astype(jnp.float64)
    counts = {"res": 0, "jac": 0}
    history: list[dict] = []

    def on_res():
        counts["res"] += 1

    def on_jac():
        counts["jac"] += 1

    def report(step, loss, step_size, theta):
        vals = {n: float(np.exp(theta[i]) if PARAMETERS[n].log else theta[i]) for i, n in enumerate(problem.names)}
        entry = {"iteration": int(step), "loss": float(loss), "step_size": float(step_size), **vals}
        history.append(entry)
        if callable(progress):
            progress(entry)
        elif progress:
            pars = ", ".join(f"{n}={v:.5g}" for n, v in vals.items())
            print(f"  iter {int(step):3d}  loss {float(loss):.6e}  step size {float(step_size):.3g}  {pars}",
                  file=sys.stderr, flush=True)

    def verbose(**kw):
        jax.debug.callback(report, kw["num_steps"][1], kw["loss_this_step"][1], kw["step_size"][1], kw["y"][1])

    fn = residual_function(on_residual=on_res, on_jacobian=on_jac)
    n_par = len(problem.names)

    solver = LevenbergMarquardt(rtol=rtol, atol=atol, norm=termination_norm(n_par), verbose=verbose)
    t0 = time.perf_counter()
    start_res = np.asarray(jax.jit(residuals)(theta0, problem))
    if not np.all(np.isfinite(start_res)):
        raise FitError("the simulation at the start values produced NaN/inf; choose other start values")
    theta_lm, n_search = theta0, 0
    if search:
        def search_progress(i, n, loss):
            if progress is True and i % 5 == 0 and i < n:
                print(f"  start search: {i}/{n} simulations", file=sys.stderr, flush=True)

        known = 0.5 * float(np.sum(start_res.astype(np.float64) ** 2))  # θ0 ran already: not again
        theta_lm, search_loss, n_search = search_start(problem, theta0, progress=search_progress, start_loss=known)
        if n_search:
            vals = {n: float(v) for n, v in from_theta(problem, theta_lm).items()}
            history.append({"iteration": -1, "loss": search_loss, "step_size": float("nan"), **vals})
            if progress is True:
                pars = ", ".join(f"{n}={v:.5g}" for n, v in vals.items())
                print(f"  start search: best of {n_search} simulations  loss {search_loss:.6e}  {pars}",
                      file=sys.stderr, flush=True)
            elif callable(progress):
                progress(history[-1])
    sol = optx.least_squares(
        fn, solver, theta_lm, args=problem, options=dict(jac="fwd"), max_steps=max_steps, throw=False
    )
    theta = sol.value
    if not np.all(np.isfinite(np.asarray(theta))):
        raise FitError(f"the fit diverged (parameters became non-finite: {np.asarray(theta).tolist()})")
    # the residuals and Jacobian at the last accepted θ (= sol.value) are in the solver's state: the
    # Jacobian is a matrix product there (our JVP rule), so no simulation runs again for them
    res = np.asarray(sol.state.f_info.residual)
    jac = np.asarray(sol.state.f_info.jac.as_matrix())
    wall = time.perf_counter() - t0
    if not (np.all(np.isfinite(res)) and np.all(np.isfinite(jac))):
        raise FitError("the fit diverged: the residuals or their Jacobian are NaN/inf at the end")
    cov = covariance(jac, res)
    se_theta = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se_theta, se_theta)
    values = {n: float(v) for n, v in from_theta(problem, theta).items()}
    stderr = {
        n: float(values[n] * se_theta[i] if PARAMETERS[n].log else se_theta[i]) for i, n in enumerate(problem.names)
    }
    converged = bool(sol.result == optx.RESULTS.successful)
    return FitResult(
        names=problem.names,
        values=values,
        start=start,
        stderr=stderr,
        correlation=corr,
        converged=converged,
        message=_message(sol),
        iterations=int(sol.stats.get("num_steps", len(history))),
        n_residual_evals=counts["res"] + 1 + n_search,  # + the start and the search evaluations
        n_jacobian_evals=counts["jac"],
        wall_time=wall,
        loss=0.5 * float(np.sum(res**2)),
        start_loss=0.5 * float(np.sum(start_res**2)),
        t=np.asarray(problem.t),
        target=np.asarray(problem.target),
        fitted=_interp_curves(problem, theta),
        start_curves=_interp_curves(problem, theta0),
        residuals=res,
        history=history,
    )


def _message(sol) -> str:
    if sol.result == optx.RESULTS.successful:
        if int(sol.state.num_steps_since_acceptance) > 0:
            return "successful (the trust region shrank below the tolerance on the parameters)"
        return "successful"
    if sol.result == optx.RESULTS.nonlinear_max_steps_reached:
        return "maximum number of steps reached"
    return "failed: " + str(sol.result).strip().splitlines()[-1][:200]
