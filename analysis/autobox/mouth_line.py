"""The mouth-line detector that both routes of ``--box auto`` end in (:func:`find_mouth_line`).

Mouth line. At rest the lips meet along a thin, dark, roughly horizontal line whose ends are the
mouth corners. In the grey image (blurred a little) a morphological *black-hat* with a vertical
line element about 0.15 expected mouth widths long responds to dark structures thinner than that
in y, whatever the skin, lip or lighting level. The row with the strongest response across the
expected mouth centre (times the row prior), not within ``EDGE_ROWS`` expected widths of the
image's top or bottom (a jaw against a dark background, cut by the frame's bottom edge, is a step
the black-hat takes for a line: on the tal80dlc close-ups it gave 320 px boxes on the chin), is
the mouth line; along a band around it, the
columns whose response exceeds ``EDGE_FRACTION`` of the central response, followed from the
centre outwards across gaps of up to 1/25 of the expected mouth width, end at the corners.
Close-ups are also searched, at full resolution, for a line only a few pixels thick and of either
polarity (a rendered slit: the simulator draws a light saliva film between the closed lips and
dark gaps at the corners), with ``THIN_EDGE_FRACTION``; the longer of the two lines is kept.
On the simulator's render at rest (``jaxlips.render``, mouths of 200-800 px) this finds the
natural box within 1 % of its width; on drawn renders with a dark slit within 3.5 %.

Corners of a close-up (``_corners``). A fraction of the centre's response cuts a line short
where one side of the mouth is lit more weakly, and lets it run on where the crease continues
into the cheek. So the close-up route places each end from the response's own shape: within the
stretch that stays above ``END_FLOOR`` of the centre's, the steepest rise (fall) of the response
outside where it first reaches ``END_REACH`` of that side's highest, then inwards to ``END_FRAC``
of the highest response within ``END_NEAR`` widths (where the lips meet, as the tal80dlc
labellers mark the corners), moving an end inwards by at most ``END_IN`` expected widths. Columns where the band's strongest
row is off the line's own course (more than ``RIDGE_TOL`` expected widths from the median row over
``RIDGE_WIN`` widths) count as no line there: along the lips the darkest row moves smoothly, in
texture beside the mouth (the dark gaps between a beard's hairs) it jumps about, and without this
the line ran on through a beard to the frame's side (tal80dlc 052, closed frames 27-295 px).
tal80dlc, auto box width against the labelled corner distance on rest frames, 20 clips: 15
within 5 %, median 3.8 %, max 18 % (before the texture rule and the rest frames' central region,
see :mod:`.closeup`: 14, 3.7 %, 25 %; the fraction of the centre alone: 3, 12 %, 28 %); the
constants were chosen over all 20 clips together. Without ``END_IN`` the ends sit closer to the
labellers' corners (on the 36 labelled closed frames the left end's median error -3.4 -> -0.7 px;
box widths 17 within 5 %, median 2.8 %, max 10 %), but an open mouth's end then jumps to a strong
inner edge (tal80dlc 082, 75 -> 131 px), and the lips method's heights with that box get worse
(tal80dlc p90 0.089 -> 0.101).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import median_filter

from .common import MouthLine

__all__ = ["find_mouth_line"]

EDGE_FRACTION = 0.6
THIN_EDGE_FRACTION = 0.7
EDGE_ROWS = 0.1
END_FLOOR = 0.35
END_REACH = 0.8
END_SLOPE = 1.5 / 40
END_NEAR = 1 / 8
END_FRAC = 0.8
END_SIDE = True
END_IN = 0.04
RIDGE_TOL = 1 / 60
RIDGE_WIN = 1 / 20


def _trace(
    resp: np.ndarray, ew: float, cx: float, half: int, prior: np.ndarray | None,
    edge: float = 0.6,
) -> tuple[float, float, float, float] | None:
    """Row and extent (left, right+1, row+0.5, contrast) of the strongest horizontal line in a
    line-response map ``resp`` (h, w) float32, followed from column ``cx`` outwards."""
    hh, ww = resp.shape
    c0, c1 = int(max(0, cx - ew / 4)), int(min(ww, cx + ew / 4 + 1))
    if c1 - c0 < 3:
        return None
    prof = resp[:, c0:c1].sum(axis=1)
    if prior is not None:
        prof = prof * prior
    r = int(np.argmax(prof))
    band = resp[max(0, r - half) : r + half + 1].max(axis=0)
    k = max(1, int(round(ew / 40)))
    band = np.convolve(band, np.ones(k) / k, mode="same")
    centre = band[int(max(0, cx - ew / 6)) : int(min(ww, cx + ew / 6 + 1))]
    if centre.size == 0:
        return None
    ref = float(np.median(centre))
    if ref < 3.0:  # no line at all
        return None
    on = band > edge * ref
    gap = max(1, int(round(ew / 25)))
    start = int(round(cx))
    if not on[min(start, ww - 1)]:
        idx = np.nonzero(on)[0]
        if idx.size == 0:
            return None
        start = int(idx[np.argmin(np.abs(idx - cx))])
    left, right = _walk(on, start, gap)
    return float(left), float(right + 1), r + 0.5, ref


def _walk(on: np.ndarray, start: int, gap: int) -> tuple[int, int]:
    """The run of ``on`` around ``start``, across gaps of up to ``gap`` columns: (left, right)."""
    ww = on.shape[0]
    left = right = start
    i = start
    while i > 0:
        j = i - 1
        while j >= 0 and not on[j] and i - j <= gap:
            j -= 1
        if j < 0 or not on[j]:
            break
        left = i = j
    i = start
    while i < ww - 1:
        j = i + 1
        while j < ww and not on[j] and j - i <= gap:
            j += 1
        if j >= ww or not on[j]:
            break
        right = i = j
    return left, right


def _corners(resp: np.ndarray, found: tuple[float, float, float, float], ew: float, cx: float,
             half: int) -> tuple[float, float, float, float]:
    """Close-ups: the line's ends from the shape of its response rather than a fraction of the
    centre's (a mouth lit from one side has a weak half; a crease runs on into the cheek).

    Along the band of the line: the extent where the response stays above ``END_FLOOR`` of the
    centre's; at each end, between that extent and where the response first reaches
    ``END_REACH`` of the centre's, the steepest rise (fall) over ``END_SLOPE`` expected widths;
    from there inwards, the first column at ``END_FRAC`` of the highest response within
    ``END_NEAR`` widths: the corner (where the lips meet, as a labeller marks it)."""
    hh, ww = resp.shape
    r = int(found[2] - 0.5)
    sub = resp[max(0, r - half) : r + half + 1]
    band = sub.max(axis=0)
    # a line's darkest row moves smoothly along it; in texture (a beard's hairs) it jumps about
    row = np.argmax(sub, axis=0).astype(np.float32)
    win = max(3, int(round(RIDGE_WIN * ew)) | 1)
    band = np.where(np.abs(row - median_filter(row, size=win, mode="nearest")) <= RIDGE_TOL * ew,
                    band, 0.0)
    k = max(1, int(round(ew / 40)))
    band = np.convolve(band, np.ones(k) / k, mode="same")
    ref = found[3]
    start = int(np.clip(round(cx), 0, ww - 1))
    if not band[start] > END_FLOOR * ref:
        return found
    lo_l, lo_r = _walk(band > END_FLOOR * ref, start, max(1, int(round(ew / 25))))
    s = max(1, int(round(END_SLOPE * ew)))
    if ww <= 2 * s:
        return found
    d = np.zeros(ww)
    d[s:-s] = band[2 * s :] - band[: -2 * s]
    side = band[lo_l : start + 1]
    hi = np.flatnonzero(side >= END_REACH * (side.max() if END_SIDE else ref))
    a1 = lo_l + (int(hi[0]) if hi.size else start - lo_l)
    left = lo_l + int(np.argmax(d[lo_l : a1 + 1]))
    side = band[start : lo_r + 1][::-1]
    hi = np.flatnonzero(side >= END_REACH * (side.max() if END_SIDE else ref))
    b0 = lo_r - (int(hi[0]) if hi.size else lo_r - start)
    right = b0 + int(np.argmin(d[b0 : lo_r + 1]))
    m = max(2, int(round(END_NEAR * ew)))
    seg = band[left : left + m]
    left += int(np.flatnonzero(seg >= END_FRAC * seg.max())[0])
    a = max(0, right - m + 1)
    seg = band[a : right + 1]
    right = a + int(np.flatnonzero(seg >= END_FRAC * seg.max())[-1])
    # inwards by at most END_IN expected widths (a weak end of the line is not its corner; an open
    # mouth's strong inner edge is not its corner either)
    left = min(left, int(found[0] + END_IN * ew))
    right = max(right, int(found[1] - 1 - END_IN * ew))
    if right <= left:
        return found
    return float(left), float(right + 1), found[2], found[3]


def _row_prior(hh: int, row_prior: tuple[float, float] | None, s: float) -> np.ndarray | None:
    if row_prior is None:
        return None
    rows = np.arange(hh, dtype=np.float32)
    return np.exp(-0.5 * ((rows - row_prior[0] * s) / max(row_prior[1] * s, 1.0)) ** 2)


def _clear_edges(resp: np.ndarray, m: int) -> np.ndarray:
    """The line response without its top and bottom ``m`` rows: a mouth line has lips above and
    below it, so a dark edge along the frame's border (a jaw against a dark background, cut by
    the frame) is not one."""
    if resp.shape[0] > 2 * m + 2:
        resp[:m] = 0
        resp[-m:] = 0
    return resp


def find_mouth_line(
    grey: np.ndarray,
    expected_width: float,
    *,
    centre_x: float | None = None,
    row_prior: tuple[float, float] | None = None,
    thin: bool = False,
    corners: bool = False,
) -> MouthLine | None:
    """The mouth line in a grey image (H, W) uint8, or None (see the module docstring).

    ``expected_width``: rough mouth width in px (sets the element sizes); ``centre_x``: expected
    mouth centre column (default the image centre); ``row_prior``: (row, sigma) in px of a
    Gaussian prior on the line's row (default none). ``thin``: also look, at full resolution, for
    a line only a few pixels thick, dark or light (a rendered slit, or a saliva film between
    closed lips), and keep whichever line is longer. ``corners``: the ends from the shape of the
    response (:func:`_corners`, close-ups) instead of a fraction of its centre.
    """
    h, w = grey.shape
    s = min(1.0, 200.0 / max(expected_width, 1.0))  # analyse at <= 200 px per mouth width
    g = cv2.resize(grey, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s < 1 else grey
    ew = expected_width * s
    cx = (w / 2.0 if centre_x is None else centre_x) * s
    g = cv2.GaussianBlur(g, (0, 0), max(0.7, ew / 300.0))
    ln = max(5, int(round(0.15 * ew)) | 1)
    bh = cv2.morphologyEx(g, cv2.MORPH_BLACKHAT, cv2.getStructuringElement(cv2.MORPH_RECT, (1, ln)))
    bh = _clear_edges(bh.astype(np.float32), max(2, int(round(EDGE_ROWS * ew))))
    found = _trace(bh, ew, cx, max(1, ln // 2), _row_prior(g.shape[0], row_prior, s),
                   EDGE_FRACTION)
    if corners and found is not None:
        found = _corners(bh, found, ew, cx, max(1, ln // 2))
    best = None if found is None else (found[0] / s, found[1] / s, found[2] / s, found[3])
    if thin:
        se = cv2.getStructuringElement(cv2.MORPH_RECT, (1, 5))
        resp = np.maximum(
            cv2.morphologyEx(grey, cv2.MORPH_BLACKHAT, se), cv2.morphologyEx(grey, cv2.MORPH_TOPHAT, se)
        )
        run = max(3, int(round(expected_width / 40)))  # keep horizontal runs only
        resp = cv2.morphologyEx(resp, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_RECT, (run, 1)))
        cx1 = w / 2.0 if centre_x is None else centre_x
        resp = _clear_edges(resp.astype(np.float32), max(2, int(round(EDGE_ROWS * expected_width))))
        fine = _trace(resp, expected_width, cx1, 2, _row_prior(h, row_prior, 1.0),
                      THIN_EDGE_FRACTION)
        if corners and fine is not None:
            fine = _corners(resp, fine, expected_width, cx1, 2)
        if fine is not None and (best is None or fine[1] - fine[0] > best[1] - best[0]):
            best = fine
    if best is None:
        return None
    return MouthLine(best[0], best[1], best[2], best[3])
