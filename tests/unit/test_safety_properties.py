"""Invariants of the state machine under arbitrary fault sequences, and determinism."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from test_safety_support import CFG, HEALTHY, Rig, active_rig, healthy, rejected, request, stale
from hfmcd.safety import Action, SafetyDecision
from hfmcd.types import AssistMode, BusState, MotorMode, MotorState, NodeId, SafetyState

# A small alphabet of conditions, each held for a while: enough to reach every state.
EVENTS = {
    "healthy": HEALTHY,
    "moving": healthy(speed_m_s=0.8),
    "imu_silent": stale(NodeId.IMU, 10),
    "rim_silent": stale(NodeId.RIM_L, 10),
    "motor_lost": stale(NodeId.MOTOR_R, 200),
    "babble": rejected(NodeId.RIM_R, 10),
    "motor_fault": healthy(motor_fault_bits=(4, 0)),
    "motor_timeout": healthy(motor_state=(MotorState.RUNNING, MotorState.TIMEOUT_LATCHED)),
    "passive": healthy(bus_state=BusState.ERROR_PASSIVE),
    "bus_off": healthy(bus_state=BusState.BUS_OFF),
    "overruns": healthy(consecutive_overruns=25),
    "fast": healthy(speed_m_s=1.8),
    "downhill": healthy(speed_m_s=1.2, slope_rad=-0.1),
    "wheelie": healthy(pitch_rad=0.4),
    "stuck_rim": healthy(speed_m_s=0.5, rider_torque_est_nm=30.0),
    "estimate_blown": healthy(rider_torque_est_nm=7.7e6, rider_torque_est_l_nm=3.85e6, rider_torque_est_r_nm=3.85e6),
    "low_battery": healthy(supply_voltage_v=21.0),
    "flat_battery": healthy(supply_voltage_v=19.0),
    "hot": healthy(motor_temp_c=(80.0, 30.0)),
    "too_hot": healthy(motor_temp_c=(90.0, 30.0)),
    "stop": healthy(request=request(stop=True)),
    "off": healthy(request=request(AssistMode.OFF)),
    "sensorless": healthy(request=request(AssistMode.SENSORLESS)),
    "reset": healthy(request=request(reset=True)),
}
NAMES = sorted(EVENTS)
SCRIPT = st.lists(st.tuples(st.sampled_from(NAMES), st.integers(1, 120)), min_size=1, max_size=25)

MODE_OF_STATE = {
    SafetyState.STANDBY: MotorMode.DAMPING,      # an assist mode is chosen: the chair is held
    SafetyState.ACTIVE: MotorMode.TORQUE,
    SafetyState.DEGRADED: MotorMode.TORQUE,
    SafetyState.SAFE_STOP: MotorMode.DAMPING,
    SafetyState.FAULT: MotorMode.DAMPING,
    SafetyState.ESTOP: MotorMode.DAMPING,
}


def resting_mode(d: SafetyDecision, x) -> MotorMode:
    """docs/safety.md, "Reactions": DISABLED only for a failed motor path or the mode OFF."""
    if any(f.code.name in ("MOTOR_L_FAULT", "MOTOR_R_FAULT") for f in d.active_faults):
        return MotorMode.DISABLED
    if d.state == SafetyState.STANDBY and x.request.assist_mode == AssistMode.OFF:
        return MotorMode.DISABLED
    return MODE_OF_STATE[d.state]


# What the rig's starting state (active_rig) last decided.
ACTIVE_DECISION = SafetyDecision(state=SafetyState.ACTIVE, assist_scale=1.0, motor_mode=MotorMode.TORQUE,
                                 active_faults=(), reason="all interlocks clear", transition=False,
                                 requests_clear_fault=False)


def play(script: list[tuple[str, int]]) -> tuple[Rig, list]:
    rig = active_rig()
    xs = []
    for name, periods in script:
        for _ in range(periods):
            xs.append(EVENTS[name])
            rig.step(EVENTS[name])
    return rig, xs


def check_invariants(prev: SafetyDecision, d: SafetyDecision, x) -> None:
    assert 0.0 <= d.assist_scale <= 1.0
    # SAFE_STOP ramps the assist out through the torque path, then damps
    if d.state in (SafetyState.ACTIVE, SafetyState.DEGRADED):
        mode = MotorMode.TORQUE
    elif d.state == SafetyState.SAFE_STOP and d.assist_scale > 0.0:
        mode = MotorMode.TORQUE
    else:
        mode = resting_mode(d, x)
    assert d.motor_mode == (MotorMode.CLEAR_FAULT if d.requests_clear_fault else mode)
    if d.state in (SafetyState.STANDBY, SafetyState.FAULT, SafetyState.ESTOP):
        assert d.assist_scale == 0.0
    if d.state == SafetyState.SAFE_STOP and prev.state == SafetyState.SAFE_STOP:
        assert d.assist_scale < prev.assist_scale or d.assist_scale == 0.0
    # The scale never rises faster than the soft-start rate (1e-12: one float addition).
    assert d.assist_scale <= prev.assist_scale + CFG.dt_s / CFG.scale_rise_s + 1e-12
    # The most severe action wins.
    worst = max((f.action for f in d.active_faults), default=Action.NONE)
    if worst >= Action.FAULT:
        assert d.state in (SafetyState.FAULT, SafetyState.ESTOP)
    if d.state == SafetyState.ACTIVE:
        assert worst <= Action.WARN
    # Latched states are left only to STANDBY, on a reset.
    if prev.state in (SafetyState.FAULT, SafetyState.ESTOP) and d.state != prev.state:
        assert d.state == SafetyState.ESTOP or (d.state == SafetyState.STANDBY and x.request.reset)
    # STANDBY never jumps straight into a stop or into assist without its start-up.
    if prev.state == SafetyState.STANDBY:
        assert d.state != SafetyState.SAFE_STOP
    if d.transition:
        assert d.state != prev.state


@settings(max_examples=60, deadline=None)
@given(SCRIPT)
def test_invariants_hold_for_any_fault_sequence(script: list[tuple[str, int]]) -> None:
    rig, xs = play(script)
    prev = ACTIVE_DECISION
    for d, x in zip(rig.decisions, xs):
        check_invariants(prev, d, x)
        prev = d


def test_every_state_is_reachable_by_the_alphabet() -> None:
    # Otherwise the property test above would check less than it claims.
    seen = set()
    for script in ([("flat_battery", 400), ("healthy", 600)], [("wheelie", 30)], [("imu_silent", 300)],
                   [("passive", 5)], [("healthy", 5)]):
        rig, _ = play(script)
        seen |= {d.state for d in rig.decisions}
    assert seen == set(SafetyState)


def test_replay_is_exact() -> None:
    rng = random.Random(20240611)   # seeded: the same script every run
    script = [(rng.choice(NAMES), rng.randint(1, 200)) for _ in range(40)]
    a, xs = play(script)
    b, _ = play(script)
    assert a.decisions == b.decisions and a.state == b.state
    # Resuming from a recorded state gives the same continuation (the state is a plain value).
    mid = len(xs) // 2
    head = active_rig()
    for x in xs[:mid]:
        head.step(x)
    tail = Rig()
    tail.state, tail.tick = head.state, head.tick
    for x in xs[mid:]:
        tail.step(x)
    assert tail.decisions == a.decisions[mid:]


def test_reasons_are_one_line() -> None:
    rig, _ = play([(n, 60) for n in NAMES])
    for d in rig.decisions:
        assert d.reason and "\n" not in d.reason
        assert all(f.reason and "\n" not in f.reason for f in d.active_faults)
