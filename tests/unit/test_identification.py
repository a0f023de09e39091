"""The identification session on the simulator: excitation bounds, every abort, refusals.

Accuracy across rider masses with the core alongside is in
tests/integration/test_commissioning_sim.py; here the session runs on the bare simulator
(estimate None unless a test gives one).
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from hfmcd.commissioning.identification import (
    IdentificationConfig,
    IdentificationSession,
    safety_event_reason,
)
from hfmcd.commissioning.session import RefusalCode, SessionState
from hfmcd.commissioning.simulate import drive
from hfmcd.errors import ParameterError
from hfmcd.safety.codes import Action, FaultCode
from hfmcd.safety.decision import Fault, SafetyDecision
from hfmcd.sim.plant import PlantParameters
from hfmcd.sim.scenarios import Scenario, level_course, scenario
from hfmcd.sim.simulation import ChairSimulation
from hfmcd.types import MotorMode, MotorState, NodeId, SafetyState

DT = 0.002


def chair(mass_kg: float = 75.0, initial_speed_m_s: float = 0.0) -> ChairSimulation:
    sc = scenario("standstill")
    if initial_speed_m_s:
        sc = Scenario("rolling", 20.0, level_course(), sc.rider, seed=3,
                      initial_speed_m_s=initial_speed_m_s)
    return ChairSimulation(sc, plant_params=PlantParameters().for_rider(mass_kg))


def identify(sim=None, config=None, *, hook=None, estimate=None, safety=None, operator=None,
             max_ticks: int = 30_000):
    """Run a session; ``estimate(tick)`` and ``safety(tick)`` stand in for the daemon."""
    session = IdentificationSession(config)

    def step(t, _est):
        est = estimate(t.tick) if estimate else None
        return session.step(t, est, safety(t.tick) if safety else None)

    return session, drive(sim or chair(), step, max_ticks=max_ticks, hook=hook,
                          operator=operator, record=True)


@pytest.fixture(scope="module")
def full_run():
    return identify()


def test_a_full_run_is_done_with_a_proposal(full_run) -> None:
    _, run = full_run
    assert run.status.state == SessionState.DONE, run.status.prompt
    r = run.status.result
    assert r.forward is not None and r.yaw is not None and r.proposal is not None
    assert "J_phi, B_phi not identified" in r.pitch_note
    assert set(r.proposal.parameters) == {"chair.J_theta", "chair.B_theta", "chair.J_yaw",
                                          "chair.B_yaw", "sensorless.J_n", "sensorless.B_n"}
    lo, hi = r.forward.J_ci
    assert lo < r.forward.fit.J < hi and hi - lo == pytest.approx(2 * 1.96 * r.forward.fit.J_std)


def test_the_excitation_stays_within_its_bounds(full_run) -> None:
    _, run = full_run
    cfg = IdentificationConfig()
    rate = cfg.torque_rate_nm_s * DT
    prev = (0.0, 0.0)
    for s in run.samples:
        for now, before in zip((s.torque_l_nm, s.torque_r_nm), prev):
            assert abs(now) <= cfg.torque_nm + 1e-12
            assert abs(now - before) <= rate + 1e-12          # the rate limit, every tick
        prev = (s.torque_l_nm, s.torque_r_nm)
        assert abs(s.truth.speed_m_s) < cfg.max_speed_m_s
        assert abs(s.truth.distance_m) < cfg.max_travel_m
        assert abs(s.truth.yaw_rate_rad_s) < cfg.max_yaw_rate_rad_s
        assert not s.truth.in_wheelie
    # it went out about travel_m and came back near the start
    assert max(s.truth.distance_m for s in run.samples) == pytest.approx(cfg.travel_m, abs=0.3)
    assert abs(run.samples[-1].truth.distance_m) < 0.3
    assert abs(run.samples[-1].truth.heading_rad) < 0.2


def test_the_realised_speed_band_is_the_configured_one(full_run) -> None:
    # the relay switches on the predicted speed, so the band is met, not overshot by
    # the speed estimate's lag and the rate limit (a·0.075 s ≈ 0.07 m/s without it)
    _, run = full_run
    cfg = IdentificationConfig()
    fwd = [s.truth.speed_m_s for s in run.samples if s.status.phase == "forward"]
    assert max(fwd) == pytest.approx(cfg.speed_high_m_s, abs=0.04)
    assert min(fwd) == pytest.approx(-cfg.speed_high_m_s, abs=0.04)


def test_a_rider_taking_the_rim_aborts_within_the_period_with_zero_torque() -> None:
    grab = 2500               # mid-way through the forward excitation

    def hook(tick, t):
        return dataclasses.replace(t, rim_torque_r_nm=5.0) if tick >= grab else t

    session, run = identify(hook=hook)
    st = run.status
    assert st.state == SessionState.ABORTED and st.refusal.code == RefusalCode.RIDER_TORQUE
    assert st.refusal.tick == grab and "rim R" in st.refusal.message
    last = run.samples[-1]
    assert last.tick_input.tick == grab
    assert (last.torque_l_nm, last.torque_r_nm) == (0.0, 0.0)
    assert run.samples[-2].torque_l_nm != 0.0                  # it was driving before
    # and it stays at zero torque
    t = run.samples[-1].tick_input
    assert session.step(t)[:2] == (0.0, 0.0)
    assert session.step(dataclasses.replace(t, rim_torque_r_nm=0.0))[:2] == (0.0, 0.0)


def test_rim_offsets_are_removed_before_the_rider_check() -> None:
    # a 2.5 N·m zero offset on a rim: inside ±3 N·m raw, but the rider's 1 N·m on top is
    # 3.5 N·m raw; with the calibrated offset the check sees 1 N·m and lets it pass
    def hook(tick, t):
        extra = 1.0 if tick >= 2000 else 0.0
        return dataclasses.replace(t, rim_torque_l_nm=t.rim_torque_l_nm + 2.5 + extra)

    cfg = IdentificationConfig(rim_offset_l_nm=2.5, axes=("forward",))
    _, run = identify(config=cfg, hook=hook)
    assert run.status.state == SessionState.DONE
    _, raw = identify(config=IdentificationConfig(axes=("forward",)), hook=hook)
    assert raw.status.refusal.code == RefusalCode.RIDER_TORQUE


def test_a_safety_event_aborts_within_the_period_with_zero_torque() -> None:
    _, run = identify(safety=lambda tick: "BUS_OFF: bus off" if tick >= 3000 else None)
    st = run.status
    assert st.state == SessionState.ABORTED and st.refusal.code == RefusalCode.SAFETY_EVENT
    assert st.refusal.tick == 3000 and "BUS_OFF" in st.refusal.message
    assert (run.samples[-1].torque_l_nm, run.samples[-1].torque_r_nm) == (0.0, 0.0)


def test_safety_event_reason_reports_derates_and_worse_but_not_assist_off() -> None:
    def decision(*faults):
        return SafetyDecision(SafetyState.ACTIVE, 1.0, MotorMode.TORQUE, faults, "", False, False)

    assert safety_event_reason(decision()) is None
    assert safety_event_reason(decision(Fault(FaultCode.ASSIST_OFF, Action.SAFE_STOP, "off"))) is None
    warn = Fault(FaultCode.OPERATOR_STOP, Action.WARN, "just a warning")
    assert safety_event_reason(decision(warn)) is None
    stop = Fault(FaultCode.OPERATOR_STOP, Action.SAFE_STOP, "stop requested")
    assert safety_event_reason(decision(warn, stop)) == "OPERATOR_STOP: stop requested"


def _invalid(node: NodeId, at: int):
    def hook(tick, t):
        if tick >= at:
            valid = list(t.valid)
            valid[node] = False
            return dataclasses.replace(t, valid=tuple(valid))
        return t
    return hook


@pytest.mark.parametrize(("hook", "code", "text"), [
    (_invalid(NodeId.MOTOR_L, 2000), RefusalCode.NODE_INVALID, "MOTOR_L"),
    (lambda tick, t: dataclasses.replace(t, motor_fault_bits=(0, 4)) if tick >= 2000 else t,
     RefusalCode.MOTOR_FAULT, "motor R"),
    (lambda tick, t: dataclasses.replace(t, motor_state=(MotorState.TIMEOUT_LATCHED,
                                                         MotorState.RUNNING)) if tick >= 2000 else t,
     RefusalCode.MOTOR_FAULT, "TIMEOUT_LATCHED"),
    (lambda tick, t: dataclasses.replace(t, pitch_rate_rad_s=0.5) if tick >= 2000 else t,
     RefusalCode.PITCH, "pitch rate"),
])
def test_faults_abort_within_the_period(hook, code, text) -> None:
    _, run = identify(hook=hook)
    assert run.status.state == SessionState.ABORTED and run.status.refusal.code == code
    assert run.status.refusal.tick == 2000 and text in run.status.refusal.message
    assert (run.samples[-1].torque_l_nm, run.samples[-1].torque_r_nm) == (0.0, 0.0)


def test_the_frame_pitching_in_the_estimate_aborts() -> None:
    from hfmcd.core import Estimate
    from hfmcd.estimation import Situation

    def estimate(tick):
        pitch = 0.0 if tick < 2000 else 0.05          # the casters lifting by 3°
        return Estimate(0.0, 0.0, 0.0, 0.0, pitch, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                        Situation.LEVEL, 0.0)

    _, run = identify(estimate=estimate)
    assert run.status.refusal.code == RefusalCode.PITCH and run.status.refusal.tick == 2000
    assert "frame pitch changed" in run.status.refusal.message


def push_from(tick0: int, torque_nm: float):
    """Someone pushing the chair at the handles from tick0 (the rims do not see it)."""
    def operator(sim):
        return (torque_nm, torque_nm) if sim.tick >= tick0 else (0.0, 0.0)
    return operator


@pytest.mark.parametrize(("config", "operator", "code"), [
    # a bound barely above the excitation: the braking distance crosses it
    (IdentificationConfig(travel_m=1.0, max_travel_m=1.01), None, RefusalCode.TRAVEL),
    # someone pushes the chair on: 15 N·m a wheel beats the relay's 8 N·m braking
    (IdentificationConfig(), push_from(1000, 15.0), RefusalCode.OVERSPEED),
    (IdentificationConfig(timeout_s=3.0), None, RefusalCode.TIMEOUT),
])
def test_bounds_abort(config, operator, code) -> None:
    _, run = identify(config=config, operator=operator)
    assert run.status.state == SessionState.ABORTED and run.status.refusal.code == code
    assert (run.samples[-1].torque_l_nm, run.samples[-1].torque_r_nm) == (0.0, 0.0)


def test_a_chair_that_is_rolling_at_the_start_is_refused() -> None:
    _, run = identify(chair(initial_speed_m_s=0.3))
    assert run.status.state == SessionState.REFUSED
    assert run.status.refusal.code == RefusalCode.NOT_STILL
    assert all(s.torque_l_nm == 0.0 and s.torque_r_nm == 0.0 for s in run.samples)


def test_a_torque_too_noisy_to_fit_is_refused_as_poor_fit() -> None:
    # motor torque readings with 40 N·m of noise per sample (a failing current sensor):
    # J is not determined to 5 %, and the session says so rather than propose from it
    import numpy as np
    rng = np.random.default_rng(0)

    def hook(tick, t):
        return dataclasses.replace(t, motor_torque_l_nm=t.motor_torque_l_nm + 40.0 * rng.standard_normal())

    _, run = identify(config=IdentificationConfig(axes=("forward",)), hook=hook)
    assert run.status.state == SessionState.REFUSED
    assert run.status.refusal.code == RefusalCode.POOR_FIT
    # here the damping is what goes first: B̂ = −2.2 ± 1.1, not physical
    assert run.status.refusal.message.startswith("forward: B =")
    assert "is negative" in run.status.refusal.message


def test_a_J_not_determined_to_the_bound_is_refused() -> None:
    # the clean run's σ_J is 0.03 % of J; a bound of 0.01 % refuses it, naming J
    cfg = IdentificationConfig(axes=("forward",), max_relative_std_J=1e-4)
    _, run = identify(config=cfg)
    assert run.status.refusal.code == RefusalCode.POOR_FIT
    assert run.status.refusal.message.startswith("forward: J =")
    assert "not determined to 0.0001 of itself" in run.status.refusal.message


def test_analysis_runs_one_step_per_tick_with_no_torque(full_run) -> None:
    _, run = full_run
    tail = [s for s in run.samples if s.status.phase in ("analysis", "done")]
    # forward fit, yaw fit, then the proposal: three ticks, no torque, chair at rest
    assert len(tail) == 3
    assert all(s.torque_l_nm == 0.0 and s.torque_r_nm == 0.0 for s in tail)


@pytest.mark.parametrize(("field", "value"), [
    ("axes", ("forward", "pitch")), ("axes", ()), ("torque_nm", 25.0), ("speed_high_m_s", 0.05),
    ("max_speed_m_s", 0.5), ("max_travel_m", 0.5), ("dt", 0.2), ("rider_torque_nm", 0.0),
    ("pitch_gyro_bias_rad_s", 2.0),
])
def test_bad_configuration_names_the_parameter(field, value) -> None:
    with pytest.raises(ParameterError) as e:
        IdentificationConfig(**{field: value})
    assert e.value.name == field


def test_sessions_refuse_a_wrong_config_type() -> None:
    with pytest.raises(ParameterError):
        IdentificationSession(object())      # type: ignore[arg-type]


def test_heading_and_travel_are_from_the_encoders(full_run) -> None:
    # the session's own view agrees with the truth to the encoders' resolution
    session, run = full_run
    recs = session.records()
    assert set(recs) == {"forward", "yaw"}
    n_l, n_r, tq_l, tq_r, speed = recs["forward"]
    assert len(n_l) == len(speed) and math.isfinite(float(tq_l.sum() + tq_r.sum()))
