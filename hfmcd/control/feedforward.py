"""Conventional feedforward power assist α/(τs + 1) with τ switching, (1.1), (4.2)–(4.4).

Per wheel, the assist torque follows the rider's rim torque T_h through a first-order lag
whose time constant depends on the phase of the push (fig. 4.6):

    T_assist = α · x,    x = T_h/(τ s + 1)                         # (1.1), (4.2)
    τ = τ_fast while the push builds up, τ_slow while it is released   # (4.3)
    τ_fast = 0.08 s, τ_slow = 1.0 s                                   # (4.4)

"Builds up / released" — the reading of (4.3) used here. (4.3) switches on the sign of
dT_h/dt; differentiating a sampled torque signal chatters with sensor noise, and the signed
rule would keep a forward assist alive for τ_slow when the rider pulls the rim back to brake.
So τ_slow is used only when the rim torque lies between zero and the filter's output
(0 ≤ T_h/x < 1: the rider is letting go, in the same direction), τ_fast otherwise (the
magnitude grows, or the rider reverses or brakes). This is (4.3) for a push in either
direction, without a differentiator, and never slow in the direction of a brake.

Switching keeps the filter state, so the output is continuous: the ZOH discretisation of
1/(τs + 1) has no direct feed-through and its state is the next output, the same quantity
for both time constants.

A non-finite rim torque is taken as 0 (no push), so one broken sample cannot poison the
filter state. α is applied after the lag, so a reduction (tip-over protection, (4.7)) acts at once rather
than through τ_slow. ``step`` takes the tick's α (e.g. from
:class:`~hfmcd.control.tipover.TipOverProtection`), clamped to [0, alpha_max].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.control.discrete import DEFAULT_MAX_ROOT_DT, first_order_lowpass
from hfmcd.types import require_positive, require_range

ALPHA_LIMIT = 5.0   # assist ratios above this are a configuration slip, not a tuning choice


@dataclass(frozen=True, slots=True)
class FeedforwardConfig:
    """Feedforward assist per wheel, SI units.

    alpha
        Assist ratio α (motor torque per rim torque, dimensionless), in [0, alpha_max].
        Default 1.5: the middle of the range 1.0–2.0 named for this project.
    alpha_max
        Largest α accepted per tick (≤ 5). Default 2.0.
    tau_fast_s, tau_slow_s
        Time constants of (4.3), s, τ_fast < τ_slow. Defaults 0.08 and 1.0 (4.4).
    """

    alpha: float = 1.5
    alpha_max: float = 2.0
    tau_fast_s: float = 0.08
    tau_slow_s: float = 1.0
    max_root_dt: float = DEFAULT_MAX_ROOT_DT

    def __post_init__(self) -> None:
        require_range("alpha_max", self.alpha_max, 0.0, ALPHA_LIMIT)
        require_range("alpha", self.alpha, 0.0, self.alpha_max)
        require_range("tau_fast_s", self.tau_fast_s, 1e-4, 10.0, "s")
        require_range("tau_slow_s", self.tau_slow_s, self.tau_fast_s, 100.0,
                      "s (at least tau_fast_s, (4.3))")


class FeedforwardState(NamedTuple):
    """Filter state per wheel: the next filtered rim torque x, N·m."""

    left: tuple[float, ...]
    right: tuple[float, ...]


class FeedforwardOutput(NamedTuple):
    torque_l_nm: float      # α·x_l, N·m at the left wheel
    torque_r_nm: float
    filtered_l_nm: float    # x_l, the lagged rim torque
    filtered_r_nm: float
    fast_l: bool            # τ_fast was used this tick (left)
    fast_r: bool
    alpha: float            # the α applied (after the clamp)


class FeedforwardAssist:
    """Conventional assist of both wheels (see module docstring).

    ``FeedforwardAssist(config, dt)``;
    ``step(state, rim_torque_l_nm, rim_torque_r_nm, alpha=None) -> (state, FeedforwardOutput)``
    with rim torques forward positive (N·m) and ``alpha`` this tick's assist ratio (None:
    the configured α). The filters are ZOH-discretised 1/(τs + 1), exact at the samples for
    a held rim torque; output at tick k is the filtered torque up to tick k − 1.
    """

    __slots__ = ("config", "dt", "fast", "slow")

    def __init__(self, config: FeedforwardConfig, dt: float) -> None:
        require_positive("dt", dt)
        self.config = config
        self.dt = float(dt)
        self.fast = first_order_lowpass(1.0 / config.tau_fast_s, dt, "zoh",
                                        max_root_dt=config.max_root_dt)
        self.slow = first_order_lowpass(1.0 / config.tau_slow_s, dt, "zoh",
                                        max_root_dt=config.max_root_dt)

    def initial_state(self) -> FeedforwardState:
        """No assist pending."""
        return FeedforwardState(self.fast.initial_state(), self.fast.initial_state())

    def _wheel(self, s: tuple[float, ...], u: float) -> tuple[tuple[float, ...], float, bool]:
        if not math.isfinite(u):
            u = 0.0                             # a broken sample is no push: let go
        x = s[0]                                # ZOH, no feed-through: output = state
        releasing = x != 0.0 and 0.0 <= u / x < 1.0     # (4.3), read as in the docstring
        f = self.slow if releasing else self.fast
        s, y = f.step(s, u)
        return s, y, not releasing

    def step(self, state: FeedforwardState, rim_torque_l_nm: float, rim_torque_r_nm: float,
             alpha: float | None = None) -> tuple[FeedforwardState, FeedforwardOutput]:
        """One tick (plain floats)."""
        a = self.config.alpha if alpha is None else alpha
        a = 0.0 if not a > 0.0 else min(a, self.config.alpha_max)   # NaN → 0: no assist
        sl, xl, fl = self._wheel(state.left, rim_torque_l_nm)
        sr, xr, fr = self._wheel(state.right, rim_torque_r_nm)
        return FeedforwardState(sl, sr), FeedforwardOutput(a * xl, a * xr, xl, xr, fl, fr, a)
