"""Loop timing statistics, kept continuously with bounded memory.

Period error is the wake-up time minus the deadline (ns). Percentiles come from a
fixed-bin histogram (10 µs bins up to 50 ms, one overflow bin), so they cost O(1) per tick
and never grow memory however long the daemon runs.
"""

from __future__ import annotations

from dataclasses import dataclass

_BIN_NS = 10_000
_BINS = 5_000  # 50 ms of 10 µs bins


class Histogram:
    """Non-negative durations in ns; percentile read-out with 10 µs resolution."""

    __slots__ = ("counts", "n", "max_ns", "sum_ns")

    def __init__(self) -> None:
        self.counts = [0] * (_BINS + 1)
        self.n = 0
        self.max_ns = 0
        self.sum_ns = 0

    def add(self, ns: int) -> None:
        if ns < 0:
            ns = 0
        i = ns // _BIN_NS
        self.counts[i if i < _BINS else _BINS] += 1
        self.n += 1
        self.sum_ns += ns
        if ns > self.max_ns:
            self.max_ns = ns

    def percentile_ns(self, p: float) -> int:
        """Upper edge of the bin holding the p-th percentile (0 < p <= 100)."""
        return self.percentiles_ns((p,))[0]

    def percentiles_ns(self, ps: tuple[float, ...]) -> tuple[int, ...]:
        """:meth:`percentile_ns` of each of ``ps`` (ascending) in one pass over the bins,
        stopping at the last one needed (the `/loop` record reads three a second)."""
        if self.n == 0:
            return (0,) * len(ps)
        out: list[int] = []
        targets = [p / 100.0 * self.n for p in ps]
        acc = 0
        j = 0
        for i, c in enumerate(self.counts):
            if not c:
                continue
            acc += c
            while j < len(targets) and acc >= targets[j]:
                out.append(self.max_ns if i == _BINS else min((i + 1) * _BIN_NS, self.max_ns))
                j += 1
            if j == len(targets):
                break
        out += [self.max_ns] * (len(ps) - len(out))
        return tuple(out)


@dataclass(frozen=True, slots=True)
class TimingSnapshot:
    """What `/loop` records and `hfmcd status` shows (µs unless named otherwise)."""

    ticks: int
    period_error_p50_us: float
    period_error_p99_us: float
    period_error_p999_us: float
    period_error_max_us: float
    compute_mean_us: float
    compute_p99_us: float
    compute_max_us: float
    overruns: int
    consecutive_overruns: int
    max_consecutive_overruns: int
    missed_periods: int = 0      # deadlines skipped after a stall (each counted as an overrun)


class LoopTiming:
    """Counts overruns (a period that started later than ``overrun_fraction`` of a period
    past its deadline, or whose compute did not finish within the period)."""

    def __init__(self, period_ns: int, overrun_fraction: float = 0.5) -> None:
        self.period_ns = period_ns
        self.late_limit_ns = int(period_ns * overrun_fraction)
        self.period_error = Histogram()
        self.compute = Histogram()
        self.overruns = 0
        self.consecutive_overruns = 0
        self.max_consecutive_overruns = 0
        self.on_time = 0        # consecutive periods without an overrun, up to now
        self.missed_periods = 0

    def record(self, lateness_ns: int, compute_ns: int) -> None:
        self.period_error.add(lateness_ns)
        self.compute.add(compute_ns)
        if lateness_ns > self.late_limit_ns or compute_ns > self.period_ns:
            self.overruns += 1
            self.consecutive_overruns += 1
            if self.consecutive_overruns > self.max_consecutive_overruns:
                self.max_consecutive_overruns = self.consecutive_overruns
            self.on_time = 0
        else:
            self.consecutive_overruns = 0
            self.on_time += 1

    def missed(self, periods: int) -> None:
        """``periods`` deadlines passed without a period run (the loop stalled and skips
        them): each is an overrun, so that a stall of many periods reaches the safety's
        consecutive-overrun count as what it was, not as one late period."""
        self.missed_periods += periods
        self.overruns += periods
        self.consecutive_overruns += periods
        if self.consecutive_overruns > self.max_consecutive_overruns:
            self.max_consecutive_overruns = self.consecutive_overruns
        self.on_time = 0

    def snapshot(self) -> TimingSnapshot:
        pe, c = self.period_error, self.compute
        p50, p99, p999 = pe.percentiles_ns((50.0, 99.0, 99.9))
        return TimingSnapshot(
            ticks=pe.n,
            period_error_p50_us=p50 / 1e3,
            period_error_p99_us=p99 / 1e3,
            period_error_p999_us=p999 / 1e3,
            period_error_max_us=pe.max_ns / 1e3,
            compute_mean_us=(c.sum_ns / c.n / 1e3) if c.n else 0.0,
            compute_p99_us=c.percentile_ns(99) / 1e3,
            compute_max_us=c.max_ns / 1e3,
            overruns=self.overruns,
            consecutive_overruns=self.consecutive_overruns,
            max_consecutive_overruns=self.max_consecutive_overruns,
            missed_periods=self.missed_periods,
        )
