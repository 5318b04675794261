"""Which part of a clip a one-opening fit sees, and where its muscles start: rules, not constants per clip.

A clip of speech opens and closes many times; the one-ramp model of a fit follows one opening. The
rule (moved here from the research notebook, where it was tuned on the TaL and GRID clips):

* :func:`first_opening`: the first frame that is open — at least one opening wider than
  :data:`MIN_WIDTH` of the mouth — for :data:`OPEN_FRAMES` frames in a row, after
  :data:`REST_FRAMES` closed frames (a mouth that is open from the first frame has no rest to
  start from, so its first opening is the next one).
* :func:`opening_window`: from :data:`LEAD` s before that frame (the lips start to move before they
  part) to the frame before the mouth closes again, at most :data:`MAX_DURATION` s.
* :func:`aligned_onset`: the muscles' onset that puts the model's first opening on the video's: one
  simulation from onset 0 tells how long the model takes to open, and the onset is the video's
  opening time less that delay.
* :func:`evaporation_start`: the evaporation rate a fit starts from, low enough that the lips are not
  dry by the video's first opening (the moisture runs on the clip's clock).
* :func:`simulation_origin`: where the fit's simulation starts at rest — :data:`ORIGIN_MARGIN` s
  before the start onset (the muscles are off before it, so a mouth at rest there is the mouth the
  clip shows), not later than the window's first frame. All times are the clip's (0 at its first
  frame): the moisture at the window is the moisture of its time. An onset before the clip's first
  frame (a mouth already opening when the video starts) puts the origin before 0 too: the muscles'
  pull before the first frame is simulated, not skipped, and the moisture there is M₀ − φt > M₀.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .errors import FitError
from .problem import FitProblem, make_problem, simulated_curves, unknowns
from .target import Target

__all__ = [
    "REST_FRAMES", "OPEN_FRAMES", "MIN_WIDTH", "LEAD", "MAX_DURATION", "is_open", "first_opening",
    "opening_window", "aligned_onset", "onset_realignment", "ORIGIN_MARGIN", "simulation_origin",
    "MOISTURE_LEFT", "evaporation_start",
]

#: closed frames required before an opening counts as the first (the mouth at rest)
REST_FRAMES = 3
#: consecutive open frames that make an opening (one open frame can be a blink of the analysis)
OPEN_FRAMES = 2
#: the smallest width (over the mouth width W) that counts as open
MIN_WIDTH = 0.02
#: seconds of the window before the first open frame
LEAD = 0.15
#: the longest window (s). One opening of speech lasts ~0.1–0.4 s and the window ends where the mouth
#: closes; a mouth that stays open shows the corners break late, one column at a time, as the
#: evaporation lowers their threshold (the ``single`` preset: frames 25–58 after the first at 8), and
#: those late breaks are what tells the evaporation rate from the glue strength (a ``single`` video,
#: true 60 /s, with a first version of the event law: 55 ± 73 /s from a 0.45 s window; 54.5 ± 8.3 from
#: the whole 1 s clip with the measurement's systematic term; benchmarks/preset_recovery.py)
MAX_DURATION = 1.0
#: :func:`evaporation_start`: the share of the initial moisture a fit's start has used up by the
#: video's first opening, at most
MOISTURE_LEFT = 0.5
#: seconds the fit's simulation starts before the start onset (the fit may move the onset earlier by
#: this much before the model starts with its muscles already pulling)
ORIGIN_MARGIN = 0.2


def is_open(count, width) -> np.ndarray:
    """(T,) bool: at least one opening, the largest wider than :data:`MIN_WIDTH`."""
    return (np.asarray(count) > 0) & (np.asarray(width) > MIN_WIDTH)


def first_opening(t, opened, after: float = 0.0) -> int:
    """Index of the first frame at or after ``after`` (s) that opens after :data:`REST_FRAMES` closed
    frames and stays open :data:`OPEN_FRAMES` frames.

    Raises:
        FitError: no such frame.
    """
    t, opened = np.asarray(t), np.asarray(opened, bool)
    for i in range(REST_FRAMES, len(t) - OPEN_FRAMES + 1):
        if t[i] >= after - 1e-9 and opened[i : i + OPEN_FRAMES].all() and not opened[i - REST_FRAMES : i].any():
            return i
    raise FitError(f"no opening after {REST_FRAMES} closed frames from t = {after:g} s on: nothing to fit "
                   "(give the window with --from/--duration)")


def opening_window(target: Target, after: float = 0.0) -> tuple[float, float]:
    """(start, duration) in s of the window around the first opening of ``target`` (see the module doc)."""
    t = target.t
    opened = is_open(target.count, target.values[1])
    i = first_opening(t, opened, after)
    start = max(float(t[i]) - LEAD, after, 0.0)
    closed_after = np.flatnonzero(~opened[i:])
    end = float(t[i + closed_after[0] - 1]) if len(closed_after) else float(t[-1])
    return round(start, 4), round(min(end, start + MAX_DURATION) - start, 4)


def aligned_onset(problem: FitProblem, values: dict[str, float], target: Target, *, span: float = 1.0) -> float:
    """The onset (s) at which the model at ``values`` starts opening when the video does.

    One simulation of ``span`` s from onset 0 gives the model's delay from its onset to its first frame
    wider than :data:`MIN_WIDTH`; the onset is the target's first such frame less that delay.

    Raises:
        FitError: the model does not open within ``span`` s, or the target never opens.
    """
    fps = problem.scene.fps
    n = int(round(span * fps)) + 1
    # measured as the target was (its work width, insets and gate)
    probe = replace(target, t=np.arange(n) / fps, values=np.full((3, n), 1e-3), count=np.ones(n, int),
                                source="probe")
    names = tuple(dict.fromkeys(problem.names + ("onset",)))
    p = make_problem(problem.scene, probe, names)
    t, c = simulated_curves(p, unknowns(p, {**problem.scene.parameters(names).values(), **values, "onset": 0.0}))
    t, width = np.asarray(t), np.asarray(c[1])
    if not (width > MIN_WIDTH).any():
        raise FitError(f"the model does not open within {span:g} s at {values}: choose other start values")
    delay = float(t[np.argmax(width > MIN_WIDTH)])
    opened = is_open(target.count, target.values[1])
    if not opened.any():
        raise FitError(f"{target.source or 'the video'}: no frame wider than {MIN_WIDTH} W to align the onset to")
    return float(target.t[np.argmax(opened)]) - delay


def evaporation_start(target: Target, initial_moisture: float, default: float) -> float:
    """The evaporation rate (1/s) a fit of ``target`` starts from: ``default``, or less where that
    would have used up the moisture before the video's first opening: at most :data:`MOISTURE_LEFT`
    of ``initial_moisture`` gone by the clip time of its first open frame (M(t) = M₀ − φt runs on the
    clip's clock, from its first frame).

    Why: most openings of real clips come late (tal80dlc and GRID: the first opening starts after
    0.5 s in 69 of 93 clips, after 1 s in 55); at the default 100 /s a mouth whose first opening is
    after 1 s has no moisture left, its saliva then breaks at once or never whatever the glue, the
    start search's grid compares pairs that all look alike and the fit ends with both saliva
    parameters without effect (tal80dlc 048_aud, first opening at 2.11 s: glue 0.036 and
    evaporation 100 /s "no effect at all", loss 4.612; from this rule's 24 /s: loss 2.929, the
    saliva acting, the product glue · φ^−0.29 fixed within 18 %). Measured on eleven late tal80dlc
    first openings and five late GRID ones (``jaxlips fit CLIP --box auto --no-nonsticky
    --no-systematic``, this start against 100 /s, side by side): the search's best point lower on all
    sixteen; the fit's loss lower on nine tal80dlc clips (0.33–0.95x; 051_aud 1.06x, 076_aud 1.01x)
    and the five whose saliva had ended without effect now acting; higher on the four GRID clips fitted
    (sbia1a 1.47x, lbax4n 1.88x, lbbc2a 1.38x, lwbsza 1.05x: 25 fps, 45 px mouths, where the dry
    mouth's fit, saliva without effect at φ up to 810 /s, had the lower loss). So
    :func:`fitting.fit_clip` also runs LM from the default evaporation rate after the search's starts
    (``fit(also=…)``). With it (the same command): sbia1a 2.117 (below both: 3.303 without it, 2.239
    from the default alone), lbax4n 0.601 (0.946; 0.502), lbbc2a 0.551, lwbsza 0.317, and the eleven
    tal80dlc fits as without it but 048_aud (2.903 against 2.929)."""
    opened = is_open(target.count, target.values[1])
    if not opened.any():
        return float(default)
    t_open = float(target.t[np.argmax(opened)])
    if not (t_open > 0 and initial_moisture > 0):
        return float(default)
    return float(min(default, MOISTURE_LEFT * initial_moisture / t_open))


def onset_realignment(problem: FitProblem, target: Target, origin: float):
    """values → values with the onset :func:`aligned_onset` gives for them: what the start search of a
    video's fit applies to each grid point (``fitting.fit(realign=…)``), so that it compares the saliva
    pairs each at its own onset. An onset before ``origin``, where ``problem``'s simulation starts at
    rest (its muscles would already pull there), is refused with a :class:`FitError` (the search then
    runs the point as it is)."""

    def realign(values: dict[str, float]) -> dict[str, float]:
        onset = aligned_onset(problem, values, target)
        if onset < origin:
            raise FitError(f"re-aligned onset {onset:.3f} s is before the simulation's start {origin:.3f} s")
        return {**values, "onset": onset}

    return realign


def simulation_origin(target: Target, onset: float, margin: float = ORIGIN_MARGIN) -> float:
    """The clip time (s) where a fit of ``target`` with start ``onset`` starts its simulation at rest:
    ``min(onset − margin, target.start)``, rounded down to whole ms (see the module doc; ``margin`` 0
    when the onset is not fitted)."""
    return float(np.floor(1e3 * min(onset - margin, target.start) + 1e-6) / 1e3)
