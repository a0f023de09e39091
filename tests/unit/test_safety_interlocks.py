"""Each interlock's detector alone: trip side, clear side (strict), gating and reason text."""

from __future__ import annotations

import math

import pytest

from test_safety_support import CFG, HEALTHY, healthy, rejected, stale
from hfmcd.safety import INTERLOCKS, Action, FaultCode
from hfmcd.safety.codes import FAULT_CODE_BITS
from hfmcd.safety.interlocks import (
    Evidence,
    detect_downhill,
    detect_overspeed,
    detect_rim_disagree,
    detect_tip_over,
    detect_voltage_critical,
    detect_voltage_low,
    voltage_low_scale,
)
from hfmcd.types import AssistMode, MotorState, NodeId

ROW = {r.code: r for r in INTERLOCKS}


def ev(x=HEALTHY, levels=(0.0,) * 5, grace=False) -> Evidence:
    return Evidence(x, levels, grace)


def trips(code: FaultCode, x=HEALTHY, strict=False, **kw) -> str | None:
    return ROW[code].detect(ev(x, **kw), CFG, strict)


def test_the_table_covers_every_code_once() -> None:
    assert sorted(r.code for r in INTERLOCKS) == sorted(c for c in FaultCode if c != FaultCode.NONE)
    assert all(0 < c < 2 ** FAULT_CODE_BITS for c in FaultCode if c != FaultCode.NONE)


def test_healthy_inputs_trip_nothing_on_either_side() -> None:
    x = healthy(torque_limited=False)
    for r in INTERLOCKS:
        if r.code == FaultCode.ASSIST_OFF:
            continue
        assert r.detect(ev(x), CFG, False) is None, r.code
        assert r.detect(ev(x), CFG, True) is None, r.code


def test_every_derate_has_a_scale_and_every_latch_is_a_stop() -> None:
    for r in INTERLOCKS:
        if Action.DERATE in (r.action, r.sensorless_action):
            assert r.scale is not None, r.code
        if r.latch:
            assert r.action == Action.SAFE_STOP, r.code


@pytest.mark.parametrize("node", list(NodeId))
def test_stale_counts_periods(node: NodeId) -> None:
    code = FaultCode(0x10 + node)
    assert trips(code, stale(node, CFG.stale_periods - 1)) is None
    assert trips(code, stale(node, CFG.stale_periods)) == (
        f"{node.name} stale: no valid sample for {CFG.stale_periods} periods (limit {CFG.stale_periods})")


def test_rejected_bucket_hysteresis() -> None:
    levels = [0.0] * 5
    levels[NodeId.RIM_L] = CFG.rejected_limit_frames - 0.01
    assert trips(FaultCode.REJECTED_RIM_L, levels=tuple(levels)) is None
    assert trips(FaultCode.REJECTED_RIM_L, levels=tuple(levels), strict=True) is not None   # not drained
    levels[NodeId.RIM_L] = CFG.rejected_limit_frames
    assert trips(FaultCode.REJECTED_RIM_L, rejected(NodeId.RIM_L, 1), levels=tuple(levels)) == (
        "RIM_L rejected frames: bucket 4.00 frames (limit 4, leak 10/s), 1 this period")


def test_motor_lost_after_motor_lost_s() -> None:
    n = CFG.ticks(CFG.motor_lost_s)
    assert trips(FaultCode.MOTOR_R_LOST, stale(NodeId.MOTOR_R, n - 1)) is None
    assert trips(FaultCode.MOTOR_R_LOST, stale(NodeId.MOTOR_R, n)) is not None


@pytest.mark.parametrize("code, x", [
    (FaultCode.MOTOR_L_FAULT, healthy(motor_fault_bits=(0x8000, 0))),
    (FaultCode.MOTOR_R_FAULT, healthy(motor_state=(MotorState.RUNNING, MotorState.FAULT))),
    (FaultCode.MOTOR_L_TIMEOUT, healthy(motor_state=(MotorState.TIMEOUT_LATCHED, MotorState.RUNNING))),
])
def test_motor_latches_need_fresh_health_and_no_grace(code: FaultCode, x) -> None:
    assert trips(code, x) is not None
    assert trips(code, x, grace=True) is None
    m = 0 if "_L_" in code.name else 1
    health = [True, True]
    health[m] = False
    from dataclasses import replace
    assert trips(code, replace(x, motor_health_valid=tuple(health))) is None


def test_voltage_thresholds_and_scale() -> None:
    assert detect_voltage_low(ev(healthy(supply_voltage_v=CFG.voltage_low_v)), CFG, False) is None
    assert detect_voltage_low(ev(healthy(supply_voltage_v=CFG.voltage_low_v)), CFG, True) is not None
    assert detect_voltage_critical(ev(healthy(supply_voltage_v=CFG.voltage_critical_v - 0.01)), CFG, False)
    assert detect_voltage_critical(ev(healthy(supply_voltage_v=CFG.voltage_critical_v + 0.4)), CFG, True)
    # Untrusted without any fresh health frame (the voltage comes from the motor nodes).
    assert detect_voltage_critical(ev(healthy(supply_voltage_v=5.0, motor_health_valid=(False, False))),
                                   CFG, False) is None
    # Scale: 1 at the low threshold, 0 at the critical one, linear between (exact at the ends).
    at = lambda v: voltage_low_scale(ev(healthy(supply_voltage_v=v)), CFG)  # noqa: E731
    assert at(CFG.voltage_low_v) == 1.0 and at(CFG.voltage_critical_v) == 0.0
    assert at(CFG.voltage_critical_v - 1.0) == 0.0 and at(CFG.voltage_low_v + 1.0) == 1.0
    assert at(0.75 * CFG.voltage_low_v + 0.25 * CFG.voltage_critical_v) == pytest.approx(0.75, abs=1e-12)


def test_overspeed_sides() -> None:
    at = lambda v, strict: detect_overspeed(ev(healthy(speed_m_s=v)), CFG, strict)  # noqa: E731
    assert at(CFG.overspeed_m_s, False) is None and at(CFG.overspeed_m_s + 1e-6, False) is not None
    between = CFG.overspeed_m_s - 0.5 * CFG.overspeed_hysteresis_m_s
    assert at(between, False) is None and at(between, True) is not None
    assert at(-(CFG.overspeed_m_s + 0.1), False) is not None


def test_downhill_needs_a_slope_and_motion_down_it() -> None:
    at = lambda v, slope: detect_downhill(ev(healthy(speed_m_s=v, slope_rad=slope)), CFG, False)  # noqa: E731
    fast = CFG.downhill_speed_m_s + 0.1
    assert at(fast, -CFG.downhill_slope_rad) is not None
    assert at(-fast, CFG.downhill_slope_rad) is not None
    assert at(fast, CFG.downhill_slope_rad) is None           # uphill
    assert at(fast, -0.5 * CFG.downhill_slope_rad) is None    # level enough
    assert at(CFG.downhill_speed_m_s, -0.2) is None           # not faster than the bound


def test_tip_over_zone_lines() -> None:
    at = lambda phi, rate, strict=False: detect_tip_over(  # noqa: E731
        ev(healthy(pitch_rad=phi, pitch_rate_rad_s=rate)), CFG, strict)
    # Heading for the balance point: on the line φ̂ + φ̇·T = φ0 + margin while pitching up
    # at least tip_min_rate_rad_s: trips; just inside it, or too slow: not.
    rate = 1.0
    phi = CFG.tip_pitch_rad - rate * CFG.tip_lookahead_s
    assert at(phi, rate) is not None and at(phi - 0.01, rate) is None
    slow = 0.9 * CFG.tip_min_rate_rad_s
    assert at(CFG.tip_pitch_rad + 0.01, slow) is None        # a rider balancing at φ0
    # The pitch itself past the balance point by tip_static_rad: trips, pitching down too.
    static = CFG.tip_pitch_rad + CFG.tip_static_rad
    assert at(static + 0.01, -2.0) is not None and at(static - 0.01, -2.0) is None
    assert at(0.0, CFG.tip_pitch_rate_rad_s) is not None
    # Clear side: limits lowered by the hysteresis, rates halved.
    assert at(static - 0.5 * CFG.tip_hysteresis_rad, 0.0, True) is not None
    assert at(0.0, 0.6 * CFG.tip_pitch_rate_rad_s, True) is not None
    assert at(static - CFG.tip_hysteresis_rad - 0.01, 0.0, True) is None


def test_rim_disagreement_ignores_stale_rims() -> None:
    from hfmcd.types import RimWitnessOutput
    lying = healthy(rim_witness=RimWitnessOutput(0.0, 0.0, 40.0, 40.0, 6.0, 6.0, 3.0, 0.0, 0.0, 0.0, False))
    assert detect_rim_disagree(ev(lying), CFG, False) is not None
    assert detect_rim_disagree(ev(stale(NodeId.RIM_L, CFG.stale_periods, lying)), CFG, False) is None
    assert detect_rim_disagree(ev(healthy(rider_torque_est_nm=40.0)), CFG, False) is None   # no witness


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_input_invalid_names_the_field(value: float) -> None:
    assert trips(FaultCode.INPUT_INVALID, healthy(pitch_rate_rad_s=value)) == (
        f"input invalid: pitch_rate_rad_s = {value!r} is not finite")
    assert trips(FaultCode.INPUT_INVALID, healthy(motor_temp_c=(20.0, value))) == (
        f"input invalid: motor_temp_c[1] = {value!r} is not finite")
    # Values each finite whose sum overflows are reported too, not silently passed.
    assert trips(FaultCode.INPUT_INVALID, healthy(speed_m_s=1e308, pitch_rad=1e308)) is not None


def test_rim_rows_depend_on_the_assist_mode() -> None:
    for code in (FaultCode.STALE_RIM_L, FaultCode.REJECTED_RIM_R, FaultCode.RIM_DISAGREE):
        assert ROW[code].action_for(AssistMode.CONVENTIONAL) == Action.SAFE_STOP
        assert ROW[code].action_for(AssistMode.ONE_HAND) == Action.SAFE_STOP
        assert ROW[code].action_for(AssistMode.SENSORLESS) == Action.DERATE
    assert ROW[FaultCode.STALE_IMU].action_for(AssistMode.SENSORLESS) == Action.SAFE_STOP
