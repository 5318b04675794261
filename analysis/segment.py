"""Per-frame segmentation of the mouth openings inside the box (the paper's steps 1-6).

``preprocess`` turns the cropped BGR box into a blurred greyscale image at the *work scale*;
``dark_mask`` thresholds it (dark = opening); ``find_openings`` returns the top-level contours.

Work scale. Mouths wider than ``CANONICAL_WIDTH`` px are first shrunk (``cv2.INTER_AREA``, a
box average) so that the box is ``CANONICAL_WIDTH`` px wide; narrower mouths are processed at their
own resolution (never enlarged). Every metric is normalised by the mouth width, so the shrink
changes the metrics only through resolution; the median kernel is scaled with the width that is
actually processed. The choice of 200 px is a measurement, not a guess (``benchmarks/
bench_analysis.py``, "work-width sweep", 1080p video of the TaL close-up enlarged to an 800 px
mouth, 298 frames, kernel 11 at full size; errors relative to the full-resolution run for frames
where the largest opening is at least 2 % of the mouth width high):

================  ======================  ====================  =============
work width (px)   median |error|, area    95th pct, area        analysis fps
================  ======================  ====================  =============
100               see the benchmark note  (run it to refresh)
200               0.2-0.4 %               ~1 %                  ~2,500
400               ~0.2 %                  <1 %                  ~700
================  ======================  ====================  =============

(the exact figures are printed by the benchmark; 200 px is the smallest width meeting the 1 %
target at the 95th percentile on that clip, and runs about 6x faster than 400 px.)

Grey. Rec 601 luma ``Y = 0.299 R + 0.587 G + 0.114 B`` (``cv2.COLOR_BGR2GRAY``).

Median kernel. ``11 * width / 800`` rounded to the nearest odd integer, at least 3, where
``width`` is the processed mouth width in pixels (11 px for 800 px, 3 px at 200 px and below).

Teeth suppression (optional). In HSV, pixels with saturation ``<= TEETH_SAT_MAX`` and value
``>= TEETH_VAL_MIN`` are taken as teeth and set to 0 in the grey image before the blur, so that
teeth count as opening rather than lip. On greyscale video every pixel has saturation 0, so the
rule reduces to "brighter than ``TEETH_VAL_MIN``"; use it there only if the lips are darker.

Contours. ``cv2.findContours`` with ``RETR_EXTERNAL`` keeps top-level contours only (a bright
tongue inside a dark opening is not a hole); contours whose pixel area is below
``min_area * width**2`` are dropped as specks. ``hull=True`` replaces each contour by its convex
hull (teeth and tongue reflections that cut into the contour).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ._errors import AnalysisError
from .roi import Box

__all__ = [
    "CANONICAL_WIDTH",
    "MIN_AREA",
    "TEETH_SAT_MAX",
    "TEETH_VAL_MIN",
    "Segmentation",
    "median_kernel",
    "make_segmentation",
    "preprocess",
    "dark_mask",
    "find_openings",
]

CANONICAL_WIDTH = 200
"""Mouth width (px) at which wider mouths are processed; see the module docstring."""

MIN_AREA = 5e-4
"""Smallest opening kept, as a fraction of the squared mouth width (0.05 % of w**2)."""

MIN_AREA_PX = 4.0
"""...and never fewer than this many work pixels (a 2x2 speck)."""

TEETH_SAT_MAX = 60
"""Teeth: HSV saturation at most this (0-255)."""

TEETH_VAL_MIN = 170
"""Teeth: HSV value at least this (0-255)."""


def median_kernel(width_px: float) -> int:
    """Odd median-blur kernel for a mouth ``width_px`` wide: 11 at 800 px, scaled, at least 3."""
    k = 2 * int(round((11.0 * float(width_px) / 800.0 - 1.0) / 2.0)) + 1
    return max(3, k)


@dataclass(frozen=True)
class Segmentation:
    """Fixed per-video settings of the per-frame segmentation.

    ``box``: the region in input pixels; ``work_size``: (width, height) of the processed image;
    ``scale``: work px per input px (<= 1); ``kernel``: median kernel (odd, px);
    ``min_area_px``: smallest kept opening in work px; ``teeth``/``hull``: options above.
    """

    box: Box
    work_size: tuple[int, int]
    scale: float
    kernel: int
    min_area_px: float
    teeth: bool = False
    hull: bool = False
    teeth_sat_max: int = TEETH_SAT_MAX
    teeth_val_min: int = TEETH_VAL_MIN

    @property
    def work_width(self) -> int:
        """The mouth width in work pixels: every metric is divided by it (area by its square)."""
        return self.work_size[0]


def make_segmentation(
    box: Box,
    *,
    teeth: bool = False,
    hull: bool = False,
    work_width: int | None = CANONICAL_WIDTH,
    min_area: float = MIN_AREA,
    teeth_sat_max: int = TEETH_SAT_MAX,
    teeth_val_min: int = TEETH_VAL_MIN,
) -> Segmentation:
    """Settings for ``box``: shrink to ``work_width`` px if wider (``None``: full resolution)."""
    if work_width is not None and work_width < 16:
        raise AnalysisError(f"work width must be at least 16 px, not {work_width}")
    if not (0.0 <= min_area < 0.5):
        raise AnalysisError(f"min_area must be a fraction of the squared mouth width, not {min_area}")
    if work_width is None or box.w <= work_width:
        size = (box.w, box.h)
        scale = 1.0
    else:
        scale = work_width / box.w
        size = (int(work_width), max(2, int(round(box.h * scale))))
    return Segmentation(
        box=box,
        work_size=size,
        scale=scale,
        kernel=median_kernel(size[0]),
        min_area_px=max(MIN_AREA_PX, float(min_area) * size[0] ** 2),
        teeth=bool(teeth),
        hull=bool(hull),
        teeth_sat_max=int(teeth_sat_max),
        teeth_val_min=int(teeth_val_min),
    )


def preprocess(crop: np.ndarray, seg: Segmentation) -> np.ndarray:
    """Cropped box (h, w, 3) uint8 BGR -> blurred grey (work_h, work_w) uint8, teeth suppressed."""
    if seg.teeth:
        if seg.scale != 1.0:
            crop = cv2.resize(crop, seg.work_size, interpolation=cv2.INTER_AREA)
        grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
        hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
        teeth = cv2.inRange(hsv, (0, 0, seg.teeth_val_min), (180, seg.teeth_sat_max, 255))
        grey[teeth > 0] = 0
    else:
        grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
        if seg.scale != 1.0:
            grey = cv2.resize(grey, seg.work_size, interpolation=cv2.INTER_AREA)
    return cv2.medianBlur(grey, seg.kernel)


def dark_mask(grey: np.ndarray, threshold: int) -> np.ndarray:
    """255 where ``grey < threshold`` (dark = opening), else 0; (h, w) uint8."""
    _, mask = cv2.threshold(grey, float(threshold) - 1.0, 255, cv2.THRESH_BINARY_INV)
    return mask


def pixel_area(poly: np.ndarray, chain: bool) -> float:
    """Pixels inside and on a closed lattice polygon (Pick's theorem): A + P/2 + 1.

    ``A`` is the polygon's area through the pixel centres and ``P`` its length in the chessboard
    metric (for an 8-connected chain, the number of points). This equals the pixel count of the
    region for a chain contour, and so does not shrink by half a pixel all round as the polygon
    area does: at a 200 px mouth that bias would be several percent of a thin opening's area.
    """
    area = cv2.contourArea(poly)
    if chain:
        perim = float(len(poly))
    else:
        pts = poly.reshape(-1, 2)
        perim = float(np.abs(pts - np.roll(pts, 1, axis=0)).max(axis=1).sum())
    return area + 0.5 * perim + 1.0


def find_openings(mask: np.ndarray, seg: Segmentation) -> list[tuple[np.ndarray, float]]:
    """Top-level contours of ``mask`` (work px) with their pixel areas, specks dropped.

    Returns ``[(contour (n, 1, 2) int32, area_px), ...]``; with ``seg.hull`` the contour is the
    convex hull and the area the hull's.
    """
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    out = []
    min_area = seg.min_area_px
    for c in contours:
        if len(c) < 2 * min_area**0.5 - 2:  # cannot enclose min_area: skip the area sum
            continue
        if seg.hull:
            c = cv2.convexHull(c)
            a = pixel_area(c, chain=False)
        else:
            a = pixel_area(c, chain=True)
        if a >= min_area:
            out.append((c, a))
    return out
