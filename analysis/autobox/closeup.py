"""Route ``method="lips"`` of ``--box auto``: a close-up (the paper's set-up, the TaL lip camera,
rendered mouths), where no frontal face is found; the mouth line (:mod:`.mouth_line`, with its
thin-line search and the corners from the response's shape) is searched in the whole frame.
Taken if a third of the frames show one.

Rest frames of a close-up. The dark level is measured in one region holding the middle of every
frame's line (:func:`_closedness`), then the frames whose line lies within a quarter width of the
rest frames' median line are kept: on a short clip whose mouth is wide open in most frames, the
majority line is the open cavity's, and a box or a consistency check built on it would take open
frames as the rest. The frames used are reported. The region used to span the whole extent of all
lines, 0.35 widths above and 0.55 below, about the whole close-up: its darkest pixels were a beard,
the nostrils or the dark background, not the mouth (tal80dlc 054 took its three slightly open frames
as the rest, box +25 %); on the labelled tal80dlc frames the dark level now orders closed above open
frames with AUC 0.97 (before 0.91, 16 clips with both).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..roi import Box
from ..threshold import dark_level
from .common import AutoBox, MouthLine, choose_box, rest_colour, rest_frames
from .mouth_line import find_mouth_line

__all__ = ["closeup_route"]

CLOSED_SIDE = 0.2
CLOSED_ROWS = 0.15
CLOSED_K = 8e-3


def _lips_line(grey: np.ndarray) -> MouthLine | None:
    H, W = grey.shape
    line = find_mouth_line(grey, 0.6 * W, row_prior=(H / 2.0, 0.25 * H), thin=True, corners=True)
    if line is None or line.width < 0.2 * W:
        return None
    return line


def _closedness(found: Sequence[tuple[int, np.ndarray, MouthLine]], shape: tuple[int, int]) -> np.ndarray:
    """Per-frame dark level in one region that holds the middle of every candidate mouth line
    (the central ``1 - 2 CLOSED_SIDE`` of the median line, ``CLOSED_ROWS`` median widths above
    the highest line to as far below the lowest), counting ``CLOSED_K`` w**2 pixels: an opening
    is deepest at the mouth's centre and darkens its frame there whichever line the majority of
    the frames show; a crease at rest is thinner than that count (its dark pixels are used up:
    the level is the lips'), and the cheeks, beard and background beside and below the mouth stay
    out of the region."""
    H, W = shape
    lines = np.array([[ln.x_left, ln.x_right, ln.y] for _, _, ln in found])
    l, r = np.median(lines[:, 0]), np.median(lines[:, 1])
    w = max(4.0, r - l)
    x0, x1 = max(0, int(round(l + CLOSED_SIDE * w))), min(W, int(round(r - CLOSED_SIDE * w)))
    y0 = max(0, int(round(lines[:, 2].min() - CLOSED_ROWS * w)))
    y1 = min(H, int(round(lines[:, 2].max() + CLOSED_ROWS * w)))
    region = Box(min(x0, max(0, W - 2)), y0, max(2, x1 - x0), max(2, y1 - y0))
    k = max(1.0, CLOSED_K * w * w)
    return np.array([dark_level(region.crop(g), k) for _, g, _ in found])


def closeup_route(frames) -> AutoBox | None:
    """Mouth line of a close-up on each frame; taken if a third of the frames show one."""
    if not frames:
        return None
    lips = [(i, g, ln) for i, _, g in frames if (ln := _lips_line(g)) is not None]
    if len(lips) < max(1, len(frames) // 3):
        return None
    # Closedness first, in a region common to all candidates: once the mouth is wide open for most
    # of a short clip, the majority (median) line is the open cavity's, not the lips' at rest.
    shape = frames[0][2].shape
    level = _closedness(lips, shape)
    lines = np.array([[ln.x_left, ln.x_right, ln.y] for _, _, ln in lips])
    # a close-up mouth stays put: drop frames whose line is far from the rest frames' median one
    med = np.median(lines[rest_frames(level)], axis=0)
    tol = 0.25 * (med[1] - med[0])
    keep = [j for j, (l, r, y) in enumerate(lines)
            if abs(l - med[0]) < tol and abs(r - med[1]) < tol and abs(y - med[2]) < tol]
    if not keep:
        return None
    box, used = choose_box([lips[j] for j in keep], shape, level[keep])
    return AutoBox(box, "lips", used, len(frames), None, rest_colour(box, frames, used))
