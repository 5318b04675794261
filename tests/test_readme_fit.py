"""The README's "Fitting a video" example, run as printed on the TaL clip (issue #14's must-hold).

Its own module, as the suite hands whole modules to its workers: it is one of the long ones, a full
fit with the systematic term, the non-sticky comparison and the fitted video (``LONG_MODULES`` in
conftest). The one change to the printed command is the video: ``my_mouth.mp4`` becomes the TaL clip.
"""

from __future__ import annotations

import json
import math
import re
import shlex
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
def test_the_readme_fit_example_runs_on_the_tal_clip(shared, monkeypatch, tmp_path, capsys):
    from jaxlips.cli import main

    clip = shared(*CLIP)
    args = shlex.split(_fit_example())[1:]
    args[args.index("my_mouth.mp4")] = str(clip)
    monkeypatch.chdir(tmp_path)
    assert main(args) == 0, capsys.readouterr().err[-3000:]
    out = tmp_path / args[args.index("--out") + 1]
    for f in ("params.json", "curves.csv", "fit.png", "fitted.mp4"):
        assert (out / f).stat().st_size > 0, f
    p = json.loads((out / "params.json").read_text())
    assert p["converged"] is True, p.get("message")
    for n in ("glue_strength", "evaporation_rate", "onset", "muscle_gain"):
        assert math.isfinite(p[n]), (n, p[n])
        assert p[n + "_stderr"] is not None and math.isfinite(p[n + "_stderr"]) and p[n + "_stderr"] > 0, n
    assert p["window"] == pytest.approx([1.2, 0.8])  # (start, duration): --from 1.2 --duration 0.8
    header = (out / "curves.csv").read_text().splitlines()[0]
    assert {"t", "target_area", "fitted_area", "nonsticky_area"} <= set(header.split(","))
