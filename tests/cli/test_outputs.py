"""Writing outputs: checked before any work, one line naming the user's path on failure, mode 0644.

Every case here failed on the main of session 3 (issue #14, "Output problems"): a bad output location
was found after the work, with a traceback naming a temporary file, and files written through a
temporary file had mode 0600.
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import time

import pytest

from jaxlips.errors import OutputError
from jaxlips.io.atomic import atomic_path, check_writable, file_mode


def _jaxlips(*argv, timeout=300):
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "jaxlips.cli", *map(str, argv)], capture_output=True, text=True,
                       timeout=timeout)
    return p, time.perf_counter() - t0


@pytest.fixture
def blocked(tmp_path):
    """A path whose parent is a file: no folder can be made there (as root too)."""
    f = tmp_path / "a_file"
    f.write_text("x")
    return f / "out"


def test_simulate_refuses_a_bad_output_folder_before_simulating(blocked):
    p, _ = _jaxlips("simulate", "single", "--resolution", "coarse", "--duration", "0.05", "--out", blocked)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and "simulated frame" not in p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and str(blocked) in lines[0] and "cannot write" in lines[0], p.stderr


def test_simulate_refuses_a_bad_video_path_before_simulating(blocked):
    p, _ = _jaxlips("simulate", "single", "--resolution", "coarse", "--duration", "0.05", "--video", blocked / "v.mp4")
    assert p.returncode == 2 and "simulated frame" not in p.stderr and "Traceback" not in p.stderr
    assert str(blocked / "v.mp4") in p.stderr and ".v." not in p.stderr  # the user's path, not a temporary one


def test_niftysim_refuses_a_bad_output_before_running(shared, blocked):
    model = shared("reference", "niftysim", "models", "cubehex10.xml")
    p, _ = _jaxlips("niftysim", model, "--out", blocked / "u.txt")
    assert p.returncode == 2 and "Traceback" not in p.stderr and "wrote" not in p.stderr
    assert str(blocked / "u.txt") in p.stderr


def test_atomic_writer_names_the_target_and_leaves_nothing(tmp_path):
    target = tmp_path / "v.mp4"
    with pytest.raises(OutputError, match=str(target)):
        with atomic_path(target) as tmp:
            raise OSError(28, "No space left on device", str(tmp))
    assert list(tmp_path.iterdir()) == []


def test_files_get_the_mode_of_a_plain_open(tmp_path):
    out = tmp_path / "data.txt"
    with atomic_path(out) as tmp:
        tmp.write_text("hello")
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    assert stat.S_IMODE(os.stat(out).st_mode) == stat.S_IMODE(os.stat(plain).st_mode) == file_mode()


def test_check_writable_creates_nothing_and_refuses_files_as_folders(tmp_path):
    check_writable(tmp_path / "new" / "deeper", folder=True)
    assert list(tmp_path.iterdir()) == []  # missing folders are made when the output is written
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        check_writable(f, folder=True)
    with pytest.raises(OutputError, match="is a folder"):
        check_writable(tmp_path)


def test_simulate_summary_holds_one_duration(tmp_path):
    # issue #14 item 8: single.json held "parameters": {"duration": 1.0} (the preset's) beside the
    # top-level "duration" of the run
    import json

    from jaxlips.cli.simulate import run_scenario

    run_scenario("single", resolution="coarse", duration=0.05, out=str(tmp_path))
    summary = json.loads((tmp_path / "single.json").read_text())
    assert "duration" not in summary["parameters"]
    assert summary["duration"] == pytest.approx(0.05) and summary["frames"] == 3
    assert json.dumps(summary).count('"duration"') == 1
