"""The start search: batched (one vmap per level, the accelerator path) and serial give the same point."""

from __future__ import annotations

import numpy as np

import fitting
import jaxlips
from fitting.search import batched_by_default, search_start


def test_batched_search_agrees_with_serial_on_cpu():
    sv = fitting.synthetic_video(duration=0.6)
    scene = fitting.fit_scene("single", jaxlips.mouth_mesh("coarse"), fps=60)
    problem = fitting.make_problem(scene, sv.target, ("glue_strength", "evaporation_rate"))
    y0 = fitting.unknowns(problem, {"glue_strength": 0.16, "evaporation_rate": 200.0})
    levels = ((0.5, 1.0),)
    serial = search_start(problem, y0, levels, batched=False)
    batched = search_start(problem, y0, levels, batched=True)
    assert not batched_by_default()  # this test machine has no accelerator: the CPU default is serial
    assert serial[2] == batched[2] == 4
    a, b = fitting.values_of(serial[0]), fitting.values_of(batched[0])
    assert a == b and a != fitting.values_of(y0)  # the same grid point, and one that moved
    np.testing.assert_allclose(serial[1], batched[1], rtol=1e-4)
