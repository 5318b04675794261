"""The opening between the lips, column by column (``method="lips"``, the default).

The paper's dark threshold (:mod:`analysis.segment`, ``method="threshold"``) outlines the darkest
pockets of a real open mouth -- the shadow at the corners, the strip above the teeth -- and misses
the opening a person sees, between the inner edges of the lips, where teeth, tongue and the
dark-grey inner mouth all count as opening. This module measures that region.

Calibration, once per video, from its rest frames (the auto box's rest frames, or the most closed
tenth of the calibration window by the dark level of :mod:`analysis.threshold`), on the blurred
grey box at the work scale (and, on colour video, its pseudo-hue ``255 R / (R + G)``, blurred the
same way; colour = the box's mean ``|R - G|`` above ``COLOUR_MIN`` in :mod:`analysis.pipeline`):

* ``line[x]``: per column, among the rows within ``LINE_TOL`` grey levels of the darkest row
  (within ``LINE_SEARCH`` W of the box's mouth row, 0.35 W below its top) of the rest frames'
  median image, the one nearest that mouth row; median-filtered over ``LINE_SMOOTH`` W of columns;
* ``upper[x]``, ``lower[x]``: the lip grey levels, the median of the rest image between
  ``LIP_NEAR`` and ``LIP_FAR`` W above / below the line; colour: the lip hues the same way and
  the skin hue (median of the box's top 0.05 W, middle half);
* ``rest_gaps[x]``: the gap this rule measures on the rest frames themselves, per column (the
  crease's own thickness; only where the crease is ``REST_CONTRAST`` darker than the lips, at
  least the middle half's median), subtracted from every gap, so the closed crease is closed; and
  its spread (90th minus 50th percentile over the rest frames).

Per frame and column ``x``:

1. the *seed* is the darkest pixel between ``SEARCH_UP`` W above and ``SEARCH_DOWN`` W below the
   line, of grey ``m``;
2. a pixel is *lip* above the seed when its grey lies between ``upper - ALPHA (upper - m)`` and
   ``upper + TEETH`` (brighter: upper teeth), below it when it is at least
   ``lower - ALPHA (lower - m)``; on colour video it must also have a lip hue (normalised hue
   ``(hue - skin) / (lip - skin)`` at least ``1 - HUE_FRAC``): teeth, a grey inner mouth and
   skin are not lip;
3. the inner edge of each lip is where, walking out from the seed, the first run of ``RUN`` W of
   lip pixels starts; the gap is ``bottom - top - rest_gaps``;
4. a column is *clearly open* when the seed is ``MIN_CONTRAST`` darker than both lips (colour:
   or at least ``HUE_ROWS`` W of the gap has a hue well below the lips', teeth; a one-pixel white
   saliva strand is not), a lip was found on both sides and the gap is at least ``MIN_GAP`` W plus
   ``SPREAD_K`` times the rest spread; grey: not within ``EDGE`` W of the box's sides; colour:
   where the rest lips' hue stands out from the skin (``HUE_EXTENT``). Clearly open stretches
   narrower than ``MIN_RUN`` W or than ``TALL`` times their gap are dropped (stubble, specks);
5. each clearly open stretch runs on sideways while the gap is at least ``WEAK_GAP`` px (the
   tapering ends, towards the corners); closed holes of up to ``HOLE`` W inside an opening are
   filled, and the edges median-filtered across columns.

The open columns' intervals, less ``REST_TAKE`` of the rest gap (half from each edge), form the
opening mask, measured like the threshold's mask (top-level
contours, specks dropped, :mod:`analysis.metrics`): lips touching between two open stretches give
two openings.

Measured (``benchmarks/bench_analysis.py --labels`` prints the per-clip figures of both methods).
tal80dlc, 146 hand-labelled frames of 20 clips, box from the labelled corners, height of the
largest opening against the labelled largest aperture, both over the labelled mouth width:

=====================================================  ==========  =======  =====  ==========
candidate                                               median|e|   p90|e|   bias   open/closed
=====================================================  ==========  =======  =====  ==========
dark threshold (the paper's, automatic)                 0.116       0.231    -0.12  0.60
this rule                                               0.028       0.139    -0.00  0.88
first walk (fixed rest gap, ALPHA 0.5, no hysteresis)   0.044       0.144    -0.03  0.87
per-column shift of the rest lips' profile (NCC)        0.050       0.21     +0.00  0.82
strongest vertical gradients around the seed            0.060       0.17     +0.01  0.76
=====================================================  ==========  =======  =====  ==========

(The last two were prototypes outside the pipeline, not kept.) Short of issue 11's targets
(median 0.02, p90 0.05, 95 % agreement): on greyscale close-ups where the teeth are as grey as
the lips (082_aud, 057_aud, 080_aud) the walk stops at the teeth and the opening is measured
0.1-0.2 W too low, or missed. GRID (colour, ~45 px mouths), Pearson r of the total area with
FaceMesh's inner-lip area, auto box / FaceMesh-corner box: 0.91-0.99 / 0.89-0.99 on the ten
clips other than the moustached swiz3n (0.31 / 0.40), median 0.96 / 0.97 (below 0.9: brbk7n
0.89 with the FaceMesh box); the threshold 0.25-0.79 / 0.29-0.83. Where the darkest pixel of a
colour column has no lip on both sides (the shadow under the lower lip, or dark lips around
bright teeth), the least red pixel of the band (teeth) is the seed instead, and a lip there is
any run of lip-red pixels not brighter than the lips. The TaL close-up: frame 156 spans 0.97 W, frames 16 and 96 open, the rest
frames (0-9, 126-128, 272-297) closed. The simulator's renders (tests/test_render_scenarios.py):
heights within 0.003 W, widths within 0.006 W of the soft metrics on resolved frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.ndimage import median_filter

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
HUE_ROWS = 0.02
HOLE = 0.01
REST_TAKE = 0.5
LINE_SMOOTH = 0.15
LINE_TOL = 1.0
WEAK_GAP = 1.0
REST_Q = 50.0
MIN_RUN = 0.03
REST_CONTRAST = 5.0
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
    _cache: dict = field(default_factory=dict, compare=False, repr=False)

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
    band = med[lo:hi]
    near_min = band <= band.min(axis=0, keepdims=True) + LINE_TOL
    line = lo + np.argmin(np.where(near_min, np.abs(rr - y0), np.float32(1e9)), axis=0)
    k = max(3, int(round(LINE_SMOOTH * width)) | 1)
    if w >= 3:
        line = median_filter(line.astype(np.float32), size=min(k, w - (1 - w % 2)), mode="nearest")
        line = np.rint(line).astype(np.int64)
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
        top, bottom, con = lip_columns(g, model, None if hu is None else hues[i])
        # only a crease darker than the lips has a thickness to take off
        gaps.append(np.where(con >= REST_CONTRAST, bottom - top, 0))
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


def _prepared(model: LipModel, h: int, w: int) -> dict:
    """Per-model constants of :func:`lip_columns` / :func:`lip_mask` for (h, w) images, cached."""
    c = model._cache.get((h, w))
    if c is not None:
        return c
    W = model.width
    rows = np.arange(h)[:, None]
    line = model.line[None, :]
    band = (rows >= line - SEARCH_UP * W) & (rows <= line + SEARCH_DOWN * W)
    c = {
        "rows": rows,
        "cols": np.arange(w),
        "off": np.where(band, np.float32(0), np.float32(1e9)).astype(np.float32),
        "up_hi": (model.upper + TEETH).astype(np.float32),
        "lo_hi": (model.lower + TEETH_LOW).astype(np.float32),
        "min_lip": np.minimum(model.upper, model.lower).astype(np.float32),
        "k": max(2, int(round(RUN * W))),
        "low_rows": max(2.0, HUE_ROWS * W),
    }
    if model.hue_upper is not None:
        span = np.maximum(1.0, np.minimum(model.hue_upper, model.hue_lower) - model.hue_skin)
        c["hue_lip"] = (model.hue_skin + (1.0 - HUE_FRAC) * span).astype(np.float32)
        c["hue_low"] = (model.hue_skin + HUE_SEED * span).astype(np.float32)
    rg = model.rest_gaps if model.rest_gaps is not None else np.full(w, model.rest_gap, np.float32)
    need = np.full(w, max(1.0, MIN_GAP * W), np.float32)
    if model.rest_spread is not None:
        need = need + SPREAD_K * model.rest_spread
    allowed = np.ones(w, bool)
    if model.hue_upper is not None:  # colour: the lips' hue bounds the mouth
        cu, cl = model.hue_upper - model.hue_skin, model.hue_lower - model.hue_skin
        ref = max(1.0, float(np.percentile(np.minimum(cu, cl), 90)))
        allowed &= np.minimum(cu, cl) >= HUE_EXTENT * ref
    else:
        e = int(EDGE * W)
        if e:
            allowed[:e] = False
            allowed[w - e :] = False
    c.update(rg=np.asarray(rg, np.float32), need=need.astype(np.float32), allowed=allowed)
    model._cache[(h, w)] = c
    return c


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
    c = _prepared(model, h, w)
    rows, cols = c["rows"], c["cols"]
    dark = np.argmin(g + c["off"], axis=0)
    m = g[dark, cols]
    t_up = model.upper - ALPHA * (model.upper - m)
    t_lo = model.lower - ALPHA * (model.lower - m)
    lip_up = (g >= t_up) & (g <= c["up_hi"])
    lip_lo = (g >= t_lo) & (g <= c["lo_hi"])
    contrast = c["min_lip"] - m
    seed = dark
    colour = hue is not None and model.hue_upper is not None
    if colour:
        hh = _as_float(hue)
        is_lip_hue = hh >= c["hue_lip"]  # normalised hue (hue - skin) / (lip - skin) >= 1 - HUE_FRAC
        lip_up &= is_lip_hue
        lip_lo &= is_lip_hue
    k = c["k"]
    ker = np.ones((k, 1), np.uint8)
    # a run of k lip pixels ending at row y (going up) / starting at row y (going down)
    run_up = cv2.erode(lip_up.view(np.uint8), ker, anchor=(0, k - 1), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    run_lo = cv2.erode(lip_lo.view(np.uint8), ker, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=1)
    run_up = run_up > 0
    run_lo = run_lo > 0
    up = run_up & (rows < seed[None, :])
    lo = run_lo & (rows > seed[None, :])
    found = up.any(axis=0) & lo.any(axis=0)
    if colour and not found.all():
        # where the darkest pixel has no lip on both sides (a shadow under the lower lip), the
        # least red pixel of the band (teeth, a grey inner mouth) is the seed
        # and a lip is any run of lip-red pixels not brighter than the lips (lit from above,
        # lips can be darker than their rest level around bright teeth)
        seed2 = np.argmin(hh + c["off"], axis=0)
        hue_up = (is_lip_hue & (g <= c["up_hi"])).view(np.uint8)
        r2_up = cv2.erode(hue_up, ker, anchor=(0, k - 1), borderType=cv2.BORDER_CONSTANT, borderValue=1) > 0
        r2_lo = cv2.erode(is_lip_hue.view(np.uint8), ker, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT,
                          borderValue=1) > 0
        up2 = r2_up & (rows < seed2[None, :])
        lo2 = r2_lo & (rows > seed2[None, :])
        found2 = up2.any(axis=0) & lo2.any(axis=0) & ~found
        if found2.any():
            seed = np.where(found2, seed2, seed)
            up = np.where(found2[None, :], up2, up)
            lo = np.where(found2[None, :], lo2, lo)
            found = found | found2
    top = np.where(found, h - np.argmax(up[::-1], axis=0), seed)
    bottom = np.where(found, np.argmax(lo, axis=0), seed)
    if colour:
        # teeth or a grey inner mouth between the lips (hue well below the lips') make the column
        # open even where nothing in it is darker than the lips
        inside = (rows >= top[None, :]) & (rows < bottom[None, :])
        n_low = (inside & (hh <= c["hue_low"])).sum(axis=0)  # a thin white strand is not teeth
        contrast = np.maximum(contrast, np.where(n_low >= c["low_rows"], MIN_CONTRAST, 0.0))
    contrast = np.where(found, contrast, 0.0)
    return top.astype(np.int64), bottom.astype(np.int64), contrast


def lip_mask(grey: np.ndarray, model: LipModel, hue: np.ndarray | None = None) -> np.ndarray:
    """The opening between the lips: (h, w) uint8, 255 inside (module rule)."""
    top, bottom, contrast = lip_columns(grey, model, hue)
    h, w = np.shape(grey)
    W = model.width
    c = _prepared(model, h, w)
    rg = c["rg"]
    gap = bottom - top - rg
    strong = (contrast >= MIN_CONTRAST) & (gap >= c["need"]) & c["allowed"]
    if not strong.any():
        return np.zeros((h, w), np.uint8)
    # hysteresis: an opening runs on sideways while the lips are still parted beyond the rest gap
    # (its tapering ends, towards the corners), from the columns that are clearly open
    weak = (contrast >= MIN_CONTRAST) & (gap >= WEAK_GAP)
    if MIN_RUN > 0:
        # clearly open stretches narrower than MIN_RUN W, or much taller than wide, are noise
        # (stubble, a speck of shadow)
        d = np.diff(np.concatenate([[0], strong.astype(np.int8), [0]]))
        for a, b_ in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
            if b_ - a < MIN_RUN * W or b_ - a < TALL * gap[a:b_].max():
                strong[a:b_] = False
        if not strong.any():
            return np.zeros((h, w), np.uint8)
    is_open = strong.copy()
    if weak.any():
        d = np.diff(np.concatenate([[0], weak.astype(np.int8), [0]]))
        for a, b_ in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)):
            if strong[a:b_].any():
                is_open[a:b_] = True
    # the opening's rows: REST_TAKE of the rest gap is taken off, half from each edge (the whole
    # of it decides open or closed; taking all of it off the height biases heights by -0.02 W on
    # the tal80dlc labels, half of it by 0.00)
    half = 0.5 * REST_TAKE * rg
    t = np.ceil(top + half).astype(np.int64)
    b = np.floor(bottom - half).astype(np.int64)
    b = np.maximum(b, t + 1)  # an open column is at least a pixel high
    if is_open.any():
        # a closed column or two inside an opening is the walk stopping at a render edge or
        # codec noise, not lips touching: filled; the edges are median-filtered across columns
        hole = max(1, int(round(HOLE * W)))
        d = np.diff(np.concatenate([[1], is_open.astype(np.int8), [1]]))
        for a, b_ in zip(np.flatnonzero(d == -1), np.flatnonzero(d == 1)):
            if 0 < a and b_ < w and b_ - a <= hole:
                is_open[a:b_] = True
        k = 5 if W >= 200 else 3
        if w >= k:
            t = np.rint(cv2.medianBlur(t.astype(np.float32).reshape(1, -1), k)).ravel().astype(np.int64)
            b = np.rint(cv2.medianBlur(b.astype(np.float32).reshape(1, -1), k)).ravel().astype(np.int64)
    rows = c["rows"]
    inside = (rows >= t[None, :]) & (rows < b[None, :]) & is_open[None, :]
    return inside.view(np.uint8) * np.uint8(255)
