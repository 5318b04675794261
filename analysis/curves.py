"""The result of an analysis (:class:`Curves`) and its files: curves CSV and openings JSON.

CSV: one row per frame, columns :data:`CSV_COLUMNS` (``frame,t,count,area,width,height,total_area``
required, then ``d_width,d_area``, the frame-to-frame differences, and ``visible``, 1 where
the mouth check passed). Metrics are normalised by the
mouth width (area by its square), ``t`` is in seconds from the video's timestamps.

JSON: ``{"format": "jaxlips-openings", "version": 1, "box": [x, y, w, h], "mouth_width_px": w,
"info": {...}, "columns": [...], "frames": [{"frame", "t", "count", "visible", "openings": [{"id", "area",
"width", "height", "cx", "cy", "left", "top"}, ...]}, ...], "events": [{"kind", "frame", "t",
"parents", "children"}, ...]}``.

Both are written atomically (temporary file in the target folder, then a rename; a missing
folder is created), by :mod:`jaxlips.io.atomic`.
"""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jaxlips.io.json_file import jsonable

from jaxlips.io.atomic import atomic_open

from .errors import AnalysisError
from .metrics import OPENING_COLUMNS, frame_difference
from .roi import Box
from .tracking import Event

__all__ = ["Curves", "CSV_COLUMNS", "REQUIRED_COLUMNS", "write_csv", "read_csv", "write_json", "read_json"]

REQUIRED_COLUMNS = ("frame", "t", "count", "area", "width", "height", "total_area")
CSV_COLUMNS = REQUIRED_COLUMNS + ("d_width", "d_area", "visible")


@dataclass(frozen=True, eq=False)
class Curves:
    """Per-frame mouth-opening metrics of one video (all arrays of shape (n_frames,)).

    ``frame`` (int), ``t`` (s), ``count`` (int), the largest opening's ``area``, ``width``,
    ``height`` and the ``total_area`` of all openings, normalised by the mouth width ``W =
    mouth_width_px`` (area by ``W**2``). ``openings[i]``: (k_i, 7) metrics of frame i's openings
    (columns :data:`analysis.metrics.OPENING_COLUMNS`, largest first) and ``ids[i]``: their
    tracked identities (k_i,). ``events``: merges and splits. ``box``: the box used (input px).
    ``info``: how the analysis was run (threshold and its rule, kernel, work width, auto box, ...).
    """

    frame: np.ndarray
    t: np.ndarray
    count: np.ndarray
    area: np.ndarray
    width: np.ndarray
    height: np.ndarray
    total_area: np.ndarray
    visible: np.ndarray | None = None
    openings: tuple[np.ndarray, ...] = ()
    ids: tuple[np.ndarray, ...] = ()
    events: tuple[Event, ...] = ()
    box: Box | None = None
    mouth_width_px: float = float("nan")
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    @property
    def d_width(self) -> np.ndarray:
        """Frame-to-frame difference of the largest opening's width (paper's derivative)."""
        return frame_difference(self.width)

    @property
    def d_area(self) -> np.ndarray:
        """Frame-to-frame difference of the largest opening's area."""
        return frame_difference(self.area)

    def column(self, name: str) -> np.ndarray:
        """A CSV column by name."""
        if name not in CSV_COLUMNS:
            raise AnalysisError(f"unknown column {name!r}; columns are {', '.join(CSV_COLUMNS)}")
        if name == "visible" and self.visible is None:
            return np.ones(len(self), dtype=bool)
        return getattr(self, name)


def _fmt(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else "nan"


def write_csv(curves: Curves, path: str | os.PathLike) -> Path:
    """Write the curves CSV (:data:`CSV_COLUMNS`) atomically; returns the path."""
    cols = [curves.column(c) for c in CSV_COLUMNS]
    with atomic_open(path, "w") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for row in zip(*cols):
            w.writerow(
                [int(row[0]), f"{row[1]:.6f}", int(row[2])]
                + [f"{v:.9g}" for v in row[3:-1]]
                + [int(bool(row[-1]))]
            )
    return Path(path)


def read_csv(path: str | os.PathLike) -> Curves:
    """Read a curves CSV; raises AnalysisError naming any missing required column."""
    p = Path(path)
    if not p.is_file():
        raise AnalysisError(f"no such curves file: {p}")
    with open(p, newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        if header is None:
            raise AnalysisError(f"{p} is empty (expected a header row {','.join(REQUIRED_COLUMNS)})")
        header = [h.strip() for h in header]
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise AnalysisError(f"{p} lacks required column(s): {', '.join(missing)}")
        cols = REQUIRED_COLUMNS + (("visible",) if "visible" in header else ())
        idx = [header.index(c) for c in cols]
        rows = []
        for line_no, row in enumerate(reader, start=2):
            if not row or all(not v.strip() for v in row):
                continue
            try:
                rows.append([float(row[i]) for i in idx])
            except (ValueError, IndexError):
                raise AnalysisError(f"{p}, line {line_no}: not a row of numbers: {','.join(row)}") from None
    a = np.array(rows, dtype=float).reshape(-1, len(cols))
    return Curves(
        frame=a[:, 0].astype(np.int64),
        t=a[:, 1],
        count=a[:, 2].astype(np.int64),
        area=a[:, 3],
        width=a[:, 4],
        height=a[:, 5],
        total_area=a[:, 6],
        visible=a[:, 7] > 0 if len(cols) > 7 else None,
        info={"source_csv": str(p)},
    )


def write_json(curves: Curves, path: str | os.PathLike) -> Path:
    """Write per-frame openings with their ids, and the events, as JSON (atomically)."""
    frames = []
    for i in range(len(curves)):
        ops = curves.openings[i] if curves.openings else np.zeros((0, 7))
        ids = curves.ids[i] if curves.ids else np.zeros(0, dtype=np.int64)
        frames.append(
            {
                "frame": int(curves.frame[i]),
                "t": round(float(curves.t[i]), 6),
                "count": int(curves.count[i]),
                "visible": bool(curves.visible[i]) if curves.visible is not None else True,
                "openings": [
                    {"id": int(k), **{c: round(float(v), 7) for c, v in zip(OPENING_COLUMNS, row)}}
                    for k, row in zip(ids, ops)
                ],
            }
        )
    doc = {
        "format": "jaxlips-openings",
        "version": 1,
        "box": list(curves.box.as_tuple()) if curves.box else None,
        "mouth_width_px": curves.mouth_width_px,
        "info": curves.info,
        "columns": list(OPENING_COLUMNS),
        "frames": frames,
        "events": [e.as_dict() for e in curves.events],
    }
    with atomic_open(path, "w") as fh:
        json.dump(jsonable(doc), fh, indent=1)
        fh.write("\n")
    return Path(path)


def read_json(path: str | os.PathLike) -> Curves:
    """Read an openings JSON written by :func:`write_json` back into :class:`Curves`."""
    p = Path(path)
    if not p.is_file():
        raise AnalysisError(f"no such openings file: {p}")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
        frames = doc["frames"]
        cols = doc.get("columns", list(OPENING_COLUMNS))
        openings, ids = [], []
        for f in frames:
            ops = f["openings"]
            openings.append(np.array([[o[c] for c in cols] for o in ops], dtype=float).reshape(-1, len(cols)))
            ids.append(np.array([o["id"] for o in ops], dtype=np.int64))
        events = tuple(
            Event(e["kind"], int(e["frame"]), float(e["t"]), tuple(e["parents"]), tuple(e["children"]))
            for e in doc.get("events", [])
        )
        box = Box(*doc["box"]) if doc.get("box") else None
    except (KeyError, TypeError, ValueError) as exc:
        raise AnalysisError(f"{p} is not an openings JSON file ({type(exc).__name__}: {exc})") from None
    first = [o[0] if len(o) else np.zeros(7) for o in openings]
    return Curves(
        frame=np.array([f["frame"] for f in frames], dtype=np.int64),
        t=np.array([f["t"] for f in frames], dtype=float),
        count=np.array([len(o) for o in openings], dtype=np.int64),
        area=np.array([r[0] for r in first], dtype=float),
        width=np.array([r[1] for r in first], dtype=float),
        height=np.array([r[2] for r in first], dtype=float),
        total_area=np.array([o[:, 0].sum() if len(o) else 0.0 for o in openings], dtype=float),
        visible=np.array([bool(f.get("visible", True)) for f in frames], dtype=bool),
        openings=tuple(openings),
        ids=tuple(ids),
        events=events,
        box=box,
        mouth_width_px=float(doc.get("mouth_width_px") or float("nan")),
        info=doc.get("info", {}),
    )
