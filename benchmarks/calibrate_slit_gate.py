"""Calibrate the measurement model's slit gate: how a closing (or just opening) slit disappears from
what the analysis measures (run by hand).

The analysis' median blur erases an opening a few pixels high, while the soft metrics keep its width
until the gap is below the visible gap: at every closure of a whole clip the model saw a slit ~0.3 W
wide where the video showed closed lips (one frame per closure, most of the loss at the truth of a
synthetic whole clip). This script renders open/close cycles (the fitting scene's smooth damage, the
coarse mesh, 120 fps so that the transitions are sampled densely; sticky and non-sticky), extracts
them with ``analysis.extract`` on the natural box, and over the frames where the model (soft metrics
through the insets of :func:`fitting.measurement.measured`, no gate) sees one opening less than
:data:`MAX_PX` work px high, fits the gate ``g(h)`` of :func:`fitting.measurement.slit_gate` to the
ratio measured width / model width (0 where the analysis sees nothing), by least squares over
(H₀, S). Prints the fit per method and mouth size and all together.

    .venv/bin/python benchmarks/calibrate_slit_gate.py [--method threshold|lips] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time

import jax.numpy as jnp
import numpy as np

sys.path.insert(0, ".")
sys.path.insert(0, "benchmarks")
from calibrate_soft_metrics import soft_and_measured  # noqa: E402
from fitting import fit_scene  # noqa: E402
from fitting.measurement import inset_px, measured, slit_gate  # noqa: E402
from jaxlips import MouthOutline, mouth_mesh  # noqa: E402

#: frames whose model height (work px) is below this enter the fit
MAX_PX = 10.0
#: open/close cycles of a(t) rows (s, activation): two pulls of different strength and speed
CYCLES = ((0.0, 0.1, 0.3, 0.45, 0.65, 0.8, 0.9, 1.2, 1.55), (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.8, 0.8, 0.0))


def frames_of(mesh, scene, duration, fps, mouth_px, method):
    soft, curves = soft_and_measured(mesh, MouthOutline.of(mesh), scene, duration, fps, mouth_px, method)
    ww = float(curves.info["work_width"])
    model = np.asarray(measured(jnp.stack([soft["area"], soft["width"], soft["height"]]), ww,
                                jnp.asarray(inset_px(method, mouth_px))))
    h_px = model[2] * ww
    keep = (np.asarray(soft["count"]) >= 1) & (model[1] > 0.02) & (h_px < MAX_PX)
    seen = np.where(np.asarray(curves.count) > 0, np.asarray(curves.width), 0.0)
    return h_px[keep], seen[keep] / model[1][keep]


def fit_gate(h, ratio):
    best = None
    for h0 in np.arange(0.0, 5.01, 0.05):
        for s in np.arange(0.2, 4.01, 0.05):
            g = np.asarray(slit_gate(jnp.asarray(h), h0, s))
            e = float(np.sum((g - ratio) ** 2))
            if best is None or e < best[0]:
                best = (e, h0, s)
    e, h0, s = best
    return h0, s, np.sqrt(e / len(h))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", default="threshold", choices=("threshold", "lips"))
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    mesh = mouth_mesh("coarse")
    fps = 120.0
    runs = [("single", {"glue_strength": 0.08, "evaporation_rate": 20.0}), ("single", {"glue_strength": 0.12}),
            ("nonsticky", {})]
    sizes = (240, 480)
    if args.quick:
        runs, sizes = runs[:1], (240,)
    every_h, every_r = [], []
    for px in sizes:
        size_h, size_r = [], []
        for name, kw in runs:
            t0 = time.perf_counter()
            scene = fit_scene(name, mesh, fps=fps, activation=CYCLES, **kw)
            h, r = frames_of(mesh, scene, CYCLES[0][-1], fps, px, args.method)
            size_h.append(h)
            size_r.append(r)
            print(f"{name:9s} {kw} mouth {px} px: {len(h)} thin-slit frames ({time.perf_counter() - t0:.0f} s)",
                  flush=True)
        h, r = np.concatenate(size_h), np.concatenate(size_r)
        h0, s, rms = fit_gate(h, r)
        print(f"mouth {px} px ({args.method}): H0 = {h0:.2f} px, S = {s:.2f} px, rms {rms:.3f} over {len(h)} frames")
        for lo in range(0, int(MAX_PX), 2):
            sel = (h >= lo) & (h < lo + 2)
            if sel.any():
                print(f"   model height {lo}-{lo + 2} px: measured/model width median {np.median(r[sel]):.2f} "
                      f"({sel.sum()} frames)")
        every_h.append(h)
        every_r.append(r)
    h, r = np.concatenate(every_h), np.concatenate(every_r)
    h0, s, rms = fit_gate(h, r)
    print(f"all ({args.method}): H0 = {h0:.2f} px, S = {s:.2f} px, rms {rms:.3f} over {len(h)} frames")


if __name__ == "__main__":
    main()
