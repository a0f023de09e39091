"""Rider and helper patterns: pure functions of time, validated, seeded."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.errors import ParameterError
from hfmcd.sim.rider import (BALANCE_DAMPING_NM_S_RAD, BALANCE_STIFFNESS_NM_RAD,
                             GRIP_SLIP_M_S, HANDS_OFF, HandsOff, HelperPush, OneHandStrokes,
                             Overlay, PushStrokes, RiderInput, Sequence, SteadyPush,
                             WheelieAction, balance_torque_nm, grip_torque_nm, hand_limited)

DT = 0.001


def sample(pattern, t0: float, t1: float) -> tuple[np.ndarray, list[RiderInput]]:
    t = np.arange(t0, t1, DT)
    return t, [pattern(float(x)) for x in t]


def max_rate(values: list[float]) -> float:
    """Largest rising torque rate (the sign (6.1) reacts to)."""
    return float(np.max(np.diff(values)) / DT)


def test_push_strokes_are_half_sines_with_recovery():
    p = PushStrokes(peak_nm=18.0, push_s=0.4, recovery_s=0.6, start_s=1.0)
    assert p(0.5) == HANDS_OFF
    assert p(1.2).tau_l_nm == pytest.approx(18.0) and p(1.2).tau_r_nm == pytest.approx(18.0)
    assert p(2.2).tau_l_nm == pytest.approx(18.0)                   # next stroke, period 1 s
    assert p(1.5).tau_l_nm == 0.0 and p(1.99).tau_l_nm == 0.0     # recovery
    assert p(1.2).lean_rad == pytest.approx(-0.10)                # leans forward to push
    _, xs = sample(p, 1.0, 1.4)
    # peak torque rate of a half sine: peak π / push_s (numerical derivative at 1 ms: 0.1 %)
    assert max_rate([x.tau_l_nm for x in xs]) == pytest.approx(18.0 * math.pi / 0.4, rel=1e-3)


def test_push_strokes_stop_after_the_last_started_stroke():
    p = PushStrokes(start_s=0.0, stop_s=2.5)
    assert p(2.2).tau_l_nm > 0.0       # stroke started at 2.0 < 2.5 completes
    assert p(3.2).tau_l_nm == 0.0      # stroke at 3.0 is not started


def test_stroke_variability_is_seeded():
    a = PushStrokes(variability=0.2, seed=1)
    b = PushStrokes(variability=0.2, seed=1)
    c = PushStrokes(variability=0.2, seed=2)
    peaks = [a(k + 0.2).tau_l_nm for k in range(50)]
    assert peaks == [b(k + 0.2).tau_l_nm for k in range(50)]
    assert peaks != [c(k + 0.2).tau_l_nm for k in range(50)]
    assert 0.5 * 18.0 <= min(peaks) < max(peaks) <= 1.5 * 18.0
    assert np.std(peaks) / 18.0 == pytest.approx(0.2, rel=0.4)     # 50 strokes: ±10 % std err


def test_braking_grips_give_grip_torque_not_drive_torque():
    p = PushStrokes(peak_nm=12.0, push_s=0.6, recovery_s=0.6, braking=True, lean_rad=0.0)
    x = p(0.3)
    assert (x.tau_l_nm, x.tau_r_nm) == (0.0, 0.0)
    assert x.brake_l_nm == pytest.approx(12.0) and x.brake_r_nm == pytest.approx(12.0)
    with pytest.raises(ParameterError, match="peak_nm"):
        PushStrokes(peak_nm=-5.0, braking=True)


def test_grip_is_friction_that_holds_a_rim_at_rest():
    assert grip_torque_nm(10.0, 1.0) == -10.0                     # opposes forward motion
    assert grip_torque_nm(10.0, -1.0) == 10.0                     # and backward motion
    assert grip_torque_nm(10.0, 0.0) == 0.0                       # never drives a still rim
    assert grip_torque_nm(10.0, GRIP_SLIP_M_S / 2) == pytest.approx(-5.0)


def test_steady_push_ramps_on_and_off():
    p = SteadyPush(torque_nm=6.0, start_s=1.0, stop_s=3.0, ramp_s=0.5, right_gain=0.5)
    assert p(0.9) == RiderInput()
    assert p(1.25).tau_l_nm == pytest.approx(3.0)                 # half way up the ramp
    assert p(2.0).tau_l_nm == 6.0 and p(2.0).tau_r_nm == 3.0
    assert p(3.25).tau_l_nm == pytest.approx(3.0) and p(3.6).tau_l_nm == 0.0


def test_one_hand_strokes_use_one_rim_only():
    _, xs = sample(OneHandStrokes(side="right"), 0.0, 6.0)
    assert all(x.tau_l_nm == 0.0 for x in xs) and max(x.tau_r_nm for x in xs) > 9.0
    _, xs = sample(OneHandStrokes(side="left"), 0.0, 6.0)
    assert all(x.tau_r_nm == 0.0 for x in xs) and max(x.tau_l_nm for x in xs) > 9.0


def test_one_hand_slow_stroke_stays_below_and_jab_far_above_the_rate_threshold():
    # (6.1) with §6.3.1: τ̇_0 = 20 N·m/s, β_o = 1; K ≈ 0 below, ≈ 1 well above
    slow = OneHandStrokes(peak_nm=10.0, rise_s=1.0, fall_s=0.5)
    jab = OneHandStrokes(peak_nm=12.0, rise_s=0.4, fall_s=0.4, jab_nm=8.0, jab_s=0.08)
    _, xs = sample(slow, 0.0, slow.period_s)
    tau_slow = [x.tau_r_nm for x in xs]
    # rise: peak π / (2 rise_s) = 15.7 N·m/s (the fall is faster but negative)
    assert max_rate(tau_slow) == pytest.approx(10.0 * math.pi / 2.0, rel=1e-3)
    assert max_rate(tau_slow) < 20.0
    _, xs = sample(jab, 0.0, jab.period_s)
    tau_jab = [x.tau_r_nm for x in xs]
    assert max_rate(tau_jab) > 200.0
    # the jab is short: it adds little to the stroke's forward impulse (§6.2.1)
    plain = OneHandStrokes(peak_nm=12.0, rise_s=0.4, fall_s=0.4)
    _, xs = sample(plain, 0.0, plain.period_s)
    impulse_plain = sum(x.tau_r_nm for x in xs) * DT
    extra = sum(tau_jab) * DT - impulse_plain
    assert extra == pytest.approx(8.0 * 0.08 / 2, rel=0.02) and extra < 0.1 * impulse_plain


def test_helper_push_has_no_rim_torque():
    _, xs = sample(HelperPush(force_n=40.0, start_s=0.5, stop_s=5.0), 0.0, 7.0)
    assert all(x.tau_l_nm == 0.0 and x.tau_r_nm == 0.0 for x in xs)
    assert max(x.push_force_n for x in xs) == pytest.approx(40.0)
    assert xs[0].push_force_n == 0.0 and xs[-1].push_force_n == 0.0


def test_wheelie_action_levels():
    w = WheelieAction(start_s=1.0, lift_s=0.5, hold_s=2.0, lower_s=1.0, settle_s=0.3)
    assert math.isnan(w(0.5).balance)
    assert w(1.25).balance == pytest.approx(0.5)
    assert w(2.0).balance == 1.0
    assert w(4.0).balance == pytest.approx(0.5)
    assert w(4.6).balance == 0.0
    assert math.isnan(w(w.end_s).balance) and w.end_s == pytest.approx(4.8)


def test_sequence_runs_each_part_on_its_own_clock():
    seq = Sequence(((0.0, HandsOff()), (2.0, PushStrokes(start_s=0.0)), (10.0, HandsOff())))
    assert seq(1.0) == HANDS_OFF
    assert seq(2.2).tau_l_nm == pytest.approx(PushStrokes()(0.2).tau_l_nm)
    assert seq(10.2) == HANDS_OFF
    with pytest.raises(ParameterError, match="parts"):
        Sequence(((1.0, HandsOff()), (1.0, HandsOff())))


def test_overlay_adds_inputs_and_keeps_the_balance_level():
    o = Overlay((SteadyPush(torque_nm=2.0, ramp_s=0.1), HelperPush(force_n=30.0, ramp_s=0.1),
                 WheelieAction(start_s=0.0)))
    x = o(0.2)
    assert x.tau_l_nm == 2.0 and x.push_force_n == 30.0 and 0.0 < x.balance < 1.0


def test_patterns_are_pure_functions_of_time():
    p = PushStrokes(variability=0.1, seed=4)
    ts = [0.13, 7.7, 0.13, 3.3, 7.7]
    assert [p(t) for t in ts] == [p(t) for t in ts]
    assert p(0.13) == p(0.13)


def test_hand_cannot_push_a_rim_that_runs_away():
    assert hand_limited(10.0, 0.0, 4.0) == 10.0
    assert hand_limited(10.0, 2.0, 4.0) == pytest.approx(5.0)
    assert hand_limited(10.0, 5.0, 4.0) == 0.0
    assert hand_limited(-10.0, 2.0, 4.0) == -10.0          # braking is not limited
    assert hand_limited(-10.0, -2.0, 4.0) == pytest.approx(-5.0)


def test_balance_reflex_pushes_to_tip_back_and_pulls_to_lower():
    assert balance_torque_nm(0.1, 0.05, 0.0) == pytest.approx(BALANCE_STIFFNESS_NM_RAD * 0.05)
    assert balance_torque_nm(0.1, 0.15, 0.0) < 0.0
    assert balance_torque_nm(0.1, 0.1, 1.0) == -BALANCE_DAMPING_NM_S_RAD


@pytest.mark.parametrize("make, name", [
    (lambda: PushStrokes(push_s=0.0), "push_s"),
    (lambda: PushStrokes(start_s=2.0, stop_s=1.0), "stop_s"),
    (lambda: PushStrokes(peak_nm=math.inf), "peak_nm"),
    (lambda: PushStrokes(variability=0.9), "variability"),
    (lambda: OneHandStrokes(side="middle"), "side"),
    (lambda: SteadyPush(ramp_s=0.0), "ramp_s"),
    (lambda: HelperPush(force_n=1e4), "force_n"),
    (lambda: WheelieAction(lift_s=0.0), "lift_s"),
    (lambda: Overlay(()), "patterns"),
])
def test_bad_pattern_parameters_are_named(make, name):
    with pytest.raises(ParameterError) as err:
        make()
    assert err.value.name == name
