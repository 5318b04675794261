"""Fitting the glue profile: its residual rows and Jacobian, and the report in params.json."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from fitting import Target, make_problem, unknowns
from fitting.jacobian import jacobian
from fitting.problem import COUNT_WEIGHT, residuals
from jaxlips.lips.glue_profile import PROFILE_SMOOTHNESS
from jaxlips.lips.mesh import mouth_mesh
from jaxlips.lips.presets import scenario_scene

N = 4


@pytest.fixture(scope="module")
def problem():
    """A short smooth double-opening scene with a flat 4-coefficient profile against a made-up target
    whose count says two openings, then one (the gradient does not care how well it fits)."""
    mesh = mouth_mesh("coarse")
    scene, _ = scenario_scene("double", mesh, fps=30, hard=False, evaporation_rate=100.0, dtype=jnp.float64,
                              rise=0.25)  # one ramp (not the preset's two stages): the lips part within 8 frames
    scene = scene.with_glue_profile(N)
    t = np.arange(8) / 30
    values = np.stack([np.linspace(0, 0.1, 8), np.linspace(0, 0.9, 8), np.linspace(0, 0.25, 8)])
    target = Target(t=t, values=values, count=np.r_[0, 0, 0, 2, 2, 1, 1, 1])
    return make_problem(scene, target, names=("glue_strength", "evaporation_rate", "glue_profile"),
                        count_weight=COUNT_WEIGHT)


def test_rows_are_metrics_count_then_the_profile_prior(problem):
    """3T metric rows, T count rows (κ·(soft count − count)), then N − 2 roughness rows and the gauge."""
    T = problem.t.shape[0]
    assert problem.num_blocks == 4 and problem.num_penalty_rows == (N - 2) + 1
    c = jnp.asarray([0.3, -0.1, 0.2, 0.5])
    y = unknowns(problem, {"glue_strength": 0.08, "evaporation_rate": 100.0, "glue_profile": c})
    r = np.asarray(residuals(y, problem))
    assert r.shape == (problem.num_residuals,) == (4 * T + N - 1,)
    np.testing.assert_allclose(r[-1], float(jnp.mean(c)), rtol=1e-12)
    np.testing.assert_allclose(r[4 * T:-1], PROFILE_SMOOTHNESS * np.asarray(c[:-2] - 2 * c[1:-1] + c[2:]), rtol=1e-12)
    count_rows = r[3 * T:4 * T] / COUNT_WEIGHT + np.asarray(problem.count)  # the simulated soft count
    assert np.all(count_rows > -0.05) and np.all(count_rows < 2.05)


def test_jacobian_of_the_profile_and_count_rows_matches_central_differences(problem):
    """Every column of the Jacobian w.r.t. log glue, log φ and the 4 profile coefficients (forward
    mode through the simulation, the soft count and the priors, float64) against central differences:
    ≤ 1e-4 relative at the smaller step, not growing as it shrinks."""
    y = unknowns(problem, {"glue_strength": 0.08, "evaporation_rate": 100.0,
                           "glue_profile": jnp.asarray([0.1, 0.3, 0.2, -0.1])})
    theta, unravel = ravel_pytree(y)
    jac = np.asarray(jacobian(problem, y))
    assert jac.shape == (problem.num_residuals, 2 + N) and np.all(np.isfinite(jac))
    T = problem.t.shape[0]
    assert np.linalg.norm(jac[3 * T:4 * T]) > 0  # the count rows see the glue
    f = residuals
    for j in range(2 + N):
        errors = []
        for h in (1e-6, 1e-7):
            e = jnp.zeros(theta.shape[0]).at[j].set(h)
            fd = (np.asarray(f(unravel(theta + e), problem)) - np.asarray(f(unravel(theta - e), problem))) / (2 * h)
            assert np.linalg.norm(fd) > 0, j
            errors.append(np.linalg.norm(jac[:, j] - fd) / np.linalg.norm(fd))
        assert errors[1] <= 1e-4 and errors[1] <= max(errors[0] * 1.5, 1e-6), (j, errors)


def test_fit_command_writes_the_glue_profile(tmp_path, capsys):
    """``jaxlips fit curves.csv --glue-profile 4`` (one LM step: the report, not the convergence):
    params.json holds the profile on 41 points from -1 to 1 with finite standard errors, its
    coefficients and their covariance; the count rows are in the fit; --symmetric alone is refused."""
    import json

    from analysis.curves import Curves, write_csv
    from jaxlips.cli import main

    t = np.arange(16) / 30.0
    lift = np.clip((t - 0.15) / 0.2, 0, 1)
    count = np.where(lift > 0.6, 1, np.where(lift > 0, 2, 0))
    curves = Curves(frame=np.arange(len(t)), t=t, count=count, area=0.05 * lift, width=0.8 * lift, height=0.2 * lift,
                    total_area=0.05 * lift)
    csv = tmp_path / "double.csv"
    write_csv(curves, csv)
    out = tmp_path / "fit"
    rc = main(["fit", str(csv), "--glue-profile", "4", "--fit", "glue_strength,evaporation_rate", "--max-steps", "1",
               "--no-search", "--no-nonsticky", "--from", "0", "--out", str(out)])
    assert rc in (0, 1)
    doc = json.loads((out / "params.json").read_text())
    prof = doc["glue_profile"]
    assert len(prof["x"]) == len(prof["g"]) == len(prof["g_stderr"]) == 41 >= 41
    assert prof["x"][0] == -1.0 and prof["x"][-1] == 1.0
    assert all(np.isfinite(prof["g"])) and all(np.isfinite(prof["g_stderr"])) and min(prof["g"]) > 0
    assert len(prof["coefficients"]) == 4 and np.asarray(prof["covariance"]).shape == (5, 5)
    assert prof["count_weight"] == COUNT_WEIGHT and prof["smoothness"] == PROFILE_SMOOTHNESS
    assert doc["parameters"] == ["glue_strength", "evaporation_rate"] + [f"glue_profile[{k}]" for k in range(4)]
    capsys.readouterr()
    assert main(["fit", str(csv), "--symmetric"]) != 0
    assert "--glue-profile" in capsys.readouterr().err
