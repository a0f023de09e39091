"""Operational state observer of chapter 3: a steady-state Kalman filter (L1, pure).

Model (3.7), (3.8), state (3.9) x = (θ̇, φ̇, θ, φ, d_θ, d_φ), input u = τ_θ::

    J_θ θ̈ + B_θ θ̇ = τ_θ + d_θ          (3.7)   θ the mean wheel angle, τ_θ = τ_l + τ_r
    J_φ φ̈ + B_φ φ̇ = d_φ                (3.8)   φ body pitch, nose-up positive
    ḋ_θ = w_dθ,  ḋ_φ = w_dφ                    disturbances as random walks

    A = [[-Bθ/Jθ, 0,      0, 0, 1/Jθ, 0   ],      B = [1/Jθ, 0, 0, 0, 0, 0]ᵀ
         [0,      -Bφ/Jφ, 0, 0, 0,    1/Jφ],
         [1,      0,      0, 0, 0,    0   ],
         [0,      1,      0, 0, 0,    0   ],
         [0,      0,      0, 0, 0,    0   ],
         [0,      0,      0, 0, 0,    0   ]]   (3.10), restored in DESIGN.md section 4

Outputs (3.13), (3.14): y = (θ_enc, φ̇_gyro, a_x) with a_x = r θ̈ + g φ (table 3.1
linearised with gravity kept)::

    C = [[0, 0, 1, c_φ, 0, 0], [0, 1, 0, 0, 0, 0], [-r Bθ/Jθ, 0, 0, g, r/Jθ, 0]],
    D = [0, 0, r/Jθ]ᵀ

with c_φ = 0 as printed in (3.14), where the encoder measures the wheel against the
ground, and c_φ = 1 (the default, ``encoder_relative_to_frame``) for a hub motor, whose
encoder measures the rotor against the stator, i.e. the wheel against the frame:
θ_enc = θ + φ (a nose-up pitch turns the frame backwards against the wheel). Without
that term a wheelie (φ rising 0.2 rad at standstill) would read as the wheels rolling.

Built once: ZOH discretisation of (A, B) (scipy.signal.cont2discrete); the continuous
process-noise density Q (3.18) becomes Q_d by Van Loan's method (exact for white noise);
R (3.19) is the per-sample measurement variance. The a-priori steady-state covariance P⁻
solves the discrete Riccati equation (scipy.linalg.solve_discrete_are), and the gain is
L = P⁻Cᵀ(C P⁻ Cᵀ + R)⁻¹.

While every output is valid the step is the steady-state predictor-corrector
(current-estimate) form, unrolled in plain floats::

    x⁻[n] = A_d x̂[n-1] + B_d u[n-1]
    x̂[n]  = x⁻[n] + L (y[n] − C x⁻[n] − D u[n-1])

u is the torque that acted over the period ending at this sample (ZOH); the same value
enters the feed-through D u, because it is the torque still acting at the sampling
instant.

Missing outputs. When an output is missing (invalid or not finite) the observer runs as
the time-varying Kalman filter it is the steady state of: starting from the steady-state
posterior covariance P = (I − L C) P⁻ it propagates P⁻ = A_d P A_dᵀ + Q_d, updates with
the rows of the valid outputs only (K = P⁻C_Sᵀ(C_S P⁻ C_Sᵀ + R_S)⁻¹, Joseph form), and
carries P in the state. Once every output is valid again and P is back within
COVARIANCE_RETURN_TOL of the steady state (relative to the steady-state standard
deviations) it drops P and returns to the fast path. This is exact for any pattern of
dropouts (it is the Kalman filter), is stable under a persistent loss (a mode the
remaining outputs cannot see, θ without the encoder or φ without the accelerometer,
is predicted and its variance grows, nothing else), and costs ~30–45 µs a tick instead of
~1.6 µs while it lasts (about a second after a loss).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np
import scipy.linalg

from hfmcd.errors import ParameterError
from hfmcd.estimation._common import (
    check_dt,
    check_nonnegative,
    pbh_rank_deficient,
    van_loan_q,
    zoh,
)
from hfmcd.types import GRAVITY_M_S2, ChairModel, require_positive

STATE_NAMES = ("theta_dot", "phi_dot", "theta", "phi", "d_theta", "d_phi")   # (3.9)
OUTPUT_NAMES = ("enc", "gyro", "acc")                                      # (3.13)

# bits of the valid-output mask that selects a precomputed gain
_ENC, _GYRO, _ACC = 1, 2, 4

# The time-varying filter hands back to the steady-state gain when every entry of P is
# within this fraction of sqrt(P_ii P_jj) of the steady-state posterior (module docstring).
COVARIANCE_RETURN_TOL = 1e-6


class TorqueInput(IntEnum):
    """What the observer takes as its input u = τ_θ, and so what d_θ holds.

    MOTOR: u = motor torque; d̂_θ = rider torque + gravity + rolling resistance (the
    dissertation's choice of an "operational torque" input, §3.2.2, without a rim sensor).
    MOTOR_PLUS_RIM: u = motor torque + measured rim torque while the rim sensors are
    valid; d̂_θ = gravity + rolling resistance, which is what the situation classifier
    (§3.4.4) and the gravity compensation (5.16) want. When the rims are not valid the
    input falls back to the motor torque and the rider's torque appears in d̂_θ.
    """

    MOTOR = 0
    MOTOR_PLUS_RIM = 1


@dataclass(frozen=True, slots=True)
class ObserverConfig:
    """Parameters of the operational state observer.

    Q_* are the continuous-time white-noise spectral densities of (3.18) (diagonal), in
    (unit of the state's derivative)² · s; R_* are the per-sample variances of (3.19) in
    the output's unit squared. Note the dissertation lists R as (R_gyro, R_enc, R_acc);
    here each has its own name, in the order of y = (θ, φ̇, a_x).

    Defaults fit the plant defaults: 4096-count encoders (R_enc = quantisation variance
    q²/12, q = 2π/4096 rad), gyro noise 0.005 rad/s rms, accelerometer noise 0.05 m/s² rms.
    Q_d_theta = Q_d_phi = 1e3 (N·m)²/s lets the disturbances move by ~30 N·m in one second
    (a rider's push); Q_phi = 1e-5 rad²/s lets the accelerometer pull φ̂ back after a gyro
    error with a time constant of ~0.1 s while keeping φ̂'s noise ~0.08°. See
    docs/estimation.md for the trade-offs (fig. 3.13).
    """

    chair: ChairModel = ChairModel()
    dt: float = 0.002                      # s, sample period
    Q_theta_dot: float = 1e-4              # (rad/s²)²·s, model error on θ̈
    Q_phi_dot: float = 1e-4                # (rad/s²)²·s, model error on φ̈
    Q_theta: float = 0.0                   # (rad/s)²·s, θ is the integral of θ̇
    Q_phi: float = 1e-5                    # (rad/s)²·s, lets φ̂ follow the accelerometer
    Q_d_theta: float = 1e3                 # (N·m/s)²·s, random walk of d_θ
    Q_d_phi: float = 1e3                   # (N·m/s)²·s, random walk of d_φ
    R_enc: float | None = None             # rad²; None: (2π/counts_per_rev)²/12
    R_gyro: float = 0.005 ** 2             # (rad/s)²
    R_acc: float = 0.05 ** 2               # (m/s²)²
    gravity_m_s2: float = GRAVITY_M_S2
    torque_input: TorqueInput = TorqueInput.MOTOR_PLUS_RIM
    encoder_relative_to_frame: bool = True   # θ_enc = θ + φ (hub motor); False: (3.14)

    def __post_init__(self) -> None:
        if not isinstance(self.chair, ChairModel):
            raise ParameterError("chair", self.chair, "must be a hfmcd.types.ChairModel")
        check_dt(self.dt)
        for name in ("Q_theta_dot", "Q_phi_dot", "Q_theta", "Q_phi"):
            check_nonnegative(name, getattr(self, name))
        # d_θ, d_φ are random walks (eigenvalue 1): without process noise the Riccati
        # gain leaves them uncorrected, (A, Q^½) is not stabilisable.
        for name in ("Q_d_theta", "Q_d_phi"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ParameterError(
                    name, v, "must be a finite number > 0 (the disturbance is a random walk; "
                    "without process noise (A, Q^1/2) is not stabilisable)")
        for name in ("R_gyro", "R_acc"):
            _require_variance(name, getattr(self, name))
        if self.R_enc is not None:
            _require_variance("R_enc", self.R_enc)
        require_positive("gravity_m_s2", self.gravity_m_s2)
        if not isinstance(self.encoder_relative_to_frame, bool):
            raise ParameterError("encoder_relative_to_frame", self.encoder_relative_to_frame,
                                 "must be a bool")
        if not isinstance(self.torque_input, TorqueInput):
            raise ParameterError("torque_input", self.torque_input,
                                 f"must be one of {[m.name for m in TorqueInput]}")

    @property
    def encoder_variance_rad2(self) -> float:
        """R_enc, or the quantisation variance q²/12 of one count when R_enc is None."""
        if self.R_enc is not None:
            return float(self.R_enc)
        q = 2.0 * math.pi / self.chair.encoder_counts_per_rev
        return q * q / 12.0


def _require_variance(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise ParameterError(name, value,
                             "must be a finite variance > 0 (R must be positive definite)")


class ObserverState(NamedTuple):
    """Posterior estimate x̂[n] of (3.9), a count of rejected inputs, and the covariance.

    covariance is None while the observer runs on its steady-state gain; after a missing
    output it holds the 6x6 posterior covariance P, row-major, until P is back at the
    steady state (module docstring).
    """

    theta_dot: float = 0.0   # rad/s, mean wheel speed
    phi_dot: float = 0.0     # rad/s, pitch rate
    theta: float = 0.0       # rad, mean wheel angle (ground-referenced)
    phi: float = 0.0         # rad, body pitch (nose-up positive)
    d_theta: float = 0.0     # N·m, disturbance on θ (3.7)
    d_phi: float = 0.0       # N·m, disturbance on φ (3.8)
    rejected: int = 0        # sample values that were not finite, treated as missing
    covariance: tuple[float, ...] | None = None


class OperationalEstimate(NamedTuple):
    """What the observer tells the rest of the core each tick."""

    theta_dot_rad_s: float
    velocity_m_s: float          # v = r θ̇
    phi_dot_rad_s: float
    theta_rad: float
    phi_rad: float
    d_theta_nm: float
    d_phi_nm: float
    innovation_enc_rad: float    # y − ŷ of each output (a priori); 0 where it was missing
    innovation_gyro_rad_s: float
    innovation_acc_m_s2: float


class OperationalStateObserver:
    """Steady-state Kalman observer of (3.9)-(3.19); see the module docstring.

    Attributes (read-only after construction; numpy arrays for analysis and tests):
    ``A, B, C, D`` continuous model, ``A_d, B_d`` ZOH discretisation, ``Q_d, R``
    covariances, ``P_prior`` steady-state a-priori covariance, ``P_post`` the posterior
    (I − L C) P_prior, ``L`` the steady-state gain (6x3).
    """

    def __init__(self, config: ObserverConfig | None = None) -> None:
        cfg = config if config is not None else ObserverConfig()
        if not isinstance(cfg, ObserverConfig):
            raise ParameterError("config", cfg, "must be an ObserverConfig")
        self.config = cfg
        ch = cfg.chair
        jt, bt, jp, bp, r, g = ch.J_theta, ch.B_theta, ch.J_phi, ch.B_phi, ch.wheel_radius_m, \
            cfg.gravity_m_s2
        a = np.array([
            [-bt / jt, 0.0, 0.0, 0.0, 1.0 / jt, 0.0],
            [0.0, -bp / jp, 0.0, 0.0, 0.0, 1.0 / jp],
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
            [0.0] * 6,
            [0.0] * 6,
        ])
        b = np.array([[1.0 / jt], [0.0], [0.0], [0.0], [0.0], [0.0]])
        c_phi = 1.0 if cfg.encoder_relative_to_frame else 0.0
        c = np.array([
            [0.0, 0.0, 1.0, c_phi, 0.0, 0.0],
            [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
            [-r * bt / jt, 0.0, 0.0, g, r / jt, 0.0],
        ])                                                               # (3.14)
        d = np.array([[0.0], [0.0], [r / jt]])
        self.A, self.B, self.C, self.D = a, b, c, d

        bad = pbh_rank_deficient(a, c, np.linalg.eigvals(a), rows=True)
        if bad:   # cannot happen with a valid ChairModel and g > 0; kept as a guard
            raise ParameterError("chair", ch, f"(A, C) must be observable; fails at {bad}")

        self.A_d, self.B_d = zoh(a, b, cfg.dt)
        q_c = np.diag([cfg.Q_theta_dot, cfg.Q_phi_dot, cfg.Q_theta, cfg.Q_phi,
                       cfg.Q_d_theta, cfg.Q_d_phi])
        self.Q_d = van_loan_q(a, q_c, cfg.dt)
        self.R = np.diag([cfg.encoder_variance_rad2, cfg.R_gyro, cfg.R_acc])
        q_r = (np.diag(q_c).tolist(), np.diag(self.R).tolist())
        unstable = [lam for lam in np.linalg.eigvals(self.A_d) if abs(lam) >= 1.0 - 1e-12]
        if pbh_rank_deficient(self.A_d, self.Q_d, np.array(unstable), rows=False):
            raise ParameterError("Q", q_r[0], "(A_d, Q_d^1/2) must be stabilisable: every "
                                 "random-walk state must be driven by process noise")
        try:
            p = scipy.linalg.solve_discrete_are(self.A_d.T, c.T, self.Q_d, self.R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ParameterError("Q, R", q_r, f"the discrete Riccati equation has no "
                                 f"solution ({exc})") from exc
        self.P_prior = 0.5 * (p + p.T)
        self.L = np.linalg.solve(c @ self.P_prior @ c.T + self.R, c @ self.P_prior).T
        ikc = np.eye(6) - self.L @ c
        self.P_post = ikc @ self.P_prior @ ikc.T + self.L @ self.R @ self.L.T   # Joseph
        rho = max(abs(np.linalg.eigvals(ikc @ self.A_d)))
        if not rho < 1.0:
            raise ParameterError("Q, R", q_r, f"closed-loop observer is not stable "
                                 f"(spectral radius {rho})")

        self._check_structure()
        ad, bd = self.A_d, self.B_d[:, 0]
        # the structural non-zeros of A_d, B_d (two decoupled chains θ̇→θ, φ̇→φ)
        self._a = tuple(float(v) for v in (ad[0, 0], ad[0, 4], bd[0], ad[1, 1], ad[1, 5],
                                            ad[2, 0], ad[2, 4], bd[2], ad[3, 1], ad[3, 5]))
        self._c = tuple(float(v) for v in (c[0, 3], c[2, 0], c[2, 3], c[2, 4], d[2, 0]))
        self._gain = tuple(float(v) for v in self.L.ravel())
        self._r = float(r)
        # for the time-varying filter: rows of each subset of outputs, and the return test
        self._rows = tuple(tuple(i for i in range(3) if mask >> i & 1) for mask in range(8))
        self._c_rows = tuple(c[i].copy() for i in range(3))
        self._r_diag = tuple(float(v) for v in np.diag(self.R))
        sd = np.sqrt(np.diag(self.P_post))
        self._return_band = COVARIANCE_RETURN_TOL * np.outer(sd, sd)

    def _check_structure(self) -> None:
        """The unrolled step relies on this sparsity of A_d, B_d (exact for this A)."""
        pattern = np.zeros((6, 6), dtype=bool)
        for i, j in ((0, 0), (0, 4), (1, 1), (1, 5), (2, 0), (2, 2), (2, 4),
                     (3, 1), (3, 3), (3, 5), (4, 4), (5, 5)):
            pattern[i, j] = True
        ad = self.A_d
        ok = (np.all(np.abs(ad[~pattern]) <= 1e-15) and all(
            abs(ad[i, i] - 1.0) <= 1e-15 for i in (2, 3, 4, 5))
            and np.all(np.abs(self.B_d[[1, 3, 4, 5], 0]) <= 1e-15))
        if not ok:
            raise AssertionError("A_d/B_d lost the structure the unrolled step assumes")

    # -- runtime ---------------------------------------------------------------------------

    def initial_state(self, theta0: float = 0.0, phi0: float = 0.0) -> ObserverState:
        """At rest at wheel angle theta0 and pitch phi0 (rad), steady-state covariance.

        theta0 is the ground-referenced angle: the first encoder reading, minus phi0 when
        the encoder is relative to the frame.
        """
        return ObserverState(0.0, 0.0, float(theta0), float(phi0), 0.0, 0.0, 0, None)

    def input_torque(self, motor_l_nm: float, motor_r_nm: float, rim_l_nm: float,
                     rim_r_nm: float, rims_valid: bool) -> float:
        """u = τ_θ for this tick by the configured TorqueInput (sum of both wheels, N·m)."""
        u = motor_l_nm + motor_r_nm
        if self.config.torque_input is TorqueInput.MOTOR_PLUS_RIM and rims_valid:
            u += rim_l_nm + rim_r_nm
        return u

    def step(self, state: ObserverState, u_tau_theta_nm: float, y_theta_rad: float,
             y_gyro_rad_s: float, y_accel_x_m_s2: float, *, valid_encoder: bool = True,
             valid_gyro: bool = True, valid_accel: bool = True,
             ) -> tuple[ObserverState, OperationalEstimate]:
        """One predictor-corrector step.

        u_tau_theta_nm: τ_θ that acted over the period ending now (N·m, both wheels).
        y_theta_rad: mean encoder angle (θ_l + θ_r)/2 from the unwrapped counts (θ + φ
        with a hub motor's encoder, see ``encoder_relative_to_frame``).
        y_gyro_rad_s: pitch rate, nose-up positive. y_accel_x_m_s2: forward acceleration.
        An output whose valid flag is False is not used; a non-finite value is treated
        the same way and counted in ``state.rejected``; a non-finite torque is taken as
        0 N·m and counted.
        """
        u = u_tau_theta_nm
        rejected = state.rejected
        if not math.isfinite(u + y_theta_rad + y_gyro_rad_s + y_accel_x_m_s2):
            bad = 0
            if not math.isfinite(u):
                u, bad = 0.0, bad + 1
            if valid_encoder and not math.isfinite(y_theta_rad):
                valid_encoder, bad = False, bad + 1
            if valid_gyro and not math.isfinite(y_gyro_rad_s):
                valid_gyro, bad = False, bad + 1
            if valid_accel and not math.isfinite(y_accel_x_m_s2):
                valid_accel, bad = False, bad + 1
            rejected += bad
        a00, a04, b0, a11, a15, a20, a24, b2, a31, a35 = self._a
        ce, c0, c3, c4, du = self._c
        td, pd, th, ph, dth, dph = state[0], state[1], state[2], state[3], state[4], state[5]
        # predict: x⁻ = A_d x̂ + B_d u (only the structural non-zeros)
        td_p = a00 * td + a04 * dth + b0 * u
        pd_p = a11 * pd + a15 * dph
        th_p = th + a20 * td + a24 * dth + b2 * u
        ph_p = ph + a31 * pd + a35 * dph
        # innovations y − C x⁻ − D u of the valid outputs
        e0 = y_theta_rad - (th_p + ce * ph_p) if valid_encoder else 0.0
        e1 = y_gyro_rad_s - pd_p if valid_gyro else 0.0
        e2 = y_accel_x_m_s2 - (c0 * td_p + c3 * ph_p + c4 * dth + du * u) if valid_accel \
            else 0.0
        if valid_encoder and valid_gyro and valid_accel and state.covariance is None:
            (l00, l01, l02, l10, l11, l12, l20, l21, l22,
             l30, l31, l32, l40, l41, l42, l50, l51, l52) = self._gain
            td_p += l00 * e0 + l01 * e1 + l02 * e2
            pd_p += l10 * e0 + l11 * e1 + l12 * e2
            th_p += l20 * e0 + l21 * e1 + l22 * e2
            ph_p += l30 * e0 + l31 * e1 + l32 * e2
            dth += l40 * e0 + l41 * e1 + l42 * e2
            dph += l50 * e0 + l51 * e1 + l52 * e2
            new = ObserverState(td_p, pd_p, th_p, ph_p, dth, dph, rejected, None)
        else:
            mask = int(valid_encoder) | int(valid_gyro) << 1 | int(valid_accel) << 2
            new = self._time_varying(state, (td_p, pd_p, th_p, ph_p, dth, dph),
                                     (e0, e1, e2), mask, rejected)
            td_p, pd_p, th_p, ph_p, dth, dph = new[:6]
        return new, OperationalEstimate(td_p, self._r * td_p, pd_p, th_p, ph_p, dth, dph,
                                        e0, e1, e2)

    def _time_varying(self, state: ObserverState, x_prior: tuple[float, ...],
                      innovation: tuple[float, float, float], mask: int,
                      rejected: int) -> ObserverState:
        """Kalman update with the valid rows only, covariance carried in the state.

        R is diagonal, so the outputs are processed one at a time (sequential scalar
        updates, the same result as the batch update); each innovation is corrected for
        the earlier rows' updates.
        """
        p = self.P_post if state.covariance is None else \
            np.array(state.covariance).reshape(6, 6)
        ad = self.A_d
        p = ad @ p @ ad.T + self.Q_d
        x0 = np.array(x_prior)
        x = x0
        for i in self._rows[mask]:
            c = self._c_rows[i]
            pc = p @ c
            k = pc / (c @ pc + self._r_diag[i])
            x = x + k * (innovation[i] - c @ (x - x0))
            p = p - np.outer(k, pc)
        p = 0.5 * (p + p.T)
        cov: tuple[float, ...] | None = tuple(p.ravel().tolist())
        if mask == 7 and np.all(np.abs(p - self.P_post) <= self._return_band):
            cov = None                                   # back at the steady state
        v = x.tolist()
        return ObserverState(v[0], v[1], v[2], v[3], v[4], v[5], rejected, cov)
