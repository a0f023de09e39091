"""Design metrics of the torque-sensorless power assist (chapter 5), as functions of the parameters.

The assist of fig. 5.7 (see :mod:`hfmcd.control.sensorless`) turns the plant 1/(J s + B) into

    T(s) = (J_M s + B_M + A) / ((J s + B + A)(J_M s + B_M))                         (5.2)
         = K' · 1/(τ_b' s + 1) · (τ_h s + 1)/(τ_l s + 1)                            (5.8)

    K'   = (B_M + A) / ((B + A) B_M)      DC gain, rad/s per N·m
    τ_b' = J / (B + A)                    fast time constant (the velocity loop), s
    τ_l  = J_M / B_M                      slow time constant (the target impedance), s
    τ_h  = J_M / (B_M + A)                the zero, s; always τ_h < τ_l

For a unit step of human torque the velocity is K'·(5.9) and the jerk is (5.11):

    v(t)/K' = 1 − (τ_b'−τ_h)/(τ_b'−τ_l) e^{−t/τ_b'} + (τ_l−τ_h)/(τ_b'−τ_l) e^{−t/τ_l}        (5.9)
    j(t)    = K' ( τ_h/(τ_b' τ_l) δ(t)
                   + (τ_h−τ_b')/(τ_b'²(τ_b'−τ_l)) e^{−t/τ_b'}
                   + (τ_h−τ_l)/(τ_l²(τ_l−τ_b')) e^{−t/τ_l} )                              (5.11)

The jerk peak is the weight of δ(t): the step of acceleration at the onset of a step torque,
(rad/s²)/(N·m). Note K' τ_h/(τ_b' τ_l) = 1/J identically: the onset acceleration is the bare
plant's, whatever J_M, B_M, A are. What the design buys is the ratio τ_h/τ_l < 1 of that
peak to the peak K'/τ_b' of a plain amplifier K'/(τ_b' s + 1) with the same DC gain and
time constant — "the jerk-peak can be reduced without any loss in the DC gain" (§5.4.2).

Two-degree-of-freedom property (5.4)–(5.6). The loop reference r (the dissertation's τ_ref)
enters through the gain A, u = A (v_imp + r − ω), so ω = A/(J s+B+A)·r + T(s)·τ_ext. The
human torque that holds the plant at ω = 0 against r is, at DC,

    τ_ext = − A B_M/(B_M + A) · r                                                   (5.6)

(N·m per rad/s of r). The uncontrolled plant ("door") that runs at the same free speed
A r/(B + A) needs the feedforward torque B·A r/(B + A), and a person must push exactly that
to stop it (5.5). With the assist the stopping torque shrinks by

    door ratio = B_M (B + A) / (B (B_M + A)).

Table 5.1 (J = 0.024, B = 0.1, J_M = 0.005, B_M = 0.001, A = 1) gives A B_M/(B_M + A) =
0.001/1.001 and a door ratio 0.0110 ≈ 1/91, the "almost 1/100" of §5.3.2; the text's
"0.01/(1 + 0.01)" uses B_M = 0.01, a slip against the table (DESIGN.md section 5).

Modelling error (5.12)–(5.15). With the disturbance observer built on J_n = J + ΔJ,
B_n = B + ΔB, and an ideal (unit) observer filter,

    T(s) = (J_M s + B_M + A) / ((J s + B + A)(J_M s + B_M) − A ΔJ s − A ΔB)         (5.15)

whose denominator J J_M s² + (J B_M + (B+A) J_M − A ΔJ) s + ((B+A) B_M − A ΔB) is Hurwitz
iff both lower coefficients are positive:

    J_n < J + (J B_M + (B + A) J_M)/A,        B_n < B + (B + A) B_M / A.

Both bounds grow with J and B, so a bound computed with the smallest real J, B the chair can
have (lightest rider, least rolling loss) covers every heavier one. With a first-order
observer filter ω_c/(s + ω_c) the closed loop is third order,

    ((J s + B + A)(J_M s + B_M)(s + ω_c) − A ω_c (ΔJ s + ΔB)) ω
        = ((J_M s + B_M)(s + ω_c) + A ω_c) τ_ext,

with coefficients a3 = J J_M, a2 = p1 + ω_c a3, a1 = p0 + ω_c q1, a0 = ω_c q0, where
p1 = J B_M + (B + A) J_M, p0 = (B + A) B_M, q1 = p1 − A ΔJ, q0 = p0 − A ΔB. It is Hurwitz
iff all are positive and a2 a1 > a3 a0 (Routh), and

    a2 a1 − a3 a0 = p1 p0 + ω_c p1 q1 + ω_c² a3 q1 + ω_c a3 A ΔB.

So the B_n bound is the same as (5.15) (a0 > 0), the J_n bound is slightly wider, but an
observer whose nominal damping is well *below* the real one (ΔB < 0: rough ground, a heavy
rider) with a slow filter can lose stability inside the (5.15) rectangle: the last term is
then negative. (5.15) alone is therefore not enough; :func:`robust_stability` checks the
third-order loop for a whole box of real values. Its coefficients are affine in (J, B), so
by the edge theorem (Bartlett et al. 1988) the box is stable iff its four edges are; on an
edge the coefficients are affine and the Routh determinant quadratic in the edge
parameter, so each edge is checked exactly (endpoints and the vertex of the quadratic).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hfmcd.errors import ParameterError
from hfmcd.types import require_positive, require_range

# |τ_b' − τ_l| below this fraction of the larger one counts as a double pole in (5.9), (5.11)
_DOUBLE_POLE_REL = 1e-9


def _check_design(J: float, B: float, J_M: float, B_M: float, A: float) -> None:
    for name, value in (("J", J), ("B", B), ("J_M", J_M), ("B_M", B_M), ("A", A)):
        require_positive(name, value)


def _check_nominal(J_n: float, B_n: float) -> None:
    # the nominal plant 1/(J_n s + B_n) must itself be stable: J_n > 0, B_n ≥ 0
    require_positive("J_n", J_n)
    require_range("B_n", B_n, 0.0, math.inf)


def stability_bound(J: float, B: float, J_M: float, B_M: float, A: float) -> tuple[float, float]:
    """Upper bounds (J_n_max, B_n_max) on the observer's nominal values, from (5.15).

    J, B are the real plant values (use the smallest the plant can have), J_M, B_M the target
    impedance, A the velocity-loop gain. The loop is stable iff J_n < J_n_max and
    B_n < B_n_max (strict), with an ideal observer filter. Units follow J (kg·m²) and
    B (N·m·s/rad).
    """
    _check_design(J, B, J_M, B_M, A)
    return J + (J * B_M + (B + A) * J_M) / A, B + (B + A) * B_M / A


def door_ratio(B: float, B_M: float, A: float) -> float:
    """Stopping torque with the assist over the uncontrolled chair's at the same free
    speed, B_M (B + A)/(B (B_M + A)) ((5.5), (5.6)); > 1 exactly when B_M > B: the
    controlled chair is then harder to stop than one without control. Dimensionless."""
    for name, value in (("B", B), ("B_M", B_M), ("A", A)):
        require_positive(name, value)
    return B_M * (B + A) / (B * (B_M + A))


def _cubic(J: float, B: float, J_M: float, B_M: float, A: float, J_n: float, B_n: float,
           wc: float) -> tuple[float, float, float, float]:
    """(a3, a2, a1, a0) of the loop with the observer filter ω_c/(s + ω_c) (docstring)."""
    p2 = J * J_M
    p1 = J * B_M + (B + A) * J_M
    p0 = (B + A) * B_M
    return p2, p1 + wc * p2, p0 + wc * (p1 - A * (J_n - J)), wc * (p0 - A * (B_n - B))


def _hurwitz3(a: tuple[float, float, float, float]) -> float:
    """A stability margin of a3 s³ + a2 s² + a1 s + a0: > 0 iff Hurwitz."""
    a3, a2, a1, a0 = a
    return min(a3, a2, a1, a0, a2 * a1 - a3 * a0)


def is_stable(J: float, B: float, J_M: float, B_M: float, A: float,
              J_n: float, B_n: float, dob_cutoff_rad_s: float | None = None) -> bool:
    """True iff the closed loop is stable for the real (J, B) and the nominal (J_n, B_n).

    ``dob_cutoff_rad_s=None``: the ideal observer, (5.15). Otherwise the third-order loop
    with the observer filter ω_c/(s + ω_c), by Routh (module docstring).
    """
    _check_nominal(J_n, B_n)
    if dob_cutoff_rad_s is None:
        J_n_max, B_n_max = stability_bound(J, B, J_M, B_M, A)
        return J_n < J_n_max and B_n < B_n_max
    _check_design(J, B, J_M, B_M, A)
    require_positive("dob_cutoff_rad_s", dob_cutoff_rad_s)
    return _hurwitz3(_cubic(J, B, J_M, B_M, A, J_n, B_n, dob_cutoff_rad_s)) > 0.0


@dataclass(frozen=True, slots=True)
class RobustStability:
    """Verdict of :func:`robust_stability`: the worst real (J, B) found and its margin.

    ``margin`` is min(a3, a2, a1, a0, a2 a1 − a3 a0) there (> 0 iff stable; its units are
    those of the polynomial's coefficients, so compare it with 0 only).
    """

    stable: bool
    J_worst: float
    B_worst: float
    margin: float


def robust_stability(J_range: tuple[float, float], B_range: tuple[float, float],
                     J_M: float, B_M: float, A: float, J_n: float, B_n: float,
                     dob_cutoff_rad_s: float) -> RobustStability:
    """Stability of the third-order loop for every real J in J_range and B in B_range.

    Exact, by the edge theorem (module docstring): each edge of the box is checked at its
    ends and at the vertex of the Routh determinant, a quadratic along the edge.
    """
    (J0, J1), (B0, B1) = J_range, B_range
    for name, lo, hi in (("J_range", J0, J1), ("B_range", B0, B1)):
        require_positive(name, lo)
        require_positive(name, hi)
        if lo > hi:
            raise ParameterError(name, (lo, hi), "must be (low, high) with low <= high")
    _check_design(J0, B0, J_M, B_M, A)
    _check_nominal(J_n, B_n)
    require_positive("dob_cutoff_rad_s", dob_cutoff_rad_s)

    def margin(J: float, B: float) -> float:
        return _hurwitz3(_cubic(J, B, J_M, B_M, A, J_n, B_n, dob_cutoff_rad_s))

    worst = min(((margin(J, B), J, B) for J in (J0, J1) for B in (B0, B1)))
    corners = ((J0, B0), (J1, B0), (J1, B1), (J0, B1))
    for (Ja, Ba), (Jb, Bb) in zip(corners, corners[1:] + corners[:1]):
        ca = _cubic(Ja, Ba, J_M, B_M, A, J_n, B_n, dob_cutoff_rad_s)
        cb = _cubic(Jb, Bb, J_M, B_M, A, J_n, B_n, dob_cutoff_rad_s)
        # along the edge a_i(λ) = ca_i + λ d_i; a2 a1 − a3 a0 = c2 λ² + c1 λ + c0
        d = [b - a for a, b in zip(ca, cb)]
        c2 = d[1] * d[2] - d[0] * d[3]
        c1 = ca[1] * d[2] + d[1] * ca[2] - ca[0] * d[3] - d[0] * ca[3]
        if c2 > 0.0 and 0.0 < -c1 / (2.0 * c2) < 1.0:
            lam = -c1 / (2.0 * c2)
            J, B = Ja + lam * (Jb - Ja), Ba + lam * (Bb - Ba)
            worst = min(worst, (margin(J, B), J, B))
    m, J, B = worst
    return RobustStability(stable=m > 0.0, J_worst=J, B_worst=B, margin=m)


def closed_loop_tf(J: float, B: float, J_M: float, B_M: float, A: float,
                   J_n: float | None = None, B_n: float | None = None,
                   dob_cutoff_rad_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) of the transfer function from human torque to velocity, powers of s first.

    ``dob_cutoff_rad_s=None``: the ideal observer, (5.15) (which is (5.2) for J_n = J,
    B_n = B). Otherwise the observer filter ω_c/(s + ω_c) (module docstring).
    """
    _check_design(J, B, J_M, B_M, A)
    J_n = J if J_n is None else J_n
    B_n = B if B_n is None else B_n
    _check_nominal(J_n, B_n)
    dJ, dB = J_n - J, B_n - B
    plant_target = np.polymul([J, B + A], [J_M, B_M])
    if dob_cutoff_rad_s is None:
        num = np.array([J_M, B_M + A])
        den = np.polyadd(plant_target, [-A * dJ, -A * dB])
        return num, den
    require_positive("dob_cutoff_rad_s", dob_cutoff_rad_s)
    wc = dob_cutoff_rad_s
    num = np.polyadd(np.polymul([J_M, B_M], [1.0, wc]), [A * wc])
    den = np.polyadd(np.polymul(plant_target, [1.0, wc]), [-A * wc * dJ, -A * wc * dB])
    return num, den


@dataclass(frozen=True, slots=True)
class AssistMetrics:
    """Design metrics of the sensorless assist, (5.6), (5.8)–(5.11), (5.15).

    Fields (units for J in kg·m², B in N·m·s/rad, torques in N·m, velocities in rad/s):

    K_prime               DC gain of (5.8), rad/s per N·m
    tau_b_prime_s         τ_b' = J/(B + A), s
    tau_l_s               τ_l = J_M/B_M, s
    tau_h_s               τ_h = J_M/(B_M + A), s
    jerk_peak             weight of δ(t) in (5.11), (rad/s²)/(N·m); equals 1/J
    jerk_peak_ratio       τ_h/τ_l: jerk peak over that of an amplifier K'/(τ_b' s + 1)
    assist_ratio_dc       K'·B: DC velocity over the unassisted plant's (1/B)
    stopping_force_ratio  A B_M/(B_M + A) (5.6), N·m of human torque per rad/s of reference
    door_ratio            B_M (B + A)/(B (B_M + A)): stopping torque over the uncontrolled
                          plant's at the same free speed (dimensionless)
    J_n_max, B_n_max      stability bound (5.15) on the observer's nominal values
    J_n, B_n              the nominal values examined
    stable                J_n < J_n_max and B_n < B_n_max
    """

    K_prime: float
    tau_b_prime_s: float
    tau_l_s: float
    tau_h_s: float
    jerk_peak: float
    jerk_peak_ratio: float
    assist_ratio_dc: float
    stopping_force_ratio: float
    door_ratio: float
    J_n_max: float
    B_n_max: float
    J_n: float
    B_n: float
    stable: bool


def assist_metrics(J: float, B: float, J_M: float, B_M: float, A: float,
                   J_n: float | None = None, B_n: float | None = None) -> AssistMetrics:
    """All design metrics of the assist for the real plant (J, B) and the design (J_M, B_M, A).

    J_n, B_n (the observer's nominal values; default J, B) only enter the stability verdict.
    Every parameter must be finite and > 0 (B_n ≥ 0); ParameterError names the first that
    is not.
    """
    _check_design(J, B, J_M, B_M, A)
    J_n = J if J_n is None else J_n
    B_n = B if B_n is None else B_n
    _check_nominal(J_n, B_n)
    K_prime = (B_M + A) / ((B + A) * B_M)                       # (5.8)
    tau_b = J / (B + A)
    tau_l = J_M / B_M
    tau_h = J_M / (B_M + A)
    J_n_max, B_n_max = stability_bound(J, B, J_M, B_M, A)    # (5.15)
    return AssistMetrics(
        K_prime=K_prime,
        tau_b_prime_s=tau_b,
        tau_l_s=tau_l,
        tau_h_s=tau_h,
        jerk_peak=K_prime * tau_h / (tau_b * tau_l),           # (5.11), δ(t) weight
        jerk_peak_ratio=tau_h / tau_l,
        assist_ratio_dc=K_prime * B,
        stopping_force_ratio=A * B_M / (B_M + A),              # (5.6)
        door_ratio=door_ratio(B, B_M, A),
        J_n_max=J_n_max,
        B_n_max=B_n_max,
        J_n=J_n,
        B_n=B_n,
        stable=J_n < J_n_max and B_n < B_n_max,
    )


def _times(t_s: float | np.ndarray) -> np.ndarray:
    t = np.asarray(t_s, dtype=float)
    if np.any(~np.isfinite(t)) or np.any(t < 0.0):
        raise ParameterError("t_s", t_s, "must be finite times >= 0 s")
    return t


def velocity_step_response(m: AssistMetrics, t_s: float | np.ndarray) -> np.ndarray:
    """Velocity (rad/s) at times t_s ≥ 0 after a 1 N·m step of human torque: K'·(5.9).

    τ_b' = τ_l (a double pole) uses the limit 1 − (1 + (1 − τ_h/τ) t/τ) e^{−t/τ}.
    """
    t = _times(t_s)
    tb, tl, th = m.tau_b_prime_s, m.tau_l_s, m.tau_h_s
    if abs(tb - tl) <= _DOUBLE_POLE_REL * max(tb, tl):
        tau = 0.5 * (tb + tl)
        e = np.exp(-t / tau)
        return m.K_prime * (1.0 - e - (1.0 - th / tau) * (t / tau) * e)
    return m.K_prime * (1.0 - (tb - th) / (tb - tl) * np.exp(-t / tb)
                        + (tl - th) / (tb - tl) * np.exp(-t / tl))          # (5.9)


def jerk_step_response(m: AssistMetrics, t_s: float | np.ndarray) -> np.ndarray:
    """The smooth part of the jerk (rad/s³) for t > 0 after a 1 N·m step: (5.11) without δ(t).

    The δ(t) weight is ``m.jerk_peak``.
    """
    t = _times(t_s)
    tb, tl, th = m.tau_b_prime_s, m.tau_l_s, m.tau_h_s
    if abs(tb - tl) <= _DOUBLE_POLE_REL * max(tb, tl):
        tau = 0.5 * (tb + tl)
        e = np.exp(-t / tau)
        c = 1.0 - th / tau
        return m.K_prime * (-(th / tau**3) + c / tau**2 - c * t / tau**3) * e
    return m.K_prime * ((th - tb) / (tb**2 * (tb - tl)) * np.exp(-t / tb)
                        + (th - tl) / (tl**2 * (tl - tb)) * np.exp(-t / tl))  # (5.11)
