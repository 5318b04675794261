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
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time as _time
from dataclasses import asdict, dataclass, replace

import numpy as np

__all__ = ["Scenario", "SCENARIOS", "scenario_scene", "run_scenario", "broken_time", "add_parser", "run_simulate"]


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
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.splitext(path)[1])
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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
    **overrides,
) -> dict:
    """Simulate a preset; if ``out`` is given write ``out/NAME.npz`` and ``out/NAME.json``.

    Runs in chunks of frames (one compiled chunk, state carried over) so progress can be reported.
    Returns the summary dict (plus ``"trajectory"`` arrays under the key ``"arrays"``).
    """
    import jax
    import jax.numpy as jnp

    from .mesh import mouth_mesh
    from .scene import simulate

    if dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    mesh = mouth_mesh(resolution)
    scene, sc = scenario_scene(name, mesh, fps=fps, hard=hard, dtype=jnp.dtype(dtype), **overrides)
    duration = sc.duration if duration is None else float(duration)
    t0 = _time.perf_counter()
    traj = simulate(scene, duration)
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
        "parameters": {k: v for k, v in asdict(sc).items() if k not in ("name", "description")},
        "resolution": resolution if isinstance(resolution, str) else list(resolution),
        "elements": int(mesh.num_elements),
        "nodes": int(mesh.num_nodes),
        "fps": fps,
        "dt": scene.dt,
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
    summary["arrays"] = {"damage": damage, "time": time, "gap": gap}
    return summary


def _resolution(text: str):
    if "," in text or "x" in text:
        parts = text.replace("x", ",").split(",")
        try:
            return tuple(int(p) for p in parts)
        except ValueError:
            raise argparse.ArgumentTypeError(f"bad resolution {text!r}") from None
    return text


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "simulate",
        help="run a sticky-lip scenario (nonsticky, single, double)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", choices=sorted(SCENARIOS))
    p.add_argument("--resolution", type=_resolution, default="paper", help="coarse, medium, paper or nx,ny,nz")
    p.add_argument("--duration", type=float, default=None, help="simulated time in s (default: the preset's, 1 s)")
    p.add_argument("--fps", type=float, default=60.0)
    p.add_argument("--out", default=None, help="output directory (default: print the summary only)")
    p.add_argument("--glue-strength", type=float, default=None)
    p.add_argument("--evaporation-rate", type=float, default=None)
    p.add_argument("--lambda-max", type=float, default=None)
    p.add_argument("--initial-moisture", type=float, default=None)
    p.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    p.add_argument(
        "--smooth", action="store_true",
        help="smooth (differentiable) damage at the default temperature instead of the hard switch",
    )
    p.set_defaults(func=run_simulate)
    return p


def run_simulate(args: argparse.Namespace) -> int:
    from .errors import JaxlipsError

    if args.duration is not None and not args.duration > 0:
        raise JaxlipsError(f"--duration must be positive, got {args.duration}")
    if not args.fps > 0:
        raise JaxlipsError(f"--fps must be positive, got {args.fps}")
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
            glue_strength=args.glue_strength,
            evaporation_rate=args.evaporation_rate,
            lambda_max=args.lambda_max,
            initial_moisture=args.initial_moisture,
        )
    except ValueError as exc:
        raise JaxlipsError(str(exc)) from exc
    summary.pop("arrays")
    brief = {k: summary[k] for k in ("scenario", "frames", "dt", "steps_per_frame", "wall_time_s", "mouth_width")}
    brief["max_opening_over_width"] = max(summary["max_opening_per_frame"]) / summary["mouth_width"]
    brief["files"] = summary.get("files", [])
    print(json.dumps(brief, indent=1))
    return 0
