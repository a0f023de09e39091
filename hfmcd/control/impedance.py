"""Generalised impedance controller, (2.12)–(2.14), fig. 2.10 — and the wheel/axis split.

Structure (fig. 2.10, fig. 2.4). A nominal model driven by the known torque r (the torques
the controller knows act on the axis: rider and feedforward) gives the nominal velocity

    ω_n = r / (J_n s + B_n)                                  # nominal model, fig. 2.10

and the controller feeds back the velocity error through the impedance C(s):

    e    = ω_n − ω                                           # (2.12): e = d/(Js+B) open loop
    u_fb = C(s) e,   C(s) = J_d s/(s/ω_f + 1) + B_d + K_d/s  # (2.13), derivative filtered

Closed loop with the real plant J s ω + B ω = r + u_fb + d and J_n = J, B_n = B, the
external torque d moves the position θ = ∫ω by

    T_pd = θ/d = 1 / ((J + J_d) s² + (B + B_d) s + K_d)       # (2.14)

(for s ≪ ω_f), i.e. J_d, B_d, K_d are the inertia, damping and stiffness the external force
feels. The velocity response is s·T_pd. The parameter choices give the controllers of
§2.2.2 (one structure, different parameters):

- position control: K_d > 0 (stiffness; the position returns), (2.11);
- velocity control: K_d = 0, B_d > 0 (damping only; the position stays moved), (2.10);
- force control: the same structure read as the target impedance (M, D, K) the external
  force feels, J_d = M − J_n, B_d = D − B_n, K_d = K (:meth:`ImpedanceConfig.force_control`);
- disturbance observer (fig. 2.12): C = P_n⁻¹·Q/(1 − Q) with Q = 1/(τs + 1), i.e.
  C = (J_n s + B_n)/(τ s): J_d = 0, B_d = J_n/τ, K_d = B_n/τ
  (:meth:`ImpedanceConfig.disturbance_observer`). Then s·T_pd = P·τs/(τs + 1), which is
  (2.3) with K = 1 (ΔK = 0) and (2.1) with P_n = P: the disturbance is rejected by 1 − Q.

Only non-negative J_d, B_d, K_d are accepted: negative ones reduce the impedance (§2.2.3)
and can destabilise the loop, which the text itself calls unacceptable.

Discretisation: the nominal model by ZOH (exact for the held torque; its velocity at tick k
reflects the torque held over the previous period), C(s) by the caller's method (Tustin by
default). The pure derivative J_d s is realised through a first-order filter with cut-off
ω_f (``derivative_cutoff_rad_s``); (2.14) holds for frequencies well below ω_f. The sample
period must serve the nominal closed loop: every root of
(J_n s + B_n)·den_C(s) + num_C(s) must satisfy |p|·dt ≤ ``max_root_dt``
(see :mod:`hfmcd.control.discrete`).

Optional leash ``max_error_rad_s``: the nominal velocity is held within that distance of the
measured one, so a chair stopped by an obstacle does not let ω_n run away and the feedback
push ever harder (|u_fb| from B_d is then at most B_d·max_error).

Non-finite inputs give no torque for that tick, leave the state as it was and report the
error as NaN (when in doubt, no torque; one broken sample poisons nothing).

Wheel/axis split (used by every block of this package that acts on two wheels):

    τ_fwd = τ_l + τ_r,   τ_lat = τ_r − τ_l                  (lateral is right − left, (4.8))
    τ_l = τ_fwd/2 − τ_lat/2,   τ_r = τ_fwd/2 + τ_lat/2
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
from hfmcd.types import require_positive, require_range

# Allowed ranges (SI). Upper bounds are generous sanity limits for a 100 kg chair, there to
# catch unit slips (g·cm² for kg·m², N·mm for N·m), not tuning limits.
J_MAX = 1000.0        # kg·m²
B_MAX = 1.0e4         # N·m·s/rad
K_MAX = 1.0e5         # N·m/rad
CUTOFF_MAX = 1.0e5    # rad/s


# --------------------------------------------------------------------- wheel/axis split
def split_to_wheels(torque_fwd_nm: float, torque_lat_nm: float) -> tuple[float, float]:
    """(τ_fwd, τ_lat) → (τ_l, τ_r): τ_l = τ_fwd/2 − τ_lat/2, τ_r = τ_fwd/2 + τ_lat/2."""
    return 0.5 * (torque_fwd_nm - torque_lat_nm), 0.5 * (torque_fwd_nm + torque_lat_nm)


def wheels_to_axes(left: float, right: float) -> tuple[float, float]:
    """(x_l, x_r) → (x_l + x_r, x_r − x_l): forward sum and lateral (right − left) difference.

    For torques this inverts :func:`split_to_wheels`; for wheel rates it gives 2θ̇ (twice the
    mean wheel rate) and θ̇_r − θ̇_l.
    """
    return left + right, right - left


# --------------------------------------------------------------------- shared builders
def impedance_tf(J_d: float, B_d: float, K_d: float, derivative_cutoff_rad_s: float,
                 dt: float, method: Method) -> DiscreteTF:
    """C(s) = J_d s/(s/ω_f + 1) + B_d + K_d/s as one discrete transfer function (2.13).

    Terms that are zero are left out, so the order is 0 (B_d only), 1 (with K_d or J_d) or
    2 (both). The root bound is left to the caller's closed-loop check (the filter pole ω_f
    and the integrator are checked there), hence ``max_root_dt`` = π here.
    """
    num = np.array([B_d])
    den = np.array([1.0])
    if K_d > 0.0:        # + K_d/s
        num, den = np.polyadd(np.polymul(num, [1.0, 0.0]), [K_d]), np.polymul(den, [1.0, 0.0])
    if J_d > 0.0:        # + J_d ω_f s/(s + ω_f)
        wf = derivative_cutoff_rad_s
        num = np.polyadd(np.polymul(num, [1.0, wf]), np.polymul(den, [J_d * wf, 0.0]))
        den = np.polymul(den, [1.0, wf])
    return DiscreteTF(num=tuple(num), den=tuple(den), dt=dt, method=method,
                      max_root_dt=math.pi)


def closed_loop_poly(J_n: float, B_n: float, c: DiscreteTF) -> np.ndarray:
    """Characteristic polynomial (J_n s + B_n)·den_C + num_C of the nominal closed loop."""
    return np.polyadd(np.polymul([J_n, B_n], c.den), c.num)


def check_nominal(J_n: float, B_n: float) -> None:
    """A nominal model 1/(J_n s + B_n) must be stable: J_n > 0 (inertia), B_n ≥ 0."""
    require_range("J_n", J_n, 1e-9, J_MAX, "kg·m² (a positive inertia)")
    require_range("B_n", B_n, 0.0, B_MAX, "N·m·s/rad (B_n < 0 is an unstable nominal model)")


def check_gains(J_d: float, B_d: float, K_d: float) -> None:
    """J_d, B_d, K_d of (2.13): non-negative (a negative impedance may destabilise, §2.2.3)."""
    require_range("J_d", J_d, 0.0, J_MAX, "kg·m²")
    require_range("B_d", B_d, 0.0, B_MAX, "N·m·s/rad")
    require_range("K_d", K_d, 0.0, K_MAX, "N·m/rad")


class FirstOrderZOH(NamedTuple):
    """x' = a x + b u: a first-order model 1/(J s + B) by ZOH, state = output (velocity)."""

    a: float
    b: float

    @staticmethod
    def of(J: float, B: float, dt: float) -> FirstOrderZOH:
        ss = DiscreteSS(A=((-B / J,),), B=((1.0 / J,),), C=((1.0,),), D=((0.0,),), dt=dt,
                        method="zoh")
        return FirstOrderZOH(ss.Ad[0][0], ss.Bd[0][0])


def clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi]."""
    return lo if x < lo else hi if x > hi else x


# --------------------------------------------------------------------- the controller
@dataclass(frozen=True, slots=True)
class ImpedanceConfig:
    """Parameters of the generalised impedance controller (2.13), SI units.

    Fields
    ------
    J_n, B_n
        Nominal model of the axis, kg·m² and N·m·s/rad (J_n > 0, B_n ≥ 0).
    J_d, B_d, K_d
        Impedance gains, kg·m², N·m·s/rad, N·m/rad (≥ 0). Default 0 (no feedback).
    derivative_cutoff_rad_s
        ω_f of the filtered derivative J_d s/(s/ω_f + 1), rad/s; used only when J_d > 0.
        Default 30 rad/s: an order above the chair's mechanical bandwidth (B/J ≈ 0.1 rad/s
        open loop, a few rad/s closed loop), so (2.14) holds where the rider acts, and low
        enough that velocity noise is not amplified by more than J_d·ω_f.
    max_error_rad_s
        Leash on the velocity error ω_n − ω, rad/s (> 0). Default inf (the linear design).
    method
        Discretisation of C(s): "bilinear" (default) or "zoh".
    max_root_dt
        Bound on |p|·dt for the nominal closed loop (default 0.5, see discrete.py).
    """

    J_n: float
    B_n: float
    J_d: float = 0.0
    B_d: float = 0.0
    K_d: float = 0.0
    derivative_cutoff_rad_s: float = 30.0
    max_error_rad_s: float = math.inf
    method: Method = "bilinear"
    max_root_dt: float = DEFAULT_MAX_ROOT_DT

    def __post_init__(self) -> None:
        check_nominal(self.J_n, self.B_n)
        check_gains(self.J_d, self.B_d, self.K_d)
        require_range("derivative_cutoff_rad_s", self.derivative_cutoff_rad_s, 1e-6,
                      CUTOFF_MAX, "rad/s")
        require_range("max_error_rad_s", self.max_error_rad_s, 1e-9, math.inf, "rad/s")
        check_method(self.method)

    # Parameter choices of §2.2.2 ---------------------------------------------------
    @classmethod
    def position_control(cls, J_n: float, B_n: float, K_d: float, B_d: float = 0.0,
                         J_d: float = 0.0, **kw: object) -> ImpedanceConfig:
        """Position control: stiffness K_d > 0 (2.11); the position returns after d ends."""
        require_range("K_d", K_d, 1e-12, K_MAX, "N·m/rad (position control needs K_d > 0)")
        return cls(J_n=J_n, B_n=B_n, J_d=J_d, B_d=B_d, K_d=K_d, **kw)  # type: ignore[arg-type]

    @classmethod
    def velocity_control(cls, J_n: float, B_n: float, B_d: float, J_d: float = 0.0,
                         **kw: object) -> ImpedanceConfig:
        """Velocity control: K_d = 0, B_d > 0 (2.10); the position stays where d moved it."""
        require_range("B_d", B_d, 1e-12, B_MAX, "N·m·s/rad (velocity control needs B_d > 0)")
        return cls(J_n=J_n, B_n=B_n, J_d=J_d, B_d=B_d, K_d=0.0, **kw)  # type: ignore[arg-type]

    @classmethod
    def force_control(cls, J_n: float, B_n: float, inertia: float, damping: float,
                      stiffness: float = 0.0, **kw: object) -> ImpedanceConfig:
        """Force control: the impedance the external force feels, (2.5)/(2.14).

        ``inertia`` M ≥ J_n (kg·m²), ``damping`` D ≥ B_n (N·m·s/rad), ``stiffness`` K ≥ 0
        (N·m/rad) give J_d = M − J_n, B_d = D − B_n, K_d = K.
        """
        require_range("inertia", inertia, J_n, J_MAX, "kg·m² (at least J_n)")
        require_range("damping", damping, B_n, B_MAX, "N·m·s/rad (at least B_n)")
        return cls(J_n=J_n, B_n=B_n, J_d=inertia - J_n, B_d=damping - B_n, K_d=stiffness,
                   **kw)  # type: ignore[arg-type]

    @classmethod
    def disturbance_observer(cls, J_n: float, B_n: float, tau_s: float,
                             **kw: object) -> ImpedanceConfig:
        """The disturbance observer with Q = 1/(τs + 1) as an impedance (fig. 2.12).

        C = (J_n s + B_n)/(τ s): J_d = 0, B_d = J_n/τ, K_d = B_n/τ; the velocity response
        to d becomes P·τs/(τs + 1), (2.3) with ΔK = 0.
        """
        require_range("tau_s", tau_s, 1e-6, 100.0, "s")
        return cls(J_n=J_n, B_n=B_n, J_d=0.0, B_d=J_n / tau_s, K_d=B_n / tau_s,
                   **kw)  # type: ignore[arg-type]


class ImpedanceState(NamedTuple):
    """Nominal velocity ω_n (rad/s) and the state of C(s)."""

    nominal_velocity_rad_s: float
    controller: tuple[float, ...]


class ImpedanceOutput(NamedTuple):
    """What the block did this tick: u_fb and the signals that explain it."""

    torque_nm: float                 # u_fb, N·m on this axis (add to the motor command)
    nominal_velocity_rad_s: float    # ω_n after the leash
    error_rad_s: float               # e = ω_n − ω


class ImpedanceController:
    """Generalised impedance controller of fig. 2.10 on one axis (see module docstring).

    ``ImpedanceController(config, dt)``; ``step(state, drive_torque_nm, velocity_rad_s)``
    with ``drive_torque_nm`` the known torque r acting on the axis this tick (N·m; rider
    plus feedforward, not this block's own output) and ``velocity_rad_s`` the measured (or
    observed) velocity ω of the axis at this tick. Returns ``(state, ImpedanceOutput)``;
    the output torque is u_fb only.
    """

    __slots__ = ("config", "dt", "controller_tf", "_a", "_b", "_max_e")

    def __init__(self, config: ImpedanceConfig, dt: float) -> None:
        require_positive("dt", dt)
        self.config = config
        self.dt = float(dt)
        c = config
        self.controller_tf = impedance_tf(c.J_d, c.B_d, c.K_d, c.derivative_cutoff_rad_s,
                                          dt, c.method)
        check_root_bound(np.roots(closed_loop_poly(c.J_n, c.B_n, self.controller_tf)), dt,
                         c.max_root_dt, what="nominal closed-loop pole")
        self._a, self._b = FirstOrderZOH.of(c.J_n, c.B_n, dt)
        self._max_e = c.max_error_rad_s

    def initial_state(self, velocity_rad_s: float = 0.0) -> ImpedanceState:
        """At rest relative to the plant: ω_n = ω (no error, no feedback at switch-on)."""
        return ImpedanceState(float(velocity_rad_s), self.controller_tf.initial_state())

    def step(self, state: ImpedanceState, drive_torque_nm: float, velocity_rad_s: float
             ) -> tuple[ImpedanceState, ImpedanceOutput]:
        """One tick (plain floats). Non-finite inputs: no torque, state kept, error NaN."""
        if not (math.isfinite(velocity_rad_s) and math.isfinite(drive_torque_nm)):
            return state, ImpedanceOutput(0.0, state[0], math.nan)
        w_n = clamp(state[0], velocity_rad_s - self._max_e, velocity_rad_s + self._max_e)
        e = w_n - velocity_rad_s                                   # (2.12)
        c_state, u = self.controller_tf.step(state[1], e)          # (2.13)
        w_next = self._a * w_n + self._b * drive_torque_nm         # nominal model, ZOH
        return ImpedanceState(w_next, c_state), ImpedanceOutput(u, w_n, e)
