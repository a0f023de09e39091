"""Shared helpers of the estimation blocks: parameter checks and discretisation (L1, pure).

Every block discretises once, at construction, with scipy (DESIGN.md section 1); these
helpers keep the checks and the conversions in one place.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from scipy.signal import cont2discrete

from hfmcd.errors import ParameterError
from hfmcd.types import require_positive, require_range

# Sample periods the blocks accept. The loop runs at 100-1000 Hz (DESIGN.md sections 2, 7);
# below 20 Hz the first-order hold of a rider's push (rise time ~0.2 s) is no longer a
# sample-and-hold of a slowly varying signal, and below 0.1 ms nothing on the bus can answer.
DT_MIN_S = 1e-4
DT_MAX_S = 0.05

# Largest |pole| * dt a discretised block accepts (observer poles, DOB cut-off). Up to 0.5
# the ZOH equivalent differs from the continuous design by little more than the half-sample
# delay (relative error ~ (|s| dt)^2 / 2 <= 0.125, see docs/estimation.md); beyond it the
# "continuous design" the parameters describe is no longer what runs.
MAX_POLE_DT = 0.5


def check_dt(dt: float) -> None:
    """Raise ParameterError unless DT_MIN_S <= dt <= DT_MAX_S (seconds)."""
    require_range("dt", dt, DT_MIN_S, DT_MAX_S, "s")


def check_nonnegative(name: str, value: float) -> None:
    """Raise ParameterError unless value is a finite number >= 0."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
        raise ParameterError(name, value, "must be a finite number >= 0")


def check_pole_dt(name: str, rate_rad_s: float, dt: float) -> None:
    """Raise ParameterError unless a pole or cut-off of rate_rad_s can be served at dt."""
    require_positive(name, rate_rad_s)
    limit = MAX_POLE_DT / dt
    if rate_rad_s > limit:
        raise ParameterError(
            name, rate_rad_s,
            f"must be <= {MAX_POLE_DT} / dt = {limit:.6g} rad/s at dt = {dt} s "
            "(the ZOH discretisation cannot serve a faster pole)")


def zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (exact for piecewise-constant inputs): (A_d, B_d)."""
    n = a.shape[0]
    a_d, b_d, _, _, _ = cont2discrete((a, b, np.eye(n), np.zeros((n, b.shape[1]))), dt,
                                      method="zoh")
    return np.asarray(a_d), np.asarray(b_d)


def van_loan_q(a: np.ndarray, q_c: np.ndarray, dt: float) -> np.ndarray:
    """Discrete process-noise covariance Q_d = ∫_0^dt e^{Aτ} Q_c e^{Aᵀτ} dτ (Van Loan, 1978).

    Exact for continuous white process noise of spectral density Q_c held over the
    sample: with F = expm([[-A, Q_c], [0, Aᵀ]] dt), Q_d = F22ᵀ F12.
    """
    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = q_c
    m[n:, n:] = a.T
    f = scipy.linalg.expm(m * dt)
    q_d = f[n:, n:].T @ f[:n, n:]
    return 0.5 * (q_d + q_d.T)


def pbh_rank_deficient(a: np.ndarray, m: np.ndarray, eigenvalues: np.ndarray,
                       *, rows: bool) -> list[complex]:
    """Eigenvalues λ at which the PBH test fails.

    rows=True: observability of (A, M): rank [λI − A; M] < n.
    rows=False: controllability of (A, M): rank [λI − A, M] < n.
    Rank by SVD with a tolerance relative to the largest singular value.
    """
    n = a.shape[0]
    bad = []
    for lam in eigenvalues:
        k = lam * np.eye(n) - a
        stacked = np.vstack([k, m]) if rows else np.hstack([k, m])
        s = np.linalg.svd(stacked, compute_uv=False)
        if s[-1] <= 1e-9 * max(1.0, s[0]):
            bad.append(complex(lam))
    return bad
