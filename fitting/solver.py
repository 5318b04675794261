"""Levenberg–Marquardt for the fit: optimistix's solver with two termination rules added.

This is the one module that reads optimistix's solver state (``y_eval``, ``num_accepted_steps``,
``num_steps_since_acceptance`` of its Gauss–Newton state; ``f_info`` and
``num_steps_since_acceptance`` of the final state in :func:`final_residuals_and_jacobian` and
:func:`solve_message`); :data:`CHECKED_OPTIMISTIX` names the versions it was checked against, and
``tests/fitting/test_solver.py`` pins them. Everything else composes optimistix's public parts: the
solver's descent and trust region are its own, and the norm of the termination test is ours
(:func:`termination_norm`).
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from jaxlips.lips.parameters import LipParameters

__all__ = [
    "LevenbergMarquardt", "termination_norm", "solve_message", "final_residuals_and_jacobian", "F_TOLERANCE_FACTOR",
    "CHECKED_OPTIMISTIX",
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
