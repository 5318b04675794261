"""The opening between the lips, column by column (``method="lips"``; not yet the default).

The paper's dark threshold (:mod:`analysis.segment`, ``method="threshold"``) outlines the darkest
pockets of a real open mouth -- the shadow at the corners, the strip above the teeth -- and misses
the opening a person sees, between the inner edges of the lips, where teeth, tongue and the
dark-grey inner mouth all count as opening. This module measures that region.

Rule. Calibration, once per video, from its rest frames (the frames in which the mouth is most
closed: the auto box's rest frames, or the most closed tenth of the calibration window by the dark
level of :mod:`analysis.threshold`), on the blurred grey box at the work scale:

* ``line[x]``: per column, the darkest row within 0.12 W of the box's mouth row (0.35 W below its
  top, see :func:`analysis.roi.box_from_corners`) of the rest frames' median image, median-filtered
  across columns: the closed mouth line;
* ``upper[x]``, ``lower[x]``: the lip levels, the median grey of the rest image between
  ``LIP_NEAR`` and ``LIP_FAR`` W above / below the line;
* ``rest_gap``: the gap this rule measures on the rest frames themselves (the crease's own
  thickness, middle half of the mouth), subtracted from every gap, so the closed crease is closed.

Per frame and column ``x``:

1. the *seed* is the darkest pixel between ``SEARCH_UP`` W above and ``SEARCH_DOWN`` W below the
   line (inside the opening when the mouth is open; the crease when it is closed), of grey ``m``;
2. a pixel is *not lip* above the seed when it is darker than ``upper - ALPHA (upper - m)`` or
   brighter than ``upper + TEETH`` grey levels (upper teeth); below it, when darker than
   ``lower - ALPHA (lower - m)``;
3. the inner edge of each lip is where, walking out from the seed, the first run of ``RUN`` W of
   lip pixels starts; the gap is ``bottom - top - rest_gap``;
4. the column is open when the seed is at least ``MIN_CONTRAST`` grey levels darker than both lip
   levels, a lip was found on both sides, its gap is at least ``MIN_GAP`` W, and it is not within
   ``EDGE`` W of the box's sides.

The open columns' intervals form the opening mask, measured like the threshold's mask (top-level
contours, specks dropped, :mod:`analysis.metrics`): lips touching between two open stretches give
two openings.

Why this route, measured on the 146 hand-labelled frames of the 20 labelled ``tal80dlc`` clips
(height of the largest opening against the labelled largest aperture, both over the labelled mouth
width; box from the labelled corners; ``benchmarks/bench_analysis.py --labels`` prints the per-clip
figures of both methods):

=====================================================  ==========  =======  =====  ==========
candidate                                               median|e|   p90|e|   bias   open/closed
=====================================================  ==========  =======  =====  ==========
dark threshold (the paper's, automatic; pipeline)       0.116       0.231    -0.12  0.60
walk from the seed, lip levels from rest frames (this)  0.044       0.144    -0.03  0.87
per-column shift of the rest lips' profile (NCC)        0.050       0.21     +0.00  0.82
strongest vertical gradients around the seed            0.060       0.17     +0.01  0.76
=====================================================  ==========  =======  =====  ==========

(The last two were prototypes outside the pipeline, median-filtered column gaps, not kept.) The
walk has the smallest spread and errs low (it stops early at a tongue or a shadow inside the
mouth rather than running into the skin). On GRID (colour, ~45 px mouths) its total area follows
FaceMesh's inner-lip area at r = 0.42-0.92 (auto box; the threshold 0.25-0.79), the moustached
speaker swiz3n failing with both (r < 0). None of this reaches issue 11's targets (tal80dlc median
0.02 W, p90 0.05 W, 95 % agreement; FaceMesh r >= 0.9), and two faults keep it from being the
default: on the simulator's renders its heights are off by up to 0.16 W (the render scenario
tests fail), and on drawn mouths 800 px wide (work scale 200 px, a 1 px crease) the heights come
out about twice too large. Colour is not used yet (grey only).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ._errors import AnalysisError

__all__ = ["LipModel", "calibrate_lips", "lip_columns", "lip_mask"]

LINE_ROW = 0.35
"""The mouth row in the box, as a fraction of the box width below its top (``box_from_corners``)."""
LINE_SEARCH = 0.12
LIP_NEAR = 0.03
LIP_FAR = 0.07
SEARCH_UP = 0.10
SEARCH_DOWN = 0.30
ALPHA = 0.35
TEETH = 25
TEETH_LOW = 1e9
HUE_FRAC = 0.5
HUE_EXTENT = 0.5
HUE_SEED = 0.3
REST_Q = 50.0
MIN_RUN = 0.03
TALL = 0.3
SPREAD_Q = 90.0
SPREAD_K = 0.5
RUN = 0.03
MIN_CONTRAST = 10.0
MIN_GAP = 0.01
EDGE = 0.03


@dataclass(frozen=True)
class LipModel:
    """Per-video calibration of :func:`lip_columns` (work pixels of the box, grey 0-255).

    ``line``, ``upper``, ``lower``: (w,) mouth-line row and lip levels per column; ``rest_gap``:
    the gap measured at rest (px); ``width``: the mouth width in work px (sets the lengths)."""

    line: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    rest_gap: float
    width: float
    hue_upper: np.ndarray | None = None
    hue_lower: np.ndarray | None = None
    hue_skin: float = 0.0
    rest_gaps: np.ndarray | None = None
    rest_spread: np.ndarray | None = None

    def as_dict(self) -> dict:
        return {
            "line_row_median": float(np.median(self.line)),
            "upper_lip_level": float(np.median(self.upper)),
            "lower_lip_level": float(np.median(self.lower)),
            "rest_gap_px": float(self.rest_gap),
            "colour": self.hue_upper is not None,
            "lip_hue": float(np.median(self.hue_upper)) if self.hue_upper is not None else None,
            "skin_hue": float(self.hue_skin) if self.hue_upper is not None else None,
        }


def _as_float(grey: np.ndarray) -> np.ndarray:
    g = np.asarray(grey)
    if g.ndim != 2 or min(g.shape) < 2:
        raise AnalysisError(f"a lip image must be (h, w) grey, not shape {g.shape}")
    return g.astype(np.float32, copy=False)


def _levels(med: np.ndarray, line: np.ndarray, sign: int, near: int, far: int) -> np.ndarray:
    h, w = med.shape
    cols = np.arange(w)
    rows = [np.clip(line + sign * d, 0, h - 1) for d in range(near, far + 1)]
    return np.median(np.stack([med[r, cols] for r in rows]), axis=0)


def pseudo_hue(bgr: np.ndarray) -> np.ndarray:
    """(h, w, 3) BGR uint8 -> (h, w) uint8 pseudo-hue ``255 R / (R + G)``: lips redder than skin,
    teeth and the grey inner mouth less red than both."""
    b = np.asarray(bgr)
    r = b[..., 2].astype(np.float32)
    g = b[..., 1].astype(np.float32)
    return np.clip(255.0 * r / (r + g + 1.0), 0, 255).astype(np.uint8)


def calibrate_lips(rest: Sequence[np.ndarray], width: float | None = None,
                   hues: Sequence[np.ndarray] | None = None) -> LipModel:
    """The lip model from rest frames: (h, w) blurred grey boxes at the work scale (at least one).

    ``width``: the mouth width in the same pixels (default the image width)."""
    if len(rest) == 0:
        raise AnalysisError("the lip calibration needs at least one rest frame")
    med = np.median(np.stack([_as_float(g) for g in rest]), axis=0)
    h, w = med.shape
    width = float(w if width is None else width)
    y0 = LINE_ROW * width
    lo, hi = int(max(0, y0 - LINE_SEARCH * width)), int(min(h, y0 + LINE_SEARCH * width + 1))
    if hi - lo < 2:
        raise AnalysisError(f"the box ({w}x{h} work px) is too short to hold the mouth line")
    # darkest row; among (nearly) equally dark rows the one nearest the box's mouth row (a crease
    # thinner than the median kernel leaves a flat lip band)
    rr = np.arange(lo, hi, dtype=np.float32)[:, None]
    line = lo + np.argmin(med[lo:hi] + 0.01 * np.abs(rr - y0), axis=0)
    k = max(3, int(round(0.05 * width)) | 1)
    if w >= k:
        line = np.rint(cv2.medianBlur(line.astype(np.float32).reshape(1, -1), min(k, 5))).ravel()
        line = line.astype(np.int64)
    near, far = max(1, int(round(LIP_NEAR * width))), max(2, int(round(LIP_FAR * width)))
    upper = _levels(med, line, -1, near, far).astype(np.float32)
    lower = _levels(med, line, +1, near, far).astype(np.float32)
    hu = hl = None
    skin = 0.0
    if hues is not None and len(hues):
        hm = np.median(np.stack([_as_float(x) for x in hues]), axis=0)
        hu = _levels(hm, line, -1, near, far).astype(np.float32)
        hl = _levels(hm, line, +1, near, far).astype(np.float32)
        c0, c1 = w // 4, max(w // 4 + 1, 3 * w // 4)
        top = hm[: max(1, int(round(0.05 * width))), c0:c1]
        skin = float(np.median(top))
    model = LipModel(line.astype(np.int64), upper, lower, 0.0, width, hu, hl, skin)
    gaps = []
    for i, g in enumerate(rest):
        top, bottom, _ = lip_columns(g, model, None if hu is None else hues[i])
        gaps.append(bottom - top)
    gaps = np.stack(gaps)
    mid = float(np.median(gaps[:, w // 4 : max(w // 4 + 1, 3 * w // 4)]))
    # per column: the crease is thicker towards the corners; a column's rest gap is the larger of
    # its own (REST_Q percentile over the rest frames) and the middle half's median
    per = np.percentile(gaps, REST_Q, axis=0).astype(np.float32)
    per = np.maximum(per, mid)
    spread = np.maximum(0.0, np.percentile(gaps, SPREAD_Q, axis=0) - per).astype(np.float32)
    k = max(1, int(round(0.05 * width)) | 1)
    if k > 1 and w >= k:
        spread = cv2.blur(spread.reshape(1, -1), (k, 1)).ravel()
    return LipModel(model.line, upper, lower, mid, width, hu, hl, skin, per, spread)


def lip_columns(grey: np.ndarray, model: LipModel, hue: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column of a (h, w) blurred grey box: the inner edges ``top``, ``bottom`` (rows; the
    opening is rows ``top .. bottom - 1``) and the contrast ``min(upper, lower) - seed grey``;
    all (w,). A column in which no lip is found above or below the seed within the box has
    ``top = bottom = seed`` and contrast 0 (closed). Before the rest gap is subtracted (see :func:`lip_mask`)."""
    g = _as_float(grey)
    h, w = g.shape
    if w != model.line.shape[0]:
        raise AnalysisError(f"lip model is for {model.line.shape[0]} columns, the image has {w}")
    W = model.width
    rows = np.arange(h)[:, None]
    line = model.line[None, :]
    band = (rows >= line - SEARCH_UP * W) & (rows <= line + SEARCH_DOWN * W)
    cols = np.arange(w)
    dark = np.argmin(np.where(band, g, np.float32(1e9)), axis=0)
    m = g[dark, cols]
    t_up = model.upper - ALPHA * (model.upper - m)
    t_lo = model.lower - ALPHA * (model.lower - m)
    lip_up = (g >= t_up) & (g <= model.upper + TEETH)
    lip_lo = (g >= t_lo) & (g <= model.lower + TEETH_LOW)
    contrast = np.minimum(model.upper, model.lower) - m
    seed = dark
    if hue is not None and model.hue_upper is not None:
        hh = _as_float(hue)
        span = np.maximum(1.0, np.minimum(model.hue_upper, model.hue_lower) - model.hue_skin)
        hn = (hh - model.hue_skin) / span  # 1: lip hue, 0: skin, < 0: teeth, grey inner mouth
        lip_up &= hn >= 1.0 - HUE_FRAC
        lip_lo &= hn >= 1.0 - HUE_FRAC
    lip_up = lip_up.astype(np.uint8)
    lip_lo = lip_lo.astype(np.uint8)
    k = max(2, int(round(RUN * W)))
    ker = np.ones((k, 1), np.uint8)
    # a run of k lip pixels ending at row y (going up) / starting at row y (going down)
    run_up = cv2.erode(lip_up, ker, anchor=(0, k - 1), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    run_lo = cv2.erode(lip_lo, ker, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    up = (run_up > 0) & (rows < seed[None, :])
    lo = (run_lo > 0) & (rows > seed[None, :])
    found = up.any(axis=0) & lo.any(axis=0)
    top = np.where(found, h - np.argmax(up[::-1], axis=0), seed)
    bottom = np.where(found, np.argmax(lo, axis=0), seed)
    if hue is not None and model.hue_upper is not None:
        # teeth or a grey inner mouth between the lips (hue well below the lips') make the column
        # open even where nothing in it is darker than the lips
        inside = (rows >= top[None, :]) & (rows < bottom[None, :])
        hmin = np.where(inside, hn, np.float32(9.0)).min(axis=0)
        contrast = np.maximum(contrast, np.where(hmin <= HUE_SEED, MIN_CONTRAST, 0.0))
    contrast = np.where(found, contrast, 0.0)
    return top.astype(np.int64), bottom.astype(np.int64), contrast


def lip_mask(grey: np.ndarray, model: LipModel, hue: np.ndarray | None = None) -> np.ndarray:
    """The opening between the lips: (h, w) uint8, 255 inside (module rule)."""
    top, bottom, contrast = lip_columns(grey, model, hue)
    h, w = np.shape(grey)
    W = model.width
    rg = model.rest_gaps if model.rest_gaps is not None else model.rest_gap
    gap = bottom - top - rg
    need = max(1.0, MIN_GAP * W)
    if model.rest_spread is not None:
        need = need + SPREAD_K * model.rest_spread
    is_open = (contrast >= MIN_CONTRAST) & (gap >= need)
    if model.hue_upper is not None:
        cu, cl = model.hue_upper - model.hue_skin, model.hue_lower - model.hue_skin
        ref = max(1.0, float(np.percentile(np.minimum(cu, cl), 90)))
        is_open &= np.minimum(cu, cl) >= HUE_EXTENT * ref
    e = int(EDGE * W)
    if e:
        is_open[:e] = False
        is_open[w - e :] = False
    # the rest gap is taken off symmetrically: half from each edge
    half = 0.5 * rg
    t = np.ceil(top + half).astype(np.int64)
    b = np.floor(bottom - half).astype(np.int64)
    if MIN_RUN > 0 and is_open.any():
        # open stretches narrower than MIN_RUN W are noise (stubble, a speck of shadow)
        d = np.diff(np.concatenate([[0], is_open.astype(np.int8), [0]]))
        for a, b_ in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
            if b_ - a < MIN_RUN * W or b_ - a < TALL * gap[a:b_].max():
                is_open[a:b_] = False
    rows = np.arange(h)[:, None]
    inside = (rows >= t[None, :]) & (rows < b[None, :]) & is_open[None, :]
    return np.where(inside, 255, 0).astype(np.uint8)
