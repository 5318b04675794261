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

from .errors import AnalysisError

__all__ = ["Frame", "VideoInfo", "probe", "iter_frames", "is_path", "DEFAULT_FPS", "container_cut", "decode_shortfall"]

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


def _mpeg_ps_end(fh, size: int) -> int | None:
    """Where the last MPEG program-stream packet ends by its own header (None: not a PS file)."""
    pos = n = 0
    while pos + 4 <= size:
        fh.seek(pos)
        head = fh.read(14)
        if head[:3] != b"\x00\x00\x01":
            return pos if n else None  # not a start code: stop (no verdict on what follows)
        code = head[3]
        if code == 0xB9:  # MPEG_program_end_code
            return pos + 4
        if code == 0xBA:  # pack header: MPEG-1 12 bytes, MPEG-2 14 + stuffing
            if len(head) < 5:
                return pos + 12
            mpeg2 = head[4] >> 6 == 1
            end = pos + (14 + (head[13] & 7 if len(head) == 14 else 0) if mpeg2 else 12)
        elif code >= 0xBB:  # system header or PES packet: a 16-bit length
            if len(head) < 6:
                return pos + 6
            end = pos + 6 + int.from_bytes(head[4:6], "big")
        else:
            return pos if n else None
        if end > size:
            return end
        pos = end
        n += 1
    return pos


def _chunks_end(fh, size: int, *, header: int, little: bool, iso: bool) -> int:
    """Where the last top-level chunk ends by the sizes the chunks announce (RIFF or ISO BMFF)."""
    pos = 0
    while pos + 8 <= size:
        fh.seek(pos)
        head = fh.read(16)
        length = int.from_bytes(head[4:8] if little else head[0:4], "little" if little else "big")
        if iso:
            if length == 1 and len(head) >= 16:
                length = int.from_bytes(head[8:16], "big")
            elif length == 0:  # to the end of the file
                return size
            elif length < 8:
                return size  # malformed: no verdict
            end = pos + length
        else:
            end = pos + header + length + (length & 1)
        if end > size:
            return end
        pos = end
    return pos


def container_cut(path: str | os.PathLike) -> tuple[int, int] | None:
    """``(bytes the container announces, bytes the file holds)`` when the file ends before the
    structure its own headers announce (a truncated file), else None.

    Reads only the headers: RIFF (AVI, WAV) chunk sizes, ISO BMFF (MP4, MOV, M4V, 3GP) box sizes and
    MPEG program-stream (MPG, VOB) pack and packet lengths. Other containers get no verdict (None).
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        with open(p, "rb") as fh:
            head = fh.read(12)
            if len(head) < 12:
                return None
            if head[:4] in (b"RIFF", b"RIFX"):
                end = _chunks_end(fh, size, header=8, little=head[:4] == b"RIFF", iso=False)
            elif head[4:8] in (b"ftyp", b"moov", b"mdat", b"free", b"wide", b"skip"):
                end = _chunks_end(fh, size, header=8, little=False, iso=True)
            elif head[:4] == b"\x00\x00\x01\xba":
                end = _mpeg_ps_end(fh, size)
            else:
                return None
    except OSError:
        return None
    if end is None or end <= size:
        return None
    return end, size


def decode_shortfall(info: VideoInfo, t: np.ndarray) -> str | None:
    """A one-line description of how the decoded frames (time stamps ``t``) fall short of what the
    container announces (``info``, from :func:`probe`), or None when they cover it.

    Durations are compared, not counts: the TaL80 AVIs (``tal80dlc``) announce ~120 fps and twice the
    frames that decode (an empty index entry after every coded frame) and cover the same time."""
    n = len(t)
    period = float(np.median(np.diff(t))) if n > 1 else float("nan")
    if (info.frame_count > 0 and np.isfinite(info.fps) and np.isfinite(period)
            and n * period < info.frame_count / info.fps - 2.0 * period):
        return (f"decoded {n} of the {info.frame_count} frames the container announces "
                f"({n * period:.2f} of {info.frame_count / info.fps:.2f} s)")
    if n == 1 and info.frame_count > 2:
        return f"decoded 1 of the {info.frame_count} frames the container announces"
    cut = container_cut(info.path)
    if cut is not None:
        announced = f"{info.frame_count}" if info.frame_count > 0 else "an unknown number of"
        return (f"the file is cut short: it holds {cut[1]} of the {cut[0]} bytes its headers announce "
                f"(truncated); decoded {n} frames, the container announces {announced}")
    return None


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
