"""A one-line progress bar on stderr: only on a terminal, silent with ``quiet=True`` or when ``CI`` is set."""

from __future__ import annotations

import math
import os
import sys
import time

__all__ = ["Progress"]


class Progress:
    """Samples done of ``total`` (``done`` of them already there when it starts), rate and ETA."""

    def __init__(self, total: int, done: int, *, quiet: bool, label: str, stream=None):
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", None)
        self.enabled = bool(not quiet and not os.environ.get("CI") and callable(isatty) and isatty())
        self.total, self.done, self.start_done = total, done, done
        self.label = label
        self.t0 = time.monotonic()
        self.last = 0.0
        self.shown = False
        self._draw(force=True)

    def update(self, k: int) -> None:
        self.done += k
        self._draw()

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self.last < 0.1 and self.done < self.total:
            return
        self.last = now
        frac = self.done / self.total if self.total else 1.0
        width = 28
        fill = int(round(frac * width))
        el = now - self.t0
        rate = (self.done - self.start_done) / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        eta_s = f"{eta:5.0f}s" if math.isfinite(eta) else "    ?s"
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total} "
                          f"{rate:7.1f}/s ETA {eta_s}")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.enabled and self.shown:
            self._draw(force=True)
            self.stream.write("\n")
            self.stream.flush()
