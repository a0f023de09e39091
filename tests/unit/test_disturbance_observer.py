"""Disturbance (reaction torque) observer of figs. 5.6/5.7 (hfmcd.estimation.disturbance_observer).

The plant in these tests is the exact ZOH model of J ω̇ + B ω = τ + d with τ and d held
over each sample, which is what the observer inverts.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from hfmcd.errors import ParameterError
from hfmcd.estimation import DisturbanceObserver

DT = 0.002
J, B = 4.6, 0.5


def plant_omega(tau: np.ndarray, d: np.ndarray, j: float = J, b: float = B,
                omega0: float = 0.0) -> np.ndarray:
    """ω[k] for k = 0..n of the exact ZOH plant, inputs tau[k], d[k] held over [k, k+1)."""
    p = math.exp(-b * DT / j)
    c = -math.expm1(-b * DT / j) / b
    w = np.empty(len(tau) + 1)
    w[0] = omega0
    for k in range(len(tau)):
        w[k + 1] = p * w[k] + c * (tau[k] + d[k])
    return w


def run_dob(dob: DisturbanceObserver, tau: np.ndarray, w: np.ndarray) -> np.ndarray:
    """d̂[k+1] for k = 0..n−1 (the estimate of d over [k, k+1), available at k+1)."""
    s = dob.initial_state(float(w[0]))
    out = np.empty(len(tau))
    for k in range(len(tau)):
        s, out[k] = dob.step(s, float(tau[k]), float(w[k + 1]))
    return out


def measured_response(dob: DisturbanceObserver, omega_rad_s: float) -> complex:
    """Frequency response d -> d̂ of the implementation, by least squares on a sinusoid
    after 20 time constants of the cut-off; τ is a different sinusoid, which must cancel."""
    g = dob.cutoff_rad_s
    n_settle = int(20 / g / DT)
    n = n_settle + int(max(2 * 2 * math.pi / omega_rad_s, 1.0) / DT)     # >= 2 periods
    k = np.arange(n)
    d = np.cos(omega_rad_s * k * DT)
    tau = 7.0 * np.sin(3.1 * k * DT + 0.4)
    d_hat = run_dob(dob, tau, plant_omega(tau, d))
    # d̂[k+1] is the response at sample k+1 to the input held from k: fit against the
    # complex exponential at the output's sample times
    kk = np.arange(n_settle, n)
    basis = np.column_stack([np.cos(omega_rad_s * (kk + 1) * DT),
                             np.sin(omega_rad_s * (kk + 1) * DT)])
    coef, *_ = np.linalg.lstsq(basis, d_hat[kk], rcond=None)
    # y = Re(H e^{jωt}) = Re(H) cos ωt − Im(H) sin ωt
    return complex(coef[0], -coef[1])


@pytest.mark.parametrize("omega", [0.5, 5.0, 20.0, 60.0, 200.0])
def test_frequency_response_is_the_zoh_equivalent_of_the_low_pass(omega):
    """With the nominal model exact, d -> d̂ is (1 − a)/(z − a), a = e^{−gT}: the ZOH
    equivalent of g/(s+g) (scipy's cont2discrete gives the same). Tolerance 1e-6: the
    least-squares fit after 20 cut-off time constants (residual transient e^-20 ≈ 2e-9)."""
    dob = DisturbanceObserver(J, B, 20.0, DT)
    num, den, _ = cont2discrete(([20.0], [1.0, 20.0]), DT, method="zoh")
    z = np.exp(1j * omega * DT)
    h_zoh = np.polyval(num[0], z) / np.polyval(den, z)
    a = math.exp(-20.0 * DT)
    assert h_zoh == pytest.approx((1 - a) / (z - a), rel=1e-12)
    assert abs(measured_response(dob, omega) - h_zoh) < 1e-6


@pytest.mark.parametrize("omega", [0.5, 5.0, 20.0, 60.0])
@pytest.mark.parametrize("cutoff", [5.0, 20.0, 100.0])
def test_frequency_response_matches_the_continuous_design(omega, cutoff):
    """Against the continuous Q(jω) = g/(jω + g): a ZOH-equivalent differs from its
    continuous original by the half-sample delay e^{−jωT/2} and second-order terms:
    H/Q = e^{−jωT/2} (1 + ε) with |ε| <= ((ωT)² + (gT)²)/2 (expanding e^{jωT} and e^{−gT}
    to second order in T). Claim: |H/Q − e^{−jωT/2}| within that bound, and |H/Q − 1|
    within ωT/2 plus it."""
    dob = DisturbanceObserver(J, B, cutoff, DT)
    h = measured_response(dob, omega)
    q = cutoff / (1j * omega + cutoff)
    second = ((omega * DT) ** 2 + (cutoff * DT) ** 2) / 2
    assert abs(h / q - np.exp(-0.5j * omega * DT)) <= second + 1e-6
    assert abs(h / q - 1) <= omega * DT / 2 + second + 1e-6


def test_constant_disturbance_is_recovered_exactly():
    """A step of d = −15 N·m (a slope) while τ varies: d̂ → d with the cut-off's time
    constant; after 40 time constants (e^-40 ≈ 4e-18) it equals d to rounding."""
    n = int(2.0 / DT)
    tau = 10 * np.sin(np.arange(n) * DT * 2.0)
    d = np.full(n, -15.0)
    d_hat = run_dob(DisturbanceObserver(J, B, 20.0, DT), tau, plant_omega(tau, d))
    assert abs(d_hat[-1] + 15.0) < 1e-9
    # and it is a first-order lag, not instantaneous: 63 % after one time constant
    k_tau = int(round(1 / 20.0 / DT))
    assert d_hat[k_tau - 1] == pytest.approx(-15.0 * (1 - math.exp(-20.0 * k_tau * DT)),
                                             rel=1e-9)


def test_modelling_error_gives_5_14():
    """(5.14): d̂ = d + (ΔJ s + ΔB) ω with ΔJ = J_n − J, ΔB = B_n − B. At a steady speed
    the ΔJ s term vanishes: d̂ = d + ΔB ω (exact at DC for the discrete inverse too)."""
    n = int(2.0 / DT)
    d = np.full(n, 3.0)
    tau = np.full(n, 2.0)
    w = plant_omega(tau, d, omega0=10.0)         # at its steady speed (τ + d)/B = 10 rad/s
    assert w[-1] == pytest.approx(10.0, rel=1e-12)
    dob = DisturbanceObserver(J * 1.3, B + 0.2, 20.0, DT)
    d_hat = run_dob(dob, tau, w)
    assert d_hat[-1] == pytest.approx(3.0 + 0.2 * w[-1], rel=1e-6)


def test_zero_damping_model_is_served():
    dob = DisturbanceObserver(J, 0.0, 20.0, DT)
    assert dob.c == pytest.approx(DT / J, rel=1e-15)
    n = int(1.0 / DT)
    tau, d = np.zeros(n), np.full(n, 4.0)
    w = plant_omega(tau, d, b=1e-12)             # B = 0 up to rounding
    assert run_dob(dob, tau, w)[-1] == pytest.approx(4.0, rel=1e-6)


def test_non_finite_input_holds_the_estimate_and_is_counted():
    dob = DisturbanceObserver()
    s = dob.initial_state()
    s, d1 = dob.step(s, 1.0, 0.01)
    s2, d2 = dob.step(s, math.nan, 0.02)
    assert d2 == d1 and s2.eta == s.eta and s2.rejected == 1
    s3, d3 = dob.step(s2, 1.0, math.inf)
    assert d3 == d1 and s3.rejected == 2


@pytest.mark.parametrize("kwargs, name", [
    ({"J_n": -4.6}, "J_n"),                          # negative inertia
    ({"J_n": 0.0}, "J_n"),
    ({"B_n": -1.0}, "B_n"),
    ({"cutoff_rad_s": 0.0}, "cutoff_rad_s"),
    ({"cutoff_rad_s": 300.0}, "cutoff_rad_s"),       # g dt = 0.6 > 0.5 at 2 ms
    ({"dt": 0.0}, "dt"),
    ({"dt": 0.5}, "dt"),
])
def test_bad_parameters_are_refused(kwargs, name):
    with pytest.raises(ParameterError) as exc:
        DisturbanceObserver(**kwargs)
    assert exc.value.name == name and "must" in exc.value.allowed
