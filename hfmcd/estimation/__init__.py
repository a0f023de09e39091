"""Estimation (L1, pure): what the chair is doing, from its sensors.

- :mod:`.operational_observer` -- chapter 3's operational state observer (steady-state
  Kalman filter over encoder, gyro and accelerometer), state (3.9).
- :mod:`.speed_observer` -- appendix B's instantaneous speed observer for a coarse
  encoder, with the latched predicted error, one per wheel.
- :mod:`.disturbance_observer` -- the reaction torque observer of figs. 5.6/5.7, per wheel.
- :mod:`.situation` -- level / slope / wheelie from (φ̂, d̂_θ), §3.4.4.
- :mod:`.encoder` -- unwrapping the bus's 16-bit counts.
- :mod:`.gyro_bias` -- the pitch gyro's bias, measured at standstill.

Every block follows docs/architecture.md: built once from a validated config, then
``step(state, ...) -> (state, output)`` with plain-float state tuples.
"""

from hfmcd.estimation.disturbance_observer import DisturbanceObserver, DisturbanceObserverState
from hfmcd.estimation.encoder import (
    ENCODER_MODULUS,
    EncoderUnwrapper,
    EncoderUnwrapperState,
    counts_to_rad,
)
from hfmcd.estimation.gyro_bias import GyroBiasConfig, GyroBiasEstimator, GyroBiasState
from hfmcd.estimation.operational_observer import (
    ObserverConfig,
    ObserverState,
    OperationalEstimate,
    OperationalStateObserver,
    TorqueInput,
)
from hfmcd.estimation.situation import (
    Situation,
    SituationClassifier,
    SituationConfig,
    SituationState,
)
from hfmcd.estimation.speed_observer import (
    InstantaneousSpeedObserver,
    SpeedObserverConfig,
    SpeedObserverState,
)

__all__ = [
    "ENCODER_MODULUS",
    "DisturbanceObserver",
    "DisturbanceObserverState",
    "EncoderUnwrapper",
    "EncoderUnwrapperState",
    "GyroBiasConfig",
    "GyroBiasEstimator",
    "GyroBiasState",
    "InstantaneousSpeedObserver",
    "ObserverConfig",
    "ObserverState",
    "OperationalEstimate",
    "OperationalStateObserver",
    "Situation",
    "SituationClassifier",
    "SituationConfig",
    "SituationState",
    "SpeedObserverConfig",
    "SpeedObserverState",
    "TorqueInput",
    "counts_to_rad",
]
