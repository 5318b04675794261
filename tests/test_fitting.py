"""Fitting: the objective, its forward-mode Jacobian, the result object and the command's bad input."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitting import FitError, Target, covariance, jacobian, make_problem, residuals, to_theta
from jaxlips.cli import main
from jaxlips.mesh import mouth_mesh
from jaxlips.scenarios import scenario_scene


@pytest.fixture(scope="module")
def mesh():
    return mouth_mesh("coarse")


@pytest.fixture(scope="module")
def problem(mesh):
    """A short smooth single-opening scene against a made-up target (the gradient does not care)."""
    scene, _ = scenario_scene("single", mesh, fps=30, hard=False, evaporation_rate=100.0, dtype=jnp.float64)
    t = np.arange(8) / 30
    values = np.stack([np.linspace(0, 0.1, 8), np.linspace(0, 0.9, 8), np.linspace(0, 0.25, 8)])
    target = Target(t=t, values=values, count=np.r_[0, np.ones(7)])
    return make_problem(scene, mesh, target, names=("evaporation_rate", "muscle_gain"))


def test_residual_jacobian_matches_central_differences(problem):
    """d residuals / d log(evaporation rate) through the whole simulation, float64. The opening's
    sigmoids are sharp (τ = 0.1 mm), so central differences only settle for small steps: the error
    must shrink with h and be ≤ 1e-4 at h = 1e-6."""
    theta = to_theta(problem, {"evaporation_rate": 100.0, "muscle_gain": float(problem.scene.muscles.gain)})
    jac = np.asarray(jax.jit(jacobian)(problem, theta))
    assert jac.shape == (problem.num_residuals, 2)
    f = jax.jit(residuals)
    errors = []
    for h in (1e-4, 1e-6):
        e = jnp.zeros(2).at[0].set(h)
        fd = (np.asarray(f(theta + e, problem)) - np.asarray(f(theta - e, problem))) / (2 * h)
        assert np.linalg.norm(fd) > 0
        errors.append(np.linalg.norm(jac[:, 0] - fd) / np.linalg.norm(fd))
    assert errors[1] < errors[0] and errors[1] <= 1e-4, errors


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
