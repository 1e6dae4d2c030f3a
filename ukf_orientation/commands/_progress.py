"""The commands' progress bar on stderr: tqdm (terminals, pipes, logging and notebooks
handled by it), behind the small interface the commands use: ``Progress(total,
"converting")``, then ``update(n)`` and ``close()``.

Drawn only when stderr is a terminal, unless ``enabled`` says otherwise (``convert
--progress`` / ``--no-progress``): on a pipe or a file nothing is written, so a log
never fills with carriage returns. Redrawn at most ten times a second.
"""
from __future__ import annotations

import sys

__all__ = ["Progress"]


def _columns(stream) -> int:
    """The width of the terminal ``stream`` writes to (0: unknown or not a terminal)."""
    import os

    try:
        return os.get_terminal_size(stream.fileno()).columns
    except (AttributeError, OSError, ValueError):
        return 0


class Progress:
    """A bar of ``total`` steps (``unit`` each) labelled ``label`` on ``stream``
    (default stderr); ``enabled`` None: only when ``stream`` is a terminal."""

    def __init__(self, total: int, label: str, *, unit: str = "msgs", stream=None,
                 enabled: bool | None = None):
        from tqdm import tqdm

        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = bool(enabled)
        self.total = max(int(total), 1)
        self.done = 0
        # A terminal that reports no width (a fresh pseudo-terminal) would get an empty
        # bar: 80 columns then; otherwise tqdm follows the terminal's width.
        wide = _columns(self.stream) > 0
        self._bar = tqdm(total=self.total, desc=label, unit=f" {unit}", file=self.stream,
                         disable=not self.enabled, mininterval=0.1, dynamic_ncols=wide,
                         ncols=None if wide else 80, leave=True)

    def update(self, n: int = 1) -> None:
        """``n`` more steps done."""
        self.done += n
        self._bar.update(n)

    def close(self) -> None:
        """The bar's last state and a newline (nothing when disabled)."""
        self._bar.close()
