"""``--box auto``: on rendered-like mouths (lip close-up path) and on the real clips."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import jaxlips
from analysis import AnalysisError, auto_box, extract, parse_box
from analysis.roi import Box

# Hand-placed on frame 0 of each clip: left corner x, mouth-line row y, corner-to-corner width.
HAND = {
    "bbaf2n": (139, 220, 43), "bbbm2p": (135, 206, 45), "brbk7n": (148, 222, 44),
    "lbax4n": (171, 207, 44), "lbbc2a": (167, 233, 48), "lrwp9a": (168, 220, 46),
    "lwbsza": (143, 213, 40), "pbbp4p": (134, 219, 43), "pbib8p": (130, 218, 44),
    "pwij3p": (162, 209, 39), "sbbbzp": (143, 217, 45), "sbia1a": (160, 210, 42),
    "sbwe5n": (158, 205, 46), "swiz3n": (156, 213, 35), "swwp2s": (156, 214, 37),
}
TAL_HAND = (60, 120, 195)


def render(corners=(140, 340), y=190, size=(480, 360), opening=0.0, shade=True):
    """A frontal, orthographic mouth like the simulator's renders: skin, two lip shapes meeting
    at the corners along a thin dark line, and (``opening`` > 0) a dark cavity between them."""
    w_img, h_img = size
    xl, xr = corners
    w = xr - xl
    img = np.empty((h_img, w_img, 3), np.float32)
    img[:] = (140, 165, 210)  # skin, BGR
    if shade:
        img *= np.linspace(1.05, 0.85, h_img)[:, None, None]  # light from above
    xs = np.arange(xl, xr + 1)
    u = (xs - xl) / w  # 0..1 along the mouth
    gap = opening * w * 0.25 * np.sin(np.pi * u) ** 0.8
    top_outer = y - 0.16 * w * np.sin(np.pi * u) ** 0.7 - gap / 2
    bot_outer = y + 0.19 * w * np.sin(np.pi * u) ** 0.7 + gap / 2
    upper = np.concatenate([np.stack([xs, top_outer], 1), np.stack([xs[::-1], (y - gap / 2)[::-1]], 1)])
    lower = np.concatenate([np.stack([xs, y + gap / 2], 1), np.stack([xs[::-1], bot_outer[::-1]], 1)])
    lip = np.zeros(img.shape[:2], np.uint8)
    cv2.fillPoly(lip, [upper.round().astype(np.int32), lower.round().astype(np.int32)], 255)
    lip_col = np.array((75, 70, 175), np.float32) * (np.linspace(1.0, 0.85, h_img)[:, None] if shade else 1)
    img[lip > 0] = np.broadcast_to(lip_col[:, None, :] if shade else lip_col, img.shape)[lip > 0]
    if opening > 0:
        cav = np.concatenate([np.stack([xs, y - gap / 2], 1), np.stack([xs[::-1], (y + gap / 2)[::-1]], 1)])
        cv2.fillPoly(img, [cav.round().astype(np.int32)], (20, 15, 30))
    else:
        cv2.line(img, (xl, y), (xr, y), (50, 35, 60), 2, cv2.LINE_AA)
    return np.clip(img, 0, 255).astype(np.uint8)


def test_render_box_found_within_5_percent():
    frames = [render()] * 10 + [render(opening=0.05 * k) for k in range(1, 11)]
    found = auto_box(frames)
    b = found.box
    assert found.method == "lips"
    assert abs(b.w - 200) <= 0.05 * 200
    assert abs(b.x - 140) <= 0.05 * 200 and abs(b.x + b.w - 340) <= 0.05 * 200
    assert b.y < 190 < b.y + b.h
    assert set(found.frames) <= set(range(10))  # only frames at rest were used


@pytest.mark.parametrize("corners,size", [((100, 500), (600, 420)), ((60, 170), (240, 200))])
def test_render_box_other_sizes(corners, size):
    y = int(size[1] * 0.5)
    frames = [render(corners, y, size)] * 6 + [render(corners, y, size, opening=0.3)] * 6
    b = auto_box(frames).box
    w = corners[1] - corners[0]
    assert abs(b.x - corners[0]) <= 0.05 * w and abs(b.x + b.w - corners[1]) <= 0.05 * w


def test_render_video_file_auto_box_and_curves(tmp_path):
    """The whole path as the simulator will use it: an mp4 file, --box auto, curves."""
    p = tmp_path / "render.mp4"
    wr = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"mp4v"), 60, (480, 360))
    frames = [render()] * 15 + [render(opening=0.02 * k) for k in range(1, 26)]
    for f in frames:
        wr.write(f)
    wr.release()
    c = extract(p)
    assert abs(c.box.w - 200) <= 10 and abs(c.box.x - 140) <= 10
    assert c.info["auto_box"]["method"] == "lips"
    assert (c.count[:15] == 0).all()
    # the lips method opens a column once the gap exceeds the rest crease by 0.01 W: the drawn
    # openings of 0.025 W and more (frames 20-39); the threshold method from 0.015 W (frame 18)
    assert c.info["method"] == "lips"
    assert (c.count[20:] == 1).all()
    assert np.all(np.diff(c.area[20:]) > 0)
    thr = extract(p, method="threshold")
    assert (thr.count[18:] == 1).all() and np.all(np.diff(thr.area[18:]) > 0)
    assert c.t[1] == pytest.approx(1 / 60, abs=1e-6)


def test_one_shot_iterator_auto_box():
    gen = (f for f in [render()] * 8 + [render(opening=0.3)] * 4)
    c = extract(gen)
    assert len(c) == 12 and c.count[-1] == 1 and abs(c.box.w - 200) <= 10


def test_no_mouth_is_a_clear_error():
    blank = np.full((240, 320, 3), 128, np.uint8)
    with pytest.raises(AnalysisError, match="found no mouth"):
        auto_box([blank] * 5)
    with pytest.raises(AnalysisError, match="found no mouth"):
        extract(iter([blank] * 5))


def test_parse_box():
    assert parse_box("auto") == "auto"
    assert parse_box(" 1, 2,30,40 ") == Box(1, 2, 30, 40)
    for bad in ("1,2,3", "a,b,c,d", "1,2,-3,4", ""):
        with pytest.raises(AnalysisError, match="--box"):
            parse_box(bad)


@pytest.mark.parametrize("name", sorted(HAND))
def test_auto_box_on_grid(shared, name):
    found = auto_box(shared("data", "real", "grid", f"{name}.mpg"))
    hx, hy, hw = HAND[name]
    b = found.box
    assert found.method == "face"
    assert abs(b.w / hw - 1) <= 0.25, (b, HAND[name])
    assert abs((b.x + b.w / 2) - (hx + hw / 2)) <= 0.25 * hw  # centred on the mouth
    assert b.y < hy < b.y + b.h


def test_auto_box_on_lip_closeup(shared):
    found = auto_box(shared("data", "real", "tal", "tal80_70ms_003_cal_lips.mp4"))
    hx, hy, hw = TAL_HAND
    b = found.box
    assert found.method == "lips"
    assert abs(b.w / hw - 1) <= 0.25, b
    assert abs((b.x + b.w / 2) - (hx + hw / 2)) <= 0.25 * hw
    assert b.y < hy < b.y + b.h


@pytest.mark.parametrize("mouth_px", [200, 480])
def test_simulator_render_at_rest(mouth_px):
    """The simulator's own hard render of the mouth at rest (jaxlips.render_frame)."""
    mesh = jaxlips.mouth_mesh()
    cam = jaxlips.Camera.around_mouth(mesh, mouth_px)
    img = jaxlips.render_frame(mesh, mesh.nodes, None, cam)
    x, y, w, h = jaxlips.natural_box(mesh, cam)
    b = auto_box([img] * 4).box
    assert abs(b.x - x) <= 0.05 * w and abs(b.x + b.w - (x + w)) <= 0.05 * w, (b, (x, y, w, h))



def test_simulator_render_mostly_open_uses_the_closed_frames():
    """A short clip of the simulator's mouth closed for 4 frames, then zipped wide open from the
    centre for 7 (strands broken): the majority line is the open cavity's lower edge (about 0.55 of
    the width, well below the mouth line), yet the rest frames are the closed ones."""
    mesh = jaxlips.mouth_mesh("coarse")
    cam = jaxlips.Camera.around_mouth(mesh, 480)
    nodes, corners = np.asarray(mesh.nodes), np.asarray(mesh.corners)
    cx, cy = corners[:, 0].mean(), corners[:, 1].mean()
    width = corners[1, 0] - corners[0, 0]
    gap = 0.15 * width * np.clip(1 - np.abs(nodes[:, 0] - cx) / (0.32 * width), 0, None)
    opened = nodes.copy()
    opened[:, 1] += np.where(nodes[:, 1] > cy, gap, -gap)
    closed = jaxlips.render_frame(mesh, nodes, None, cam)
    wide = jaxlips.render_frame(mesh, opened, np.ones(len(mesh.saliva_elements)), cam)
    x, _, w, _ = jaxlips.natural_box(mesh, cam)
    found = auto_box([closed] * 4 + [wide] * 7)
    b = found.box
    assert found.method == "lips"
    assert abs(b.x - x) <= 0.05 * w and abs(b.x + b.w - (x + w)) <= 0.05 * w, (b, (x, w))
    assert set(found.frames) <= set(range(4))
