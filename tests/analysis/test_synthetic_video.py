"""Synthetic mouths drawn with OpenCV, with known geometry: the analysis must measure them.

Ground truth is the drawn pixel set (no anti-aliasing), so "area" is its pixel count and
"width"/"height" its extent in pixels; metrics are compared after multiplying back by the mouth
width W (the box width).
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from analysis import AnalysisError, extract
from analysis.segment import make_segmentation, median_kernel
from analysis.roi import Box

SKIN = (150, 175, 215)  # BGR; grey ~184, HSV saturation ~77 (not teeth)
LIP = (90, 80, 190)  # grey ~114
CAVITY = (25, 20, 40)  # grey ~24
TONGUE = (120, 120, 205)  # grey ~148
TEETH = (235, 240, 245)  # grey 240, saturation ~10
THR = 80


def scene(w: int) -> tuple[np.ndarray, Box]:
    """A frame with a mouth of width ``w`` (box = corners), lips drawn, no opening yet."""
    h_box = int(round(0.9 * w))
    pad = max(10, w // 10)
    img = np.empty((h_box + 2 * pad, w + 2 * pad, 3), np.uint8)
    img[:] = SKIN
    box = Box(pad, pad, w, h_box)
    cx, cy = pad + w // 2, pad + int(0.4 * w)
    cv2.ellipse(img, (cx, cy), (w // 2 - 1, max(3, int(0.2 * w))), 0, 0, 360, LIP, -1, cv2.LINE_8)
    return img, box


def centre(box: Box) -> tuple[int, int]:
    return box.x + box.w // 2, box.y + int(0.4 * box.w)


def draw(img: np.ndarray, fn, colour) -> np.ndarray:
    """Apply a drawing ``fn(canvas, colour)`` to img and return the mask of what it painted."""
    mask = np.zeros(img.shape[:2], np.uint8)
    fn(mask, 255)
    img[mask > 0] = colour
    return mask > 0


def extent(mask: np.ndarray) -> tuple[int, int, int]:
    ys, xs = np.nonzero(mask)
    return int(mask.sum()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)


def run(img: np.ndarray, box: Box, **kw):
    """The paper's threshold method on one drawn frame (the lips method needs rest frames: see
    test_inner_lip.py)."""
    kw.setdefault("method", "threshold")
    kw.setdefault("threshold", THR)
    kw.setdefault("work_width", None)
    return extract([img], box=box, **kw)


SIZES = [60, 120, 200, 400, 800]


@pytest.mark.parametrize("w", SIZES)
def test_one_ellipse(w):
    img, box = scene(w)
    cx, cy = centre(box)
    m = draw(img, lambda c, v: cv2.ellipse(c, (cx, cy), (int(0.3 * w), max(6, int(0.1 * w))), 0, 0, 360, v, -1), CAVITY)
    area, width, height = extent(m)
    c = run(img, box)
    assert c.count.tolist() == [1]
    assert c.area[0] * w * w == pytest.approx(area, rel=0.02)
    assert abs(c.width[0] * w - width) <= 1
    assert abs(c.height[0] * w - height) <= 1
    # the centroid is the ellipse's centre (box coordinates, units of W)
    op = c.openings[0][0]
    assert op[3] * w == pytest.approx(cx - box.x + 0.5, abs=0.6)
    assert op[4] * w == pytest.approx(cy - box.y + 0.5, abs=0.6)


@pytest.mark.parametrize("w", SIZES)
def test_two_separate_openings(w):
    img, box = scene(w)
    cx, cy = centre(box)
    a, b, gap = int(0.14 * w), max(6, int(0.08 * w)), max(4, int(0.04 * w))
    left = draw(img, lambda c, v: cv2.ellipse(c, (cx - gap - a, cy), (a, b), 0, 0, 360, v, -1), CAVITY)
    right = draw(img, lambda c, v: cv2.ellipse(c, (cx + gap + int(0.8 * a), cy), (int(0.8 * a), b), 0, 0, 360, v, -1), CAVITY)
    c = run(img, box)
    assert c.count.tolist() == [2]
    ops = c.openings[0]  # largest first: the left one
    for op, m in zip(ops, (left, right)):
        area, width, height = extent(m)
        assert op[0] * w * w == pytest.approx(area, rel=0.02)
        assert abs(op[1] * w - width) <= 1
        assert abs(op[2] * w - height) <= 1
    assert c.total_area[0] == pytest.approx(ops[:, 0].sum())
    assert c.area[0] == pytest.approx(ops[0, 0])


@pytest.mark.parametrize("w", SIZES)
def test_bright_tongue_inside_is_not_a_hole(w):
    img, box = scene(w)
    cx, cy = centre(box)
    a, b = int(0.3 * w), max(10, int(0.14 * w))
    outer = draw(img, lambda c, v: cv2.ellipse(c, (cx, cy), (a, b), 0, 0, 360, v, -1), CAVITY)
    draw(img, lambda c, v: cv2.ellipse(c, (cx, cy + b // 4), (a // 2, b // 2), 0, 0, 360, v, -1), TONGUE)
    area, width, height = extent(outer)
    c = run(img, box)
    assert c.count.tolist() == [1]
    assert c.area[0] * w * w == pytest.approx(area, rel=0.02)
    assert abs(c.width[0] * w - width) <= 1
    assert abs(c.height[0] * w - height) <= 1


@pytest.mark.parametrize("w", SIZES)
def test_teeth_across_the_opening(w):
    img, box = scene(w)
    cx, cy = centre(box)
    a, b = int(0.3 * w), max(12, int(0.14 * w))
    opening = draw(img, lambda c, v: cv2.ellipse(c, (cx, cy), (a, b), 0, 0, 360, v, -1), CAVITY)
    # upper teeth: a band across the whole opening, and one tooth from top to bottom that cuts
    # the dark cavity in two
    band = np.zeros_like(opening)
    band[cy - b : cy - b // 3, :] = True
    tooth = np.zeros_like(opening)
    tw = max(3, w // 40)
    tooth[:, cx - tw : cx + tw] = True
    teeth = opening & (band | tooth)
    img[teeth] = TEETH
    area, width, height = extent(opening)

    plain = run(img, box)
    assert plain.count.tolist() == [2]  # the tooth splits the dark cavity
    assert plain.total_area[0] * w * w < 0.85 * area

    c = run(img, box, teeth=True)
    assert c.count.tolist() == [1]
    assert c.area[0] * w * w == pytest.approx(area, rel=0.02)
    assert abs(c.width[0] * w - width) <= 1
    assert abs(c.height[0] * w - height) <= 1


def test_teeth_away_from_the_cavity_are_not_openings():
    w = 200
    img, box = scene(w)
    cx, cy = centre(box)
    draw(img, lambda c, v: cv2.ellipse(c, (cx, cy), (60, 20), 0, 0, 360, v, -1), CAVITY)
    # a specular highlight on the lower lip: bright and unsaturated, but not touching the cavity
    draw(img, lambda c, v: cv2.ellipse(c, (cx + 30, cy + 33), (20, 4), 0, 0, 360, v, -1), TEETH)
    c = run(img, box, teeth=True)
    assert c.count.tolist() == [1]


@pytest.mark.parametrize("w", [120, 400])
def test_convex_hull_fills_a_notch(w):
    img, box = scene(w)
    cx, cy = centre(box)
    a, b = int(0.3 * w), max(10, int(0.12 * w))
    opening = draw(img, lambda c, v: cv2.ellipse(c, (cx, cy), (a, b), 0, 0, 360, v, -1), CAVITY)
    # a lip-coloured notch cutting into the top of the opening (a reflection)
    notch = np.zeros_like(opening)
    notch[cy - b : cy, cx - a // 4 : cx + a // 4] = True
    img[opening & notch] = LIP
    cut = opening & ~notch
    area_full, _, _ = extent(opening)
    plain = run(img, box)
    hull = run(img, box, hull=True)
    assert plain.area[0] * w * w == pytest.approx(extent(cut)[0], rel=0.02)
    # the hull of the notched ellipse recovers the full ellipse (the notch is a chord's cap)
    assert hull.area[0] * w * w == pytest.approx(area_full, rel=0.02)
    assert hull.area[0] > plain.area[0]


@pytest.mark.parametrize("w", [400, 800])
def test_canonical_work_width_keeps_metrics(w):
    """At the default work width (200 px) the same shapes are measured within 2 % (area) and
    one work pixel (width, height), i.e. W/200 for an 800 px mouth."""
    img, box = scene(w)
    cx, cy = centre(box)
    m = draw(img, lambda c, v: cv2.ellipse(c, (cx, cy), (int(0.3 * w), int(0.1 * w)), 0, 0, 360, v, -1), CAVITY)
    area, width, height = extent(m)
    c = extract([img], box=box, method="threshold", threshold=THR)
    k = w // 200
    assert c.info["shrink_factor"] == k
    assert c.info["kernel"] == 3
    assert c.count.tolist() == [1]
    assert c.area[0] * w * w == pytest.approx(area, rel=0.02)
    assert abs(c.width[0] * w - width) <= k
    assert abs(c.height[0] * w - height) <= k


def test_no_opening_gives_zeros():
    img, box = scene(200)
    c = run(img, box)
    assert c.count.tolist() == [0]
    assert c.area.tolist() == [0.0] and c.width.tolist() == [0.0] and c.total_area.tolist() == [0.0]


def test_specks_below_min_area_are_dropped():
    w = 200
    img, box = scene(w)
    cx, cy = centre(box)
    draw(img, lambda c, v: cv2.rectangle(c, (cx, cy), (cx + 2, cy + 2), v, -1), CAVITY)  # 9 px
    assert run(img, box).count.tolist() == [0]  # min area 5e-4 * 200**2 = 20 px
    assert run(img, box, min_area=1e-4).count.tolist() == [1]


def test_median_kernel_scales_with_width():
    assert median_kernel(800) == 11
    assert median_kernel(200) == 3
    assert median_kernel(40) == 3
    assert median_kernel(1600) == 23
    assert all(median_kernel(w) % 2 == 1 for w in range(10, 3000, 37))
    seg = make_segmentation(Box(0, 0, 800, 700))
    assert (seg.factor, seg.work_size, seg.kernel, seg.norm_width) == (4, (200, 175), 3, 200.0)
    seg = make_segmentation(Box(0, 0, 799, 700))
    assert seg.factor == 3 and seg.norm_width == pytest.approx(799 / 3)
    seg = make_segmentation(Box(0, 0, 800, 700), work_width=None)
    assert (seg.factor, seg.kernel) == (1, 11)


def test_dark_box_is_not_an_opening():
    """A box dark from top to bottom (black frame) has no opening."""
    img, box = scene(120)
    img[:] = 5
    assert run(img, box).count.tolist() == [0]


def _sequence(w: int, n_closed: int, n_open: int, line: bool = True):
    frames = []
    for i in range(n_closed + n_open):
        img, box = scene(w)
        cx, cy = centre(box)
        if line:  # the closed mouth line: darker than the lips, lighter than a cavity
            cv2.line(img, (cx - w // 2 + 6, cy), (cx + w // 2 - 6, cy), (70, 60, 110), 2)
        if i >= n_closed:
            k = i - n_closed + 1
            cv2.ellipse(img, (cx, cy), (int(0.3 * w), 2 + 2 * k), 0, 0, 360, CAVITY, -1)
        frames.append(img)
    return frames, box


def test_auto_threshold_separates_closed_and_open_frames():
    frames, box = _sequence(200, 12, 12)
    c = extract(frames, box=box, fps=60, method="threshold")
    assert c.info["threshold_rule"].startswith("midpoint")
    assert (c.count[:12] == 0).all()
    assert (c.count[12:] == 1).all()
    assert np.all(np.diff(c.area[12:]) > 0)
    assert c.t[1] == pytest.approx(1 / 60)


def test_auto_threshold_without_open_frames_finds_nothing():
    frames, box = _sequence(200, 10, 0)
    c = extract(frames, box=box, method="threshold")
    assert (c.count == 0).all()
    assert c.info["threshold_rule"].startswith("no open frame")


def test_frames_without_the_mouth_give_count_zero():
    frames, box = _sequence(200, 8, 8)
    # a title card: blue, with dark letter outlines crossing the box
    card = np.empty_like(frames[0])
    card[:] = (200, 140, 60)
    cv2.putText(card, "Title", (box.x, box.y + box.h // 2), cv2.FONT_HERSHEY_SIMPLEX, 2.5, (20, 30, 60), 8)
    black = np.zeros_like(frames[0])
    c = extract(frames + [card, black, card] + frames[-2:], box=box)
    assert (c.count[16:19] == 0).all()
    assert c.visible.tolist() == [True] * 16 + [False] * 3 + [True] * 2
    assert (c.count[19:] == 1).all()
    assert c.info["frames_without_mouth"] == 3
    off = extract(frames + [card], box=box, check_mouth=False, method="threshold")
    assert off.count[-1] > 0  # without the check the dark threshold takes the letters for openings


def test_rgb_and_float_frames():
    img, box = scene(120)
    cx, cy = centre(box)
    cv2.ellipse(img, (cx, cy), (30, 10), 0, 0, 360, CAVITY, -1)
    ref = run(img, box)
    rgb = run(img[:, :, ::-1].copy(), box, channel_order="rgb")
    flt = run(img.astype(np.float32) / 255.0, box)
    grey = run(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), box)
    for other in (rgb, flt, grey):
        assert other.count.tolist() == [1]
        assert other.area[0] == pytest.approx(ref.area[0], rel=1e-3)


def test_timestamps_from_pairs_and_bad_frames():
    img, box = scene(60)
    c = extract([(0.0, img), (0.1, img), (0.35, img)], box=box, method="threshold", threshold=THR)
    assert c.t.tolist() == [0.0, 0.1, 0.35]
    with pytest.raises(AnalysisError, match="timestamps must increase"):
        extract([(0.0, img), (0.0, img)], box=box, method="threshold", threshold=THR)
    with pytest.raises(AnalysisError, match="no frames"):
        extract([], box=box, method="threshold", threshold=THR)
    with pytest.raises(AnalysisError, match="shape"):
        extract([np.zeros((4, 4, 2), np.uint8)], box=(0, 0, 4, 4), method="threshold", threshold=THR)
    with pytest.raises(AnalysisError, match="outside"):
        extract([img], box=(0, 0, img.shape[1] + 1, 10), method="threshold", threshold=THR)
    with pytest.raises(AnalysisError, match="is 10x10, the first"):
        extract([img, np.zeros((10, 10, 3), np.uint8)], box=box, method="threshold", threshold=THR)
    with pytest.raises(AnalysisError, match="threshold"):
        extract([img], box=box, method="threshold", threshold=0)
    with pytest.raises(AnalysisError, match="needs method='threshold'"):
        extract([img], box=box, method="lips", threshold=THR)
    with pytest.raises(AnalysisError, match="method must be"):
        extract([img], box=box, method="dark")


@pytest.mark.parametrize("shape,k", [((45, 50), 3), ((44, 79), 3), ((30, 20), 5), ((60, 200), 3)])
def test_median_blur_padding_is_exact(shape, k):
    from analysis.segment import median_blur

    g = np.random.default_rng(1).integers(0, 256, shape, dtype=np.uint8)
    assert np.array_equal(median_blur(g, k), cv2.medianBlur(g, k))


def test_memory_does_not_grow_with_video_length():
    """Frames are streamed: peak memory for 600 frames is about that for 150 (each frame is
    0.9 MB, so keeping them would add > 400 MB)."""
    import tracemalloc

    base, box = scene(200)
    cx, cy = centre(box)

    def video(n):
        for i in range(n):
            f = base.copy()
            if i % 20 > 5:
                cv2.ellipse(f, (cx, cy), (60, 3 + i % 20), 0, 0, 360, CAVITY, -1)
            yield np.pad(f, ((0, 480 - f.shape[0]), (0, 640 - f.shape[1]), (0, 0)))

    peaks = []
    for n in (150, 600):
        tracemalloc.start()
        c = extract(video(n), box=box, fps=60)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert len(c) == n and c.count.max() == 1
    assert peaks[1] < peaks[0] + 20e6, peaks
