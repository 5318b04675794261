"""What both routes of ``--box auto`` share: the data types (:class:`MouthLine`, :class:`AutoBox`)
and the choice of the rest frames whose corners give the box.

Rest frames. The mouth is taken at rest in the examined frames whose box is least dark (highest
dark level, see :mod:`analysis.threshold`) -- the more closed half, at most 9, and within 30 % of
the observed range of dark levels from the least dark frame -- and the corners and row are the
medians over those frames (:func:`rest_frames`, :func:`choose_box`). The face route
(:mod:`.face`) measures the dark level in the median box of all the frames' lines
(:func:`choose_box` without ``level``); the close-up route (:mod:`.closeup`) passes its own.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..presence import box_colour
from ..roi import Box, box_from_corners
from ..threshold import dark_level
from ..video import Frame

__all__ = ["MouthLine", "AutoBox", "prepare_frames", "rest_frames", "choose_box", "rest_colour"]


@dataclass(frozen=True)
class MouthLine:
    """Mouth corners ``x_left, x_right`` (pixel edges), line row ``y`` (px) and its contrast
    (black-hat grey levels at the centre) in one frame."""

    x_left: float
    x_right: float
    y: float
    contrast: float

    @property
    def width(self) -> float:
        return self.x_right - self.x_left


@dataclass(frozen=True)
class AutoBox:
    """The box chosen by ``--box auto``: ``method`` ("face" or "lips"), the indices of the rest
    frames whose corners were used, how many frames were examined, and the median face box."""

    box: Box
    method: str
    frames: tuple[int, ...]
    examined: int
    face: tuple[int, int, int, int] | None = None
    colour: tuple[float, float, float] | None = None
    """median mean (Y, Cr, Cb) of the box over the rest frames (see :mod:`analysis.presence`)"""

    def describe(self) -> str:
        used = ",".join(str(i) for i in self.frames)
        how = "frontal face, then mouth line" if self.method == "face" else "mouth line of a close-up"
        return f"auto box {self.box} ({how}; rest frames {used} of {self.examined} examined)"


def prepare_frames(frames: Iterable[Frame]) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """``(index, image, grey)`` of each frame: what the routes take."""
    return [(f.index, f.image, cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)) for f in frames]


def rest_colour(box: Box, frames, used: tuple[int, ...]) -> tuple[float, float, float]:
    """Median mean (Y, Cr, Cb) of ``box`` over the prepared ``frames`` whose index is in ``used``."""
    images = {i: img for i, img, _ in frames}
    c = np.median(np.array([box_colour(box.crop(images[i])) for i in used]), axis=0)
    return (float(c[0]), float(c[1]), float(c[2]))


def rest_frames(level: np.ndarray) -> list[int]:
    """Indices of the rest frames from per-frame dark levels (higher = more closed): the more
    closed half, at most 9, and no more than 30 % of the observed range below the most closed."""
    order = np.argsort(-level, kind="stable")
    n_rest = int(min(9, max(1, (len(level) + 1) // 2)))
    near = level >= level.max() - 0.3 * (level.max() - level.min())
    return sorted(i for i in order[:n_rest].tolist() if near[i]) or [int(order[0])]


def choose_box(
    found: Sequence[tuple[int, np.ndarray, MouthLine]], shape: tuple[int, int],
    level: np.ndarray | None = None,
) -> tuple[Box, tuple[int, ...]]:
    """Median box over the rest frames: least dark inside the provisional (median) box, or by the
    given per-frame dark ``level``."""
    H, W = shape
    lines = np.array([[ln.x_left, ln.x_right, ln.y] for _, _, ln in found])
    if level is None:
        l, r, y = np.median(lines, axis=0)
        box = box_from_corners(l, r, y, W, H)
        k = max(1.0, 5e-4 * box.w * box.w)
        level = np.array([dark_level(box.crop(g), k) for _, g, _ in found])
    rest = rest_frames(np.asarray(level))
    l, r, y = np.median(lines[rest], axis=0)
    return box_from_corners(l, r, y, W, H), tuple(int(found[i][0]) for i in rest)
