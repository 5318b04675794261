"""Sticky-lip benchmark (run by hand, not in CI).

    .venv/bin/python benchmarks/bench_lips.py [--resolution paper] [--duration 1.0] [--jac-duration 0.1]

Wall time of ``--duration`` s of simulated time of the ``single`` scenario (float32, 60 fps,
the default step of the mesh, see jaxlips.lips.timestep), timed on a second, compiled call (the first, with its compile, is reported too), and the cost of the 2-parameter forward-mode Jacobian (glue_strength, evaporation_rate; vmap
of two JVPs in turn, smooth damage at the default τ) relative to a smooth forward run of ``--jac-duration`` s.
The timed 1 s run is the preset as the CLI runs it (hard switch). Also prints the nonsticky opening
height at 0.3 s (muscle calibration) when ``--calibrate`` is given.
"""

from __future__ import annotations

import argparse
import time

import jaxlips  # noqa: F401
import jax
import jax.numpy as jnp
import numpy as np

from jaxlips import mouth_mesh, scenario_scene, simulate


def _timed(fn, *a):
    jax.block_until_ready(fn(*a))  # compile + warm
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*a))
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolution", default="paper")
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--jac-duration", type=float, default=0.1)
    ap.add_argument("--calibrate", action="store_true")
    args = ap.parse_args()
    mesh = mouth_mesh(args.resolution)
    scene, _ = scenario_scene("single", mesh, dtype=jnp.float32)
    print(f"mesh {args.resolution}: {mesh.num_elements} elements, {mesh.num_nodes} nodes; dt {scene.dt:.6g} s, "
          f"{scene.steps_per_frame} steps/frame", flush=True)

    def fwd(s, n):
        return simulate(s, n_frames=n, check_finite=False).gap

    n1 = round(args.duration * 60)
    # compile (lower + compile, no run), then time the run
    t_c0 = time.perf_counter()
    jax.block_until_ready(fwd(scene, 1))
    t_first = time.perf_counter() - t_c0
    t0 = time.perf_counter()
    gap = jax.block_until_ready(fwd(scene, n1))
    wall_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    gap = jax.block_until_ready(fwd(scene, n1))  # compiled: the run alone
    wall = time.perf_counter() - t0
    steps = n1 * scene.steps_per_frame
    print(f"single {args.duration} s ({steps} steps): {wall:.1f} s wall ({wall_compile:.1f} s with its compile; a 1-frame call incl. compile took {t_first:.1f} s); "
          f"{wall / steps * 1e3:.3f} ms/step, {mesh.num_elements * steps / wall:.3g} element-steps/s; "
          f"max opening {float(np.asarray(gap).max()) / scene.mouth_width:.3f} of width", flush=True)

    nj = max(1, round(args.jac_duration * 60))

    smooth, _ = scenario_scene("single", mesh, hard=False, dtype=jnp.float32)

    def measure(p):  # the Jacobian needs the smooth damage (the hard switch is a staircase)
        s = smooth.with_parameters(glue_strength=p[0], evaporation_rate=p[1])
        return fwd(s, nj)

    p0 = jnp.array([float(smooth.glue_strength), 0.0], jnp.float32)
    # tangents one after the other (lax.map): vmap over them was ~13x a forward run on this CPU
    jac = jax.jit(lambda p: jax.lax.map(lambda t: jax.jvp(measure, (p,), (t,))[1], jnp.eye(2, dtype=p.dtype)))
    t_f, _ = _timed(jax.jit(measure), p0)
    t_j, _ = _timed(jac, p0)
    print(f"2-parameter forward-mode Jacobian over {args.jac_duration} s: {t_j:.2f} s vs forward {t_f:.2f} s "
          f"-> ratio {t_j / t_f:.2f}", flush=True)

    if args.calibrate:
        ns, _ = scenario_scene("nonsticky", mesh, dtype=jnp.float32)
        g = np.asarray(simulate(ns, 0.3).gap)
        print(f"nonsticky opening height at 0.3 s: {g[-1].max() / ns.mouth_width:.3f} of the mouth width", flush=True)


if __name__ == "__main__":
    main()
