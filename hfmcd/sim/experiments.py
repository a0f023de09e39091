"""Tailored closed-loop experiments behind the dissertation's claims (pure, L1).

Each experiment is a :class:`~hfmcd.sim.scenarios.Scenario` built for one claim (the rows of
``bench/accuracy.py`` and the closed-loop tests in ``tests/integration``), run through
:func:`hfmcd.sim.closedloop.run_closed_loop` and reduced to a few figures. Tests assert on
the figures with argued tolerances; the bench prints them beside the reference behaviour.
Nothing here reads a clock or does I/O; randomness comes from the scenario's seed.

Start-up. The safety state machine arms (ACTIVE) only after every node is fresh, the chair
stands still and the rims are neutral for ``safety.startup_s`` (1 s), and the assist then
soft-starts over 0.5 s. Every experiment therefore begins with the rider seated, hands off,
on level ground for :data:`HOLD_S` = 1.5 s (:func:`after_startup`). A chair cannot arm on a
slope in a rim-driven mode (holding it with the rims reads as a push, a helper's hold as a
disturbance the rims do not see), so slopes are reached from a level start, as a real ramp
is.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable
from typing import NamedTuple

import numpy as np

from hfmcd.core import CoreConfig
from hfmcd.sim.closedloop import LoopSample, TickHook, run_closed_loop
from hfmcd.sim.plant import PlantParameters
from hfmcd.sim.rider import HandsOff, RiderPattern, Sequence
from hfmcd.sim.scenarios import Course, Scenario, Segment
from hfmcd.sim.sensors import SensorParameters
from hfmcd.types import AssistMode, TickInput

#: Rider seated, hands off, level ground before any experiment: start-up (1 s) plus the
#: assist's soft start (0.5 s).
HOLD_S = 1.5


def after_startup(pattern: RiderPattern, start_s: float = HOLD_S) -> RiderPattern:
    """Hands off for ``start_s`` (the chair arms), then ``pattern`` on its own clock."""
    return Sequence(((0.0, HandsOff()), (start_s, pattern)))


def ramp_course(level_m: float, slope_rad: float, ramp_m: float = 60.0) -> Course:
    """``level_m`` of level ground, then a ramp (uphill positive), then level again."""
    return Course((Segment(level_m), Segment(ramp_m, along_slope_rad=slope_rad),
                   Segment(50.0)))


def camber_course(level_m: float, cross_rad: float, camber_m: float = 60.0) -> Course:
    """``level_m`` of level ground, then a cross slope (right side lower positive)."""
    return Course((Segment(level_m), Segment(camber_m, cross_slope_rad=cross_rad)))


# ------------------------------------------------------------------------------- faults

def gyro_fault(dt: float, *, impulse: tuple[float, float, float] | None = None,
               ramp: tuple[float, float, float] | None = None) -> TickHook:
    """A tick hook adding an error to the pitch gyro of every TickInput.

    impulse = (start_s, duration_s, rate_rad_s): the impulsive noise of fig. 3.11;
    ramp = (start_s, stop_s, rate_rad_s): a bias drifting linearly from 0 at start_s to
    rate_rad_s at stop_s and held there.
    """

    def added(t: float) -> float:
        e = 0.0
        if impulse is not None and impulse[0] <= t < impulse[0] + impulse[1]:
            e += impulse[2]
        if ramp is not None and t >= ramp[0]:
            e += ramp[2] * min(1.0, (t - ramp[0]) / (ramp[1] - ramp[0]))
        return e

    def hook(tick: int, ti: TickInput) -> TickInput:
        e = added(tick * dt)
        if e == 0.0:
            return ti
        return dataclasses.replace(ti, pitch_rate_rad_s=ti.pitch_rate_rad_s + e)

    return hook


# ------------------------------------------------------------------------------- traces

class Trace(NamedTuple):
    """One closed-loop run as arrays, one entry per control period (SI units).

    ``*_true`` from the simulation's truth, ``*_est`` from the core's estimate; torques
    are the core's commands and contributions per wheel.
    """

    t: np.ndarray
    state: np.ndarray              # SafetyState
    torque_l: np.ndarray
    torque_r: np.ndarray
    v_true: np.ndarray             # m/s
    v_est: np.ndarray
    w_l_true: np.ndarray           # wheel rates, rad/s
    w_r_true: np.ndarray
    w_l_est: np.ndarray
    w_r_est: np.ndarray
    phi_true: np.ndarray           # pitch, rad
    phi_est: np.ndarray
    phi_dot_true: np.ndarray
    heading_true: np.ndarray       # rad, left positive
    heading_est: np.ndarray
    distance: np.ndarray           # path distance s = r θ, m
    in_wheelie: np.ndarray
    along_slope: np.ndarray        # rad, under the chair along its heading
    d_theta_true: np.ndarray       # N·m, (3.7)
    gravity_theta: np.ndarray
    rolling_theta: np.ndarray
    situation: np.ndarray          # Situation
    slope_est: np.ndarray
    rim_l: np.ndarray              # rim torque as measured, N·m
    rim_r: np.ndarray
    rider_l: np.ndarray            # rider torque as applied (truth)
    rider_r: np.ndarray
    enc_l: np.ndarray              # raw 16-bit counts
    enc_r: np.ndarray
    gyro: np.ndarray               # pitch gyro as the core saw it
    sensorless_l: np.ndarray
    sensorless_r: np.ndarray
    attenuation: np.ndarray        # both wheels
    lateral: np.ndarray            # right − left
    tip_factor: np.ndarray


def collect(samples: Iterable[LoopSample]) -> Trace:
    """Arrays of a run (every period)."""
    rows = []
    for s in samples:
        ti, o, tr = s.tick_input, s.output, s.truth
        e, c = o.estimate, o.contributions
        rows.append((
            tr.t_s, o.safety.state, o.torque_l_nm, o.torque_r_nm, tr.speed_m_s,
            e.velocity_m_s, tr.theta_dot_l_rad_s, tr.theta_dot_r_rad_s, e.omega_l_rad_s,
            e.omega_r_rad_s, tr.pitch_rad, e.pitch_rad, tr.pitch_rate_rad_s, tr.heading_rad,
            e.heading_rad, tr.distance_m, tr.in_wheelie, tr.along_slope_rad, tr.d_theta_nm,
            tr.gravity_theta_nm, tr.rolling_theta_nm, e.situation, e.slope_rad,
            ti.rim_torque_l_nm, ti.rim_torque_r_nm, tr.rider_torque_l_nm, tr.rider_torque_r_nm,
            ti.encoder_count_l, ti.encoder_count_r, ti.pitch_rate_rad_s,
            c.sensorless_l_nm, c.sensorless_r_nm, c.attenuation_l_nm + c.attenuation_r_nm,
            c.lateral_r_nm - c.lateral_l_nm, c.tipover_factor))
    return Trace(*np.array(rows, dtype=float).T)


def run(scenario: Scenario, config: CoreConfig, mode: AssistMode, *,
        assist: bool = True, tick_hook: TickHook | None = None,
        plant_params: PlantParameters | None = None,
        sensor_params: SensorParameters | None = None) -> Trace:
    """The scenario in closed loop with the core, as a Trace."""
    return collect(run_closed_loop(scenario, config, mode, assist=assist, tick_hook=tick_hook,
                                   plant_params=plant_params, sensor_params=sensor_params))


def rms(x: np.ndarray) -> float:
    """Root mean square."""
    return math.sqrt(float(np.mean(np.square(x)))) if len(x) else math.nan


def window(tr: Trace, t0: float, t1: float) -> np.ndarray:
    """Mask of the samples with t0 <= t < t1."""
    return (tr.t >= t0) & (tr.t < t1)


__all__ = ["HOLD_S", "Trace", "after_startup", "camber_course", "collect", "gyro_fault",
           "ramp_course", "rms", "run", "window"]
_unused: Callable | None = None
