"""Named sticky-lip presets: the paper's three animations.

Presets (:data:`SCENARIOS`):

* ``nonsticky`` — no glue: the saliva layer starts broken, the lips part along the whole width at once;
* ``single`` — uniform glue g = 0.08: the opening starts at the centre and zippers to the corners;
* ``double`` — glue 0.08 with 0.3 on the central elements (a 4 mm patch) and a two-stage muscle
  activation (:data:`DOUBLE_ACTIVATION`): two openings either side of a stuck central bridge, which
  holds until the muscles pull harder and then breaks, and they merge (the paper: about frame 45 at
  60 fps; ours one opening from frame 46 on the coarse mesh, 44 on the medium and 43 on the paper
  mesh, frame 1 at 1/60 s);
* ``speech`` — uniform glue 0.08, evaporation 20 /s, and a muscle activation over 3 s with three
  syllables (:data:`SPEECH_ACTIVATION`): the mouth opens, closes, the saliva re-forms
  (:mod:`jaxlips.lips.contact`) and the next opening zips from the centre again, drier each time.

``nonsticky`` and ``single`` are the paper's one-ramp muscle activation; all use the hard breaking
switch (forward animations). Any of them takes an activation a(t) instead (``activation=(times, values)``, linear in
between); the command ``jaxlips simulate`` runs them (:mod:`jaxlips.cli.simulate`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import jax.numpy as jnp
import numpy as np

from jaxlips.lips.activation import ActivationCurve
from jaxlips.lips.constants import DEFAULT_LAMBDA_MAX, GLUE_STRENGTH, PATCH_GLUE_STRENGTH, PATCH_WIDTH
from jaxlips.lips.glue_profile import profile_glue
from jaxlips.lips.mesh import mouth_mesh
from jaxlips.lips.saliva import glue_pattern
from jaxlips.lips.scene import Scene, make_scene

__all__ = ["Scenario", "SCENARIOS", "SPEECH_ACTIVATION", "DOUBLE_ACTIVATION", "DOUBLE_PATCH_STRENGTH",
           "PAPER_DOUBLE", "scenario_scene", "broken_time", "zipper_inversions"]

#: The ``speech`` preset's a(t) rows (s, activation): three syllables, each a 0.2 s rise to a
#: different peak, a 0.15 s hold and a 0.2 s release, 0.4–0.5 s closed between them.
SPEECH_ACTIVATION = (
    (0.0, 0.1, 0.3, 0.45, 0.65, 1.1, 1.3, 1.45, 1.65, 2.1, 2.3, 2.45, 2.65, 3.0),
    (0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.8, 0.8, 0.0, 0.0, 1.2, 1.2, 0.0, 0.0),
)


#: The ``double`` preset's a(t) rows (s, activation): a rise to 0.7 in 0.25 s, which parts the uniform
#: glue (0.08) at both sides of the central patch but not the patch, held to 0.7 s, then a rise to 1.4
#: by 0.75 s, which breaks the central bridge. Measured (hard switch, float32, 60 fps, frame 1 at
#: 1/60 s), two openings then one, as a camera sees them (the front-most strand, the soft metrics'
#: count) and in the state (:func:`~jaxlips.lips.openings.open_segments`): coarse mesh frames 15–45,
#: one from 46 (the rendered video measured by both analysis methods the same); medium 12–43, one
#: from 44; paper mesh 10–42, one from 43 (the state's rear strands 10–43): the paper's "about frame
#: 45". Why a time course: with the paper's one ramp (complete at 0.25 s) the bridge broke at frames
#: 11–12 whatever the central glue (the pull only grows), so its timing would be set by the glue and
#: the mesh; here it is set by the second rise. Why these values (grids of hold h, second level L and
#: patch p, 56 frames): on the paper mesh the front strand of the bridge (what a camera sees; the
#: lips roll outward, so the front breaks before the strands behind it) broke during the hold for
#: p = 0.24 (frame 14, while the rear strands held to 41: one visible opening from frame 15), held
#: for p ≥ 0.3 (0.3, 0.36, 0.45: merges at 42–44); the coarse bridge broke at the second rise only for
#: L/p ≳ 4.6 (p = 0.3: L = 1.2 never broke it within 56 frames, L = 1.4, 1.5, 1.6 merged at 45, 44,
#: 44). So p = 0.3 and L = 1.4, the smallest pair that does both.
DOUBLE_ACTIVATION = ((0.0, 0.25, 0.7, 0.75), (0.0, 0.7, 0.7, 1.4))
#: The ``double`` preset's glue on its central patch (the paper's one stronger element had 0.18: with
#: it the bridge broke during the hold on every mesh; 0.24 held the paper mesh's rear strands but not
#: the front one, see :data:`DOUBLE_ACTIVATION`).
DOUBLE_PATCH_STRENGTH = 0.3
@dataclass(frozen=True)
class Scenario:
    """A preset. ``glue``: "none", "uniform" or "central"; ``glue_strength`` the uniform/base value,
    ``patch_strength`` the central value; the rest as :func:`jaxlips.lips.scene.make_scene`."""

    name: str
    description: str
    glue: str
    glue_strength: float = GLUE_STRENGTH
    patch_strength: float = PATCH_GLUE_STRENGTH
    patch_width: float = PATCH_WIDTH
    lambda_max: float = DEFAULT_LAMBDA_MAX
    initial_moisture: float = 100.0
    critical_moisture: float = 100.0
    evaporation_rate: float = 0.0
    duration: float = 1.0
    activation: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # (times, values); None: one ramp


SCENARIOS: dict[str, Scenario] = {
    "nonsticky": Scenario("nonsticky", "no glue: the lips part along the whole width at once", "none", 0.0),
    "single": Scenario("single", "uniform glue 0.08: one opening zippering from the centre to the corners", "uniform"),
    "double": Scenario(
        "double", "glue 0.08 with 0.3 on the central elements, a two-stage pull: two openings, then the bridge breaks",
        "central", patch_strength=DOUBLE_PATCH_STRENGTH, activation=DOUBLE_ACTIVATION,
    ),
    "speech": Scenario(
        "speech", "uniform glue 0.08, evaporation 20 /s, three syllables: the lips open, close and stick again",
        "uniform", evaporation_rate=20.0, duration=3.0, activation=SPEECH_ACTIVATION,
    ),
}

#: The paper's own double opening (Leach & Maddock): 0.18 on the central elements and the one ramp,
#: ``scenario_scene(PAPER_DOUBLE, mesh)``. Its bridge breaks at frame 11–12 (coarse mesh: two openings
#: at frames 9–10, one from 11): the mechanics of two openings and their merge in 0.2 s of simulation,
#: which the checks of the renderer and the time step use.
PAPER_DOUBLE = Scenario("double", "the paper's: glue 0.08 with 0.18 on the central elements, one ramp", "central")


def scenario_scene(
    name: str | Scenario,
    mesh="paper",
    *,
    glue_strength: float | None = None,
    evaporation_rate: float | None = None,
    lambda_max: float | None = None,
    initial_moisture: float | None = None,
    activation=None,
    glue_profile=None,
    hard: bool = True,
    **scene_kw,
) -> tuple[Scene, Scenario]:
    """The :class:`~jaxlips.lips.scene.Scene` of a preset, with optional overrides (``mesh``: a
    LipMesh or a resolution for :func:`~jaxlips.lips.mesh.mouth_mesh`; ``scene_kw`` go to
    :func:`~jaxlips.lips.scene.make_scene`).

    Presets are forward animations, so by default they use the hard (zero-temperature) breaking
    switch, which gives the paper's sharp behaviour; ``hard=False`` gives the smooth damage at the
    default temperature (for fitting and gradients).

    ``activation``: (times, values) rows of a(t) (s, ≥ 0; linear in between) instead of the preset's.
    ``rise`` (in ``scene_kw``, s): the one ramp of that rise, also for a preset with its own time course
    (``double``, ``speech``).
    ``glue_profile``: (x, g) rows of the glue along the mouth line (x ∈ [−1, 1] corner to corner, g ≥ 0;
    linear in between, :func:`~jaxlips.lips.glue_profile.profile_glue`) instead of the preset's glue;
    ``glue_strength`` then becomes the profile's mean.

    Returns (scene, scenario) where ``scenario`` has the overrides applied.
    """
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
    if activation is None and scene_kw.get("rise") is not None and sc.activation is not None:
        upd["activation"] = None  # a rise asks for the one ramp instead of the preset's time course
    if activation is not None:
        times, values = (tuple(float(v) for v in np.ravel(a)) for a in activation)
        upd["activation"] = (times, values)
        upd["duration"] = times[-1] if times[-1] > 0 else sc.duration
    sc = replace(sc, **upd)
    if isinstance(mesh, str) or not hasattr(mesh, "saliva_elements"):
        mesh = mouth_mesh(mesh)
    broken = sc.glue == "none" or (sc.glue_strength == 0 and sc.glue != "central")
    if sc.glue == "central" and sc.glue_strength > 0:
        pattern = glue_pattern(mesh, "central", patch_ratio=sc.patch_strength / sc.glue_strength,
                               patch_width=sc.patch_width)
    else:
        pattern = glue_pattern(mesh, "uniform")
    if glue_profile is not None:
        if broken:
            raise ValueError(f"a glue profile needs a sticky scenario; {sc.name!r} has no glue")
        strength, pattern = profile_glue(mesh, *glue_profile)
        sc = replace(sc, glue_strength=strength)
    curve = None
    if sc.activation is not None:
        curve = ActivationCurve.table(*sc.activation, dtype=scene_kw.get("dtype", jnp.float32))
    scene = make_scene(
        mesh,
        glue_strength=sc.glue_strength,
        glue_pattern=pattern,
        lambda_max=sc.lambda_max,
        initial_moisture=sc.initial_moisture,
        critical_moisture=sc.critical_moisture,
        evaporation_rate=sc.evaporation_rate,
        broken=broken,
        hard=hard,
        activation=curve,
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


def zipper_inversions(frames_a: np.ndarray, frames_b: np.ndarray) -> int:
    """The number of pairs of saliva elements that break in opposite orders in two runs: strictly
    before one another in one (break frames from :func:`broken_time`, −1 never) and strictly after
    in the other, an element that never breaks counting as breaking last. Elements that break in the
    same frame of one run are a tie, not an order: 0 means the same zipper."""
    big = np.iinfo(np.int64).max // 4
    a = np.where(np.asarray(frames_a) < 0, big, np.asarray(frames_a, np.int64))
    b = np.where(np.asarray(frames_b) < 0, big, np.asarray(frames_b, np.int64))
    da, db = a[:, None] - a[None, :], b[:, None] - b[None, :]
    return int(np.sum((da < 0) & (db > 0)))
