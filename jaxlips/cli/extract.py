"""``jaxlips extract``: the paper's mouth-opening curves from a video.

Registered by ``jaxlips/cli.py`` through :func:`add_parser`; errors a user can act on are raised
as :class:`~analysis.AnalysisError` and printed by the main program on one line (exit status 2).
"""

from __future__ import annotations

import argparse
import sys

from analysis.errors import AnalysisError

__all__ = ["add_parser", "run_extract"]

_DESCRIPTION = """\
Measure the mouth openings in every frame of VIDEO (Leach & Maddock 2019, section 2): crop the box,
greyscale (rec601), median blur (kernel scaled to the mouth width), segment the opening, top-level
contours, and per frame the number of openings and the largest opening's area, width and height,
all divided by the mouth width (the box width; area by its square).

The opening is, by default (--method lips), the region between the inner edges of the lips:
teeth, tongue and the dark inner mouth count as opening, the closed crease at rest does not; it is
measured column by column from lip levels (grey, and on colour video the lips' pseudo-hue)
calibrated on the video's most closed frames (analysis/inner_lip.py). --method threshold is the
paper's dark threshold (dark = opening), with --threshold and --teeth; a fixed --threshold N
without --method selects it.

Prints a short summary on stdout. Output files are written whole or not at all (a temporary file
in the same folder, renamed at the end). Bad input gives a one-line error and exit status 2.
"""

_EPILOG = """\
lip calibration (--method lips, default): the most closed tenth of the first 3 s (at most 180
frames; with --box auto from its first rest frame) gives the mouth line, the grey levels of both
lips and, on colour video, their pseudo-hue R/(R+G) against the skin's.

automatic threshold (--method threshold): the first 3 s (at most 180 frames; with --box auto from its first rest frame)
are calibration frames; T is the midpoint between how dark the box gets when the mouth is closed
(90th percentile of the frames' dark levels) and the darkest frame, or, if those are close, below
every calibration frame. See analysis/threshold.py.

auto box: frontal-face Haar cascade, then the dark mouth line in the lower face; without a face
(lip close-ups, rendered mouths) the mouth line is searched in the whole frame. The corners are
taken on the frames where the mouth is most closed. See analysis/autobox/.

examples:
  jaxlips extract clip.mp4 --out curves.csv --plot curves.png --overlay sheet.png
  jaxlips extract clip.mp4 --box 412,300,800,500 --method threshold --threshold 40 --teeth --json openings.json
"""


def _box_arg(text: str):
    from analysis import parse_box

    try:
        return parse_box(text)
    except AnalysisError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _threshold_arg(text: str):
    if text.strip().lower() == "auto":
        return "auto"
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be 'auto' or a grey level 1-255, not {text!r}") from None
    if not 1 <= v <= 255:
        raise argparse.ArgumentTypeError(f"grey level must be from 1 to 255, not {v}")
    return v


def _work_width_arg(text: str):
    if text.strip().lower() == "full":
        return None
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a width in px or 'full', not {text!r}") from None
    if v < 16:
        raise argparse.ArgumentTypeError(f"work width must be at least 16 px, not {v}")
    return v


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``extract`` subcommand to an argparse ``subparsers`` object."""
    from analysis.segment import CANONICAL_WIDTH, MIN_AREA

    p = subparsers.add_parser(
        "extract",
        help="mouth-opening curves (count, area, width, height) from a video",
        description=_DESCRIPTION,
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("video", metavar="VIDEO", help="the video file (anything FFmpeg reads)")
    p.add_argument(
        "--box",
        type=_box_arg,
        default="auto",
        metavar="auto|x,y,w,h",
        help="region of interest in frame pixels, its left and right edges on the mouth corners; "
        "its width w normalises every metric. 'auto' (default) finds the mouth itself and "
        "reports the box and the frames it used",
    )
    p.add_argument(
        "--method",
        choices=("lips", "threshold"),
        default=None,
        help="lips (default): the opening between the inner lip edges (analysis/inner_lip.py); "
        "threshold: the paper's dark threshold (dark pixels = opening; the default when a fixed "
        "--threshold N is given)",
    )
    p.add_argument(
        "--threshold",
        type=_threshold_arg,
        default="auto",
        metavar="auto|N",
        help="--method threshold: grey level below which a blurred pixel is dark (opening), 1-255; "
        "'auto' (default) picks one per video (rule below)",
    )
    p.add_argument(
        "--teeth",
        action="store_true",
        help="--method threshold: teeth suppression: bright, unsaturated pixels (HSV S<=60, V>=170) that touch the dark "
        "cavity count as opening, not lip (on greyscale video: brighter than 170)",
    )
    p.add_argument(
        "--hull", action="store_true", help="use the convex hull of each opening's contour"
    )
    p.add_argument("--out", metavar="CSV", help="write the per-frame curves: frame,t (s),count, "
                   "the largest opening's area,width,height, total_area, d_width,d_area (frame "
                   "differences), visible (0 where the mouth check failed)")
    p.add_argument("--plot", metavar="PNG", help="write the paper's figures (area, width, height, "
                   "count, d_width, d_area over time); .png, .pdf or .svg")
    p.add_argument("--overlay", metavar="PNG", help="write a contact sheet of 16 frames with the "
                   "detected contours drawn (largest red); .png or .jpg")
    p.add_argument("--json", metavar="JSON", help="write every frame's openings with their tracked "
                   "ids, and the merge/split events")
    p.add_argument(
        "--work-width",
        type=_work_width_arg,
        default=CANONICAL_WIDTH,
        metavar="PX|full",
        help=f"shrink mouths at least twice this wide by an integer factor to between PX and 2 PX "
        f"(default {CANONICAL_WIDTH}: an 800 px mouth is processed at 200 px, ~20x faster, median "
        "per-frame difference from full resolution ~1%%); 'full' never shrinks",
    )
    p.add_argument(
        "--no-mouth-check",
        dest="check_mouth",
        action="store_false",
        help="analyse every frame even if the box no longer looks like the mouth (by default "
        "frames whose mean box colour departs from the mouth's, e.g. black frames or a title card, "
        "get no opening and visible=0)",
    )
    p.add_argument(
        "--min-area",
        type=float,
        default=MIN_AREA,
        metavar="F",
        help=f"drop openings smaller than F times the squared mouth width (default {MIN_AREA:g})",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", dest="progress", action="store_true", default=None,
                   help="show a progress line on stderr (default: only when stderr is a terminal)")
    g.add_argument("--no-progress", dest="progress", action="store_false",
                   help="never show the progress line")
    p.add_argument("--strict", action="store_true",
                   help="a truncated or partly undecodable video (fewer frames decoded than the container "
                        "announces, or a file cut short of its own headers) is an error (exit 2, nothing "
                        "written); by default it is a warning on stderr and the decoded frames are analysed")
    p.set_defaults(func=run_extract)
    return p


def run_extract(args: argparse.Namespace) -> int:
    """Run ``extract`` for parsed ``args``; returns the exit status (AnalysisError on bad input)."""
    from analysis import ContactSheet, extract, plot_curves, write_csv, write_json
    from jaxlips.io.atomic import check_writable
    from analysis.progress import NoProgress, TextProgress
    from analysis.video import decode_shortfall, probe

    outputs = [o for o in (args.out, args.plot, args.overlay, args.json) if o]
    if len(set(outputs)) != len(outputs):
        raise AnalysisError("two outputs name the same file")
    formats = {args.plot: ("png", "pdf", "svg"), args.overlay: ("png", "jpg")}
    for o in outputs:
        check_writable(o, formats=formats.get(o))

    info = probe(args.video)
    show = args.progress if args.progress is not None else sys.stderr.isatty()
    meter = TextProgress(info.frame_count) if show else NoProgress()
    sheet = ContactSheet() if args.overlay else None
    curves = extract(
        args.video,
        box=args.box,
        method=args.method,
        threshold=args.threshold,
        teeth=args.teeth,
        hull=args.hull,
        work_width=args.work_width,
        min_area=args.min_area,
        check_mouth=args.check_mouth,
        progress=meter,
        on_frame=sheet,
    )
    ci = curves.info
    n = len(curves)
    shortfall = decode_shortfall(info, curves.t)
    if shortfall is not None:
        if args.strict:
            raise AnalysisError(f"{args.video}: {shortfall} (--strict)")
        print(f"jaxlips extract: warning: {args.video}: {shortfall}; the curves cover the decoded "
              "frames (--strict makes this an error)", file=sys.stderr)
    written = []
    if args.out:
        written.append(str(write_csv(curves, args.out)))
    if args.json:
        written.append(str(write_json(curves, args.json)))
    if args.plot:
        written.append(str(plot_curves(curves, args.plot, title=f"{args.video}")))
    if sheet is not None:
        written.append(str(sheet.write(args.overlay)))

    if "auto_box" in ci:
        a = ci["auto_box"]
        how = "frontal face + mouth line" if a["method"] == "face" else "mouth line (close-up)"
        box_text = f"{curves.box} (auto: {how}; rest frames {','.join(map(str, a['rest_frames']))})"
    else:
        box_text = f"{curves.box}"
    open_frames = int((curves.count > 0).sum())
    print(f"video     {args.video}: {n} frames, {ci['frame_size'][0]}x{ci['frame_size'][1]}, "
          f"{ci['fps']:.3g} fps")
    print(f"box       {box_text}; mouth width {curves.mouth_width_px:.0f} px")
    if ci["method"] == "threshold":
        print(f"threshold {ci['threshold']} ({ci['threshold_rule']}); kernel {ci['kernel']} px at a "
              f"{ci['work_width']} px work width")
    else:
        lm = ci["lip_model"]
        hue = (f"; colour: lip hue {lm['lip_hue']:.0f}, skin {lm['skin_hue']:.0f}" if lm.get("colour")
               else "; greyscale")
        print(f"method    lips (inner lip edges; lip levels {lm['upper_lip_level']:.0f} upper, "
              f"{lm['lower_lip_level']:.0f} lower, rest gap {lm['rest_gap_px']:.1f} px{hue}); kernel "
              f"{ci['kernel']} px at a {ci['work_width']} px work width")
    print(f"openings  in {open_frames}/{n} frames; max count {int(curves.count.max(initial=0))}; "
          f"max area {curves.area.max(initial=0):.4f} W^2; {len(curves.events)} merge/split events")
    if ci.get("frames_without_mouth"):
        print(f"no mouth  in {ci['frames_without_mouth']} frames (box unlike the mouth: counted as 0)")
    for w in written:
        print(f"wrote     {w}")
    return 0
