"""The start search: batched (one vmap per level, the accelerator path) and serial give the same point;
its candidates for several LM runs are the best distinct points."""

from __future__ import annotations

import jax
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


def test_the_search_realigns_every_grid_point_before_its_loss(problem):
    """``realign`` (here: the evaporation rate set to 100 /s where the glue is at most 0.12, refused
    above) moves each grid point before its loss, one probe a point counted as a simulation; a
    refused point runs as it is, and points realigned onto one another are one candidate."""
    from fitting import FitError

    y0 = fitting.unknowns(problem, {"glue_strength": 0.16, "evaporation_rate": 200.0})
    calls = []

    def realign(values):
        calls.append(values)
        if values["glue_strength"] > 0.12:
            raise FitError("no opening")
        return {**values, "evaporation_rate": 100.0}

    found, n = search_candidates(problem, y0, ((0.5, 1.0),), k=4, realign=realign)
    assert len(calls) == 4 and n == 8  # 4 grid points (glue 0.08, 0.16 x evaporation 100, 200), 4 probes
    got = sorted((round(v["glue_strength"], 6), round(v["evaporation_rate"], 3))
                 for v in (fitting.values_of(y) for y, _ in found))
    # (0.08, 200) realigned onto (0.08, 100): one candidate; the refused (0.16, ·) as they were
    assert got == [(0.08, 100.0), (0.16, 100.0), (0.16, 200.0)]
    for y, loss in found:  # each with the loss at its realigned point
        r = np.asarray(fitting.residuals(y, problem), float)
        np.testing.assert_allclose(0.5 * np.sum(r**2), loss, rtol=1e-6)


def test_valley_search_walks_down_to_the_truth_and_reports_its_loss(problem):
    """From 2x off (the clip's truth: 0.08, 100 /s), the pattern search in the two logs ends at a
    lower loss, nearer the truth in both, within its budget; the loss it reports is its point's."""
    from fitting.search import valley_search

    y = fitting.unknowns(problem, {"glue_strength": 0.16, "evaporation_rate": 200.0})
    r = np.asarray(fitting.residuals(y, problem), float)
    loss = 0.5 * float(np.sum(r**2))
    scales = {"glue_strength": 0.1, "evaporation_rate": 0.1}
    moves = []
    y2, low, n = valley_search(problem, y, loss, scales, directions=8, max_simulations=60, reach=1.0,
                               progress=lambda k, v: moves.append((k, v)))
    assert 0 < n <= 60 and moves and moves[-1][1] == low
    got = fitting.values_of(y2)
    assert low < 0.1 * loss
    assert abs(np.log(got["glue_strength"] / 0.08)) < 0.6 * np.log(2)  # the start: log 2 away in both
    assert abs(np.log(got["evaporation_rate"] / 100.0)) < 0.6 * np.log(2)
    r = np.asarray(fitting.residuals(y2, problem), float)
    np.testing.assert_allclose(0.5 * np.sum(r**2), low, rtol=1e-4)
    same, value, n = valley_search(problem, y, 0.0, scales, directions=8)  # nothing is below 0: every radius polled
    assert same is y and value == 0.0 and n == 8 * 3


def test_valley_search_stays_within_its_reach(problem):
    """The truth (0.08, 100 /s) lies 0.69 away in both logs; with a reach of 0.2 the search stops at
    its edge, however far the loss falls beyond."""
    from fitting.search import valley_search

    y = fitting.unknowns(problem, {"glue_strength": 0.16, "evaporation_rate": 200.0})
    r = np.asarray(fitting.residuals(y, problem), float)
    y2, low, n = valley_search(problem, y, 0.5 * float(np.sum(r**2)), {"glue_strength": 0.1, "evaporation_rate": 0.1},
                               directions=8, max_simulations=60, reach=0.2)
    got = fitting.values_of(y2)
    assert low < 0.5 * float(np.sum(r**2))
    assert abs(np.log(got["glue_strength"] / 0.16)) <= 0.2 + 1e-6
    assert abs(np.log(got["evaporation_rate"] / 200.0)) <= 0.2 + 1e-6


def test_the_fit_s_polish_takes_levenberg_marquardt_from_what_the_valley_search_finds(problem, monkeypatch):
    """``fit(polish=True)`` wiring, with the valley search replaced: it "finds" the truth (0.08,
    100 /s) on the smoothed curves; LM runs from there on the curves as measured and its end is the
    fit's, far below where LM alone stopped from 2x off; its simulations are counted and recorded."""
    import fitting.orchestrate as orch

    import jax

    truth = fitting.unknowns(problem, {"glue_strength": 0.08, "evaporation_rate": 100.0})
    calls = []

    def search(p, y, loss, **kw):  # the truth, in the dtype of the fit's unknowns (as valley_search's points)
        calls.append(("search", float(p.blur)))
        found = fitting.unknowns(p, fitting.values_of(truth), jax.tree_util.tree_leaves(y)[0].dtype)
        return found, 0.5 * float(np.sum(np.asarray(fitting.residuals(truth, p), float) ** 2)), 7

    monkeypatch.setattr(orch, "valley_search", search)
    start = {"glue_strength": 0.16, "evaporation_rate": 200.0}
    # an end whose standard errors do not bound the two (here: any error beyond 1e-9 of the value) is left as it is
    with monkeypatch.context() as m:
        m.setattr(orch, "POLISH_UNDETERMINED", 1e-9)
        plain = fitting.fit(problem, start, max_steps=2, search=False, progress=False, polish=True)
    assert not calls and [r["step"] for r in plain.extra["polish"]] == ["skipped"]
    polished = fitting.fit(problem, start, max_steps=2, search=False, progress=False, polish=True)
    at_truth = 0.5 * float(np.sum(np.asarray(fitting.residuals(truth, problem), float) ** 2))
    assert polished.loss <= at_truth * (1 + 1e-6) and polished.loss < 0.1 * plain.loss
    got = polished.values
    # LM from the truth ends at this render's own minimum (measured: glue -2.1 %)
    assert abs(got["glue_strength"] / 0.08 - 1) < 0.05 and abs(got["evaporation_rate"] / 100 - 1) < 0.05
    assert calls == [("search", orch.POLISH_BLUR)]
    record = polished.extra["polish"]
    assert [r["step"] for r in record] == ["search"] and record[0]["simulations"] == 7 + 1 + 1  # its own, the end's, the found point's
    assert record[0]["found_loss"] == pytest.approx(at_truth, rel=1e-6)
    assert polished.n_residual_evals >= plain.n_residual_evals + 9


def test_a_start_a_round_off_from_an_earlier_one_is_not_run_again(problem, capsys):
    """Of the search's three best points, the first given twice (a round-off apart, as an aligned
    point realigned onto itself was), LM runs from the two distinct ones, and says so."""
    import fitting.orchestrate as orch

    runs = []
    real_lm, real_search = orch.least_squares, orch.search_candidates

    def counted(fn, solver, y0, *args, **kw):
        runs.append(fitting.values_of(y0))
        return real_lm(fn, solver, y0, *args, **kw)

    def with_a_twin(*args, **kw):
        found, n = real_search(*args, **kw)
        (y, loss), rest = found[0], found[1:]
        twin = jax.tree_util.tree_map(lambda v: v * (1 + 1e-9), y)
        return [(y, loss), (twin, loss)] + rest[:1], n

    start = {"glue_strength": 0.16, "evaporation_rate": 200.0}
    with pytest.MonkeyPatch.context() as m:
        m.setattr(orch, "least_squares", counted)
        m.setattr(orch, "search_candidates", with_a_twin)
        result = fitting.fit(problem, start, max_steps=1, starts=3, blur=0.0, progress=True)
    assert len(runs) == 2 and runs[0] != runs[1]
    ends = result.extra["lm_starts"]
    assert len(ends) == 2 and ends[0]["start"] != ends[1]["start"]
    assert "start 2/3: the same point as start 1, not run again" in capsys.readouterr().err


def test_a_start_that_differs_only_in_what_had_no_effect_is_not_run_again(capsys):
    """On a mouth whose saliva starts broken (the nonsticky preset, broken by the event law of a video's
    fit), glue strength and evaporation rate do nothing: the search's three best points differ in
    those only, at one loss. LM runs once (the gain alone moves), and the other two are not run again,
    which the progress says. (Under the smooth damage they act a little, through the re-forming where
    the lips touch: columns 3e-6 and 9e-6 of the gain's, and every start runs.)"""
    sv = fitting.synthetic_video(scenario="nonsticky", duration=0.3)
    scene = fitting.fit_scene("nonsticky", jaxlips.mouth_mesh("coarse"), fps=60, event=True)
    problem = fitting.make_problem(scene, sv.target, ("glue_strength", "evaporation_rate", "muscle_gain"))
    start = {"glue_strength": 0.08, "evaporation_rate": 100.0, "muscle_gain": 60.0}
    result = fitting.fit(problem, start, max_steps=4, starts=3, blur=0.0, progress=True)
    err = capsys.readouterr().err
    assert len(result.extra.get("lm_starts", [None])) == 1, result.extra.get("lm_starts")  # recorded when several
    for k in (2, 3):
        assert (f"start {k}/3: start 1 but for glue_strength, evaporation_rate, which had no effect on its run: "
                "not run again") in err, err[-1500:]
    assert result.values["muscle_gain"] != pytest.approx(60.0, rel=1e-3)  # the gain was fitted
    jac = np.asarray(result.jacobian)
    assert not jac[:, :2].any() and jac[:, 2].any()


def test_further_starts_are_run_after_the_search_s(problem, capsys):
    """fit(also=...): a further LM start (fit_clip's default evaporation for a late first opening,
    searched at a moist start) runs after the search's, and its end is among the fit's."""
    start = {"glue_strength": 0.16, "evaporation_rate": 200.0}
    result = fitting.fit(problem, start, max_steps=1, starts=1, blur=0.0, progress=True,
                         also=({"evaporation_rate": 60.0},))
    ends = result.extra["lm_starts"]
    assert len(ends) == 2 and ends[1]["start"]["evaporation_rate"] == pytest.approx(60.0)
    assert ends[1]["start"]["glue_strength"] == pytest.approx(0.16)
    assert "also a start at glue_strength=0.16, evaporation_rate=60" in capsys.readouterr().err
