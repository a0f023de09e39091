"""`hfmcd run`: the daemon (on the configured bus) or, with --sim, against the simulated chair."""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from hfmcd.bus import BusConfig
from hfmcd.types import AssistMode

DEFAULT_CONFIG = "/etc/hfmcd/hfmcd.yaml"
DEFAULT_SOCKET = "/run/hfmcd/control.sock"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run the daemon (or, with --sim, the simulated chair)",
                       description="Run the control loop. With --sim [SCENARIO] the daemon drives the "
                                   "simulated chair on an in-process bus (hfmcd_inproc), as fast as the CPU allows.")
    p.add_argument("--config", metavar="FILE", help=f"YAML parameter file (default {DEFAULT_CONFIG} if it exists)")
    p.add_argument("--interface", default=None, help="python-can interface (default socketcan)")
    p.add_argument("--channel", default=None, help="CAN channel (default can0)")
    p.add_argument("--record-dir", metavar="DIR", help="write MCAP records here (default: records/ with --sim, "
                   "$LOGS_DIRECTORY under systemd, else off)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--duration", type=float, metavar="SECONDS",
                   help="stop after this long; with --sim, longer than the scenario extends it (the rider's "
                        "pattern carries on: hands off for standstill), shorter cuts it")
    p.add_argument("--socket", metavar="PATH", help=f"control socket (default $HFMCD_SOCKET or {DEFAULT_SOCKET})")
    p.add_argument("--state-dir", metavar="DIR", help="where `param save` writes params.yaml and rider profiles "
                   "live, read at start (default $STATE_DIRECTORY, which systemd sets; else none)")
    p.add_argument("--sim", nargs="?", const="tour", metavar="SCENARIO",
                   help="run against the simulated chair: a shipped scenario's name (default tour) or "
                        "a scenario file, FILE.yaml (docs/simulator.md)")
    p.add_argument("--json", action="store_true",
                   help="with --sim: print one JSON object at the end (safety transitions, each scheduled "
                        "fault and when it was detected, the chair's true peaks, tipping, freewheeling) "
                        "instead of the text summary")
    p.add_argument("--mode", choices=[m.name.lower() for m in AssistMode],
                   help="assist mode at start (default: assist.default_mode; with --sim conventional, "
                        "one_hand for the one-hand scenario)")
    p.add_argument("--seed", type=int, help="seed of the simulated chair's noise")
    p.add_argument("--uncalibrated", action="store_true",
                   help="with --sim: do not take the simulated sensors' truth as the chair's calibration "
                        "(then `hfmcd calibrate` does it, as on a new chair)")
    p.add_argument("--realtime", action="store_true",
                   help="with --sim: run in real time (the loop's clock, timing and real-time setup "
                        "as on the chair) instead of as fast as the CPU allows")
    p.add_argument("-v", "--verbose", action="store_true", help="log every safety transition")
    p.set_defaults(func=main)


def load_params(path: str | None):
    from hfmcd.params.tunables import TUNABLES

    if path is None and os.path.exists(DEFAULT_CONFIG):
        path = DEFAULT_CONFIG
    if path is None:
        return TUNABLES.defaults()
    try:
        from hfmcd.params.store import load_config
    except ImportError:  # pragma: no cover - store lands with the operations issue
        from hfmcd.errors import ConfigError
        raise ConfigError("--config needs hfmcd.params.store, which is not installed") from None
    return load_config(path, TUNABLES)


def main(args: argparse.Namespace) -> int:
    from hfmcd.runtime.daemon import DaemonOptions, run_daemon
    from hfmcd.runtime.realtime import RealtimeConfig

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from hfmcd.params.store import load_run_params
    from hfmcd.params.tunables import TUNABLES

    state_dir = args.state_dir or (os.environ.get("STATE_DIRECTORY", "").split(":")[0] or None)
    etc_params, params = load_run_params(args.config, state_dir, TUNABLES)
    bus = BusConfig(interface=args.interface or "socketcan", channel=args.channel or "can0",
                    bitrate=params["bus.bitrate"])
    record_dir = None if args.no_record else (args.record_dir or os.environ.get("LOGS_DIRECTORY")
                                               or ("records" if args.sim else None))
    rt = RealtimeConfig(
        sched_fifo_priority=params["realtime.sched_fifo_priority"],
        lock_memory=params["realtime.lock_memory"],
        cpu_affinity=() if params["realtime.cpu"] < 0 else (params["realtime.cpu"],),
        cpu_dma_latency_us=None if params["realtime.cpu_dma_latency_us"] < 0 else params["realtime.cpu_dma_latency_us"],
        gc_freeze=params["realtime.gc_freeze"])
    if args.json and args.sim is None:
        from hfmcd.errors import ParameterError
        raise ParameterError("--json", True, "needs --sim (the summary of a simulated run)")
    spec = None
    if args.sim is not None:
        from hfmcd.sim.scenario_file import resolve_scenario

        spec = resolve_scenario(args.sim)     # a bad file: ConfigError naming line and key, exit 78
        if args.duration is not None and args.duration > spec.duration_s:
            # a longer run than the scenario: the rider's pattern carries on (hands off,
            # for standstill), so that a simulated chair can be commissioned at leisure
            spec = spec.with_duration(args.duration)
    opt = DaemonOptions(realtime=rt, sim_calibrated=not args.uncalibrated,
        params=params, bus=bus, record_dir=record_dir, duration_s=args.duration,
        sim_scenario=spec, seed=args.seed, sim_realtime=args.realtime,
        mode=AssistMode[args.mode.upper()] if args.mode else None,
        # a simulated chair gets a control socket only when asked for one: the default
        # /run/hfmcd is the service's (RuntimeDirectory) and not writable from a login shell
        socket_path=args.socket or os.environ.get("HFMCD_SOCKET") or (None if args.sim else DEFAULT_SOCKET),
        etc_params=etc_params, state_dir=state_dir,
    )
    summary = run_daemon(opt)
    if args.json:
        from hfmcd.cli.run_json import run_json

        print(json.dumps(run_json(summary, spec), allow_nan=False), file=sys.stdout)
    else:
        print(summary.text(), file=sys.stdout)
    return 0
