"""Cells of the rider envelope (bench/envelope_cells.py) that the chair must pass.

Each was a failure on the code before the rim witness and the holding reactions: a heavy
rider's push tripped the rim check (the check removed a 100 kg gravity and inertia), both
rims lying +40 N·m drove both motors to the torque limit for 0.5 s, and every stop ended with
the chair free to roll (DISABLED in FAULT, a free-wheeling harness in DAMPING).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from envelope_cells import (DETECT_LIMIT_S, Cell, config, plant, run_cell,  # noqa: E402
                            scenario, verdict)

from hfmcd.sim.closedloop import run_closed_loop  # noqa: E402
from hfmcd.types import AssistMode, MotorMode, SafetyState, TickInput  # noqa: E402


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


def _nan_accel_from(at_s: float, dt: float):
    start = round(at_s / dt)

    def hook(tick: int, ti: TickInput) -> TickInput:
        return ti if tick < start else dataclasses.replace(ti, accel_x_m_s2=math.nan)
    return hook


def test_a_fault_on_a_downhill_damps_and_holds_the_chair() -> None:
    # 120 kg rolling down 0.12 rad; a non-finite input (a FAULT in any state) at 6 s. Before,
    # FAULT sent DISABLED: the chair free-wheeled. Now the motor nodes damp (their own speed
    # loop, modelled by the harness) and the chair comes to rest on the ramp.
    cell = Cell(ground="down", slope_rad=0.12, mass_kg=120.0, commissioned=True)
    cfg = config(cell)
    modes, speeds = [], []
    for s in run_closed_loop(scenario(cell), cfg, AssistMode.CONVENTIONAL, plant_params=plant(cell),
                             duration_s=12.0, tick_hook=_nan_accel_from(6.0, cfg.dt)):
        if s.truth.t_s > 6.05:
            assert s.output.safety.state == SafetyState.FAULT
            modes.append(s.output.motor_mode)
            speeds.append(abs(s.truth.speed_m_s))
    assert set(modes) == {MotorMode.DAMPING}
    assert speeds[-1] < 0.05, speeds[-1]          # at rest on the ramp, held
    assert max(speeds) < 1.2                      # never ran away
