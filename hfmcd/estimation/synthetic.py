"""Synthetic sensor data from the observer's own model, for tests and benchmarks (L1, pure).

Not the plant simulator (hfmcd.sim): this integrates exactly the linear model the
operational observer assumes, (3.7) and (3.8), with inputs held over each sample (ZOH),
and produces the three sensors of table 3.1 with seeded noise. It lets the observers be
checked against a truth that matches their model, so that what a test measures is the
estimator, not model mismatch.

Sample k sees the state x[k] and the inputs held over [k-1, k), which are still acting
at the sampling instant (the convention of OperationalStateObserver.step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hfmcd.estimation._common import zoh
from hfmcd.types import GRAVITY_M_S2, ChairModel


@dataclass(frozen=True)
class SyntheticRun:
    """Truth and sensors, one row per sample k = 0..n (arrays of length n + 1).

    Inputs tau_theta_nm, d_theta_nm, d_phi_nm have length n + 1 too; entry k is held over
    [k, k+1), so the observer's step at sample k takes tau_theta_nm[k - 1].
    """

    dt: float
    theta_dot: np.ndarray
    phi_dot: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    tau_theta_nm: np.ndarray
    d_theta_nm: np.ndarray
    d_phi_nm: np.ndarray
    enc_count: np.ndarray          # floor((θ + φ) / q), or floor(θ / q); q = 2π / counts_per_rev
    y_theta_rad: np.ndarray        # enc_count · q
    y_gyro_rad_s: np.ndarray
    y_accel_x_m_s2: np.ndarray


def simulate(chair: ChairModel, dt: float, tau_theta_nm: np.ndarray,
             d_theta_nm: np.ndarray, d_phi_nm: np.ndarray, *,
             rng: np.random.Generator, gyro_noise_rad_s: float = 0.005,
             accel_noise_m_s2: float = 0.05, gyro_error_rad_s: np.ndarray | None = None,
             theta0_rad: float = 0.0, phi0_rad: float = 0.0,
             theta_dot0_rad_s: float = 0.0, phi_dot0_rad_s: float = 0.0,
             gravity_m_s2: float = GRAVITY_M_S2, encoder_relative_to_frame: bool = True,
             ) -> SyntheticRun:
    """Integrate (3.7), (3.8) exactly (ZOH inputs) and sample encoder, gyro, accelerometer.

    gyro_error_rad_s: an extra deterministic gyro error per sample (bias, impulse).
    encoder_relative_to_frame: a hub motor's encoder reads θ + φ (the observer's default).
    The accelerometer is table 3.1's a_x = r θ̈ cos φ + g sin φ (not linearised).
    """
    n1 = len(tau_theta_nm)
    jt, bt, jp, bp, r = chair.J_theta, chair.B_theta, chair.J_phi, chair.B_phi, \
        chair.wheel_radius_m
    # forward chain (θ̇, θ) driven by τ + d_θ; pitch chain (φ̇, φ) driven by d_φ
    af, bf = zoh(np.array([[-bt / jt, 0.0], [1.0, 0.0]]), np.array([[1.0 / jt], [0.0]]), dt)
    ap, bp_ = zoh(np.array([[-bp / jp, 0.0], [1.0, 0.0]]), np.array([[1.0 / jp], [0.0]]), dt)
    xf = np.zeros((n1, 2))
    xp = np.zeros((n1, 2))
    xf[0] = (theta_dot0_rad_s, theta0_rad)
    xp[0] = (phi_dot0_rad_s, phi0_rad)
    drive = np.asarray(tau_theta_nm, float) + np.asarray(d_theta_nm, float)
    dphi = np.asarray(d_phi_nm, float)
    for k in range(n1 - 1):
        xf[k + 1] = af @ xf[k] + bf[:, 0] * drive[k]
        xp[k + 1] = ap @ xp[k] + bp_[:, 0] * dphi[k]
    q = 2.0 * math.pi / chair.encoder_counts_per_rev
    phi = xp[:, 1]
    counts = np.floor((xf[:, 1] + (phi if encoder_relative_to_frame else 0.0)) / q
                      ).astype(np.int64)
    held = np.concatenate([[0.0], drive[:-1]])               # input acting at sample k
    theta_ddot = (held - bt * xf[:, 0]) / jt
    acc = r * theta_ddot * np.cos(phi) + gravity_m_s2 * np.sin(phi)
    gyro = xp[:, 0].copy()
    if gyro_error_rad_s is not None:
        gyro = gyro + gyro_error_rad_s
    gyro = gyro + gyro_noise_rad_s * rng.standard_normal(n1)
    acc = acc + accel_noise_m_s2 * rng.standard_normal(n1)
    return SyntheticRun(dt, xf[:, 0], xp[:, 0], xf[:, 1], phi,
                        np.asarray(tau_theta_nm, float), np.asarray(d_theta_nm, float), dphi,
                        counts, counts * q, gyro, acc)


def run_observer(observer, run: SyntheticRun, state=None) -> np.ndarray:
    """Step an OperationalStateObserver over a run; rows of (θ̇, φ̇, θ, φ, d_θ, d_φ).

    Without a state it starts at rest at the true θ[0], φ[0] (a chair switched on
    standing still), with the encoder reading quantised as the run's.
    """
    if state is None:
        state = observer.initial_state(float(run.theta[0]), float(run.phi[0]))
    s = state
    out = np.zeros((len(run.theta), 6))
    out[0] = s[:6]
    for k in range(1, len(run.theta)):
        s, _ = observer.step(s, float(run.tau_theta_nm[k - 1]), float(run.y_theta_rad[k]),
                             float(run.y_gyro_rad_s[k]), float(run.y_accel_x_m_s2[k]))
        out[k] = s[:6]
    return out
