"""Parameter recovery through the whole chain: simulate a sticky mouth with known glue strength and
evaporation rate → hard-render its frames → the OpenCV analysis → fit from a start 2× off.

Coarse mesh, 60 fps, float32, the mesh's default Δt (2.03e-4 s, the slit row mass-scaled; the same
for the synthetic video and the fit). The synthetic video starts when the muscles do, so the onset is
known; the muscle gain is fitted as the nuisance it is on a real video, from its default.

The two pairs (a small version of ``benchmarks/coverage_study.py``, whose clips they are not among)
are fitted one after the other in one process of their own, float32 without this suite's 64-bit
mode, compiled with the product's XLA emitters as a user's fit is: the second pair reuses the
programs the first compiled (the same mesh, rate and clip length), and the product's emitters run
float32 faster than the classic ones the in-process tests compile with (conftest). Measured (session
25, one core each, one after the other): the two in-process modules this replaced 107 s in one
pytest process, this module 81 s (0.76x); in the suite they had run on two workers, 51 + 47 s.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

from fitting.synthetic import synthetic_video

DT_MAX = None  # the mesh's default step (coarse: 2.03e-4 s)
FPS = 60.0

#: true (glue strength, evaporation rate /s) pairs away from the demo's (0.08, 100 /s), chosen before
#: the coverage study and not among its clips: stronger glue, and weak glue that dries fast
PAIRS = ((0.12, 60.0), (0.05, 160.0))

#: What each pair's process does: render, extract and fit from a start 2× off with the defaults (the
#: start search and 3 LM runs on the curves smoothed over 2 frames, then LM on the curves as measured
#: from each of their ends), then the error bars with the measurement's systematic term (three renders
#: of the fitted mouth, :mod:`fitting.systematic`, as ``jaxlips fit`` reports them); the numbers the
#: checks need go to a JSON file.
SCRIPT = """
import json, sys
import jax.numpy as jnp
import numpy as np
from fitting import fit, make_problem
from fitting.problem import fit_scene, residuals, unknowns
from fitting.synthetic import synthetic_video
from fitting.systematic import systematic_shifts, with_systematic

FPS = 60.0
out = {}
for glue, evaporation in PAIRS:
    truth = {"glue_strength": glue, "evaporation_rate": evaporation}
    synthetic = synthetic_video(fps=FPS, dtype=jnp.float32, truth=truth)
    scene = fit_scene("single", synthetic.mesh, fps=FPS, dtype=jnp.float32)
    names = ("glue_strength", "evaporation_rate", "muscle_gain")
    problem = make_problem(scene, synthetic.target, names=names)
    gain = float(scene.muscles.gain)
    start = {"glue_strength": 2 * glue, "evaporation_rate": 2 * evaporation, "muscle_gain": gain}
    result = fit(problem, start, max_steps=20, progress=False)
    at_truth = unknowns(problem, {**truth, "muscle_gain": gain})  # the video's gain
    truth_loss = 0.5 * float(np.sum(np.asarray(residuals(at_truth, problem), np.float64) ** 2))

    def measure(values, phase, origin):  # our render of the fitted mouth, measured the same way
        return synthetic_video(fps=FPS, dtype=jnp.float32, truth=values, phase=phase, start=origin).target

    reported = with_systematic(result, problem, systematic_shifts(problem, result.values, measure))
    out[f"{glue:g}_{evaporation:g}"] = {
        "summary": result.summary(), "converged": bool(result.converged), "loss": result.loss,
        "start_loss": result.start_loss, "truth_loss": truth_loss, "values": result.values,
        "stderr": result.stderr, "reported_stderr": reported.stderr, "lm_starts": len(result.extra["lm_starts"]),
        "coarse_blur": result.extra["coarse_stage_blur_frames"], "iterations": result.iterations,
        "n_jacobian_evals": result.n_jacobian_evals, "n_residual_evals": result.n_residual_evals,
    }
json.dump(out, open(sys.argv[1], "w"))
"""


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    path = tmp_path_factory.mktemp("recovery") / "fits.json"
    code = f"PAIRS = {PAIRS!r}\n" + textwrap.dedent(SCRIPT)
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=1500)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def synthetic():
    return synthetic_video(fps=FPS, dtype=jnp.float32, dt_max=DT_MAX)


def test_synthetic_video_is_a_zipper_in_stages(synthetic):
    """The target the recovery works on: one opening that widens in stages over several frames.
    (At Δt = 2e-5 s the stages spanned >= 0.2 s; at the default step of the mass-scaled slit row,
    ~2e-4 s, they span ~0.07 s: the zipper's stalls between columns depend on the step, in the
    reference formulation too; see benchmarks/bench_timestep.py.)"""
    c = synthetic.curves
    w = np.asarray(c.width)
    opened = np.flatnonzero(w > 0)
    assert len(opened) and np.all(np.asarray(c.count)[opened] >= 1)
    final = w[-1]
    growing = np.flatnonzero((w > 0.1 * final) & (w < 0.95 * final))
    assert len(growing) >= 4 and (c.t[growing].max() - c.t[growing].min()) >= 0.05, w
    assert len(np.unique(np.round(w[growing], 2))) >= 3, w  # in stages, not in one jump


@pytest.mark.parametrize("glue, evaporation", PAIRS)
def test_recovers_glue_strength_and_evaporation_rate_within_5_percent(fits, glue, evaporation):
    """Glue strength and evaporation rate back within 5 %, the loss down to the floor the render and
    the OpenCV measurement leave (no worse than the truth's), and the reported error bars (with the
    systematic term) holding the truth within 2.5 SE (issue #14)."""
    r = fits[f"{glue:g}_{evaporation:g}"]
    truth = {"glue_strength": glue, "evaporation_rate": evaporation}
    print(f"loss: start {r['start_loss']:.4g}, fit {r['loss']:.4g}, at the truth {r['truth_loss']:.4g}")
    assert r["converged"], r["summary"]
    assert r["loss"] <= 1.05 * r["truth_loss"] and r["loss"] < 0.05 * r["start_loss"], (r["truth_loss"], r["summary"])
    for name, true in truth.items():
        value, se = r["values"][name], r["reported_stderr"][name]
        assert abs(value / true - 1) <= 0.05, (name, value, r["summary"])
        assert np.isfinite(r["stderr"][name]) and r["stderr"][name] > 0
        z = np.log(value / true) / (se / value)
        print(f"{name}: {value:.5g} ± {se:.2g} (residuals alone ± {r['stderr'][name]:.2g}), true {true:.5g}: z = {z:+.2f}")
        assert abs(z) <= 2.5, (name, z, r["reported_stderr"], r["values"])
    # 3 coarse runs; the fine stage from those within FINE_STAGE_RATIO of the best coarse loss
    assert r["lm_starts"] == 3 and r["coarse_blur"] == 2.0
    # one Jacobian per LM step but for trials after a rejection (residuals only), none after
    assert 0 < r["n_jacobian_evals"] <= r["iterations"]
    assert r["n_residual_evals"] - (1 + 32) >= r["iterations"] - r["n_jacobian_evals"]  # 32: the search's
