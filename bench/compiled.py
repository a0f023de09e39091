"""The compiled core against the pure-Python core (docs/performance.md), in one run.

Run: .venv/bin/python bench/compiled.py [--rounds 5] [--seconds 10]

Both builds cannot live in one interpreter (the compiled modules replace the source ones
at import), so each round runs the same work in two fresh interpreters, this build and
``HFMCD_PURE=1``, back to back in alternating order (ABBA), and the ratio pure / compiled
is taken within the round; the median of those ratios and their spread are printed, so a
burst of other work on the machine spoils one round, not the result:

1. ``core.step`` alone over the same recorded inputs (the level scenario in closed loop,
   conventional assist): µs per step, the fastest of 3 passes;
2. the closed loop of core and simulated chair without a bus
   (:func:`hfmcd.sim.closedloop.run_closed_loop`): µs per period;
3. ``hfmcd run --sim`` (the daemon, the in-process bus, the simulated chair; recording
   off), the tour: chair seconds per second of this process's CPU time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def worker(seconds: float) -> dict:
    import hfmcd
    from hfmcd.core import CoreConfig, build_core
    from hfmcd.params.tunables import TUNABLES
    from hfmcd.runtime.daemon import DaemonOptions, Session
    from hfmcd.sim.closedloop import run_closed_loop
    from hfmcd.sim.scenarios import scenario
    from hfmcd.types import AssistMode

    cfg = CoreConfig()
    t0 = time.process_time()
    inputs = [s.tick_input for s in run_closed_loop(scenario("level"), cfg, AssistMode.CONVENTIONAL,
                                                   duration_s=seconds)]
    loop_us = (time.process_time() - t0) / len(inputs) * 1e6
    core = build_core(cfg)
    best = float("inf")
    for _ in range(3):
        s = core.initial_state()
        t0 = time.perf_counter()
        for ti in inputs:
            s, _ = core.step(s, ti)
        best = min(best, time.perf_counter() - t0)
    session = Session(DaemonOptions(params=TUNABLES.defaults(), sim_scenario="tour", duration_s=seconds,
                                    record_dir=None))
    c0 = time.process_time()
    try:
        session.run()
    finally:
        summary = session.close()
    sim_x = summary.simulated_s / (time.process_time() - c0)
    return {"build": hfmcd.BUILD, "core_us": best / len(inputs) * 1e6, "loop_us": loop_us, "sim_x": sim_x}


def run_one(pure: bool, seconds: float) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "HFMCD_PURE"}
    if pure:
        env["HFMCD_PURE"] = "1"
    out = subprocess.run([sys.executable, __file__, "--worker", "--seconds", str(seconds)],
                         env=env, capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=10.0, help="chair seconds each part runs")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.seconds)))
        return 0
    rows: list[tuple[dict, dict]] = []
    for k in range(args.rounds):
        order = (False, True) if k % 2 == 0 else (True, False)
        got = {pure: run_one(pure, args.seconds) for pure in order}
        rows.append((got[False], got[True]))
    compiled_build = rows[0][0]["build"]
    print(f"this build: {compiled_build}; baseline: {rows[0][1]['build']}; {args.rounds} rounds (ABBA), "
          f"{args.seconds:g} s of chair time per part")
    if compiled_build != "compiled":
        print("the core is not compiled here: nothing to compare (docs/performance.md)")
        return 1

    def report(label: str, key: str, unit: str, higher_is_better: bool) -> None:
        c = [r[0][key] for r in rows]
        p = [r[1][key] for r in rows]
        ratios = [(ci / pi) if higher_is_better else (pi / ci) for ci, pi in zip(c, p)]
        print(f"{label:<46} compiled {statistics.median(c):8.2f} {unit:<6} pure {statistics.median(p):8.2f} "
              f"{unit:<6} speed-up {statistics.median(ratios):.2f}x ({min(ratios):.2f}..{max(ratios):.2f})")

    report("core.step (level, conventional)", "core_us", "µs", False)
    report("closed loop, core + simulated chair, no bus", "loop_us", "µs", False)
    report("hfmcd run --sim tour (x real time by CPU)", "sim_x", "x", True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
