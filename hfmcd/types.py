"""Types shared by every layer (L0): enums, the nominal chair model, the tick input.

Conventions (DESIGN.md section 1): SI units; forward positive; pitch φ positive nose-up;
lateral quantities are right minus left; heading ψ positive to the left,
ψ = r (θ_r − θ_l) / track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import NamedTuple

from hfmcd.errors import ParameterError

GRAVITY_M_S2 = 9.80665


class NodeId(IntEnum):
    """The CAN nodes the daemon depends on (DESIGN.md section 2)."""

    MOTOR_L = 0
    MOTOR_R = 1
    RIM_L = 2
    RIM_R = 3
    IMU = 4


NODE_COUNT = len(NodeId)


class RxStatus(IntEnum):
    """Receive status of one protected frame (AUTOSAR E2E profile 1 in spirit).

    Only OK delivers a sample; every other status is as good as a missing sample.
    """

    OK = 0
    REPEATED = 1          # counter did not advance (delta 0)
    WRONG_SEQUENCE = 2    # counter advanced by more than MaxDelta
    CRC_ERROR = 3
    WRONG_LENGTH = 4      # DLC differs from the DBC
    OUT_OF_RANGE = 5      # a signal decoded outside its DBC minimum/maximum
    UNKNOWN_ID = 6        # identifier not in the protocol (counted, ignored)


class BusState(IntEnum):
    """CAN controller error state, from error frames (ISO 11898-1 fault confinement)."""

    ERROR_ACTIVE = 0
    ERROR_PASSIVE = 1
    BUS_OFF = 2


class MotorMode(IntEnum):
    """Mode field of the motor torque command (dbc/hfmc.dbc, TorqueCmd_*_Mode)."""

    DISABLED = 0
    TORQUE = 1
    DAMPING = 2
    CLEAR_FAULT = 3


class MotorState(IntEnum):
    """State reported by a motor node in its health frame."""

    DISABLED = 0
    RUNNING = 1
    DAMPING = 2
    TIMEOUT_LATCHED = 3   # command watchdog expired; needs CLEAR_FAULT
    FAULT = 4


class SafetyState(IntEnum):
    """States of the safety state machine (DESIGN.md section 6), ordered by severity."""

    STANDBY = 0
    ACTIVE = 1
    DEGRADED = 2
    SAFE_STOP = 3
    FAULT = 4
    ESTOP = 5


class AssistMode(IntEnum):
    """Which assist the rider has selected."""

    OFF = 0            # no assist: torque zero, motors free
    CONVENTIONAL = 1   # rim-sensor feedforward α/(τs+1), (4.2)–(4.4)
    SENSORLESS = 2     # torque-sensorless power assist, (5.2), fig. 5.7
    ONE_HAND = 3       # one-hand propulsion, ch. 6


@dataclass(frozen=True, slots=True)
class ChairModel:
    """Nominal rigid-body model of rider plus chair (JW-II class), in SI units.

    The forward model (3.7) is referred to the mean wheel angle θ = (θ_l + θ_r)/2 with
    τ_θ = τ_l + τ_r the sum of both wheels' torques, so one wheel carries J_theta/2 and
    B_theta/2 when the chair runs straight. The yaw model is referred to the wheel-angle
    difference: with Δτ = τ_r − τ_l, J_yaw (θ̈_r − θ̈_l) + B_yaw (θ̇_r − θ̇_l) = Δτ + d_lat.

    Defaults: 100 kg rider plus chair (:attr:`mass_kg`), 0.30 m wheels, 0.56 m track.
    """

    wheel_radius_m: float = 0.30
    track_m: float = 0.56
    J_theta: float = 9.2        # kg·m², (M+m) r² + wheel inertia, referred to θ
    B_theta: float = 1.0        # N·m·s/rad, viscous rolling loss referred to θ
    J_yaw: float = 4.29         # kg·m², referred to θ_r − θ_l
    B_yaw: float = 1.0          # N·m·s/rad
    J_phi: float = 25.4         # kg·m², body pitch about the axle (3.8)
    B_phi: float = 5.0          # N·m·s/rad
    # (4.5): body pitch at which the centre of gravity of rider plus chair stands above the
    # axle (the balance point of a wheelie); at rest on the casters (φ = 0) the CoG lies ahead.
    phi0_rad: float = 0.20
    encoder_counts_per_rev: int = 4096
    # both drive wheels' own inertia about the axle: J_theta = (M+m) r² + this
    wheel_inertia_kg_m2: float = 0.20

    def __post_init__(self) -> None:
        for name in ("wheel_radius_m", "track_m", "J_theta", "J_yaw", "J_phi"):
            require_positive(name, getattr(self, name))
        for name in ("B_theta", "B_yaw", "B_phi"):
            require_range(name, getattr(self, name), 0.0, math.inf)
        if self.encoder_counts_per_rev < 1:
            raise ParameterError("encoder_counts_per_rev", self.encoder_counts_per_rev, "must be >= 1")
        if not (0.0 <= self.wheel_inertia_kg_m2 < self.J_theta):
            raise ParameterError("wheel_inertia_kg_m2", self.wheel_inertia_kg_m2,
                                 f"must be in [0, J_theta = {self.J_theta:g}) kg·m²")

    @property
    def mass_kg(self) -> float:
        """M + m, rider plus chair, from J_theta = (M+m) r² + wheel inertia (kg)."""
        return (self.J_theta - self.wheel_inertia_kg_m2) / self.wheel_radius_m ** 2


def require_positive(name: str, value: float) -> None:
    """Raise ParameterError unless value is a finite number > 0."""
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ParameterError(name, value, "must be a finite number > 0")


def require_range(name: str, value: float, lo: float, hi: float, unit: str = "") -> None:
    """Raise ParameterError unless lo <= value <= hi (value finite unless hi is inf)."""
    ok = isinstance(value, (int, float)) and not math.isnan(value) and lo <= value <= hi
    if not ok:
        u = f" {unit}" if unit else ""
        raise ParameterError(name, value, f"must be in [{lo}, {hi}]{u}")


@dataclass(frozen=True, slots=True)
class OperatorRequest:
    """What the operator asked for this tick (CLI or control socket), latched by the runtime."""

    assist_mode: AssistMode = AssistMode.OFF
    reset: bool = False      # clear a latched FAULT (honoured only at standstill)
    stop: bool = False       # controlled stop: SAFE_STOP, then STANDBY


@dataclass(frozen=True, slots=True)
class TickInput:
    """Everything the pure core sees in one control period.

    Built by the runtime from the frames that answered this period's SYNC and recorded on
    `/tick`, so that replay feeds the core exactly what it saw. Values of a node whose
    ``valid`` flag is False are the last valid ones (or zero) and must not be trusted.

    Per-node tuples are indexed by :class:`NodeId`.
    """

    tick: int
    encoder_count_l: int = 0          # raw wrapping count of the left motor's encoder
    encoder_count_r: int = 0
    motor_torque_l_nm: float = 0.0    # torque the motor node measured (from its current)
    motor_torque_r_nm: float = 0.0
    rim_torque_l_nm: float = 0.0      # pushrim torsion sensor, forward positive
    rim_torque_r_nm: float = 0.0
    pitch_rate_rad_s: float = 0.0     # gyro, nose-up positive
    yaw_rate_rad_s: float = 0.0       # gyro, to the left positive
    accel_x_m_s2: float = 0.0         # forward
    accel_z_m_s2: float = 0.0         # up
    valid: tuple[bool, ...] = (False,) * NODE_COUNT      # a good sample this period
    rejected: tuple[int, ...] = (0,) * NODE_COUNT        # frames rejected this period
    # health, about 10 Hz; health_valid says a health frame is fresh (within its timeout)
    motor_fault_bits: tuple[int, int] = (0, 0)
    motor_state: tuple[MotorState, MotorState] = (MotorState.DISABLED, MotorState.DISABLED)
    motor_temp_c: tuple[float, float] = (25.0, 25.0)
    supply_voltage_v: float = 24.0
    health_valid: tuple[bool, bool] = (False, False)
    bus_state: BusState = BusState.ERROR_ACTIVE
    consecutive_overruns: int = 0
    request: OperatorRequest = field(default_factory=OperatorRequest)


class RimWitnessOutput(NamedTuple):
    """What the rim witness (:mod:`hfmcd.estimation.rim_witness`) says each period; the
    rim-disagreement interlock reads it (N·m, kg)."""

    expected_l_nm: float        # what the witness expects the rim sensor to read
    expected_r_nm: float
    error_l_nm: float           # τ_rim − expected, low-passed over error_time_s
    error_r_nm: float
    tol_l_nm: float
    tol_r_nm: float
    level: float                # max(S_l, S_r) / budget: trips at 1
    assist_l_nm: float          # the rim torque the assist may act on
    assist_r_nm: float
    mass_offset_kg: float       # ΔM̂
    suspect: bool               # a rate beyond a hand's was seen lately
