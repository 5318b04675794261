"""The curves a fit matches: a video's mouth-opening metrics over time (from :mod:`analysis`)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from analysis import CANONICAL_WIDTH

from .errors import FitError
from .measurement import gate_px, inset_px

__all__ = ["Target", "FITTED_METRICS"]

#: The metric curves the residuals compare (the count enters through them).
FITTED_METRICS = ("area", "width", "height")


@dataclass(frozen=True)
class Target:
    """Target curves on the video's own time stamps.

    Attributes:
        t: (T,) frame times (s) on the clip's clock (0 at its first frame), strictly increasing; a
            window (:meth:`window`) keeps them.
        values: (3, T) largest-opening area (/W²), width (/W) and height (/W) per frame.
        count: (T,) number of openings (reported, not fitted).
        source: where the curves came from (a path or a description).
        work_width: the mouth width (px) in the images the analysis measured (its work scale, see
            :mod:`analysis.segment`); the fit's measurement model works in these pixels.
        insets: (area, width, height) what the analysis loses of an opening, in work pixels, for the
            method and the mouth size the curves were measured with (:func:`fitting.measurement.inset_px`).
        gate: (H₀, S) work px of the measurement model's slit gate for that method and size
            (:func:`fitting.measurement.gate_px`): how thin an opening the analysis still sees.
    """

    t: np.ndarray
    values: np.ndarray
    count: np.ndarray
    source: str = ""
    work_width: float = float(CANONICAL_WIDTH)
    insets: tuple[float, float, float] = inset_px(None, None)
    gate: tuple[float, float] = gate_px(None, None)

    @staticmethod
    def from_curves(curves, source: str = "") -> "Target":
        """From an :class:`analysis.Curves` (the result of ``analysis.extract`` or ``read_csv``)."""
        t = np.asarray(curves.t, dtype=np.float64)
        values = np.stack([np.asarray(getattr(curves, m), dtype=np.float64) for m in FITTED_METRICS])
        count = np.asarray(curves.count)
        if t.ndim != 1 or len(t) < 3:
            raise FitError(f"{source or 'curves'}: need at least 3 frames to fit, found {len(np.atleast_1d(t))}")
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
            raise FitError(f"{source or 'curves'}: frame times must be finite and strictly increasing")
        values = np.where(np.isfinite(values), values, 0.0)
        if not np.any(count > 0) or values[0].max() <= 0:
            raise FitError(
                f"{source or 'the video'}: no mouth opening was detected in any frame, so there is nothing to fit "
                "(check the box with 'jaxlips extract --overlay', or the threshold)"
            )
        info = getattr(curves, "info", None) or {}
        method, mouth_px = info.get("method"), getattr(curves, "mouth_width_px", None)
        return Target(t=t - t[0], values=values, count=count, source=source, work_width=_work_width(curves),
                      insets=inset_px(method, mouth_px), gate=gate_px(method, mouth_px))

    def window(self, start: float = 0.0, duration: float | None = None) -> "Target":
        """The frames with ``start ≤ t ≤ start + duration``, on the clip's clock (times unchanged: the
        moisture and the muscles' onset of a fit are clip times)."""
        end = np.inf if duration is None else start + duration
        keep = (self.t >= start - 1e-9) & (self.t <= end + 1e-9)
        if keep.sum() < 3:
            raise FitError(f"{self.source or 'curves'}: fewer than 3 frames in the window [{start:g}, {end:g}] s")
        t = self.t[keep]
        values, count = self.values[:, keep], self.count[keep]
        if not np.any(count > 0) or values[0].max() <= 0:
            raise FitError(f"{self.source or 'curves'}: no mouth opening in the window [{start:g}, {end:g}] s")
        return replace(self, t=t, values=values, count=count)  # the measurement settings kept

    @property
    def start(self) -> float:
        """The first frame's clip time (s)."""
        return float(self.t[0])

    @property
    def end(self) -> float:
        """The last frame's clip time (s)."""
        return float(self.t[-1])

    def scales(self) -> np.ndarray:
        """(3,) a natural scale per metric (its largest value), used to weight the residuals."""
        return np.maximum(self.values.max(axis=1), 1e-6)


def _work_width(curves) -> float:
    """The analysis' work width (px) of ``curves``: from its info, else from the box width by the rule
    of :mod:`analysis.segment`, else the canonical 200 px."""
    info = getattr(curves, "info", None) or {}
    if info.get("work_width"):
        return float(info["work_width"])
    w = float(getattr(curves, "mouth_width_px", float("nan")))
    if np.isfinite(w) and w > 0:
        k = max(1, int(w // CANONICAL_WIDTH))
        return float(int(w) // k)
    return float(CANONICAL_WIDTH)
