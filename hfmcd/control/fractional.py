"""Fractional-order impedance by broken-line approximation of s^α, (A.9)–(A.17), §2.2.4.

Broken-line approximation (appendix A.2). Over the band [ω_b, ω_h], with r = ω_h/ω_b and
N segments, the frequency-band fractional operator is a cascade of first-order sections

    ((s/ω_b + 1)/(s/ω_h + 1))^α ≈ ∏_{i=0}^{N−1} (s/ω_i + 1)/(s/ω'_i + 1)         # (A.9)
    ω_i  = r^{(i + ½ − α/2)/N} ω_b,   ω'_i = r^{(i + ½ + α/2)/N} ω_b              # (A.17)

(for 0 < α < 1: a zero at ω_i, a pole at ω'_i; the appendix writes the same cascade for the
integrator I^α, with poles and zeros exchanged; its (A.10) prints ζ inverted — with (A.16)
ζ = ω'_i/ω_i = r^{α/N}, η = ω_{i+1}/ω'_i = r^{(1−α)/N}, ζη = r^{1/N} (A.12) and
ω_0 = η^{½} ω_b (A.11) give (A.17)). Each section rises 20 dB/dec over a log-width
log ζ and is flat over log η, so the broken line has the mean slope 20α dB/dec, and the
offsets (A.11) put its mean line exactly on |s/ω_b|^α. Hence, in the band,

    s^α ≈ ω_b^α ∏ (s/ω_i + 1)/(s/ω'_i + 1),   |·| ≈ ω^α,  ∠ ≈ α·90°

For −1 < α < 0 (a fractional integral) the corners are those of |α| with the zeros and
poles exchanged; the same gain ω_b^α makes |·| ≈ ω^α. How close "≈" is, from the number of
segments, is worked out (and tested) in tests/unit/test_fractional.py: the ripple of a
log-periodic cascade falls like 1/sinh(π² N/ln r), i.e. exponentially in N per decade.

Discretisation: each section by the caller's method (Tustin default), once. The sample
period must serve the band: ω_h·dt ≤ max_root_dt (default 0.5, hard limit π = Nyquist; see
hfmcd.control.discrete), else ParameterError naming ``dt``.

Fractional impedance (§2.2.4, figs. 2.15–2.16): the generalised impedance of fig. 2.10
with a fractional term on the velocity error,

    u_fb = (J_d s/(s/ω_f + 1) + B_d + K_f s^α) e,   e = ω_n − ω

where −1 < α < 0 lies between damping (α = 0, K_f acts as B_d) and stiffness (α = −1, K_f
acts as K_d of (2.13)), and 0 < α < 1 between damping and inertia. Realised only in the
band [ω_b, ω_h] (fig. 2.16).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hfmcd.control.discrete import (
    DEFAULT_MAX_ROOT_DT,
    DiscreteTF,
    Method,
    check_method,
    check_root_bound,
)
from hfmcd.control.impedance import (
    CUTOFF_MAX,
    ImpedanceConfig,
    ImpedanceController,
    ImpedanceState,
    impedance_tf,
)
from hfmcd.errors import ParameterError
from hfmcd.types import require_positive, require_range

ORDER_LIMIT = 0.99          # |α| ≤ this; α = ±1 is an ordinary derivative/integrator
SEGMENTS_MAX = 20
BAND_RATIO_MIN = 1.5        # ω_h/ω_b; a narrower band has no fractional slope to speak of


def broken_line_corners(alpha: float, omega_b_rad_s: float, omega_h_rad_s: float,
                        segments: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Corner frequencies (ω_i, ω'_i), i = 0…N−1, rad/s, of (A.17) for the order |α|."""
    a = abs(alpha)
    r = omega_h_rad_s / omega_b_rad_s
    n = segments
    lo = tuple(omega_b_rad_s * r ** ((i + 0.5 - a / 2.0) / n) for i in range(n))
    hi = tuple(omega_b_rad_s * r ** ((i + 0.5 + a / 2.0) / n) for i in range(n))
    return lo, hi


@dataclass(frozen=True, slots=True)
class FractionalConfig:
    """The band-limited operator s^α (A.9), SI units.

    order
        α, with 0 < |α| ≤ 0.99. Default −0.5 (half-way between damping and stiffness when
        applied to a velocity error).
    omega_b_rad_s, omega_h_rad_s
        Band [ω_b, ω_h], rad/s, ω_h/ω_b ≥ 1.5. Default [0.5, 50] rad/s (0.08–8 Hz): the
        band where a rider pushes and feels the chair's reaction.
    segments
        N, 1…20. Default 4 (two sections per decade over the default band).
    method
        Discretisation of each section; default "bilinear".
    """

    order: float = -0.5
    omega_b_rad_s: float = 0.5
    omega_h_rad_s: float = 50.0
    segments: int = 4
    method: Method = "bilinear"
    max_root_dt: float = DEFAULT_MAX_ROOT_DT

    def __post_init__(self) -> None:
        require_range("order", self.order, -ORDER_LIMIT, ORDER_LIMIT)
        if self.order == 0.0:
            raise ParameterError("order", self.order, "must be non-zero (s^0 = 1 needs no block)")
        require_positive("omega_b_rad_s", self.omega_b_rad_s)
        require_range("omega_h_rad_s", self.omega_h_rad_s, BAND_RATIO_MIN * self.omega_b_rad_s,
                      math.inf, f"rad/s (at least {BAND_RATIO_MIN} × omega_b_rad_s)")
        if not isinstance(self.segments, int) or not 1 <= self.segments <= SEGMENTS_MAX:
            raise ParameterError("segments", self.segments,
                                 f"must be an integer in [1, {SEGMENTS_MAX}]")
        check_method(self.method)

    def corners(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(ω_i, ω'_i) of (A.17)."""
        return broken_line_corners(self.order, self.omega_b_rad_s, self.omega_h_rad_s,
                                   self.segments)

    def section_roots(self) -> tuple[tuple[float, float], ...]:
        """(zero, pole) of each section, rad/s: (ω_i, ω'_i) for α > 0, (ω'_i, ω_i) for α < 0."""
        lo, hi = self.corners()
        return tuple(zip(lo, hi)) if self.order > 0 else tuple(zip(hi, lo))

    @property
    def gain(self) -> float:
        """ω_b^α, so that |s^α| ≈ ω^α in the band."""
        return self.omega_b_rad_s ** self.order

    def continuous_response(self, w_rad_s: float | Sequence[float] | np.ndarray) -> np.ndarray:
        """The continuous cascade ω_b^α ∏ (jω/z_i + 1)/(jω/p_i + 1) at w (rad/s)."""
        s = 1j * np.atleast_1d(np.asarray(w_rad_s, dtype=float))
        h = np.full(s.shape, self.gain, dtype=complex)
        for z, p in self.section_roots():
            h *= (s / z + 1.0) / (s / p + 1.0)
        return h


class FractionalOperator:
    """s^α over [ω_b, ω_h] as N first-order sections, discretised once.

    ``FractionalOperator(config, dt)``; ``step(state, u) -> (state, y)`` with the state a
    tuple of N floats (one per section); ``frequency_response(w)`` of the discrete cascade.
    """

    __slots__ = ("config", "dt", "sections", "_coeffs", "_gain")

    def __init__(self, config: FractionalConfig, dt: float) -> None:
        require_positive("dt", dt)
        check_root_bound([config.omega_h_rad_s], dt, config.max_root_dt, what="band edge omega_h")
        self.config = config
        self.dt = float(dt)
        self.sections = tuple(
            DiscreteTF(num=(1.0 / z, 1.0), den=(1.0 / p, 1.0), dt=dt, method=config.method,
                       max_root_dt=config.max_root_dt)
            for z, p in config.section_roots())
        self._coeffs = tuple((f.num_z[0], f.num_z[1], f.den_z[1]) for f in self.sections)
        self._gain = config.gain

    def initial_state(self) -> tuple[float, ...]:
        return (0.0,) * len(self.sections)

    def step(self, state: tuple[float, ...], u: float) -> tuple[tuple[float, ...], float]:
        """One sample through the cascade (DF2T per section, plain floats)."""
        y = self._gain * u
        nxt = []
        for (b0, b1, a1), s in zip(self._coeffs, state):
            u_i = y
            y = b0 * u_i + s
            nxt.append(b1 * u_i - a1 * y)
        return tuple(nxt), y

    def frequency_response(self, w_rad_s: float | Sequence[float] | np.ndarray) -> np.ndarray:
        """Discrete cascade at z = e^{jω·dt}."""
        w = np.atleast_1d(np.asarray(w_rad_s, dtype=float))
        h = np.full(w.shape, self._gain, dtype=complex)
        for f in self.sections:
            h *= f.frequency_response(w_rad_s)
        return h

    def polynomials(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (num, den) of the whole cascade, for closed-loop checks."""
        num, den = np.array([self._gain]), np.array([1.0])
        for f in self.sections:
            num, den = np.polymul(num, f.num), np.polymul(den, f.den)
        return num, den


# ============================================================== fractional impedance
@dataclass(frozen=True, slots=True)
class FractionalImpedanceConfig:
    """Fractional-order impedance (§2.2.4), SI units.

    J_n, B_n        nominal model, kg·m², N·m·s/rad (J_n > 0, B_n ≥ 0).
    J_d, B_d        integer-order part, kg·m², N·m·s/rad (≥ 0). Default 0.
    K_f             gain of the fractional term, N·m·s^(1+α)/rad (≥ 0). Default 0.
    fractional      the operator s^α (:class:`FractionalConfig`).
    derivative_cutoff_rad_s, max_error_rad_s, method, max_root_dt
                    as in :class:`~hfmcd.control.impedance.ImpedanceConfig`.
    """

    J_n: float
    B_n: float
    J_d: float = 0.0
    B_d: float = 0.0
    K_f: float = 0.0
    fractional: FractionalConfig = FractionalConfig()
    derivative_cutoff_rad_s: float = 30.0
    max_error_rad_s: float = math.inf
    method: Method = "bilinear"
    max_root_dt: float = DEFAULT_MAX_ROOT_DT

    def integer_part(self) -> ImpedanceConfig:
        """J_d s + B_d on the same nominal model; validates the shared fields."""
        return ImpedanceConfig(J_n=self.J_n, B_n=self.B_n, J_d=self.J_d, B_d=self.B_d, K_d=0.0,
                               derivative_cutoff_rad_s=self.derivative_cutoff_rad_s,
                               max_error_rad_s=self.max_error_rad_s, method=self.method,
                               max_root_dt=self.max_root_dt)

    def __post_init__(self) -> None:
        self.integer_part()
        require_range("K_f", self.K_f, 0.0, 1.0e5, "N·m·s^(1+alpha)/rad")
        require_range("derivative_cutoff_rad_s", self.derivative_cutoff_rad_s, 1e-6, CUTOFF_MAX,
                      "rad/s")
        if not isinstance(self.fractional, FractionalConfig):
            raise ParameterError("fractional", self.fractional, "must be a FractionalConfig")


class FractionalImpedanceState(NamedTuple):
    impedance: ImpedanceState
    fractional: tuple[float, ...]


class FractionalImpedanceOutput(NamedTuple):
    torque_nm: float                 # u_fb, N·m
    integer_torque_nm: float         # (J_d s + B_d) e
    fractional_torque_nm: float      # K_f s^α e
    nominal_velocity_rad_s: float
    error_rad_s: float


class FractionalImpedance:
    """Generalised impedance with a fractional term (see module docstring).

    ``FractionalImpedance(config, dt)``;
    ``step(state, drive_torque_nm, velocity_rad_s) -> (state, FractionalImpedanceOutput)``,
    inputs as :meth:`~hfmcd.control.impedance.ImpedanceController.step`.
    """

    __slots__ = ("config", "dt", "integer", "operator", "_kf")

    def __init__(self, config: FractionalImpedanceConfig, dt: float) -> None:
        self.config = config
        self.integer = ImpedanceController(config.integer_part(), dt)
        self.operator = FractionalOperator(config.fractional, dt)
        self.dt = self.integer.dt
        self._kf = config.K_f
        # nominal closed loop with the whole C = C_int + K_f s^α
        c_int = impedance_tf(config.J_d, config.B_d, 0.0, config.derivative_cutoff_rad_s, dt,
                             config.method)
        fn, fd = self.operator.polynomials()
        num = np.polyadd(np.polymul(c_int.num, fd), np.polymul(config.K_f * fn, c_int.den))
        den = np.polymul(c_int.den, fd)
        poly = np.polyadd(np.polymul([config.J_n, config.B_n], den), num)
        check_root_bound(np.roots(poly), dt, config.max_root_dt, what="nominal closed-loop pole")

    def initial_state(self, velocity_rad_s: float = 0.0) -> FractionalImpedanceState:
        return FractionalImpedanceState(self.integer.initial_state(velocity_rad_s),
                                        self.operator.initial_state())

    def step(self, state: FractionalImpedanceState, drive_torque_nm: float, velocity_rad_s: float
             ) -> tuple[FractionalImpedanceState, FractionalImpedanceOutput]:
        """One tick (plain floats)."""
        imp_state, out = self.integer.step(state[0], drive_torque_nm, velocity_rad_s)
        if math.isnan(out.error_rad_s):             # non-finite input: no torque, state kept
            return state, FractionalImpedanceOutput(0.0, 0.0, 0.0, out.nominal_velocity_rad_s,
                                                    out.error_rad_s)
        frac_state, y = self.operator.step(state[1], out.error_rad_s)
        u_frac = self._kf * y
        return (FractionalImpedanceState(imp_state, frac_state),
                FractionalImpedanceOutput(out.torque_nm + u_frac, out.torque_nm, u_frac,
                                          out.nominal_velocity_rad_s, out.error_rad_s))
