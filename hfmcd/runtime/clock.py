"""Clocks for the loop: the monotonic clock with absolute deadlines, and a simulated one.

The loop asks a clock for ``now_ns()`` and to ``sleep_until(deadline_ns)``. The real clock
sleeps to absolute deadlines on CLOCK_MONOTONIC (a relative ``sleep(period - elapsed)``
drifts: DESIGN.md section 7 measured 460 Hz for 500). Python 3.11 has no
``clock_nanosleep``, so the real clock sleeps most of the gap and spins the last stretch.
The simulated clock jumps straight to the deadline, so the same loop runs as fast as the
CPU allows.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now_ns(self) -> int: ...

    def sleep_until(self, deadline_ns: int) -> None: ...


class MonotonicClock:
    """CLOCK_MONOTONIC with absolute-deadline sleeps.

    ``spin_ns``: the last stretch before a deadline is spent polling instead of sleeping,
    because the kernel wakes a sleeping thread late (70–180 µs on this VM, DESIGN.md 7).
    """

    def __init__(self, spin_ns: int = 200_000) -> None:
        self.spin_ns = spin_ns

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        remaining = deadline_ns - time.monotonic_ns()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) / 1e9)
        while time.monotonic_ns() < deadline_ns:
            pass


class SimulatedClock:
    """A clock that only moves when the loop sleeps: each sleep jumps to its deadline."""

    def __init__(self, start_ns: int = 0) -> None:
        self._now = start_ns
        self.extra_delay_ns = 0  # tests: add this to the next wake-up (a starved CPU)

    def now_ns(self) -> int:
        return self._now

    def advance(self, ns: int) -> None:
        """Let simulated time pass inside a period (compute time, injected stalls)."""
        self._now += ns

    def sleep_until(self, deadline_ns: int) -> None:
        self._now = max(self._now, deadline_ns) + self.extra_delay_ns
        self.extra_delay_ns = 0
