"""From the frames of one period to the core's TickInput (the loop's *read* half).

A sample counts as valid for this period only if its E2E check passed (RxStatus.OK) and it
answers the SYNC the loop sent last period (its ``sync_cycle`` echo matches): a late answer
to an older SYNC is as good as a missing one. Every rejected frame is counted against its
node, and against its message and status in the codec's counters.

Health frames (about 10 Hz) stay valid for ``health_timeout_ns`` after they arrive.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hfmcd.protocol import Codec, ImuSample, MotorHealth, MotorStatus, RimTorque, Side
from hfmcd.types import (
    NODE_COUNT,
    BusState,
    MotorState,
    NodeId,
    OperatorRequest,
    RxStatus,
    TickInput,
)

# message name -> the node whose freshness it decides (health frames are tracked apart)
_NODE_OF = {
    "MotorStatus_L": NodeId.MOTOR_L, "MotorStatus_R": NodeId.MOTOR_R,
    "MotorHealth_L": NodeId.MOTOR_L, "MotorHealth_R": NodeId.MOTOR_R,
    "RimTorque_L": NodeId.RIM_L, "RimTorque_R": NodeId.RIM_R,
    "IMU_Data": NodeId.IMU,
}


@dataclass
class RxCounts:
    """Receive counters since start (what `hfmcd status` shows per node)."""

    frames: int = 0
    unknown_id: int = 0
    late: int = 0                      # OK samples answering an older SYNC
    rejected_by_node: list[int] = field(default_factory=lambda: [0] * NODE_COUNT)
    valid_by_node: list[int] = field(default_factory=lambda: [0] * NODE_COUNT)
    last_reject: str = ""


class TickBuilder:
    """Collects one period's decoded frames; ``build`` makes the TickInput and resets."""

    def __init__(self, codec: Codec, health_timeout_ns: int) -> None:
        self.codec = codec
        self.health_timeout_ns = health_timeout_ns
        self.counts = RxCounts()
        # last valid values (held when a node is missing: the core ignores them then)
        self._enc = [0, 0]
        self._motor_tq = [0.0, 0.0]
        self._rim = [0.0, 0.0]
        self._imu = (0.0, 0.0, 0.0, 0.0)
        self._health: list[MotorHealth | None] = [None, None]
        self._health_t = [0, 0]
        self._begin()

    def _begin(self) -> None:
        self._valid = [False] * NODE_COUNT
        self._rejected = [0] * NODE_COUNT

    def add(self, t_ns: int, arbitration_id: int, data: bytes, expected_cycle: int) -> RxStatus:
        """Decode one received frame and fold it into this period. Returns its status."""
        c = self.counts
        c.frames += 1
        d = self.codec.decode(arbitration_id, data)
        if d.status is not RxStatus.OK:
            if d.status is RxStatus.UNKNOWN_ID:
                c.unknown_id += 1
            else:
                node = _NODE_OF.get(d.name or "")
                if node is not None:
                    self._rejected[node] += 1
                    c.rejected_by_node[node] += 1
                c.last_reject = d.detail
            return d.status
        s = d.sample
        if isinstance(s, MotorHealth):
            self._health[s.side] = s
            self._health_t[s.side] = t_ns
            return d.status
        if getattr(s, "sync_cycle", expected_cycle) != expected_cycle:
            c.late += 1
            return d.status
        if isinstance(s, MotorStatus):
            i = int(s.side)
            self._enc[i] = s.encoder_count
            self._motor_tq[i] = s.torque_nm
            node = NodeId.MOTOR_L if s.side == Side.L else NodeId.MOTOR_R
        elif isinstance(s, RimTorque):
            i = int(s.side)
            self._rim[i] = s.torque_nm
            node = NodeId.RIM_L if s.side == Side.L else NodeId.RIM_R
        elif isinstance(s, ImuSample):
            self._imu = (s.pitch_rate_rad_s, s.yaw_rate_rad_s, s.accel_x_m_s2, s.accel_z_m_s2)
            node = NodeId.IMU
        else:
            return d.status
        self._valid[node] = True
        c.valid_by_node[node] += 1
        return d.status

    def build(self, tick: int, now_ns: int, bus_state: BusState, consecutive_overruns: int,
              request: OperatorRequest) -> TickInput:
        hv = tuple(h is not None and now_ns - self._health_t[i] <= self.health_timeout_ns
                   for i, h in enumerate(self._health))
        h_l, h_r = self._health
        volts = [h.supply_voltage_v for h, ok in zip(self._health, hv) if ok and h is not None]
        ti = TickInput(
            tick=tick,
            encoder_count_l=self._enc[0], encoder_count_r=self._enc[1],
            motor_torque_l_nm=self._motor_tq[0], motor_torque_r_nm=self._motor_tq[1],
            rim_torque_l_nm=self._rim[0], rim_torque_r_nm=self._rim[1],
            pitch_rate_rad_s=self._imu[0], yaw_rate_rad_s=self._imu[1],
            accel_x_m_s2=self._imu[2], accel_z_m_s2=self._imu[3],
            valid=tuple(self._valid), rejected=tuple(self._rejected),
            motor_fault_bits=(h_l.fault_bits if h_l else 0, h_r.fault_bits if h_r else 0),
            motor_state=(h_l.state if h_l else MotorState.DISABLED, h_r.state if h_r else MotorState.DISABLED),
            motor_temp_c=(h_l.temperature_c if h_l else 25.0, h_r.temperature_c if h_r else 25.0),
            supply_voltage_v=min(volts) if volts else 0.0,
            health_valid=hv,  # type: ignore[arg-type]
            bus_state=bus_state,
            consecutive_overruns=consecutive_overruns,
            request=request,
        )
        self._begin()
        return ti
