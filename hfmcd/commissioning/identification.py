"""Identification of the rider-plus-chair model by a short, bounded motor excitation (L1, pure).

``IdentificationSession(config).step(tick_input, estimate=None, safety_event=None)
-> (torque_l_nm, torque_r_nm, IdentificationStatus)`` once per period. The daemon sends
the two torques (MotorMode.TORQUE) and shows the status; applying the proposal is the
daemon's, on the operator's confirmation.

Procedure (chair on level ground with room for about ``max_travel_m`` ahead, rider
seated, hands off the rims; calibrated rim offsets and gyro bias in the config):

1. check — ``still_s`` at rest (encoder counts within ±1) with the rims unloaded;
2. forward — equal torques on both wheels, a relay on the speed: ±``torque_nm`` per wheel,
   accelerating below ``speed_low_m_s`` and braking above ``speed_high_m_s`` (hysteresis),
   out to ``travel_m``, then the same backwards to the start, then a proportional brake to
   rest. Moving in both directions makes the Coulomb rolling resistance (±d) separable from
   a slope's gravity and ends the run where it began;
3. yaw — opposite torques (τ_l = −u, τ_r = +u), the same relay on the yaw rate, out to
   ``heading_span_rad`` and back, then braked to rest;
4. analysis — (J, B, d₊, d₋, δ, and κ for the forward axis) of each axis by the filtered
   least squares of :mod:`hfmcd.commissioning.regression` (no encoder differencing), one
   axis per tick, then :func:`hfmcd.commissioning.proposal.propose`. The torque used is
   motor plus rim (calibrated offsets removed), as measured.

Every command is rate-limited to ``torque_rate_nm_s`` per wheel (a 16 N·m swing takes
0.2 s: about 0.07 g at 4 m/s³ for the rider). Speed and travel for the relay and the
bounds come from the encoders alone (a 50 ms difference), not from the core's observers,
which run on the very nominal model being identified.

Abort, within the period it is seen, torque zero on that same tick (and from then on):
a rider torque beyond ``rider_torque_nm`` on either rim (calibrated offset removed); a
safety event passed in by the daemon (see :func:`safety_event_reason`); a node without a
valid sample; a motor fault; speed or yaw rate beyond their bounds; travel or heading
beyond their bounds; the frame pitching (|φ̂ − φ̂_start| > ``max_pitch_change_rad`` from
the core's estimate, or the calibrated pitch gyro beyond ``max_pitch_rate_rad_s``: the
casters lifting); the whole session beyond ``timeout_s``.

The pitch model (3.8): on the casters the pitch is held (the contact carries it), so a
bounded excitation that keeps the casters down gives no pitch motion and J_φ, B_φ are
not identified here (the result says so). The centre-of-gravity angle φ0 comes from a
held wheelie, :mod:`hfmcd.commissioning.balance`.
"""

from __future__ import annotations

import math
from array import array
from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from hfmcd.commissioning.proposal import Proposal, ProposalConfig, propose
from hfmcd.commissioning.regression import AxisFit, FitError, fit_axis, warm_up
from hfmcd.commissioning.session import (
    Refusal,
    RefusalCode,
    SessionState,
    SessionStatus,
    check_dt_and_chair,
    check_positive_fields,
    deg,
    first_invalid_node,
    refused,
    ticks_for,
)
from hfmcd.core import Estimate
from hfmcd.errors import ParameterError
from hfmcd.estimation import EncoderUnwrapper
from hfmcd.safety import SafetyDecision
from hfmcd.safety.codes import Action, FaultCode
from hfmcd.types import ChairModel, MotorState, TickInput, require_range

AXES = ("forward", "yaw")

PITCH_NOT_IDENTIFIED = ("J_phi, B_phi not identified: on the casters the pitch is held, so a "
                        "bounded excitation that keeps them down gives no pitch motion")


@dataclass(frozen=True, slots=True)
class IdentificationConfig:
    """Excitation, bounds and analysis (SI). Defaults argued in docs/commissioning.md.

    chair                    wheel radius, track, encoder resolution
    axes                     which models to identify, in order ("forward", "yaw")
    rim_offset_l/r_nm        calibrated rim zero offsets (removed before every use)
    pitch_gyro_bias_rad_s    calibrated gyro bias (for the pitch-rate abort)
    torque_nm                forward relay torque per wheel
    speed_low_m_s, speed_high_m_s   the relay's speed band
    travel_m                 forward travel before turning back
    yaw_torque_nm            yaw relay torque per wheel (Δτ = 2 × this)
    yaw_rate_low_rad_s, yaw_rate_high_rad_s   the relay's yaw-rate band
    heading_span_rad         heading change before turning back
    torque_rate_nm_s         command rate limit per wheel
    max_speed_m_s, max_travel_m, max_yaw_rate_rad_s, max_heading_rad   abort bounds
    rider_torque_nm          rim torque that means the rider took hold (15 σ of 0.2 N·m)
    max_pitch_change_rad, max_pitch_rate_rad_s   frame pitch that means the casters lift
    still_s                  rest needed before, between and after the axes
    settle_timeout_s         the brake (or, between axes, no torque) must bring the chair
                             to rest within this, else it is on a slope (NOT_LEVEL)
    speed_window_s           the encoder difference for speed
    timeout_s                the whole session's bound
    bandwidth_rad_s          λ of the state-variable filter
    max_relative_std_J       refuse a J whose standard error is beyond this fraction
    proposal                 margins and the assist design for the proposal
    """

    dt: float = 0.002
    chair: ChairModel = field(default_factory=ChairModel)
    axes: tuple[str, ...] = AXES
    rim_offset_l_nm: float = 0.0
    rim_offset_r_nm: float = 0.0
    pitch_gyro_bias_rad_s: float = 0.0
    torque_nm: float = 8.0
    speed_low_m_s: float = 0.10
    speed_high_m_s: float = 0.55
    travel_m: float = 1.0
    yaw_torque_nm: float = 8.0
    yaw_rate_low_rad_s: float = 0.3
    yaw_rate_high_rad_s: float = 0.6
    heading_span_rad: float = 0.8
    torque_rate_nm_s: float = 80.0
    max_speed_m_s: float = 0.75
    max_travel_m: float = 1.5
    max_yaw_rate_rad_s: float = 1.0
    max_heading_rad: float = 1.2
    rider_torque_nm: float = 3.0
    max_pitch_change_rad: float = 0.03
    max_pitch_rate_rad_s: float = 0.3
    still_s: float = 0.5
    settle_timeout_s: float = 4.0
    speed_window_s: float = 0.05
    timeout_s: float = 60.0
    bandwidth_rad_s: float = 20.0
    max_relative_std_J: float = 0.05
    proposal: ProposalConfig = field(default_factory=ProposalConfig)

    def __post_init__(self) -> None:
        check_dt_and_chair(self.dt, self.chair)
        if not (isinstance(self.axes, tuple) and self.axes and set(self.axes) <= set(AXES)
                and len(set(self.axes)) == len(self.axes)):
            raise ParameterError("axes", self.axes, f"must be a non-empty tuple of distinct {AXES}")
        check_positive_fields(self, (
            "torque_nm", "speed_low_m_s", "speed_high_m_s", "travel_m", "yaw_torque_nm",
            "yaw_rate_low_rad_s", "yaw_rate_high_rad_s", "heading_span_rad",
            "torque_rate_nm_s", "max_speed_m_s", "max_travel_m", "max_yaw_rate_rad_s",
            "max_heading_rad", "rider_torque_nm", "max_pitch_change_rad",
            "max_pitch_rate_rad_s", "still_s", "settle_timeout_s", "speed_window_s", "timeout_s",
            "bandwidth_rad_s", "max_relative_std_J"))
        for name in ("rim_offset_l_nm", "rim_offset_r_nm"):
            require_range(name, getattr(self, name), -20.0, 20.0, "N·m")
        require_range("pitch_gyro_bias_rad_s", self.pitch_gyro_bias_rad_s, -1.0, 1.0, "rad/s")
        require_range("torque_nm", self.torque_nm, 0.0, 20.0, "N·m")
        require_range("yaw_torque_nm", self.yaw_torque_nm, 0.0, 20.0, "N·m")
        for lo, hi, top in (("speed_low_m_s", "speed_high_m_s", "max_speed_m_s"),
                            ("yaw_rate_low_rad_s", "yaw_rate_high_rad_s", "max_yaw_rate_rad_s"),
                            ("travel_m", "max_travel_m", None),
                            ("heading_span_rad", "max_heading_rad", None)):
            if not getattr(self, lo) < getattr(self, hi):
                raise ParameterError(hi, getattr(self, hi), f"must be > {lo} = {getattr(self, lo)!r}")
            if top is not None and not getattr(self, hi) < getattr(self, top):
                raise ParameterError(top, getattr(self, top), f"must be > {hi} = {getattr(self, hi)!r}")
        require_range("max_speed_m_s", self.max_speed_m_s, 0.0, 1.5, "m/s")
        if not isinstance(self.proposal, ProposalConfig):
            raise ParameterError("proposal", self.proposal, "must be a ProposalConfig")


class AxisEstimate(NamedTuple):
    """One axis's estimate with its 95 % confidence intervals (±1.96 σ, Newey–West)."""

    axis: str
    fit: AxisFit
    J_ci: tuple[float, float]
    B_ci: tuple[float, float]


class IdentificationResult(NamedTuple):
    """Estimates, confidence intervals, the proposal and its design metrics."""

    forward: AxisEstimate | None
    yaw: AxisEstimate | None
    proposal: Proposal | None
    pitch_note: str


#: What the session says after a tick (state, phase, prompt, progress, result, refusal).
IdentificationStatus = SessionStatus[IdentificationResult]


def safety_event_reason(decision: SafetyDecision,
                        ignore: tuple[FaultCode, ...] = (FaultCode.ASSIST_OFF,)) -> str | None:
    """The reason to abort an identification for this safety decision, or None.

    Any active interlock that asks for more than a warning (derate or worse) is an event,
    except the codes in ``ignore`` (by default ASSIST_OFF: the daemon runs the excitation
    with the assist off). The thin wiring: ``session.step(t, est, safety_event_reason(d))``.
    """
    for f in decision.active_faults:
        if f.action >= Action.DERATE and f.code not in ignore:
            return f"{f.code.name}: {f.reason}"
    return None


_PROMPT = "identifying: stay seated, hands off the rims; the chair will move about 1 m and turn"


class _Relay:
    """A bounded relay on one axis's speed: out to ``span``, back to 0, braked to rest.

    It switches on the speed predicted ``lead_s`` ahead (v + a·lead), so that the speed
    the chair reaches stays within the band despite the speed estimate's lag and the
    command's rate limit (without it the band overshoots by a·lead at each end).
    """

    def __init__(self, torque: float, low: float, high: float, span: float, lead_s: float) -> None:
        self.torque, self.low, self.high, self.span, self.lead = torque, low, high, span, lead_s
        self.phase = "out"
        self.accel = True

    def command(self, speed: float, accel: float, travel: float) -> float:
        """Per-wheel axis torque for this tick (signed)."""
        if self.phase == "out" and travel >= self.span:
            self.phase, self.accel = "back", True
        elif self.phase == "back" and travel <= 0.0:
            self.phase = "stop"
        if self.phase == "stop":
            return -self.torque * max(-1.0, min(1.0, speed / self.low))
        d = 1.0 if self.phase == "out" else -1.0
        s = d * (speed + accel * self.lead)
        if s <= self.low:
            self.accel = True
        elif s >= self.high:
            self.accel = False
        return d * self.torque if self.accel else -d * self.torque


class _Record:
    """One axis's samples, appended per tick into typed arrays (cheap to append and to
    hand to numpy without a copy)."""

    def __init__(self) -> None:
        self.n_l, self.n_r = array("q"), array("q")
        self.tq_l, self.tq_r, self.speed = array("d"), array("d"), array("d")

    def append(self, n_l: int, n_r: int, tq_l: float, tq_r: float, speed: float) -> None:
        self.n_l.append(n_l)
        self.n_r.append(n_r)
        self.tq_l.append(tq_l)
        self.tq_r.append(tq_r)
        self.speed.append(speed)

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(np.frombuffer(a, dtype=np.int64 if a.typecode == "q" else np.float64)
                     .astype(np.float64)
                     for a in (self.n_l, self.n_r, self.tq_l, self.tq_r, self.speed))


class IdentificationSession:
    """``step(t, estimate=None, safety_event=None) -> (τ_l, τ_r, status)``; module docstring.

    Phases: check → forward → rest → yaw → rest → analysis (one axis fitted per tick, then
    the proposal: about a millisecond each, with the chair at rest and no torque) → done.
    """

    def __init__(self, config: IdentificationConfig | None = None) -> None:
        self.config = cfg = IdentificationConfig() if config is None else config
        if not isinstance(cfg, IdentificationConfig):
            raise ParameterError("config", cfg, "must be an IdentificationConfig")
        ch = cfg.chair
        # the filters are designed, and numpy's and scipy's routines loaded, now rather
        # than on the analysis ticks (their first call costs milliseconds)
        warm_up(cfg.bandwidth_rad_s, cfg.dt)
        self._rad_per_count = 2.0 * math.pi / ch.encoder_counts_per_rev
        self._still_n = ticks_for("still_s", cfg.still_s, cfg.dt)
        self._settle_max_n = ticks_for("settle_timeout_s", cfg.settle_timeout_s, cfg.dt)
        self._settle_ticks = 0
        self._speed_n = ticks_for("speed_window_s", cfg.speed_window_s, cfg.dt)
        self._timeout_n = ticks_for("timeout_s", cfg.timeout_s, cfg.dt)
        self._rate = cfg.torque_rate_nm_s * cfg.dt
        self._unwrap = EncoderUnwrapper()
        self._enc = (self._unwrap.initial_state(), self._unwrap.initial_state())
        self._history: deque[tuple[int, int]] = deque(maxlen=2 * self._speed_n + 1)
        self._ticks = 0
        self._phase = "check"
        self._axes = list(cfg.axes)
        self._axis: str | None = None
        self._relay: _Relay | None = None
        self._start: tuple[int, int] | None = None       # counts where the chair started
        self._still_ref: tuple[int, int] | None = None
        self._still_ticks = 0
        self._pitch0: float | None = None
        self._origin = 0.0
        self._cmd = (0.0, 0.0)
        self._record = _Record()
        self._records: dict[str, _Record] = {}
        self._fits: dict[str, AxisEstimate] = {}
        self._status = SessionStatus(SessionState.RUNNING, "check", _PROMPT, 0.0)

    @property
    def status(self) -> IdentificationStatus:
        return self._status

    def records(self) -> dict[str, tuple[np.ndarray, ...]]:
        """Each finished axis's samples (counts l, r; torque l, r in N·m; axis speed), for
        a record or a plot."""
        return {axis: rec.arrays() for axis, rec in self._records.items()}

    # -- one period ------------------------------------------------------------------------
    def step(self, t: TickInput, estimate: Estimate | None = None,
             safety_event: str | None = None) -> tuple[float, float, IdentificationStatus]:
        """Feed one period; returns this period's torque commands and the status.

        ``safety_event``: the daemon's reason string when the safety monitor reports an
        event (:func:`safety_event_reason`), else None.
        """
        if self._status.state.terminal:
            return 0.0, 0.0, self._status
        if self._phase == "analysis":
            return self._analyse(t.tick)
        cfg = self.config
        self._ticks += 1
        abort = self._hazard(t, estimate, safety_event)
        if abort is not None:
            return self._stop(*abort, t.tick)
        el, n_l = self._unwrap.step(self._enc[0], t.encoder_count_l)
        er, n_r = self._unwrap.step(self._enc[1], t.encoder_count_r)
        self._enc = (el, er)
        self._history.append((n_l, n_r))
        if self._start is None:
            self._start = (n_l, n_r)
        speed, yaw_rate, accel, yaw_accel = self._speeds()
        travel, heading = self._travel(n_l, n_r)
        bound = self._bounds(speed, yaw_rate, travel, heading)
        if bound is not None:
            return self._stop(*bound, t.tick)
        if self._phase == "check" and self._moved_since_start(n_l, n_r):
            return self._stop(RefusalCode.NOT_STILL,
                              "the chair moved while identification was starting: it must "
                              "start at rest", t.tick, SessionState.REFUSED)
        settling = self._phase == "rest" or (self._relay is not None and self._relay.phase == "stop")
        self._settle_ticks = self._settle_ticks + 1 if settling else 0
        if self._settle_ticks > self._settle_max_n:
            what = "under the brake" if self._phase != "rest" else "with no torque"
            return self._stop(RefusalCode.NOT_LEVEL,
                              f"the chair does not come to rest {what} within "
                              f"{cfg.settle_timeout_s:g} s (speed {speed:+.3f} m/s, yaw rate "
                              f"{yaw_rate:+.3f} rad/s): on a slope? identification needs level "
                              "ground", t.tick)
        if self._phase in ("check", "rest"):
            if not self._hold_still(n_l, n_r):
                return self._emit(0.0, 0.0)
            if not self._axes:
                self._phase = "analysis"
                return self._analyse(t.tick)
            self._begin_axis(self._axes.pop(0), travel, heading)
        u = self._excite(speed, yaw_rate, accel, yaw_accel, travel, heading)
        tq_l, tq_r = self._limit(-u if self._axis == "yaw" else u, u)
        self._record.append(n_l, n_r,
                            t.motor_torque_l_nm + t.rim_torque_l_nm - cfg.rim_offset_l_nm,
                            t.motor_torque_r_nm + t.rim_torque_r_nm - cfg.rim_offset_r_nm,
                            yaw_rate if self._axis == "yaw" else speed)
        if self._relay is not None and self._relay.phase == "stop" and self._hold_still(n_l, n_r):
            self._end_axis()
        return self._emit(tq_l, tq_r)

    # -- hazards: every tick, before anything else ----------------------------------------
    def _hazard(self, t: TickInput, est: Estimate | None, safety_event: str | None
                ) -> tuple[RefusalCode, str] | None:
        cfg = self.config
        if safety_event:
            return RefusalCode.SAFETY_EVENT, f"safety event: {safety_event}"
        if self._ticks > self._timeout_n:
            return RefusalCode.TIMEOUT, f"not finished within {cfg.timeout_s:g} s"
        bad = first_invalid_node(t)
        if bad is not None:
            return RefusalCode.NODE_INVALID, f"no valid sample from {bad.name}"
        for side, bits, state, fresh in zip("LR", t.motor_fault_bits, t.motor_state, t.health_valid):
            if fresh and (bits or state in (MotorState.FAULT, MotorState.TIMEOUT_LATCHED)):
                return RefusalCode.MOTOR_FAULT, f"motor {side} reports {state.name}, fault bits 0x{bits:x}"
        for side, rim, off in (("L", t.rim_torque_l_nm, cfg.rim_offset_l_nm),
                               ("R", t.rim_torque_r_nm, cfg.rim_offset_r_nm)):
            if not abs(rim - off) <= cfg.rider_torque_nm:
                return (RefusalCode.RIDER_TORQUE,
                        f"rim {side} torque {rim - off:+.2f} N·m beyond ±{cfg.rider_torque_nm:g} N·m: "
                        "the rider took hold")
        rate = t.pitch_rate_rad_s - cfg.pitch_gyro_bias_rad_s
        if not abs(rate) <= cfg.max_pitch_rate_rad_s:
            return (RefusalCode.PITCH, f"pitch rate {rate:+.3f} rad/s beyond "
                    f"±{cfg.max_pitch_rate_rad_s:g} rad/s: the casters are lifting")
        if est is not None:
            if self._pitch0 is None:
                self._pitch0 = est.pitch_rad
            dp = est.pitch_rad - self._pitch0
            if not abs(dp) <= cfg.max_pitch_change_rad:
                return (RefusalCode.PITCH, f"frame pitch changed {deg(dp)} (limit "
                        f"{deg(cfg.max_pitch_change_rad)}): the casters are lifting")
        return None

    def _bounds(self, speed: float, yaw_rate: float, travel: float, heading: float
                ) -> tuple[RefusalCode, str] | None:
        cfg = self.config
        if not abs(speed) <= cfg.max_speed_m_s:
            return RefusalCode.OVERSPEED, f"speed {speed:+.2f} m/s beyond ±{cfg.max_speed_m_s:g} m/s"
        if not abs(yaw_rate) <= cfg.max_yaw_rate_rad_s:
            return (RefusalCode.OVERSPEED,
                    f"yaw rate {yaw_rate:+.2f} rad/s beyond ±{cfg.max_yaw_rate_rad_s:g} rad/s")
        if not abs(travel) <= cfg.max_travel_m:
            return RefusalCode.TRAVEL, f"travel {travel:+.2f} m beyond ±{cfg.max_travel_m:g} m"
        if not abs(heading) <= cfg.max_heading_rad:
            return RefusalCode.TRAVEL, f"heading {deg(heading)} beyond ±{deg(cfg.max_heading_rad)}"
        return None

    # -- kinematics from the encoders -----------------------------------------------------
    def _speeds(self) -> tuple[float, float, float, float]:
        """(speed m/s, yaw rate rad/s, their rates of change) from the counts.

        Speeds are count differences over speed_window_s (lag: half of it); the rates of
        change are differences of two such speeds, for the relay's prediction only.
        """
        h = self._history
        n = self._speed_n
        if len(h) < n + 1:
            return 0.0, 0.0, 0.0, 0.0
        w = n * self.config.dt
        v1, y1 = self._rates(h[-1 - n], h[-1], w)
        if len(h) < 2 * n + 1:
            return v1, y1, 0.0, 0.0
        v0, y0 = self._rates(h[0], h[n], w)
        return v1, y1, (v1 - v0) / w, (y1 - y0) / w

    def _rates(self, a: tuple[int, int], b: tuple[int, int], span_s: float) -> tuple[float, float]:
        ch = self.config.chair
        k = ch.wheel_radius_m * self._rad_per_count / span_s
        dl, dr = b[0] - a[0], b[1] - a[1]
        return 0.5 * k * (dl + dr), k * (dr - dl) / ch.track_m

    def _travel(self, n_l: int, n_r: int) -> tuple[float, float]:
        """(path travel m, heading rad) since the session started."""
        ch = self.config.chair
        l0, r0 = self._start  # type: ignore[misc]
        k = ch.wheel_radius_m * self._rad_per_count
        return 0.5 * k * ((n_l - l0) + (n_r - r0)), k * ((n_r - r0) - (n_l - l0)) / ch.track_m

    def _hold_still(self, n_l: int, n_r: int) -> bool:
        """Count still periods (both counts unchanged); True once still_s is reached."""
        if self._still_ref is None or abs(n_l - self._still_ref[0]) > 1 \
                or abs(n_r - self._still_ref[1]) > 1:
            self._still_ref = (n_l, n_r)
            self._still_ticks = 0
            return False
        self._still_ticks += 1
        return self._still_ticks >= self._still_n

    def _moved_since_start(self, n_l: int, n_r: int) -> bool:
        l0, r0 = self._start  # type: ignore[misc]
        return abs(n_l - l0) > 1 or abs(n_r - r0) > 1

    # -- excitation -------------------------------------------------------------------------
    def _begin_axis(self, axis: str, travel: float, heading: float) -> None:
        """Start an axis's relay, its travel counted from where the chair is now."""
        cfg = self.config
        self._axis, self._phase = axis, axis
        torque = cfg.torque_nm if axis == "forward" else cfg.yaw_torque_nm
        # lead: the speed estimate's lag (half its window) and half the command's swing
        lead = 0.5 * cfg.speed_window_s + torque / (2.0 * cfg.torque_rate_nm_s)
        if axis == "forward":
            self._relay = _Relay(torque, cfg.speed_low_m_s, cfg.speed_high_m_s, cfg.travel_m, lead)
            self._origin = travel
        else:
            self._relay = _Relay(torque, cfg.yaw_rate_low_rad_s, cfg.yaw_rate_high_rad_s,
                                 cfg.heading_span_rad, lead)
            self._origin = heading
        self._record = _Record()
        self._still_ref, self._still_ticks = None, 0

    def _excite(self, speed: float, yaw_rate: float, accel: float, yaw_accel: float,
                travel: float, heading: float) -> float:
        relay = self._relay
        assert relay is not None
        if self._axis == "forward":
            return relay.command(speed, accel, travel - self._origin)
        return relay.command(yaw_rate, yaw_accel, heading - self._origin)

    def _limit(self, want_l: float, want_r: float) -> tuple[float, float]:
        c_l, c_r = self._cmd
        r = self._rate
        c_l += max(-r, min(r, want_l - c_l))
        c_r += max(-r, min(r, want_r - c_r))
        self._cmd = (c_l, c_r)
        return c_l, c_r

    def _end_axis(self) -> None:
        self._records[self._axis] = self._record  # type: ignore[index]
        self._record = _Record()
        self._axis, self._relay, self._phase = None, None, "rest"
        self._still_ref, self._still_ticks = None, 0

    # -- analysis: one axis per tick, then the proposal ------------------------------------
    def _analyse(self, tick: int) -> tuple[float, float, IdentificationStatus]:
        pending = [a for a in self._records if a not in self._fits]
        if pending:
            axis = pending[0]
            fitted = self._fit(axis, tick)
            if isinstance(fitted, Refusal):
                return self._stop(fitted.code, fitted.message, tick, SessionState.REFUSED)
            self._fits[axis] = fitted
            return self._emit(0.0, 0.0)
        return self._conclude(tick)

    def _fit(self, axis: str, tick: int) -> AxisEstimate | Refusal:
        cfg = self.config
        n_l, n_r, tq_l, tq_r, speed = self._records[axis].arrays()
        if axis == "forward":
            angle, torque, low = 0.5 * (n_l + n_r) * self._rad_per_count, tq_l + tq_r, cfg.speed_low_m_s
        else:
            angle, torque, low = (n_r - n_l) * self._rad_per_count, tq_r - tq_l, cfg.yaw_rate_low_rad_s
        try:
            fit = fit_axis(angle, torque, speed, cfg.dt, min_speed=0.5 * low,
                           bandwidth_rad_s=cfg.bandwidth_rad_s, load_coupling=axis == "forward")
        except FitError as exc:
            return Refusal(RefusalCode.POOR_FIT, f"{axis}: {exc}", tick)
        if not (fit.J > 0.0 and fit.J_std <= cfg.max_relative_std_J * fit.J):
            return Refusal(RefusalCode.POOR_FIT,
                           f"{axis}: J = {fit.J:.4g} ± {fit.J_std:.2g} kg·m² is not determined "
                           f"to {cfg.max_relative_std_J:.3g} of itself", tick)
        if not fit.B >= 0.0:
            return Refusal(RefusalCode.POOR_FIT,
                           f"{axis}: B = {fit.B:.4g} ± {fit.B_std:.2g} N·m·s/rad is negative: the "
                           "viscous loss is not resolved against the rolling resistance", tick)
        z = 1.96
        return AxisEstimate(axis, fit, (fit.J - z * fit.J_std, fit.J + z * fit.J_std),
                            (fit.B - z * fit.B_std, fit.B + z * fit.B_std))

    def _conclude(self, tick: int) -> tuple[float, float, IdentificationStatus]:
        fwd, yaw = self._fits.get("forward"), self._fits.get("yaw")
        proposal = None
        if fwd is not None:
            try:
                proposal = propose(fwd.fit, yaw.fit if yaw else None, self.config.proposal)
            except ParameterError as exc:
                return self._stop(RefusalCode.POOR_FIT, str(exc), tick, SessionState.REFUSED)
        result = IdentificationResult(fwd, yaw, proposal, PITCH_NOT_IDENTIFIED)
        if proposal is not None and not proposal.stable:
            refusal = Refusal(RefusalCode.UNSTABLE,
                              f"the proposal J_n = {proposal.J_n:.4g}, B_n = {proposal.B_n:.4g} "
                              "is not robustly stable over the confidence box", tick)
            self._status = SessionStatus(SessionState.REFUSED, "analysis", str(refusal),
                                                1.0, result=result, refusal=refusal)
        else:
            self._status = SessionStatus(
                SessionState.DONE, "done", "identification done: confirm to apply the proposal",
                1.0, result=result)
        return 0.0, 0.0, self._status

    # -- status -----------------------------------------------------------------------------
    def _progress(self) -> float:
        done = len(self.config.axes) - len(self._axes) - (1 if self._axis else 0)
        return min(0.99, done / (len(self.config.axes) + 1))

    def _emit(self, tq_l: float, tq_r: float) -> tuple[float, float, IdentificationStatus]:
        self._status = SessionStatus(SessionState.RUNNING, self._phase, _PROMPT,
                                            self._progress())
        return tq_l, tq_r, self._status

    def _stop(self, code: RefusalCode, message: str, tick: int,
              state: SessionState = SessionState.ABORTED) -> tuple[float, float, IdentificationStatus]:
        """Terminal: torque zero on this very tick and from now on."""
        self._cmd = (0.0, 0.0)
        self._status = refused(state, self._phase, self._progress(), code, message, tick)
        return 0.0, 0.0, self._status
