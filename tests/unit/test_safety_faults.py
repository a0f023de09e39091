"""Each interlock end to end through the monitor: detection time, action, state, reason,
assist scale, motor mode, clear condition and hysteresis. Time steps one period at a time
(500 Hz defaults); expected period counts come from the config, not from the code under test.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from test_safety_support import CFG, HEALTHY, Rig, T, active_rig, codes, healthy, rejected, request, stale
from hfmcd.types import RimWitnessOutput
from hfmcd.safety import FaultCode
from hfmcd.types import AssistMode, BusState, MotorMode, MotorState, NodeId, SafetyState

RAMP = T(CFG.safe_stop_ramp_s)      # 250 periods from full assist to zero
HOLD = T(CFG.clear_hold_s)          # 500
STARTUP = T(CFG.startup_s)          # 500
SENSORLESS = request(AssistMode.SENSORLESS)


def silent(rig: Rig, node: NodeId, periods: int, base=HEALTHY, **changes) -> list:
    """``node`` sends nothing for ``periods`` periods (ticks_since_valid 1, 2, ...)."""
    x = healthy(**changes) if changes else base
    return [rig.step(stale(node, k, x)) for k in range(1, periods + 1)]


def assert_ramp_to_zero(ds, start: float = 1.0, cfg=CFG) -> None:
    """SAFE_STOP: the scale falls by dt/ramp a period, linearly, and is 0 after exactly the
    ramp time (on that period the stop may already end, when the chair stands still); the
    motors stay in TORQUE while the scale is above 0 (DAMPING would drop the torque at once:
    the motor node ignores the torque field in DAMPING), then DAMPING."""
    step = cfg.dt_s / cfg.safe_stop_ramp_s
    n = math.ceil(start / step - 1e-9)
    assert all(d.state == SafetyState.SAFE_STOP and d.motor_mode == MotorMode.TORQUE for d in ds[:n - 1])
    # k + 1 float subtractions of the step: 1e-12 covers their rounding
    assert all(d.assist_scale == pytest.approx(start - (k + 1) * step, abs=1e-12) for k, d in enumerate(ds[:n - 1]))
    assert ds[n - 2].assist_scale > 0.0 and ds[n - 1].assist_scale == 0.0
    assert ds[n - 1].motor_mode in (MotorMode.DAMPING, MotorMode.DISABLED)   # DISABLED: the stop ended


# --- stale nodes ---------------------------------------------------------------------------

def test_imu_silent_stops_after_stale_periods() -> None:
    rig = active_rig()
    ds = silent(rig, NodeId.IMU, CFG.stale_periods - 1)
    assert all(d.state == SafetyState.ACTIVE for d in ds)
    d = rig.step(stale(NodeId.IMU, CFG.stale_periods))
    assert d.state == SafetyState.SAFE_STOP and d.transition
    assert d.reason == "IMU stale: no valid sample for 3 periods (limit 3)"
    assert d.fault_code == FaultCode.STALE_IMU and codes(d) == ["STALE_IMU"]
    ds = [d] + [rig.step(stale(NodeId.IMU, k)) for k in range(4, 4 + RAMP)]
    assert_ramp_to_zero(ds)


def test_safe_stop_ramp_time_is_configurable_and_damps_after_it() -> None:
    cfg = dataclasses.replace(CFG, safe_stop_ramp_s=0.2)
    rig = Rig(cfg)
    rig.activate()
    moving = healthy(speed_m_s=0.5)          # rolling: the stop cannot end with the ramp
    ds = [rig.step(stale(NodeId.IMU, k, moving)) for k in range(1, 1 + cfg.stale_periods + 200)]
    ds = ds[cfg.stale_periods - 1:]
    assert ds[0].transition and ds[0].state == SafetyState.SAFE_STOP
    assert_ramp_to_zero(ds, cfg=cfg)
    n = cfg.ticks(cfg.safe_stop_ramp_s)      # 100 periods
    assert {(d.state, d.motor_mode, d.assist_scale) for d in ds[n - 1:]} == {
        (SafetyState.SAFE_STOP, MotorMode.DAMPING, 0.0)}


def test_safe_stop_from_a_derate_ramps_from_the_derated_scale() -> None:
    rig = active_rig()
    d = rig.run(healthy(bus_state=BusState.ERROR_PASSIVE), 1)[-1]
    assert (d.state, d.assist_scale) == (SafetyState.DEGRADED, CFG.bus_passive_scale)
    ds = [rig.step(stale(NodeId.IMU, k, healthy(bus_state=BusState.ERROR_PASSIVE, speed_m_s=0.5)))
          for k in range(1, 1 + CFG.stale_periods + RAMP)][CFG.stale_periods - 1:]
    assert_ramp_to_zero(ds, start=CFG.bus_passive_scale)


def test_safe_stop_ends_in_standby_at_standstill_then_restarts() -> None:
    rig = active_rig()
    ds = silent(rig, NodeId.IMU, CFG.stale_periods + RAMP - 1)
    # Standing still all along: STANDBY on the period the ramp reaches zero.
    assert ds[-2].state == SafetyState.SAFE_STOP and ds[-1].state == SafetyState.STANDBY
    # waiting to re-arm, the motors hold the chair (a slope would otherwise free-wheel it)
    assert ds[-1].assist_scale == 0.0 and ds[-1].motor_mode == MotorMode.DAMPING
    # Still silent: waits, and says why.
    d = rig.step(stale(NodeId.IMU, 999))
    assert d.state == SafetyState.STANDBY and d.reason.startswith("waiting: IMU stale")
    assert d.active_faults == ()   # the stop is over; staleness now only blocks the start
    # Back: the full startup time again.
    assert rig.run_until(HEALTHY, SafetyState.ACTIVE, STARTUP) == STARTUP


def test_safe_stop_waits_for_standstill() -> None:
    rig = active_rig()
    moving = healthy(speed_m_s=0.8)
    rig.run(moving, 10)
    ds = silent(rig, NodeId.IMU, 3 * RAMP, speed_m_s=0.8)
    assert {d.state for d in ds[CFG.stale_periods - 1:]} == {SafetyState.SAFE_STOP}
    assert ds[-1].assist_scale == 0.0 and ds[-1].motor_mode == MotorMode.DAMPING
    # The rider (and the damping) bring it to rest: STANDBY after standstill_s.
    n = rig.run_until(stale(NodeId.IMU, 999), SafetyState.STANDBY, 2 * T(CFG.standstill_s))
    assert n == T(CFG.standstill_s)


def test_safe_stop_does_not_resume_when_the_cause_clears() -> None:
    rig = active_rig()
    silent(rig, NodeId.IMU, CFG.stale_periods)
    ds = rig.run(HEALTHY, RAMP - 2)   # IMU back at once
    assert {d.state for d in ds} == {SafetyState.SAFE_STOP}
    assert ds[-1].active_faults[0].reason.endswith("[clearing]")


def test_motor_silent_stops_then_faults_when_lost() -> None:
    rig = active_rig(healthy(speed_m_s=0.5))
    lost = T(CFG.motor_lost_s)   # 50
    ds = silent(rig, NodeId.MOTOR_L, lost, speed_m_s=0.5)
    assert ds[CFG.stale_periods - 2].state == SafetyState.ACTIVE
    assert ds[CFG.stale_periods - 1].state == SafetyState.SAFE_STOP
    assert all(d.state == SafetyState.SAFE_STOP for d in ds[CFG.stale_periods - 1:lost - 1])
    d = ds[lost - 1]
    # a silent motor node is not a failed motor path: DAMPING (its watchdog damps as well)
    assert d.state == SafetyState.FAULT and d.assist_scale == 0.0 and d.motor_mode == MotorMode.DAMPING
    assert d.reason == f"MOTOR_L lost: no valid status for {lost} periods (limit {lost}, 0.1 s)"
    assert codes(d)[:1] == ["MOTOR_L_LOST"] and "STALE_MOTOR_L" in codes(d)


def test_rim_silent_stops_in_conventional_mode() -> None:
    rig = active_rig()
    d = silent(rig, NodeId.RIM_R, CFG.stale_periods)[-1]
    assert d.state == SafetyState.SAFE_STOP and d.fault_code == FaultCode.STALE_RIM_R


def test_rim_silent_derates_in_sensorless_mode_and_clears_after_hold() -> None:
    x = healthy(request=SENSORLESS)
    rig = active_rig(x)
    ds = silent(rig, NodeId.RIM_L, CFG.stale_periods, base=x)
    d = ds[-1]
    assert (d.state, d.assist_scale, d.motor_mode) == (SafetyState.DEGRADED, CFG.rim_loss_scale, MotorMode.TORQUE)
    # Back: DEGRADED for the hold time, then ACTIVE with the scale rising, not jumping.
    ds = rig.run(x, HOLD)
    assert all(d.state == SafetyState.DEGRADED for d in ds[:-1]) and ds[-1].state == SafetyState.ACTIVE
    assert ds[-1].assist_scale == pytest.approx(CFG.rim_loss_scale + CFG.dt_s / CFG.scale_rise_s, abs=1e-12)


# --- rejected frames -----------------------------------------------------------------------

def test_bad_crc_on_every_frame_is_stale_then_rejected() -> None:
    # A node whose CRC goes bad: every frame rejected, so no valid sample either.
    rig = active_rig()
    ds = [rig.step(rejected(NodeId.IMU, 1, stale(NodeId.IMU, k))) for k in range(1, 8)]
    assert ds[CFG.stale_periods - 1].state == SafetyState.SAFE_STOP
    assert ds[CFG.stale_periods - 1].reason.startswith("IMU stale")
    # Bucket: +1 a period, -0.02 leak: 4 frames reached on the 5th period; the more
    # specific cause then leads (same action, earlier in the table).
    assert "REJECTED_IMU" not in codes(ds[3]) and codes(ds[4]) == ["REJECTED_IMU", "STALE_IMU"]
    assert ds[4].reason == "IMU rejected frames: bucket 4.92 frames (limit 4, leak 10/s), 1 this period"


def test_babbling_node_trips_in_one_period() -> None:
    # Valid samples still arrive, but the node floods the bus with rejected frames.
    rig = active_rig()
    d = rig.step(rejected(NodeId.MOTOR_R, 20))
    assert d.state == SafetyState.SAFE_STOP and d.fault_code == FaultCode.REJECTED_MOTOR_R


def test_isolated_rejections_never_trip() -> None:
    rig = active_rig()
    every = T(0.1)   # one bad frame every 100 ms: the 10 frames/s leak drains it in between
    for _ in range(100):
        rig.step(rejected(NodeId.RIM_L, 1))
        rig.run(HEALTHY, every - 1)
    assert {d.state for d in rig.decisions[-100 * every:]} == {SafetyState.ACTIVE}


def test_rejection_clears_after_the_bucket_drains_and_the_hold() -> None:
    x = healthy(request=SENSORLESS)
    rig = active_rig(x)
    assert rig.step(rejected(NodeId.RIM_R, 8, x)).state == SafetyState.DEGRADED
    drain = T(8 / CFG.rejected_leak_frames_s)   # 8 frames at 10 frames/s: 0.8 s
    n = rig.run_until(x, SafetyState.ACTIVE, drain + HOLD + 5)
    # Drained on period `drain` (float leak, so give or take one period), then the hold.
    assert drain + HOLD - 2 <= n <= drain + HOLD + 1


# --- motor node faults ---------------------------------------------------------------------

def test_motor_fault_bits_fault_at_once() -> None:
    rig = active_rig(healthy(speed_m_s=0.4))
    d = rig.step(healthy(speed_m_s=0.4, motor_fault_bits=(0, 0x0010)))
    assert (d.state, d.assist_scale, d.motor_mode) == (SafetyState.FAULT, 0.0, MotorMode.DISABLED)
    assert d.reason == "MOTOR_R reports a fault: state RUNNING, fault bits 0x0010"
    assert d.active_faults[0].latched


def test_motor_fault_state_ignored_while_health_is_stale() -> None:
    # Health values of a stale health frame are not trusted; the health-lost row acts instead.
    rig = active_rig()
    d = rig.step(healthy(motor_health_valid=(False, True), motor_state=(MotorState.FAULT, MotorState.RUNNING)))
    assert d.state == SafetyState.SAFE_STOP and codes(d) == ["MOTOR_L_HEALTH_LOST"]


def test_motor_timeout_latched_at_switch_on_is_a_fault() -> None:
    # A daemon restart while driving leaves the motors TIMEOUT_LATCHED: FAULT even in STANDBY.
    rig = Rig()
    d = rig.step(healthy(motor_state=(MotorState.TIMEOUT_LATCHED, MotorState.RUNNING)))
    assert d.state == SafetyState.FAULT and d.transition
    assert d.reason == "MOTOR_L reports TIMEOUT_LATCHED: its command watchdog expired"


# --- temperature and supply ----------------------------------------------------------------

def test_motor_temperature_derates_linearly() -> None:
    rig = active_rig()
    mid = 0.5 * (CFG.temp_high_c + CFG.temp_critical_c)
    d = rig.step(healthy(motor_temp_c=(40.0, mid)))
    assert d.state == SafetyState.DEGRADED and d.assist_scale == pytest.approx(0.5, abs=1e-12)
    d = rig.step(healthy(motor_temp_c=(40.0, CFG.temp_high_c + 0.25 * (CFG.temp_critical_c - CFG.temp_high_c))))
    # Hotter-to-cooler raises the scale only at the rise rate.
    assert d.assist_scale == pytest.approx(0.5 + CFG.dt_s / CFG.scale_rise_s, abs=1e-12)


def test_motor_temperature_hysteresis() -> None:
    rig = active_rig()
    rig.step(healthy(motor_temp_c=(CFG.temp_high_c + 1.0, 40.0)))
    between = CFG.temp_high_c - 0.5 * CFG.temp_hysteresis_c
    ds = rig.run(healthy(motor_temp_c=(between, 40.0)), 3 * HOLD)
    assert {d.state for d in ds} == {SafetyState.DEGRADED}
    assert ds[-1].assist_scale == 1.0   # the derate itself is continuous: no torque step
    n = rig.run_until(healthy(motor_temp_c=(CFG.temp_high_c - CFG.temp_hysteresis_c, 40.0)),
                      SafetyState.ACTIVE, 2 * HOLD)
    assert n == HOLD


def test_motor_over_temperature_stops_and_blocks_restart_until_cool() -> None:
    rig = active_rig()
    hot = healthy(motor_temp_c=(CFG.temp_critical_c, 40.0))
    d = rig.step(hot)
    assert d.state == SafetyState.SAFE_STOP and d.fault_code == FaultCode.MOTOR_L_TEMP_CRITICAL
    rig.run(hot, RAMP)
    warm = healthy(motor_temp_c=(CFG.temp_critical_c - 0.5 * CFG.temp_hysteresis_c, 40.0))
    ds = rig.run(warm, 2 * STARTUP)
    assert ds[-1].state == SafetyState.STANDBY and "MOTOR_L temperature" in ds[-1].reason
    cool = healthy(motor_temp_c=(CFG.temp_critical_c - CFG.temp_hysteresis_c - 1.0, 40.0))
    assert rig.run_until(cool, SafetyState.DEGRADED, STARTUP) == STARTUP   # still above temp_high


def test_low_voltage_derates_after_onset() -> None:
    rig = active_rig()
    onset = T(CFG.voltage_onset_s)
    v = 0.5 * (CFG.voltage_low_v + CFG.voltage_critical_v)
    ds = rig.run(healthy(supply_voltage_v=v), onset)
    assert ds[-2].state == SafetyState.ACTIVE and ds[-1].state == SafetyState.DEGRADED
    assert ds[-1].assist_scale == pytest.approx(0.5, abs=1e-12)
    assert ds[-1].reason == "supply 21.00 V below 22 V: derating to zero at 20 V"


def test_voltage_sag_shorter_than_onset_is_ignored() -> None:
    rig = active_rig()
    rig.run(healthy(supply_voltage_v=CFG.voltage_critical_v - 1.0), T(CFG.voltage_onset_s) - 1)
    ds = rig.run(HEALTHY, 10)
    assert {d.state for d in rig.decisions[-T(CFG.voltage_onset_s) - 9:]} == {SafetyState.ACTIVE}
    assert ds[-1].active_faults == ()


def test_critical_voltage_stops_then_latches_fault() -> None:
    rig = active_rig()
    flat = healthy(supply_voltage_v=CFG.voltage_critical_v - 0.2)
    ds = rig.run(flat, T(CFG.voltage_onset_s))
    d = ds[-1]
    assert d.state == SafetyState.SAFE_STOP and d.fault_code == FaultCode.VOLTAGE_CRITICAL
    assert codes(d) == ["VOLTAGE_CRITICAL", "VOLTAGE_LOW"]   # both listed, the stop wins
    # Voltage recovers at rest; the ramp (begun on the detection period) ends: still latched.
    ds = rig.run(healthy(supply_voltage_v=23.0), RAMP - 1)
    assert ds[-2].state == SafetyState.SAFE_STOP and ds[-1].state == SafetyState.FAULT
    assert ds[-1].reason.endswith("[cause gone]")


# --- bus and loop --------------------------------------------------------------------------

def test_bus_error_passive_derates_and_clears_with_hysteresis() -> None:
    rig = active_rig()
    d = rig.step(healthy(bus_state=BusState.ERROR_PASSIVE))
    assert (d.state, d.assist_scale) == (SafetyState.DEGRADED, CFG.bus_passive_scale)
    # Flickering back and forth faster than the hold never returns to ACTIVE.
    for _ in range(5):
        rig.run(HEALTHY, HOLD - 1)
        rig.step(healthy(bus_state=BusState.ERROR_PASSIVE))
    assert {d.state for d in rig.decisions[-5 * HOLD:]} == {SafetyState.DEGRADED}
    assert rig.run_until(HEALTHY, SafetyState.ACTIVE, HOLD) == HOLD


def test_bus_off_faults_at_once() -> None:
    rig = active_rig()
    d = rig.step(healthy(bus_state=BusState.BUS_OFF))
    # the motors' own watchdogs damp; what is sent says DAMPING too (the motor path is sound)
    assert (d.state, d.assist_scale, d.motor_mode) == (SafetyState.FAULT, 0.0, MotorMode.DAMPING)
    assert d.reason == "CAN bus off: no frame can be sent or received"


def test_consecutive_overruns_stop_then_fault() -> None:
    rig = active_rig()
    ds = [rig.step(healthy(consecutive_overruns=n)) for n in range(1, CFG.overrun_fault_count + 1)]
    assert ds[CFG.overrun_stop_count - 2].state == SafetyState.ACTIVE
    assert ds[CFG.overrun_stop_count - 1].state == SafetyState.SAFE_STOP
    assert ds[CFG.overrun_stop_count - 1].reason == "loop overruns: 5 consecutive periods late (limit 5)"
    assert ds[-2].state == SafetyState.SAFE_STOP and ds[-1].state == SafetyState.FAULT
    assert ds[-1].fault_code == FaultCode.LOOP_OVERRUN_FAULT


def test_isolated_overruns_are_tolerated() -> None:
    rig = active_rig()
    for _ in range(50):
        for n in range(1, CFG.overrun_stop_count):
            rig.step(healthy(consecutive_overruns=n))
        rig.step(HEALTHY)
    assert {d.state for d in rig.decisions[-50 * CFG.overrun_stop_count:]} == {SafetyState.ACTIVE}


# --- motion --------------------------------------------------------------------------------

def test_overspeed_withholds_assist_after_onset() -> None:
    rig = active_rig()
    onset = T(CFG.speed_onset_s)
    fast = healthy(speed_m_s=CFG.overspeed_m_s + 0.05)
    ds = rig.run(fast, onset)
    assert ds[-2].state == SafetyState.ACTIVE
    d = ds[-1]
    assert (d.state, d.assist_scale, d.motor_mode) == (SafetyState.DEGRADED, 0.0, MotorMode.TORQUE)
    assert d.reason == "overspeed: 1.72 m/s (6.2 km/h) beyond 1.667 m/s: assist withheld"


def test_overspeed_backwards_counts_too() -> None:
    rig = active_rig()
    ds = rig.run(healthy(speed_m_s=-(CFG.overspeed_m_s + 0.05)), T(CFG.speed_onset_s))
    assert ds[-1].fault_code == FaultCode.OVERSPEED


def test_overspeed_hysteresis() -> None:
    rig = active_rig()
    rig.run(healthy(speed_m_s=CFG.overspeed_m_s + 0.05), T(CFG.speed_onset_s))
    between = CFG.overspeed_m_s - 0.5 * CFG.overspeed_hysteresis_m_s
    ds = rig.run(healthy(speed_m_s=between), 3 * HOLD)
    assert {d.state for d in ds} == {SafetyState.DEGRADED} and ds[-1].assist_scale == 0.0
    slower = healthy(speed_m_s=CFG.overspeed_m_s - CFG.overspeed_hysteresis_m_s - 0.01)
    assert rig.run_until(slower, SafetyState.ACTIVE, 2 * HOLD) == HOLD


@pytest.mark.parametrize("speed, slope", [(1.4, -0.1), (-1.4, 0.1)])
def test_downhill_overspeed_stops_with_damping(speed: float, slope: float) -> None:
    # Facing downhill and rolling forward, or facing uphill and rolling back: both downhill.
    rig = active_rig()
    ds = rig.run(healthy(speed_m_s=speed, slope_rad=slope), T(CFG.speed_onset_s))
    assert ds[-2].state == SafetyState.ACTIVE
    assert ds[-1].state == SafetyState.SAFE_STOP and ds[-1].fault_code == FaultCode.OVERSPEED_DOWNHILL
    # the assist ramps out (its gravity-attenuating feedback, fig. 4.10, brakes meanwhile), then
    # the motors damp
    assert_ramp_to_zero([ds[-1]] + rig.run(healthy(speed_m_s=speed, slope_rad=slope), RAMP))
    assert rig.decisions[-1].motor_mode == MotorMode.DAMPING


@pytest.mark.parametrize("speed, slope", [(1.1, 0.1), (1.1, 0.01), (0.9, -0.1)])
def test_no_downhill_stop_uphill_on_the_level_or_slow(speed: float, slope: float) -> None:
    rig = active_rig()
    ds = rig.run(healthy(speed_m_s=speed, slope_rad=slope), 3 * T(CFG.speed_onset_s))
    assert {d.state for d in ds} == {SafetyState.ACTIVE}


@pytest.mark.parametrize("pitch, rate", [(0.26, 0.0), (0.15, 0.8), (0.0, 3.0)])
def test_tip_over_zone_estops(pitch: float, rate: float) -> None:
    # φ0 = 0.2: past it by tip_static_rad; heading for it (0.15 + 0.8·0.2 = 0.31) while pitching
    # up; a violent rate.
    rig = active_rig(healthy(speed_m_s=0.5))
    onset = T(CFG.tip_onset_s)
    ds = rig.run(healthy(speed_m_s=0.5, pitch_rad=pitch, pitch_rate_rad_s=rate), onset)
    assert ds[-2].state == SafetyState.ACTIVE
    d = ds[-1]
    # DAMPING from the monitor; the core adds the tip-over counter-torque (hfmcd.control.tipover)
    assert (d.state, d.assist_scale, d.motor_mode) == (SafetyState.ESTOP, 0.0, MotorMode.DAMPING)
    assert d.reason.startswith("tip-over zone: ")


@pytest.mark.parametrize("pitch, rate", [(0.2, 0.1), (0.22, -0.2), (0.1, 0.4), (0.24, 0.0)])
def test_a_balanced_wheelie_or_a_slow_lift_is_left_to_the_controller(pitch: float, rate: float) -> None:
    # at the balance point, slowly (a rider balancing); approaching it too slowly to reach it
    # in the look-ahead (0.1 + 0.4·0.2 = 0.18)
    rig = active_rig()
    ds = rig.run(healthy(pitch_rad=pitch, pitch_rate_rad_s=rate), 50)
    assert {d.state for d in ds} == {SafetyState.ACTIVE}


def witness(level: float, error_l: float = 0.0, error_r: float = 0.0, tol: float = 6.0) -> RimWitnessOutput:
    """A rim witness output (hfmcd.estimation.rim_witness) whose disagreement sum is at ``level``."""
    return RimWitnessOutput(0.0, 0.0, error_l, error_r, tol, tol, level, 0.0, 0.0, 0.0, False)


def test_a_rim_the_witness_contradicts_stops_at_once_and_latches() -> None:
    rig = active_rig(healthy(speed_m_s=0.6))
    below = healthy(speed_m_s=0.6, rim_torque_l_nm=25.0, rim_witness=witness(0.99, error_l=25.0))
    assert {d.state for d in rig.run(below, 50)} == {SafetyState.ACTIVE}
    d = rig.step(healthy(speed_m_s=0.6, rim_torque_l_nm=25.0, rim_witness=witness(1.0, error_l=25.0)))
    assert d.state == SafetyState.SAFE_STOP and d.fault_code == FaultCode.RIM_DISAGREE
    # immediate: no ramp carries the lie's assist out
    assert d.assist_scale == 0.0 and d.motor_mode == MotorMode.DAMPING
    assert d.reason == ("rim torque 25.0 N·m on RIM_L disagrees with its witness's 0.0 N·m by +25.0 N·m "
                        "(tolerance 6.0 N·m; mass estimate +0 kg from nominal)")
    assert d.active_faults[0].latched
    # The rider stops: the stop ends in FAULT, not STANDBY, because a sensor lied.
    ds = rig.run(HEALTHY, RAMP)
    assert ds[-1].state == SafetyState.FAULT and ds[-1].fault_code == FaultCode.RIM_DISAGREE


def test_the_reason_names_the_wheel_furthest_beyond_its_tolerance() -> None:
    rig = active_rig(healthy(speed_m_s=0.6))
    d = rig.step(healthy(speed_m_s=0.6, rim_torque_r_nm=12.0, rim_witness=witness(1.2, error_l=-7.0, error_r=15.0)))
    assert d.reason.startswith("rim torque 12.0 N·m on RIM_R disagrees")


def test_without_a_witness_there_is_no_rim_check() -> None:
    rig = active_rig(healthy(speed_m_s=0.6))
    x = healthy(speed_m_s=0.6, rim_torque_l_nm=0.0, rim_torque_r_nm=40.0, rider_torque_est_nm=0.0)
    assert x.rim_witness is None
    assert {d.state for d in rig.run(x, 500)} == {SafetyState.ACTIVE}


def test_rim_disagreement_clears_below_half_the_budget() -> None:
    rig = active_rig(healthy(request=SENSORLESS))       # SENSORLESS: a derate, which clears
    assert rig.step(healthy(request=SENSORLESS, rim_witness=witness(1.0))).state == SafetyState.DEGRADED
    ds = rig.run(healthy(request=SENSORLESS, rim_witness=witness(0.6)), 2 * HOLD)    # above half
    assert {d.state for d in ds} == {SafetyState.DEGRADED}
    assert rig.run_until(healthy(request=SENSORLESS, rim_witness=witness(0.4)), SafetyState.ACTIVE,
                         2 * HOLD) == HOLD


def test_a_non_finite_per_wheel_estimate_faults() -> None:
    rig = active_rig()
    d = rig.step(healthy(rider_torque_est_l_nm=0.0, rider_torque_est_r_nm=math.inf))
    assert d.state == SafetyState.FAULT and d.reason == "input invalid: rider_torque_est_r_nm = inf is not finite"


def test_rim_disagreement_only_derates_in_sensorless_mode() -> None:
    rig = active_rig(healthy(request=SENSORLESS))
    ds = rig.run(healthy(request=SENSORLESS, rim_witness=witness(1.5, error_l=30.0)), 5)
    assert ds[-1].state == SafetyState.DEGRADED and ds[-1].assist_scale == CFG.rim_loss_scale
    assert not ds[-1].active_faults[0].latched


def test_a_rim_disagreement_of_a_stale_rim_is_left_to_the_stale_row() -> None:
    rig = active_rig(healthy(speed_m_s=0.6))
    d = rig.step(stale(NodeId.RIM_L, CFG.stale_periods, healthy(speed_m_s=0.6, rim_witness=witness(5.0))))
    assert d.fault_code == FaultCode.STALE_RIM_L


# --- plausibility, operator, limiter -------------------------------------------------------

@pytest.mark.parametrize("field", ["speed_m_s", "pitch_rad", "rider_torque_est_nm", "slope_rad"])
def test_non_finite_estimate_faults(field: str) -> None:
    rig = active_rig()
    d = rig.step(healthy(**{field: math.nan}))
    assert d.state == SafetyState.FAULT and d.reason == f"input invalid: {field} = nan is not finite"


def test_operator_stop_and_assist_off_stop_in_a_controlled_way() -> None:
    for x, code in ((healthy(request=request(stop=True)), FaultCode.OPERATOR_STOP),
                    (healthy(request=request(AssistMode.OFF)), FaultCode.ASSIST_OFF)):
        rig = active_rig()
        ds = rig.run(x, RAMP)
        assert ds[0].state == SafetyState.SAFE_STOP and ds[0].fault_code == code
        assert_ramp_to_zero(ds)
        assert ds[-1].state == SafetyState.STANDBY


def test_torque_limited_is_a_warning_only() -> None:
    rig = active_rig()
    d = rig.step(healthy(torque_limited=True))
    assert (d.state, d.assist_scale) == (SafetyState.ACTIVE, 1.0)
    assert codes(d) == ["TORQUE_LIMITED"] and d.reason == "torque limiter clipped the command"
