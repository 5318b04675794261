"""The whole-clip fit's parts: the activation spline as fitted unknowns, its smoothness rows, the error
bars with a penalty, the start from the video's height curve, and the openings' report."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitting import unknowns, values_of
from fitting.clip import (
    CLOSED, KNOTS_PER_SECOND, LAG, REST_LEAD, activation_knots, matched_start_search, opening_response,
    start_activation, whole_clip_problem,
)
from fitting.covariance import covariance
from fitting.errors import FitError
from fitting.problem import residuals
from fitting.target import Target
from jaxlips import mouth_mesh
from jaxlips.lips.activation import second_differences
from jaxlips.lips.parameters import LipParameters, flat_names


@pytest.fixture(scope="module")
def target():
    t = np.arange(40) / 60.0
    height = np.where((t > 0.2) & (t < 0.5), 0.2, 0.0)
    values = np.stack([0.1 * height, 2 * height, height])
    return Target(t=t, values=values, count=(height > 0).astype(int), source="steps")


def test_knots_cover_the_simulation_from_rest_to_past_the_end(target):
    first, h, k = activation_knots(target)
    assert h == pytest.approx(1 / KNOTS_PER_SECOND)
    assert first == pytest.approx(target.start - REST_LEAD - h)
    assert first + (k - 1) * h >= target.end + 2 * h - 1e-9
    with pytest.raises(FitError, match="knots per second"):
        activation_knots(target, 0.0)


def test_the_start_activation_follows_the_height(target):
    first, h, k = activation_knots(target)
    times = first + h * np.arange(k)
    c = start_activation(target, times, full_height=0.25)
    from jaxlips.lips.activation import ActivationCurve

    a = np.asarray(ActivationCurve.rectified_spline(first, h, c, dtype=jnp.float64)(target.t - LAG))
    opened = target.values[2] > 0
    assert np.median(a[opened]) == pytest.approx(0.8 - CLOSED, abs=0.1)  # height/H1 where open
    assert np.median(a[~opened]) < 1e-3  # closed: the lips touch


def test_the_start_activation_inverts_a_sticky_response():
    """Through a response (levels, heights) that stays shut below 0.5 and opens above it, an open frame
    of height h gets the pull that gives h, a closed frame none."""
    t = np.arange(72) / 60.0
    height = np.where((t > 0.25) & (t < 0.85), 0.2, 0.0)  # 0.6 s open: three knot spacings
    target = Target(t=t, values=np.stack([0.1 * height, 2 * height, height]), count=(height > 0).astype(int))
    first, h, k = activation_knots(target)
    times = first + h * np.arange(k)
    response = (np.array([0.2, 0.5, 0.75, 1.0, 1.5]), np.array([0.0, 0.0, 0.1, 0.2, 0.3]))
    from jaxlips.lips.activation import ActivationCurve

    for lag in (LAG, 0.1):
        c = start_activation(target, times, response, lag=lag)
        a = np.asarray(ActivationCurve.rectified_spline(first, h, c, dtype=jnp.float64)(t - lag))
        opened = height > 0  # height 0.2: the level 1.0
        assert np.median(a[opened]) == pytest.approx(1.0 - CLOSED, abs=0.1)
        assert np.median(a[~opened]) < 0.02 and np.all(np.abs(c) < 1.5)  # no ringing at the end knots
    with pytest.raises(FitError, match="does not open"):
        start_activation(target, times, (response[0], np.zeros(5)))


@pytest.fixture(scope="module")
def coarse():
    return mouth_mesh("coarse")


def test_the_opening_response_of_a_sticky_mouth_is_shut_under_a_weak_pull(coarse):
    levels, sticky = opening_response(coarse, fps=60.0, levels=(0.1, 0.5, 1.0, 2.0), glue_strength=0.08,
                                      evaporation_rate=20.0)
    _, free = opening_response(coarse, fps=60.0, scenario="nonsticky", levels=(0.1, 0.5, 1.0, 2.0))
    assert np.all(np.diff(free) > 0) and free[0] > 0.01  # the non-sticky mouth opens under any pull
    assert sticky[0] < 1e-3 and np.all(np.diff(sticky) >= 0) and sticky[-1] > 0.1
    assert np.all(sticky <= free + 1e-3)  # partly broken saliva lets it open less, never more


def test_the_matched_start_keeps_the_lag_with_the_lower_loss(target, coarse):
    problem = whole_clip_problem("single", coarse, target, fps=60.0)
    first, h, k = activation_knots(target)
    times = first + h * np.arange(k)
    start = {"glue_strength": 0.06, "evaporation_rate": 50.0}
    values, best, n = matched_start_search(problem, target, coarse, times, start, fps=60.0, factors=(1.0,),
                                           lags=(0.0, 0.1))
    from fitting.problem import loss

    response = opening_response(coarse, fps=60.0, work_width=target.work_width, **start)
    losses = [loss(unknowns(problem, {**start, "activation": start_activation(target, times, response, lag=lag)}),
                   problem) for lag in (0.0, 0.1)]
    assert best == pytest.approx(min(losses), rel=1e-6) and n == 8 + 2
    assert values["glue_strength"] == start["glue_strength"] and values["activation"].shape == (k,)


def test_array_parameters_are_named_by_element_and_round_trip(target):
    problem = whole_clip_problem("single", mouth_mesh("coarse"), target, fps=60.0, smoothness=0.3)
    k = activation_knots(target)[2]
    c = np.linspace(-3.0, 0.5, k)
    y = unknowns(problem, {"glue_strength": 0.1, "evaporation_rate": 50.0, "activation": c})
    names = flat_names(y)
    assert names[:2] == ("glue_strength", "evaporation_rate") and names[2:] == tuple(f"activation[{i}]" for i in range(k))
    v = values_of(y)
    np.testing.assert_allclose([v[n] for n in names[2:]], c, rtol=1e-6)
    again = unknowns(problem, v)  # by element, as a result's values hold them
    np.testing.assert_allclose(np.asarray(again.activation), np.asarray(y.activation))
    with pytest.raises(FitError, match="shape"):
        unknowns(problem, {"glue_strength": 0.1, "evaporation_rate": 50.0, "activation": c[:-1]})
    # the smoothness rows: ω·Δ²c after the 3T data rows
    r = np.asarray(residuals(y, problem))
    assert problem.num_penalty_rows == k - 2 and r.shape == (3 * len(target.t) + k - 2,)
    np.testing.assert_allclose(r[-(k - 2):], 0.3 * np.asarray(second_differences(jnp.asarray(c))), atol=1e-6)


def test_fitting_the_activation_needs_a_curve(target):
    from fitting import fit_scene, make_problem

    scene = fit_scene("single", mouth_mesh("coarse"), fps=60.0)
    with pytest.raises(FitError, match="activation curve"):
        make_problem(scene, target, ("glue_strength", "activation"))
    assert "activation" not in scene.parameters().names()  # a ramp scene has no knots


def test_penalty_rows_are_a_prior_not_data():
    """Linear least squares with a ridge-like penalty: the Gauss–Newton covariance is s²·H⁻¹ with H from
    data and penalty rows and s² from the data rows alone; the sandwich's scores are the data's."""
    rng = np.random.default_rng(1)
    x = rng.normal(size=(60, 4))
    pen = 0.5 * np.eye(4)[:2]
    jac = np.vstack([x, pen])
    res = np.concatenate([rng.normal(size=60), np.zeros(2)])
    h_inv = np.linalg.inv(jac.T @ jac)
    s2 = np.sum(res[:60] ** 2) / (60 - 4)
    np.testing.assert_allclose(covariance(jac, res, method="gauss-newton", penalty_rows=2), s2 * h_inv, rtol=1e-10)
    scores = x * res[:60, None]
    meat = scores.T @ scores
    hac0 = covariance(jac, res, method="hac", penalty_rows=2, bandwidth=0, blocks=1)
    np.testing.assert_allclose(hac0, 60 / 56 * h_inv @ meat @ h_inv, rtol=1e-10)
    # the prior shrinks the variance of the penalised directions
    plain = covariance(x, res[:60], method="gauss-newton")
    assert np.all(np.diag(covariance(jac, res, method="gauss-newton", penalty_rows=2))[:2] < np.diag(plain)[:2])


def test_lip_parameters_values_flatten_arrays():
    p = LipParameters(glue_strength=jnp.asarray(0.1), activation=jnp.asarray([1.0, 2.0]))
    assert p.values() == {"glue_strength": pytest.approx(0.1), "activation[0]": 1.0, "activation[1]": 2.0}


def test_fit_command_whole_clip_writes_openings_and_panels(tmp_path):
    """``jaxlips fit curves.csv --whole-clip --no-nonsticky`` (one LM step: the files and their contents,
    not the convergence; the non-sticky stage is the same fit on the other preset, skipped here for
    time): params.json has the knots by element and the openings' report; fit.png has the a(t) and
    M(t) panels."""
    import json

    from analysis.curves import Curves, write_csv
    from jaxlips.cli import main

    t = np.arange(48) / 60.0  # 0.8 s, two openings (a short clip: the command's files, not a fit)
    lift = (np.clip(np.minimum((t - 0.1) / 0.08, (0.33 - t) / 0.08), 0, 1)
            + np.clip(np.minimum((t - 0.45) / 0.08, (0.72 - t) / 0.08), 0, 1))
    height = 0.2 * lift
    count = (height > 0.01).astype(int)
    curves = Curves(frame=np.arange(len(t)), t=t, count=count, area=0.05 * height, width=3 * height, height=height,
                    total_area=0.05 * height)
    csv = tmp_path / "two.csv"
    write_csv(curves, csv)
    out = tmp_path / "fit"
    rc = main(["fit", str(csv), "--whole-clip", "--max-steps", "1", "--no-search", "--no-nonsticky", "--out", str(out)])
    assert rc in (0, 1)  # one step: converged or not, the files are written
    doc = json.loads((out / "params.json").read_text())
    k = doc["activation_knots"]["count"]
    assert doc["parameters"][:2] == ["glue_strength", "evaporation_rate"] and len(doc["parameters"]) == 2 + k
    assert all(f"activation[{i}]_stderr" in doc for i in range(k))
    assert len(doc["openings"]) == 2  # the CSV holds 6 digits
    assert doc["openings"][0]["start_measured"] == pytest.approx(t[count > 0][0], abs=1e-5)
    assert doc["whole_clip"] is True and "l2_sum_ratio_nonsticky_over_sticky" not in doc
    assert (out / "fit.png").stat().st_size > 20000
