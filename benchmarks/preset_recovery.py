"""Preset videos fitted back with ``jaxlips fit``'s defaults (issue #14): for each (glue, evaporation)
pair, ``jaxlips simulate single --resolution coarse --glue-strength G --evaporation-rate φ --video``,
then ``jaxlips fit v.mp4 --box auto --scenario single --no-nonsticky``; prints each fit against the
truth, and the loss at the truth under the fit's own model (is a miss the optimiser's or the model's?).

Run by hand: ``.venv/bin/python benchmarks/preset_recovery.py [--pairs 0.1,60 0.06,120 ...] [--out DIR]``
(~2–5 min a pair on 2 cores).

Session 19, the start search realigning every grid point's onset (fitting.orchestrate.fit's
``realign``), against the code before it, side by side on one XLA thread each (``jaxlips fit`` as
above, two fits at a time on the 2 vCPUs; error %, z):

    true (g, φ)    grid at one onset (before)           every grid point aligned (now)
    0.10,  60      +2.3 / +0.2   (z +1.7 / +0.2)        +2.3 / +0.2   (z +1.7 / +0.2)
    0.06, 120      +2.2 / −0.7   (z +0.6 / −0.2)        +4.9 / +4.5   (z +0.9 / +2.3)
    0.14,  40      +2.6 / −0.0                          +1.6 / −1.4   (z +0.4 / −0.1)
    0.05,  80      +2.6 / −0.6   (z +0.5 / −0.2)        −7.1 / −14.5  (z −0.3 / −0.3)   miss
    0.12,  90      +1.7 / −1.6   (z +0.5 / −0.4)        +3.3 / +4.3   (z +0.6 / +1.7)
    0.09, 150      −7.5 / −9.5   miss                   +2.0 / −0.2   (z +0.3 / −0.0)
    0.16, 110      +3.2 / −0.4   (z +1.3 / −0.2)        +3.2 / −0.4   (z +1.3 / −0.2)
    0.085, 75      +3.1 / +0.4   (z +0.9 / +0.1)        +3.1 / +0.4   (z +0.9 / +0.1)
    0.11,  30      −0.7 / +3.9   (z −0.0 / +0.0)        +2.8 / −1.0   (z +0.2 / −0.0)
    0.07,  50      −9.5 / −15.8  (z −0.6 / −0.6) miss   −6.2 / −17.5  (z −0.9 / −1.3)   miss
    0.13, 160      +37 / +24     (z +1.6 / +1.5) miss   +9.0 / +7.7   (z +1.5 / +1.0)   miss
    0.045, 200     +29 / +6.6    (z +2.7 / +2.8) miss   +0.8 / −1.2   (z +0.1 / −0.5)

Within 5 % in both: 8 → 9 of 12; the truth within 2.5 SE: 11 → 12 of 12. The fit losses of the
misses fell ((0.13, 160) 0.119 → 0.040, (0.07, 50) 0.073 → 0.034); that of (0.05, 80) rose, 0.016 →
0.024, and (0.12, 90)'s 0.018 → 0.067: the aligned grid chose other LM starts there. The rows of
(0.12, 90) and (0.14, 40) "before" are the test's figures of that code.

Session 22 (444af07, with the measurement model's slit gate, nearly off for these 480 px inner-lip
measurements), the three misses rerun: (0.05, 80) +2.6 / −0.4 (z +0.3 / −0.2), fit loss 0.0162, within
5 % again; (0.07, 50) −9.2 / −20.9 (z −1.3 / −1.6), fit 0.098 against 0.025 at the truth; (0.13, 160)
+9.0 / +7.7, unchanged.

Session 24 (100c0c5: the lips method's corner taper and teeth bridges of b0d089d, nothing in the fit
changed), all twelve, six at a time on each core (one XLA thread each; error %, z):

    0.10,  60   -0.8 / -4.2  (z -0.2 / -1.0)        0.16, 110   +2.2 / -0.2  (z +0.5 / -0.1)
    0.06, 120   +2.6 / -0.3  (z +0.4 / -0.2)        0.085, 75   +2.7 / -0.1  (z +0.4 / -0.0)
    0.14,  40   +2.5 / +1.6  (z +0.2 / +0.0)        0.11,  30   +2.2 / -0.5  (z +0.2 / -0.0)
    0.05,  80   -1.9 / -1.5  (z -0.4 / -1.1)        0.07,  50   -12.1 / -24.7 (z -1.0 / -1.0)  miss
    0.12,  90   +1.1 / +1.7  (z +0.4 / +0.4)        0.13, 160   +11.2 / +8.7  (z +1.0 / +5.2)  miss
    0.09, 150   +14.5 / +19.6 (z +3.1 / +8.7) miss  0.045, 200  +2.1 / -0.6  (z +0.6 / -0.4)

Within 5 % in both: 9 of 12 (10 before); the truth within 2.5 SE: 10 of 12 (12 before): (0.09, 150),
+2.0 / -0.2 until then, now ends in another basin (fit loss 0.043 against 0.026 at the truth), and
(0.13, 160)'s evaporation error bar shrank to 2.7 /s (z +5.2). Every miss ends above the truth's loss:
the optimiser's, not the model's. The analysis change is kept for what it does on real video (issue
#11; the README's TaL fit: loss 0.198 -> 0.151, both parameters determined); the coverage study
(``coverage_study.py``) was not rerun after it and is the measure to look at next.

Session 23, why the misses stay (measured on this script's videos, coarse mesh, float32):
- The measurement model's bias is not the cause. At the truth the model's open mouth measured 0.02 W
  narrower, ~0.01 W lower and 0.006–0.018 W² smaller than the analysis did, on every video
  (``benchmarks/calibrate_soft_metrics.py --presets``). A model without that bias (the lips' visible gap
  0.4 mm, insets from those renders) lowered the loss at the truth 2–30x, to 0.001–0.016 on ten pairs,
  but then 7 of 12 came back within 5 % and 9 of 12 within 2.5 SE (this script, all twelve; its
  docstring there has the table); with the polish on curves smoothed over 2 frames instead of 1 as
  well, four of the misses run: no better. Not kept.
- The loss is discontinuous in the parameters, from the physics' breaking rule itself. Along the
  straight line from the (0.12, 90) fit's end to the truth, in steps of 0.17 % in glue, the loss jumps by
  up to 50 % between neighbours, also at 8 samples a frame averaged over the frame (a camera's exposure
  instead of an instant: 0.0458 → 0.0700 between two neighbours, the same as sampled at the frame
  instant). Between those two points 8 of the 24 saliva columns break at other times, 4 of them by
  79–94 ms (38 and 45 sub-frames of 1/480 s), not by a step: a column whose stretch runs just below its
  threshold while the evaporation lowers it breaks at the first touch, so a small change of the
  parameters moves its break from one near-touch to a later one (a first-passage time, discontinuous
  where the stretch is tangent to the threshold). No smoothing of the curves over time removes that; a
  breaking law smooth in the parameters (a damage rate rather than a first passage) would, and the
  fit would then not be the presets' hard switch.
- Tried against that, on these videos (HEAD's measurement model), none kept:
  - more LM starts from the search (``jaxlips fit --starts 5``, all twelve): the same ends on every
    miss ((0.07, 50) −9.2 / −20.9 %, (0.13, 160) +9.0 / +7.7 %), the passes within 1 % of their own
    (in the 12 of 12 within 2.5 SE), 10–20 % more time;
  - LM alone from a start 7 % from the truth (the (0.07, 50) video, ``--no-search --start
    glue_strength=0.0654,evaporation_rate=45`` and ``…=54.9``): ends at +5.2 / +12 % (loss 0.084) and
    −2.7 / +11.9 % (0.131), the truth's loss 0.025: no start rule reaches the truth's cell;
  - a breaking rate in the fit's scene instead of the event law, (1 − d) ← (1 − d)·exp(−softplus(e/ε))
    each step (e the stretch excess), along the (0.12, 90) line above (21 points, loss at the truth):
    ε = 1e-3 smooth (0.371 … 0.412) but 15x the event law's loss at the truth (0.027), ε = 3e-4
    0.147 and still rugged, ε = 1e-4 0.046 and as rugged as the event law (0.087 → 0.055 → 0.074
    between neighbours). Below ε ~ 1e-3 it does not smooth, above it it is another model.

Measured (session 17, at the polish of :func:`fitting.orchestrate.fit`,
the valley search; this script as it is, one pair per run, float32, 2 vCPUs; error as
fitted / true − 1, z = error / reported SE, "loss at the truth" with the presets' nuisances; nine
of the rows were measured with the scan tried below, which found nothing lower on them, so that their
fits are the same without it; (0.09, 150), (0.11, 30) and (0.07, 50) were measured again without it):

    true (g, φ)    glue                      evaporation            fit loss / at the truth
    pairs the polish was built on (their misses before it, session 14, below):
    0.10,  60      0.1023 ± 0.0012 (+2.3 %, z +1.9)   60.14 ± 0.56 (+0.2 %, z +0.2)   0.031 / 0.072
    0.06, 120      0.0613 ± 0.0022 (+2.2 %, z +0.6)   119.2 ± 4.1 (−0.7 %, z −0.2)    0.014 / 0.030
    0.14,  40      0.1437 ± 0.0076 (+2.6 %, z +0.5)   40.0 ± 7.1 (0.0 %, z 0.0)       0.022 / 0.043
    0.05,  80      0.0513 ± 0.0019 (+2.6 %, z +0.7)   79.5 ± 1.9 (−0.6 %, z −0.3)     0.016 / 0.026
    0.12,  90      0.1220 ± 0.0042 (+1.7 %, z +0.5)   88.6 ± 3.4 (−1.6 %, z −0.4)     0.018 / 0.027
    0.09, 150      0.0833 ± 0.013 (−7.5 %, z −0.5)    135.7 ± 12 (−9.5 %, z −1.1)     0.047 / 0.026
    held out (rendered for this, never looked at while building it):
    0.16, 110      0.1652 ± 0.0041 (+3.2 %, z +1.3)   109.5 ± 2.3 (−0.4 %, z −0.2)    0.045 / 0.051
    0.085, 75      0.0877 ± 0.0031 (+3.1 %, z +0.9)   75.3 ± 2.6 (+0.4 %, z +0.1)     0.014 / 0.022
    0.11,  30      0.1093 ± 0.018 (−0.7 %, z 0.0)     31.2 ± 38 (+3.9 %, z 0.0)       0.059 / 0.019
    0.07,  50      0.0634 ± 0.010 (−9.5 %, z −0.6)    42.1 ± 14 (−16 %, z −0.6)       0.073 / 0.025
    0.13, 160      0.178 ± 0.032 (+37 %, z +1.5)      198 ± 27 (+24 %, z +1.4)        0.119 / 0.030
    0.045, 200     0.064 ± 0.018 (+42 %, z +1.0)      288 ± 40 (+44 %, z +2.2)        0.044 / 0.038

Both within 5 %: 5 of the 6 pairs it was built on, 3 of the 6 held out; the truth within 2.5 SE in
both: 12 of 12 (the largest |z|: 2.2). On every miss the loss at the truth is below the fit's: the fit ends in another
local minimum. Why the polish cannot reach those (measured from the ends of (0.09, 150), (0.07, 50)
and (0.13, 160)): with the end's nuisances held, the best glue for each evaporation rate within
±0.3 in log (a profile, 313 simulations) is nowhere lower than the end; at the true glue and
evaporation with the end's gain and ramp, (0.09, 150) has loss 0.041 against the end's 0.038, and
0.026 with the presets' (the basin of the truth needs the gain and ramp to move with the two). Along
the evaporation rate at the start's nuisances the profile of (0.09, 150) is 0.107, 0.025, 0.057 at
134, 150, 169 /s: basins ~10 % apart. Search and scan repeated while a round lowers the loss (at
most 3 rounds, tried and not kept, as it adds a round of simulations to every fit whose first round
moved): (0.09, 150) −4.2 % / −6.6 % (z −1.0 / −1.7, loss 0.028), (0.07, 50) unchanged. A scan
after the search along the valley's direction at the end (a quadratic's flattest direction on a 3x3
stencil, then 72 points along it, ±0.3 in log evaporation, ±0.01 across), tried and not kept: it
changed no pass into a miss or back on the nine pairs where it found nothing lower, and where it did,
lowered the loss but not the error: (0.09, 150) −5.6 % / −7.2 % with z −5.8 (loss 0.038), (0.11, 30)
−0.3 % / +6.5 % (0.052), (0.07, 50) −9.9 % / −18 % (0.054); 81 simulations a fit.

Before the polish (session 14: the onset-realigned LM starts, refining ends within 1.5x of the best;
fits without the systematic term and the non-sticky comparison, so no error bars here):

    true (g, φ)    glue      evaporation   fine loss   (session 13's code: glue / evaporation)
    0.10,  60      −2.0 %    −8.0 %        0.126       +2.3 % / −2.5 %   (loss 0.075)
    0.06, 120      +2.9 %    +0.4 %        0.016       +2.9 % / +0.4 %
    0.14,  40      +6.4 %    +8.4 %        0.138       +9.7 % / +38 %    (loss 0.66; at the truth 0.033)
    0.05,  80      +3.3 %    +34 %         0.036       +21 % / +112 %    (at the truth 0.026)
    0.09, 150      −3.3 %    −10.3 %       0.038       −3.3 % / −10.3 % (this session's rule without realignment)
    0.12,  90      +3.0 %    +0.5 %        0.020       +5.4 % / +17 %    (the same, loss 0.236)

Session 13 (its own code, with error bars): (0.10, 60) 0.1023 ± 0.0041, 58.5 ± 2.3; (0.06, 120)
0.0617 ± 0.0020, 120.4 ± 1.5. The misses end in nearby local minima of a loss that is rugged below
~1 % of a parameter (``benchmarks/event_jacobian.py``); on (0.05, 80) the truth's loss is lower
than the end's, on (0.1, 60) the end's is the higher of the two rules'.

How fragile a pass is (session 15, the (0.06, 120) video of ``tests/fitting/test_preset_video_fit.py``,
fits with ``--box 42,0,476,288 --no-systematic``): the same video rendered once more with the saliva's
front face drawn by its stretch (a dark crease at rest; a change tried in ``jaxlips/render/painter.py``
and not kept) measured within 1e-4 W² in area and 0 in width and height, frame by frame; the fit came
back at glue 0.0698, evaporation 122.8 (+16 %, +2.3 %; loss 0.057) against 0.0617, 120.4 (loss
0.016). The two fits part in the coarse stage: from the same three starts, the first LM run ended at
(0.067, 125) on one and at (0.077, 185) on the other, so the refined ends differ, and the refining
stages then rejected every step from (0.0698, 122.8). Refining every end within 10x (the rule before
:data:`fitting.orchestrate.REFINE_STAGE_RATIO`): 0.0617 and 0.0741 (+24 %, evaporation 187). A
coarse stage over 4 frames, refined over 2, 1 and 0.5: 0.0615 / 119.1 and 0.0658 / 128.8 (+9.6 %,
+7.3 %). So whether a clip passes within 5 % turns on perturbations far below what any camera
measures: the misses above are of the same kind, and the error bars do not include them.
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
