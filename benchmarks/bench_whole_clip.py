"""Whole-clip fit: the cost of its Jacobian, and a synthetic recovery (run by hand).

    python benchmarks/bench_whole_clip.py [--seconds 3] [--fit] [--table] [--float64] [--out DIR]
                                          [--stall PARAMS_JSON]

Renders three syllables (glue 0.08, evaporation 20 /s; ``--seconds`` more than 3 repeats them) driven
by a smooth rectified spline of the fit's own knots near the ``speech`` preset's a(t) (``--table``:
the preset's piecewise-linear table itself, which the fit's spline cannot follow exactly), extracts
its curves with OpenCV, and on the coarse mesh (float32, or ``--float64``) times in one process, side by side: one
forward run of the whole-clip problem and its forward-mode Jacobian (every tangent batched), as a
ratio. ``--fit``: also the whole-clip fit from a start 2x off in glue
strength and evaporation rate (fitting.clip.fit_whole_clip), its recovery, correlation and time;
``--out DIR`` writes its params.json, curves.csv and fit.png there. ``--stall PARAMS_JSON``: at the
end point of such a fit, the loss along Levenberg–Marquardt's direction against its linear model, the
rows that leave it most, and central differences against the Jacobian's columns (why LM stalls).
``--broyden N``: the fit with up to N Broyden updates of the Jacobian between true ones.

Session 23, ``--fit`` against ``--fit --broyden 3``, side by side (one core each, float32): one
forward run 0.53 s, its Jacobian 15.9 s (22 unknowns, 30x). Without updates: glue 0.0608 ± 0.020
(−24 %), evaporation 21.8 ± 8.4 /s (+9 %), both within 2 SE, correlation 0.82, loss 0.87, summed L2
ratio 3.09, fit 396 s (the non-sticky stage's 8 steps ended at loss 7.0, the joint fit's at 0.87).
With 3: 0.0720 ± 0.0066 (−10 %), 18.0 ± 8.7 (−10 %), correlation 0.08, fit 246 s, but every stage
ended higher: the non-sticky stage at 22.7 (so the L2 ratio, 4.83, compares with an under-fitted
non-sticky mouth), the 6 activation steps at 1.61 against 1.63, the joint fit at 1.54 against 0.87
(its first six trials rejected, from a start that differed from the other's). Not the default.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np


def _timed(fn, *args):
    out = fn(*args)
    jax.block_until_ready(out)  # compiled
    t0 = time.perf_counter()
    out = fn(*args)
    jax.block_until_ready(out)
    return out, time.perf_counter() - t0


def stall_report(problem, target, params_json: str, k: int) -> None:
    """At a fit's end (its params.json): the loss along Levenberg–Marquardt's direction against its
    linear model, the rows that differ most, and central differences against the Jacobian's columns."""
    from pathlib import Path

    from jax.flatten_util import ravel_pytree

    from fitting.clip import knot_values
    from fitting.jacobian import residuals_and_jacobian
    from fitting.problem import residuals, unknowns

    d = json.loads(Path(params_json).read_text())
    values = {"glue_strength": d["glue_strength"], "evaporation_rate": d["evaporation_rate"],
              "activation": knot_values(d, k)}
    y = unknowns(problem, values)
    flat, unravel = ravel_pytree(y)
    r, jac = (np.asarray(a, np.float64) for a in residuals_and_jacobian(problem, y))

    def rows(z):
        return np.asarray(residuals(unravel(flat + jax.numpy.asarray(z, flat.dtype)), problem), np.float64)

    print(f"stall: loss {0.5 * r @ r:.6f}, Jacobian {jac.shape}", flush=True)
    n = target.t.size
    for damping in (1e-2, 1.0):
        jtj = jac.T @ jac
        step = -np.linalg.solve(jtj + damping * np.diag(np.diag(jtj)), jac.T @ r)
        for t in (1e-3, 1e-2, 0.1, 0.3, 1.0):
            rt = rows(t * step)
            print(f"  damping {damping:g}, t {t:g}: loss {0.5 * rt @ rt:.6f}, "
                  f"linear model {0.5 * np.sum((r + t * jac @ step) ** 2):.6f}", flush=True)
        worst = np.abs((rt - r - jac @ step)[:3 * n].reshape(3, n))
        for i in np.argsort(-worst.max(0))[:4]:
            m = int(np.argmax(worst[:, i]))
            print(f"    at t 1 the row off its linear model most: frame {i} ({target.t[i]:.3f} s), "
                  f"{('area', 'width', 'height')[m]} by {worst[m, i]:.3f}", flush=True)
    for i, name in ((0, "log glue"), (1, "log evaporation"), (2 + k // 2, f"knot {k // 2}")):
        e = np.zeros(len(flat))
        e[i] = 1.0
        for eps in (1e-2, 1e-3, 1e-4):
            fd = (rows(eps * e) - rows(-eps * e)) / (2 * eps)
            print(f"  {name}, eps {eps:g}: |central difference - J column| / |J column| = "
                  f"{np.linalg.norm(fd - jac[:, i]) / np.linalg.norm(jac[:, i]):.3f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--fit", action="store_true")
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--float64", action="store_true")
    ap.add_argument("--out", default=None)
    ap.add_argument("--stall", metavar="PARAMS_JSON", default=None)
    ap.add_argument("--broyden", type=int, default=0, help="Broyden updates between true Jacobians (fit_whole_clip)")
    args = ap.parse_args()
    if args.float64:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    dtype = jnp.float64 if args.float64 else jnp.float32

    from fitting.clip import activation_knots, fit_whole_clip, smooth_spline, whole_clip_problem
    from fitting.jacobian import residuals_and_jacobian
    from fitting.problem import residuals, unknowns
    from fitting.synthetic import synthetic_video
    from fitting.target import Target
    from jaxlips.lips.activation import ActivationCurve
    from jaxlips.lips.presets import SPEECH_ACTIVATION

    times, levels = (np.asarray(a) for a in SPEECH_ACTIVATION)
    reps = int(np.ceil(args.seconds / times[-1]))
    t_all = np.concatenate([times[:-1] + r * times[-1] for r in range(reps)] + [[reps * times[-1]]])
    a_all = np.concatenate([levels[:-1]] * reps + [[0.0]])
    truth = {"glue_strength": 0.08, "evaporation_rate": 20.0}
    fps = 60.0
    n = int(round(args.seconds * fps)) + 1
    probe = Target(t=np.arange(n) / fps, values=np.zeros((3, n)), count=np.zeros(n, int), source="probe")
    first, h, k = activation_knots(probe)  # the knots the fit will place
    knots = first + h * np.arange(k)
    if args.table:  # the preset's piecewise-linear syllables: not a curve the fit's spline can follow exactly
        activation, c = (t_all, a_all), np.interp(knots, t_all, a_all) - 0.05
    else:  # the fit's own model: a smooth rectified spline near the syllables, rendered as a dense table
        grid = np.linspace(knots[1], knots[-3], 400)
        c = smooth_spline(grid, np.interp(grid, t_all, a_all) - 0.05, knots, 3.0)
        tt = np.arange(0.0, args.seconds + 0.2, 0.002)
        activation = (tt, np.asarray(ActivationCurve.rectified_spline(first, h, c)(tt), np.float64))
    sv = synthetic_video(scenario="speech", duration=args.seconds, truth=truth, activation=activation, fps=fps,
                         dtype=dtype)
    target, mesh = sv.target, sv.mesh
    problem = whole_clip_problem("single", mesh, target, fps=sv.fps, dtype=dtype)
    y = unknowns(problem, {**truth, "activation": c})
    _, t_fwd = _timed(jax.jit(residuals), y, problem)
    _, t_jac = _timed(residuals_and_jacobian, problem, y)
    report = {
        "clip_s": args.seconds, "frames": problem.n_frames, "knots": k, "unknowns": k + 2,
        "forward_s": t_fwd, "jacobian_s": t_jac, "jacobian_over_forward": t_jac / t_fwd,
    }
    print(json.dumps(report, indent=1), flush=True)
    if args.stall:
        stall_report(problem, target, args.stall, k)
    if args.fit:
        t0 = time.perf_counter()
        start = {k2: 2 * v for k2, v in truth.items()}
        result, ns, _ = fit_whole_clip(target, mesh, fps=sv.fps, start=start, dtype=dtype, broyden=args.broyden)
        wall = time.perf_counter() - t0
        i, j = result.names.index("glue_strength"), result.names.index("evaporation_rate")
        out = {n: {"fitted": result.values[n], "stderr": result.stderr[n], "true": v,
                   "relative_error": result.values[n] / v - 1, "within_2se": abs(result.values[n] - v) <= 2 * result.stderr[n]}
               for n, v in truth.items()}
        out.update(correlation_glue_evaporation=float(result.correlation[i, j]), converged=result.converged,
                   wall_s=wall, l2_sum_ratio=result.extra["l2_sum_ratio_nonsticky_over_sticky"],
                   openings=result.extra["openings"])
        print(json.dumps(out, indent=1), flush=True)
        if args.out:
            from pathlib import Path

            from fitting.plots import plot_fit

            d = Path(args.out)
            d.mkdir(parents=True, exist_ok=True)
            result.extra["truth"] = truth
            result.write_json(d / "params.json")
            result.write_csv(d / "curves.csv", nonsticky=ns.fitted)
            plot_fit(result, d / "fit.png", nonsticky=ns.fitted, title="synthetic speech, whole clip")


if __name__ == "__main__":
    main()
