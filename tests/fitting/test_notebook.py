"""The real-clip fit, run through ``notebooks/fit_real_video.ipynb``.

The notebook is executed top to bottom (nbclient, the ``python3`` kernel of this interpreter) in a
temporary folder, with ``JAXLIPS_NOTEBOOK_RESULTS`` pointing at a JSON file that its last cell writes.
The checks are the issue's real-clip test: the fit ran on the real clip (not the synthetic fallback),
it converged to finite values, it clearly lowered the loss, and the fitted sticky mouth is closer (summed L2
over area, width and height) to the video than the best non-sticky one. The L2 distances are
recomputed here with ``analysis.l2_distance`` from the curves the notebook wrote (``fit_curves.csv``).

Without the shared data the test is skipped locally and fails under ``CI=true`` (the ``shared``
fixture). It takes several minutes (two fits on the coarse mesh).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import nbclient
import nbformat
import numpy as np
import pytest

from analysis import l2_distance

NOTEBOOK = Path(__file__).resolve().parents[2] / "notebooks" / "fit_real_video.ipynb"
CLIP = ("data", "real", "tal", "tal80_70ms_003_cal_lips.mp4")
CELL_TIMEOUT_S = 900


@pytest.mark.slow
def test_fit_real_video_notebook(shared, tmp_path, monkeypatch):
    clip = shared(*CLIP)  # skips locally / fails under CI=true if the shared data is missing

    results = tmp_path / "results.json"
    monkeypatch.setenv("JAXLIPS_NOTEBOOK_RESULTS", str(results))
    monkeypatch.setenv("JAXLIPS_NOTEBOOK_OUT", str(tmp_path / "out"))
    nb = nbformat.read(NOTEBOOK, as_version=4)
    # the notebook as it is, with its own parameters: the test's looser tolerance of earlier sessions (3e-2, for
    # time) ended in a poorer minimum after the lips method's change b0d089d (loss 1.62, non-sticky only 1.18x
    # further; 1e-2 and 3 starts: 0.437, 2.25x)
    assert "TOLERANCE =" in nb.cells[1].source and "STARTS = 3" in nb.cells[1].source
    client = nbclient.NotebookClient(
        nb, timeout=CELL_TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    )
    try:
        client.execute()
    finally:  # keep the executed notebook for a look at a failure
        nbformat.write(nb, tmp_path / "fit_real_video.executed.ipynb")

    assert results.exists(), "the notebook ran but wrote no results"
    r = json.loads(results.read_text())

    # the real clip, not the synthetic fallback
    assert r["real_clip"] is True
    assert Path(r["clip"]).resolve() == clip.resolve()
    start, duration = r["window"]["start_s"], r["window"]["duration_s"]
    assert 0 <= start and 0 < duration and r["window"]["frames"] >= 10

    names = ("glue_strength", "evaporation_rate", "onset", "muscle_gain")
    for n in names:
        assert math.isfinite(r["values"][n]), (n, r["values"])
        assert r["stderr"][n] is not None and math.isfinite(r["stderr"][n]), (n, r["stderr"])
    for n in ("glue_strength", "evaporation_rate", "muscle_gain"):
        assert r["values"][n] > 0, (n, r["values"])
    # a video is fitted as jaxlips fit fits it: the ramp's duration a nuisance of both models, from the presets' 0.25 s
    assert 0 < r["values"]["rise"] < 1 and "rise" in r["nonsticky"]["values"], (r["values"], r["nonsticky"]["values"])

    # the fit converged (optimistix's termination test, or the trust region below the tolerance on θ)
    assert r["converged"] is True, r["sticky"]["message"]
    assert r["nonsticky"]["converged"] is True, r["nonsticky"]["message"]

    # the fit clearly improved on its start
    assert math.isfinite(r["loss"]) and math.isfinite(r["start_loss"])
    assert r["loss"] <= 0.5 * r["start_loss"], (r["start_loss"], r["loss"])

    # sticky beats non-sticky on the summed L2 distance to the video
    sticky, nonsticky = sum(r["l2_sticky"].values()), sum(r["l2_nonsticky"].values())
    assert all(math.isfinite(v) for v in (*r["l2_sticky"].values(), *r["l2_nonsticky"].values()))
    assert sticky < nonsticky, (r["l2_sticky"], r["l2_nonsticky"])
    # and clearly (measured 1.77x with jaxlips fit's model and stages, session 25; the paper ~2.7x; the demo's
    # model fitted with one LM start after b0d089d ended at 1.19x)
    assert nonsticky > 1.5 * sticky, (r["l2_sticky"], r["l2_nonsticky"])
    assert r["l2_ratio_nonsticky_over_sticky"] == pytest.approx(nonsticky / sticky, rel=1e-9)

    # the L2 distances, independently: analysis.l2_distance on the curves the notebook wrote
    table = np.genfromtxt(r["curves_csv"], delimiter=",", names=True)
    assert len(table) == r["window"]["frames"]
    t = table["t"]
    l2 = {kind: {m: l2_distance(t, table[f"{kind}_{m}"], t, table[f"target_{m}"]) for m in ("area", "width", "height")}
          for kind in ("fitted", "nonsticky")}
    for m in ("area", "width", "height"):  # the CSV holds 9 significant digits
        assert r["l2_sticky"][m] == pytest.approx(l2["fitted"][m], rel=1e-6, abs=1e-9), m
        assert r["l2_nonsticky"][m] == pytest.approx(l2["nonsticky"][m], rel=1e-6, abs=1e-9), m
    ratio = sum(l2["nonsticky"].values()) / sum(l2["fitted"].values())
    assert ratio > 1 and r["l2_ratio_nonsticky_over_sticky"] == pytest.approx(ratio, rel=1e-5)
