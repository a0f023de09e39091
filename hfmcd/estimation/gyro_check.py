"""Plausibility of the pitch gyro against the encoders (L1, pure).

The hub motors' encoders measure the wheel against the frame, θ_enc = θ + φ
(:mod:`hfmcd.estimation.operational_observer`), and the chair's ground speed θ̇ cannot jump:
it carries the whole mass. So a real change of the pitch rate φ̇ — a tip-back, the casters
landing, a ramp's foot — shows in the encoders' rate θ̇_enc as well, within the speed
observer's lag, while a gyro glitch (an impulse like fig. 3.11's) does not: if it were
real, the ground speed would have to jump by the same amount, an acceleration the chair
cannot have (1 rad/s in a period is 150 m/s²).

Each period, against slow means over ``slow_s`` (updated only by plausible readings):

    Δg = gyro − ḡ,   Δe = θ̇_enc − ē

A gyro that departs by |Δg| > ``departure_rad_s`` while the encoders follow by less than
``follow`` |Δg| for ``confirm_s`` is implausible: the observer is given the last plausible
level ḡ instead while that lasts, for at most ``max_hold_s`` — so that its pitch-rate state
returns from what the glitch's first periods put there, where merely leaving the gyro out
would let its model carry that rate on (3.9)–(3.19) — and then the gyro is believed again,
so a real but unexplained change is not ignored for ever. The first ``confirm_s`` of a glitch reach the observer: that is why
the tip-over zone has an onset (docs/safety.md). Counted in the state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.types import require_range


@dataclass(frozen=True, slots=True)
class GyroCheckConfig:
    dt: float = 0.002
    slow_s: float = 0.3
    departure_rad_s: float = 0.4
    follow: float = 0.3
    confirm_s: float = 0.02
    max_hold_s: float = 0.5

    def __post_init__(self) -> None:
        require_range("dt", self.dt, 1e-4, 0.05, "s")
        require_range("slow_s", self.slow_s, 0.01, 10.0, "s")
        require_range("departure_rad_s", self.departure_rad_s, 0.01, 10.0, "rad/s")
        require_range("follow", self.follow, 0.0, 1.0)
        require_range("confirm_s", self.confirm_s, 0.0, 1.0, "s")
        require_range("max_hold_s", self.max_hold_s, 0.0, 10.0, "s")


class GyroCheckState(NamedTuple):
    gyro_slow: float = 0.0       # ḡ
    enc_slow: float = 0.0        # ē
    odd: int = 0                 # consecutive periods the encoders did not follow
    held: int = 0                # consecutive periods withheld
    rejected: int = 0            # readings withheld, in all
    started: bool = False


class GyroCheck:
    """``step(state, gyro_rad_s, encoder_rate_rad_s, valid) -> (state, plausible, rate_rad_s)``:
    the rate to give the observer (the reading, or ḡ while it is implausible).

    :meth:`pending` says whether a departure is being confirmed: what acts on the pitch rate
    at once (the tip-over counter-torque) waits for it, or the motors' reaction to a glitch
    would move the encoders and make the glitch look real."""

    @staticmethod
    def pending(state: GyroCheckState) -> bool:
        return state.odd > 0

    def __init__(self, config: GyroCheckConfig) -> None:
        c = config
        self.config = c
        self._k = -math.expm1(-c.dt / c.slow_s)
        self._confirm = round(c.confirm_s / c.dt)
        self._max_hold = max(1, round(c.max_hold_s / c.dt))

    def initial_state(self) -> GyroCheckState:
        return GyroCheckState()

    def step(self, s: GyroCheckState, gyro_rad_s: float, encoder_rate_rad_s: float,
             valid: bool) -> tuple[GyroCheckState, bool, float]:
        c = self.config
        if not valid or not math.isfinite(gyro_rad_s + encoder_rate_rad_s):
            return s._replace(odd=0), False, gyro_rad_s
        if not s.started:
            return GyroCheckState(gyro_rad_s, encoder_rate_rad_s, 0, 0, s.rejected, True), True, gyro_rad_s
        dg = gyro_rad_s - s.gyro_slow
        de = encoder_rate_rad_s - s.enc_slow
        unfollowed = abs(dg) > c.departure_rad_s and abs(de) < c.follow * abs(dg)
        odd = s.odd + 1 if unfollowed else 0
        if odd > self._confirm:
            if s.held < self._max_hold:
                return (GyroCheckState(s.gyro_slow, s.enc_slow, odd, s.held + 1, s.rejected + 1, True),
                        False, s.gyro_slow)
            # held as long as it may be: the new level is believed, the means start from it
            return GyroCheckState(gyro_rad_s, encoder_rate_rad_s, 0, 0, s.rejected, True), True, gyro_rad_s
        k = self._k
        return (GyroCheckState(s.gyro_slow + k * dg, s.enc_slow + k * de, odd if unfollowed else 0,
                               0, s.rejected, True), True, gyro_rad_s)
