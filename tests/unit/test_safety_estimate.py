"""ESTIMATE_IMPLAUSIBLE: an estimate no chair can have stops the assist in the period it
appears, with no ramp (torque 0, motors DAMPING), and clears after the hold.

The case it exists for: a starved daemon loop once gave a rider-torque estimate of
7.7e6 N·m at rest, and neither INPUT_INVALID (finite) nor RIM_DISAGREE (0.5 s, both rims
fresh) saw it while the SAFE_STOP ramp would have carried the controllers' output for 0.5 s.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from test_safety_support import CFG, HEALTHY, T, active_rig, codes, healthy, request
from hfmcd.core import MAX_WHEEL_RATE_RAD_S
from hfmcd.safety import INTERLOCKS, FaultCode, SafetyConfig
from hfmcd.safety.interlocks import Evidence
from hfmcd.sim import experiments as ex
from hfmcd.sim.closedloop import run_closed_loop
from hfmcd.sim.scenarios import SCENARIOS
from hfmcd.types import NODE_COUNT, AssistMode, MotorMode, SafetyState

ROW = next(r for r in INTERLOCKS if r.code == FaultCode.ESTIMATE_IMPLAUSIBLE)
LIM = CFG.implausible_torque_nm
MOVING = healthy(speed_m_s=0.8, rider_torque_est_nm=20.0, rider_torque_est_l_nm=10.0, rider_torque_est_r_nm=10.0,
                 rim_torque_l_nm=10.0, rim_torque_r_nm=10.0)   # a push the rims and observer agree on


def moving_rig():
    """ACTIVE at full assist, then a few periods pushing at 0.8 m/s."""
    rig = active_rig()
    ds = rig.run(MOVING, 5)
    assert all(d.state == SafetyState.ACTIVE and d.assist_scale == 1.0 for d in ds)
    return rig


def detect(x, strict=False):
    return ROW.detect(Evidence(x, (0.0,) * NODE_COUNT, False), CFG, strict)


# --- the detector: each bound, both signs, either side of it -------------------------------

BOUNDS = [
    ("rider_torque_est_nm", 2.0 * LIM),
    ("rider_torque_est_l_nm", LIM),
    ("rider_torque_est_r_nm", LIM),
    ("speed_m_s", CFG.implausible_speed_m_s),
    ("pitch_rad", CFG.implausible_pitch_rad),
    ("pitch_rate_rad_s", CFG.implausible_pitch_rate_rad_s),
]


@pytest.mark.parametrize("name, bound", BOUNDS)
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_each_bound_trips_just_beyond_it_and_not_at_it(name, bound, sign):
    # the one bound serves both sides of the hysteresis (strict or not: the detector's
    # docstring argues it), so both are checked
    for strict in (False, True):
        assert detect(healthy(**{name: sign * bound}), strict) is None
        why = detect(healthy(**{name: sign * math.nextafter(bound, math.inf)}), strict)
        assert why is not None and why.startswith("estimate implausible:") and name in why


def test_per_wheel_bounds_need_the_per_wheel_estimates():
    # without them (None) only the sum is checked
    assert HEALTHY.rider_torque_est_l_nm is None
    assert detect(healthy(rider_torque_est_nm=1.5 * LIM)) is None
    assert "rider_torque_est_l_nm" in detect(healthy(rider_torque_est_nm=1.5 * LIM, rider_torque_est_l_nm=1.5 * LIM,
                                                     rider_torque_est_r_nm=0.0))


def test_nan_is_named_too_but_input_invalid_outranks_it():
    rig = active_rig()
    d = rig.step(healthy(rider_torque_est_nm=math.nan))
    assert "nan" in detect(healthy(rider_torque_est_nm=math.nan))
    assert codes(d)[:2] == ["INPUT_INVALID", "ESTIMATE_IMPLAUSIBLE"] and d.state == SafetyState.FAULT


def test_the_speed_bound_is_the_encoders_step_bound_at_the_default_radius():
    # 40 rad/s (hfmcd.core) at r = 0.30 m (chair.wheel_radius_m default): not a hard-coded copy
    assert CFG.implausible_speed_m_s == pytest.approx(MAX_WHEEL_RATE_RAD_S * 0.30, rel=1e-12)


# --- the state machine ----------------------------------------------------------------------

BLOWN = dataclasses.replace(MOVING, rider_torque_est_nm=7.7e6, rider_torque_est_l_nm=3.85e6,
                            rider_torque_est_r_nm=3.85e6)


@pytest.mark.parametrize("x", [
    BLOWN,
    dataclasses.replace(MOVING, speed_m_s=-40.0),
    dataclasses.replace(MOVING, pitch_rad=-2.0),
    dataclasses.replace(MOVING, pitch_rate_rad_s=25.0),
], ids=["torque", "speed", "pitch", "pitch_rate"])
def test_trips_in_one_period_with_torque_cut_at_once(x):
    rig = moving_rig()
    d = rig.step(x)
    assert d.state == SafetyState.SAFE_STOP and d.transition
    assert d.assist_scale == 0.0 and d.motor_mode == MotorMode.DAMPING     # no ramp
    assert d.fault_code == FaultCode.ESTIMATE_IMPLAUSIBLE or x.pitch_rad > 0   # (tip-over ranks first nose-up)
    assert "ESTIMATE_IMPLAUSIBLE" in codes(d) and d.reason


def test_an_ordinary_stop_still_ramps_and_the_implausible_estimate_cuts_it_short():
    rig = moving_rig()
    d = rig.step(dataclasses.replace(MOVING, request=request(stop=True)))
    assert d.state == SafetyState.SAFE_STOP and 0.0 < d.assist_scale < 1.0 and d.motor_mode == MotorMode.TORQUE
    d = rig.step(dataclasses.replace(BLOWN, request=request(stop=True)))
    assert d.assist_scale == 0.0 and d.motor_mode == MotorMode.DAMPING


def test_one_period_of_it_stops_the_chair_which_then_rearms_after_the_hold_and_start_up():
    rig = moving_rig()
    rig.step(BLOWN)
    # plausible again, still moving: the row is held for clear_hold_s, the stop runs on damped
    ds = rig.run(MOVING, T(CFG.clear_hold_s) - 1)
    assert all(d.state == SafetyState.SAFE_STOP and d.assist_scale == 0.0 and d.motor_mode == MotorMode.DAMPING
               for d in ds)
    assert all("ESTIMATE_IMPLAUSIBLE" in codes(d) for d in ds)
    d = rig.step(MOVING)
    assert codes(d) == [] and d.state == SafetyState.SAFE_STOP     # cleared, not latched
    # at rest: STANDBY after standstill_s, then a fresh start-up to ACTIVE
    rest = HEALTHY   # at rest, hands off
    n = rig.run_until(rest, SafetyState.STANDBY, T(CFG.standstill_s) + 2)
    assert n <= T(CFG.standstill_s) + 1
    n = rig.run_until(rest, SafetyState.ACTIVE, T(CFG.startup_s) + 2)
    assert n >= T(CFG.startup_s)


def test_in_standby_it_holds_the_start_up():
    rig = moving_rig()
    rig.step(BLOWN)
    rest_blown = dataclasses.replace(HEALTHY, rider_torque_est_nm=7.7e6)   # the starved-loop case
    # (held while armed it would also latch RIM_DISAGREE after rim_disagree_s: the stop ends at rest)
    rig.run_until(HEALTHY, SafetyState.STANDBY, T(CFG.clear_hold_s) + T(CFG.standstill_s) + 2)
    ds = rig.run(rest_blown, T(CFG.startup_s) + 10)
    # STANDBY with an assist mode chosen: the motors hold the chair (docs/safety.md, "Reactions")
    assert all(d.state == SafetyState.STANDBY and d.motor_mode == MotorMode.DAMPING for d in ds)
    assert ds[-1].reason.startswith("waiting: estimate implausible:")


def test_the_bounds_cannot_be_set_below_the_limits_they_back_up():
    # each range's lower end is the upper end of the interlock below it (config._RANGES)
    from hfmcd.safety.config import _RANGES
    assert _RANGES["implausible_torque_nm"][0] >= _RANGES["rim_disagree_nm"][1]
    assert _RANGES["implausible_speed_m_s"][0] >= _RANGES["overspeed_m_s"][1]
    assert _RANGES["implausible_pitch_rad"][0] >= _RANGES["balance_pitch_rad"][1] + _RANGES["tip_margin_rad"][1]
    assert _RANGES["implausible_pitch_rate_rad_s"][0] >= _RANGES["tip_pitch_rate_rad_s"][1]
    SafetyConfig(implausible_speed_m_s=_RANGES["overspeed_m_s"][1], overspeed_m_s=_RANGES["overspeed_m_s"][1])


# --- no false trip on any scenario's normal run ----------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("mode", [AssistMode.CONVENTIONAL, AssistMode.SENSORLESS, AssistMode.ONE_HAND])
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_no_scenario_trips_it(name, mode):
    # the closed loop of the core on the simulated chair, every scenario in every assist
    # mode: the largest estimates are 140 N·m a wheel, 2.6 m/s, 0.39 rad and 0.96 rad/s
    # (docs/safety.md), against bounds of 500 N·m, 12 m/s, π/2 and 10 rad/s
    states = set()
    for s in run_closed_loop(SCENARIOS[name], ex.config(), mode):
        d = s.output.safety
        states.add(d.state)
        assert all(f.code != FaultCode.ESTIMATE_IMPLAUSIBLE for f in d.active_faults), (s.truth.t_s, d.reason)
    assert SafetyState.ACTIVE in states     # it armed: the row was checked while it could trip
