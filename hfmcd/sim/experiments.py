"""Tailored closed-loop experiments behind the dissertation's claims (pure, L1).

Each experiment is a :class:`~hfmcd.sim.scenarios.Scenario` built for one claim (a row of
``bench/accuracy.py`` and a closed-loop test in ``tests/integration``), run through
:func:`hfmcd.sim.closedloop.run_closed_loop` with the core and reduced to a few figures. The
tests assert on the figures with argued tolerances; the bench prints them beside the
reference behaviour. Nothing here reads a clock or does I/O; randomness comes from each
scenario's seed, so every figure is reproducible bit for bit.

Start-up. The safety state machine arms (ACTIVE) only after every node is fresh, the chair
stands still and the rims are neutral for ``safety.startup_s`` (1 s), and the assist then
soft-starts over 0.5 s. Every experiment therefore begins with the rider seated, hands off,
on level ground for :data:`HOLD_S` = 1.5 s (:func:`after_startup`). A chair cannot arm on a
slope in a rim-driven mode (holding it with the rims reads as a push; a helper's hold is a
disturbance the rims do not see and trips the rim-against-observer check), so slopes are
reached from a level start, as a real ramp is.

docs/accuracy.md describes every experiment, its reference behaviour and the figures.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import numpy as np
import scipy.signal

from hfmcd.control import SensorlessAssist
from hfmcd.control.metrics import assist_metrics, closed_loop_tf, is_stable
from hfmcd.core import CoreConfig, build_core
from hfmcd.errors import ParameterError
from hfmcd.estimation import DisturbanceObserver, Situation
from hfmcd.params.mapping import core_config, default_params
from hfmcd.sim.closedloop import LoopSample, TickHook, run_closed_loop
from hfmcd.sim.plant import PlantParameters
from hfmcd.sim.rider import (HandsOff, OneHandStrokes, Overlay, PushStrokes, RiderPattern,
                             Sequence, SteadyPush, WheelieAction)
from hfmcd.sim.scenarios import Course, Scenario, Segment, level_course
from hfmcd.sim.sensors import SensorParameters
from hfmcd.sim.truth import with_simulated_calibration
from hfmcd.sim.simulation import ChairSimulation
from hfmcd.types import GRAVITY_M_S2, AssistMode, OperatorRequest, SafetyState, TickInput

#: Rider seated, hands off, level ground before any experiment: start-up (1 s) plus the
#: assist's soft start (0.5 s).
HOLD_S = 1.5

#: The ramps and the camber: 1:20 (0.05 rad, 2.9°), as the shipped scenarios.
SLOPE_RAD = 0.05


# =============================================================================== building

def config(changes: Mapping[str, Any] | None = None) -> CoreConfig:
    """The CoreConfig of the default parameters with ``changes`` (validated by the schema),
    calibrated as the simulated chair is (:mod:`hfmcd.sim.truth`). The hill-hold is off:
    these runs reproduce the dissertation's controllers, whose figures (a roll-back of
    r d/(B + B_d), fig. 4.9) have none; ``{"assist.hill_hold": True}`` puts it back."""
    base = with_simulated_calibration(default_params()).with_changes({"assist.hill_hold": False})
    return core_config(base.with_changes(dict(changes or {})))


def after_startup(pattern: RiderPattern, start_s: float = HOLD_S) -> RiderPattern:
    """Hands off for ``start_s`` (the chair arms), then ``pattern`` on its own clock."""
    return Sequence(((0.0, HandsOff()), (start_s, pattern)))


def ramp_course(level_m: float, slope_rad: float = SLOPE_RAD, ramp_m: float = 60.0) -> Course:
    """``level_m`` of level ground, then a ramp (uphill positive), then level again."""
    return Course((Segment(level_m), Segment(ramp_m, along_slope_rad=slope_rad),
                   Segment(50.0)))


def camber_course(level_m: float, cross_rad: float = SLOPE_RAD, camber_m: float = 60.0
                  ) -> Course:
    """``level_m`` of level ground, then a cross slope (right side lower positive)."""
    return Course((Segment(level_m), Segment(camber_m, cross_slope_rad=cross_rad)))


def light_strokes(peak_nm: float, stop_s: float, push_s: float = 0.6,
                  recovery_s: float = 0.6) -> PushStrokes:
    """Both rims, the rider leaning forward into each push (fig. 5.14's pattern, lighter)."""
    return PushStrokes(peak_nm=peak_nm, push_s=push_s, recovery_s=recovery_s, lean_rad=-0.08,
                       stop_s=stop_s)


def gyro_fault(dt: float, *, impulse: tuple[float, float, float] | None = None,
               ramp: tuple[float, float, float] | None = None) -> TickHook:
    """A tick hook adding an error to the pitch gyro the core sees.

    impulse = (start_s, duration_s, rate_rad_s): the impulsive noise of fig. 3.11;
    ramp = (start_s, stop_s, rate_rad_s): a bias drifting linearly from 0 at start_s to
    rate_rad_s at stop_s, held there afterwards.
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
        return ti if e == 0.0 else dataclasses.replace(ti, pitch_rate_rad_s=ti.pitch_rate_rad_s + e)

    return hook


def switch_mode(dt: float, at_s: float, mode: AssistMode) -> TickHook:
    """A tick hook: the operator selects ``mode`` at ``at_s`` (and keeps it)."""
    request = OperatorRequest(assist_mode=mode)

    def hook(tick: int, ti: TickInput) -> TickInput:
        return dataclasses.replace(ti, request=request) if tick * dt >= at_s else ti

    return hook


# ================================================================================ traces

class Trace(NamedTuple):
    """One closed-loop run as arrays, one entry per control period (SI units).

    ``*_true`` from the simulation's truth, ``*_est`` from the core's estimate; torques
    are the core's commands per wheel and the contributions named.
    """

    t: np.ndarray
    state: np.ndarray              # SafetyState
    torque_l: np.ndarray           # commanded, N·m
    torque_r: np.ndarray
    v_true: np.ndarray             # m/s
    v_est: np.ndarray
    w_l_true: np.ndarray           # wheel rates, rad/s
    w_r_true: np.ndarray
    w_l_est: np.ndarray            # per-wheel ground speed (appendix B observer − φ̇̂)
    w_r_est: np.ndarray
    phi_true: np.ndarray           # pitch, rad
    phi_est: np.ndarray
    heading_true: np.ndarray       # rad, left positive
    distance: np.ndarray           # path distance s = r θ, m
    in_wheelie: np.ndarray
    along_slope: np.ndarray        # rad, under the chair along its heading
    gravity_theta: np.ndarray      # N·m on θ (truth)
    rolling_theta: np.ndarray
    situation: np.ndarray          # Situation
    rider_l: np.ndarray            # rider torque as applied, N·m
    rider_r: np.ndarray
    enc_l: np.ndarray              # raw 16-bit counts
    enc_r: np.ndarray
    gyro: np.ndarray               # pitch gyro as the core saw it, rad/s
    onehand_r: np.ndarray          # the one-hand balancing torque on the right wheel
    rim_l: np.ndarray              # rim torque as measured
    rim_r: np.ndarray
    tip_factor: np.ndarray         # α/α_max of (4.7)


def collect(samples: Iterable[LoopSample]) -> Trace:
    """Arrays of a run (every period)."""
    rows = []
    for s in samples:
        ti, o, tr = s.tick_input, s.output, s.truth
        e = o.estimate
        c = o.contributions
        rows.append((
            tr.t_s, o.safety.state, o.torque_l_nm, o.torque_r_nm, tr.speed_m_s,
            e.velocity_m_s, tr.theta_dot_l_rad_s, tr.theta_dot_r_rad_s, e.omega_l_rad_s,
            e.omega_r_rad_s, tr.pitch_rad, e.pitch_rad, tr.heading_rad, tr.distance_m,
            tr.in_wheelie, tr.along_slope_rad, tr.gravity_theta_nm, tr.rolling_theta_nm,
            e.situation, tr.rider_torque_l_nm, tr.rider_torque_r_nm, ti.encoder_count_l,
            ti.encoder_count_r, ti.pitch_rate_rad_s, c.onehand_r_nm, ti.rim_torque_l_nm,
            ti.rim_torque_r_nm, c.tipover_factor))
    return Trace(*np.array(rows, dtype=float).T)


def run(scenario: Scenario, cfg: CoreConfig, mode: AssistMode, *, assist: bool = True,
        tick_hook: TickHook | None = None, plant_params: PlantParameters | None = None,
        sensor_params: SensorParameters | None = None) -> Trace:
    """The scenario in closed loop with the core, as a Trace."""
    return collect(run_closed_loop(scenario, cfg, mode, assist=assist, tick_hook=tick_hook,
                                   plant_params=plant_params, sensor_params=sensor_params))


def rms(x: np.ndarray) -> float:
    """Root mean square (NaN for no samples)."""
    return math.sqrt(float(np.mean(np.square(x)))) if len(x) else math.nan


def window(tr: Trace, t0: float, t1: float) -> np.ndarray:
    """Mask of the samples with t0 <= t < t1."""
    return (tr.t >= t0) & (tr.t < t1)


def unwrap_counts(counts: np.ndarray) -> np.ndarray:
    """16-bit wrapping counts to a continuous count (each step taken as the shortest)."""
    c = counts.astype(np.int64)
    steps = (np.diff(c) + 32768) % 65536 - 32768
    return np.concatenate(([c[0]], c[0] + np.cumsum(steps))).astype(float)


def ever(tr: Trace, state: SafetyState) -> bool:
    """True when the safety state machine was ever in ``state``."""
    return bool(np.any(tr.state == int(state)))


# =========================================================== chapter 3: the observer

class LowSpeedVelocity(NamedTuple):
    """Velocity estimates at 0.05–0.3 m/s against the truth (fig. 3.10), m/s RMS."""

    counts_per_rev: int
    samples: int
    observer_rms_m_s: float        # operational observer, r θ̇̂
    speed_observer_rms_m_s: float  # mean of the per-wheel appendix B observers
    fd1_rms_m_s: float             # one-period difference of the mean encoder count
    fd10_rms_m_s: float            # ten-period difference


def low_speed_velocity(counts_per_rev: int = 256, seed: int = 8) -> LowSpeedVelocity:
    """Four light strokes on level ground, then a coast to rest, CONVENTIONAL assist.

    The encoder of the simulator and of the core's chair model both have
    ``counts_per_rev``; the observer's R_enc is its quantisation variance. Samples are
    those whose true speed lies in 0.05–0.3 m/s.
    """
    cfg = config({"chair.encoder_counts_per_rev": counts_per_rev})
    sc = Scenario("low-speed", 20.0, level_course(), after_startup(light_strokes(5.0, 4.0)),
                  seed=seed)
    tr = run(sc, cfg, AssistMode.CONVENTIONAL,
             sensor_params=SensorParameters(encoder_counts_per_rev=counts_per_rev))
    r = cfg.chair.wheel_radius_m
    q = 2.0 * math.pi / counts_per_rev
    mean_count = 0.5 * (unwrap_counts(tr.enc_l) + unwrap_counts(tr.enc_r))
    fd1 = np.concatenate(([0.0], np.diff(mean_count))) * q * r / cfg.dt
    fd10 = np.concatenate((np.zeros(10), mean_count[10:] - mean_count[:-10])) * q * r / (10 * cfg.dt)
    sel = (tr.v_true > 0.05) & (tr.v_true < 0.3)
    wheel = 0.5 * (tr.w_l_est + tr.w_r_est) * r
    err = lambda x: rms((x - tr.v_true)[sel])              # noqa: E731
    return LowSpeedVelocity(counts_per_rev, int(sel.sum()), err(tr.v_est), err(wheel),
                            err(fd1), err(fd10))


IMPULSE = (0.05, 2.0)       # fig. 3.11: 2 rad/s for 50 ms, 0.1 rad (5.7°) of integrated error
RECOVERY_BAND_RAD = math.radians(0.5)


class GyroImpulse(NamedTuple):
    """The observer after an impulse on the gyro (figs. 3.11, 3.12)."""

    situation: str
    impulse_rad: float             # the impulse's integral
    recovery_s: float              # from the impulse to the last sample outside ±0.5°
    peak_error_rad: float
    integration_error_rad: float   # |∫ gyro − φ| at the end of the window: never recovers
    estop: bool                    # the safety state machine's reaction (tip-over zone)


def _impulse_scenario(situation: str) -> tuple[Scenario, float]:
    if situation == "level":
        return Scenario("impulse-level", 8.0, level_course(), HandsOff(), seed=9), 4.5
    if situation == "slope":      # climbing the ramp (on it from about 4 s)
        return (Scenario("impulse-slope", 12.0, ramp_course(1.0),
                         after_startup(light_strokes(10.0, 4.0)), seed=9), 8.5)
    if situation == "wheelie":    # balanced from 3 s to 7 s
        return (Scenario("impulse-wheelie", 8.0, level_course(),
                         after_startup(WheelieAction(start_s=0.5, lift_s=0.5, hold_s=5.0,
                                                     lower_s=1.0)), seed=9), 4.0)
    raise ParameterError("situation", situation, "must be 'level', 'slope' or 'wheelie'")


def gyro_impulse(situation: str, window_s: float = 3.0) -> GyroImpulse:
    """2 rad/s for 50 ms added to the pitch gyro, chair at rest / climbing / in a wheelie.

    Scored over ``window_s`` from the impulse (the wheelie is still held at its end).
    """
    cfg = config()
    sc, t0 = _impulse_scenario(situation)
    duration, rate = IMPULSE
    tr = run(sc, cfg, AssistMode.CONVENTIONAL,
             tick_hook=gyro_fault(cfg.dt, impulse=(t0, duration, rate)))
    w = window(tr, t0, t0 + window_s)
    err = np.abs(tr.phi_est - tr.phi_true)
    outside = np.flatnonzero(w & (err > RECOVERY_BAND_RAD))
    recovery = float(tr.t[outside[-1]] + cfg.dt - t0) if len(outside) else 0.0
    integrated = tr.phi_true[0] + np.cumsum(tr.gyro) * cfg.dt
    end = np.flatnonzero(w)[-1]
    return GyroImpulse(situation, duration * rate, recovery, float(err[w].max()),
                       float(abs(integrated[end] - tr.phi_true[end])),
                       ever(tr, SafetyState.ESTOP))


class GyroDrift(NamedTuple):
    """Pitch under a gyro bias drifting 0 → ``drift_rad_s`` over ``duration_s``, moving."""

    drift_rad_s: float
    duration_s: float
    peak_error_rad: float          # max |φ̂ − φ| over the drift
    closed_form_rad: float         # the observer's steady response to the final added bias
    integration_error_rad: float   # ∫ gyro − φ at the end


def observer_bias_response(cfg: CoreConfig) -> np.ndarray:
    """x̂ − x per rad/s of constant gyro bias: (I − M)⁻¹ L [0, 1, 0]ᵀ, M = (I − LC) A_d."""
    obs = build_core(cfg).observer
    m = (np.eye(6) - obs.L @ obs.C) @ obs.A_d
    return np.linalg.solve(np.eye(6) - m, obs.L[:, 1])


def gyro_bias_drift(drift_rad_s: float = 0.02, duration_s: float = 60.0) -> GyroDrift:
    """Light strokes all along (the chair never stands still, so the core's standstill
    bias calibration cannot follow the drift: the observer alone must hold φ̂)."""
    cfg = config()
    start = HOLD_S + 0.5
    stop = start + duration_s
    sc = Scenario("gyro-drift", stop, level_course(),
                  after_startup(light_strokes(4.0, math.inf, recovery_s=1.4)), seed=12)
    tr = run(sc, cfg, AssistMode.CONVENTIONAL,
             tick_hook=gyro_fault(cfg.dt, ramp=(start, stop, drift_rad_s)))
    w = tr.t >= start
    integrated = tr.phi_true[0] + np.cumsum(tr.gyro) * cfg.dt
    return GyroDrift(drift_rad_s, duration_s, float(np.abs(tr.phi_est - tr.phi_true)[w].max()),
                     float(abs(observer_bias_response(cfg)[3] * drift_rad_s)),
                     float(abs(integrated[-1] - tr.phi_true[-1])))


class Classification(NamedTuple):
    """§3.4.4 / fig. 3.14: the core's situation against the truth, after settling."""

    name: str
    scored: int                    # samples scored
    of_interest: int               # of which in the situation the run is about
    accuracy: float                # fraction right


SETTLE_S = 1.5    # observer 0.25 s + classifier filter 0.5 s + candidate hold 0.5 s, rounded up


def classification(tr: Trace, name: str, want: Situation) -> Classification:
    """Truth: WHEELIE while the casters are up, else SLOPE where |slope| > 0.03 rad, else
    LEVEL. Scored from HOLD_S on, leaving out SETTLE_S after every change of the truth."""
    truth = np.where(tr.in_wheelie > 0, Situation.WHEELIE,
                     np.where(np.abs(tr.along_slope) > 0.03, Situation.SLOPE, Situation.LEVEL))
    scored = tr.t >= HOLD_S
    for k in np.flatnonzero(np.diff(truth) != 0):
        scored &= ~window(tr, tr.t[k], tr.t[k] + SETTLE_S)
    right = tr.situation[scored] == truth[scored]
    return Classification(name, int(scored.sum()), int((truth[scored] == want).sum()),
                          float(np.mean(right)) if scored.any() else math.nan)


def wheelie_trace() -> Trace:
    """A wheelie balanced for 4 s on level ground (CONVENTIONAL), lowered, then at rest."""
    sc = Scenario("wheelie", 11.0, level_course(),
                  after_startup(WheelieAction(start_s=0.5, lift_s=0.5, hold_s=4.0,
                                              lower_s=1.5)), seed=13)
    return run(sc, config(), AssistMode.CONVENTIONAL)


# ========================================================== chapter 4: the controllers

class Rollback(NamedTuple):
    """Forward attenuation on an uphill with no rider torque (fig. 4.9, (4.1)).

    With the nominal model at rest, J θ̈ + B θ̇ = d_θ − B_d θ̇ at low frequency, so the
    chair rolls back at θ̇ = d_θ/(B + B_d), d_θ = −m g r sin α + rolling resistance (both
    wheels, referred to the mean wheel angle; B = ChairModel.B_theta, B_d the
    attenuation's). Speeds in m/s (r θ̇), backward negative.
    """

    attenuation: bool
    B_d: float
    rollback_m_s: float            # mean over the last window (the steady roll-back)
    gravity_ref_m_s: float         # r (−m g r sin α)/(B + B_d): gravity alone
    disturbance_ref_m_s: float     # r (gravity + rolling)/(B + B_d), from the truth
    fastest_m_s: float             # most negative speed on the ramp
    downhill_stop: bool            # a SAFE_STOP happened (downhill overspeed)


def rollback_trace(attenuation: bool = True, duration_s: float = 68.0) -> Trace:
    """Four strokes up onto a 1:20 ramp, then hands off for the rest of the run."""
    cfg = config({"attenuation.enabled": attenuation})
    sc = Scenario("rollback", duration_s, ramp_course(1.0, ramp_m=40.0),
                  after_startup(light_strokes(10.0, 4.0)), seed=5)
    return run(sc, cfg, AssistMode.CONVENTIONAL)


def rollback(tr: Trace, attenuation: bool = True, window_s: float = 8.0) -> Rollback:
    """Figures of a rollback_trace: the last ``window_s`` is the steady roll-back."""
    cfg = config()
    B = cfg.chair.B_theta
    B_d = cfg.attenuation.B_d if attenuation else 0.0
    r = cfg.chair.wheel_radius_m
    w = tr.t >= tr.t[-1] - window_s
    on_ramp = np.abs(tr.along_slope) > 0.9 * SLOPE_RAD
    mass = cfg.situation.mass_kg
    grav = -mass * GRAVITY_M_S2 * r * math.sin(SLOPE_RAD)
    dist = float(np.mean(tr.gravity_theta[w] + tr.rolling_theta[w]))
    return Rollback(attenuation, B_d, float(np.mean(tr.v_true[w])), r * grav / (B + B_d),
                    r * dist / (B + B_d), float(tr.v_true[on_ramp].min()),
                    ever(tr, SafetyState.SAFE_STOP))


class ModeSwitch(NamedTuple):
    """The operator switches CONVENTIONAL → ONE_HAND while the chair coasts, hands off."""

    speed_m_s: float               # at the switch
    torque_before_nm: float        # both wheels, mean over the 0.1 s before
    largest_change_nm: float       # largest |τ − torque_before| in the 0.5 s after
    speed_lost_m_s: float          # speed at the switch less speed 0.5 s later


def mode_switch(at_s: float = 5.0) -> ModeSwitch:
    """Two strokes on level ground, coasting at ~0.8 m/s, the switch at ``at_s``."""
    cfg = config()
    sc = Scenario("mode-switch", at_s + 1.0, level_course(),
                  after_startup(light_strokes(8.0, 2.0)), seed=3)
    tr = run(sc, cfg, AssistMode.CONVENTIONAL,
             tick_hook=switch_mode(cfg.dt, at_s, AssistMode.ONE_HAND))
    total = tr.torque_l + tr.torque_r
    k = int(np.searchsorted(tr.t, at_s))
    before = float(total[window(tr, at_s - 0.1, at_s)].mean())
    after = window(tr, at_s, at_s + 0.5)
    k1 = int(np.searchsorted(tr.t, at_s + 0.5))
    return ModeSwitch(float(tr.v_true[k]), before, float(np.abs(total[after] - before).max()),
                      float(tr.v_true[k] - tr.v_true[k1]))


class TipOver(NamedTuple):
    """A hard push on a 1:20 ramp with and without tip-over protection (fig. 4.11)."""

    push_nm: float                 # peak rim torque per hand
    protected: bool
    peak_pitch_rad: float          # truth; φ0 = 0.20 rad is the balance point
    wheelie_s: float               # casters off the ground
    estop: bool                    # the tip-over zone interlock fired
    min_assist_factor: float       # lowest α/α_max of (4.7)


def tipover(push_nm: float = 12.0, protected: bool = True) -> TipOver:
    """Two light strokes onto the ramp, then one hard push (0.5 s half sine, the rider
    leaning forward 0.1 rad at its peak) on the ramp."""
    cfg = config({"tipover.enabled": protected})
    rider = after_startup(Sequence((
        (0.0, light_strokes(7.0, 2.0)),
        (4.0, PushStrokes(peak_nm=push_nm, push_s=0.5, recovery_s=0.5, stop_s=0.5)))))
    sc = Scenario("tipover", 8.5, ramp_course(0.5), rider, seed=7)
    tr = run(sc, cfg, AssistMode.CONVENTIONAL)
    w = tr.t >= HOLD_S + 4.0
    return TipOver(push_nm, protected, float(tr.phi_true[w].max()),
                   float(tr.in_wheelie[w].sum() * cfg.dt), ever(tr, SafetyState.ESTOP),
                   float(tr.tip_factor[w].min()))


class Lateral(NamedTuple):
    """Heading on a 1:20 camber (right side lower), equal strokes (figs. 4.19–4.22)."""

    lateral_type: str
    heading_change_rad: float      # over ``distance_m`` from the camber's start
    distance_m: float
    safe_stop: bool


LATERAL_TYPES = {"none": 0, "force": 1, "position": 2}


def lateral(lateral_type: str, distance_m: float = 10.0) -> Lateral:
    """Four strokes on 2 m of level ground and onto the camber, then coasting across it.

    Heading change from where the camber is complete (2.25 m: the 0.5 m transition) to
    ``distance_m`` further on, or to where the chair stopped.
    """
    cfg = config({"lateral.type": LATERAL_TYPES[lateral_type]})
    sc = Scenario("camber", 18.0, camber_course(2.0),
                  after_startup(light_strokes(7.0, 4.0)), seed=6)
    tr = run(sc, cfg, AssistMode.CONVENTIONAL)
    k0 = int(np.searchsorted(tr.distance, 2.25))
    k1 = min(int(np.searchsorted(tr.distance, 2.25 + distance_m)), len(tr.t) - 1)
    return Lateral(lateral_type, float(tr.heading_true[k1] - tr.heading_true[k0]),
                   float(tr.distance[k1] - tr.distance[k0]), ever(tr, SafetyState.SAFE_STOP))


# ================================================== chapter 5: the sensorless assist

#: Table 5.1 (one-link arm, normalised to motor voltage): J 0.024, B 0.1, J_M 0.005,
#: B_M 0.001, A 1. On the chair's wheel (J = 4.6 kg·m², B = 0.5 N·m·s/rad) the same
#: ratios J_M/J, B_M/B, A/B give the same normalised dynamics, time scaled by
#: (J/B)/(0.024/0.1) = 38: this is "Table 5.1" on the chair.
TABLE_5_1 = {"J": 0.024, "B": 0.1, "J_M": 0.005, "B_M": 0.001, "A": 1.0}


def sensorless_design(design: str, J: float = 4.6, B: float = 0.5) -> dict[str, float]:
    """Parameter changes for a sensorless design: "default" or "table5.1" (scaled)."""
    if design == "default":
        return {}
    if design == "table5.1":
        t = TABLE_5_1
        return {"sensorless.J_M": t["J_M"] / t["J"] * J, "sensorless.B_M": t["B_M"] / t["B"] * B,
                "sensorless.A": t["A"] / t["B"] * B}
    raise ParameterError("design", design, "must be 'default' or 'table5.1'")


class SensorlessStrokes(NamedTuple):
    """The same strokes with and without the sensorless assist (figs. 5.9, 5.20)."""

    design: str
    dc_assist_ratio: float         # K'·B of (5.8) for the design on the real wheel
    peak_with_m_s: float
    peak_without_m_s: float
    mean_with_m_s: float           # over the strokes
    mean_without_m_s: float


def _sensorless_strokes_trace(changes: Mapping[str, Any], assist: bool) -> Trace:
    sc = Scenario("sensorless", 8.0, level_course(),
                  after_startup(PushStrokes(peak_nm=15.0, push_s=0.4, recovery_s=0.6,
                                            lean_rad=-0.08, stop_s=5.0)), seed=11)
    return run(sc, config(changes), AssistMode.SENSORLESS, assist=assist)


def sensorless_strokes(design: str = "default") -> SensorlessStrokes:
    """Five strokes of 15 N·m on level ground, SENSORLESS, the motors on and off (the core
    runs in both; ``assist=False`` never applies its torque)."""
    changes = sensorless_design(design)
    s = config(changes).sensorless
    m = assist_metrics(s.J_real_min, s.B_real_min, s.J_M, s.B_M, s.A)
    runs = [_sensorless_strokes_trace(changes, a) for a in (True, False)]
    w = [window(tr, HOLD_S, HOLD_S + 5.0) for tr in runs]
    return SensorlessStrokes(design, m.assist_ratio_dc, float(runs[0].v_true.max()),
                             float(runs[1].v_true.max()), float(runs[0].v_true[w[0]].mean()),
                             float(runs[1].v_true[w[1]].mean()))


LINEAR_PLANT = PlantParameters(rolling_coeff_wheel=0.0, rolling_coeff_caster=0.0)


class StoppingForce(NamedTuple):
    """(5.6) and the door ratio on the simulated chair: block-level loop with v_ref.

    The core passes no velocity reference to the assist (v_ref = 0: pure assist), so this
    row runs fig. 5.7 itself — per wheel the plant, ``DisturbanceObserver`` and
    ``SensorlessAssist`` with a reference — on the simulator without Coulomb rolling loss
    (the linear plant (5.3) of the analysis).
    """

    design: str
    stop_per_ref_measured: float   # rider torque to stop the wheel per rad/s of v_ref
    stop_per_ref_formula: float    # A B_M/(B_M + A)
    door_ratio_measured: float     # over B × free speed (the uncontrolled chair's)
    door_ratio_formula: float      # B_M (B + A)/(B (B_M + A))


def stopping_force(design: str = "default", v_ref_rad_s: float = 2.0) -> StoppingForce:
    """Run v_ref to a free speed ω₀ = A v_ref/(B + A), then a steady rider torque h; the
    loop is linear, so ω = ω₀ + K' h and the torque that stops the wheel is −ω₀/K'.

    J, B are the simulated wheel's (J_theta/2, B_theta/2 of the plant). Settling: τ_b' =
    J/(B + A) for ω₀, τ_l = J_M/B_M for K'; the push lasts 8 τ_l (the slow mode's
    coefficient in (5.9) is about −1, so e⁻⁸ = 3e-4 of K' h is left: three digits). Table
    5.1's τ_l is 192 s on the chair, so a design with τ_l > 20 s runs at 100 Hz (the
    observer's ω_c T = 0.5, the bound it allows). The push (per rim) is 30 % of the
    stopping torque the formulas predict: the wheel keeps its direction (a push along the
    motion would fade with the hand's speed) and v_imp stays inside its clamp, so the loop
    stays linear; its size does not enter the result.
    """
    changes = sensorless_design(design)
    s = config(changes).sensorless
    J, B = LINEAR_PLANT.J_theta / 2.0, LINEAR_PLANT.viscous_theta_nm_s_rad / 2.0
    tau_l = s.J_M / s.B_M
    if tau_l > 20.0:
        s = dataclasses.replace(s, dt=0.01)
    m = assist_metrics(J, B, s.J_M, s.B_M, s.A)
    push_nm = -0.3 * s.A * v_ref_rad_s / (B + s.A) / m.K_prime
    t_ref = 10.0 * J / (B + s.A) + 1.0
    t_push = t_ref + 8.0 * tau_l
    sc = Scenario("door", t_push, level_course(),
                  Sequence(((0.0, HandsOff()), (t_ref, SteadyPush(push_nm, ramp_s=0.2)))),
                  seed=14)
    dob = DisturbanceObserver(**s.observer_parameters())
    assist = SensorlessAssist(s)
    sim = ChairSimulation(sc, plant_params=LINEAR_PLANT, dt=s.dt,
                          substeps=max(2, math.ceil(s.dt / 0.0025)))
    st = [(dob.initial_state(), assist.initial_state()) for _ in range(2)]
    tq = [0.0, 0.0]
    omega0 = math.nan
    while not sim.done:
        x = sim.state
        rates = (x.theta_dot_l_rad_s, x.theta_dot_r_rad_s)
        applied = (sim.drive.applied_l_nm, sim.drive.applied_r_nm)
        v_ref = v_ref_rad_s * min(1.0, sim.t_s)
        for i in (0, 1):
            d_state, d_hat = dob.step(st[i][0], applied[i], rates[i])
            a_state, out = assist.step(st[i][1], d_hat, rates[i], v_ref)
            st[i] = (d_state, a_state)
            tq[i] = out.torque_nm
        if math.isnan(omega0) and sim.t_s >= t_ref:
            omega0 = 0.5 * sum(rates)
        sim.step(tq[0], tq[1])
    k_prime = (sim.state.theta_dot_rad_s - omega0) / push_nm
    stop = omega0 / k_prime              # |h| that brings ω to 0
    return StoppingForce(design, stop / v_ref_rad_s, m.stopping_force_ratio,
                         stop / (B * omega0), m.door_ratio)


class JerkPeak(NamedTuple):
    """Jerk after a smooth step of rider torque (5.10), (5.11), per wheel, (rad/s³)/(N·m)."""

    design: str
    rise_s: float                  # raised-cosine rise of the step
    assisted: float                # measured on the simulator, SENSORLESS through the core
    unassisted: float              # the same push with the motors off
    model_5_8: float               # (5.8) driven by the same push (ideal observer)
    model_observer: float          # the loop with the observer's filter ω_c/(s + ω_c)
    amplifier: float               # K'/(τ_b' s + 1): the same DC gain, no jerk shaping


JERK_SMOOTHING = 25     # samples (50 ms) of moving average before differentiating twice


def _jerk_peak(t: np.ndarray, omega: np.ndarray, torque: float) -> float:
    """Peak |d²ω/dt²| per N·m. The same 50 ms moving average is applied to the measured
    and to the model responses: the commands carry sensor noise (A times the speed
    estimate's), which a double difference at 2 ms would turn into the peak; 50 ms is a
    quarter of the push's rise, so it lowers the peak equally for all."""
    k = np.ones(JERK_SMOOTHING) / JERK_SMOOTHING
    smooth = np.convolve(omega, k, mode="valid")
    ts = np.convolve(t, k, mode="valid")
    jerk = np.gradient(np.gradient(smooth, ts), ts)
    return float(np.max(np.abs(jerk))) / abs(torque)


def jerk_step(design: str = "default", push_nm: float = 4.0, rise_s: float = 0.1
              ) -> JerkPeak:
    """A steady push per rim (4 N·m: the assisted total stays below the casters' lift) rising
    over ``rise_s`` (0.1 s, near the step of (5.10)–(5.11)) on the linear plant, SENSORLESS.

    The references are the continuous models driven by the same rider torque (the
    truth's), evaluated at the same samples (scipy.signal.lsim): (5.8); the amplifier
    K'/(τ_b' s + 1) with the same DC gain; 1/(Js + B) for the bare wheel.
    """
    changes = sensorless_design(design)
    cfg = config(changes)
    s = cfg.sensorless
    J, B = s.J_real_min, s.B_real_min
    sc = Scenario("jerk", HOLD_S + 1.5, level_course(),
                  after_startup(SteadyPush(push_nm, ramp_s=rise_s)), seed=15)
    runs = [run(sc, cfg, AssistMode.SENSORLESS, assist=a, plant_params=LINEAR_PLANT)
            for a in (True, False)]
    m = assist_metrics(J, B, s.J_M, s.B_M, s.A)
    tr = runs[0]
    w = tr.t >= HOLD_S - 0.1
    t = tr.t[w]
    u = tr.rider_l[w]
    models = (closed_loop_tf(J, B, s.J_M, s.B_M, s.A),
              closed_loop_tf(J, B, s.J_M, s.B_M, s.A, s.J_n, s.B_n, s.dob_cutoff_rad_s),
              ([m.K_prime], [m.tau_b_prime_s, 1.0]))
    ref = [_jerk_peak(t, scipy.signal.lsim((n, d), u, t - t[0])[1], push_nm) for n, d in models]
    meas = [_jerk_peak(t, x.w_l_true[w], push_nm) for x in runs]
    return JerkPeak(design, rise_s, meas[0], meas[1], *ref)


class ModellingError(NamedTuple):
    """One point of fig. 5.18: the observer's nominal J_n, B_n against the real wheel."""

    J_n: float
    B_n: float
    refused: str                   # the ParameterError's message, "" when built
    stable_model: bool             # the third-order loop with the observer filter, real J, B
    damping_ratio: float           # of its least damped pole (1: all poles real; < 0 unstable)
    peak_m_s: float                # the strokes of SensorlessStrokes, SENSORLESS
    mean_m_s: float                # over the strokes: the assist


def modelling_error(J_n_ratio: float, B_n_ratio: float) -> ModellingError:
    """J_n, B_n = ratio × the real per-wheel J, B (4.6 kg·m², 0.5 N·m·s/rad)."""
    base = config().sensorless
    J, B = base.J_real_min, base.B_real_min
    J_n, B_n = J_n_ratio * J, B_n_ratio * B
    wc = base.dob_cutoff_rad_s
    stable = is_stable(J, B, base.J_M, base.B_M, base.A, J_n, B_n, dob_cutoff_rad_s=wc)
    poles = np.roots(closed_loop_tf(J, B, base.J_M, base.B_M, base.A, J_n, B_n, wc)[1])
    zeta = float(min(-p.real / abs(p) for p in poles))
    changes = {"sensorless.J_n": J_n, "sensorless.B_n": B_n}
    try:
        config(changes)
    except ParameterError as exc:
        return ModellingError(J_n, B_n, str(exc), stable, zeta, math.nan, math.nan)
    tr = _sensorless_strokes_trace(changes, True)
    w = window(tr, HOLD_S, HOLD_S + 5.0)
    return ModellingError(J_n, B_n, "", stable, zeta, float(tr.v_true.max()),
                          float(tr.v_true[w].mean()))


# ===================================================== chapter 6: one-hand propulsion

class OneHand(NamedTuple):
    """The one-hand course of fig. 6.8: a turn with slow strokes, then straight."""

    mode: str
    turn_heading_rad: float        # heading when the straight strokes begin
    straight_drift_rad: float      # heading change along the straight
    straight_m: float              # distance of the straight
    latched_at_s: float            # first time K = 1 (NaN: never)


TURN_END_S = 6.0                  # pattern time: slow strokes until here, then the grip
STRAIGHT_S = (9.0, 17.0)          # pattern time of the jab strokes


def one_hand_scenario() -> Scenario:
    """Right hand only. One slow stroke (2 N·m, rate peak 3.1 N·m/s, far below τ̇_0 =
    20 N·m/s of (6.1): K stays 0, only the right wheel is assisted, the chair turns left);
    a braking grip on the right rim (rate peak 12.6 N·m/s) ends the turn near 90° (fig.
    6.8); strokes with a torque-rate jab (≈ 314 N·m/s: K latches at 1) drive straight."""
    pattern = Overlay((
        OneHandStrokes(side="right", peak_nm=2.0, rise_s=1.0, fall_s=0.5, stop_s=1.0),
        Sequence(((0.0, HandsOff()),
                  (TURN_END_S, PushStrokes(peak_nm=6.0, push_s=1.5, recovery_s=0.0,
                                           lean_rad=0.0, stop_s=1.5, braking=True,
                                           left_gain=0.0)))),
        OneHandStrokes(side="right", peak_nm=5.0, rise_s=0.4, fall_s=0.4, recovery_s=0.7,
                       jab_nm=8.0, jab_s=0.08, start_s=STRAIGHT_S[0], stop_s=STRAIGHT_S[1]),
    ))
    return Scenario("one-hand-course", HOLD_S + STRAIGHT_S[1] + 1.0, level_course(),
                    after_startup(pattern), seed=10)


def one_hand(mode: AssistMode = AssistMode.ONE_HAND, rim_noise_nm: float | None = None
             ) -> OneHand:
    """The course in ``mode``; ``rim_noise_nm`` replaces the rim sensors' noise (0.2 N·m)."""
    cfg = config()
    sensors = None if rim_noise_nm is None else SensorParameters(rim_torque_noise_nm=rim_noise_nm)
    tr = run(one_hand_scenario(), cfg, mode, sensor_params=sensors)
    k0 = int(np.searchsorted(tr.t, HOLD_S + STRAIGHT_S[0]))
    k1 = int(np.searchsorted(tr.t, HOLD_S + STRAIGHT_S[1])) - 1
    # K from the balancing torque: torque_p = −K (τ_p − τ_o)/2 (onehand.py), scaled by (4.7)
    diff = tr.rim_r - tr.rim_l
    ok = (np.abs(diff) > 1.0) & (tr.tip_factor > 0.5)
    K = np.full(len(tr.t), np.nan)
    K[ok] = -2.0 * tr.onehand_r[ok] / diff[ok] / tr.tip_factor[ok]
    latched = np.flatnonzero(K > 0.99)
    return OneHand(mode.name, float(tr.heading_true[k0]),
                   float(tr.heading_true[k1] - tr.heading_true[k0]),
                   float(tr.distance[k1] - tr.distance[k0]),
                   float(tr.t[latched[0]]) if len(latched) else math.nan)


# ================================================================= the observer at rest

def standstill_scenario(duration_s: float = 600.0) -> Scenario:
    """Rider seated, hands off, level ground, for ``duration_s``."""
    return Scenario("long-standstill", duration_s, level_course(), HandsOff(), seed=100)
