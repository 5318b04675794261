"""``jaxlips fit``: fit glue strength and evaporation rate to a video (or its curves CSV).

With no input it runs the built-in demo: render a synthetic mouth with known parameters, extract its
curves with OpenCV, fit from a start 2× off and print recovered vs true values.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

__all__ = ["add_parser", "run_fit"]


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "fit",
        help="fit glue strength and evaporation rate to a video's mouth opening",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("input", nargs="?", default=None,
                   help="a video, or a curves CSV written by 'jaxlips extract' (default: the synthetic demo)")
    p.add_argument("--box", default="auto", help="mouth box for a video: 'auto' or x,y,w,h (left/right edges on the corners)")
    p.add_argument("--threshold", default="auto", help="grey threshold for a video: 'auto' or 1-255")
    p.add_argument("--teeth", action="store_true", help="teeth suppression in the video analysis")
    p.add_argument("--hull", action="store_true", help="convex hull of each opening in the video analysis")
    p.add_argument("--scenario", choices=("single", "double"), default="single",
                   help="glue pattern: uniform ('single') or with a central sticky patch ('double')")
    p.add_argument("--resolution", choices=("coarse", "medium", "paper"), default="coarse", help="mouth mesh")
    p.add_argument("--fit", default="glue_strength,evaporation_rate,onset,muscle_gain",
                   help="comma-separated parameters to fit (default: the two physical ones and the onset and "
                        "muscle gain nuisances)")
    p.add_argument("--start", default="", help="start values, e.g. glue_strength=0.1,evaporation_rate=20")
    p.add_argument("--max-steps", type=int, default=30, help="Levenberg-Marquardt iterations at most")
    p.add_argument("--duration", type=float, default=None, help="use only the first S seconds of the curves")
    p.add_argument("--out", type=Path, default=None, help="output folder for params.json, curves.csv, fit.png")
    p.add_argument("--video", action="store_true", help="also render the fitted mouth to DIR/fitted.mp4")
    p.add_argument("--no-nonsticky", action="store_true", help="skip the comparison fit of the non-sticky model")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.set_defaults(func=run_fit)
    return p


def _parse_start(text: str) -> dict[str, float]:
    from ._errors import FitError

    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        if "=" not in item:
            raise FitError(f"--start: expected name=value, got {item!r}")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise FitError(f"--start: {k.strip()} must be a number, got {v!r}") from None
    return out


def run_fit(args: argparse.Namespace) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    from analysis import extract, read_csv
    from jaxlips.mesh import mouth_mesh
    from jaxlips.render import Camera, natural_box, render_frames, write_video
    from jaxlips.scenarios import scenario_scene
    from jaxlips.scene import simulate

    from ._errors import FitError
    from .fit import fit
    from .objective import make_problem
    from .plots import plot_fit
    from .synthetic import TRUE_PARAMETERS, synthetic_video
    from .target import Target

    if args.out is not None:
        if args.out.exists() and not args.out.is_dir():
            raise FitError(f"--out {args.out} exists and is not a folder")
    names = tuple(n.strip() for n in args.fit.split(",") if n.strip())
    start = _parse_start(args.start)
    dtype = jnp.dtype(args.dtype)
    truth = None
    t0 = time.perf_counter()
    if args.input is None:
        print("no input: the built-in demo (a synthetic mouth with known parameters)", file=sys.stderr)
        mesh = mouth_mesh(args.resolution)
        sv = synthetic_video(scenario=args.scenario, resolution=mesh, dtype=dtype)
        target, fps, truth = sv.target, sv.fps, sv.truth
        for n, v in truth.items():
            start.setdefault(n, 2.0 * v)
        print(f"  rendered {len(target.t)} frames at {fps:g} fps, mouth box {sv.box}; true "
              + ", ".join(f"{k}={v:g}" for k, v in truth.items()), file=sys.stderr)
    else:
        path = Path(args.input)
        if not path.exists():
            raise FitError(f"no such file: {path}")
        if path.suffix.lower() == ".csv":
            curves = read_csv(path)
        else:
            threshold = args.threshold if args.threshold == "auto" else int(args.threshold)
            print(f"extracting the mouth-opening curves of {path} ...", file=sys.stderr)
            curves = extract(path, box=args.box, threshold=threshold, teeth=args.teeth, hull=args.hull)
        target = Target.from_curves(curves, source=str(path))
        dts = np.diff(target.t)
        fps = float(np.clip(round(1.0 / np.median(dts)), 10, 120))
        mesh = mouth_mesh(args.resolution)
    if args.duration is not None:
        keep = target.t <= args.duration + 1e-9
        target = Target(t=target.t[keep], values=target.values[:, keep], count=target.count[keep], source=target.source)
    scene, _ = scenario_scene(args.scenario, mesh, fps=fps, dtype=dtype, hard=False)
    problem = make_problem(scene, mesh, target, names)
    print(f"fitting {', '.join(names)} on {len(target.t)} frames ({mesh.num_elements} elements, {fps:g} fps)",
          file=sys.stderr)
    result = fit(problem, start or None, max_steps=args.max_steps)
    print(result.summary())
    nonsticky_curves = None
    extra = {}
    if not args.no_nonsticky:
        ns_scene, _ = scenario_scene("nonsticky", mesh, fps=fps, dtype=dtype, hard=False)
        ns_names = tuple(n for n in names if n in ("onset", "muscle_gain")) or ("muscle_gain",)
        print("comparison: the best non-sticky fit (" + ", ".join(ns_names) + ")", file=sys.stderr)
        ns = fit(make_problem(ns_scene, mesh, target, ns_names), max_steps=args.max_steps, progress=False)
        nonsticky_curves = ns.fitted
        l2s, l2n = result.l2(), ns.l2()
        extra["nonsticky"] = {"values": ns.values, "l2": l2n, "converged": ns.converged}
        extra["l2_ratio_nonsticky_over_sticky"] = {m: (l2n[m] / l2s[m] if l2s[m] > 0 else None) for m in l2s}
        print("L2 to the video, sticky vs non-sticky: " + ", ".join(
            f"{m} {l2s[m]:.3g} vs {l2n[m]:.3g}" for m in l2s), file=sys.stderr)
    if truth is not None:
        extra["truth"] = truth
        rel = {k: result.values[k] / v - 1 for k, v in truth.items() if k in result.values}
        extra["relative_error"] = rel
        print("recovered vs true: " + ", ".join(
            f"{k} {result.values[k]:.4g} vs {truth[k]:.4g} ({100 * rel[k]:+.1f} %)" for k in rel))
    result.extra.update(extra)
    result.extra["scenario"] = args.scenario
    result.extra["resolution"] = args.resolution
    result.extra["source"] = target.source
    result.extra["total_wall_time_s"] = time.perf_counter() - t0
    if not result.converged:
        print(f"warning: the fit did not converge ({result.message})", file=sys.stderr)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        if args.video:
            from .objective import scene_at, to_theta

            fitted_scene = scene_at(problem, to_theta(problem, result.values))
            traj = simulate(fitted_scene, n_frames=problem.n_frames)
            pos = np.asarray(traj.nodes)[None] + np.asarray(traj.u)
            write_video(args.out / "fitted.mp4", render_frames(mesh, pos, np.asarray(traj.damage)), fps)
        result.write_csv(args.out / "curves.csv", nonsticky=nonsticky_curves)
        plot_fit(result, args.out / "fit.png", nonsticky=nonsticky_curves, title=target.source)
        result.write_json(args.out / "params.json")  # last: its presence means the run completed
        print(f"wrote {args.out}/params.json, curves.csv, fit.png" + (", fitted.mp4" if args.video else ""),
              file=sys.stderr)
    return 0 if result.converged else 1
