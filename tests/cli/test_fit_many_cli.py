"""``jaxlips fit-many`` and the fit options it shares with ``jaxlips fit``: bad input, defaults in --help."""

from __future__ import annotations

import re

import pytest

from jaxlips.cli import main
from jaxlips.cli.fit import HELP_START


def _run(argv, capsys):
    rc = main(argv)
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.mark.parametrize("argv, message", [
    (["fit-many", "--out", "{tmp}/c"], "no clips"),
    (["fit-many", "a.mp4", "--out", "{tmp}/c", "--workers", "0"], "--workers must be at least 1"),
    (["fit-many", "a.mp4", "--out", "{tmp}/c", "--scheduler", "tcp://h:8786", "--workers", "2"], "--scheduler"),
    (["fit-many", "--list", "{tmp}/missing.txt", "--out", "{tmp}/c"], "cannot read the clip list"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    rc, _, err = _run([a.replace("{tmp}", str(tmp_path)) for a in argv], capsys)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("jaxlips fit-many: error:") and message in err, err


def test_the_start_defaults_in_help_are_the_fits():
    from fitting.problem import DEFAULT_START
    from jaxlips.lips.constants import GLUE_STRENGTH
    from jaxlips.lips.muscles import DEFAULT_MUSCLE_GAIN, DEFAULT_RISE

    said = dict(re.findall(r"(\w+) ([0-9.]+)", HELP_START))
    assert float(said["glue_strength"]) == GLUE_STRENGTH
    assert float(said["evaporation_rate"]) == DEFAULT_START["evaporation_rate"]
    assert float(said["muscle_gain"]) == DEFAULT_MUSCLE_GAIN
    assert "onset" in HELP_START
    assert float(said["rise"]) == DEFAULT_RISE
