"""What a tuner compares between a recorded run and its replay: torque, pitch, speed, safety.

:class:`RunStats` is fed the `/command`, `/state` and `/safety` objects of each tick (as
recorded, or as replayed) and keeps

* the peak |torque| per wheel and the peak |assist| (feedforward + sensorless + one-hand)
  and |attenuation| torque of both wheels together, N·m;
* the mean attenuation torque of both wheels while the slope estimate is uphill
  (``slope_rad`` > :data:`SLOPE_RAD`), N·m: positive (forward) is the counter-torque
  against gravity, which pulls the chair back down (DESIGN.md section 1);
* the peak pitch (nose-up), the peak and mean |speed| and the distance;
* the safety transitions (tick, state, reason) and the time spent in each state.

:func:`comparison` lays two of them side by side.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Any

SLOPE_RAD = 0.02     # 1.1°: a slope estimate beyond the observer's level-ground noise

def _num(value: Any) -> float:
    """A JSON number (or a non-finite string) as a float; other values as NaN."""
    t = type(value)
    if t is float:
        return value
    if t is int:
        return float(value)
    if value == "Infinity":
        return math.inf
    if value == "-Infinity":
        return -math.inf
    return math.nan


def _peak(current: float, value: float) -> float:
    return value if not current >= value else current    # a NaN value wins: it must show


@dataclass
class RunStats:
    """Statistics of one run (module docstring); ``dt`` is the period, s."""

    dt: float
    ticks: int = 0
    peak_torque_l_nm: float = 0.0
    peak_torque_r_nm: float = 0.0
    peak_assist_nm: float = 0.0
    peak_attenuation_nm: float = 0.0
    uphill_ticks: int = 0
    uphill_attenuation_sum_nm: float = 0.0
    peak_pitch_rad: float = -math.inf
    peak_speed_m_s: float = 0.0
    speed_sum_m_s: float = 0.0
    transitions: list[tuple[int, str, str]] = field(default_factory=list)
    state_ticks: Counter[str] = field(default_factory=Counter)
    _state: str | None = None

    def add(self, command: dict[str, Any] | None, state: dict[str, Any] | None,
            safety: dict[str, Any] | None) -> None:
        """One tick's objects (any may be None: not recorded)."""
        self.ticks += 1
        if safety is not None:
            name = str(safety.get("state"))
            if safety.get("transition"):
                self.transitions.append((int(safety.get("tick", -1)), name, str(safety.get("reason", ""))))
            self._state = name
        if self._state is not None:
            self.state_ticks[self._state] += 1
        att = 0.0
        if command is not None:
            g = command.get
            self.peak_torque_l_nm = _peak(self.peak_torque_l_nm, abs(_num(g("torque_l_nm"))))
            self.peak_torque_r_nm = _peak(self.peak_torque_r_nm, abs(_num(g("torque_r_nm"))))
            assist = (_num(g("feedforward_l_nm", 0.0)) + _num(g("feedforward_r_nm", 0.0))
                      + _num(g("sensorless_l_nm", 0.0)) + _num(g("sensorless_r_nm", 0.0))
                      + _num(g("onehand_l_nm", 0.0)) + _num(g("onehand_r_nm", 0.0)))
            self.peak_assist_nm = _peak(self.peak_assist_nm, abs(assist))
            att = _num(g("attenuation_l_nm", 0.0)) + _num(g("attenuation_r_nm", 0.0))
            self.peak_attenuation_nm = _peak(self.peak_attenuation_nm, abs(att))
        if state is not None:
            v = abs(_num(state.get("velocity_m_s")))
            self.peak_speed_m_s = _peak(self.peak_speed_m_s, v)
            self.speed_sum_m_s += v
            self.peak_pitch_rad = _peak(self.peak_pitch_rad, _num(state.get("pitch_rad")))
            if command is not None and _num(state.get("slope_rad")) > SLOPE_RAD:
                self.uphill_ticks += 1
                self.uphill_attenuation_sum_nm += att

    def copy(self) -> RunStats:
        return replace(self, transitions=list(self.transitions), state_ticks=Counter(self.state_ticks))

    @property
    def mean_speed_m_s(self) -> float:
        return self.speed_sum_m_s / self.ticks if self.ticks else 0.0

    @property
    def distance_m(self) -> float:
        return self.speed_sum_m_s * self.dt

    @property
    def uphill_attenuation_mean_nm(self) -> float:
        return self.uphill_attenuation_sum_nm / self.uphill_ticks if self.uphill_ticks else math.nan

    def rows(self) -> list[tuple[str, float, str]]:
        """(label, value, format) of every figure, in the order :func:`comparison` shows."""
        return [
            ("peak torque, left wheel (N·m)", self.peak_torque_l_nm, ".2f"),
            ("peak torque, right wheel (N·m)", self.peak_torque_r_nm, ".2f"),
            ("peak assist torque, both wheels (N·m)", self.peak_assist_nm, ".2f"),
            ("peak attenuation torque, both wheels (N·m)", self.peak_attenuation_nm, ".2f"),
            (f"mean attenuation torque uphill, {self.uphill_ticks * self.dt:.1f} s (N·m)",
             self.uphill_attenuation_mean_nm, ".2f"),
            ("peak pitch (deg)", math.degrees(self.peak_pitch_rad) if self.ticks else math.nan, ".2f"),
            ("peak speed (m/s)", self.peak_speed_m_s, ".3f"),
            ("mean speed (m/s)", self.mean_speed_m_s, ".3f"),
            ("distance (m)", self.distance_m, ".1f"),
            ("safety transitions", float(len(self.transitions)), ".0f"),
        ]


def _fmt(value: float, spec: str) -> str:
    return "-" if math.isnan(value) else format(value, spec)


def summary_lines(stats: RunStats) -> list[str]:
    lines = [f"  {label:<46} {_fmt(value, spec):>10}" for label, value, spec in stats.rows()]
    lines += [f"  {t * stats.dt:9.3f} s  {state}: {reason}" for t, state, reason in stats.transitions[:20]]
    if len(stats.transitions) > 20:
        lines.append(f"  … {len(stats.transitions) - 20} more")
    return lines


def comparison(recorded: RunStats, replayed: RunStats) -> list[str]:
    """Lines of a side-by-side table (recorded, replayed, change) and the safety events
    that differ."""
    lines = [f"  {'':<46} {'recorded':>10} {'replayed':>10} {'change':>10}"]
    for (label, a, spec), (_, b, _) in zip(recorded.rows(), replayed.rows()):
        change = "" if math.isnan(a) or math.isnan(b) or a == b else format(b - a, "+" + spec)
        lines.append(f"  {label:<46} {_fmt(a, spec):>10} {_fmt(b, spec):>10} {change:>10}")
    rec = {(t, s) for t, s, _ in recorded.transitions}
    rep = {(t, s) for t, s, _ in replayed.transitions}
    for title, events, other in (("only recorded", recorded.transitions, rep),
                                 ("only replayed", replayed.transitions, rec)):
        diff = [(t, s, r) for t, s, r in events if (t, s) not in other]
        for t, s, r in diff[:10]:
            lines.append(f"  {title}: {t * recorded.dt:9.3f} s  {s}: {r}")
        if len(diff) > 10:
            lines.append(f"  {title}: … {len(diff) - 10} more")
    return lines
