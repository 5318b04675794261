"""Curves over time: derivatives, L2 distance with resampling, tracking, and the result files."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from analysis import (
    REQUIRED_COLUMNS,
    AnalysisError,
    Curves,
    extract,
    frame_difference,
    l2_distance,
    read_csv,
    read_json,
    resample,
    time_derivative,
    write_csv,
    write_json,
)
from analysis.tracking import TrackState, track_step


def test_frame_difference_and_time_derivative():
    y = np.array([0.0, 1.0, 3.0, 6.0])
    assert frame_difference(y).tolist() == [0.0, 1.0, 2.0, 3.0]
    t = np.linspace(0, 2, 201) ** 1.3  # uneven sampling
    d = time_derivative(t, t**2)
    assert np.allclose(d[1:-1], 2 * t[1:-1], atol=2e-3)
    with pytest.raises(AnalysisError):
        time_derivative(t, t[:-1])


def test_l2_same_times_is_the_plain_norm():
    t = np.arange(50) / 60
    a, b = np.sin(t), np.cos(t)
    assert l2_distance(t, a, t, b) == pytest.approx(np.linalg.norm(a - b))
    assert l2_distance(t, a, t, a) == 0.0


def test_l2_resamples_when_frame_rates_differ():
    f = lambda t: 0.3 * np.sin(2 * np.pi * t) + t  # noqa: E731
    t25 = np.arange(0, 2.0 + 1e-9, 1 / 25)
    t60 = np.arange(0, 2.0 + 1e-9, 1 / 60)
    # the same curve at two rates: distance only from linear interpolation error
    assert l2_distance(t25, f(t25), t60, f(t60)) < 0.05
    # a constant offset c: discrete sum over the denser grid (121 samples), or continuous
    c = 0.2
    assert l2_distance(t25, f(t25), t60, f(t60) + c) == pytest.approx(c * np.sqrt(t60.size), rel=0.02)
    assert l2_distance(t60, f(t60) + c, t25, f(t25), continuous=True) == pytest.approx(c * np.sqrt(2.0), rel=0.02)
    # only the overlap counts
    late = t60 + 1.0
    d = l2_distance(t25, np.zeros_like(t25), late, np.ones_like(late))
    assert d == pytest.approx(np.sqrt(np.sum((late >= 1.0) & (late <= 2.0))), rel=1e-9)
    with pytest.raises(AnalysisError, match="do not overlap"):
        l2_distance(t25, f(t25), t25 + 10, f(t25))
    with pytest.raises(AnalysisError, match="increase"):
        l2_distance(t25[::-1], f(t25), t60, f(t60))
    assert resample(t25, t25 * 2, np.array([0.5, 0.51]))[1] == pytest.approx(1.02)


def _ops(*boxes):
    """Openings (n, 7) from (left, top, width, height) boxes, area = w * h."""
    return np.array([[w * h, w, h, l + w / 2, t + h / 2, l, t] for l, t, w, h in boxes], float).reshape(-1, 7)


def test_tracking_ids_merge_and_split():
    s = TrackState()
    s, ids0, ev = track_step(s, 0, 0.0, _ops((0.1, 0.3, 0.2, 0.05), (0.6, 0.3, 0.2, 0.05)))
    assert ids0.tolist() == [1, 2] and ev == []
    s, ids1, ev = track_step(s, 1, 0.1, _ops((0.62, 0.3, 0.22, 0.06), (0.08, 0.3, 0.24, 0.06)))
    assert ids1.tolist() == [2, 1] and ev == []  # order does not matter, identity does
    s, ids2, ev = track_step(s, 2, 0.2, _ops((0.08, 0.29, 0.76, 0.08)))
    assert len(ev) == 1 and ev[0].kind == "merge" and ev[0].frame == 2
    assert set(ev[0].parents) == {1, 2} and ev[0].children == (ids2[0],) and ids2[0] in (1, 2)
    s, ids3, ev = track_step(s, 3, 0.3, _ops((0.1, 0.3, 0.2, 0.05), (0.6, 0.3, 0.2, 0.05)))
    assert len(ev) == 1 and ev[0].kind == "split" and ev[0].parents == (ids2[0],)
    assert set(ev[0].children) == set(ids3.tolist()) and ids2[0] in ids3 and 3 in ids3
    s, ids4, ev = track_step(s, 4, 0.4, _ops())
    assert ids4.size == 0 and ev == []
    s, ids5, ev = track_step(s, 5, 0.5, _ops((0.4, 0.3, 0.1, 0.05)))
    assert ids5.tolist() == [4] and ev == []  # a new opening, a new id


def _double_opening_video(w=200, n=30, break_at=15):
    """Two openings either side of a stuck central bridge that breaks at ``break_at``."""
    frames = []
    h = int(0.9 * w)
    for i in range(n):
        img = np.empty((h + 20, w + 20, 3), np.uint8)
        img[:] = (150, 175, 215)
        cx, cy = 10 + w // 2, 10 + int(0.4 * w)
        cv2.ellipse(img, (cx, cy), (w // 2 - 1, 40), 0, 0, 360, (90, 80, 190), -1)
        if i >= 5:
            cv2.ellipse(img, (cx, cy), (20 + 3 * i, 4 + i // 2), 0, 0, 360, (25, 20, 40), -1)
            if i < break_at:
                cv2.rectangle(img, (cx - 4, 0), (cx + 4, h), (90, 80, 190), -1)
        frames.append(img)
    return frames, (10, 10, w, h)


def test_double_opening_merge_event_from_video():
    frames, box = _double_opening_video()
    c = extract(frames, box=box, fps=60)
    assert (c.count[:5] == 0).all()
    assert (c.count[6:15] == 2).all() and (c.count[15:] == 1).all()
    merges = [e for e in c.events if e.kind == "merge"]
    assert len(merges) == 1 and merges[0].frame == 15 and merges[0].t == pytest.approx(15 / 60)
    assert len(merges[0].parents) == 2
    assert c.ids[14].size == 2 and c.ids[15].tolist()[0] in c.ids[14].tolist()
    # width and area jump at the merge (the paper's double-opening signature)
    assert c.d_width[15] > 5 * abs(c.d_width[14])


def _curves(n=5):
    t = np.arange(n) / 25
    rng = np.random.default_rng(0)
    ops = [rng.random((k, 7)) for k in (0, 1, 2, 1, 0)[:n]]
    ids = [np.arange(1, len(o) + 1) for o in ops]
    return Curves(
        frame=np.arange(n),
        t=t,
        count=np.array([len(o) for o in ops]),
        area=np.array([o[0, 0] if len(o) else 0.0 for o in ops]),
        width=np.array([o[0, 1] if len(o) else 0.0 for o in ops]),
        height=np.array([o[0, 2] if len(o) else 0.0 for o in ops]),
        total_area=np.array([o[:, 0].sum() for o in ops]),
        visible=np.array([True, True, True, False, True]),
        openings=tuple(ops),
        ids=tuple(ids),
        info={"threshold": 42},
    )


def test_csv_round_trip(tmp_path):
    c = _curves()
    p = write_csv(c, tmp_path / "c.csv")
    header = p.read_text().splitlines()[0].split(",")
    assert header[: len(REQUIRED_COLUMNS)] == list(REQUIRED_COLUMNS)
    r = read_csv(p)
    for name in REQUIRED_COLUMNS:
        assert np.allclose(getattr(r, name), getattr(c, name), rtol=1e-8, atol=1e-6), name
    assert r.visible.tolist() == c.visible.tolist()
    assert np.allclose(r.d_area, c.d_area, atol=1e-8)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["c.csv"]  # no temporary file left behind


def test_read_csv_names_missing_columns(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("frame,t,count,area,width\n0,0.0,0,0,0\n")
    with pytest.raises(AnalysisError, match="height, total_area"):
        read_csv(p)
    p.write_text("frame,t,count,area,width,height,total_area\n0,0.0,zero,0,0,0,0\n")
    with pytest.raises(AnalysisError, match="line 2"):
        read_csv(p)
    with pytest.raises(AnalysisError, match="no such curves file"):
        read_csv(tmp_path / "missing.csv")
    p.write_text("")
    with pytest.raises(AnalysisError, match="empty"):
        read_csv(p)


def test_json_round_trip(tmp_path):
    c = _curves()
    p = write_json(c, tmp_path / "o.json")
    doc = json.loads(p.read_text())
    assert doc["frames"][2]["count"] == 2 and doc["frames"][2]["openings"][1]["id"] == 2
    assert doc["frames"][3]["visible"] is False
    r = read_json(p)
    assert r.count.tolist() == c.count.tolist()
    assert all(np.allclose(a, b, atol=1e-6) for a, b in zip(r.openings, c.openings))
    assert [i.tolist() for i in r.ids] == [i.tolist() for i in c.ids]
    assert r.info == {"threshold": 42}
    (tmp_path / "x.json").write_text('{"frames": 3}')
    with pytest.raises(AnalysisError, match="not an openings JSON"):
        read_json(tmp_path / "x.json")


def test_writers_create_a_missing_folder(tmp_path):
    """The rule of every command that writes (jaxlips.io.atomic): missing folders are made."""
    p = write_csv(_curves(), tmp_path / "new" / "deeper" / "c.csv")
    assert read_csv(p).count.tolist() == _curves().count.tolist()
    assert sorted(x.name for x in p.parent.iterdir()) == ["c.csv"]


def test_failed_write_leaves_the_old_file(tmp_path, monkeypatch):
    p = tmp_path / "c.csv"
    p.write_text("old\n")
    c = _curves()
    bad = Curves(**{**c.__dict__, "area": np.array([0.0, 1.0])})  # too short: zip stops, fine
    write_csv(bad, p)
    assert p.read_text().count("\n") == 3  # header + 2 rows, written whole
    import analysis.curves as curves_mod

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(curves_mod.csv, "writer", boom)
    p.write_text("old\n")
    with pytest.raises(RuntimeError):
        write_csv(c, p)
    assert p.read_text() == "old\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["c.csv"]
