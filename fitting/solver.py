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
                  on_step: Callable[[dict], None] | None = None) -> optx.Solution:
    """``optimistix.least_squares(fn, solver, y0, args, options={"jac": "fwd"}, max_steps=…,
    throw=False)``, stepped from Python (see the module doc): the same iterates and result.

    ``fn``: a function of module level (or any object whose identity stays the same across fits, so
    that its compiled step is reused). ``on_step(entry)`` after each step: ``iteration``, ``loss``
    (½Σr² at the last accepted point), ``step_size`` (the trust region's), ``accepted`` and ``y``
    (the last accepted point). Returns an :class:`optimistix.Solution` with ``stats["num_steps"]``.
    """
    fn = _NoAux(fn)
    y0 = jax.tree.map(jnp.asarray, y0)
    state, done, result = _init(solver, fn, y0, args)
    y, steps = y0, 0
    while steps < max_steps and not bool(done) and result == optx.RESULTS.successful:
        y, state, done, result = _step(solver, fn, y, args, state)
        steps += 1
        if on_step is not None:
            on_step({"iteration": steps - 1, "loss": 0.5 * float(jnp.sum(state.f_info.residual ** 2)),
                     "step_size": float(state.search_state.step_size),
                     "accepted": int(state.num_steps_since_acceptance) == 0, "y": y})
    if result == optx.RESULTS.successful and not bool(done):
        result = optx.RESULTS.nonlinear_max_steps_reached
    return optx.Solution(value=y, result=result, aux=None, stats={"num_steps": steps, "max_steps": max_steps},
                         state=state)


def final_residuals_and_jacobian(sol) -> tuple[np.ndarray, np.ndarray]:
    """The residuals (M,) and Jacobian (M, P) at the last accepted point (``sol.value``), from the
    solver's state: the Jacobian is a matrix product there (our JVP rule), so no simulation runs
    again for them."""
    return np.asarray(sol.state.f_info.residual), np.asarray(sol.state.f_info.jac.as_matrix())


def solve_message(sol) -> str:
    """A one-line account of how the solve ended."""
    if sol.result == optx.RESULTS.successful:
        if int(sol.state.num_steps_since_acceptance) > 0:
            return "successful (the trust region shrank below the tolerance on the parameters)"
        return "successful"
    if sol.result == optx.RESULTS.nonlinear_max_steps_reached:
        return "maximum number of steps reached"
    return "failed: " + str(sol.result).strip().splitlines()[-1][:200]
