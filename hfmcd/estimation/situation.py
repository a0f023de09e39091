"""Situation classifier of §3.4.4 and fig. 3.14: level ground, slope or wheelie (L1, pure).

A pitched body (φ̂ ≠ 0) means either a slope or a wheelie. On a slope of angle β the
body pitches with the ground, φ = β, and gravity pulls the chair back along the slope with
the force m g sin β, so on the mean wheel angle θ (τ_θ = τ_l + τ_r, (3.7))

    d_θ,gravity(φ) = −m g r sin φ           (uphill: φ > 0, d_θ < 0; DESIGN.md section 1)

with m the mass of rider plus chair and r the wheel radius. In a wheelie the body pitches
but the ground does not: the centre of gravity is balanced over the axle and no gravity
torque of that size acts on θ (fig. 3.14: d̂_θ is steady at the slope's gravity on a slope,
and not in a wheelie). The rider's mass is not known before commissioning (40–150 kg
riders make m range over a factor of 2.5), so the test asks for the mass the steady d̄_θ
implies, m̄ = d̄_θ / (−g r sin φ̄), to be a mass the chair can carry — within
[``mass_low``, ``mass_high``] × m — rather than m itself. A wheelie on level ground implies
m̄ ≈ 0 and a wheelie of angle α on a slope β implies m̄ = m sin β / sin(β + α), below
``mass_low`` m for every wheelie the rider can balance (α ≥ 0.1 rad) on ramps up to 0.14 rad.
So after a low-pass filter on φ̂ and d̂_θ:

- |φ̄| small                                                -> LEVEL
- m̄ in the chair's mass range (± ``match_abs_nm`` of d̄_θ)  -> SLOPE
- otherwise (pitched without a gravity a rider could cause)   -> WHEELIE

A candidate must persist for ``settle_s`` before it is reported, and the level band has
hysteresis. The comparison assumes d̂_θ does not hold the rider's torque, i.e. the
observer runs with TorqueInput.MOTOR_PLUS_RIM while the rims are valid; the tolerance
covers rolling resistance (a few N·m). The slope estimate is φ̄ while the wheels are on the
ground (LEVEL, SLOPE) and the slope whose gravity matches d̄_θ, asin(−d̄_θ/(m g r)), in a
wheelie; once the mass is estimated, on an uphill the smaller of the two (the casters
lifting raise φ̄, not the ramp's gravity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from hfmcd.errors import ParameterError
from hfmcd.estimation._common import check_dt
from hfmcd.estimation.operational_observer import OperationalEstimate
from hfmcd.types import GRAVITY_M_S2, ChairModel, require_positive, require_range


#: Confidence in the estimated mass (rim witness) from which the slope may come from gravity.
KNOWN_MASS = 0.5


class Situation(IntEnum):
    """Operational states of fig. 3.2."""

    LEVEL = 0
    SLOPE = 1
    WHEELIE = 2


@dataclass(frozen=True, slots=True)
class SituationConfig:
    """Parameters of the situation classifier.

    mass_kg: rider plus chair; m r² is part of ChairModel.J_theta, so m <= J_theta / r².
    level_enter_rad < level_exit_rad: the level band's hysteresis on |φ̄|.
    mass_low, mass_high: SLOPE when d̄_θ lies within match_abs_nm of the gravity of a chair of
    mass_low … mass_high × mass_kg on the slope φ̄ (the module docstring).
    """

    chair: ChairModel = ChairModel()
    mass_kg: float = 100.0
    dt: float = 0.002                 # s
    gravity_m_s2: float = GRAVITY_M_S2
    filter_tau_s: float = 0.5         # s, low-pass on φ̂ and d̂_θ ("steady" d̂_θ)
    level_enter_rad: float = 0.025    # 1.4°
    level_exit_rad: float = 0.040     # 2.3°
    match_abs_nm: float = 6.0         # N·m, covers rolling resistance
    mass_low: float = 0.55            # implied mass range, in units of mass_kg
    mass_high: float = 2.2
    mass_low_known: float = 0.6       # the same once the mass is estimated (units of the estimate)
    mass_high_known: float = 1.6
    settle_s: float = 0.5             # s a candidate must persist

    def __post_init__(self) -> None:
        if not isinstance(self.chair, ChairModel):
            raise ParameterError("chair", self.chair, "must be a hfmcd.types.ChairModel")
        check_dt(self.dt)
        r = self.chair.wheel_radius_m
        require_range("mass_kg", self.mass_kg, 1.0, self.chair.J_theta / r ** 2, "kg "
                      "(m r² is part of chair.J_theta)")
        require_positive("gravity_m_s2", self.gravity_m_s2)
        require_range("filter_tau_s", self.filter_tau_s, self.dt, 10.0, "s")
        require_range("level_enter_rad", self.level_enter_rad, 0.0, 0.5, "rad")
        require_range("level_exit_rad", self.level_exit_rad, self.level_enter_rad, 0.5,
                      "rad (>= level_enter_rad)")
        require_range("match_abs_nm", self.match_abs_nm, 0.0, 1000.0, "N·m")
        require_range("mass_low", self.mass_low, 0.0, 1.0)
        require_range("mass_high", self.mass_high, 1.0, 10.0)
        require_range("mass_low_known", self.mass_low_known, self.mass_low, 1.0)
        require_range("mass_high_known", self.mass_high_known, 1.0, self.mass_high)
        require_range("settle_s", self.settle_s, 0.0, 60.0, "s")


class SituationState(NamedTuple):
    situation: Situation = Situation.LEVEL     # reported
    candidate: Situation = Situation.LEVEL     # what the last sample says
    candidate_ticks: int = 0                   # how long it has said so
    pitch_f_rad: float = 0.0                   # φ̄, low-passed φ̂
    d_theta_f_nm: float = 0.0                  # d̄_θ, low-passed d̂_θ
    gravity_residual_nm: float = 0.0           # d̄_θ − d_θ,gravity(φ̄)
    slope_rad: float = 0.0                     # estimated ground slope (see module doc)
    initialised: bool = False


class SituationClassifier:
    """§3.4.4 classifier; ``step(state, estimate) -> (state, Situation)``."""

    def __init__(self, config: SituationConfig | None = None) -> None:
        cfg = config if config is not None else SituationConfig()
        if not isinstance(cfg, SituationConfig):
            raise ParameterError("config", cfg, "must be a SituationConfig")
        self.config = cfg
        self._alpha = -math.expm1(-cfg.dt / cfg.filter_tau_s)      # ZOH first-order lag
        self._mgr = cfg.mass_kg * cfg.gravity_m_s2 * cfg.chair.wheel_radius_m
        self._settle_ticks = max(1, round(cfg.settle_s / cfg.dt))

    def gravity_torque_nm(self, phi_rad: float) -> float:
        """d_θ,gravity(φ) = −m g r sin φ, the d_θ a slope of angle φ causes (N·m)."""
        return -self._mgr * math.sin(phi_rad)

    def _gravity_fits(self, d_nm: float, gravity_nm: float, confidence: float) -> bool:
        """d̄_θ is the gravity of a chair the rider envelope allows on this slope."""
        cfg = self.config
        c = min(max(confidence, 0.0), 1.0)
        low = cfg.mass_low + c * (cfg.mass_low_known - cfg.mass_low)
        high = cfg.mass_high + c * (cfg.mass_high_known - cfg.mass_high)
        a, b = low * gravity_nm, high * gravity_nm
        lo, hi = (a, b) if a <= b else (b, a)
        return lo - cfg.match_abs_nm <= d_nm <= hi + cfg.match_abs_nm

    def initial_state(self) -> SituationState:
        """LEVEL; the first estimate seeds the filters."""
        return SituationState()

    def step(self, state: SituationState, estimate: OperationalEstimate,
             mass_offset_kg: float = 0.0, confidence: float = 0.0
             ) -> tuple[SituationState, Situation]:
        """One period. ``mass_offset_kg``, ``confidence``: the chair's mass as the rim witness
        estimates it (ΔM̂ from the nominal ``mass_kg``) and how much it has learned (0..1):
        the mass range of the SLOPE test narrows from [mass_low, mass_high] to
        [``mass_low_known``, ``mass_high_known``] around it as the confidence grows, so that a
        wheelie on a ramp is told from the ramp once the rider's mass is known."""
        cfg = self.config
        phi, d = estimate.phi_rad, estimate.d_theta_nm
        if not math.isfinite(phi + d):
            return state, state.situation
        if state.initialised:
            pf = state.pitch_f_rad + self._alpha * (phi - state.pitch_f_rad)
            df = state.d_theta_f_nm + self._alpha * (d - state.d_theta_f_nm)
        else:
            pf, df = phi, d
        band = cfg.level_exit_rad if state.situation is Situation.LEVEL else cfg.level_enter_rad
        dg = -self._mgr * math.sin(pf)
        residual = df - dg
        if abs(pf) <= band:
            cand = Situation.LEVEL
        elif self._gravity_fits(df, dg * (1.0 + mass_offset_kg / cfg.mass_kg), confidence):
            cand = Situation.SLOPE
        else:
            cand = Situation.WHEELIE
        ticks = min(state.candidate_ticks + 1, self._settle_ticks) if cand is state.candidate else 1
        situation = cand if ticks >= self._settle_ticks else state.situation
        mgr = self._mgr * (1.0 + mass_offset_kg / cfg.mass_kg)
        from_gravity = math.asin(max(-1.0, min(1.0, -df / mgr)))
        if situation is Situation.WHEELIE:
            slope = from_gravity
        elif confidence >= KNOWN_MASS and 0.0 < from_gravity < pf:
            # the casters lifting on an uphill raise φ̄ but not the ramp's gravity: once the
            # mass is known, the smaller of the two (a wheelie must not read as a steeper
            # ramp, whose gravity compensation would push the wheelie further up). Downhill
            # the larger stays: it brakes more
            slope = from_gravity
        else:
            slope = pf
        return SituationState(situation, cand, ticks, pf, df, residual, slope, True), situation
