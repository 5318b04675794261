"""Locating the project's shared reference data (never bundled with the package).

The reference NiftySim runs and the real mouth videos live in a read-only folder ``shared/`` that
sits beside the project checkout (``<repo>/../shared``). ``$JAXLIPS_SHARED`` overrides the location.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["shared_root", "shared_path"]

_REPO_ROOT = Path(__file__).resolve().parent.parent


def shared_root() -> Path:
    """The shared data folder: ``$JAXLIPS_SHARED`` if set, else ``<repo root>/../shared``."""
    env = os.environ.get("JAXLIPS_SHARED")
    if env:
        return Path(env).expanduser().resolve()
    return (_REPO_ROOT.parent / "shared").resolve()


def shared_path(*parts: str) -> Path:
    """Path of a file or folder inside the shared data folder (it may not exist)."""
    return shared_root().joinpath(*parts)
