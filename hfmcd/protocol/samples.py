"""Typed, immutable samples and commands of the hfmc protocol, in SI units.

One sample type per DBC message family; a sided family (``TorqueCmd_L``/``TorqueCmd_R``)
carries a :class:`Side`. :data:`BINDINGS` ties each field to its DBC signal by name (the
signal is ``<message>_<suffix>``); everything about layout, scaling and identifiers comes from
the DBC, never from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import NamedTuple

from hfmcd.types import AssistMode, MotorMode, MotorState, RxStatus, SafetyState


class Side(IntEnum):
    """Which side of the chair a sided message belongs to (message suffix ``_L``/``_R``)."""

    L = 0
    R = 1


class MotorFault(IntFlag):
    """Bits of ``MotorHealth_*_FaultBits`` (meanings as in the DBC comment of that signal)."""

    OVERCURRENT = 1 << 0
    OVERTEMPERATURE = 1 << 1
    ENCODER = 1 << 2
    UNDERVOLTAGE = 1 << 3
    OVERVOLTAGE = 1 << 4
    HARDWARE = 1 << 5


@dataclass(frozen=True, slots=True)
class Sync:
    """Opens a control period; ``cycle`` counts periods mod 256 and is echoed by the answers."""

    cycle: int


@dataclass(frozen=True, slots=True)
class TorqueCommand:
    """Torque command to one motor: N·m at the wheel, forward positive."""

    side: Side
    torque_nm: float
    mode: MotorMode


@dataclass(frozen=True, slots=True)
class MotorStatus:
    """A motor's answer to SYNC: raw wrapping 16-bit encoder count and measured torque (N·m)."""

    side: Side
    encoder_count: int
    torque_nm: float
    sync_cycle: int


@dataclass(frozen=True, slots=True)
class MotorHealth:
    """A motor node's health, about 10 Hz. ``fault_bits`` are :class:`MotorFault` bits."""

    side: Side
    fault_bits: int
    state: MotorState
    temperature_c: float
    supply_voltage_v: float


@dataclass(frozen=True, slots=True)
class RimTorque:
    """Pushrim torque the rider applies (N·m, forward positive), answering SYNC."""

    side: Side
    torque_nm: float
    sync_cycle: int


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Chassis rates (rad/s; pitch nose-up positive, yaw left positive) and accelerations
    (m/s², x forward, z up, gravity included), answering SYNC."""

    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    accel_x_m_s2: float
    accel_z_m_s2: float
    sync_cycle: int


@dataclass(frozen=True, slots=True)
class DaemonStatus:
    """The daemon's safety state, active fault code (0 = none) and assist mode."""

    state: SafetyState
    fault_code: int
    assist_mode: AssistMode


Sample = Sync | TorqueCommand | MotorStatus | MotorHealth | RimTorque | ImuSample | DaemonStatus


class Frame(NamedTuple):
    """A CAN frame as the codec sees it: 11-bit identifier and payload."""

    arbitration_id: int
    data: bytes


class Decoded(NamedTuple):
    """Result of :meth:`hfmcd.protocol.Codec.decode`. Only ``status == RxStatus.OK`` carries
    a sample; ``detail`` names the message and what was wrong ("" when OK)."""

    status: RxStatus
    sample: Sample | None
    name: str | None
    detail: str


class Field(NamedTuple):
    """A sample field and the DBC signal suffix it comes from; ``enum`` for VAL_ signals."""

    field: str
    suffix: str
    enum: type[IntEnum] | None = None


class Binding(NamedTuple):
    """Which DBC message(s) a sample type maps to.

    ``message`` is the message name, or the stem of ``<stem>_L``/``<stem>_R`` when ``sided``.
    Every signal of the message other than the E2E ``_CRC`` and ``_Counter`` must be bound.
    """

    sample_type: type
    message: str
    sided: bool
    fields: tuple[Field, ...]


BINDINGS: tuple[Binding, ...] = (
    Binding(Sync, "SYNC", False, (Field("cycle", "Cycle"),)),
    Binding(TorqueCommand, "TorqueCmd", True, (
        Field("torque_nm", "Torque"), Field("mode", "Mode", MotorMode))),
    Binding(MotorStatus, "MotorStatus", True, (
        Field("encoder_count", "EncoderCount"), Field("torque_nm", "Torque"),
        Field("sync_cycle", "SyncCycle"))),
    Binding(MotorHealth, "MotorHealth", True, (
        Field("fault_bits", "FaultBits"), Field("state", "State", MotorState),
        Field("temperature_c", "Temperature"), Field("supply_voltage_v", "SupplyVoltage"))),
    Binding(RimTorque, "RimTorque", True, (
        Field("torque_nm", "Torque"), Field("sync_cycle", "SyncCycle"))),
    Binding(ImuSample, "IMU_Data", False, (
        Field("pitch_rate_rad_s", "PitchRate"), Field("yaw_rate_rad_s", "YawRate"),
        Field("accel_x_m_s2", "AccelX"), Field("accel_z_m_s2", "AccelZ"),
        Field("sync_cycle", "SyncCycle"))),
    Binding(DaemonStatus, "DaemonStatus", False, (
        Field("state", "State", SafetyState), Field("fault_code", "FaultCode"),
        Field("assist_mode", "AssistMode", AssistMode))),
)

# E2E roles are recognised by signal name suffix (DBC comment; docs/protocol.md).
CRC_SUFFIX = "CRC"
COUNTER_SUFFIX = "Counter"
