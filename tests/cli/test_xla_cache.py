"""The command line's persistent XLA compilation cache (jaxlips.xla_cache): where it goes, how it is
turned off, and that a second run loads the simulation's program instead of compiling it."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxlips import xla_cache


def test_the_folder_follows_the_environment(tmp_path):
    home = Path.home()
    assert xla_cache.cache_folder({}) == home / ".cache" / "jaxlips" / "xla"
    assert xla_cache.cache_folder({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "jaxlips" / "xla"
    assert xla_cache.cache_folder({"XDG_CACHE_HOME": str(tmp_path), "JAXLIPS_XLA_CACHE": str(tmp_path / "c")}) == tmp_path / "c"
    assert xla_cache.cache_folder({"JAXLIPS_XLA_CACHE": "~/x"}) == home / "x"
    for off in ("off", "OFF", "0", "no", "false", "", "  "):
        assert xla_cache.cache_folder({"JAXLIPS_XLA_CACHE": off}) is None, off


def test_enable_keeps_a_process_s_own_cache_and_refuses_a_folder_others_may_write(tmp_path, monkeypatch):
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "own"))
    monkeypatch.setenv("JAXLIPS_XLA_CACHE", str(tmp_path / "ours"))
    assert xla_cache.enable() == tmp_path / "own" and not (tmp_path / "ours").exists()
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
    monkeypatch.setenv("JAXLIPS_XLA_CACHE", "off")
    assert xla_cache.enable() is None and "JAX_COMPILATION_CACHE_DIR" not in os.environ
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("JAXLIPS_XLA_CACHE", str(shared))
    assert xla_cache.enable() is None and "JAX_COMPILATION_CACHE_DIR" not in os.environ
    blocked = tmp_path / "file"
    blocked.write_text("")
    monkeypatch.setenv("JAXLIPS_XLA_CACHE", str(blocked / "xla"))  # under a file: cannot be made
    assert xla_cache.enable() is None and "JAX_COMPILATION_CACHE_DIR" not in os.environ


def _simulate(tmp_path, env, name):
    cmd = [sys.executable, "-m", "jaxlips.cli", "simulate", "nonsticky", "--resolution", "coarse", "--duration", "0.05",
           "--out", str(tmp_path / name)]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stderr


def test_a_second_run_loads_the_simulation_from_the_cache(tmp_path):
    """``jaxlips simulate`` (its progress reported between the parts of the run, not from inside the
    program: JAX does not cache a program with a host callback). JAX writes only programs that took
    1 s to compile; the floor is lowered for the test."""
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "JAXLIPS_XLA_CACHE")}
    env.update(XDG_CACHE_HOME=str(tmp_path / "xdg"), JAX_LOG_COMPILES="1", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    err = _simulate(tmp_path, env, "first")
    folder = tmp_path / "xdg" / "jaxlips" / "xla"
    assert stat.S_IMODE(folder.stat().st_mode) & 0o077 == 0, oct(folder.stat().st_mode)  # the owner's only
    entries = sorted(p.name for p in folder.iterdir())
    assert any(n.startswith("jit__frames") for n in entries), entries
    assert "Persistent compilation cache hit for 'jit__frames'" not in err
    err = _simulate(tmp_path, env, "second")
    assert "Persistent compilation cache hit for 'jit__frames'" in err, err[-2000:]
    a, b = (np.load(tmp_path / n / "nonsticky.npz") for n in ("first", "second"))
    assert set(a.files) == set(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
    env["JAXLIPS_XLA_CACHE"] = "off"
    err = _simulate(tmp_path, env, "off")
    assert "Persistent compilation cache hit" not in err


@pytest.mark.parametrize("argv", [["--help"], ["simulate", "--help"]])
def test_help_makes_no_cache(tmp_path, argv):
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "JAXLIPS_XLA_CACHE")}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    done = subprocess.run([sys.executable, "-m", "jaxlips.cli", *argv], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and not (tmp_path / "jaxlips").exists()
