"""Torque-sensorless power assist with gravity compensation (chapter 5, fig. 5.7; (2.15), (5.2)).

One block per wheel. The wheel's disturbance observer (figs. 5.6, 5.7; built elsewhere, in
:mod:`hfmcd.estimation`, on the same nominal J_n, B_n) estimates everything that is not the
motor's torque — the rider's push, gravity on a slope, unmodelled friction — as d̂. This block
turns d̂ into a target velocity through the target impedance and tracks it with the gain A:

    τ̂_g     = −M sin φ̂_slope                 estimated gravity torque on this wheel (5.16)
    τ̂_human = d̂ − τ̂_g                        gravity removed from the estimate      (5.17)
    v_imp   = τ̂_human / (J_M s + B_M)         target impedance, clamped to ±v_imp_max
    τ_motor = A (v_imp + r − ω)               velocity loop; r is (5.4)'s τ_ref

Derivation of (5.2) (plant 1/(J s + B), ideal observer d̂ = d, r = 0, no slope):

    (J s + B) ω = τ_motor + d = A (d/(J_M s + B_M) − ω) + d
    (J s + B + A) ω = d (J_M s + B_M + A)/(J_M s + B_M)
    ω/d = (J_M s + B_M + A) / ((J s + B + A)(J_M s + B_M))                          (5.2)

and with r, ω = A/(J s + B + A)·r + (5.2)·d, which is (5.4): r is the velocity loop's
reference (rad/s in SI), entering through A. :mod:`hfmcd.control.metrics` gives K', τ_b',
τ_l, τ_h, the jerk peak, the stopping-force ratio (5.6) and the stability bound (5.15).

Gravity compensation, exactly. On a slope of angle φ (uphill positive, DESIGN.md section 1)
gravity adds d_g = −M sin φ to each wheel's disturbance, M = (m g r)/2 per wheel for the
total mass m: (5.16). The observer cannot tell it from the rider's push, so the assist would
amplify it by the DC gain K'·B like a push — the chair would run downhill or roll back faster
than with no assist at all. The block subtracts the estimate τ̂_g = −M sin φ̂ before the
target impedance, (5.17) in this project's sign convention (the text's "− M sin φ̂" has φ
positive downhill). With φ̂ exact and no push, v_imp → 0 and the motor torque is −A ω: the
assist then *damps* the roll, ω → −M sin φ/(B + A), a factor B/(B + A) of the unassisted
chair's speed. φ̂ must be the *slope*, never the pitch of a wheelie: §3.4.4 tells them apart
by d̂_θ (steady on a slope, not in a wheelie); the caller passes 0 when not on a slope.

Discretisation: the target impedance is discretised once with Tustin ("bilinear", default;
keeps its DC gain 1/B_M and maps its stable pole to a stable one, with no extra delay) or
ZOH, by :class:`~hfmcd.control.discrete.DiscreteTF`; the block steps its two coefficients in
plain floats so that it can clamp v_imp inside the recursion (the filter's memory never
winds beyond the clamp).

Safety: a non-finite input leaves the state untouched and gives zero torque this tick with
``input_fault`` set; the state counts such ticks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from hfmcd.control.discrete import METHODS, DiscreteTF
from hfmcd.control.metrics import door_ratio, robust_stability, stability_bound
from hfmcd.errors import ParameterError
from hfmcd.types import GRAVITY_M_S2, ChairModel, require_positive, require_range

_CHAIR = ChairModel()

# Per-wheel nominal values of the default chair (docs/architecture.md: half of J_theta, B_theta).
DEFAULT_J_N = _CHAIR.J_theta / 2.0            # 4.6 kg·m²
DEFAULT_B_N = _CHAIR.B_theta / 2.0            # 0.5 N·m·s/rad
# 6 km/h (the overspeed default of DESIGN.md section 6) at the wheel rim
DEFAULT_V_IMP_MAX_RAD_S = (6.0 / 3.6) / _CHAIR.wheel_radius_m


def gravity_gain_nm(J_n: float, wheel_radius_m: float) -> float:
    """M of (5.17) per wheel, N·m per unit sin(slope), from the per-wheel inertia.

    J_theta = m r² + (wheel inertia) (types.ChairModel), so m ≈ 2 J_n / r² and
    M = m g r / 2 = J_n g / r. Ignoring the wheels' own inertia overstates m by a few per
    cent, which errs on the braking side downhill.
    """
    require_positive("J_n", J_n)
    require_positive("wheel_radius_m", wheel_radius_m)
    return J_n * GRAVITY_M_S2 / wheel_radius_m


DEFAULT_M_GRAVITY_NM = gravity_gain_nm(DEFAULT_J_N, _CHAIR.wheel_radius_m)   # 150.4 N·m


@dataclass(frozen=True, slots=True)
class SensorlessAssistConfig:
    """Parameters of one wheel's sensorless assist (SI, at the wheel).

    dt               sample period, s (default 0.002, 500 Hz)
    J_M              target inertia, kg·m² (default 1.5)
    B_M              target damping, N·m·s/rad (default 0.16)
    A                velocity-loop gain, N·m·s/rad (default 10.0)
    J_n, B_n         the disturbance observer's nominal inertia and damping for this wheel
                     (defaults J_theta/2 = 4.6 kg·m², B_theta/2 = 0.5 N·m·s/rad)
    J_real_min       smallest real per-wheel inertia the chair can have (lightest rider),
                     kg·m²; the stability bound (5.15) is checked against it (default 4.6)
    J_real_max       largest real per-wheel inertia (heaviest rider), kg·m² (default 9.2)
    B_real_min       smallest real per-wheel damping, N·m·s/rad (default 0.5)
    B_real_max       largest real per-wheel damping (rough ground, carpet), N·m·s/rad
                     (default 2.5, five times the nominal rolling loss)
    dob_cutoff_rad_s cut-off ω_c of the wheel's disturbance observer filter ω_c/(s + ω_c),
                     rad/s (default 50); the core must build the observer with this value
    M_gravity_nm     M of (5.17): gravity torque on this wheel per unit sin(slope), N·m
                     (default J_n g / r = 150.4 N·m; 0 disables gravity compensation)
    v_imp_max_rad_s  clamp of the target velocity, rad/s (default 6 km/h at r = 0.30 m,
                     5.56 rad/s)
    v_ref_rad_s      the velocity loop's reference r of (5.4)–(5.6), rad/s (default 0: pure
                     assist). The caller passes it to :meth:`SensorlessAssist.step` (the
                     block's ``reference_rad_s``). With r ≠ 0 the chair runs at
                     A r/(B + A) on its own and a rider stops it with A B_M/(B_M + A)·r of
                     torque (5.6), the door ratio B_M (B + A)/(B (B_M + A)) of an
                     uncontrolled chair's B·ω₀; that ratio exceeds 1 exactly when B_M > B,
                     so r ≠ 0 is refused with B_M > B_real_min (the least real damping,
                     where the ratio is largest): the controlled chair would be harder to
                     stop than an uncontrolled one.
    method           discretisation of the target impedance: "bilinear" (default) or "zoh"

    Defaults, and why (Table 5.1's ideas in SI at the wheel). The text sets J_M < J,
    B_M < B and A ≫ B. Its own values (J_M/J = 0.21, B_M/B = 0.01, A/B = 10) give a DC
    assist ratio K'·B = 91 and τ_l = 5 s for a one-link arm; on a chair that is a nearly
    frictionless vehicle. Here: A = 20 B = 10 N·m·s/rad (τ_b' = J/(B + A) = 0.44 s, 20 N·m at
    2 rad/s of tracking error); B_M = 0.16 so that K'·B = 3.0, the low-frequency velocity
    gain of a conventional assist with α = 2; J_M = 1.5 so that τ_l = J_M/B_M = 9.4 s, about
    the unassisted coasting time constant J/B = 9.2 s (the assist does not brake a coasting
    chair harder than its own rolling loss). Then τ_h = 0.15 s, τ_h/τ_l = 0.016, and the
    bound (5.15) allows J_n < 6.25 kg·m², B_n < 0.668 N·m·s/rad for the default chair.

    Refused at construction (ParameterError naming the parameter, its value and the allowed
    range): any non-finite value; dt, J_M, B_M, A, J_n, the real ranges, dob_cutoff_rad_s,
    v_imp_max_rad_s ≤ 0; a real range with min > max; B_n, M_gravity_nm < 0 (J_n ≤ 0 or
    B_n < 0 is an unstable or meaningless nominal model); J_n or B_n at or beyond the bound
    (5.15) for the real minimum J, B (named J_n or B_n, with the bound); a B_n so far below
    the real damping that the third-order loop with the observer filter is unstable
    somewhere in the real box (metrics.robust_stability; named B_n, with the worst real
    J, B); an unknown method; a dt too coarse for the target impedance (discrete.py's bound).
    """

    dt: float = 0.002
    J_M: float = 1.5
    B_M: float = 0.16
    A: float = 10.0
    J_n: float = DEFAULT_J_N
    B_n: float = DEFAULT_B_N
    J_real_min: float = DEFAULT_J_N
    J_real_max: float = 2.0 * DEFAULT_J_N
    B_real_min: float = DEFAULT_B_N
    B_real_max: float = 5.0 * DEFAULT_B_N
    dob_cutoff_rad_s: float = 50.0
    M_gravity_nm: float = DEFAULT_M_GRAVITY_NM
    v_imp_max_rad_s: float = DEFAULT_V_IMP_MAX_RAD_S
    v_ref_rad_s: float = 0.0
    method: str = "bilinear"

    def __post_init__(self) -> None:
        for name in ("dt", "J_M", "B_M", "A", "J_n", "J_real_min", "J_real_max",
                     "B_real_min", "B_real_max", "dob_cutoff_rad_s", "v_imp_max_rad_s"):
            require_positive(name, getattr(self, name))
        for lo, hi in (("J_real_min", "J_real_max"), ("B_real_min", "B_real_max")):
            if getattr(self, lo) > getattr(self, hi):
                raise ParameterError(hi, getattr(self, hi),
                                     f"must be >= {lo} = {getattr(self, lo)!r}")
        require_range("B_n", self.B_n, 0.0, math.inf, "N·m·s/rad")
        require_range("M_gravity_nm", self.M_gravity_nm, 0.0, math.inf, "N·m")
        if not math.isfinite(self.M_gravity_nm):
            raise ParameterError("M_gravity_nm", self.M_gravity_nm, "must be finite")
        if self.method not in METHODS:
            raise ParameterError("method", self.method, f"must be one of {METHODS}")
        if not (isinstance(self.v_ref_rad_s, (int, float)) and abs(self.v_ref_rad_s) <= self.v_imp_max_rad_s):
            raise ParameterError("v_ref_rad_s", self.v_ref_rad_s,
                                 f"must be a finite number within ±v_imp_max_rad_s = {self.v_imp_max_rad_s:g} rad/s")
        if self.v_ref_rad_s != 0.0 and self.B_M > self.B_real_min:
            ratio = door_ratio(self.B_real_min, self.B_M, self.A)
            raise ParameterError(
                "v_ref_rad_s", self.v_ref_rad_s,
                f"must be 0 with B_M = {self.B_M:g} > B_real_min = {self.B_real_min:g} N·m·s/rad: "
                f"stopping the chair would take {ratio:.3g}× the torque an uncontrolled chair at "
                "the same speed needs ((5.6), door ratio > 1); lower B_M below the real damping")
        J_n_max, B_n_max = stability_bound(self.J_real_min, self.B_real_min,
                                           self.J_M, self.B_M, self.A)
        real = (f"the stability bound (5.15) for real J >= {self.J_real_min:g} kg·m², "
                f"B >= {self.B_real_min:g} N·m·s/rad, J_M = {self.J_M:g}, "
                f"B_M = {self.B_M:g}, A = {self.A:g}")
        if not self.J_n < J_n_max:
            raise ParameterError("J_n", self.J_n, f"must be in (0, {J_n_max:.6g}) kg·m²: {real}")
        if not self.B_n < B_n_max:
            raise ParameterError("B_n", self.B_n,
                                 f"must be in [0, {B_n_max:.6g}) N·m·s/rad: {real}")
        rs = robust_stability((self.J_real_min, self.J_real_max),
                              (self.B_real_min, self.B_real_max), self.J_M, self.B_M, self.A,
                              self.J_n, self.B_n, self.dob_cutoff_rad_s)
        if not rs.stable:
            raise ParameterError(
                "B_n", self.B_n,
                f"must not be so far below the real damping: with J_n = {self.J_n:g}, "
                f"dob_cutoff_rad_s = {self.dob_cutoff_rad_s:g} the loop with the observer "
                f"filter is unstable at real J = {rs.J_worst:.6g} kg·m², "
                f"B = {rs.B_worst:.6g} N·m·s/rad, inside J in [{self.J_real_min:g}, "
                f"{self.J_real_max:g}], B in [{self.B_real_min:g}, {self.B_real_max:g}] "
                "(raise B_n, or change dob_cutoff_rad_s)")

    def observer_parameters(self) -> dict[str, float]:
        """Keyword arguments for this wheel's disturbance observer, so that it is built on the
        values this config was validated with: ``DisturbanceObserver(**cfg.observer_parameters())``
        (hfmcd.estimation; J_n, B_n, cutoff_rad_s, dt)."""
        return {"J_n": self.J_n, "B_n": self.B_n, "cutoff_rad_s": self.dob_cutoff_rad_s,
                "dt": self.dt}

    @classmethod
    def for_chair(cls, chair: ChairModel, **overrides: object) -> SensorlessAssistConfig:
        """Defaults for another chair: per-wheel J_n, B_n (and the real minimum) from it.

        J_n = J_theta/2, B_n = B_theta/2, J_real_min = J_n, J_real_max = 2 J_n,
        B_real_min = B_n, B_real_max = 5 B_n, M_gravity_nm = J_n g / r,
        v_imp_max = 6 km/h at its wheel radius; J_M, B_M, A keep
        the default ratios to J_n, B_n (J_M = 0.326 J_n, B_M = 0.32 B_n, A = 20 B_n).
        ``overrides`` replace any field.
        """
        J_n = chair.J_theta / 2.0
        B_n = chair.B_theta / 2.0
        base: dict[str, Any] = dict(
            J_M=1.5 / DEFAULT_J_N * J_n,
            B_M=0.16 / DEFAULT_B_N * B_n,
            A=10.0 / DEFAULT_B_N * B_n,
            J_n=J_n, B_n=B_n, J_real_min=J_n, J_real_max=2.0 * J_n,
            B_real_min=B_n, B_real_max=5.0 * B_n,
            M_gravity_nm=gravity_gain_nm(J_n, chair.wheel_radius_m),
            v_imp_max_rad_s=(6.0 / 3.6) / chair.wheel_radius_m,
        )
        base.update(overrides)
        return cls(**base)  # type: ignore[arg-type]


class SensorlessState(NamedTuple):
    """State of one wheel's assist: the target-impedance filter's memory and a fault count."""

    filter_state: float = 0.0      # DF2T state of 1/(J_M s + B_M), rad/s
    bad_input_count: int = 0       # ticks with a non-finite input (cumulative)


class SensorlessOutput(NamedTuple):
    """Result of one tick."""

    torque_nm: float               # motor torque request for this wheel, forward positive
    v_imp_rad_s: float             # target velocity (after the clamp)
    d_human_nm: float              # τ̂_human of (5.17): d̂ with the gravity estimate removed
    gravity_torque_nm: float       # τ̂_g = −M sin(slope), the part removed
    v_imp_limited: bool            # the clamp ±v_imp_max acted this tick
    input_fault: bool              # a non-finite input: torque 0, state held


class SensorlessAssist:
    """One wheel's torque-sensorless power assist (fig. 5.7 with (5.17)).

    ``step(state, d_hat_nm, omega_rad_s, v_ref_rad_s=0.0, slope_rad=0.0)``:

    d_hat_nm      the wheel's disturbance-observer estimate d̂, N·m (forward positive)
    omega_rad_s   the wheel's measured (or observed) speed ω, rad/s
    v_ref_rad_s   the velocity loop's reference r ((5.4)'s τ_ref), rad/s; 0 for pure assist
    slope_rad     the estimated slope φ̂ (uphill positive) for (5.17); 0 when not on a slope

    The observer must be fed the torque actually applied (after the limiter), not this
    block's request, or the limited part reads as a disturbance.
    """

    __slots__ = ("config", "impedance", "_b0", "_b1", "_a1", "_A", "_M", "_vmax")

    @property
    def reference_rad_s(self) -> float:
        """The configured velocity reference r of (5.4), rad/s: what the caller passes as
        ``v_ref_rad_s`` to :meth:`step` (0 for pure assist)."""
        return self.config.v_ref_rad_s

    def __init__(self, config: SensorlessAssistConfig | None = None) -> None:
        cfg = SensorlessAssistConfig() if config is None else config
        if not isinstance(cfg, SensorlessAssistConfig):
            raise ParameterError("config", cfg, "must be a SensorlessAssistConfig")
        self.config = cfg
        # target impedance 1/(J_M s + B_M), discretised once
        self.impedance = DiscreteTF(num=(1.0,), den=(cfg.J_M, cfg.B_M), dt=cfg.dt,
                                    method=cfg.method)  # type: ignore[arg-type]
        self._b0, self._b1 = self.impedance.num_z
        self._a1 = self.impedance.den_z[1]
        self._A = cfg.A
        self._M = cfg.M_gravity_nm
        self._vmax = cfg.v_imp_max_rad_s

    def initial_state(self, omega_rad_s: float = 0.0) -> SensorlessState:
        """State at rest, or — for a bumpless start on a rolling chair — with v_imp = ω.

        With ``omega_rad_s`` = ω the first tick (no disturbance) gives v_imp = ω and zero
        torque; afterwards v_imp coasts down with τ_l = J_M/B_M, like a released push.
        """
        if not math.isfinite(omega_rad_s):
            raise ParameterError("omega_rad_s", omega_rad_s, "must be finite")
        v0 = max(-self._vmax, min(self._vmax, float(omega_rad_s)))
        return SensorlessState(filter_state=v0, bad_input_count=0)

    def step(self, state: SensorlessState, d_hat_nm: float, omega_rad_s: float,
             v_ref_rad_s: float = 0.0, slope_rad: float = 0.0
             ) -> tuple[SensorlessState, SensorlessOutput]:
        """One tick: (next state, output). Plain floats; see the class docstring."""
        if not (math.isfinite(d_hat_nm) and math.isfinite(omega_rad_s)
                and math.isfinite(v_ref_rad_s) and math.isfinite(slope_rad)):
            return (SensorlessState(state.filter_state, state.bad_input_count + 1),
                    SensorlessOutput(0.0, 0.0, 0.0, 0.0, False, True))
        tau_g = -self._M * math.sin(slope_rad)                  # (5.16)
        d_h = d_hat_nm - tau_g                                  # (5.17)
        v = self._b0 * d_h + state.filter_state                 # 1/(J_M s + B_M), DF2T
        limited = False
        if v > self._vmax:
            v, limited = self._vmax, True
        elif v < -self._vmax:
            v, limited = -self._vmax, True
        s = self._b1 * d_h - self._a1 * v                       # memory of the clamped v
        torque = self._A * (v + v_ref_rad_s - omega_rad_s)      # fig. 5.7, (5.4)
        return (SensorlessState(s, state.bad_input_count),
                SensorlessOutput(torque, v, d_h, tau_g, limited, False))
