"""Generalised impedance controller against (2.1), (2.3), (2.10), (2.11), (2.14).

The plant is the linear axis J θ̈ + B θ̇ = r + u_fb + d, ZOH-discretised inside the test.

Tolerances (argued once, used throughout):

- Discretisation, frequency domain. The sampled loop equals the continuous one with the
  plant delayed by about half a sample (ZOH) and C(s) evaluated at Tustin's warped
  frequency. So L_d ≈ L·e^{−jω dt/2}, and H_d = P_d/(1 + L_d) differs from H_c by a factor
  e^{−jω dt/2}/(1 + T·δ) with |δ| ≈ ω dt/2, T = L/(1 + L): a relative error of at most
  (ω dt/2)(1 + |T|), plus second-order terms that (ω dt)² bounds generously (the ZOH and
  warping terms are (ω dt)²/24 and (ω dt)²/12 times slopes ≤ 2).
- Derivative filter. The block realises J_d s as J_d s/(s/ω_f + 1); against the ideal
  closed form H = 1/(J s + B + C) the filtered C differs by δC = −J_d s (s/ω_f)/(1 + s/ω_f),
  an exact relative change |δC·H_f| of the response (computed, not guessed).
- Discretisation, time domain. The sampled response lags the continuous one by about half
  a sample (measured 0.2–0.5 dt); one full sample, dt·max|ẏ|, bounds it with margin.
- Steady states: ZOH and Tustin keep DC gains exactly, so after the transients have died
  (e^{−20} and less) steady values agree to 1e-6 relative.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from hfmcd.control.discrete import DiscreteSS, DiscreteTF
from hfmcd.control.impedance import (
    ImpedanceConfig,
    ImpedanceController,
    split_to_wheels,
    wheels_to_axes,
)
from hfmcd.errors import ParameterError

DT = 0.002
J, B = 9.2, 1.0            # ChairModel forward axis
W_BAND = np.logspace(-2, np.log10(3.0), 40)       # rad/s, where a rider acts


def plant_tf(Jp=J, Bp=B):
    return DiscreteTF(num=(1.0,), den=(Jp, Bp), dt=DT, method="zoh")


def disc_tol(w, T):
    return (w * DT / 2.0) * (1.0 + np.abs(T)) + (w * DT) ** 2


def simulate(ctrl, d, r=None, Jp=J, Bp=B):
    """Closed loop in the time domain: returns (θ, ω) at the samples."""
    n = len(d)
    r = np.zeros(n) if r is None else r
    plant = DiscreteSS(A=((-Bp / Jp, 0.0), (1.0, 0.0)), B=((1.0 / Jp,), (0.0,)),
                       C=((1.0, 0.0), (0.0, 1.0)), D=((0.0,), (0.0,)), dt=DT, method="zoh")
    x, s = (0.0, 0.0), ctrl.initial_state()
    th, w = np.empty(n), np.empty(n)
    for k in range(n):
        w[k], th[k] = x
        s, out = ctrl.step(s, float(r[k]), x[0])
        x, _ = plant.step(x, float(r[k]) + out.torque_nm + float(d[k]))
    return th, w


def filtered_c(cfg, s):
    """C(s) as the block realises it (module docstring): J_d s/(s/ω_f + 1) + B_d + K_d/s."""
    return cfg.J_d * s / (s / cfg.derivative_cutoff_rad_s + 1.0) + cfg.B_d + cfg.K_d / s


def check_velocity_response(cfg, ideal_velocity_response, w=W_BAND):
    """Discrete closed loop ω/d against a closed form of the text, with the argued bounds."""
    ctrl = ImpedanceController(cfg, DT)
    P, C = plant_tf().frequency_response(w), ctrl.controller_tf.frequency_response(w)
    h_d = P / (1.0 + P * C)
    s = 1j * w
    pc = 1.0 / (J * s + B)
    h_f = 1.0 / (J * s + B + filtered_c(cfg, s))           # continuous, filtered C
    t_c = pc * filtered_c(cfg, s) * h_f * (J * s + B)      # T = L/(1 + L)
    h_i = ideal_velocity_response(s)
    delta_c = cfg.J_d * s * (s / cfg.derivative_cutoff_rad_s) / (1.0 + s / cfg.derivative_cutoff_rad_s)
    tol = disc_tol(w, t_c) * np.abs(h_f / h_i) + np.abs(delta_c * h_f)
    err = np.abs(h_d / h_i - 1.0)
    assert np.all(err <= tol), float(np.max(err / tol))
    return err


def test_velocity_control_is_2_10():
    cfg = ImpedanceConfig.velocity_control(J, B, B_d=20.0, J_d=2.0)
    err = check_velocity_response(cfg, lambda s: 1.0 / ((J + 2.0) * s + (B + 20.0)))
    # the comparison has teeth: the uncontrolled chair is far from (2.10)
    s = 1j * W_BAND
    assert np.max(np.abs((1.0 / (J * s + B)) * ((J + 2.0) * s + 21.0) - 1.0)) > 1.0
    assert np.max(err) < 0.1


def test_position_control_is_2_11():
    cfg = ImpedanceConfig.position_control(J, B, K_d=50.0, B_d=20.0, J_d=2.0)
    check_velocity_response(cfg, lambda s: s / ((J + 2.0) * s ** 2 + (B + 20.0) * s + 50.0))


@pytest.mark.parametrize("gains", [(0.0, 5.0, 0.0), (4.0, 0.0, 0.0), (0.0, 0.0, 30.0),
                                   (1.0, 10.0, 200.0)])
def test_any_gains_give_2_14(gains):
    J_d, B_d, K_d = gains
    cfg = ImpedanceConfig(J_n=J, B_n=B, J_d=J_d, B_d=B_d, K_d=K_d)
    # (2.14) is the position response; the velocity response is s·T_pd
    check_velocity_response(cfg, lambda s: s / ((J + J_d) * s ** 2 + (B + B_d) * s + K_d))


def test_discretisation_alone_up_to_a_tenth_of_the_sample_rate():
    cfg = ImpedanceConfig(J_n=J, B_n=B, J_d=2.0, B_d=20.0, K_d=50.0)
    w = np.logspace(-2, np.log10(0.1 / DT), 60)
    check_velocity_response(cfg, lambda s: 1.0 / (J * s + B + filtered_c(cfg, s)), w=w)


def test_force_control_realises_the_target_impedance():
    cfg = ImpedanceConfig.force_control(J, B, inertia=12.0, damping=15.0, stiffness=40.0)
    assert (cfg.J_d, cfg.B_d, cfg.K_d) == pytest.approx((12.0 - J, 15.0 - B, 40.0))
    check_velocity_response(cfg, lambda s: s / (12.0 * s ** 2 + 15.0 * s + 40.0))
    with pytest.raises(ParameterError) as e:
        ImpedanceConfig.force_control(J, B, inertia=J / 2, damping=15.0)
    assert e.value.name == "inertia"


# --------------------------------------------------------------- disturbance observer
@pytest.mark.parametrize("mismatch", [(1.0, 1.0), (1.3, 0.7), (0.8, 2.0)])
def test_disturbance_observer_is_the_dob_of_2_1(mismatch):
    """The DOB special case equals (2.1) with Q = 1/(τs + 1) — disturbance and reference
    response, also when the plant differs from the nominal model (P ≠ P_n)."""
    tau = 0.05
    cfg = ImpedanceConfig.disturbance_observer(J, B, tau)
    assert (cfg.J_d, cfg.B_d, cfg.K_d) == pytest.approx((0.0, J / tau, B / tau))
    Jp, Bp = J * mismatch[0], B * mismatch[1]
    ctrl = ImpedanceController(cfg, DT)
    w = np.logspace(-2, np.log10(0.1 / DT), 50)
    s = 1j * w
    P_d = plant_tf(Jp, Bp).frequency_response(w)
    Pn_d = plant_tf().frequency_response(w)
    C_d = ctrl.controller_tf.frequency_response(w)
    P, Pn, Q = 1.0 / (Jp * s + Bp), 1.0 / (J * s + B), 1.0 / (tau * s + 1.0)
    den = 1.0 + Q * (P / Pn - 1.0)
    yd_21, yr_21 = P * (1.0 - Q) / den, P / den                        # (2.1)
    yd_d = P_d / (1.0 + P_d * C_d)                                     # d → ω
    yr_d = P_d * (1.0 + C_d * Pn_d) / (1.0 + P_d * C_d)               # r → ω (plant gets r + u_fb)
    L = P * (J * s + B) / (tau * s)          # P·C with C = P_n⁻¹/(τs), fig. 2.12
    T = L / (1.0 + L)
    # both paths carry the same half-sample delay arguments; the r path has the nominal
    # model's extra ZOH (same bound again)
    assert np.all(np.abs(yd_d / yd_21 - 1.0) <= disc_tol(w, T))
    assert np.all(np.abs(yr_d / yr_21 - 1.0) <= 2.0 * disc_tol(w, T))


def test_disturbance_observer_matches_2_3_for_a_matched_model():
    tau = 0.05
    cfg = ImpedanceConfig.disturbance_observer(J, B, tau)
    K = 1.0   # ΔK = 0: the only Q the impedance form represents, (2.2)
    check_velocity_response(cfg, lambda s: (tau * s + (1.0 - K)) / (tau * s + 1.0) / (J * s + B),
                            w=np.logspace(-2, np.log10(0.1 / DT), 50))


# --------------------------------------------------------------- time domain
B_DOB = 5.0   # the DOB keeps the plant's own pole −B/J: a lossier axis keeps the run short


@pytest.mark.parametrize("cfg", [
    ImpedanceConfig(J_n=J, B_n=B, J_d=2.0, B_d=20.0, K_d=50.0),
    ImpedanceConfig(J_n=J, B_n=B, B_d=20.0),
    ImpedanceConfig.disturbance_observer(J, B_DOB, 0.05),
], ids=["position", "velocity", "dob"])
def test_step_response_against_the_continuous_loop(cfg):
    Bp = cfg.B_n
    s_c = ImpedanceController(cfg, DT).controller_tf      # its continuous (num, den)
    N, D = np.array(s_c.num), np.array(s_c.den)
    cl = np.polyadd(np.polymul([J, Bp], D), N)            # ω/d = D/((Js + B) D + N)
    slowest = np.min(np.abs(np.roots(cl).real))
    n = int(20.0 / slowest / DT)   # 20 closed-loop time constants: transient below e^{-20}
    t = np.arange(n) * DT
    d0 = 10.0
    th, w = simulate(ImpedanceController(cfg, DT), np.full(n, d0), Bp=Bp)
    _, wc = signal.step((d0 * D, cl), T=t)
    _, thc = signal.step((d0 * D, np.polymul(cl, [1.0, 0.0])), T=t)
    assert np.max(np.abs(w - wc)) <= DT * np.max(np.abs(np.gradient(wc, DT)))
    assert np.max(np.abs(th - thc)) <= DT * np.max(np.abs(np.gradient(thc, DT)))
    # steady states of (2.14): position d/K_d when K_d > 0, velocity d/(B + B_d) otherwise
    if cfg.K_d > 0:
        assert th[-1] == pytest.approx(d0 / cfg.K_d, rel=1e-6)
    else:
        assert w[-1] == pytest.approx(d0 / (Bp + cfg.B_d), rel=1e-6)


def test_position_returns_velocity_does_not_fig_2_6():
    n = 20000
    d = np.zeros(n)
    d[:1000] = 20.0                # a 2 s push, then nothing
    th_p, _ = simulate(ImpedanceController(ImpedanceConfig.position_control(J, B, K_d=50.0, B_d=20.0), DT), d)
    th_v, w_v = simulate(ImpedanceController(ImpedanceConfig.velocity_control(J, B, B_d=20.0), DT), d)
    # position control: back to the start (to 1e-3 of the excursion after 36 s of decay)
    assert abs(th_p[-1]) < 1e-3 * np.max(np.abs(th_p))
    # velocity control: it stops where the push left it, ∫ d dt/(B + B_d) = 40/21 rad
    assert abs(w_v[-1]) < 1e-6
    assert th_v[-1] == pytest.approx(20.0 * 1000 * DT / 21.0, rel=1e-3)


def test_no_torque_at_switch_on_while_rolling():
    ctrl = ImpedanceController(ImpedanceConfig(J_n=J, B_n=B, J_d=1.0, B_d=20.0, K_d=5.0), DT)
    w0 = 2.0
    s = ctrl.initial_state(w0)
    for _ in range(500):           # steady rolling: drive torque B·ω balances the loss
        s, out = ctrl.step(s, B * w0, w0)
        assert abs(out.torque_nm) < 1e-9 and abs(out.error_rad_s) < 1e-12


def test_leash_bounds_the_error_against_an_obstacle():
    cfg = ImpedanceConfig(J_n=J, B_n=B, B_d=20.0, max_error_rad_s=1.5)
    ctrl = ImpedanceController(cfg, DT)
    free = ImpedanceController(ImpedanceConfig(J_n=J, B_n=B, B_d=20.0), DT)
    s, f = ctrl.initial_state(), free.initial_state()
    for _ in range(2500):          # rider pushes 20 N·m for 5 s, chair blocked (ω = 0)
        s, out = ctrl.step(s, 20.0, 0.0)
        f, out_free = free.step(f, 20.0, 0.0)
    assert out.error_rad_s == pytest.approx(1.5) and out.torque_nm == pytest.approx(30.0)
    assert out_free.torque_nm > 150.0     # without the leash it keeps winding up


# --------------------------------------------------------------- validation
@pytest.mark.parametrize("field,value", [
    ("J_n", -1.0), ("J_n", 0.0), ("B_n", -0.5), ("J_d", -1.0), ("B_d", -1.0), ("K_d", -1.0),
    ("J_d", math.nan), ("derivative_cutoff_rad_s", 0.0), ("max_error_rad_s", 0.0),
    ("method", "euler"),
])
def test_bad_parameters_are_refused_by_name(field, value):
    kw = dict(J_n=J, B_n=B, J_d=1.0, B_d=1.0, K_d=1.0)
    kw[field] = value
    with pytest.raises(ParameterError) as e:
        ImpedanceConfig(**kw)
    assert e.value.name == field and repr(value) in str(e.value)


def test_unstable_nominal_model_is_named():
    with pytest.raises(ParameterError) as e:
        ImpedanceConfig(J_n=J, B_n=-0.1)
    assert "unstable" in str(e.value)


def test_dt_too_coarse_for_the_closed_loop_is_refused():
    # B_d = 1000 puts the nominal closed-loop pole at ≈ 1000/9.2 = 109 rad/s
    cfg = ImpedanceConfig(J_n=J, B_n=B, B_d=1000.0)
    ImpedanceController(cfg, 0.004)                 # 0.44 ≤ 0.5
    with pytest.raises(ParameterError) as e:
        ImpedanceController(cfg, 0.005)             # 0.54 > 0.5
    assert e.value.name == "dt" and "closed-loop" in str(e.value)
    with pytest.raises(ParameterError) as e:        # a derivative filter beyond the bound
        ImpedanceController(ImpedanceConfig(J_n=J, B_n=B, J_d=1.0, derivative_cutoff_rad_s=500.0), DT)
    assert e.value.name == "dt"


# --------------------------------------------------------------- wheel split
@pytest.mark.parametrize("fwd,lat", [(10.0, 0.0), (0.0, 4.0), (7.0, -3.0)])
def test_split_to_wheels(fwd, lat):
    left, right = split_to_wheels(fwd, lat)
    assert (left, right) == pytest.approx((fwd / 2 - lat / 2, fwd / 2 + lat / 2))
    assert wheels_to_axes(left, right) == pytest.approx((fwd, lat))
    # lateral is right minus left (4.8): a positive τ_lat drives the right wheel more
    if lat > 0:
        assert right > left


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_sample_gives_no_torque_and_poisons_nothing(bad):
    ctrl = ImpedanceController(ImpedanceConfig(J_n=J, B_n=B, J_d=1.0, B_d=20.0, K_d=5.0), DT)
    s = ctrl.initial_state()
    for _ in range(10):
        s, _ = ctrl.step(s, 5.0, 0.1)
    s_bad, out = ctrl.step(s, 5.0, bad)
    assert out.torque_nm == 0.0 and math.isnan(out.error_rad_s) and s_bad == s
    s_bad, out = ctrl.step(s, bad, 0.1)
    assert out.torque_nm == 0.0 and s_bad == s
    assert math.isfinite(ctrl.step(s_bad, 5.0, 0.1)[1].torque_nm)
