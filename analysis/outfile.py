"""Output files written whole or not at all: a temporary file in the target folder, renamed at the end."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ._errors import AnalysisError

__all__ = ["check_writable", "atomic_output"]


def check_writable(path: str | os.PathLike) -> Path:
    """Raise AnalysisError now (before any work) if ``path`` could not be created."""
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise AnalysisError(f"output {p} is a folder")
    if not folder.is_dir():
        raise AnalysisError(f"output folder does not exist: {folder}")
    if not os.access(folder, os.W_OK):
        raise AnalysisError(f"output folder is not writable: {folder}")
    return p


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """Open a temporary file next to ``path``; on success rename it to ``path``, else delete it.

    ``mode`` "w" (text, utf-8, newline="") or "wb". The rename is atomic on one file system, so a
    reader never sees a half-written file and an interrupted run leaves the old file (if any).
    """
    p = check_writable(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent if str(p.parent) else ".")
    try:
        if "b" in mode:
            fh = os.fdopen(fd, mode)
        else:
            fh = os.fdopen(fd, mode, encoding="utf-8", newline="")
        with fh:
            yield fh
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
