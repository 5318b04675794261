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
optimistix's loop calls) serves every iteration and every fit of the same problem structure, in this
process and, through JAX's persistent cache, in the next; the progress and the counts come from the
state between steps.

Two savings the compiled loop cannot make, both decided between steps:

* **No Jacobian for a rejected step** (``residuals=``). A step evaluates the residuals at the
  trial point and linearises there; whether the trial is accepted depends on the residuals only
  (the trust region's ratio of actual to predicted reduction, the prediction from the last accepted
  point's Jacobian), and a rejected step keeps the old Jacobian. After a rejection the next trial is
  often rejected too (the trust region shrinking near a minimum), so there the trial point's
  residuals are computed first by a residuals-only program (one simulation instead of one with P
  tangents), and the step runs on them with the Jacobian switched off; if that trial is accepted after
  all, the step is run again with it. The same compiled step serves both (the switch is a traced
  flag, the residuals an argument: no second simulation compiled into it). The decisions are those of
  the residuals program, whose float32 rounding can differ from the linearising step's own: on a rugged
  loss a borderline trial can go the other way (the path, not the method, changes).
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

from jaxlips.lips.parameters import LipParameters

__all__ = [
    "LevenbergMarquardt", "least_squares", "termination_norm", "solve_message", "final_residuals_and_jacobian",
    "F_TOLERANCE_FACTOR", "CHECKED_OPTIMISTIX",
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


def least_squares(fn: Callable, solver: optx.AbstractLeastSquaresSolver, y0, args=None, *, max_steps: int,
                  on_step: Callable[[dict], None] | None = None, residuals: Callable | None = None,
                  give_up: Callable[[dict], bool] | None = None) -> optx.Solution:
    """``optimistix.least_squares(fn, solver, y0, args, options={"jac": "fwd"}, max_steps=…,
    throw=False)``, stepped from Python (see the module doc): the same iterates and result.

    ``fn``: a function of module level (or any object whose identity stays the same across fits, so
    that its compiled step is reused). ``on_step(entry)`` after each step: ``iteration``, ``loss``
    (½Σr² at the last accepted point), ``step_size`` (the trust region's), ``accepted`` and ``y``
    (the last accepted point).

    ``residuals(y, args)``: the residuals alone (a compiled function); with it ``fn`` is called as
    ``fn(y, (args, with_jacobian, known))``, ``with_jacobian`` a traced bool: when False, ``fn`` must
    return ``known`` (the residuals at ``y``) and may give any derivative (a trial after a rejected
    step, see the module doc). ``give_up(entry)``: stop after this step when it returns True (the
    result stays ``successful``; ``stats["abandoned"]`` says so).

    Returns an :class:`optimistix.Solution` with ``stats``: ``num_steps``, ``max_steps``,
    ``num_jacobians`` (steps that linearised with the Jacobian on), ``num_trials`` (trials on the
    residuals alone) and ``abandoned``.
    """
    fn = _NoAux(fn)
    y0 = jax.tree.map(jnp.asarray, y0)
    if residuals is not None:
        r_struct = jax.eval_shape(residuals, y0, args)
        full = (args, jnp.asarray(True), jnp.zeros(r_struct.shape, r_struct.dtype))
    else:
        full = args
    state, done, result = _init(solver, fn, y0, full)
    y, steps, jacobians, trials, abandoned = y0, 0, 0, 0, False
    while steps < max_steps and not bool(done) and result == optx.RESULTS.successful:
        if residuals is not None and steps > 0 and int(state.num_steps_since_acceptance) > 0:
            known = residuals(state.y_eval, args)
            trial = _step(solver, fn, y, (args, jnp.asarray(False), known), state)
            trials += 1
            if int(trial[1].num_steps_since_acceptance) == 0:  # accepted after all: linearise there
                trial = _step(solver, fn, y, full, state)
                jacobians += 1
            y, state, done, result = trial
        else:
            y, state, done, result = _step(solver, fn, y, full, state)
            jacobians += 1
        steps += 1
        entry = {"iteration": steps - 1, "loss": 0.5 * float(jnp.sum(state.f_info.residual ** 2)),
                 "step_size": float(state.search_state.step_size),
                 "accepted": int(state.num_steps_since_acceptance) == 0, "y": y}
        if on_step is not None:
            on_step(entry)
        if give_up is not None and not bool(done) and give_up(entry):
            abandoned = True
            break
    if result == optx.RESULTS.successful and not bool(done) and not abandoned:
        result = optx.RESULTS.nonlinear_max_steps_reached
    return optx.Solution(value=y, result=result, aux=None,
                         stats={"num_steps": steps, "max_steps": max_steps, "num_jacobians": jacobians,
                                "num_trials": trials, "abandoned": abandoned},
                         state=state)


def final_residuals_and_jacobian(sol) -> tuple[np.ndarray, np.ndarray]:
    """The residuals (M,) and Jacobian (M, P) at the last accepted point (``sol.value``), from the
    solver's state: the Jacobian is a matrix product there (our JVP rule), so no simulation runs
    again for them."""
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
