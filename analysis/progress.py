"""A plain-text progress meter on a stream (stderr), redrawn at most a few times a second."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["TextProgress", "NoProgress"]


class NoProgress:
    """The silent meter (same interface as :class:`TextProgress`)."""

    def update(self, done: int) -> None:
        pass

    def close(self) -> None:
        pass


class TextProgress:
    """``label: 1234/5000 frames (24%) 812 fps`` on one line, redrawn with a carriage return.

    ``total`` may be unknown (<= 0): then only frames and rate are shown. ``close`` ends the line.
    """

    def __init__(self, total: int, *, label: str = "extract", stream: TextIO | None = None,
                 interval: float = 0.25) -> None:
        self.total = int(total)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.interval = interval
        self._t0: float | None = None  # set at the first update (after any set-up work)
        self._last = -1.0
        self._done = 0
        self._drawn = False

    def update(self, done: int) -> None:
        self._done = done
        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now
        if now - self._last >= self.interval:
            self._last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        rate = self._done / max(now - (self._t0 or now), 1e-3)
        if self.total > 0:
            pct = min(100, int(100 * self._done / self.total))
            text = f"{self.label}: {self._done}/{self.total} frames ({pct}%) {rate:.0f} fps"
        else:
            text = f"{self.label}: {self._done} frames {rate:.0f} fps"
        self.stream.write("\r" + text.ljust(60))
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        self._draw(time.perf_counter())
        self.stream.write("\n")
        self.stream.flush()
