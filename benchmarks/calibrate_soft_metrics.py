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


def main():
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
