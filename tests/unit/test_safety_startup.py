"""Switch-on: STANDBY until every node is fresh, the chair stands still and a mode is selected."""

from __future__ import annotations

import dataclasses

import pytest

from test_safety_support import CFG, HEALTHY, Rig, T, codes, healthy, request, stale
from hfmcd.safety import NEVER_SEEN, SafetyInputs, advance_staleness
from hfmcd.types import AssistMode, MotorMode, NodeId, SafetyState

STARTUP = T(CFG.startup_s)  # 500 periods


def test_initial_state_is_standby_without_torque() -> None:
    rig = Rig()
    d = rig.step(SafetyInputs())  # nothing heard from any node yet
    assert (d.state, d.assist_scale, d.motor_mode) == (SafetyState.STANDBY, 0.0, MotorMode.DISABLED)
    assert not d.transition and d.active_faults == ()


def test_assist_off_stays_in_standby() -> None:
    rig = Rig()
    ds = rig.run(healthy(request=request(AssistMode.OFF)), 3 * STARTUP)
    assert {d.state for d in ds} == {SafetyState.STANDBY}
    assert ds[-1].reason == "waiting: assist mode OFF"


def test_activates_after_exactly_the_startup_time() -> None:
    rig = Rig()
    ds = rig.run(HEALTHY, STARTUP)
    assert all(d.state == SafetyState.STANDBY for d in ds[:-1])
    assert ds[-2].reason == f"waiting: all clear for {STARTUP - 1} of {STARTUP} periods"
    last = ds[-1]
    assert last.state == SafetyState.ACTIVE and last.transition and last.motor_mode == MotorMode.TORQUE


def test_soft_start_ramps_the_scale_up() -> None:
    rig = Rig()
    rig.run_until(HEALTHY, SafetyState.ACTIVE, STARTUP)
    rise = T(CFG.scale_rise_s)
    ds = [rig.decisions[-1], *rig.run(HEALTHY, rise)]
    scales = [d.assist_scale for d in ds]
    step = CFG.dt_s / CFG.scale_rise_s
    assert scales[0] == step  # 0 + step: exact
    assert all(b > a for a, b in zip(scales[:rise - 1], scales[1:rise]))
    assert scales[rise - 1] == 1.0 and scales[-1] == 1.0


def test_a_stale_node_restarts_the_startup_timer() -> None:
    rig = Rig()
    rig.run(HEALTHY, STARTUP - 10)
    d = rig.step(stale(NodeId.IMU, CFG.stale_periods))
    assert d.state == SafetyState.STANDBY
    assert d.reason == f"waiting: IMU stale: no valid sample for {CFG.stale_periods} periods (limit {CFG.stale_periods})"
    # The full startup time again, not the 10 periods that were missing.
    assert rig.run_until(HEALTHY, SafetyState.ACTIVE, STARTUP) == STARTUP


def test_nodes_never_heard_block_start_up() -> None:
    rig = Rig()
    ds = rig.run(healthy(ticks_since_valid=(NEVER_SEEN,) * 5), 2 * STARTUP)
    assert ds[-1].state == SafetyState.STANDBY
    assert ds[-1].reason.startswith("waiting: ")
    assert ds[-1].active_faults == ()  # waiting is not a fault: nothing is listed


def test_missing_motor_health_blocks_start_up() -> None:
    rig = Rig()
    ds = rig.run(healthy(motor_health_valid=(True, False)), 2 * STARTUP)
    assert ds[-1].state == SafetyState.STANDBY
    assert ds[-1].reason == "waiting: MOTOR_R health lost: no fresh health frame (faults and temperature unknown)"


def test_start_up_needs_standstill() -> None:
    rig = Rig()
    ds = rig.run(healthy(speed_m_s=0.3), 2 * STARTUP)
    assert ds[-1].state == SafetyState.STANDBY
    assert ds[-1].reason == "waiting: not at standstill (speed 0.300 m/s, limit 0.05 m/s)"
    # Once still, the whole startup time runs from there.
    assert rig.run_until(HEALTHY, SafetyState.ACTIVE, STARTUP) == STARTUP


def test_conventional_mode_needs_the_rim_sensors() -> None:
    rig = Rig()
    ds = rig.run(stale(NodeId.RIM_L, 100), 2 * STARTUP)
    assert ds[-1].state == SafetyState.STANDBY
    assert ds[-1].reason.startswith("waiting: RIM_L stale")


def test_sensorless_mode_starts_degraded_without_a_rim_sensor() -> None:
    # SENSORLESS does not use the rims: a lost rim derates, it does not forbid the assist.
    rig = Rig()
    x = stale(NodeId.RIM_R, 100, healthy(request=request(AssistMode.SENSORLESS)))
    n = rig.run_until(x, SafetyState.DEGRADED, STARTUP)
    assert n == STARTUP
    assert codes(rig.decisions[-1]) == ["STALE_RIM_R"]
    rig.run(x, T(CFG.scale_rise_s))
    assert rig.decisions[-1].assist_scale == CFG.rim_loss_scale


def test_stop_request_held_keeps_standby() -> None:
    rig = Rig()
    ds = rig.run(healthy(request=request(stop=True)), 2 * STARTUP)
    assert ds[-1].state == SafetyState.STANDBY and ds[-1].reason == "waiting: operator stop request held"


def test_wheelie_at_rest_does_not_latch_but_blocks_start_up() -> None:
    # The tip-over ESTOP is for an assist that is pushing; in STANDBY it only waits.
    rig = Rig()
    ds = rig.run(healthy(pitch_rad=0.4), 2 * STARTUP)
    assert {d.state for d in ds} == {SafetyState.STANDBY}
    assert ds[-1].reason.startswith("waiting: tip-over zone")


def test_advance_staleness_counts_and_resets() -> None:
    t = (NEVER_SEEN,) * 5
    t = advance_staleness(t, (True, False, True, False, True))
    assert t == (0, NEVER_SEEN, 0, NEVER_SEEN, 0)
    t = advance_staleness(t, (False, True, False, False, True))
    assert t == (1, 0, 1, NEVER_SEEN, 0)
    with pytest.raises(ValueError):
        advance_staleness(t, (True,) * 4)


def test_inputs_reject_wrong_shapes() -> None:
    with pytest.raises(ValueError, match="ticks_since_valid"):
        dataclasses.replace(HEALTHY, ticks_since_valid=(0, 0))
    with pytest.raises(ValueError, match="motor_temp_c"):
        dataclasses.replace(HEALTHY, motor_temp_c=(25.0,))


def test_rim_torque_at_switch_on_holds_standby() -> None:
    # ISO 7176-14 8.3: a control signal at switch-on must not start the drive. A pushed or
    # offset rim would be amplified by the feedforward assist the moment it engages.
    rig = Rig()
    ds = rig.run(healthy(rim_torque_r_nm=CFG.rim_neutral_nm + 1.0), 2 * STARTUP)
    assert ds[-1].state == SafetyState.STANDBY
    assert ds[-1].reason == "waiting: RIM_R torque 4.0 N·m not neutral (limit 3 N·m)"
    assert ds[-1].active_faults == ()


def test_rim_torque_does_not_hold_sensorless_start_up() -> None:
    rig = Rig()
    x = healthy(rim_torque_r_nm=10.0, request=request(AssistMode.SENSORLESS))
    assert rig.run_until(x, SafetyState.ACTIVE, STARTUP) == STARTUP


def test_pushing_while_active_is_not_a_fault() -> None:
    rig = Rig()
    rig.activate()
    ds = rig.run(healthy(rim_torque_l_nm=30.0, rim_torque_r_nm=30.0, rider_torque_est_nm=60.0), 100)
    assert {d.state for d in ds} == {SafetyState.ACTIVE} and ds[-1].active_faults == ()
