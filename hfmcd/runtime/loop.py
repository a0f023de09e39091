"""The fixed-rate control loop: read → update → write once per period (ros2_control style).

Each period k, at its absolute deadline t_k = t_0 + k·T on the loop's clock:

1. **read** — drain the port (bounded by the receive budget, so a babbling node cannot
   build a backlog) and fold every frame into the TickBuilder: the answers to SYNC k−1;
2. **update** — ``core.step`` (pure; the only place torque is decided);
3. **write** — the two motor torque commands, the daemon status (10 Hz), then SYNC k,
   which the sensor nodes answer during this period. The torque commands begin only once
   the loop has kept its period for ``command_hold_s`` (0.1 s): the motors' 100 ms command
   watchdog arms with the first command, and a loop still slowed by its start (a machine
   still booting, a VM) must not arm it only to let it expire;
4. **record** — the tick's records go to the recorder in one non-blocking batch;
5. sleep to t_{k+1}. The lateness of each wake-up and the compute time feed LoopTiming,
   whose consecutive-overrun count is an input of the safety state machine.

A ``between`` hook runs after the write phase: with the simulated clock it is where the
simulated chair (nodes and plant) takes its turn, so the whole closed loop runs in one
thread, deterministically and as fast as the CPU allows.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Protocol

from hfmcd.core import Core, CoreState, TickOutput
from hfmcd.protocol import Codec, DaemonStatus, Side, Sync, TorqueCommand
from hfmcd.record import channels as ch
from hfmcd.runtime.clock import Clock
from hfmcd.runtime.tickbuilder import TickBuilder
from hfmcd.runtime.timing import LoopTiming
from hfmcd.types import MotorMode, OperatorRequest, SafetyState, TickInput

log = logging.getLogger("hfmcd.loop")

STATUS_EVERY_S = 0.1     # DaemonStatus at 10 Hz
LOOP_RECORD_EVERY_S = 1.0


class Port(Protocol):
    def drain(self, max_frames: int, timeout_s: float = 0.0) -> list[Any]: ...

    def send(self, frame: Any) -> bool: ...

    @property
    def bus_state(self) -> Any: ...


class RecordSink(Protocol):
    def write_batch(self, records: list[tuple[str, int, Any]]) -> bool: ...


class NullRecorder:
    """Recording off."""

    def write_batch(self, records: list[tuple[str, int, Any]]) -> bool:
        return True


@dataclass
class LoopCounters:
    ticks: int = 0
    tx_failures: int = 0
    safety_transitions: int = 0
    safety_records: int = 0      # `/safety` messages: transitions and changes of the fault set
    first_command_tick: int = -1  # the period of the first torque command (-1: none yet)
    record_refused: int = 0      # ticks whose batch the recorder dropped or refused (it counts per record)


def command_record(out: TickOutput) -> dict[str, Any]:
    c = out.contributions
    return {"tick": out.tick, "torque_l_nm": out.torque_l_nm, "torque_r_nm": out.torque_r_nm,
            "motor_mode": out.motor_mode.name, "limited": out.limited, **c._asdict()}


def state_record(out: TickOutput) -> dict[str, Any]:
    e = out.estimate._asdict()
    e["situation"] = out.estimate.situation.name
    e["tick"] = out.tick
    return e


def safety_key(out: TickOutput) -> tuple[Any, ...]:
    """What makes a `/safety` message worth writing: the state and the set of active rows
    (not their reason text, whose numbers change every period)."""
    d = out.safety
    return (d.state, d.fault_code, tuple((f.code, f.action, f.latched) for f in d.active_faults))


def safety_record(out: TickOutput) -> dict[str, Any]:
    d = out.safety
    return {"tick": out.tick, "state": d.state.name, "reason": d.reason,
            "fault_code": int(d.fault_code), "assist_scale": d.assist_scale,
            "motor_mode": d.motor_mode.name, "transition": d.transition,
            "faults": [{"code": f.code.name, "action": f.action.name, "reason": f.reason,
                        "latched": f.latched} for f in d.active_faults]}


class ControlLoop:
    """One daemon's loop. ``run_ticks`` / ``run_until`` drive it; nothing here owns threads."""

    def __init__(self, *, core: Core, codec: Codec, port: Port, clock: Clock, period_ns: int,
                 recorder: RecordSink | None = None, health_timeout_ns: int = 350_000_000,
                 rx_budget: int = 200, overrun_fraction: float = 0.5,
                 between: Callable[[int], None] | None = None,
                 record_can: bool = True, command_hold_s: float = 0.1) -> None:
        self.core = core
        self.codec = codec
        self.port = port
        self.clock = clock
        self.period_ns = period_ns
        self.recorder = recorder or NullRecorder()
        # recording off: build no records at all
        self.recording = recorder is not None and not isinstance(recorder, NullRecorder)
        self.builder = TickBuilder(codec, health_timeout_ns)
        self.timing = LoopTiming(period_ns, overrun_fraction)
        self.rx_budget = rx_budget
        self.between = between
        self.record_can = record_can and self.recording
        self.state: CoreState = core.initial_state()
        self.request = OperatorRequest()
        self.last_output: TickOutput | None = None
        self.last_input: TickInput | None = None
        self.counters = LoopCounters()
        self.tick = 0
        self.cycle = 0               # SYNC cycle counter (8 bit)
        self._status_every = max(1, round(STATUS_EVERY_S * 1e9 / period_ns))
        self._loop_every = max(1, round(LOOP_RECORD_EVERY_S * 1e9 / period_ns))
        self._t0: int | None = None
        self._hold_periods = max(1, round(command_hold_s * 1e9 / period_ns))
        self.commanding = False      # torque commands are being sent (see the module docstring)
        self._safety_key: tuple[Any, ...] | None = None
        self.stall_ns = 0            # tests: compute time to add to the next tick (CPU starvation)
        self.on_tick: Callable[[ControlLoop], None] | None = None   # control socket, notifier

    # -- one period ------------------------------------------------------------------------

    def _send(self, sample: Any, records: list[tuple[str, int, Any]], t_ns: int) -> None:
        frame = self.codec.encode(sample)
        if not self.port.send(frame):
            self.counters.tx_failures += 1
        if self.record_can:
            records.append((ch.CAN_TX, t_ns, (frame.arbitration_id, bytes(frame.data))))

    def step(self) -> TickOutput:
        """Run one period now (the caller sleeps to the deadline)."""
        clock = self.clock
        start = clock.now_ns()
        if self._t0 is None:
            self._t0 = start
        deadline = self._t0 + self.tick * self.period_ns
        lateness = start - deadline
        records: list[tuple[str, int, Any]] = []
        # read
        expected = (self.cycle - 1) & 0xFF
        for f in self.port.drain(self.rx_budget):
            if f.is_error:
                # the port already folded it into bus_state; keep it in the record
                if self.record_can:
                    records.append((ch.CAN_RX, f.t_ns, {"arbitration_id": f.arbitration_id,
                                                        "data": f.data, "is_error": True}))
                continue
            status = self.builder.add(f.t_ns, f.arbitration_id, f.data, expected)
            if self.record_can:
                # the status as its int: an enum member costs pickle a class lookup, about
                # 0.5 µs a frame (the writer names it, hfmcd.record.channels)
                records.append((ch.CAN_RX, f.t_ns, (f.arbitration_id, bytes(f.data), int(status))))
        ti = self.builder.build(self.tick, start, self.port.bus_state,
                                self.timing.consecutive_overruns, self.request)
        # update
        self.state, out = self.core.step(self.state, ti)
        # write
        if not self.commanding and self.timing.on_time >= self._hold_periods:
            self.commanding = True
            self.counters.first_command_tick = self.tick
            log.info("torque commands begin at period %d: the loop kept time for %d periods",
                     self.tick, self._hold_periods)
        if self.commanding:
            mode = out.motor_mode
            self._send(TorqueCommand(Side.L, out.torque_l_nm, mode), records, start)
            self._send(TorqueCommand(Side.R, out.torque_r_nm, mode), records, start)
        if self.tick % self._status_every == 0:
            self._send(DaemonStatus(out.safety.state, int(out.safety.fault_code) & 0xFF,
                                    ti.request.assist_mode), records, start)
        self._send(Sync(self.cycle), records, start)
        self.cycle = (self.cycle + 1) & 0xFF
        # record
        recording = self.recording
        if recording:
            records.append((ch.TICK, start, ti))
            records.append((ch.COMMAND, start, command_record(out)))
            records.append((ch.STATE, start, state_record(out)))
        key = safety_key(out)
        if key != self._safety_key or out.safety.transition:
            # every transition, and every change of the active rows within a state (a second
            # fault joining a stop), with its reason
            self._safety_key = key
            if recording:
                records.append((ch.SAFETY, start, safety_record(out)))
            self.counters.safety_records += 1
            if out.safety.transition:
                self.counters.safety_transitions += 1
                log.info("safety %s: %s", out.safety.state.name, out.safety.reason)
        if recording:
            if self.tick % self._loop_every == 0:
                records.append((ch.LOOP, start, asdict(self.timing.snapshot())))
            if not self.recorder.write_batch(records):
                self.counters.record_refused += 1
        # reset and stop requests are edges: consumed once seen by the core
        if self.request.reset:
            self.request = OperatorRequest(self.request.assist_mode, False, self.request.stop)
        if self.on_tick is not None:
            self.on_tick(self)
        if self.stall_ns:
            clock_advance = getattr(clock, "advance", None)
            if clock_advance is not None:
                clock_advance(self.stall_ns)
            self.stall_ns = 0
        compute = clock.now_ns() - start
        self.timing.record(lateness, compute)
        self.last_input, self.last_output = ti, out
        self.tick += 1
        self.counters.ticks += 1
        if self.between is not None:
            self.between(self.tick)
        return out

    def final_commands(self, mode: MotorMode) -> None:
        """The last frames of a run: ``mode`` (DAMPING, or DISABLED where the motor path
        failed) to both motors (recorded on `/can/tx`; not if no command was ever sent: that
        would only arm their watchdogs), and the final `/loop` statistics. No SYNC follows:
        the nodes' watchdogs take it from here, and damp."""
        records: list[tuple[str, int, Any]] = []
        now = self.clock.now_ns()
        if self.commanding:
            for side in (Side.L, Side.R):
                self._send(TorqueCommand(side, 0.0, mode), records, now)
        if self.recording:
            records.append((ch.LOOP, now, asdict(self.timing.snapshot())))
            if not self.recorder.write_batch(records):
                self.counters.record_refused += 1

    def sleep_to_next(self) -> None:
        assert self._t0 is not None
        next_deadline = self._t0 + self.tick * self.period_ns
        now = self.clock.now_ns()
        if now > next_deadline + self.period_ns:
            # more than a whole period behind: skip the missed deadlines instead of bursting,
            # and count each as an overrun (the motors went that long without a command)
            missed = (now - next_deadline) // self.period_ns
            self._t0 += missed * self.period_ns
            next_deadline += missed * self.period_ns
            self.timing.missed(missed)
        self.clock.sleep_until(next_deadline)

    def run_ticks(self, n: int, should_stop: Callable[[], bool] | None = None) -> None:
        for _ in range(n):
            if should_stop is not None and should_stop():
                return
            self.step()
            self.sleep_to_next()

    # -- operator --------------------------------------------------------------------------

    def set_mode(self, mode: Any) -> None:
        self.request = OperatorRequest(mode, self.request.reset, self.request.stop)

    def request_reset(self) -> None:
        self.request = OperatorRequest(self.request.assist_mode, True, self.request.stop)

    def request_stop(self, stop: bool = True) -> None:
        self.request = OperatorRequest(self.request.assist_mode, self.request.reset, stop)

    @property
    def safety_state(self) -> SafetyState:
        return self.last_output.safety.state if self.last_output else SafetyState.STANDBY

    @property
    def motors_idle(self) -> bool:
        out = self.last_output
        return out is None or (out.motor_mode != MotorMode.TORQUE or
                               (out.torque_l_nm == 0.0 and out.torque_r_nm == 0.0))
