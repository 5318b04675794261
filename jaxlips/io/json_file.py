"""JSON outputs: NumPy values made plain (arrays to lists, NaN/inf to null), written atomically."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from jaxlips.io.atomic import atomic_open

__all__ = ["jsonable", "write_json"]


def jsonable(value):
    """``value`` with dicts, lists, tuples, NumPy scalars and arrays made plain JSON types; non-finite
    floats become None (JSON has no NaN); objects with ``as_tuple()`` (boxes) become lists."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if hasattr(value, "as_tuple"):
        return list(value.as_tuple())
    return value


def write_json(path: str | os.PathLike, value, *, indent: int = 1) -> Path:
    """Write ``jsonable(value)`` to ``path`` whole or not at all; returns the path."""
    with atomic_open(path, "w") as fh:
        json.dump(jsonable(value), fh, indent=indent)
    return Path(path)
