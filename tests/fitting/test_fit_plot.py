"""fit.png (#14 item 8): the true values are marked when known, and "start" is the point the fit
really began from (the start search's best point), not the initial guess 2x off."""

from __future__ import annotations

import numpy as np
import pytest

from fitting.plots import fit_figure, plot_fit, search_start_values
from fitting.result import FitResult

NAMES = ("glue_strength", "evaporation_rate", "muscle_gain")
TRUTH = {"glue_strength": 0.08, "evaporation_rate": 100.0, "muscle_gain": 80.0}
GUESS = {k: 2 * v for k, v in TRUTH.items()}
SEARCHED = {"glue_strength": 0.088, "evaporation_rate": 91.0, "muscle_gain": 160.0}


def _result(*, truth=True, search=True) -> FitResult:
    t = np.linspace(0, 1, 31)
    curves = np.stack([np.sin(t), t, t**2])
    history = [{"iteration": -1, "loss": 0.5, "step_size": float("nan"), **SEARCHED}] if search else []
    history.append({"iteration": 0, "loss": 0.1, "step_size": 1.0, **TRUTH})
    return FitResult(
        names=NAMES, values={"glue_strength": 0.079, "evaporation_rate": 100.6, "muscle_gain": 80.2},
        start=dict(GUESS), stderr={"glue_strength": 0.0003, "evaporation_rate": 0.2, "muscle_gain": 0.1},
        correlation=np.eye(3), converged=True, message="ok", iterations=5, n_residual_evals=20,
        n_jacobian_evals=5, wall_time=1.0, loss=0.001, start_loss=2.0, t=t, target=curves, fitted=curves,
        start_curves=0.5 * curves, residuals=np.zeros(3 * len(t)), history=history,
        extra={"truth": dict(TRUTH)} if truth else {},
    )


def _artist(fig, gid):
    return [ln for a in fig.axes for ln in a.get_lines() if ln.get_gid() == gid]


def _labels(fig):
    return [t.get_text() for a in fig.axes if a.get_legend() for t in a.get_legend().get_texts()]


def test_search_start_is_the_best_point_of_the_search():
    assert search_start_values(_result()) == SEARCHED
    assert search_start_values(_result(search=False)) is None


def test_fit_png_marks_truth_and_the_real_start(tmp_path):
    fig = fit_figure(_result(), title="demo")
    (truth,) = _artist(fig, "truth")
    assert np.allclose(truth.get_ydata(), 1.0)  # values are shown relative to the truth
    (start,) = _artist(fig, "start")
    assert np.allclose(start.get_ydata(), [SEARCHED[n] / TRUTH[n] for n in NAMES])
    (guess,) = _artist(fig, "guess")
    assert np.allclose(guess.get_ydata(), 2.0)
    labels = _labels(fig)
    assert "true value" in labels and "start of the fit (the start search point of the best LM run)" in labels
    assert "initial guess (before the start search)" in labels and "start" not in labels
    assert "(true 0.08)" in fig._suptitle.get_text()
    assert plot_fit(_result(), tmp_path / "fit.png").stat().st_size > 1000


def test_fit_png_without_truth_or_search():
    fig = fit_figure(_result(truth=False, search=False))
    assert not _artist(fig, "truth") and not _artist(fig, "guess")
    (start,) = _artist(fig, "start")
    assert np.allclose(start.get_ydata(), [GUESS[n] / v for n, v in _result().values.items()])
    assert "true value" not in _labels(fig) and "start of the fit" in _labels(fig)


if __name__ == "__main__":  # pragma: no cover
    pytest.main([__file__, "-n", "0"])
