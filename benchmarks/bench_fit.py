"""Fit benchmark: Levenberg–Marquardt (optimistix, forward-mode Jacobians) vs Nelder–Mead (scipy) on
the synthetic target, and the time of a fit on the coarse and the paper mesh.

Target: ``fitting.synthetic.synthetic_video`` (single opening, glue 0.08, evaporation 100 1/s, 60 fps,
0.8 s, rendered and measured by the OpenCV pipeline), the mesh's default Δt, float32 (``--dtype float64``). Fitted: glue strength,
evaporation rate, muscle gain (the video starts with the muscles, so the onset is known). Start: glue
and evaporation 2x off, gain at its default. Same tolerance on the parameters for both: 1e-3 on θ
(log values). Simulations counted: a residual evaluation is one simulation; a Jacobian is one
forward-mode run with P tangents (reported separately, and as P + 1 simulation-equivalents).

Run by hand (needs scipy: ``.venv/bin/pip install scipy``):
    .venv/bin/python benchmarks/bench_fit.py                 # coarse: LM (with and without the start search) and NM
    .venv/bin/python benchmarks/bench_fit.py --mesh paper     # paper mesh: LM only
    .venv/bin/python benchmarks/bench_fit.py --tangents       # Jacobian cost (vmap) against a forward run, per mesh
    .venv/bin/python benchmarks/bench_fit.py --tangents --mesh paper   # the paper mesh only

Measured (2-vCPU CPU, one core, the other busy): ``--mesh paper --only lm`` at session 11 (the
stretch filter of ``jaxlips.lips.saliva``): converged, glue −2.5 %, evaporation +0.6 %, 35
iterations, 165 simulation-equivalents, 629–700 s wall; at session 10 it stopped at −9.8 % / −9.6 %
after 11 iterations (340 s). Session 18, the solver's every-trial-on-its-residuals-first rule
(fitting.solver) against the code before it, side by side (one core each, the same VM and hour): the
same 35 iterations and result (glue −2.5 %, evaporation +0.6 %), 743 s against 736 s of fitting
(171 against 165 simulation-equivalents: this fit's trials are mostly accepted, so the residuals run
first cost one simulation more each; on the README's TaL fit, whose trials are mostly rejected, the
rule took 135 s against 161 s). Both above the 629 s of session 11 (the VM was slower) and the issue's
5 minutes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, ".")
from jax.flatten_util import ravel_pytree  # noqa: E402

from fitting import fit, make_problem, residuals, unknowns  # noqa: E402
from fitting.jacobian import jacobian  # noqa: E402
from fitting.problem import fit_scene  # noqa: E402
from fitting.synthetic import TRUE_PARAMETERS, synthetic_video  # noqa: E402
from jaxlips import mouth_mesh  # noqa: E402

NAMES = ("glue_strength", "evaporation_rate", "muscle_gain")
FPS, DT_MAX = 60.0, None  # None: the mesh's default step


def setup(resolution, dtype=jnp.float32):
    mesh = mouth_mesh(resolution)
    t0 = time.perf_counter()
    sv = synthetic_video(resolution=mesh, fps=FPS, dt_max=DT_MAX, dtype=dtype)
    print(f"synthetic target on the {resolution} mesh ({mesh.num_elements} elements): {len(sv.target.t)} frames, "
          f"{time.perf_counter() - t0:.1f} s", flush=True)
    scene = fit_scene("single", mesh, fps=FPS, dt_max=DT_MAX, dtype=dtype)
    problem = make_problem(scene, sv.target, names=NAMES)
    start = {"glue_strength": 2 * TRUE_PARAMETERS["glue_strength"],
             "evaporation_rate": 2 * TRUE_PARAMETERS["evaporation_rate"], "muscle_gain": float(scene.muscles.gain)}
    return mesh, problem, start


def errors(values):
    return {k: values[k] / TRUE_PARAMETERS[k] - 1 for k in TRUE_PARAMETERS}


def run_lm(problem, start, search):
    r = fit(problem, start, max_steps=30, search=search, progress=True)
    p = len(problem.names)
    out = dict(method="LM" + (" + start search" if search else ""), converged=r.converged, iterations=r.iterations,
               residual_evals=r.n_residual_evals, jacobian_evals=r.n_jacobian_evals,
               simulation_equivalents=r.n_residual_evals + (p + 1) * r.n_jacobian_evals,
               wall_s=r.wall_time, loss=r.loss, values=r.values, rel_error=errors(r.values))
    print(json.dumps(out), flush=True)
    return out


def run_nm(problem, start, y_start=None, label="Nelder-Mead"):
    from scipy.optimize import minimize

    flat0, unravel = ravel_pytree(unknowns(problem, start) if y_start is None else y_start)
    f = jax.jit(lambda th: 0.5 * jnp.sum(residuals(unravel(th), problem) ** 2))
    theta0 = np.asarray(flat0, dtype=np.float64)
    f(jnp.asarray(theta0, problem.scene.dtype)).block_until_ready()  # compile outside the timing
    n = {"f": 0}

    def loss(th):
        n["f"] += 1
        return float(f(jnp.asarray(th, problem.scene.dtype)))

    t0 = time.perf_counter()
    res = minimize(loss, theta0, method="Nelder-Mead",
                   options=dict(xatol=1e-3, fatol=1e-6, maxfev=600, initial_simplex=None))
    wall = time.perf_counter() - t0
    values = {k: float(np.exp(v)) for k, v in zip(problem.names, res.x)}  # names: all positive, in flattening order
    out = dict(method=label, converged=bool(res.success), message=str(res.message), simulations=n["f"],
               wall_s=wall, loss=float(res.fun), values=values, rel_error=errors(values))
    print(json.dumps(out), flush=True)
    return out


def tangents(resolution):
    """Cost of a Jacobian (the tangents batched with vmap, fitting.jacobian) against a forward run."""
    mesh = mouth_mesh(resolution)
    from fitting import Target

    t = np.arange(10) / FPS
    target = Target(t=t, values=np.full((3, 10), 0.1), count=np.ones(10))
    scene = fit_scene("single", mesh, fps=FPS, dt_max=DT_MAX, evaporation_rate=100.0)
    pb = make_problem(scene, target, names=NAMES)
    th = unknowns(pb, {"glue_strength": 0.08, "evaporation_rate": 100.0, "muscle_gain": 80.0})
    f, j = jax.jit(residuals), jax.jit(jacobian)
    f(th, pb).block_until_ready(), j(pb, th).block_until_ready()
    t0 = time.perf_counter(); f(th, pb).block_until_ready(); tf = time.perf_counter() - t0
    t0 = time.perf_counter(); j(pb, th).block_until_ready(); tj = time.perf_counter() - t0
    print(f"{resolution} ({mesh.num_elements} el): forward {tf:.2f} s, Jacobian ({len(NAMES)} tangents, vmap) "
          f"{tj:.2f} s = {tj / tf:.2f}x forward", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mesh", default="coarse", choices=("coarse", "medium", "paper"))
    ap.add_argument("--tangents", action="store_true")
    ap.add_argument("--no-nm", action="store_true")
    ap.add_argument("--only", choices=("lm", "lm-no-search", "nm", "nm-search"), default=None, help="run one method only")
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    args = ap.parse_args()
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    if args.tangents:
        for res in ((args.mesh,) if args.mesh != "coarse" else ("coarse", "medium", "paper")):
            tangents(res)
        return
    mesh, problem, start = setup(args.mesh, jnp.dtype(args.dtype))
    results = []
    if args.only in (None, "lm"):
        results.append(run_lm(problem, start, search=True))
    if args.mesh == "coarse":
        if args.only in (None, "lm-no-search"):
            results.append(run_lm(problem, start, search=False))
        if args.only == "nm" or (args.only is None and not args.no_nm):
            results.append(run_nm(problem, start))
        if args.only == "nm-search" or (args.only is None and not args.no_nm):
            from fitting.search import search_start

            t0 = time.perf_counter()
            y, _, n_search = search_start(problem, unknowns(problem, start))
            ts = time.perf_counter() - t0
            r = run_nm(problem, start, y_start=y, label="start search + Nelder-Mead")
            r.update(search_simulations=n_search, search_wall_s=ts, simulations_total=n_search + r["simulations"],
                     wall_total_s=ts + r["wall_s"])
            print(json.dumps(r), flush=True)
            results.append(r)
    print("SUMMARY " + json.dumps(results))


if __name__ == "__main__":
    main()
