"""Parameter recovery through the whole chain: simulate a sticky mouth with known glue strength and
evaporation rate → hard-render its frames → the OpenCV analysis → fit from a start 2× off.

Coarse mesh, 60 fps, float32, the mesh's default Δt (2.03e-4 s, the slit row mass-scaled; the same
for the synthetic video and the fit). The synthetic video starts when the muscles do, so the onset is
known; the muscle gain is fitted as the nuisance it is on a real video, from its default.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from fitting.synthetic import synthetic_video

DT_MAX = None  # the mesh's default step (coarse: 2.03e-4 s)
FPS = 60.0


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


#: a true (glue strength, evaporation rate) pair away from the demo's (0.08, 100 /s), chosen before the
#: coverage study and not among its clips (benchmarks/coverage_study.py); the other pair is in
#: test_fitting_recovery_weak_glue.py (a module of its own: the two fits run on two workers)


def test_recovers_glue_strength_and_evaporation_rate_within_5_percent(recover):
    recover(0.12, 60.0)
