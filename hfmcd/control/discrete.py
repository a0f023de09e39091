"""Discrete-time blocks built once from continuous designs (DESIGN.md section 1).

Every continuous-time block of the controllers is designed as a transfer function
``num(s)/den(s)`` (or a state space ``A, B, C, D``), discretised **once**, at construction,
with :func:`scipy.signal.cont2discrete`, and afterwards stepped with plain float arithmetic:

    tf = DiscreteTF(num=(1.0,), den=(0.1, 1.0), dt=0.002, method="zoh")   # 1/(0.1 s + 1)
    s = tf.initial_state()
    s, y = tf.step(s, u)

The caller always states the method:

``"zoh"``
    zero-order hold: exact at the sample instants for an input held over each period; the
    natural choice for a model of a plant driven by a held torque command.
``"bilinear"``
    Tustin, s ← (2/dt)(z − 1)/(z + 1), optionally prewarped so that the discrete response
    equals the continuous one exactly at ``prewarp_rad_s``; maps stable to stable and keeps a
    filter's shape (zeros and poles), the natural choice for filters and impedances.

Sample-period bound (the dt the discretisation cannot serve)
------------------------------------------------------------
Let ω_max be the largest magnitude of the continuous poles and zeros (the fastest time
constant is 1/ω_max). The block is refused, with a :class:`~hfmcd.errors.ParameterError`
naming ``dt``, unless

    ω_max · dt ≤ max_root_dt        (default ``DEFAULT_MAX_ROOT_DT = 0.5``; hard limit π)

Why 0.5: at ω_max·dt = 0.5 the hold of a sampled loop (a delay of dt/2) costs
0.5·0.5 rad = 14° of phase at the fastest corner, and Tustin's frequency warping,
ω_d = (2/dt)·tan(ω·dt/2), moves that corner by tan(0.25)/0.25 − 1 = 2.1 %; at 1.0 the
figures are already 29° and 9.3 %, too much for a loop a rider sits in. The hard limit π is
Nyquist: a root at ω·dt ≥ π has no discrete counterpart at all. A caller that knowingly wants
a coarser approximation (e.g. a prewarped Tustin band edge) may pass a larger
``max_root_dt`` up to π; a pure integrator (root at 0) never limits dt.

Continuous poles in the right half plane are refused by default (``allow_unstable=False``):
no controller block of this project is open-loop unstable, so such a design is a slip.
Poles on the imaginary axis (integrators) are allowed.

State and stepping
------------------
:class:`DiscreteTF` steps in direct form II transposed,

    y      = b0·u + s0
    s_i    = b_{i+1}·u − a_{i+1}·y + s_{i+1}      (i = 0 … n−2)
    s_{n−1} = b_n·u − a_n·y

with the state a tuple of n floats, unrolled for n ≤ 2. :class:`DiscreteSS` steps
``x' = Ad x + Bd u``, ``y = Cd x + Dd u`` with x a tuple. Both objects are immutable.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.signal import cont2discrete

from hfmcd.errors import ParameterError
from hfmcd.types import require_positive

Method = Literal["zoh", "bilinear"]
METHODS: tuple[str, ...] = ("zoh", "bilinear")

DEFAULT_MAX_ROOT_DT = 0.5
"""Default bound on ω_max·dt, the fastest continuous root times the sample period (see above)."""

MAX_ROOT_DT_LIMIT = math.pi
"""Nyquist: no discretisation represents a root at ω·dt ≥ π."""

_STABILITY_TOL = 1e-12   # a pole with Re(p) > this (rad/s) counts as unstable


def _as_coeffs(name: str, value: Sequence[float]) -> np.ndarray:
    """Polynomial coefficients (highest power first) as a 1-D float array, leading zeros off."""
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a sequence of finite numbers") from None
    if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, "must be a non-empty 1-D sequence of finite numbers")
    nz = np.flatnonzero(arr)
    if nz.size == 0:
        if name == "den":
            raise ParameterError(name, value, "must not be all zero")
        return np.zeros(1)   # a zero transfer function (e.g. a gain set to 0) is legitimate
    return arr[nz[0]:]


def check_method(method: str) -> None:
    """Raise ParameterError naming ``method`` unless it is one of METHODS."""
    if method not in METHODS:
        raise ParameterError("method", method, f"must be one of {METHODS}")


def _check_max_root_dt(max_root_dt: float) -> None:
    if not (isinstance(max_root_dt, (int, float)) and 0.0 < max_root_dt <= MAX_ROOT_DT_LIMIT):
        raise ParameterError("max_root_dt", max_root_dt, f"must be in (0, {MAX_ROOT_DT_LIMIT:.6g}]")


def check_root_bound(roots: Sequence[complex] | np.ndarray, dt: float,
                     max_root_dt: float = DEFAULT_MAX_ROOT_DT,
                     what: str = "continuous root") -> None:
    """Raise ParameterError naming ``dt`` unless max|root|·dt ≤ max_root_dt (module docstring).

    ``roots`` are continuous-time poles/zeros in rad/s; ``what`` names them in the message.
    Blocks use it for roots the transfer functions they build do not show on their own,
    e.g. the poles of a nominal closed loop.
    """
    r = np.asarray(roots, dtype=complex)
    if r.size:
        w_max = float(np.max(np.abs(r)))
        if w_max * dt > max_root_dt:
            raise ParameterError(
                "dt", dt,
                f"must be <= {max_root_dt / w_max:.6g} s: the fastest {what} "
                f"|p| = {w_max:.6g} rad/s needs |p|*dt <= {max_root_dt:.6g}")


def _check_roots(roots: np.ndarray, dt: float, max_root_dt: float, allow_unstable: bool,
                 poles: np.ndarray) -> None:
    """Refuse a dt too coarse for the fastest root, and (unless allowed) unstable poles."""
    check_root_bound(roots, dt, max_root_dt)
    if not allow_unstable and poles.size and float(np.max(poles.real)) > _STABILITY_TOL:
        raise ParameterError(
            "den", [complex(round(p.real, 6), round(p.imag, 6)) for p in poles],
            "continuous poles must have Re(p) <= 0 (pass allow_unstable=True if intended)")


def _effective_dt(dt: float, method: str, prewarp_rad_s: float | None) -> float:
    """The dt to hand to scipy so that Tustin is prewarped at prewarp_rad_s.

    Tustin depends on dt only through c = 2/dt in s ← c (z−1)/(z+1); prewarping at ω_p uses
    c = ω_p / tan(ω_p·dt/2), i.e. the bilinear map with dt' = 2·tan(ω_p·dt/2)/ω_p.
    """
    if prewarp_rad_s is None:
        return dt
    if method != "bilinear":
        raise ParameterError("prewarp_rad_s", prewarp_rad_s, "only applies to method 'bilinear'")
    require_positive("prewarp_rad_s", prewarp_rad_s)
    if prewarp_rad_s * dt >= math.pi:
        raise ParameterError("prewarp_rad_s", prewarp_rad_s,
                             f"must be below Nyquist pi/dt = {math.pi / dt:.6g} rad/s")
    return 2.0 * math.tan(prewarp_rad_s * dt / 2.0) / prewarp_rad_s


@dataclass(frozen=True, slots=True)
class DiscreteTF:
    """A SISO continuous transfer function num(s)/den(s), discretised once.

    Parameters
    ----------
    num, den
        Continuous coefficients, highest power of s first (numpy/scipy convention). The
        transfer function must be proper (deg num ≤ deg den).
    dt
        Sample period, s (finite, > 0, and within the root bound of the module docstring).
    method
        ``"zoh"`` or ``"bilinear"`` (Tustin). No default: the caller states it.
    prewarp_rad_s
        Tustin only: frequency (rad/s, below Nyquist) at which the discrete response is made
        exact. None (default) means plain Tustin.
    max_root_dt
        Bound on ω_max·dt, default 0.5 (argued in the module docstring), at most π.
    allow_unstable
        Accept continuous poles with Re(p) > 0. Default False.

    Attributes (computed)
    ---------------------
    num_z, den_z
        Discrete coefficients in powers of z⁻¹, ``den_z[0] == 1``, both of length order + 1.
    order
        Number of states.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    dt: float
    method: Method
    prewarp_rad_s: float | None = None
    max_root_dt: float = DEFAULT_MAX_ROOT_DT
    allow_unstable: bool = False
    num_z: tuple[float, ...] = field(init=False, repr=False)
    den_z: tuple[float, ...] = field(init=False, repr=False)
    order: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        num = _as_coeffs("num", self.num)
        den = _as_coeffs("den", self.den)
        if num.size > den.size:
            raise ParameterError("num", tuple(self.num),
                                 f"degree {num.size - 1} exceeds degree {den.size - 1} of den: "
                                 "the transfer function must be proper")
        require_positive("dt", self.dt)
        check_method(self.method)
        _check_max_root_dt(self.max_root_dt)
        poles = np.roots(den)
        zeros = np.roots(num)
        _check_roots(np.concatenate([poles, zeros]), self.dt, self.max_root_dt,
                     self.allow_unstable, poles)
        dt_eff = _effective_dt(self.dt, self.method, self.prewarp_rad_s)
        if den.size == 1:   # a static gain: nothing to discretise
            num_d, den_d = num, den
        elif np.any(num):
            num_d, den_d, _ = cont2discrete((num, den), dt_eff, method=self.method)
            num_d = np.ravel(num_d)
            den_d = np.ravel(den_d)
        else:   # zero transfer function: scipy warns on it; the poles still set the order
            num_d = np.zeros(1)
            den_d = np.ravel(cont2discrete(((1.0,), den), dt_eff, method=self.method)[1])
        a0 = den_d[0]
        n = den_d.size - 1
        b = np.zeros(n + 1)
        b[n + 1 - num_d.size:] = num_d / a0
        # cont2discrete's ZOH leaves round-off of order 1e-17 in b0 of a strictly proper TF
        b[np.abs(b) < 1e-15 * max(1.0, float(np.max(np.abs(b))))] = 0.0
        object.__setattr__(self, "num", tuple(float(c) for c in num))
        object.__setattr__(self, "den", tuple(float(c) for c in den))
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "num_z", tuple(float(c) for c in b))
        object.__setattr__(self, "den_z", tuple(float(c) for c in den_d / a0))
        object.__setattr__(self, "order", n)

    # ---------------------------------------------------------------- stepping
    def initial_state(self, u0: float = 0.0) -> tuple[float, ...]:
        """The state at rest under a constant input u0 (zeros for u0 = 0).

        For u0 ≠ 0 the output then starts, and stays, at ``dc_gain * u0``; a block with an
        integrator (pole at z = 1) has no such state and raises ParameterError for u0 ≠ 0.
        """
        if u0 == 0.0:
            return (0.0,) * self.order
        y = self.dc_gain * u0
        if not math.isfinite(y):
            raise ParameterError("u0", u0, "must be 0: the block integrates (no steady state)")
        b, a, n = self.num_z, self.den_z, self.order
        # s_i = Σ_{k>i} (b_k u − a_k y): the DF2T recursion with s' = s
        return tuple(sum(b[k] * u0 - a[k] * y for k in range(i + 1, n + 1)) for i in range(n))

    def steady_state_initial(self, u: float) -> tuple[float, ...]:
        """Same as ``initial_state(u)``: the state at rest under the constant input u."""
        return self.initial_state(u)

    def step(self, state: tuple[float, ...], u: float) -> tuple[tuple[float, ...], float]:
        """One sample: returns ``(next_state, y)`` (direct form II transposed)."""
        b, a = self.num_z, self.den_z
        n = self.order
        if n == 1:
            y = b[0] * u + state[0]
            return (b[1] * u - a[1] * y,), y
        if n == 2:
            s0, s1 = state
            y = b[0] * u + s0
            return (b[1] * u - a[1] * y + s1, b[2] * u - a[2] * y), y
        if n == 0:
            return state, b[0] * u
        y = b[0] * u + state[0]
        nxt = [b[i + 1] * u - a[i + 1] * y + state[i + 1] for i in range(n - 1)]
        nxt.append(b[n] * u - a[n] * y)
        return tuple(nxt), y

    # --------------------------------------------------------------- analysis
    @property
    def dc_gain(self) -> float:
        """H(z = 1); ±inf for an integrator."""
        den1 = sum(self.den_z)
        num1 = sum(self.num_z)
        if abs(den1) < 1e-14:
            return math.copysign(math.inf, num1) if num1 != 0.0 else math.nan
        return num1 / den1

    def frequency_response(self, w_rad_s: float | Sequence[float] | np.ndarray) -> np.ndarray:
        """Discrete response H(e^{jω·dt}) at the angular frequencies w (rad/s)."""
        w = np.atleast_1d(np.asarray(w_rad_s, dtype=float))
        zi = np.exp(-1j * w * self.dt)   # z⁻¹
        num = np.polyval(self.num_z[::-1], zi)
        den = np.polyval(self.den_z[::-1], zi)
        return num / den

    def continuous_response(self, w_rad_s: float | Sequence[float] | np.ndarray) -> np.ndarray:
        """The continuous design's response num(jω)/den(jω), for comparison in tests."""
        s = 1j * np.atleast_1d(np.asarray(w_rad_s, dtype=float))
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def poles_z(self) -> np.ndarray:
        """Discrete poles (roots of den_z in z)."""
        return np.roots(self.den_z) if self.order else np.zeros(0)


@dataclass(frozen=True, slots=True)
class DiscreteSS:
    """A continuous state space (A, B, C, D), discretised once.

    ``A`` n×n, ``B`` n×m, ``C`` p×n, ``D`` p×m (nested sequences or arrays). Same method,
    dt bound (on the eigenvalues of A) and stability rule as :class:`DiscreteTF`.

    ``step(state, u)``: u is a float when m = 1, else a sequence of m floats; the output is a
    float when p = 1, else a tuple of p floats.
    """

    A: tuple[tuple[float, ...], ...]
    B: tuple[tuple[float, ...], ...]
    C: tuple[tuple[float, ...], ...]
    D: tuple[tuple[float, ...], ...]
    dt: float
    method: Method
    prewarp_rad_s: float | None = None
    max_root_dt: float = DEFAULT_MAX_ROOT_DT
    allow_unstable: bool = False
    Ad: tuple[tuple[float, ...], ...] = field(init=False, repr=False)
    Bd: tuple[tuple[float, ...], ...] = field(init=False, repr=False)
    Cd: tuple[tuple[float, ...], ...] = field(init=False, repr=False)
    Dd: tuple[tuple[float, ...], ...] = field(init=False, repr=False)
    n_states: int = field(init=False, repr=False)
    n_inputs: int = field(init=False, repr=False)
    n_outputs: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        mats = {}
        for name in ("A", "B", "C", "D"):
            try:
                m = np.atleast_2d(np.asarray(getattr(self, name), dtype=float))
            except (TypeError, ValueError):
                raise ParameterError(name, getattr(self, name),
                                     "must be a matrix of numbers") from None
            if m.ndim != 2 or not np.all(np.isfinite(m)):
                raise ParameterError(name, getattr(self, name),
                                     "must be a 2-D matrix of finite numbers")
            mats[name] = m
        A, B, C, D = mats["A"], mats["B"], mats["C"], mats["D"]
        n = A.shape[0]
        if A.shape != (n, n) or n == 0:
            raise ParameterError("A", A.shape, "must be square n×n with n >= 1")
        if B.shape[0] != n:
            raise ParameterError("B", B.shape, f"must have {n} rows")
        if C.shape[1] != n:
            raise ParameterError("C", C.shape, f"must have {n} columns")
        if D.shape != (C.shape[0], B.shape[1]):
            raise ParameterError("D", D.shape, f"must be {C.shape[0]}×{B.shape[1]}")
        require_positive("dt", self.dt)
        check_method(self.method)
        _check_max_root_dt(self.max_root_dt)
        eig = np.linalg.eigvals(A)
        _check_roots(eig, self.dt, self.max_root_dt, self.allow_unstable, eig)
        dt_eff = _effective_dt(self.dt, self.method, self.prewarp_rad_s)
        Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), dt_eff, method=self.method)

        def tup(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
            return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(m))

        for name, m in (("A", A), ("B", B), ("C", C), ("D", D),
                        ("Ad", Ad), ("Bd", Bd), ("Cd", Cd), ("Dd", Dd)):
            object.__setattr__(self, name, tup(m))
        object.__setattr__(self, "dt", float(self.dt))
        object.__setattr__(self, "n_states", n)
        object.__setattr__(self, "n_inputs", B.shape[1])
        object.__setattr__(self, "n_outputs", C.shape[0])

    def _u_tuple(self, u: float | Sequence[float]) -> Sequence[float]:
        if isinstance(u, (float, int)):   # concrete types: a fast check in the hot path
            if self.n_inputs != 1:
                raise ParameterError("u", u, f"must be a sequence of {self.n_inputs} inputs")
            return (u,)
        return u

    def initial_state(self, u0: float | Sequence[float] = 0.0) -> tuple[float, ...]:
        """The state at rest under the constant input u0: x = (I − Ad)⁻¹ Bd u0 (zeros for 0)."""
        u = np.asarray(self._u_tuple(u0), dtype=float)
        if not np.any(u):
            return (0.0,) * self.n_states
        M = np.eye(self.n_states) - np.asarray(self.Ad)
        try:
            x = np.linalg.solve(M, np.asarray(self.Bd) @ u)
        except np.linalg.LinAlgError:
            raise ParameterError("u0", u0,
                                 "must be 0: the block integrates (no steady state)") from None
        return tuple(float(v) for v in x)

    def steady_state_initial(self, u: float | Sequence[float]) -> tuple[float, ...]:
        """Same as ``initial_state(u)``."""
        return self.initial_state(u)

    def step(self, state: tuple[float, ...], u: float | Sequence[float]
             ) -> tuple[tuple[float, ...], float | tuple[float, ...]]:
        """One sample: returns ``(next_state, y)``; y is a float when there is one output."""
        uu = self._u_tuple(u)
        y = tuple(_dot(crow, state) + _dot(drow, uu) for crow, drow in zip(self.Cd, self.Dd))
        nxt = tuple(_dot(arow, state) + _dot(brow, uu) for arow, brow in zip(self.Ad, self.Bd))
        return nxt, (y[0] if self.n_outputs == 1 else y)

    def frequency_response(self, w_rad_s: float | Sequence[float] | np.ndarray) -> np.ndarray:
        """Discrete response Cd (zI − Ad)⁻¹ Bd + Dd at z = e^{jω·dt}.

        Shape (len(w),) for a SISO system, else (len(w), p, m).
        """
        w = np.atleast_1d(np.asarray(w_rad_s, dtype=float))
        Ad, Bd, Cd, Dd = (np.asarray(m) for m in (self.Ad, self.Bd, self.Cd, self.Dd))
        eye = np.eye(self.n_states)
        out = np.array([Cd @ np.linalg.solve(cmath.exp(1j * wk * self.dt) * eye - Ad, Bd) + Dd
                        for wk in w])
        if self.n_inputs == 1 and self.n_outputs == 1:
            return out[:, 0, 0]
        return out


def _dot(row: Sequence[float], x: Sequence[float]) -> float:
    acc = 0.0
    for r, v in zip(row, x):
        acc += r * v
    return acc


# ------------------------------------------------------------------- helpers
def first_order_lowpass(cutoff_rad_s: float, dt: float, method: Method,
                        gain: float = 1.0, **kwargs: object) -> DiscreteTF:
    """gain·ω_c/(s + ω_c) — a first-order low-pass with unit DC gain times ``gain``.

    ``cutoff_rad_s`` is ω_c (rad/s, > 0); kwargs go to :class:`DiscreteTF`.
    """
    require_positive("cutoff_rad_s", cutoff_rad_s)
    return DiscreteTF(num=(gain * cutoff_rad_s,), den=(1.0, cutoff_rad_s), dt=dt,
                      method=method, **kwargs)  # type: ignore[arg-type]


def lead_lag(zero_rad_s: float, pole_rad_s: float, dt: float, method: Method,
             gain: float = 1.0, **kwargs: object) -> DiscreteTF:
    """gain·(s/ω_z + 1)/(s/ω_p + 1) — lead when ω_z < ω_p, lag when ω_z > ω_p.

    Unit DC gain times ``gain``; high-frequency gain ``gain·ω_p/ω_z``. kwargs go to
    :class:`DiscreteTF`.
    """
    require_positive("zero_rad_s", zero_rad_s)
    require_positive("pole_rad_s", pole_rad_s)
    return DiscreteTF(num=(gain / zero_rad_s, gain), den=(1.0 / pole_rad_s, 1.0), dt=dt,
                      method=method, **kwargs)  # type: ignore[arg-type]
