"""Figures: the paper's curves (matplotlib) and a contact sheet of frames with their contours.

Both are written atomically. Matplotlib is used through its object API (``Figure`` + Agg
canvas), so importing this module changes no global pyplot state.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import cv2
import numpy as np

from jaxlips.io.atomic import atomic_open, check_writable

from .curves import Curves
from .errors import AnalysisError
from .pipeline import FrameResult

__all__ = ["plot_curves", "curves_figure", "ContactSheet", "MAX_EVENT_LINES"]

MAX_EVENT_LINES = 9
"""Merge/split events are drawn as vertical lines only up to this many (more hide the curves; the
title then gives their number, and ``--json`` lists them)."""

_EVENT_STYLE = {"merge": ("C3", "--"), "split": ("C2", ":")}

_FORMATS = {".png": "png", ".pdf": "pdf", ".svg": "svg", ".jpg": "jpg", ".jpeg": "jpg"}


def _format(path: str | os.PathLike, allowed: tuple[str, ...]) -> str:
    ext = Path(path).suffix.lower()
    fmt = _FORMATS.get(ext)
    if fmt not in allowed:
        raise AnalysisError(f"{path}: unsupported image type {ext or '(none)'}; use {', '.join(allowed)}")
    return fmt


def curves_figure(curves: Curves, *, title: str | None = None):
    """The matplotlib ``Figure`` that :func:`plot_curves` writes (Agg canvas, no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(10, 8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2, sharex=True)
    t = curves.t
    panels = [
        (curves.area, "area / W²"),
        (curves.width, "width / W"),
        (curves.height, "height / W"),
        (curves.count, "openings"),
        (curves.d_width, "Δ width / frame"),
        (curves.d_area, "Δ area / frame"),
    ]
    events = tuple(curves.events)
    draw = 0 < len(events) <= MAX_EVENT_LINES
    for ax, (y, label) in zip(axes.ravel(), panels):
        if label == "openings":
            ax.step(t, y, where="post", color="k", lw=1)
            ax.set_yticks(range(0, int(max(1, np.max(y, initial=1))) + 1))
        else:
            ax.plot(t, y, color="C0", lw=1.2)
        if draw:
            for e in events:
                colour, style = _EVENT_STYLE.get(e.kind, ("C7", "-"))
                ax.axvline(e.t, color=colour, ls=style, lw=0.9, alpha=0.8, gid=f"event-{e.kind}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    heading = title or "largest mouth opening (W = mouth width)"
    if draw:
        kinds = [k for k in _EVENT_STYLE if any(e.kind == k for e in events)]
        handles = [Line2D([], [], color=_EVENT_STYLE[k][0], ls=_EVENT_STYLE[k][1], lw=0.9,
                          label=f"{k} ({sum(e.kind == k for e in events)})") for k in kinds]
        fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), title="merge/split events")
    elif events:
        heading += (f"\n{len(events)} merge/split events, too many to draw (more than {MAX_EVENT_LINES}); "
                    "see --json")
    fig.suptitle(heading)
    return fig


def plot_curves(curves: Curves, path: str | os.PathLike, *, title: str | None = None) -> Path:
    """The paper's figures over time: area, width, height (largest opening, normalised), the
    number of openings, and the frame-to-frame differences of width and area; merge/split events
    as vertical lines with a legend when there are at most :data:`MAX_EVENT_LINES` of them (else
    their number in the title). Written to ``path`` (.png, .pdf or .svg)."""
    fmt = _format(path, ("png", "pdf", "svg"))
    check_writable(path)
    fig = curves_figure(curves, title=title)
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=110)
    with atomic_open(path, "wb") as fh:
        fh.write(buf.getvalue())
    return Path(path)


class ContactSheet:
    """Collects thumbnails of analysed frames (pass it as ``on_frame``) and writes a contact sheet.

    Keeps frames spread evenly over the video in bounded memory: every ``stride``-th frame, the
    stride doubling whenever ``2 * tiles`` thumbnails are held; ``write`` uses ``tiles`` of them.
    Each tile is the box at the work scale with the detected contours drawn (largest opening red,
    others green) and ``frame, t, count`` written on it.
    """

    def __init__(self, tiles: int = 16, tile_width: int = 240) -> None:
        self.tiles = max(1, int(tiles))
        self.tile_width = int(tile_width)
        self.stride = 1
        self.kept: list[tuple[int, np.ndarray]] = []

    def __call__(self, r: FrameResult) -> None:
        if r.index % self.stride:
            return
        self.kept.append((r.index, self._tile(r)))
        if len(self.kept) >= 2 * self.tiles:
            self.kept = self.kept[::2]
            self.stride *= 2

    def _tile(self, r: FrameResult) -> np.ndarray:
        img = r.crop
        s = self.tile_width / img.shape[1]
        tile = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST if s > 1 else cv2.INTER_AREA)
        # contours are in work pixels; draw them at the tile's scale through pixel centres
        for k, (c, _) in enumerate(sorted(r.contours, key=lambda ca: -ca[1])):
            pts = ((c.reshape(-1, 2).astype(np.float64) + 0.5) * s).round().astype(np.int32)
            cv2.polylines(tile, [pts.reshape(-1, 1, 2)], True, (0, 0, 255) if k == 0 else (0, 220, 0), 1, cv2.LINE_AA)
        label = f"#{r.index} t={r.t:.2f}s n={len(r.contours)}"
        cv2.rectangle(tile, (0, 0), (tile.shape[1], 16), (0, 0, 0), -1)
        cv2.putText(tile, label, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        return tile

    def image(self) -> np.ndarray:
        """The sheet (H, W, 3) BGR: up to ``tiles`` thumbnails, 4 per row."""
        if not self.kept:
            raise AnalysisError("no frames were analysed, so there is no contact sheet")
        n = len(self.kept)
        pick = np.unique(np.linspace(0, n - 1, min(n, self.tiles)).round().astype(int))
        tiles = [self.kept[i][1] for i in pick]
        h = max(t.shape[0] for t in tiles)
        cols = min(4, len(tiles))
        rows = -(-len(tiles) // cols)
        sheet = np.full((rows * (h + 4), cols * (self.tile_width + 4), 3), 40, np.uint8)
        for i, t in enumerate(tiles):
            r, c = divmod(i, cols)
            y, x = r * (h + 4) + 2, c * (self.tile_width + 4) + 2
            sheet[y : y + t.shape[0], x : x + t.shape[1]] = t
        return sheet

    def write(self, path: str | os.PathLike) -> Path:
        """Write the sheet as .png or .jpg, atomically."""
        fmt = _format(path, ("png", "jpg"))
        check_writable(path)
        ok, data = cv2.imencode("." + fmt, self.image())
        if not ok:
            raise AnalysisError(f"could not encode the contact sheet as {fmt}")
        with atomic_open(path, "wb") as fh:
            fh.write(data.tobytes())
        return Path(path)
