"""Calibrate the soft opening metrics against what the analysis pipeline measures on hard renders.

The soft metrics (``jaxlips.render.profile_metrics``) are geometric: the gap between the inner lip
contours. The paper's pipeline measures pixels of a rendered (or filmed) mouth after a median blur and a
threshold, so the two differ by a near-constant measurement bias. This script renders smooth-damage runs
of the presets (coarse mesh, the fitting's 1 s muscle ramp and the presets' 0.25 s ramp), extracts their
curves with ``analysis.extract`` on the natural box and fits, per metric, ``measured ≈ a · soft + b`` over
the frames where both see exactly one opening, and prints the median pixel differences that
``fitting.measurement.MEASUREMENT_INSET_PX`` holds.

Run by hand: ``.venv/bin/python benchmarks/calibrate_soft_metrics.py`` (~3 min on 2 cores);
``--quick``: one short run at one size (checks that the script runs). ``--lips``: the inner-lip
method (``analysis``'s default, what ``jaxlips fit`` measures a video with) instead of the threshold.

``--presets`` (~2 min): the inner-lip method against the model the way a fit of a preset video sees
it — videos as ``jaxlips simulate single --video`` renders them (60 fps, hard switch, MP4) at 240 and
480 px, extracted with the auto box, against the fit's own event-law model at the true values
(``fitting.fit_scene(event=True)``; soft metrics as they are, no measurement model, at each visible
gap of ``presets(gaps=...)``), per frame where both see an opening wider than 0.05 W. Measured
(session 23; six pairs, none of ``benchmarks/preset_recovery.py``'s, 312 frames a size), median of
measured − soft in work px (area: per unit width), visible gap 0.5 / 0.4 / 0.35 mm:

    240 px   area −0.89 / −0.89 / −0.89   width +2.29 / −1.01 / −1.02   height −0.13 / −0.11 / −0.11
             width by soft height 0.1–0.2 W: −0.90 / −0.91 / −0.91; 0.2–0.4 W: +2.47 / −1.01 / −1.05
    480 px   area +0.43 / +0.40 / +0.40   width +4.26 / +0.37 / +0.19   height +0.31 / +0.32 / +0.32
             width by soft height 0.1–0.2 W: +0.10 / +0.10 / +0.10; 0.2–0.4 W: +4.40 / +0.83 / +0.76

So with today's 0.5 mm the width's difference depends on how open the mouth is (the inner-lip method
follows a fully open mouth's tapered corners, the model does not): at the truth of preset videos the
model's open mouth measures 0.02 W narrower, 0.01 W lower and 0.006–0.018 W² smaller than the
analysis does (today's insets, LIPS_INSET_PX, are from smooth renders at 30 fps). At 0.4 mm it does not
depend on it. Tried and not kept (session 23): the lips' visible gap 0.4 mm (ramp 0.05 mm, above the
0.3 mm rest gap) and insets the negatives of its medians (240 px 0.89 / 1.01 / 0.11, 480 px −0.40 /
−0.37 / −0.32; a negative inset grows an opening). The loss at the truth of the twelve preset videos of
``benchmarks/preset_recovery.py`` fell 2–30x (0.001–0.016 on ten, 0.024 / 0.046 on (0.14, 40) /
(0.16, 110)), but the fits did not follow: within 5 % in both on 7 of 12 (10 of 12 before), the truth
within 2.5 SE on 9 of 12 (12 of 12): (0.12, 90) −3.5 / −6.0 % (z −0.7 / −3.4), (0.13, 160) +6.0 / +7.4 %
(z +3.6 / +31.8), (0.06, 120) +3.4 / +6.9 % (z +3.2), (0.09, 150) +2.1 / +5.9 %, (0.085, 75) +2.6 / +6.4 %;
passed now (0.07, 50) +0.8 / +4.5 %. The fits end 10–30x above the truth's loss, in one of the cells of a
loss that is piecewise in the parameters at well below 1 % (a column's break crossing a frame time):
on the (0.12, 90) video, along the straight line from the end to the truth in 10 steps of 0.4 % in
glue, the loss went 0.032, 0.059, 0.066, 0.067, 0.061, 0.026, 0.024, 0.064, 0.055, 0.0044, 0.016. On the
(0.085, 75) video with the true nuisances, on a grid of 2 % in glue and 3.3 % in evaporation, the loss
smoothed over 2 frames has a smooth narrow valley (d log g / d log φ ≈ 0.6; 0.005, 0.001, 0.0003,
0.0013, 0.0072 along it, the truth its lowest point) with a wall of 0.4–0.9 one glue step off it,
where a break no longer happens in the window. A better measurement model makes the truth stand
out; finding its cell is the search's job, and the error bars of a cell (smaller with smaller
residuals) do not cover the distance to it.
"""

from __future__ import annotations

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, ".")
from analysis import extract  # noqa: E402
from fitting import fit_scene  # noqa: E402
from jaxlips import Camera, MouthOutline, mouth_mesh, natural_box, profile_metrics, render_frames, simulate  # noqa: E402

METRICS = ("area", "width", "height")


def soft_and_measured(mesh, outline, scene, duration, fps, mouth_px, method="threshold"):
    """Simulate ``scene``, render it (mouth ``mouth_px`` wide) and extract it on the natural box:
    (soft metrics per frame, the analysis' curves)."""
    pos, dam, _ = simulate(scene, duration).with_rest()
    cam = Camera.around_mouth(mesh, mouth_px)
    box = natural_box(mesh, cam)
    frames = list(render_frames(mesh, pos, dam, cam))
    curves = extract(list(zip(np.arange(len(frames)) / fps, frames)), box=box, fps=fps, check_mouth=False,
                     method=method)
    soft = jax.jit(jax.vmap(lambda x, d: profile_metrics(outline, x, d)))(jnp.asarray(pos), jnp.asarray(dam))
    return soft, curves


def pairs(mesh, outline, scene, duration, fps, mouth_px, method="threshold"):
    soft, curves = soft_and_measured(mesh, outline, scene, duration, fps, mouth_px, method)
    keep = (np.asarray(curves.count) == 1) & (np.asarray(soft["count"]) == 1)
    out = {m: (np.asarray(soft[m])[keep], np.asarray(getattr(curves, m))[keep]) for m in METRICS}
    out["work_width"] = float(curves.info["work_width"])
    return out


PRESET_PAIRS = ((0.08, 70.0), (0.1, 120.0), (0.15, 60.0), (0.065, 90.0), (0.11, 45.0), (0.09, 190.0))


def presets(gaps=(5e-4, 4e-4, 3.5e-4), sizes=(240, 480)):
    """The ``--presets`` calibration (see the module docstring)."""
    import subprocess
    import tempfile
    from pathlib import Path

    from fitting import Target, make_problem, simulated_curves, unknowns
    from fitting.problem import VIDEO_NAMES

    scene = fit_scene("single", mouth_mesh("coarse"), fps=60.0, rise=0.25, event=True)
    root = Path(tempfile.mkdtemp(prefix="calibrate_presets_"))
    for px in sizes:
        diffs = {gap: {m: [] for m in METRICS} | {"soft_height": []} for gap in gaps}
        for g, phi in PRESET_PAIRS:
            video = root / f"{px}_{g:g}_{phi:g}" / "v.mp4"
            subprocess.run([sys.executable, "-m", "jaxlips.cli", "simulate", "single", "--resolution", "coarse",
                            "--glue-strength", str(g), "--evaporation-rate", str(phi), "--mouth-px", str(px),
                            "--video", str(video), "--out", str(video.parent / "sim")], check=True, capture_output=True)
            target = Target.from_curves(extract(video, box="auto", method="lips"), source=str(video)).window(0.0, 1.0)
            truth = {"glue_strength": g, "evaporation_rate": phi, "onset": 0.0, "muscle_gain": 80.0, "rise": 0.25}
            for gap in gaps:
                p = make_problem(scene, target, VIDEO_NAMES, origin=-0.2, measurement=False, visible_gap=gap,
                                 tau=min(1e-4, (gap - 3e-4) / 2))
                t, c = simulated_curves(p, unknowns(p, truth))
                soft = np.stack([np.interp(target.t, np.asarray(t), np.asarray(x)) for x in c[:3]])
                keep = (soft[1] > 0.05) & (target.values[1] > 0.05)
                d = (target.values - soft)[:, keep] * target.work_width
                d[0] /= soft[1, keep]
                for i, m in enumerate(METRICS):
                    diffs[gap][m].append(d[i])
                diffs[gap]["soft_height"].append(soft[2, keep])
        for gap in gaps:
            h = np.concatenate(diffs[gap]["soft_height"])
            med = {m: np.median(np.concatenate(diffs[gap][m])) for m in METRICS}
            w = np.concatenate(diffs[gap]["width"])
            by = [f"{np.median(w[(h >= lo) & (h < hi)]):+.2f}" if np.any((h >= lo) & (h < hi)) else "-"
                  for lo, hi in ((0.1, 0.2), (0.2, 0.4))]
            print(f"mouth {px} px, visible gap {gap * 1e3:.2f} mm ({len(h)} frames): measured - soft median "
                  + ", ".join(f"{m} {v:+.2f}" for m, v in med.items())
                  + f" work px; width by soft height 0.1-0.2 / 0.2-0.4 W: {by[0]} / {by[1]}", flush=True)


def main():
    if "--presets" in sys.argv[1:]:
        return presets()
    mesh = mouth_mesh("coarse")
    outline = MouthOutline.of(mesh)
    fps = 30.0
    runs = [
        ("single", 1.0, {"evaporation_rate": 100.0}, 0.8),
        ("single", 1.0, {"evaporation_rate": 50.0, "glue_strength": 0.1}, 0.9),
        ("single", 0.25, {}, 0.4),
        ("nonsticky", 1.0, {}, 0.6),
        ("double", 1.0, {}, 0.8),
    ]
    sizes = (240, 480)
    method = "lips" if "--lips" in sys.argv[1:] else "threshold"
    print(f"analysis method: {method}")
    if "--quick" in sys.argv[1:]:
        runs, sizes = [("single", 0.25, {}, 0.4)], (240,)
    data = {m: ([], []) for m in METRICS}
    px_diff = {m: [] for m in METRICS}  # measured − soft in processing pixels (area: per unit width)
    for px in sizes:
        for name, rise, kw, dur in runs:
            t0 = time.perf_counter()
            scene = fit_scene(name, mesh, fps=fps, rise=rise, **kw)
            p = pairs(mesh, outline, scene, dur, fps, px, method)
            ww = p["work_width"]
            for m in METRICS:
                data[m][0].append(p[m][0])
                data[m][1].append(p[m][1])
                d = (p[m][1] - p[m][0]) * ww
                px_diff[m].append(d / p["width"][0] if m == "area" else d)
            n = len(p["area"][0])
            print(f"{name:9s} rise {rise:4.2f} {kw} mouth {px} px: {n} frames ({time.perf_counter() - t0:.0f} s); "
                  + ", ".join(f"{m} measured/soft {np.median(p[m][1] / np.maximum(p[m][0], 1e-9)):.3f}" for m in METRICS),
                  flush=True)
    out = {}
    for m in METRICS:
        s, y = np.concatenate(data[m][0]), np.concatenate(data[m][1])
        a, b = np.polyfit(s, y, 1)
        r = y - (a * s + b)
        r0 = y - s
        out[m] = (float(a), float(b))
        print(f"{m:6s}: measured = {a:.4f} * soft {b:+.5f}   rms before {np.sqrt(np.mean(r0**2)):.5f} "
              f"after {np.sqrt(np.mean(r**2)):.5f} ({len(s)} frames)")
    for m in METRICS:
        d = np.concatenate(px_diff[m])
        q = np.percentile(d, [25, 50, 75])
        what = "(measured - soft) * work_width / soft width" if m == "area" else "(measured - soft) * work_width"
        print(f"{m:6s}: {what}: median {q[1]:+.3f} px, quartiles {q[0]:+.3f} / {q[2]:+.3f}")
    for k, px in enumerate(sizes):  # per mouth size (the runs of one size are consecutive)
        n = len(runs)
        for m in METRICS:
            d = np.concatenate(px_diff[m][k * n:(k + 1) * n])
            if len(d):
                q = np.percentile(d, [25, 50, 75])
                print(f"mouth {px} px, {m:6s}: median {q[1]:+.3f} work px, quartiles {q[0]:+.3f} / {q[2]:+.3f}")
    print("MEASUREMENT = {" + ", ".join(f'"{m}": ({a:.4f}, {b:+.5f})' for m, (a, b) in out.items()) + "}")


if __name__ == "__main__":
    main()
