"""Instantaneous speed observer of appendix B (hfmcd.estimation.speed_observer)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.errors import ParameterError
from hfmcd.estimation import InstantaneousSpeedObserver, SpeedObserverConfig

DT = 0.002
R_WHEEL = 0.30
E1 = np.array([[0.0], [1.0], [0.0]])                  # (B.7)
mpow = np.linalg.matrix_power


def rho(g: np.ndarray) -> float:
    return float(max(abs(np.linalg.eigvals(g))))


def transition_of_the_implementation(o: InstantaneousSpeedObserver, k_latched: int,
                                     *, update_every_step: bool = False) -> np.ndarray:
    """Measure the 3x3 error transition column by column, noise-free.

    The truth follows the observer's own model exactly (x[k+1] = A_d x[k] + B_d u[k],
    d constant); the observer starts from x − e_j, gets one real measurement of θ, then
    k_latched steps without one (or with one every step). By linearity the final error
    x − x̂ for e = unit vector j is column j of the transition.
    """
    rng = np.random.default_rng(0)
    cols = []
    for j in range(3):
        x = np.array([0.7, 3.0, -4.0])
        e0 = np.zeros(3)
        e0[j] = 1.0
        xh = x - e0
        s = o.initial_state()._replace(omega=xh[0], theta=xh[1], d=xh[2], initialised=True,
                                       z_omega=5.0, z_theta=-5.0, z_d=9.0)   # junk latch
        for k in range(k_latched + 1):
            u = float(rng.normal() * 10.0)
            x = o.A_d @ x + o.B_d[:, 0] * u
            meas = x[1] if (k == 0 or update_every_step) else None
            s = o.advance(s, u, meas)
        cols.append(x - np.array([s.omega, s.theta, s.d]))
    return np.column_stack(cols)


@pytest.fixture(scope="module")
def obs() -> InstantaneousSpeedObserver:
    return InstantaneousSpeedObserver(SpeedObserverConfig())


def test_poles_are_placed(obs):
    z = np.sort(np.exp(np.array(obs.config.poles_rad_s) * DT))
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(obs.M).real), z, atol=1e-9)
    np.testing.assert_allclose(obs.M, (np.eye(3) - obs.L @ obs.C_d) @ obs.A_d)


@pytest.mark.parametrize("k", [1, 2, 3, 7, 20])
def test_error_transition_is_g3_of_b14(obs, k):
    """One update then k latched steps: e[n+k+1] = G3(k+1) e[n].

    The implementation latches the error the encoder measures, C_d A_d e[n]; its exact
    transition is G3(k+1) = A_d^k M (I − E1 C_d A_d) + M^(k+1) E1 C_d A_d. (B.14) as
    printed projects with C_d in place of C_d A_d: it must agree exactly in the θ column
    (a pure angle error is latched the same either way) and differ elsewhere by exactly
    (M^(k+1) − A_d^k M) E1 (C_d A_d − C_d). Tolerance 1e-9 of the matrix scale: 20 steps
    of float products of entries up to ~200."""
    a, m, c = obs.A_d, obs.M, obs.C_d
    g_sim = transition_of_the_implementation(obs, k)
    g3 = mpow(a, k) @ m @ (np.eye(3) - E1 @ c @ a) + mpow(m, k + 1) @ E1 @ c @ a
    g3_printed = mpow(a, k) @ m @ (np.eye(3) - E1 @ c) + mpow(m, k + 1) @ E1 @ c    # (B.14)
    tol = 1e-9 * np.abs(g3).max()
    np.testing.assert_allclose(g_sim, g3, rtol=0, atol=tol)
    np.testing.assert_allclose(g_sim[:, 1], g3_printed[:, 1], rtol=0, atol=tol)
    np.testing.assert_allclose(g_sim - g3_printed,
                               (mpow(m, k + 1) - mpow(a, k) @ m) @ E1 @ (c @ a - c),
                               rtol=0, atol=tol)
    if k > 1:   # the difference is real (O(T)), so the θ-column check is not vacuous
        assert np.abs(g_sim - g3_printed).max() > 1e3 * tol


@pytest.mark.parametrize("k", [1, 5, 20])
def test_conventional_and_every_step_transitions_are_g1_and_g2(k):
    """(B.4) G1(k) = A_d^(k−1) (I − L C_d) A_d for the switch of (B.3); (B.5)
    G2(k) = ((I − L C_d) A_d)^k when every step is measured."""
    conv = InstantaneousSpeedObserver(SpeedObserverConfig(latched_error=False))
    a, m = conv.A_d, conv.M
    tol = 1e-9 * 250
    np.testing.assert_allclose(transition_of_the_implementation(conv, k - 1),
                               mpow(a, k - 1) @ m, rtol=0, atol=tol)
    np.testing.assert_allclose(
        transition_of_the_implementation(conv, k - 1, update_every_step=True),
        mpow(m, k), rtol=0, atol=tol)


def test_latched_error_converges_faster_than_the_switch(obs):
    """Fig. B.5 against B.3: between pulses (2..20 samples, i.e. 40 ms at 2 ms) the
    latched observer's transition G3 has a smaller spectral radius than G1's."""
    a, m, c = obs.A_d, obs.M, obs.C_d
    for k in range(2, 21):
        g1 = mpow(a, k - 1) @ m
        g3 = mpow(a, k - 1) @ m @ (np.eye(3) - E1 @ c @ a) + mpow(m, k) @ E1 @ c @ a
        assert rho(g3) < rho(g1)


def wheel_run(seconds: float, cpr: int, *, stop_at: float | None = None):
    """Per-wheel truth at 0.05–0.3 m/s (push ripple at 1 Hz), θ integrated on a 20x finer
    grid; half the torque from the motor (the input), half from the rider (in d)."""
    j, b = 4.6, 0.5
    n = int(seconds / DT)
    fine = 20
    tf = np.arange(n * fine + 1) * DT / fine
    vf = 0.175 + 0.1 * np.sin(2 * np.pi * 0.2 * tf) + 0.025 * np.sin(2 * np.pi * tf)
    if stop_at is not None:      # smooth stop over 1 s, then at rest
        ramp = np.clip((tf - stop_at) / 1.0, 0.0, 1.0)
        vf = vf * (1.0 - (3 * ramp ** 2 - 2 * ramp ** 3))
    thf = np.concatenate([[0.0], np.cumsum((vf[1:] + vf[:-1]) / 2 * DT / fine)]) / R_WHEEL
    w, th = vf[::fine] / R_WHEEL, thf[::fine]
    tau = 0.5 * (j * np.gradient(w, DT) + b * w)
    q = 2 * math.pi / cpr
    counts = np.floor(th / q).astype(np.int64)
    return w, tau, counts, q


def run_speed_observer(o, tau, counts):
    s = o.initial_state()
    est = np.zeros(len(counts))
    for k in range(len(counts)):
        s, est[k] = o.step(s, int(counts[k]), float(tau[k - 1]) if k else 0.0)
    return est


@pytest.mark.parametrize("cpr", [4096, 1024, 256])
def test_low_speed_velocity_against_encoder_differences(cpr):
    """0.05–0.3 m/s. One-tick differences are quantised to q/dt (0.23 m/s at 4096, 3.7 m/s
    at 256 counts/rev); a 10-tick difference to a tenth of that but 10 ms late. Claims
    (appendix B: differentiation is "noisy and incorrect" at low speed): the observer's RMS
    error is under a tenth of the one-tick difference's and under half of the 10-tick
    difference's (measured ratios, 0.02 and 0.24 at 4096 counts/rev, in
    docs/estimation.md)."""
    w, tau, counts, q = wheel_run(20.0, cpr)
    est = run_speed_observer(InstantaneousSpeedObserver(SpeedObserverConfig(counts_per_rev=cpr)),
                             tau, counts)
    fd10 = np.concatenate([np.zeros(10), (counts[10:] - counts[:-10]) * q / (10 * DT)])
    fd1 = np.diff(counts, prepend=counts[0]) * q / DT
    settle = slice(int(2 / DT), None)

    def err(x):
        return math.sqrt(np.mean(((x - w) * R_WHEEL)[settle] ** 2))

    assert err(est) < 0.1 * err(fd1)
    assert err(est) < 0.5 * err(fd10)


@pytest.mark.parametrize("cpr", [64, 256, 1024, 4096])
def test_latch_beats_the_switch_at_every_resolution(cpr):
    """Fig. B.6 at 64 to 4096 counts/rev, with the default poles (resolution_poles: they
    follow √N). The core feeds the observer the motor and the rim torque, so what its
    model does not know is the rolling loss and the casters' drag: here 10 % of the
    torque is left out of the input. Claim: the latched predicted error (B.8) tracks
    better than the switch (B.3) at every resolution, by at least half at 64 counts/rev
    where pulses are sparsest (measured 4.9 against 11.8 mm/s). With appendix B's fixed
    (−20, −30, −40) rad/s the latch lost at 1024 and 4096 (2.25/2.17, 1.79/1.72 mm/s) and
    was no better at 64 (278/291 mm/s)."""
    w, tau, counts, _ = wheel_run(20.0, cpr)
    known = 1.8 * tau              # wheel_run gives half the torque as the input
    settle = slice(int(2 / DT), None)
    errs = []
    for latched in (True, False):
        cfg = SpeedObserverConfig(counts_per_rev=cpr, latched_error=latched)
        est = run_speed_observer(InstantaneousSpeedObserver(cfg), known, counts)
        errs.append(math.sqrt(np.mean(((est - w) * R_WHEEL)[settle] ** 2)))
    assert errs[0] < errs[1]
    if cpr == 64:
        assert errs[0] < 0.5 * errs[1]


def test_resolution_poles_follow_the_square_root_of_the_counts():
    """(−10, −15, −20) rad/s · min(1, √(N/800)), and |s| dt ≤ 0.45 at low loop rates."""
    from hfmcd.estimation.speed_observer import resolution_poles

    assert resolution_poles(4096, DT) == (-10.0, -15.0, -20.0)
    assert resolution_poles(800, DT) == (-10.0, -15.0, -20.0)
    p64 = resolution_poles(64, DT)
    assert p64 == pytest.approx(tuple(-k * 20.0 * math.sqrt(64 / 800) for k in (0.5, 0.75, 1.0)))
    assert resolution_poles(256, DT)[2] / p64[2] == pytest.approx(2.0)    # 4× the counts: 2×
    assert min(resolution_poles(4096, 0.05)) == pytest.approx(-0.45 / 0.05)
    assert SpeedObserverConfig(counts_per_rev=64).poles_rad_s == p64      # the default
    with pytest.raises(ParameterError, match="counts_per_rev"):
        resolution_poles(0, DT)


def test_comes_to_rest_and_stays_there():
    """After a smooth stop the count no longer changes. Condition 2 keeps θ̂ inside the
    count's interval, so ω̂ cannot keep a bias: 3 s after the stop it is below 1 mm/s and
    θ̂ is inside the last interval."""
    w, tau, counts, q = wheel_run(12.0, 4096, stop_at=6.0)
    o = InstantaneousSpeedObserver()
    s = o.initial_state()
    for k in range(len(counts)):
        s, omega = o.step(s, int(counts[k]), float(tau[k - 1]) if k else 0.0)
    assert w[-1] == 0.0
    assert abs(omega) * R_WHEEL < 1e-3
    assert counts[-1] * q <= s.theta <= (counts[-1] + 1) * q


def test_update_conditions(obs):
    q = obs.resolution_rad
    s, w = obs.step(obs.initial_state(), 100, 0.0)
    assert w == 0.0 and s.theta == pytest.approx(100.5 * q) and s.initialised
    # no pulse, θ⁻ inside [100 q, 101 q): the latched (here zero) error, a pure prediction
    s1, _ = obs.step(s, 100, 0.0)
    assert s1.theta == s.theta and s1.omega == 0.0
    # a pulse forward: y = 101 q (the edge just crossed)
    s2 = obs.advance(s, 0.0, 101 * q)
    s2 = s2._replace(last_count=101)
    got, _ = obs.step(s, 101, 0.0)
    assert got == s2
    # a pulse backward from 100 to 99: the edge is 100 q
    got, _ = obs.step(s, 99, 0.0)
    assert got == obs.advance(s, 0.0, 100 * q)._replace(last_count=99)
    # no pulse but θ⁻ beyond the interval: y is its nearest end
    fast = s._replace(omega=2.0)                       # moves 4 mrad > q in one step
    got, _ = obs.step(fast, 100, 0.0)
    assert got == obs.advance(fast, 0.0, 101 * q)
    # encoder sample missing: latched prediction, count kept
    got, _ = obs.step(s1, 12345, 0.0, valid=False)
    assert got == obs.advance(s1, 0.0, None)


def test_non_finite_torque_is_counted_and_taken_as_zero(obs):
    s, _ = obs.step(obs.initial_state(), 0, 0.0)
    got, w = obs.step(s, 0, math.nan)
    ref, _ = obs.step(s, 0, 0.0)
    assert got._replace(rejected=0) == ref and got.rejected == 1 and math.isfinite(w)


@pytest.mark.parametrize("kwargs, name", [
    ({"J_n": -4.6}, "J_n"),                      # negative inertia
    ({"J_n": 0.0}, "J_n"),
    ({"B_n": -0.1}, "B_n"),
    ({"counts_per_rev": 0}, "counts_per_rev"),
    ({"counts_per_rev": 4096.0}, "counts_per_rev"),
    ({"dt": 0.0}, "dt"),
    ({"dt": 1.0}, "dt"),
    ({"poles_rad_s": (-20.0, -30.0, 40.0)}, "poles_rad_s"),
    ({"poles_rad_s": (-20.0, -20.0, -40.0)}, "poles_rad_s"),
    ({"poles_rad_s": (-20.0, -30.0)}, "poles_rad_s"),
    ({"poles_rad_s": (-20.0, -30.0, -400.0)}, "poles_rad_s"),   # |s| dt = 0.8 > 0.5
])
def test_bad_parameters_are_refused(kwargs, name):
    with pytest.raises(ParameterError) as exc:
        SpeedObserverConfig(**kwargs)
    assert exc.value.name == name and "must" in exc.value.allowed
