"""Lateral disturbance rejection, force type and position type, (4.8)–(4.13), figs. 4.17–4.18.

Lateral axis (docs/architecture.md): the wheel-angle difference Δθ = θ_r − θ_l with
Δτ = τ_r − τ_l and the yaw model J Δθ̈ + B Δθ̇ = Δτ + d_lat, P = 1/(J s + B), where
d_lat = d_r − d_l (4.8) is the difference of the external torques on the wheels (a cross
slope turns the chair downhill). Heading ψ (positive left) = r·Δθ/track. Each block outputs
the lateral torque τ_lat = Δτ, split as τ_l = −τ_lat/2, τ_r = +τ_lat/2
(:func:`hfmcd.control.impedance.split_to_wheels` with τ_fwd = 0).

Force type (fig. 4.17, (4.9), (4.10)) — a lateral disturbance observer
----------------------------------------------------------------------
C_2 = ½ P_n⁻¹/(τs + 1) per wheel, i.e. on the lateral axis the lateral torque cancels the
low-pass filtered disturbance estimate:

    d̂_lat = Q(s)·(P_n⁻¹ Δθ̇ − Δτ_applied),   Q = 1/(τ s + 1)
    τ_lat  = −d̂_lat

and the forward impedance C_1 of fig. 4.5 acts on the lateral axis too (the red blocks
of fig. 4.17: C_1 is per wheel, so on Δθ it is the same C_1 on the difference of the
wheels' errors). Per wheel C_1 = J_d,w s + B_d,w with the forward axis's B_d = 2 B_d,w
(τ_θ = τ_l + τ_r on the mean angle), so on the lateral axis it is J_d/2 s + B_d/2 on
Δθ̇_n − Δθ̇, Δθ̇_n the nominal yaw model driven by the known lateral torque (the rider's
rim difference and the assist's: what the rider asked for is not resisted):

    τ_lat = −d̂_lat + (J_d,lat s/(s/ω_f + 1) + B_d,lat)(Δθ̇_n − Δθ̇)
    e_lat/d_lat = P/(1 + P C_1) · (1 − Q) = P/(1 + P C_1) · τs/(τs + 1)       # (4.9)+(4.10)

which vanishes as τ → 0 ("0 ideally"), and a constant d leaves the heading offset
Δθ = τ d/(B + B_d,lat): C_1 divides the offset of the bare observer by (B + B_d,lat)/B
(11 with the defaults). Discretisation: P_n⁻¹ is the exact inverse of the ZOH nominal
model, P_d⁻¹ = (1 − a z⁻¹)/(b z⁻¹): (Δθ̇[k] − a·Δθ̇[k−1])/b is the torque that acted over
the last period, so with Δτ_applied = that torque (C_1's part included) the raw estimate
is exactly the disturbance held over the last period; Q by the caller's method (Tustin
default). The discrete loop is therefore P_d/(1 + P_d C_1) (1 − Q_d z⁻¹): one sample
more lag than (4.9), which moves the steady offset to (τ + dt)·d/(B + B_d,lat). The
nominal model is held within ``max_rate_error_rad_s`` of Δθ̇ (a leash, as the forward
attenuation's: a chair held against a wall does not wind it up).

Position type (fig. 4.18, (4.11)–(4.13)) — heading feedback
------------------------------------------------------------
C_2 = ½(K_D s + K_P) on the wheel-angle error, with the forward impedance C_1 = J_d s + B_d
on the rate error; on the lateral axis

    τ_lat = (J_d s/(s/ω_f + 1) + B_d + K_D)(Δθ̇_n − Δθ̇) + K_P (Δθ_n − Δθ̂)
    Δθ̂   = ψ̂ · track / r                                   (heading fed back)

where Δθ̇_n, Δθ_n come from the nominal yaw model driven by the known lateral torque (the
rider's rim torques and the feedforward assist, so the rider still steers). Closed loop:

    Δθ/d_lat = 1/((J + J_d) s² + (B + B_d + K_D) s + K_P)                         # (4.13)

(the velocity form is (4.11)); a constant d_lat leaves the constant error d_lat/K_P.
Nominal model ZOH (states Δθ̇_n, Δθ_n), the rate impedance Tustin by default.

Non-finite inputs give no torque for that tick and leave the state as it was. Both types
clamp |τ_lat| to ``max_torque_nm`` and report it; the position type also holds
Δθ_n within ``max_angle_error_rad`` of Δθ̂ (a leash: the rider can always overpower it,
and it never winds up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hfmcd.control.discrete import (
    DEFAULT_MAX_ROOT_DT,
    DiscreteSS,
    DiscreteTF,
    Method,
    check_method,
    check_root_bound,
)
from hfmcd.control.impedance import (
    B_MAX,
    CUTOFF_MAX,
    K_MAX,
    FirstOrderZOH,
    check_gains,
    check_nominal,
    clamp,
    impedance_tf,
    split_to_wheels,
)
from hfmcd.types import ChairModel, require_positive, require_range

_CHAIR = ChairModel()
TORQUE_MAX_NM = 500.0     # sanity bound on any torque limit (catches unit slips)


def _check_torque_limit(value: float) -> None:
    require_range("max_torque_nm", value, 1e-9, TORQUE_MAX_NM, "N·m")


# ======================================================================= force type
@dataclass(frozen=True, slots=True)
class LateralForceConfig:
    """Force-type lateral rejection (fig. 4.17), lateral axis Δθ = θ_r − θ_l, SI units.

    J_n, B_n
        Nominal yaw model, kg·m², N·m·s/rad. Default ChairModel.J_yaw = 4.29, B_yaw = 1.0.
    tau_s
        Time constant of Q = 1/(τs + 1), s. Default 0.1: rejects a cross slope within a few
        tenths of a second, leaving the heading offset τ·d/(B + B_d)·r/track (0.1 s · 5 N·m
        / 11 ≈ 0.045 rad of Δθ, ≈ 0.024 rad (1.4°) of heading, for a 5 N·m cross-slope
        torque; without C_1, B_d = 0, eleven times that).
    J_d, B_d
        C_1 of fig. 4.17 on the lateral axis, kg·m² and N·m·s/rad (≥ 0): the forward
        attenuation's per-wheel impedance, i.e. half of attenuation.J_d, attenuation.B_d
        (hfmcd.params.mapping passes them; 0 when the attenuation is disabled). Default 0, 10.
    derivative_cutoff_rad_s
        ω_f of the J_d term, rad/s. Default 30.
    max_rate_error_rad_s
        Leash on Δθ̇_n − Δθ̇, rad/s. Default 3.0 (30 N·m from B_d at most).
    max_torque_nm
        Limit of |τ_lat|, N·m. Default 40 (±20 N·m per wheel).
    method
        Discretisation of Q; default "bilinear".
    """

    J_n: float = _CHAIR.J_yaw
    B_n: float = _CHAIR.B_yaw
    tau_s: float = 0.1
    J_d: float = 0.0
    B_d: float = 10.0
    derivative_cutoff_rad_s: float = 30.0
    max_rate_error_rad_s: float = 3.0
    max_torque_nm: float = 40.0
    method: Method = "bilinear"
    max_root_dt: float = DEFAULT_MAX_ROOT_DT

    def __post_init__(self) -> None:
        check_nominal(self.J_n, self.B_n)
        require_range("tau_s", self.tau_s, 1e-6, 100.0, "s")
        check_gains(self.J_d, self.B_d, 0.0)
        require_range("derivative_cutoff_rad_s", self.derivative_cutoff_rad_s, 1e-6,
                      CUTOFF_MAX, "rad/s")
        require_range("max_rate_error_rad_s", self.max_rate_error_rad_s, 1e-9, math.inf, "rad/s")
        _check_torque_limit(self.max_torque_nm)
        check_method(self.method)

    @classmethod
    def from_chair(cls, chair: ChairModel, **overrides: object) -> LateralForceConfig:
        """Nominal model from a ChairModel (J_yaw, B_yaw)."""
        return cls(J_n=chair.J_yaw, B_n=chair.B_yaw, **overrides)  # type: ignore[arg-type]


class LateralForceState(NamedTuple):
    previous_rate_rad_s: float       # Δθ̇ at the previous tick
    q_filter: tuple[float, ...]
    nominal_rate_rad_s: float = 0.0  # Δθ̇_n of the nominal yaw model (C_1's reference)
    c1_filter: tuple[float, ...] = ()


class LateralForceOutput(NamedTuple):
    torque_nm: float                 # τ_lat = τ_r − τ_l, N·m
    torque_l_nm: float               # −τ_lat/2
    torque_r_nm: float               # +τ_lat/2
    disturbance_estimate_nm: float   # d̂_lat (before the clamp)
    saturated: bool                  # the torque limit was reached
    impedance_nm: float = 0.0        # C_1's part, (J_d s + B_d)(Δθ̇_n − Δθ̇)


class LateralForceType:
    """Force-type lateral rejection: a lateral disturbance observer (fig. 4.17).

    ``LateralForceType(config, dt)``;
    ``step(state, rate_diff_rad_s, applied_torque_nm, known_torque_nm)
    -> (state, LateralForceOutput)``, ``rate_diff_rad_s`` = θ̇_r − θ̇_l at this tick,
    ``applied_torque_nm`` = the known lateral torque that acted over the period just
    ended: the lateral motor command of the previous tick as sent (after any limit) plus
    the rider's τ_h,r − τ_h,l (giving the torque actually applied keeps the estimate right
    when something downstream limits it); ``known_torque_nm`` = the lateral torque the
    rider asks for this tick, τ_h,r − τ_h,l plus the assist's difference (feedforward,
    one-hand, sensorless), which drives C_1's nominal model. With B_d = J_d = 0 it is
    unused (the bare observer).
    """

    __slots__ = ("config", "dt", "q", "_a", "_b", "_inv_b", "_max", "c1", "_max_e", "_c1_on")

    def __init__(self, config: LateralForceConfig, dt: float) -> None:
        require_positive("dt", dt)
        self.config = config
        self.dt = float(dt)
        self.q = DiscreteTF(num=(1.0,), den=(config.tau_s, 1.0), dt=dt, method=config.method,
                            max_root_dt=config.max_root_dt)
        check_root_bound([config.B_n / config.J_n], dt, config.max_root_dt,
                         what="nominal-model pole")
        self._a, self._b = FirstOrderZOH.of(config.J_n, config.B_n, dt)
        self._inv_b = 1.0 / self._b
        self._max = config.max_torque_nm
        self.c1 = impedance_tf(config.J_d, config.B_d, 0.0, config.derivative_cutoff_rad_s,
                               dt, config.method)
        if config.J_d > 0.0:
            check_root_bound([config.derivative_cutoff_rad_s], dt, config.max_root_dt,
                             what="C_1 derivative filter pole")
        self._max_e = config.max_rate_error_rad_s
        self._c1_on = config.J_d > 0.0 or config.B_d > 0.0

    def initial_state(self, rate_diff_rad_s: float = 0.0) -> LateralForceState:
        """Estimate zero, the nominal model at the present rate: no kick at switch-on."""
        r = float(rate_diff_rad_s)
        return LateralForceState(r, self.q.initial_state(), r, self.c1.initial_state())

    def step(self, state: LateralForceState, rate_diff_rad_s: float, applied_torque_nm: float,
             known_torque_nm: float = 0.0) -> tuple[LateralForceState, LateralForceOutput]:
        """One tick (plain floats). Non-finite inputs: no torque, state kept, estimate NaN."""
        if not (math.isfinite(rate_diff_rad_s) and math.isfinite(applied_torque_nm)
                and math.isfinite(known_torque_nm)):
            return state, LateralForceOutput(0.0, 0.0, 0.0, math.nan, False)
        # P_d⁻¹ Δθ̇: the torque that explains the last period's change of rate, less the
        # known one, is the disturbance held over that period.
        raw = (rate_diff_rad_s - self._a * state[0]) * self._inv_b - applied_torque_nm
        q_state, d_hat = self.q.step(state[1], raw)                 # d̂ = Q(...)
        w_n, c1_state, u_c1 = state[2], state[3], 0.0
        if self._c1_on:
            w_n = clamp(w_n, rate_diff_rad_s - self._max_e, rate_diff_rad_s + self._max_e)
            c1_state, u_c1 = self.c1.step(c1_state, w_n - rate_diff_rad_s)   # C_1 (fig. 4.17)
            w_n = self._a * w_n + self._b * known_torque_nm          # nominal yaw model, ZOH
        u = u_c1 - d_hat                                            # (4.10): cancel d̂
        tau = clamp(u, -self._max, self._max)
        left, right = split_to_wheels(0.0, tau)
        return (LateralForceState(rate_diff_rad_s, q_state, w_n, c1_state),
                LateralForceOutput(tau, left, right, d_hat, tau != u, u_c1))


# ==================================================================== position type
@dataclass(frozen=True, slots=True)
class LateralPositionConfig:
    """Position-type lateral rejection (fig. 4.18), lateral axis, SI units.

    J_n, B_n
        Nominal yaw model, kg·m², N·m·s/rad. Default ChairModel.J_yaw, B_yaw.
    K_P
        Stiffness against d_lat, N·m/rad of Δθ (> 0). Default 100: a 5 N·m cross-slope
        torque leaves 0.05 rad of Δθ, i.e. 0.027 rad (1.5°) of heading.
    K_D
        Damping, N·m·s/rad (≥ 0). Default 28: with J = 4.29, B = 1 the closed loop (4.13) has
        ω_n = √(K_P/J) = 4.8 rad/s and ζ = (B + K_D)/(2√(K_P J)) = 0.70.
    J_d, B_d
        The forward-type impedance C_1 on the lateral axis (fig. 4.18's red blocks), kg·m²
        and N·m·s/rad (≥ 0). Default 0.
    derivative_cutoff_rad_s
        ω_f of the J_d term, rad/s. Default 30.
    max_angle_error_rad
        Leash on Δθ_n − Δθ̂, rad of wheel-angle difference. Default 0.5 (≈ 0.27 rad of
        heading; K_P·0.5 = 50 N·m at most from the stiffness).
    max_torque_nm
        Limit of |τ_lat|, N·m. Default 40.
    wheel_radius_m, track_m
        To convert heading to Δθ = ψ·track/r. Default ChairModel's 0.30 m, 0.56 m.
    method
        Discretisation of the rate impedance; default "bilinear".
    """

    J_n: float = _CHAIR.J_yaw
    B_n: float = _CHAIR.B_yaw
    K_P: float = 100.0
    K_D: float = 28.0
    J_d: float = 0.0
    B_d: float = 0.0
    derivative_cutoff_rad_s: float = 30.0
    max_angle_error_rad: float = 0.5
    max_torque_nm: float = 40.0
    wheel_radius_m: float = _CHAIR.wheel_radius_m
    track_m: float = _CHAIR.track_m
    method: Method = "bilinear"
    max_root_dt: float = DEFAULT_MAX_ROOT_DT

    def __post_init__(self) -> None:
        check_nominal(self.J_n, self.B_n)
        check_gains(self.J_d, self.B_d, 0.0)
        require_range("K_P", self.K_P, 1e-9, K_MAX, "N·m/rad (position type needs K_P > 0)")
        require_range("K_D", self.K_D, 0.0, B_MAX, "N·m·s/rad")
        require_range("derivative_cutoff_rad_s", self.derivative_cutoff_rad_s, 1e-6,
                      CUTOFF_MAX, "rad/s")
        require_range("max_angle_error_rad", self.max_angle_error_rad, 1e-9, math.inf, "rad")
        _check_torque_limit(self.max_torque_nm)
        require_range("wheel_radius_m", self.wheel_radius_m, 0.05, 1.0, "m")
        require_range("track_m", self.track_m, 0.1, 2.0, "m")
        check_method(self.method)

    @classmethod
    def from_chair(cls, chair: ChairModel, **overrides: object) -> LateralPositionConfig:
        """Nominal model and geometry from a ChairModel."""
        return cls(J_n=chair.J_yaw, B_n=chair.B_yaw, wheel_radius_m=chair.wheel_radius_m,
                   track_m=chair.track_m, **overrides)  # type: ignore[arg-type]


class LateralPositionState(NamedTuple):
    nominal_rate_rad_s: float        # Δθ̇_n
    nominal_angle_rad: float         # Δθ_n
    rate_filter: tuple[float, ...]


class LateralPositionOutput(NamedTuple):
    torque_nm: float                 # τ_lat = τ_r − τ_l, N·m
    torque_l_nm: float               # −τ_lat/2
    torque_r_nm: float               # +τ_lat/2
    angle_error_rad: float           # Δθ_n − Δθ̂ (after the leash)
    rate_error_rad_s: float          # Δθ̇_n − Δθ̇
    saturated: bool                  # the torque limit was reached


class LateralPositionType:
    """Position-type lateral rejection: heading feedback with stiffness K_P (fig. 4.18).

    ``LateralPositionType(config, dt)``;
    ``step(state, known_torque_nm, rate_diff_rad_s, heading_rad)
    -> (state, LateralPositionOutput)`` with ``known_torque_nm`` the known lateral torque
    this tick (τ_h,r − τ_h,l plus the feedforward assist's difference; N·m),
    ``rate_diff_rad_s`` = θ̇_r − θ̇_l and ``heading_rad`` = ψ̂ (positive left).
    """

    __slots__ = ("config", "dt", "rate_tf", "_nominal", "_to_angle", "_kp", "_max_e", "_max_t")

    def __init__(self, config: LateralPositionConfig, dt: float) -> None:
        require_positive("dt", dt)
        c = config
        self.config = c
        self.dt = float(dt)
        self.rate_tf = impedance_tf(c.J_d, c.B_d + c.K_D, 0.0, c.derivative_cutoff_rad_s,
                                    dt, c.method)
        # nominal closed loop: s(J s + B)·den + s·num + K_P·den
        tf = self.rate_tf
        poly = np.polyadd(np.polymul([c.J_n, c.B_n, 0.0], tf.den),
                          np.polyadd(np.polymul([1.0, 0.0], tf.num), np.polymul([c.K_P], tf.den)))
        check_root_bound(np.roots(poly), dt, c.max_root_dt, what="nominal closed-loop pole")
        # nominal yaw model with states (Δθ̇_n, Δθ_n), ZOH: exact for the held torque
        ss = DiscreteSS(A=((-c.B_n / c.J_n, 0.0), (1.0, 0.0)), B=((1.0 / c.J_n,), (0.0,)),
                        C=((1.0, 0.0), (0.0, 1.0)), D=((0.0,), (0.0,)), dt=dt,
                        method="zoh", max_root_dt=c.max_root_dt)
        (a00, a01), (a10, a11) = ss.Ad
        self._nominal = (a00, a01, a10, a11, ss.Bd[0][0], ss.Bd[1][0])   # unrolled below
        self._to_angle = c.track_m / c.wheel_radius_m
        self._kp = c.K_P
        self._max_e = c.max_angle_error_rad
        self._max_t = c.max_torque_nm

    def initial_state(self, rate_diff_rad_s: float = 0.0, heading_rad: float = 0.0
                      ) -> LateralPositionState:
        """Nominal model where the chair is: no torque at switch-on."""
        return LateralPositionState(float(rate_diff_rad_s), heading_rad * self._to_angle,
                                    self.rate_tf.initial_state())

    def step(self, state: LateralPositionState, known_torque_nm: float, rate_diff_rad_s: float,
             heading_rad: float) -> tuple[LateralPositionState, LateralPositionOutput]:
        """One tick (plain floats). Non-finite inputs: no torque, state kept, errors NaN."""
        if not (math.isfinite(known_torque_nm) and math.isfinite(rate_diff_rad_s)
                and math.isfinite(heading_rad)):
            return state, LateralPositionOutput(0.0, 0.0, 0.0, math.nan, math.nan, False)
        w_n, th_n, f_state = state
        th = heading_rad * self._to_angle                        # Δθ̂ = ψ̂·track/r
        th_n = clamp(th_n, th - self._max_e, th + self._max_e)   # leash
        e_rate = w_n - rate_diff_rad_s
        e_angle = th_n - th
        f_state, u_rate = self.rate_tf.step(f_state, e_rate)     # (J_d s + B_d + K_D) e
        u = u_rate + self._kp * e_angle                          # + K_P e, (4.12)
        tau = clamp(u, -self._max_t, self._max_t)
        a00, a01, a10, a11, b0, b1 = self._nominal              # x' = Ad x + Bd τ (ZOH)
        w_next = a00 * w_n + a01 * th_n + b0 * known_torque_nm
        th_next = a10 * w_n + a11 * th_n + b1 * known_torque_nm
        left, right = split_to_wheels(0.0, tau)
        return (LateralPositionState(w_next, th_next, f_state),
                LateralPositionOutput(tau, left, right, e_angle, e_rate, tau != u))
