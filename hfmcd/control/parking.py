"""Hill-hold: a chair the rider lets go of is held where it stops (L1, pure).

Power-assist products hold the chair on a ramp when the rider lets go (a roll-back delay);
the generalised impedance's spring K_d of (2.13) is the dissertation's way to a position
hold. Here the hold is the motor nodes' own DAMPING loop (docs/protocol.md, "What a motor
node does": τ = −k_p ω − k_i ∫ω, on each wheel's own encoder): it needs no estimate from
the daemon, and it holds the wheels at the count where they came to rest, so a parked
chair neither creeps on the level (the noise and bias of the estimates the assist acts on)
nor rolls back on a ramp.

The chair is *parked* once both rims have been hands-off (|τ_rim| ≤ ``hands_off_nm``) for
``settle_s`` while it moves slower than ``speed_m_s``: coasting to a stop, resting between
two strokes up a ramp, rolling back on one. The hold brings it to rest. A chair let roll
faster (over a crest, down a ramp) is left to roll: the attenuation and the descent brake
hold its speed. It is released in the period a rim
torque exceeds ``release_nm`` (the rider takes the rims) or the chair is pushed faster than
``release_speed_m_s`` (a helper pushing it). Only where the rims are read: the sensorless
assist has no hands-off to see.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.errors import ParameterError
from hfmcd.types import require_range


@dataclass(frozen=True, slots=True)
class ParkingHoldConfig:
    """Parameters of the hill-hold (SI)."""

    dt: float = 0.002
    enabled: bool = True
    hands_off_nm: float = 2.0
    release_nm: float = 3.0
    speed_m_s: float = 0.25
    release_speed_m_s: float = 0.4
    settle_s: float = 0.5

    def __post_init__(self) -> None:
        require_range("dt", self.dt, 1e-4, 0.05, "s")
        if not isinstance(self.enabled, bool):
            raise ParameterError("enabled", self.enabled, "must be true or false")
        require_range("hands_off_nm", self.hands_off_nm, 0.1, 20.0, "N·m")
        require_range("release_nm", self.release_nm, self.hands_off_nm, 30.0, "N·m (>= hands_off_nm)")
        require_range("speed_m_s", self.speed_m_s, 0.0, 1.0, "m/s")
        require_range("release_speed_m_s", self.release_speed_m_s, self.speed_m_s, 2.0,
                      "m/s (>= speed_m_s)")
        require_range("settle_s", self.settle_s, 0.0, 10.0, "s")


class ParkingHoldState(NamedTuple):
    still_ticks: int = 0        # consecutive periods hands-off and slow
    parked: bool = False


class ParkingHold:
    """``step(state, rim_l_nm, rim_r_nm, speed_m_s, rims_ok) -> (state, parked)``; speed
    forward positive."""

    def __init__(self, config: ParkingHoldConfig) -> None:
        self.config = config
        self._settle = max(1, round(config.settle_s / config.dt))

    def initial_state(self) -> ParkingHoldState:
        return ParkingHoldState()

    def step(self, s: ParkingHoldState, rim_l_nm: float, rim_r_nm: float, speed_m_s: float,
             rims_ok: bool) -> tuple[ParkingHoldState, bool]:
        c = self.config
        if not (c.enabled and rims_ok):
            return ParkingHoldState(), False
        hand = max(abs(rim_l_nm), abs(rim_r_nm))
        v = abs(speed_m_s)
        if s.parked:
            if hand > c.release_nm or v > c.release_speed_m_s:
                return ParkingHoldState(), False
            return s, True
        still = hand <= c.hands_off_nm and v < c.speed_m_s
        ticks = min(s.still_ticks + 1, self._settle) if still else 0
        parked = ticks >= self._settle
        return ParkingHoldState(ticks, parked), parked
