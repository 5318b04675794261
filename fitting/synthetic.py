"""A synthetic target with known parameters: simulate → hard-render a video → OpenCV extraction.

This is the built-in default of ``jaxlips fit`` (and the README's main command): it exercises the
whole chain the real use goes through (pixels, the paper's threshold/contour pipeline, normalisation
by the mouth box), so recovering the parameters from it tests the fitter honestly.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jaxlips.lips.parameters import PARAMETER_INFO
from jaxlips.lips.mesh import LipMesh, mouth_mesh
from jaxlips.io.video import write_video
from jaxlips.render.camera import Camera, natural_box
from jaxlips.render.painter import render_frames
from jaxlips.lips.simulate import simulate

from .problem import OPENING_RISE, fit_scene
from .target import Target

__all__ = ["SyntheticVideo", "synthetic_video", "TRUE_PARAMETERS"]

#: Parameters of the built-in synthetic mouth (the ``single`` preset with evaporation).
TRUE_PARAMETERS = {"glue_strength": 0.08, "evaporation_rate": 100.0}


@dataclass
class SyntheticVideo:
    """A rendered synthetic mouth: its frames' curves as extracted from pixels, and how it was made."""

    target: Target
    curves: object  # analysis.Curves
    truth: dict[str, float]
    mesh: LipMesh
    camera: Camera
    box: tuple[int, int, int, int]
    fps: float
    video: Path | None


def synthetic_video(
    *,
    scenario: str = "single",
    resolution="coarse",
    truth: dict[str, float] | None = None,
    duration: float = 0.8,
    fps: float = 60.0,
    mouth_px: int = 240,
    video: str | os.PathLike | None = None,
    dtype=jnp.float32,
    dt_max: float | None = None,
    rise: float = OPENING_RISE,
    method: str = "threshold",
    threshold="auto",
    teeth: bool = False,
    hull: bool = False,
    activation=None,
    glue_profile=None,
    phase: float = 0.0,
    start: float = 0.0,
    event: bool = False,
) -> SyntheticVideo:
    """Simulate ``scenario`` with ``truth`` (glue_strength, evaporation_rate, optionally onset,
    muscle_gain, rise or any other scalar of :class:`~jaxlips.lips.parameters.LipParameters`;
    ``activation``: (times, values) rows of a(t) instead of the preset's;
    ``glue_profile``: (x, g) rows of the glue along the mouth line, its mean then ``truth``'s glue
    strength if given), render it (mouth ``mouth_px`` wide) and extract its curves with :mod:`analysis`
    (box: the rendered mouth's natural box; ``method``, ``threshold``, ``teeth``, ``hull``: as
    :func:`analysis.extract`). ``video``: also write the frames as an MP4 there.
    ``phase`` (in [0, 1), frames): the camera's frames fall that fraction of a frame before the frame
    grid of the clip's clock — the simulation starts at rest at −phase/fps, the muscles still start at
    their onset — and the target keeps those times (its first frame at −phase/fps): the same mouth
    filmed by a camera started at another instant (:mod:`fitting.systematic`). ``start`` (s, clip
    time): the simulation starts at rest there (less the phase), with the moisture of that time, and
    ``duration`` counts from there: a fit's simulation origin (:func:`fitting.make_problem`).
    ``event``: the breaking law of :func:`~fitting.problem.fit_scene` (the smooth damage by default)."""
    from analysis import extract

    truth = dict(TRUE_PARAMETERS if truth is None else truth)
    mesh = mouth_mesh(resolution) if isinstance(resolution, (str, tuple)) else resolution
    # every scalar parameter given (a fit's values: the ramp time ``rise`` too, which the systematic
    # term's renders of the fitted mouth must use); the knots of an array parameter are not scalars
    params = {k: v for k, v in truth.items() if k in PARAMETER_INFO}
    rise = float(params.pop("rise", rise))  # the scene's ramp
    if not 0.0 <= phase < 1.0:
        raise ValueError(f"phase must be in [0, 1) frames, got {phase}")
    scene = fit_scene(scenario, mesh, fps=fps, dtype=dtype, dt_max=dt_max, rise=rise, activation=activation,
                      glue_profile=glue_profile, event=event, **params)
    origin = float(start) - phase / fps
    if origin:
        scene = scene.starting_at(origin)
    # the first video frame is the mouth at rest (t = 0), then one frame per simulated frame
    positions, damage, _ = simulate(scene, duration).with_rest()
    camera = Camera.around_mouth(mesh, mouth_px)
    box = natural_box(mesh, camera)
    frames = list(render_frames(mesh, positions, damage, camera))
    path = None
    if video is not None:
        path = Path(video)
        write_video(path, frames, fps)
    times = origin + np.arange(len(frames)) / fps
    # Our renders show a dark cavity and no teeth, which the paper's threshold measures as the soft
    # metrics do (within ~1 px; the measurement model's insets were calibrated on it). The inner-lip
    # method (analysis' default, for real mouths) measured the paper mesh's renders 0.05 W high and
    # 0.16 W narrow at this session's state, so the synthetic targets keep the threshold.
    curves = extract(list(zip(times, frames)), box=box, fps=fps, check_mouth=False, method=method, threshold=threshold,
                     teeth=teeth, hull=hull)
    target = Target.from_curves(curves, source=f"synthetic {scenario} mouth")
    if origin:  # from_curves starts the clock at the first frame: keep the camera's times instead
        target = dataclasses.replace(target, t=target.t + times[0])
    return SyntheticVideo(
        target=target,
        curves=curves,
        truth=truth,
        mesh=mesh,
        camera=camera,
        box=box,
        fps=fps,
        video=path,
    )
