"""``jaxlips simulate``: run one of the paper's presets, write its trajectory, summary, renders.

``jaxlips simulate SCENARIO [--resolution R] [--duration S] [--fps 60] [--out DIR]`` writes
``DIR/SCENARIO.npz`` (``positions`` (F, N, 3), ``displacement``, ``damage`` (F, S), ``time`` (F,),
``gap`` (F, C), ``elements``, ``saliva_elements``, ``upper_contour``, ``lower_contour``) and
``DIR/SCENARIO.json`` (scenario, parameters, frames, the time/frame each saliva element broke, mouth
corners and width), both atomically. Presets break with the hard switch (``--smooth``: the
differentiable damage at the default temperature τ). ``--glue-strength`` (uniform glue; for ``double`` the base
value, the patch keeping its ratio 0.3/0.08 to it), ``--evaporation-rate``, ``--lambda-max`` and
``--initial-moisture`` override the preset.

Rendering (camera :meth:`~jaxlips.render.camera.Camera.around_mouth` with the mouth ``--mouth-px``
pixels wide, default 480): ``--video out.mp4`` writes the hard-rendered frames at ``--fps``, the
first one the mouth at rest, ready for ``jaxlips extract``; the summary then holds the ``camera`` and
the rendered mouth's ``natural_box`` (x, y, w, h in pixels: the corners at rest), the box to give
``jaxlips extract --box``. ``--plot curves.png`` draws the soft (differentiable) opening metrics per
frame (:func:`~jaxlips.render.profile.profile_metrics`, rest frame included) in the layout of
``jaxlips extract --plot``; ``--overlay sheet.png`` writes a contact sheet of rendered frames with the
soft opening mask's 0.5 contour (:func:`~jaxlips.render.overlay.overlay_sheet`) drawn on them.

The parser is built without importing jax (``--help`` is fast); the run imports it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time as _time
from dataclasses import asdict

import numpy as np

from jaxlips.errors import JaxlipsError
from jaxlips.io.atomic import atomic_open, check_writable

__all__ = ["add_parser", "run_simulate", "run_scenario"]

#: the presets' names and the break stretch at full glue (jaxlips.lips.presets.SCENARIOS and
#: jaxlips.lips.constants.DEFAULT_LAMBDA_MAX, written out so that the parser is built without
#: importing jax; a test checks they agree)
SCENARIO_NAMES = ("nonsticky", "single", "double", "speech")
HELP_LAMBDA_MAX = 1.8


def _write_summary(path: str, summary: dict) -> None:
    from jaxlips.io.json_file import write_json

    write_json(path, summary)


def run_scenario(
    name: str,
    *,
    resolution="paper",
    duration: float | None = None,
    fps: float = 60.0,
    out: str | None = None,
    dtype="float32",
    hard: bool = True,
    progress: bool = False,
    formulation: str = "scaled",
    **overrides,
) -> tuple[dict, object]:
    """Simulate a preset; if ``out`` is given write ``out/NAME.npz`` and ``out/NAME.json``.

    With ``progress``, the frame count is reported on stderr about every tenth of the run.
    ``formulation``: ``"scaled"`` (default) or ``"reference"`` (:func:`jaxlips.lips.scene.make_scene`).
    ``dtype="float64"`` needs JAX's 64-bit mode (the command turns it on for ``--dtype float64``).
    Returns the summary dict and the trajectory.
    """
    import jax
    import jax.numpy as jnp

    from jaxlips.lips.constants import VISIBLE_GAP
    from jaxlips.lips.mesh import mouth_mesh
    from jaxlips.lips.presets import broken_time, scenario_scene
    from jaxlips.lips.simulate import simulate
    from jaxlips.lips.timestep import stable_step_estimate

    mesh = mouth_mesh(resolution)
    scene, sc = scenario_scene(name, mesh, fps=fps, hard=hard, dtype=jnp.dtype(dtype), formulation=formulation,
                               **overrides)
    duration = sc.duration if duration is None else float(duration)
    t0 = _time.perf_counter()
    traj = simulate(scene, duration, progress=progress)
    jax.block_until_ready(traj.u)
    wall = _time.perf_counter() - t0
    u = np.asarray(traj.u)
    damage = np.asarray(traj.damage)
    time = np.asarray(traj.time)
    gap = np.asarray(traj.gap)
    frame, tb = broken_time(damage, time)
    open_cols = (gap > VISIBLE_GAP).sum(1)
    summary = {
        "scenario": sc.name,
        "description": sc.description,
        # the preset's default duration is not a parameter of the run: "duration" below is the time simulated
        "parameters": {k: v for k, v in asdict(sc).items() if k not in ("name", "description", "duration", "activation")},
        "resolution": resolution if isinstance(resolution, str) else list(resolution),
        "elements": int(mesh.num_elements),
        "nodes": int(mesh.num_nodes),
        "fps": fps,
        "dt": scene.dt,
        "formulation": scene.formulation,
        "stable_dt_estimate": stable_step_estimate(scene, mesh),
        "steps_per_frame": scene.steps_per_frame,
        "frames": int(len(time)),
        "duration": float(len(time) / fps),
        "dtype": str(dtype),
        "hard": bool(scene.hard),
        "tau": float(scene.tau),
        "break_filter_time": float(scene.break_filter_time),
        "muscle_gain": float(scene.muscles.gain),
        "rise": None if sc.activation is not None else float(scene.muscles.rise),
        "activation": None if sc.activation is None else {"t": list(sc.activation[0]), "a": list(sc.activation[1])},
        "glue_profile": None if overrides.get("glue_profile") is None else
        {"x": np.ravel(overrides["glue_profile"][0]).tolist(), "g": np.ravel(overrides["glue_profile"][1]).tolist()},
        "glue_per_element": np.asarray(scene.glue, float).tolist(),
        "wall_time_s": wall,
        "saliva_broken_frame": frame.tolist(),
        "saliva_broken_time": [None if np.isnan(x) else float(x) for x in tb],
        "saliva_position": np.asarray(mesh.saliva_position).tolist(),
        "open_columns_per_frame": open_cols.tolist(),
        "max_opening_per_frame": gap.max(1).tolist(),
        "mouth_corners": np.asarray(mesh.corners).tolist(),
        "mouth_width": mesh.mouth_width,
    }
    if out is not None:
        base = os.path.join(out, sc.name)
        arrays = dict(
            positions=np.asarray(mesh.nodes)[None] + u,
            displacement=u,
            damage=damage,
            time=time,
            gap=gap,
            elements=np.asarray(mesh.elements),
            saliva_elements=np.asarray(mesh.saliva_elements),
            upper_contour=np.asarray(mesh.upper_contour),
            lower_contour=np.asarray(mesh.lower_contour),
        )
        with atomic_open(base + ".npz", "wb") as fh:
            np.savez_compressed(fh, **arrays)
        _write_summary(base + ".json", summary)
        summary["files"] = [base + ".npz", base + ".json"]
    if progress:
        print(f"{sc.name}: {len(time)} frames in {wall:.1f} s", file=sys.stderr)
    return summary, traj


def _resolution(text: str):
    if "," in text or "x" in text:
        parts = text.replace("x", ",").split(",")
        try:
            return tuple(int(p) for p in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"bad resolution {text!r}") from None
    return text



_SIMULATE_DESCRIPTION = """\
Simulate one of the paper's sticky-lip animations on the procedural mouth mesh and write its
trajectory and summary:

  nonsticky  no glue: the lips part along the whole width at once
  single     uniform glue 0.08: one opening zippering from the centre to the corners
  double     glue 0.08 with 0.3 on a 4 mm central patch, a two-stage pull: two openings, the bridge
             holding until the pull rises again at 0.7 s, then one (merge at frame ~45)
  speech     uniform glue 0.08, evaporation 20 /s, three syllables over 3 s: the lips open, close,
             stick again and re-open (--activation act.csv: your own a(t))

--out DIR writes DIR/SCENARIO.npz (positions, displacement, damage, time, gap per frame, the mesh's
elements and lip contours) and DIR/SCENARIO.json (the scenario and its parameters, frames, when each
saliva element broke, mouth corners and width). The presets break with the hard switch; --smooth
uses the differentiable damage. --video writes the hard-rendered frames (the first one the mouth at
rest), ready for 'jaxlips extract'; the summary then holds the rendered mouth's natural_box
(x,y,w,h in pixels), the box to give 'jaxlips extract --box'. --plot draws the soft opening metrics
per frame in the layout of 'jaxlips extract --plot'; --overlay writes a contact sheet of rendered
frames with the soft opening's contour. Units are SI (m, s).
"""

_SIMULATE_EPILOG = """\
example:
  jaxlips simulate single --resolution coarse --duration 0.4 --out runs --video runs/single.mp4
  jaxlips simulate speech --resolution coarse --activation act.csv --video runs/speech.mp4
      (act.csv: rows t,a with t in s and the activation a >= 0, 1 = the full pull; linear in between)
"""


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "simulate",
        help="run a sticky-lip scenario (nonsticky, single, double, speech)",
        description=_SIMULATE_DESCRIPTION,
        epilog=_SIMULATE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", choices=sorted(SCENARIO_NAMES), help="the preset: nonsticky, single, double or speech")
    p.add_argument("--resolution", type=_resolution, default="paper", metavar="coarse|medium|paper|NX,NY,NZ",
                   help="mouth mesh: a named resolution or elements along x,y,z (default paper)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated time in s (default: the preset's, 1 s)")
    p.add_argument("--fps", type=float, default=60.0, metavar="FPS",
                   help="frames saved (and rendered) per second of simulated time (default 60)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder, created if missing (default: print the summary only)")
    p.add_argument("--glue-strength", type=float, default=None, metavar="G",
                   help="glue strength, dimensionless (default the preset's: 0.08 for single and double, "
                        "0 for nonsticky; for double the base value, the patch keeping its ratio 0.3/0.08)")
    p.add_argument("--evaporation-rate", type=float, default=None, metavar="PHI",
                   help="saliva evaporation rate in moisture units per s (moisture starts at 100; "
                        "default the preset's, 0 /s: no evaporation)")
    p.add_argument("--lambda-max", type=float, default=None, metavar="L",
                   help=f"stretch ratio at which fully glued, fully moist saliva breaks, dimensionless "
                        f"(default {HELP_LAMBDA_MAX:g})")
    p.add_argument("--initial-moisture", type=float, default=None, metavar="M",
                   help="saliva moisture at t = 0, in moisture units (default 100, the critical moisture)")
    p.add_argument("--rise", type=float, default=None, metavar="S",
                   help="muscle activation ramp in s (default the presets' 0.25; 'jaxlips fit' ramps over 1.0, "
                        "so --rise 1 renders a video with the ramp the fit assumes; for double and speech it "
                        "replaces their own activation time course)")
    p.add_argument("--activation", default=None, metavar="ACT.csv",
                   help="muscle activation over time: rows t,a (s, >= 0; a header line allowed), linear in "
                        "between, instead of the preset's (the duration defaults to the last row's time)")
    p.add_argument("--glue-profile", default=None, metavar="PROFILE.csv",
                   help="glue along the mouth line: rows x,g (x from -1 to 1, corner to corner; g >= 0, "
                        "dimensionless; a header line allowed), linear in between, instead of the preset's glue "
                        "(not with --glue-strength; default: the preset's glue)")
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32",
                   help="floating-point precision of the simulation (default float32)")
    p.add_argument(
        "--reference", action="store_true",
        help="the reference formulation: the saliva as plain solid elements at dt = 1e-5 s (about 10x slower); "
        "default: the slit row's selective mass scaling at the tissue's time step",
    )
    p.add_argument(
        "--smooth", action="store_true",
        help="smooth (differentiable) damage at the default temperature instead of the hard switch (default: hard)",
    )
    p.add_argument("--video", default=None, metavar="OUT.mp4",
                   help="write the rendered frames (rest frame first) as a video at --fps (default: none)")
    p.add_argument("--plot", default=None, metavar="CURVES.png",
                   help="plot the soft opening metrics (png, pdf or svg; default: none)")
    p.add_argument("--overlay", default=None, metavar="SHEET.png",
                   help="contact sheet of rendered frames with the soft mask's contour (png or jpg; default: none)")
    p.add_argument("--mouth-px", type=int, default=480, metavar="PX",
                   help="rendered mouth width in pixels (default 480)")
    p.set_defaults(func=run_simulate)
    return p


def run_simulate(args: argparse.Namespace) -> int:
    if args.duration is not None and not args.duration > 0:
        raise JaxlipsError(f"--duration must be positive, got {args.duration}")
    if not args.fps > 0:
        raise JaxlipsError(f"--fps must be positive, got {args.fps}")
    if args.rise is not None and not args.rise > 0:
        raise JaxlipsError(f"--rise must be positive, got {args.rise}")
    if args.activation is not None and args.rise is not None:
        raise JaxlipsError("give --activation or --rise, not both (--rise shapes the one-ramp activation)")
    activation = None
    if args.activation is not None:
        from jaxlips.lips.activation import read_activation_csv

        try:
            activation = read_activation_csv(args.activation)
        except ValueError as exc:
            raise JaxlipsError(str(exc)) from exc
    glue_profile = None
    if args.glue_profile is not None:
        if args.glue_strength is not None:
            raise JaxlipsError("give --glue-profile or --glue-strength, not both (the profile sets the glue)")
        from jaxlips.lips.glue_profile import read_glue_profile_csv

        try:
            glue_profile = read_glue_profile_csv(args.glue_profile)
        except ValueError as exc:
            raise JaxlipsError(str(exc)) from exc
    if args.out is not None:  # every output location is checked before the simulation runs
        check_writable(args.out, folder=True)
    for path in (args.video, args.plot, args.overlay):
        if path:
            check_writable(path)
    if args.dtype == "float64":  # the command's own process: a 64-bit run needs JAX's 64-bit mode
        import jax

        jax.config.update("jax_enable_x64", True)
    try:
        summary, traj = run_scenario(
            args.scenario,
            resolution=args.resolution,
            duration=args.duration,
            fps=args.fps,
            out=args.out,
            dtype=args.dtype,
            hard=not args.smooth,
            progress=True,
            formulation="reference" if args.reference else "scaled",
            glue_strength=args.glue_strength,
            evaporation_rate=args.evaporation_rate,
            lambda_max=args.lambda_max,
            initial_moisture=args.initial_moisture,
            activation=activation,
            glue_profile=glue_profile,
            **({} if args.rise is None else {"rise": args.rise}),
        )
    except ValueError as exc:
        raise JaxlipsError(str(exc)) from exc
    render_files = []
    if args.video or args.plot or args.overlay:
        from jaxlips.lips.mesh import mouth_mesh

        try:
            render_files = _render_outputs(args, summary, mouth_mesh(args.resolution), traj)
        except ValueError as exc:
            raise JaxlipsError(str(exc)) from exc
    brief = {k: summary[k] for k in ("scenario", "frames", "formulation", "dt", "stable_dt_estimate", "steps_per_frame",
                                     "wall_time_s", "mouth_width")}
    brief["max_opening_over_width"] = max(summary["max_opening_per_frame"]) / summary["mouth_width"]
    brief["files"] = summary.get("files", []) + render_files
    if "natural_box" in summary:
        brief["natural_box"] = summary["natural_box"]
    print(json.dumps(brief, indent=1))
    return 0


def _render_outputs(args, summary, mesh, traj) -> list[str]:
    """--video / --plot / --overlay; adds camera and natural_box to the summary (and rewrites
    the summary JSON if --out was given)."""
    from fitting import soft_curves
    from jaxlips.io.video import write_video
    from jaxlips.render.camera import Camera, natural_box
    from jaxlips.render.overlay import overlay_sheet
    from jaxlips.render.painter import render_frames

    if args.mouth_px < 16:
        raise ValueError(f"--mouth-px must be at least 16, got {args.mouth_px}")
    camera = Camera.around_mouth(mesh, args.mouth_px)
    pos, dam, t = traj.with_rest()
    files = []
    summary["camera"] = {k: getattr(camera, k) for k in ("x0", "y0", "pixel", "width", "height")}
    summary["camera"]["mouth_px"] = int(args.mouth_px)
    summary["natural_box"] = list(natural_box(mesh, camera))
    summary["rendered_frames"] = int(len(pos))
    if args.video:
        write_video(args.video, render_frames(mesh, pos, dam, camera), args.fps)
        files.append(str(args.video))
    if args.plot:
        from analysis import plot_curves

        curves = soft_curves(mesh, pos, dam, t)
        plot_curves(curves, args.plot, title=f"{summary['scenario']}: soft metrics (profile_metrics)")
        files.append(str(args.plot))
    if args.overlay:
        overlay_sheet(mesh, camera, pos, dam, t, args.overlay)
        files.append(str(args.overlay))
    if args.out is not None:
        base = os.path.join(args.out, summary["scenario"])
        _write_summary(base + ".json", {k: v for k, v in summary.items() if k != "files"})
    return files
