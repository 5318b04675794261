"""``--box auto``: find the mouth corners without a hand-drawn box, offline.

Two ways to find the mouth, both ending in the same *mouth-line* detector:

* **Whole face** (``method="face"``): OpenCV's frontal-face Haar cascade (shipped with
  opencv-contrib) finds the face; the mouth is searched in its lower part (rows 0.6-1.0 of the
  face box, columns 0.15-0.85), with a prior on the row (0.8 of the face height).
* **Close-up** (``method="lips"``): when no frontal face is found anywhere in the scanned frames
  (the paper's set-up, the TaL lip camera, rendered mouths) the whole frame is searched.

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
labellers mark the corners), moving an end inwards by at most ``END_IN`` expected widths.
tal80dlc, auto box width against the labelled corner distance on rest frames, 20 clips: 14
within 5 %, median 3.7 %, max 25 % (the fraction of the centre alone: 3, 12 %, 28 %); the
constants were chosen over all 20 clips together (with ``END_IN`` at 0.06: 15 within 5 %, but the
TaL close-up's box 179 px wide, and its rest frame 126, a borderline closing frame, open).

Rest frames. Up to ``SAMPLES`` frames spread over the first ``SCAN_S`` seconds are examined. The
mouth is taken at rest in the frames whose box is least dark (highest dark level, see
:mod:`analysis.threshold`) -- the more closed half, at most 9, and within 30 % of the observed
range of dark levels from the least dark frame -- and the corners and row are the
medians over those frames. The face route measures the dark level in the median box of all the
frames' lines. The close-up route measures it in one region holding every frame's line (leftmost
to rightmost corner, above the highest and below the lowest line), then keeps the frames whose
line lies within a quarter width of the rest frames' median line: on a short clip whose mouth is
wide open in most frames, the majority line is the open cavity's, and a box or a consistency
check built on it would take open frames as the rest. The frames used are reported. For a file in which no face is found in
the first seconds, the rest of the file (up to ``SCAN_MAX_S``) is scanned for a face before the
close-up search is tried on the first frames.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ._errors import AnalysisError
from .presence import box_colour
from .roi import Box, box_from_corners
from .threshold import dark_level
from .video import Frame, is_path, iter_frames

__all__ = ["AutoBox", "MouthLine", "find_mouth_line", "find_face", "find_mouth_box", "auto_box"]

SCAN_S = 3.0
SCAN_FRAMES = 180
SCAN_MAX_S = 30.0
SAMPLES = 12
EDGE_FRACTION = 0.6
THIN_EDGE_FRACTION = 0.7
MIN_FACE = 0.2
EDGE_ROWS = 0.1
END_FLOOR = 0.35
END_REACH = 0.8
END_SLOPE = 1.5 / 40
END_NEAR = 1 / 8
END_FRAC = 0.8
END_SIDE = True
END_IN = 0.04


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


_CASCADE: cv2.CascadeClassifier | None = None


def _cascade() -> cv2.CascadeClassifier:
    global _CASCADE
    if _CASCADE is None:
        path = os.path.join(cv2.data.haarcascades, "haarcascade_frontalface_default.xml")
        c = cv2.CascadeClassifier(path)
        if c.empty():
            raise AnalysisError(f"cannot load OpenCV's face cascade {path}")
        _CASCADE = c
    return _CASCADE


def find_face(grey: np.ndarray) -> tuple[int, int, int, int] | None:
    """The largest frontal face (x, y, w, h) in a grey frame, at least 0.2 of its shorter side."""
    h, w = grey.shape
    s = min(1.0, 480.0 / w)
    small = cv2.resize(grey, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s < 1 else grey
    side = int(MIN_FACE * min(small.shape))
    faces = _cascade().detectMultiScale(small, scaleFactor=1.1, minNeighbors=5, minSize=(side, side))
    if len(faces) == 0:
        return None
    fx, fy, fw, fh = max((tuple(f) for f in faces), key=lambda f: f[2] * f[3])
    return (int(fx / s), int(fy / s), int(fw / s), int(fh / s))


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
    band = resp[max(0, r - half) : r + half + 1].max(axis=0)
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
    # inwards by at most END_IN expected widths (a weak end of the line is not its corner)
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


def _face_line(grey: np.ndarray, face: tuple[int, int, int, int]) -> MouthLine | None:
    fx, fy, fw, fh = face
    H, W = grey.shape
    x0, x1 = max(0, int(fx + 0.15 * fw)), min(W, int(fx + 0.85 * fw))
    y0, y1 = max(0, int(fy + 0.6 * fh)), min(H, int(fy + 1.0 * fh))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    line = find_mouth_line(
        grey[y0:y1, x0:x1],
        0.35 * fw,
        centre_x=fx + 0.5 * fw - x0,
        row_prior=(fy + 0.8 * fh - y0, 0.07 * fh),
    )
    if line is None or line.width < 0.12 * fw:
        return None
    return MouthLine(line.x_left + x0, line.x_right + x0, line.y + y0, line.contrast)


def _lips_line(grey: np.ndarray) -> MouthLine | None:
    H, W = grey.shape
    line = find_mouth_line(grey, 0.6 * W, row_prior=(H / 2.0, 0.25 * H), thin=True, corners=True)
    if line is None or line.width < 0.2 * W:
        return None
    return line


def _rest(level: np.ndarray) -> list[int]:
    """Indices of the rest frames from per-frame dark levels (higher = more closed): the more
    closed half, at most 9, and no more than 30 % of the observed range below the most closed."""
    order = np.argsort(-level, kind="stable")
    n_rest = int(min(9, max(1, (len(level) + 1) // 2)))
    near = level >= level.max() - 0.3 * (level.max() - level.min())
    return sorted(i for i in order[:n_rest].tolist() if near[i]) or [int(order[0])]


def _choose(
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
    rest = _rest(np.asarray(level))
    l, r, y = np.median(lines[rest], axis=0)
    return box_from_corners(l, r, y, W, H), tuple(int(found[i][0]) for i in rest)


def _closedness(found: Sequence[tuple[int, np.ndarray, MouthLine]], shape: tuple[int, int]) -> np.ndarray:
    """Per-frame dark level in one region that holds every candidate mouth line (from the leftmost
    to the rightmost corner, 0.35 w above the highest line to 0.55 w below the lowest): an opening
    darkens its frame wherever it is, whichever lines the majority of the frames show."""
    H, W = shape
    lines = np.array([[ln.x_left, ln.x_right, ln.y] for _, _, ln in found])
    x0, x1 = max(0, int(round(lines[:, 0].min()))), min(W, int(round(lines[:, 1].max())))
    w = max(4, x1 - x0)
    y0 = max(0, int(round(lines[:, 2].min() - 0.35 * w)))
    y1 = min(H, int(round(lines[:, 2].max() + 0.55 * w)))
    region = Box(min(x0, max(0, W - w)), y0, min(w, W), max(2, y1 - y0))
    k = max(1.0, 5e-4 * region.w * region.w)
    return np.array([dark_level(region.crop(g), k) for _, g, _ in found])


def _prepared(frames: Iterable[Frame]) -> list[tuple[int, np.ndarray, np.ndarray]]:
    return [(f.index, f.image, cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY)) for f in frames]


def _colour(box: Box, frames, used: tuple[int, ...]) -> tuple[float, float, float]:
    images = {i: img for i, img, _ in frames}
    c = np.median(np.array([box_colour(box.crop(images[i])) for i in used]), axis=0)
    return (float(c[0]), float(c[1]), float(c[2]))


def _face_route(frames) -> AutoBox | None:
    """Face, then mouth line, on each frame; taken if >= 2 frames and a third of them agree."""
    if not frames:
        return None
    with_face = []
    face_boxes = []
    for i, _, g in frames:
        face = find_face(g)
        if face is None:
            continue
        line = _face_line(g, face)
        if line is not None:
            with_face.append((i, g, line))
            face_boxes.append(face)
    if len(with_face) < max(2, len(frames) // 3):
        return None
    box, used = _choose(with_face, frames[0][2].shape)
    face = tuple(int(v) for v in np.median(np.array(face_boxes), axis=0))
    return AutoBox(box, "face", used, len(frames), face, _colour(box, frames, used))


def _lips_route(frames) -> AutoBox | None:
    """Mouth line of a close-up on each frame; taken if a third of the frames show one."""
    if not frames:
        return None
    lips = [(i, g, ln) for i, _, g in frames if (ln := _lips_line(g)) is not None]
    if len(lips) < max(1, len(frames) // 3):
        return None
    # Closedness first, in a region common to all candidates: once the mouth is wide open for most
    # of a short clip, the majority (median) line is the open cavity's, not the lips' at rest.
    shape = frames[0][2].shape
    level = _closedness(lips, shape)
    lines = np.array([[ln.x_left, ln.x_right, ln.y] for _, _, ln in lips])
    # a close-up mouth stays put: drop frames whose line is far from the rest frames' median one
    med = np.median(lines[_rest(level)], axis=0)
    tol = 0.25 * (med[1] - med[0])
    keep = [j for j, (l, r, y) in enumerate(lines)
            if abs(l - med[0]) < tol and abs(r - med[1]) < tol and abs(y - med[2]) < tol]
    if not keep:
        return None
    box, used = _choose([lips[j] for j in keep], shape, level[keep])
    return AutoBox(box, "lips", used, len(frames), None, _colour(box, frames, used))


def find_mouth_box(frames: Iterable[Frame]) -> AutoBox | None:
    """The auto box from a (bounded) set of frames, or None if no mouth is found in them:
    the face route if at least 2 frames and a third of them show a face with a mouth line,
    else the close-up route."""
    prepared = _prepared(frames)
    return _face_route(prepared) or _lips_route(prepared)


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
    head = _prepared(frames)
    found = _face_route(head)
    if found is None and is_path(source):
        rest = (f for f in iter_frames(source) if f.t > SCAN_S or f.index >= SCAN_FRAMES)
        found = _face_route(_prepared(sample_frames(rest, 2 * SAMPLES, SCAN_MAX_S, 10**9)))
    if found is None:
        found = _lips_route(head)
    if found is None:
        last = frames[-1].index if frames else 0
        raise AnalysisError(
            f"--box auto found no mouth (no frontal face with a mouth line, and no mouth line of a "
            f"lip close-up in frames 0-{last}); give the box by hand: --box x,y,w,h"
        )
    return found
