"""Thresholds and times of the safety interlocks (DESIGN.md section 6).

Every field is SI (m/s, rad, rad/s, N·m, V, °C, s) or a count of control periods; the
reasoning for each default is in docs/safety.md. ``SafetyConfig`` validates every field
on construction (``ParameterError`` naming the parameter and its allowed range) and the
relations between fields (a clear threshold lies on the safe side of its trip threshold),
so the daemon enforces the ranges whatever the client sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from hfmcd.errors import ParameterError
from hfmcd.types import require_range

KMH = 1.0 / 3.6  # m/s per km/h


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Safety parameters. Times in seconds are turned into control periods by ``ticks``."""

    dt_s: float = 0.002                     # control period (500 Hz)
    # freshness and rejection, per node
    stale_periods: int = 3                  # periods without a valid sample that trip
    rejected_limit_frames: float = 4.0      # rejection bucket level that trips
    rejected_leak_frames_s: float = 10.0    # bucket leak: isolated rejections never trip
    motor_lost_s: float = 0.1               # motor status silent this long: node lost
    startup_s: float = 1.0                  # all clear and standing still this long
    clear_hold_s: float = 1.0               # a non-latched cause clear this long to drop
    # speed
    overspeed_m_s: float = 6.0 * KMH        # 1.667 m/s, assist withheld above
    overspeed_hysteresis_m_s: float = 0.5 * KMH
    downhill_speed_m_s: float = 1.3         # moving down a slope faster: controlled stop
    downhill_slope_rad: float = 0.035       # |slope| counted as a slope (2°)
    speed_onset_s: float = 0.1              # speed over a limit this long to trip
    # tip-over zone, fig. 4.8
    balance_pitch_rad: float = 0.20         # φ0 of (4.5), the chair's (chair.phi0_rad)
    tip_margin_rad: float = 0.0             # predicted pitch φ0 + this trips: at the balance point
    tip_min_rate_rad_s: float = 0.3         # ... while pitching up at least this fast
    tip_static_rad: float = 0.05            # or the pitch itself this far past the balance point
    tip_pitch_rate_rad_s: float = 3.0       # nose-up pitch rate that trips regardless
    tip_lookahead_s: float = 0.2            # phase-plane look-ahead φ̂ + φ̇ T
    tip_hysteresis_rad: float = 0.05
    tip_onset_s: float = 0.06               # the gyro check's confirmation (gyro_check) and the observer's return
    # rim sensor against the observer's rider-torque estimate
    rim_disagree_nm: float = 6.0            # per wheel, plus rim_disagree_rel of the witness
    rim_disagree_rel: float = 0.3
    rim_disagree_budget_nm_s: float = 0.8   # accumulated excess that trips
    rim_loss_scale: float = 0.5             # SENSORLESS assist scale without a rim check
    rim_neutral_nm: float = 3.0             # |rim torque| allowed when the assist engages
    # estimates no chair can have (an estimator fault): docs/safety.md argues each figure
    implausible_torque_nm: float = 500.0    # |rider torque estimate| per wheel; the sum: twice
    implausible_speed_m_s: float = 12.0     # |v̂|: 40 rad/s wheel rate at r = 0.30 m
    implausible_pitch_rad: float = 0.5 * math.pi    # |φ̂|: the chair on its back
    implausible_pitch_rate_rad_s: float = 10.0      # |φ̇|: 2.5 x a fall from balance to the ground
    # loop timing
    overrun_stop_count: int = 5             # consecutive overruns: controlled stop
    overrun_fault_count: int = 20           # consecutive overruns: latched fault
    # bus
    bus_passive_scale: float = 0.5
    # supply
    voltage_low_v: float = 22.0             # derate linearly below
    voltage_critical_v: float = 20.0        # controlled stop, latched
    voltage_hysteresis_v: float = 0.5
    voltage_onset_s: float = 0.5            # rides through sag under load
    # motor temperature
    temp_high_c: float = 70.0               # derate linearly above
    temp_critical_c: float = 85.0           # controlled stop
    temp_hysteresis_c: float = 5.0
    # ramps, standstill, reset
    safe_stop_ramp_s: float = 0.5           # assist scale 1 -> 0 in SAFE_STOP
    scale_rise_s: float = 0.5               # assist scale 0 -> 1 (soft start, derate release)
    standstill_m_s: float = 0.05
    standstill_s: float = 0.5
    clear_fault_repeat: int = 3             # periods CLEAR_FAULT is sent after a reset
    clear_fault_grace_s: float = 0.3        # motor latches ignored after a reset

    def __post_init__(self) -> None:
        for f in fields(self):
            lo, hi, unit = _RANGES[f.name]
            value = getattr(self, f.name)
            if f.type == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
                raise ParameterError(f.name, value, f"must be an integer in [{lo}, {hi}]")
            require_range(f.name, value, lo, hi, unit)
        self._check_relations()

    def _check_relations(self) -> None:
        def below(name: str, value: float, bound_name: str, bound: float) -> None:
            if not value < bound:
                raise ParameterError(name, value, f"must be < {bound_name} = {bound!r}")

        below("overspeed_hysteresis_m_s", self.overspeed_hysteresis_m_s,
              "overspeed_m_s - standstill_m_s", self.overspeed_m_s - self.standstill_m_s)
        below("downhill_speed_m_s", self.downhill_speed_m_s, "overspeed_m_s", self.overspeed_m_s)
        below("standstill_m_s", self.standstill_m_s,
              "downhill_speed_m_s - overspeed_hysteresis_m_s",
              self.downhill_speed_m_s - self.overspeed_hysteresis_m_s)
        below("tip_hysteresis_rad", self.tip_hysteresis_rad, "tip_pitch_rad", self.tip_pitch_rad)
        below("voltage_critical_v", self.voltage_critical_v, "voltage_low_v", self.voltage_low_v)
        below("voltage_hysteresis_v", self.voltage_hysteresis_v,
              "voltage_low_v - voltage_critical_v", self.voltage_low_v - self.voltage_critical_v)
        below("temp_high_c", self.temp_high_c, "temp_critical_c", self.temp_critical_c)
        below("temp_hysteresis_c", self.temp_hysteresis_c,
              "temp_critical_c - temp_high_c", self.temp_critical_c - self.temp_high_c)
        below("overrun_stop_count", self.overrun_stop_count,
              "overrun_fault_count", self.overrun_fault_count)
        if self.ticks(self.motor_lost_s) <= self.stale_periods:
            raise ParameterError("motor_lost_s", self.motor_lost_s,
                                 f"must exceed stale_periods * dt_s = {self.stale_periods * self.dt_s!r} s")

    @property
    def descent_speed_m_s(self) -> float:
        """The speed the core's descent brake holds a chair below when it rolls down a slope:
        two hystereses under the downhill stop, so that the stop is the brake's backup."""
        return self.downhill_speed_m_s - 2.0 * self.overspeed_hysteresis_m_s

    @property
    def tip_pitch_rad(self) -> float:
        """The predicted nose-up pitch that trips the tip-over zone: φ0 + tip_margin_rad."""
        return self.balance_pitch_rad + self.tip_margin_rad

    def ticks(self, seconds: float) -> int:
        """Control periods covering ``seconds``: ceil(seconds / dt_s), at least 1."""
        return max(1, math.ceil(seconds / self.dt_s - 1e-9))


# name: (lo, hi, unit); the outer limits are what the daemon accepts at all.
_RANGES: dict[str, tuple[float, float, str]] = {
    "dt_s": (0.0005, 0.02, "s"),
    "stale_periods": (1, 50, "periods"),
    "rejected_limit_frames": (1.0, 100.0, "frames"),
    "rejected_leak_frames_s": (0.0, 1000.0, "frames/s"),
    "motor_lost_s": (0.005, 1.0, "s"),
    "startup_s": (0.0, 10.0, "s"),
    "clear_hold_s": (0.0, 10.0, "s"),
    "overspeed_m_s": (0.5, 15.0 * KMH, "m/s"),
    "overspeed_hysteresis_m_s": (0.0, 1.0, "m/s"),
    "downhill_speed_m_s": (0.2, 15.0 * KMH, "m/s"),
    "downhill_slope_rad": (0.0, 0.3, "rad"),
    "speed_onset_s": (0.0, 1.0, "s"),
    "balance_pitch_rad": (0.02, 0.5, "rad"),
    "tip_margin_rad": (-0.15, 0.1, "rad"),
    "tip_min_rate_rad_s": (0.0, 5.0, "rad/s"),
    "tip_static_rad": (0.0, 0.3, "rad"),
    "tip_pitch_rate_rad_s": (0.2, 10.0, "rad/s"),
    "tip_lookahead_s": (0.0, 1.0, "s"),
    "tip_hysteresis_rad": (0.0, 0.2, "rad"),
    "tip_onset_s": (0.0, 0.1, "s"),
    "rim_disagree_nm": (1.0, 100.0, "N·m"),
    "rim_disagree_rel": (0.0, 2.0, ""),
    "rim_disagree_budget_nm_s": (0.05, 20.0, "N·m·s"),
    "rim_loss_scale": (0.0, 1.0, ""),
    "rim_neutral_nm": (0.5, 20.0, "N·m"),
    # each lower end is the upper end of the interlock the bound must stay above (the rim
    # sensor's full scale and rim_disagree_nm; overspeed_m_s; tip_pitch_rad and
    # tip_pitch_rate_rad_s), so that no legitimate limit is ever preempted by this row
    "implausible_torque_nm": (100.0, 10000.0, "N·m"),
    "implausible_speed_m_s": (15.0 * KMH, 50.0, "m/s"),
    "implausible_pitch_rad": (0.6, math.pi, "rad"),
    "implausible_pitch_rate_rad_s": (10.0, 100.0, "rad/s"),
    "overrun_stop_count": (1, 1000, "periods"),
    "overrun_fault_count": (2, 10000, "periods"),
    "bus_passive_scale": (0.0, 1.0, ""),
    "voltage_low_v": (6.0, 60.0, "V"),
    "voltage_critical_v": (5.0, 60.0, "V"),
    "voltage_hysteresis_v": (0.0, 5.0, "V"),
    "voltage_onset_s": (0.0, 5.0, "s"),
    "temp_high_c": (20.0, 150.0, "°C"),
    "temp_critical_c": (30.0, 160.0, "°C"),
    "temp_hysteresis_c": (0.0, 30.0, "°C"),
    "safe_stop_ramp_s": (0.05, 3.0, "s"),
    "scale_rise_s": (0.0, 10.0, "s"),
    "standstill_m_s": (0.005, 0.3, "m/s"),
    "standstill_s": (0.0, 5.0, "s"),
    "clear_fault_repeat": (1, 50, "periods"),
    "clear_fault_grace_s": (0.0, 2.0, "s"),
}
