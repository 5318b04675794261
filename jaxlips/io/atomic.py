"""Output files written whole or not at all: a temporary file beside the target, renamed at the end.

Every file gets the mode a plain ``open(path, "w")`` would give it (0666 less the umask, 0644 by
default), not the 0600 of a temporary file, and every failure to write is an
:class:`~jaxlips.errors.OutputError` that names the user's path, never the temporary one. Missing
folders are created (the same rule for every command that writes).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from jaxlips.errors import OutputError

__all__ = ["atomic_path", "atomic_open", "check_writable", "file_mode"]


def file_mode() -> int:
    """0666 less the process umask (the mode of a file made by ``open``)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def check_writable(path: str | os.PathLike, *, folder: bool = False, formats: tuple[str, ...] | None = None) -> Path:
    """Check, before any work, that ``path`` (a file, or a folder when ``folder``) can be written:
    a probe file is made and removed in the nearest folder that exists on the way to it. Nothing is
    created: missing folders are made when the output is written.

    ``formats``: the file types allowed, by suffix without the dot (``("png", "pdf", "svg")``;
    ``jpeg`` counts as ``jpg``).

    Raises:
        OutputError: the location cannot be written, or its type is not one of ``formats`` (one line
            naming ``path``).
    """
    path = Path(path)
    if formats is not None:
        ext = path.suffix.lower().lstrip(".").replace("jpeg", "jpg")
        if ext not in formats:
            raise OutputError(f"{path}: unsupported image type {path.suffix or '(none)'}; use {', '.join(formats)}")
    if folder and path.exists() and not path.is_dir():
        raise OutputError(f"cannot write into {path}: it exists and is not a folder")
    if not folder and path.is_dir():
        raise OutputError(f"cannot write {path}: it is a folder")
    where = path if folder else path.parent
    while not where.exists() and where != where.parent:
        where = where.parent
    if not where.is_dir():
        raise OutputError(f"cannot write {path}: {where} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=where, prefix=".jaxlips-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the target's folder (with the target's suffix, or ``suffix``, so
    writers that look at the extension work); on success it is renamed to ``path`` with the mode of
    :func:`file_mode`, on any error it is deleted. The target's folder is created if missing.

    Raises:
        OutputError: writing failed (an ``OSError`` anywhere, reported with ``path``).
    """
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=suffix or path.suffix or ".tmp")
        os.close(fd)
        tmp = Path(name)
        yield tmp
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except OSError as exc:
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """:func:`atomic_path` with the temporary file opened: ``mode`` ``"w"`` (text, UTF-8, ``newline=""``)
    or ``"wb"``. The file appears at ``path`` whole when the block ends without error, else not at all."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        kw = {} if mode == "wb" else {"encoding": "utf-8", "newline": ""}
        with open(tmp, mode, **kw) as fh:
            yield fh
