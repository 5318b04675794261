"""The command line's persistent XLA compilation cache: a second run skips the compiling.

A fit compiles its programs in every new process: the README's TaL fit (``jaxlips fit … --video``,
coarse mesh) compiled 34 s of XLA programs in ~100 s, the residuals with their forward-mode Jacobian
7–8 s each, the batched simulations 3 s each. JAX can keep compiled programs on disk and load them
in a later process whose program, shapes, XLA flags and versions are the same. The ``jaxlips``
command turns that on by default (:func:`enable`, called by :func:`jaxlips.cli.main` before JAX is
imported), so that a user's second fit of a clip, or any run with the same shapes (the demo, a preset
rerun with other values), loads instead of compiling. Measured here (2-vCPU VM,
``benchmarks/bench_xla_cache.py``: cache off, empty, filled, side by side): ``jaxlips demo`` 62.7 /
68.3 / 48.4 s and 69.2 / 66.7 / 53.9 s (0.77–0.78x filled); the README's TaL fit (``--from 0
--duration 0.45``, no video) 83.5 / 82.4 / 61.0 s (0.73x); the filled cache held 1 MB. ``jaxlips simulate``
gains nothing: its simulation compiles in under a second (1 s of paper ``single``: 7.5 / 7.5 / 6.3 s and
7.7 / 7.7 / 7.4 s), below JAX's floor.

Where: ``$JAXLIPS_XLA_CACHE`` if set, else ``$XDG_CACHE_HOME/jaxlips/xla`` (default
``~/.cache/jaxlips/xla``), a folder only its owner can read or write (JAX runs what it loads from
there: its documentation calls the cache trusted). ``JAXLIPS_XLA_CACHE=off`` (or ``0``, ``no``,
``false``, empty) turns it off. A process that already sets ``JAX_COMPILATION_CACHE_DIR`` keeps its
own (the test suite's, a corpus worker's). The cache holds at most :data:`MAX_BYTES` (JAX evicts
the least recently used programs; ``JAX_COMPILATION_CACHE_MAX_SIZE`` overrides it) and only programs
that took at least JAX's default 1 s to compile. Where the folder cannot be made (a read-only home),
or others may write into it (group or world write permission), the run goes on without it. The library itself (``import jaxlips``) does not touch the cache: that is
the calling program's choice.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

__all__ = ["ENV", "MAX_BYTES", "OFF", "cache_folder", "enable"]

#: The environment variable that places the cache (a folder) or turns it off (:data:`OFF`).
ENV = "JAXLIPS_XLA_CACHE"
#: Its values that turn the cache off (case-insensitive).
OFF = ("off", "0", "no", "false", "")
#: The cache's size limit (bytes) unless ``JAX_COMPILATION_CACHE_MAX_SIZE`` is set: 2 GiB, some
#: hundreds of fits' programs (the README's TaL fit wrote 22 MB).
MAX_BYTES = 2 * 1024**3


def cache_folder(environ: dict[str, str] | None = None) -> Path | None:
    """The folder :func:`enable` would use under ``environ`` (default ``os.environ``), or None when
    :data:`ENV` turns the cache off."""
    env = os.environ if environ is None else environ
    if ENV in env:
        value = env[ENV].strip()
        return None if value.lower() in OFF else Path(value).expanduser()
    base = env.get("XDG_CACHE_HOME", "").strip()
    return (Path(base).expanduser() if base else Path.home() / ".cache") / "jaxlips" / "xla"


def enable() -> Path | None:
    """Point JAX's persistent compilation cache at :func:`cache_folder` (made, mode 0700, if missing)
    unless the process sets ``JAX_COMPILATION_CACHE_DIR`` already or the cache is off; returns the
    folder in use (None: no cache by this rule). Takes effect before the first compilation: through
    the environment before JAX is imported, through ``jax.config`` after."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    folder = cache_folder()
    if folder is None:
        return None
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        mode = folder.stat().st_mode
    except OSError:
        return None
    if not os.access(folder, os.W_OK | os.X_OK) or (os.name == "posix" and mode & 0o022):
        return None  # not ours to write, or others may write there: programs loaded from it are run
    os.environ["JAX_COMPILATION_CACHE_DIR"] = str(folder)
    os.environ.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(MAX_BYTES))
    jax = sys.modules.get("jax")
    if jax is not None:  # imported already (a caller's program): its config read the environment then
        jax.config.update("jax_compilation_cache_dir", str(folder))
        jax.config.update("jax_compilation_cache_max_size", int(os.environ["JAX_COMPILATION_CACHE_MAX_SIZE"]))
    return folder
