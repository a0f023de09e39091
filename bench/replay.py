"""Benchmark of ``hfmcd replay``: offline replay speed as a multiple of real time.

Run: .venv/bin/python bench/replay.py [LOG.mcap] [--seconds S] [--scenario NAME] [--repeat N]

Without LOG, records S seconds (default 30) of a simulated scenario (default tour) at the
default 500 Hz first. Prints, from one run on this machine:

1. the end-to-end ``run_replay(check=True)`` (what ``hfmcd replay --check`` does): ticks,
   wall time, and the multiple of real time (goal: 30x at 500 Hz), best of N, read in the
   replay's own process and read ahead by a second process (``prefetch``), interleaved,
   with the CPU time each used;
2. the per-tick breakdown, each stage timed alone over the same ticks (µs per tick and
   its share of their sum):
   - read: the record's chunks decompressed and parsed, the replay's channels picked
     (``RecordReader.raw_messages``; every record of a chunk is parsed, CAN frames too);
   - decode: ``json.loads`` and ``tick_input_from_dict`` of each `/tick`;
   - core.step: the pure core on the decoded inputs;
   - shape + encode: the loop's record shapes and their JSON (``command_record`` ...);
   - compare: the replayed JSON against the recorded bytes;
3. the same figures as ratios: how far the replay is from the core alone.

Figures vary with the machine's load (2 shared vCPUs here); the ratios in one run are what
counts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hfmcd.core import build_core  # noqa: E402
from hfmcd.params.mapping import core_config  # noqa: E402
from hfmcd.params.tunables import TUNABLES  # noqa: E402
from hfmcd.record import open_record, tick_input_from_dict  # noqa: E402
from hfmcd.replay import ReplaySource, run_replay  # noqa: E402
from hfmcd.replay.engine import encode  # noqa: E402
from hfmcd.replay.source import REPLAY_TOPICS  # noqa: E402

GOAL = 30.0


def make_record(directory: str, scenario: str, seconds: float) -> Path:
    from hfmcd.runtime.daemon import DaemonOptions, Session

    session = Session(DaemonOptions(params=TUNABLES.defaults(), record_dir=directory,
                                    sim_scenario=scenario, duration_s=seconds, shutdown_max_s=0.2))
    try:
        session.run()
    finally:
        summary = session.close()
    return Path(summary.record_path)


def _cpu_s() -> float:
    """CPU time of this process and its finished children, s."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def clock(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def breakdown(path: Path) -> tuple[int, dict[str, float]]:
    """Seconds spent in each stage over the whole record, each stage run alone."""
    raw: list[tuple[str, int, bytes]] = []

    def read() -> None:
        with open_record(path) as r:
            raw.extend(r.raw_messages(REPLAY_TOPICS))

    t_read = clock(read)
    tick_json = [d for topic, _, d in raw if topic == "/tick"]
    recorded = {topic: [d for tp, _, d in raw if tp == topic] for topic in ("/command", "/state")}
    inputs = []
    t_decode = clock(lambda: inputs.extend(tick_input_from_dict(json.loads(d)) for d in tick_json))
    with ReplaySource(path) as src:
        params = src.params
    core = build_core(core_config(params))
    outputs = []

    def step() -> None:
        s = core.initial_state()
        for ti in inputs:
            s, out = core.step(s, ti)
            outputs.append(out)

    t_step = clock(step)
    from hfmcd.runtime.loop import command_record, safety_key, safety_record, state_record

    encoded: list[tuple[bytes | None, bytes | None]] = []

    def shape() -> None:
        key = None
        for out in outputs:
            encoded.append((encode(command_record(out)), encode(state_record(out))))
            k = safety_key(out)
            if k != key or out.safety.transition:
                key = k
                encode(safety_record(out))

    t_shape = clock(shape)
    same = []
    t_compare = clock(lambda: same.extend(
        c == rc and s == rs for (c, s), rc, rs in zip(encoded, recorded["/command"], recorded["/state"])))
    assert all(same), "the replayed outputs differ from the record"
    return len(inputs), {"read": t_read, "decode": t_decode, "core.step": t_step,
                         "shape + encode": t_shape, "compare": t_compare}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", nargs="?", help="a record (default: make one)")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--scenario", default="tour")
    ap.add_argument("--repeat", type=int, default=2, help="end-to-end runs; the best is reported")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.log) if args.log else make_record(tmp, args.scenario, args.seconds)
        print(f"record: {path} ({path.stat().st_size / 1e6:.1f} MB)")
        best: dict[bool, Any] = {}
        cpu: dict[bool, float] = {}
        for _ in range(max(1, args.repeat)):
            for prefetch in (False, True):
                c0 = _cpu_s()
                res = run_replay(path, check=True, prefetch=prefetch)
                used = _cpu_s() - c0
                if not res.ok:
                    print(f"check FAILED: {res.failure}")
                    return 1
                if prefetch not in best or res.elapsed_s < best[prefetch].elapsed_s:
                    best[prefetch], cpu[prefetch] = res, used
        print("\n1. end to end (hfmcd replay --check), best of", max(1, args.repeat))
        for prefetch, res in best.items():
            x = res.real_time_factor
            print(f"   {'read ahead by a 2nd process' if prefetch else 'read in the same process':<28} "
                  f"{res.ticks} ticks = {res.ticks * res.period_s:.1f} s at {1 / res.period_s:g} Hz in "
                  f"{res.elapsed_s:.2f} s: {x:5.1f}x real time (goal {GOAL:g}x: {'met' if x >= GOAL else 'NOT met'}); "
                  f"CPU {cpu[prefetch]:.2f} s ({res.ticks * res.period_s / cpu[prefetch]:.1f}x by CPU time, which "
                  "other work on the machine inflates less)")
        print(f"   prefetch / same process: {best[False].elapsed_s / best[True].elapsed_s:.2f}x the speed, "
              f"{cpu[True] / cpu[False]:.2f}x the CPU time (the machine's other load decides which wins)")
        best_run = max(best.values(), key=lambda r: r.real_time_factor)
        n, stages = breakdown(path)
        total = sum(stages.values())
        print(f"\n2. per tick, each stage alone over the same {n} ticks:")
        for name, t in stages.items():
            print(f"   {name:<15} {t / n * 1e6:8.1f} µs  {t / total:6.1%}")
        period = best_run.period_s
        print(f"   {'sum':<15} {total / n * 1e6:8.1f} µs  -> {n * period / total:.1f}x real time")
        core_only = n * period / stages["core.step"]
        print(f"\n3. ratios: core.step alone would run at {core_only:.1f}x real time; the best end-to-end "
              f"replay reaches {best_run.real_time_factor / core_only:.2f} of that; the stages outside the "
              f"core cost {(total - stages['core.step']) / stages['core.step']:.2f}x the core's time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
