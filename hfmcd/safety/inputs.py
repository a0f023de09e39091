"""What the safety state machine sees in one control period.

The core builds a :class:`SafetyInputs` each tick from the :class:`~hfmcd.types.TickInput`
and the observer's estimate (:meth:`SafetyInputs.from_tick`). Per-node tuples are indexed
by :class:`~hfmcd.types.NodeId`; per-motor pairs are (left, right).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hfmcd.errors import ParameterError
from hfmcd.types import RimWitnessOutput
from hfmcd.types import NODE_COUNT, BusState, MotorState, OperatorRequest, TickInput

NEVER_SEEN = 1_000_000  # ticks_since_valid of a node that never sent a valid sample


@dataclass(frozen=True, slots=True)
class SafetyInputs:
    """Inputs of :meth:`SafetyMonitor.update`, one control period.

    Node freshness and rejection
        ``ticks_since_valid[n]``: control periods since node n last delivered a valid
        sample (0: a valid sample this period; :data:`NEVER_SEEN` before the first).
        ``rejected[n]``: frames of node n rejected this period (CRC, counter, length,
        range; see :class:`~hfmcd.types.RxStatus`).
    Motor health (about 10 Hz; the last values, trusted only where ``motor_health_valid``)
        ``motor_fault_bits`` (node bit field, 0 = none), ``motor_state``,
        ``motor_temp_c`` [°C].
    Supply and bus
        ``supply_voltage_v`` [V], ``bus_state``, ``consecutive_overruns`` [periods].
    Estimate (observer, chapter 3)
        ``speed_m_s``: forward speed v̂ = r·θ̇̂ [m/s]; ``pitch_rad``: φ̂, nose-up positive
        [rad]; ``pitch_rate_rad_s``: φ̇ [rad/s]; ``slope_rad``: ground slope under the chair,
        positive when the chair faces uphill [rad] (§3.4.4: φ̂ when d̂_θ is steady);
        ``rider_torque_est_nm``: the observer's estimate of the rider's torque, both wheels
        together, gravity removed as in (5.16)–(5.17) [N·m]; ``rider_torque_est_l_nm``,
        ``rider_torque_est_r_nm``: the same per wheel, each wheel's reaction torque observer
        d̂_l, d̂_r (figs. 5.6/5.7) with half the slope's gravity removed, so that they sum to
        ``rider_torque_est_nm`` [N·m]. None: the caller has no per-wheel estimate, and only
        the sum is cross-checked (a rim stuck while the other pushes may then go unseen).
    Rim sensors
        ``rim_torque_l_nm``, ``rim_torque_r_nm``: pushrim torques, forward positive [N·m].
    Operator and limiter
        ``request``: assist mode, reset, stop; ``torque_limited``: the torque / rate limiter
        clipped a command last period.
    """

    ticks_since_valid: tuple[int, ...] = (NEVER_SEEN,) * NODE_COUNT
    rejected: tuple[int, ...] = (0,) * NODE_COUNT
    motor_health_valid: tuple[bool, bool] = (False, False)
    motor_fault_bits: tuple[int, int] = (0, 0)
    motor_state: tuple[MotorState, MotorState] = (MotorState.DISABLED, MotorState.DISABLED)
    motor_temp_c: tuple[float, float] = (25.0, 25.0)
    supply_voltage_v: float = 24.0
    bus_state: BusState = BusState.ERROR_ACTIVE
    consecutive_overruns: int = 0
    speed_m_s: float = 0.0
    pitch_rad: float = 0.0
    pitch_rate_rad_s: float = 0.0
    slope_rad: float = 0.0
    rider_torque_est_nm: float = 0.0
    rider_torque_est_l_nm: float | None = None
    rider_torque_est_r_nm: float | None = None
    rim_torque_l_nm: float = 0.0
    rim_torque_r_nm: float = 0.0
    request: OperatorRequest = field(default_factory=OperatorRequest)
    torque_limited: bool = False
    rim_witness: RimWitnessOutput | None = None

    def __post_init__(self) -> None:
        # Shape errors are programming errors: fail loudly, naming the field.
        for name in ("ticks_since_valid", "rejected"):
            if len(getattr(self, name)) != NODE_COUNT:
                raise ParameterError(name, getattr(self, name), f"must have {NODE_COUNT} entries (one per NodeId)")
        for name in ("motor_health_valid", "motor_fault_bits", "motor_state", "motor_temp_c"):
            if len(getattr(self, name)) != 2:
                raise ParameterError(name, getattr(self, name), "must have 2 entries (left, right)")

    @classmethod
    def from_tick(
        cls,
        tick_input: TickInput,
        ticks_since_valid: tuple[int, ...],
        *,
        speed_m_s: float,
        pitch_rad: float,
        pitch_rate_rad_s: float,
        slope_rad: float,
        rider_torque_est_nm: float,
        torque_limited: bool,
        rider_torque_est_lr_nm: tuple[float, float] | None = None,
        rim_witness: RimWitnessOutput | None = None,
    ) -> SafetyInputs:
        """Build the inputs from this period's TickInput and the observer's estimate.

        ``rider_torque_est_lr_nm``: (left, right) rider torque per wheel, gravity removed
        (see the class docstring). ``rim_witness``: this period's output of the rim
        witness (:mod:`hfmcd.estimation.rim_witness`), which the rim-disagreement row reads.
        """
        est_l, est_r = rider_torque_est_lr_nm if rider_torque_est_lr_nm is not None else (None, None)
        t = tick_input
        return cls(
            ticks_since_valid=ticks_since_valid,
            rejected=t.rejected,
            motor_health_valid=t.health_valid,
            motor_fault_bits=t.motor_fault_bits,
            motor_state=t.motor_state,
            motor_temp_c=t.motor_temp_c,
            supply_voltage_v=t.supply_voltage_v,
            bus_state=t.bus_state,
            consecutive_overruns=t.consecutive_overruns,
            speed_m_s=speed_m_s,
            pitch_rad=pitch_rad,
            pitch_rate_rad_s=pitch_rate_rad_s,
            slope_rad=slope_rad,
            rider_torque_est_nm=rider_torque_est_nm,
            rider_torque_est_l_nm=est_l,
            rider_torque_est_r_nm=est_r,
            rim_torque_l_nm=t.rim_torque_l_nm,
            rim_torque_r_nm=t.rim_torque_r_nm,
            request=t.request,
            torque_limited=torque_limited,
            rim_witness=rim_witness,
        )


def advance_staleness(previous: tuple[int, ...], valid: tuple[bool, ...]) -> tuple[int, ...]:
    """Next ``ticks_since_valid``: 0 where a valid sample came, else one more (saturating).

    Start from ``(NEVER_SEEN,) * NODE_COUNT``.
    """
    return tuple(0 if ok else min(n + 1, NEVER_SEEN) for n, ok in zip(previous, valid, strict=True))
