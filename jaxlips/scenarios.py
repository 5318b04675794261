"""Named sticky-lip presets (the paper's three animations) and the ``jaxlips simulate`` subcommand.

Presets (:data:`SCENARIOS`):

* ``nonsticky`` — no glue: the saliva layer starts broken, the lips part along the whole width at once;
* ``single`` — uniform glue g = 0.08: the opening starts at the centre and zippers to the corners;
* ``double`` — glue 0.08 with 0.18 on the central elements (a 4 mm patch): two openings either side
  of a stuck central bridge, which then breaks and they merge (the paper: about frame 45 at 60 fps).

``jaxlips simulate SCENARIO [--resolution R] [--duration S] [--fps 60] [--out DIR]`` writes
``DIR/SCENARIO.npz`` (``positions`` (F, N, 3), ``displacement``, ``damage`` (F, S), ``time`` (F,),
``gap`` (F, C), ``elements``, ``saliva_elements``, ``upper_contour``, ``lower_contour``) and
``DIR/SCENARIO.json`` (scenario, parameters, frames, the time/frame each saliva element broke, mouth
corners and width), both atomically. Presets break with the hard switch (``--smooth``: the
differentiable damage at the default temperature τ). ``--glue-strength`` (uniform glue; for ``double`` the base
value, the patch keeping its ratio 0.18/0.08 to it), ``--evaporation-rate``, ``--lambda-max`` and
``--initial-moisture`` override the preset.

Rendering (:mod:`jaxlips.render`, camera :meth:`~jaxlips.render.Camera.around_mouth` with the mouth
``--mouth-px`` pixels wide, default 480): ``--video out.mp4`` writes the hard-rendered frames at
``--fps``, the first one the mouth at rest, ready for ``jaxlips extract``; the summary then holds the
``camera`` and the rendered mouth's ``natural_box`` (x, y, w, h in pixels: the corners at rest), the
box to give ``jaxlips extract --box``. ``--plot curves.png`` draws the soft (differentiable) opening
metrics per frame (:func:`~jaxlips.render.profile_metrics`, rest frame included) in the layout of
``jaxlips extract --plot``; ``--overlay sheet.png`` writes a contact sheet of rendered frames with the
soft opening mask's 0.5 contour (:func:`~jaxlips.render.raster_mask`) drawn on them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time as _time
from dataclasses import asdict, dataclass, replace

import numpy as np

__all__ = [
    "Scenario", "SCENARIOS", "scenario_scene", "run_scenario", "broken_time", "with_rest", "soft_curves",
    "add_parser", "run_simulate",
]


@dataclass(frozen=True)
class Scenario:
    """A preset. ``glue``: "none", "uniform" or "central"; ``glue_strength`` the uniform/base value,
    ``patch_strength`` the central value; the rest as :func:`jaxlips.scene.make_scene`."""

    name: str
    description: str
    glue: str
    glue_strength: float = 0.08
    patch_strength: float = 0.18
    patch_width: float = 4e-3
    lambda_max: float | None = None  # None → scene.DEFAULT_LAMBDA_MAX
    initial_moisture: float = 100.0
    critical_moisture: float = 100.0
    evaporation_rate: float = 0.0
    duration: float = 1.0


SCENARIOS: dict[str, Scenario] = {
    "nonsticky": Scenario("nonsticky", "no glue: the lips part along the whole width at once", "none", 0.0),
    "single": Scenario("single", "uniform glue 0.08: one opening zippering from the centre to the corners", "uniform"),
    "double": Scenario(
        "double", "glue 0.08 with 0.18 on the central elements: two openings, then the bridge breaks", "central"
    ),
}


def scenario_scene(
    name: str | Scenario,
    mesh="paper",
    *,
    glue_strength: float | None = None,
    evaporation_rate: float | None = None,
    lambda_max: float | None = None,
    initial_moisture: float | None = None,
    hard: bool = True,
    **scene_kw,
):
    """The :class:`~jaxlips.scene.Scene` of a preset, with optional overrides.

    Presets are forward animations, so by default they use the hard (zero-temperature) breaking
    switch, which gives the paper's sharp behaviour; ``hard=False`` gives the smooth damage at the
    default temperature (for fitting and gradients).

    Returns (scene, scenario) where ``scenario`` has the overrides applied.
    """
    from .mesh import mouth_mesh
    from .saliva import central_patch_glue, uniform_glue
    from .scene import DEFAULT_LAMBDA_MAX, make_scene

    sc = SCENARIOS[name] if isinstance(name, str) else name
    if isinstance(name, str) and name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}: use one of {', '.join(SCENARIOS)}")
    upd = {}
    if glue_strength is not None:
        if sc.glue == "central" and sc.glue_strength > 0:
            upd["patch_strength"] = sc.patch_strength * glue_strength / sc.glue_strength
        upd["glue_strength"] = float(glue_strength)
    for k, v in (("evaporation_rate", evaporation_rate), ("lambda_max", lambda_max), ("initial_moisture", initial_moisture)):
        if v is not None:
            upd[k] = float(v)
    sc = replace(sc, **upd)
    if sc.lambda_max is None:
        sc = replace(sc, lambda_max=DEFAULT_LAMBDA_MAX)
    if isinstance(mesh, str) or not hasattr(mesh, "saliva_elements"):
        mesh = mouth_mesh(mesh)
    broken = sc.glue == "none" or (sc.glue_strength == 0 and sc.glue != "central")
    if sc.glue == "central":
        glue = central_patch_glue(mesh, sc.patch_strength, sc.glue_strength, sc.patch_width)
    else:
        glue = uniform_glue(mesh, sc.glue_strength)
    scene = make_scene(
        mesh,
        glue=glue,
        lambda_max=sc.lambda_max,
        initial_moisture=sc.initial_moisture,
        critical_moisture=sc.critical_moisture,
        evaporation_rate=sc.evaporation_rate,
        broken=broken,
        hard=hard,
        **scene_kw,
    )
    return scene, sc


def broken_time(damage: np.ndarray, time: np.ndarray, level: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Per saliva element, the first frame index (−1: never) and time (NaN) where damage ≥ ``level``."""
    damage = np.asarray(damage)
    hit = damage >= level
    frame = np.where(hit.any(0), hit.argmax(0), -1)
    t = np.where(frame >= 0, np.asarray(time)[np.maximum(frame, 0)], np.nan)
    return frame, t


def _atomic_write(path: str, write) -> None:
    """Write ``path`` whole or not at all: ``write`` gets a binary file handle."""
    from .io.atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        write(fh)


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
) -> dict:
    """Simulate a preset; if ``out`` is given write ``out/NAME.npz`` and ``out/NAME.json``.

    With ``progress``, the frame count is reported on stderr about every tenth of the run.
    ``formulation``: ``"scaled"`` (default) or ``"reference"`` (:func:`jaxlips.scene.make_scene`).
    Returns the summary dict (plus ``"trajectory"`` arrays under the key ``"arrays"``).
    """
    import jax
    import jax.numpy as jnp

    from .mesh import mouth_mesh
    from .scene import simulate, stable_step_estimate

    if dtype == "float64":
        jax.config.update("jax_enable_x64", True)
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
    open_cols = (gap > 5e-4).sum(1)
    summary = {
        "scenario": sc.name,
        "description": sc.description,
        # the preset's default duration is not a parameter of the run: "duration" below is the time simulated
        "parameters": {k: v for k, v in asdict(sc).items() if k not in ("name", "description", "duration")},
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
        "muscle_gain": float(scene.muscles.gain),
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
        _atomic_write(base + ".npz", lambda fh: np.savez_compressed(fh, **arrays))
        _atomic_write(base + ".json", lambda fh: fh.write(json.dumps(summary, indent=1).encode()))
        summary["files"] = [base + ".npz", base + ".json"]
    if progress:
        print(f"{sc.name}: {len(time)} frames in {wall:.1f} s", file=sys.stderr)
    summary["arrays"] = {
        "damage": damage, "time": time, "gap": gap, "u": u, "initial_damage": np.asarray(scene.initial_damage),
    }
    return summary


def with_rest(mesh, u, damage, initial_damage, time):
    """Positions (F+1, N, 3), damage (F+1, S) and times (F+1,) with the rest frame first."""
    pos = np.concatenate([np.asarray(mesh.nodes)[None], np.asarray(mesh.nodes)[None] + u])
    dam = np.concatenate([np.asarray(initial_damage, damage.dtype)[None], damage])
    t = np.concatenate([[0.0], np.asarray(time, float)])
    return pos, dam, t


def soft_curves(mesh, positions, damage, time):
    """:class:`analysis.Curves` of the soft profile metrics, one row per frame (jit + vmap over frames)."""
    import jax
    import jax.numpy as jnp

    from analysis import Curves

    from .render import MouthOutline, profile_metrics

    outline = MouthOutline.of(mesh)
    f = jax.jit(jax.vmap(lambda x, d: profile_metrics(outline, x, d)))
    m = {k: np.asarray(v, dtype=float) for k, v in f(jnp.asarray(positions), jnp.asarray(damage)).items()}
    n = len(time)
    return Curves(
        frame=np.arange(n, dtype=np.int64),
        t=np.asarray(time, float),
        count=np.rint(m["count"]).astype(np.int64),
        area=m["area"],
        width=m["width"],
        height=m["height"],
        total_area=m["total_area"],
        mouth_width_px=float("nan"),
        info={"source": "jaxlips.render.profile_metrics (soft)"},
    )


def overlay_sheet(mesh, camera, positions, damage, time, path, *, tiles: int = 8, tile_width: int = 320):
    """Contact sheet (PNG/JPG, written atomically) of ``tiles`` rendered frames spread over the run,
    each with the soft mask's 0.5 contour drawn in green and its frame index and time."""
    import cv2
    import jax
    import jax.numpy as jnp

    from .render import MouthOutline, raster_mask, render_frame

    outline = MouthOutline.of(mesh)
    pix = jnp.asarray(camera.pixel_centres().reshape(-1, 2))
    mask_fn = jax.jit(lambda x, d: raster_mask(outline, x, d, pix, camera.pixel))
    pick = np.unique(np.linspace(0, len(positions) - 1, min(tiles, len(positions))).round().astype(int))
    imgs = []
    for f in pick:
        img = render_frame(mesh, positions[f], damage[f], camera)
        m = np.asarray(mask_fn(jnp.asarray(positions[f]), jnp.asarray(damage[f]))).reshape(camera.height, camera.width)
        contours, _ = cv2.findContours((m >= 0.5).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, contours, -1, (0, 230, 0), 1, cv2.LINE_AA)
        s = tile_width / img.shape[1]
        img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
        cv2.rectangle(img, (0, 0), (img.shape[1], 16), (0, 0, 0), -1)
        label = f"#{f} t={time[f]:.3f}s mask contours={len(contours)}"
        cv2.putText(img, label, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        imgs.append(img)
    cols = min(4, len(imgs))
    rows = -(-len(imgs) // cols)
    h, w = imgs[0].shape[:2]
    sheet = np.full((rows * (h + 4), cols * (w + 4), 3), 40, np.uint8)
    for i, img in enumerate(imgs):
        r, c = divmod(i, cols)
        sheet[r * (h + 4) + 2 : r * (h + 4) + 2 + h, c * (w + 4) + 2 : c * (w + 4) + 2 + w] = img
    ext = os.path.splitext(str(path))[1].lower() or ".png"
    if ext not in (".png", ".jpg", ".jpeg"):
        raise ValueError(f"{path}: the overlay sheet must be .png or .jpg")
    ok, data = cv2.imencode(ext, sheet)
    if not ok:
        raise ValueError(f"could not encode the overlay sheet as {ext}")
    _atomic_write(str(path), lambda fh: fh.write(data.tobytes()))
    return len(imgs)


def _resolution(text: str):
    if "," in text or "x" in text:
        parts = text.replace("x", ",").split(",")
        try:
            return tuple(int(p) for p in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"bad resolution {text!r}") from None
    return text


#: the break stretch at full glue (jaxlips.scene.DEFAULT_LAMBDA_MAX, written out so that the parser
#: is built without importing jax; a test checks the two agree)
_HELP_LAMBDA_MAX = 1.8

_SIMULATE_DESCRIPTION = """\
Simulate one of the paper's sticky-lip animations on the procedural mouth mesh and write its
trajectory and summary:

  nonsticky  no glue: the lips part along the whole width at once
  single     uniform glue 0.08: one opening zippering from the centre to the corners
  double     glue 0.08 with 0.18 on a 4 mm central patch: two openings, then the bridge breaks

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
"""


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "simulate",
        help="run a sticky-lip scenario (nonsticky, single, double)",
        description=_SIMULATE_DESCRIPTION,
        epilog=_SIMULATE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", choices=sorted(SCENARIOS), help="the preset: nonsticky, single or double")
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
                        "0 for nonsticky; for double the base value, the patch keeping its ratio 0.18/0.08)")
    p.add_argument("--evaporation-rate", type=float, default=None, metavar="PHI",
                   help="saliva evaporation rate in moisture units per s (moisture starts at 100; "
                        "default the preset's, 0 /s: no evaporation)")
    p.add_argument("--lambda-max", type=float, default=None, metavar="L",
                   help=f"stretch ratio at which fully glued, fully moist saliva breaks, dimensionless "
                        f"(default {_HELP_LAMBDA_MAX:g})")
    p.add_argument("--initial-moisture", type=float, default=None, metavar="M",
                   help="saliva moisture at t = 0, in moisture units (default 100, the critical moisture)")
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
    from .errors import JaxlipsError

    if args.duration is not None and not args.duration > 0:
        raise JaxlipsError(f"--duration must be positive, got {args.duration}")
    if not args.fps > 0:
        raise JaxlipsError(f"--fps must be positive, got {args.fps}")
    from .io.atomic import check_writable

    if args.out is not None:  # every output location is checked before the simulation runs
        check_writable(args.out, folder=True)
    for path in (args.video, args.plot, args.overlay):
        if path:
            check_writable(path)
    try:
        summary = run_scenario(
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
        )
    except ValueError as exc:
        raise JaxlipsError(str(exc)) from exc
    arrays = summary.pop("arrays")
    render_files = []
    if args.video or args.plot or args.overlay:
        from .mesh import mouth_mesh

        try:
            mesh = mouth_mesh(args.resolution)
            render_files = _render_outputs(
                args, summary, mesh, arrays["u"], arrays["damage"], arrays["time"], arrays["initial_damage"]
            )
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


def _render_outputs(args, summary, mesh, u, damage, time, d0) -> list[str]:
    """--video / --plot / --overlay; adds camera and natural_box to the summary (and rewrites
    the summary JSON if --out was given)."""
    from .render import Camera, natural_box, render_frames, write_video

    if args.mouth_px < 16:
        raise ValueError(f"--mouth-px must be at least 16, got {args.mouth_px}")
    camera = Camera.around_mouth(mesh, args.mouth_px)
    pos, dam, t = with_rest(mesh, u, damage, d0, time)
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
        keep = {k: v for k, v in summary.items() if k != "files"}
        _atomic_write(base + ".json", lambda fh: fh.write(json.dumps(keep, indent=1).encode()))
    return files
