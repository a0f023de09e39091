"""Lateral rejection, force type and position type, against (4.9)–(4.13) and on a cross slope.

The yaw plant J Δθ̈ + B Δθ̇ = Δτ + d_lat (Δθ = θ_r − θ_l, ChairModel's J_yaw, B_yaw) is
ZOH-discretised inside the test; heading ψ = r·Δθ/track.

Tolerances:
- frequency domain, as argued in test_impedance.py: (ω dt/2)(1 + |T|) + (ω dt)²;
- time domain: the sampled loop lags the continuous one by about half a sample, so one
  sample of the largest slope bounds the difference. The force type's cancellation is one
  period later still (the torque that explains a change of rate is known only when the
  rate has changed): one more sample of slope, plus the uncancelled impulse d·dt that
  moves Δθ by at most d·dt/B in the end.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from hfmcd.control.discrete import DiscreteSS, DiscreteTF
from hfmcd.control.impedance import ImpedanceConfig, ImpedanceController
from hfmcd.control.lateral import (
    LateralForceConfig,
    LateralForceType,
    LateralPositionConfig,
    LateralPositionType,
)
from hfmcd.errors import ParameterError
from hfmcd.types import ChairModel

DT = 0.002
CHAIR = ChairModel()
J, B = CHAIR.J_yaw, CHAIR.B_yaw
R, TRACK = CHAIR.wheel_radius_m, CHAIR.track_m


def yaw_plant():
    return DiscreteSS(A=((-B / J, 0.0), (1.0, 0.0)), B=((1.0 / J,), (0.0,)),
                      C=((1.0, 0.0), (0.0, 1.0)), D=((0.0,), (0.0,)), dt=DT, method="zoh")


def simulate(kind, d, seconds, rider=None, c1=None, cfg=None):
    """Closed loop with 'none', 'force' or 'position'; returns Δθ, Δθ̇, τ_lat arrays.

    ``c1`` adds an external velocity-type lateral impedance beside the block; ``rider`` is
    the rider's τ_h,r − τ_h,l per tick (the known torque of both types).
    """
    n = int(round(seconds / DT))
    d = np.broadcast_to(np.asarray(d, dtype=float), (n,))
    rider = np.zeros(n) if rider is None else rider
    plant = yaw_plant()
    if kind == "force":
        blk = LateralForceType(cfg or LateralForceConfig(), DT)
    elif kind == "position":
        blk = LateralPositionType(cfg or LateralPositionConfig(), DT)
    c1_blk = ImpedanceController(c1, DT) if c1 is not None else None
    s = blk.initial_state() if kind != "none" else None
    s1 = c1_blk.initial_state() if c1_blk else None
    x, applied = (0.0, 0.0), 0.0
    th, w, tau = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        w[k], th[k] = x
        u = 0.0
        if kind == "force":
            s, out = blk.step(s, x[0], applied, float(rider[k]))
            u = out.torque_nm
        elif kind == "position":
            s, out = blk.step(s, float(rider[k]), x[0], R * x[1] / TRACK)
            u = out.torque_nm
        if c1_blk:
            s1, o1 = c1_blk.step(s1, float(rider[k]), x[0])
            u += o1.torque_nm
        tau[k] = u
        applied = u + float(rider[k])          # what acted over this period, known next tick
        x, _ = plant.step(x, applied + float(d[k]))
    return th, w, tau


# ======================================================================= force type
@pytest.mark.parametrize("B_d", [0.0, 10.0, 4.0], ids=["alone", "with-C1", "C1-weaker"])
def test_force_type_step_response_is_4_9(B_d):
    """Δθ̇/d_lat = P/(1 + P C_1)·τs/(τs + 1): (4.9) with C_2 of (4.10), C_1 = B_d inside
    the block (fig. 4.17's red blocks; the default B_d = 10 is the forward attenuation's
    per-wheel half)."""
    cfg = LateralForceConfig(B_d=B_d)
    tau = cfg.tau_s
    d0, seconds = 5.0, 20.0 * J / (B + B_d)
    th, w, _ = simulate("force", d0, seconds, cfg=cfg)
    t = np.arange(len(w)) * DT
    num = np.array([d0 * tau, 0.0])                                   # d·τs
    den = np.polymul([J, B + B_d], [tau, 1.0])                        # (Js + B + B_d)(τs + 1)
    _, wc = signal.step((num, den), T=t)
    _, thc = signal.step((num, np.polymul(den, [1.0, 0.0])), T=t)
    slope_w = np.max(np.abs(np.gradient(wc, DT)))
    assert np.max(np.abs(w - wc)) <= 2.0 * DT * slope_w + DT * d0 / J
    assert np.max(np.abs(th - thc)) <= 2.0 * DT * np.max(np.abs(wc)) + DT * d0 / (B + B_d)
    # rejected at steady state; the heading offset is (τ + dt)·d/(B + B_d)
    assert abs(w[-1]) < 1e-6 * d0 / (B + B_d)
    assert th[-1] == pytest.approx((tau + DT) * d0 / (B + B_d), rel=1e-3)


def test_force_type_frequency_response_is_4_9():
    cfg = LateralForceConfig(B_d=0.0)          # the observer's part (4.10) alone
    blk = LateralForceType(cfg, DT)
    w = np.logspace(-2, np.log10(0.1 / DT), 50)
    s, z = 1j * w, np.exp(1j * w * DT)
    P_d = DiscreteTF(num=(1.0,), den=(J, B), dt=DT, method="zoh").frequency_response(w)
    # the block's raw estimate is exactly z⁻¹ d (module docstring), then Q_d, then −:
    h_d = P_d * (1.0 - blk.q.frequency_response(w) / z)
    Q = 1.0 / (cfg.tau_s * s + 1.0)
    h_c = 1.0 / (J * s + B) * (1.0 - Q)                               # (4.9) + (4.10)
    # (1 − Q z⁻¹) against (1 − Q): the extra sample costs |Q|·ω dt relative to |1 − Q|,
    # the ZOH plant ω dt/2, and second order (ω dt)²
    tol = np.abs(Q) * w * DT / np.abs(1.0 - Q) * 1.1 + w * DT / 2.0 + (w * DT) ** 2
    assert np.all(np.abs(h_d / h_c - 1.0) <= tol)


def test_force_type_keeps_estimating_through_the_torque_limit():
    cfg = LateralForceConfig(max_torque_nm=40.0)
    blk = LateralForceType(cfg, DT)
    s = blk.initial_state()
    x, applied, plant = (0.0, 0.0), 0.0, yaw_plant()
    for _ in range(3000):
        s, out = blk.step(s, x[0], applied)
        applied = out.torque_nm
        x, _ = plant.step(x, applied + 100.0)     # 100 N·m: more than the motors may give
    assert out.torque_nm == -40.0 and out.saturated
    assert out.disturbance_estimate_nm == pytest.approx(100.0, rel=1e-6)
    assert out.torque_l_nm == 20.0 and out.torque_r_nm == -20.0


# ==================================================================== position type
@pytest.mark.parametrize("J_d,B_d", [(0.0, 0.0), (1.0, 3.0)])
def test_position_type_frequency_response_is_4_13(J_d, B_d):
    cfg = LateralPositionConfig(J_d=J_d, B_d=B_d)
    blk = LateralPositionType(cfg, DT)
    w = np.logspace(-2, np.log10(3.0), 40)
    s = 1j * w
    P_d = DiscreteTF(num=(1.0,), den=(J, B), dt=DT, method="zoh").frequency_response(w)
    G_d = DiscreteTF(num=(1.0,), den=(J, B, 0.0), dt=DT, method="zoh").frequency_response(w)
    Cv_d = blk.rate_tf.frequency_response(w)
    h_d = G_d / (1.0 + Cv_d * P_d + cfg.K_P * G_d)                    # Δθ/d_lat, sampled
    h_i = 1.0 / ((J + J_d) * s ** 2 + (B + B_d + cfg.K_D) * s + cfg.K_P)   # (4.13)
    wf = cfg.derivative_cutoff_rad_s
    cv_f = J_d * s / (s / wf + 1.0) + B_d + cfg.K_D
    h_f = 1.0 / (s * (J * s + B + cv_f) + cfg.K_P)                    # with the filtered J_d
    L = (cv_f * s + cfg.K_P) / (s * (J * s + B))
    T = L / (1.0 + L)
    delta = J_d * s * s * (s / wf) / (1.0 + s / wf)                  # filter's exact change
    tol = ((w * DT / 2.0) * (1.0 + np.abs(T)) + (w * DT) ** 2) * np.abs(h_f / h_i) + np.abs(delta * h_f)
    assert np.all(np.abs(h_d / h_i - 1.0) <= tol)


def test_position_type_step_response_is_4_13():
    cfg = LateralPositionConfig()
    d0 = 5.0
    th, w, _ = simulate("position", d0, 10.0, cfg=cfg)
    t = np.arange(len(th)) * DT
    den = [J, B + cfg.K_D, cfg.K_P]
    _, thc = signal.step(([d0], den), T=t)
    assert np.max(np.abs(th - thc)) <= DT * np.max(np.abs(np.gradient(thc, DT)))
    # a constant d_lat leaves the constant error d/K_P (the text's remark after (4.13))
    assert th[-1] == pytest.approx(d0 / cfg.K_P, rel=1e-6)


def test_position_leash_limits_the_angle_error():
    cfg = LateralPositionConfig(K_P=100.0, max_angle_error_rad=0.2, max_torque_nm=500.0)
    th, w, tau = simulate("position", 50.0, 10.0, cfg=cfg)    # 50 N·m > K_P·0.2 = 20 N·m
    assert np.max(np.abs(tau)) <= 100.0 * 0.2 + cfg.K_D * np.max(np.abs(w)) + 1e-9
    # the stiffness stays at its leash (20 N·m) and the chair yields at the rate where the
    # damping K_D carries the rest: B w = d − 20 − K_D w
    w_end = (50.0 - 20.0) / (B + cfg.K_D)
    assert w[-1] == pytest.approx(w_end, rel=1e-6)
    assert tau[-1] == pytest.approx(-20.0 - cfg.K_D * w_end, rel=1e-6)


# ====================================================================== cross slope
def test_heading_drift_over_10_m_on_a_cross_slope():
    """Figs. 4.19–4.22 in miniature: 1 m/s for 10 m across a slope giving d_lat = 5 N·m."""
    d0, seconds = 5.0, 10.0
    heading = {}
    for kind in ("none", "force", "position"):
        th, w, _ = simulate(kind, d0, seconds)
        heading[kind] = R * th[-1] / TRACK
    t_end = (int(round(seconds / DT)) - 1) * DT
    # no control: Δθ = d/B·(t − J/B·(1 − e^{−Bt/J})); one sample of slope d/B
    th_none = d0 / B * (t_end - J / B * (1.0 - np.exp(-B * t_end / J)))
    assert heading["none"] == pytest.approx(R * th_none / TRACK, abs=R / TRACK * DT * d0 / B)
    # position type: d/K_P (settled: ω_n = 5 rad/s, ζ = 0.7)
    pos = LateralPositionConfig()
    assert heading["position"] == pytest.approx(R * d0 / (pos.K_P * TRACK), rel=1e-6)
    # force type with C_1: the offset (τ + dt)·d/(B + B_d), settled (J/(B + B_d) = 0.39 s)
    lf = LateralForceConfig()
    tau, b_lat = lf.tau_s, B + lf.B_d
    assert heading["force"] == pytest.approx(R * (tau + DT) * d0 / b_lat / TRACK, rel=1e-3)
    # the headline: both types keep the heading, without control the chair spins round
    assert abs(heading["none"]) > 50 * abs(heading["force"]) > 0
    assert abs(heading["none"]) > 50 * abs(heading["position"]) > 0
    # and they push against the disturbance: the right wheel back (d_lat > 0 turns left)
    for kind in ("force", "position"):
        _, _, tau_lat = simulate(kind, d0, 1.0)
        assert tau_lat[-1] < 0


@pytest.mark.parametrize("kind", ["force", "position"])
def test_the_rider_still_steers(kind):
    n = 1500
    rider = np.zeros(n)
    rider[:500] = 10.0                    # 1 s of pushing the right rim harder
    th, _, tau = simulate(kind, 0.0, n * DT, rider=rider)
    assert np.max(np.abs(tau)) < 1e-9     # nothing to reject: round-off only
    assert th[-1] > 0.5                   # and the chair turned left as the rider asked


# ======================================================================= validation
@pytest.mark.parametrize("cls,field,value", [
    (LateralForceConfig, "tau_s", 0.0), (LateralForceConfig, "J_n", -4.0),
    (LateralForceConfig, "B_n", -1.0), (LateralForceConfig, "max_torque_nm", 0.0),
    (LateralPositionConfig, "K_P", 0.0), (LateralPositionConfig, "K_D", -1.0),
    (LateralPositionConfig, "J_d", -1.0), (LateralPositionConfig, "track_m", 0.0),
    (LateralPositionConfig, "max_angle_error_rad", -0.1),
])
def test_bad_parameters_are_refused_by_name(cls, field, value):
    with pytest.raises(ParameterError) as e:
        cls(**{field: value})
    assert e.value.name == field


def test_dt_too_coarse_is_refused():
    with pytest.raises(ParameterError) as e:
        LateralForceType(LateralForceConfig(tau_s=0.001), DT)          # Q pole 1000 rad/s
    assert e.value.name == "dt"
    with pytest.raises(ParameterError) as e:
        LateralPositionType(LateralPositionConfig(K_D=5000.0), DT)     # pole ≈ 1250 rad/s
    assert e.value.name == "dt"
    LateralPositionType(LateralPositionConfig(K_D=5000.0), 0.0002)


def test_from_chair():
    chair = ChairModel(J_yaw=5.0, B_yaw=2.0, track_m=0.6)
    assert LateralForceConfig.from_chair(chair).J_n == 5.0
    p = LateralPositionConfig.from_chair(chair, K_P=50.0)
    assert (p.J_n, p.B_n, p.track_m, p.K_P) == (5.0, 2.0, 0.6, 50.0)


def test_a_non_finite_sample_gives_no_torque_and_poisons_nothing():
    f = LateralForceType(LateralForceConfig(), DT)
    s = f.initial_state()
    s2, out = f.step(s, float("nan"), 1.0)
    assert s2 == s and out.torque_nm == 0.0
    p = LateralPositionType(LateralPositionConfig(), DT)
    s = p.initial_state()
    for args in ((float("nan"), 0.1, 0.0), (0.0, float("inf"), 0.0), (0.0, 0.1, float("nan"))):
        s2, out = p.step(s, *args)
        assert s2 == s and out.torque_nm == 0.0
