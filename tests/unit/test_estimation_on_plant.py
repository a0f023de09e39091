"""The estimators on the plant simulator (hfmcd.sim): nonlinear chair, casters, rider,
hub-motor encoders (θ + φ), biased and drifting gyro, IMU noise.

The chain is the one the core runs: unwrap the 16-bit counts, take the gyro bias measured
at standstill off the gyro, observer (u = motor + rim torque), classifier; the per-wheel
speed observers see each wheel's count and torque. The motors give no torque (the rider
alone moves the chair), so the estimators are judged open loop.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest

from hfmcd.estimation import (
    EncoderUnwrapper,
    GyroBiasEstimator,
    InstantaneousSpeedObserver,
    ObserverConfig,
    OperationalStateObserver,
    Situation,
    SituationClassifier,
    SituationConfig,
    SpeedObserverConfig,
)
from hfmcd.sim.scenarios import scenario
from hfmcd.sim.sensors import GyroImpulse, SensorParameters
from hfmcd.sim.simulation import ChairSimulation

DT = 0.002


class Trace(NamedTuple):
    t: np.ndarray
    v_true: np.ndarray            # m/s
    v_obs: np.ndarray             # operational observer, calibrated gyro
    v_obs_raw: np.ndarray         # operational observer on the raw gyro
    v_speed_obs: np.ndarray       # mean of the two speed observers (wheel vs frame)
    v_fd1: np.ndarray             # one-tick difference of the mean count
    phi_true: np.ndarray
    phi_obs: np.ndarray
    phi_obs_raw: np.ndarray
    phi_gyro: np.ndarray          # raw gyro integrated from the true start
    gyro_bias_true: np.ndarray
    bias_est: np.ndarray
    situation: np.ndarray
    in_wheelie: np.ndarray
    slope_true: np.ndarray
    slope_est: np.ndarray


def run_chain(name: str, seconds: float, sensors: SensorParameters | None = None) -> Trace:
    sim = ChairSimulation(scenario(name), sensor_params=sensors, seed=0, dt=DT)
    chair = sim.plant_params.nominal_chair_model()
    obs = OperationalStateObserver(ObserverConfig(chair=chair))
    cfg_w = SpeedObserverConfig(J_n=chair.J_theta / 2, B_n=chair.B_theta / 2)
    spd = InstantaneousSpeedObserver(cfg_w)
    clf = SituationClassifier(SituationConfig(chair=chair))
    bias = GyroBiasEstimator()
    unl, unr = EncoderUnwrapper(), EncoderUnwrapper()
    q = 2 * math.pi / chair.encoder_counts_per_rev
    r = chair.wheel_radius_m
    rd = sim.readings
    su, cl = unl.step(unl.initial_state(), rd.encoder_count_l)
    sv, cr = unr.step(unr.initial_state(), rd.encoder_count_r)
    tr = sim.truth()
    s = s_raw = obs.initial_state(0.5 * (cl + cr) * q - tr.pitch_rad, tr.pitch_rad)
    sl, _ = spd.step(spd.initial_state(), cl, 0.0)
    sr, _ = spd.step(spd.initial_state(), cr, 0.0)
    sb, sc = bias.initial_state(), clf.initial_state()
    tau_l = tau_r = 0.0
    phi_gyro = tr.pitch_rad
    prev = 0.5 * (cl + cr)
    n = int(seconds / DT)
    out = np.zeros((n, 16))
    for k in range(n):
        rd = sim.step(0.0, 0.0)
        su, cl = unl.step(su, rd.encoder_count_l)
        sv, cr = unr.step(sv, rd.encoder_count_r)
        sb, b = bias.step(sb, cl, cr, rd.pitch_rate_rad_s)
        u = obs.input_torque(rd.motor_torque_l_nm, rd.motor_torque_r_nm, rd.rim_torque_l_nm,
                             rd.rim_torque_r_nm, True)
        y = 0.5 * (cl + cr) * q
        s, est = obs.step(s, u, y, rd.pitch_rate_rad_s - b, rd.accel_x_m_s2)
        s_raw, est_raw = obs.step(s_raw, u, y, rd.pitch_rate_rad_s, rd.accel_x_m_s2)
        sc, sit = clf.step(sc, est)
        sl, wl = spd.step(sl, cl, tau_l)
        sr, wr = spd.step(sr, cr, tau_r)
        tau_l = rd.motor_torque_l_nm + rd.rim_torque_l_nm
        tau_r = rd.motor_torque_r_nm + rd.rim_torque_r_nm
        phi_gyro += rd.pitch_rate_rad_s * DT
        tr = sim.truth()
        m = 0.5 * (cl + cr)
        out[k] = (tr.t_s, tr.speed_m_s, est.velocity_m_s, est_raw.velocity_m_s,
                  r * 0.5 * (wl + wr), r * (m - prev) * q / DT, tr.pitch_rad, est.phi_rad,
                  est_raw.phi_rad, phi_gyro, tr.pitch_gyro_bias_rad_s, b, int(sit),
                  tr.in_wheelie, tr.along_slope_rad, sc.slope_rad)
        prev = m
    return Trace(*out.T)


def rms(x: np.ndarray) -> float:
    return math.sqrt(float(np.mean(np.square(x))))


@pytest.mark.slow
def test_ten_minutes_of_standstill_on_the_plant():
    """10 min, rider seated, hands off. The gyro's bias starts at 5 mrad/s and walks
    (2e-4 rad/s/√s: ~5 mrad/s in 10 min). On the raw gyro the observer's error must be
    exactly its closed-form response to that bias, x̂ − x = (I − M)⁻¹ L [0, b, 0]ᵀ
    (quasi-static: the walk is slow against the 0.25 s observer), and nothing else: no
    drift. Per minute, the residual mean is within 0.5 mm/s and 0.02° (the noise's
    standard error over a minute is ~0.1 mm/s and ~0.005°).

    With the standstill bias taken off the gyro, what is left is the bias estimate's own
    error, σ_gyro/√N ≈ 0.003/√1000 ≈ 1e-4 rad/s, i.e. 0.06 mm/s and 0.002° through the
    same closed form: each minute's mean within 5 times that (0.3 mm/s, 0.01°), and every
    sample within 5 mm/s and 0.1° (the observer's noise is σ ≈ 0.5 mm/s and 0.016° here;
    the uncalibrated bias alone gives 3–5 mm/s)."""
    tr = run_chain("standstill", 600.0)
    obs = OperationalStateObserver(ObserverConfig(
        chair=ChairSimulation(scenario("standstill")).plant_params.nominal_chair_model()))
    m = (np.eye(6) - obs.L @ obs.C) @ obs.A_d
    per_bias = np.linalg.solve(np.eye(6) - m, obs.L[:, 1])       # x̂ − x per rad/s
    r = obs.config.chair.wheel_radius_m
    assert np.all(tr.v_true == 0.0)
    minutes = lambda x: x.reshape(10, -1).mean(axis=1)              # noqa: E731
    res_v = minutes(tr.v_obs_raw - tr.v_true) - r * per_bias[0] * minutes(tr.gyro_bias_true)
    res_p = minutes(tr.phi_obs_raw - tr.phi_true) - per_bias[3] * minutes(tr.gyro_bias_true)
    assert np.abs(res_v).max() < 5e-4
    assert np.abs(res_p).max() < math.radians(0.02)
    # the bias walked: the raw observer's minute means did move, the residual did not
    assert np.ptp(minutes(tr.gyro_bias_true)) > 1e-3
    settled = tr.t > 3.0
    v = tr.v_obs[settled]
    p = (tr.phi_obs - tr.phi_true)[settled]
    n10 = len(v) // 10 * 10
    assert np.abs(v[:n10].reshape(10, -1).mean(axis=1)).max() < 3e-4
    assert np.abs(p[:n10].reshape(10, -1).mean(axis=1)).max() < math.radians(0.01)
    assert np.abs(v).max() < 5e-3 and np.abs(p).max() < math.radians(0.1)


def test_low_speed_velocity_on_the_plant():
    """The 'level' scenario's strokes and coast-down, samples with 0.05–0.3 m/s (4096
    counts/rev). Claims: both observers' RMS error under a tenth of the one-tick encoder
    difference's and under half of the 10-tick one's; and the standstill bias calibration
    improves the operational observer (its raw-gyro error is mostly the 0.6 m/s per rad/s
    bias response)."""
    tr = run_chain("level", 30.0)
    sel = (tr.v_true > 0.05) & (tr.v_true < 0.3) & (tr.t > 2.0)
    assert sel.sum() > 500
    fd10 = np.convolve(tr.v_fd1, np.ones(10) / 10)[:len(tr.t)]     # trailing 10-tick mean
    err = {k: rms((getattr(tr, k) - tr.v_true)[sel])
           for k in ("v_obs", "v_obs_raw", "v_speed_obs", "v_fd1")}
    err_fd10 = rms((fd10 - tr.v_true)[sel])
    for k in ("v_obs", "v_speed_obs"):
        assert err[k] < 0.1 * err["v_fd1"]
        assert err[k] < 0.5 * err_fd10
    assert err["v_obs"] < err["v_obs_raw"]


@pytest.mark.parametrize("name, want", [("uphill", Situation.SLOPE),
                                        ("wheelie", Situation.WHEELIE)])
def test_slope_and_wheelie_are_told_apart_on_the_plant(name, want):
    """Fig. 3.14: the 1:20 ramp of 'uphill' and the 4 s wheelie of 'wheelie'. Truth: WHEELIE
    while the casters are up, else SLOPE on the ramp (> 0.03 rad), else LEVEL. Scored after
    1.5 s of settling from every change (observer 0.25 s + filter 0.5 s + settle 0.5 s,
    with margin). Claim: at least 99 % right, and the situation of the scenario is seen."""
    tr = run_chain(name, 20.0)
    truth = np.where(tr.in_wheelie > 0, Situation.WHEELIE,
                     np.where(np.abs(tr.slope_true) > 0.03, Situation.SLOPE, Situation.LEVEL))
    scored = tr.t > 2.0
    for k in np.flatnonzero(np.diff(truth) != 0):
        scored &= ~((tr.t >= tr.t[k]) & (tr.t < tr.t[k] + 1.5))
    assert (truth[scored] == want).sum() > 1000
    assert np.mean(tr.situation[scored] == truth[scored]) >= 0.99
    if name == "uphill":
        on_ramp = scored & (truth == Situation.SLOPE)
        assert np.abs(tr.slope_est[on_ramp] - tr.slope_true[on_ramp]).max() < math.radians(0.5)


def test_gyro_impulse_on_the_plant():
    """Fig. 3.11/3.12 on the plant: 2 rad/s for 50 ms on the pitch gyro at 10 s, chair at
    rest. Claim: 2 s later the observer is back within 0.5° and stays; integrating the
    gyro keeps the 0.1 rad (plus its bias, which only makes it worse)."""
    sensors = SensorParameters(gyro_impulses=(GyroImpulse(10.0, 0.05, 2.0),))
    tr = run_chain("standstill", 16.0, sensors)
    after = tr.t >= 12.05
    assert np.abs(tr.phi_obs - tr.phi_true)[after].max() < math.radians(0.5)
    assert np.abs(tr.phi_gyro - tr.phi_true)[after].min() > 0.09
