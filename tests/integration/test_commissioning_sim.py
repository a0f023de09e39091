"""Commissioning on the simulated chair with known truth, the core running alongside.

Identification of 40, 75 and 120 kg riders (PlantParameters.for_rider), the proposal's
stability against the *true* plant, calibration feeding identification, φ0 from a held
wheelie, and an abort by a real push on the rims. The session is wired as the daemon will
wire it: ``session.step(t, out.estimate, safety_event_reason(out.safety))``.

What "truth" is for B. The plant's rolling resistance is Coulomb friction smoothed over
0.02 m/s (tanh), plus the load it shifts with the torque; in the speed band of the
excitation that smoothing still has a small slope, which acts as extra viscous damping.
The damping the chair really has there — what the assist's (5.15) sees — is B plus that
slope, taken here from the simulator's own disturbance torque over the same run
(:func:`effective_damping`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.commissioning.balance import BalanceConfig, BalanceSession
from hfmcd.commissioning.calibration import CalibrationSession
from hfmcd.commissioning.identification import (
    IdentificationConfig,
    IdentificationSession,
    safety_event_reason,
)
from hfmcd.commissioning.proposal import ProposalConfig
from hfmcd.commissioning.session import RefusalCode, SessionState
from hfmcd.commissioning.simulate import drive, status_only
from hfmcd.control.metrics import is_stable, robust_stability
from hfmcd.params.mapping import core_config, default_params
from hfmcd.sim.plant import PlantParameters
from hfmcd.sim.rider import RiderInput
from hfmcd.sim.scenarios import Course, Scenario, Segment, level_course, scenario
from hfmcd.sim.sensors import GyroParameters, SensorParameters
from hfmcd.sim.simulation import ChairSimulation

CORE = core_config(default_params())
MASSES = (40.0, 75.0, 120.0)
DESIGN = ProposalConfig()          # the tunables' sensorless.J_M, B_M, A and DOB cut-off


def run_identification(mass_kg: float, config: IdentificationConfig | None = None,
                       sensors: SensorParameters | None = None, rider=None):
    sc = scenario("standstill") if rider is None else Scenario(
        "grab", 20.0, level_course(), rider, seed=100)
    sim = ChairSimulation(sc, plant_params=PlantParameters().for_rider(mass_kg),
                          sensor_params=sensors)
    session = IdentificationSession(config)

    def step(t, out):
        return session.step(t, out.estimate, safety_event_reason(out.safety))

    return drive(sim, step, max_ticks=30_000, core=CORE, record=True)


@pytest.fixture(scope="module")
def runs():
    return {m: run_identification(m) for m in MASSES}


def effective_damping(run, phase: str) -> float:
    """B plus the slope of the plant's own disturbance over this phase's moving samples:
    d_θ on [θ̇, sgn θ̇, sgn θ̇·τ, 1] (forward) or d_lat on [δ̇, sgn δ̇, 1] (yaw)."""
    s = [x for x in run.samples if x.status.phase == phase]
    tr = [x.truth for x in s]
    if phase == "forward":
        rate = np.array([t.theta_dot_rad_s for t in tr])
        d = np.array([t.d_theta_nm for t in tr])
        tau = np.array([t.motor_torque_l_nm + t.motor_torque_r_nm for t in tr])
        moving = np.abs(rate) > 0.2
        cols = [rate, np.sign(rate), np.sign(rate) * tau, np.ones_like(rate)]
        viscous = PlantParameters().viscous_theta_nm_s_rad
    else:
        rate = np.array([t.theta_dot_r_rad_s - t.theta_dot_l_rad_s for t in tr])
        d = np.array([t.d_lat_nm for t in tr])
        moving = np.abs(rate) > 0.3
        cols = [rate, np.sign(rate), np.ones_like(rate)]
        viscous = PlantParameters().viscous_yaw_nm_s_rad
    x = np.column_stack(cols)[moving]
    slope = np.linalg.lstsq(x, d[moving], rcond=None)[0][0]
    return viscous - slope


@pytest.mark.parametrize("mass", MASSES)
def test_identification_recovers_J_and_B_of_each_rider(runs, mass) -> None:
    run = runs[mass]
    assert run.status.state == SessionState.DONE, run.status.prompt
    truth = PlantParameters().for_rider(mass)
    fwd, yaw = run.status.result.forward.fit, run.status.result.yaw.fit
    # J: σ_J is ≈ 0.03 % of J and the filter's discretisation (Tustin's warping) biases it
    # by ≈ 0.1 % (tests/unit/test_identification_regression.py); 0.5 % is twice their sum
    # plus the quantisation's share, and twenty times below the proposal's 10 % margin
    assert fwd.J == pytest.approx(truth.J_theta, rel=0.005)
    assert yaw.J == pytest.approx(truth.J_yaw, rel=0.005)
    # B: against the damping the plant really has in the band (module docstring), within
    # 4 of its own standard errors (the run is seeded: 4 σ is where an honest estimator
    # does not land by chance); the margin to the bare viscous B is the smoothing's slope
    # forward B must be determined to 5 %: (5.15)'s bound leaves B_n a third of B per wheel
    # above B, and the assist's DC gain moves with B_n − B; yaw to 20 %: the yaw loop's
    # nominal values have no stability side, and its ±0.8 rad heading span keeps it short
    for est, phase, rel in ((fwd, "forward", 0.05), (yaw, "yaw", 0.20)):
        b_eff = effective_damping(run, phase)
        assert abs(est.B - b_eff) < 4.0 * est.B_std, (phase, est.B, est.B_std, b_eff)
        assert est.B_std < rel * b_eff


@pytest.mark.parametrize("mass", MASSES)
def test_proposal_keeps_the_assist_stable_with_the_true_plant(runs, mass) -> None:
    p = runs[mass].status.result.proposal
    truth = PlantParameters().for_rider(mass)
    J_w, B_w = truth.J_theta / 2.0, truth.viscous_theta_nm_s_rad / 2.0     # per wheel
    # the stability side of (5.15): nominal values below the real ones
    assert p.J_n < J_w and p.B_n < B_w
    assert p.stable
    d = DESIGN
    assert is_stable(J_w, B_w, d.J_M, d.B_M, d.A, p.J_n, p.B_n)                  # (5.15)
    assert is_stable(J_w, B_w, d.J_M, d.B_M, d.A, p.J_n, p.B_n, d.dob_cutoff_rad_s)
    # and on rougher ground too: real damping up to five times the level floor's
    rs = robust_stability((J_w, J_w), (B_w, 5.0 * B_w), d.J_M, d.B_M, d.A, p.J_n, p.B_n,
                          d.dob_cutoff_rad_s)
    assert rs.stable
    # the design metrics shown with it are those of the estimate
    m = p.metrics
    assert m.tau_b_prime_s == pytest.approx(J_w / (B_w + d.A), rel=0.01)
    assert m.J_n == p.J_n and m.stable


def test_the_lightest_riders_proposal_keeps_every_rider_stable(runs) -> None:
    # a chair shared by riders of different weight may run on the lightest one's nominal
    # values: (5.15) wants J_n, B_n below the real ones, and the heavier riders' are larger
    p = runs[min(MASSES)].status.result.proposal
    d = DESIGN
    for mass in MASSES:
        truth = PlantParameters().for_rider(mass)
        J_w, B_w = truth.J_theta / 2.0, truth.viscous_theta_nm_s_rad / 2.0
        assert is_stable(J_w, B_w, d.J_M, d.B_M, d.A, p.J_n, p.B_n, d.dob_cutoff_rad_s), mass


def test_a_heavy_riders_proposal_would_destabilise_a_light_rider() -> None:
    # why identification is per rider: the 120 kg proposal's J_n is beyond (5.15)'s bound
    # for the 40 kg plant, so a profile must never be reused for a lighter rider
    light = PlantParameters().for_rider(40.0)
    p = run_identification(120.0, IdentificationConfig(axes=("forward",))).status.result.proposal
    d = DESIGN
    assert not is_stable(light.J_theta / 2, light.viscous_theta_nm_s_rad / 2, d.J_M, d.B_M, d.A,
                         p.J_n, p.B_n)


def test_calibration_feeds_identification() -> None:
    # rim offsets of 2.0 / −1.5 N·m would read as 0.5 N·m of slope gravity in the constant
    # terms and eat most of the ±3 N·m rider threshold; calibrated, neither happens
    sensors = SensorParameters(rim_torque_offset_nm=(2.0, -1.5),
                               pitch_gyro=GyroParameters(bias_rad_s=0.01))
    sim = ChairSimulation(scenario("standstill"), plant_params=PlantParameters().for_rider(75.0),
                          sensor_params=sensors)
    cal = drive(sim, status_only(CalibrationSession().step), max_ticks=5000).status
    assert cal.state == SessionState.DONE
    r = cal.result
    cfg = IdentificationConfig(rim_offset_l_nm=r.rim_offset_l_nm.value,
                               rim_offset_r_nm=r.rim_offset_r_nm.value,
                               pitch_gyro_bias_rad_s=r.pitch_gyro_bias_rad_s.value)
    run = run_identification(75.0, cfg, sensors)
    assert run.status.state == SessionState.DONE
    fwd = run.status.result.forward.fit
    assert fwd.J == pytest.approx(PlantParameters().for_rider(75.0).J_theta, rel=0.005)
    # on level ground the direction-independent torque is zero within its error: the
    # offsets did not leak into it (0.5 N·m if they had)
    assert abs(fwd.offset_nm) < 0.15


def test_a_real_push_on_the_rims_aborts_within_the_period() -> None:
    def grab(t_s: float) -> RiderInput:       # the rider takes hold 5 s in, 6 N·m a hand
        return RiderInput(tau_l_nm=6.0, tau_r_nm=6.0) if t_s >= 5.0 else RiderInput()

    run = run_identification(75.0, rider=grab)
    st = run.status
    assert st.state == SessionState.ABORTED and st.refusal.code == RefusalCode.RIDER_TORQUE
    over = next(s for s in run.samples
                if max(abs(s.tick_input.rim_torque_l_nm), abs(s.tick_input.rim_torque_r_nm)) > 3.0)
    # the first reading beyond the threshold is the tick of the abort, and its command is 0
    assert over.tick_input.tick == st.refusal.tick
    assert (run.samples[-1].torque_l_nm, run.samples[-1].torque_r_nm) == (0.0, 0.0)
    assert run.samples[-2].torque_l_nm != 0.0


# -- φ0 from a held wheelie -----------------------------------------------------------------
def run_balance(mass_kg: float):
    truth = PlantParameters().for_rider(mass_kg)
    sim = ChairSimulation(scenario("wheelie"), plant_params=truth)
    session = BalanceSession(BalanceConfig(chair=truth.nominal_chair_model(), timeout_s=12.0))
    return truth, drive(sim, status_only(session.step, with_estimate=True), max_ticks=7000,
                        core=CORE).status


@pytest.mark.parametrize("mass", (40.0, 75.0))
def test_phi0_from_a_held_wheelie(mass) -> None:
    truth, st = run_balance(mass)
    assert st.state == SessionState.DONE, st.prompt
    r = st.result
    # the result's own error budget: the observer's φ̂ bias in a wheelie (≈ 1.5 mrad on
    # the simulator; 2 mrad allowed), the default m g l's share of the torque correction
    # (correction_bound_rad, 35 % of it) and 4 standard errors; and in all under 6 mrad
    # (0.34°), well inside the tip-over protection's 20 mrad guard band
    err = abs(r.phi0_rad.value - truth.phi0_rad)
    assert err < 0.002 + r.correction_bound_rad + 4.0 * r.phi0_rad.std_error
    assert err < 0.006 and r.correction_bound_rad < 0.004
    assert r.parameters() == {"chair.phi0_rad": r.phi0_rad.value}


def test_a_wheelie_that_is_not_held_still_is_refused() -> None:
    # the simulated 120 kg rider's balance reflex cannot hold the heavier chair still:
    # its wheelie wanders by 0.6° with 18 N·m of mean torque
    _, st = run_balance(120.0)
    assert st.state == SessionState.REFUSED and st.refusal.code == RefusalCode.NO_BALANCE
    assert "steadiest" in st.refusal.message


def test_identification_on_a_slope_is_refused_when_the_brake_cannot_stop_the_chair() -> None:
    # held by the wheel locks until the excitation starts; then on 1° the simulated chair
    # (Coulomb friction with no stiction) creeps on under the proportional brake
    alpha = math.radians(1.0)
    sc = Scenario("slope", 60.0, Course((Segment(100.0, along_slope_rad=alpha),)),
                  scenario("standstill").rider, seed=9)
    truth = PlantParameters().for_rider(75.0)
    session = IdentificationSession(IdentificationConfig(axes=("forward",)))

    def step(t, out):
        return session.step(t, out.estimate, safety_event_reason(out.safety))

    def wheel_locks(sim):
        if session.status.phase != "check":
            return (0.0, 0.0)
        g = 0.5 * truth.total_mass_kg * 9.80665 * truth.wheel_radius_m * math.sin(alpha)
        return (g - 40.0 * sim.state.theta_dot_l_rad_s, g - 40.0 * sim.state.theta_dot_r_rad_s)

    sim = ChairSimulation(sc, plant_params=truth)
    run = drive(sim, step, max_ticks=30_000, core=CORE, operator=wheel_locks, record=True)
    st = run.status
    assert st.state == SessionState.ABORTED and st.refusal.code == RefusalCode.NOT_LEVEL
    assert "on a slope" in st.refusal.message
    assert (run.samples[-1].torque_l_nm, run.samples[-1].torque_r_nm) == (0.0, 0.0)
