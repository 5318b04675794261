"""``jaxlips fit``: fit glue strength and evaporation rate to a video (or its curves CSV).

With no input it runs the built-in demo: render a synthetic mouth with known parameters (60 fps,
coarse mesh), extract its curves with OpenCV, fit from a start 2× off in glue strength and evaporation
rate (the gain from its default) and print recovered vs true values. The synthetic video starts when
the muscles do, so the demo fits the onset only if asked
(``--fit glue_strength,evaporation_rate,muscle_gain,onset``).

On a video, with no --from/--duration, the fit sees the clip's first opening (from 0.15 s before the
first open frame to the frame before the lips close again, at most 1 s), and the muscles' onset
starts where the model's first opening falls on the video's (fitting/window.py).

Outputs (``--out DIR``): params.json, curves.csv, fit.png (and fitted.mp4 with ``--video``). They are
written to a temporary folder beside DIR and moved in only when everything succeeded, so a failed or
interrupted run leaves no half-written results. The work itself is :func:`fitting.orchestrate.fit_clip`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["add_parser", "run_fit", "add_fit_options", "clip_options"]

#: the start values a fit uses when none is given (fitting.problem, written out so that the parser
#: is built without importing jax; a test checks they agree)
HELP_START = ("glue_strength 0.08, evaporation_rate 100 /s (a video first opening after 0.5 s: less, half of the moisture "
              "left there), muscle_gain 80 m/s^2, onset: aligned to the first opening (s), rise 0.25 s (a video)")


def add_fit_options(p: argparse.ArgumentParser, *, corpus: bool = False) -> None:
    """The options of one clip's fit (``jaxlips fit``, and ``jaxlips fit-many`` for every clip)."""
    p.add_argument("--box", default="auto", help="mouth box for a video: 'auto' or x,y,w,h (left/right edges on the "
                   "corners; default auto)")
    p.add_argument("--method", choices=("lips", "threshold"), default=None,
                   help="video analysis, as 'jaxlips extract': 'lips' (default: the opening between the inner lip "
                        "edges) or 'threshold' (the paper's dark threshold; the default when --threshold N is given)")
    p.add_argument("--threshold", default="auto",
                   help="--method threshold: grey threshold for a video, 'auto' (default) or 1-255")
    p.add_argument("--teeth", action="store_true", help="--method threshold: teeth suppression in the video analysis")
    p.add_argument("--hull", action="store_true", help="convex hull of each opening in the video analysis")
    p.add_argument("--scenario", choices=("single", "double"), default="single",
                   help="glue pattern: uniform ('single', default) or with a central sticky patch ('double')")
    p.add_argument("--resolution", choices=("coarse", "medium", "paper"), default="coarse",
                   help="mouth mesh (default coarse)")
    p.add_argument("--fit", default=None,
                   help="comma-separated parameters to fit (default: glue_strength,evaporation_rate,onset,muscle_gain,rise"
                        + ("" if corpus else "; the synthetic demo: glue_strength,evaporation_rate,muscle_gain") + ")")
    p.add_argument("--start", default="", help=f"start values, e.g. glue_strength=0.1,evaporation_rate=20 (default: "
                   f"{HELP_START}); a parameter given here that --fit leaves out is held at its value")
    p.add_argument("--max-steps", type=int, default=30, help="Levenberg-Marquardt iterations at most (default 30)")
    p.add_argument("--tolerance", type=float, default=1e-3,
                   help="stop when a step changes the log parameters (and the onset, in s) by less than this "
                        "(default 1e-3; 1e-2 is enough for a real video, whose standard errors are tens of per cent)")
    p.add_argument("--from", dest="window_start", type=float, default=None,
                   help="start of the fitted window (s in the video; the mouth should be at rest there; "
                        "default: the first opening)")
    p.add_argument("--duration", type=float, default=None,
                   help="length of the fitted window (s; default: to the end if --from is given, else the first opening)")
    p.add_argument("--rise", type=float, default=None,
                   help="muscle activation ramp (s; default for a video 0.25, the presets' ramp and the start of the "
                        "fitted rise; for the demo 1.0)")
    p.add_argument("--dt-max", type=float, default=None,
                   help="largest time step (s; default the mesh's, set by its tissue: coarse 2.05e-4, medium "
                        "1.25e-4, paper 1.02e-4)")
    p.add_argument("--no-search", action="store_true", help="start LM at the start values (no grid search first)")
    p.add_argument("--starts", type=int, default=3,
                   help="Levenberg-Marquardt runs, from the best distinct points of the start search; the lowest "
                        "loss wins (default 3; 1 is about 3x faster and sometimes stops in a wrong local minimum)")
    p.add_argument("--whole-clip", action="store_true",
                   help="fit every opening and closure of the clip (or of --from/--duration) at once: shared glue "
                        "strength and evaporation rate, the muscle activation a(t) a spline over the clip "
                        "(default: the first opening with one activation ramp)")
    p.add_argument("--glue-profile", type=int, default=0, metavar="N",
                   help="also fit where the lips stick: a glue profile along the mouth line with N smooth log-space "
                        "coefficients (2-16), its mean the glue strength, with the count of openings in the fit; "
                        "params.json holds it as glue_profile x, g, g_stderr (default 0: uniform glue)")
    p.add_argument("--symmetric", action="store_true", help="--glue-profile: left and right of the mouth tied")
    p.add_argument("--video", action="store_true", help="also render the fitted mouth to DIR/fitted.mp4")
    p.add_argument("--no-nonsticky", action="store_true", help="skip the comparison fit of the non-sticky model")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                   help="floating-point precision of the simulations (default float32)")
    p.add_argument("--stderr", choices=("hac", "ar1", "gauss-newton"), default="hac",
                   help="how the standard errors are estimated: 'hac' (default: Newey-West, residuals correlated "
                        "from frame to frame), 'ar1' (the residuals an AR(1) process) or 'gauss-newton' "
                        "(independent residuals); each plus the measurement's systematic error (below)")
    p.add_argument("--no-systematic", action="store_true",
                   help="leave the measurement's systematic error out of the error bars (default: in, from 3 renders "
                        "of the fitted mouth measured as the video was, fitting.systematic; a curves CSV has none)")


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "fit",
        help="fit glue strength and evaporation rate to a video's mouth opening",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("input", nargs="?", default=None,
                   help="a video, or a curves CSV written by 'jaxlips extract' (default: the synthetic demo)")
    p.add_argument("--out", type=Path, default=None, help="output folder for params.json, curves.csv, fit.png "
                   "(created if missing; default: print the result only)")
    add_fit_options(p)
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


def clip_options(args: argparse.Namespace) -> dict:
    """The keyword arguments of :func:`fitting.orchestrate.fit_clip` from the parsed fit options."""
    window = None
    if args.window_start is not None or args.duration is not None:
        window = (args.window_start or 0.0, args.duration)
    names = tuple(n.strip() for n in args.fit.split(",") if n.strip()) if args.fit else None
    return dict(
        scenario=args.scenario, resolution=args.resolution, names=names, start=_parse_start(args.start),
        box=args.box, method=args.method, threshold=args.threshold, teeth=args.teeth, hull=args.hull,
        window=window, rise=args.rise, dt_max=args.dt_max, max_steps=args.max_steps, tolerance=args.tolerance,
        search=not args.no_search, nonsticky=not args.no_nonsticky, dtype=args.dtype, video=args.video,
        stderr_method=args.stderr, systematic=not args.no_systematic, starts=args.starts, whole_clip=args.whole_clip,
        glue_profile=args.glue_profile, symmetric=args.symmetric,
    )


def run_fit(args: argparse.Namespace) -> int:
    if args.dtype == "float64":  # the command's own process: a 64-bit fit needs JAX's 64-bit mode
        import jax

        jax.config.update("jax_enable_x64", True)
    from fitting.orchestrate import fit_clip

    result = fit_clip(args.input, args.out, **clip_options(args))
    return 0 if result.converged else 1
