"""A one-line progress display on a terminal (stderr); silent when not attached to one."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``label: [#####     ]  50.0%  3.1s elapsed, ~3.1s left``, redrawn at most five times a second.

    Args:
        total: the number of units of work.
        label: what is shown before the bar.
        enabled: show it (default: when the stream is a terminal).
        stream: where to write (default: stderr).
    """

    def __init__(self, total: int, label: str, enabled: bool | None = None, stream: TextIO | None = None):
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.total, self.label = max(int(total), 1), label
        self.start = time.perf_counter()
        self._last = -1.0

    def update(self, done: int) -> None:
        """Show that ``done`` units of work are done."""
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.2 and done < self.total:
            return
        self._last = now
        frac = done / self.total
        elapsed = now - self.start
        eta = elapsed / frac - elapsed if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        self.stream.write(f"\r{self.label}: [{bar:<30}] {100 * frac:5.1f}%  {elapsed:6.1f}s elapsed, ~{eta:5.1f}s left")
        self.stream.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
