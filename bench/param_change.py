"""Benchmark of a live parameter change: the loop thread's share of it, against the
in-loop rebuild it replaced (docs/daemon.md, "Live parameter changes").

Run: .venv/bin/python bench/param_change.py [--quick] [--changes N]

One process, one daemon session (the simulated chair standing still, conventional assist,
ACTIVE) with its control service; ``N`` changes of ``feedforward.alpha``, each to a value
not used before (no core cached for it). For each change, interleaved:

1. **before** — what the loop thread paid for a change until now: the core built in it,
   ``build_core(core_config(params))``, timed around the call;
2. **now** — the loop thread's share of the same kind of change: ``ControlService.submit``
   (queued) plus every ``ParamChanges.poll`` of the periods until the change is in force
   (handing the batch to the builder, the periods it is built in, the swap, the `/params`
   record and the outcome), each timed around the call, in all and the most of it in one
   period (what a deadline sees). Between periods the loop sleeps
   1.7 ms, the idle part of a 2 ms period (compute ~0.3 ms), so that the builder thread
   runs when the real loop would let it.

Printed: percentiles of both (µs; CPU time of the loop thread, and wall time, which
includes its waits for the GIL), their ratio, the builder's wall time per change and its
longest hold of the GIL. Then the correctness check: after each change the loop's core and
state step the last periods' inputs again beside a core built directly from the new
parameters (``Core(core_config(...))``, not the cache), and the outputs and states must be
equal bit for bit; and a live change must have kept the loop's state object.

``--quick``: 30 changes (a few seconds). Exit 1 when a figure cannot be computed (a change
refused, none measured) or the correctness check fails.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# as `hfmcd run` does (hfmcd/cli/main.py), before numpy loads: a threaded BLAS makes the
# small matrices of a build many times slower on a loaded machine
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

IDLE_S = 0.0017       # the loop's sleep in a 2 ms period (module docstring)
REPLAYED = 20         # periods stepped again by the correctness check
MAX_PERIODS = 5000    # periods a change may take to be in force before the bench gives up


class Failed(Exception):
    """The bench cannot give its figure."""


def _session():
    from hfmcd.params.tunables import TUNABLES
    from hfmcd.runtime.daemon import DaemonOptions, Session
    from hfmcd.runtime.service import ControlService
    from hfmcd.types import AssistMode, SafetyState

    session = Session(DaemonOptions(params=TUNABLES.defaults(), sim_scenario="standstill",
                                    mode=AssistMode.CONVENTIONAL, duration_s=None))
    svc = ControlService.attach(session, socket_path=None, etc_params=session.options.params, state_dir=None,
                                notifier=None)
    for _ in range(2000):
        if session.step().safety.state == SafetyState.ACTIVE:
            return session, svc
    raise Failed("the simulated chair did not become ACTIVE")


def _check(session, params, inputs, kept_state: bool) -> None:
    """The swapped core and carried state against a core built directly (module docstring)."""
    from hfmcd.core import Core
    from hfmcd.params.mapping import core_config

    loop = session.loop
    if not kept_state:
        raise Failed("the live change did not keep the loop's state")
    direct = Core(core_config(params))
    a = b = loop.state
    for ti in inputs:
        a, out_a = loop.core.step(a, ti)
        b, out_b = direct.step(b, ti)
        if out_a != out_b or a != b:
            raise Failed(f"tick {ti.tick}: the swapped core and a core built from the new parameters differ")


def run(n: int) -> dict[str, np.ndarray | int]:
    from hfmcd.core import build_core
    from hfmcd.params.mapping import core_config

    session, svc = _session()
    loop, changes = session.loop, svc.changes
    polls: list[tuple[int, int]] = []     # (wall, CPU of the loop thread) of each poll, ns
    real_poll, real_swap = changes.poll, changes._swap
    kept: list[bool] = []

    def timed_poll(in_standby: bool) -> None:
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        real_poll(in_standby)
        polls.append((time.perf_counter_ns() - t0, time.thread_time_ns() - c0))

    def watched_swap(built):
        before = loop.state
        tick = real_swap(built)
        kept.append(loop.state is before)
        return tick

    # the first change also starts the builder thread (~0.3 ms, once): not measured
    warm: list = []
    svc.submit({"feedforward.alpha": 0.999}, "bench", None, then=warm.append)
    while not warm:
        session.step()
        time.sleep(IDLE_S)
    changes.poll, changes._swap = timed_poll, watched_swap
    before, now, wall = [], [], []      # (wall, CPU) pairs; wall per change
    worst = []                          # per change, the most its share took in one period (wall)
    inputs: list = []
    for i in range(n):
        # before: a value of its own, so that this build is a cache miss too
        old = svc.params.with_changes({"feedforward.alpha": round(0.2 + 0.001 * i, 3)})
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        build_core(core_config(old))
        before.append((time.perf_counter_ns() - t0, time.thread_time_ns() - c0))
        polls.clear()
        done: list = []
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        svc.submit({"feedforward.alpha": round(1.0 + 0.001 * i, 3)}, "bench", None, then=done.append)
        submit = (time.perf_counter_ns() - t0, time.thread_time_ns() - c0)
        for _ in range(MAX_PERIODS):
            if done:
                break
            session.step()
            inputs = (inputs + [loop.last_input])[-REPLAYED:]
            time.sleep(IDLE_S)
        if not done or done[0].error is not None:
            raise Failed(f"change {i} was not put in force: {done[0].error if done else 'no outcome'}")
        now.append((submit[0] + sum(w for w, _c in polls), submit[1] + sum(c for _w, c in polls)))
        # in the daemon the request is queued in the period of the first poll
        worst.append(max([submit[0] + polls[0][0]] + [w for w, _c in polls[1:]]))
        wall.append(time.perf_counter_ns() - t0)
        _check(session, svc.params, inputs, kept[-1])
    hold = changes.worker.max_hold_ns if changes.worker is not None else 0
    svc.close()
    session.close()
    if len(now) != n or not n:
        raise Failed("no change measured")
    b, w = np.array(before) / 1e3, np.array(now) / 1e3
    return {"before_wall": b[:, 0], "before_cpu": b[:, 1], "now_wall": w[:, 0], "now_cpu": w[:, 1],
            "worst": np.array(worst) / 1e3, "wall": np.array(wall) / 1e6, "hold": hold}


def report(r: dict, n: int) -> str:
    q = (50, 90, 99, 100)

    def row(label: str, x: np.ndarray, unit: str = "µs") -> str:
        p = np.percentile(x, q)
        return f"  {label:<34s} p50 {p[0]:8.1f}  p90 {p[1]:8.1f}  p99 {p[2]:8.1f}  max {p[3]:8.1f} {unit}"

    def ratio(kind: str) -> str:
        b, n_ = r[f"before_{kind}"], r[f"now_{kind}"]
        return (f"{np.percentile(b, 50) / np.percentile(n_, 50):.0f}x at p50, "
                f"{np.percentile(b, 99) / np.percentile(n_, 99):.0f}x at p99")

    return "\n".join([
        f"loop thread's cost of one live change (feedforward.alpha, a new value each time), {n} changes:",
        row("now, CPU: queued, swapped", r["now_cpu"]),
        row("before, CPU: core built in the loop", r["before_cpu"]),
        f"  ratio before/now, CPU: {ratio('cpu')}",
        row("now, wall (waits for the GIL too)", r["now_wall"]),
        row("now, wall, the most in one period", r["worst"]),
        row("before, wall", r["before_wall"]),
        f"  ratio before/now, wall: {ratio('wall')}",
        row("builder: submit to in force (wall)", r["wall"], "ms"),
        f"  builder's longest hold of the GIL without a rest: {r['hold'] / 1e3:.0f} µs",
        f"correctness: {n} swapped cores stepped {REPLAYED} periods beside cores built directly: equal; "
        "live changes kept the loop's state"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="30 changes, exit 1 on a failed check")
    ap.add_argument("--changes", type=int, help="how many changes (default 200, --quick 30)")
    ap.add_argument("--fifo", action="store_true", help="SCHED_FIFO 50 for the loop (and so the builder), "
                    "as the chair runs (realtime.sched_fifo_priority)")
    args = ap.parse_args(argv)
    from hfmcd.runtime.realtime import RealtimeConfig, apply_realtime

    # as the daemon's loop runs: the collector frozen and rare (and SCHED_FIFO with --fifo)
    rt = apply_realtime(RealtimeConfig(sched_fifo_priority=50 if args.fifo else 0))
    n = args.changes or (30 if args.quick else 200)
    try:
        r = run(n)
    except Failed as exc:
        print(f"bench/param_change.py: FAILED: {exc}", file=sys.stderr)
        return 1
    finally:
        rt.release()
    print(report(r, n))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
