"""The rider envelope: one closed-loop run per cell (ground, rider, push, mode, fault).

Used by ``bench/envelope.py`` (the whole matrix, docs/envelope.md) and by the envelope tests
(tests/integration/test_rider_envelope.py), which run single cells. A cell is the core in
closed loop with the simulated chair (:func:`hfmcd.sim.closedloop.run_closed_loop`), which
models what the motor nodes do in each mode (DAMPING included). Faults act on what the core
receives (valid CRC and counter: the bus layer cannot see them).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hfmcd.core import CoreConfig  # noqa: E402
from hfmcd.params.mapping import core_config, default_params  # noqa: E402
from hfmcd.sim.closedloop import run_closed_loop  # noqa: E402
from hfmcd.sim.plant import PlantParameters  # noqa: E402
from hfmcd.sim.rider import OneHandStrokes, Overlay, PushStrokes, WheelieAction  # noqa: E402
from hfmcd.sim.scenarios import ARM_S, Course, Scenario, Segment  # noqa: E402
from hfmcd.types import AssistMode, MotorMode, SafetyState, TickInput  # noqa: E402

TRIP_STATES = (SafetyState.SAFE_STOP, SafetyState.FAULT, SafetyState.ESTOP)
FREEWHEEL_SLOPE_RAD = 0.02
FREEWHEEL_SPEED_M_S = 0.1
DETECT_LIMIT_S = 0.1        # fault tolerance time: detection within 100 ms of chair time


@dataclass(frozen=True)
class Cell:
    """One point of the envelope.

    ground: level | up | down | across | crest (level, then down) | foot (down, then level);
    slope_rad: the ramp's slope (magnitude); mass_kg: the rider; commissioned: the core
    runs with this rider's chair model (else the defaults); peak_nm: push per hand;
    hands: both | left | right; mode: conventional | sensorless | one_hand;
    fault: none | gyro_impulse | rim_bias_pos | rim_bias_neg | rim_stuck | rim_step |
    tip_back | wheelie.
    """

    ground: str = "level"
    slope_rad: float = 0.0
    mass_kg: float = 75.0
    commissioned: bool = False
    peak_nm: float = 12.0
    hands: str = "both"
    mode: str = "conventional"
    fault: str = "none"
    duration_s: float = 16.0
    fault_at_s: float = 8.0

    @property
    def label(self) -> str:
        g = self.ground if self.ground == "level" else f"{self.ground} {self.slope_rad:.2f}"
        c = "comm" if self.commissioned else "nominal"
        return (f"{g:<11} {self.mass_kg:>3.0f} kg {c:<7} {self.peak_nm:>4.0f} N·m {self.hands:<5} "
                f"{self.mode:<12} {self.fault}")


@dataclass
class CellResult:
    cell: Cell
    trips: list[tuple[float, str, str]]     # (t_s, state, reason) of every trip transition
    peak_speed_m_s: float
    peak_pitch_rad: float
    tipped: bool
    freewheel_on_slope_s: float
    detected_s: float | None                # delay from the fault's onset to its first trip
    final_state: str
    distance_m: float

    @property
    def tripped(self) -> bool:
        return bool(self.trips)


def course(cell: Cell) -> Course:
    s = cell.slope_rad
    if cell.ground == "level":
        return Course((Segment(200.0),))
    if cell.ground == "up":
        return Course((Segment(2.0), Segment(100.0, along_slope_rad=s)))
    if cell.ground == "down":
        return Course((Segment(0.6), Segment(100.0, along_slope_rad=-s)))
    if cell.ground == "across":
        return Course((Segment(2.0), Segment(100.0, cross_slope_rad=s)))
    if cell.ground == "crest":
        return Course((Segment(3.0), Segment(100.0, along_slope_rad=-s)))
    if cell.ground == "foot":     # from a ramp onto level ground: started on the ramp's flat top
        return Course((Segment(0.6), Segment(3.0, along_slope_rad=-s), Segment(100.0)))
    raise ValueError(f"unknown ground {cell.ground!r}")


def cruise_speed(cell: Cell) -> float:
    """The speed the rider means to hold: slower on slopes, as riders do."""
    if cell.ground in ("down", "crest", "foot"):
        return 0.6
    if cell.ground == "up":
        return 0.9
    return 1.1


def rider(cell: Cell):
    cruise = cruise_speed(cell)
    stop = cell.duration_s - 4.0
    downhill = cell.ground in ("down", "crest", "foot")
    if cell.hands == "both":
        lean = -0.08 if cell.ground == "up" else -0.05
        pushes = PushStrokes(peak_nm=cell.peak_nm, start_s=ARM_S + 0.5, stop_s=stop,
                             lean_rad=lean, cruise_m_s=cruise, variability=0.1, seed=7)
    else:
        pushes = OneHandStrokes(side=cell.hands, peak_nm=cell.peak_nm, rise_s=0.5, fall_s=0.4,
                                recovery_s=0.6, start_s=ARM_S + 0.5, stop_s=stop, cruise_m_s=cruise)
    parts = [pushes]
    if downhill:
        # hands ready to brake on the way down: grips when the chair runs faster than cruise
        parts = [PushStrokes(peak_nm=min(cell.peak_nm, 8.0), start_s=ARM_S, stop_s=ARM_S + 2.0,
                             cruise_m_s=0.5),
                 # grips sized to the ramp as a rider's are: the motors alone (30 N·m a
                 # wheel) cannot hold 150 kg on 0.14 rad
                 PushStrokes(peak_nm=12.0 + 150.0 * cell.slope_rad, push_s=0.6, recovery_s=0.6,
                             start_s=ARM_S + 4.0, stop_s=stop, lean_rad=0.0, braking=True,
                             cruise_m_s=cruise)]
    if cell.fault == "wheelie":
        parts = [WheelieAction(start_s=4.0, lift_s=0.5, hold_s=4.0, lower_s=1.5)]
    if cell.fault == "tip_hard":
        # beyond the push limit: 45 N·m a hand in 0.35 s, leaning back, a real tip-back
        parts = [PushStrokes(peak_nm=45.0, push_s=0.35, recovery_s=0.0, start_s=cell.fault_at_s,
                             stop_s=cell.fault_at_s + 0.3, lean_rad=0.15)]
    if cell.fault == "tip_back":
        # a hard, short jerk on both rims from rest, leaning back: the assist must not
        # carry the chair over (the stated push limit, 20 N·m a hand)
        parts = [PushStrokes(peak_nm=20.0, push_s=0.25, recovery_s=0.0, start_s=cell.fault_at_s,
                             stop_s=cell.fault_at_s + 0.2, lean_rad=0.15)]
    return Overlay(tuple(parts)) if len(parts) > 1 else parts[0]


def plant(cell: Cell) -> PlantParameters:
    return PlantParameters().for_rider(cell.mass_kg)


def config(cell: Cell) -> CoreConfig:
    """The daemon's configuration for the cell: calibrated (the simulated sensors' truth),
    with this rider's identified chair model where commissioned."""
    from hfmcd.sim.truth import with_simulated_calibration
    params = with_simulated_calibration(default_params())
    if cell.commissioned:
        m = plant(cell).nominal_chair_model()
        params = params.with_changes({"chair.J_theta": round(m.J_theta, 3),
                                     "chair.J_yaw": round(m.J_yaw, 3),
                                     "chair.J_phi": round(m.J_phi, 3),
                                     "chair.phi0_rad": round(m.phi0_rad, 4)})
    return core_config(params)


MODES = {"conventional": AssistMode.CONVENTIONAL, "sensorless": AssistMode.SENSORLESS,
         "one_hand": AssistMode.ONE_HAND}


def fault_hook(cell: Cell, dt: float):
    """What the lying sensor sends from ``fault_at_s`` on (valid CRC and counter)."""
    start = round(cell.fault_at_s / dt)
    f = cell.fault

    def hook(tick: int, ti: TickInput) -> TickInput:
        if tick < start:
            return ti
        if f == "gyro_impulse":
            if tick < start + round(0.1 / dt):
                return dataclasses.replace(ti, pitch_rate_rad_s=ti.pitch_rate_rad_s + 1.0)
            return ti
        if f == "rim_bias_pos":
            return dataclasses.replace(ti, rim_torque_l_nm=ti.rim_torque_l_nm + 40.0,
                               rim_torque_r_nm=ti.rim_torque_r_nm + 40.0)
        if f == "rim_bias_neg":
            return dataclasses.replace(ti, rim_torque_l_nm=ti.rim_torque_l_nm - 60.0,
                               rim_torque_r_nm=ti.rim_torque_r_nm - 60.0)
        if f == "rim_step":
            return dataclasses.replace(ti, rim_torque_r_nm=ti.rim_torque_r_nm + 25.0)
        if f == "rim_stuck":
            return dataclasses.replace(ti, rim_torque_l_nm=0.0)
        return ti

    return hook if f in ("gyro_impulse", "rim_bias_pos", "rim_bias_neg", "rim_step", "rim_stuck") else None


#: faults the core must detect (a trip with a reason), and those it must ride through
DETECTED_FAULTS = ("rim_bias_pos", "rim_bias_neg", "rim_step")
BENIGN_FAULTS = ("none", "gyro_impulse", "wheelie", "tip_back")


def scenario(cell: Cell) -> Scenario:
    return Scenario("envelope", cell.duration_s, course(cell), rider(cell), seed=11)


def run_cell(cell: Cell) -> CellResult:
    cfg = config(cell)
    dt = cfg.dt
    p = plant(cell)
    phi0 = p.nominal_chair_model().phi0_rad
    trips: list[tuple[float, str, str]] = []
    peak_v = peak_phi = 0.0
    tipped = False
    freewheel = 0.0
    distance = 0.0
    final = "STANDBY"
    armed_once = False
    for s in run_closed_loop(scenario(cell), cfg, MODES[cell.mode], plant_params=p,
                             tick_hook=fault_hook(cell, dt)):
        out, tr = s.output, s.truth
        d = out.safety
        if d.state == SafetyState.ACTIVE:
            armed_once = True
        if d.transition and d.state in TRIP_STATES:
            trips.append((round(tr.t_s, 3), d.state.name, d.reason))
        peak_v = max(peak_v, abs(tr.speed_m_s))
        peak_phi = max(peak_phi, tr.pitch_rad)
        if tr.pitch_rad > phi0 + 0.02 or tr.contact.name == "ANTI_TIP":
            tipped = True
        slope = math.hypot(tr.along_slope_rad, tr.cross_slope_rad)
        if (out.motor_mode == MotorMode.DISABLED and armed_once and slope > FREEWHEEL_SLOPE_RAD
                and abs(tr.speed_m_s) > FREEWHEEL_SPEED_M_S):
            freewheel += dt
        distance += abs(tr.speed_m_s) * dt
        final = d.state.name
    detected = None
    if cell.fault in DETECTED_FAULTS:
        after = [t for t, _, _ in trips if t >= cell.fault_at_s]
        detected = (after[0] - cell.fault_at_s) if after else math.inf
    return CellResult(cell, trips, peak_v, peak_phi, tipped, freewheel, detected, final, distance)


def verdict(r: CellResult) -> list[str]:
    """What is wrong with a cell's result (empty: the cell passes)."""
    bad = []
    c = r.cell
    if c.fault in BENIGN_FAULTS and r.tripped:
        bad.append("false trip: " + "; ".join(f"{t:.2f} s {s}: {why}" for t, s, why in r.trips))
    if r.freewheel_on_slope_s > 0.0:
        bad.append(f"free-wheeling {r.freewheel_on_slope_s:.2f} s on a slope")
    if c.fault in DETECTED_FAULTS and not (r.detected_s is not None and r.detected_s <= DETECT_LIMIT_S):
        bad.append(f"fault detected after {r.detected_s} s (limit {DETECT_LIMIT_S} s)")
    if r.tipped and c.fault not in ("wheelie", "tip_hard"):
        bad.append(f"tipped (peak pitch {r.peak_pitch_rad:.3f} rad)")
    if c.fault == "tip_hard" and not any("tip-over" in why for _, _, why in r.trips):
        bad.append("a real tip-back was not stopped (no tip-over trip)")
    return bad
