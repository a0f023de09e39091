"""Simulated CAN nodes of the chair: two motors, two pushrim torque sensors, one IMU.

They speak exactly the DBC (through :class:`hfmcd.protocol.Codec`, one per node, so that each
keeps its own E2E receive state as a real node would) and react to frames the way moteus or
ODrive firmware does, but without doing I/O themselves: ``on_frame(t_ns, id, data)`` and
``poll(t_ns)`` return the frames to send, and the caller moves bytes. So the same nodes run in
tests on a fake clock (compare bytes), in-process on python-can's ``virtual`` bus with a
simulated clock, or against a real bus in real time (:class:`NodeRunner`).

Behaviour (DESIGN.md section 2):

- Every node answers a valid SYNC with its sample, echoing the SYNC cycle: MotorStatus_*
  (encoder count from the source wrapped to 16 bits, measured torque), RimTorque_*, IMU_Data.
  A SYNC that fails to decode is not answered (the node did not get a trigger).
- Motor nodes apply TorqueCmd_* of their own side to the source:
  DISABLED → 0 N·m; TORQUE → the commanded torque, clamped to ±``max_torque_nm``;
  DAMPING → its own speed loop to rest on the wheel speed ω from the source
  (:class:`hfmcd.sim.damping.SpeedHold`: τ = −k_p ω − k_i ∫ω dt, k_p = ``damping_nm_s_rad``,
  k_i = ``hold_nm_rad``), which holds a chair on a ramp without the daemon;
  CLEAR_FAULT → clears a latched timeout or fault, 0 N·m.
- **Command watchdog**: fed only by TorqueCmd frames of the node's own side that pass the
  E2E check (OK). Armed by the first valid command. When ``t − t_last_valid > watchdog_s``
  (default 0.1 s) at a ``poll`` or an incoming frame, the motor drops the commanded torque,
  latches TIMEOUT_LATCHED and damps (the speed loop above): a chair whose daemon stopped
  talking is held, not let go on a slope (docs/protocol.md). Later commands (valid or not)
  do not move it, only CLEAR_FAULT does. The expiry is seen at the first poll after the
  deadline: poll each period and the commanded torque is gone within watchdog_s + one period.
  A hardware fault (FAULT) disables the motor: 0 N·m.
- Motor health (MotorHealth_*) every ``health_period_s`` (0.1 s): state, fault bits (the
  source's bits plus over-temperature, under- and over-voltage from its thresholds),
  temperature, supply voltage. A source fault in :data:`LATCHING_FAULTS` latches FAULT.

Fault injection per node (:class:`FaultInjection`, assign ``node.faults``): silence, stuck
values, CRC corruption, frozen or jumping alive counter, wrong DLC, bias and seeded noise on
named sample fields, and babbling (flooding) at a given rate on its own or a chosen id.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hfmcd.errors import ParameterError, ProtocolError
from hfmcd.sim.damping import DAMPING_KI_NM_RAD, DAMPING_KP_NM_S_RAD, SpeedHold
from hfmcd.protocol import (
    Codec, Frame, ImuSample, MotorFault, MotorHealth, MotorStatus, RimTorque, Side, Sync,
    TorqueCommand,
)
from hfmcd.protocol.dbcfile import read_dbc
from hfmcd.protocol.samples import BINDINGS
from hfmcd.sim.sources import PhysicalSource, SensorValues
from hfmcd.types import MotorMode, MotorState, RxStatus

DEFAULT_WATCHDOG_S = 0.1
HEALTH_PERIOD_S = 0.1
ENCODER_MODULUS = 1 << 16
COUNTER_MODULUS = 16
MAX_BABBLE_BURST = 100_000   # frames one poll may return; bounds memory if polls are rare

# Source faults after which a motor refuses torque until CLEAR_FAULT (and the fault is gone).
LATCHING_FAULTS = MotorFault.OVERCURRENT | MotorFault.ENCODER | MotorFault.HARDWARE


@dataclass(frozen=True)
class FaultInjection:
    """Faults a simulated node shows on the bus. All off by default.

    silent          sends nothing (it still receives: a motor keeps running its watchdog)
    stuck           physical values freeze at their value when the fault is set (the frames
                    stay valid: only plausibility checks can see it)
    corrupt_crc     every frame's CRC byte has a bit flipped (receiver: CRC_ERROR)
    freeze_counter  every frame repeats the previous frame's alive counter (REPEATED)
    counter_jump    the next frame of each message advances its counter by 1 + counter_jump
                    (frames lost; a jump beyond MaxDelta gives WRONG_SEQUENCE), once per setting
    wrong_dlc       frames are cut or zero-padded to this many bytes (WRONG_LENGTH; a value
                    equal to a message's DBC length leaves that message alone)
    bias            {sample field: offset} added to the node's samples, SI units
    noise_std       {sample field: standard deviation} of white Gaussian noise (the node's
                    seeded numpy Generator)
    babble_rate_hz  floods frames at this rate, on top of its normal traffic (use
                    ``hfmcd.bus.line_rate_hz`` for a bus's full rate)
    babble_id       identifier of the flood (None: the node's highest-priority message)
    babble_data     payload of the flood (None: the last frame sent with that id, or 8 zeros)
    """

    silent: bool = False
    stuck: bool = False
    corrupt_crc: bool = False
    freeze_counter: bool = False
    counter_jump: int = 0
    wrong_dlc: int | None = None
    bias: Mapping[str, float] = field(default_factory=dict)
    noise_std: Mapping[str, float] = field(default_factory=dict)
    babble_rate_hz: float = 0.0
    babble_id: int | None = None
    babble_data: bytes | None = None

    def __post_init__(self) -> None:
        if not (isinstance(self.counter_jump, int) and 0 <= self.counter_jump < COUNTER_MODULUS - 1):
            raise ParameterError("counter_jump", self.counter_jump, "must be an integer in [0, 14]")
        if self.wrong_dlc is not None and not (isinstance(self.wrong_dlc, int) and 0 <= self.wrong_dlc <= 8):
            raise ParameterError("wrong_dlc", self.wrong_dlc, "must be None or an integer in [0, 8]")
        for name, table, lo in (("bias", self.bias, -math.inf), ("noise_std", self.noise_std, 0.0)):
            for k, v in table.items():
                if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= lo):
                    raise ParameterError(f"{name}[{k!r}]", v, "must be a finite number"
                                         + (" >= 0" if lo == 0.0 else ""))
        r = self.babble_rate_hz
        if not (isinstance(r, (int, float)) and math.isfinite(r) and 0.0 <= r <= 1e6):
            raise ParameterError("babble_rate_hz", r, "must be in [0, 1e6] Hz")
        if self.babble_id is not None and not (isinstance(self.babble_id, int) and 0 <= self.babble_id <= 0x7FF):
            raise ParameterError("babble_id", self.babble_id, "must be None or an 11-bit identifier")
        if self.babble_data is not None and not (isinstance(self.babble_data, bytes) and len(self.babble_data) <= 8):
            raise ParameterError("babble_data", self.babble_data, "must be None or at most 8 bytes")


NO_FAULTS = FaultInjection()


@dataclass
class NodeStats:
    """What a node did (counters only grow)."""

    received: int = 0                 # frames of identifiers this node receives
    rejected: Counter[str] = field(default_factory=Counter)   # by RxStatus name
    syncs_answered: int = 0
    sent: int = 0                     # normal frames returned (after faults)
    silenced: int = 0                 # frames a silent node did not send
    babbled: int = 0                  # flood frames returned
    encode_errors: int = 0
    last_error: str = ""


class SimNode:
    """Base of the simulated nodes: receive filter, E2E receive, fault pipeline on transmit.

    Subclasses implement :meth:`_answer_sync` and may extend :meth:`_handle`, :meth:`poll`.
    """

    VALUE_FIELDS: frozenset[str] = frozenset()   # sample fields bias/noise may target

    def __init__(self, dbc_node: str, codec: Codec, source: PhysicalSource, *,
                 faults: FaultInjection | None = None, rng: np.random.Generator | None = None) -> None:
        self.name = dbc_node
        self.codec = codec
        self.source = source
        self.rx_ids = codec.ids_received_by(dbc_node)
        self.tx_ids = codec.ids_sent_by(dbc_node)
        self.stats = NodeStats()
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._last_counter: dict[tuple[type, Any], int] = {}
        self._jumped: set[tuple[type, Any]] = set()
        self._saturation: dict[tuple[type, Any], tuple[tuple[str, float, float], ...]] = {}
        self._stuck_values: SensorValues | None = None
        self._last_data: dict[int, bytes] = {}
        self._babble_start_ns: int | None = None
        self._babble_due = 0
        self._faults = NO_FAULTS
        self.faults = faults or NO_FAULTS

    # ------------------------------------------------------------------ faults
    @property
    def faults(self) -> FaultInjection:
        return self._faults

    @faults.setter
    def faults(self, faults: FaultInjection) -> None:
        for name in ("bias", "noise_std"):
            unknown = sorted(set(getattr(faults, name)) - self.VALUE_FIELDS)
            if unknown:
                raise ParameterError(f"{self.name} {name}", unknown,
                                     f"must name fields among {', '.join(sorted(self.VALUE_FIELDS))}")
        old = self._faults
        self._faults = faults
        if not faults.stuck:
            self._stuck_values = None
        if faults.counter_jump and faults != old:
            self._jumped = set()                 # each message jumps once per setting
        if faults.babble_rate_hz != old.babble_rate_hz:
            self._babble_start_ns = None

    def inject(self, **changes: Any) -> FaultInjection:
        """Change some faults (``node.inject(corrupt_crc=True)``); returns the new setting."""
        self.faults = replace(self._faults, **changes)
        return self._faults

    # ------------------------------------------------------------------ receive
    def on_frame(self, t_ns: int, arbitration_id: int, data: bytes) -> list[Frame]:
        """React to one frame seen on the bus at ``t_ns``; returns the frames to send."""
        if arbitration_id not in self.rx_ids:
            return []
        self.stats.received += 1
        self._before_frame(t_ns)
        decoded = self.codec.decode(arbitration_id, data)
        if decoded.status is not RxStatus.OK:
            self.stats.rejected[decoded.status.name] += 1
            return []
        return self._handle(t_ns, decoded.sample)

    def _before_frame(self, t_ns: int) -> None:
        """Hook run before every received frame (the motor checks its watchdog)."""

    def _handle(self, t_ns: int, sample: Any) -> list[Frame]:
        if type(sample) is Sync:
            self.stats.syncs_answered += 1
            return self._answer_sync(t_ns, sample.cycle)
        return []

    def _answer_sync(self, t_ns: int, cycle: int) -> list[Frame]:
        raise NotImplementedError

    def poll(self, t_ns: int) -> list[Frame]:
        """Periodic work at ``t_ns`` (health frames, watchdog, babbling); frames to send."""
        return self._babble(t_ns)

    # ------------------------------------------------------------------ transmit
    def _values(self, t_ns: int) -> SensorValues:
        """The source's values, or the frozen ones while ``stuck``."""
        if self._faults.stuck:
            if self._stuck_values is None:
                self._stuck_values = self.source.sample(t_ns)
            return self._stuck_values
        return self.source.sample(t_ns)

    def _emit(self, sample: Any) -> list[Frame]:
        """Encode one sample through the fault pipeline: silence, bias and noise,
        saturation at the DBC range, alive counter, CRC corruption, wrong DLC."""
        f = self._faults
        if f.silent:
            self.stats.silenced += 1
            return []
        if f.bias or f.noise_std:
            sample = self._distort(sample, f)
        key = (type(sample), getattr(sample, "side", None))
        sample = self._saturate(key, sample)
        last = self._last_counter.get(key)
        if f.freeze_counter and last is not None:
            n = last
        else:
            n = 0 if last is None else (last + 1) % COUNTER_MODULUS
            if f.counter_jump and key not in self._jumped:
                self._jumped.add(key)
                n = (n + f.counter_jump) % COUNTER_MODULUS
        try:
            frame = self.codec.encode(sample, counter=n)
        except ProtocolError as exc:
            self.stats.encode_errors += 1
            self.stats.last_error = str(exc)
            return []
        self._last_counter[key] = n
        data = frame.data
        if f.corrupt_crc:
            name = self.codec.message_name(frame.arbitration_id)    # known: it was just encoded
            crc_byte = None if name is None else self.codec.layout(name).crc_byte
            if crc_byte is not None:
                b = bytearray(data)
                b[crc_byte] ^= 0x01      # any change of the CRC byte fails the check
                data = bytes(b)
        if f.wrong_dlc is not None:
            data = (data + bytes(8))[:f.wrong_dlc]
        self._last_data[frame.arbitration_id] = data
        self.stats.sent += 1
        return [Frame(frame.arbitration_id, data)]

    def _distort(self, sample: Any, f: FaultInjection) -> Any:
        changes = {}
        for name in self.VALUE_FIELDS:
            if not hasattr(sample, name):
                continue
            x = getattr(sample, name) + f.bias.get(name, 0.0)
            std = f.noise_std.get(name, 0.0)
            if std:
                x += float(self._rng.normal(0.0, std))
            if isinstance(getattr(sample, name), int):
                x = round(x) % ENCODER_MODULUS if name == "encoder_count" else round(x)
            changes[name] = x
        return replace(sample, **changes)

    def _saturate(self, key: tuple[type, Any], sample: Any) -> Any:
        """Clamp float fields to their DBC signal range, as a sensor saturates."""
        limits = self._saturation.get(key)
        if limits is None:
            limits = self._saturation[key] = _float_limits(self.codec, *key)
        changes = {}
        for name, lo, hi in limits:
            x = getattr(sample, name)
            if x < lo or x > hi:
                changes[name] = lo if x < lo else hi
        return replace(sample, **changes) if changes else sample

    def _babble(self, t_ns: int) -> list[Frame]:
        f = self._faults
        if f.babble_rate_hz <= 0.0:
            return []
        if self._babble_start_ns is None:
            self._babble_start_ns, self._babble_due = t_ns, 0
            return []
        due = math.floor((t_ns - self._babble_start_ns) * f.babble_rate_hz / 1e9)
        n = min(due - self._babble_due, MAX_BABBLE_BURST)
        self._babble_due = due
        if n <= 0:
            return []
        arb = f.babble_id if f.babble_id is not None else min(self.tx_ids)
        data = f.babble_data if f.babble_data is not None else self._last_data.get(arb, bytes(8))
        self.stats.babbled += n
        return [Frame(arb, data)] * n


def _float_limits(codec: Codec, sample_type: type, side: Any) -> tuple[tuple[str, float, float], ...]:
    for b in BINDINGS:
        if b.sample_type is sample_type:
            name = f"{b.message}_{Side(side).name}" if b.sided else b.message
            lay = codec.layout(name)
            out = []
            for fld in b.fields:
                if fld.enum is None:
                    sig = lay.signals[lay.signal_index(f"{name}_{fld.suffix}")]
                    if not sig.identity:      # a scaled (float) signal
                        out.append((fld.field, float(sig.minimum), float(sig.maximum)))
            return tuple(out)
    return ()


class MotorNode(SimNode):
    """A hub motor's controller: encoder, torque loop, command watchdog, health."""

    VALUE_FIELDS = frozenset({"encoder_count", "torque_nm", "temperature_c", "supply_voltage_v"})

    def __init__(self, side: Side | int, codec: Codec, source: PhysicalSource, *,
                 watchdog_s: float = DEFAULT_WATCHDOG_S,
                 damping_nm_s_rad: float = DAMPING_KP_NM_S_RAD, hold_nm_rad: float = DAMPING_KI_NM_RAD,
                 max_torque_nm: float = 50.0, health_period_s: float = HEALTH_PERIOD_S,
                 overtemp_c: float = 90.0, undervoltage_v: float = 20.0, overvoltage_v: float = 32.0,
                 faults: FaultInjection | None = None, rng: np.random.Generator | None = None) -> None:
        self.side = Side(side)
        super().__init__(f"MOTOR_{self.side.name}", codec, source, faults=faults, rng=rng)
        for name, value, lo, hi in (("watchdog_s", watchdog_s, 0.001, 10.0),
                                    ("damping_nm_s_rad", damping_nm_s_rad, 0.0, 500.0),
                                    ("hold_nm_rad", hold_nm_rad, 0.0, 1000.0),
                                    ("max_torque_nm", max_torque_nm, 0.0, 80.0),
                                    ("health_period_s", health_period_s, 0.001, 10.0)):
            if not (isinstance(value, (int, float)) and lo <= value <= hi):
                raise ParameterError(name, value, f"must be in [{lo}, {hi}]")
        self.watchdog_ns = round(watchdog_s * 1e9)
        self.health_period_ns = round(health_period_s * 1e9)
        self.damping_nm_s_rad = float(damping_nm_s_rad)
        self.max_torque_nm = float(max_torque_nm)
        self._hold = SpeedHold(self.damping_nm_s_rad, float(hold_nm_rad), self.max_torque_nm)
        self._hold_integral = 0.0
        self._hold_t_ns: int | None = None      # last damping update; None: not damping
        self.overtemp_c, self.undervoltage_v, self.overvoltage_v = overtemp_c, undervoltage_v, overvoltage_v
        self._cmd_id = codec.message_id(f"TorqueCmd_{self.side.name}")
        self.state = MotorState.DISABLED
        self.mode = MotorMode.DISABLED
        self.torque_nm = 0.0                 # applied (and reported) torque
        self.last_valid_command_ns: int | None = None
        self.watchdog_trips = 0
        self.latched_at_ns: int | None = None   # when the last latch (timeout or fault) happened
        self.commands_accepted = 0
        self._next_health_ns: int | None = None
        self.source.apply_torque(self.side, 0.0)

    @property
    def latched(self) -> bool:
        return self.state in (MotorState.TIMEOUT_LATCHED, MotorState.FAULT)

    # -- watchdog
    def _before_frame(self, t_ns: int) -> None:
        self._check_watchdog(t_ns)

    def _check_watchdog(self, t_ns: int) -> None:
        last = self.last_valid_command_ns
        if last is not None and not self.latched and t_ns - last > self.watchdog_ns:
            self.watchdog_trips += 1
            self._latch(MotorState.TIMEOUT_LATCHED, t_ns)

    def _latch(self, state: MotorState, t_ns: int) -> None:
        self.state = state
        self.latched_at_ns = t_ns
        if state == MotorState.TIMEOUT_LATCHED:
            # the daemon fell silent, the motor is sound: hold the chair (module docstring);
            # a hold already running goes on where it was
            if self.mode != MotorMode.DAMPING:
                self._hold_t_ns = None
            self.mode = MotorMode.DAMPING
            self._damp(t_ns, self.source.sample(t_ns).wheel_rate_rad_s(self.side))
        else:
            self.mode = MotorMode.DISABLED
            self._apply(0.0)

    def _damp(self, t_ns: int, omega_rad_s: float) -> None:
        """One step of the DAMPING speed loop (its integral starts at 0 when DAMPING begins)."""
        if self._hold_t_ns is None:
            self._hold_integral, dt = 0.0, 0.0
        else:
            dt = max(0, t_ns - self._hold_t_ns) * 1e-9
        self._hold_t_ns = t_ns
        self._hold_integral, torque = self._hold.step(self._hold_integral, omega_rad_s, dt)
        self._apply(torque)

    def _apply(self, torque_nm: float) -> None:
        lim = self.max_torque_nm
        torque_nm = min(max(torque_nm, -lim), lim)
        if torque_nm != self.torque_nm:
            self.torque_nm = torque_nm
            self.source.apply_torque(self.side, torque_nm)

    # -- commands
    def _handle(self, t_ns: int, sample: Any) -> list[Frame]:
        if type(sample) is TorqueCommand:
            if sample.side == self.side:
                self._command(t_ns, sample)
            return []
        return super()._handle(t_ns, sample)

    def _command(self, t_ns: int, cmd: TorqueCommand) -> None:
        """A valid (E2E OK) command of this side: feeds the watchdog, then acts."""
        self.last_valid_command_ns = t_ns
        self.commands_accepted += 1
        mode = cmd.mode
        if mode == MotorMode.CLEAR_FAULT:
            if self.state != MotorState.FAULT or not self._latching_faults(t_ns):
                self.state, self.mode = MotorState.DISABLED, MotorMode.DISABLED
                self._hold_t_ns = None
                self._apply(0.0)
            return
        if self.latched:
            return                          # latched: no torque until CLEAR_FAULT
        if mode != MotorMode.DAMPING:
            self._hold_t_ns = None
        self.mode = mode
        if mode == MotorMode.TORQUE:
            self.state = MotorState.RUNNING
            self._apply(cmd.torque_nm)
        elif mode == MotorMode.DAMPING:
            self.state = MotorState.DAMPING
            self._damp(t_ns, self.source.sample(t_ns).wheel_rate_rad_s(self.side))
        else:
            self.state = MotorState.DISABLED
            self._apply(0.0)

    def _latching_faults(self, t_ns: int) -> int:
        return self.source.sample(t_ns).motor_fault_bits(self.side) & LATCHING_FAULTS

    def _update_from(self, t_ns: int, values: SensorValues) -> None:
        """Physics that follows the source: hardware faults latch; damping tracks ω."""
        if not self.latched and values.motor_fault_bits(self.side) & LATCHING_FAULTS:
            self._latch(MotorState.FAULT, t_ns)
        elif self.mode == MotorMode.DAMPING and self.state != MotorState.FAULT:
            self._damp(t_ns, values.wheel_rate_rad_s(self.side))

    # -- answers
    def _answer_sync(self, t_ns: int, cycle: int) -> list[Frame]:
        values = self._values(t_ns)
        self._update_from(t_ns, values)
        measured = values.motor_torque_nm(self.side)
        return self._emit(MotorStatus(
            self.side, values.encoder_count(self.side) % ENCODER_MODULUS,
            self.torque_nm if measured is None else measured, cycle))

    def fault_bits(self, values: SensorValues) -> int:
        """Fault bits reported in MotorHealth: the source's, plus thresholds."""
        bits = values.motor_fault_bits(self.side)
        if values.motor_temp_c(self.side) > self.overtemp_c:
            bits |= MotorFault.OVERTEMPERATURE
        if values.supply_voltage_v < self.undervoltage_v:
            bits |= MotorFault.UNDERVOLTAGE
        if values.supply_voltage_v > self.overvoltage_v:
            bits |= MotorFault.OVERVOLTAGE
        return int(bits)

    def poll(self, t_ns: int) -> list[Frame]:
        self._check_watchdog(t_ns)
        out: list[Frame] = []
        if self._next_health_ns is None or t_ns >= self._next_health_ns:
            nxt = self._next_health_ns
            self._next_health_ns = (t_ns if nxt is None else nxt) + self.health_period_ns
            if self._next_health_ns <= t_ns:          # polls were late: don't burst
                self._next_health_ns = t_ns + self.health_period_ns
            values = self._values(t_ns)
            self._update_from(t_ns, values)
            out += self._emit(MotorHealth(self.side, self.fault_bits(values), self.state,
                                          values.motor_temp_c(self.side), values.supply_voltage_v))
        out += self._babble(t_ns)
        return out


class RimNode(SimNode):
    """A pushrim torsion sensor: answers SYNC with the rider's torque on its rim."""

    VALUE_FIELDS = frozenset({"torque_nm"})

    def __init__(self, side: Side | int, codec: Codec, source: PhysicalSource, *,
                 faults: FaultInjection | None = None, rng: np.random.Generator | None = None) -> None:
        self.side = Side(side)
        super().__init__(f"RIM_{self.side.name}", codec, source, faults=faults, rng=rng)

    def _answer_sync(self, t_ns: int, cycle: int) -> list[Frame]:
        return self._emit(RimTorque(self.side, self._values(t_ns).rim_torque_nm(self.side), cycle))


class ImuNode(SimNode):
    """The IMU: answers SYNC with pitch and yaw rates and the x, z accelerations."""

    VALUE_FIELDS = frozenset({"pitch_rate_rad_s", "yaw_rate_rad_s", "accel_x_m_s2", "accel_z_m_s2"})

    def __init__(self, codec: Codec, source: PhysicalSource, *,
                 faults: FaultInjection | None = None, rng: np.random.Generator | None = None) -> None:
        super().__init__("IMU", codec, source, faults=faults, rng=rng)

    def _answer_sync(self, t_ns: int, cycle: int) -> list[Frame]:
        v = self._values(t_ns)
        return self._emit(ImuSample(v.pitch_rate_rad_s, v.yaw_rate_rad_s,
                                    v.accel_x_m_s2, v.accel_z_m_s2, cycle))


NODE_NAMES = ("MOTOR_L", "MOTOR_R", "RIM_L", "RIM_R", "IMU")


class SimulatedChairNodes:
    """The five nodes of the chair, sharing one physical source; dispatches frames to the
    nodes that receive them and collects their answers (in :data:`NODE_NAMES` order)."""

    def __init__(self, nodes: Iterable[SimNode]) -> None:
        self.nodes: dict[str, SimNode] = {}
        for node in nodes:
            if node.name in self.nodes:
                raise ParameterError("nodes", node.name, "each DBC node at most once")
            self.nodes[node.name] = node
        self.rx_ids = frozenset().union(*(n.rx_ids for n in self.nodes.values()))
        self._by_id: dict[int, tuple[SimNode, ...]] = {
            i: tuple(n for n in self.nodes.values() if i in n.rx_ids) for i in self.rx_ids}

    @classmethod
    def create(cls, source: PhysicalSource, *, dbc: str | Path | None = None, seed: int = 0,
               names: Sequence[str] = NODE_NAMES, **motor_options: Any) -> SimulatedChairNodes:
        """Build the nodes of ``names`` (default all five), each with its own Codec of ``dbc``
        (None: the packaged DBC) and its own Generator spawned from ``seed``.
        ``motor_options`` go to :class:`MotorNode` (``watchdog_s``, ``damping_nm_s_rad`` ...)."""
        unknown = sorted(set(names) - set(NODE_NAMES))
        if unknown:
            raise ParameterError("names", unknown, f"must be among {', '.join(NODE_NAMES)}")
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(NODE_NAMES))]
        dbc_source = read_dbc(dbc)            # parsed once; each node compiles its own Codec
        nodes: list[SimNode] = []
        for k, name in enumerate(NODE_NAMES):
            if name not in names:
                continue
            codec = Codec(dbc_source)
            if name.startswith("MOTOR_"):
                nodes.append(MotorNode(Side[name[-1]], codec, source, rng=rngs[k], **motor_options))
            elif name.startswith("RIM_"):
                nodes.append(RimNode(Side[name[-1]], codec, source, rng=rngs[k]))
            else:
                nodes.append(ImuNode(codec, source, rng=rngs[k]))
        return cls(nodes)

    def __getitem__(self, name: str) -> SimNode:
        return self.nodes[name]

    def motor(self, side: Side | int) -> MotorNode:
        node = self.nodes[f"MOTOR_{Side(side).name}"]
        assert isinstance(node, MotorNode)
        return node

    def on_frame(self, t_ns: int, arbitration_id: int, data: bytes) -> list[Frame]:
        out: list[Frame] = []
        for node in self._by_id.get(arbitration_id, ()):
            out += node.on_frame(t_ns, arbitration_id, data)
        return out

    def poll(self, t_ns: int) -> list[Frame]:
        out: list[Frame] = []
        for node in self.nodes.values():
            out += node.poll(t_ns)
        return out


class Port(Protocol):
    """What :class:`NodeRunner` needs of a bus: ``hfmcd.bus.CanPort`` has it."""

    def drain(self, max_frames: int, timeout_s: float = 0.0) -> Sequence[Any]: ...

    def send(self, frame: Any) -> bool: ...


class NodeRunner:
    """Binds :class:`SimulatedChairNodes` to a bus port: received frames go to the nodes,
    their answers and periodic frames go out. ``step`` for lockstep simulation on a
    simulated clock; ``run``/``start`` for real time (``hfmcd sim`` on vcan0).

    Open the port with the nodes' filter: ``open_bus(config, accept_ids=nodes.rx_ids)``.
    """

    def __init__(self, port: Port, nodes: SimulatedChairNodes, *,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 poll_period_s: float = 0.001, rx_budget: int = 1000) -> None:
        if not 1e-5 <= poll_period_s <= 1.0:
            raise ParameterError("poll_period_s", poll_period_s, "must be in [1e-5, 1] s")
        self.port = port
        self.nodes = nodes
        self.clock_ns = clock_ns
        self.poll_period_s = poll_period_s
        self.rx_budget = rx_budget
        self.sent = 0
        self.send_failures = 0
        self._stop = threading.Event()
        self._worker: threading.Thread | None = None    # (not `_thread`: mypyc names it `__thread`, a C keyword)

    def _send_all(self, frames: Iterable[Frame]) -> None:
        for frame in frames:
            if self.port.send(frame):
                self.sent += 1
            else:
                self.send_failures += 1

    def step(self, timeout_s: float = 0.0) -> None:
        """Handle every frame waiting (up to the budget), then poll the nodes at the clock."""
        for rx in self.port.drain(self.rx_budget, timeout_s):
            if not rx.is_error:
                self._send_all(self.nodes.on_frame(rx.t_ns, rx.arbitration_id, rx.data))
        self._send_all(self.nodes.poll(self.clock_ns()))

    def run(self, duration_s: float | None = None) -> None:
        """Run in real time until ``duration_s`` passed (None: until :meth:`stop`)."""
        end = None if duration_s is None else self.clock_ns() + round(duration_s * 1e9)
        while not self._stop.is_set() and (end is None or self.clock_ns() < end):
            self.step(self.poll_period_s)

    def start(self, duration_s: float | None = None) -> threading.Thread:
        """Run in a daemon thread; :meth:`stop` ends it."""
        self._stop.clear()
        self._worker = threading.Thread(target=self.run, args=(duration_s,), name="sim-nodes", daemon=True)
        self._worker.start()
        return self._worker

    def stop(self, timeout_s: float = 2.0) -> None:
        self._stop.set()
        if self._worker is not None:
            self._worker.join(timeout_s)
            self._worker = None
