"""Rider (and helper) input patterns: pure functions of time (L1).

A pattern is a frozen, validated object called as ``pattern(t_s) -> RiderInput``: the torque the
rider means to put on each pushrim, a helper's push at the handles, the rider's lean and, for a
wheelie, the balance level the rider aims at. Randomness (stroke-to-stroke variation) is drawn
once from an explicit seed when the pattern is built, so a call is a pure function of t_s.

What a real rider does that depends on the chair's state is applied by the simulation with
the functions at the end of this module: a hand cannot push a rim that runs away from it
(:func:`hand_limited`), a rider in a wheelie balances it (:func:`balance_torque_nm`), and a
rider with a target speed (``cruise_m_s``) sizes each stroke by the speed the chair lacks and
grips the rims when it runs faster (:func:`cruise_push_scale`, :func:`cruise_hold_grip_nm`).

Stroke shapes and sizes. The dissertation's fig. 5.14 ("usual torque pattern", image lost in
the text) is described as step- or impulse-like strokes. Here a stroke is a half sine: push
0.4 s, recovery 0.6 s (about 1 stroke/s), peak 18 N·m per rim on level ground (an
assumption: published handrim peak forces for low-intensity propulsion are around 60 N, e.g.
J NeuroEng Rehabil 2022, doi:10.1186/s12984-022-01007-5, about 16 N·m at a 0.27 m rim).
Uphill strokes are harder (25 N·m) and longer. The one-hand strokes follow §6.2: a slow stroke (torque rate below τ̇_0 = 20 N·m/s of
(6.1)) steers, a stroke with a short jab at its start (torque-rate peak of several hundred
N·m/s, the circled peak of fig. 6.4) asks for straight running.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np

from hfmcd.errors import ParameterError
from hfmcd.types import require_positive, require_range

#: A braking grip is friction: it opposes the rim's motion and, below this rim speed, only
#: holds the rim (the torque falls linearly to zero at rest instead of driving it backward).
GRIP_SLIP_M_S = 0.05

#: Balance reflex of a rider holding a wheelie, total over both rims: τ = −K (φ − φ_t) − D φ̇.
#: Linearised about the balance point ((3.5)/(3.6) with free wheels), the body's pitch then has
#: ω ≈ 7.7 rad/s, ζ ≈ 0.6 for the default chair (9.7 rad/s for a 40 kg rider, 5.2 rad/s for
#: 120 kg, ζ 0.6–0.7: stable for 40–120 kg riders; the rolling speed is left near neutral, a
#: real mode within ±0.06 /s); needs K > m g l / (1 + m l r / J_θ) ≈ 172 N·m/rad.
BALANCE_STIFFNESS_NM_RAD = 400.0
BALANCE_DAMPING_NM_S_RAD = 33.0

#: Speed holding of a rider with a target speed (a pattern's ``cruise_m_s``). A push is a
#: ballistic movement sized at the catch to make up the speed the chair lacks, by what the
#: rider felt the last stroke give: s = clip((v_c − v) / g, 0, 1), g the speed gain of a full
#: stroke (cruise_push_scale). The rider learns g from each stroke (its gain over its size,
#: stroke_gain_m_s); before the first one, g = CRUISE_BAND_M_S. So the strokes stay full on
#: an unassisted chair until it nears the cruise speed and become light on an assisted one,
#: where a full 18 N·m stroke, (1 + α) = 2.5 times assisted, adds ≈ 0.75 m/s to a 100 kg
#: chair (0.3 m/s unassisted): the riders of an assisted chair "push less", as the
#: dissertation's aim is. A braking stroke is sized by the excess, clip((v − v_c)/band, 0, 1)
#: (cruise_brake_scale). A rider whose chair runs faster than the cruise speed squeezes the
#: rims, harder the faster it runs: HOLD_GRIP_NM_S_M per m/s of excess on each rim, at most
#: HOLD_GRIP_MAX_NM (cruise_hold_grip_nm). 20 N·m per m/s on each rim holds the 11 N·m net
#: pull of a 1:20 downhill (100 kg, rolling loss taken off) 0.28 m/s above cruise without
#: assist, less with it; 15 N·m is a firm grip (about 55 N at the 0.27 m rim).
CRUISE_BAND_M_S = 0.5
#: A stroke smaller than this teaches the rider nothing about the chair's gain (noise, slope).
GAIN_LEARN_MIN_SCALE = 0.2
GAIN_MIN_M_S = 0.05
HOLD_GRIP_NM_S_M = 20.0
HOLD_GRIP_MAX_NM = 15.0

_STROKE_TABLE = 256     # pre-drawn stroke amplitudes, reused cyclically


class RiderInput(NamedTuple):
    """What rider and helper do at one instant (SI, forward positive)."""

    tau_l_nm: float = 0.0        # torque the rider puts on the left pushrim
    tau_r_nm: float = 0.0
    push_force_n: float = 0.0    # helper's push at the handles, parallel to the path
    lean_rad: float = 0.0        # shift of the body CoG angle, backward positive
    balance: float = math.nan    # wheelie: 0 casters down .. 1 at the balance point; NaN: none
    brake_l_nm: float = 0.0      # braking grip on the left rim, magnitude (friction, ≥ 0)
    brake_r_nm: float = 0.0
    cruise_m_s: float = math.nan  # speed the rider means to hold (see cruise_push_scale); NaN: none


HANDS_OFF = RiderInput()


class RiderPattern(Protocol):
    """Anything called as ``pattern(t_s) -> RiderInput`` (the chair's speed is not an input:
    speed holding is applied by the simulation from ``RiderInput.cruise_m_s``)."""

    def __call__(self, t_s: float) -> RiderInput: ...


def _raised_cosine(u: float) -> float:
    """0 at u = 0 rising smoothly to 1 at u = 1: (1 − cos πu)/2."""
    return 0.5 - 0.5 * math.cos(math.pi * u)


def _ramp(t: float, start: float, stop: float, ramp: float) -> float:
    """Raised-cosine on at `start`, off at `stop`, each over `ramp` seconds; 0..1."""
    if t < start or t >= stop + ramp:
        return 0.0
    if t < start + ramp:
        return _raised_cosine((t - start) / ramp)
    if t >= stop:
        return 1.0 - _raised_cosine((t - stop) / ramp)
    return 1.0


def _check_window(start_s: float, stop_s: float) -> None:
    require_range("start_s", start_s, 0.0, math.inf, "s")
    if not stop_s >= start_s:
        raise ParameterError("stop_s", stop_s, f"must be >= start_s = {start_s}")


def _check_gains(pattern: object) -> None:
    for name in ("left_gain", "right_gain"):
        require_range(name, getattr(pattern, name), 0.0, 10.0)


def _check_cruise(value: float) -> None:
    if not (isinstance(value, (int, float)) and (math.isnan(value) or 0.0 < value <= 3.0)):
        raise ParameterError("cruise_m_s", value, "must be NaN (no target speed) or in (0, 3] m/s")


def _check_finite(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value)):
        raise ParameterError(name, value, "must be a finite number")


@dataclass(frozen=True, slots=True)
class HandsOff:
    """Rider seated, hands off the rims."""

    def __call__(self, t_s: float) -> RiderInput:
        return HANDS_OFF


@dataclass(frozen=True, slots=True)
class PushStrokes:
    """Periodic push strokes on both rims (fig. 5.14): half-sine pushes and hands-off recovery.

    τ = peak · gain · a_n · sin(π u / push_s) for 0 ≤ u < push_s in stroke n (u the time into
    the stroke), 0 in recovery; a_n = 1 + variability · N(0, 1), clipped to [0.5, 1.5], drawn
    from `seed`. Peak torque rate peak·π/push_s (≈ 141 N·m/s for the defaults). With
    braking=True the strokes are braking grips of that size (friction on the rims, see
    `grip_torque_nm`) instead of pushes. The rider leans forward with the push (trunk flexion), lean =
    base_lean + lean · sin(π u / push_s); strokes start at start_s + n (push_s + recovery_s)
    while that is before stop_s. cruise_m_s (NaN: none) is the speed the rider means to hold
    from the first stroke to the end of the last one's recovery: the simulation sizes each
    stroke by the chair's speed at its catch and grips when faster (`cruise_push_scale`,
    `cruise_hold_grip_nm`).
    """

    peak_nm: float = 18.0
    push_s: float = 0.4
    recovery_s: float = 0.6
    start_s: float = 0.0
    stop_s: float = math.inf
    left_gain: float = 1.0
    right_gain: float = 1.0
    lean_rad: float = -0.10
    base_lean_rad: float = 0.0
    variability: float = 0.0
    seed: int = 0
    braking: bool = False
    cruise_m_s: float = math.nan
    _amp: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_finite("peak_nm", self.peak_nm)
        if self.braking and self.peak_nm < 0.0:
            raise ParameterError("peak_nm", self.peak_nm, "must be >= 0 for braking grips")
        require_positive("push_s", self.push_s)
        require_range("recovery_s", self.recovery_s, 0.0, math.inf, "s")
        _check_window(self.start_s, self.stop_s)
        _check_gains(self)
        require_range("lean_rad", self.lean_rad, -0.5, 0.5, "rad")
        require_range("base_lean_rad", self.base_lean_rad, -0.5, 0.5, "rad")
        require_range("variability", self.variability, 0.0, 0.5)
        _check_cruise(self.cruise_m_s)
        if self.variability > 0.0:
            draws = np.random.default_rng(self.seed).standard_normal(_STROKE_TABLE)
            amp = tuple(float(a) for a in np.clip(1.0 + self.variability * draws, 0.5, 1.5))
        else:
            amp = (1.0,)
        object.__setattr__(self, "_amp", amp)

    @property
    def period_s(self) -> float:
        """Stroke period, push plus recovery."""
        return self.push_s + self.recovery_s

    def __call__(self, t_s: float) -> RiderInput:
        dt = t_s - self.start_s
        if dt < 0.0:
            return RiderInput(lean_rad=self.base_lean_rad) if self.base_lean_rad else HANDS_OFF
        period = self.push_s + self.recovery_s
        n = int(dt // period)
        u = dt - n * period
        if self.start_s + n * period >= self.stop_s:
            return RiderInput(lean_rad=self.base_lean_rad)
        if u >= self.push_s:
            return RiderInput(lean_rad=self.base_lean_rad, cruise_m_s=self.cruise_m_s)
        shape = math.sin(math.pi * u / self.push_s)
        tau = self.peak_nm * self._amp[n % len(self._amp)] * shape
        lean = self.base_lean_rad + self.lean_rad * shape
        if self.braking:
            return RiderInput(0.0, 0.0, 0.0, lean, math.nan,
                              tau * self.left_gain, tau * self.right_gain, self.cruise_m_s)
        return RiderInput(tau * self.left_gain, tau * self.right_gain, 0.0, lean,
                          cruise_m_s=self.cruise_m_s)


@dataclass(frozen=True, slots=True)
class SteadyPush:
    """A steady torque on both rims, switched on and off by raised-cosine ramps."""

    torque_nm: float = 5.0
    start_s: float = 0.0
    stop_s: float = math.inf
    ramp_s: float = 0.5
    left_gain: float = 1.0
    right_gain: float = 1.0
    lean_rad: float = 0.0

    def __post_init__(self) -> None:
        _check_finite("torque_nm", self.torque_nm)
        _check_window(self.start_s, self.stop_s)
        require_positive("ramp_s", self.ramp_s)
        _check_gains(self)
        require_range("lean_rad", self.lean_rad, -0.5, 0.5, "rad")

    def __call__(self, t_s: float) -> RiderInput:
        w = _ramp(t_s, self.start_s, self.stop_s, self.ramp_s)
        tau = self.torque_nm * w
        return RiderInput(tau_l_nm=tau * self.left_gain, tau_r_nm=tau * self.right_gain,
                          lean_rad=self.lean_rad * w)


@dataclass(frozen=True, slots=True)
class OneHandStrokes:
    """Strokes on one rim only (chapter 6), optionally with the torque-rate jab of fig. 6.4.

    A stroke rises to peak_nm over rise_s and falls over fall_s (raised cosines), then rests
    for recovery_s. Peak torque rate of the rise: peak π / (2 rise_s) (15.7 N·m/s for the
    defaults, below τ̇_0 = 20 N·m/s of (6.1): a steering stroke). jab_nm > 0 adds at the start
    of each stroke a bump jab·(1 − cos 2πu/jab_s)/2 whose peak rate is jab π / jab_s (≈ 314
    N·m/s for 8 N·m in 80 ms): short, so it adds little to the forward impulse (§6.2.1).
    cruise_m_s as in `PushStrokes`.
    """

    side: str = "right"
    peak_nm: float = 10.0
    rise_s: float = 1.0
    fall_s: float = 0.5
    recovery_s: float = 0.6
    jab_nm: float = 0.0
    jab_s: float = 0.08
    start_s: float = 0.0
    stop_s: float = math.inf
    cruise_m_s: float = math.nan

    def __post_init__(self) -> None:
        if self.side not in ("left", "right"):
            raise ParameterError("side", self.side, "must be 'left' or 'right'")
        _check_finite("peak_nm", self.peak_nm)
        require_positive("rise_s", self.rise_s)
        require_positive("fall_s", self.fall_s)
        require_range("recovery_s", self.recovery_s, 0.0, math.inf, "s")
        require_range("jab_nm", self.jab_nm, 0.0, 100.0, "N·m")
        require_positive("jab_s", self.jab_s)
        _check_window(self.start_s, self.stop_s)
        _check_cruise(self.cruise_m_s)

    @property
    def period_s(self) -> float:
        """Stroke period: rise, fall and recovery."""
        return self.rise_s + self.fall_s + self.recovery_s

    def __call__(self, t_s: float) -> RiderInput:
        dt = t_s - self.start_s
        if dt < 0.0:
            return HANDS_OFF
        period = self.period_s
        n = int(dt // period)
        u = dt - n * period
        if self.start_s + n * period >= self.stop_s:
            return HANDS_OFF
        if u < self.rise_s:
            tau = self.peak_nm * _raised_cosine(u / self.rise_s)
        elif u < self.rise_s + self.fall_s:
            tau = self.peak_nm * (1.0 - _raised_cosine((u - self.rise_s) / self.fall_s))
        else:
            tau = 0.0
        if u < self.jab_s and self.jab_nm > 0.0:
            tau += self.jab_nm * (0.5 - 0.5 * math.cos(2.0 * math.pi * u / self.jab_s))
        if self.side == "left":
            return RiderInput(tau_l_nm=tau, cruise_m_s=self.cruise_m_s)
        return RiderInput(tau_r_nm=tau, cruise_m_s=self.cruise_m_s)


@dataclass(frozen=True, slots=True)
class HelperPush:
    """A helper pushing the chair from behind at the handles: no rim torque (§5.4.1)."""

    force_n: float = 40.0
    start_s: float = 0.0
    stop_s: float = math.inf
    ramp_s: float = 1.0

    def __post_init__(self) -> None:
        require_range("force_n", self.force_n, -300.0, 300.0, "N")
        _check_window(self.start_s, self.stop_s)
        require_positive("ramp_s", self.ramp_s)

    def __call__(self, t_s: float) -> RiderInput:
        return RiderInput(push_force_n=self.force_n
                          * _ramp(t_s, self.start_s, self.stop_s, self.ramp_s))


@dataclass(frozen=True, slots=True)
class WheelieAction:
    """The rider pops the casters, balances a wheelie and lowers the casters again.

    The pattern gives the balance level the rider aims at (0 casters down, 1 at the balance
    point where the CoG is over the axle); the simulation turns it into rim torque with the
    rider's balance reflex, so lifting is the hard forward push of a real wheelie and lowering
    a controlled pull. Level: raised cosine 0 → 1 over lift_s, 1 for hold_s, 1 → 0 over
    lower_s, 0 for settle_s, then no balancing (NaN).
    """

    start_s: float = 1.0
    lift_s: float = 0.5
    hold_s: float = 4.0
    lower_s: float = 1.5
    settle_s: float = 0.3

    def __post_init__(self) -> None:
        require_range("start_s", self.start_s, 0.0, math.inf, "s")
        for name in ("lift_s", "lower_s"):
            require_positive(name, getattr(self, name))
        for name in ("hold_s", "settle_s"):
            require_range(name, getattr(self, name), 0.0, math.inf, "s")

    @property
    def end_s(self) -> float:
        """When the rider stops balancing."""
        return self.start_s + self.lift_s + self.hold_s + self.lower_s + self.settle_s

    def __call__(self, t_s: float) -> RiderInput:
        u = t_s - self.start_s
        if u < 0.0 or t_s >= self.end_s:
            return HANDS_OFF
        if u < self.lift_s:
            level = _raised_cosine(u / self.lift_s)
        elif u < self.lift_s + self.hold_s:
            level = 1.0
        elif u < self.lift_s + self.hold_s + self.lower_s:
            level = 1.0 - _raised_cosine((u - self.lift_s - self.hold_s) / self.lower_s)
        else:
            level = 0.0
        return RiderInput(balance=level)


@dataclass(frozen=True, slots=True)
class Overlay:
    """Several patterns at once: torques, forces and leans add; the first balance level and
    the first cruise speed (not NaN) win."""

    patterns: tuple[RiderPattern, ...]

    def __post_init__(self) -> None:
        if not self.patterns:
            raise ParameterError("patterns", self.patterns, "must hold at least one pattern")

    def __call__(self, t_s: float) -> RiderInput:
        tl = tr = f = lean = bl = br = 0.0
        balance = cruise = math.nan
        for p in self.patterns:
            x = p(t_s)
            tl += x.tau_l_nm
            tr += x.tau_r_nm
            f += x.push_force_n
            lean += x.lean_rad
            bl += x.brake_l_nm
            br += x.brake_r_nm
            if math.isnan(balance):
                balance = x.balance
            if math.isnan(cruise):
                cruise = x.cruise_m_s
        return RiderInput(tl, tr, f, lean, balance, bl, br, cruise)


@dataclass(frozen=True, slots=True)
class Sequence:
    """Patterns one after another: ``parts = ((t0, p0), (t1, p1), ...)``, t_i increasing.

    Part i runs from t_i until t_(i+1) and sees time relative to its own start, t_s − t_i.
    """

    parts: tuple[tuple[float, RiderPattern], ...]
    _starts: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.parts:
            raise ParameterError("parts", self.parts, "must hold at least one (start_s, pattern)")
        starts = tuple(float(s) for s, _ in self.parts)
        if starts[0] < 0.0 or any(b <= a for a, b in zip(starts, starts[1:])):
            raise ParameterError("parts", starts, "start times must be >= 0 and increasing")
        object.__setattr__(self, "_starts", starts)

    def __call__(self, t_s: float) -> RiderInput:
        i = bisect_right(self._starts, t_s) - 1
        if i < 0:
            return HANDS_OFF
        start, pattern = self.parts[i]
        return pattern(t_s - start)


def hand_limited(torque_nm: float, speed_m_s: float, max_speed_m_s: float) -> float:
    """Torque a hand (or a walking helper) can deliver to a rim (handle) moving at `speed_m_s`.

    A push along the motion fades linearly to zero as the speed approaches max_speed_m_s (the
    hand cannot catch a rim that runs faster than it can move); a braking grip is not limited.
    """
    if torque_nm * speed_m_s <= 0.0:
        return torque_nm
    fade = 1.0 - abs(speed_m_s) / max_speed_m_s
    return torque_nm * fade if fade > 0.0 else 0.0


def grip_torque_nm(brake_nm: float, rim_speed_m_s: float) -> float:
    """Torque of a braking grip of size `brake_nm` on a rim moving at `rim_speed_m_s`.

    Friction: −brake · sat(v / GRIP_SLIP_M_S), so it opposes the motion and holds a rim at
    rest without driving it backward.
    """
    u = rim_speed_m_s / GRIP_SLIP_M_S
    return -brake_nm * (1.0 if u > 1.0 else (-1.0 if u < -1.0 else u))


def cruise_push_scale(speed_m_s: float, cruise_m_s: float,
                      gain_m_s: float = CRUISE_BAND_M_S) -> float:
    """Size (0..1) of a push stroke a rider holding `cruise_m_s` starts at `speed_m_s`.

    s = clip((v_c − v) / g, 0, 1), g = `gain_m_s` the speed a full stroke adds: the stroke
    that makes up the lacking speed, full when far below the cruise speed, none at or above
    it (the rider rides the rims instead of pushing on). NaN cruise: 1 (the pattern's stroke).
    """
    if math.isnan(cruise_m_s):
        return 1.0
    return min(1.0, max(0.0, (cruise_m_s - speed_m_s) / gain_m_s))


def stroke_gain_m_s(gain_m_s: float, scale: float, catch_speed_m_s: float,
                    release_speed_m_s: float) -> float:
    """The rider's new estimate of a full stroke's speed gain after a stroke of size `scale`.

    g = (v_release − v_catch) / s, at least GAIN_MIN_M_S; unchanged after a stroke smaller
    than GAIN_LEARN_MIN_SCALE (its gain is mostly slope and rolling loss).
    """
    if scale < GAIN_LEARN_MIN_SCALE:
        return gain_m_s
    return max(GAIN_MIN_M_S, (release_speed_m_s - catch_speed_m_s) / scale)


def cruise_brake_scale(speed_m_s: float, cruise_m_s: float) -> float:
    """Size (0..1) of a braking grip stroke started at `speed_m_s`: clip((v − v_c)/band, 0, 1)."""
    if math.isnan(cruise_m_s):
        return 1.0
    return min(1.0, max(0.0, (speed_m_s - cruise_m_s) / CRUISE_BAND_M_S))


def cruise_hold_grip_nm(speed_m_s: float, cruise_m_s: float) -> float:
    """Grip (N·m, ≥ 0, on each rim) of a rider whose chair runs faster than `cruise_m_s`.

    min(HOLD_GRIP_NM_S_M · (v − v_c), HOLD_GRIP_MAX_NM) above the cruise speed, 0 below it and
    for NaN; a friction grip (`grip_torque_nm`).
    """
    excess = speed_m_s - cruise_m_s        # NaN compares False: no grip
    if not excess > 0.0:
        return 0.0
    return min(HOLD_GRIP_NM_S_M * excess, HOLD_GRIP_MAX_NM)


def balance_torque_nm(target_pitch_rad: float, pitch_rad: float, pitch_rate_rad_s: float) -> float:
    """Total rim torque (both hands) of a rider balancing a wheelie at `target_pitch_rad`.

    Pushing the rims forward tips the body back and pulling lowers it, so the reflex is
    τ = −K (φ − φ_t) − D φ̇ (BALANCE_STIFFNESS_NM_RAD, BALANCE_DAMPING_NM_S_RAD).
    """
    return (-BALANCE_STIFFNESS_NM_RAD * (pitch_rad - target_pitch_rad)
            - BALANCE_DAMPING_NM_S_RAD * pitch_rate_rad_s)
