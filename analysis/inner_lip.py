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
   lip pixels starts; the gap is ``bottom - top - rest_gaps``. Grey video, upper teeth as grey
   as the lips (the walk stops at their lower edge): in a column that is open by contrast (step
   4), the darkest row ``TEETH_MIN`` - ``TEETH_MAX`` W above the top is the upper edge instead
   when it is ``TEETH_BELOW`` levels darker than the rest upper lip and the rows between (the
   teeth) are ``TEETH_GAIN`` levels brighter than the rest upper lip and ``TEETH_DIP`` brighter
   than it, over at least ``TEETH_RUN`` W of columns (the dark line where the lip meets the
   teeth; shorter stretches are lip texture) (:func:`_past_teeth`);
4. a column is *clearly open* when the seed is ``MIN_CONTRAST`` darker than both lips (colour:
   or at least ``HUE_ROWS`` W of the gap has a hue well below the lips', teeth; a one-pixel white
   saliva strand is not), a lip was found on both sides and the gap is at least ``MIN_GAP`` W plus
   ``SPREAD_K`` times the rest spread; grey: not within ``EDGE`` W of the box's sides; colour:
   where the rest lips' hue stands out from the skin (``HUE_EXTENT``). Clearly open stretches
   narrower than ``MIN_RUN`` W or than ``TALL`` times their gap are dropped (stubble, specks);
5. each clearly open stretch runs on sideways while the gap is at least ``WEAK_GAP`` px (the
   tapering ends, towards the corners); closed holes of up to ``HOLE`` W inside an opening are
   filled; within ``CORNER`` W of either side an opening is the tapering end of the one further
   in: open only where every column from ``CORNER`` W in to it is open, and tapering (walking
   outwards the top never rises, the bottom never falls: the inner edges converge on the corner;
   a shadow beside a corner, or a walk that runs off into the cheek or up a lip's outer border,
   made a blob or a spur there that set the opening's height) (:func:`_corner_envelope`);
   a closed stretch of at most ``BRIDGE`` W between two abrupt walls (within ``WALL_NEAR`` W of
   it on each side a column at least ``WALL`` W open beyond the rest gap) where every column
   shows something other than lip (a seed ``MIN_CONTRAST`` darker than the lips; colour: or
   ``HUE_ROWS`` W of teeth hue between the walls' edges) is teeth meeting across the opening,
   the walks stopped on them: it is opened, its edges interpolated between the walls
   (:func:`_bridge_walls`; lips that touch taper to the contact and are lip throughout, so they
   still split an opening); the edges are median-filtered across columns.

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
this rule                                               0.021       0.128    -0.00  0.88
without the teeth and corner rules (steps 3, 5)         0.028       0.139    -0.00  0.88
first walk (fixed rest gap, ALPHA 0.5, no hysteresis)   0.044       0.144    -0.03  0.87
per-column shift of the rest lips' profile (NCC)        0.050       0.21     +0.00  0.82
strongest vertical gradients around the seed            0.060       0.17     +0.01  0.76
=====================================================  ==========  =======  =====  ==========

(The last two were prototypes outside the pipeline, not kept.) The teeth rule alone: 0.024 /
0.131 (auto box 0.021 / 0.097), the corner rule alone: 0.024 / 0.140 (0.021 / 0.096); both: 0.022 / 0.129
(auto box 0.020 / 0.089, frames off by more than 0.05 W 44 -> 40; 061_aud median 0.047 -> 0.006,
057_aud 0.033 -> 0.020, 063_aud p90 0.164 -> 0.095; open/closed 0.897 -> 0.884: two frames
that were open only by a corner blob, 082_aud f123 and 018_xaud f391, 0.015 W, now closed).
``CORNER`` 0.10 / 0.15 / 0.20 (without the teeth rule): frames over 0.05 W (auto box) 43 / 42 /
42; ``TEETH_DIP`` 6 / 8 / 12 and ``TEETH_RUN`` 0.05 / 0.08 (with ``TEETH_BELOW`` 0) move the
figures by at most 0.001 (median) and 0.004 (p90); without ``TEETH_RUN`` (single columns) the
rule overshoots up to the lip's outer border: auto box p90 0.094 -> 0.109 with ``TEETH_GAIN`` 0.
Variants measured with the teeth and corner rules and not kept:

* the same rule for lower teeth (the darkest row below the bottom edge): auto box 0.021 / 0.102,
  open/closed 0.870 (the lower lip's own shading is taken for the teeth's edge);
* the rest gap from the half of the rest frames whose middle is most closed (the calibration's
  rest tenth holds frames a little open, 006_xaud, 057_aud): auto box p90 0.093, but the TaL
  close-up's rest frames 9 and 126 open (0.08 W), also with the closest 60 or 75 %;
* the edges cut of spikes narrower than 0.03 / 0.05 / 0.08 W (a grey opening of each edge):
  auto box median 0.024 / 0.025 / 0.029 (real openings cut short).

Variants of this rule measured with ``--box auto`` before the teeth and corner rules and not
kept (``benchmarks/bench_analysis.py --labels`` with the change in place; baseline median 0.021,
p90 0.100, open/closed 0.90):

* rest frames chosen again by this walk's own gap (the smallest median gap of the calibration
  window): open/closed 0.90 -> 0.93 (missed openings 10 -> 3), but median 0.021 -> 0.023, 3 of
  the TaL clip's 39 rest frames open and GRID lwbsza's r 0.91 -> 0.84;
* the rest gap taken off in quadrature (sqrt(gap^2 - rest^2): a blurred crease's width and an
  opening's add in squares): missed openings 10 -> 2, false ones 5 -> 23 (open/closed 0.83); in
  quadrature for the opening's rows only (open or closed decided as now): p90 0.100 -> 0.093,
  median 0.021 -> 0.023, frames over 0.05 W 44 -> 43;
* the upper edge held at most 0.03 W below the rest line (on the labels the upper inner edge is
  at most 0.026 W below it at 95 % of the open points): median 0.023, open/closed 0.88;
* the upper walk carried on through textured pixels (teeth: horizontal-gradient energy above
  2x the rest upper lip's 75th percentile and 2x the same pixel's at rest, only in columns
  already open, at most 0.15 W above the rest line): open frames' bias -0.014 -> -0.004 W, but
  44 -> 43 frames off by more than 0.05 W (teeth frames better, 052_aud f219 -0.090 -> -0.013,
  018_xaud f220 -0.115 -> -0.076; wrinkled lips overshot, 080_aud f1 +0.083 -> +0.143);
* the opening de-tilted by the rest line's slope before it is measured: 44 -> 41 frames over
  0.05 W, median 0.021 -> 0.025; ``TEETH`` 25 -> 15 / 8 / 0 levels: p90 0.10 -> 0.11 / 0.16 /
  0.22; the edges' median across columns over 0.04-0.1 W instead of 3-5 px: p90 0.11.

Where the error was, before the teeth and corner rules: against the 285 open label points (aperture >= 0.05 W) the walk's upper
edge (before the rest gap is taken off) is median 0.006 W too low but a quarter of them 0.047 W
or more, on teeth or a tongue as grey as the lips (at the label points 0.08 W or more open, 29 %
of the pixels between the labelled edges lie within 10 grey levels of the two lips' levels); its
lower edge median 0.011 W too low (our bottom is below the label's), a tenth 0.06 W too high. The 44 frames off by more than 0.05 W (28 under, 16
over) are spread over 19 of the 20 clips (at most 7, 082_aud, whose mouth never closes): no
single rule of this walk moves them. With ``--box auto`` (its
close-up corners, :mod:`analysis.autobox`), now: median 0.017, p90 0.078, bias -0.00,
open/closed 0.92 (135/146), 38 frames off by more than 0.05 W; labelled box 0.022 / 0.123 /
0.88; per clip in ``benchmarks/bench_analysis.py --labels``. The bridges over teeth (step 5)
gave: auto box p90 0.085 -> 0.078, median 0.017 -> 0.017 (0.0165 -> 0.0169), labelled box
p90 0.128 -> 0.123; seven labelled frames change, five for the better (018_xaud f243 -0.133 ->
-0.075, three openings -> one; 055_aud f388 -0.144 -> -0.097; 051_aud f147 -0.101 -> -0.083;
049_aud f96, 080_aud f319 by 0.01), two by about +0.01 W (060_aud f290: three openings -> one,
which is what the frame shows, 063_aud f124); GRID r unchanged within 0.005 (brbk7n with the
FaceMesh box 0.893 -> 0.894), the TaL close-up unchanged. ``WALL`` 0.05 / 0.07 / 0.10: auto
box median 0.018 / 0.017 / 0.017, p90 0.078 / 0.078 / 0.085 (frames over 0.05 W 37 / 38 / 38);
``BRIDGE`` 0.3 instead of 0.2: the same figures.
Without the lip test (any closed stretch between walls) brbk7n's FaceMesh-box r reached 0.92,
but lips touching (a lip-coloured bridge) no longer split an opening. The tapering corner envelope (step 5; before, the
edges were only held within the extremes of the columns further in) gave these: auto box median
0.020 -> 0.017, p90 0.089 -> 0.085, frames over 0.05 W 41 -> 38 (052_aud f104 +0.164 -> +0.136,
063_aud f193 +0.225 -> +0.139, 005_xaud f278 +0.074 -> +0.033), labelled box 0.022 / 0.129 ->
0.021 / 0.128, open/closed unchanged, GRID r within 0.003; ``CORNER`` 0.10 / 0.15 / 0.20 / 0.25
/ 0.30 with it: auto box median 0.020 / 0.017 / 0.019 / 0.020 / 0.021, p90 0.097 / 0.085 / 0.081
/ 0.081 / 0.091, open/closed 0.92 / 0.92 / 0.92 / 0.92 / 0.92 (one frame fewer from 0.20 on), so
0.15 is kept. Short of issue 11's
targets (median 0.02, p90 0.05, 95 % agreement): 082_aud shows its teeth at rest (the rest
model takes them for the upper lip: 0.09-0.2 W too low, or closed), lower teeth as grey as the
lips stop the lower walk (055_aud, 082_aud), a thick dark crease or a tilted slit on closed
frames is measured open (063_aud, 049_aud, 051_aud; the largest opening's height is its
bounding box's, so a tilt adds to it), and the calibration's rest frames hold frames a little
open on clips that rarely close (006_xaud with the auto box: openings of 0.1 W missed). GRID (colour, ~45 px mouths), Pearson r of the total area with
FaceMesh's inner-lip area, auto box / FaceMesh-corner box: 0.91-0.99 / 0.89-0.99 on the ten
clips other than the moustached swiz3n (0.30 / 0.40; 0.29 / 0.39 before the bridges over teeth, 0.31 / 0.40 before the corner rule), median 0.96 / 0.97 (below 0.9: brbk7n
0.89 with the FaceMesh box); the threshold 0.25-0.79 / 0.29-0.83. Where the darkest pixel of a
colour column has no lip on both sides (the shadow under the lower lip, or dark lips around
bright teeth), the least red pixel of the band (teeth) is the seed instead, and a lip there is
any run of lip-red pixels not brighter than the lips. The TaL close-up (auto box): frame 156 spans 0.99 W, frames 16 and 96 open, the rest
frames (0-9, 126-128, 272-297) closed. The simulator's renders (tests/render/test_render_scenarios.py):
heights within 0.003 W, widths within 0.006 W of the soft metrics on resolved frames.

Speed: the column walk is whole-array NumPy on uint8 boxes (integer bounds, both colour walks
stacked), and :func:`lip_mask` takes a stack of boxes (the pipeline passes ``LIP_BATCH``): the
per-call overhead of ~60 small array operations is shared by the stack. GRID end to end with a
given box, one core: 2,700-2,870 frames/s against 3,700-3,900 for the threshold (1,940 before);
an 800 px mouth, analysis alone: 1,240-1,270 frames/s (960 before). The masks are the same.
The teeth and corner rules cost about 8 % of that (the same run, machine loaded by other jobs:
653 -> 598 frames/s).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.ndimage import median_filter

from .errors import AnalysisError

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
CORNER = 0.15
BRIDGE = 0.2
WALL = 0.07
WALL_NEAR = 0.03
TEETH_DIP = 8.0
TEETH_GAIN = 5.0
TEETH_MIN = 0.02
TEETH_MAX = 0.12
TEETH_BELOW = 2.0
TEETH_RUN = 0.05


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
    rows = np.clip(line[None, :] + sign * np.arange(near, far + 1)[:, None], 0, h - 1)
    return np.median(med[rows, np.arange(w)], axis=0)


def _median_image(images: Sequence[np.ndarray]) -> np.ndarray:
    """The per-pixel median (float32) of (h, w) images (as ``np.median`` over the stack)."""
    first = _as_float(images[0])
    n = len(images)
    if n == 1:
        return first.copy()
    s = np.stack([np.asarray(x) for x in images]).reshape(n, -1).T.copy()  # (pixels, n)
    s.sort(axis=1)
    if n % 2:
        out = s[:, n // 2].astype(np.float32)
    else:
        out = 0.5 * (s[:, n // 2 - 1].astype(np.float32) + s[:, n // 2].astype(np.float32))
    return out.reshape(first.shape).astype(np.float32, copy=False)


def pseudo_hue(bgr: np.ndarray) -> np.ndarray:
    """(h, w, 3) BGR uint8 -> (h, w) uint8 pseudo-hue ``255 R / (R + G)``: lips redder than skin,
    teeth and the grey inner mouth less red than both."""
    b = np.asarray(bgr)
    r = b[..., 2].astype(np.float32)
    d = b[..., 1] + r
    d += 1.0
    r *= 255.0
    r /= d  # in [0, 255): no clipping needed
    return r.astype(np.uint8)


def calibrate_lips(rest: Sequence[np.ndarray], width: float | None = None,
                   hues: Sequence[np.ndarray] | None = None) -> LipModel:
    """The lip model from rest frames: (h, w) blurred grey boxes at the work scale (at least one).

    ``width``: the mouth width in the same pixels (default the image width)."""
    if len(rest) == 0:
        raise AnalysisError("the lip calibration needs at least one rest frame")
    med = _median_image(rest)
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
        hm = _median_image(hues)
        hu = _levels(hm, line, -1, near, far).astype(np.float32)
        hl = _levels(hm, line, +1, near, far).astype(np.float32)
        c0, c1 = w // 4, max(w // 4 + 1, 3 * w // 4)
        top = hm[: max(1, int(round(0.05 * width))), c0:c1]
        skin = float(np.median(top))
    model = LipModel(line.astype(np.int64), upper, lower, 0.0, width, hu, hl, skin)
    top, bottom, con = lip_columns(np.stack([np.asarray(g) for g in rest]), model,
                                   None if hu is None else np.stack([np.asarray(x) for x in hues]))
    # only a crease darker than the lips has a thickness to take off
    gaps = np.where(con >= REST_CONTRAST, bottom - top, 0)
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
    in_band = np.flatnonzero(band.any(axis=1))
    r0, r1 = (int(in_band[0]), int(in_band[-1]) + 1) if in_band.size else (0, h)
    k = max(2, int(round(RUN * W)))
    c = {
        "rows": rows,
        "rows16": rows.astype(np.int16),
        "cols": np.arange(w),
        # uint8 images: out of the band a pixel is 255 + 1 (int16), so it is never the seed;
        # the seed is searched for in the rows r0:r1 that hold the band
        "r0": r0,
        "off16": np.where(band, 0, 256).astype(np.int16)[r0:r1],
        # integer bounds for uint8 images: g <= x  <=>  g <= floor(x)
        "up_hi8": np.clip(np.floor(model.upper + TEETH), 0, 255).astype(np.uint8),
        "lo_open": bool(np.all(model.lower + TEETH_LOW >= 255)),
        "lo_hi8": np.clip(np.floor(model.lower + TEETH_LOW), 0, 255).astype(np.uint8),
        "up_keep": ((1.0 - ALPHA) * model.upper).astype(np.float32),
        "lo_keep": ((1.0 - ALPHA) * model.lower).astype(np.float32),
        "levels": np.arange(256, dtype=np.float32),
        "min_lip": np.minimum(model.upper, model.lower).astype(np.float32),
        "k": k,
        "low_rows": max(2.0, HUE_ROWS * W),
        "teeth_j": (max(2, int(round(TEETH_MIN * W))), int(round(TEETH_MAX * W))),
        "teeth_bright": (model.upper + TEETH_GAIN).astype(np.float32),
        "teeth_dark": (model.upper - TEETH_BELOW).astype(np.float32),
        "teeth_run": int(round(TEETH_RUN * W)),
    }
    if model.hue_upper is not None:
        span = np.maximum(1.0, np.minimum(model.hue_upper, model.hue_lower) - model.hue_skin)
        c["hue_lip"] = (model.hue_skin + (1.0 - HUE_FRAC) * span).astype(np.float32)
        c["hue_low"] = (model.hue_skin + HUE_SEED * span).astype(np.float32)
        c["hue_lip8"] = np.clip(np.ceil(c["hue_lip"]), 0, 255).astype(np.uint8)
        c["hue_low8"] = np.clip(np.floor(c["hue_low"]), 0, 255).astype(np.uint8)
    # uint8 images: the lip bounds per column and seed grey, g >= x  <=>  g >= ceil(x)
    # (x <= 255: a mix of the lip level and the seed's grey)
    c["t_up8"] = np.clip(np.ceil(c["up_keep"][:, None] + ALPHA * c["levels"]), 0, 255).astype(np.uint8)
    c["t_lo8"] = np.clip(np.ceil(c["lo_keep"][:, None] + ALPHA * c["levels"]), 0, 255).astype(np.uint8)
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
    rg = np.asarray(rg, np.float32)
    half = 0.5 * REST_TAKE * rg
    c.update(rg=rg, need=need.astype(np.float32), allowed=allowed, half=half,
             hole=max(1, int(round(HOLE * W))), med_k=5 if W >= 200 else 3,
             min_run=MIN_RUN * W, corner=int(round(CORNER * W)),
             bridge=int(round(BRIDGE * W)), wall=WALL * W,
             wall_near=max(1, int(round(WALL_NEAR * W))))
    model._cache[(h, w)] = c
    return c


def _run_up(lip: np.ndarray, k: int) -> np.ndarray:
    """Rows ending a run of ``k`` lip pixels going up (rows above the image count as lip);
    ``lip`` is (..., h, w)."""
    run = lip.copy()
    for j in range(1, k):
        run[..., j:, :] &= lip[..., :-j, :]
    return run


def _run_down(lip: np.ndarray, k: int) -> np.ndarray:
    """Rows starting a run of ``k`` lip pixels going down (rows below the image count as lip)."""
    run = lip.copy()
    for j in range(1, k):
        run[..., :-j, :] &= lip[..., j:, :]
    return run


def _edges(run_up: np.ndarray, run_lo: np.ndarray, seed: np.ndarray, c: dict):
    """Per column of (..., h, w) run masks: the row after the last ``run_up`` row above ``seed``
    (..., 1, w), the first ``run_lo`` row below it, and whether both exist; all (..., w)."""
    rows = c["rows16"]
    h = run_up.shape[-2]
    s = seed.astype(np.int16)
    up = run_up & (rows < s)
    lo = run_lo & (rows > s)
    r_up = np.argmax(up[..., ::-1, :], axis=-2)
    r_lo = np.argmax(lo, axis=-2)
    found = up.any(axis=-2) & lo.any(axis=-2)
    return h - r_up, r_lo, found


def _past_teeth(g: np.ndarray, top: np.ndarray, ok: np.ndarray, c: dict) -> np.ndarray:
    """Grey video: where the upper walk stopped at upper teeth as grey as the lips, the upper
    lip's inner edge is the dark line between lip and teeth further up. Within ``TEETH_MIN`` -
    ``TEETH_MAX`` W above the walk's top, the darkest row is the edge when it is at least
    ``TEETH_BELOW`` levels darker than the rest upper lip and the rows between it and the top
    (the teeth) are at least ``TEETH_GAIN`` levels brighter than the rest upper lip and
    ``TEETH_DIP`` brighter than that row, in stretches of at least ``TEETH_RUN`` W of columns
    (shorter ones are lip texture). ``top``: (n, w) first opening rows; returns the new ones."""
    n, h, w = g.shape
    j0, j1 = c["teeth_j"]
    if j1 <= j0 or not ok.any():
        return top
    js = np.arange(1, j1 + 1, dtype=np.int64)
    rows = top[:, None, :] - js[None, :, None]  # (n, j1, w): the rows above the top, upwards
    vals = np.take_along_axis(g, np.maximum(rows, 0), axis=1)
    jv = j0 - 1 + np.argmin(vals[:, j0 - 1 :], axis=1)  # (n, w): the darkest row within the range
    gv = np.take_along_axis(vals, jv[:, None], axis=1)[:, 0]
    v = top - js[jv]
    # the teeth's mean grey: the rows between that row and the top
    csum = np.cumsum(vals, axis=1, dtype=np.int32)
    band = np.take_along_axis(csum, (jv - 1)[:, None], axis=1)[:, 0] / np.maximum(1, jv)
    teeth = ok & (v >= 0) & (band >= c["teeth_bright"]) & (band - gv >= TEETH_DIP)
    teeth &= gv <= c["teeth_dark"]
    r = c["teeth_run"]
    if r > 1:
        t2 = np.zeros((n, w + 2), bool)
        t2[:, 1:-1] = teeth
        f = t2.ravel()
        a, b = _runs(f)
        short = (b - a) < r
        _clear_runs(f, a[short], b[short])
        teeth = t2[:, 1:-1]
    return np.where(teeth, v, top)


def _as_u8(images: np.ndarray) -> np.ndarray:
    a = np.asarray(images)
    if a.dtype == np.uint8:
        return a
    return np.clip(np.rint(a), 0, 255).astype(np.uint8)


def _columns(g: np.ndarray, model: LipModel, hh: np.ndarray | None):
    """:func:`lip_columns` of a stack of (n, h, w) uint8 boxes: (n, w) arrays."""
    n, h, w = g.shape
    c = _prepared(model, h, w)
    colour = hh is not None
    cols, r0, off16, k = c["cols"], c["r0"], c["off16"], c["k"]
    fr = np.arange(n)[:, None]
    dark = r0 + np.argmin(g[:, r0 : r0 + off16.shape[0]] + off16, axis=1)  # (n, w)
    m = g[fr, dark, cols]
    # the lip bounds per column and seed grey (integer: g >= x  <=>  g >= ceil(x))
    t_up = c["t_up8"][cols, m][:, None, :]
    t_lo = c["t_lo8"][cols, m][:, None, :]
    not_bright = g <= c["up_hi8"]
    lip_up = (g >= t_up) & not_bright
    lip_lo = g >= t_lo
    if not c["lo_open"]:
        lip_lo &= g <= c["lo_hi8"]
    contrast = c["min_lip"] - m  # float32
    if not colour:
        top, bottom, found = _edges(_run_up(lip_up, k), _run_down(lip_lo, k), dark[:, None, :], c)
        seed = dark
        if TEETH_DIP > 0:
            top = _past_teeth(g, top, found & (contrast >= MIN_CONTRAST), c)
    else:
        is_lip_hue = hh >= c["hue_lip8"]  # normalised hue (hue - skin) / (lip - skin) >= 1 - HUE_FRAC
        lip_up &= is_lip_hue
        lip_lo &= is_lip_hue
        # where the darkest pixel has no lip on both sides (a shadow under the lower lip), the
        # least red pixel of the band (teeth, a grey inner mouth) is the seed
        # and a lip is any run of lip-red pixels not brighter than the lips (lit from above,
        # lips can be darker than their rest level around bright teeth); both walks at once
        seed2 = r0 + np.argmin(hh[:, r0 : r0 + off16.shape[0]] + off16, axis=1)
        seeds = np.empty((2, n, 1, w), np.int64)
        seeds[0, :, 0], seeds[1, :, 0] = dark, seed2
        both_up = np.empty((2, n, h, w), bool)
        both_up[0] = lip_up
        np.logical_and(is_lip_hue, not_bright, out=both_up[1])
        both_lo = np.empty((2, n, h, w), bool)
        both_lo[0], both_lo[1] = lip_lo, is_lip_hue
        tops, bottoms, founds = _edges(_run_up(both_up, k), _run_down(both_lo, k), seeds, c)
        found = founds[0]
        second = founds[1] & ~found
        top = np.where(second, tops[1], tops[0])
        bottom = np.where(second, bottoms[1], bottoms[0])
        seed = np.where(second, seed2, dark)
        found = found | second
    top = np.where(found, top, seed)
    bottom = np.where(found, bottom, seed)
    if colour:
        # teeth or a grey inner mouth between the lips (hue well below the lips') make the column
        # open even where nothing in it is darker than the lips
        cum = np.zeros((n, h + 1, w), np.int32)
        np.cumsum(hh <= c["hue_low8"], axis=1, out=cum[:, 1:])
        n_low = cum[fr, bottom, cols] - cum[fr, top, cols]  # a thin white strand is not teeth
        contrast = np.maximum(contrast, np.where(n_low >= c["low_rows"], MIN_CONTRAST, 0.0))
    contrast = np.where(found, contrast, 0.0)
    return top.astype(np.int64), bottom.astype(np.int64), contrast


def _stack(grey: np.ndarray, model: LipModel, hue: np.ndarray | None):
    g = np.asarray(grey)
    if g.ndim not in (2, 3) or min(g.shape[-2:]) < 2:
        raise AnalysisError(f"a lip image must be (h, w) grey (or a stack (n, h, w)), not shape {g.shape}")
    if g.shape[-1] != model.line.shape[0]:
        raise AnalysisError(f"lip model is for {model.line.shape[0]} columns, the image has {g.shape[-1]}")
    one = g.ndim == 2
    g = _as_u8(g[None] if one else g)
    hh = None
    if hue is not None and model.hue_upper is not None:
        hh = _as_u8(np.asarray(hue))
        hh = hh[None] if hh.ndim == 2 else hh
        if hh.shape != g.shape:
            raise AnalysisError(f"hue images {hh.shape} do not match the grey ones {g.shape}")
    return g, hh, one


def lip_columns(grey: np.ndarray, model: LipModel, hue: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column of a (h, w) blurred grey box: the inner edges ``top``, ``bottom`` (rows; the
    opening is rows ``top .. bottom - 1``) and the contrast ``min(upper, lower) - seed grey``;
    all (w,). A column in which no lip is found above or below the seed within the box has
    ``top = bottom = seed`` and contrast 0 (closed). Before the rest gap is subtracted (see :func:`lip_mask`).
    A stack of boxes (n, h, w) gives (n, w) arrays (the same numbers, faster per box). Images are
    grey levels 0-255 (others are rounded to them)."""
    g, hh, one = _stack(grey, model, hue)
    top, bottom, contrast = _columns(g, model, hh)
    return (top[0], bottom[0], contrast[0]) if one else (top, bottom, contrast)


def _runs(flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and ends (exclusive) of the runs of True in a 1-d bool array."""
    f = np.zeros(flags.shape[0] + 2, bool)
    f[1:-1] = flags
    edges = np.flatnonzero(f[1:] != f[:-1])
    return edges[::2], edges[1::2]


def _clear_runs(flags: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    """Set ``flags[a[i]:b[i]]`` False for every i (disjoint runs), in place."""
    if a.size:
        d = np.zeros(flags.shape[0] + 1, np.int8)
        d[a] = 1
        d[b] -= 1
        flags &= np.cumsum(d[:-1]) == 0


def _median_rows(x: np.ndarray, k: int) -> np.ndarray:
    """Median over ``k`` neighbouring columns of each row of (n, w), edges replicated (as
    ``cv2.medianBlur`` of a one-row image)."""
    r = k // 2
    p = np.concatenate([np.repeat(x[:, :1], r, axis=1), x, np.repeat(x[:, -1:], r, axis=1)], axis=1)
    w = x.shape[1]
    return np.sort(np.stack([p[:, i : i + w] for i in range(k)]), axis=0)[r]


def _corner_envelope(t: np.ndarray, b: np.ndarray, is_open: np.ndarray, e: int):
    """Within ``e`` columns of either side of the box (the corners) an opening is the tapering
    end of the one further in: open there only where the columns from ``e`` columns in to it are
    all open, and tapering: walking outwards its top never rises and its bottom never falls (each
    edge held at the lowest top / highest bottom of the columns between it and ``e`` columns in),
    as the lips' inner edges converge on the corner. A seed in the shadow beside a corner, or a
    walk that runs off into the cheek or up a lip's outer border, makes a blob or a spur there
    that would set the opening's height. (Before, the edges were held only within the extremes
    of the columns further in, which let an edge climb step by step towards the corner.)"""
    n, w = t.shape
    if e < 1 or 2 * e + 2 > w:
        return t, b, is_open
    t, b, is_open = t.copy(), b.copy(), is_open.copy()
    for sl in (slice(e, None, -1), slice(w - 1 - e, w)):  # from the zone's inner end outwards
        op = np.logical_and.accumulate(is_open[:, sl], axis=1)
        t[:, sl] = np.maximum.accumulate(t[:, sl], axis=1)
        b[:, sl] = np.maximum(np.minimum.accumulate(b[:, sl], axis=1), t[:, sl] + 1)
        is_open[:, sl] = op
    return t, b, is_open


def _bridge_walls(is_open, top, bottom, gap, dark, hh, n, w1, c):
    """Closed stretches of at most ``BRIDGE`` W between two open columns that both stand at
    least ``WALL`` W open (abrupt walls, not lips tapering to touch) are opened, their edges
    interpolated linearly between the two walls, where every column of the stretch shows
    something other than lip between those edges: a seed ``MIN_CONTRAST`` darker than the lips
    (grey: the dark line between upper and lower teeth), or on colour video that or at least
    ``HUE_ROWS`` W of teeth-hued pixels; lips touching are lip throughout. ``is_open``: the flat
    (n (w + 1) + 1,) columns with separators (changed in place); ``top``, ``bottom``, ``gap``,
    ``dark``: (n, w); ``hh``: (n, h, w) hue boxes or None. Returns the new ``top``, ``bottom``."""
    a, b = _runs(~is_open)
    end = is_open.shape[0] - 1
    ok = (a % w1 != 0) & (b % w1 != 0) & (b < end) & (a // w1 == b // w1)
    ok &= (b - a) <= c["bridge"]
    if not ok.any():
        return top, bottom
    a, b = a[ok], b[ok]
    fr, ca, cb = a // w1, a % w1 - 2, b % w1 - 1  # frame, wall columns left and right (in (n, w))
    m = c["wall_near"]
    w = gap.shape[1]
    # each wall: the most open column within ``WALL_NEAR`` W of the stretch (the columns right
    # next to it may be the weakly open ones of the hysteresis)
    xl = np.clip(ca[:, None] - np.arange(m), 0, w - 1)
    xr = np.clip(cb[:, None] + np.arange(m), 0, w - 1)
    gl, gr = gap[fr[:, None], xl], gap[fr[:, None], xr]
    jl, jr = np.argmax(gl, axis=1), np.argmax(gr, axis=1)
    k = np.arange(len(fr))
    walls = np.minimum(gl[k, jl], gr[k, jr]) >= c["wall"]
    if not walls.any():
        return top, bottom
    top = np.array(top, np.float32)  # copies: the callers' arrays stay as they were
    bottom = np.array(bottom, np.float32)
    for f, x0, x1 in zip(fr[walls], xl[k, jl][walls], xr[k, jr][walls]):
        u = np.arange(1, x1 - x0, dtype=np.float32) / (x1 - x0)
        tt = top[f, x0] + u * (top[f, x1] - top[f, x0])
        bb = bottom[f, x0] + u * (bottom[f, x1] - bottom[f, x0])
        seen = dark[f, x0 + 1 : x1]
        if hh is not None and not seen.all():
            rows = c["rows"]
            inside = (rows >= tt[None, :]) & (rows < bb[None, :])
            low = (hh[f][:, x0 + 1 : x1] <= c["hue_low8"][x0 + 1 : x1]) & inside
            seen = seen | (low.sum(axis=0) >= c["low_rows"])
        if not seen.all():
            continue
        top[f, x0 + 1 : x1] = tt
        bottom[f, x0 + 1 : x1] = bb
        i0 = f * w1 + x0 + 2  # the flat index of column x0 + 1
        is_open[i0 : i0 + (x1 - x0 - 1)] = True
    return top, bottom


def lip_mask(grey: np.ndarray, model: LipModel, hue: np.ndarray | None = None) -> np.ndarray:
    """The opening between the lips: (h, w) uint8, 255 inside (module rule); a stack (n, h, w) of
    boxes gives (n, h, w) masks (the same, faster per box)."""
    g, hh, one = _stack(grey, model, hue)
    top, bottom, contrast = _columns(g, model, hh)
    n, h, w = g.shape
    c = _prepared(model, h, w)
    out = np.zeros((n, h, w), np.uint8)
    gap = bottom - top - c["rg"]
    contrasted = contrast >= MIN_CONTRAST
    strong = contrasted & (gap >= c["need"]) & c["allowed"]
    if not strong.any():
        return out[0] if one else out
    # the frames' columns in one row, each frame after a separator column (never open)
    w1 = w + 1
    flat = np.zeros((n, w1), bool)
    flat[:, 1:] = strong
    sf = np.append(flat.ravel(), False)
    if MIN_RUN > 0:
        # clearly open stretches narrower than MIN_RUN W, or much taller than wide, are noise
        # (stubble, a speck of shadow)
        gf = np.full((n, w1), -np.inf)
        gf[:, 1:] = np.where(strong, gap, -np.inf)
        a, b = _runs(sf)
        tallest = np.maximum.reduceat(np.append(gf.ravel(), -np.inf), a)  # over each stretch (to the next)
        bad = ((b - a) < c["min_run"]) | ((b - a) < TALL * tallest)
        _clear_runs(sf, a[bad], b[bad])
        if not sf.any():
            return out[0] if one else out
    # hysteresis: an opening runs on sideways while the lips are still parted beyond the rest gap
    # (its tapering ends, towards the corners), from the columns that are clearly open; weak
    # stretches with no clearly open column in them are not open (clearly open columns are weak too)
    flat[:, 1:] = contrasted & (gap >= WEAK_GAP)
    is_open = np.append(flat.ravel(), False) | sf
    a, b = _runs(is_open)
    has = np.logical_or.reduceat(sf, a)
    _clear_runs(is_open, a[~has], b[~has])
    # a closed column or two inside an opening is the walk stopping at a render edge or
    # codec noise, not lips touching: filled (closed stretches that reach a side of the box hold
    # a separator column)
    a, b = _runs(~is_open)
    fill = (a % w1 != 0) & (a // w1 == (b - 1) // w1) & (b - a <= c["hole"])
    if fill.any():
        d = np.zeros(is_open.shape[0] + 1, np.int8)
        d[a[fill]] = 1
        d[b[fill]] -= 1
        is_open |= np.cumsum(d[:-1]) > 0
    if BRIDGE > 0:
        top, bottom = _bridge_walls(is_open, top, bottom, gap, contrasted, hh, n, w1, c)
    is_open = is_open[:-1].reshape(n, w1)[:, 1:]
    # the opening's rows: REST_TAKE of the rest gap is taken off, half from each edge (the whole
    # of it decides open or closed; taking all of it off the height biases heights by -0.02 W on
    # the tal80dlc labels, half of it by 0.00); the edges median-filtered across columns
    half = c["half"]
    t = np.ceil(top + half)
    b = np.floor(bottom - half)
    b = np.maximum(b, t + 1)  # an open column is at least a pixel high
    if CORNER > 0:
        t, b, is_open = _corner_envelope(t, b, is_open, c["corner"])
    k = c["med_k"]
    if w >= k:
        t = np.rint(_median_rows(t.astype(np.float32), k))
        b = np.rint(_median_rows(b.astype(np.float32), k))
    rows = c["rows"]
    inside = (rows >= t[:, None, :]) & (rows < b[:, None, :]) & is_open[:, None, :]
    np.multiply(inside, np.uint8(255), out=out)
    return out[0] if one else out
