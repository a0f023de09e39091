"""Instantaneous speed observer with a latched predicted error, appendix B (L1, pure).

One per wheel. Model (B.2) with state x = (ω, θ, d), input u = τ (the wheel's torque),
output θ from the encoder::

    J ω̇ + B ω = τ + d,   θ̇ = ω,   ḋ = 0
    A = [[-B/J, 0, 1/J], [1, 0, 0], [0, 0, 0]],  B = [1/J, 0, 0]ᵀ,  C_d = [0, 1, 0]

discretised by ZOH (scipy; exact, where (B.2) writes B_d to first order as T/J).
Observer (B.1), current-estimate form::

    x⁻[n] = A_d x̂[n-1] + B_d u[n-1]
    x̂[n]  = x⁻[n] + L ε[n]

A coarse encoder gives a precise angle only when a count changes (the angle is then
at the edge just crossed). The output error ε_y[n] = y[n] − C_d x⁻[n] is therefore
measured only under the update conditions of appendix B:

1. a new pulse: y is the edge just crossed, count·q moving forward, (count+1)·q backward;
2. the observation error is bigger than the resolution: x⁻'s angle has left the interval
   [count·q, (count+1)·q) the encoder says the wheel is in; y is the nearest end of it.

Otherwise (B.6)–(B.8) feed back the predicted error instead of nothing (the latch of
fig. B.4): the error at the last update is modelled as a pure angle error E1 ε_yn (B.7)
and propagated through the corrected error dynamics. This is done with a three-float
"shadow" error z, which equals ((I − L C_d) A_d)^k E1 ε_yn after k steps::

    at an update:    z = (I − L C_d) E1 ε_yn
    otherwise:       z⁻ = A_d z,  ε_y[n] = C_d z⁻,  z = z⁻ − L ε_y[n]

so that ε_y[n+k] = C_d A_d ((I − L C_d) A_d)^k E1 ε_yn, (B.6) counted from the update.
The noise-free error transition over one update followed by K latched steps is then

    G3(K+1) = A_d^K M (I − E1 C_d A_d) + M^(K+1) E1 C_d A_d,   M = (I − L C_d) A_d,

which is (B.14) with the latched error taken as the a-priori error C_d A_d e[n] that the
encoder can measure; (B.14) as printed projects with C_d instead of C_d A_d, which agrees
in its θ column exactly and elsewhere to O(T). tests/unit/test_speed_observer.py checks
both. With ``latched_error=False`` the observer is the conventional switch of (B.3).

L places the eigenvalues of M = (I − L C_d) A_d at exp(s_i T) for the continuous poles
s_i of the config (scipy.signal.place_poles on the pair (A_dᵀ, (C_d A_d)ᵀ)).

Poles and encoder resolution (:func:`resolution_poles`, the default). Appendix B's
observer measures the angle only at a count, so its error has two parts that pull the
poles apart: the quantisation of the angle (q = 2π/N) reaches ω̂ with a gain that grows
with the bandwidth |s|, and what the model does not know (the rider's and the road's
unmodelled torque, taken up by d̂) reaches it with a gain that falls as 1/|s|. Their sum
is smallest at |s| ∝ √(1/q) ∝ √N, so the poles follow the square root of the counts per
revolution: s = (−10, −15, −20) rad/s · min(1, √(N/800)). Measured on the closed-loop
low-speed run of bench/accuracy.py (0.05–0.3 m/s), the latched observer then beats the
conventional switch (B.3) with the same poles at every resolution from 64 to 4096
counts/rev (docs/estimation.md); at 64 counts/rev the appendix's fixed (−20, −30, −40)
gave no better than the switch (both ≈ 0.25 m/s RMS: one count per 0.6 s at 5 cm/s,
ten time constants of the fastest pole without a measurement). The appendix schedules
nothing on speed (the variable gain it sets aside is the conventional observer's of
[30]; the latch replaces it), so neither does this: one L per resolution.

Missing samples. Appendix B's observer sees the encoder every period; a count that is
not read at all is not the latch's case (B.6)–(B.8), where the count is read and only has
not changed, so condition 2 still bounds x⁻ to one count. Without a reading the step
predicts with the latched error (``valid=False``), but only for ``max_predict_s``: the
gain L was placed for one period of prediction, and the error transition of "N periods
predicted, then one update" (:meth:`InstantaneousSpeedObserver.gap_spectral_radius`, on
the error and the shadow error) has a spectral radius above 1 once N T exceeds ~0.14 s at
the default poles of 4096 counts/rev (1.16 at N = 75, 1.63 at N = 100, at T = 2 ms; with
appendix B's faster (−20, −30, −40) rad/s already from ~0.07 s): an estimator fed
intermittent samples after long gaps then grows without bound, the disturbance state d̂
multiplying each gap's drift (l_d ≈ 26 N·m per rad of angle error). Past the horizon
the estimate is *lost*: the state is held (no drift of θ̂, ω̂ held), and the first valid
count restarts the observer there, θ̂ in the middle of that count's interval, ω̂ the held
estimate, d̂ and the shadow error 0. The restart does not divide the count's change by
the gap: in a starved loop ticks are not time, and that quotient is unbounded. The
horizon is shortened, at construction, to the longest whose every gap is contracting.

A hub motor's encoder measures the wheel against the frame, so with such encoders ω̂ is
the wheel's speed relative to the frame, θ̇ + φ̇; the wheel's speed over the ground is
ω̂ minus the pitch rate (the gyro, or the operational observer's φ̇). On level ground the
two agree; in a wheelie they differ by up to ~0.5 rad/s.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.signal import place_poles

from hfmcd.errors import ParameterError
from hfmcd.estimation._common import check_dt, check_nonnegative, check_pole_dt, zoh
from hfmcd.types import require_positive


#: Fastest pole of :func:`resolution_poles` at and above :data:`RESOLUTION_KNEE_CPR`, rad/s.
FASTEST_POLE_RAD_S = 20.0
#: Counts per revolution from which the poles no longer speed up (√N law below it).
RESOLUTION_KNEE_CPR = 800
_POLE_RATIOS = (0.5, 0.75, 1.0)        # s_1 : s_2 : s_3, distinct as place_poles needs
#: |s| dt held to this (< 0.5, the discretisation bound of hfmcd.control.discrete).
_POLE_DT_BOUND = 0.45


def resolution_poles(counts_per_rev: int, dt: float) -> tuple[float, float, float]:
    """Appendix B's observer poles for an encoder of ``counts_per_rev`` at period ``dt`` (s).

    (−10, −15, −20) rad/s · min(1, √(counts_per_rev/800)): the √N law of the module
    docstring, no faster than 20 rad/s; slowed further at low loop rates so that
    |s| dt stays within 0.45. Returns three negative reals, rad/s.
    """
    if not (isinstance(counts_per_rev, numbers.Integral) and not isinstance(counts_per_rev, bool)
            and counts_per_rev >= 1):
        raise ParameterError("counts_per_rev", counts_per_rev, "must be an int >= 1")
    check_dt(dt)
    fastest = FASTEST_POLE_RAD_S * min(1.0, math.sqrt(counts_per_rev / RESOLUTION_KNEE_CPR))
    fastest = min(fastest, _POLE_DT_BOUND / dt)
    return tuple(-k * fastest for k in _POLE_RATIOS)  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class SpeedObserverConfig:
    """Parameters of one wheel's instantaneous speed observer.

    J_n, B_n: the wheel's nominal inertia and damping (defaults: half of ChairModel's
    J_theta, B_theta, docs/architecture.md). poles_rad_s: continuous-time poles of the
    corrected error dynamics, three distinct negative reals with |s| dt <= 0.5; None (the
    default) takes :func:`resolution_poles` for counts_per_rev and dt, (−10, −15, −20)
    rad/s at 4096 counts/rev and 2 ms (docs/estimation.md).
    """

    J_n: float = 4.6                   # kg·m²
    B_n: float = 0.5                   # N·m·s/rad
    counts_per_rev: int = 4096         # encoder counts per wheel revolution
    dt: float = 0.002                  # s
    poles_rad_s: tuple[float, float, float] | None = None     # rad/s; None: resolution_poles
    latched_error: bool = True         # False: conventional observer (B.3)
    max_predict_s: float = 0.02        # s without a sample predicted through (at most); then lost

    def __post_init__(self) -> None:
        require_positive("J_n", self.J_n)
        check_nonnegative("B_n", self.B_n)
        if not (isinstance(self.counts_per_rev, numbers.Integral)
                and not isinstance(self.counts_per_rev, bool) and self.counts_per_rev >= 1):
            raise ParameterError("counts_per_rev", self.counts_per_rev, "must be an int >= 1")
        check_dt(self.dt)
        if self.poles_rad_s is None:
            object.__setattr__(self, "poles_rad_s", resolution_poles(self.counts_per_rev, self.dt))
        poles = self.poles_rad_s
        if not (isinstance(poles, tuple) and len(poles) == 3):
            raise ParameterError("poles_rad_s", poles, "must be a tuple of 3 negative reals")
        for p in poles:
            if not (isinstance(p, (int, float)) and math.isfinite(p) and p < 0.0):
                raise ParameterError("poles_rad_s", poles,
                                     "must be 3 finite negative reals (rad/s)")
            check_pole_dt("poles_rad_s", -p, self.dt)
        if not (isinstance(self.max_predict_s, (int, float)) and math.isfinite(self.max_predict_s)
                and 0.0 <= self.max_predict_s <= 1.0):
            raise ParameterError("max_predict_s", self.max_predict_s, "must be in [0, 1] s")
        ordered = sorted(poles)
        if min(b - a for a, b in zip(ordered, ordered[1:])) < 1e-3 * abs(ordered[0]):
            raise ParameterError("poles_rad_s", poles,
                                 "must be distinct (single-output pole placement)")


class SpeedObserverState(NamedTuple):
    omega: float = 0.0          # rad/s, ω̂
    theta: float = 0.0          # rad, θ̂
    d: float = 0.0              # N·m, d̂
    z_omega: float = 0.0        # shadow error (predicted error model), see module doc
    z_theta: float = 0.0
    z_d: float = 0.0
    last_count: int = 0
    initialised: bool = False
    rejected: int = 0           # non-finite torques, taken as 0 N·m
    missed: int = 0             # consecutive periods without a sample (see "Missing samples")


class InstantaneousSpeedObserver:
    """Appendix B's observer for one wheel; see the module docstring.

    Attributes: ``A_d, B_d, C_d`` (numpy), ``L`` (3x1), ``M = (I − L C_d) A_d``,
    ``resolution_rad`` = 2π / counts_per_rev, ``max_predict_periods`` (missing samples
    predicted through; one more and the estimate is lost, :meth:`lost`).
    """

    def __init__(self, config: SpeedObserverConfig | None = None) -> None:
        cfg = config if config is not None else SpeedObserverConfig()
        if not isinstance(cfg, SpeedObserverConfig):
            raise ParameterError("config", cfg, "must be a SpeedObserverConfig")
        self.config = cfg
        j, b = cfg.J_n, cfg.B_n
        a = np.array([[-b / j, 0.0, 1.0 / j], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])   # (B.2)
        self.A_d, self.B_d = zoh(a, np.array([[1.0 / j], [0.0], [0.0]]), cfg.dt)
        self.C_d = np.array([[0.0, 1.0, 0.0]])
        z = np.exp(np.array(cfg.poles_rad_s) * cfg.dt)
        res = place_poles(self.A_d.T, (self.C_d @ self.A_d).T, z)
        self.L = res.gain_matrix.T                                          # 3x1
        self.M = (np.eye(3) - self.L @ self.C_d) @ self.A_d
        achieved = np.sort(np.linalg.eigvals(self.M).real)
        if not np.allclose(achieved, np.sort(z), rtol=0.0, atol=1e-9):
            raise ParameterError("poles_rad_s", cfg.poles_rad_s,
                                 f"could not be placed (got z = {achieved})")
        self.resolution_rad = 2.0 * math.pi / cfg.counts_per_rev
        ad, bd, lv = self.A_d, self.B_d[:, 0], self.L[:, 0]
        # A_d = [[a00, 0, a02], [a10, 1, a12], [0, 0, 1]], B_d = [b0, b1, 0]ᵀ: θ drives
        # nothing and d is constant; the unrolled step relies on it.
        if not (ad[0, 1] == 0.0 and ad[1, 1] == 1.0 and np.array_equal(ad[2], [0.0, 0.0, 1.0])
                and bd[2] == 0.0):
            raise AssertionError("A_d/B_d lost the structure the unrolled step assumes")
        self._a = tuple(float(v) for v in (ad[0, 0], ad[0, 2], ad[1, 0], ad[1, 2],
                                            bd[0], bd[1]))
        self._l = tuple(float(v) for v in lv)
        self._latched = bool(cfg.latched_error)
        # predict through max_predict_s at most, and only through gaps whose cycle contracts
        self.max_predict_periods = self._contracting_periods(int(cfg.max_predict_s / cfg.dt + 1e-9))

    def _matrices(self) -> tuple[np.ndarray, np.ndarray]:
        a, lc = self.A_d, self.L @ self.C_d
        i3, z3 = np.eye(3), np.zeros((3, 3))
        e1 = np.array([[0.0], [1.0], [0.0]])
        upd = np.block([[(i3 - lc) @ a, z3], [(i3 - lc) @ e1 @ self.C_d @ a, z3]])
        if self._latched:
            miss = np.block([[a, -lc @ a], [z3, self.M]])
        else:
            miss = np.block([[a, z3], [z3, z3]])
        return upd, miss

    def _contracting_periods(self, periods: int) -> int:
        """The largest n <= periods such that every gap of 0..n is contracting."""
        upd, miss = self._matrices()
        t = upd
        for n in range(periods + 1):
            if float(np.max(np.abs(np.linalg.eigvals(t)))) >= 1.0:
                return n - 1
            t = t @ miss
        return periods

    def gap_spectral_radius(self, periods: int) -> float:
        """Largest spectral radius, over gaps of 0..``periods`` missing samples, of the
        noise-free error transition "gap predicted, then one update" (module docstring).

        Error e = x − x̂ and shadow z: a missing sample gives e ← A_d e − L C_d A_d z,
        z ← M z (latched; both without feedback if not); an update gives
        e ← (I − L C_d) A_d e, z ← (I − L C_d) E1 C_d A_d e.
        """
        upd, miss = self._matrices()
        worst, t = 0.0, upd
        for _ in range(periods + 1):
            worst = max(worst, float(np.max(np.abs(np.linalg.eigvals(t)))))
            t = t @ miss
        return worst

    def lost(self, state: SpeedObserverState) -> bool:
        """The estimate is lost: more than ``max_predict_periods`` samples missing (held)."""
        return state.missed > self.max_predict_periods

    def start(self, encoder_count_unwrapped: int, omega_rad_s: float = 0.0, rejected: int = 0
              ) -> SpeedObserverState:
        """Initialised at a count: θ̂ in the middle of its interval, ω̂ given, d̂ = 0."""
        count = int(encoder_count_unwrapped)
        return SpeedObserverState(omega_rad_s, (count + 0.5) * self.resolution_rad, 0.0,
                                  0.0, 0.0, 0.0, count, True, rejected)

    def initial_state(self) -> SpeedObserverState:
        """Not initialised: the first valid count sets θ̂ to the middle of its interval."""
        return SpeedObserverState()

    def step(self, state: SpeedObserverState, encoder_count_unwrapped: int,
             torque_nm: float, *, valid: bool = True
             ) -> tuple[SpeedObserverState, float]:
        """One sample: the unwrapped count now, the torque that acted over the last period.

        valid=False (no encoder sample this tick): predict with the latched error and keep
        the last count, for at most ``max_predict_periods``; then hold (lost). The first
        sample after a lost stretch restarts the observer at its count with ω̂ held
        (module docstring, "Missing samples"). Returns (state, ω̂ in rad/s).
        """
        if not valid:
            if not state.initialised:
                return state, 0.0
            missed = state.missed + 1
            if missed > self.max_predict_periods:
                return state._replace(missed=missed), state.omega      # lost: held
            s = self.advance(state, torque_nm, None)
            return s, s.omega
        count = int(encoder_count_unwrapped)
        q = self.resolution_rad
        if not state.initialised:
            return self.start(count, 0.0, state.rejected), 0.0
        if state.missed > self.max_predict_periods:
            s = self.start(count, state.omega, state.rejected)
            return s, s.omega
        a00, a02, a10, a12, b0, b1 = self._a
        u = torque_nm if math.isfinite(torque_nm) else 0.0
        theta_p = a10 * state.omega + state.theta + a12 * state.d + b1 * u
        last = state.last_count
        if count != last:                                 # condition 1: a new pulse
            y: float | None = count * q if count > last else (count + 1) * q
        elif theta_p < count * q:                         # condition 2: θ⁻ left the
            y = count * q                                 # interval the count allows
        elif theta_p > (count + 1) * q:
            y = (count + 1) * q
        else:
            y = None
        s = self._advance(state, torque_nm, y, count)   # the new count kept in the same state
        return s, s.omega

    def advance(self, state: SpeedObserverState, torque_nm: float,
                theta_meas_rad: float | None) -> SpeedObserverState:
        """The observer law (B.8) for one step, with the update decision made by the caller.

        theta_meas_rad: the measured angle y[n] (update: ε_y = y − C_d x⁻, latched), or None
        (feed back the predicted error (B.6), or nothing if latched_error is False): a
        sample missing, counted in ``missed``.
        """
        return self._advance(state, torque_nm, theta_meas_rad, state.last_count,
                             0 if theta_meas_rad is not None else state.missed + 1)

    def _advance(self, state: SpeedObserverState, torque_nm: float,
                 theta_meas_rad: float | None, last_count: int, missed: int = 0
                 ) -> SpeedObserverState:
        a00, a02, a10, a12, b0, b1 = self._a
        l0, l1, l2 = self._l
        rejected = state.rejected
        u = torque_nm
        if not math.isfinite(u):
            u, rejected = 0.0, rejected + 1
        w, th, d = state.omega, state.theta, state.d
        w_p = a00 * w + a02 * d + b0 * u
        th_p = a10 * w + th + a12 * d + b1 * u
        if theta_meas_rad is not None:
            eps = theta_meas_rad - th_p                         # measured ε_yn
            zw, zt, zd = -l0 * eps, (1.0 - l1) * eps, -l2 * eps   # (I − L C_d) E1 ε_yn
        elif self._latched:
            zw0, zt0, zd0 = state.z_omega, state.z_theta, state.z_d
            zw_p = a00 * zw0 + a02 * zd0                        # z⁻ = A_d z
            zt_p = a10 * zw0 + zt0 + a12 * zd0
            eps = zt_p                                          # (B.6): C_d z⁻
            zw, zt, zd = zw_p - l0 * eps, zt_p - l1 * eps, zd0 - l2 * eps
        else:
            eps = 0.0                                           # (B.3): no feedback
            zw = zt = zd = 0.0
        return SpeedObserverState(w_p + l0 * eps, th_p + l1 * eps, d + l2 * eps,
                                  zw, zt, zd, last_count, state.initialised, rejected, missed)
