"""A tiny progress bar on stderr (no dependency): ``Progress(total, "converting")``, then
``update(n)`` and ``close()``. Redraws at most ten times a second, only on a terminal unless
``force``; silent otherwise."""
from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    def __init__(self, total: int, label: str, *, unit: str = "msgs", stream=None,
                 enabled: bool | None = None, width: int = 30):
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.total = max(int(total), 1)
        self.label, self.unit, self.width = label, unit, width
        self.done = 0
        self.t0 = time.monotonic()
        self._last = self.t0

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.enabled:
            now = time.monotonic()
            if now - self._last >= 0.1 or self.done >= self.total:
                self._last = now
                self._draw(now)

    def _draw(self, now: float) -> None:
        frac = min(self.done / self.total, 1.0)
        fill = int(round(frac * self.width))
        rate = self.done / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else 0.0
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] "
                          f"{100 * frac:5.1f}% {self.done}/{self.total} {self.unit} "
                          f"{rate:,.0f}/s eta {eta:4.0f} s ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self._draw(time.monotonic())
            self.stream.write("\n")
            self.stream.flush()
