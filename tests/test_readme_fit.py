"""The README's "Fitting a video" example, run as printed on the TaL clip (issue #14's must-hold).

Its own module, as the suite hands whole modules to its workers: it is one of the long ones, a full
fit with the systematic term, the non-sticky comparison and the fitted video (``LONG_MODULES`` in
conftest). The one change to the printed command is the video: ``my_mouth.mp4`` becomes the TaL clip.
It runs as a user runs it, in a process of its own (float32 without this suite's 64-bit mode, under
which LM's arithmetic differs: in-process the README's earlier example, a window starting open at 1.2 s,
ended at glue 0.043, loss 4.20, against 0.145, 3.18). Under the suite's workers the process inherits
their one XLA thread (conftest), as the figures in the README's note on this example say.
"""

from __future__ import annotations

import json
import math
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
CLIP = ("data", "real", "tal", "tal80_70ms_003_cal_lips.mp4")


def _fit_example() -> str:
    text = README.read_text()
    section = text[text.index("## Fitting a video"):]
    block = re.search(r"```\n(.*?)```", section, flags=re.S).group(1).strip()
    assert block.startswith("jaxlips fit my_mouth.mp4 ") and "\n" not in block, block
    return block


@pytest.mark.slow
def test_the_readme_fit_example_runs_on_the_tal_clip(shared, tmp_path):
    clip = shared(*CLIP)
    args = shlex.split(_fit_example())[1:]
    args[args.index("my_mouth.mp4")] = str(clip)
    done = subprocess.run([sys.executable, "-m", "jaxlips.cli", *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path / args[args.index("--out") + 1]
    for f in ("params.json", "curves.csv", "fit.png", "fitted.mp4"):
        assert (out / f).stat().st_size > 0, f
    p = json.loads((out / "params.json").read_text())
    assert p["converged"] is True, p.get("message")
    for n in ("glue_strength", "evaporation_rate", "onset", "muscle_gain"):
        assert math.isfinite(p[n]), (n, p[n])
        assert p[n + "_stderr"] is not None and math.isfinite(p[n + "_stderr"]) and p[n + "_stderr"] > 0, n
    # one opening: the summary names the saliva parameters undetermined exactly when their error bars
    # exceed their values (as they do on this window, the README says), and then gives the
    # combination g * phi^k that the clip fixes, to well within its value; the end is polished
    loose = sorted(n for n in ("glue_strength", "evaporation_rate") if p[n + "_stderr"] >= p[n])
    assert sorted(n for n in p["identifiability"]["undetermined"] if n in ("glue_strength", "evaporation_rate")) == loose
    assert ("not determined by this clip" in done.stdout) == bool(loose or p["identifiability"]["undetermined"])
    if len(loose) == 2:
        pair = next(d for d in p["identifiability"]["degenerate"]
                    if set(d["parameters"]) == {"glue_strength", "evaporation_rate"})
        assert 0 < pair["combination"]["relative_stderr"] < 0.25, pair
        assert "the clip fixes glue_strength * evaporation_rate^" in done.stdout
    assert p["polish"][0]["step"] == "search", p["polish"]
    assert p["window"] == pytest.approx([0.0, 0.45])  # (start, duration): --from 0 --duration 0.45
    # the sticky mouth follows the video better than the best non-sticky one, summed over the metrics
    assert sum(p["l2_fitted"].values()) < sum(p["nonsticky"]["l2"].values()), (p["l2_fitted"], p["nonsticky"])
    header = (out / "curves.csv").read_text().splitlines()[0]
    assert {"t", "target_area", "fitted_area", "nonsticky_area"} <= set(header.split(","))
