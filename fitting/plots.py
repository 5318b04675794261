"""The fit figure: target vs fitted vs non-sticky (and initial-guess) curves of area, width and height,
the residuals, and the fitted parameters against the start the fit began from and, when known (the
demo's synthetic video), the true values."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from .result import FitResult
from .target import FITTED_METRICS

__all__ = ["plot_fit", "fit_figure", "search_start_values"]

_LABELS = {"area": "area / W²", "width": "width / W", "height": "height / W"}


def search_start_values(result: FitResult) -> dict[str, float] | None:
    """The point the best Levenberg–Marquardt run began from when a start search ran (a search point,
    history entry ``iteration == -1``), else None: the fit began from ``result.start``."""
    for h in result.history:
        if h.get("iteration") == -1 and all(n in h for n in result.names):
            return {n: float(h[n]) for n in result.names}
    return None


def fit_figure(result: FitResult, *, nonsticky: np.ndarray | None = None, title: str | None = None):
    """The matplotlib ``Figure`` that :func:`plot_fit` writes (Agg canvas, no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    truth = {k: float(v) for k, v in (result.extra.get("truth") or {}).items() if k in result.names}
    searched = search_start_values(result)
    began = searched if searched is not None else {n: float(result.start[n]) for n in result.names}
    clip = result.extra.get("clip_curves")  # a whole-clip fit: a(t) and M(t) over the clip
    rows = [["area", "width"], ["height", "residuals"]] + ([["activation", "moisture"]] if clip else [])
    fig = Figure(figsize=(11, 12.5 if clip else 9.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplot_mosaic(rows + [["parameters", "parameters"]], height_ratios=[1] * len(rows) + [0.8])
    t = result.t
    guess_label = "initial guess (before the start search)" if searched is not None else "start of the fit"
    for i, m in enumerate(FITTED_METRICS):
        a = ax[m]
        a.plot(t, result.target[i], "o", ms=3, color="k", label="target (video)")
        a.plot(t, result.fitted[i], "-", color="C0", lw=1.6, label="fitted sticky model")
        a.plot(t, result.start_curves[i], ":", color="C2", lw=1.0, label=guess_label)
        if nonsticky is not None:
            a.plot(t, nonsticky[i], "--", color="C3", lw=1.2, label="best non-sticky")
        a.set_ylabel(_LABELS[m])
        a.grid(alpha=0.3)
        a.set_xlabel("t (s)")
    ax["area"].legend(fontsize=8, loc="best")
    r = np.asarray(result.residuals)[: len(FITTED_METRICS) * len(t)].reshape(len(FITTED_METRICS), -1)
    for i, m in enumerate(FITTED_METRICS):
        ax["residuals"].plot(t, r[i], lw=1, label=m)
    ax["residuals"].axhline(0, color="k", lw=0.5)
    ax["residuals"].set_ylabel("weighted residual")
    ax["residuals"].set_xlabel("t (s)")
    ax["residuals"].legend(fontsize=8)

    if clip:
        _clip_panels(ax["activation"], ax["moisture"], clip)

    # parameters, each relative to a reference value (the truth when known, else the fitted value); an
    # array parameter (the activation's knots) is drawn in its own panel
    p = ax["parameters"]
    names = [n for n in result.names if "[" not in n]
    ref = np.array([truth.get(n, result.values[n]) or 1.0 for n in names])
    x = np.arange(len(names))
    fitted = np.array([result.values[n] for n in names]) / ref
    se = np.array([result.stderr[n] for n in names]) / np.abs(ref)
    p.errorbar(x, fitted, yerr=2 * se, fmt="o", color="C0", capsize=4, label="fitted ± 2 SE", gid="fitted", zorder=6)
    p.plot(x, np.array([began[n] for n in names]) / ref, "s", color="C1", ms=7, mfc="none",
           label="start of the fit (the start search point of the best LM run)" if searched is not None else "start of the fit",
           gid="start")
    if searched is not None:
        p.plot(x, np.array([result.start[n] for n in names]) / ref, "x", color="C2", ms=7,
               label="initial guess (before the start search)", gid="guess")
    if truth:
        tx = [i for i, n in enumerate(names) if n in truth]
        p.plot(tx, np.ones(len(tx)), "*", color="k", mfc="none", ms=14, label="true value", gid="truth", zorder=5)
        p.axhline(1.0, color="k", lw=0.6, ls="--")
    p.set_xticks(x, [f"{n}\n(true {truth[n]:.4g})" if n in truth else f"{n}\n(fitted {result.values[n]:.4g})"
                     for n in names])
    p.set_xlim(-0.5, len(names) - 0.5)
    p.set_ylabel("value / true value" if len(truth) == len(names) else
                 "value / true value (where known, else / fitted)" if truth else "value / fitted value")
    values = np.concatenate([fitted, [began[n] / ref[i] for i, n in enumerate(names)],
                             [result.start[n] / ref[i] for i, n in enumerate(names)]])
    if np.all(values > 0):
        from matplotlib.ticker import NullFormatter

        p.set_yscale("log")
        lo, hi = float(np.min(values - 2 * np.r_[se, 0 * values[len(se):]])), float(np.max(values))
        ticks = [v for v in (0.25, 0.5, 0.8, 0.9, 1.0, 1.1, 1.25, 2.0, 4.0) if lo / 1.05 <= v <= hi * 1.05]
        p.set_yticks(ticks, [f"{v:g}" for v in ticks])
        p.yaxis.set_minor_formatter(NullFormatter())
    p.grid(alpha=0.3)
    p.legend(fontsize=8, loc="best")

    def _par(n):
        s = f"{n} = {result.values[n]:.4g} ± {result.stderr[n]:.2g}"
        return s + (f" (true {truth[n]:.4g})" if n in truth else "")

    fig.suptitle((title + "\n" if title else "") + ", ".join(_par(n) for n in names), fontsize=9)
    return fig


def _clip_panels(act, moist, clip: dict) -> None:
    """a(t) (fitted, with the non-sticky fit's) and M(t) with the openings' start instants."""
    t = np.asarray(clip["t"])
    act.plot(t, clip["activation"], color="C0", lw=1.6, label="fitted sticky model")
    if clip.get("activation_nonsticky") is not None:
        act.plot(t, clip["activation_nonsticky"], "--", color="C3", lw=1.2, label="best non-sticky")
    act.set_ylabel("muscle activation a(t)")
    act.set_xlabel("t (s)")
    act.grid(alpha=0.3)
    act.legend(fontsize=8)
    moist.plot(t, clip["moisture"], color="C4", lw=1.6, label="moisture M(t) = M0 - phi t")
    breaks = [b for b in clip.get("breaks", []) if b is not None]
    if breaks:
        moist.plot(breaks, np.interp(breaks, t, clip["moisture"]), "v", color="k", ms=7,
                   label="an opening starts (simulated)")
    moist.set_ylabel("saliva moisture")
    moist.set_xlabel("t (s)")
    moist.grid(alpha=0.3)
    moist.legend(fontsize=8)


def plot_fit(result: FitResult, path: str | os.PathLike, *, nonsticky: np.ndarray | None = None,
             title: str | None = None) -> Path:
    """Write ``path`` (PNG/PDF/SVG, atomically): one panel per metric, the residuals, and the fitted
    parameters with the start the fit began from (and the true values when ``result.extra["truth"]``
    holds them)."""
    from jaxlips.io.atomic import atomic_open

    fig = fit_figure(result, nonsticky=nonsticky, title=title)
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".") or "png"
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=110)
    with atomic_open(path, "wb") as fh:
        fh.write(buf.getvalue())
    return path
