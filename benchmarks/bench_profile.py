"""Glue-profile recovery (issue #16, run by hand): render a clip with a known glue profile, extract
it with OpenCV and fit the profile, from 2× off in glue strength and evaporation rate.

    .venv/bin/python benchmarks/bench_profile.py --height 0      # uniform glue: the fit must be flat
    .venv/bin/python benchmarks/bench_profile.py --height 1.0 --sigma 0.25 --coefficients 5

The truth: g(x) = g0 (1 + height · exp(−(x − centre)² / 2σ²)) along the mouth line (x in half-widths,
corner to corner), scaled so that its mean over the glued part is the glue strength (``--glue``,
default 0.08); evaporation 100 /s; the fit's scene (smooth damage; the uniform 1 s ramp, or with
``--activation double`` the double preset's two-stage pull, in the clip and the fit alike), coarse
mouth, 60 fps, ``--duration`` s. Reported:
the fitted g(x) against the truth, the bump's height (peak over the mean at |x| ≥ 0.8, less one), its
position, max/min, and the two saliva parameters.

Measured (2-vCPU CPU, session 12, float32):

* ``--height 0 --coefficients 4`` (through ``jaxlips fit --glue-profile 4``, the built-in demo's clip):
  g(x) 0.0800–0.0809, max/min 1.011 (issue: ≤ 1.2); glue +0.5 %, evaporation +0.2 %; 117 s.
* ``--height 1.0 --sigma 0.25 --coefficients 5``: the peak at x = 0.00 (true 0.00), its height 1.70
  against 0.995 (+71 %; issue: within 10 %), glue strength 0.112 for 0.08 and evaporation 146 for
  100 /s, loss 0.066; 106 s. A bump of +100 % did not part the sides first under this ramp (one opening
  from frame 32), so the count carried no signal: not recovered.
* ``--height 3 --sigma 0.15 --coefficients 5``: one opening from frame 33 again; the fit came back
  nearly flat (height 0.33 against 3.0, peak at 0.00), glue strength 0.161 for 0.08 and evaporation
  135 for 100 /s; 97 s. The side coefficients' standard errors (± 15 in log glue) say the clip does
  not determine them.
* ``--height 2.75 --sigma 0.2 --coefficients 7 --activation double --duration 0.85 --glue 0.135``
  (sides 0.081, centre 0.303, about the double preset's 0.08 / 0.3): under the fit's smooth damage
  the clip showed two openings on one frame only (28), where the preset's hard switch holds them ~30
  frames; the fit put the peak at 0.00 but 1.48 high against 2.75 (−46 %), with glue strength 0.41 for
  0.135 and evaporation 188 for 100 /s (the two scale together: g·s(M(t)) at the breaks); 131 s.

With ``--event`` (session 15: the clip and the fit break by the hard switch's event law, as a video
fit does, refined over 1 and 0.5 frames), the same two clips:

* ``--height 1.0 --sigma 0.25 --coefficients 5 --event``: two openings on one frame (24), then one;
  the fit nearly flat and off-centre: height 0.169 against 0.995 (−83 %), peak at +0.30, max/min
  1.26, glue 0.0692 for 0.08 (−13 %), evaporation 99.9; 188 s.
* ``--height 2.75 --sigma 0.2 --coefficients 7 --activation double --duration 0.85 --glue 0.135
  --event``: two openings on frames 13–29 (17 frames; one frame under the smooth damage), yet the
  fit came back 0.263 high against 2.749 (−90 %), peak at −0.45, glue 0.153 for 0.135, evaporation
  129 for 100; the profile coefficients' standard errors ±0.3–0.6 in log glue; 167 s.

So the event law gives the count its signal, but the fit does not follow it: the profile's
coefficients end within ±0.2 (log glue) of the flat start, where the truth's centre lies 1.3 above
its sides. A likely reason, not measured here: the count rows' forward-mode Jacobian through the
event law is no better than the other rows' (``benchmarks/event_jacobian.py``). Not recovered
either way.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--height", type=float, default=1.0, help="the bump's height over the base (0: uniform)")
    ap.add_argument("--sigma", type=float, default=0.25, help="the bump's width σ (half-widths)")
    ap.add_argument("--centre", type=float, default=0.0, help="the bump's centre (half-widths, -1 to 1)")
    ap.add_argument("--coefficients", type=int, default=5, help="the fitted profile's coefficients")
    ap.add_argument("--activation", choices=("ramp", "double"), default="ramp",
                    help="the muscles of the clip and of the fit: the fit's 1 s ramp, or the double preset's "
                         "two-stage pull (jaxlips.lips.presets.DOUBLE_ACTIVATION)")
    ap.add_argument("--duration", type=float, default=0.8, help="the clip (s)")
    ap.add_argument("--glue", type=float, default=0.08, help="the true glue strength (the profile's mean)")
    ap.add_argument("--event", action="store_true",
                    help="break the saliva by the hard switch's event law in the clip and the fit (what a video "
                         "fit uses; the LM refining stages fitting.orchestrate.REFINE_BLURS), not the smooth damage")
    a = ap.parse_args(argv)

    from fitting.orchestrate import REFINE_BLURS, fit
    from fitting.problem import COUNT_WEIGHT, fit_scene, make_problem
    from fitting.profile import profile_report
    from fitting.synthetic import synthetic_video
    from jaxlips.lips.presets import DOUBLE_ACTIVATION

    activation = DOUBLE_ACTIVATION if a.activation == "double" else None

    x = np.linspace(-1.0, 1.0, 81)
    g = 0.08 * (1.0 + a.height * np.exp(-0.5 * ((x - a.centre) / a.sigma) ** 2))
    truth = {"glue_strength": a.glue, "evaporation_rate": 100.0}
    t0 = time.perf_counter()
    sv = synthetic_video(truth=truth, glue_profile=(x, g), duration=a.duration, activation=activation, event=a.event)
    print("openings per frame:", "".join(map(str, np.asarray(sv.curves.count))), flush=True)
    n = int(a.coefficients)
    scene = fit_scene("single", sv.mesh, fps=sv.fps, activation=activation, event=a.event).with_glue_profile(n)
    names = ("glue_strength", "evaporation_rate", "muscle_gain", "glue_profile")
    problem = make_problem(scene, sv.target, names, count_weight=COUNT_WEIGHT)
    start = {"glue_strength": 2.0 * a.glue, "evaporation_rate": 200.0, "muscle_gain": float(scene.muscles.gain),
             "glue_profile": np.zeros(n)}
    r = fit(problem, start, progress=True, refine=REFINE_BLURS if a.event else ())
    rep = profile_report(problem, r)
    gx, gg = np.asarray(rep["x"]), np.asarray(rep["g"])
    gt = np.interp(gx, x, g)
    gt = gt * a.glue / gt.mean()  # the clip's glue: the table scaled to the glue strength (close to its mean)
    edge = np.abs(gx) >= 0.8
    hf, ht = gg.max() / gg[edge].mean() - 1.0, gt.max() / gt[edge].mean() - 1.0
    print(r.summary())
    print("x      " + " ".join(f"{v:+.2f}" for v in gx[::4]))
    print("true   " + " ".join(f"{v:.3f}" for v in gt[::4]))
    print("fitted " + " ".join(f"{v:.3f}" for v in gg[::4]))
    rel = f" ({100 * (hf / ht - 1):+.1f} %)" if ht > 0 else ""
    print(f"bump height {hf:.3f} against {ht:.3f}{rel}; peak at {gx[gg.argmax()]:+.2f} (true {a.centre:+.2f}); "
          f"max/min {gg.max() / gg.min():.3f}; glue {r.values['glue_strength']:.4g}, evaporation "
          f"{r.values['evaporation_rate']:.4g} (true {a.glue:g}, 100); {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
