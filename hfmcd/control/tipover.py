"""Tip-over protection: the assist ratio falls as the body pitches up fast, (4.5)–(4.7), fig. 4.8.

Sign convention (DESIGN.md section 1): pitch φ is positive nose-up, the direction of a
backward tip. φ0 is the pitch at which the centre of gravity of chair and rider stands
above the wheel axle — the balance point of a wheelie (``ChairModel.phi0_rad``). (4.5):

    φ_CG = φ̂ − φ0,   φ̇_CG = φ̇

so φ_CG < 0 on the stable side (at rest on level ground φ_CG = −φ0) and φ_CG ≥ 0 past the
balance point, where gravity tips the chair further (zone C of fig. 4.8). Writing the
margin to the balance point m = φ0 − φ̂ = −φ_CG (> 0 on the stable side), (4.7) reads

    α = α_max · exp(β φ̇/(φ̂ − φ0)) = α_max · exp(−β φ̇ / m)                    # (4.7)

β in seconds. Pitching up (φ̇ > 0) with a margin shrinks α, the more the faster and the
nearer the balance point; pitching down (φ̇ < 0) gives exp(...) > 1, clamped to α_max.
The lines of equal α are the rays φ̇ = c·m through the balance point of the phase plane,
which is the fan of fig. 4.8: the zone boundary of an inverted pendulum is such a ray.

Guard where φ̂ − φ0 is near zero. As m → 0 the ratio blows up, and past the balance point
(m < 0) its sign flips, so (4.7) as printed would give *full* assist while the chair tips
over. Here:

- m ≥ guard_band:   (4.7) as above, clamped to [0, α_max];
- 0 < m < guard_band: (4.7) evaluated with m = guard_band (no division blow-up), times
  the ramp m/guard_band, so α falls continuously to 0 at the balance point;
- m ≤ 0 (zone C):   α = 0. Any forward wheel torque pitches the body further up.

Non-finite inputs give α = 0 (when in doubt, no torque).

Protective counter-torque. (4.7) only withholds the assist; the rider's own push, or a
wheelie the assist has been holding, can still carry the body over. A wheel torque
backwards pitches the body nose-down (the reaction of (3.1)), so where the pitch predicted
``protect_lookahead_s`` ahead passes φ0 − ``protect_margin_rad`` the motors push the wheels
back, in proportion to the excess, up to ``protect_max_nm`` (both wheels together):

    τ_p = −min(K_p · max(0, φ̂ + T_p φ̇ − (φ0 − m_p)), τ_p,max)

It brings the casters down — a balanced wheelie included: with the assist on, a wheelie
is lowered, not held (the assist itself is withheld in a wheelie) — and it acts before the ESTOP zone (φ0 plus ``safety.tip_margin_rad``,
predicted), which keeps it going (docs/safety.md). It drives the chair backwards, so it
fades out between ``protect_speed_m_s`` and 1.5 × that backwards: a chair that rests on its
anti-tip wheels is not driven away on them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.control.feedforward import ALPHA_LIMIT
from hfmcd.types import ChairModel, require_range

_CHAIR = ChairModel()


@dataclass(frozen=True, slots=True)
class TipOverConfig:
    """Parameters of (4.7), SI units.

    alpha_max
        Maximum assist ratio α_max (dimensionless, ≤ 5). Default 2.0 (FeedforwardConfig's).
    beta_s
        β of (4.7), s (> 0). Default 0.28: at rest on level ground (m = φ0 = 0.20 rad) a
        front-wheel lift at φ̇ = 0.5 rad/s halves α (β = ln 2 · φ0/0.5 ≈ 0.277 s, rounded to
        0.28: α/α_max = e^(−0.7) = 0.497), and at 1 rad/s quarters it (e^(−1.4) = 0.247).
        Scale β with φ0: α at rest depends on β φ̇/φ0 only, the pitch rate as a
        fraction of the margin per second.
    phi0_rad
        Balance-point pitch φ0, rad (> 0). Default ChairModel.phi0_rad = 0.20.
    guard_band_rad
        Width of the guard before the balance point, rad (> 0, < φ0). Default 0.02 (1.1°).
    """

    alpha_max: float = 2.0
    beta_s: float = 0.28
    phi0_rad: float = _CHAIR.phi0_rad
    guard_band_rad: float = 0.02
    protect_margin_rad: float = 0.05
    protect_lookahead_s: float = 0.25
    protect_gain_nm_rad: float = 600.0
    protect_max_nm: float = 50.0
    protect_speed_m_s: float = 0.6

    def __post_init__(self) -> None:
        require_range("alpha_max", self.alpha_max, 0.0, ALPHA_LIMIT)
        require_range("beta_s", self.beta_s, 1e-6, 10.0, "s")
        require_range("phi0_rad", self.phi0_rad, 1e-3, 1.0, "rad")
        require_range("guard_band_rad", self.guard_band_rad, 1e-6, 0.999 * self.phi0_rad,
                      "rad (positive, below phi0_rad)")
        require_range("protect_margin_rad", self.protect_margin_rad, 0.0, self.phi0_rad, "rad")
        require_range("protect_lookahead_s", self.protect_lookahead_s, 0.0, 2.0, "s")
        require_range("protect_gain_nm_rad", self.protect_gain_nm_rad, 0.0, 10000.0, "N·m/rad")
        require_range("protect_max_nm", self.protect_max_nm, 0.0, 160.0, "N·m")
        require_range("protect_speed_m_s", self.protect_speed_m_s, 0.05, 5.0, "m/s")


class TipOverOutput(NamedTuple):
    alpha: float            # the assist ratio to apply, in [0, alpha_max]
    margin_rad: float       # m = φ0 − φ̂ (negative past the balance point)
    exponent: float         # −β φ̇ / max(m, guard_band), the argument of exp in (4.7)


class TipOverProtection:
    """The variable assist ratio (4.7) with the guard of the module docstring.

    Stateless: ``TipOverProtection(config)``; ``assist_ratio(pitch_rad, pitch_rate_rad_s)
    -> TipOverOutput``; ``step(state, pitch_rad, pitch_rate_rad_s)`` for the block pattern
    (the state is the empty tuple). Inputs: φ̂ from the operational state observer and φ̇
    from the gyro (chapter 3), nose-up positive.
    """

    __slots__ = ("config",)

    def __init__(self, config: TipOverConfig) -> None:
        self.config = config

    def assist_ratio(self, pitch_rad: float, pitch_rate_rad_s: float) -> TipOverOutput:
        """α for this pitch and pitch rate (plain floats)."""
        c = self.config
        m = c.phi0_rad - pitch_rad
        if not (math.isfinite(m) and math.isfinite(pitch_rate_rad_s)):
            return TipOverOutput(0.0, m, math.nan)
        if m <= 0.0:                                            # zone C: no assist
            return TipOverOutput(0.0, m, -math.inf)
        x = -c.beta_s * pitch_rate_rad_s / max(m, c.guard_band_rad)   # (4.7), guarded
        alpha = c.alpha_max if x >= 0.0 else c.alpha_max * math.exp(x)   # clamp to α_max
        if m < c.guard_band_rad:
            alpha *= m / c.guard_band_rad                       # ramp to 0 at balance
        return TipOverOutput(alpha, m, x)

    def protective_torque(self, pitch_rad: float, pitch_rate_rad_s: float, speed_m_s: float) -> float:
        """τ_p of the module docstring: the counter-torque of both wheels together (N·m, ≤ 0)."""
        c = self.config
        excess = pitch_rad + c.protect_lookahead_s * pitch_rate_rad_s - (c.phi0_rad - c.protect_margin_rad)
        if not (math.isfinite(excess) and math.isfinite(speed_m_s)) or excess <= 0.0:
            return 0.0
        v = c.protect_speed_m_s
        fade = min(1.0, max(0.0, (speed_m_s + 1.5 * v) / (0.5 * v)))
        return -fade * min(c.protect_gain_nm_rad * excess, c.protect_max_nm)

    def initial_state(self) -> tuple[()]:
        return ()

    def step(self, state: tuple[()], pitch_rad: float, pitch_rate_rad_s: float
             ) -> tuple[tuple[()], TipOverOutput]:
        return state, self.assist_ratio(pitch_rad, pitch_rate_rad_s)
