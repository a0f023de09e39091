"""`hfmcd sim`: run the simulated chair nodes on a CAN bus (vcan0 by default).

    hfmcd sim                         nodes on socketcan vcan0 until Ctrl-C
    hfmcd sim --duration 10 --fault RIM_R:corrupt_crc
    hfmcd sim --demo                  nodes + a small SYNC master on an in-process virtual
                                      bus, simulated clock; prints a traffic summary

With ``--scenario NAME|FILE.yaml`` the plant simulator is the physical source (each SYNC moves
it one period on); otherwise the nodes take constant values (``--source constant``) or a CSV
trace (``--trace``).
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

from hfmcd.bus import BusConfig, CanPort, line_rate_hz, open_bus
from hfmcd.cli.main import EXIT_FAILURE, EXIT_OK
from hfmcd.errors import ParameterError
from hfmcd.protocol import Codec, DaemonStatus, Sync, TorqueCommand
from hfmcd.protocol.samples import MotorHealth, Side
from hfmcd.sim.nodes import NO_FAULTS, NODE_NAMES, NodeRunner, SimulatedChairNodes
from hfmcd.sim.sources import ConstantSource, PhysicalSource, TraceSource
from hfmcd.types import AssistMode, MotorMode, MotorState, RxStatus, SafetyState

# --fault KIND -> FaultInjection changes ("babble" floods at the bus's full rate).
FAULT_KINDS = ("silent", "stuck", "corrupt_crc", "freeze_counter", "counter_jump", "wrong_dlc", "babble")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("sim", help="run the simulated CAN nodes (motors, rims, IMU)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--interface", default="socketcan", help="python-can interface (default socketcan)")
    p.add_argument("--channel", default="vcan0", help="CAN channel (default vcan0)")
    p.add_argument("--bitrate", type=int, default=1_000_000, help="bit/s (default 1000000)")
    p.add_argument("--source", choices=("constant", "trace"), default="constant",
                   help="where physical values come from (default constant)")
    p.add_argument("--trace", metavar="CSV", help="trace file for --source trace (t_s + SensorValues columns)")
    p.add_argument("--scenario", metavar="NAME|FILE.yaml",
                   help="drive the nodes from the plant simulator: a shipped scenario or a scenario file, "
                        "whose faults are scheduled at chair time (docs/simulator.md)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds (default: until Ctrl-C; demo: 3)")
    p.add_argument("--watchdog", type=float, default=0.1, metavar="S", help="motor command watchdog (default 0.1 s)")
    p.add_argument("--fault", action="append", default=[], metavar="NODE:KIND",
                   help=f"inject a fault; NODE one of {', '.join(NODE_NAMES)}, KIND one of {', '.join(FAULT_KINDS)}")
    p.add_argument("--seed", type=int, default=0, help="seed of the nodes' noise generators")
    p.add_argument("--demo", action="store_true",
                   help="in-process virtual bus with a SYNC master; print a traffic summary")
    p.add_argument("--hold", type=float, default=0.0, metavar="S",
                   help="--scenario: answer the first S seconds of SYNCs from the chair at rest, "
                        "then start the scenario (time for a daemon to arm)")
    p.add_argument("--fault-file", metavar="PATH",
                   help="--scenario: a file of NODE:KIND lines (the --fault syntax, # comments), looked at "
                        "every 0.1 s and re-read when it changes: its faults are injected on top of --fault, "
                        "and a line removed ends that fault (a node dropping out and coming back)")
    p.add_argument("--rate", type=float, default=None,
                   help="demo: SYNC rate (default 100 Hz); --scenario: the daemon's loop rate, one plant "
                        "period per SYNC (default 500 Hz)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.fault_file and not args.scenario:
        raise ParameterError("--fault-file", args.fault_file, "needs --scenario")
    if args.scenario:
        return run_scenario(args)
    source = make_source(args.source, args.trace)
    if args.demo:
        result = run_demo(duration_s=args.duration or 3.0, rate_hz=args.rate or 100.0, faults=args.fault,
                          watchdog_s=args.watchdog, source=source, seed=args.seed,
                          bitrate=args.bitrate)
        result.print(sys.stdout)
        return EXIT_OK
    config = BusConfig(interface=args.interface, channel=args.channel, bitrate=args.bitrate)
    nodes = SimulatedChairNodes.create(source, seed=args.seed, watchdog_s=args.watchdog)
    apply_faults(nodes, args.fault, config.bitrate)
    with open_bus(config, accept_ids=nodes.rx_ids) as port:
        runner = NodeRunner(port, nodes)
        print(f"hfmcd sim: {len(nodes.nodes)} nodes on {config.interface}:{config.channel}"
              f"{'' if args.duration is None else f' for {args.duration} s'} (Ctrl-C stops)", file=sys.stderr)
        try:
            runner.run(args.duration)
        except KeyboardInterrupt:
            pass
        print_node_summary(nodes, port, sys.stdout)
    return EXIT_OK


def make_source(kind: str, trace: str | None) -> PhysicalSource:
    if kind == "trace":
        if not trace:
            raise ParameterError("--trace", trace, "a CSV file is needed with --source trace")
        return TraceSource.from_csv(trace)
    return ConstantSource()


def check_faults(nodes: SimulatedChairNodes, specs: Sequence[str]) -> None:
    """Raise ParameterError for the first spec that is not ``NODE:KIND``."""
    for spec in specs:
        name, _, kind = spec.partition(":")
        if name not in nodes.nodes or kind not in FAULT_KINDS:
            raise ParameterError("--fault", spec, f"must be NODE:KIND with NODE in {', '.join(nodes.nodes)} "
                                 f"and KIND in {', '.join(FAULT_KINDS)}")


def apply_faults(nodes: SimulatedChairNodes, specs: Sequence[str], bitrate: int) -> None:
    """Apply ``NODE:KIND`` fault specifications (``--fault``)."""
    check_faults(nodes, specs)
    for spec in specs:
        name, _, kind = spec.partition(":")
        node = nodes[name]
        if kind == "babble":
            node.inject(babble_rate_hz=line_rate_hz(bitrate, 8))
        elif kind == "counter_jump":
            node.inject(counter_jump=5)
        elif kind == "wrong_dlc":
            node.inject(wrong_dlc=2)     # shorter than every message a node sends (IMU_Data: 8)
        else:
            node.inject(**{kind: True})


class FaultFile:
    """``--fault-file``: the faults listed in a file (``NODE:KIND`` lines, ``#`` comments),
    applied on top of the fixed ``--fault`` ones whenever the file changes.

    :meth:`check` is cheap to call often: it looks at the file (one ``stat``) at most every
    ``every_s`` of ``clock()``, and reads it only when its modification time or size
    changed. A missing or empty file means no extra fault. A file with a bad line is
    refused as a whole (counted in ``errors``, said on ``log``) and the faults in force stay:
    a typo must not end a fault the test or the operator is relying on. Write the file
    atomically (a new file renamed over it) so that a half-written one is never read.
    """

    def __init__(self, path: str | os.PathLike[str], nodes: SimulatedChairNodes, base: Sequence[str],
                 bitrate: int, *, clock: Any = time.monotonic, every_s: float = 0.1,
                 log: TextIO | None = None) -> None:
        self.path = os.fspath(path)
        self.nodes = nodes
        self.base = list(base)
        self.bitrate = bitrate
        self.clock = clock
        self.every_s = every_s
        self.log = log
        self.specs: list[str] = []      # the file's faults in force
        self.changes = 0                # settings applied (a node dropping out and back: 2)
        self.errors = 0                 # files refused
        self._next = -float("inf")
        self._seen: tuple[int, int] | None = None

    def check(self) -> bool:
        """Look at the file if it is time; apply a changed one. True when faults changed."""
        now = self.clock()
        if now < self._next:
            return False
        self._next = now + self.every_s
        try:
            st = os.stat(self.path)
            seen: tuple[int, int] | None = (st.st_mtime_ns, st.st_size)
        except FileNotFoundError:
            seen = None
        if seen == self._seen:
            return False
        self._seen = seen
        try:
            text = "" if seen is None else open(self.path, encoding="utf-8").read()
        except OSError as exc:
            return self._refuse(f"cannot read it: {exc}")
        specs = [line.split("#", 1)[0].strip() for line in text.splitlines()]
        specs = [s for s in specs if s]
        if specs == self.specs:
            return False
        try:
            check_faults(self.nodes, specs)
        except ParameterError as exc:
            return self._refuse(str(exc))
        for node in self.nodes.nodes.values():
            node.faults = NO_FAULTS
        apply_faults(self.nodes, [*self.base, *specs], self.bitrate)
        self.specs = specs
        self.changes += 1
        self._say(f"faults from {self.path}: {', '.join(specs) or 'none'}")
        return True

    def _refuse(self, why: str) -> bool:
        self.errors += 1
        self._say(f"{self.path} refused ({why}); faults in force: {', '.join(self.specs) or 'none'}")
        return False

    def _say(self, text: str) -> None:
        if self.log is not None:
            print(f"hfmcd sim: {text}", file=self.log, flush=True)


# ---------------------------------------------------------------------- demo
@dataclass
class DemoResult:
    """What the demo's master saw, and the nodes' own view."""

    duration_s: float
    rate_hz: float
    commands_stop_s: float
    received: dict[str, Counter[str]] = field(default_factory=dict)   # master: message -> status -> n
    health_state: dict[str, MotorState] = field(default_factory=dict)  # last MotorHealth state
    nodes: SimulatedChairNodes | None = None
    master: CanPort | None = None
    node_port: CanPort | None = None

    def print(self, out: TextIO) -> None:
        p = lambda s="": print(s, file=out)  # noqa: E731
        p(f"hfmcd sim --demo: {self.duration_s:g} s simulated, SYNC at {self.rate_hz:g} Hz, "
          f"torque commands until t = {self.commands_stop_s:g} s (in-process virtual bus)")
        p("frames the master received, by E2E status:")
        for name in sorted(self.received):
            statuses = ", ".join(f"{s} {n}" for s, n in sorted(self.received[name].items()))
            p(f"  {name:<15} {sum(self.received[name].values()):>6}  {statuses}")
        assert self.nodes is not None and self.master is not None and self.node_port is not None
        p(f"master port: {_port_line(self.master)}")
        print_node_summary(self.nodes, self.node_port, out)
        p("motor health as reported on the bus: " + ", ".join(
            f"{k} {v.name}" for k, v in sorted(self.health_state.items())))


def _port_line(port: CanPort) -> str:
    s = port.stats
    return (f"rx {s.rx_frames}, filtered {s.rx_filtered}, tx {s.tx_frames}, tx full {s.tx_buffer_full}, "
            f"tx errors {s.tx_errors}, budget exhausted {s.rx_budget_exhausted}, bus {port.bus_state.name}")


def print_node_summary(nodes: SimulatedChairNodes, port: CanPort, out: TextIO) -> None:
    print(f"node port: {_port_line(port)}", file=out)
    for name, node in nodes.nodes.items():
        s = node.stats
        line = (f"  {name:<8} rx {s.received:>6} rejected {dict(s.rejected) or 0}  "
                f"answered {s.syncs_answered}  sent {s.sent}")
        if s.babbled or s.silenced:
            line += f"  babbled {s.babbled} silenced {s.silenced}"
        state = getattr(node, "state", None)
        if state is not None:
            m: Any = node
            line += f"  state {state.name}, torque {m.torque_nm:.2f} N·m, watchdog trips {m.watchdog_trips}"
            if m.latched_at_ns is not None and m.last_valid_command_ns is not None:
                line += f" ({(m.latched_at_ns - m.last_valid_command_ns) / 1e6:.1f} ms after the last valid command)"
        print(line, file=out)


def run_demo(*, duration_s: float = 3.0, rate_hz: float = 100.0, faults: Sequence[str] = (),
             watchdog_s: float = 0.1, source: PhysicalSource | None = None, seed: int = 0,
             bitrate: int = 1_000_000, commands_stop_s: float | None = None,
             torque_nm: float = 2.0) -> DemoResult:
    """Nodes and a SYNC master in lockstep on a simulated clock over python-can's virtual bus.

    Each period: SYNC; the nodes answer; the master drains and decodes the answers; it sends
    both torque commands (until ``commands_stop_s``, default two thirds of the run, so the
    watchdog is seen to trip) and DaemonStatus at 10 Hz; the nodes handle them and poll.
    """
    if not (0 < duration_s <= 600 and 1 <= rate_hz <= 1000):
        raise ParameterError("demo", (duration_s, rate_hz), "duration in (0, 600] s, rate in [1, 1000] Hz")
    stop_s = duration_s * 2 / 3 if commands_stop_s is None else commands_stop_s
    clock = [0]
    now = lambda: clock[0]  # noqa: E731
    channel = f"hfmcd-sim-demo-{id(clock)}"
    config = BusConfig(interface="virtual", channel=channel, bitrate=bitrate, kernel_timestamps=False)
    codec = Codec.load()
    nodes = SimulatedChairNodes.create(source or ConstantSource(), seed=seed, watchdog_s=watchdog_s)
    apply_faults(nodes, faults, bitrate)
    result = DemoResult(duration_s, rate_hz, stop_s, nodes=nodes)
    period_ns = round(1e9 / rate_hz)
    status_every = max(1, round(rate_hz / 10))
    with open_bus(config, codec=codec, node="HFMCD", clock_ns=now) as master, \
            open_bus(config, accept_ids=nodes.rx_ids, clock_ns=now) as node_port:
        result.master, result.node_port = master, node_port
        runner = NodeRunner(node_port, nodes, clock_ns=now, rx_budget=10 ** 6)
        for k in itertools.count():
            t = k * period_ns
            if t >= duration_s * 1e9:
                break
            clock[0] = t
            master.send(codec.encode(Sync(k % 256)))
            runner.step()
            for rx in master.drain(10 ** 6):
                if rx.is_error:
                    continue
                d = codec.decode(rx.arbitration_id, rx.data)
                name = d.name or f"0x{rx.arbitration_id:03X}"
                result.received.setdefault(name, Counter())[RxStatus(d.status).name] += 1
                if type(d.sample) is MotorHealth:
                    result.health_state[f"MOTOR_{d.sample.side.name}"] = d.sample.state
            if t < stop_s * 1e9:
                for side in Side:
                    master.send(codec.encode(TorqueCommand(side, torque_nm, MotorMode.TORQUE)))
            if k % status_every == 0:
                master.send(codec.encode(DaemonStatus(SafetyState.ACTIVE, 0, AssistMode.CONVENTIONAL)))
            clock[0] = t + period_ns // 2
            runner.step()
    return result


def run_scenario(args: argparse.Namespace) -> int:
    """The plant behind the nodes, in real time on a bus, as its own process: each SYNC the
    daemon sends moves the chair one period (1/--rate) on."""
    import signal

    from hfmcd.runtime.realtime import RealtimeConfig, apply_realtime
    from hfmcd.runtime.simworld import SimulatedChair
    from hfmcd.sim.scenario_file import resolve_scenario

    scen = resolve_scenario(args.scenario)      # a name or a scenario file (its faults too)
    rate = args.rate or 500.0
    config = BusConfig(interface=args.interface, channel=args.channel, bitrate=args.bitrate)
    if not 0.0 <= args.hold <= 600.0:
        raise ParameterError("--hold", args.hold, "must be in [0, 600] s")
    chair = SimulatedChair(scen, config, clock_ns=time.monotonic_ns, dt=1.0 / rate, seed=args.seed,
                           watchdog_s=args.watchdog, hold_syncs=round(args.hold * rate))
    apply_faults(chair.nodes, args.fault, config.bitrate)
    faults = None if args.fault_file is None else FaultFile(args.fault_file, chair.nodes, args.fault,
                                                            config.bitrate, log=sys.stderr)
    # The nodes stand in for microcontrollers, which do not pause: no garbage collection
    # of the start-up's objects in the middle of a run (measured in the vcan VM: the
    # daemon lost a motor node's status for 100 ms at 50 Hz without this).
    apply_realtime(RealtimeConfig(gc_freeze=True))
    stopped: list[int] = []
    old = {sig: signal.signal(sig, lambda n, _f: stopped.append(n)) for sig in (signal.SIGTERM, signal.SIGINT)}
    print(f"hfmcd sim: scenario {scen.name} ({scen.duration_s:g} s of chair time at {rate:g} Hz SYNC) "
          f"on {config.interface}:{config.channel}", file=sys.stderr)
    wall0, cpu0 = time.monotonic(), time.process_time()
    try:
        chair.serve(args.duration, lambda: bool(stopped), between=None if faults is None else faults.check)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
        truth = chair.sim.truth()
        print(f"hfmcd sim: {chair.syncs} SYNCs answered, {chair.sim.t_s:.2f} s of chair time, "
              f"distance {truth.distance_m:.2f} m, heading {truth.heading_rad:.3f} rad, "
              f"{chair.sent} frames sent, {chair.send_failures} send failures"
              + (" (scenario finished)" if chair.done else "")
              + f"; CPU {cpu / wall if wall > 0 else 0:.0%} of one core"
              + (f", {cpu / chair.syncs * 1e3:.2f} ms a SYNC" if chair.syncs else ""))
        chair.close()
    return EXIT_OK
