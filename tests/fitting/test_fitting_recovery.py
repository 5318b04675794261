"""Parameter recovery through the whole chain: simulate a sticky mouth with known glue strength and
evaporation rate → hard-render its frames → the OpenCV analysis → fit from a start 2× off.

Coarse mesh, 60 fps, float32, the mesh's default Δt (1.9e-4 s, the slit row mass-scaled; the same
for the synthetic video and the fit). The synthetic video starts when the muscles do, so the onset is
known; the muscle gain is fitted as the nuisance it is on a real video, from its default.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from fitting import fit, make_problem
from fitting.problem import fit_scene
from fitting.synthetic import synthetic_video

DT_MAX = None  # the mesh's default step (coarse: 1.9e-4 s, set by its tissue)
FPS = 60.0


@pytest.fixture(scope="module")
def synthetic():
    return synthetic_video(fps=FPS, dtype=jnp.float32, dt_max=DT_MAX)


def test_synthetic_video_is_a_zipper_in_stages(synthetic):
    """The target the recovery works on: one opening that widens in stages over several frames.
    (At Δt = 2e-5 s the stages spanned >= 0.2 s; at the default step of the mass-scaled slit row,
    1.9e-4 s, they span 0.067 s: the zipper's stalls between columns depend on the step, in the
    reference formulation too; see benchmarks/bench_timestep.py.)"""
    c = synthetic.curves
    w = np.asarray(c.width)
    opened = np.flatnonzero(w > 0)
    assert len(opened) and np.all(np.asarray(c.count)[opened] >= 1)
    final = w[-1]
    growing = np.flatnonzero((w > 0.1 * final) & (w < 0.95 * final))
    assert len(growing) >= 4 and (c.t[growing].max() - c.t[growing].min()) >= 0.05, w
    assert len(np.unique(np.round(w[growing], 2))) >= 3, w  # in stages, not in one jump


#: true (glue strength, evaporation rate) pairs away from the demo's (0.08, 100 /s), chosen before
#: the coverage study and not among its clips (benchmarks/coverage_study.py)
PAIRS = ((0.12, 60.0), (0.05, 160.0))


@pytest.mark.parametrize("glue, evaporation", PAIRS)
def test_recovers_glue_strength_and_evaporation_rate_within_5_percent(glue, evaporation):
    """Render, extract and fit from a start 2× off with the defaults (the start search and 3 LM runs on
    the curves smoothed over 2 frames, then LM on the curves as measured from each of their ends)."""
    truth = {"glue_strength": glue, "evaporation_rate": evaporation}
    synthetic = synthetic_video(fps=FPS, dtype=jnp.float32, dt_max=DT_MAX, truth=truth)
    scene = fit_scene("single", synthetic.mesh, fps=FPS, dtype=jnp.float32, dt_max=DT_MAX)
    names = ("glue_strength", "evaporation_rate", "muscle_gain")
    problem = make_problem(scene, synthetic.target, names=names)
    start = {"glue_strength": 2 * truth["glue_strength"], "evaporation_rate": 2 * truth["evaporation_rate"],
             "muscle_gain": float(scene.muscles.gain)}
    result = fit(problem, start, max_steps=20, progress=False)
    assert result.converged, result.summary()
    assert result.loss < 0.01 * result.start_loss, result.summary()
    for name in ("glue_strength", "evaporation_rate"):
        rel = result.values[name] / truth[name] - 1
        assert abs(rel) <= 0.05, (name, rel, result.summary())
        assert np.isfinite(result.stderr[name]) and result.stderr[name] > 0
    ends = result.extra["lm_starts"]
    assert len(ends) == 3 and result.extra["coarse_stage_blur_frames"] == 2.0  # 3 coarse runs, 3 fine ones
    assert result.n_jacobian_evals == result.iterations  # one per LM step, none after
