"""The fit's Levenberg–Marquardt (fitting.solver): its two added termination rules, its norm, and the
optimistix versions whose solver state it reads."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from fitting.solver import CHECKED_OPTIMISTIX, F_TOLERANCE_FACTOR, LevenbergMarquardt, termination_norm
from jaxlips import LipParameters


def test_optimistix_is_a_checked_version():
    assert optx.__version__ in CHECKED_OPTIMISTIX, (
        f"optimistix {optx.__version__} is not one of the versions fitting/solver.py was checked against "
        f"{CHECKED_OPTIMISTIX}: re-check the state fields LevenbergMarquardt.terminate reads (y_eval, "
        "num_accepted_steps, num_steps_since_acceptance of the Gauss-Newton state; f_info, "
        "search_state.step_size and num_steps_since_acceptance in least_squares, final_residuals_and_jacobian "
        "and solve_message; the init/step/terminate loop of least_squares against optimistix's _iterate), "
        "then add the version to CHECKED_OPTIMISTIX"
    )


def test_termination_norm_is_the_max_norm_on_the_unknowns_and_rms_over_ten_on_the_residuals():
    y = LipParameters(glue_strength=jnp.asarray(-0.3), onset=jnp.asarray(0.2), muscle_gain=jnp.asarray(0.05))
    np.testing.assert_allclose(float(termination_norm(y)), 0.3, rtol=1e-12)
    r = jnp.asarray([3.0, -4.0, 0.0, 1.0])
    rms = np.sqrt(np.mean(np.asarray(r) ** 2))
    assert F_TOLERANCE_FACTOR == 10.0
    np.testing.assert_allclose(float(termination_norm(r)), rms / 10.0, rtol=1e-12)
    # the max norm and the RMS differ on this array: the two cases are told apart by type, not by size
    assert not np.isclose(float(termination_norm(r)), 4.0)
    y2 = LipParameters(glue_strength=jnp.asarray(3.0), evaporation_rate=jnp.asarray(-4.0),
                       onset=jnp.asarray(0.0), muscle_gain=jnp.asarray(1.0))
    np.testing.assert_allclose(float(termination_norm(y2)), 4.0, rtol=1e-12)


def test_levenberg_marquardt_stops_when_the_trust_region_is_below_the_tolerance():
    """A loss with a noise floor (as a float32 simulation's, or a real video's, near its optimum):
    every step within the noise is rejected. optimistix's LM only tests convergence on accepted
    steps and runs out of steps; ours stops once the trial step is within the tolerance on θ, at
    the same point."""
    c = jnp.array([1.0, -2.0, 0.5])

    def fn(th, args):
        noise = jax.lax.stop_gradient(jnp.sin(1e7 * th) * jnp.cos(3e7 * th[::-1]))
        return jnp.concatenate([th - c, 0.1 * noise])

    def solve(solver):
        return optx.least_squares(fn, solver, jnp.zeros(3), max_steps=15, throw=False)

    plain = solve(optx.LevenbergMarquardt(rtol=1e-4, atol=1e-4))
    ours = solve(LevenbergMarquardt(rtol=1e-4, atol=1e-4))
    assert plain.result == optx.RESULTS.nonlinear_max_steps_reached
    assert ours.result == optx.RESULTS.successful and int(ours.state.num_steps_since_acceptance) > 0
    assert float(jnp.max(jnp.abs(ours.value - c))) < 1e-4


def test_levenberg_marquardt_does_not_stop_at_a_good_start():
    """A start whose residuals are already small (RMS < 1 %, as after a good start search) but 10 %
    off in θ: optimistix's first step only evaluates the start, and its test (θ unchanged, residuals
    against zeros) passed there with the fit's residual norm. The fit must take its steps. The
    unknowns are a LipParameters, as in the fit."""
    t = jnp.linspace(0.0, 1.0, 150)
    truth = LipParameters(glue_strength=jnp.log(0.08), evaporation_rate=jnp.log(100.0))

    def fn(y, args):
        a = jnp.exp(y.glue_strength - truth.glue_strength) - 1
        b = jnp.exp(y.evaporation_rate - truth.evaporation_rate) - 1
        return 0.1 * (a * t + b * (t**2 - t))

    start = jax.tree.map(lambda v: v + jnp.log(0.9), truth)
    assert float(jnp.sqrt(jnp.mean(fn(start, None) ** 2))) < 1e-2
    plain = optx.least_squares(fn, optx.LevenbergMarquardt(1e-3, 1e-3, norm=termination_norm), start,
                               max_steps=30, throw=False)
    ours = optx.least_squares(fn, LevenbergMarquardt(1e-3, 1e-3, norm=termination_norm), start,
                              max_steps=30, throw=False)
    values = lambda y: np.array([float(y.glue_strength), float(y.evaporation_rate)])  # noqa: E731
    assert int(plain.stats["num_steps"]) == 1 and np.allclose(values(plain.value), values(start))  # the trap
    assert ours.result == optx.RESULTS.successful and int(ours.stats["num_steps"]) > 1
    np.testing.assert_allclose(values(ours.value), values(truth), atol=2e-3)


def _linearised(fn):
    """``jacobian=`` of ``least_squares`` for ``fn(y, args)``: its residuals and forward-mode Jacobian,
    compiled outside the solver's step."""
    return jax.jit(lambda y, args: (fn(y, args), jax.jacfwd(fn)(y, args)))


def test_the_python_stepped_solve_takes_optimistix_s_steps():
    """fitting.solver.least_squares steps the same solver from Python (no host callbacks, so its
    compiled step is cached): the same iterates, the same number of steps and result as
    optimistix.least_squares' compiled loop, on a curved problem and on the noise-floor one; one
    report per step, the loss that of the last accepted point (never rising). With the residuals and
    Jacobian computed outside the step (``jacobian=``), and every trial run on its residuals alone with
    a zero Jacobian first (linearised only where accepted): the same iterates again, with fewer
    Jacobians."""
    from fitting.solver import least_squares

    t = jnp.linspace(0.0, 1.0, 40)

    def curved(th, args):
        return jnp.exp(-th[0] * t) * th[1] - args * jnp.exp(-2.0 * t)

    c = jnp.array([1.0, -2.0, 0.5])

    def noisy(th, args):
        noise = jax.lax.stop_gradient(jnp.sin(1e7 * th) * jnp.cos(3e7 * th[::-1]))
        return jnp.concatenate([th - c, 0.1 * noise])

    for fn, y0, args in ((curved, jnp.array([0.5, 0.5]), 1.5), (noisy, jnp.zeros(3), None)):
        solver = LevenbergMarquardt(rtol=1e-4, atol=1e-4, norm=termination_norm)
        ref = optx.least_squares(fn, solver, y0, args, options=dict(jac="fwd"), max_steps=25, throw=False)
        steps = []
        ours = least_squares(fn, solver, y0, args, max_steps=25, on_step=steps.append)
        assert ours.result == ref.result
        assert int(ours.stats["num_steps"]) == int(ref.stats["num_steps"]) == len(steps)
        np.testing.assert_allclose(np.asarray(ours.value), np.asarray(ref.value), rtol=1e-12, atol=1e-12)
        losses = [s["loss"] for s in steps]
        assert all(b <= a + 1e-15 for a, b in zip(losses, losses[1:])), losses
        # the Jacobian given to the step, and a zero one on every trial (discarded when
        # the trial is rejected, recomputed when it is accepted; kept, it would stall the next step):
        # the same iterates, on the noise floor at a tolerance that rejects step after step
        tight = LevenbergMarquardt(rtol=1e-9, atol=1e-9, norm=termination_norm)
        ref = optx.least_squares(fn, tight, y0, args, options=dict(jac="fwd"), max_steps=40, throw=False)
        steps = []
        lazy = least_squares(jax.jit(fn), tight, y0, args, max_steps=40, jacobian=_linearised(fn),
                             on_step=steps.append)
        assert lazy.result == ref.result and int(lazy.stats["num_steps"]) == int(ref.stats["num_steps"])
        np.testing.assert_allclose(np.asarray(lazy.value), np.asarray(ref.value), rtol=1e-12, atol=1e-12)
        after = [b["accepted"] for b in steps[1:]]  # every step after the first is a trial
        trials, redone = len(after), sum(after)  # linearised (once more) only where accepted
        assert lazy.stats["num_trials"] == trials and lazy.stats["num_jacobians"] == 1 + redone
        assert trials - redone >= 3 or fn is curved, steps  # the noise floor rejects steps
    # out of steps: reported as such
    short = least_squares(curved, LevenbergMarquardt(rtol=1e-12, atol=1e-12), jnp.array([0.5, 0.5]), 1.5, max_steps=2)
    assert short.result == optx.RESULTS.nonlinear_max_steps_reached and int(short.stats["num_steps"]) == 2


def test_a_run_given_up_stops_after_the_step_that_asked():
    """``give_up`` is asked after each step; the run stops there, successful and marked abandoned."""
    from fitting.solver import least_squares

    t = jnp.linspace(0.0, 1.0, 40)
    curved = lambda th, a: jnp.exp(-th[0] * t) * th[1] - a * jnp.exp(-2.0 * t)  # noqa: E731
    seen = []
    sol = least_squares(curved, LevenbergMarquardt(rtol=1e-9, atol=1e-9), jnp.array([0.5, 0.5]), 1.5, max_steps=20,
                        on_step=seen.append, give_up=lambda e: e["iteration"] == 2)
    assert sol.stats["abandoned"] and int(sol.stats["num_steps"]) == 3 == len(seen)
    assert sol.result == optx.RESULTS.successful


def test_broyden_updates_reach_the_same_solution_with_fewer_jacobians_and_end_on_a_true_one():
    """``least_squares(broyden=3)``: accepted steps take Broyden's rank-one update of the Jacobian
    instead of a new one, up to three in a row; the solve ends where the plain one does (a curved
    problem with a known answer), with fewer Jacobians, and the Jacobian it reports at the end is the
    true one there, not an update (the error bars use it)."""
    from fitting.solver import final_residuals_and_jacobian, least_squares

    t = jnp.linspace(0.0, 2.0, 60)
    truth = jnp.array([1.3, 0.7, -0.4])

    def model(th):
        return th[1] * jnp.exp(-th[0] * t) + th[2] * t**2

    data = model(truth)

    def fn(th, args):
        return model(th) - data

    y0 = jnp.array([0.4, 2.0, 0.3])
    solver = LevenbergMarquardt(rtol=1e-8, atol=1e-8, norm=termination_norm)
    plain = least_squares(jax.jit(fn), solver, y0, None, max_steps=60, jacobian=_linearised(fn))
    steps = []
    updated = least_squares(jax.jit(fn), solver, y0, None, max_steps=60, jacobian=_linearised(fn), broyden=3,
                            on_step=steps.append)
    for sol in (plain, updated):
        assert sol.result == optx.RESULTS.successful, sol.result
        np.testing.assert_allclose(np.asarray(sol.value), np.asarray(truth), atol=1e-5)
    assert updated.stats["num_broyden"] > 0 and updated.stats["num_jacobians"] < plain.stats["num_jacobians"]
    res, jac = final_residuals_and_jacobian(updated)
    np.testing.assert_allclose(jac, np.asarray(jax.jacfwd(fn)(updated.value, None)), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(res, np.asarray(fn(updated.value, None)), atol=1e-12)
    losses = [s["loss"] for s in steps]
    assert all(b <= a + 1e-12 for a, b in zip(losses, losses[1:])), losses  # a restart reports its point
    # broyden=0 is the plain solve, step for step
    again = least_squares(jax.jit(fn), solver, y0, None, max_steps=60, jacobian=_linearised(fn), broyden=0)
    assert int(again.stats["num_steps"]) == int(plain.stats["num_steps"]) and again.stats["num_broyden"] == 0
    np.testing.assert_allclose(np.asarray(again.value), np.asarray(plain.value), rtol=0, atol=0)
