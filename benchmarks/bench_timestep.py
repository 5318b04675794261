"""The time-step issue's benchmark (run by hand): the ``"scaled"`` formulation (selective mass scaling
of the slit row, :mod:`jaxlips.lips.slit_inertia`) against the ``"reference"`` one (solid saliva elements,
lumped masses, Δt = 1e-5 s), side by side in one run.

    .venv/bin/python benchmarks/bench_timestep.py [--resolutions coarse,paper] [--duration 0.5] [--timing-only]

1. Speed: 1 s of ``single`` (hard switch, float32, 60 fps) at paper resolution, new against reference,
   each timed on a second, compiled call; the ratio is the figure.
2. Agreement (float64, each preset, each resolution, ``--duration`` s): with the hard switch, the zipper
   order (pairs of elements broken in opposite order), the largest break-frame difference per saliva
   element and the frames with two openings; with the smooth damage, the largest per-frame difference
   of the soft curves (width, height over W; area over W²). ``--reference-at 2e-5`` adds the reference
   against itself at twice its step; ``--break-filter-time 0`` runs both on the raw stretch.
3. The stable step (power iteration, :func:`jaxlips.lips.timestep.stable_time_step`) of each scene.

Measured (2-vCPU CPU, session 11, ``--resolutions coarse,medium,paper --reference-at 2e-5``, one core):
1 s of paper ``single`` 3.71 s scaled against 37.28 s reference (10.1×). Hard switch, every mesh
and preset: no pair of elements in opposite order, every column within one frame, ``double``'s two
openings (coarse frames 14–43, medium 11–42, paper 9–41) the same. Smooth soft curves, largest
per-frame |dW|, |dH| (W), |dA| (W²), scaled vs reference (reference at 2e-5 s vs 1e-5 s):
coarse single 0.0008 0.0027 0.0013 (0.0001 0.0003 0.0001), double 0.249 0.017 0.034 (0.025 0.0008
0.0005: its corners break a frame apart under the second pull); medium single 0.0135 0.0023 0.0008
(0.0034 0.0004 0.0003), double 0.027 0.0058 0.0067 (0.0050 0.0010 0.0015); paper single 0.0063
0.0039 0.0054 (0.0061 0.0029 0.0027), double 0.0051 0.0013 0.0010 (0.0049 0.0007 0.0004); nonsticky
0 everywhere. With ``--break-filter-time 0`` (paper): single 20 inversions, break frames up to 14
apart, 0.150 0.011 0.013; double 0.024 0.0096 0.0063. (The ``double`` figures above are of its
earlier values, central glue 0.24 and a second rise to 1.2.)

Session 12, the ``double`` preset as it is now (central glue 0.3, second rise to 1.4;
``--resolutions coarse,paper --presets double``): hard switch, no inversions, break frames within 0
(coarse) and 1 (paper) frame, two openings coarse frames 14–44 and paper 9–42 in both formulations;
smooth soft curves coarse 0.110 0.012 0.0116, paper 0.0236 0.0046 0.0039 — above the issue's 0.01 /
0.002 (the frame of the largest difference was not recorded; the width jumps by ~0.5 W at the merge,
so a merge a fraction of a frame apart would give differences of this size).

``--timing-resolution``/``--timing-duration`` (default paper, 1 s) size the speed run (a quick check:
``--timing-resolution coarse --timing-duration 0.05 --resolutions coarse --duration 0.05``).
"""

from __future__ import annotations

import argparse
import time

import jaxlips  # noqa: F401
import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from fitting import soft_curves  # noqa: E402
from jaxlips import count_openings, mouth_mesh, open_segments, scenario_scene, simulate, stable_time_step  # noqa: E402
from jaxlips.lips.presets import broken_time, zipper_inversions  # noqa: E402


def _run(name, mesh, formulation, hard, duration, dtype=jnp.float64, **kw):
    scene, _ = scenario_scene(name, mesh, dtype=dtype, formulation=formulation, hard=hard, **kw)
    traj = simulate(scene, duration)
    return scene, traj


def timing(resolution: str, duration: float = 1.0) -> None:
    mesh = mouth_mesh(resolution)
    walls = {}
    for form in ("scaled", "reference"):
        scene, _ = scenario_scene("single", mesh, dtype=jnp.float32, formulation=form)
        n = round(duration * scene.fps)
        jax.block_until_ready(simulate(scene, n_frames=n, check_finite=False).gap)  # compile + warm
        t0 = time.perf_counter()
        jax.block_until_ready(simulate(scene, n_frames=n, check_finite=False).gap)
        walls[form] = time.perf_counter() - t0
        print(f"  {resolution} single {duration} s, {form}: dt {scene.dt:.4g} s, {n * scene.steps_per_frame} steps, "
              f"{walls[form]:.2f} s wall", flush=True)
    print(f"  -> reference / scaled = {walls['reference'] / walls['scaled']:.1f}x", flush=True)


def agreement(resolution: str, duration: float, variants, filter_time, presets=("nonsticky", "single", "double")) -> None:
    """Each preset, hard switch and smooth damage, the reference against each variant
    ((label, formulation, dt_max) rows: the scaled formulation at its default step, and optionally the
    reference at another step, its own convergence)."""
    mesh = mouth_mesh(resolution)
    kw = {} if filter_time is None else {"break_filter_time": filter_time}
    for name in presets:
        runs = {}
        for label, form, dt_max in [("reference", "reference", None), *variants]:
            extra = dict(kw, **({} if dt_max is None else {"dt_max": dt_max}))
            scene, traj = _run(name, mesh, form, True, duration, **extra)
            frame, _ = broken_time(np.asarray(traj.damage), np.asarray(traj.time))
            counts = count_openings(open_segments(scene, np.asarray(traj.gap), np.asarray(traj.damage)))
            scene_s, traj_s = _run(name, mesh, form, False, duration, **extra)
            runs[label] = (scene, frame, counts, soft_curves(mesh, *traj_s.with_rest()))
        sr, fr, cr, a = runs["reference"]
        two = lambda c: [int(np.flatnonzero(c == 2)[0]), int(np.flatnonzero(c == 2)[-1])] if (c == 2).any() else []  # noqa: E731
        for label, *_ in variants:
            ss, fs, cs, b = runs[label]
            print(
                f"  {resolution} {name} {label}: dt {sr.dt:.3g} vs {ss.dt:.4g} s | hard: same broken "
                f"{np.array_equal(fr >= 0, fs >= 0)}, order inversions {zipper_inversions(fr, fs)}, max break-frame "
                f"diff {int(np.abs(fr - fs).max())}, two openings (first, last frame) ref {two(cr)} new {two(cs)} | "
                f"smooth: max |dW| {np.abs(a.width - b.width).max():.4f}, |dH| {np.abs(a.height - b.height).max():.4f}, "
                f"|dA| {np.abs(a.area - b.area).max():.5f}",
                flush=True,
            )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--resolutions", default="coarse,paper")
    ap.add_argument("--duration", type=float, default=0.85, help="agreement runs (s): double merges at ~0.75 s")
    ap.add_argument("--reference-at", type=float, default=None,
                    help="also compare the reference with itself at this step (s), e.g. 2e-5: its own convergence")
    ap.add_argument("--break-filter-time", type=float, default=None,
                    help="the stretch filter T_f (s) of both formulations (default: the model's; 0 = raw)")
    ap.add_argument("--presets", default="nonsticky,single,double", help="the agreement runs' presets")
    ap.add_argument("--timing-only", action="store_true")
    ap.add_argument("--timing-resolution", default="paper")
    ap.add_argument("--timing-duration", type=float, default=1.0)
    args = ap.parse_args()
    print("speed (float32):", flush=True)
    timing(args.timing_resolution, args.timing_duration)
    if args.timing_only:
        return
    print("stable steps (power iteration, intact layer, float64):", flush=True)
    for res in args.resolutions.split(","):
        for form in ("reference", "scaled"):
            scene, _ = scenario_scene("single", mouth_mesh(res), dtype=jnp.float64, formulation=form)
            print(f"  {res} {form}: dt {scene.dt:.4g} s, stable {stable_time_step(scene):.3g} s", flush=True)
    print(f"agreement over {args.duration} s (float64):", flush=True)
    variants = [("scaled", "scaled", None)]
    if args.reference_at:
        variants.append((f"reference@{args.reference_at:g}", "reference", args.reference_at))
    for res in args.resolutions.split(","):
        agreement(res, args.duration, variants, args.break_filter_time, tuple(args.presets.split(",")))


if __name__ == "__main__":
    main()
