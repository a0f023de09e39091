"""The interlocks: one row per cause, each with its detection, action and clear condition.

Like PX4's failsafe framework (``FailsafeBase::checkFailsafe`` with ``ActionOptions``), each
row only *detects*; the framework in :mod:`hfmcd.safety.monitor` applies the onset delay,
the clear hold, the latch and the ranking. A row's ``detect(ev, cfg, strict)`` returns
``None`` when its condition is clear, otherwise one line naming the interlock and the value
that tripped it. ``strict`` selects the clear side of the hysteresis: it is True while the
row is active (so it stays active until the value is well clear) and when the row could not
trip in the present state (so activation waits for the value to be well clear).

Rows are listed in the order used to break ties between equally severe actions: root
causes (bus-off, a motor's own fault) before their consequences (stale samples).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

from hfmcd.safety.codes import REJECTED_CODES, STALE_CODES, Action, FaultCode
from hfmcd.safety.config import KMH, SafetyConfig
from hfmcd.safety.inputs import SafetyInputs
from hfmcd.types import AssistMode, BusState, MotorState, NodeId


class Evidence(NamedTuple):
    """What a row's detector sees: the inputs plus what the framework derived from them."""

    x: SafetyInputs
    reject_level: tuple[float, ...]   # rejection bucket per node [frames]
    motor_grace: bool                 # just after a reset: motor latches not yet cleared


Detect = Callable[[Evidence, SafetyConfig, bool], "str | None"]
Scale = Callable[[Evidence, SafetyConfig], float]
Group = Callable[[Evidence, SafetyConfig], bool]


@dataclass(frozen=True, slots=True)
class Interlock:
    """One row of the interlock table.

    ``action`` is what the row asks for; ``sensorless_action`` overrides it when the rider
    selected the SENSORLESS assist, which does not use the rim sensors. FAULT and ESTOP
    always latch; ``latch`` makes a SAFE_STOP end in FAULT; DERATE and WARN never latch.
    ``always`` rows may trip in any state; other rows only while armed (ACTIVE, DEGRADED,
    SAFE_STOP) — except DERATE/WARN rows, which trip anywhere and are shown for information.
    ``motor_clearable`` rows are what CLEAR_FAULT addresses: they do not block a reset.
    ``gate_only`` rows never trip: they only hold STANDBY (start-up conditions).
    ``onset`` names the SafetyConfig field (seconds) the condition must hold before the row
    trips; None means the first period. ``scale`` gives the assist-scale cap of a DERATE.
    ``name``, ``detection`` and ``clear`` are the docs table's text (str.format templates
    over :func:`template_values`). ``group`` is a cheap check shared by several rows that,
    when True, proves each of them clear on the strict side — and so on both, since the
    strict side is the harder one to be clear on — so the framework may skip their
    detectors (a speed-up only: it must never be True where a detector would trip).
    ``immediate`` makes a SAFE_STOP skip its ramp while the row is active: the assist
    scale is 0 and the motors damp from the period it trips, for causes that make the
    controllers' output itself untrustworthy (the ramp would carry it out for
    ``safe_stop_ramp_s``).
    ``motor_path`` marks a failure of the motor path itself (a node reporting a fault):
    only then are the motors DISABLED; every other stop ends with them DAMPING, their own
    speed loop, which holds the chair on a slope (docs/safety.md, "Reactions").
    """

    code: FaultCode
    name: str
    detect: Detect
    action: Action
    detection: str
    clear: str
    sensorless_action: Action | None = None
    latch: bool = False
    always: bool = False
    motor_clearable: bool = False
    gate_only: bool = False
    onset: str | None = None
    scale: Scale | None = None
    group: Group | None = None
    immediate: bool = False
    motor_path: bool = False

    def action_for(self, mode: AssistMode) -> Action:
        """The action this row asks for under the rider's assist mode."""
        if mode == AssistMode.SENSORLESS and self.sensorless_action is not None:
            return self.sensorless_action
        return self.action


def latches(row: Interlock, action: Action) -> bool:
    """FAULT and ESTOP always latch; SAFE_STOP latches where the row says so."""
    return action >= Action.FAULT or (action == Action.SAFE_STOP and row.latch)


def _clamp01(v: float) -> float:
    return 0.0 if v < 0.0 else 1.0 if v > 1.0 else v


MOTORS = (NodeId.MOTOR_L, NodeId.MOTOR_R)
RIMS = (NodeId.RIM_L, NodeId.RIM_R)


# --- per node and per motor ----------------------------------------------------------------
# These checks take one more argument, the node (NodeId) or motor index (0 left, 1 right);
# ``bind`` fixes it, giving the row's detector (or scale).

def bind(check: Callable[[Evidence, SafetyConfig, bool, Any], str | None], last: Any) -> Detect:
    """The detector ``check`` with its last argument fixed (cheaper than functools.partial)."""

    def bound(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
        return check(ev, cfg, strict, last)

    return bound


def detect_stale(ev: Evidence, cfg: SafetyConfig, strict: bool, node: int) -> str | None:
    """No valid sample from ``node`` for ``stale_periods`` periods (a rejected one counts)."""
    n = ev.x.ticks_since_valid[node]
    if n < cfg.stale_periods:
        return None
    return f"{NodeId(node).name} stale: no valid sample for {n} periods (limit {cfg.stale_periods})"


def detect_rejected(ev: Evidence, cfg: SafetyConfig, strict: bool, node: int) -> str | None:
    """Rejection bucket of ``node`` at its limit (strict: not yet drained to zero)."""
    level = ev.reject_level[node]
    held = level > 0.0 if strict else level >= cfg.rejected_limit_frames
    if not held:
        return None
    return (f"{NodeId(node).name} rejected frames: bucket {level:.2f} frames (limit "
            f"{cfg.rejected_limit_frames:g}, leak {cfg.rejected_leak_frames_s:g}/s), "
            f"{ev.x.rejected[node]} this period")


def detect_motor_lost(ev: Evidence, cfg: SafetyConfig, strict: bool, node: int) -> str | None:
    """Motor status silent for ``motor_lost_s``: the node, not just one frame, is gone."""
    n = ev.x.ticks_since_valid[node]
    if n < cfg.stale_periods:   # fast path: SafetyConfig keeps motor_lost beyond stale
        return None
    limit = cfg.ticks(cfg.motor_lost_s)
    if n < limit:
        return None
    return f"{NodeId(node).name} lost: no valid status for {n} periods (limit {limit}, {cfg.motor_lost_s:g} s)"


def detect_health_lost(ev: Evidence, cfg: SafetyConfig, strict: bool, m: int) -> str | None:
    """No fresh health frame from motor ``m``: its faults and temperature are unknown."""
    if ev.x.motor_health_valid[m]:
        return None
    return f"{MOTORS[m].name} health lost: no fresh health frame (faults and temperature unknown)"


def detect_motor_fault(ev: Evidence, cfg: SafetyConfig, strict: bool, m: int) -> str | None:
    """Motor ``m`` reports FAULT or any fault bit (ignored in the grace after a reset)."""
    x = ev.x
    if ev.motor_grace or not x.motor_health_valid[m]:
        return None
    bits, state = x.motor_fault_bits[m], x.motor_state[m]
    if bits == 0 and state != MotorState.FAULT:
        return None
    return f"{MOTORS[m].name} reports a fault: state {MotorState(state).name}, fault bits 0x{bits:04X}"


def detect_motor_timeout(ev: Evidence, cfg: SafetyConfig, strict: bool, m: int) -> str | None:
    """Motor ``m`` reports TIMEOUT_LATCHED: its command watchdog expired."""
    x = ev.x
    if ev.motor_grace or not x.motor_health_valid[m] or x.motor_state[m] != MotorState.TIMEOUT_LATCHED:
        return None
    return f"{MOTORS[m].name} reports TIMEOUT_LATCHED: its command watchdog expired"


def detect_temp_high(ev: Evidence, cfg: SafetyConfig, strict: bool, m: int) -> str | None:
    x = ev.x
    t = x.motor_temp_c[m]
    limit = cfg.temp_high_c - cfg.temp_hysteresis_c if strict else cfg.temp_high_c
    if not x.motor_health_valid[m] or t <= limit:
        return None
    return (f"{MOTORS[m].name} temperature {t:.1f} °C above {limit:g} °C: derating to zero at "
            f"{cfg.temp_critical_c:g} °C")


def temp_high_scale(ev: Evidence, cfg: SafetyConfig, m: int) -> float:
    """Linear derate: 1 at temp_high_c, 0 at temp_critical_c."""
    return _clamp01((cfg.temp_critical_c - ev.x.motor_temp_c[m]) / (cfg.temp_critical_c - cfg.temp_high_c))


def detect_temp_critical(ev: Evidence, cfg: SafetyConfig, strict: bool, m: int) -> str | None:
    x = ev.x
    t = x.motor_temp_c[m]
    limit = cfg.temp_critical_c - cfg.temp_hysteresis_c if strict else cfg.temp_critical_c
    if not x.motor_health_valid[m] or t < limit:
        return None
    return f"{MOTORS[m].name} temperature {t:.1f} °C at or above critical {limit:g} °C"


# --- supply voltage (ISO 7176-14 8.4: a depleting battery derates, then stops) -------------

def _voltage_trusted(x: SafetyInputs) -> bool:
    return x.motor_health_valid[0] or x.motor_health_valid[1]


def detect_voltage_low(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    v = ev.x.supply_voltage_v
    limit = cfg.voltage_low_v + cfg.voltage_hysteresis_v if strict else cfg.voltage_low_v
    if not _voltage_trusted(ev.x) or v >= limit:
        return None
    return f"supply {v:.2f} V below {limit:g} V: derating to zero at {cfg.voltage_critical_v:g} V"


def voltage_low_scale(ev: Evidence, cfg: SafetyConfig) -> float:
    """Linear derate: 1 at voltage_low_v, 0 at voltage_critical_v."""
    return _clamp01((ev.x.supply_voltage_v - cfg.voltage_critical_v) / (cfg.voltage_low_v - cfg.voltage_critical_v))


def detect_voltage_critical(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    v = ev.x.supply_voltage_v
    limit = cfg.voltage_critical_v + cfg.voltage_hysteresis_v if strict else cfg.voltage_critical_v
    if not _voltage_trusted(ev.x) or v >= limit:
        return None
    return f"supply {v:.2f} V below critical {limit:g} V"


# --- bus and loop ---------------------------------------------------------------------------

def detect_bus_passive(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    if ev.x.bus_state != BusState.ERROR_PASSIVE:
        return None
    return "CAN bus error-passive: frames may be delayed or lost"


def detect_bus_off(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    if ev.x.bus_state != BusState.BUS_OFF:
        return None
    return "CAN bus off: no frame can be sent or received"


def detect_overruns(ev: Evidence, cfg: SafetyConfig, strict: bool, limit_field: str) -> str | None:
    """``consecutive_overruns`` at or above the config field ``limit_field``."""
    n, limit = ev.x.consecutive_overruns, getattr(cfg, limit_field)
    if n < limit:
        return None
    return f"loop overruns: {n} consecutive periods late (limit {limit})"


# --- motion -----------------------------------------------------------------------------------

def detect_overspeed(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    v = ev.x.speed_m_s
    limit = cfg.overspeed_m_s - cfg.overspeed_hysteresis_m_s if strict else cfg.overspeed_m_s
    if abs(v) <= limit:
        return None
    return f"overspeed: {v:.2f} m/s ({v / KMH:.1f} km/h) beyond {limit:.3f} m/s: assist withheld"


def detect_downhill(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    """Moving down the slope (speed and slope of opposite sign) faster than the bound."""
    x = ev.x
    v, slope = x.speed_m_s, x.slope_rad
    limit = cfg.downhill_speed_m_s - cfg.overspeed_hysteresis_m_s if strict else cfg.downhill_speed_m_s
    if abs(slope) < cfg.downhill_slope_rad or v * slope >= 0.0 or abs(v) <= limit:
        return None
    return f"downhill overspeed: {v:.2f} m/s on a {slope:+.3f} rad slope beyond {limit:.3f} m/s"


def detect_tip_over(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    """Tip-over zone C of fig. 4.8, relative to the balance point φ0 of (4.5).

    A chair heading for its balance point: predicted pitch φ̂ + φ̇·T_look at or past
    ``tip_pitch_rad`` (φ0 + ``tip_margin_rad``) while pitching up at ``tip_min_rate_rad_s``
    or faster — so a fast tip-back trips before the chair gets there; or the pitch itself
    ``tip_static_rad`` past it (a slow fall the protective counter-torque of
    :mod:`hfmcd.control.tipover` could not stop); or a nose-up rate of
    ``tip_pitch_rate_rad_s``. A rider balancing a wheelie at φ0 (φ̇ ≈ 0) is not in the
    zone: the assist is withheld and the counter-torque lowers the casters instead.
    Clear side: pitch limits lowered by the hysteresis, rate limits halved.
    """
    x = ev.x
    phi, rate = x.pitch_rad, x.pitch_rate_rad_s
    predicted = phi + max(rate, 0.0) * cfg.tip_lookahead_s
    h = cfg.tip_hysteresis_rad if strict else 0.0
    k = 0.5 if strict else 1.0
    p_lim = cfg.tip_pitch_rad - h
    static = cfg.tip_pitch_rad + cfg.tip_static_rad - h
    r_lim = k * cfg.tip_pitch_rate_rad_s
    heading = predicted >= p_lim and rate >= k * cfg.tip_min_rate_rad_s
    if not heading and phi < static and rate < r_lim:
        return None
    return (f"tip-over zone: pitch {phi:.3f} rad, rate {rate:.2f} rad/s, predicted {predicted:.3f} rad "
            f"(balance point + margin {p_lim:.3f} rad when pitching up, {static:.3f} rad, {r_lim:g} rad/s)")


def detect_rim_disagree(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    """Each rim torque against its independent witness (:mod:`hfmcd.estimation.rim_witness`).

    The witness is the wheel's reaction-torque observer (figs. 5.6/5.7) with the slope's
    gravity added back as in (5.16)–(5.17) and the chair's estimated mass: what the rider's
    torque on that wheel must be. Its per-wheel disagreement accumulates, faster the larger
    it is, and the row trips when the accumulated excess reaches the budget (witness
    ``level`` 1): a gross lie within a few periods, a slight one after a second. Only
    while both rims deliver fresh samples (a stale rim is its own interlock). Clear side:
    half the budget.
    """
    x = ev.x
    w = x.rim_witness
    if w is None:
        return None
    if x.ticks_since_valid[NodeId.RIM_L] >= cfg.stale_periods or x.ticks_since_valid[NodeId.RIM_R] >= cfg.stale_periods:
        return None
    if w.level < (0.5 if strict else 1.0):
        return None
    left = abs(w.error_l_nm) - w.tol_l_nm >= abs(w.error_r_nm) - w.tol_r_nm
    node, tau, exp, e, tol = ((NodeId.RIM_L, x.rim_torque_l_nm, w.expected_l_nm, w.error_l_nm, w.tol_l_nm) if left
                              else (NodeId.RIM_R, x.rim_torque_r_nm, w.expected_r_nm, w.error_r_nm, w.tol_r_nm))
    return (f"rim torque {tau:.1f} N·m on {node.name} disagrees with its witness's {exp:.1f} N·m by "
            f"{e:+.1f} N·m (tolerance {tol:.1f} N·m; mass estimate {w.mass_offset_kg:+.0f} kg from nominal)")


def detect_rim_not_neutral(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    """A rim torque at switch-on (ISO 7176-14 8.3, control signal at switch on): a rider
    pushing, or a sensor offset or stuck, that the feedforward assist would amplify at once."""
    x = ev.x
    for node, torque in ((NodeId.RIM_L, x.rim_torque_l_nm), (NodeId.RIM_R, x.rim_torque_r_nm)):
        if abs(torque) > cfg.rim_neutral_nm and x.ticks_since_valid[node] < cfg.stale_periods:
            return f"{node.name} torque {torque:.1f} N·m not neutral (limit {cfg.rim_neutral_nm:g} N·m)"
    return None


def rim_loss_scale(ev: Evidence, cfg: SafetyConfig) -> float:
    return cfg.rim_loss_scale


def bus_passive_scale(ev: Evidence, cfg: SafetyConfig) -> float:
    return cfg.bus_passive_scale


def zero_scale(ev: Evidence, cfg: SafetyConfig) -> float:
    return 0.0


# --- plausibility and operator -------------------------------------------------------------

_FLOAT_FIELDS = ("speed_m_s", "pitch_rad", "pitch_rate_rad_s", "slope_rad", "rider_torque_est_nm",
                 "rim_torque_l_nm", "rim_torque_r_nm", "supply_voltage_v")


def detect_input_invalid(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    """A non-finite estimate or measurement: every comparison with NaN is False, so no
    other interlock could see it."""
    x = ev.x
    # Fast path: a sum is finite only if every term is (huge finite values that overflow
    # the sum are not plausible inputs either, and are then named below or reported here).
    total = (x.speed_m_s + x.pitch_rad + x.pitch_rate_rad_s + x.slope_rad + x.rider_torque_est_nm
             + x.rim_torque_l_nm + x.rim_torque_r_nm + x.supply_voltage_v + x.motor_temp_c[0] + x.motor_temp_c[1])
    for est in (x.rider_torque_est_l_nm, x.rider_torque_est_r_nm):
        if est is not None:
            total += est
    if math.isfinite(total):
        return None
    for name in _FLOAT_FIELDS:
        value = getattr(x, name)
        if not math.isfinite(value):
            return f"input invalid: {name} = {value!r} is not finite"
    for name in ("rider_torque_est_l_nm", "rider_torque_est_r_nm"):
        value = getattr(x, name)
        if value is not None and not math.isfinite(value):
            return f"input invalid: {name} = {value!r} is not finite"
    for m in range(2):
        if not math.isfinite(x.motor_temp_c[m]):
            return f"input invalid: motor_temp_c[{m}] = {x.motor_temp_c[m]!r} is not finite"
    return f"input invalid: inputs sum to {total!r} (a value is implausibly large)"


def detect_estimate_implausible(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    """An estimate no chair can have: the estimator (or what fed it) has failed.

    Each wheel's rider-torque estimate r̂_w (see :func:`detect_rim_disagree`) holds every
    torque on that wheel but the motor's: the rider's, at most the rim sensor's full scale
    of 100 N·m, and the ground's, at most μ·N·r = 1 × 1.2 kN × 0.3 m ≈ 350 N·m with the
    whole chair and rider (120 kg) on that one wheel; the 30 N·m motor limit bounds what
    model error of the motor's torque leaks in to a few N·m. ``implausible_torque_nm``
    (500 N·m) lies above their sum, and the sum of both wheels is held to twice it (the
    check that still runs when the caller has no per-wheel estimate). The speed v̂ is held
    to ``implausible_speed_m_s`` (the encoder's own step bound, 40 rad/s, at r = 0.30 m),
    the pitch φ̂ to ``implausible_pitch_rad`` (the chair on its back) and the pitch rate
    φ̇ to ``implausible_pitch_rate_rad_s`` (a chair falling from balance onto its back
    reaches about 4 rad/s, and the gyro's range is 2 rad/s).

    One bound on both sides: nothing legitimate comes near it, so there is no band to
    chatter in, and the framework's clear hold keeps the row until the estimates stayed
    plausible for ``clear_hold_s``. NaN fails every ``<=`` and is named here too, though
    INPUT_INVALID outranks it.
    """
    x = ev.x
    t = cfg.implausible_torque_nm
    est_l, est_r = x.rider_torque_est_l_nm, x.rider_torque_est_r_nm
    if (-2.0 * t <= x.rider_torque_est_nm <= 2.0 * t
            and (est_l is None or -t <= est_l <= t) and (est_r is None or -t <= est_r <= t)
            and -cfg.implausible_speed_m_s <= x.speed_m_s <= cfg.implausible_speed_m_s
            and -cfg.implausible_pitch_rad <= x.pitch_rad <= cfg.implausible_pitch_rad
            and -cfg.implausible_pitch_rate_rad_s <= x.pitch_rate_rad_s <= cfg.implausible_pitch_rate_rad_s):
        return None
    for name, value, limit, unit in (
            ("rider_torque_est_nm", x.rider_torque_est_nm, 2.0 * t, "N·m"),
            ("rider_torque_est_l_nm", est_l, t, "N·m"),
            ("rider_torque_est_r_nm", est_r, t, "N·m"),
            ("speed_m_s", x.speed_m_s, cfg.implausible_speed_m_s, "m/s"),
            ("pitch_rad", x.pitch_rad, cfg.implausible_pitch_rad, "rad"),
            ("pitch_rate_rad_s", x.pitch_rate_rad_s, cfg.implausible_pitch_rate_rad_s, "rad/s")):
        if value is not None and not -limit <= value <= limit:
            return f"estimate implausible: {name} = {value:.4g} {unit} beyond ±{limit:.4g} {unit}: assist cut"
    raise AssertionError("unreachable: a bound failed above")  # pragma: no cover


def detect_torque_limited(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    return "torque limiter clipped the command" if ev.x.torque_limited else None


def detect_operator_stop(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    return "operator stop request: controlled stop" if ev.x.request.stop else None


def detect_assist_off(ev: Evidence, cfg: SafetyConfig, strict: bool) -> str | None:
    return "assist switched OFF: controlled stop" if ev.x.request.assist_mode == AssistMode.OFF else None


# --- group checks: several rows proved clear at once (Interlock.group) ----------------------
# Each returns True only where every row of its group returns None with strict=True; the
# rows' own detectors stay the definition (tests/unit/test_safety_groups.py checks both).

_NODE_BAD_STATES = (MotorState.FAULT, MotorState.TIMEOUT_LATCHED)


def nodes_clear(ev: Evidence, cfg: SafetyConfig) -> bool:
    """Stale, rejected, lost, health lost, motor fault and timeout, temperature rows."""
    x = ev.x
    sp = cfg.stale_periods
    t = x.ticks_since_valid
    if not (t[0] < sp and t[1] < sp and t[2] < sp and t[3] < sp and t[4] < sp):
        return False
    if any(ev.reject_level):
        return False
    hv = x.motor_health_valid
    if not (hv[0] and hv[1]):
        return False
    if not ev.motor_grace:
        bits, st = x.motor_fault_bits, x.motor_state
        if bits[0] or bits[1] or st[0] in _NODE_BAD_STATES or st[1] in _NODE_BAD_STATES:
            return False
    cool = cfg.temp_high_c - cfg.temp_hysteresis_c
    temp = x.motor_temp_c
    return temp[0] <= cool and temp[1] <= cool


def supply_bus_clear(ev: Evidence, cfg: SafetyConfig) -> bool:
    """Bus-off, error-passive, supply low and critical rows."""
    x = ev.x
    bs = x.bus_state
    if bs == BusState.ERROR_PASSIVE or bs == BusState.BUS_OFF:
        return False
    return not _voltage_trusted(x) or x.supply_voltage_v >= cfg.voltage_low_v + cfg.voltage_hysteresis_v


def overruns_clear(ev: Evidence, cfg: SafetyConfig) -> bool:
    """Both overrun rows (SafetyConfig keeps the stop count below the fault count)."""
    return ev.x.consecutive_overruns < cfg.overrun_stop_count


def operator_clear(ev: Evidence, cfg: SafetyConfig) -> bool:
    """Operator stop and assist-off rows."""
    req = ev.x.request
    return not req.stop and req.assist_mode != AssistMode.OFF


def speed_clear(ev: Evidence, cfg: SafetyConfig) -> bool:
    """Overspeed and downhill rows: slower than the downhill clear speed, which lies below
    the overspeed clear speed (SafetyConfig: downhill_speed_m_s < overspeed_m_s)."""
    return abs(ev.x.speed_m_s) <= cfg.downhill_speed_m_s - cfg.overspeed_hysteresis_m_s


# --- the table -----------------------------------------------------------------------------

def _motor_rows() -> list[Interlock]:
    rows: list[Interlock] = []
    for m, node in enumerate(MOTORS):
        side = node.name[-1]
        rows.append(Interlock(
            FaultCode[f"MOTOR_{side}_FAULT"], f"{node.name} node fault", bind(detect_motor_fault, m), Action.FAULT,
            detection="health frame reports state FAULT or fault bits != 0",
            clear="node reports healthy after CLEAR_FAULT", always=True, motor_clearable=True,
            motor_path=True))
        rows.append(Interlock(
            FaultCode[f"MOTOR_{side}_TIMEOUT"], f"{node.name} watchdog timeout", bind(detect_motor_timeout, m),
            Action.FAULT, detection="health frame reports TIMEOUT_LATCHED (its 100 ms command watchdog expired)",
            clear="node reports healthy after CLEAR_FAULT", always=True, motor_clearable=True))
    for m, node in enumerate(MOTORS):
        rows.append(Interlock(
            FaultCode[f"{node.name}_LOST"], f"{node.name} node lost", bind(detect_motor_lost, int(node)), Action.FAULT,
            detection="no valid status for {motor_lost_s:g} s",
            clear="valid status again"))
    return rows


def _node_rows() -> list[Interlock]:
    rows: list[Interlock] = []
    for node in NodeId:
        rim = node in RIMS
        rows.append(Interlock(
            REJECTED_CODES[node], f"{node.name} frames rejected", bind(detect_rejected, int(node)), Action.SAFE_STOP,
            detection=("rejection bucket (+1 a rejected frame, leaking {rejected_leak_frames_s:g} frames/s) "
                       "reaches {rejected_limit_frames:g} frames"),
            clear="bucket drained to 0",
            sensorless_action=Action.DERATE if rim else None, scale=rim_loss_scale if rim else None))
    for node in NodeId:
        rim = node in RIMS
        rows.append(Interlock(
            STALE_CODES[node], f"{node.name} stale", bind(detect_stale, int(node)), Action.SAFE_STOP,
            detection="no valid sample for {stale_periods} periods ({stale_ms:g} ms)",
            clear="valid samples again",
            sensorless_action=Action.DERATE if rim else None, scale=rim_loss_scale if rim else None))
    for m, node in enumerate(MOTORS):
        rows.append(Interlock(
            FaultCode[f"{node.name}_HEALTH_LOST"], f"{node.name} health lost", bind(detect_health_lost, m),
            Action.SAFE_STOP, detection="no fresh health frame (the runtime's health timeout)",
            clear="fresh health frames again"))
    return rows


def _temp_high_scale_of(motor: int) -> Callable[[Evidence, SafetyConfig], float]:
    def scale(ev: Evidence, cfg: SafetyConfig) -> float:
        return temp_high_scale(ev, cfg, motor)

    return scale


def _temperature_rows(critical: bool) -> list[Interlock]:
    rows: list[Interlock] = []
    for m, node in enumerate(MOTORS):
        if critical:
            rows.append(Interlock(
                FaultCode[f"{node.name}_TEMP_CRITICAL"], f"{node.name} over-temperature", bind(detect_temp_critical, m),
                Action.SAFE_STOP, detection="temperature >= {temp_critical_c:g} °C",
                clear="temperature < {temp_critical_clear_c:g} °C"))
        else:
            rows.append(Interlock(
                FaultCode[f"{node.name}_TEMP_HIGH"], f"{node.name} temperature high", bind(detect_temp_high, m),
                Action.DERATE, detection="temperature > {temp_high_c:g} °C; scale 1 → 0 linearly up to "
                                         "{temp_critical_c:g} °C",
                clear="temperature <= {temp_high_clear_c:g} °C", scale=_temp_high_scale_of(m)))
    return rows


def build_interlocks() -> tuple[Interlock, ...]:
    """The interlock table, in tie-break order."""
    rows: list[Interlock] = [
        Interlock(FaultCode.INPUT_INVALID, "input not finite", detect_input_invalid, Action.FAULT,
                  detection="an estimate or measurement is NaN or infinite",
                  clear="all inputs finite", always=True),
        Interlock(FaultCode.BUS_OFF, "CAN bus-off", detect_bus_off, Action.FAULT,
                  detection="controller reports BUS_OFF", clear="bus not BUS_OFF", always=True),
        *_motor_rows(),
        Interlock(FaultCode.LOOP_OVERRUN_FAULT, "loop starved", bind(detect_overruns, "overrun_fault_count"), Action.FAULT,
                  detection="{overrun_fault_count} consecutive overruns", clear="no overrun"),
        Interlock(FaultCode.TIP_OVER, "tip-over zone", detect_tip_over, Action.ESTOP,
                  detection=("φ̂ + max(φ̇, 0)·{tip_lookahead_s:g} s >= φ0 + {tip_margin_rad:g} rad = {tip_pitch_rad:g} rad "
                             "with φ̇ >= {tip_min_rate_rad_s:g} rad/s, or φ̂ >= φ0 + {tip_static_rad:g} rad, or φ̇ >= "
                             "{tip_pitch_rate_rad_s:g} rad/s, for {tip_onset_s:g} s"),
                  clear="predicted pitch < {tip_clear_rad:g} rad and φ̇ < {tip_rate_clear_rad_s:g} rad/s",
                  onset="tip_onset_s"),
        *_node_rows(),
        # after the node rows: a stale or rejected input is the root cause it may follow from
        Interlock(FaultCode.ESTIMATE_IMPLAUSIBLE, "estimate implausible", detect_estimate_implausible,
                  Action.SAFE_STOP,
                  detection=("abs(r̂_w) > {implausible_torque_nm:g} N·m on a wheel or abs(d̂_rider) > "
                             "{implausible_torque_sum_nm:g} N·m, abs(v̂) > {implausible_speed_m_s:g} m/s, "
                             "abs(φ̂) > {implausible_pitch_rad:.4f} rad or abs(φ̇) > "
                             "{implausible_pitch_rate_rad_s:g} rad/s, in one period"),
                  clear="every estimate within its bound", immediate=True),
        Interlock(FaultCode.RIM_DISAGREE, "rim sensor implausible", detect_rim_disagree, Action.SAFE_STOP,
                  detection=("per wheel, ∫ (abs(e_w) − tol_w)·max(1, abs(e_w)/tol_w) dt >= "
                             "{rim_disagree_budget_nm_s:g} N·m·s, e_w = τ_rim,w − its witness, tol_w = "
                             "{rim_disagree_nm:g} N·m + {rim_disagree_rel:g} × abs(witness) (both rims fresh)"),
                  clear="accumulated excess below half the budget",
                  sensorless_action=Action.DERATE, latch=True, scale=rim_loss_scale, immediate=True),
        Interlock(FaultCode.LOOP_OVERRUN, "loop overruns", bind(detect_overruns, "overrun_stop_count"), Action.SAFE_STOP,
                  detection="{overrun_stop_count} consecutive overruns", clear="fewer consecutive overruns"),
        Interlock(FaultCode.VOLTAGE_CRITICAL, "supply critically low", detect_voltage_critical, Action.SAFE_STOP,
                  detection="supply < {voltage_critical_v:g} V for {voltage_onset_s:g} s",
                  clear="supply >= {voltage_critical_clear_v:g} V", latch=True, onset="voltage_onset_s"),
        *_temperature_rows(critical=True),
        Interlock(FaultCode.OVERSPEED_DOWNHILL, "downhill overspeed", detect_downhill, Action.SAFE_STOP,
                  detection=("moving down a slope of >= {downhill_slope_rad:g} rad faster than "
                             "{downhill_speed_m_s:g} m/s for {speed_onset_s:g} s"),
                  clear="speed <= {downhill_clear_m_s:.3f} m/s or off the slope", onset="speed_onset_s"),
        Interlock(FaultCode.OPERATOR_STOP, "operator stop", detect_operator_stop, Action.SAFE_STOP,
                  detection="request.stop", clear="request.stop released"),
        Interlock(FaultCode.ASSIST_OFF, "assist switched off", detect_assist_off, Action.SAFE_STOP,
                  detection="request.assist_mode is OFF", clear="an assist mode selected"),
        Interlock(FaultCode.BUS_ERROR_PASSIVE, "CAN error-passive", detect_bus_passive, Action.DERATE,
                  detection="controller reports ERROR_PASSIVE; scale {bus_passive_scale:g}",
                  clear="bus ERROR_ACTIVE", scale=bus_passive_scale),
        Interlock(FaultCode.VOLTAGE_LOW, "supply low", detect_voltage_low, Action.DERATE,
                  detection=("supply < {voltage_low_v:g} V for {voltage_onset_s:g} s; scale 1 → 0 linearly down "
                             "to {voltage_critical_v:g} V"),
                  clear="supply >= {voltage_low_clear_v:g} V", onset="voltage_onset_s", scale=voltage_low_scale),
        *_temperature_rows(critical=False),
        Interlock(FaultCode.OVERSPEED, "overspeed", detect_overspeed, Action.DERATE,
                  detection="abs(v̂) > {overspeed_m_s:.3f} m/s ({overspeed_kmh:g} km/h) for {speed_onset_s:g} s; "
                            "scale 0",
                  clear="abs(v̂) <= {overspeed_clear_m_s:.3f} m/s", onset="speed_onset_s", scale=zero_scale),
        Interlock(FaultCode.RIM_NOT_NEUTRAL, "rim torque at switch-on", detect_rim_not_neutral, Action.SAFE_STOP,
                  detection="abs(rim torque) > {rim_neutral_nm:g} N·m on a fresh rim, in STANDBY",
                  clear="both rims within {rim_neutral_nm:g} N·m",
                  sensorless_action=Action.NONE, gate_only=True),
        Interlock(FaultCode.TORQUE_LIMITED, "torque limited", detect_torque_limited, Action.WARN,
                  detection="the torque / torque-rate limiter clipped last period's command",
                  clear="not clipped"),
    ]
    codes = [r.code for r in rows]
    assert len(set(codes)) == len(codes), "duplicate FaultCode in the interlock table"
    return tuple(replace(r, group=_group_of(r.code)) for r in rows)


def _group_of(code: FaultCode) -> Group | None:
    """The group check of each row (Interlock.group); None: the row is checked alone."""
    if code in _NODE_CODES:
        return nodes_clear
    return _GROUPS.get(code)


_NODE_CODES = frozenset({
    *STALE_CODES, *REJECTED_CODES,
    *(FaultCode[f"{n.name}_{what}"] for n in MOTORS
      for what in ("FAULT", "TIMEOUT", "LOST", "HEALTH_LOST", "TEMP_HIGH", "TEMP_CRITICAL")),
})
_GROUPS: dict[FaultCode, Group] = {
    FaultCode.BUS_OFF: supply_bus_clear, FaultCode.BUS_ERROR_PASSIVE: supply_bus_clear,
    FaultCode.VOLTAGE_LOW: supply_bus_clear, FaultCode.VOLTAGE_CRITICAL: supply_bus_clear,
    FaultCode.LOOP_OVERRUN: overruns_clear, FaultCode.LOOP_OVERRUN_FAULT: overruns_clear,
    FaultCode.OPERATOR_STOP: operator_clear, FaultCode.ASSIST_OFF: operator_clear,
    FaultCode.OVERSPEED: speed_clear, FaultCode.OVERSPEED_DOWNHILL: speed_clear,
}


INTERLOCKS: tuple[Interlock, ...] = build_interlocks()


def template_values(cfg: SafetyConfig) -> dict[str, float]:
    """Config fields plus the derived values the docs templates name."""
    values: dict[str, float] = {name: getattr(cfg, name) for name in cfg.__dataclass_fields__}
    values.update(
        stale_ms=round(cfg.stale_periods * cfg.dt_s * 1000.0, 6),
        overspeed_kmh=round(cfg.overspeed_m_s / KMH, 3),
        overspeed_clear_m_s=cfg.overspeed_m_s - cfg.overspeed_hysteresis_m_s,
        downhill_clear_m_s=cfg.downhill_speed_m_s - cfg.overspeed_hysteresis_m_s,
        tip_pitch_rad=cfg.tip_pitch_rad,
        tip_clear_rad=round(cfg.tip_pitch_rad - cfg.tip_hysteresis_rad, 6),
        tip_rate_clear_rad_s=0.5 * cfg.tip_pitch_rate_rad_s,
        implausible_torque_sum_nm=2.0 * cfg.implausible_torque_nm,
        voltage_low_clear_v=cfg.voltage_low_v + cfg.voltage_hysteresis_v,
        voltage_critical_clear_v=cfg.voltage_critical_v + cfg.voltage_hysteresis_v,
        temp_high_clear_c=cfg.temp_high_c - cfg.temp_hysteresis_c,
        temp_critical_clear_c=cfg.temp_critical_c - cfg.temp_hysteresis_c,
    )
    return values
