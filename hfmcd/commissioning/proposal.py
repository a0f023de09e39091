"""From identified J, B to proposed nominal values, on the stability side of (5.15) (L1, pure).

(5.15): the sensorless assist's disturbance observer built on J_n = J + ΔJ, B_n = B + ΔB
turns the loop's denominator into (J s + B + A)(J_M s + B_M) − A ΔJ s − A ΔB, so nominal
values *above* the real ones eat the stability margin and, past the bound of
:func:`hfmcd.control.metrics.stability_bound`, make the assist unstable; values below
only cost assist performance (fig. 5.18). The proposal therefore sits below the estimate
by its uncertainty *and* a margin for what the confidence interval does not cover
(a model error, a heavier load on another day being safe, a lighter one not):

    J_n = (1 − margin) (Ĵ − k σ_J) / 2,    B_n = max(0, (1 − margin) (B̂ − k σ_B) / 2)

(per wheel: the forward model is referred to the mean wheel angle with τ_θ = τ_l + τ_r, so
each wheel carries half; docs/architecture.md). Defaults k = 2, margin = 10 %.

The verdict shown with it: :func:`~hfmcd.control.metrics.assist_metrics` at the estimate
(K', τ_b', τ_l, τ_h, jerk peak, stopping-force ratio and the bound (5.15)), the same at the
lower corner of the confidence box (the real plant could be that light), and
:func:`~hfmcd.control.metrics.robust_stability` of the third-order loop with the
observer filter over the whole box J ∈ Ĵ ± kσ_J, B ∈ B̂ ± kσ_B (per wheel). The proposal is
``stable`` only if all three say so.

The yaw model is proposed at its estimate: the lateral force type's observer loop,
τ_s J s² + (τ_s B + J_n) s + B_n, is stable for any positive nominal values, so no side
of the estimate is safer; its best value is what makes it reject best.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from hfmcd.commissioning.regression import AxisFit
from hfmcd.control.metrics import AssistMetrics, RobustStability, assist_metrics, robust_stability
from hfmcd.errors import ParameterError
from hfmcd.types import require_positive, require_range

#: The floor of a confidence box's damping (robust_stability needs B > 0), N·m·s/rad.
_B_FLOOR = 1e-3


@dataclass(frozen=True, slots=True)
class ProposalConfig:
    """How far below the estimates the nominal values go, and the assist they are for.

    sigma_factor     k: standard errors below the estimate (2: a 95 % one-sided bound
                     is 1.64 σ; 2 σ leaves room for a heavy-tailed residual)
    margin           fraction below that again, for systematic error (0.10)
    J_M, B_M, A      the sensorless assist's target impedance and gain, per wheel
                     (defaults: the tunables sensorless.J_M, B_M, A)
    dob_cutoff_rad_s the disturbance observer's filter cut-off (observer.dob_cutoff_rad_s)
    """

    sigma_factor: float = 2.0
    margin: float = 0.10
    J_M: float = 1.5
    B_M: float = 0.16
    A: float = 10.0
    dob_cutoff_rad_s: float = 50.0

    def __post_init__(self) -> None:
        require_range("sigma_factor", self.sigma_factor, 0.0, 10.0)
        require_range("margin", self.margin, 0.0, 0.9)
        for name in ("J_M", "B_M", "A", "dob_cutoff_rad_s"):
            require_positive(name, getattr(self, name))


class Proposal(NamedTuple):
    """Proposed parameters and the design metrics they give (per-wheel values, SI).

    parameters   parameter name → value, for the daemon to apply on confirmation
    J_n, B_n     proposed nominal values per wheel (sensorless.J_n, sensorless.B_n)
    J_box, B_box the per-wheel confidence box (low, high) the verdict covers
    metrics      assist_metrics at the estimate with (J_n, B_n)
    worst_case   assist_metrics at the box's lower corner with (J_n, B_n)
    robust       robust_stability over the box, with the observer filter
    stable       metrics.stable and worst_case.stable and robust.stable
    """

    parameters: dict[str, float]
    J_n: float
    B_n: float
    J_box: tuple[float, float]
    B_box: tuple[float, float]
    metrics: AssistMetrics
    worst_case: AssistMetrics
    robust: RobustStability
    stable: bool


def _box(value: float, std: float, k: float) -> tuple[float, float]:
    return value - k * std, value + k * std


def propose(forward: AxisFit, yaw: AxisFit | None, config: ProposalConfig | None = None
            ) -> Proposal:
    """The proposal for the forward (and yaw) estimates; see the module docstring.

    Raises ParameterError when an estimate is not physical (Ĵ − kσ_J ≤ 0, B̂ < 0): the
    identification refuses such data rather than propose from it.
    """
    c = ProposalConfig() if config is None else config
    k, m = c.sigma_factor, c.margin
    J_lo, J_hi = _box(forward.J, forward.J_std, k)
    B_lo, B_hi = _box(forward.B, forward.B_std, k)
    if not (math.isfinite(J_lo) and J_lo > 0.0):
        raise ParameterError("J_theta", forward.J,
                             f"estimate − {k:g}σ = {J_lo:.4g} kg·m² must be > 0")
    if not (math.isfinite(forward.B) and forward.B >= 0.0 and math.isfinite(B_hi)):
        raise ParameterError("B_theta", forward.B, "estimate must be a finite number >= 0")
    J_n = (1.0 - m) * J_lo / 2.0
    B_n = max(0.0, (1.0 - m) * B_lo / 2.0)
    J_box = (J_lo / 2.0, J_hi / 2.0)
    B_box = (max(B_lo, _B_FLOOR) / 2.0, max(B_hi, _B_FLOOR) / 2.0)
    design = (c.J_M, c.B_M, c.A)
    at_estimate = assist_metrics(forward.J / 2.0, max(forward.B, _B_FLOOR) / 2.0, *design,
                                 J_n=J_n, B_n=B_n)
    worst = assist_metrics(J_box[0], B_box[0], *design, J_n=J_n, B_n=B_n)
    robust = robust_stability(J_box, B_box, *design, J_n, B_n, c.dob_cutoff_rad_s)
    params = {
        "chair.J_theta": forward.J,
        "chair.B_theta": forward.B,
        "sensorless.J_n": J_n,
        "sensorless.B_n": B_n,
    }
    if yaw is not None:
        if not (math.isfinite(yaw.J) and yaw.J > 0.0 and math.isfinite(yaw.B) and yaw.B >= 0.0):
            raise ParameterError("J_yaw", (yaw.J, yaw.B), "estimates must be finite, J > 0, B >= 0")
        params["chair.J_yaw"] = yaw.J
        params["chair.B_yaw"] = yaw.B
    return Proposal(params, J_n, B_n, J_box, B_box, at_estimate, worst, robust,
                    at_estimate.stable and worst.stable and robust.stable)
