"""Commissioning (L1, pure): calibrate the sensors, identify the rider-plus-chair model.

Each is a session: a state machine fed one TickInput per control period (plus the
core's estimate where it needs one) that ends in a result or a refusal with a reason.
The daemon runs them and applies a result only on the operator's confirmation.

- :mod:`.calibration` -- gyro biases, IMU mounting pitch, accelerometer z offset, rim
  zeros, at rest (optionally with a 180° heading reversal to tell slope from mount).
- :mod:`.balance` -- the centre-of-gravity angle φ0 of (4.5), from a held wheelie.
- :mod:`.identification` -- J, B of the forward and yaw models by a bounded motor
  excitation; :mod:`.regression` its filtered least squares, :mod:`.proposal` the
  nominal values on the stable side of (5.15) with the design metrics.
- :mod:`.session` -- states, refusal codes, windows, measured values.
- :mod:`.simulate` -- running a session against the simulator (tests, figures).

See docs/commissioning.md.
"""

from hfmcd.commissioning.balance import BalanceConfig, BalanceResult, BalanceSession, BalanceStatus
from hfmcd.commissioning.calibration import (
    CalibrationConfig,
    CalibrationResult,
    CalibrationSession,
    CalibrationStatus,
)
from hfmcd.commissioning.identification import (
    AxisEstimate,
    IdentificationConfig,
    IdentificationResult,
    IdentificationSession,
    IdentificationStatus,
    safety_event_reason,
)
from hfmcd.commissioning.proposal import Proposal, ProposalConfig, propose
from hfmcd.commissioning.regression import AxisFit, FitError, fit_axis
from hfmcd.commissioning.session import (
    Measured,
    Refusal,
    RefusalCode,
    SessionState,
    SessionStatus,
    Window,
)

__all__ = [
    "AxisEstimate",
    "AxisFit",
    "BalanceConfig",
    "BalanceResult",
    "BalanceSession",
    "BalanceStatus",
    "CalibrationConfig",
    "CalibrationResult",
    "CalibrationSession",
    "CalibrationStatus",
    "FitError",
    "IdentificationConfig",
    "IdentificationResult",
    "IdentificationSession",
    "IdentificationStatus",
    "Measured",
    "Proposal",
    "ProposalConfig",
    "Refusal",
    "RefusalCode",
    "SessionState",
    "SessionStatus",
    "Window",
    "fit_axis",
    "propose",
    "safety_event_reason",
]
