"""The command line's help and noise (#14 item 7): fast --help without jax, plain text, every option
with its default, the README's synopsis in step with --help, one box syntax, OpenCV's own log lines
silenced, dev.py's jobs listed, the demo's output folder ignored by git."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

from jaxlips.cli import build_parser
from jaxlips.cli.help_text import BOX_METAVAR

ROOT = Path(__file__).resolve().parents[2]
COMMANDS = ("niftysim", "extract", "simulate", "fit", "demo")


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def _options(p: argparse.ArgumentParser) -> list[str]:
    return [o for a in p._actions for o in a.option_strings if o.startswith("--") and o != "--help"]


def test_every_subcommand_is_registered():
    assert set(COMMANDS) <= set(_subparsers())


def test_help_does_not_import_jax():
    code = (
        "import sys\n"
        "from jaxlips.cli import main\n"
        f"for argv in [['--help']] + [[c, '--help'] for c in {COMMANDS!r}]:\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit as e:\n"
        "        assert e.code == 0, (argv, e.code)\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('jax', 'jaxlib', 'equinox', 'optimistix'))\n"
        "assert not heavy, heavy\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip().endswith("ok"), r.stderr[-2000:]
    assert "usage: jaxlips simulate" in r.stdout


def test_help_is_plain_text():
    for name, p in _subparsers().items():
        text = p.format_help()
        assert "``" not in text, name
        assert not re.search(r":(func|mod|class|meth|data|attr):", text), name
        assert not re.search(r"(?<!\w)`[^`'\n]+`", text), name


def test_simulate_options_have_defaults_and_units():
    p = _subparsers()["simulate"]
    for a in p._actions:
        if a.option_strings and "--help" not in a.option_strings:
            assert a.help and "default" in a.help, a.option_strings
    helps = {a.option_strings[0]: a.help for a in p._actions if a.option_strings}
    assert "per second" in helps["--fps"] and "60" in helps["--fps"]
    assert "dimensionless" in helps["--glue-strength"] and "0.08" in helps["--glue-strength"]
    assert "per s" in helps["--evaporation-rate"]
    assert "dimensionless" in helps["--lambda-max"]
    assert "moisture units" in helps["--initial-moisture"] and "100" in helps["--initial-moisture"]
    assert "float32" in helps["--dtype"] and "in s" in helps["--duration"]
    assert "pixels" in helps["--mouth-px"] and "480" in helps["--mouth-px"]


def test_simulate_help_states_the_solver_default_lambda_max():
    from jaxlips.cli.simulate import HELP_LAMBDA_MAX
    from jaxlips.lips.constants import DEFAULT_LAMBDA_MAX

    assert HELP_LAMBDA_MAX == DEFAULT_LAMBDA_MAX


def test_simulate_lists_the_presets_scenarios():
    # the parser's choices are written out (no jax for --help): they must be the presets'
    import jaxlips
    from jaxlips.cli.simulate import SCENARIO_NAMES

    assert SCENARIO_NAMES == tuple(jaxlips.SCENARIOS)
    (action,) = [a for a in _subparsers()["simulate"]._actions if a.dest == "scenario"]
    assert set(action.choices) == set(SCENARIO_NAMES)


def test_import_jaxlips_imports_nothing_heavy():
    code = (
        "import sys\n"
        "import jaxlips\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('analysis', 'fitting', 'cv2', 'matplotlib', 'jax'))\n"
        "assert not heavy, heavy\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]


def test_readme_synopsis_lists_every_option():
    readme = (ROOT / "README.md").read_text()
    block = readme[readme.index("## Command line"):]
    block = block[block.index("```") + 3:]
    block = block[:block.index("```")]
    lines = {ln.split()[1]: ln for ln in block.strip().splitlines() if ln.startswith("jaxlips ")}
    for name, p in _subparsers().items():
        assert name in lines, f"README's synopsis has no line for jaxlips {name}"
        missing = [o for o in _options(p) if not re.search(re.escape(o) + r"(?![\w-])", lines[name])]
        assert not missing, f"jaxlips {name}: README's synopsis lacks {missing}"


def test_one_box_syntax_everywhere():
    readme = (ROOT / "README.md").read_text()
    seen = 0
    for name, p in _subparsers().items():
        for a in p._actions:
            if "--box" in a.option_strings:
                assert a.metavar == BOX_METAVAR, name
                assert f"--box {BOX_METAVAR}" in p.format_help(), name
                seen += 1
    assert seen >= 2  # extract and fit
    assert re.findall(r"--box [^\s\]]+", readme.split("## Command line")[1].split("```")[1]) == [
        f"--box {BOX_METAVAR}"] * seen


@pytest.mark.parametrize("content", [b"this is a text file, not a video\n", b""], ids=["text", "empty"])
def test_not_a_video_prints_only_our_line(tmp_path, content):
    bad = tmp_path / ("notes.txt" if content else "empty.mp4")
    bad.write_bytes(content)
    r = subprocess.run([sys.executable, "-m", "jaxlips.cli", "extract", str(bad)], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxlips extract: error:"), r.stderr
    assert "WARN" not in r.stderr and r.stdout == ""


def test_dev_py_help_lists_every_job():
    r = subprocess.run([sys.executable, str(ROOT / "dev.py")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    for job in ("setup", "demo", "test"):
        assert f"python3 dev.py {job}" in r.stdout, job


def test_demo_output_folder_is_ignored():
    lines = (ROOT / ".gitignore").read_text().splitlines()
    assert any(ln.strip().rstrip("/").lstrip("/") == "jaxlips-demo" for ln in lines)


def test_fit_help_states_the_first_opening_window_s_limit():
    """The help is written without importing fitting (no jax): its figure must follow the code's."""
    from fitting.window import LEAD, MAX_DURATION

    text = " ".join(_subparsers()["fit"].description.split())
    assert f"from {LEAD:g} s before the first open frame" in text
    assert f"at most {MAX_DURATION:g} s)" in text
