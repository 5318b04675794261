"""Writing rendered frames as a video file (OpenCV, MP4), atomically."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from jaxlips.errors import JaxlipsError
from jaxlips.io.atomic import atomic_path

__all__ = ["write_video"]


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write BGR frames to a video file with OpenCV (MP4, ``mp4v``), atomically. Returns the count."""
    import cv2

    path = Path(path)
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    writer = None
    count = 0
    with atomic_path(path, suffix=path.suffix or ".mp4") as tmp:
        try:
            for frame in frames:
                if writer is None:
                    h, w = frame.shape[:2]
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
                    if not writer.isOpened():
                        raise JaxlipsError(f"OpenCV cannot write a video to {path} (codec mp4v)")
                writer.write(np.ascontiguousarray(frame))
                count += 1
            if writer is None:
                raise JaxlipsError("no frames to write")
        finally:
            if writer is not None:
                writer.release()
    return count


