"""Per-frame segmentation of the mouth openings inside the box (the paper's steps 1-6).

``preprocess`` turns the cropped BGR box into a blurred greyscale image at the *work scale*;
``dark_mask`` thresholds it (dark = opening); ``find_openings`` returns the top-level contours.

Work scale. A box at least twice ``CANONICAL_WIDTH`` (200 px) wide is shrunk by the integer
factor ``k = floor(w / 200)`` with ``cv2.INTER_AREA`` (an exact k x k box average; the last
``w % k`` columns, at the right mouth corner, are dropped), so the processed mouth is 200-400 px
wide; narrower mouths are processed at their own resolution (never enlarged). For even ``k >= 4``
only every second row is read (a k x k/2 average: half the memory traffic, which is what the
shrink costs). Metrics are divided by the mouth width in work pixels, ``w / k``, so the shrink
changes them only through resolution, and the median kernel is scaled with that width.

Why 200 px: ``benchmarks/bench_analysis.py`` compares each work width with the full-resolution
run (kernel 11 at 800 px) on 298 frames of an 800 px mouth, both the TaL lip close-up enlarged
4.1x and a synthetic anti-aliased mouth; median over the frames whose largest opening is at least
0.005 W^2 of the per-frame relative error of area / width / height, and the analysis rate on one
OpenCV thread (frames already decoded; rates vary by about +-40 % from run to run here):

==========  ======  ====================  ====================  ============
work width  kernel  TaL: area/width/hgt   synthetic             analysis fps
==========  ======  ====================  ====================  ============
100         3       3.0 / 4.9 / 4.0 %     0.7 / 0.5 / 1.8 %     ~2,500
133         3       1.5 / 2.6 / 2.6 %     0.4 / 0.2 / 1.5 %     ~2,200
160         3       0.9 / 1.5 / 1.5 %     0.4 / 0.5 / 1.2 %     ~1,300
**200**     3       1.1 / 0.6 / 1.5 %     0.2 / 0.2 / 0.9 %     ~2,200
266         3       0.4 / 0.6 / 0.9 %     0.2 / 0.3 / 1.0 %     ~1,600
400         5       1.4 / 0.3 / 0.8 %     0.1 / 0.2 / 0.8 %     ~1,400
800 (full)  11      0                     0                     38
==========  ======  ====================  ====================  ============

200 px is the narrowest width at which area and width stay within about 1 % of the full-resolution
run on both clips (and every curve's mean absolute difference is below 0.8 % of its maximum);
height is resolution-limited (one work pixel is 0.5 % of W, on openings 0.03-0.15 W high), and the
95th percentiles are several per cent, set by frames whose thresholded region changes topology (a
bridge one pixel thick holds or breaks). Wider work widths are not clearly better on the TaL clip
(kernel 5 at 400 px blurs less than the full-resolution 11 scaled, 5.5) and cost more.

Grey. Rec 601 luma ``Y = 0.299 R + 0.587 G + 0.114 B`` (``cv2.COLOR_BGR2GRAY``).

Median kernel. ``11 * width / 800`` rounded to the nearest odd integer (halves up), at least 3, where
``width`` is the processed mouth width in pixels (11 px for 800 px, 3 px at 200 px and below).

Teeth suppression (optional). In HSV, pixels with saturation ``<= TEETH_SAT_MAX`` and value
``>= TEETH_VAL_MIN`` are taken as teeth (the mask is median-blurred like the grey image), and
teeth regions that touch a dark region are added to the opening, so that teeth count as opening
rather than lip. The paper subtracts every such pixel from the grey image; requiring contact
with the dark cavity keeps bright, unsaturated highlights on the lips and skin (which the paper
notes make its teeth detection "not always reliable") out of the openings. On greyscale video
every pixel has saturation 0, so the rule reduces to "brighter than ``TEETH_VAL_MIN`` and
touching the cavity".

Contours. ``cv2.findContours`` with ``RETR_EXTERNAL`` keeps top-level contours only (a bright
tongue inside a dark opening is not a hole); contours whose pixel area is below
``min_area * width**2`` are dropped as specks, and so is a dark region that reaches both the top
and the bottom edge of the box: a mouth opening lies between the lips, so such a region is the
box being dark throughout (a black frame, a shadow, a face that has left the box). ``hull=True`` replaces each contour by its convex
hull (teeth and tongue reflections that cut into the contour).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .errors import AnalysisError
from .roi import Box

__all__ = [
    "CANONICAL_WIDTH",
    "MIN_AREA",
    "TEETH_SAT_MAX",
    "TEETH_VAL_MIN",
    "Segmentation",
    "median_kernel",
    "make_segmentation",
    "shrink",
    "median_blur",
    "preprocess",
    "dark_mask",
    "find_openings",
]

CANONICAL_WIDTH = 200
"""Mouths at least twice this wide (px) are shrunk by an integer factor to 200-400 px; see above."""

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
    k = 2 * int(np.floor(11.0 * float(width_px) / 1600.0)) + 1  # nearest odd, halves up
    return max(3, k)


@dataclass(frozen=True)
class Segmentation:
    """Fixed per-video settings of the per-frame segmentation.

    ``box``: the region in input pixels; ``factor``: integer shrink factor (1 = full
    resolution); ``work_size``: (width, height) of the processed image, ``box // factor`` (the
    last ``box % factor`` columns/rows are dropped so the box average is exact);
    ``kernel``: median kernel (odd, px); ``min_area_px``: smallest kept opening in work px;
    ``teeth``/``hull``: options above.
    """

    box: Box
    factor: int
    work_size: tuple[int, int]
    kernel: int
    min_area_px: float
    teeth: bool = False
    hull: bool = False
    teeth_sat_max: int = TEETH_SAT_MAX
    teeth_val_min: int = TEETH_VAL_MIN

    @property
    def scale(self) -> float:
        """Work px per input px (<= 1)."""
        return 1.0 / self.factor

    @property
    def work_width(self) -> int:
        """Width of the processed image (work px)."""
        return self.work_size[0]

    @property
    def norm_width(self) -> float:
        """The mouth width in work pixels, ``box.w / factor``: metrics are divided by it."""
        return self.box.w / self.factor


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
    """Settings for ``box``: shrink by ``floor(box.w / work_width)`` (``None``: full resolution)."""
    if work_width is not None and work_width < 16:
        raise AnalysisError(f"work width must be at least 16 px, not {work_width}")
    if not (0.0 <= min_area < 0.5):
        raise AnalysisError(f"min_area must be a fraction of the squared mouth width, not {min_area}")
    factor = 1 if work_width is None else max(1, box.w // int(work_width))
    factor = min(factor, max(1, box.h // 2))
    size = (box.w // factor, box.h // factor)
    return Segmentation(
        box=box,
        factor=factor,
        work_size=size,
        kernel=median_kernel(box.w / factor),
        min_area_px=max(MIN_AREA_PX, float(min_area) * (box.w / factor) ** 2),
        teeth=bool(teeth),
        hull=bool(hull),
        teeth_sat_max=int(teeth_sat_max),
        teeth_val_min=int(teeth_val_min),
    )


def shrink(image: np.ndarray, seg: Segmentation) -> np.ndarray:
    """Box average by the integer ``seg.factor`` ((h, w[, c]) -> work size), exact and fast."""
    if seg.factor == 1:
        return image
    k = seg.factor
    w, h = seg.work_size
    return cv2.resize(image[: h * k, : w * k], (w, h), interpolation=cv2.INTER_AREA)


_NARROW = 80


def median_blur(grey: np.ndarray, k: int) -> np.ndarray:
    """``cv2.medianBlur`` (replicated border); images narrower than 80 px are first padded on the
    right by replication, which gives the same result: OpenCV 5.1's 3x3 median takes 40-170 us on
    a 50 px wide image (a GRID mouth) but 3 us at 80 px and wider (measured on this machine)."""
    w = grey.shape[1]
    if w >= _NARROW:
        return cv2.medianBlur(grey, k)
    wide = cv2.copyMakeBorder(grey, 0, 0, 0, _NARROW - w, cv2.BORDER_REPLICATE)
    return cv2.medianBlur(wide, k)[:, :w]


def preprocess(crop: np.ndarray, seg: Segmentation) -> tuple[np.ndarray, np.ndarray | None]:
    """Cropped box (h, w, 3) uint8 BGR -> (blurred grey, teeth mask or None), both
    (work_h, work_w) uint8 at the work scale; the teeth mask (255 = teeth) only with ``seg.teeth``."""
    if seg.teeth:
        crop = shrink(crop, seg)
        grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
        hsv = cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)
        teeth = cv2.inRange(hsv, (0, 0, seg.teeth_val_min), (180, seg.teeth_sat_max, 255))
        return median_blur(grey, seg.kernel), median_blur(teeth, seg.kernel)
    k = seg.factor
    if k >= 4 and k % 2 == 0:
        # read every second row: a k x k/2 average instead of k x k, half the memory traffic
        w, h = seg.work_size
        grey = cv2.cvtColor(crop[: h * k : 2, : w * k], cv2.COLOR_BGR2GRAY)
        grey = cv2.resize(grey, (w, h), interpolation=cv2.INTER_AREA)
    else:
        grey = shrink(cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY), seg)
    return median_blur(grey, seg.kernel), None


def dark_mask(grey: np.ndarray, threshold: int, teeth: np.ndarray | None = None) -> np.ndarray:
    """255 where ``grey < threshold`` (dark = opening), else 0; (h, w) uint8.

    With a ``teeth`` mask, teeth regions that touch a dark region are added to it (teeth count
    as opening); teeth regions away from any dark region (highlights on the lips) are not.
    """
    _, mask = cv2.threshold(grey, float(threshold) - 1.0, 255, cv2.THRESH_BINARY_INV)
    if teeth is None or not teeth.any():
        return mask
    both = cv2.bitwise_or(mask, teeth)
    n, labels = cv2.connectedComponents(both, connectivity=8)
    if n <= 1:
        return mask
    keep = np.zeros(n, dtype=bool)
    keep[np.unique(labels[mask > 0])] = True
    keep[0] = False
    return np.where(keep[labels], 255, 0).astype(np.uint8)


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
    bottom = mask.shape[0] - 1
    for c in contours:
        if len(c) < 2 * min_area**0.5 - 2:  # cannot enclose min_area: skip the area sum
            continue
        ys = c[:, 0, 1]
        if ys.min() == 0 and ys.max() == bottom:
            continue
        if seg.hull:
            c = cv2.convexHull(c)
            a = pixel_area(c, chain=False)
        else:
            a = pixel_area(c, chain=True)
        if a >= min_area:
            out.append((c, a))
    return out
