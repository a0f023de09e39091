"""What the safety state machine decides in one control period."""

from __future__ import annotations

from typing import NamedTuple

from hfmcd.safety.codes import Action, FaultCode
from hfmcd.types import MotorMode, SafetyState


class Fault(NamedTuple):
    """One active interlock: its code, the action it asks for and why.

    ``latched``: it stays until an operator reset at standstill, even once its cause is
    gone (the reason then ends in ``[cause gone]``).
    """

    code: FaultCode
    action: Action
    reason: str
    latched: bool = False


class SafetyDecision(NamedTuple):
    """Output of :meth:`SafetyMonitor.update`.

    ``assist_scale`` (0..1) multiplies the controllers' torque before the torque / rate
    limiter, which the core applies last: 1 in ACTIVE, the lowest derate in DEGRADED
    (rising again at most 1/scale_rise_s per second), ramping to 0 in SAFE_STOP, 0 in
    STANDBY, FAULT and ESTOP. ``motor_mode`` goes into both torque commands: TORQUE in
    ACTIVE and DEGRADED, in SAFE_STOP TORQUE while the assist ramps out and then DAMPING
    (DAMPING at once, scale 0, while an ``immediate`` row such as ESTIMATE_IMPLAUSIBLE is
    active), DISABLED in STANDBY, FAULT and ESTOP, and
    CLEAR_FAULT on the periods after an accepted reset (``requests_clear_fault``).
    ``active_faults`` lists every active interlock, most severe first; ``fault_code`` is
    the first one's code (or the cause of a stop still running), for DaemonStatus.
    ``reason`` is one line naming the interlock and the value that tripped it.

    A NamedTuple rather than a frozen dataclass: built every period, and a third as costly.
    """

    state: SafetyState
    assist_scale: float
    motor_mode: MotorMode
    active_faults: tuple[Fault, ...]
    reason: str
    transition: bool
    requests_clear_fault: bool
    fault_code: FaultCode = FaultCode.NONE
