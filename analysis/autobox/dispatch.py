"""The dispatcher of ``--box auto`` (:func:`auto_box`, :func:`find_mouth_box`): which frames are
examined and which route is tried when.

Up to ``SAMPLES`` frames spread over the first ``SCAN_S`` seconds are examined
(:func:`sample_frames`); the face route (:mod:`.face`) is tried first, then the close-up route
(:mod:`.closeup`). For a file in which no face is found in the first seconds, the rest of the
file (up to ``SCAN_MAX_S``) is scanned for a face before the close-up search is tried on the
first frames.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import AnalysisError
from ..video import Frame, is_path, iter_frames
from .closeup import closeup_route
from .common import AutoBox, prepare_frames
from .face import face_route

__all__ = ["SCAN_S", "SCAN_FRAMES", "SCAN_MAX_S", "SAMPLES", "find_mouth_box", "sample_frames", "auto_box"]

SCAN_S = 3.0
SCAN_FRAMES = 180
SCAN_MAX_S = 30.0
SAMPLES = 12


def find_mouth_box(frames: Iterable[Frame]) -> AutoBox | None:
    """The auto box from a (bounded) set of frames, or None if no mouth is found in them:
    the face route if at least 2 frames and a third of them show a face with a mouth line,
    else the close-up route."""
    prepared = prepare_frames(frames)
    return face_route(prepared) or closeup_route(prepared)


def sample_frames(frames: Iterable[Frame], keep: int, until_t: float, until_n: int) -> list[Frame]:
    """Up to ``keep`` frames spread evenly over the first ``until_t`` s / ``until_n`` frames.

    Bounded memory: keeps every ``stride``-th frame and doubles the stride when the list fills.
    """
    kept: list[Frame] = []
    stride = 1
    for f in frames:
        if f.t > until_t or f.index >= until_n:
            break
        if f.index % stride == 0:
            kept.append(f)
            if len(kept) >= 2 * keep:
                kept = kept[::2]
                stride *= 2
    if len(kept) <= keep:
        return kept
    pick = np.unique(np.linspace(0, len(kept) - 1, keep).round().astype(int))
    return [kept[i] for i in pick]


def auto_box(
    source: str | os.PathLike | Iterable[object] | Sequence[Frame],
    *,
    fps: float | None = None,
    channel_order: str = "bgr",
) -> AutoBox:
    """Find the mouth box of a video file or of a re-iterable frame source; AnalysisError if none.

    For a one-shot iterator pass its first frames as a list instead (see ``pipeline.extract``).
    """
    frames = sample_frames(iter_frames(source, fps=fps, channel_order=channel_order), SAMPLES, SCAN_S, SCAN_FRAMES)
    head = prepare_frames(frames)
    found = face_route(head)
    if found is None and is_path(source):
        rest = (f for f in iter_frames(source) if f.t > SCAN_S or f.index >= SCAN_FRAMES)
        found = face_route(prepare_frames(sample_frames(rest, 2 * SAMPLES, SCAN_MAX_S, 10**9)))
    if found is None:
        found = closeup_route(head)
    if found is None:
        last = frames[-1].index if frames else 0
        raise AnalysisError(
            f"--box auto found no mouth (no frontal face with a mouth line, and no mouth line of a "
            f"lip close-up in frames 0-{last}); give the box by hand: --box x,y,w,h"
        )
    return found
