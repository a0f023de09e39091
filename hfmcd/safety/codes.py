"""Ranked actions and fault codes of the safety state machine (DESIGN.md section 6).

``Action`` is ranked like PX4's failsafe actions (``FailsafeBase::Action``): the most
severe requested action wins. ``FaultCode`` values fit the 8-bit
``DaemonStatus_FaultCode`` signal of the DBC; 0 means no fault. Codes are grouped by
subsystem in blocks of eight so that a reader of a raw bus log can place an unknown code.
"""

from __future__ import annotations

from enum import IntEnum

from hfmcd.types import NodeId, SafetyState


class Action(IntEnum):
    """What an interlock asks for, least to most severe. Larger wins.

    ========== ===================================================================
    NONE       nothing
    WARN       listed in ``active_faults``; no effect on torque
    DERATE     DEGRADED: the assist scale is capped below 1
    SAFE_STOP  the assist ramps to zero, motors damp, then STANDBY (or FAULT when
               the interlock latches); an ``immediate`` row skips the ramp: torque
               zero and motors damping in the period it trips
    FAULT      torque zero at once, motors damping (disabled only when the motor
               path itself failed), latched until reset
    ESTOP      as FAULT, for an immediate hazard to the rider (tip-over zone)
    ========== ===================================================================
    """

    NONE = 0
    WARN = 1
    DERATE = 2
    SAFE_STOP = 3
    FAULT = 4
    ESTOP = 5


# The state an action drives the machine to (NONE/WARN leave ACTIVE as it is).
ACTION_STATE = {
    Action.NONE: SafetyState.ACTIVE,
    Action.WARN: SafetyState.ACTIVE,
    Action.DERATE: SafetyState.DEGRADED,
    Action.SAFE_STOP: SafetyState.SAFE_STOP,
    Action.FAULT: SafetyState.FAULT,
    Action.ESTOP: SafetyState.ESTOP,
}


class FaultCode(IntEnum):
    """Why the safety state machine acts; the value goes on the bus (8 bits, 0 = none)."""

    NONE = 0x00
    # 0x08..: operator requests
    OPERATOR_STOP = 0x08
    ASSIST_OFF = 0x09
    # 0x10 + NodeId: no valid sample for stale_periods
    STALE_MOTOR_L = 0x10
    STALE_MOTOR_R = 0x11
    STALE_RIM_L = 0x12
    STALE_RIM_R = 0x13
    STALE_IMU = 0x14
    # 0x18 + NodeId: too many rejected frames (CRC, counter, length, range)
    REJECTED_MOTOR_L = 0x18
    REJECTED_MOTOR_R = 0x19
    REJECTED_RIM_L = 0x1A
    REJECTED_RIM_R = 0x1B
    REJECTED_IMU = 0x1C
    # 0x20..: motor nodes (left, right)
    MOTOR_L_LOST = 0x20
    MOTOR_R_LOST = 0x21
    MOTOR_L_HEALTH_LOST = 0x22
    MOTOR_R_HEALTH_LOST = 0x23
    MOTOR_L_FAULT = 0x24
    MOTOR_R_FAULT = 0x25
    MOTOR_L_TIMEOUT = 0x26
    MOTOR_R_TIMEOUT = 0x27
    MOTOR_L_TEMP_HIGH = 0x28
    MOTOR_R_TEMP_HIGH = 0x29
    MOTOR_L_TEMP_CRITICAL = 0x2A
    MOTOR_R_TEMP_CRITICAL = 0x2B
    # 0x30..: supply
    VOLTAGE_LOW = 0x30
    VOLTAGE_CRITICAL = 0x31
    # 0x38..: CAN bus
    BUS_ERROR_PASSIVE = 0x38
    BUS_OFF = 0x39
    # 0x40..: loop timing
    LOOP_OVERRUN = 0x40
    LOOP_OVERRUN_FAULT = 0x41
    # 0x48..: motion
    OVERSPEED = 0x48
    OVERSPEED_DOWNHILL = 0x49
    TIP_OVER = 0x4A
    # 0x50..: plausibility
    RIM_DISAGREE = 0x50
    TORQUE_LIMITED = 0x51
    INPUT_INVALID = 0x52
    RIM_NOT_NEUTRAL = 0x53
    ESTIMATE_IMPLAUSIBLE = 0x54


FAULT_CODE_BITS = 8  # width of DaemonStatus_FaultCode

STALE_CODES = tuple(FaultCode(0x10 + n) for n in NodeId)
REJECTED_CODES = tuple(FaultCode(0x18 + n) for n in NodeId)
