"""Fixtures of the fitting tests."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from fitting import fit, make_problem
from fitting.problem import fit_scene, residuals, unknowns
from fitting.synthetic import synthetic_video
from fitting.systematic import systematic_shifts, with_systematic

FPS = 60.0


def _recover(glue: float, evaporation: float) -> None:
    """Render, extract and fit from a start 2× off with the defaults (the start search and 3 LM runs on
    the curves smoothed over 2 frames, then LM on the curves as measured from each of their ends);
    coarse mesh, 60 fps, float32, the mesh's default Δt (the same for the synthetic video and the fit).
    The glue strength and evaporation rate must come back within 5 %; the muscle gain is fitted as
    the nuisance it is on a real video, from its default. The error bars with the measurement's
    systematic term (three renders of the fitted mouth, :mod:`fitting.systematic`, as ``jaxlips fit``
    reports them) must hold the truth within 2.5 SE (issue #14)."""
    truth = {"glue_strength": glue, "evaporation_rate": evaporation}
    synthetic = synthetic_video(fps=FPS, dtype=jnp.float32, truth=truth)
    scene = fit_scene("single", synthetic.mesh, fps=FPS, dtype=jnp.float32)
    names = ("glue_strength", "evaporation_rate", "muscle_gain")
    problem = make_problem(scene, synthetic.target, names=names)
    start = {"glue_strength": 2 * truth["glue_strength"], "evaporation_rate": 2 * truth["evaporation_rate"],
             "muscle_gain": float(scene.muscles.gain)}
    result = fit(problem, start, max_steps=20, progress=False)
    assert result.converged, result.summary()
    # down to the floor the render and the OpenCV measurement leave: no worse than the truth's loss
    at_truth = unknowns(problem, {**truth, "muscle_gain": float(scene.muscles.gain)})  # the video's gain
    truth_loss = 0.5 * float(np.sum(np.asarray(residuals(at_truth, problem), np.float64) ** 2))
    print(f"loss: start {result.start_loss:.4g}, fit {result.loss:.4g}, at the truth {truth_loss:.4g}")
    assert result.loss <= 1.05 * truth_loss and result.loss < 0.05 * result.start_loss, (truth_loss, result.summary())
    for name in ("glue_strength", "evaporation_rate"):
        rel = result.values[name] / truth[name] - 1
        assert abs(rel) <= 0.05, (name, rel, result.summary())
        assert np.isfinite(result.stderr[name]) and result.stderr[name] > 0
    def measure(values, phase, origin):  # our render of the fitted mouth, measured the same way
        return synthetic_video(fps=FPS, dtype=jnp.float32, truth=values, phase=phase, start=origin).target

    reported = with_systematic(result, problem, systematic_shifts(problem, result.values, measure))
    for name in ("glue_strength", "evaporation_rate"):
        z = np.log(result.values[name] / truth[name]) / (reported.stderr[name] / result.values[name])
        print(f"{name}: {result.values[name]:.5g} ± {reported.stderr[name]:.2g} (residuals alone ± "
              f"{result.stderr[name]:.2g}), true {truth[name]:.5g}: z = {z:+.2f}")
        assert abs(z) <= 2.5, (name, z, reported.stderr, result.values)
    ends = result.extra["lm_starts"]
    # 3 coarse runs; the fine stage from those within FINE_STAGE_RATIO of the best coarse loss
    assert len(ends) == 3 and result.extra["coarse_stage_blur_frames"] == 2.0
    # one Jacobian per LM step but for trials after a rejection (residuals only), none after
    assert 0 < result.n_jacobian_evals <= result.iterations
    assert result.n_residual_evals - (1 + 32) >= result.iterations - result.n_jacobian_evals  # 32: the search's


@pytest.fixture
def recover():
    """``recover(glue, evaporation)``: the whole-chain recovery check (see ``_recover``)."""
    return _recover
