"""Mouth-opening metrics: per opening, per frame, and over time.

Units. Every length is divided by the mouth width ``W`` (the box width, in the pixels where it was
measured) and every area by ``W**2``, so a metric of 1 is one mouth width. Pixels are unit squares:

* ``area``: pixels inside the opening's contour (holes such as a tongue included);
* ``width``: ``max x - min x + 1`` over the opening's pixels, i.e. the extent of the pixel squares
  (the paper's ``max x - min x`` of pixel centres plus one pixel; unlike the centre-to-centre
  distance this does not depend on the resolution at which the video is processed);
* ``height``: likewise in y; ``cx, cy``: centroid; ``left, top``: the extent's top-left corner,
  all measured from the box's top-left corner.

Per frame: ``count`` (number of openings), the largest opening's ``area, width, height`` (the
paper's curves; 0 when there is no opening) and ``total_area`` (sum over openings).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from .errors import AnalysisError

__all__ = [
    "OPENING_COLUMNS",
    "measure_openings",
    "frame_summary",
    "frame_difference",
    "time_derivative",
    "resample",
    "l2_distance",
]

OPENING_COLUMNS = ("area", "width", "height", "cx", "cy", "left", "top")
"""Columns of a per-frame openings array (n, 7), all normalised by the mouth width."""


def measure_openings(
    contours: Sequence[tuple[np.ndarray, float]], width_px: float
) -> np.ndarray:
    """Metrics (n, 7) of ``[(contour, pixel_area), ...]``, largest area first, normalised by
    ``width_px`` (the mouth width in the contours' pixels). Columns: :data:`OPENING_COLUMNS`."""
    out = np.empty((len(contours), len(OPENING_COLUMNS)))
    inv = 1.0 / float(width_px)
    for i, (c, area) in enumerate(contours):
        x, y, w, h = cv2.boundingRect(c)
        mo = cv2.moments(c)
        if mo["m00"] > 0:
            cx, cy = mo["m10"] / mo["m00"], mo["m01"] / mo["m00"]
        else:  # a contour one pixel thin encloses no polygon area
            p = c.reshape(-1, 2)
            cx, cy = float(p[:, 0].mean()), float(p[:, 1].mean())
        out[i] = (area * inv * inv, w * inv, h * inv, (cx + 0.5) * inv, (cy + 0.5) * inv, x * inv, y * inv)
    if len(out) > 1:
        out = out[np.argsort(-out[:, 0], kind="stable")]
    return out


def frame_summary(openings: np.ndarray) -> tuple[int, float, float, float, float]:
    """``(count, area, width, height, total_area)`` of one frame's openings (n, 7), largest first."""
    if len(openings) == 0:
        return 0, 0.0, 0.0, 0.0, 0.0
    a = openings[0]
    return len(openings), float(a[0]), float(a[1]), float(a[2]), float(openings[:, 0].sum())


def frame_difference(y: np.ndarray) -> np.ndarray:
    """Frame-to-frame difference ``y[i] - y[i-1]`` (the paper's derivative), 0 for the first frame."""
    y = np.asarray(y, dtype=float)
    if y.size == 0:
        return y.copy()
    return np.diff(y, prepend=y[:1])


def time_derivative(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """dy/dt (per second) at each sample, central differences on possibly uneven times ``t`` (s)."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape or t.ndim != 1:
        raise AnalysisError(f"t and y must be 1-D of the same length, got {t.shape} and {y.shape}")
    if y.size < 2:
        return np.zeros_like(y)
    return np.gradient(y, t)


def _check_curve(t: np.ndarray, y: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape != y.shape or t.size == 0:
        raise AnalysisError(f"curve {name}: t and y must be non-empty 1-D arrays of one length")
    if np.any(np.diff(t) <= 0):
        raise AnalysisError(f"curve {name}: times must increase strictly")
    return t, y


def resample(t: np.ndarray, y: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Linear interpolation of the curve ``(t, y)`` at times ``t_new`` (held constant outside)."""
    t, y = _check_curve(t, y, "to resample")
    return np.interp(np.asarray(t_new, dtype=float), t, y)


def l2_distance(
    t_a: np.ndarray,
    y_a: np.ndarray,
    t_b: np.ndarray,
    y_b: np.ndarray,
    *,
    continuous: bool = False,
) -> float:
    """L2 distance between two metric curves, the paper's comparison.

    If both curves have the same times, ``sqrt(sum((y_a - y_b)**2))`` over the frames (the paper's
    discrete norm). Otherwise both are compared on the sample times of the denser curve inside
    the time interval the two share, the other curve being interpolated linearly; the result is
    again the square root of the sum of squares over those samples. ``continuous=True`` instead
    returns ``sqrt(integral (y_a - y_b)**2 dt)`` (trapezoid rule, seconds), which does not depend
    on the frame rate. Times in seconds; raises AnalysisError if the curves do not overlap in time.
    """
    t_a, y_a = _check_curve(t_a, y_a, "a")
    t_b, y_b = _check_curve(t_b, y_b, "b")
    if t_a.shape == t_b.shape and np.allclose(t_a, t_b, rtol=0, atol=1e-9):
        grid, a, b = t_a, y_a, y_b
    else:
        lo, hi = max(t_a[0], t_b[0]), min(t_a[-1], t_b[-1])
        eps = 1e-9 * max(1.0, abs(hi))
        if hi < lo - eps:
            raise AnalysisError(
                f"the curves do not overlap in time ([{t_a[0]:.3f}, {t_a[-1]:.3f}] s and "
                f"[{t_b[0]:.3f}, {t_b[-1]:.3f}] s)"
            )
        in_a = (t_a >= lo - eps) & (t_a <= hi + eps)
        in_b = (t_b >= lo - eps) & (t_b <= hi + eps)
        grid = t_a[in_a] if in_a.sum() >= in_b.sum() else t_b[in_b]
        a = np.interp(grid, t_a, y_a)
        b = np.interp(grid, t_b, y_b)
    d2 = (a - b) ** 2
    if continuous:
        if grid.size < 2:
            return 0.0
        return float(np.sqrt(np.sum(0.5 * (d2[1:] + d2[:-1]) * np.diff(grid))))
    return float(np.sqrt(d2.sum()))
