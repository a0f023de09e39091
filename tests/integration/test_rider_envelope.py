"""Cells of the rider envelope (bench/envelope_cells.py) that the chair must pass.

Each was a failure on the code before the rim witness and the holding reactions: a heavy
rider's push tripped the rim check (the check removed a 100 kg gravity and inertia), both
rims lying +40 N·m drove both motors to the torque limit for 0.5 s, and every stop ended with
the chair free to roll (DISABLED in FAULT, a free-wheeling harness in DAMPING).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from envelope_cells import (DETECT_LIMIT_S, Cell, config, plant, run_cell,  # noqa: E402
                            scenario, verdict)

from hfmcd.sim.closedloop import run_closed_loop  # noqa: E402
from hfmcd.types import AssistMode, BusState, MotorMode, SafetyState, TickInput  # noqa: E402


def test_a_heavy_uncommissioned_rider_pushing_on_the_level_does_not_trip() -> None:
    # 150 kg on the default 100 kg model: the witness learns the mass from the pushes
    r = run_cell(Cell(mass_kg=150.0, peak_nm=12.0))
    assert not r.trips, r.trips
    assert r.final_state == "ACTIVE"


@pytest.mark.parametrize("fault", ["rim_bias_pos", "rim_bias_neg", "rim_step"])
def test_a_rim_that_lies_with_a_valid_crc_is_detected_within_the_fault_tolerance_time(fault: str) -> None:
    r = run_cell(Cell(fault=fault))
    assert r.detected_s is not None and r.detected_s <= DETECT_LIMIT_S, (r.detected_s, r.trips)
    assert "disagrees with its witness" in r.trips[0][2]
    assert not [v for v in verdict(r) if "free-wheel" in v]


def _torques_after(cell: Cell, start_s: float, window_s: float) -> list[float]:
    cfg = config(cell)
    out = []
    for s in run_closed_loop(scenario(cell), cfg, AssistMode.CONVENTIONAL, plant_params=plant(cell),
                             duration_s=start_s + window_s,
                             tick_hook=_bias_hook(cell.fault_at_s, cfg.dt)):
        if s.truth.t_s >= start_s:
            out.append(max(abs(s.output.torque_l_nm), abs(s.output.torque_r_nm)))
    return out


def _bias_hook(at_s: float, dt: float):
    start = round(at_s / dt)

    def hook(tick: int, ti: TickInput) -> TickInput:
        if tick < start:
            return ti
        return dataclasses.replace(ti, rim_torque_l_nm=ti.rim_torque_l_nm + 40.0,
                                   rim_torque_r_nm=ti.rim_torque_r_nm + 40.0)
    return hook


def test_both_rims_lying_at_rest_never_drive_the_motors() -> None:
    # the rider sits still, hands off; both rims start to read +40 N·m at 3 s, after arming.
    # Before, both motors went to the 30 N·m limit. The witness (the chair does not move: the
    # observers see no torque) makes the assist follow the smaller of the two, 0, and the
    # interlock cuts it: no more than the rate limiter's first step (300 N·m/s x 2 ms) plus
    # the rim noise the assist amplifies before the lie (< 1 N·m) may leave the motors.
    cell = Cell(peak_nm=0.0, fault_at_s=3.0)
    torques = _torques_after(cell, 3.0, 0.3)
    assert max(torques) < 1.5, max(torques)


def _bus_off_from(at_s: float, dt: float):
    start = round(at_s / dt)

    def hook(tick: int, ti: TickInput) -> TickInput:
        return ti if tick < start else dataclasses.replace(ti, bus_state=BusState.BUS_OFF)
    return hook


def test_a_fault_on_a_downhill_damps_and_holds_the_chair() -> None:
    # 120 kg rolling down 0.12 rad; the bus goes off (a FAULT in any state) at 5 s. Before,
    # FAULT sent DISABLED: the chair free-wheeled. Now the motor nodes damp (their own speed
    # loop, modelled by the harness) and the chair comes to rest on the ramp.
    cell = Cell(ground="down", slope_rad=0.12, mass_kg=120.0, commissioned=True)
    cfg = config(cell)
    modes, speeds, at_fault = [], [], None
    for s in run_closed_loop(scenario(cell), cfg, AssistMode.CONVENTIONAL, plant_params=plant(cell),
                             duration_s=12.0, tick_hook=_bus_off_from(5.0, cfg.dt)):
        if s.truth.t_s > 5.01:
            assert s.output.safety.state == SafetyState.FAULT
            modes.append(s.output.motor_mode)
            speeds.append(abs(s.truth.speed_m_s))
        elif at_fault is None and s.truth.t_s >= 5.0:
            at_fault = abs(s.truth.speed_m_s)
    assert set(modes) == {MotorMode.DAMPING}
    assert speeds[-1] < 0.05, speeds[-1]          # at rest on the ramp, held
    # never faster than when the fault came (+ 2 cm/s: the period the hold takes to engage)
    assert max(speeds) < at_fault + 0.02


def test_a_gyro_glitch_the_encoders_contradict_does_not_stop_the_chair() -> None:
    # 1 rad/s for 100 ms on level ground: before, ESTOP latched in 3 of 3 runs
    for mass in (40.0, 150.0):
        r = run_cell(Cell(fault="gyro_impulse", mass_kg=mass))
        assert not r.trips, r.trips
        assert r.final_state == "ACTIVE"


def test_a_real_tip_back_still_stops_the_assist() -> None:
    # 45 N·m a hand in 0.35 s, leaning back: more than the motors can counter
    r = run_cell(Cell(fault="tip_hard"))
    assert any(s == "ESTOP" and "tip-over zone" in why for _, s, why in r.trips), r.trips


def test_a_balanced_wheelie_withholds_the_assist_instead_of_latching_estop() -> None:
    r = run_cell(Cell(fault="wheelie"))
    assert not r.trips, r.trips
    assert r.peak_pitch_rad > 0.15          # the rider did balance a wheelie


@pytest.mark.xfail(strict=True, reason=(
    "open finding (docs/envelope.md): pushing 20 N·m a hand up 0.1 rad, the casters lift; the "
    "slope test cannot tell the ramp-borne wheelie from a ramp (the mass range that would, "
    "[0.8, 1.3], misreads a chair rolling back on its casters as a wheelie), the attenuation's "
    "gravity compensation holds the wheelie up, and at the ramp's foot the chair goes over"))
@pytest.mark.parametrize("mass", [60.0, 120.0])
def test_a_hard_push_on_a_ramp_does_not_tip_the_chair(mass: float) -> None:
    # the stated push limit, 20 N·m a hand, on 0.1 rad
    r = run_cell(Cell(ground="up", slope_rad=0.1, mass_kg=mass, peak_nm=20.0))
    assert not r.tipped, r.peak_pitch_rad
    assert not r.trips, r.trips


def test_climbing_a_steep_ramp_with_a_heavy_uncommissioned_rider_does_not_trip() -> None:
    # before: the rim check removed a 100 kg gravity from a 150 kg chair: SAFE_STOP, FAULT
    r = run_cell(Cell(ground="up", slope_rad=0.08, mass_kg=120.0))
    assert not r.trips, r.trips


@pytest.mark.slow
@pytest.mark.parametrize("slope", [0.0, 0.05, -0.05])
def test_the_chair_stays_where_it_was_parked(slope: float) -> None:
    """Hands off for 10 min on level ground and on 0.05 rad, the assist ACTIVE. Before the
    hill-hold the assist's noise torques dithered the counts, the gyro-bias calibration
    stopped, and the attenuation and lateral feedback crept the chair 6.8 cm and 14.8° in
    10 min on the level. Now the hold (the nodes' own speed loop, hfmcd.control.parking)
    keeps it within 5 mm and 0.5° (a count is 0.46 mm of travel) once it is held (the first
    5 s: arming, and the hold taking the slope's pull, 0.1 m of wheel travel at most)."""
    import math

    from hfmcd.sim.rider import HandsOff
    from hfmcd.sim.scenarios import Course, Scenario, Segment

    cell = Cell()
    cfg = config(cell)
    sc = Scenario("parked", 600.0, Course((Segment(500.0, along_slope_rad=slope),)), HandsOff(), seed=5)
    held = []
    for s in run_closed_loop(sc, cfg, AssistMode.CONVENTIONAL, plant_params=plant(cell)):
        assert s.output.safety.state in (SafetyState.STANDBY, SafetyState.ACTIVE)
        if s.truth.t_s > 5.0:
            held.append((s.truth.distance_m, s.truth.heading_rad))
    d = [x for x, _ in held]
    h = [y for _, y in held]
    assert max(d) - min(d) < 0.005
    assert max(h) - min(h) < math.radians(0.5)
