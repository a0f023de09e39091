"""Operational state observer of chapter 3 (hfmcd.estimation.operational_observer).

Truth comes from hfmcd.estimation.synthetic, which integrates exactly the linear model
(3.7), (3.8) the observer assumes (accelerometer of table 3.1 not linearised), so the
errors measured here are the estimator's own.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
from filterpy.kalman import KalmanFilter

from hfmcd.errors import ParameterError
from hfmcd.estimation import ObserverConfig, OperationalStateObserver, TorqueInput
from hfmcd.estimation.synthetic import run_observer, simulate
from hfmcd.types import ChairModel

CHAIR = ChairModel()
DT = 0.002
R_WHEEL = CHAIR.wheel_radius_m
MGR = 100.0 * 9.80665 * R_WHEEL      # m g r of the 100 kg default chair


@pytest.fixture(scope="module")
def obs() -> OperationalStateObserver:
    return OperationalStateObserver(ObserverConfig())


def closed_loop(o: OperationalStateObserver) -> np.ndarray:
    """Error dynamics of the current-estimate form: e[n] = (I − L C) A_d e[n−1]."""
    return (np.eye(6) - o.L @ o.C) @ o.A_d


def slowest_time_constant_s(o: OperationalStateObserver) -> float:
    rho = max(abs(np.linalg.eigvals(closed_loop(o))))
    return -DT / math.log(rho)


def low_speed_drive(seconds: float, rng: np.random.Generator, *, cpr: int = 4096):
    """0.05–0.3 m/s with 1 Hz push ripple; motor gives half the torque, the rider half."""
    chair = ChairModel(encoder_counts_per_rev=cpr)
    n = int(seconds / DT)
    t = np.arange(n + 1) * DT
    v = 0.175 + 0.1 * np.sin(2 * np.pi * 0.2 * t) + 0.025 * np.sin(2 * np.pi * 1.0 * t)
    w = v / R_WHEEL
    required = chair.J_theta * np.gradient(w, DT) + chair.B_theta * w
    tau = 0.5 * required
    return chair, simulate(chair, DT, tau, required - tau, np.zeros(n + 1), rng=rng,
                           theta_dot0_rad_s=float(w[0]))


def rms(x: np.ndarray) -> float:
    return math.sqrt(float(np.mean(np.square(x))))


# -- construction ---------------------------------------------------------------------------

def test_matrices_are_those_of_design_section_4():
    obs = OperationalStateObserver(ObserverConfig(encoder_relative_to_frame=False))
    jt, bt, jp, bp, r = CHAIR.J_theta, CHAIR.B_theta, CHAIR.J_phi, CHAIR.B_phi, R_WHEEL
    g = obs.config.gravity_m_s2
    assert obs.A[0, 0] == -bt / jt and obs.A[0, 4] == 1 / jt
    assert obs.A[1, 1] == -bp / jp and obs.A[1, 5] == 1 / jp
    assert obs.A[2, 0] == 1 and obs.A[3, 1] == 1
    assert np.count_nonzero(obs.A) == 6 and not obs.A[4:].any()
    np.testing.assert_array_equal(obs.C[2], [-r * bt / jt, 0, 0, g, r / jt, 0])   # (3.14)
    np.testing.assert_array_equal(obs.D[:, 0], [0, 0, r / jt])
    np.testing.assert_allclose(obs.A_d, scipy.linalg.expm(obs.A * DT), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(obs.C[:2], [[0, 0, 1, 0, 0, 0], [0, 1, 0, 0, 0, 0]])


def test_hub_motor_encoder_reads_wheel_plus_pitch(obs):
    assert obs.config.encoder_relative_to_frame          # the default
    np.testing.assert_array_equal(obs.C[0], [0, 0, 1, 1, 0, 0])


def test_wheelie_at_standstill_is_not_read_as_rolling():
    """Lifting the casters by 0.2 rad in 1 s with the wheels still: a hub-motor encoder
    turns by 0.2 rad (≈ 130 counts). Modelled (the default), the speed estimate stays
    within a few mm/s; read as in (3.14) it shows the 6 cm/s the encoder seems to say."""
    n = int(4 / DT)
    t = np.arange(n + 1) * DT
    ramp = np.clip(t - 1.0, 0.0, 1.0)
    phi = 0.2 * (3 * ramp ** 2 - 2 * ramp ** 3)
    phid = np.gradient(phi, DT)
    d_phi = CHAIR.J_phi * np.gradient(phid, DT) + CHAIR.B_phi * phid
    z = np.zeros(n + 1)
    run = simulate(CHAIR, DT, z, z, d_phi, rng=np.random.default_rng(6))
    assert np.abs(run.theta).max() == 0.0 and run.phi[-1] > 0.18
    right = run_observer(OperationalStateObserver(), run)
    wrong = run_observer(OperationalStateObserver(ObserverConfig(encoder_relative_to_frame=False)),
                         run)
    assert np.abs(right[:, 0]).max() * R_WHEEL < 0.005
    assert np.abs(wrong[:, 0]).max() * R_WHEEL > 0.03


def test_gain_is_the_steady_state_kalman_gain(obs):
    p = obs.P_prior
    # P⁻ is a fixed point of the Riccati recursion (predict after update)
    k = p @ obs.C.T @ np.linalg.inv(obs.C @ p @ obs.C.T + obs.R)
    p_next = obs.A_d @ (np.eye(6) - k @ obs.C) @ p @ obs.A_d.T + obs.Q_d
    np.testing.assert_allclose(p_next, p, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(obs.L, k, rtol=1e-12, atol=0)
    assert max(abs(np.linalg.eigvals(closed_loop(obs)))) < 1.0


def test_van_loan_q_matches_the_integral(obs):
    # Q_d = ∫ e^{Aτ} Q_c e^{Aᵀτ} dτ by Simpson's rule on 201 points. The integrand is
    # polynomial in τ (degree <= 4: d_θ -> θ̇ -> θ) times e^{-Bτ/J} ≈ 1; Simpson's error
    # h⁴ f''''/180 relative to f is ~ (1/200)⁴ ≈ 1e-9, far below the 1e-6 tolerance
    cfg = obs.config
    qc = np.diag([cfg.Q_theta_dot, cfg.Q_phi_dot, cfg.Q_theta, cfg.Q_phi, cfg.Q_d_theta,
                  cfg.Q_d_phi])
    taus = np.linspace(0.0, DT, 201)
    vals = [scipy.linalg.expm(obs.A * s) @ qc @ scipy.linalg.expm(obs.A * s).T for s in taus]
    ref = scipy.integrate.simpson(np.array(vals), x=taus, axis=0)
    np.testing.assert_allclose(obs.Q_d, ref, rtol=1e-6, atol=1e-20)


def test_default_encoder_variance_is_quantisation():
    q = 2 * math.pi / 1024
    cfg = ObserverConfig(chair=ChairModel(encoder_counts_per_rev=1024))
    assert cfg.encoder_variance_rad2 == pytest.approx(q * q / 12, rel=1e-15)
    assert ObserverConfig(R_enc=1e-6).encoder_variance_rad2 == 1e-6


@pytest.mark.parametrize("kwargs, name", [
    ({"dt": 0.0}, "dt"),
    ({"dt": -0.002}, "dt"),
    ({"dt": 0.2}, "dt"),                       # slower than the discretisation serves
    ({"dt": math.nan}, "dt"),
    ({"R_gyro": 0.0}, "R_gyro"),               # R not positive definite
    ({"R_acc": -1e-3}, "R_acc"),
    ({"R_enc": 0.0}, "R_enc"),
    ({"R_gyro": math.inf}, "R_gyro"),
    ({"Q_phi": -1e-6}, "Q_phi"),               # Q with a negative entry
    ({"Q_theta_dot": -1.0}, "Q_theta_dot"),
    ({"Q_d_theta": 0.0}, "Q_d_theta"),         # random walk without noise: not stabilisable
    ({"Q_d_phi": math.nan}, "Q_d_phi"),
    ({"gravity_m_s2": 0.0}, "gravity_m_s2"),   # φ would be unobservable
    ({"chair": "JW-II"}, "chair"),
    ({"torque_input": 3}, "torque_input"),
])
def test_bad_parameters_are_refused_with_their_name_and_range(kwargs, name):
    with pytest.raises(ParameterError) as exc:
        OperationalStateObserver(ObserverConfig(**kwargs))
    assert exc.value.name == name
    assert str(exc.value).startswith(f"{name} = ")
    assert "must" in exc.value.allowed


def test_negative_inertia_is_refused_by_the_chair_model():
    with pytest.raises(ParameterError) as exc:
        ObserverConfig(chair=ChairModel(J_theta=-9.2))
    assert exc.value.name == "J_theta"


# -- the step -------------------------------------------------------------------------------

def test_unrolled_step_equals_the_matrix_form(obs):
    rng = np.random.default_rng(7)
    for _ in range(50):
        x = rng.normal(size=6) * [1, 0.5, 10, 0.2, 30, 30]
        u, y = rng.normal() * 20, rng.normal(size=3) * [10, 0.5, 2]
        s = obs.initial_state()._replace(**dict(zip(
            ("theta_dot", "phi_dot", "theta", "phi", "d_theta", "d_phi"), x)))
        s2, est = obs.step(s, u, *y)
        xp = obs.A_d @ x + obs.B_d[:, 0] * u
        innov = y - obs.C @ xp - obs.D[:, 0] * u
        np.testing.assert_allclose(s2[:6], xp + obs.L @ innov, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(est[7:], innov, rtol=1e-12, atol=1e-12)
        assert est.velocity_m_s == pytest.approx(R_WHEEL * s2.theta_dot, rel=1e-15)
        assert s2.covariance is None


def test_standstill_is_an_exact_fixed_point(obs):
    s = obs.initial_state()
    for _ in range(10_000):
        s, _ = obs.step(s, 0.0, 0.0, 0.0, 0.0)
    assert tuple(s[:6]) == (0.0,) * 6


def test_ten_minutes_of_noisy_standstill_do_not_drift(obs):
    """10 min at rest on level ground, gyro 0.005 rad/s and accelerometer 0.05 m/s² noise.

    With the truth at zero the estimate is the observer's response to white noise:
    x̂[n] = M x̂[n−1] + L v[n] (M = (I − LC) A_d, v the noise, cov R), a stationary process
    whose covariance Σ solves Σ = M Σ Mᵀ + L R Lᵀ. No drift means: every sample within
    6 σ (Gaussian tail 2e-9 per sample, ~1e-3 over the run) and the mean of the last minute
    within 6 standard errors, the standard error from the long-run variance
    [(2 (I − M)⁻¹ − I) Σ]_ii / N of an N-sample mean.
    """
    n = int(600 / DT)
    rng = np.random.default_rng(2024)
    gyro = 0.005 * rng.standard_normal(n)
    acc = 0.05 * rng.standard_normal(n)
    s = obs.initial_state()
    hist = np.zeros((n, 6))
    step = obs.step
    for k in range(n):
        s, _ = step(s, 0.0, 0.0, float(gyro[k]), float(acc[k]))
        hist[k] = s[:6]
    m = closed_loop(obs)
    lr = obs.L.copy()
    lr[:, 0] = 0.0                        # the encoder reads a constant: no noise
    sigma = scipy.linalg.solve_discrete_lyapunov(m, lr @ obs.R @ lr.T)
    std = np.sqrt(np.diag(sigma))
    assert np.all(np.abs(hist).max(axis=0) <= 6 * std + 1e-15)
    last = hist[-int(60 / DT):]
    n_last = len(last)
    # Var(mean of N) = (1/N²) [N Σ + 2 Σ_{l=1}^{N−1} (N − l) M^l Σ], summed until M^l is
    # negligible (spectral radius ≈ 0.99 per tick: 1e-16 after ~4000 ticks)
    acc = n_last * sigma
    ml = np.eye(6)
    for lag in range(1, n_last):
        ml = m @ ml
        acc = acc + 2 * (n_last - lag) * (ml @ sigma)
        if np.abs(ml).max() < 1e-16:
            break
    stderr = np.sqrt(np.maximum(np.diag(acc), 0.0)) / n_last
    assert np.all(np.abs(last.mean(axis=0)) <= 6 * stderr + 1e-15)
    # and in units a rider cares about: under 1 mm/s and 0.1° after ten minutes
    assert abs(R_WHEEL * last[:, 0].mean()) < 1e-3
    assert abs(math.degrees(last[:, 3].mean())) < 0.1


def test_low_speed_velocity_beats_encoder_differences():
    """0.05–0.3 m/s, 4096-count encoder (fig. 3.10): observer RMS error against finite
    differences. A one-tick difference is quantised to q/dt = 0.23 m/s; a 10-tick one to
    23 mm/s. The claim: the observer's error is under a fifth of even the 10-tick
    difference's (measured ratios are printed in docs/estimation.md)."""
    _, run = low_speed_drive(30.0, np.random.default_rng(3))
    est = run_observer(OperationalStateObserver(), run)
    settle = slice(int(2.0 / DT), None)
    v = run.theta_dot[settle] * R_WHEEL
    err_obs = rms(est[settle, 0] * R_WHEEL - v)
    fd1 = np.diff(run.y_theta_rad, prepend=run.y_theta_rad[0]) / DT * R_WHEEL
    y = run.y_theta_rad
    fd10 = np.concatenate([np.zeros(10), (y[10:] - y[:-10]) / (10 * DT)]) * R_WHEEL
    err_fd1 = rms(fd1[settle] - v)
    err_fd10 = rms(fd10[settle] - v)
    assert err_obs < 0.2 * err_fd10 < err_fd1


@pytest.mark.parametrize("situation", ["level", "slope", "wheelie"])
def test_gyro_impulse_recovers_while_integration_never_does(situation):
    """Fig. 3.11/3.12: an impulse of 2 rad/s for 50 ms (0.1 rad, 5.7°) added to the gyro
    at 10 s. Gyro integration keeps the 0.1 rad forever; the observer's error decays with
    its slowest closed-loop mode (τ ≈ 0.25 s by default), so 2 s after the impulse (8 τ,
    0.1 e^-8 ≈ 3e-5 rad, checked below) only the noise (σ ≈ 0.11°) and the sin φ ≈ φ
    linearisation (≤ 0.15° at 0.25 rad) remain. Claim: within 0.5° from then on."""
    rng = np.random.default_rng(11)
    obs = OperationalStateObserver()
    assert 0.1 * math.exp(-2.0 / slowest_time_constant_s(obs)) < math.radians(0.05)
    n = int(20 / DT)
    t = np.arange(n + 1) * DT
    tau = np.zeros(n + 1)
    d_theta = np.zeros(n + 1)
    d_phi = np.zeros(n + 1)
    phi0 = phi_dot0 = 0.0
    if situation == "slope":               # parked on 5° uphill, brakes by motor torque
        phi0 = math.radians(5.0)
        d_theta[:] = -MGR * math.sin(phi0)
        tau[:] = -d_theta
    elif situation == "wheelie":           # balancing around 0.2 rad, ±0.05 rad at 0.5 Hz
        wb = 2 * np.pi * 0.5
        phi0 = 0.2
        # d_φ = J φ̈ + B φ̇ of φ = 0.2 + 0.05 sin(wb t)
        d_phi = CHAIR.J_phi * (-0.05 * wb ** 2 * np.sin(wb * t)) \
            + CHAIR.B_phi * 0.05 * wb * np.cos(wb * t)
        phi_dot0 = 0.05 * wb
    impulse = np.where((t >= 10.0) & (t < 10.05), 2.0, 0.0)
    run = simulate(CHAIR, DT, tau, d_theta, d_phi, rng=rng, gyro_error_rad_s=impulse,
                   phi0_rad=phi0, phi_dot0_rad_s=phi_dot0)
    assert np.abs(run.phi - phi0).max() < 0.06          # the scenario is what it says
    s = obs.initial_state(0.0, phi0)._replace(d_theta=float(d_theta[0]), phi_dot=phi_dot0)
    phi_hat = run_observer(obs, run, s)[:, 3]
    phi_gyro = phi0 + np.concatenate([[0.0], np.cumsum(run.y_gyro_rad_s[1:]) * DT])
    after = t >= 12.05
    assert np.abs(phi_hat[after] - run.phi[after]).max() < math.radians(0.5)
    # integration: the impulse's 0.1 rad (minus a few noise-integral mrad) stays
    assert np.abs(phi_gyro[after] - run.phi[after]).min() > 0.09


def test_gyro_bias_drift_over_a_minute():
    """A gyro bias drifting from 0 to 0.02 rad/s over 60 s at rest on level ground.

    The observer has no bias state, so a constant bias b leaves a steady error
    e = −(I − M)⁻¹ L [0, b, 0]ᵀ (M = (I − LC) A_d); the drift is slow against the
    observer's 0.25 s, so the error follows this quasi-statically. Claim: the pitch error
    stays within 1.2 × that closed form at the largest bias plus 4 σ of the noise, while
    integrating the gyro accumulates ∫b dt = 0.6 rad."""
    obs = OperationalStateObserver()
    n = int(60 / DT)
    t = np.arange(n + 1) * DT
    bias = 0.02 * t / 60.0
    z = np.zeros(n + 1)
    run = simulate(CHAIR, DT, z, z, z, rng=np.random.default_rng(5), gyro_error_rad_s=bias)
    phi_hat = run_observer(obs, run)[:, 3]
    m = closed_loop(obs)
    dc = -np.linalg.solve(np.eye(6) - m, obs.L[:, 1])      # error per unit bias
    lr = obs.L.copy()
    lr[:, 0] = 0.0
    noise_std = math.sqrt(scipy.linalg.solve_discrete_lyapunov(m, lr @ obs.R @ lr.T)[3, 3])
    bound = 1.2 * abs(dc[3]) * 0.02 + 4 * noise_std
    err = np.abs(phi_hat - run.phi)
    assert err.max() <= bound
    assert bound < math.radians(1.0)      # the closed form itself: under 1° at 0.02 rad/s
    phi_gyro = np.concatenate([[0.0], np.cumsum(run.y_gyro_rad_s[1:]) * DT])
    assert abs(phi_gyro[-1] - run.phi[-1]) > 0.55


def test_matches_a_time_varying_filterpy_kalman_filter(obs):
    """Same data into filterpy's KalmanFilter (F = A_d, B = B_d, H = C, Q = Q_d, R, with
    the feed-through removed from z) starting from a wide P. Its covariance converges to
    P⁻ and its gain to L; once it has (20 s here: the gain error decays at twice the
    0.25 s observer rate), both are the same linear recursion, and the remaining
    difference is the start-up difference multiplied by products of the closed-loop
    matrix, which is below rounding. Tolerance: 1e-9 of each state's scale."""
    _, run = low_speed_drive(25.0, np.random.default_rng(9))
    kf = KalmanFilter(dim_x=6, dim_z=3, dim_u=1)
    kf.F, kf.B, kf.H, kf.Q, kf.R = obs.A_d, obs.B_d, obs.C, obs.Q_d, obs.R
    kf.x = np.array(obs.initial_state(float(run.theta[0]))[:6], float).reshape(6, 1)
    kf.P = np.diag([1.0, 1.0, 1e-4, 0.1, 1e3, 1e3])
    ours = run_observer(obs, run)
    ref = np.zeros_like(ours)
    for k in range(1, len(run.theta)):
        u = run.tau_theta_nm[k - 1]
        kf.predict(u=np.array([[u]]))
        z = np.array([run.y_theta_rad[k], run.y_gyro_rad_s[k], run.y_accel_x_m_s2[k]])
        kf.update((z - obs.D[:, 0] * u).reshape(3, 1))
        ref[k] = kf.x[:, 0]
    np.testing.assert_allclose(kf.K, obs.L, rtol=1e-8, atol=1e-12)
    end = slice(int(20 / DT), None)
    scale = np.abs(ref[end]).max(axis=0) + 1e-3
    assert np.all(np.abs(ours[end] - ref[end]).max(axis=0) <= 1e-9 * scale)
    # and early on, with P far from steady state, they do differ (the test can fail)
    assert np.abs(ours[1:50] - ref[1:50]).max() > 1e-6


# -- missing and bad samples ----------------------------------------------------------------

def test_all_outputs_missing_predicts_only(obs):
    s = obs.initial_state()._replace(theta_dot=0.5, d_theta=-10.0, phi=0.1, phi_dot=0.02)
    s2, est = obs.step(s, 12.0, 99.0, 99.0, 99.0, valid_encoder=False, valid_gyro=False,
                       valid_accel=False)
    np.testing.assert_allclose(s2[:6], obs.A_d @ np.array(s[:6]) + obs.B_d[:, 0] * 12.0,
                               rtol=1e-14, atol=1e-15)
    assert est[7:] == (0.0, 0.0, 0.0)
    p = np.array(s2.covariance).reshape(6, 6)
    np.testing.assert_allclose(p, obs.A_d @ obs.P_post @ obs.A_d.T + obs.Q_d, rtol=1e-12)


def test_dropouts_match_filterpy_and_the_fast_path_comes_back(obs):
    """Random single-sample dropouts (5 % per sensor) and a 0.3 s accelerometer loss, fed
    to filterpy's KalmanFilter with only the valid rows (update(z_S, R_S, H_S)), started at
    the same steady-state posterior. While ours carries P it is that filter, to rounding;
    on the fast path it uses L, where filterpy's P differs from P_post by at most
    COVARIANCE_RETURN_TOL of the standard deviations, so the estimates may drift apart by
    that fraction of the innovations' effect. Tolerance 1e-5 of each state's scale
    (10 × the return tolerance, for the accumulation over repeated returns)."""
    rng = np.random.default_rng(31)
    _, run = low_speed_drive(12.0, rng)
    n = len(run.theta)
    t = np.arange(n) * DT
    valid = rng.random((n, 3)) > 0.05
    valid[(t >= 6.0) & (t < 6.3), 2] = False
    kf = KalmanFilter(dim_x=6, dim_z=3, dim_u=1)
    kf.F, kf.B, kf.Q = obs.A_d, obs.B_d, obs.Q_d
    s = obs.initial_state(float(run.theta[0]))
    kf.x = np.array(s[:6], float).reshape(6, 1)
    kf.P = obs.P_post.copy()
    ours = np.zeros((n, 6))
    ref = np.zeros((n, 6))
    fast_ticks = 0
    for k in range(1, n):
        u = float(run.tau_theta_nm[k - 1])
        y = (float(run.y_theta_rad[k]), float(run.y_gyro_rad_s[k]),
             float(run.y_accel_x_m_s2[k]))
        v = valid[k]
        s, _ = obs.step(s, u, *y, valid_encoder=bool(v[0]), valid_gyro=bool(v[1]),
                        valid_accel=bool(v[2]))
        fast_ticks += s.covariance is None
        ours[k] = s[:6]
        kf.predict(u=np.array([[u]]))
        rows = np.flatnonzero(v)
        if rows.size:
            z = (np.array(y) - obs.D[:, 0] * u)[rows].reshape(-1, 1)
            kf.update(z, R=obs.R[np.ix_(rows, rows)], H=obs.C[rows])
        ref[k] = kf.x[:, 0]
    scale = np.abs(ref).max(axis=0)
    assert np.all(np.abs(ours - ref).max(axis=0) <= 1e-5 * scale)
    # all valid for the last second (5 % dropouts stopped? no: they go on) -- the fast
    # path must have been used part of the time, or the return test never fires
    assert fast_ticks > 0


def test_returns_to_the_steady_state_gain():
    """After a 0.2 s encoder loss, all outputs valid: P converges back to P_post at twice
    the slowest closed-loop rate (τ/2 ≈ 0.12 s) and the observer drops it once within
    COVARIANCE_RETURN_TOL, i.e. after about ln(1e6) · τ/2 ≈ 1.7 s; allow 5 s."""
    obs = OperationalStateObserver()
    s = obs.initial_state()
    for _ in range(100):
        s, _ = obs.step(s, 0.0, 0.0, 0.0, 0.0, valid_encoder=False)
    assert s.covariance is not None
    for k in range(int(5 / DT)):
        s, _ = obs.step(s, 0.0, 0.0, 0.0, 0.0)
        if s.covariance is None:
            break
    assert s.covariance is None and k * DT > 0.2


@pytest.mark.parametrize("lost", ["encoder", "gyro", "accel"])
def test_a_lost_sensor_for_half_a_second_is_survived(lost):
    """Each sensor dropped from 10 s to 10.5 s of a low-speed drive; the observer runs as
    the Kalman filter of the two that remain. Without the encoder the speed comes
    from the accelerometer and the model; without the accelerometer the pitch from the gyro
    alone (drift over 0.5 s: 0.005 rad/s · dt · sqrt(250) ≈ 0.01°); without the gyro from
    the accelerometer and the encoder (θ + φ), whose filter alone has σ_φ ≈ 0.3°. Claims:
    speed within 20 mm/s and pitch within 1° (≈ 3 σ of the worst case) throughout, and
    1 s after the sensor returns (8 τ) back within 3 × the undisturbed run's worst error."""
    obs = OperationalStateObserver()
    _, run = low_speed_drive(14.0, np.random.default_rng(21))
    t = np.arange(len(run.theta)) * DT
    gone = (t >= 10.0) & (t < 10.5)
    s = obs.initial_state(float(run.theta[0]))
    hist = np.zeros((len(t), 6))
    for k in range(1, len(t)):
        flags = {"valid_encoder": True, "valid_gyro": True, "valid_accel": True}
        if gone[k]:
            flags["valid_" + lost] = False
        s, _ = obs.step(s, float(run.tau_theta_nm[k - 1]), float(run.y_theta_rad[k]),
                        float(run.y_gyro_rad_s[k]), float(run.y_accel_x_m_s2[k]), **flags)
        hist[k] = s[:6]
    clean = run_observer(obs, run)
    settle = t >= 2.0
    v_err = np.abs(hist[:, 0] - run.theta_dot) * R_WHEEL
    p_err = np.abs(hist[:, 3] - run.phi)
    assert v_err[settle].max() < 0.02 and p_err[settle].max() < math.radians(1.0)
    back = t >= 11.5
    ref_v = (np.abs(clean[:, 0] - run.theta_dot) * R_WHEEL)[settle].max()
    ref_p = np.abs(clean[:, 3] - run.phi)[settle].max()
    assert v_err[back].max() <= 3 * ref_v and p_err[back].max() <= 3 * ref_p


def test_non_finite_samples_are_counted_and_ignored(obs):
    s = obs.initial_state()._replace(theta_dot=0.3)
    ref, _ = obs.step(s, 5.0, 0.0, 0.01, 0.2, valid_gyro=False)
    got, est = obs.step(s, 5.0, 0.0, math.nan, 0.2)
    assert got[:6] == ref[:6] and got.rejected == 1 and est.innovation_gyro_rad_s == 0.0
    ref, _ = obs.step(s, 0.0, 0.0, 0.01, 0.2)
    got, _ = obs.step(s, math.inf, 0.0, 0.01, 0.2)            # torque taken as 0 N·m
    assert got[:6] == ref[:6] and got.rejected == 1
    got, _ = obs.step(got, math.nan, math.nan, math.nan, math.nan)
    assert got.rejected == 5 and all(math.isfinite(v) for v in got[:6])
    # an invalid output's value is not looked at, so a NaN there is not a rejection
    got, _ = obs.step(s, 0.0, 0.0, math.nan, 0.2, valid_gyro=False)
    assert got.rejected == 0


def test_input_torque_switch():
    motor = OperationalStateObserver(ObserverConfig(torque_input=TorqueInput.MOTOR))
    rims = OperationalStateObserver(ObserverConfig(torque_input=TorqueInput.MOTOR_PLUS_RIM))
    assert motor.input_torque(1.0, 2.0, 10.0, 20.0, True) == 3.0
    assert rims.input_torque(1.0, 2.0, 10.0, 20.0, True) == 33.0
    assert rims.input_torque(1.0, 2.0, 10.0, 20.0, False) == 3.0


def test_slope_gives_pitch_and_gravity_disturbance():
    """Driving up a 4° slope at a steady 0.5 m/s: φ̂ → 4° and d̂_θ → −m g r sin 4° (the
    motor holds the speed, so u = −d_θ + B θ̇). Tolerances: the accelerometer's sin φ
    against the model's φ (4° -> 0.02 % of φ) and the noise (σ_φ ≈ 0.08°, σ_d ≈ 1.2 N·m),
    averaged over 5 s: 0.05° and 0.5 N·m."""
    beta = math.radians(4.0)
    n = int(15 / DT)
    w = 0.5 / R_WHEEL
    d = np.full(n + 1, -MGR * math.sin(beta))
    tau = -d + CHAIR.B_theta * w
    run = simulate(CHAIR, DT, tau, d, np.zeros(n + 1), rng=np.random.default_rng(4),
                   phi0_rad=beta, theta_dot0_rad_s=w)
    est = run_observer(OperationalStateObserver(), run)
    tail = slice(int(10 / DT), None)
    assert abs(est[tail, 3].mean() - beta) < math.radians(0.05)
    assert abs(est[tail, 4].mean() - d[0]) < 0.5
    assert abs(est[tail, 0].mean() - w) * R_WHEEL < 1e-3
