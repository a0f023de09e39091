"""A one-line progress bar on stderr for long offline runs (replay, log tools).

Shown only when asked (``--progress``) or when the stream is a terminal; redrawn at most
:data:`REDRAW_S` apart so that drawing costs nothing next to the work; erased at the end.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

REDRAW_S = 0.2
WIDTH = 30


class Progress:
    """``update(done_bytes, ticks)`` as work proceeds, ``close()`` at the end.

    `total_bytes` is the file's size (the bar's 100 %); `period_s` the record's tick
    period, for the speed shown as a multiple of real time.
    """

    def __init__(self, label: str, total_bytes: int, period_s: float, *,
                 enabled: bool | None = None, stream: TextIO | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty and isatty())
        self.enabled = enabled
        self.label = label
        self.total = max(1, total_bytes)
        self.period_s = period_s
        self._t0 = time.monotonic()
        self._next = self._t0 + REDRAW_S
        self._drawn = False

    def update(self, done_bytes: int, ticks: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + REDRAW_S
        frac = min(1.0, done_bytes / self.total)
        fill = round(frac * WIDTH)
        rate = ticks * self.period_s / (now - self._t0) if now > self._t0 else 0.0
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (WIDTH - fill)}] {frac:4.0%} "
                          f"{ticks} ticks, {rate:.1f}x real time ")
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self._drawn = False
