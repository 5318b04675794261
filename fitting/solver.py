"""Levenberg–Marquardt for the fit: optimistix's solver with two termination rules added, stepped
from Python.

This is the one module that reads optimistix's solver state (``y_eval``, ``num_accepted_steps``,
``num_steps_since_acceptance``, ``f_info`` and ``search_state.step_size`` of its Gauss–Newton state,
in :class:`LevenbergMarquardt`, :func:`least_squares`, :func:`final_residuals_and_jacobian` and
:func:`solve_message`); :data:`CHECKED_OPTIMISTIX` names the versions it was checked against, and
``tests/fitting/test_solver.py`` pins them. Everything else composes optimistix's public parts: the
solver's descent and trust region are its own, and the norm of the termination test is ours
(:func:`termination_norm`).

Why :func:`least_squares` steps the solver from Python instead of ``optimistix.least_squares``'s
compiled loop: the fit reports each iteration and counts simulations, which inside a compiled loop
takes host callbacks, and JAX writes no persistent compilation-cache entry for a program with a host
callback; the loop was also compiled again for every fit, its callbacks being new closures. Stepped
from Python, one compiled step (``solver.step`` and ``solver.terminate``, the same methods
optimistix's loop calls) serves every iteration and every fit of the same problem structure (with
``jacobian=``: of the same numbers of residuals and unknowns), in this process and, through JAX's persistent cache, in the next; the progress and the counts come from the
state between steps.

Three savings the compiled loop cannot make, all decided between steps:

* **A step that compiles no simulation** (``jacobian=``). optimistix's Gauss–Newton step evaluates
  and linearises the residuals at the point its previous step proposed (``state.y_eval``), known
  before the step runs. So that evaluation can be made outside the step, by the fit's own compiled
  programs: the residuals, and the residuals with their Jacobian (forward mode), and handed to the
  step as arguments of a function whose derivative is the given matrix (:func:`given_residuals`).
  The compiled step then holds only the solver's linear algebra on an (M, P) problem: it compiles in
  about a second, once per shape for every problem, instead of compiling the simulation and its
  tangents again inside the step (measured on the coarse mouth with 3 unknowns: the step with the
  Jacobian inside 16–24 s of compilation, the Jacobian's program alone 7–10 s).
* **No Jacobian for a rejected step**. Whether a trial is accepted depends on the residuals only
  (the trust region's ratio of actual to predicted reduction, the prediction from the last accepted
  point's Jacobian), and a rejected step keeps the old Jacobian. So every trial point's residuals
  are computed alone first (one simulation instead of one with P tangents) and the step runs on
  them with a zero Jacobian; only if that trial is accepted is the step run again with the
  Jacobian. An accepted trial then costs one simulation more, a rejected one P tangents less. On
  the README's TaL fit (five unknowns) 18 of 31 trials after an accepted step were rejected (the
  trust region grows after each acceptance); until this change those were linearised first, and
  only trials after a rejection went residuals first. The decisions are those of the residuals
  program, whose float32 rounding can differ from the Jacobian program's own: on a rugged loss a
  borderline trial can go the other way (the path, not the method, changes).
* **Giving up a hopeless run** (``give_up``): a caller's test after each step, e.g. a run whose
  loss, after a rejected step, is still many times that of an end already found
  (:func:`fitting.orchestrate.fit`).
"""

from __future__ import annotations


from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jax.flatten_util import ravel_pytree

from jaxlips.lips.parameters import LipParameters

__all__ = [
    "LevenbergMarquardt", "least_squares", "termination_norm", "solve_message", "final_residuals_and_jacobian",
    "given_residuals", "F_TOLERANCE_FACTOR", "CHECKED_OPTIMISTIX",
]

#: The optimistix versions whose solver state this module reads (``_GaussNewtonState``).
CHECKED_OPTIMISTIX = ("0.1.0",)
#: How much looser the termination test is on the residuals (RMS) than on the unknowns.
F_TOLERANCE_FACTOR = 10.0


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
        scaled_step = jax.tree.map(lambda e, v: (e - v) / (self.atol + self.rtol * jnp.abs(v)), state.y_eval, y)
        stalled = (state.num_steps_since_acceptance > 0) & (self.norm(scaled_step) < 1)
        return done | stalled, result


def termination_norm(x) -> jax.Array:
    """The norm of the termination test, for the unknowns and for the residuals.

    optimistix uses one norm for the change of the unknowns and of the residuals; the residuals are
    steep in the unknowns on the frames where a zipper stage starts (a 1e-4 change of log glue moves
    them by ~1e-2), so the max norm never lets a float32 fit stop. The unknowns (a
    :class:`LipParameters`): max norm; the residuals (an array): RMS over frames, with a 10x looser
    tolerance (an average change below ~1 % of the metric scales).
    """
    if isinstance(x, LipParameters):
        return optx.max_norm(x)
    return optx.rms_norm(x) / F_TOLERANCE_FACTOR


class _NoAux(eqx.Module):
    """``fn(y, args) -> (residuals, None)``: the form optimistix's solvers call (no auxiliary output)."""

    fn: Callable = eqx.field(static=True)

    def __call__(self, y, args):
        return self.fn(y, args), None


@jax.custom_jvp
def given_residuals(y, known):
    """``known = (r, J)`` → ``r``, with the derivative J (M, P) w.r.t. ``y`` (its leaves flattened in
    :func:`jax.flatten_util.ravel_pytree` order): residuals and their Jacobian computed elsewhere, in
    the form optimistix's solvers differentiate (:func:`least_squares` with ``jacobian=``)."""
    return known[0]


@given_residuals.defjvp
def _given_residuals_jvp(primals, tangents):
    y, (r, jac) = primals
    return r, jac @ ravel_pytree(tangents[0])[0].astype(jac.dtype)


_OPTIONS = {"jac": "fwd"}  # forward mode: the fit's residual function builds its Jacobian by JVPs
_TAGS = frozenset()


@eqx.filter_jit
def _init(solver, fn, y, args):
    f_struct, aux_struct = jax.eval_shape(fn, y, args)
    state = solver.init(fn, y, args, _OPTIONS, f_struct, aux_struct, _TAGS)
    done, result = solver.terminate(fn, y, args, _OPTIONS, state, _TAGS)
    return state, done, result


@eqx.filter_jit
def _step(solver, fn, y, args, state):
    # as optimistix's loop: the termination test sees the point the step started from
    new_y, state, _ = solver.step(fn, y, args, _OPTIONS, state, _TAGS)
    done, result = solver.terminate(fn, y, args, _OPTIONS, state, _TAGS)
    finite = jnp.all(jnp.asarray([jnp.all(jnp.isfinite(v)) for v in jax.tree_util.tree_leaves(y)]))
    return new_y, state, done, optx.RESULTS.where(finite, result, optx.RESULTS.nonfinite)


_GIVEN = _NoAux(given_residuals)


def least_squares(fn: Callable, solver: optx.AbstractLeastSquaresSolver, y0, args=None, *, max_steps: int,
                  on_step: Callable[[dict], None] | None = None, jacobian: Callable | None = None,
                  give_up: Callable[[dict], bool] | None = None, broyden: int = 0) -> optx.Solution:
    """``optimistix.least_squares(fn, solver, y0, args, options={"jac": "fwd"}, max_steps=…,
    throw=False)``, stepped from Python (see the module doc): the same iterates and result.

    ``fn(y, args)``: the residuals (M,). Without ``jacobian`` the compiled step evaluates and
    differentiates it (forward mode), so ``fn`` should be a function of module level (or any object
    whose identity stays the same across fits, so that its compiled step is reused).

    ``jacobian(y, args) -> (r, J)``: the residuals and their (M, P) Jacobian w.r.t. ``y`` flattened
    (a compiled function). With it the step compiles no evaluation of its own: each step is given
    ``jacobian``'s output at the point it evaluates, or after a rejected step ``fn``'s residuals there
    and a zero Jacobian (the trial's; if it is accepted after all, the step runs again with
    ``jacobian``'s). ``fn`` is then called outside the step and may be any compiled function.

    ``on_step(entry)`` after each step: ``iteration``, ``loss`` (½Σr² at the last accepted point),
    ``step_size`` (the trust region's), ``accepted`` and ``y`` (the last accepted point).
    ``give_up(entry)``: stop after this step when it returns True (the result stays ``successful``;
    ``stats["abandoned"]`` says so).

    ``broyden`` (with ``jacobian``): up to this many accepted steps in a row take Broyden's rank-one
    update of the last Jacobian, J + (Δr − J δ) δᵀ / δᵀδ from the step δ and the change of the
    residuals Δr the trial measured, instead of a new forward-mode Jacobian (one simulation with P
    tangents; the update costs nothing more than the trial's residuals); then a true Jacobian again.
    A run that would stop on an updated Jacobian starts again from its point with the true one
    (optimistix's state re-initialised there) and takes true Jacobians from then on (near its end,
    where an update would stop it again), and the solution's Jacobian is always a true one
    (:func:`final_residuals_and_jacobian`), so error bars never see an update. Off by default: on
    the rugged loss of a sticky mouth an update's steps are poorer, and a run of a fixed number of
    steps ends higher (measured on the whole clip, where a Jacobian costs 30 forward runs:
    ``benchmarks/bench_whole_clip.py --broyden``).

    Returns an :class:`optimistix.Solution` with ``stats``: ``num_steps``, ``max_steps``,
    ``num_jacobians`` (steps that linearised), ``num_trials`` (trials on the residuals alone),
    ``num_broyden`` (steps that took an update), ``num_restarts`` and ``abandoned``.
    """
    y0 = jax.tree.map(jnp.asarray, y0)
    if jacobian is not None:
        r_struct = jax.eval_shape(fn, y0, args)
        num = ravel_pytree(y0)[0].shape[0]
        no_jac = jnp.zeros((r_struct.shape[0], num), r_struct.dtype)
        step_fn = _GIVEN

        def evaluate(y_eval, with_jacobian):
            return jacobian(y_eval, args) if with_jacobian else (fn(y_eval, args), no_jac)

        state, done, result = _init(solver, step_fn, y0, (jnp.zeros(r_struct.shape, r_struct.dtype), no_jac))
    else:
        step_fn = _NoAux(fn)
        state, done, result = _init(solver, step_fn, y0, args)
    y, steps, jacobians, trials, abandoned = y0, 0, 0, 0, False
    updated, restarts, since_true, fresh = 0, 0, 0, True  # fresh: the next step linearises (a start)
    while steps < max_steps and not bool(done) and result == optx.RESULTS.successful:
        restart_loss = None
        if jacobian is None:
            y, state, done, result = _step(solver, step_fn, y, args, state)
            jacobians += 1
        else:
            trial = None
            if not fresh:  # every trial on its residuals first; linearised only where it is accepted
                before, y_before = state, y
                known = evaluate(state.y_eval, False)
                trial = _step(solver, step_fn, y, known, state)
                trials += 1
                if int(trial[1].num_steps_since_acceptance) == 0:  # accepted: run it again, linearised
                    trial = None
                    if since_true < broyden and not restarts:
                        update = _broyden_update(before.f_info.residual, _as_matrix(before.f_info.jac),
                                                 ravel_pytree(y_before)[0], ravel_pytree(before.y_eval)[0], known[0])
                        trial = _step(solver, step_fn, y_before, (known[0], update), before)
                        updated += 1
                        since_true += 1
            if trial is None:
                trial = _step(solver, step_fn, y, evaluate(state.y_eval, True), state)
                jacobians += 1
                since_true = 0
            fresh = False
            y, state, done, result = trial
            if bool(done) and since_true > 0 and result == optx.RESULTS.successful:
                # it would stop on an updated Jacobian: start again here with the true one
                restart_loss = 0.5 * float(jnp.sum(state.f_info.residual ** 2))
                state, done, result = _init(solver, step_fn, y, (jnp.zeros(r_struct.shape, r_struct.dtype), no_jac))
                restarts += 1
                since_true, fresh = 0, True
        steps += 1
        entry = {"iteration": steps - 1, "loss": 0.5 * float(jnp.sum(state.f_info.residual ** 2)),
                 "step_size": float(state.search_state.step_size),
                 "accepted": int(state.num_steps_since_acceptance) == 0, "y": y}
        if restart_loss is not None:  # a restart's state holds no residuals yet: report the point it restarts from
            entry["loss"] = restart_loss
        if on_step is not None:
            on_step(entry)
        if give_up is not None and not bool(done) and give_up(entry):
            abandoned = True
            break
    final = None
    if jacobian is not None and (since_true > 0 or fresh) and steps > 0:  # the end's true Jacobian, for the error bars
        final = tuple(np.asarray(a) for a in jacobian(y, args))
        jacobians += 1
    if result == optx.RESULTS.successful and not bool(done) and not abandoned:
        result = optx.RESULTS.nonlinear_max_steps_reached
    return optx.Solution(value=y, result=result, aux=None,
                         stats={"num_steps": steps, "max_steps": max_steps, "num_jacobians": jacobians,
                                "num_trials": trials, "num_broyden": updated, "num_restarts": restarts,
                                "abandoned": abandoned, "final_residuals_and_jacobian": final},
                         state=state)


@jax.jit
def _broyden_update(r0, j0, y0, y1, r1):
    """Broyden's rank-one update of the Jacobian j0 (M, P) at y0 (P,) to the step y1 − y0 that
    changed the residuals from r0 to r1 (M,)."""
    d = (y1 - y0).astype(j0.dtype)
    return j0 + jnp.outer(r1 - r0 - j0 @ d, d) / jnp.maximum(jnp.dot(d, d), jnp.finfo(j0.dtype).tiny)


def final_residuals_and_jacobian(sol) -> tuple[np.ndarray, np.ndarray]:
    """The residuals (M,) and Jacobian (M, P) at the last accepted point (``sol.value``), from the
    solver's state: the Jacobian is a matrix product there (our JVP rule), so no simulation runs
    again for them; after Broyden updates (``least_squares(broyden=…)``) the true one computed at
    the end."""
    final = (sol.stats or {}).get("final_residuals_and_jacobian")
    if final is not None:
        return final
    return np.asarray(sol.state.f_info.residual), np.asarray(_as_matrix(sol.state.f_info.jac))


@eqx.filter_jit
def _as_matrix(operator):
    return operator.as_matrix()


def solve_message(sol) -> str:
    """A one-line account of how the solve ended."""
    if sol.result == optx.RESULTS.successful:
        if int(sol.state.num_steps_since_acceptance) > 0:
            return "successful (the trust region shrank below the tolerance on the parameters)"
        return "successful"
    if sol.result == optx.RESULTS.nonlinear_max_steps_reached:
        return "maximum number of steps reached"
    return "failed: " + str(sol.result).strip().splitlines()[-1][:200]
