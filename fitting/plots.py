"""The fit figure: target vs fitted vs non-sticky (and start) curves of area, width and height."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from .result import FitResult
from .target import FITTED_METRICS

__all__ = ["plot_fit"]

_LABELS = {"area": "area / W²", "width": "width / W", "height": "height / W"}


def plot_fit(result: FitResult, path: str | os.PathLike, *, nonsticky: np.ndarray | None = None,
             title: str | None = None) -> Path:
    """Write ``path`` (PNG/PDF/SVG, atomically): one panel per metric plus the residuals."""
    from analysis.outfile import atomic_output
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 7), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    t = result.t
    for i, m in enumerate(FITTED_METRICS):
        ax = axes[i]
        ax.plot(t, result.target[i], "o", ms=3, color="k", label="target (video)")
        ax.plot(t, result.fitted[i], "-", color="C0", lw=1.6, label="fitted sticky model")
        ax.plot(t, result.start_curves[i], ":", color="C2", lw=1.0, label="start")
        if nonsticky is not None:
            ax.plot(t, nonsticky[i], "--", color="C3", lw=1.2, label="best non-sticky")
        ax.set_ylabel(_LABELS[m])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    r = result.residuals.reshape(len(FITTED_METRICS), -1)
    for i, m in enumerate(FITTED_METRICS):
        axes[3].plot(t, r[i], lw=1, label=m)
    axes[3].axhline(0, color="k", lw=0.5)
    axes[3].set_ylabel("weighted residual")
    axes[3].legend(fontsize=8)
    for ax in axes[2:]:
        ax.set_xlabel("t (s)")
    pars = ", ".join(f"{n} = {result.values[n]:.4g} ± {result.stderr[n]:.2g}" for n in result.names)
    fig.suptitle((title + "\n" if title else "") + pars, fontsize=9)
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".") or "png"
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=110)
    with atomic_output(path, "wb") as fh:
        fh.write(buf.getvalue())
    return path
