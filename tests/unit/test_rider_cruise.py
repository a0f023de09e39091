"""Riders holding a speed (``cruise_m_s``): the stroke sizing, the gain the rider learns, the
hold grip, and the simulation applying them (hfmcd.sim.rider, hfmcd.sim.simulation)."""

from __future__ import annotations

import math

import pytest

from hfmcd.errors import ParameterError
from hfmcd.sim.rider import (CRUISE_BAND_M_S, GAIN_LEARN_MIN_SCALE, GAIN_MIN_M_S,
                             HOLD_GRIP_MAX_NM, HOLD_GRIP_NM_S_M, OneHandStrokes, Overlay,
                             PushStrokes, RiderInput, Sequence, cruise_brake_scale,
                             cruise_hold_grip_nm, cruise_push_scale, stroke_gain_m_s)
from hfmcd.sim.scenarios import Scenario, level_course
from hfmcd.sim.simulation import ChairSimulation


def test_push_scale_makes_up_the_lacking_speed():
    assert cruise_push_scale(0.0, 1.0, 0.5) == 1.0            # far below: a full stroke
    assert cruise_push_scale(0.8, 1.0, 0.5) == pytest.approx(0.4)
    assert cruise_push_scale(1.0, 1.0, 0.5) == 0.0            # at the cruise speed: none
    assert cruise_push_scale(1.4, 1.0, 0.5) == 0.0
    assert cruise_push_scale(-0.5, 1.0, 0.5) == 1.0           # rolling back: push
    assert cruise_push_scale(5.0, math.nan) == 1.0            # no target: the pattern's stroke
    assert cruise_push_scale(0.5, 1.0) == pytest.approx(0.5 / CRUISE_BAND_M_S)


def test_brake_scale_grows_with_the_excess():
    assert cruise_brake_scale(0.5, 0.6) == 0.0
    assert cruise_brake_scale(0.85, 0.6) == pytest.approx(0.25 / CRUISE_BAND_M_S)
    assert cruise_brake_scale(3.0, 0.6) == 1.0
    assert cruise_brake_scale(0.0, math.nan) == 1.0


def test_hold_grip_is_proportional_to_the_excess_and_capped():
    assert cruise_hold_grip_nm(0.6, 0.6) == 0.0
    assert cruise_hold_grip_nm(0.7, 0.6) == pytest.approx(0.1 * HOLD_GRIP_NM_S_M)
    assert cruise_hold_grip_nm(5.0, 0.6) == HOLD_GRIP_MAX_NM
    assert cruise_hold_grip_nm(5.0, math.nan) == 0.0


def test_stroke_gain_is_learned_from_strokes_large_enough():
    assert stroke_gain_m_s(0.5, 0.5, 0.2, 0.5) == pytest.approx(0.6)
    assert stroke_gain_m_s(0.5, GAIN_LEARN_MIN_SCALE / 2, 0.2, 0.9) == 0.5
    assert stroke_gain_m_s(0.5, 1.0, 0.5, 0.3) == GAIN_MIN_M_S  # lost speed (a slope)


def test_patterns_emit_the_cruise_speed_only_while_they_run():
    p = PushStrokes(start_s=1.0, stop_s=2.0, cruise_m_s=1.1)      # one stroke, 1.0-2.0 s
    assert math.isnan(p(0.5).cruise_m_s)                          # before the first stroke
    assert p(1.2).cruise_m_s == 1.1 and p(1.7).cruise_m_s == 1.1  # push and recovery
    assert math.isnan(p(2.5).cruise_m_s)                          # after the last stroke
    o = OneHandStrokes(cruise_m_s=0.9)
    assert o(0.5).cruise_m_s == 0.9
    assert Overlay((PushStrokes(), PushStrokes(cruise_m_s=0.7)))(0.1).cruise_m_s == 0.7
    assert Sequence(((0.0, PushStrokes(cruise_m_s=0.8)),))(0.1).cruise_m_s == 0.8
    assert math.isnan(PushStrokes()(0.1).cruise_m_s)
    assert RiderInput() == RiderInput()                           # NaN defaults compare equal


@pytest.mark.parametrize("bad", [0.0, -1.0, 3.5, math.inf, "1"])
def test_bad_cruise_speeds_are_named(bad):
    with pytest.raises(ParameterError, match="cruise_m_s"):
        PushStrokes(cruise_m_s=bad)
    with pytest.raises(ParameterError, match="cruise_m_s"):
        OneHandStrokes(cruise_m_s=bad)


def _top_speed(cruise: float, assist_nm_per_nm: float, duration_s: float = 15.0) -> float:
    """Top speed of a level run of 18 N·m strokes; the motors add `assist_nm_per_nm` times
    the rider's applied torque (a stand-in for the feedforward, applied one period late)."""
    sc = Scenario("t", duration_s, level_course(),
                  PushStrokes(peak_nm=18.0, start_s=0.2, cruise_m_s=cruise))
    sim = ChairSimulation(sc)
    cmd = (0.0, 0.0)
    top = 0.0
    while not sim.done:
        sim.step(*cmd)
        t = sim.truth()
        cmd = (assist_nm_per_nm * t.rider_torque_l_nm, assist_nm_per_nm * t.rider_torque_r_nm)
        top = max(top, t.speed_m_s)
    return top


def test_an_assisted_rider_holds_the_cruise_speed_with_lighter_strokes():
    # unassisted the 18 N·m strokes reach ≈ 1.07 m/s (the level scenario); with 1.5 times
    # the torque added the same strokes without a target run far past it (> 1.5 m/s), with a
    # 1.0 m/s target the rider stops pushing at it: the overshoot is at most one stroke
    # sized by the learned gain plus the grip's lag, bounded here by 0.25 m/s
    free = _top_speed(math.nan, 1.5)
    held = _top_speed(1.0, 1.5)
    assert free > 1.5
    assert 0.95 < held < 1.25


def test_without_assist_a_target_above_the_chairs_own_speed_changes_nothing():
    # the unassisted chair never reaches 1.6 m/s with these strokes; strokes stay full until
    # the learned gain (≈ 0.3 m/s) from it, so the top speed is that of no target
    assert _top_speed(1.6, 0.0) == pytest.approx(_top_speed(math.nan, 0.0), abs=1e-12)
