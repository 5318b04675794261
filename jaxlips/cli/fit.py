"""``jaxlips fit``: fit glue strength and evaporation rate to a video (or its curves CSV).

With no input it runs the built-in demo: render a synthetic mouth with known parameters (60 fps,
coarse mesh), extract its curves with OpenCV, fit from a start 2× off in glue strength and evaporation rate (the gain from its default) and print recovered vs true
values. The synthetic video starts when the muscles do, so the demo fits the onset only if asked
(``--fit glue_strength,evaporation_rate,muscle_gain,onset``); on a real video the onset is fitted.

Outputs (``--out DIR``): params.json, curves.csv, fit.png (and fitted.mp4 with ``--video``). They are
written to a temporary folder beside DIR and moved in only when everything succeeded, so a failed or
interrupted run leaves no half-written results.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["add_parser", "run_fit"]

#: LM steps at most for the non-sticky comparison fit (the gain and onset only; measured on the demo it
#: ran past 8 minutes with 30 steps, chasing the float32 noise floor of the loss).
NONSTICKY_MAX_STEPS = 10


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
    p.add_argument("--method", choices=("lips", "threshold"), default=None,
                   help="video analysis, as 'jaxlips extract': 'lips' (default: the opening between the inner lip "
                        "edges) or 'threshold' (the paper's dark threshold; the default when --threshold N is given)")
    p.add_argument("--threshold", default="auto",
                   help="--method threshold: grey threshold for a video, 'auto' (default) or 1-255")
    p.add_argument("--teeth", action="store_true", help="--method threshold: teeth suppression in the video analysis")
    p.add_argument("--hull", action="store_true", help="convex hull of each opening in the video analysis")
    p.add_argument("--scenario", choices=("single", "double"), default="single",
                   help="glue pattern: uniform ('single') or with a central sticky patch ('double')")
    p.add_argument("--resolution", choices=("coarse", "medium", "paper"), default="coarse", help="mouth mesh")
    p.add_argument("--fit", default=None,
                   help="comma-separated parameters to fit (default: glue_strength,evaporation_rate,onset,muscle_gain; "
                        "the synthetic demo: glue_strength,evaporation_rate,muscle_gain)")
    p.add_argument("--start", default="", help="start values, e.g. glue_strength=0.1,evaporation_rate=20")
    p.add_argument("--max-steps", type=int, default=30, help="Levenberg-Marquardt iterations at most")
    p.add_argument("--tolerance", type=float, default=1e-3,
                   help="stop when a step changes the log parameters (and the onset, in s) by less than this "
                        "(default 1e-3; 1e-2 is enough for a real video, whose standard errors are tens of per cent)")
    p.add_argument("--from", dest="window_start", type=float, default=0.0,
                   help="start of the fitted window (s in the video): the mouth should be at rest there")
    p.add_argument("--duration", type=float, default=None, help="length of the fitted window (s; default: to the end)")
    p.add_argument("--rise", type=float, default=None, help="muscle activation ramp (s; default 1.0)")
    p.add_argument("--dt-max", type=float, default=None,
                   help="largest time step (s; default the mesh's, set by its tissue: coarse 1.9e-4, medium "
                        "1.25e-4, paper 1.02e-4)")
    p.add_argument("--no-search", action="store_true", help="start LM at the start values (no grid search first)")
    p.add_argument("--out", type=Path, default=None, help="output folder for params.json, curves.csv, fit.png")
    p.add_argument("--video", action="store_true", help="also render the fitted mouth to DIR/fitted.mp4")
    p.add_argument("--no-nonsticky", action="store_true", help="skip the comparison fit of the non-sticky model")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.set_defaults(func=run_fit)
    return p


def _parse_start(text: str) -> dict[str, float]:
    from fitting import FitError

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
    from fitting import FitError, Target, fit, fit_scene, make_problem
    from fitting.problem import OPENING_RISE
    from fitting.synthetic import synthetic_video
    from jaxlips.lips.mesh import mouth_mesh

    if args.out is not None:
        if args.out.exists() and not args.out.is_dir():
            raise FitError(f"--out {args.out} exists and is not a folder")
        from jaxlips.io.atomic import check_writable

        check_writable(args.out, folder=True)  # before the fit, not after
    start = _parse_start(args.start)
    rise = OPENING_RISE if args.rise is None else float(args.rise)
    if args.dt_max is not None and not 0 < args.dt_max <= 5e-4:
        raise FitError(f"--dt-max must be in (0, 5e-4] s, got {args.dt_max}")
    if not (np.isfinite(args.tolerance) and args.tolerance > 0):
        raise FitError(f"--tolerance must be a positive number, got {args.tolerance}")
    if args.max_steps < 1:
        raise FitError(f"--max-steps must be at least 1, got {args.max_steps}")
    dtype = jnp.dtype(args.dtype)
    truth = None
    t0 = time.perf_counter()
    if args.input is None:
        print("no input: the built-in demo (a synthetic mouth with known parameters)", file=sys.stderr)
        mesh = mouth_mesh(args.resolution)
        sv = synthetic_video(scenario=args.scenario, resolution=mesh, dtype=dtype, dt_max=args.dt_max, rise=rise)
        target, fps, truth = sv.target, sv.fps, sv.truth
        default_names = "glue_strength,evaporation_rate,muscle_gain"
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
            method = args.method or ("threshold" if threshold != "auto" else "lips")
            print(f"extracting the mouth-opening curves of {path} (method {method}) ...", file=sys.stderr)
            curves = extract(path, box=args.box, method=method, threshold=threshold, teeth=args.teeth, hull=args.hull)
        target = Target.from_curves(curves, source=str(path))
        dts = np.diff(target.t)
        fps = float(np.clip(round(1.0 / np.median(dts)), 10, 120))
        mesh = mouth_mesh(args.resolution)
        default_names = "glue_strength,evaporation_rate,onset,muscle_gain"
    names = tuple(n.strip() for n in (args.fit or default_names).split(",") if n.strip())
    if args.window_start or args.duration is not None:
        target = target.window(args.window_start, args.duration)
    scene = fit_scene(args.scenario, mesh, fps=fps, dtype=dtype, rise=rise, dt_max=args.dt_max)
    problem = make_problem(scene, target, names)
    print(f"fitting {', '.join(names)} on {len(target.t)} frames ({mesh.num_elements} elements, {fps:g} fps)",
          file=sys.stderr)
    tol = dict(rtol=args.tolerance, atol=args.tolerance)
    result = fit(problem, start or None, max_steps=args.max_steps, search=not args.no_search, **tol)
    print(result.summary())
    nonsticky_curves = None
    extra = {}
    if not args.no_nonsticky:
        ns_scene = fit_scene("nonsticky", mesh, fps=fps, dtype=dtype, rise=rise, dt_max=args.dt_max)
        ns_names = tuple(n for n in names if n in ("onset", "muscle_gain")) or ("muscle_gain",)
        print("comparison: the best non-sticky fit (" + ", ".join(ns_names) + ")", file=sys.stderr)
        ns_start = {n: result.values[n] for n in ns_names if n in result.values}
        ns = fit(make_problem(ns_scene, target, ns_names), ns_start or None,
                 max_steps=min(args.max_steps, NONSTICKY_MAX_STEPS), progress=True, search=False, **tol)
        nonsticky_curves = ns.fitted
        l2s, l2n = result.l2(), ns.l2()
        extra["nonsticky"] = {"values": ns.values, "l2": l2n, "converged": ns.converged, "message": ns.message}
        ratio = {m: (l2n[m] / l2s[m] if l2s[m] > 0 else None) for m in l2s}
        extra["l2_ratio_nonsticky_over_sticky"] = ratio
        print(("non-sticky fit: converged" if ns.converged else f"non-sticky fit: NOT converged ({ns.message})")
              + f" after {ns.iterations} iterations", file=sys.stderr)
        print("L2 to the video, sticky vs non-sticky: " + ", ".join(
            f"{m} {l2s[m]:.3g} vs {l2n[m]:.3g}" for m in l2s), file=sys.stderr)
        print("L2 ratio non-sticky / sticky (above 1: the sticky model follows the video better; the paper "
              "found ~2.7): " + ", ".join(f"{m} {r:.2f}" if r is not None else f"{m} n/a" for m, r in ratio.items()),
              file=sys.stderr)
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
        _write_outputs(args, result, problem, mesh, fps, nonsticky_curves)
    return 0 if result.converged else 1


def _write_outputs(args, result, problem, mesh, fps, nonsticky_curves) -> None:
    """Write DIR/params.json, curves.csv, fit.png (+ fitted.mp4) all or nothing: into a temporary
    folder beside DIR, moved into DIR only when every file is complete."""
    import shutil
    import tempfile

    import numpy as np

    from fitting import fitted_scene, unknowns
    from fitting.plots import plot_fit
    from jaxlips.io.video import write_video
    from jaxlips.lips.simulate import simulate
    from jaxlips.render.painter import render_frames

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        names = ["params.json", "curves.csv", "fit.png"]
        if args.video:
            traj = simulate(fitted_scene(problem, unknowns(problem, result.values)), n_frames=problem.n_frames)
            pos, dam, _ = traj.with_rest()
            write_video(tmp / "fitted.mp4", render_frames(mesh, pos, dam), fps)
            names.append("fitted.mp4")
        result.write_csv(tmp / "curves.csv", nonsticky=nonsticky_curves)
        plot_fit(result, tmp / "fit.png", nonsticky=nonsticky_curves, title=result.extra.get("source", ""))
        result.write_json(tmp / "params.json")
        out.mkdir(parents=True, exist_ok=True)
        for n in names:
            (tmp / n).replace(out / n)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"wrote {out}/" + ", ".join(names), file=sys.stderr)
