"""Stable identities for openings across frames, and their merge/split events.

Openings of consecutive frames are linked when their bounding boxes overlap (each box grown by
``tol`` mouth widths on every side). Links are matched one to one, largest overlap first; a
matched opening keeps its id. An unmatched opening of the previous frame that overlaps a current
one has *merged* into it (the paper's double opening: two openings either side of a stuck bridge
become one when the bridge breaks); an unmatched current opening that overlaps a previous one has
*split* from it and gets a new id. Openings without any link appear with a new id or vanish.

``track_step`` is pure: it takes the previous :class:`TrackState` and returns the next one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Event", "TrackState", "track_step"]


@dataclass(frozen=True)
class Event:
    """``kind`` "merge" (``parents`` -> one child) or "split" (one parent -> ``children``), at the
    frame (index, time in s) where the new configuration is first seen; ids as in the openings."""

    kind: str
    frame: int
    t: float
    parents: tuple[int, ...]
    children: tuple[int, ...]

    def as_dict(self) -> dict:
        return {
            "kind": self.kind,
            "frame": self.frame,
            "t": self.t,
            "parents": list(self.parents),
            "children": list(self.children),
        }


@dataclass(frozen=True)
class TrackState:
    """The previous frame's opening boxes ((left, top, right, bottom), ...) in mouth widths, their
    ids, and the next new id."""

    boxes: tuple[tuple[float, float, float, float], ...] = ()
    ids: tuple[int, ...] = ()
    next_id: int = 1


def _boxes(openings: np.ndarray, tol: float) -> list[tuple[float, float, float, float]]:
    # columns of metrics.OPENING_COLUMNS: area, width, height, cx, cy, left, top
    return [
        (float(o[5]) - tol, float(o[6]) - tol, float(o[5] + o[1]) + tol, float(o[6] + o[2]) + tol)
        for o in openings
    ]


def _overlap(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return w * h if w > 0 and h > 0 else 0.0


def track_step(
    state: TrackState, frame: int, t: float, openings: np.ndarray, *, tol: float = 0.01
) -> tuple[TrackState, np.ndarray, list[Event]]:
    """Ids (n,) for this frame's ``openings`` (n, 7), the merge/split events, and the new state.

    (Pure Python on purpose: a frame has a handful of openings, and numpy's per-call overhead
    would dominate.)"""
    cur = _boxes(openings, tol)
    n_prev, n_cur = len(state.ids), len(cur)
    ids = [0] * n_cur
    next_id = state.next_id
    events: list[Event] = []
    if n_prev and n_cur:
        ov = [[_overlap(p, c) for c in cur] for p in state.boxes]
        match_prev = [-1] * n_prev
        match_cur = [-1] * n_cur
        links = sorted(
            ((ov[p][c], p, c) for p in range(n_prev) for c in range(n_cur) if ov[p][c] > 0),
            key=lambda e: -e[0],
        )
        for _, p, c in links:
            if match_prev[p] < 0 and match_cur[c] < 0:
                match_prev[p], match_cur[c] = c, p
                ids[c] = state.ids[p]
        merges: dict[int, list[int]] = {}
        for p in range(n_prev):
            if match_prev[p] < 0 and max(ov[p]) > 0:
                c = max(range(n_cur), key=lambda c: ov[p][c])
                merges.setdefault(c, []).append(state.ids[p])
        splits: dict[int, list[int]] = {}
        for c in range(n_cur):
            if match_cur[c] >= 0:
                continue
            ids[c] = next_id
            next_id += 1
            col = [ov[p][c] for p in range(n_prev)]
            if max(col) > 0:
                splits.setdefault(max(range(n_prev), key=col.__getitem__), []).append(ids[c])
        for c, gone in merges.items():
            keep = ids[c]
            events.append(Event("merge", frame, t, tuple(sorted([keep, *gone])), (keep,)))
        for p, new in splits.items():
            parent = state.ids[p]
            kids = [parent] if match_prev[p] >= 0 else []
            events.append(Event("split", frame, t, (parent,), tuple(sorted(kids + new))))
    else:
        ids = list(range(next_id, next_id + n_cur))
        next_id += n_cur
    new_state = TrackState(boxes=tuple(cur), ids=tuple(ids), next_id=next_id)
    return new_state, np.array(ids, dtype=np.int64), events
