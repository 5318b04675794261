"""The README's library examples run as printed (the command-line synopsis is checked in tests/cli)."""

from __future__ import annotations

import re
from pathlib import Path


README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_the_readme_has_its_library_examples():
    blocks = _python_blocks()
    assert len(blocks) == 2, "update this test when the README's Python examples change"
    assert "jaxlips.mouth_mesh" in blocks[0] and "jaxlips.simulate(" in blocks[0]
    assert "read_niftysim" in blocks[1]


def test_the_lip_pipeline_example_runs(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(_python_blocks()[0], "README.md (lip pipeline)", "exec"), ns)  # noqa: S102
    m = ns["metrics"]
    assert set(m) >= {"area", "width", "height", "count"}
    assert 0.05 < float(m["width"]) <= 1.0 and float(m["height"]) > 0  # 0.5 s of pull opens the mouth
    assert ns["traj"].u.shape[0] == 30  # 0.5 s at the scene's 60 fps


def test_the_niftysim_example_runs(shared, monkeypatch):
    model = shared("reference", "niftysim", "models", "cubehex10.xml")
    monkeypatch.chdir(model.parent)
    ns: dict = {}
    exec(compile(_python_blocks()[1], "README.md (NiftySim)", "exec"), ns)  # noqa: S102
    traj = ns["traj"]
    assert traj.u.ndim == 3 and traj.u.shape[2] == 3 and traj.u_final.shape == traj.u.shape[1:]
    assert float(abs(traj.u_final).max()) > 0


def test_the_simulate_and_extract_examples_run_as_printed(monkeypatch, tmp_path):
    """The README's "simulate the paper's single opening, render it and measure it" commands."""
    import shlex

    from jaxlips.cli import main

    text = README.read_text()
    block = text[text.index("For example, simulate the paper's single opening"):]
    block = block[block.index("```") + 3: block.index("```", block.index("```") + 3)]
    commands = [ln for ln in block.strip().splitlines() if ln.startswith("jaxlips ")]
    assert [c.split()[1] for c in commands] == ["simulate", "extract"]
    monkeypatch.chdir(tmp_path)
    for line in commands:
        assert main(shlex.split(line)[1:]) == 0, line
    for f in ("runs/single.npz", "runs/single.json", "runs/single.mp4", "runs/sim.png", "runs/single.csv",
              "runs/video.png", "runs/sheet.png"):
        assert (tmp_path / f).stat().st_size > 0, f
