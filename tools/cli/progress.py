"""A one-line progress indicator on stderr (quiet when stderr is not a terminal, except at the end)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Call with (done, total); prints ``label  42%  6.3/15.0 s  [2.1 s]``, or for a count (any unit but
    seconds) ``sweep  25%  43/171 runs  [80.2 s]``."""

    def __init__(self, label: str, unit: str = "s", stream=None):
        self.label, self.unit = label, unit
        self.stream = stream or sys.stderr
        self.start = time.monotonic()
        self.tty = self.stream.isatty()
        self._last_pct = -1

    def __call__(self, done: float, total: float) -> None:
        pct = int(100 * done / total) if total else 100
        finished = done >= total
        if not self.tty and not finished:
            # in logs, a line every 25 % is enough
            if pct // 25 == self._last_pct // 25:
                return
        if pct == self._last_pct and not finished:
            return
        self._last_pct = pct
        elapsed = time.monotonic() - self.start
        line = f"{self.label}  {pct:3d}%  {self._amount(done)}/{self._amount(total)} {self.unit}  [{elapsed:.1f} s]"
        end = "\n" if (finished or not self.tty) else ""
        self.stream.write(("\r" if self.tty else "") + line + end)
        self.stream.flush()

    def _amount(self, x: float) -> str:
        """Seconds with a decimal; a count (runs, trials) as the whole number it is."""
        return f"{x:.1f}" if self.unit == "s" else f"{x:.0f}"
