"""How well the event law's forward-mode Jacobian predicts the loss a fit sees (issue #14's basins).

For a preset video (``jaxlips simulate single ... --video``), builds the problem ``jaxlips fit`` builds
(the first-opening window, the event law, :data:`fitting.problem.VIDEO_NAMES`) and compares, at given
points, each column of the forward-mode Jacobian (:func:`fitting.jacobian.residuals_and_jacobian`)
with central differences of the residuals at a step ``h`` in the fit's coordinates (log values; the
onset in s), and the gradient Jᵀr with the central difference of the loss.

Run by hand: ``.venv/bin/python benchmarks/event_jacobian.py VIDEO --point glue_strength=0.14,
evaporation_rate=40,onset=0,muscle_gain=80,rise=0.25 [--point ...] [--h 1e-2 1e-3] [--dtype float64]``
(~40 s a point on 2 cores).

Measured (session 14, the (0.14, 40 /s) coarse ``single`` video, at the truth):

    column             |J|     |CD| h=1e-2  |CD| h=1e-3   (float32; float64 alike)
    glue_strength      259     36.6         87.5
    evaporation_rate   21.7    18.7         49.1
    onset              1540    39.2         110
    muscle_gain        278     40.6         135
    rise               281     15.3         72.3

The exact derivative of the discrete map (it equals central differences at h = 1e-6, float64,
``tests/lips/test_saliva_scene.py``) is 3–40x the slope over 0.1–1 % of a parameter, and Jᵀr
disagrees in sign with the loss's central difference for 3 of 5 parameters: the loss is rugged
below ~1 % (break instants that graze the threshold, whose derivative is 1/(growth of the excess
in their step)). Widening the event law's floor on that growth (``EVENT_WIDTH_MIN`` 1e-6 → 1e-3)
did not make J a better predictor (relative error ~1–2). Fits with a one-sided finite-difference
Jacobian instead (h = 2 % in log, 4 ms in onset; same stages; no systematic term), against the JVP:

    true (g, φ)   JVP (this code)          finite differences        FD while blurred, JVP after
    0.10,  60     +2.3 % / −2.5 % (before)  +3.7 % / +0.9 %
    0.06, 120     +2.9 % / +0.4 %           +8.2 % / +6.0 %           +8.4 % / +6.3 %
    0.14,  40     see preset_recovery.py    +6.2 % / +0.3 %           +3.9 % / +0.5 %
    0.05,  80     +3.3 % / +34 %            +58 % / +130 %

2–2.5x faster (fewer, cheaper linearisations) but no better on the whole: not adopted.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

sys.path.insert(0, ".")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video")
    ap.add_argument("--point", action="append", required=True, help="name=value,... (every fitted parameter)")
    ap.add_argument("--h", type=float, nargs="+", default=[1e-2, 1e-3], help="central-difference steps")
    ap.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    args = ap.parse_args()

    import jax

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    from jax.flatten_util import ravel_pytree

    from analysis import extract
    from fitting import Target, make_problem, residuals, unknowns
    from fitting.jacobian import residuals_and_jacobian
    from fitting.problem import VIDEO_NAMES, fit_scene
    from fitting.window import ORIGIN_MARGIN, opening_window, simulation_origin
    from jaxlips.lips.mesh import mouth_mesh

    target = Target.from_curves(extract(args.video, box="auto", method="lips"), source=args.video)
    target = target.window(*opening_window(target))
    scene = fit_scene("single", mouth_mesh("coarse"), fps=60.0, rise=0.25, event=True, dtype=getattr(jnp, args.dtype))
    points = [{k: float(v) for k, v in (kv.split("=") for kv in p.split(","))} for p in args.point]
    origin = simulation_origin(target, min(p.get("onset", 0.0) for p in points), ORIGIN_MARGIN)
    problem = make_problem(scene, target, VIDEO_NAMES, origin=origin)
    for point in points:
        y = unknowns(problem, point)
        r, jac = (np.asarray(a, np.float64) for a in residuals_and_jacobian(problem, y))
        flat, unravel = ravel_pytree(y)
        print(f"{point}: loss {0.5 * np.sum(r**2):.4g}")
        grad = jac.T @ r
        for i, name in enumerate(problem.names):
            for h in args.h:
                e = jnp.zeros_like(flat).at[i].set(h)
                rp, rm = (np.asarray(residuals(unravel(flat + s * e), problem), np.float64) for s in (1, -1))
                cd = (rp - rm) / (2 * h)
                print(f"  {name:18s} h={h:g}  |J| {np.linalg.norm(jac[:, i]):.3g}  |CD| {np.linalg.norm(cd):.3g}  "
                      f"|J-CD|/|CD| {np.linalg.norm(cd - jac[:, i]) / max(np.linalg.norm(cd), 1e-30):.3g}  "
                      f"J'r {grad[i]:.3g} vs CD of the loss {(np.sum(rp**2) - np.sum(rm**2)) / (4 * h):.3g}")


if __name__ == "__main__":
    main()
