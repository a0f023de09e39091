"""The daemon: configuration, bus, core, recorder and loop put together (layer L4).

``run_daemon(options)`` is what ``hfmcd run`` does. With ``options.sim`` it runs against the
simulated chair on an in-process virtual bus and a simulated clock (as fast as the CPU
allows); otherwise on the configured bus in real time.

Start-up: the safety state machine starts in STANDBY and only arms once every required node
has been fresh for ``safety.startup_s``; commands start at zero and the assist scale ramps.
Shutdown (SIGTERM, SIGINT, ``--duration`` or the end of a simulated scenario): the operator
stop is raised so the assist ramps out (SAFE_STOP), then both motors get DISABLED commands,
the record is finished and the daemon exits 0. A crash anywhere leaves the motors to their
own command watchdog (100 ms), which is what the watchdog is for.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from hfmcd import __version__
from hfmcd.bus import BusConfig, open_bus, rx_budget
from hfmcd.core import build_core
from hfmcd.errors import ConfigError
from hfmcd.params.mapping import core_config
from hfmcd.params.schema import ParamSet
from hfmcd.protocol import Codec, Side, TorqueCommand, bus_load
from hfmcd.record import Recorder, RecorderConfig, standard_metadata
from hfmcd.runtime.clock import MonotonicClock, SimulatedClock
from hfmcd.runtime.loop import ControlLoop
from hfmcd.runtime.realtime import RealtimeConfig, apply_realtime
from hfmcd.types import AssistMode, MotorMode, SafetyState

log = logging.getLogger("hfmcd.daemon")

SHUTDOWN_RAMP_S = 1.0   # longest wait for the assist to ramp out before DISABLED is sent


@dataclass
class DaemonOptions:
    params: ParamSet
    bus: BusConfig = field(default_factory=BusConfig)
    record_dir: str | None = None
    duration_s: float | None = None
    sim_scenario: str | None = None
    seed: int | None = None
    mode: AssistMode | None = None
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    socket_path: str | None = None


@dataclass
class RunSummary:
    ticks: int = 0
    simulated_s: float = 0.0
    wall_s: float = 0.0
    distance_m: float = 0.0
    peak_speed_m_s: float = 0.0
    peak_pitch_rad: float = 0.0
    safety_events: list[str] = field(default_factory=list)
    timing: dict = field(default_factory=dict)
    record_path: str | None = None
    record_dropped: int = 0
    record_fault: str | None = None
    final_state: str = ""

    def text(self) -> str:
        t = self.timing
        lines = [
            f"ran {self.ticks} periods ({self.simulated_s:.1f} s of chair time in {self.wall_s:.1f} s, "
            f"{self.simulated_s / self.wall_s if self.wall_s > 0 else 0:.1f}x real time)",
            f"distance {self.distance_m:.1f} m, peak speed {self.peak_speed_m_s:.2f} m/s "
            f"({self.peak_speed_m_s * 3.6:.1f} km/h), peak pitch {math.degrees(self.peak_pitch_rad):.1f}°",
            f"safety: {len(self.safety_events)} transitions, final state {self.final_state}",
        ]
        lines += [f"  {e}" for e in self.safety_events[:12]]
        if len(self.safety_events) > 12:
            lines.append(f"  … {len(self.safety_events) - 12} more")
        if t:
            lines.append(
                f"loop: period error p50 {t['period_error_p50_us']:.0f} µs, p99 {t['period_error_p99_us']:.0f} µs, "
                f"max {t['period_error_max_us']:.0f} µs; compute mean {t['compute_mean_us']:.0f} µs; "
                f"overruns {t['overruns']} (most in a row {t['max_consecutive_overruns']})")
        if self.record_path:
            lines.append(f"record: {self.record_path} ({self.record_dropped} records dropped)"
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
    if scenario == "one-hand":
        return AssistMode.ONE_HAND
    mode = AssistMode(params["assist.default_mode"])
    if scenario is not None and mode == AssistMode.OFF:
        return AssistMode.CONVENTIONAL   # a simulated chair is there to be assisted
    return mode


class _StopFlag:
    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum: int, _frame: object) -> None:
        self.signal = signum


def run_daemon(opt: DaemonOptions) -> RunSummary:
    params = opt.params
    codec = Codec.load()
    rate = params["loop.rate_hz"]
    check_rate(rate, params["bus.bitrate"], codec)
    period_ns = round(1e9 / rate)
    cfg = core_config(params)
    core = build_core(cfg)
    sim = opt.sim_scenario is not None

    recorder = None
    if opt.record_dir:
        meta = standard_metadata(dbc_text=codec.dbc_text, dbc_name="hfmc.dbc", params=params.as_dict())
        meta["run"] = {"version": __version__, "scenario": opt.sim_scenario or "",
                       "interface": "virtual" if sim else opt.bus.interface}
        recorder = Recorder.start(RecorderConfig(directory=opt.record_dir), meta)

    chair = None
    if sim:
        from hfmcd.runtime.simworld import SimulatedChair
        from hfmcd.sim.scenarios import scenario as get_scenario

        scen = get_scenario(opt.sim_scenario)
        clock = SimulatedClock()
        channel = f"hfmcd-sim-{os.getpid()}-{id(clock)}"
        bus_cfg = BusConfig(interface="virtual", channel=channel, kernel_timestamps=False)
        port = open_bus(bus_cfg, codec=codec, clock_ns=clock.now_ns)
        chair = SimulatedChair(scen, bus_cfg, clock_ns=clock.now_ns, dt=cfg.dt, seed=opt.seed)
        duration = opt.duration_s if opt.duration_s is not None else scen.duration_s
    else:
        clock = MonotonicClock()
        port = open_bus(opt.bus, codec=codec)
        duration = opt.duration_s

    loop = ControlLoop(core=core, codec=codec, port=port, clock=clock, period_ns=period_ns,
                       recorder=recorder, health_timeout_ns=round(params["bus.health_timeout_s"] * 1e9),
                       rx_budget=rx_budget(params["bus.bitrate"], 1.0 / rate),
                       overrun_fraction=params["loop.overrun_fraction"],
                       between=chair.advance if chair else None)
    loop.set_mode(opt.mode if opt.mode is not None else default_mode(params, opt.sim_scenario))

    stop = _StopFlag()
    old = {s: signal.signal(s, stop) for s in (signal.SIGTERM, signal.SIGINT)}
    rt = apply_realtime(opt.realtime) if not sim else None
    summary = RunSummary()
    wall0 = time.monotonic()
    end_tick = None if duration is None else round(duration * rate)
    try:
        while stop.signal is None and (end_tick is None or loop.tick < end_tick):
            if chair is not None and chair.done:
                break
            out = loop.step()
            e = out.estimate
            summary.peak_speed_m_s = max(summary.peak_speed_m_s, abs(e.velocity_m_s))
            summary.peak_pitch_rad = max(summary.peak_pitch_rad, e.pitch_rad)
            if out.safety.transition:
                summary.safety_events.append(f"{loop.tick * 1e-9 * period_ns:8.3f} s  "
                                             f"{out.safety.state.name}: {out.safety.reason}")
            summary.distance_m += abs(e.velocity_m_s) * period_ns * 1e-9
            loop.sleep_to_next()
        # controlled shutdown: ramp out, then disable
        loop.request_stop()
        ramp_ticks = round(SHUTDOWN_RAMP_S * rate)
        for _ in range(ramp_ticks):
            out = loop.step()
            if out.motor_mode != MotorMode.TORQUE or (out.torque_l_nm == 0 and out.torque_r_nm == 0):
                break
            loop.sleep_to_next()
        for side in (Side.L, Side.R):
            port.send(codec.encode(TorqueCommand(side, 0.0, MotorMode.DISABLED)))
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if rt is not None:
            rt.release()
        summary.wall_s = time.monotonic() - wall0
        summary.ticks = loop.tick
        summary.simulated_s = loop.tick * period_ns * 1e-9
        summary.timing = asdict(loop.timing.snapshot())
        summary.final_state = loop.safety_state.name
        if chair is not None:
            chair.close()
        port.close()
        if recorder is not None:
            path = recorder.stats().current_path
            st = recorder.close()
            summary.record_path = st.current_path or path
            summary.record_dropped = st.dropped
            summary.record_fault = st.fault or st.last_fault
    return summary


__all__ = ["DaemonOptions", "RunSummary", "run_daemon", "check_rate", "SafetyState"]
