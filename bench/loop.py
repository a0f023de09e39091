"""Benchmark of the daemon's loop: real-time timing, simulated-clock speed, CPU, memory.

Run: .venv/bin/python bench/loop.py [--quick] [--fifo] [--parts 1234]

Prints, from one run on this machine (timing figures as ratios to baselines run alongside,
interleaved round by round so that the machine's drift falls on every case alike):

1. Real time (MonotonicClock, absolute deadlines) at 200 and 500 Hz: period error p50 /
   p99 / p99.9 / max and overruns (a wake-up later than half a period, or compute longer
   than a period: what the safety's overrun count sees) of
   - a bare sleep loop at the same rate (the machine's floor);
   - the daemon (``Session`` with ``sim_realtime``: core, in-process bus, the simulated
     chair in the loop's ``between`` hook), recording off;
   - the same with recording on;
   each as a ratio to the bare loop. Recording on against off (the acceptance check:
   within 5 %) is judged robustly on a shared machine: each round runs off and on back to
   back (in alternating order, ABBA), the ratio on/off of each percentile is taken *within
   the round*, and the median of those per-round ratios is printed with their spread —
   a burst of other work on the machine spoils one round's ratio, not the median. The
   same for the compute time (the loop's own work, which recording adds to directly).
   Each round is a fresh session from the start of the tour.
2. CPU share of one core at 500 Hz with recording on, from those rounds: the loop's
   process without the simulated chair's own time (measured around ``between``), the
   chair, and the record writer process.
3. Simulated-clock speed (``hfmcd run --sim``): chair seconds per wall second for the tour
   at 500 Hz, with python-can's ``virtual`` bus and with the in-process bus
   (``hfmcd_inproc``), recording off and on, in interleaved rounds: the median speed of
   each case (by wall time and by the loop process's CPU time, which other work on the
   machine inflates less) and the median of the per-round ratios; then where the time
   goes: each part's time per period, timed around its call, and a cProfile of the same
   run grouped by package.
4. Resident memory over a 10-minute simulated run with recording on (a rider pushing
   strokes all the time on level ground), sampled every 30 s of chair time: first, last,
   peak and the growth after the first minute.

``--quick``: fewer and shorter rounds, 2 minutes of chair time for part 4 (about a minute
in all). ``--fifo``: SCHED_FIFO 50, CPU 0 and /dev/cpu_dma_latency 0 for the loop, the
record writer on the other CPUs (DESIGN.md section 7, docs/record.md), as the chair's
real-time setup would be.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hfmcd.bus import BusConfig, open_bus  # noqa: E402
from hfmcd.bus.inproc import INTERFACE as INPROC  # noqa: E402
from hfmcd.params.tunables import TUNABLES  # noqa: E402
from hfmcd.runtime.clock import MonotonicClock  # noqa: E402
from hfmcd.runtime.daemon import DaemonOptions, Session  # noqa: E402
from hfmcd.runtime.realtime import RealtimeConfig, apply_realtime  # noqa: E402
from hfmcd.runtime.timing import LoopTiming  # noqa: E402
from hfmcd.sim.rider import PushStrokes  # noqa: E402
from hfmcd.sim.scenarios import Scenario, level_course  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")
# a rider who never stops pushing (memory over a long run sees every state change there is)
ENDLESS = Scenario("endless-strokes", 3600.0, level_course(),
                   PushStrokes(peak_nm=18.0, start_s=1.0, variability=0.1, seed=7), seed=7)


def params(rate_hz: float):
    return TUNABLES.defaults().with_changes({"loop.rate_hz": float(rate_hz)})


def proc_cpu_s(pid: int) -> float:
    """utime + stime of a process, seconds (/proc/PID/stat fields 14, 15)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


# -- part 1 and 2: real time -----------------------------------------------------------------

class Raw:
    """The period errors of a round at 1 µs resolution (LoopTiming keeps 10 µs bins), with
    the overruns LoopTiming counted."""

    def __init__(self, timing: LoopTiming) -> None:
        self.timing = timing
        self.lateness_ns: list[int] = []
        self.compute_ns: list[int] = []
        record = timing.record

        def keep(lateness_ns: int, compute_ns: int) -> None:
            self.lateness_ns.append(lateness_ns)
            self.compute_ns.append(compute_ns)
            record(lateness_ns, compute_ns)
        timing.record = keep  # type: ignore[method-assign]


def bare_round(rate_hz: float, seconds: float) -> Raw:
    """Sleep to absolute deadlines and do nothing: the machine's own timing floor."""
    period = round(1e9 / rate_hz)
    clock = MonotonicClock()
    raw = Raw(LoopTiming(period))
    t0 = clock.now_ns() + period
    for k in range(round(seconds * rate_hz)):
        deadline = t0 + k * period
        clock.sleep_until(deadline)
        start = clock.now_ns()
        raw.timing.record(start - deadline, clock.now_ns() - start)
    return raw


class Round:
    """One real-time round of the daemon; its timing, and CPU split into loop and chair."""

    def __init__(self, rate_hz: float, seconds: float, record_dir: str | None,
                 rt: RealtimeConfig = RealtimeConfig()) -> None:
        s = Session(DaemonOptions(params=params(rate_hz), sim_scenario="tour", record_dir=record_dir,
                                  sim_realtime=True, shutdown_max_s=0.0, realtime=rt))
        use_bus(s, INPROC)
        chair_cpu = [0.0]
        advance = s.loop.between
        assert advance is not None

        def timed_advance(tick: int) -> None:
            t = time.thread_time()
            advance(tick)
            chair_cpu[0] += time.thread_time() - t

        s.loop.between = timed_advance
        self.raw = Raw(s.loop.timing)
        writer_pid = s.recorder.pid if s.recorder is not None else None
        writer0 = proc_cpu_s(writer_pid) if writer_pid else 0.0
        wall, cpu = time.monotonic(), time.process_time()
        for _ in range(round(seconds * rate_hz)):
            s.step()
        self.wall_s = time.monotonic() - wall
        self.cpu_s = time.process_time() - cpu
        self.chair_cpu_s = chair_cpu[0]
        self.writer_cpu_s = (proc_cpu_s(writer_pid) - writer0) if writer_pid else 0.0
        self.snapshot = s.loop.timing.snapshot()
        self.armed = s.loop.safety_state.name
        summary = s.close()
        self.dropped = summary.record_dropped


def merge(raws: list[Raw]) -> dict[str, float]:
    """Rounds together: percentiles of all their period errors (µs), overruns summed."""
    lat = np.sort(np.concatenate([np.asarray(r.lateness_ns[1:], dtype=float) for r in raws])) / 1e3
    snaps = [r.timing.snapshot() for r in raws]
    n = sum(s.ticks for s in snaps)
    return {
        "p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
        "p999": float(np.percentile(lat, 99.9)), "max": float(lat[-1]),
        "overruns": sum(s.overruns for s in snaps), "ticks": n,
        "in_a_row": max(s.max_consecutive_overruns for s in snaps),
        "compute_mean": sum(s.compute_mean_us * s.ticks for s in snaps) / max(1, n),
    }


def ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if b > 0 else "-"


PCTS = (("p50", 50.0), ("p99", 99.0), ("p99.9", 99.9))


def percentiles_us(values_ns: list[int]) -> dict[str, float]:
    a = np.asarray(values_ns[1:], dtype=float) / 1e3      # the first period starts the clock
    return {name: float(np.percentile(a, p)) for name, p in PCTS}


def ratio_line(label: str, ratios: list[dict[str, float]]) -> str:
    """The median of per-round ratios, with their spread (min..max over the rounds)."""
    parts = []
    for name, _ in PCTS:
        r = np.array([x[name] for x in ratios if math.isfinite(x[name])])
        parts.append(f"{name} {np.median(r):5.2f} ({r.min():.2f}..{r.max():.2f})" if r.size else f"{name} -")
    return f"  {label:34} " + "   ".join(parts)


def per_round_ratio(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    return {k: (a[k] / b[k] if b[k] > 0 else math.nan) for k in a}


def bench_realtime(rates: list[float], rounds: int, seconds: float, tmp: Path,
                   rt: RealtimeConfig) -> None:
    print(f"\n1. Real time, {rounds} interleaved rounds of {seconds:g} s per case "
          "(each daemon round a fresh session from the start of the tour)")
    cpu_rows: list[Round] = []
    for rate in rates:
        cases: dict[str, list[Any]] = defaultdict(list)
        on_off: list[dict[str, float]] = []
        on_off_compute: list[dict[str, float]] = []
        off_bare: list[dict[str, float]] = []
        for r in range(rounds):
            bare = bare_round(rate, seconds)
            cases["bare sleep loop"].append(bare)
            # ABBA: off first in even rounds, on first in odd ones, so that a drift of the
            # machine within a round falls on both cases alike over the rounds
            order = (None, "on") if r % 2 == 0 else ("on", None)
            got = {}
            for which in order:
                got[which] = Round(rate, seconds, str(tmp / f"rt-{rate:g}-{r}") if which else None, rt)
            off, on = got[None], got["on"]
            cases["daemon, recording off"].append(off)
            cases["daemon, recording on"].append(on)
            if rate == 500:
                cpu_rows.append(on)
            on_off.append(per_round_ratio(percentiles_us(on.raw.lateness_ns), percentiles_us(off.raw.lateness_ns)))
            on_off_compute.append(per_round_ratio(percentiles_us(on.raw.compute_ns),
                                                  percentiles_us(off.raw.compute_ns)))
            off_bare.append(per_round_ratio(percentiles_us(off.raw.lateness_ns), percentiles_us(bare.lateness_ns)))
        m = {k: merge([v.raw if isinstance(v, Round) else v for v in vs]) for k, vs in cases.items()}
        base, off, on = m["bare sleep loop"], m["daemon, recording off"], m["daemon, recording on"]
        print(f"\n  {rate:g} Hz (period {1e6 / rate:.0f} µs): period error, µs (ratio to the bare loop), "
              "all rounds pooled")
        print(f"  {'case':24} {'p50':>13} {'p99':>14} {'p99.9':>14} {'max':>8} {'overruns':>16} {'compute':>8}")
        for name, x in m.items():
            print(f"  {name:24} {x['p50']:6.1f} ({ratio(x['p50'], base['p50']):>4}) "
                  f"{x['p99']:6.0f} ({ratio(x['p99'], base['p99']):>5}) "
                  f"{x['p999']:6.0f} ({ratio(x['p999'], base['p999']):>5}) {x['max']:8.0f} "
                  f"{x['overruns']:6d}/{x['ticks']:<6d}({x['in_a_row']:2d}) {x['compute_mean']:8.0f}")
        print(f"  median of the {rounds} per-round ratios (min..max over the rounds):")
        print(ratio_line("period error, recording on / off", on_off))
        print(ratio_line("compute time, recording on / off", on_off_compute))
        print(ratio_line("period error, off / bare loop", off_bare))
        print(f"  goal: recording on within 5 % of off (ratios <= 1.05); overruns on/off "
              f"{ratio(on['overruns'], off['overruns'])}; states at the end of the rounds: "
              f"{sorted({r.armed for r in cases['daemon, recording on']})}")
    if cpu_rows:
        wall = sum(r.wall_s for r in cpu_rows)
        loop = sum(r.cpu_s - r.chair_cpu_s for r in cpu_rows)
        chair = sum(r.chair_cpu_s for r in cpu_rows)
        writer = sum(r.writer_cpu_s for r in cpu_rows)
        print(f"\n2. CPU at 500 Hz, recording on ({wall:.1f} s of rounds): share of one core")
        print(f"  daemon loop process without the simulated chair {loop / wall:6.1%}   (goal: under 25 %)")
        print(f"  record writer process                           {writer / wall:6.1%}")
        print(f"  daemon in all (loop + writer)                   {(loop + writer) / wall:6.1%}")
        print(f"  the simulated chair (between hook, not the daemon) {chair / wall:6.1%}")


# -- part 3: simulated clock -----------------------------------------------------------------

PARTS = (
    ("core.step (estimation, control, safety)", lambda s: (s.loop.core, "step")),
    ("daemon port.send (in-process bus)", lambda s: (s.port, "send")),
    ("daemon port.drain", lambda s: (s.port, "drain")),
    ("tick builder: decode + E2E", lambda s: (s.loop.builder, "add")),
    ("recorder.write_batch", lambda s: (s.loop.recorder, "write_batch")),
    ("chair: nodes (decode, encode, fault pipeline)", lambda s: (s.chair.nodes, "on_frame")),
    ("chair: port.send (in-process bus)", lambda s: (s.chair.port, "send")),
    ("chair: port.drain", lambda s: (s.chair.port, "drain")),
    ("chair: plant + sensors", lambda s: (s.chair.source, "advance")),
)


def use_bus(s: Session, interface: str) -> None:
    """Put the session's daemon and simulated chair on a fresh channel of `interface`
    (``virtual``: python-can's, a deep copy per frame and receiver; ``hfmcd_inproc``: the
    project's, shared frames). Before any frame was sent, so nothing is lost."""
    assert s.chair is not None and s.port is not None
    old = s.port.config
    cfg = BusConfig(interface=interface, channel=f"{old.channel}-{interface}-{id(s)}",
                    kernel_timestamps=False)
    s.port.close()
    s.chair.port.close()
    s.port = s.loop.port = open_bus(cfg, codec=s.codec, clock_ns=s.clock.now_ns)
    s.chair.port = open_bus(cfg, accept_ids=s.chair.nodes.rx_ids, clock_ns=s.clock.now_ns)


class _StandIn:
    """``inner`` with one method replaced (for objects whose methods cannot be set)."""

    def __init__(self, inner: Any, attr: str, replacement: Callable[..., Any]) -> None:
        self._inner = inner
        setattr(self, attr, replacement)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def sim_run(seconds: float, record_dir: str | None, wrap: bool = False,
            profile: cProfile.Profile | None = None, interface: str = INPROC) -> dict[str, Any]:
    """One simulated-clock run of the tour: wall and CPU time (this process: the loop and
    the chair; the writer process's apart), and with `wrap` each part's time."""
    s = Session(DaemonOptions(params=params(500), sim_scenario="tour", record_dir=record_dir,
                              duration_s=seconds, shutdown_max_s=0.0))
    use_bus(s, interface)
    acc: dict[str, float] = defaultdict(float)
    if wrap:
        for name, where in PARTS:
            obj, attr = where(s)
            f = getattr(obj, attr)

            def timed(*a: Any, _f: Callable[..., Any] = f, _n: str = name, **k: Any) -> Any:
                t = time.perf_counter()
                try:
                    return _f(*a, **k)
                finally:
                    acc[_n] += time.perf_counter() - t
            try:
                setattr(obj, attr, timed)
            except AttributeError:
                # a compiled class's methods cannot be replaced (docs/performance.md): the
                # loop's core is then timed through a stand-in that forwards the rest
                assert obj is s.loop.core, name
                s.loop.core = _StandIn(obj, attr, timed)
        # the chair's advance was bound into the loop before the wrap: rebind
        s.loop.between = s.chair.advance
    n = round(seconds * 500)
    writer_pid = s.recorder.pid if s.recorder is not None else None
    writer0 = proc_cpu_s(writer_pid) if writer_pid else 0.0
    t, c = time.perf_counter(), time.process_time()
    if profile is not None:
        profile.enable()
    for _ in range(n):
        s.loop.step()
        s.loop.sleep_to_next()
    if profile is not None:
        profile.disable()
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    writer = (proc_cpu_s(writer_pid) - writer0) if writer_pid else 0.0
    summary = s.close()
    return {"wall": wall, "cpu": cpu, "writer": writer, "n": n, "acc": acc, "dropped": summary.record_dropped}


def group_of(filename: str) -> str:
    f = filename.replace("\\", "/")
    for key, group in (("/hfmcd/estimation/", "hfmcd core"), ("/hfmcd/control/", "hfmcd core"),
                       ("/hfmcd/safety/", "hfmcd core"), ("/hfmcd/core.py", "hfmcd core"),
                       ("/hfmcd/sim/nodes", "simulated nodes"), ("/hfmcd/sim/sources", "simulated nodes"),
                       ("/hfmcd/sim/", "plant, sensors, rider"), ("/hfmcd/protocol/", "protocol codec"),
                       ("/hfmcd/bus/inproc", "in-process bus"), ("/hfmcd/bus/", "bus adapter"), ("/hfmcd/runtime/", "runtime (loop, tick builder, chair glue)"),
                       ("/hfmcd/record/", "recorder (loop side)"), ("/can/", "python-can"),
                       ("/copy.py", "python-can (deepcopy per frame)"), ("/copyreg.py", "python-can (deepcopy per frame)"),
                       ("/queue.py", "python-can (virtual bus queues)"), ("/threading.py", "python-can (virtual bus queues)")):
        if key in f:
            return group
    return "other (builtins, stdlib)"


def bench_sim(seconds: float, rounds: int, tmp: Path) -> None:
    print(f"\n3. Simulated clock, tour at 500 Hz, first {seconds:g} s of chair time, {rounds} interleaved "
          "rounds per case")
    cases = [("virtual", None), (INPROC, None), ("virtual", "on"), (INPROC, "on")]
    runs: dict[tuple[str, str | None], list[dict[str, Any]]] = defaultdict(list)
    for r in range(rounds):
        for bus, rec in (cases if r % 2 == 0 else cases[::-1]):
            runs[bus, rec].append(sim_run(seconds, str(tmp / f"sim-{r}-{bus}") if rec else None, interface=bus))
    print(f"  {'bus, recording':28} {'x real time (wall)':>19} {'x by CPU time':>14} {'µs a period':>12} "
          f"{'writer CPU':>11}   (medians; goal 20x)")
    for (bus, rec), rs in runs.items():
        wall = float(np.median([x["wall"] for x in rs]))
        cpu = float(np.median([x["cpu"] for x in rs]))
        wr = float(np.median([x["writer"] for x in rs]))
        dropped = sum(x["dropped"] for x in rs)
        print(f"  {bus + ', ' + ('on' if rec else 'off'):28} {seconds / wall:19.2f} {seconds / cpu:14.2f} "
              f"{wall / rs[0]['n'] * 1e6:12.0f} {wr / wall:10.0%}" + (f"   {dropped} records dropped" if dropped else ""))

    def med_ratio(a: tuple[str, str | None], b: tuple[str, str | None], key: str) -> str:
        rr = [x[key] / y[key] for x, y in zip(runs[b], runs[a])]   # time of b / time of a = speed a/b
        return f"{np.median(rr):.2f} ({min(rr):.2f}..{max(rr):.2f})"
    print("  median of the per-round speed ratios (min..max), by wall time and by CPU time:")
    for label, a, b in (("in-process / virtual, recording off", (INPROC, None), ("virtual", None)),
                        ("in-process / virtual, recording on", (INPROC, "on"), ("virtual", "on")),
                        ("recording on / off, in-process bus", (INPROC, "on"), (INPROC, None))):
        print(f"    {label:38} wall {med_ratio(a, b, 'wall')}   CPU {med_ratio(a, b, 'cpu')}")
    res = sim_run(seconds, None, wrap=True)
    wall, n, acc = res["wall"], res["n"], res["acc"]
    print(f"  where the time goes, timed around each call ({wall / n * 1e6:.0f} µs a period, recording off):")
    for name, v in sorted(acc.items(), key=lambda kv: -kv[1]):
        print(f"    {name:48} {v / n * 1e6:6.1f} µs {v / wall:6.1%}")
    rest = wall - sum(acc.values())
    print(f"    {'loop glue (records, timing, between hook)':48} {rest / n * 1e6:6.1f} µs {rest / wall:6.1%}")
    prof = cProfile.Profile()
    sim_run(min(seconds, 4.0), None, profile=prof)
    st = pstats.Stats(prof)
    groups: dict[str, float] = defaultdict(float)
    total = 0.0
    for (filename, _line, _fn), (_cc, _nc, tt, _ct, _callers) in st.stats.items():  # type: ignore[attr-defined]
        groups[group_of(filename)] += tt
        total += tt
    print("  cProfile of the same loop, own time by package (the profiler inflates small calls):")
    for g, v in sorted(groups.items(), key=lambda kv: -kv[1]):
        print(f"    {g:48} {v / total:6.1%}")


# -- part 4: memory --------------------------------------------------------------------------

def bench_memory(minutes: float, tmp: Path) -> None:
    seconds = minutes * 60.0
    print(f"\n4. Resident memory, {minutes:g} min of chair time at 500 Hz, recording on, "
          "simulated clock (a rider pushing all the time)")
    s = Session(DaemonOptions(params=params(500), sim_scenario=ENDLESS, record_dir=str(tmp / "mem"),
                              duration_s=seconds, shutdown_max_s=0.0))
    every = round(30.0 * 500)
    samples: list[tuple[float, float]] = [(0.0, rss_mb())]
    wall = time.monotonic()
    for k in range(1, round(seconds * 500) + 1):
        s.loop.step()
        s.loop.sleep_to_next()
        if k % every == 0:
            samples.append((k / 500, rss_mb()))
    wall = time.monotonic() - wall
    summary = s.close()
    print("  " + "  ".join(f"{t:4.0f} s {mb:5.1f}" for t, mb in samples))
    after = [mb for t, mb in samples if t >= 60.0]
    growth = after[-1] - after[0] if len(after) > 1 else float("nan")
    span_h = (samples[-1][0] - 60.0) / 3600.0
    print(f"  first {samples[0][1]:.1f} MB, last {samples[-1][1]:.1f} MB, peak {max(m for _, m in samples):.1f} MB "
          f"(goal: under 150 MB); after the first minute {growth:+.1f} MB "
          f"({growth / span_h if span_h > 0 else float('nan'):+.1f} MB per hour of chair time)")
    print(f"  ran in {wall:.0f} s; record: {summary.record_written} written, {summary.record_dropped} dropped, "
          f"final state {summary.final_state}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short version (about a minute)")
    parser.add_argument("--fifo", action="store_true", help="SCHED_FIFO 50 + cpu_dma_latency 0 for part 1")
    parser.add_argument("--parts", default="1234", help="which parts to run, e.g. 34 (2 comes with 1)")
    args = parser.parse_args()
    cfg = RealtimeConfig(sched_fifo_priority=50 if args.fifo else 0,
                         cpu_affinity=(0,) if args.fifo else (),
                         cpu_dma_latency_us=0 if args.fifo else None)
    rt = apply_realtime(cfg)
    print(f"bench/loop.py on {os.cpu_count()} CPUs, Python {sys.version.split()[0]}, load average "
          f"{os.getloadavg()[0]:.2f} (other work on the machine inflates every figure); real-time setup: "
          f"{', '.join(rt.applied) or 'none'}{'; refused: ' + '; '.join(rt.warnings) if rt.warnings else ''}")
    with tempfile.TemporaryDirectory(prefix="hfmcd-bench-loop-") as d:
        tmp = Path(d)
        if "1" in args.parts:
            bench_realtime([200.0, 500.0], 3 if args.quick else 8, 1.5 if args.quick else 2.5, tmp, cfg)
        if "3" in args.parts:
            bench_sim(4.0 if args.quick else 12.0, 2 if args.quick else 4, tmp)
        if "4" in args.parts:
            bench_memory(2.0 if args.quick else 10.0, tmp)
    rt.release()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
