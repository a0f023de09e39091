"""Least squares for J θ̈ + B θ̇ = τ + d from encoder angle and torque, without differencing (L1).

Model (3.7) for the forward axis, and the yaw model of :class:`~hfmcd.types.ChairModel`
for the wheel-angle difference, with the constant disturbance of rolling resistance,
which changes sign with the direction of motion (Coulomb friction) and a slope's gravity,
which does not:

    J θ̈(t) + B θ̇(t) = τ(t − δ) + d₊ 1[θ̇ > 0] + d₋ 1[θ̇ < 0] − κ sgn(θ̇) τ(t)

κ (forward axis, ``load_coupling=True``) is the load transfer's share of the rolling
resistance: a wheel torque's reaction pitches the frame nose-up and moves load off the
casters onto the rear wheels (and a braking torque the other way), so the Coulomb
resistance grows or shrinks with τ, by ≈ 3 % of τ on the simulated chair. Left out, it
sits in the residual (±0.5 N·m rms at ±16 N·m), which then looks like coloured noise and
widens B's confidence interval several-fold; with one direction only, it would bias J by
κ. The yaw axis (antisymmetric torques) moves no load between casters and wheels.

δ is the effective lag between the torque as measured and the motion (motor current loop,
sampling). It matters: with step-like excitation ⟨θ⃛, θ̇⟩ = −⟨θ̈, θ̈⟩, so a lag of 1 ms
moves B by about J ω² · 1 ms (≈ 0.1 N·m·s/rad on the chair), as much as the viscous
loss itself; estimating δ removes that bias.

State-variable filter (Young 1981; the "filtered regression" form). The quantised encoder
angle is never differenced. Every signal goes through the same stable filter
F(s) = (λ/(s + λ))ⁿ, n = 4, and the derivatives are taken on the filter, where they are
proper and, for n ≥ 3, roll off (see FILTER_ORDER):

    y = F τ,   regressors  s²F θ,  s F θ,  −F 1₊,  −F 1₋,  s F τ,  F[sgn(θ̇) τ]
    β = (J, B, d₊, d₋, δ, κ):   F τ = J s²F θ + B sF θ − d₊ F1₊ − d₋ F1₋ + δ sF τ + κ F[sgn τ]

which is (3.7) filtered by F (linear, so it commutes with the model) with
τ(t − δ) ≈ τ(t) − δ τ̇(t). Each of the three filters F, sF, s²F is discretised with
Tustin (bilinear, scipy): the inputs are sampled smooth signals (an angle, a torque
behind a current loop), for which Tustin's trapezoidal hold is right and ZOH's staircase
is not (ZOH on an angle adds half a period of lag to its derivatives); what Tustin's
frequency warping leaves, (ω dt)²/12 at the excitation's frequencies, biases J by about
0.1 %. λ = 20 rad/s sets the band: high enough to pass the excitation (relay switching at
0.5–5 Hz), low enough that the angle's quantisation noise, raised by s²F, stays small.
The filters start at
rest with zero state, which is exact when the record starts at rest (angle measured
from its first sample, torque near zero).

Where the model does not hold — at rest and while the chair reverses, where rolling
resistance is stiction, not ±d — the rows are not used: a row is used only once the
speed has been beyond ``min_speed`` for ``settle_factor / λ`` seconds (10/λ = 0.5 s),
long enough for the order-4 filters to forget the stop (1 % of their impulse response
lies beyond 10/λ).

Confidence. Residuals of a filtered regression are correlated over the filter's memory,
so the textbook σ²(ΦᵀΦ)⁻¹ is far too optimistic. The covariance here is Newey–West's
heteroscedasticity- and autocorrelation-consistent estimate (Bartlett weights, lag = the
settling time in samples): Cov β = (ΦᵀΦ)⁻¹ S (ΦᵀΦ)⁻¹, S = Σ_|l|≤L w_l Σ_t u_t u_{t−l}ᵀ,
u_t = φ_t e_t. It covers noise and unmodelled dynamics that look like noise (the
quantisation's beats against the sample rate, for one: tests show B's error within 3 σ);
it does not cover a systematic model error, which the proposal's margin is for
(:mod:`hfmcd.commissioning.proposal`).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from scipy import signal

from hfmcd.errors import HfmcdError, ParameterError
from hfmcd.types import require_positive

#: Order n of F = (λ/(s+λ))ⁿ: s²F must roll off, or the encoder's quantisation noise
#: passes it with gain λ² at every frequency up to Nyquist (n = 2: 0.12 rad/s² rms at
#: λ = 20 rad/s, which biases J low by 3 % as an error in the regressor); n = 4 rolls
#: s²F off as 1/s², leaving the noise near λ only.
FILTER_ORDER = 4

#: The regressors' names, in the order of β.
COEFFICIENTS = ("J", "B", "d_forward", "d_backward", "delay", "load_coupling")


class FitError(HfmcdError, ValueError):
    """The data cannot determine the model (too few usable rows, or rank deficient)."""


class AxisFit(NamedTuple):
    """Least-squares estimate of one axis (units: J kg·m², B N·m·s/rad, d N·m, delay s).

    ``d_forward_nm`` / ``d_backward_nm``: the constant disturbance while moving forward /
    backward (rolling resistance and slope gravity); ``rolling_nm`` = (d₋ − d₊)/2 is the
    Coulomb rolling resistance, ``offset_nm`` = (d₊ + d₋)/2 what does not change with the
    direction (a slope's gravity, an uncalibrated torque offset). NaN for a direction the
    record did not contain. ``load_coupling`` is κ (0 when not fitted). ``covariance`` is
    the 6×6 Newey–West covariance of (J, B, d₊, d₋, δ, κ) (NaN rows/columns for a
    coefficient not fitted).
    """

    J: float
    B: float
    d_forward_nm: float
    d_backward_nm: float
    delay_s: float
    load_coupling: float
    J_std: float
    B_std: float
    rolling_nm: float
    offset_nm: float
    residual_rms_nm: float
    samples: int
    covariance: np.ndarray


@lru_cache(maxsize=16)
def svf_coefficients(bandwidth_rad_s: float, dt: float, order: int = FILTER_ORDER
                     ) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """(b, a) of F = (λ/(s+λ))ⁿ, sF and s²F, discretised by Tustin at period dt."""
    if not (isinstance(order, int) and 3 <= order <= 8):
        raise ParameterError("order", order, "must be an int in [3, 8] (s²F must roll off)")
    require_positive("bandwidth_rad_s", bandwidth_rad_s)
    require_positive("dt", dt)
    if bandwidth_rad_s * dt > 0.5:
        raise ParameterError("bandwidth_rad_s", bandwidth_rad_s,
                             f"must be <= 0.5/dt = {0.5 / dt:.6g} rad/s (Tustin would warp it)")
    lam = bandwidth_rad_s
    den = np.poly([-lam] * order)
    gain = lam ** order
    fs = 1.0 / dt
    return tuple(signal.bilinear(num, den, fs=fs)
                 for num in ([gain], [gain, 0.0], [gain, 0.0, 0.0]))


def warm_up(bandwidth_rad_s: float, dt: float, order: int = FILTER_ORDER) -> None:
    """Design the filters and make the first calls of the routines a fit uses, so that a
    later fit inside a control period does not pay for loading them."""
    for b, a in svf_coefficients(bandwidth_rad_s, dt, order):   # the cache key fit_axis uses
        signal.lfilter(b, a, np.zeros(8))
    g = np.eye(2)
    np.linalg.eigvalsh(g)
    np.linalg.inv(g)


def usable_rows(speed: np.ndarray, min_speed: float, settle_samples: int) -> np.ndarray:
    """True where |speed| ≥ min_speed has held for the last ``settle_samples`` samples."""
    moving = np.abs(speed) >= min_speed
    stopped = (~moving).astype(np.int64)
    # stopped samples within the window ending at each row (a running sum)
    c = np.concatenate(([0], np.cumsum(stopped)))
    n = np.arange(1, speed.size + 1)
    recent = c[n] - c[np.maximum(n - settle_samples - 1, 0)]
    return moving & (recent == 0) & (n > settle_samples)


def newey_west(phi: np.ndarray, resid: np.ndarray, lag: int) -> np.ndarray:
    """The Bartlett-weighted long-run covariance of u_t = φ_t e_t (the "meat"), lag L.

    Σ_|l|≤L (1 − |l|/(L+1)) Γ_l, Γ_l = Σ_t u_{t+l} u_tᵀ, computed in its moving-sum form
    (1/(L+1)) Σ_t V_t V_tᵀ, V_t = Σ_{k=0..L} u_{t−k}, t = 0 … N+L−1 (u zero outside the
    record): a pair of rows l apart falls in L+1−l of the windows, so the two are equal;
    O(N p²) and positive semi-definite by construction.
    """
    u = phi * resid[:, None]
    n, p = u.shape
    lag = max(0, min(lag, n - 1))
    c = np.cumsum(np.vstack([np.zeros((lag + 1, p)), u, np.zeros((lag, p))]), axis=0)
    v = c[lag + 1:] - c[:-(lag + 1)]          # V_t for t = 0 … N+L−1
    return v.T @ v / (lag + 1.0)


def fit_axis(angle_rad: np.ndarray, torque_nm: np.ndarray, speed: np.ndarray, dt: float, *,
             min_speed: float, bandwidth_rad_s: float = 20.0, settle_factor: float = 10.0,
             order: int = FILTER_ORDER, load_coupling: bool = False) -> AxisFit:
    """Fit (J, B, d₊, d₋, δ[, κ]) of one axis from a record that starts at rest.

    angle_rad: the axis angle (mean wheel angle, or θ_r − θ_l) per sample, from the
    encoders; torque_nm: the axis torque (τ_l + τ_r, or τ_r − τ_l) per sample; speed: any
    estimate of the axis speed in the units of ``min_speed`` (it only decides the
    direction and which rows are used). settle_factor / λ: the time a row must be moving
    before it is used (the order-4 filter's impulse response has 1 % of its weight beyond
    10/λ). Raises FitError when the rows do not determine the model.
    """
    angle = np.asarray(angle_rad, dtype=float)
    torque = np.asarray(torque_nm, dtype=float)
    speed = np.asarray(speed, dtype=float)
    if not (angle.shape == torque.shape == speed.shape and angle.ndim == 1):
        raise ParameterError("angle_rad", angle.shape, "angle, torque and speed must be 1-D of one length")
    if not (np.all(np.isfinite(angle)) and np.all(np.isfinite(torque)) and np.all(np.isfinite(speed))):
        raise ParameterError("angle_rad", "non-finite", "every sample must be finite")
    require_positive("min_speed", min_speed)
    (f0, f1, f2) = svf_coefficients(bandwidth_rad_s, dt, order)
    settle = math.ceil(settle_factor / (bandwidth_rad_s * dt))
    angle = angle - angle[0]
    fwd = (speed > 0.0).astype(float)
    bwd = (speed < 0.0).astype(float)
    y = signal.lfilter(*f0, torque)
    cols = [signal.lfilter(*f2, angle), signal.lfilter(*f1, angle),
            -signal.lfilter(*f0, fwd), -signal.lfilter(*f0, bwd), signal.lfilter(*f1, torque),
            signal.lfilter(*f0, (fwd - bwd) * torque)]
    use = usable_rows(speed, min_speed, settle)
    present = [True, True, bool(np.any(fwd[use] > 0)), bool(np.any(bwd[use] > 0)), True,
               load_coupling]
    idx = [i for i, p in enumerate(present) if p]
    phi = np.column_stack([cols[i] for i in idx])[use]
    y = y[use]
    n, p = phi.shape
    if n < 20 * p:
        raise FitError(f"only {n} usable samples (moving faster than {min_speed:g} for "
                       f"{settle * dt:.2f} s); need >= {20 * p}")
    scale = np.sqrt(np.sum(phi * phi, axis=0))
    if np.any(scale == 0.0):
        raise FitError("a regressor is identically zero: no excitation")
    a = phi / scale
    # normal equations on unit-norm columns: the p×p Gram matrix's condition is the
    # square of a's, checked below; solving it costs microseconds where an SVD of the
    # N×p matrix costs milliseconds (this runs inside a control period)
    gram = a.T @ a
    eig = np.linalg.eigvalsh(gram)
    if not eig[0] > 1e-12 * eig[-1]:
        cond = math.sqrt(eig[-1] / max(eig[0], 1e-300))
        raise FitError(f"the regressors are (nearly) collinear (condition {cond:.3g}): "
                       "the excitation does not separate J, B and the rolling resistance")
    bread = np.linalg.inv(gram)
    sol = bread @ (a.T @ y)
    resid = y - a @ sol
    cov_s = bread @ newey_west(a, resid, settle) @ bread
    beta_s = sol / scale
    cov_s = cov_s / np.outer(scale, scale)
    k = len(COEFFICIENTS)
    beta = np.full(k, np.nan)
    cov = np.full((k, k), np.nan)
    beta[idx] = beta_s
    cov[np.ix_(idx, idx)] = cov_s
    J, B, d_f, d_b, delay, kappa = (float(v) for v in beta)
    return AxisFit(
        J=J, B=B, d_forward_nm=d_f, d_backward_nm=d_b, delay_s=delay,
        load_coupling=kappa if load_coupling else 0.0,
        J_std=float(math.sqrt(cov[0, 0])), B_std=float(math.sqrt(cov[1, 1])),
        rolling_nm=0.5 * (d_b - d_f), offset_nm=0.5 * (d_f + d_b),
        residual_rms_nm=float(math.sqrt(np.mean(resid * resid))), samples=n, covariance=cov)
