"""The automatic binary threshold, one grey level per video.

Rule (stated once here, reported by the CLI). The first frames of the video (``CALIBRATION_S``
seconds, at most ``CALIBRATION_FRAMES`` frames; with ``--box auto`` counted from the first rest
frame the box was found on) are preprocessed and kept, at the work scale, in a
bounded buffer. For each of them two numbers are taken from the blurred grey box:

* its *dark level* ``m_i``: the grey value of its ``k``-th darkest pixel, ``k`` = the minimum
  opening area in pixels, i.e. the highest threshold at which that frame would show no opening of
  the minimum size;
* its median grey (lips and skin, which fill most of the box).

Frames whose median grey is more than 35 % away from the median of the medians are left out
(black frames, a title card: no mouth in the box). With ``L`` = the median of the medians of the
remaining frames (the lip/skin level), ``R`` = the 90th percentile of the
``m_i`` (how dark the mouth line is when the lips are closed) and ``C`` = the smallest ``m_i`` (the
darkest cavity seen), the threshold is

* ``T = (R + C) / 2`` when the window holds both closed and open frames (``R - C >= 0.15 L``);
* otherwise (the window shows no open mouth) ``T = min(C - 0.15 L, 0.35 L)``: a later frame
  has an opening only where it is clearly darker than anything seen in the window, and darker
  than 0.35 L (a cavity level: the open cavities of the test clips are 0-0.48 L).

``T`` is at least 1.

A pixel is *dark* (opening) when its blurred grey value is ``< T``.

Why: a fixed fraction of the lip level does not separate closed from open mouths across videos:
on the GRID clips (40 px mouths) the closed mouth line is ~0.6 L and the open cavity 0.35-0.45 L,
while on the 60 fps TaL close-up the closed line is 0.3-0.45 L and the cavity 0-0.15 L. The
midpoint between the closed and the open levels of the same video separates both (T = 63-70 on
GRID speaker s1 with the auto box, 17 on TaL). It cannot separate what overlaps: on TaL a few
nearly closed frames are as dark as a barely open one (frame 256 vs 16), so the curves there start
a frame or two late.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "CALIBRATION_S",
    "CALIBRATION_FRAMES",
    "ThresholdChoice",
    "dark_level",
    "grey_levels",
    "auto_threshold",
]

CALIBRATION_S = 3.0
CALIBRATION_FRAMES = 180
SPREAD = 0.15
OUTLIER = 0.35
CAVITY = 0.35


@dataclass(frozen=True)
class ThresholdChoice:
    """The threshold (grey level, dark < value) and the levels it came from (grey 0-255)."""

    value: int
    rule: str
    rest_level: float = float("nan")
    cavity_level: float = float("nan")
    lip_level: float = float("nan")
    frames: int = 0


def dark_level(grey: np.ndarray, k: float) -> int:
    """Grey value of the ``ceil(k)``-th darkest pixel of ``grey`` (uint8 array)."""
    return grey_levels(grey, k)[0]


def grey_levels(grey: np.ndarray, k: float) -> tuple[int, int]:
    """(dark level, median) of a uint8 image from one histogram: the grey values of its
    ``ceil(k)``-th darkest pixel and of its middle pixel (the lower median)."""
    cum = np.cumsum(np.bincount(grey.ravel(), minlength=256))
    dark, med = np.searchsorted(cum, [max(1, int(np.ceil(k))), (int(cum[-1]) + 1) // 2])
    return int(dark), int(med)


def auto_threshold(dark_levels: np.ndarray, medians: np.ndarray) -> ThresholdChoice:
    """The per-video threshold from calibration frames' dark levels and median greys (module rule)."""
    m = np.asarray(dark_levels, dtype=float)
    med = np.asarray(medians, dtype=float)
    if m.size == 0:
        raise ValueError("auto_threshold needs at least one calibration frame")
    keep = np.abs(med - np.median(med)) <= OUTLIER * np.median(med)
    if keep.any():
        m, med = m[keep], med[keep]
    lip = float(np.median(med))
    rest = float(np.percentile(m, 90))
    cavity = float(m.min())
    if rest - cavity >= SPREAD * lip:
        t = 0.5 * (rest + cavity)
        rule = "midpoint of the closed (p90) and darkest dark levels"
    else:
        t = min(cavity - SPREAD * lip, CAVITY * lip)
        rule = "no open frame in the calibration window: below all its dark levels"
    return ThresholdChoice(
        value=int(max(1, round(t))),
        rule=rule,
        rest_level=rest,
        cavity_level=cavity,
        lip_level=lip,
        frames=int(m.size),
    )
