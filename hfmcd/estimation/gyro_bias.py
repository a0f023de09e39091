"""Pitch-gyro bias from standstill (L1, pure).

The operational observer has no gyro-bias state ((3.9) as in the dissertation), so a bias
b leaves a steady error x̂ − x of about −0.62 m/s of velocity and +0.38 rad of pitch per
rad/s of bias with the default tuning and hub-motor encoders (the closed form is in
docs/estimation.md). A consumer MEMS gyro has a few mrad/s of bias, i.e. several mm/s of
phantom speed at rest. This block measures the bias whenever the chair stands still and
holds it while it moves; the core subtracts it from the gyro before the observer.

Standstill: neither wheel's encoder count has changed for ``still_s`` (with hub motors
the encoder measures the wheel against the frame, so a frame pitch moves the count too),
and the gyro reads within ``max_rate_rad_s`` of the current bias. While still, the bias is
the running mean of the gyro until ``average_s`` worth of still samples have been seen
since switch-on, then an exponential average with time constant ``average_s`` (a ZOH
first-order lag), so later standstills refresh the estimate without forgetting it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.estimation._common import check_dt
from hfmcd.types import require_range


@dataclass(frozen=True, slots=True)
class GyroBiasConfig:
    dt: float = 0.002                 # s
    still_s: float = 0.5              # s without a count change before averaging starts
    average_s: float = 2.0            # s, averaging window / time constant
    max_rate_rad_s: float = 0.05      # a larger reading is motion, not bias
    max_bias_rad_s: float = 0.1       # estimates are clamped to ±this

    def __post_init__(self) -> None:
        check_dt(self.dt)
        require_range("still_s", self.still_s, 0.0, 60.0, "s")
        require_range("average_s", self.average_s, self.dt, 600.0, "s")
        require_range("max_rate_rad_s", self.max_rate_rad_s, 1e-4, 1.0, "rad/s")
        require_range("max_bias_rad_s", self.max_bias_rad_s, 0.0, 1.0, "rad/s")


class GyroBiasState(NamedTuple):
    bias_rad_s: float = 0.0
    still_ticks: int = 0          # ticks since a count last changed
    averaged: int = 0             # still samples averaged since switch-on (capped)
    last_l: int = 0
    last_r: int = 0
    initialised: bool = False


class GyroBiasEstimator:
    """``step(state, count_l, count_r, gyro_rad_s, valid=True) -> (state, bias_rad_s)``."""

    def __init__(self, config: GyroBiasConfig | None = None) -> None:
        self.config = cfg = config if config is not None else GyroBiasConfig()
        self._still_ticks = round(cfg.still_s / cfg.dt)
        self._window = max(1, round(cfg.average_s / cfg.dt))
        self._alpha = -math.expm1(-cfg.dt / cfg.average_s)

    def initial_state(self, bias_rad_s: float = 0.0) -> GyroBiasState:
        return GyroBiasState(float(bias_rad_s))

    def step(self, state: GyroBiasState, count_l: int, count_r: int, gyro_rad_s: float,
             valid: bool = True) -> tuple[GyroBiasState, float]:
        """Counts: unwrapped encoder counts now; gyro: pitch rate reading (rad/s).

        valid=False (a sample missing): the bias is held and the standstill restarts.
        """
        b = state.bias_rad_s
        if not (valid and math.isfinite(gyro_rad_s)):
            return state._replace(still_ticks=0), b
        cfg = self.config
        if not state.initialised or count_l != state.last_l or count_r != state.last_r \
                or abs(gyro_rad_s - b) > cfg.max_rate_rad_s:
            return GyroBiasState(b, 0, state.averaged, count_l, count_r, True), b
        ticks = state.still_ticks + 1
        n = state.averaged
        if ticks > self._still_ticks:
            n += 1
            weight = 1.0 / n if n < self._window else self._alpha
            lim = cfg.max_bias_rad_s
            b = max(-lim, min(lim, b + weight * (gyro_rad_s - b)))
        return GyroBiasState(b, min(ticks, self._still_ticks + 1), min(n, self._window),
                             count_l, count_r, True), b
