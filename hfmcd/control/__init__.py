"""Controllers of the pure core (layer L1): discrete blocks built once from continuous designs.

Chapters 2 and 4 and appendix A of the reference (docs/control-ch2-4.md):

- :mod:`~hfmcd.control.discrete` — ``DiscreteTF`` / ``DiscreteSS``: a continuous transfer
  function or state space discretised once (ZOH or Tustin, stated by the caller), stepped in
  plain floats with explicit state; the dt bound every block inherits.
- :mod:`~hfmcd.control.impedance` — the generalised impedance J_d s + B_d + K_d/s on a
  nominal model (2.12)–(2.14): position, velocity and force control and the disturbance
  observer as parameter choices; the wheel/axis split.
- :mod:`~hfmcd.control.feedforward` — conventional assist α/(τs+1) with τ switching (4.2)–(4.4).
- :mod:`~hfmcd.control.tipover` — tip-over protection, the assist ratio of (4.7), guarded.
- :mod:`~hfmcd.control.attenuation` — forward velocity-type disturbance attenuation (4.1).
- :mod:`~hfmcd.control.lateral` — lateral rejection, force type and position type (4.9)–(4.13).
- :mod:`~hfmcd.control.sensorless`, :mod:`~hfmcd.control.metrics`, :mod:`~hfmcd.control.onehand`,
  :mod:`~hfmcd.control.limits` — chapters 5 and 6 (docs/control-ch5-6.md).
- :mod:`~hfmcd.control.fractional` — s^α by broken-line approximation (A.9)–(A.17) and the
  fractional-order impedance.

Every block follows the pattern of docs/architecture.md: an immutable design object built
from a frozen, validated config (``Block(config, dt)``), ``initial_state()``, and
``step(state, ...) -> (state, output)`` with a NamedTuple output that explains the torque.
Two-wheel outputs use τ_l = τ_fwd/2 − τ_lat/2, τ_r = τ_fwd/2 + τ_lat/2.
"""

from hfmcd.control.attenuation import (
    ForwardAttenuation,
    ForwardAttenuationConfig,
    ForwardAttenuationOutput,
)
from hfmcd.control.discrete import (
    DEFAULT_MAX_ROOT_DT,
    METHODS,
    DiscreteSS,
    DiscreteTF,
    check_root_bound,
    first_order_lowpass,
    lead_lag,
)
from hfmcd.control.feedforward import (
    FeedforwardAssist,
    FeedforwardConfig,
    FeedforwardOutput,
    FeedforwardState,
)
from hfmcd.control.fractional import (
    FractionalConfig,
    FractionalImpedance,
    FractionalImpedanceConfig,
    FractionalImpedanceOutput,
    FractionalOperator,
    broken_line_corners,
)
from hfmcd.control.impedance import (
    ImpedanceConfig,
    ImpedanceController,
    ImpedanceOutput,
    ImpedanceState,
    split_to_wheels,
    wheels_to_axes,
)
from hfmcd.control.lateral import (
    LateralForceConfig,
    LateralForceOutput,
    LateralForceType,
    LateralPositionConfig,
    LateralPositionOutput,
    LateralPositionType,
)
from hfmcd.control.tipover import TipOverConfig, TipOverOutput, TipOverProtection

from hfmcd.control.limits import LimiterState, TorqueLimiter
from hfmcd.control.metrics import (
    AssistMetrics,
    RobustStability,
    assist_metrics,
    closed_loop_tf,
    is_stable,
    robust_stability,
    stability_bound,
)
from hfmcd.control.onehand import OneHandConfig, OneHandOutput, OneHandPropulsion, OneHandState
from hfmcd.control.sensorless import (
    SensorlessAssist,
    SensorlessAssistConfig,
    SensorlessOutput,
    SensorlessState,
)

__all__ = [
    "DEFAULT_MAX_ROOT_DT",
    "METHODS",
    "DiscreteSS",
    "DiscreteTF",
    "FeedforwardAssist",
    "FeedforwardConfig",
    "FeedforwardOutput",
    "FeedforwardState",
    "ForwardAttenuation",
    "ForwardAttenuationConfig",
    "ForwardAttenuationOutput",
    "FractionalConfig",
    "FractionalImpedance",
    "FractionalImpedanceConfig",
    "FractionalImpedanceOutput",
    "FractionalOperator",
    "ImpedanceConfig",
    "ImpedanceController",
    "ImpedanceOutput",
    "ImpedanceState",
    "LateralForceConfig",
    "LateralForceOutput",
    "LateralForceType",
    "LateralPositionConfig",
    "LateralPositionOutput",
    "LateralPositionType",
    "TipOverConfig",
    "TipOverOutput",
    "TipOverProtection",
    "broken_line_corners",
    "check_root_bound",
    "first_order_lowpass",
    "lead_lag",
    "split_to_wheels",
    "wheels_to_axes",
    "AssistMetrics",
    "RobustStability",
    "assist_metrics",
    "closed_loop_tf",
    "is_stable",
    "robust_stability",
    "stability_bound",
    "LimiterState",
    "TorqueLimiter",
    "OneHandConfig",
    "OneHandOutput",
    "OneHandPropulsion",
    "OneHandState",
    "SensorlessAssist",
    "SensorlessAssistConfig",
    "SensorlessOutput",
    "SensorlessState",
]
