"""The whole analysis of one video: frames in, :class:`~analysis.curves.Curves` out, streamed.

Per frame: crop the box, check the mouth is still in it, preprocess at the work scale (grey,
teeth, median blur), threshold, top-level contours, metrics, tracking.

Memory is bounded: besides the per-frame numbers that make up the result, only the calibration
window of the automatic threshold and of the mouth check (at most ``CALIBRATION_FRAMES`` small
work-scale grey images, plus the frames before an auto box's first rest frame) and, for
``box="auto"`` on a one-shot iterator, its first ``SCAN_FRAMES`` frames are held. Method ``lips``
measures ``LIP_BATCH`` frames at a time (one stack of work-scale boxes: the same masks, several
times faster per frame on small mouths than one at a time), so that many more are held.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from .autobox import SAMPLES, SCAN_FRAMES, SCAN_S, AutoBox, auto_box, find_mouth_box, sample_frames
from .curves import Curves
from .errors import AnalysisError
from .inner_lip import LipModel, calibrate_lips, lip_mask, pseudo_hue
from .metrics import frame_summary, measure_openings
from .presence import Reference, box_colour, is_visible, reference_colour
from .roi import Box, parse_box
from .segment import (
    CANONICAL_WIDTH,
    MIN_AREA,
    Segmentation,
    dark_mask,
    find_openings,
    make_segmentation,
    median_blur,
    preprocess,
    shrink,
)
from .threshold import CALIBRATION_FRAMES, CALIBRATION_S, ThresholdChoice, auto_threshold, grey_levels
from .tracking import Event, TrackState, track_step
from .video import Frame, is_path, iter_frames

__all__ = ["FrameResult", "METHODS", "extract", "resolve_box"]

METHODS = ("lips", "threshold")
DEFAULT_METHOD = "lips"
"""Segmentations: ``"lips"`` (default, :mod:`analysis.inner_lip`), ``"threshold"`` (the paper's)."""

COLOUR_MIN = 4.0
"""A box whose mean |R - G| (grey levels) exceeds this is colour video (hue used by ``lips``)."""

REST_MIN = 3
"""The lip calibration uses at least this many rest frames (or the whole window if shorter)."""

LIP_BATCH = 32
"""Method ``lips`` measures this many frames at a time (GRID, 45 px mouths: 53 against 147 us per
frame one at a time)."""

_NO_IMAGE = np.zeros((0, 0, 3), dtype=np.uint8)


@dataclass(frozen=True)
class FrameResult:
    """What ``on_frame`` receives for each analysed frame: its index and time (s), the box crop
    at the work scale ``crop`` (work_h, work_w, 3) BGR uint8, the settings, the threshold, the
    contours (work px, with pixel areas), the openings' metrics (k, 7) and their ids (k,)."""

    index: int
    t: float
    crop: np.ndarray
    seg: Segmentation
    threshold: int
    contours: list
    openings: np.ndarray
    ids: np.ndarray


def _as_box(box: Box | Sequence[int] | str) -> Box | str:
    if isinstance(box, Box):
        return box
    if isinstance(box, str):
        return parse_box(box)
    try:
        x, y, w, h = (int(v) for v in box)
    except (TypeError, ValueError):
        raise AnalysisError(f"box must be 'auto', 'x,y,w,h' or four integers, not {box!r}") from None
    return Box(x, y, w, h)


def resolve_box(
    source, box, *, fps: float | None, channel_order: str
) -> tuple[Box, AutoBox | None, Iterator[Frame]]:
    """The box to use (auto or given) and a fresh iterator over all frames of ``source``."""
    b = _as_box(box)
    if isinstance(b, Box):
        return b, None, iter_frames(source, fps=fps, channel_order=channel_order)
    rewindable = is_path(source) or isinstance(source, (Sequence, np.ndarray))
    if rewindable:
        found = auto_box(source, fps=fps, channel_order=channel_order)
        return found.box, found, iter_frames(source, fps=fps, channel_order=channel_order)
    frames = iter_frames(source, fps=fps, channel_order=channel_order)
    head = []
    for f in frames:
        head.append(f)
        if len(head) >= SCAN_FRAMES or f.t >= SCAN_S:
            break
    found = find_mouth_box(sample_frames(head, SAMPLES, SCAN_S, SCAN_FRAMES))
    if found is None:
        raise AnalysisError(
            f"--box auto found no mouth in the first {len(head)} frames; give the box by hand"
        )
    return found.box, found, itertools.chain(head, frames)


def extract(
    source: str | os.PathLike | Iterable[object],
    *,
    box: Box | Sequence[int] | str = "auto",
    method: str | None = None,
    threshold: int | str = "auto",
    teeth: bool = False,
    hull: bool = False,
    work_width: int | None = CANONICAL_WIDTH,
    min_area: float = MIN_AREA,
    fps: float | None = None,
    channel_order: str = "bgr",
    check_mouth: bool = True,
    progress=None,
    on_frame: Callable[[FrameResult], None] | None = None,
) -> Curves:
    """Run the paper's pipeline on a video file or an iterable of frames; returns :class:`Curves`.

    ``box``: ``"auto"``, ``"x,y,w,h"``, a :class:`Box` or 4 ints (input px; left/right edges on
    the mouth corners). ``method``: ``"lips"`` (default; the opening between the inner lip edges,
    :mod:`analysis.inner_lip`) or ``"threshold"`` (the paper's dark threshold; the default when a
    fixed ``threshold`` is given). ``threshold``
    (method ``"threshold"`` only): ``"auto"`` (rule in :mod:`analysis.threshold`) or a grey
    level 1-255 (dark = grey < threshold). ``teeth``, ``hull``: see :mod:`analysis.segment`
    (``hull`` applies to both methods, ``teeth`` to the threshold only).
    ``work_width``: mouths wider than this are processed at this width (``None``: full
    resolution). ``min_area``: smallest opening as a fraction of the squared mouth width.
    ``fps``/``channel_order``: for iterables of bare arrays (see :func:`analysis.video.iter_frames`).
    ``check_mouth``: frames whose box no longer looks like the mouth (rule in
    :mod:`analysis.presence`) get no openings and ``visible = False``.
    ``progress``: an object with ``update(n_done)`` and ``close()``. ``on_frame``: called with a
    :class:`FrameResult` for every frame (for overlays).
    """
    fixed: int | None
    if threshold is None:
        threshold = "auto"
    if isinstance(threshold, str):
        if threshold.strip().lower() == "auto":
            fixed = None
        else:
            try:
                fixed = int(threshold)
            except ValueError:
                raise AnalysisError(f"threshold must be 'auto' or a grey level 1-255, not {threshold!r}") from None
    else:
        fixed = int(threshold)
    if fixed is not None and not (1 <= fixed <= 255):
        raise AnalysisError(f"threshold must be a grey level from 1 to 255, not {fixed}")
    if method is None:
        # default: the inner lip edges; a fixed grey-level threshold asks for the paper's method
        method = "threshold" if fixed is not None else DEFAULT_METHOD
    if not isinstance(method, str) or method.strip().lower() not in METHODS:
        raise AnalysisError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
    method = method.strip().lower()
    if fixed is not None and method != "threshold":
        raise AnalysisError(f"a fixed threshold ({fixed}) needs method='threshold'; method 'lips' "
                            "calibrates itself")

    the_box, found, frames = resolve_box(source, box, fps=fps, channel_order=channel_order)
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise AnalysisError("the video has no frames")
    height, width = first.image.shape[:2]
    the_box.check_inside(width, height)
    seg = make_segmentation(the_box, teeth=teeth, hull=hull, work_width=work_width, min_area=min_area)
    frames = itertools.chain([first], frames)
    # colour video (lips by pseudo-hue, method "lips"): the box's channels differ
    colour = False
    if method == "lips" and first.image.ndim == 3 and first.image.shape[2] >= 3:
        c0 = the_box.crop(first.image).astype(np.int16)
        colour = bool(np.abs(c0[..., 2] - c0[..., 1]).mean() > COLOUR_MIN)

    rec_frame: list[int] = []
    rec_t: list[float] = []
    rec_sum: list[tuple] = []
    rec_vis: list[bool] = []
    all_ops: list[np.ndarray] = []
    all_ids: list[np.ndarray] = []
    events: list[Event] = []
    state = TrackState()
    no_openings = np.zeros((0, 7))

    lips: LipModel | None = None

    def analyse(f: Frame, prep: tuple, thr: int, visible: bool, crop: np.ndarray | None,
                mask: np.ndarray | None = None) -> None:
        nonlocal state
        if visible:
            if mask is None:
                mask = dark_mask(prep[0], thr, prep[1])
            contours = find_openings(mask, seg)
            ops = measure_openings(contours, seg.norm_width)
        else:
            contours, ops = [], no_openings
        state, ids, ev = track_step(state, f.index, f.t, ops)
        if ev:
            events.extend(ev)
        rec_frame.append(f.index)
        rec_t.append(f.t)
        rec_vis.append(visible)
        rec_sum.append(frame_summary(ops))
        all_ops.append(ops)
        all_ids.append(ids)
        if progress is not None:
            progress.update(len(rec_frame))
        if on_frame is not None:
            on_frame(FrameResult(f.index, f.t, crop, seg, thr, contours, ops, ids))

    pending: list[tuple[Frame, tuple, bool, np.ndarray | None]] = []

    def flush() -> None:
        """Analyse the pending frames (method lips: their masks as one stack)."""
        masks: dict[int, np.ndarray] = {}
        if lips is not None:
            vis = [i for i, p in enumerate(pending) if p[2]]
            if vis:
                grey = np.stack([pending[i][1][0] for i in vis])
                hue = np.stack([pending[i][1][2] for i in vis]) if colour else None
                masks = dict(zip(vis, lip_mask(grey, lips, hue)))
        for i, (f, prep, visible, crop) in enumerate(pending):
            analyse(f, prep, thr, visible, crop, masks.get(i))
        pending.clear()

    def queue(f: Frame, prep: tuple, visible: bool, crop: np.ndarray | None) -> None:
        pending.append((f, prep, visible, crop))
        if lips is None or len(pending) >= LIP_BATCH:
            flush()

    def work_crop(c: np.ndarray) -> np.ndarray:
        return shrink(c, seg) if seg.factor > 1 else c.copy()

    def prepared(f: Frame) -> tuple[tuple, tuple[float, float, float], np.ndarray | None]:
        if f.image.shape[:2] != (height, width):
            raise AnalysisError(
                f"frame {f.index} is {f.image.shape[1]}x{f.image.shape[0]}, the first was {width}x{height}"
            )
        c = the_box.crop(f.image)
        prep = preprocess(c, seg)
        if colour:
            prep = (*prep, median_blur(pseudo_hue(shrink(c, seg)), seg.kernel))
        return prep, box_colour(c), (work_crop(c) if on_frame is not None else None)

    # Calibration window (bounded): work-scale grey images, mean box colours, and work-scale
    # crops if on_frame wants them. With an auto box it starts at the box's first rest frame (a
    # video may open on frames without the face); the frames before it are held too (they lie
    # within the auto box's scan, at most SCAN_MAX_S).
    start = min(found.frames) if found is not None else first.index
    buffered: list[tuple[Frame, tuple, tuple[float, float, float], np.ndarray | None]] = []
    t_end = None
    n_win = 0
    for f in frames:
        buffered.append((Frame(f.index, f.t, _NO_IMAGE), *prepared(f)))
        if f.index >= start:
            n_win += 1
            t_end = f.t + CALIBRATION_S if t_end is None else t_end
            if n_win >= CALIBRATION_FRAMES or f.t >= t_end:
                break
    window = [b for b in buffered if b[0].index >= start] or buffered
    if found is not None and found.colour is not None:
        ref = Reference(*found.colour, colour=reference_colour(np.array([found.colour])).colour)
    else:
        ref = reference_colour(np.array([b[2] for b in window]))
    gate = (lambda ycc: is_visible(ref, ycc)) if check_mouth else (lambda ycc: True)
    seen = [b for b in window if gate(b[2])] or window
    if fixed is None or method == "lips":
        levels = np.array([grey_levels(b[1][0], seg.min_area_px) for b in seen], dtype=float)
    if fixed is None:
        choice = auto_threshold(levels[:, 0], levels[:, 1])
    else:
        choice = ThresholdChoice(value=fixed, rule="fixed")
    thr = choice.value
    if method == "lips":
        # rest frames: the most closed tenth of the calibration window (highest dark levels)
        n_rest = int(min(len(seen), max(REST_MIN, len(seen) // 10)))
        order = np.argsort(-levels[:, 0], kind="stable")[:n_rest]
        lips = calibrate_lips([seen[i][1][0] for i in order], seg.norm_width,
                              [seen[i][1][2] for i in order] if colour else None)
    for f, prep, ycc, crop in buffered:
        queue(f, prep, gate(ycc), crop)
    buffered.clear()
    for f in frames:
        prep, ycc, crop = prepared(f)
        queue(Frame(f.index, f.t, _NO_IMAGE), prep, gate(ycc), crop)  # not the decoded frame
    flush()
    if progress is not None:
        progress.close()

    s = np.array(rec_sum, dtype=float).reshape(-1, 5)
    t = np.array(rec_t, dtype=float)
    info = {
        "source": os.fspath(source) if is_path(source) else type(source).__name__,
        "frames": len(rec_frame),
        "frame_size": [width, height],
        "box": list(the_box.as_tuple()),
        "box_source": "auto" if found is not None else "given",
        "method": method,
        "threshold": thr if method == "threshold" else None,
        "threshold_rule": choice.rule if method == "threshold" else None,
        "threshold_levels": {
            "rest": choice.rest_level,
            "cavity": choice.cavity_level,
            "lip": choice.lip_level,
            "calibration_frames": choice.frames,
        },
        "work_width": seg.work_width,
        "shrink_factor": seg.factor,
        "kernel": seg.kernel,
        "min_area_px": seg.min_area_px,
        "teeth": seg.teeth,
        "hull": seg.hull,
        "lip_model": lips.as_dict() if lips is not None else None,
        "fps": float(1.0 / np.median(np.diff(t))) if t.size > 1 else float("nan"),
        "mouth_check": bool(check_mouth),
        "reference_colour_ycrcb": ref.as_list(),
        "frames_without_mouth": int(len(rec_vis) - sum(rec_vis)),
    }
    if found is not None:
        info["auto_box"] = {
            "method": found.method,
            "rest_frames": list(found.frames),
            "examined": found.examined,
            "face": list(found.face) if found.face else None,
        }
    return Curves(
        frame=np.array(rec_frame, dtype=np.int64),
        t=t,
        count=s[:, 0].astype(np.int64),
        area=s[:, 1],
        width=s[:, 2],
        height=s[:, 3],
        total_area=s[:, 4],
        visible=np.array(rec_vis, dtype=bool),
        openings=tuple(all_ops),
        ids=tuple(all_ids),
        events=tuple(events),
        box=the_box,
        mouth_width_px=float(the_box.w),
        info=info,
    )
