"""Streaming frame sources: a video file or any iterable of images, with timestamps in seconds.

Frames are read one at a time (memory does not grow with the length of the video). A file's
timestamps come from the container (``CAP_PROP_POS_MSEC`` after each decoded frame), so variable
frame rate video gets its real times, counted from the first decoded frame (``t = 0`` there).
Where the container gives none (or a non-increasing value, as for the frames FFmpeg flushes
from its decoder at the end of some AVI files) the time advances by the last observed frame
interval, or by one nominal frame period before any was observed.

Never the nominal rate alone: the TaL80 lip clips (``tal80dlc``) are AVI files whose index holds an
empty entry after every coded frame, so the container reports ~120 fps while the decoded frames
are ~1/60 s apart; their timestamps are 16.64 ms apart (and start at 33.3 ms), so ``t`` comes out
as decoded index / true rate.

Images are ``uint8`` arrays of shape ``(H, W, 3)`` in OpenCV's BGR order (or ``(H, W)`` grey).
Iterables may yield bare arrays, ``(t, image)`` pairs or :class:`Frame` objects; float images in
``[0, 1]`` are scaled to ``uint8``; ``channel_order="rgb"`` swaps RGB input to BGR.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ._errors import AnalysisError

__all__ = ["Frame", "VideoInfo", "probe", "iter_frames", "is_path", "DEFAULT_FPS"]

DEFAULT_FPS = 60.0
"""Frame rate assumed for bare-array sources without timestamps (the reference paper's 60 fps)."""


@dataclass(frozen=True)
class Frame:
    """One decoded frame: ``index`` (0-based), ``t`` (seconds), ``image`` (H, W, 3) uint8 BGR."""

    index: int
    t: float
    image: np.ndarray


@dataclass(frozen=True)
class VideoInfo:
    """What the container says: size in pixels, nominal fps (nan if unknown), frame count (-1 if
    unknown; an estimate for some formats)."""

    path: str
    width: int
    height: int
    fps: float
    frame_count: int


def is_path(source: object) -> bool:
    """True when ``source`` names a file (``str`` or ``os.PathLike``) rather than frames."""
    return isinstance(source, (str, os.PathLike))


def _open(path: str | os.PathLike) -> tuple[cv2.VideoCapture, str]:
    # FFmpeg's own console messages ("moov atom not found", "ac-tex damaged") are noise for a user;
    # OpenCV reads this variable when it first opens a capture in the process.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
    p = Path(path)
    if not p.exists():
        raise AnalysisError(f"no such file: {p}")
    if p.is_dir():
        raise AnalysisError(f"{p} is a folder, not a video file")
    try:
        with open(p, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise AnalysisError(f"cannot read {p}: {exc.strerror or exc}") from None
    cap = cv2.VideoCapture(str(p), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        cap.release()
        raise AnalysisError(f"cannot open {p} as a video (not a video file, or truncated/corrupt)")
    return cap, str(p)


def probe(path: str | os.PathLike) -> VideoInfo:
    """Size, nominal frame rate and reported frame count of a video file (no frame is decoded)."""
    cap, name = _open(path)
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        return VideoInfo(
            path=name,
            width=int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            height=int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            fps=fps if np.isfinite(fps) and fps > 0 else float("nan"),
            frame_count=int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or -1),
        )
    finally:
        cap.release()


def _iter_file(cap: cv2.VideoCapture, name: str) -> Iterator[Frame]:
    fps = float(cap.get(cv2.CAP_PROP_FPS))
    dt = 1.0 / fps if np.isfinite(fps) and fps > 0 else 1.0 / DEFAULT_FPS
    try:
        index = 0
        t_prev = -np.inf
        t0 = None
        while True:
            ok, image = cap.read()
            if not ok:
                break
            t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            if t0 is None and np.isfinite(t):
                t0 = t
            t = t - t0 if t0 is not None else np.nan
            if not np.isfinite(t) or t <= t_prev:
                t = (t_prev + dt) if index else 0.0
            elif index:
                dt = t - t_prev
            t_prev = t
            yield Frame(index, t, image)
            index += 1
        if index == 0:
            raise AnalysisError(f"{name} contains no decodable frames (empty or corrupt video)")
    finally:
        cap.release()


def _as_image(image: object, channel_order: str, index: int) -> np.ndarray:
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (3, 4)) or min(a.shape[:2]) < 1:
        raise AnalysisError(
            f"frame {index} has shape {a.shape}; expected (H, W), (H, W, 3) or (H, W, 4)"
        )
    if a.dtype != np.uint8:
        if np.issubdtype(a.dtype, np.floating):
            a = np.clip(np.nan_to_num(a) * 255.0 + 0.5, 0, 255).astype(np.uint8)
        elif np.issubdtype(a.dtype, np.integer) or a.dtype == bool:
            a = np.clip(a, 0, 255).astype(np.uint8)
        else:
            raise AnalysisError(f"frame {index} has dtype {a.dtype}; expected uint8 or float")
    if a.ndim == 2:
        a = cv2.cvtColor(a, cv2.COLOR_GRAY2BGR)
    elif a.shape[2] == 4:
        a = cv2.cvtColor(a, cv2.COLOR_RGBA2BGR if channel_order == "rgb" else cv2.COLOR_BGRA2BGR)
    elif channel_order == "rgb":
        a = cv2.cvtColor(a, cv2.COLOR_RGB2BGR)
    return np.ascontiguousarray(a)


def _iter_items(items: Iterable[object], fps: float, channel_order: str) -> Iterator[Frame]:
    index = -1
    t_prev = -np.inf
    for index, item in enumerate(items):
        if isinstance(item, Frame):
            t, image = item.t, item.image
        elif isinstance(item, tuple) and len(item) == 2:
            t, image = float(item[0]), item[1]
        else:
            t, image = index / fps, item
        if not np.isfinite(t) or t <= t_prev:
            raise AnalysisError(f"frame {index}: timestamps must increase (got {t} after {t_prev})")
        t_prev = t
        yield Frame(index, float(t), _as_image(image, channel_order, index))
    if index < 0:
        raise AnalysisError("the frame source yielded no frames")


def iter_frames(
    source: str | os.PathLike | Iterable[object],
    *,
    fps: float | None = None,
    channel_order: str = "bgr",
) -> Iterator[Frame]:
    """Frames of ``source`` one at a time, as :class:`Frame` (index, t in s, BGR uint8 image).

    ``source``: a video file path, or an iterable of images / ``(t, image)`` pairs / Frames.
    ``fps`` (iterables only): sets ``t = index / fps`` for bare images (default 60).
    ``channel_order``: ``"bgr"`` (OpenCV, default) or ``"rgb"`` for iterables of RGB arrays.
    Raises :class:`AnalysisError` for a missing file, a file that is not a video, a video with no
    decodable frame, or a malformed image.
    """
    if channel_order not in ("bgr", "rgb"):
        raise AnalysisError(f"channel_order must be 'bgr' or 'rgb', not {channel_order!r}")
    if is_path(source):
        return _iter_file(*_open(source))  # opened now: a bad path fails at the call
    if isinstance(source, (bytes, bytearray)) or not isinstance(source, Iterable):
        raise AnalysisError(
            f"a video source must be a file path or an iterable of frames, not {type(source).__name__}"
        )
    rate = DEFAULT_FPS if fps is None else float(fps)
    if not (np.isfinite(rate) and rate > 0):
        raise AnalysisError(f"fps must be a positive number, not {fps}")
    return _iter_items(source, rate, channel_order)
