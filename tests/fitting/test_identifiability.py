"""What a fit did not determine (fitting.identifiability): the words match the numbers."""

from __future__ import annotations

import json

import numpy as np

from fitting.identifiability import (
    DEGENERATE_CORRELATION,
    MAX_LISTED,
    UNDETERMINED_RELATIVE,
    identifiability,
    identifiability_lines,
)
from fitting.result import FitResult

POSITIVE = {"glue_strength": True, "evaporation_rate": True, "onset": False, "muscle_gain": True}


def _result(values, stderr, corr, jacobian=None):
    names = tuple(values)
    t = np.arange(4) / 60
    z = np.zeros((3, 4))
    return FitResult(names=names, values=values, start=dict(values), stderr=stderr, correlation=np.asarray(corr),
                     converged=True, message="ok", iterations=1, n_residual_evals=1, n_jacobian_evals=1, wall_time=0.0,
                     loss=0.0, start_loss=0.0, t=t, target=z, fitted=z, start_curves=z, residuals=np.zeros(12),
                     jacobian=jacobian)


def test_a_well_determined_fit_says_nothing_more():
    r = _result({"glue_strength": 0.08, "evaporation_rate": 100.0, "onset": 0.01},
                {"glue_strength": 0.002, "evaporation_rate": 3.0, "onset": 0.004},
                [[1, 0.5, -0.3], [0.5, 1, 0.2], [-0.3, 0.2, 1]])
    assert r.identifiability() == {"undetermined": [], "no_effect": [], "degenerate": []}
    assert len(r.summary().splitlines()) == 4  # the convergence line and one per parameter


def test_the_best_determined_product_of_a_degenerate_pair_is_the_smallest_variance_direction():
    """Glue and evaporation correlated +0.999 with 30 % and 60 % errors (log space 0.3, 0.6): the
    direction (1, k) of least variance in (log g, log φ), checked against a brute-force scan over k."""
    g, phi, sg, sp, rho = 0.08, 100.0, 0.3, 0.6, 0.999
    r = _result({"glue_strength": g, "evaporation_rate": phi, "onset": 0.0},
                {"glue_strength": sg * g, "evaporation_rate": sp * phi, "onset": 0.001},
                [[1, rho, 0], [rho, 1, 0], [0, 0, 1]])
    rep = r.identifiability()
    assert rep["undetermined"] == []  # each within its own value (30 %, 60 %)
    (d,) = rep["degenerate"]
    assert d["parameters"] == ["glue_strength", "evaporation_rate"] and d["correlation"] == rho
    c = d["combination"]
    ks = np.linspace(-2, 2, 400001)
    var = sg**2 + 2 * ks * rho * sg * sp + ks**2 * sp**2  # var(log g + k log φ); per unit of (1, k): var / (1 + k²)
    best = ks[np.argmin(var / (1 + ks**2))]
    assert abs(c["exponent"] - best) < 1e-4
    assert np.isclose(c["value"], g * phi ** c["exponent"])
    assert np.isclose(c["relative_stderr"], np.sqrt(np.min(var / (1 + ks**2)) * (1 + best**2)), rtol=1e-4)
    assert c["relative_stderr"] < 0.05  # far better determined than either alone
    text = r.summary()
    assert "glue_strength/evaporation_rate +0.9990" in text
    assert f"the clip fixes glue_strength * evaporation_rate^{c['exponent']:.3g}" in text
    assert "--whole-clip" in text


def test_undetermined_parameters_and_pairs_are_named_and_saved(tmp_path):
    """Error bars beyond the value (a README window of the TaL clip gave glue 0.095 ± 590): named;
    an onset's error (no scale of its own) is not held against its value; params.json keeps it all."""
    r = _result({"glue_strength": 0.095, "evaporation_rate": 27.0, "onset": 0.002, "muscle_gain": 80.0},
                {"glue_strength": 590.0, "evaporation_rate": 4e5, "onset": 0.01, "muscle_gain": 0.5},
                [[1, 0.999998, -0.998, 0.1], [0.999998, 1, -0.998, 0.1], [-0.998, -0.998, 1, 0.1], [0.1, 0.1, 0.1, 1]])
    rep = r.identifiability()
    assert rep["undetermined"] == ["glue_strength", "evaporation_rate"]
    assert [d["parameters"] for d in rep["degenerate"]] == [
        ["glue_strength", "evaporation_rate"], ["glue_strength", "onset"], ["evaporation_rate", "onset"]]
    assert rep["degenerate"][1]["combination"] is None  # the onset is not a positive parameter
    lines = identifiability_lines(rep)
    assert lines[0].endswith("glue_strength, evaporation_rate")
    assert not any("the clip fixes" in ln for ln in lines)  # no product within UNDETERMINED_RELATIVE
    assert rep["degenerate"][0]["combination"]["relative_stderr"] > UNDETERMINED_RELATIVE
    r.write_json(tmp_path / "p.json")
    assert json.loads((tmp_path / "p.json").read_text())["identifiability"]["undetermined"] == rep["undetermined"]


def test_only_pairs_at_the_threshold_count_and_long_lists_are_cut():
    n = MAX_LISTED + 3
    names = [f"muscle_gain{i}" for i in range(n)]
    corr = np.full((n, n), DEGENERATE_CORRELATION)
    np.fill_diagonal(corr, 1.0)
    corr[0, 1] = corr[1, 0] = np.nextafter(DEGENERATE_CORRELATION, 0)  # just below: not a pair
    rep = identifiability(names, dict.fromkeys(names, 1.0), dict.fromkeys(names, 0.1), corr, lambda n: True)
    assert len(rep["degenerate"]) == n * (n - 1) // 2 - 1
    line = identifiability_lines(rep)[0]
    assert line.count("/") == MAX_LISTED and f"and {len(rep['degenerate']) - MAX_LISTED} more" in line


def test_parameters_the_curves_do_not_move_with_are_named():
    """A tal80dlc window (060_aud) came back at its start glue and evaporation ± inf: the saliva had no
    effect on the fitted curves there. A zero Jacobian column says so; a small but real one does not."""
    rng = np.random.default_rng(0)
    jac = rng.normal(size=(12, 3))
    jac[:, 0] = 0.0
    jac[:, 1] *= 1e-4  # weak, not nothing
    r = _result({"glue_strength": 0.08, "evaporation_rate": 100.0, "muscle_gain": 26.0},
                {"glue_strength": np.inf, "evaporation_rate": 50.0, "muscle_gain": 2.4},
                np.where(np.eye(3) > 0, 1.0, np.nan), jacobian=jac)
    rep = r.identifiability()
    assert rep["no_effect"] == ["glue_strength"] and rep["undetermined"] == ["glue_strength"]
    assert rep["degenerate"] == []  # NaN correlations are not pairs
    assert "no effect at all on the fitted curves at these values" in r.summary()
