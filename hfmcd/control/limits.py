"""Torque and torque-rate limiting of the two wheel commands (pure block, applied last).

The safety gate passes every controller's summed request through this block just before the
command goes to the motors, so that nothing upstream can command more than the chair may
take. Per wheel, with the scale factor s (derating: low battery, motor temperature):

    s'      = min(max(s, 0), 1)
    target  = s' · clamp(request, −τ_max, +τ_max)              magnitude limit, derated
    out     = prev + clamp(target − prev, −Ṫ_max·dt, +Ṫ_max·dt)  rate limit (both directions)

The scale multiplies the limit as well as the request (target = clamp(s'·request, ±s'·τ_max)),
so derating always lowers the torque actually available, also for a request beyond the limit;
after a drop of the scale the output ramps down to the new limit at Ṫ_max (a sudden loss of
assist on a slope is itself a hazard). |out| ≤ τ_max always (a final clamp keeps it so even
for a state handed in from outside), and |out − prev| ≤ Ṫ_max·dt always, except on a
non-finite input (below).

Non-finite input (safety first). If either request or the scale is NaN or ±inf, both outputs
are zero at once (no ramp: the request cannot be trusted, and torque on one wheel alone would
turn the chair), the state restarts from zero, ``limited`` is True and the state counts it.

``limited`` is True whenever the output differs from s'·request: the magnitude clamp or the
rate limit acted, the scale was outside [0, 1], or an input was non-finite. Derating by a
scale in [0, 1] on its own is a decision, not a limitation, and does not set it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.types import require_positive


class LimiterState(NamedTuple):
    """The last outputs (N·m) and the count of ticks with a non-finite input."""

    out_l_nm: float = 0.0
    out_r_nm: float = 0.0
    nonfinite_count: int = 0


@dataclass(frozen=True, slots=True)
class TorqueLimiter:
    """Symmetric magnitude clamp and rate limit per wheel.

    max_torque_nm   τ_max, N·m at the wheel (finite, > 0)
    max_rate_nm_s   Ṫ_max, N·m/s (finite, > 0)
    dt              sample period, s (finite, > 0)
    """

    max_torque_nm: float
    max_rate_nm_s: float
    dt: float

    def __post_init__(self) -> None:
        require_positive("max_torque_nm", self.max_torque_nm)
        require_positive("max_rate_nm_s", self.max_rate_nm_s)
        require_positive("dt", self.dt)

    @property
    def max_step_nm(self) -> float:
        """Largest change of the output in one tick, Ṫ_max·dt (N·m)."""
        return self.max_rate_nm_s * self.dt

    def initial_state(self) -> LimiterState:
        """Zero torque on both wheels."""
        return LimiterState()

    def step(self, state: LimiterState, requested_l: float, requested_r: float,
             scale: float = 1.0, velocity: float = 0.0) -> tuple[LimiterState, tuple[float, float], bool]:
        """One tick: (next state, (out_l, out_r) in N·m, limited).

        ``scale`` (the safety machine's assist scale) applies to propulsion only: a wheel's
        torque against ``velocity`` (the chair's forward speed, m/s; 0: no exemption) is
        braking, which a derate must not withdraw.
        """
        if not (math.isfinite(requested_l) and math.isfinite(requested_r)
                and math.isfinite(scale) and math.isfinite(state.out_l_nm)
                and math.isfinite(state.out_r_nm) and math.isfinite(velocity)):
            return LimiterState(0.0, 0.0, state.nonfinite_count + 1), (0.0, 0.0), True
        s = 0.0 if scale < 0.0 else (1.0 if scale > 1.0 else scale)
        s_l = 1.0 if requested_l * velocity < 0.0 else s
        s_r = 1.0 if requested_r * velocity < 0.0 else s
        tmax = self.max_torque_nm
        dmax = self.max_rate_nm_s * self.dt
        out_l = _limit(requested_l, state.out_l_nm, s_l, tmax, dmax)
        out_r = _limit(requested_r, state.out_r_nm, s_r, tmax, dmax)
        limited = s != scale or out_l != s_l * requested_l or out_r != s_r * requested_r
        return LimiterState(out_l, out_r, state.nonfinite_count), (out_l, out_r), limited


def _limit(req: float, prev: float, s: float, tmax: float, dmax: float) -> float:
    """One wheel: target = s·clamp(req, ±tmax), moved from prev by at most ±dmax, in ±tmax."""
    target = s * (tmax if req > tmax else (-tmax if req < -tmax else req))
    delta = target - prev
    out = prev + dmax if delta > dmax else (prev - dmax if delta < -dmax else target)
    # the final clamp only acts for a prev handed in from outside the limits
    return tmax if out > tmax else (-tmax if out < -tmax else out)
