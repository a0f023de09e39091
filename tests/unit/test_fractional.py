"""Broken-line approximation of s^α, (A.9)–(A.17), and the fractional-order impedance.

How close the cascade comes to the ideal s^α — the tolerance, argued from N
------------------------------------------------------------------------------
Let u = ln ω and P = ln(ω_h/ω_b)/N the period of the corners in u. Extend the cascade to
all integers i with the same pattern: it becomes log-periodic, and (A.11) puts the mean of
its log-magnitude exactly on α·ln(ω/ω_b) and of its phase on α·π/2. Its deviation from that
mean, by Poisson summation of the section shapes ½ln(1 + e^{2u}) and atan(e^u), has the
Fourier amplitudes |sin(π m α)|/(2m·sinh(π² m/P)) (log-magnitude, nepers) and
|sin(π m α)|·sech(π² m/P)/(2m) (phase, rad), m = 1, 2, …; so the ripple is at most

    R_mag = Σ_m |sin πmα|/(m·sinh(π² m/P)),   R_ph = Σ_m |sin πmα|·sech(π² m/P)/m

— exponentially small in N per decade. The real, finite cascade lacks the sections beyond
the band. With q = r^{1/N}, ζ = r^{|α|/N}, the next corner above ω_N = ω_0 q^N and the last
one below ω'_{−1} = ω'_0/q, using atan x − atan y ≤ x − y and ln(1+x) − ln(1+y) ≤ x − y
(x ≥ y ≥ 0) and summing the geometric series, the missing sections change

    phase     by at most (ω/ω_N + ω'_{−1}/ω)(1 − 1/ζ)/(1 − 1/q),
    log-magn. by at most ½((ω/ω_N)² + (ω'_{−1}/ω)²)(1 − ζ⁻²)/(1 − q⁻²).

So |ln|H(jω)| − α ln ω| ≤ R_mag + tail_mag(ω) and |∠H(jω) − α·90°| ≤ R_ph + tail_ph(ω)
everywhere; in the middle of a wide band both are small (asserted, so the test has teeth).
(A numerical check of R against a 80-period cascade agreed to 0.1 %.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from hfmcd.control.discrete import DiscreteTF
from hfmcd.control.fractional import (
    FractionalConfig,
    FractionalImpedance,
    FractionalImpedanceConfig,
    FractionalOperator,
    broken_line_corners,
)
from hfmcd.errors import ParameterError

DT = 0.0005
TWO_PI = 2.0 * math.pi


def ripple_bounds(alpha, r, n):
    P = math.log(r) / n
    m = np.arange(1, 400)
    x = math.pi ** 2 * m / P
    with np.errstate(over="ignore"):
        s = np.abs(np.sin(math.pi * m * alpha)) / m
        return float(np.sum(s / np.sinh(x))), float(np.sum(s / np.cosh(x)))


def tail_bounds(cfg, w):
    lo, hi = broken_line_corners(cfg.order, cfg.omega_b_rad_s, cfg.omega_h_rad_s, cfg.segments)
    r = cfg.omega_h_rad_s / cfg.omega_b_rad_s
    q, zeta = r ** (1 / cfg.segments), r ** (abs(cfg.order) / cfg.segments)
    above, below = w / (lo[0] * q ** cfg.segments), (hi[0] / q) / w
    ph = (above + below) * (1 - 1 / zeta) / (1 - 1 / q)
    mag = 0.5 * (above ** 2 + below ** 2) * (1 - zeta ** -2) / (1 - q ** -2)
    return mag, ph


def bounds(cfg, w):
    r = cfg.omega_h_rad_s / cfg.omega_b_rad_s
    r_mag, r_ph = ripple_bounds(abs(cfg.order), r, cfg.segments)
    t_mag, t_ph = tail_bounds(cfg, w)
    return r_mag + t_mag, r_ph + t_ph


def deviation(cfg, h, w):
    """(log-magnitude error in nepers, phase error in rad) against the ideal (jω)^α."""
    return np.log(np.abs(h)) - cfg.order * np.log(w), np.angle(h) - cfg.order * math.pi / 2


# the configurations of fig. A.2 (α = 0.4, 200 Hz … 10 kHz, N = 1, 2, 3) and wider ones
CONFIGS = [
    FractionalConfig(order=0.4, omega_b_rad_s=TWO_PI * 200, omega_h_rad_s=TWO_PI * 1e4, segments=n)
    for n in (1, 2, 3)
] + [
    FractionalConfig(order=0.4, omega_b_rad_s=0.1, omega_h_rad_s=1e3, segments=8),
    FractionalConfig(order=-0.5, omega_b_rad_s=0.1, omega_h_rad_s=1e3, segments=8),
    FractionalConfig(order=-0.8, omega_b_rad_s=0.5, omega_h_rad_s=50.0, segments=4),
    FractionalConfig(order=0.15, omega_b_rad_s=1.0, omega_h_rad_s=100.0, segments=3),
]


@pytest.mark.parametrize("alpha,n,r", [(0.4, 3, 50.0), (0.7, 1, 100.0), (0.25, 6, 1e3),
                                       (-0.5, 4, 100.0)])
def test_corners_are_a_17_and_follow_a_10_to_a_16(alpha, n, r):
    wb = 2.0
    lo, hi = broken_line_corners(alpha, wb, wb * r, n)
    a = abs(alpha)
    zeta, eta = r ** (a / n), r ** ((1 - a) / n)                   # (A.16)
    assert zeta * eta == pytest.approx(r ** (1 / n), rel=1e-12)    # (A.12)
    assert (zeta * eta) ** a == pytest.approx(zeta, rel=1e-12)     # (A.15)
    w0 = eta ** 0.5 * wb                                           # (A.11)
    for i in range(n):
        assert lo[i] == pytest.approx((zeta * eta) ** i * w0, rel=1e-12)     # (A.13)
        assert hi[i] == pytest.approx(zeta * lo[i], rel=1e-12)               # ζ = ω'_i/ω_i
        if i + 1 < n:
            assert lo[i + 1] == pytest.approx(eta * hi[i], rel=1e-12)        # η = ω_{i+1}/ω'_i
    assert hi[-1] == pytest.approx(eta ** -0.5 * wb * r, rel=1e-12)          # (A.11)


@pytest.mark.parametrize("cfg", CONFIGS, ids=lambda c: f"a{c.order}-N{c.segments}")
def test_cascade_is_s_alpha_within_the_argued_bound(cfg):
    w = np.logspace(np.log10(cfg.omega_b_rad_s), np.log10(cfg.omega_h_rad_s), 400)
    d_mag, d_ph = deviation(cfg, cfg.continuous_response(w), w)
    b_mag, b_ph = bounds(cfg, w)
    assert np.all(np.abs(d_mag) <= b_mag) and np.all(np.abs(d_ph) <= b_ph)


def test_the_bound_is_tight_enough_to_mean_something():
    wide = CONFIGS[3]                                  # α = 0.4, 4 decades, N = 8
    w = np.logspace(0, 2, 50)                          # the middle two decades
    b_mag, b_ph = bounds(wide, w)
    assert np.max(b_mag) * 20 / math.log(10) < 0.3     # dB
    assert np.degrees(np.max(b_ph)) < 2.5
    # and the comparison can fail: corners for a wrong order break it
    wrong = FractionalConfig(order=0.5, omega_b_rad_s=0.1, omega_h_rad_s=1e3, segments=8)
    d_mag, d_ph = deviation(wide, wrong.continuous_response(w) * 0.1 ** (0.4 - 0.5), w)
    assert np.any(np.abs(d_mag) > b_mag) or np.any(np.abs(d_ph) > b_ph)


def test_more_segments_less_ripple():
    r = 1e3
    ripples = [ripple_bounds(0.4, r, n)[0] for n in (1, 2, 4, 8)]
    assert all(a > 3 * b for a, b in zip(ripples, ripples[1:]))


@pytest.mark.parametrize("cfg", CONFIGS[3:], ids=lambda c: f"a{c.order}-N{c.segments}")
def test_discrete_cascade_is_the_continuous_one_at_the_warped_frequency(cfg):
    dt = 0.5 / cfg.omega_h_rad_s                       # the coarsest dt the band allows
    op = FractionalOperator(cfg, dt)
    w = np.logspace(np.log10(cfg.omega_b_rad_s), np.log10(cfg.omega_h_rad_s), 100)
    warped = 2.0 / dt * np.tan(w * dt / 2.0)
    assert np.allclose(op.frequency_response(w), cfg.continuous_response(warped), rtol=1e-9)
    # against the ideal: the continuous bound at the warped frequency, plus the magnitude
    # the warp adds, |α|·ln(ω_w/ω) (≤ 0.4 · 2.1 % at the band edge)
    d_mag, d_ph = deviation(cfg, op.frequency_response(w), w)
    b_mag, b_ph = bounds(cfg, warped)
    assert np.all(np.abs(d_mag) <= b_mag + abs(cfg.order) * np.log(warped / w))
    assert np.all(np.abs(d_ph) <= b_ph)


def test_stepping_matches_an_independent_cascade():
    cfg = FractionalConfig(order=-0.5, omega_b_rad_s=0.5, omega_h_rad_s=50.0, segments=4)
    dt = 0.002
    op = FractionalOperator(cfg, dt)
    sos = np.array([list(f.num_z) + [0.0] + list(f.den_z) + [0.0] for f in op.sections])
    u = np.random.default_rng(3).normal(size=2000)
    ref = cfg.gain * signal.sosfilt(sos, u)
    s, y = op.initial_state(), []
    for uk in u:
        s, yk = op.step(s, float(uk))
        y.append(yk)
    assert np.max(np.abs(np.array(y) - ref)) < 1e-12 * max(1.0, np.max(np.abs(ref)))


# ============================================================ fractional impedance
def test_fractional_impedance_closed_loop():
    J, B = 9.2, 1.0
    frac = FractionalConfig(order=-0.5, omega_b_rad_s=0.05, omega_h_rad_s=100.0, segments=8)
    cfg = FractionalImpedanceConfig(J_n=J, B_n=B, B_d=2.0, K_f=30.0, fractional=frac)
    dt = 0.002
    imp = FractionalImpedance(cfg, dt)
    w = np.logspace(-1, 1, 30)
    s = 1j * w
    P_d = DiscreteTF(num=(1.0,), den=(J, B), dt=dt, method="zoh").frequency_response(w)
    C_d = imp.integer.controller_tf.frequency_response(w) + cfg.K_f * imp.operator.frequency_response(w)
    h_d = P_d / (1.0 + P_d * C_d)
    C_c = cfg.B_d + cfg.K_f * frac.continuous_response(w)
    h_c = 1.0 / (J * s + B + C_c)
    T = (C_c / (J * s + B)) / (1.0 + C_c / (J * s + B))
    # discretisation (test_impedance.py's argument)
    assert np.all(np.abs(h_d / h_c - 1.0) <= (w * dt / 2) * (1 + np.abs(T)) + (w * dt) ** 2)
    # against the ideal impedance J s + B + B_d + K_f s^α: the cascade's error x (log-magn.
    # and phase, bounded above) changes C by K_f|s^α|·|e^x − 1| ≤ K_f ω^α |x| e^{|x|}
    b_mag, b_ph = bounds(frac, w)
    x = np.hypot(b_mag, b_ph)
    h_i = 1.0 / (J * s + B + cfg.B_d + cfg.K_f * s ** frac.order)
    assert np.all(np.abs(h_c / h_i - 1.0) <= cfg.K_f * w ** frac.order * x * np.exp(x) * np.abs(h_c))
    # between damping and stiffness: |impedance| of the fractional term falls as ω^α, i.e.
    # −10 dB/dec for α = −0.5, half-way between a damper (0) and a spring (−20)
    z = cfg.K_f * frac.continuous_response(w)
    slope = np.polyfit(np.log10(w), 20 * np.log10(np.abs(z)), 1)[0]
    assert slope == pytest.approx(-10.0, abs=0.5)


def test_fractional_impedance_steady_state_and_step():
    J, B, dt = 9.2, 1.0, 0.002
    frac = FractionalConfig(order=-0.5, omega_b_rad_s=0.5, omega_h_rad_s=50.0, segments=4)
    cfg = FractionalImpedanceConfig(J_n=J, B_n=B, B_d=2.0, K_f=30.0, fractional=frac)
    imp = FractionalImpedance(cfg, dt)
    # below the band the fractional term is the damping K_f·ω_b^α (its DC gain)
    s = imp.initial_state()
    st, out = imp.step(s, 0.0, -1.0)
    assert out.fractional_torque_nm != 0.0 and out.integer_torque_nm == pytest.approx(2.0)
    x, n, d = 0.0, 60000, 10.0
    plant_a, plant_b = math.exp(-B * dt / J), (1 - math.exp(-B * dt / J)) / B
    for _ in range(n):
        s, out = imp.step(s, 0.0, x)
        x = plant_a * x + plant_b * (out.torque_nm + d)
    assert x == pytest.approx(d / (B + cfg.B_d + cfg.K_f * frac.gain), rel=1e-6)


# ======================================================================= validation
@pytest.mark.parametrize("kw,name", [
    (dict(order=0.0), "order"), (dict(order=1.0), "order"), (dict(order=-1.2), "order"),
    (dict(segments=0), "segments"), (dict(segments=21), "segments"), (dict(segments=2.5), "segments"),
    (dict(omega_b_rad_s=0.0), "omega_b_rad_s"),
    (dict(omega_b_rad_s=10.0, omega_h_rad_s=12.0), "omega_h_rad_s"),
    (dict(method="euler"), "method"),
])
def test_bad_parameters_are_refused_by_name(kw, name):
    with pytest.raises(ParameterError) as e:
        FractionalConfig(**kw)
    assert e.value.name == name


def test_band_beyond_what_dt_can_serve_is_refused():
    cfg = FractionalConfig(omega_b_rad_s=1.0, omega_h_rad_s=500.0)
    FractionalOperator(cfg, 0.001)                                 # ω_h·dt = 0.5
    with pytest.raises(ParameterError) as e:
        FractionalOperator(cfg, 0.002)                             # ω_h·dt = 1.0
    assert e.value.name == "dt" and "omega_h" in str(e.value)
    with pytest.raises(ParameterError) as e:
        FractionalImpedanceConfig(J_n=-1.0, B_n=1.0)
    assert e.value.name == "J_n"
    with pytest.raises(ParameterError) as e:
        FractionalImpedanceConfig(J_n=1.0, B_n=1.0, K_f=-1.0)
    assert e.value.name == "K_f"


def test_a_non_finite_sample_gives_no_torque_and_poisons_nothing():
    cfg = FractionalImpedanceConfig(J_n=9.2, B_n=1.0, B_d=2.0, K_f=30.0)
    imp = FractionalImpedance(cfg, 0.002)
    s = imp.step(imp.initial_state(), 0.0, 0.5)[0]
    s2, out = imp.step(s, 0.0, float("nan"))
    assert s2 == s and out.torque_nm == 0.0
