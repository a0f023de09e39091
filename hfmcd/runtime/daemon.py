"""The daemon: configuration, bus, core, recorder and loop put together (layer L4).

``run_daemon(options)`` is what ``hfmcd run`` does. With ``options.sim`` it runs against the
simulated chair on an in-process virtual bus and a simulated clock (as fast as the CPU
allows; with ``sim_realtime`` on the monotonic clock, the chair taking its turn in the
loop's ``between`` hook); otherwise on the configured bus in real time.

Start-up: the safety state machine starts in STANDBY and only arms once every required node
has been fresh for ``safety.startup_s``; commands start at zero and the assist scale ramps.
Shutdown (SIGTERM, SIGINT, ``--duration`` or the end of a simulated scenario): the operator
stop is raised and held, so a chair that is being assisted gets a controlled stop
(SAFE_STOP: no assist torque, the motors damp) which runs until the chair is at rest
(STANDBY) or for at most ``SHUTDOWN_MAX_S``; then both motors get the resting command the
core chose — DAMPING, their own speed loop holding the chair, unless the motor path itself
failed (DISABLED) — the record is finished and the daemon exits 0 (docs/safety.md,
"Reactions"; ISO 7176-14 8.7). A chair never free-wheels because its daemon stopped. A
crash anywhere leaves the motors to their own command watchdog (100 ms), whose expiry
damps as well (docs/protocol.md).
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from hfmcd import __version__
from hfmcd.bus import BusConfig, open_bus, rx_budget
from hfmcd.bus.inproc import INTERFACE as INPROC_INTERFACE
from hfmcd.core import build_core
from hfmcd.errors import ConfigError
from hfmcd.params.mapping import core_config, is_calibrated
from hfmcd.params.schema import ParamSet
from hfmcd.protocol import Codec, bus_load
from hfmcd.record import Recorder, RecorderConfig, standard_metadata
from hfmcd.record.config import retention_from_params
from hfmcd.runtime.clock import MonotonicClock, SimulatedClock
from hfmcd.runtime.loop import ControlLoop
from hfmcd.runtime.realtime import RealtimeConfig, apply_realtime
from hfmcd.runtime.signals import SignalPolicy
from hfmcd.sim.scenario_spec import ScenarioSpec
from hfmcd.sim.scenarios import Scenario
from hfmcd.sim.truth import with_simulated_calibration
from hfmcd.types import AssistMode, MotorMode, SafetyState

log = logging.getLogger("hfmcd.daemon")

# Longest controlled stop before the last (resting) command is sent: SAFE_STOP's damping
# holds the chair on a slope while it comes to rest; systemd's TimeoutStopSec (10 s) must
# leave time after it to finish the record.
SHUTDOWN_MAX_S = 5.0
_ARMED = (SafetyState.ACTIVE, SafetyState.DEGRADED, SafetyState.SAFE_STOP)


@dataclass
class DaemonOptions:
    params: ParamSet
    bus: BusConfig = field(default_factory=BusConfig)
    record_dir: str | None = None
    duration_s: float | None = None
    # a shipped scenario's name or a scenario file's path, a ScenarioSpec, or a Scenario built by a test
    sim_scenario: str | Scenario | ScenarioSpec | None = None
    seed: int | None = None
    mode: AssistMode | None = None
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    socket_path: str | None = None             # control socket (None: none)
    etc_params: ParamSet | None = None         # the configuration file without params.yaml (None: params)
    state_dir: str | None = None               # params.yaml and profiles/ (None: param save refused)
    shutdown_max_s: float = SHUTDOWN_MAX_S      # longest controlled stop before the resting command
    sim_realtime: bool = False   # --sim in real time (MonotonicClock), not as fast as it goes
    sim_calibrated: bool = True  # --sim: the simulated sensors' truth is the chair's calibration


@dataclass
class RunSummary:
    ticks: int = 0
    simulated_s: float = 0.0
    wall_s: float = 0.0
    cpu_s: float = 0.0               # CPU time of the loop's process over the run (not the writer's)
    distance_m: float = 0.0
    peak_speed_m_s: float = 0.0
    peak_pitch_rad: float = 0.0
    safety_events: list[str] = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    record_dir: str | None = None    # None: recording off
    record_path: str | None = None
    record_dropped: int = 0
    record_fault: str | None = None
    record_written: int = 0
    final_state: str = ""
    shutdown_s: float = 0.0          # the controlled stop before the last command was sent
    shutdown_state: str = ""         # the safety state when it was sent
    shutdown_mode: str = ""          # the last command's motor mode (DAMPING unless the path failed)
    # every safety transition: {"t_s", "state", "reason", "code"} (code: the FaultCode's name)
    transitions: list[dict] = field(default_factory=list)
    # --sim: what really happened to the simulated chair (runtime.simworld.ChairTruth as a
    # dict); empty on a real bus
    truth: dict = field(default_factory=dict)

    def text(self) -> str:
        t = self.timing
        lines = [
            f"ran {self.ticks} periods ({self.simulated_s:.1f} s of chair time in {self.wall_s:.1f} s, "
            f"{self.simulated_s / self.wall_s if self.wall_s > 0 else 0:.1f}x real time; "
            f"CPU {self.cpu_s / self.wall_s if self.wall_s > 0 else 0:.0%} of one core)",
            f"distance {self.distance_m:.1f} m, peak speed {self.peak_speed_m_s:.2f} m/s "
            f"({self.peak_speed_m_s * 3.6:.1f} km/h), peak pitch {math.degrees(self.peak_pitch_rad):.1f}°",
            f"safety: {len(self.safety_events)} transitions, final state {self.final_state}",
        ]
        if self.shutdown_state:
            lines.append(f"shutdown: controlled stop for {self.shutdown_s:.2f} s, then "
                         f"{self.shutdown_mode or 'DAMPING'} sent in {self.shutdown_state}")
        lines += [f"  {e}" for e in self.safety_events[:12]]
        if len(self.safety_events) > 12:
            lines.append(f"  … {len(self.safety_events) - 12} more")
        if t:
            lines.append(
                f"loop: period error p50 {t['period_error_p50_us']:.0f} µs, p99 {t['period_error_p99_us']:.0f} µs, "
                f"max {t['period_error_max_us']:.0f} µs; compute mean {t['compute_mean_us']:.0f} µs, "
                f"max {t['compute_max_us']:.0f} µs; overruns {t['overruns']} (most in a row "
                f"{t['max_consecutive_overruns']}; {t.get('missed_periods', 0)} periods skipped after stalls)")
        if self.record_dir is not None:
            lines.append(f"record: {self.record_path or 'no file in ' + self.record_dir} "
                         f"({self.record_written} records written, "
                         f"{self.record_dropped} dropped)"
                         + (f", fault: {self.record_fault}" if self.record_fault else ""))
        else:
            lines.append("record: off")
        return "\n".join(lines)


def check_rate(rate_hz: float, bitrate: int, codec: Codec) -> None:
    load = bus_load(codec, rate_hz, bitrate)
    if not load.fits:
        raise ConfigError(
            f"loop.rate_hz = {rate_hz:g} Hz does not fit a {bitrate} bit/s bus: one period's frames "
            f"need {load.load:.1%} of it; the most is {load.max_rate_hz:.0f} Hz (see `hfmcd dbc load`)")


def default_mode(params: ParamSet, scenario: str | None) -> AssistMode:
    if scenario is not None and scenario.startswith("one-hand"):
        return AssistMode.ONE_HAND
    mode = AssistMode(params["assist.default_mode"])
    if scenario is not None and mode == AssistMode.OFF:
        return AssistMode.CONVENTIONAL   # a simulated chair is there to be assisted
    return mode


def warm_up(core) -> None:
    """Run the core's code paths once before the first command goes out: the motors'
    100 ms watchdog starts with the first command, and a first tick that pays for lazy
    imports and first-call costs must not be the one that lets it expire."""
    from hfmcd.types import NODE_COUNT, OperatorRequest, TickInput

    s = core.initial_state()
    for k in range(3):
        s, _ = core.step(s, TickInput(tick=k, valid=(True,) * NODE_COUNT,
                                      request=OperatorRequest(AssistMode.SENSORLESS)))


def writer_cpus(rt: RealtimeConfig) -> tuple[int, ...] | None:
    """The record writer's CPUs: the others, when the loop has its own (docs/record.md:
    the writer's bursts on the loop's CPU delay its wake-ups, SCHED_IDLE or not)."""
    if not rt.cpu_affinity:
        return None
    others = sorted(set(os.sched_getaffinity(0)) - set(rt.cpu_affinity))
    return tuple(others) or None


class Session:
    """Everything one run owns: codec, core, bus port, recorder, loop and (with --sim) the
    simulated chair. Tests build one with :meth:`open` and drive ``loop`` tick by tick,
    injecting faults into ``chair.nodes`` or ``chair.port``; :func:`run_daemon` runs it."""

    def __init__(self, opt: DaemonOptions) -> None:
        if opt.sim_scenario is not None and opt.sim_calibrated:
            # the simulated chair's sensors are known: it is calibrated by construction
            # (docs/commissioning.md); ``sim_calibrated=False`` (--uncalibrated) leaves it to
            # `hfmcd calibrate`
            opt = replace(opt, params=with_simulated_calibration(opt.params),
                          etc_params=with_simulated_calibration(opt.etc_params) if opt.etc_params else None)
        scen = opt.sim_scenario
        if isinstance(scen, str):
            from hfmcd.sim.scenario_file import resolve_scenario
            scen = resolve_scenario(scen)
        if isinstance(scen, ScenarioSpec):
            # the daemon's parameters the simulated chair implies (its encoder; a commissioned
            # rider's model), on top of the configuration as if it had them
            changes = scen.daemon_changes(opt.params)
            if changes:
                opt = replace(opt, params=opt.params.with_changes(changes),
                              etc_params=opt.etc_params.with_changes(changes) if opt.etc_params else None)
        params = opt.params
        self.options = opt
        self.codec = codec = Codec.load()
        self.rate_hz = rate = params["loop.rate_hz"]
        check_rate(rate, params["bus.bitrate"], codec)
        self.period_ns = round(1e9 / rate)
        self.config = cfg = core_config(params)
        core = build_core(cfg)
        warm_up(core)
        sim = scen is not None
        self.scenario_name = scen.name if scen is not None else None
        self.recorder = None
        self.chair = None
        self.port = None
        try:
            if opt.record_dir:
                meta = standard_metadata(dbc_text=codec.dbc_text, dbc_name="hfmc.dbc", params=params.as_dict(),
                                         core=core)
                meta["run"] = {"version": __version__, "scenario": self.scenario_name or "",
                               "interface": INPROC_INTERFACE if sim else opt.bus.interface}
                # on the simulated clock no deadline is at stake: wait for a busy writer
                # rather than drop a batch (a record with a gap cannot be checked by replay)
                wait_s = 5.0 if sim and not opt.sim_realtime else 0.0
                self.recorder = Recorder.start(RecorderConfig(directory=opt.record_dir,
                                                              writer_cpus=writer_cpus(opt.realtime),
                                                              wait_when_full_s=wait_s,
                                                              **retention_from_params(params)), meta)
            if sim:
                from hfmcd.runtime.simworld import SimulatedChair

                assert scen is not None
                self.clock = MonotonicClock() if opt.sim_realtime else SimulatedClock()
                channel = f"hfmcd-sim-{os.getpid()}-{id(self.clock)}"
                bus_cfg = BusConfig(interface=INPROC_INTERFACE, channel=channel, kernel_timestamps=False)
                self.port = open_bus(bus_cfg, codec=codec, clock_ns=self.clock.now_ns)
                self.chair = SimulatedChair(scen, bus_cfg, clock_ns=self.clock.now_ns, dt=cfg.dt, seed=opt.seed)
                self.duration_s = opt.duration_s if opt.duration_s is not None else scen.duration_s
            else:
                self.clock = MonotonicClock()
                self.port = open_bus(opt.bus, codec=codec)
                self.duration_s = opt.duration_s
        except BaseException:
            self.close()
            raise
        self.loop = ControlLoop(
            core=core, codec=codec, port=self.port, clock=self.clock, period_ns=self.period_ns,
            recorder=self.recorder, health_timeout_ns=round(params["bus.health_timeout_s"] * 1e9),
            rx_budget=rx_budget(params["bus.bitrate"], 1.0 / rate),
            overrun_fraction=params["loop.overrun_fraction"],
            between=self.chair.advance if self.chair else None)
        mode = opt.mode if opt.mode is not None else default_mode(params, self.scenario_name)
        if opt.mode is None and not is_calibrated(params):
            mode = AssistMode.OFF      # a chair without a calibration starts with the assist off
        self.loop.set_mode(mode)
        self.summary = RunSummary()

    def step(self):
        """One period, with the summary kept up to date; returns the TickOutput."""
        loop, summary = self.loop, self.summary
        out = loop.step()
        e = out.estimate
        summary.peak_speed_m_s = max(summary.peak_speed_m_s, abs(e.velocity_m_s))
        summary.peak_pitch_rad = max(summary.peak_pitch_rad, e.pitch_rad)
        if out.safety.transition:
            t_s = out.tick * 1e-9 * self.period_ns
            summary.safety_events.append(f"{t_s:8.3f} s  {out.safety.state.name}: {out.safety.reason}")
            summary.transitions.append({"t_s": round(t_s, 6), "state": out.safety.state.name,
                                        "reason": out.safety.reason,
                                        "code": out.safety.fault_code.name})
        summary.distance_m += abs(e.velocity_m_s) * self.period_ns * 1e-9
        loop.sleep_to_next()
        return out

    def run(self, should_stop=lambda: False) -> None:
        """Until the duration, the scenario's end or ``should_stop()``; then shut down."""
        end_tick = None if self.duration_s is None else round(self.duration_s * self.rate_hz)
        while not should_stop() and (end_tick is None or self.loop.tick < end_tick):
            if self.chair is not None and self.chair.done:
                break
            self.step()
        self.shutdown()

    def shutdown(self) -> None:
        """Controlled stop, then the resting command: the operator stop is held, SAFE_STOP
        runs until the chair is at rest and the state machine is back in STANDBY (or FAULT,
        ESTOP: already no torque), for at most SHUTDOWN_MAX_S; the last command is DAMPING
        (the motors hold the chair) unless the core disabled them (module docstring)."""
        loop = self.loop
        loop.request_stop()
        start = loop.tick
        out = None
        for _ in range(round(self.options.shutdown_max_s * self.rate_hz)):
            out = self.step()
            if out.safety.state not in _ARMED:
                break
        mode = MotorMode.DISABLED if out is not None and out.motor_mode == MotorMode.DISABLED \
            else MotorMode.DAMPING
        summary = self.summary
        summary.shutdown_s = (loop.tick - start) * self.period_ns * 1e-9
        summary.shutdown_state = loop.safety_state.name
        summary.shutdown_mode = mode.name
        loop.final_commands(mode)
        if self.chair is not None:
            self.chair.step()      # the simulated motors take the last commands

    def close(self) -> RunSummary:
        summary = self.summary if hasattr(self, "summary") else RunSummary()
        loop = getattr(self, "loop", None)
        if loop is not None:
            summary.ticks = loop.tick
            summary.simulated_s = loop.tick * self.period_ns * 1e-9
            summary.timing = asdict(loop.timing.snapshot())
            summary.final_state = loop.safety_state.name
        if self.chair is not None:
            summary.truth = asdict(self.chair.truth)
            self.chair.close()
            self.chair = None
        if self.port is not None:
            self.port.close()
            self.port = None
        if self.recorder is not None:
            summary.record_dir = self.options.record_dir
            path = self.recorder.stats().current_path
            st = self.recorder.close()
            summary.record_path = st.current_path or path
            summary.record_dropped = st.dropped
            summary.record_fault = st.fault or st.last_fault
            summary.record_written = st.written
            self.recorder = None
        return summary


def run_daemon(opt: DaemonOptions) -> RunSummary:
    from hfmcd.runtime.service import ControlService
    from hfmcd.runtime.systemd import Notifier

    # the handlers go in first and come out last: a signal while the bus, the record or the
    # socket is being opened or closed is noted, and the run (if it starts) stops at once
    # under control, instead of the default action killing the process midway
    with SignalPolicy() as signals:
        notifier = Notifier.from_environment(unset=True)   # before Session: the record writer must not inherit it
        session = Session(opt)
        try:
            opt = session.options
            realtime = session.chair is None or opt.sim_realtime
            service = ControlService.attach(session, socket_path=opt.socket_path,
                                            etc_params=opt.etc_params or opt.params,
                                            state_dir=Path(opt.state_dir) if opt.state_dir else None,
                                            notifier=notifier, inline_builds=not realtime)
        except BaseException:
            session.close()
            raise
        rt = apply_realtime(opt.realtime) if realtime else None
        wall0, cpu0 = time.monotonic(), time.process_time()
        try:
            session.run(lambda: signals.should_stop() or service.stop_requested)
        finally:
            if rt is not None:
                rt.release()
            service.close()                  # answers what is pending, removes the socket, STOPPING=1
            summary = session.close()
            notifier.close()
            summary.wall_s = time.monotonic() - wall0
            summary.cpu_s = time.process_time() - cpu0
    return summary


__all__ = ["DaemonOptions", "RunSummary", "Session", "run_daemon", "check_rate"]
