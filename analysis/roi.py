"""The region of interest: a box whose left and right edges sit on the mouth corners.

The box width is the natural mouth width (corner to corner at rest, in pixels) that normalises
every metric; the box also crops the video. Coordinates are pixels of the input frame, ``x`` to
the right and ``y`` down, the box covering columns ``x .. x+w-1`` and rows ``y .. y+h-1``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .errors import AnalysisError

__all__ = ["Box", "parse_box", "box_from_corners"]


@dataclass(frozen=True)
class Box:
    """``x, y, w, h`` in input pixels; ``w`` is the mouth width used to normalise the metrics."""

    x: int
    y: int
    w: int
    h: int

    def __str__(self) -> str:
        return f"{self.x},{self.y},{self.w},{self.h}"

    def as_tuple(self) -> tuple[int, int, int, int]:
        return (self.x, self.y, self.w, self.h)

    def check_inside(self, width: int, height: int) -> "Box":
        """Return self if the box lies inside a ``width`` x ``height`` frame, else raise."""
        if self.w < 4 or self.h < 2:
            raise AnalysisError(f"box {self} is too small (need a width of at least 4 px)")
        if self.x < 0 or self.y < 0 or self.x + self.w > width or self.y + self.h > height:
            raise AnalysisError(
                f"box {self} lies outside the {width}x{height} frame "
                f"(x+w must be <= {width} and y+h <= {height})"
            )
        return self

    def crop(self, image: np.ndarray) -> np.ndarray:
        """A view of ``image`` (H, W[, C]) inside the box."""
        return image[self.y : self.y + self.h, self.x : self.x + self.w]


_BOX_RE = re.compile(r"^\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(\d+)\s*,\s*(\d+)\s*$")


def parse_box(text: str) -> Box | str:
    """``"auto"`` -> ``"auto"``; ``"x,y,w,h"`` (integers) -> :class:`Box`; else AnalysisError."""
    if text.strip().lower() == "auto":
        return "auto"
    m = _BOX_RE.match(text)
    if not m:
        raise AnalysisError(f"--box must be 'auto' or four integers x,y,w,h, not {text!r}")
    return Box(*(int(v) for v in m.groups()))


def box_from_corners(
    x_left: float, x_right: float, y_mouth: float, frame_w: int, frame_h: int
) -> Box:
    """The analysis box for mouth corners at ``x_left``/``x_right`` (pixel edges) on row ``y_mouth``.

    Width = corner to corner. Vertically the box spans 0.35 w above the mouth line to 0.55 w below
    it (the jaw opens downwards; the nostrils of a frontal face sit about 0.5 w above the mouth),
    clipped to the frame.
    """
    x0 = int(round(x_left))
    w = max(4, int(round(x_right)) - x0)
    x0 = min(max(0, x0), max(0, frame_w - w))
    w = min(w, frame_w - x0)
    y0 = int(round(y_mouth - 0.35 * w))
    y1 = int(round(y_mouth + 0.55 * w))
    y0, y1 = max(0, y0), min(frame_h, y1)
    return Box(x0, y0, w, max(2, y1 - y0))
