"""Route ``method="face"`` of ``--box auto``: OpenCV's frontal-face Haar cascade (shipped with
opencv-contrib) finds the face; the mouth line (:mod:`.mouth_line`) is searched in its lower part
(rows 0.6-1.0 of the face box, columns 0.15-0.85), with a prior on the row (0.8 of the face
height). Taken if at least 2 frames, and a third of them, show a face with a mouth line.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from ..errors import AnalysisError
from .common import AutoBox, MouthLine, choose_box, rest_colour
from .mouth_line import find_mouth_line

__all__ = ["MIN_FACE", "find_face", "face_route"]

MIN_FACE = 0.2


_CASCADE: cv2.CascadeClassifier | None = None


def _cascade() -> cv2.CascadeClassifier:
    global _CASCADE
    if _CASCADE is None:
        path = os.path.join(cv2.data.haarcascades, "haarcascade_frontalface_default.xml")
        c = cv2.CascadeClassifier(path)
        if c.empty():
            raise AnalysisError(f"cannot load OpenCV's face cascade {path}")
        _CASCADE = c
    return _CASCADE


def find_face(grey: np.ndarray) -> tuple[int, int, int, int] | None:
    """The largest frontal face (x, y, w, h) in a grey frame, at least 0.2 of its shorter side."""
    h, w = grey.shape
    s = min(1.0, 480.0 / w)
    small = cv2.resize(grey, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s < 1 else grey
    side = int(MIN_FACE * min(small.shape))
    faces = _cascade().detectMultiScale(small, scaleFactor=1.1, minNeighbors=5, minSize=(side, side))
    if len(faces) == 0:
        return None
    fx, fy, fw, fh = max((tuple(f) for f in faces), key=lambda f: f[2] * f[3])
    return (int(fx / s), int(fy / s), int(fw / s), int(fh / s))


def _face_line(grey: np.ndarray, face: tuple[int, int, int, int]) -> MouthLine | None:
    fx, fy, fw, fh = face
    H, W = grey.shape
    x0, x1 = max(0, int(fx + 0.15 * fw)), min(W, int(fx + 0.85 * fw))
    y0, y1 = max(0, int(fy + 0.6 * fh)), min(H, int(fy + 1.0 * fh))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    line = find_mouth_line(
        grey[y0:y1, x0:x1],
        0.35 * fw,
        centre_x=fx + 0.5 * fw - x0,
        row_prior=(fy + 0.8 * fh - y0, 0.07 * fh),
    )
    if line is None or line.width < 0.12 * fw:
        return None
    return MouthLine(line.x_left + x0, line.x_right + x0, line.y + y0, line.contrast)


def face_route(frames) -> AutoBox | None:
    """Face, then mouth line, on each frame; taken if >= 2 frames and a third of them agree."""
    if not frames:
        return None
    with_face = []
    face_boxes = []
    for i, _, g in frames:
        face = find_face(g)
        if face is None:
            continue
        line = _face_line(g, face)
        if line is not None:
            with_face.append((i, g, line))
            face_boxes.append(face)
    if len(with_face) < max(2, len(frames) // 3):
        return None
    box, used = choose_box(with_face, frames[0][2].shape)
    face = tuple(int(v) for v in np.median(np.array(face_boxes), axis=0))
    return AutoBox(box, "face", used, len(frames), face, rest_colour(box, frames, used))
