"""Preset videos fitted back with ``jaxlips fit``'s defaults (issue #14): for each (glue, evaporation)
pair, ``jaxlips simulate single --resolution coarse --glue-strength G --evaporation-rate φ --video``,
then ``jaxlips fit v.mp4 --box auto --scenario single --no-nonsticky``; prints each fit against the
truth, and the loss at the truth under the fit's own model (is a miss the optimiser's or the model's?).

Run by hand: ``.venv/bin/python benchmarks/preset_recovery.py [--pairs 0.1,60 0.06,120 ...] [--out DIR]``
(~2 min a pair on 2 cores). Measured (this stop's code, float32, 2 vCPUs):

    true (g, φ)    glue                      evaporation /s          loss: fit / at the truth
    0.10,  60      0.1023 ± 0.0041 (+2.3 %)   58.5 ± 2.3  (−2.5 %)   0.075 / —
    0.06, 120      0.0617 ± 0.0054 (+2.9 %)  120.4 ± 2.9  (+0.4 %)   0.016 / 0.028
    0.14,  40      0.154 ± 0.011   (+9.7 %)   55.1 ± 5.4  (+38 %)    0.68  / 0.033
    0.05,  80      0.0605 ± 0.012  (+21 %)   169.5 ± 12   (+112 %)   0.031 / 0.026

The error bars above are from before the systematic term's renders used the fitted ``rise`` (they
used 0.25 s); with it (0.06, 120) reads 0.0617 ± 0.0020 and 120.4 ± 1.5, the values unchanged.
The last two end in another basin of the loss (the truth's loss is lower): the start search and LM,
not the measurement, are what is left.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, ".")

DEFAULT_PAIRS = ("0.1,60", "0.06,120", "0.14,40", "0.05,80")


def _run(*args: str) -> None:
    done = subprocess.run([sys.executable, "-m", "jaxlips.cli", *args], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(done.stderr[-2000:])


def truth_loss(video: Path, got: dict, truth: dict) -> float:
    """The loss at the truth (onset 0, the presets' gain and ramp) in the fit's problem for ``video``."""
    from analysis import extract
    from fitting import Target, make_problem, residuals, unknowns
    from fitting.problem import VIDEO_NAMES, fit_scene
    from jaxlips.lips.mesh import mouth_mesh

    target = Target.from_curves(extract(video, box="auto", method="lips"), source=str(video)).window(*got["window"])
    scene = fit_scene("single", mouth_mesh("coarse"), fps=60.0, rise=0.25, event=True)
    problem = make_problem(scene, target, VIDEO_NAMES, origin=got["simulation_start"])
    y = unknowns(problem, {**truth, "onset": 0.0, "muscle_gain": 80.0, "rise": 0.25})
    return 0.5 * float(np.sum(np.asarray(residuals(y, problem), np.float64) ** 2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", nargs="+", default=list(DEFAULT_PAIRS), help="glue,evaporation pairs")
    ap.add_argument("--out", default=None, help="folder for the videos and fits (default a temporary one)")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="preset_recovery_"))
    for pair in args.pairs:
        g, phi = map(float, pair.split(","))
        d = out / pair.replace(",", "_")
        video = d / "v.mp4"
        _run("simulate", "single", "--resolution", "coarse", "--glue-strength", str(g), "--evaporation-rate", str(phi),
             "--video", str(video), "--out", str(d / "sim"))
        _run("fit", str(video), "--box", "auto", "--scenario", "single", "--no-nonsticky", "--out", str(d / "fit"))
        got = json.loads((d / "fit" / "params.json").read_text())
        truth = {"glue_strength": g, "evaporation_rate": phi}
        cells = [f"{got[n]:.4g} ± {got[n + '_stderr']:.2g} ({100 * (got[n] / v - 1):+.1f} %, "
                 f"z {(got[n] - v) / got[n + '_stderr']:+.1f})" for n, v in truth.items()]
        print(f"{g:5.3g}, {phi:5.4g}   glue {cells[0]}   evaporation {cells[1]}   loss: fit {got['loss']:.3g} / at the "
              f"truth {truth_loss(video, got, truth):.3g}", flush=True)


if __name__ == "__main__":
    main()
