"""The pushrim torque's independent witness: the reaction-torque observers, corrected for
the chair's real mass (L1, pure; docs/estimation.md, "Rim witness").

Each wheel's reaction-torque observer (figs. 5.6/5.7) estimates every torque on the wheel
but the motor's. With the nominal model (J_n = J_θ/2 per wheel, the gravity M_n g r sin β/2
of (5.16)–(5.17) added back) it expects the rider's torque on that wheel to be

    r̂_w = d̂_w + ½ M_n g r sin β̂

and by (5.14) a chair of another mass M = M_n + ΔM (J − J_n = ΔM r²/2 per wheel) leaves

    τ_rim,w − r̂_w = ΔM x_w,    x_w = ½ (r² ω̇_w,f + g r sin β̂)

where ω̇_w,f is the wheel's acceleration through the observer's own filter Q(s) = g/(s+g).
So a heavy rider is not a disagreement: ΔM is estimated online by least squares with
forgetting (forgetting only as fast as x excites it, so an idle chair keeps what it
learned), bounded to the riders the chair is built for, and the witness expects
r̂_w + ΔM̂ x_w. A lying sensor is a disagreement no mass explains: an offset on level
ground at rest (x = 0), or one that would need a mass outside the bounds, or one that
appears faster than the estimate's time constant.

Detection (the time shortens as the disagreement grows): per wheel, with e_w the
disagreement and tol_w = tol + k_rel |expected_w| + (1 − c) ΔM_0 |x_w| (the observer's lag
and the rest of the model error grow with the torque; c ∈ [0, 1] is how much of ΔM is
learned, ΔM_0 its prior spread: before the first pushes a heavy rider's acceleration is
not a disagreement, while a lie at rest, x = 0, is judged at once),

    S_w ← max(0, S_w + (|e_w| − tol_w) · max(1, |e_w| / tol_w) · T)

trips at S_w ≥ budget: a 40 N·m lie at rest in ≈ 10 ms, 25 N·m on a pushed wheel in
≈ 60 ms, a 20 % excess for ≈ 1 s (docs/safety.md). While the pitch moves fast or the
casters are off the ground the wheel observers also carry the body's reaction
(the coupling of (3.1)), so S does not grow then.

While the two disagree beyond tol_w the assist follows the smaller of the two (0 where
their signs differ), blended over a second tol_w so that the torque does not jump —
except while the casters are off the ground, when the witness itself is off; and a
rim torque that changes faster than a hand can (``rate_max_nm_s``) is followed the same way
for ``suspect_s`` and then until the two agree again — and it is judged even where the
witness is otherwise left alone: a single sensor cannot command full torque for longer than the
detection takes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.estimation.disturbance_observer import DisturbanceObserver, DisturbanceObserverState
from hfmcd.types import GRAVITY_M_S2, RimWitnessOutput, require_positive, require_range


@dataclass(frozen=True, slots=True)
class RimWitnessConfig:
    """Parameters of the rim witness (SI). ``mass_low_kg``/``mass_high_kg``: the bounds of ΔM,
    below and above the nominal mass M_n (rider plus chair) the estimate may go."""

    dt: float = 0.002
    wheel_radius_m: float = 0.30
    cutoff_rad_s: float = 50.0          # the reaction-torque observers' Q(s)
    mass_low_kg: float = 40.0           # M_n − 40 kg: the 100 kg default down to a 30 kg rider
    mass_high_kg: float = 100.0         # M_n + 100 kg: up to a 170 kg rider
    mass_time_s: float = 1.0            # forgetting time at full excitation
    excitation: float = 0.1             # |x| [m·m/s², per wheel] that counts as full excitation
    tol_nm: float = 6.0                 # per wheel
    tol_rel: float = 0.3
    mass_unknown_kg: float = 80.0       # how far from nominal the mass may be before it is learned
    budget_nm_s: float = 0.5
    rate_max_nm_s: float = 3000.0       # no hand's torque rises faster
    rate_allow_nm: float = 3.0          # noise and quantisation on top of it
    suspect_s: float = 0.2
    error_time_s: float = 0.03          # the disagreement's low-pass before it accumulates
    lateral_nm: float = 30.0            # bound of the learned yaw disturbance per wheel (camber)
    lateral_time_s: float = 0.4         # its time constant
    quiet_rate_rad_s: float = 0.5       # |φ̇| beyond which the body's reaction is in the observers
    quiet_accel_rad_s2: float = 3.0     # |φ̈| likewise (casters meeting a ramp, a crest, a kerb)
    quiet_hold_s: float = 0.15          # and for this long after

    def __post_init__(self) -> None:
        require_range("dt", self.dt, 1e-4, 0.05, "s")
        require_positive("wheel_radius_m", self.wheel_radius_m)
        require_positive("cutoff_rad_s", self.cutoff_rad_s)
        require_range("mass_low_kg", self.mass_low_kg, 0.0, 500.0, "kg")
        require_range("mass_high_kg", self.mass_high_kg, 0.0, 500.0, "kg")
        require_range("mass_time_s", self.mass_time_s, 0.1, 600.0, "s")
        require_positive("excitation", self.excitation)
        require_range("tol_nm", self.tol_nm, 0.5, 100.0, "N·m")
        require_range("tol_rel", self.tol_rel, 0.0, 2.0)
        require_range("mass_unknown_kg", self.mass_unknown_kg, 0.0, 500.0, "kg")
        require_range("budget_nm_s", self.budget_nm_s, 0.01, 100.0, "N·m·s")
        require_range("rate_max_nm_s", self.rate_max_nm_s, 10.0, 1e6, "N·m/s")
        require_range("rate_allow_nm", self.rate_allow_nm, 0.0, 100.0, "N·m")
        require_range("suspect_s", self.suspect_s, 0.0, 10.0, "s")
        require_range("error_time_s", self.error_time_s, 0.0, 1.0, "s")
        require_range("lateral_nm", self.lateral_nm, 0.0, 100.0, "N·m")
        require_range("lateral_time_s", self.lateral_time_s, 0.01, 600.0, "s")
        require_positive("quiet_rate_rad_s", self.quiet_rate_rad_s)
        require_positive("quiet_accel_rad_s2", self.quiet_accel_rad_s2)
        require_range("quiet_hold_s", self.quiet_hold_s, 0.0, 5.0, "s")


class RimWitnessState(NamedTuple):
    acc_l: DisturbanceObserverState
    acc_r: DisturbanceObserverState
    sxy: float = 0.0            # forgetting sums of x e and x² (both wheels)
    sxx: float = 0.0
    mass_kg: float = 0.0        # ΔM̂
    s_l: float = 0.0            # CUSUM per wheel, N·m·s
    s_r: float = 0.0
    rim_l: float = 0.0          # last fresh rim torques (rate check)
    rim_r: float = 0.0
    suspect: int = 0            # periods left following the smaller of the two
    started: bool = False
    e_l: float = 0.0            # the low-passed disagreements
    e_r: float = 0.0
    lateral: float = 0.0        # the learned yaw disturbance: + on the right wheel, − on the left
    x_f: float = 0.0            # x_l + x_r and the nominal residual, low-passed for the fit
    raw_f: float = 0.0
    follow_l: float = 0.0       # last period's torques the assist acted on (the observers' input)
    follow_r: float = 0.0
    pitch_acc: DisturbanceObserverState = DisturbanceObserverState()   # φ̈ through Q(s)
    quiet: int = 0              # periods left in which nothing accumulates


def _smaller(a: float, b: float) -> float:
    """The one of smaller magnitude, 0 where the signs differ."""
    if a * b <= 0.0:
        return 0.0
    return a if abs(a) < abs(b) else b


class RimWitness:
    """``step(state, rim_l, rim_r, r_hat_l, r_hat_r, omega_l, omega_r, sin_slope, rims_ok, quiet)``.

    :meth:`model_input` gives the rim torques the observers should take as known input
    this period: last period's agreed values, so that a lie does not reach the witness
    through the observers' own model (they would take a fake torque for a real one).
    """

    def mass_confidence(self, state: RimWitnessState) -> float:
        """How much of ΔM̂ is learned rather than prior: Sxx / (Sxx + ε), 0..1."""
        return state.sxx / (state.sxx + 4.0 * self._eps)

    def model_input(self, state: RimWitnessState, rim_l: float, rim_r: float) -> tuple[float, float]:
        """The rim torques the observers may take as known input this period: the measured
        ones while the witness agreed last period and the rate is a hand's, else last
        period's followed values."""
        if not state.started:
            return rim_l, rim_r
        trusted = state.suspect == 0
        return (self._one(rim_l, state.rim_l, state.follow_l, trusted),
                self._one(rim_r, state.rim_r, state.follow_r, trusted))

    def _one(self, rim: float, last: float, follow: float, trusted: bool) -> float:
        if trusted and follow == last and abs(rim - last) <= self._rate:
            return rim
        return follow

    def __init__(self, config: RimWitnessConfig) -> None:
        c = config
        self.config = c
        # the wheel's acceleration through Q(s): the observer with J = 1, B = 0 and no torque
        self._acc = DisturbanceObserver(1.0, 0.0, c.cutoff_rad_s, c.dt)
        self._lam = c.dt / c.mass_time_s
        self._exc2 = c.excitation ** 2
        self._eps = 0.05 * self._exc2      # prior weight: ΔM̂ = 0 until x has been seen
        self._r2 = c.wheel_radius_m ** 2
        self._gr = GRAVITY_M_S2 * c.wheel_radius_m
        self._rate = c.rate_max_nm_s * c.dt + c.rate_allow_nm
        self._suspect = max(1, round(c.suspect_s / c.dt))
        self._e_gain = 1.0 if c.error_time_s <= 0.0 else -math.expm1(-c.dt / c.error_time_s)
        self._lat_gain = -math.expm1(-c.dt / c.lateral_time_s)
        # the fit's regressor holds the filtered acceleration, whose noise would bias ΔM̂
        # towards 0 (errors in variables): both sides are low-passed over 0.1 s first
        self._fit_gain = -math.expm1(-c.dt / 0.1)
        self._quiet_hold = round(c.quiet_hold_s / c.dt)

    def initial_state(self) -> RimWitnessState:
        z = self._acc.initial_state()
        return RimWitnessState(z, z)

    def step(self, s: RimWitnessState, rim_l: float, rim_r: float, r_hat_l: float, r_hat_r: float,
             omega_l: float, omega_r: float, sin_slope: float, pitch_rate_rad_s: float,
             rims_ok: bool, quiet: bool) -> tuple[RimWitnessState, RimWitnessOutput]:
        """One period. ``r_hat_*``: the nominal expectation d̂_w + ½ M_n g r sin β̂ [N·m];
        ``omega_*``: ground-referenced wheel rates [rad/s]; ``pitch_rate_rad_s``: φ̇̂;
        ``quiet``: the casters are off the ground (or lifting). While the body pitches fast, or its
        pitch rate changes fast (the casters meeting a ramp's foot, a crest, a kerb), and for
        ``quiet_hold_s`` after, the observers carry the body's reaction (3.1): nothing
        accumulates, the mass is not learned, and the assist follows the rim (unless a step
        beyond a hand's rate makes it suspect)."""
        c = self.config
        if not s.started:
            acc_l, acc_r = self._acc.initial_state(omega_l), self._acc.initial_state(omega_r)
            s = s._replace(acc_l=acc_l, acc_r=acc_r, rim_l=rim_l, rim_r=rim_r, started=True,
                           pitch_acc=self._acc.initial_state(pitch_rate_rad_s))
        acc_l, a_l = self._acc.step(s.acc_l, 0.0, omega_l)
        acc_r, a_r = self._acc.step(s.acc_r, 0.0, omega_r)
        pitch_acc, phi_dd = self._acc.step(s.pitch_acc, 0.0, pitch_rate_rad_s)
        if (quiet or abs(pitch_rate_rad_s) > c.quiet_rate_rad_s
                or abs(phi_dd) > c.quiet_accel_rad_s2):
            hush = self._quiet_hold
        else:
            hush = max(0, s.quiet - 1)
        quiet = hush > 0
        g_term = self._gr * sin_slope
        x_l = 0.5 * (self._r2 * a_l + g_term)
        x_r = 0.5 * (self._r2 * a_r + g_term)
        mass = s.mass_kg
        sxy, sxx = s.sxy, s.sxx
        kf = self._fit_gain
        x_f = s.x_f + kf * (x_l + x_r - s.x_f)
        raw_f = s.raw_f + kf * ((rim_l - r_hat_l) + (rim_r - r_hat_r) - s.raw_f)   # the lateral part cancels
        s_l, s_r = s.s_l, s.s_r
        # a suspect rim stays suspect for suspect_s and then until the witness agrees again
        suspect = max(0, s.suspect - 1) if s.suspect > 1 else s.suspect
        last_l, last_r = s.rim_l, s.rim_r
        lat = s.lateral
        exp_l = r_hat_l + mass * x_l - lat
        exp_r = r_hat_r + mass * x_r + lat
        e_l, e_r = rim_l - exp_l, rim_r - exp_r
        # what the mass not yet learned may still explain: ΔM's prior spread times x
        unknown = c.mass_unknown_kg * (1.0 - self.mass_confidence(s))
        tol_l = c.tol_nm + c.tol_rel * abs(exp_l) + unknown * abs(x_l)
        tol_r = c.tol_nm + c.tol_rel * abs(exp_r) + unknown * abs(x_r)
        k = self._e_gain
        f_l = s.e_l + k * (e_l - s.e_l)
        f_r = s.e_r + k * (e_r - s.e_r)
        if rims_ok:
            if abs(rim_l - last_l) > self._rate or abs(rim_r - last_r) > self._rate:
                suspect = self._suspect
            elif suspect == 1 and not quiet and abs(f_l) <= tol_l and abs(f_r) <= tol_r:
                suspect = 0
            last_l, last_r = rim_l, rim_r
            if not quiet or suspect:
                # a rim that stepped faster than a hand is judged even where the witness is
                # rough (near the balance point, casters landing): no hand explains the step
                s_l = _cusum(s_l, abs(f_l), tol_l, c.dt)
                s_r = _cusum(s_r, abs(f_r), tol_r, c.dt)
            if not quiet and suspect == 0 and max(s_l, s_r) < 0.25 * c.budget_nm_s:
                even = abs(rim_l - rim_r) < c.tol_nm      # hands off, or pushing both alike
                # learned only from what no lie explains better: not while a rim is suspect
                # or a disagreement accumulates.
                # A camber's pull turns the chair: equal and opposite on the two wheels'
                # observers, slow, and bounded by what a slope can do
                # — learned only while the rims are alike: one rim stuck under a push would
                # look like a camber otherwise
                if even:
                    lat += self._lat_gain * 0.5 * (e_r - e_l)
                    lat = min(max(lat, -c.lateral_nm), c.lateral_nm)
                xs = x_f
                lam = self._lam * min(1.0, xs * xs / self._exc2)
                if lam > 0.0:
                    raw = raw_f
                    sxy += lam * (xs * raw - sxy)
                    sxx += lam * (xs * xs - sxx)
                    mass = min(max(sxy / (sxx + self._eps), -c.mass_low_kg), c.mass_high_kg)
        else:
            s_l = s_r = 0.0
        level = max(s_l, s_r) / c.budget_nm_s
        if quiet and suspect == 0:
            # the witness carries the body's reaction now: the rim is followed as it is
            # (a step no hand can make still is not: the rate check)
            as_l, as_r = rim_l, rim_r
        else:
            as_l = _follow(rim_l, exp_l, e_l, tol_l, suspect > 0)
            as_r = _follow(rim_r, exp_r, e_r, tol_r, suspect > 0)
        state = RimWitnessState(acc_l, acc_r, sxy, sxx, mass, s_l, s_r, last_l, last_r, suspect, True,
                                f_l, f_r, lat, x_f, raw_f, as_l, as_r, pitch_acc, hush)
        return state, RimWitnessOutput(exp_l, exp_r, f_l, f_r, tol_l, tol_r, level, as_l, as_r,
                                       mass, suspect > 0)


def _cusum(s: float, err: float, tol: float, dt: float) -> float:
    excess = err - tol
    if excess > 0.0:
        excess *= err / tol
    s += excess * dt
    return s if s > 0.0 else 0.0


def _follow(rim: float, expected: float, err: float, tol: float, suspect: bool) -> float:
    """The rim torque while the two agree; the smaller of the two beyond 2 tol (or at once
    while suspect); blended in between so the assist does not jump."""
    if suspect:
        return _smaller(rim, expected)
    over = abs(err) - tol
    if over <= 0.0:
        return rim
    b = over / tol
    low = _smaller(rim, expected)
    return low if b >= 1.0 else rim + b * (low - rim)
