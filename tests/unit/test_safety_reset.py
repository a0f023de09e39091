"""Latched states, the operator reset, and the ranking of simultaneous causes."""

from __future__ import annotations

from dataclasses import replace

from test_safety_support import CFG, HEALTHY, Rig, T, active_rig, codes, healthy, request, stale
from hfmcd.safety import Action, FaultCode
from hfmcd.types import BusState, MotorMode, MotorState, NodeId, SafetyState

STANDSTILL = T(CFG.standstill_s)   # 250
GRACE = T(CFG.clear_fault_grace_s)  # 150
STARTUP = T(CFG.startup_s)


def press(x=HEALTHY, **changes):
    """``x`` with the reset button down."""
    return replace(healthy(**changes) if changes else x, request=request(reset=True))


def bus_off_fault(speed: float = 0.0) -> Rig:
    rig = active_rig()
    d = rig.step(healthy(bus_state=BusState.BUS_OFF, speed_m_s=speed))
    assert d.state == SafetyState.FAULT
    return rig


def test_fault_cannot_be_reset_while_moving() -> None:
    rig = bus_off_fault()
    rig.run(healthy(speed_m_s=0.3), STANDSTILL)
    d = rig.step(press(speed_m_s=0.3))
    assert d.state == SafetyState.FAULT and not d.requests_clear_fault
    assert d.reason == ("reset refused: not at standstill (speed 0.300 m/s; needs |v| < 0.05 m/s for "
                        "0.5 s with both motors fresh)")


def test_fault_cannot_be_reset_while_the_cause_persists() -> None:
    rig = bus_off_fault()
    rig.run(healthy(bus_state=BusState.BUS_OFF), STANDSTILL)
    d = rig.step(press(bus_state=BusState.BUS_OFF))
    assert d.state == SafetyState.FAULT
    assert d.reason == "reset refused: cause persists: CAN bus off: no frame can be sent or received"


def test_reset_needs_standstill_for_the_standstill_time() -> None:
    rig = bus_off_fault(speed=0.5)
    rig.run(healthy(speed_m_s=0.5), 10)
    rig.run(HEALTHY, STANDSTILL - 2)
    assert rig.step(press()).state == SafetyState.FAULT        # still for standstill_s - 1 periods
    rig.step(HEALTHY)                                           # release the button
    assert rig.step(press()).state == SafetyState.STANDBY      # now still for standstill_s + 1


def test_reset_needs_a_known_speed() -> None:
    # With a motor node silent the speed is not known: no reset.
    rig = bus_off_fault()
    rig.run(stale(NodeId.MOTOR_R, 999), STANDSTILL)
    d = rig.step(press(stale(NodeId.MOTOR_R, 999)))
    assert d.state == SafetyState.FAULT and d.reason.startswith("reset refused: not at standstill")


def test_reset_at_standstill_clears_sends_clear_fault_and_restarts() -> None:
    rig = bus_off_fault()
    rig.run(HEALTHY, STANDSTILL)
    d = rig.step(press())
    assert d.state == SafetyState.STANDBY and d.transition
    assert d.reason == "reset accepted at standstill: CLEAR_FAULT sent to the motors"
    assert d.active_faults == () and d.assist_scale == 0.0
    sent = [d] + rig.run(press(), CFG.clear_fault_repeat)   # holding the button: no second reset
    assert [x.requests_clear_fault for x in sent] == [True] * CFG.clear_fault_repeat + [False]
    # then STANDBY with an assist mode chosen: the motors hold the chair while it re-arms
    assert [x.motor_mode for x in sent] == [MotorMode.CLEAR_FAULT] * CFG.clear_fault_repeat + [MotorMode.DAMPING]
    # Start-up again once the motors have had the grace time to confirm.
    n = rig.run_until(HEALTHY, SafetyState.ACTIVE, GRACE + STARTUP)
    assert n == GRACE + STARTUP - 1 - CFG.clear_fault_repeat


def test_held_reset_button_does_not_clear_a_later_fault() -> None:
    rig = active_rig()
    held = press()
    rig.run(held, 5)
    assert rig.step(press(bus_state=BusState.BUS_OFF)).state == SafetyState.FAULT
    ds = rig.run(held, STANDSTILL + 10)   # cause gone, standing still, button still down
    assert {d.state for d in ds} == {SafetyState.FAULT}
    rig.step(HEALTHY)
    assert rig.step(held).state == SafetyState.STANDBY


def test_reset_is_ignored_outside_fault() -> None:
    rig = active_rig()
    d = rig.step(press())
    assert d.state == SafetyState.ACTIVE and not d.requests_clear_fault and d.motor_mode == MotorMode.TORQUE


def test_motor_timeout_reset_clears_the_node_latch() -> None:
    latched = healthy(motor_state=(MotorState.TIMEOUT_LATCHED, MotorState.RUNNING))
    rig = Rig()
    rig.run(latched, STANDSTILL)
    assert rig.decisions[-1].state == SafetyState.FAULT
    # The cause is the node's own latch, which only CLEAR_FAULT can clear: the reset is accepted.
    d = rig.step(press(latched))
    assert d.state == SafetyState.STANDBY and d.motor_mode == MotorMode.CLEAR_FAULT
    rig.run(latched, T(0.1))                      # the next health frame still says latched
    n = rig.run_until(healthy(motor_state=(MotorState.DISABLED, MotorState.RUNNING)), SafetyState.ACTIVE,
                      GRACE + STARTUP)
    # Start-up counts from the end of the grace, not from the node's confirmation.
    assert n == GRACE + STARTUP - 1 - T(0.1)


def test_motor_still_latched_after_the_grace_faults_again() -> None:
    latched = healthy(motor_state=(MotorState.RUNNING, MotorState.TIMEOUT_LATCHED))
    rig = Rig()
    rig.run(latched, STANDSTILL)
    rig.step(press(latched))
    ds = rig.run(latched, GRACE + 1)
    # Ignored for the grace periods after the reset period, seen on the next one.
    assert {d.state for d in ds[:GRACE]} == {SafetyState.STANDBY}
    assert ds[GRACE].state == SafetyState.FAULT and ds[GRACE].fault_code == FaultCode.MOTOR_R_TIMEOUT


def test_estop_reset_needs_the_pitch_well_clear() -> None:
    rig = active_rig()
    rig.run(healthy(pitch_rad=0.35), T(CFG.tip_onset_s))
    assert rig.decisions[-1].state == SafetyState.ESTOP
    # past the balance point, under the static trip, not clear
    near = healthy(pitch_rad=CFG.tip_pitch_rad + CFG.tip_static_rad - 0.5 * CFG.tip_hysteresis_rad)
    rig.run(near, STANDSTILL)
    d = rig.step(press(near))
    assert d.state == SafetyState.ESTOP and d.reason.startswith("reset refused: cause persists: tip-over zone")
    rig.run(HEALTHY, 2)
    assert rig.step(press()).state == SafetyState.STANDBY


# --- ranking -------------------------------------------------------------------------------

def test_most_severe_wins_and_all_are_listed() -> None:
    rig = active_rig()
    x = stale(NodeId.IMU, CFG.stale_periods, healthy(bus_state=BusState.ERROR_PASSIVE, torque_limited=True))
    d = rig.step(x)
    assert d.state == SafetyState.SAFE_STOP
    assert codes(d) == ["STALE_IMU", "BUS_ERROR_PASSIVE", "TORQUE_LIMITED"]
    assert [f.action for f in d.active_faults] == [Action.SAFE_STOP, Action.DERATE, Action.WARN]
    d = rig.step(stale(NodeId.IMU, CFG.stale_periods + 1, healthy(bus_state=BusState.ERROR_PASSIVE,
                                                                  motor_fault_bits=(1, 0))))
    assert d.state == SafetyState.FAULT and codes(d)[0] == "MOTOR_L_FAULT" and d.assist_scale == 0.0


def test_estop_outranks_fault() -> None:
    rig = active_rig()
    rig.run(healthy(pitch_rad=0.4), T(CFG.tip_onset_s))
    d = rig.step(healthy(pitch_rad=0.4, motor_fault_bits=(0, 2)))
    assert d.state == SafetyState.ESTOP and codes(d) == ["TIP_OVER", "MOTOR_R_FAULT"]
    assert d.fault_code == FaultCode.TIP_OVER


def test_lowest_derate_wins() -> None:
    rig = active_rig()
    # The lowest (0.25, the supply) sits between two 0.5s in table order: bus, supply, temperature.
    warm = 0.5 * (CFG.temp_high_c + CFG.temp_critical_c)                          # scale 0.5
    low = CFG.voltage_critical_v + 0.25 * (CFG.voltage_low_v - CFG.voltage_critical_v)   # scale 0.25
    ds = rig.run(healthy(bus_state=BusState.ERROR_PASSIVE, motor_temp_c=(warm, 30.0),
                         supply_voltage_v=low), T(CFG.voltage_onset_s))
    assert ds[-1].state == SafetyState.DEGRADED
    assert abs(ds[-1].assist_scale - 0.25) < 1e-12   # float rounding of (20.5 - 20) / 2 only
    assert set(codes(ds[-1])) == {"BUS_ERROR_PASSIVE", "VOLTAGE_LOW", "MOTOR_L_TEMP_HIGH"}


def test_a_fault_during_a_safe_stop_cuts_the_ramp() -> None:
    rig = active_rig()
    rig.step(stale(NodeId.IMU, CFG.stale_periods))
    rig.run(stale(NodeId.IMU, CFG.stale_periods + 1), 20)
    assert 0.0 < rig.decisions[-1].assist_scale < 1.0
    d = rig.step(stale(NodeId.IMU, 50, healthy(bus_state=BusState.BUS_OFF)))
    assert (d.state, d.assist_scale, d.motor_mode) == (SafetyState.FAULT, 0.0, MotorMode.DAMPING)
