"""The default segmentation (``method="lips"``, :mod:`analysis.inner_lip`) against references:
drawn mouths, the tal80dlc hand labels, GRID's FaceMesh inner-lip areas, the TaL close-up; and the
tal80dlc AVI time stamps.

The bounds on real clips are the figures this method reaches (with a small margin), so that a
change that makes it worse fails; they are short of issue 11's targets (tal80dlc median |error|
0.02 W, 90th percentile 0.05 W, 95 % open/closed agreement; FaceMesh r >= 0.9), which are printed
by ``benchmarks/bench_analysis.py --labels`` per clip for both methods.
"""

from __future__ import annotations

import csv

import cv2
import numpy as np
import pytest

from analysis import extract, iter_frames
from analysis.roi import box_from_corners

LABELLED = ["005_xaud", "006_xaud", "018_xaud", "042_sil", "043_sil", "048_aud", "049_aud", "051_aud",
            "052_aud", "054_aud", "055_aud", "057_aud", "058_aud", "060_aud", "061_aud", "063_aud",
            "065_aud", "076_aud", "080_aud", "082_aud"]
FACEMESH = ["bbaf2n", "bbbm2p", "brbk7n", "lbax4n", "lwbsza", "pbbp4p", "pbib8p", "pwij3p", "sbbbzp",
            "swiz3n", "swwp2s"]
KNOWN_FAILURE = {"swiz3n": "moustached speaker: r = 0.30 (auto box) and 0.40 (FaceMesh box); the threshold method fails too (-0.28, -0.25)"}


def read_rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


# ---------------------------------------------------------------- drawn mouths


SKIN, LIP, CAVITY, TEETH, CREASE = (150, 175, 215), (90, 80, 190), (25, 20, 40), (225, 230, 235), (60, 50, 100)


def drawn_layout(w):
    """The drawn mouths' frame layout for a mouth ``w`` px wide: (box height, padding, box, centre x,
    mouth line y)."""
    from analysis.roi import Box

    h = int(0.9 * w)
    pad = w // 5
    return h, pad, Box(pad, pad, w, h), pad + w // 2, pad + int(0.35 * w)


def drawn(w, n_rest, gaps, teeth=False):
    """Frames of a drawn mouth ``w`` px wide: ``n_rest`` closed (a thin dark crease), then one
    frame per opening half-height in ``gaps`` (px); returns frames, box, opening masks."""
    h, pad, box, cx, cy = drawn_layout(w)
    frames, masks = [], []
    for i in range(n_rest + len(gaps)):
        img = np.empty((h + 2 * pad, w + 2 * pad, 3), np.uint8)
        img[:] = SKIN
        cv2.ellipse(img, (cx, cy), (w // 2 - 1, int(0.18 * w)), 0, 0, 360, LIP, -1)
        m = np.zeros(img.shape[:2], np.uint8)
        if i < n_rest:
            cv2.line(img, (cx - w // 2 + 4, cy), (cx + w // 2 - 4, cy), CREASE, 1)
        else:
            g = gaps[i - n_rest]
            cv2.ellipse(m, (cx, cy), (int(0.35 * w), g), 0, 0, 360, 255, -1)
            img[m > 0] = CAVITY
            if teeth:  # upper teeth under the upper lip, a third of the opening
                t = (m > 0) & (np.arange(m.shape[0])[:, None] < cy - g // 3)
                img[t] = TEETH
        frames.append(img)
        masks.append(m > 0)
    return frames, box, masks


@pytest.mark.parametrize("w", [40, 80, 200, 800])
@pytest.mark.parametrize("teeth", [False, True])
def test_drawn_opening_with_teeth_is_one_opening(w, teeth):
    gaps = [int(0.04 * w) + 2, int(0.08 * w), int(0.12 * w)]
    frames, box, masks = drawn(w, 8, gaps, teeth)
    c = extract(frames, box=box, fps=60, method="lips")
    assert c.info["method"] == "lips"
    assert (c.count[:8] == 0).all()
    assert (c.count[8:] == 1).all(), c.count
    for i, m in enumerate(masks[8:]):
        ys, xs = np.nonzero(m)
        height = (ys.max() - ys.min() + 1) / w
        assert abs(c.height[8 + i] - height) <= 0.03, (c.height[8 + i], height)
        assert c.area[8 + i] == pytest.approx(m.sum() / w**2, rel=0.25)
    thr = extract(frames, box=box, fps=60, method="threshold")
    if teeth:  # the dark threshold leaves the teeth out
        true_area = np.array([m.sum() / w**2 for m in masks[8:]])
        assert (thr.area[8:] < 0.85 * true_area).all()


def test_lips_touching_in_the_middle_are_two_openings():
    frames, box, _ = drawn(200, 8, [20, 20])
    cx, cy = box.x + 100, box.y + 70
    cv2.rectangle(frames[-1], (cx - 8, cy - 30), (cx + 8, cy + 30), LIP, -1)  # lips meet at the centre
    c = extract(frames, box=box, fps=60, method="lips")
    assert c.count[-2] == 1 and c.count[-1] == 2


# ---------------------------------------------------------------- drawn grey mouths: teeth as grey as the lips, a shadow beside a corner


G_SKIN, G_LIP, G_CREASE, G_CAVITY, G_TEETH, G_RIM = 150, 100, 60, 40, 112, 70


def drawn_grey(w, n_rest, gaps, teeth=True, blob=False):
    """Grey frames (equal channels) of a drawn mouth ``w`` px wide: ``n_rest`` closed, then one
    frame per opening half-height in ``gaps`` (px). ``teeth``: the upper third of the opening is
    upper teeth as grey as the lips, under a dark rim (the lip's inner edge); ``blob``: the open
    frames are closed instead, with a dark shadow just inside the left corner."""
    h, pad, box, cx, cy = drawn_layout(w)
    frames, heights = [], []
    for i in range(n_rest + len(gaps)):
        img = np.full((h + 2 * pad, w + 2 * pad), G_SKIN, np.uint8)
        cv2.ellipse(img, (cx, cy), (w // 2 - 1, int(0.18 * w)), 0, 0, 360, G_LIP, -1)
        if i < n_rest or blob:
            cv2.line(img, (cx - w // 2 + 4, cy), (cx + w // 2 - 4, cy), G_CREASE, 1)
            if i >= n_rest:
                x0 = pad + int(0.05 * w)
                cv2.rectangle(img, (x0, cy - int(0.04 * w)), (x0 + int(0.06 * w), cy + int(0.04 * w)), G_CAVITY, -1)
            heights.append(0.0)
        else:
            g = gaps[i - n_rest]
            m = np.zeros(img.shape, np.uint8)
            cv2.ellipse(m, (cx, cy), (int(0.35 * w), g), 0, 0, 360, 255, -1)
            img[m > 0] = G_CAVITY
            if teeth:
                rows = np.arange(img.shape[0])[:, None]
                img[(m > 0) & (rows < cy - g // 3)] = G_TEETH
                k = 2 * max(2, round(0.01 * w)) + 1  # a rim 2 work px thick
                rim = (m > 0) & ~(cv2.erode(m, np.ones((k, 1), np.uint8)) > 0) & (rows < cy)
                img[rim] = G_RIM
            ys = np.nonzero(m.any(axis=1))[0]
            heights.append((ys.max() - ys.min() + 1) / w)
        frames.append(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    return frames, box, heights


@pytest.mark.parametrize("w", [120, 200, 400])
def test_drawn_grey_teeth_count_as_opening(w):
    """Grey video, upper teeth as grey as the lips under a dark rim: the opening runs from the
    rim to the lower lip, teeth included (before the teeth rule, the walk stopped at the teeth's
    lower edge: 0.03-0.04 W short at the wider opening)."""
    gaps = [int(0.08 * w), int(0.11 * w)]
    frames, box, heights = drawn_grey(w, 8, gaps)
    c = extract(frames, box=box, fps=60, method="lips")
    assert (c.count[:8] == 0).all()
    assert (c.count[8:] >= 1).all(), c.count
    for i, ref in enumerate(heights[8:]):
        assert abs(c.height[8 + i] - ref) <= 0.02, (w, c.height[8 + i], ref)  # measured <= 0.008


@pytest.mark.parametrize("w", [120, 200])
def test_drawn_grey_shadow_beside_a_corner_is_not_an_opening(w):
    """A dark shadow just inside a corner of a closed mouth, not joined to an opening further in,
    is not an opening (before the corner rule it was one, 0.08 W tall)."""
    frames, box, _ = drawn_grey(w, 8, [0, 0], blob=True)
    c = extract(frames, box=box, fps=60, method="lips")
    assert (c.count == 0).all(), c.count


@pytest.mark.parametrize("w", [120, 200])
@pytest.mark.parametrize("teeth", [True, False])
def test_drawn_grey_teeth_across_the_opening_do_not_split_it(w, teeth, monkeypatch):
    """Grey video, a crease about 0.02 W thick at rest; then an opening crossed in its middle
    (0.12 W) by upper and lower teeth as grey as the lips, with a dark line as thick as the crease
    between them: the walk stops at the teeth there, so those columns measure the rest gap, but
    the stretch is bridged (abrupt walls on both sides, a dark seed in every column): one opening
    (two without the bridge rule). The same stretch filled with lip grey, no dark line, is the
    lips touching: two openings."""
    from analysis import inner_lip

    g = int(0.11 * w)
    frames, box, _ = drawn_grey(w, 8, [g], teeth=False)
    _, _, _, cx, cy = drawn_layout(w)
    k = max(3, round(0.02 * w))
    grey = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
    for im in grey[:8]:
        cv2.line(im, (cx - w // 2 + 4, cy), (cx + w // 2 - 4, cy), G_CREASE, k)
    img, half = grey[-1], int(0.06 * w)
    sub = img[cy - g - 2 : cy + g + 3, cx - half : cx + half]
    if teeth:
        sub[sub == G_CAVITY] = G_TEETH - 10
        img[cy - k // 2 : cy - k // 2 + k, cx - half : cx + half] = G_CREASE
    else:
        sub[:] = G_LIP
    frames = [cv2.cvtColor(im, cv2.COLOR_GRAY2BGR) for im in grey]
    c = extract(frames, box=box, fps=60, method="lips")
    assert (c.count[:8] == 0).all()
    assert c.count[-1] == (1 if teeth else 2), c.count
    monkeypatch.setattr(inner_lip, "BRIDGE", 0.0)
    c0 = extract(frames, box=box, fps=60, method="lips")
    assert c0.count[-1] == 2
    if teeth:  # the teeth's stretch counts as opening
        assert c.total_area[-1] > c0.total_area[-1] + 0.5 * (2 * half) * (2 * g) / w**2


# ---------------------------------------------------------------- tal80dlc: hand labels, time stamps


_CACHE: dict = {}


@pytest.fixture
def tal80dlc(shared):
    """clip -> (labels rows, frames, curves of both methods with the box from the labelled
    corners); decoded and measured once per module run."""
    if "tal80dlc" in _CACHE:
        return _CACHE["tal80dlc"]
    out = {}  # cached only when complete: a clip missing from shared/ skips (or fails) every test using it
    for name in LABELLED:
        rows = read_rows(shared("data", "real", "tal80dlc", "labels", f"{name}.csv"))
        video = shared("data", "real", "tal80dlc", "videos", f"{name}.avi")
        f = lambda k: np.median([float(r[k]) for r in rows])  # noqa: E731
        y = np.median([0.5 * (float(r["leftLip_y"]) + float(r["rightLip_y"])) for r in rows])
        box = box_from_corners(f("leftLip_x"), f("rightLip_x"), y, 320, 240)
        frames = list(iter_frames(video))
        out[name] = (rows, frames, {m: extract(frames, box=box, method=m) for m in ("lips", "threshold")})
    _CACHE["tal80dlc"] = out
    return out


def label_errors(tal80dlc, method):
    err, agree = [], []
    for rows, _, curves in tal80dlc.values():
        c = curves[method]
        for r in rows:
            i, w = int(r["frame"]), float(r["mouth_width_px"])
            lab = max(float(r[k]) for k in ("aperture_left_px", "aperture_mid_px", "aperture_right_px"))
            err.append(c.height[i] * c.mouth_width_px / w - lab / w)
            agree.append(bool(int(r["open"])) == bool(c.count[i] > 0))
    return np.abs(np.array(err)), np.array(agree)


def test_tal80dlc_heights_against_hand_labels(tal80dlc):
    e, agree = label_errors(tal80dlc, "lips")
    e_thr, agree_thr = label_errors(tal80dlc, "threshold")
    print(f"lips: median |e| {np.median(e):.4f} p90 {np.percentile(e, 90):.4f} agree {agree.mean():.3f}; "
          f"threshold: {np.median(e_thr):.4f} {np.percentile(e_thr, 90):.4f} {agree_thr.mean():.3f}")
    assert len(e) >= 140
    # measured: lips 0.022 / 0.123 / 0.884 (before the tapering corners and the bridges over
    # teeth 0.022 / 0.129 / 0.884; before the corner and teeth rules 0.028 / 0.139 / 0.884),
    # threshold 0.116 / 0.231 / 0.603 (issue 11's targets: 0.02 / 0.05 / 0.95, not reached:
    # teeth shown at rest, lower teeth as grey as the lips, see inner_lip)
    assert np.median(e) <= 0.024 and np.percentile(e, 90) <= 0.13 and agree.mean() >= 0.87
    assert np.median(e) < 0.3 * np.median(e_thr) and agree.mean() > agree_thr.mean() + 0.25


def test_tal80dlc_heights_with_the_auto_box(tal80dlc):
    """The same with ``--box auto`` (the product's default), method lips."""
    curves = {}
    for name, (rows, frames, c) in tal80dlc.items():
        if "auto" not in c:
            c["auto"] = extract(frames, box="auto", method="lips")
        curves[name] = (rows, None, {"lips": c["auto"]})
    e, agree = label_errors(curves, "lips")
    print(f"lips, auto box: median |e| {np.median(e):.4f} p90 {np.percentile(e, 90):.4f} agree {agree.mean():.3f}")
    # measured 0.017 / 0.078 / 0.925 (before the tapering corners and the bridges over teeth
    # 0.020 / 0.089 / 0.925; before the auto box's texture rule and central closedness region
    # 0.020 / 0.089 / 0.884; before the corner and teeth rules 0.021 / 0.100 / 0.897)
    assert np.median(e) <= 0.019 and np.percentile(e, 90) <= 0.083 and agree.mean() >= 0.90


def test_tal80dlc_auto_box_is_on_the_mouth(tal80dlc):
    """--box auto on the close-ups: on the mouth line, not the jaw against the dark background at
    the frame's bottom edge (where it used to land: 320 px wide boxes); the width against the
    labelled corner distance on rest frames (measured: 15 of the 20 clips within 5 %, median
    3.8 %, max 18 %; before the texture rule and the central closedness region 14, 3.7 %, 25 %;
    before the corners came from the line's shape: 3 within 5 %, median 12 %, max 28 %; issue 11's
    target is every clip within 5 %)."""
    from analysis import auto_box

    rel, dy = [], []
    for name, (rows, frames, _) in tal80dlc.items():
        b = auto_box(frames, fps=60).box
        rest = [float(r["mouth_width_px"]) for r in rows if r["open"] == "0"] or [
            float(r["mouth_width_px"]) for r in rows]
        rel.append(b.w / np.median(rest) - 1)
        y = np.median([0.5 * (float(r["leftLip_y"]) + float(r["rightLip_y"])) for r in rows])
        dy.append(abs(b.y + 0.35 * b.w - y) / np.median(rest))
    rel, dy = np.abs(rel), np.array(dy)
    print(f"auto box width |w/W - 1|: median {np.median(rel):.3f} max {rel.max():.3f}; within 5 %: "
          f"{(rel <= 0.05).sum()}/{len(rel)}; row error median {np.median(dy):.3f} W")
    assert rel.max() <= 0.20 and np.median(rel) <= 0.042 and (rel <= 0.05).sum() >= 15
    assert dy.max() <= 0.15


def test_tal80dlc_time_stamps_are_the_decoded_rate(tal80dlc, shared):
    """The AVI index has an empty entry after every coded frame: the container says ~120 fps; the
    curves' t must be decoded index / true rate (the labels' t)."""
    import json

    meta = {c["name"]: c for c in json.loads(shared("data", "real", "tal80dlc", "clips.json").read_text())["clips"]}
    for name, (rows, frames, curves) in tal80dlc.items():
        m = meta[name]
        assert m["container_fps"] > 110 and len(frames) == m["decoded_frames"]
        t = curves["lips"].t
        assert t[0] == 0.0 and np.all(np.diff(t) > 0)
        assert 1.0 / np.median(np.diff(t)) == pytest.approx(m["true_fps"], rel=2e-3)
        for r in rows:
            assert t[int(r["frame"])] == pytest.approx(float(r["t"]), abs=2e-3), (name, r["frame"])
        assert np.diff(t)[-3:] == pytest.approx(np.median(np.diff(t)), rel=0.02)  # the flushed last frames


# ---------------------------------------------------------------- GRID: FaceMesh inner-lip area


@pytest.fixture
def grid_r(shared):
    """clip -> {(method, box kind): Pearson r of total opening area vs FaceMesh inner area}."""
    if "grid" in _CACHE:
        return _CACHE["grid"]
    out = {}  # cached only when complete (as tal80dlc)
    for name in FACEMESH:
        rows = read_rows(shared("data", "real", "grid", "facemesh", f"{name}.csv"))
        face = np.array([r["face"] == "1" and r["inner_area_px2"] != "" for r in rows])
        ref = np.array([float(r["inner_area_px2"]) if f else np.nan for r, f in zip(rows, face)])
        med = lambda k: np.median([float(r[k]) for r, f in zip(rows, face) if f])  # noqa: E731
        fm_box = box_from_corners(med("left_corner_x"), med("right_corner_x"),
                                  0.5 * (med("left_corner_y") + med("right_corner_y")), 360, 288)
        frames = list(iter_frames(shared("data", "real", "grid", f"{name}.mpg")))
        res = {}
        for method in ("lips", "threshold"):
            for kind, box in (("auto", "auto"), ("facemesh", fm_box)):
                c = extract(frames, box=box, method=method)
                a = c.total_area * c.mouth_width_px**2
                n = min(len(a), len(ref))
                ok = face[:n]
                res[method, kind] = float(np.corrcoef(a[:n][ok], ref[:n][ok])[0, 1])
        out[name] = res
    _CACHE["grid"] = out
    return out


def test_grid_area_follows_facemesh(grid_r):
    for name, res in grid_r.items():
        print(name, {f"{m}/{k}": round(v, 3) for (m, k), v in res.items()},
              KNOWN_FAILURE.get(name, ""))
    lips = {n: min(r["lips", "auto"], r["lips", "facemesh"]) for n, r in grid_r.items()}
    thr = {n: min(r["threshold", "auto"], r["threshold", "facemesh"]) for n, r in grid_r.items()}
    # the known failure is reported, and stays one
    assert set(KNOWN_FAILURE) <= set(lips) and all(lips[n] < 0.5 for n in KNOWN_FAILURE)
    others = [n for n in lips if n not in KNOWN_FAILURE]
    # measured (the lower of auto and FaceMesh box): lips 0.89-0.99 (median 0.96; below 0.9 only
    # brbk7n with the FaceMesh box, 0.893), threshold 0.25-0.79 (median 0.47); issue 11's target
    # 0.9; with the auto box alone every clip is >= 0.9
    assert min(lips[n] for n in others) >= 0.87
    assert sum(lips[n] < 0.9 for n in others) <= 1
    assert min(r["lips", "auto"] for n, r in grid_r.items() if n not in KNOWN_FAILURE) >= 0.9
    assert np.median([lips[n] for n in others]) >= 0.94
    assert np.median([lips[n] for n in others]) > np.median([thr[n] for n in others]) + 0.3


# ---------------------------------------------------------------- TaL close-up


def test_tal_closeup_wide_opening_spans_the_mouth(shared):
    c = extract(shared("data", "real", "tal", "tal80_70ms_003_cal_lips.mp4"), method="lips")
    assert c.info["method"] == "lips" and c.info["threshold"] is None
    thr = extract(shared("data", "real", "tal", "tal80_70ms_003_cal_lips.mp4"), method="threshold")
    assert thr.width[156] < 0.3 and thr.count[16] == 0
    assert c.width[156] >= 0.9  # the threshold method: 0.15 W; measured 0.99
    assert c.count[16] > 0 and c.count[96] > 0  # the threshold method: closed
    # lips together at rest (frames 0-9, 126-128, 272-297 by eye): no opening
    rest = list(range(0, 10)) + list(range(126, 129)) + list(range(272, 298))
    assert (c.count[rest] == 0).all(), c.count[rest]
