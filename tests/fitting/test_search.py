"""The start search: batched (one vmap per level, the accelerator path) and serial give the same point;
its candidates for several LM runs are the best distinct points."""

from __future__ import annotations

import numpy as np

import fitting
import jaxlips
import pytest
from jax.flatten_util import ravel_pytree

from fitting.search import DISTINCT, batched_by_default, search_candidates, search_start


@pytest.fixture(scope="module")
def problem():
    sv = fitting.synthetic_video(duration=0.6)
    scene = fitting.fit_scene("single", jaxlips.mouth_mesh("coarse"), fps=60)
    return fitting.make_problem(scene, sv.target, ("glue_strength", "evaporation_rate"))


def test_batched_search_agrees_with_serial_on_cpu(problem):
    y0 = fitting.unknowns(problem, {"glue_strength": 0.16, "evaporation_rate": 200.0})
    levels = ((0.5, 1.0),)
    serial = search_start(problem, y0, levels, batched=False)
    batched = search_start(problem, y0, levels, batched=True)
    assert not batched_by_default()  # this test machine has no accelerator: the CPU default is serial
    assert serial[2] == batched[2] == 4
    a, b = fitting.values_of(serial[0]), fitting.values_of(batched[0])
    assert a == b and a != fitting.values_of(y0)  # the same grid point, and one that moved
    # float32: the batched run sums the contact forces' scatter in another order (measured 1.1e-4 relative)
    np.testing.assert_allclose(serial[1], batched[1], rtol=5e-4)


def test_candidates_are_the_best_distinct_points(problem):
    """k candidates, best first, each at least DISTINCT (log) from every better one; the first is
    the search's best point; every candidate's loss is the loss of its point."""
    y0 = fitting.unknowns(problem, {"glue_strength": 0.16, "evaporation_rate": 200.0})
    levels = ((0.5, 0.7, 1.0),)
    found, n = search_candidates(problem, y0, levels, k=3)
    assert n == 9 and len(found) == 3
    losses = [loss for _, loss in found]
    assert losses == sorted(losses)
    best = search_start(problem, y0, levels)
    assert fitting.values_of(found[0][0]) == fitting.values_of(best[0]) and found[0][1] == best[1]
    pts = [np.asarray(ravel_pytree(y)[0], float) for y, _ in found]
    for i in range(3):
        for j in range(i):
            assert np.max(np.abs(pts[i] - pts[j])) >= DISTINCT - 1e-9
    r = np.asarray(fitting.residuals(found[2][0], problem), float)
    np.testing.assert_allclose(0.5 * np.sum(r**2), found[2][1], rtol=1e-4)


def test_realigned_candidates_come_with_the_grid_s_best_first(problem):
    """Each candidate, and its point as ``realign`` sets it (here: the evaporation rate to the clip's
    true 100 /s), with that point's own loss, all sorted by loss; a candidate that ``realign`` refuses
    comes alone."""
    from fitting import FitError
    from fitting.search import realigned_candidates

    y0 = fitting.unknowns(problem, {"glue_strength": 0.16, "evaporation_rate": 200.0})
    found, _ = search_candidates(problem, y0, ((0.5, 1.0),), k=2)

    def realign(values):
        if values["glue_strength"] > 0.12:  # refuse one of the two
            raise FitError("no opening")
        return {**values, "evaporation_rate": 100.0}

    seen = []
    out, n = realigned_candidates(problem, found, realign, on_each=lambda v, a, b: seen.append((v, a, b)))
    refused = [c for c in found if fitting.values_of(c[0])["glue_strength"] > 0.12]
    assert len(refused) == 1 and n == 2 and len(seen) == 1 and len(out) == 3
    assert [loss for _, loss in out] == sorted(loss for _, loss in out)
    values = [fitting.values_of(y) for y, _ in out]
    for y, loss in found:  # every candidate is kept as it was
        assert fitting.values_of(y) in values
    moved, moved_loss = next((y, loss) for y, loss in out if fitting.values_of(y)["evaporation_rate"] == pytest.approx(100.0))
    assert fitting.values_of(moved)["glue_strength"] == pytest.approx(seen[0][0]["glue_strength"])
    r = np.asarray(fitting.residuals(moved, problem), float)
    np.testing.assert_allclose(0.5 * np.sum(r**2), moved_loss, rtol=1e-6)
    assert seen[0][2] == moved_loss
