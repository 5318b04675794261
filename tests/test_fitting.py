"""Fitting: the objective, its forward-mode Jacobian, the result object and the command's bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

from fitting import FitError, Target, covariance, jacobian, make_problem, residuals, to_theta
from fitting.fit import LevenbergMarquardt, termination_norm
from jaxlips.cli import main
from jaxlips.mesh import mouth_mesh
from jaxlips.scenarios import scenario_scene
from jaxlips.scene import simulate


DT_MAX = None  # the mesh's default step (coarse: 1.9e-4 s, set by its tissue)


@pytest.fixture(scope="module")
def mesh():
    return mouth_mesh("coarse")


def _made_up_problem(mesh, names):
    """A short smooth single-opening scene against a made-up target (the gradient does not care).
    the default time step of the coarse mesh (1.9e-4 s)."""
    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, evaporation_rate=100.0, dtype=jnp.float64,
                              dt_max=DT_MAX)
    t = np.arange(8) / 30
    values = np.stack([np.linspace(0, 0.1, 8), np.linspace(0, 0.9, 8), np.linspace(0, 0.25, 8)])
    target = Target(t=t, values=values, count=np.r_[0, np.ones(7)])
    return make_problem(scene, mesh, target, names=names)


@pytest.fixture(scope="module")
def problem(mesh):
    return _made_up_problem(mesh, ("evaporation_rate", "muscle_gain"))


@pytest.fixture(scope="module")
def problem4(mesh):
    """All four default parameters fitted (the two physical ones, onset, gain)."""
    return _made_up_problem(mesh, ("glue_strength", "evaporation_rate", "onset", "muscle_gain"))


#: central-difference steps in θ per parameter (log glue, log φ, onset in s, log gain): the residuals
#: are steep where a column is on the edge of breaking, so the steps must be small for the glue
#: (measured: glue 3e-3 → 3e-6, evaporation 5e-4 → 3e-7, gain 5e-4 → 3e-6 from the larger to the
#: smaller). The onset moves every break in time, so the damage's running max and clip kinks are
#: densest along it: on the simulation alone central differences give 7e-4 at h = 1e-7 and 6e-7 at
#: 1e-8 (without saliva, 3e-8 already at 1e-6).
STEPS = {"glue_strength": (1e-6, 1e-7), "evaporation_rate": (1e-5, 1e-6), "onset": (1e-7, 1e-8), "muscle_gain": (1e-6, 1e-7)}


def test_full_residual_jacobian_matches_central_differences(problem4):
    """Every column of the (3T, 4) residual Jacobian (forward mode through the whole simulation, the
    soft metrics and the measurement model, float64) against central differences: the error must
    not grow from the larger to the smaller step and be <= 1e-4 relative at the smaller one."""
    # the activation ramp is piecewise linear in time: an onset off the time-step grid (and a step
    # smaller than its distance to the grid) keeps central differences away from its kinks
    theta = to_theta(problem4, {"glue_strength": 0.08, "evaporation_rate": 100.0, "onset": 0.0123,
                                "muscle_gain": float(problem4.scene.muscles.gain)})
    jac = np.asarray(jax.jit(jacobian)(problem4, theta))
    assert jac.shape == (problem4.num_residuals, 4) and np.all(np.isfinite(jac))
    f = jax.jit(residuals)
    for j, name in enumerate(problem4.names):
        errors = []
        for h in STEPS[name]:
            e = jnp.zeros(4).at[j].set(h)
            fd = (np.asarray(f(theta + e, problem4)) - np.asarray(f(theta - e, problem4))) / (2 * h)
            assert np.linalg.norm(fd) > 0, name
            errors.append(np.linalg.norm(jac[:, j] - fd) / np.linalg.norm(fd))
        # the error must not grow as the step shrinks, unless both are at round-off (below 1e-6)
        assert errors[1] <= 1e-4 and errors[1] <= max(errors[0] * 1.5, 1e-6), (name, errors)


def test_vmap_and_map_tangents_give_the_same_jacobian(problem, mesh):
    import dataclasses

    theta = to_theta(problem, {"evaporation_rate": 100.0, "muscle_gain": float(problem.scene.muscles.gain)})
    a = np.asarray(jax.jit(jacobian)(problem, theta))
    other = dataclasses.replace(problem, tangents="map" if problem.tangents == "vmap" else "vmap")
    b = np.asarray(jax.jit(jacobian)(other, theta))
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * np.abs(a).max())
    # one parameter: a plain JVP (no batch of one), the same column
    single = _made_up_problem(mesh, ("muscle_gain",))
    c = np.asarray(jax.jit(jacobian)(single, to_theta(single, {"muscle_gain": float(problem.scene.muscles.gain)})))
    assert c.shape == (problem.num_residuals, 1)
    np.testing.assert_allclose(c[:, 0], a[:, 1], rtol=1e-9, atol=1e-12 * np.abs(a).max())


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
    against zeros) passed there with the fit's residual norm. The fit must take its steps."""
    t = jnp.linspace(0.0, 1.0, 150)
    truth = jnp.array([np.log(0.08), np.log(100.0)])

    def fn(th, args):
        return 0.1 * ((jnp.exp(th[0] - truth[0]) - 1) * t + (jnp.exp(th[1] - truth[1]) - 1) * (t**2 - t))

    start = truth + jnp.log(0.9)
    assert float(jnp.sqrt(jnp.mean(fn(start, None) ** 2))) < 1e-2
    plain = optx.least_squares(fn, optx.LevenbergMarquardt(1e-3, 1e-3, norm=termination_norm(2)), start,
                               max_steps=30, throw=False)
    ours = optx.least_squares(fn, LevenbergMarquardt(1e-3, 1e-3, norm=termination_norm(2)), start,
                              max_steps=30, throw=False)
    assert int(plain.stats["num_steps"]) == 1 and np.allclose(plain.value, start)  # the trap
    assert ours.result == optx.RESULTS.successful and int(ours.stats["num_steps"]) > 1
    np.testing.assert_allclose(ours.value, truth, atol=2e-3)


def test_fit_result_residuals_and_stderr_are_those_at_the_fitted_values(problem):
    """The result's residuals and Gauss–Newton errors come from the solver's last accepted step (no
    extra simulation): they must equal the residuals and the covariance recomputed at the values
    (float64, two LM steps from a start off in the evaporation rate)."""
    from fitting import fit

    start = {"evaporation_rate": 60.0, "muscle_gain": float(problem.scene.muscles.gain)}
    r = fit(problem, start, max_steps=2, search=False, progress=False)
    theta = to_theta(problem, r.values)
    assert abs(r.values["evaporation_rate"] - 60.0) > 1e-6  # θ moved
    np.testing.assert_allclose(r.residuals, np.asarray(jax.jit(residuals)(theta, problem)), rtol=1e-7, atol=1e-10)
    jac = np.asarray(jax.jit(jacobian)(problem, theta))
    se = np.sqrt(np.diag(covariance(jac, r.residuals)))
    np.testing.assert_allclose([r.stderr[n] / r.values[n] for n in problem.names], se, rtol=1e-6)
    assert r.n_jacobian_evals == r.iterations and r.n_residual_evals == 1  # the start; no search


def test_covariance_of_a_linear_model_is_the_textbook_one():
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(50, 2))
    res = rng.normal(scale=0.1, size=50)
    cov = covariance(jac, res)
    expected = (res @ res) / 48 * np.linalg.inv(jac.T @ jac)
    np.testing.assert_allclose(cov, expected, rtol=1e-12)


def test_target_refuses_curves_without_any_opening():
    class C:
        t = np.arange(5) / 30.0
        count = np.zeros(5, int)
        area = width = height = np.zeros(5)

    with pytest.raises(FitError, match="no mouth opening was detected in any frame"):
        Target.from_curves(C(), source="x.mp4")


def test_make_problem_validates_names(problem, mesh):
    with pytest.raises(FitError, match=r"unknown parameter\(s\) \['glue'\]"):
        make_problem(problem.scene, mesh, Target(t=np.arange(4) / 30, values=np.ones((3, 4)), count=np.ones(4)), names=("glue",))
    with pytest.raises(FitError, match="must be positive to be fitted in log space"):
        to_theta(problem, {"evaporation_rate": 0.0, "muscle_gain": 80.0})


def test_fit_command_bad_input(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "missing.mp4")]) == 2
    assert "no such file" in capsys.readouterr().err
    bad_csv = tmp_path / "curves.csv"
    bad_csv.write_text("frame,t,count,area\n0,0,0,0\n")
    out = tmp_path / "out"
    assert main(["fit", str(bad_csv), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("jaxlips fit: error:") and "width" in err and "height" in err
    assert not out.exists()
    not_video = tmp_path / "junk.mp4"
    not_video.write_bytes(b"not a video at all")
    assert main(["fit", str(not_video), "--out", str(out)]) == 2
    assert "jaxlips fit: error:" in capsys.readouterr().err
    closed = tmp_path / "closed.csv"
    closed.write_text("frame,t,count,area,width,height,total_area\n" + "".join(f"{i},{i / 30},0,0,0,0,0\n" for i in range(6)))
    assert main(["fit", str(closed), "--out", str(out)]) == 2
    assert "no mouth opening was detected" in capsys.readouterr().err
    assert not out.exists()
    for bad in (["--tolerance", "0"], ["--tolerance", "nan"], ["--max-steps", "0"]):
        assert main(["fit", str(closed), "--out", str(out), *bad]) == 2
        assert f"{bad[0]} must be" in capsys.readouterr().err
    assert not out.exists()


def test_fit_refuses_non_finite_start_values(problem):
    from fitting import fit

    with pytest.raises(FitError, match="start value of muscle_gain must be finite"):
        fit(problem, {"evaporation_rate": 100.0, "muscle_gain": float("nan")}, progress=False, search=False)
    with pytest.raises(FitError, match="must be positive"):
        fit(problem, {"evaporation_rate": -1.0, "muscle_gain": 80.0}, progress=False, search=False)


def test_target_window_shifts_times_and_refuses_empty_windows():
    t = np.arange(20) / 25.0
    values = np.zeros((3, 20))
    values[:, 10:] = 0.1
    target = Target(t=t, values=values, count=(values[0] > 0).astype(int), work_width=180.0)
    w = target.window(0.2, 0.4)
    assert w.t[0] == 0 and np.isclose(w.t[-1], 0.4) and w.work_width == 180.0
    np.testing.assert_array_equal(w.values, values[:, 5:16])
    with pytest.raises(FitError, match="no mouth opening in the window"):
        target.window(0.0, 0.3)
    with pytest.raises(FitError, match="fewer than 3 frames"):
        target.window(0.0, 0.05)


def test_a_fit_without_start_values_starts_from_sensible_defaults(mesh):
    """The presets have no evaporation (φ = 0), which log space cannot hold: a fit given no start
    (``jaxlips fit VIDEO`` with no --start) starts it at 100 /s instead of failing (issue #14)."""
    from fitting.objective import DEFAULT_START, start_values

    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, dtype=jnp.float64)
    assert float(scene.moisture.evaporation_rate) == 0.0
    t = np.arange(4) / 30
    target = Target(t=t, values=np.zeros((3, 4)), count=np.zeros(4))
    problem = make_problem(scene, mesh, target, names=("glue_strength", "evaporation_rate", "muscle_gain"))
    start = start_values(problem)
    assert start["evaporation_rate"] == DEFAULT_START["evaporation_rate"] == 100.0
    assert start["glue_strength"] == pytest.approx(0.08) and start["muscle_gain"] == pytest.approx(80.0)
    assert np.all(np.isfinite(np.asarray(to_theta(problem, start))))


def test_fit_command_reports_the_nonsticky_comparison(tmp_path, capsys, mesh):
    """The non-sticky comparison prints its progress, its convergence and the L2 ratio per metric
    with its meaning (issue #14, item 4: silent for minutes, convergence only in params.json)."""
    from analysis.curves import write_csv
    from jaxlips.scenarios import soft_curves, with_rest

    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, evaporation_rate=100.0, dtype=jnp.float32)
    tr = simulate(scene, n_frames=12)
    pos, dam, t = with_rest(mesh, np.asarray(tr.u), np.asarray(tr.damage), np.asarray(scene.initial_damage),
                            np.asarray(tr.time))
    csv = write_csv(soft_curves(mesh, pos, dam, t), tmp_path / "curves.csv")
    rc = main(["fit", str(csv), "--fit", "muscle_gain", "--no-search", "--max-steps", "2", "--tolerance", "1e-2"])
    err = capsys.readouterr().err
    assert rc in (0, 1)
    assert "comparison: the best non-sticky fit (muscle_gain)" in err
    assert "non-sticky fit: converged" in err or "non-sticky fit: NOT converged" in err
    assert "L2 ratio non-sticky / sticky (above 1: the sticky model follows the video better" in err
    assert err.count("iter ") >= 2  # progress lines of both fits
