"""Fitting: the problem (unknowns, residuals), its forward-mode Jacobian, the result object and the
command's bad input. The solver's own tests are in test_solver.py."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jax.flatten_util import ravel_pytree

import fitting
from fitting import FitError, Target, make_problem, residuals, unknowns
from fitting.covariance import covariance
from fitting.jacobian import jacobian
from jaxlips import LipParameters, mouth_mesh, scenario_scene, simulate
from jaxlips.cli import main


DT_MAX = None  # the mesh's default step (coarse: 2.03e-4 s)


@pytest.fixture(scope="module")
def mesh():
    return mouth_mesh("coarse")


def _made_up_problem(mesh, names):
    """A short smooth single-opening scene against a made-up target (the gradient does not care).
    the default time step of the coarse mesh (2.03e-4 s)."""
    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, evaporation_rate=100.0, dtype=jnp.float64,
                              dt_max=DT_MAX)
    t = np.arange(8) / 30
    values = np.stack([np.linspace(0, 0.1, 8), np.linspace(0, 0.9, 8), np.linspace(0, 0.25, 8)])
    target = Target(t=t, values=values, count=np.r_[0, np.ones(7)])
    return make_problem(scene, target, names=names)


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
    y = unknowns(problem4, {"glue_strength": 0.08, "evaporation_rate": 100.0, "onset": 0.0123,
                            "muscle_gain": float(problem4.scene.muscles.gain)})
    theta, unravel = ravel_pytree(y)
    jac = np.asarray(jacobian(problem4, y))
    assert jac.shape == (problem4.num_residuals, 4) and np.all(np.isfinite(jac))
    f = residuals
    for j, name in enumerate(problem4.names):
        errors = []
        for h in STEPS[name]:
            e = jnp.zeros(4).at[j].set(h)
            fd = (np.asarray(f(unravel(theta + e), problem4)) - np.asarray(f(unravel(theta - e), problem4))) / (2 * h)
            assert np.linalg.norm(fd) > 0, name
            errors.append(np.linalg.norm(jac[:, j] - fd) / np.linalg.norm(fd))
        # the error must not grow as the step shrinks, unless both are at round-off (below 1e-6)
        assert errors[1] <= 1e-4 and errors[1] <= max(errors[0] * 1.5, 1e-6), (name, errors)


def _start4(problem4, **values):
    """Values of the four unknowns of ``problem4`` (the onset off the time-step grid, as in the CD test)."""
    return {"glue_strength": 0.08, "evaporation_rate": 100.0, "onset": 0.0123,
            "muscle_gain": float(problem4.scene.muscles.gain), **values}


def test_batched_tangents_give_the_columns_of_single_jvps(problem4, mesh):
    """The Jacobian's tangents run batched (vmap): each column must be the plain JVP along that
    unknown, in ``problem.names`` order (the order of the pytree's flattening). (On the problem of the
    central-difference test: its compiled Jacobian is reused.)"""
    y = unknowns(problem4, _start4(problem4, onset=float(problem4.scene.muscles.onset)))  # the scene's values
    a = np.asarray(jacobian(problem4, y))
    assert a.shape == (problem4.num_residuals, 4)
    flat, unravel = ravel_pytree(y)
    column = jax.jit(lambda v: jax.jvp(lambda f: residuals(unravel(f), problem4), (flat,), (v,))[1])  # one compile
    for j in range(4):
        col = column(jnp.zeros_like(flat).at[j].set(1.0))
        np.testing.assert_allclose(a[:, j], np.asarray(col), rtol=1e-9, atol=1e-12 * np.abs(a).max())
    # one parameter: a plain JVP (no batch of one), the same column
    single = _made_up_problem(mesh, ("muscle_gain",))
    c = np.asarray(jacobian(single, unknowns(single, {"muscle_gain": float(problem4.scene.muscles.gain)})))
    assert c.shape == (problem4.num_residuals, 1)
    np.testing.assert_allclose(c[:, 0], a[:, 3], rtol=1e-9, atol=1e-12 * np.abs(a).max())


def test_fit_result_residuals_and_stderr_are_those_at_the_fitted_values(problem4):
    """The result's residuals and standard errors come from the solver's last accepted step (no
    extra simulation): they must equal the residuals and the covariance recomputed at the values
    (float64, two LM steps from a start off in the evaporation rate; the problem of the
    central-difference test, whose residuals and Jacobian are compiled already)."""
    from fitting import fit

    r = fit(problem4, _start4(problem4, evaporation_rate=60.0), max_steps=2, search=False, progress=False)
    y = unknowns(problem4, r.values)
    assert abs(r.values["evaporation_rate"] - 60.0) > 1e-6  # θ moved
    np.testing.assert_allclose(r.residuals, np.asarray(residuals(y, problem4)), rtol=1e-7, atol=1e-10)
    jac = np.asarray(jacobian(problem4, y))
    se = np.sqrt(np.diag(covariance(jac, r.residuals, method=r.stderr_method, blocks=3)))
    positive = {"glue_strength", "evaporation_rate", "muscle_gain"}  # log-fitted: relative errors
    np.testing.assert_allclose([r.stderr[n] / (r.values[n] if n in positive else 1.0) for n in problem4.names], se,
                               rtol=1e-6)
    # the start (no search), then each step with its Jacobian or (after a rejection) a trial without
    assert r.n_jacobian_evals + (r.n_residual_evals - 1) >= r.iterations and r.n_jacobian_evals >= 1


def test_a_measurement_biased_like_a_parameter_gives_that_parameter_s_shift(problem):
    """The measurement's systematic term (fitting.systematic): a "render" whose measured curves are
    those of the mouth with a 0.2 % faster evaporation must give a refit shift of log 1.002 in the
    evaporation rate (within 5 %; first order: at 1 % the curves already respond 11 % less than
    linearly) and ~0 in the gain; the error bars then add the mean squared shift to the residuals'
    variance, in log space."""
    from fitting.orchestrate import fit
    from fitting.problem import simulated_curves
    from fitting.systematic import systematic_shifts, with_systematic

    values = {"evaporation_rate": 100.0, "muscle_gain": float(problem.scene.muscles.gain)}
    biased = {**values, "evaporation_rate": 1.002 * values["evaporation_rate"]}
    times, curves = simulated_curves(problem, unknowns(problem, biased))
    t = np.asarray(problem.t)
    measured = np.stack([np.interp(t, np.asarray(times), np.asarray(c)) for c in curves])
    calls = []

    def measure(v, phase, origin):
        calls.append((dict(v), phase, origin))
        return Target(t=t, values=measured, count=np.r_[0, np.ones(len(t) - 1)])

    shifts = systematic_shifts(problem, values, measure, phases=(0.0, 0.5))
    assert [c[1] for c in calls] == [0.0, 0.5] and calls[0][0] == values  # the fitted values, each phase
    assert all(c[2] == float(problem.scene.time_origin) for c in calls)  # from the problem's origin
    assert shifts.shape == (2, 2) and np.all(shifts[0] == shifts[1])
    assert shifts[0, 0] == pytest.approx(np.log(1.002), rel=0.05) and abs(shifts[0, 1]) < 0.05 * np.log(1.002)

    r = fit(problem, values, max_steps=1, search=False, progress=False)
    rs = with_systematic(r, problem, shifts)
    assert rs.stderr_method == r.stderr_method + "+render" and rs.extra["systematic_renders"] == 2
    for i, n in enumerate(problem.names):  # both log-fitted: relative errors
        expected = np.hypot(r.stderr[n] / r.values[n], np.sqrt(np.mean(shifts[:, i] ** 2)))
        assert rs.stderr[n] / rs.values[n] == pytest.approx(expected, rel=1e-9)
    assert "renders of the fitted mouth" in rs.to_dict()["stderr_method"]
    # a render the analysis finds no opening in (the lips method found none in the paper-mesh double's
    # renders at 480 px): the fit is kept,
    # its error bars without the term, and params.json says why
    from fitting.systematic import add_systematic

    def unmeasurable(v, phase, origin):
        return Target.from_curves(type("C", (), {"t": t, "area": 0 * t, "width": 0 * t, "height": 0 * t,
                                                 "count": np.zeros(len(t), int), "info": {}})())

    kept, why = add_systematic(r, problem, unmeasurable)
    assert kept.stderr == r.stderr and kept.stderr_method == r.stderr_method
    assert "could not be measured" in why and kept.extra["systematic_error"] == why
    assert add_systematic(r, problem, measure)[0].stderr == rs.stderr


def test_covariance_of_a_linear_model_is_the_textbook_one():
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(50, 2))
    res = rng.normal(scale=0.1, size=50)
    cov = covariance(jac, res, method="gauss-newton")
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
        make_problem(problem.scene, Target(t=np.arange(4) / 30, values=np.ones((3, 4)), count=np.ones(4)), names=("glue",))
    with pytest.raises(FitError, match="must be positive to be fitted in log space"):
        unknowns(problem, {"evaporation_rate": 0.0, "muscle_gain": 80.0})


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


def test_target_window_keeps_clip_times_and_refuses_empty_windows():
    """A window keeps the clip's clock (issue #14: a window late in a clip was simulated from t = 0
    with the moisture of t = 0 and the mouth at rest at the window's start)."""
    t = np.arange(20) / 25.0
    values = np.zeros((3, 20))
    values[:, 10:] = 0.1
    target = Target(t=t, values=values, count=(values[0] > 0).astype(int), work_width=180.0)
    w = target.window(0.2, 0.4)
    assert np.isclose(w.start, 0.2) and np.isclose(w.end, 0.6) and w.work_width == 180.0
    np.testing.assert_array_equal(w.t, t[5:16])
    np.testing.assert_array_equal(w.values, values[:, 5:16])
    with pytest.raises(FitError, match="no mouth opening in the window"):
        target.window(0.0, 0.3)
    with pytest.raises(FitError, match="fewer than 3 frames"):
        target.window(0.0, 0.05)


def test_a_fit_without_start_values_starts_from_sensible_defaults(mesh):
    """The presets have no evaporation (φ = 0), which log space cannot hold: a fit given no start
    (``jaxlips fit VIDEO`` with no --start) starts it at 100 /s instead of failing (issue #14)."""
    from fitting.problem import DEFAULT_START, start_values

    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, dtype=jnp.float64)
    assert float(scene.moisture.evaporation_rate) == 0.0
    t = np.arange(4) / 30
    target = Target(t=t, values=np.zeros((3, 4)), count=np.zeros(4))
    problem = make_problem(scene, target, names=("glue_strength", "evaporation_rate", "muscle_gain"))
    start = start_values(problem)
    assert start["evaporation_rate"] == DEFAULT_START["evaporation_rate"] == 100.0
    assert start["glue_strength"] == pytest.approx(0.08) and start["muscle_gain"] == pytest.approx(80.0)
    assert np.all(np.isfinite(np.asarray(ravel_pytree(unknowns(problem, start))[0])))


def test_fit_command_reports_the_nonsticky_comparison(tmp_path, capsys, mesh, monkeypatch):
    """The non-sticky comparison prints its progress, its convergence and the L2 ratio per metric
    with its meaning (issue #14, item 4: silent for minutes, convergence only in params.json). It
    stops at its own tolerance when the fit's is tighter (``NONSTICKY_TOLERANCE``: at the fit's 1e-3
    the built-in demo's comparison ran out of steps on a flat loss and was reported not converged)."""
    import fitting.orchestrate as orchestrate
    from analysis.curves import write_csv
    from fitting import soft_curves

    tolerances = []
    real_fit = orchestrate.fit

    def spy(problem, *args, **kwargs):
        tolerances.append((problem.names, kwargs.get("rtol"), kwargs.get("atol")))
        return real_fit(problem, *args, **kwargs)

    monkeypatch.setattr(orchestrate, "fit", spy)
    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, evaporation_rate=100.0, dtype=jnp.float32)
    pos, dam, t = simulate(scene, n_frames=12).with_rest()
    csv = write_csv(soft_curves(mesh, pos, dam, t), tmp_path / "curves.csv")
    rc = main(["fit", str(csv), "--fit", "muscle_gain", "--no-search", "--max-steps", "2", "--tolerance", "1e-3"])
    assert [tol for _, *tol in tolerances] == [[1e-3, 1e-3], [orchestrate.NONSTICKY_TOLERANCE] * 2], tolerances
    assert orchestrate.NONSTICKY_TOLERANCE == 1e-2
    err = capsys.readouterr().err
    assert rc in (0, 1)
    assert "comparison: the best non-sticky fit (muscle_gain)" in err
    assert "non-sticky fit: converged" in err or "non-sticky fit: NOT converged" in err
    assert "L2 ratio non-sticky / sticky (above 1: the sticky model follows the video better" in err
    assert err.count("iter ") >= 2  # progress lines of both fits


def test_the_glue_strength_keeps_one_name(problem):
    """The glue strength is fitted, set on the scene and read back under one name (no glue scale in
    between): the fitted scene's glue field is the strength times the scene's glue pattern."""
    target = Target(t=np.arange(4) / 30, values=np.ones((3, 4)), count=np.ones(4))
    glue = make_problem(problem.scene, target, names=("glue_strength",))
    assert glue.names == ("glue_strength",)
    y = unknowns(glue, {"glue_strength": 0.1})
    assert isinstance(y, LipParameters) and y.names() == ("glue_strength",)
    assert float(y.glue_strength) == pytest.approx(np.log(0.1), rel=1e-12)  # fitted in log space
    assert fitting.values_of(y) == pytest.approx({"glue_strength": 0.1}, rel=1e-12)
    scene = fitting.fitted_scene(glue, y)
    assert float(scene.glue_strength) == pytest.approx(0.1, rel=1e-12)
    np.testing.assert_allclose(np.asarray(scene.glue), 0.1 * np.asarray(scene.glue_pattern), rtol=1e-12)
    assert np.any(np.asarray(scene.glue_pattern) > 0)


def test_problem_names_are_in_parameter_order(problem):
    target = Target(t=np.arange(4) / 30, values=np.ones((3, 4)), count=np.ones(4))
    p = make_problem(problem.scene, target, names=("muscle_gain", "onset", "glue_strength"))
    assert p.names == ("glue_strength", "onset", "muscle_gain")


def test_no_package_name_is_also_a_submodule():
    """A lazy export named like a submodule would be bound over by the submodule once that is imported
    (``from fitting import jacobian`` then gives the module or the function depending on import order):
    the package, freshly imported, exports no such name."""
    import subprocess
    import sys

    code = (
        "import pkgutil, fitting\n"
        "names = set(dir(fitting)) - {'errors'}\n"
        "clash = {m.name for m in pkgutil.iter_modules(fitting.__path__)} & names\n"
        "assert not clash, clash\n"
        "import fitting.orchestrate\n"
        "assert callable(fitting.fit) and fitting.fit.__name__ == 'fit'\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_a_window_late_in_a_clip_is_simulated_on_the_clips_clock(mesh):
    """The problem of a window simulates from its origin at rest with the moisture of that time: its
    residuals equal those of the same window simulated from t = 0 when the muscles start after the
    origin (nothing moves before the onset), and an origin after the window's start is refused."""
    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, evaporation_rate=100.0, dtype=jnp.float64)
    t = np.arange(18) / 30
    values = np.stack([np.linspace(0, 0.1, 18), np.linspace(0, 0.9, 18), np.linspace(0, 0.25, 18)])
    target = Target(t=t, values=values, count=np.r_[0, np.ones(17)]).window(0.3, 0.3)
    names = ("evaporation_rate", "onset", "muscle_gain")
    start = {"evaporation_rate": 100.0, "onset": 0.2, "muscle_gain": 80.0}
    whole, late = make_problem(scene, target, names), make_problem(scene, target, names, origin=0.1)
    assert whole.n_frames == 17 and late.n_frames == 14 and float(late.scene.time_origin) == pytest.approx(0.1)
    r_whole = np.asarray(residuals(unknowns(whole, start), whole))
    r_late = np.asarray(residuals(unknowns(late, start), late))
    assert np.abs(r_whole).max() > 0.1  # the lips open in the window
    np.testing.assert_allclose(r_late, r_whole, atol=1e-6)
    with pytest.raises(FitError, match="must start at or before the first frame"):
        make_problem(scene, target, names, origin=0.35)


def test_a_late_first_opening_starts_the_fit_with_moisture_left():
    """The moisture runs on the clip's clock (M = M0 - phi t): a first opening at 2.1 s starts the
    evaporation rate where half of M0 is left there, 50 / 2.1 /s; an opening before 0.5 s keeps the
    default; no opening keeps it too."""
    from fitting.window import MOISTURE_LEFT, evaporation_start

    def target(t0, n_closed=5):
        t = t0 + np.arange(30) / 60.0
        count = np.r_[np.zeros(n_closed), np.ones(30 - n_closed)]
        width = np.r_[np.zeros(n_closed), np.full(30 - n_closed, 0.3)]
        return Target(t=t, values=np.stack([0.01 * count, width, 0.1 * count]), count=count)

    late = target(2.1 - 5 / 60.0)  # first open frame at 2.1 s
    assert evaporation_start(late, 100.0, 100.0) == pytest.approx(MOISTURE_LEFT * 100.0 / 2.1)
    assert evaporation_start(late, 100.0, 10.0) == 10.0  # a lower start is kept
    assert evaporation_start(late, 40.0, 100.0) == pytest.approx(MOISTURE_LEFT * 40.0 / 2.1)
    assert evaporation_start(target(0.2), 100.0, 100.0) == 100.0  # open at 0.28 s: 50 / 0.28 > 100
    closed = Target(t=np.arange(30) / 60.0 + 2.0, values=np.zeros((3, 30)) + 1e-3, count=np.zeros(30))
    assert evaporation_start(closed, 100.0, 100.0) == 100.0


def test_the_simulation_starts_before_the_onset_on_the_clips_clock():
    """The origin is ORIGIN_MARGIN before a fitted onset (LM may move it earlier), never after the
    window's first frame, and before 0 when the muscles pulled before the clip began (the mouth was
    opening already: that pull is simulated, not dropped); with the onset not fitted no margin."""
    from fitting.window import ORIGIN_MARGIN, simulation_origin

    t = np.arange(30) / 60.0 + 1.0  # a window from 1.0 s
    target = Target(t=t, values=np.ones((3, 30)), count=np.ones(30))
    assert simulation_origin(target, 0.9) == pytest.approx(0.9 - ORIGIN_MARGIN)
    assert simulation_origin(target, 1.3) == pytest.approx(1.0)  # not after the first frame
    assert simulation_origin(target, -0.3) == pytest.approx(-0.3 - ORIGIN_MARGIN)
    assert simulation_origin(target, 0.9, margin=0.0) == pytest.approx(0.9)


def test_the_coarse_stage_smooths_the_residuals_over_frames(problem):
    """``blur`` σ: the residuals are the plain ones smoothed over time by a row-normalised Gaussian
    (a constant stays constant), metric by metric."""
    import dataclasses

    from fitting.problem import blur_matrix

    b = np.asarray(blur_matrix(8, 1.5, jnp.float64))
    np.testing.assert_allclose(b.sum(1), 1.0, rtol=1e-12)
    assert np.all(np.diff(b[3]) [:2] > 0) and b[3].argmax() == 3  # a bump centred on its frame
    y = unknowns(problem, {"evaporation_rate": 80.0, "muscle_gain": 90.0})
    plain = np.asarray(residuals(y, problem)).reshape(3, -1)
    smooth = np.asarray(residuals(y, dataclasses.replace(problem, blur=1.5))).reshape(3, -1)
    np.testing.assert_allclose(smooth, plain @ b.T, rtol=1e-10, atol=1e-14)
    assert not np.allclose(smooth, plain)


def test_clips_of_other_work_widths_share_one_compiled_program(mesh):
    """The measurement model's work width is a value, not part of the program: two clips analysed at
    different widths give problems of one structure (one compilation for a corpus of such clips)."""
    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, dtype=jnp.float32)
    t = np.arange(8) / 30
    values = np.stack([np.linspace(0, 0.1, 8), np.linspace(0, 0.9, 8), np.linspace(0, 0.25, 8)])
    a, b = (make_problem(scene, Target(t=t, values=values, count=np.r_[0, np.ones(7)], work_width=w), ("muscle_gain",))
            for w in (180.0, 240.0))
    assert jax.tree.structure(a) == jax.tree.structure(b)
    assert float(a.work_width) == 180.0 and float(b.work_width) == 240.0


def test_a_start_value_of_a_parameter_that_is_not_fitted_holds_it(tmp_path, monkeypatch, capsys):
    """``--start evaporation_rate=37`` with ``--fit`` leaving it out: the fitted scene has 37 /s (it was
    silently the preset's value before), the non-sticky comparison holds the same nuisances, and a
    misspelt or non-positive held value is a one-line error, not ignored."""
    import fitting.orchestrate as orch
    from analysis.curves import Curves, write_csv

    t = np.arange(12) / 30.0
    lift = np.clip((t - 0.1) / 0.2, 0, 1)
    csv = tmp_path / "open.csv"
    write_csv(Curves(frame=np.arange(12), t=t, count=(lift > 0).astype(int), area=0.05 * lift, width=0.8 * lift,
                     height=0.2 * lift, total_area=0.05 * lift), csv)
    seen = []

    class Stop(Exception):
        pass

    def fake_fit(problem, start=None, **kw):
        seen.append(problem)
        raise Stop

    monkeypatch.setattr(orch, "fit", fake_fit)
    with pytest.raises(Stop):
        orch.fit_clip(csv, names=("glue_strength", "muscle_gain"), window=(0.0, None), progress=True,
                      start={"evaporation_rate": 37.0, "rise": 0.3, "glue_strength": 0.1})
    (problem,) = seen
    held = problem.scene.parameters(("evaporation_rate", "rise", "glue_strength")).values()
    assert held["evaporation_rate"] == pytest.approx(37.0) and held["rise"] == pytest.approx(0.3)
    assert "held at their --start values (not fitted): evaporation_rate=37, rise=0.3" in capsys.readouterr().err
    for bad, msg in (({"evaporaton_rate": 37.0}, "unknown parameter(s) evaporaton_rate"),
                     ({"evaporation_rate": 0.0}, "evaporation_rate must be positive")):
        with pytest.raises(FitError, match=msg.replace("(", r"\(").replace(")", r"\)")):
            orch.fit_clip(csv, names=("glue_strength",), window=(0.0, None), progress=False, start=bad)


def test_the_whole_clip_fit_refuses_to_hold_parameters_it_cannot(tmp_path):
    import fitting.orchestrate as orch
    from analysis.curves import Curves, write_csv

    t = np.arange(12) / 30.0
    lift = np.clip((t - 0.1) / 0.2, 0, 1)
    csv = tmp_path / "open.csv"
    write_csv(Curves(frame=np.arange(12), t=t, count=(lift > 0).astype(int), area=0.05 * lift, width=0.8 * lift,
                     height=0.2 * lift, total_area=0.05 * lift), csv)
    with pytest.raises(FitError, match="--whole-clip fits glue_strength, evaporation_rate, activation"):
        orch.fit_clip(csv, whole_clip=True, progress=False, start={"muscle_gain": 60.0})
