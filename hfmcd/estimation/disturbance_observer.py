"""Disturbance (reaction torque) observer of figs. 5.6/5.7, one per wheel (L1, pure).

Plant and sign convention as (3.7): J ω̇ + B ω = τ + d, so d is everything that is not
the motor (the rider's push, gravity, rolling resistance). The continuous observer is

    d̂ = Q(s) ((J_n s + B_n) ω − τ),   Q(s) = g / (s + g)

and d̂ = Q(s) d when the nominal model is exact; with modelling errors ΔJ = J_n − J,
ΔB = B_n − B it gives d̂ = Q(s)(d + (ΔJ s + ΔB) ω), (5.14).

Discretisation (done once). The ZOH model of the nominal plant is exact for a
piecewise-constant τ + d::

    ω[k+1] = p ω[k] + c (τ[k] + d[k]),   p = exp(−B_n T / J_n),  c = (1 − p) / B_n
                                          (c → T / J_n as B_n → 0)

so d̃[k] = (ω[k+1] − p ω[k]) / c − τ[k] inverts it exactly, and filtering d̃ by the ZOH
equivalent of Q(s), d̂[k+1] = a d̂[k] + (1 − a) d̃[k] with a = exp(−g T), makes the
transfer from d to d̂ exactly (1 − a) / (z − a), the ZOH equivalent of g / (s + g).
Written so that ω is never differenced (the pseudo-derivative form, k_f = (1 − a) / c,
the discrete counterpart of d̂ = g/(s+g) (−τ + (B_n − g J_n) ω) + g J_n ω)::

    ξ    = η − (1 − a) τ[k]
    d̂    = ξ + k_f ω[k+1]
    η'   = a d̂ − k_f p ω[k+1]

with the single state η. docs/estimation.md has the derivation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from hfmcd.estimation._common import check_dt, check_nonnegative, check_pole_dt
from hfmcd.types import require_positive


class DisturbanceObserverState(NamedTuple):
    eta: float = 0.0         # filter state η (N·m)
    d_hat_nm: float = 0.0    # last estimate, held when an input was not finite
    rejected: int = 0        # steps skipped because τ or ω was not finite


class DisturbanceObserver:
    """d̂ = g/(s+g) ((J_n s + B_n) ω − τ), discretised exactly for ZOH inputs (see module).

    J_n: nominal inertia (kg·m², per wheel J_theta/2 by default), B_n: nominal damping
    (N·m·s/rad), cutoff_rad_s: g, with g·dt <= 0.5, dt: sample period (s).
    """

    def __init__(self, J_n: float = 4.6, B_n: float = 0.5, cutoff_rad_s: float = 20.0,
                 dt: float = 0.002) -> None:
        require_positive("J_n", J_n)
        check_nonnegative("B_n", B_n)
        check_dt(dt)
        check_pole_dt("cutoff_rad_s", cutoff_rad_s, dt)
        self.J_n, self.B_n, self.cutoff_rad_s, self.dt = J_n, B_n, cutoff_rad_s, dt
        x = B_n * dt / J_n
        self.p = math.exp(-x)
        self.c = -math.expm1(-x) / B_n if B_n > 0.0 else dt / J_n    # (1 − p) / B_n
        self.a = math.exp(-cutoff_rad_s * dt)
        self.k_f = (1.0 - self.a) / self.c                            # ≈ g J_n

    def initial_state(self, omega0_rad_s: float = 0.0, d0_nm: float = 0.0
                      ) -> DisturbanceObserverState:
        """State such that the first step sees ω[0] = omega0 and d̂[0] = d0."""
        return DisturbanceObserverState(self.a * d0_nm - self.k_f * self.p * omega0_rad_s,
                                        d0_nm, 0)

    def step(self, state: DisturbanceObserverState, torque_nm: float, omega_rad_s: float
             ) -> tuple[DisturbanceObserverState, float]:
        """torque_nm: τ[k] that acted over the last period; omega_rad_s: ω[k+1] now.

        Returns (state, d̂[k+1] in N·m). A non-finite input is counted and the last
        estimate held (the filter state is not touched).
        """
        if not math.isfinite(torque_nm + omega_rad_s):
            return state._replace(rejected=state.rejected + 1), state.d_hat_nm
        xi = state.eta - (1.0 - self.a) * torque_nm
        d_hat = xi + self.k_f * omega_rad_s
        eta = self.a * d_hat - self.k_f * self.p * omega_rad_s
        return DisturbanceObserverState(eta, d_hat, state.rejected), d_hat
