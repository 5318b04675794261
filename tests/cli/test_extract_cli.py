"""``jaxlips extract``: outputs, help, and bad input (one-line error, exit 2, no partial file)."""

from __future__ import annotations

import csv
import json
import shutil

import cv2
import numpy as np
import pytest

from analysis import read_csv
from jaxlips.cli import main


def cli(argv, capsys):
    """Run ``jaxlips`` in-process; returns (exit status, stdout, stderr)."""
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture
def grid(shared):
    return shared("data", "real", "grid", "bbaf2n.mpg")


def test_all_outputs(grid, tmp_path, capsys):
    files = {k: tmp_path / f"x.{e}" for k, e in (("out", "csv"), ("plot", "png"), ("overlay", "jpg"), ("json", "json"))}
    rc, out, err = cli(["extract", str(grid), *sum(([f"--{k}", str(v)] for k, v in files.items()), [])], capsys)
    assert rc == 0, err
    assert "auto" in out and "method    lips" in out and "colour: lip hue" in out and "wrote" in out
    assert err == ""  # not a terminal: no progress line, and no warnings
    with open(files["out"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 75
    assert {"frame", "t", "count", "area", "width", "height", "total_area"} <= set(rows[0])
    t = np.array([float(r["t"]) for r in rows])
    assert np.allclose(np.diff(t), 0.04)
    curves = read_csv(files["out"])
    assert curves.count.max() >= 1
    doc = json.loads(files["json"].read_text())
    assert len(doc["frames"]) == 75
    assert f"box       {','.join(map(str, doc['box']))}" in out  # the box used is reported
    assert any(o["id"] >= 1 for f in doc["frames"] for o in f["openings"])
    for k in ("plot", "overlay"):
        img = cv2.imread(str(files[k]))
        assert img is not None and img.shape[0] > 100 and img.shape[1] > 400
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in files.values())


def test_given_box_fixed_threshold_and_progress(grid, tmp_path, capsys):
    out = tmp_path / "c.csv"
    rc, stdout, err = cli(
        ["extract", str(grid), "--box", "135,197,48,44", "--method", "threshold", "--threshold", "70", "--teeth", "--hull",
         "--out", str(out), "--progress"], capsys)
    assert rc == 0, err
    assert "frames" in err and "75/75" in err  # the progress line
    assert "135,197,48,44" in stdout and "threshold 70 (fixed)" in stdout
    assert len(read_csv(out)) == 75


def test_help_explains_every_option(capsys):
    rc, out, _ = cli(["extract", "--help"], capsys)
    assert rc == 0
    for opt in ("--box", "--method", "--threshold", "--teeth", "--hull", "--out", "--plot", "--overlay", "--json",
                "--progress", "--no-progress", "--work-width", "--min-area", "--no-mouth-check"):
        assert opt in out
    assert "automatic threshold" in out and "auto box" in out


def _error(argv, capsys, match):
    rc, out, err = cli(argv, capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert match in lines[0], lines[0]
    return lines[0]


def test_missing_file(tmp_path, capsys):
    _error(["extract", str(tmp_path / "nope.mp4"), "--out", str(tmp_path / "c.csv")], capsys, "no such file")
    assert not (tmp_path / "c.csv").exists()


def test_not_a_video(tmp_path, capsys):
    p = tmp_path / "notes.mp4"
    p.write_text("this is not a video\n" * 20)
    _error(["extract", str(p), "--out", str(tmp_path / "c.csv")], capsys, "cannot open")
    _error(["extract", str(tmp_path)], capsys, "is a folder")
    assert not (tmp_path / "c.csv").exists()


def test_truncated_mp4_is_an_error(shared, tmp_path, capsys):
    data = shared("data", "real", "pyfeat", "single_face.mp4").read_bytes()
    p = tmp_path / "cut.mp4"
    p.write_bytes(data[: len(data) // 2])  # the index (moov atom) is at the end
    out = tmp_path / "c.csv"
    out.write_text("previous run\n")
    _error(["extract", str(p), "--out", str(out)], capsys, "cannot open")
    assert out.read_text() == "previous run\n"  # untouched
    assert sorted(x.name for x in tmp_path.iterdir()) == ["c.csv", "cut.mp4"]


def test_truncated_mpeg_gives_the_decodable_frames(grid, tmp_path, capsys):
    p = tmp_path / "cut.mpg"
    data = grid.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    out = tmp_path / "c.csv"
    rc, stdout, err = cli(["extract", str(p), "--out", str(out)], capsys)
    assert rc == 0, err
    n = len(read_csv(out))
    assert 20 <= n < 75  # what could be decoded, no crash
    assert "Traceback" not in err


def test_zero_frame_video(tmp_path, capsys):
    p = tmp_path / "empty.avi"
    w = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 25, (64, 48))
    w.release()
    assert p.exists()
    line = _error(["extract", str(p), "--box", "0,0,32,16", "--out", str(tmp_path / "c.csv")], capsys, "")
    assert "no decodable frames" in line or "cannot open" in line
    assert not (tmp_path / "c.csv").exists()


def test_box_outside_the_frame(grid, tmp_path, capsys):
    _error(["extract", str(grid), "--box", "300,250,100,50", "--out", str(tmp_path / "c.csv")], capsys,
           "lies outside the 360x288 frame")
    assert not (tmp_path / "c.csv").exists()


def test_bad_box_and_threshold_syntax(grid, capsys):
    rc, _, err = cli(["extract", str(grid), "--box", "1,2,3"], capsys)
    assert rc == 2 and "--box" in err
    rc, _, err = cli(["extract", str(grid), "--threshold", "300"], capsys)
    assert rc == 2 and "1 to 255" in err


def test_output_folder_is_created_and_bad_outputs_refused(grid, tmp_path, capsys):
    out = tmp_path / "no" / "such" / "c.csv"
    rc, stdout, err = cli(["extract", str(grid), "--out", str(out)], capsys)
    assert rc == 0, err
    assert out.is_file() and len(read_csv(out)) == 75  # a missing output folder is created
    assert f"wrote     {out}" in stdout
    _error(["extract", str(grid), "--plot", str(tmp_path / "c.gif")], capsys, "unsupported image type")
    _error(["extract", str(grid), "--out", str(tmp_path / "a"), "--json", str(tmp_path / "a")], capsys, "same file")
    assert not (tmp_path / "c.gif").exists() and not (tmp_path / "a").exists()


def test_no_mouth_in_a_video(tmp_path, capsys):
    p = tmp_path / "grey.avi"
    w = cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 25, (160, 120))
    for _ in range(10):
        w.write(np.full((120, 160, 3), 128, np.uint8))
    w.release()
    _error(["extract", str(p), "--out", str(tmp_path / "c.csv")], capsys, "found no mouth")
    assert not (tmp_path / "c.csv").exists()
    # with a box: frames with no visible mouth are count 0, not an error
    rc, out, err = cli(["extract", str(p), "--box", "40,30,80,60", "--out", str(tmp_path / "c.csv")], capsys)
    assert rc == 0, err
    assert (read_csv(tmp_path / "c.csv").count == 0).all()


def test_variable_frame_rate_uses_timestamps(shared, tmp_path, capsys):
    src = shared("data", "real", "pyfeat", "noface_face.mov")
    out = tmp_path / "c.csv"
    rc, _, err = cli(["extract", str(src), "--box", "405,337,82,74", "--out", str(out)], capsys)
    assert rc == 0, err
    c = read_csv(out)
    cap = cv2.VideoCapture(str(src))
    ts = []
    while cap.read()[0]:
        ts.append(cap.get(cv2.CAP_PROP_POS_MSEC) / 1000)
    assert len(c) == len(ts) == 169
    assert np.allclose(c.t, ts, atol=2e-6)
    assert np.ptp(np.diff(c.t)) > 0.01  # really variable


def test_output_replaced_atomically(grid, tmp_path, capsys, monkeypatch):
    """A write that fails midway (the disk fills after some rows) leaves the previous file as it was
    and no partial or temporary file; a write that succeeds replaces it whole."""
    import analysis.curves

    out = tmp_path / "c.csv"
    out.write_text("old\n")
    real_writer = analysis.curves.csv.writer

    class FailingWriter:
        def __init__(self, fh, **kw):
            self._w, self.rows = real_writer(fh, **kw), 0

        def writerow(self, row):
            if self.rows == 10:
                raise OSError(28, "No space left on device")
            self.rows += 1
            return self._w.writerow(row)

    with monkeypatch.context() as m:
        m.setattr(analysis.curves.csv, "writer", FailingWriter)
        line = _error(["extract", str(grid), "--out", str(out)], capsys, str(out))
    assert "No space left on device" in line and "cannot write" in line
    assert out.read_text() == "old\n"  # the previous file, untouched
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.csv"]  # no partial or temporary file
    rc, _, err = cli(["extract", str(grid), "--out", str(out)], capsys)
    assert rc == 0, err
    assert out.read_text().startswith("frame,t,count") and len(read_csv(out)) == 75
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.csv"]
    shutil.rmtree(tmp_path)


# ---------------------------------------------------------------- truncated video (#14 item 6)


def _cut(src, dst, nbytes):
    dst.write_bytes(src.read_bytes()[:nbytes])
    return dst


def test_truncated_video_warns_and_strict_fails(grid, tmp_path, capsys):
    clip = _cut(grid, tmp_path / "cut.mpg", 20_000)
    out = tmp_path / "c.csv"
    rc, stdout, err = cli(["extract", str(clip), "--out", str(out)], capsys)
    assert rc == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxlips extract: warning:"), err
    assert "decoded 3 frames" in err and "the container announces 3" in err and "truncated" in err
    assert out.exists()
    out.unlink()
    rc, stdout, err = cli(["extract", str(clip), "--out", str(out), "--strict"], capsys)
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxlips extract: error:") and "truncated" in err, err
    assert not out.exists()  # nothing written


def test_decode_shortfall_counts_against_announced_frames():
    from analysis.video import VideoInfo, decode_shortfall

    info = VideoInfo("not-a-file.mp4", 320, 240, 25.0, 75)
    msg = decode_shortfall(info, np.arange(3) * 0.04)
    assert msg is not None and "decoded 3 of the 75 frames the container announces" in msg
    assert decode_shortfall(info, np.arange(75) * 0.04) is None
    # tal80dlc-like: 120 fps announced, every other index entry empty, the same duration decoded
    assert decode_shortfall(VideoInfo("x.avi", 320, 240, 120.16, 794), np.arange(397) * 0.01664) is None


def test_tal80dlc_avi_does_not_warn(shared, tmp_path, capsys):
    # the container announces ~120 fps and 2x the frames that decode; the decoded ones cover its duration
    clip = shared("data", "real", "tal80dlc", "videos", "116_aud.avi")
    rc, stdout, err = cli(["extract", str(clip), "--strict", "--out", str(tmp_path / "c.csv")], capsys)
    assert rc == 0, err
    assert err == ""


def test_truncated_containers_are_recognised(grid, shared, tmp_path):
    from analysis.video import container_cut

    mp4 = tmp_path / "w.mp4"
    w = cv2.VideoWriter(str(mp4), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (64, 48))
    for k in range(10):
        w.write(np.full((48, 64, 3), 20 * k, np.uint8))
    w.release()
    tal = shared("data", "real", "tal80dlc", "videos", "116_aud.avi")
    for src in (grid, tal, mp4):  # MPEG-PS, RIFF/AVI, ISO BMFF
        assert container_cut(src) is None, src
        n = src.stat().st_size
        cut = container_cut(_cut(src, tmp_path / f"half{src.suffix}", n // 2))
        assert cut is not None and cut[1] == n // 2 and cut[0] > n // 2, src
        if src is tal:
            assert cut[0] == n  # the RIFF header announces the whole file


# ---------------------------------------------------------------- --plot's event lines (#14 item 8)


def _curves_with_events(n_events):
    from analysis import Curves
    from analysis.tracking import Event

    n = 60
    t = np.arange(n) / 60.0
    z = np.zeros(n)
    events = tuple(Event("merge" if k % 2 else "split", 2 + k, t[2 + k], (1,), (2,)) for k in range(n_events))
    return Curves(frame=np.arange(n), t=t, count=np.ones(n, int), area=z, width=z, height=z, total_area=z,
                  events=events)


def _event_lines(fig):
    return [ln for ax in fig.axes for ln in ax.get_lines() if (ln.get_gid() or "").startswith("event-")]


def test_plot_draws_few_events_with_a_legend(tmp_path):
    from analysis.plots import curves_figure, plot_curves

    fig = curves_figure(_curves_with_events(3), title="clip.mp4")
    assert len(_event_lines(fig)) == 3 * 6  # every panel
    (legend,) = fig.legends
    labels = [x.get_text() for x in legend.get_texts()]
    assert labels == ["merge (1)", "split (2)"]
    assert plot_curves(_curves_with_events(3), tmp_path / "c.png").stat().st_size > 1000


def test_plot_leaves_out_many_events():
    from analysis.plots import MAX_EVENT_LINES, curves_figure

    fig = curves_figure(_curves_with_events(45), title="clip.mp4")
    assert _event_lines(fig) == [] and not fig.legends
    assert "45 merge/split events" in fig._suptitle.get_text()
    assert MAX_EVENT_LINES < 10
    assert not _event_lines(curves_figure(_curves_with_events(0)))
