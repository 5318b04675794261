"""Openings read off the simulation state: which contour segments are open, and how many runs.

NumPy, for analysis, reports and tests (the differentiable metrics are :mod:`jaxlips.render.profile`).
"""

from __future__ import annotations

import numpy as np

from jaxlips.lips.constants import VISIBLE_GAP

__all__ = ["open_segments", "count_openings"]


def open_segments(scene: Scene, gap, damage, threshold: float = VISIBLE_GAP) -> np.ndarray:
    """(F, C − 1) bool: contour segment c (between contour entries c and c + 1) is open when the mean
    opening of its two ends exceeds ``threshold`` and the saliva of that column is not intact
    (mean damage over its layers < 0.5 still ties the lips there). NumPy, for analysis and tests."""
    gap = np.asarray(gap)
    damage = np.asarray(damage)
    seg = 0.5 * (gap[:, 1:] + gap[:, :-1]) > threshold
    cols = np.asarray(scene.saliva_column)
    total = np.zeros(seg.shape)
    count = np.zeros(seg.shape[1])
    np.add.at(total.T, cols, damage.T)
    np.add.at(count, cols, 1.0)
    glued = count > 0
    intact = np.zeros(seg.shape, bool)
    intact[:, glued] = total[:, glued] / count[glued] < 0.5
    return seg & ~intact


def count_openings(open_seg: np.ndarray) -> np.ndarray:
    """(F,) number of separate open intervals per frame of an (F, C − 1) open-segment array."""
    o = np.asarray(open_seg, bool)
    starts = o & ~np.concatenate([np.zeros((o.shape[0], 1), bool), o[:, :-1]], axis=1)
    return starts.sum(1)
