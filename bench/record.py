"""Benchmark of the recorder: what recording costs the loop, and what the writer sustains.

Run: .venv/bin/python bench/record.py [--ticks N] [--seconds S] [--fifo] [--parts 123]

Prints, from one run on this machine (figures are ratios to baselines run alongside):

1. Cost in the loop's process of recording one tick (8 /can/rx + 2 /can/tx frames, /tick,
   /state, /command; /loop every 50 ticks), mean / p99 / max in µs, for
   - the process recorder, one ``write_batch`` per tick (what the loop should do);
   - the process recorder, one ``write`` per record;
   - an in-process mcap writer (JSON + add_message in the loop's thread: DESIGN.md
     section 7's trap; its max shows the chunk stalls);
   as ratios to the synthetic tick computation (no recording) they ride on.
2. A paced 500 Hz loop (absolute deadlines, pinned to one CPU; SCHED_FIFO with --fifo)
   doing the synthetic tick, period error p50 / p99 / p99.9 / max and late wake-ups
   (> 1 ms), with no recording, the process recorder (writer unpinned, and pinned to the
   other CPUs), and an mcap writer in a *thread* of the loop's process (the GIL trap).
3. Writer throughput (records/s of the tick mix, in the writer's own code) by chunk size
   and compression, with bytes per record; reader throughput.
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import random
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hfmcd.record import Recorder, RecorderConfig, open_record, standard_metadata  # noqa: E402
from hfmcd.record.codec import TICK_INPUT_CODEC  # noqa: E402
from hfmcd.record.config import KIB  # noqa: E402
from hfmcd.record.mcapfile import McapFile  # noqa: E402
from hfmcd.record.writer import RecordWriter, encode_message  # noqa: E402
from hfmcd.types import MotorState, OperatorRequest, AssistMode, RxStatus, TickInput  # noqa: E402

PERIOD_NS = 2_000_000  # 500 Hz
META = standard_metadata(dbc_text="VERSION \"\"\n" + "BO_ 1 X: 8 Y\n" * 200, params={"alpha": 0.5})


def tick_records(tick: int, t_ns: int, rng: random.Random) -> list[tuple[str, int, object]]:
    ti = TickInput(
        tick=tick,
        encoder_count_l=tick % 65536,
        encoder_count_r=(3 * tick) % 65536,
        motor_torque_l_nm=rng.uniform(-5, 5),
        motor_torque_r_nm=rng.uniform(-5, 5),
        rim_torque_l_nm=rng.uniform(-20, 20),
        rim_torque_r_nm=rng.uniform(-20, 20),
        pitch_rate_rad_s=rng.gauss(0, 0.1),
        yaw_rate_rad_s=rng.gauss(0, 0.1),
        accel_x_m_s2=rng.gauss(0, 1),
        accel_z_m_s2=9.81 + rng.gauss(0, 0.1),
        valid=(True,) * 5,
        rejected=(0,) * 5,
        motor_state=(MotorState.RUNNING, MotorState.RUNNING),
        health_valid=(True, True),
        request=OperatorRequest(AssistMode.CONVENTIONAL),
    )
    recs: list[tuple[str, int, object]] = []
    for k in range(8):
        data = bytes(rng.randrange(256) for _ in range(8))
        recs.append(("/can/rx", t_ns + k * 1000, (0x100 + k, data, int(RxStatus.OK))))
    for k in range(2):
        recs.append(("/can/tx", t_ns + 50_000 + k, (0x200 + k, b"\x00" * 8)))
    recs.append(("/tick", t_ns, ti))
    recs.append(("/state", t_ns, {"tick": tick, "theta_dot_rad_s": rng.random(), "phi_dot_rad_s": rng.random(), "theta_rad": rng.random(), "phi_rad": rng.random(), "d_theta_nm": rng.random(), "d_phi_nm": rng.random()}))
    recs.append(("/command", t_ns, {"tick": tick, "torque_l_nm": rng.random(), "torque_r_nm": rng.random(), "contributions": {"assist": [rng.random(), rng.random()], "tip": [0.0, 0.0]}}))
    if tick % 50 == 0:
        recs.append(("/loop", t_ns, {"period_ns": PERIOD_NS, "ticks": tick, "overruns": 0}))
    return recs


def synthetic_tick(x: float) -> float:
    """About the float work of one tick of the core (DESIGN.md: ≈18 µs with fast codecs)."""
    for _ in range(120):
        x = x * 0.999 + 0.001 * math.sin(x)
    return x


def _stats_us(ns: list[int]) -> tuple[float, float, float]:
    a = np.asarray(ns, dtype=float) / 1000.0
    return float(a.mean()), float(np.percentile(a, 99)), float(a.max())


# ------------------------------------------------------------------- 1. per-tick cost


class InProcessMcap:
    """The trap: JSON and MCAP in the loop's own thread."""

    def __init__(self, path: Path, chunk_size: int) -> None:
        self.f = McapFile(path, metadata=META, chunk_size=chunk_size, compression="zstd")

    def write_batch(self, recs: list[tuple[str, int, object]]) -> bool:
        for channel, t_ns, msg in recs:
            if type(msg) is TickInput:
                msg = TICK_INPUT_CODEC.to_tuple(msg)
            self.f.add(channel, t_ns, encode_message(channel, t_ns, msg))
        return True

    def close(self) -> None:
        self.f.finish()


def bench_cost(ticks: int, tmp: Path) -> None:
    rng = random.Random(1)
    batches = [tick_records(i, 1_000_000_000 + i * PERIOD_NS, rng) for i in range(ticks)]
    per_tick_records = sum(len(b) for b in batches) / ticks
    clock = time.perf_counter_ns

    x = 0.5
    base = []
    for _ in range(ticks):
        time.sleep(PERIOD_NS / 1e9)
        t0 = clock()
        x = synthetic_tick(x)
        base.append(clock() - t0)
    base_mean = _stats_us(base)[0]

    def run(name: str, writer: object, per_record: bool) -> None:
        costs = []
        drops = 0
        for b in batches:
            # Pace at 500 Hz as the loop does (a burst would measure drops, not cost); the
            # sleep leaves caches cold, as in the daemon, so this is the cost it will see.
            time.sleep(PERIOD_NS / 1e9)
            t0 = clock()
            if per_record:
                ok = all([writer.write(c, t, m) for c, t, m in b])  # type: ignore[attr-defined]
            else:
                ok = writer.write_batch(b)  # type: ignore[attr-defined]
            costs.append(clock() - t0)
            drops += not ok
        mean, p99, mx = _stats_us(costs)
        print(
            f"  {name:38s} mean {mean:7.1f}  p99 {p99:7.1f}  max {mx:8.1f} µs"
            f"   per record {mean / per_tick_records:5.2f} µs   x tick: {mean / base_mean:5.2f}   drops {drops}"
        )

    print(f"1. Recording one tick ({per_tick_records:.1f} records), cost in the loop's process, {ticks} ticks at 500 Hz")
    print(f"  {'no recording (the synthetic tick itself)':38s} mean {base_mean:7.1f} µs")
    with Recorder.start(RecorderConfig(tmp / "p1"), META) as rec:
        run("process recorder, write_batch per tick", rec, per_record=False)
        s = rec.close()
        assert s.fault is None, s.fault
    with Recorder.start(RecorderConfig(tmp / "p2"), META) as rec:
        run("process recorder, write per record", rec, per_record=True)
    (tmp / "i").mkdir()
    for chunk in (64 * KIB, 1024 * KIB):
        w = InProcessMcap(tmp / "i" / f"{chunk}.mcap", chunk)
        run(f"in-process mcap, {chunk // KIB} KiB chunks (trap)", w, per_record=False)
        w.close()


# ------------------------------------------------------------------- 2. paced loop


class ThreadMcap:
    """The other trap: the mcap writer in a thread of the loop's process."""

    def __init__(self, path: Path) -> None:
        self.f = InProcessMcap(path, 64 * KIB)
        self.q: queue.Queue[list | None] = queue.Queue(maxsize=10_000)
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self) -> None:
        while (b := self.q.get()) is not None:
            self.f.write_batch(b)

    def write_batch(self, recs: list) -> bool:
        try:
            self.q.put_nowait(recs)
            return True
        except queue.Full:
            return False

    def close(self) -> None:
        self.q.put(None)
        self.t.join()
        self.f.close()


def paced_loop(seconds: float, writer: object | None, rng: random.Random, start_tick: int) -> list[int]:
    n = int(seconds * 1e9 / PERIOD_NS)
    errors = []
    x = 0.5
    deadline = time.monotonic_ns() + PERIOD_NS
    for i in range(start_tick, start_tick + n):
        now = time.monotonic_ns()
        if deadline > now:
            time.sleep((deadline - now) / 1e9)
        woke = time.monotonic_ns()
        errors.append(woke - deadline)
        x = synthetic_tick(x)
        records = tick_records(i, woke, rng)  # built in every case, so only recording differs
        if writer is not None:
            writer.write_batch(records)  # type: ignore[attr-defined]
        deadline += PERIOD_NS
        if deadline < time.monotonic_ns() - 10 * PERIOD_NS:  # far behind: resynchronise
            deadline = time.monotonic_ns() + PERIOD_NS
    return errors


def bench_loop(seconds: float, tmp: Path, fifo: bool) -> None:
    rounds = max(1, round(seconds))
    cpus = sorted(os.sched_getaffinity(0))
    loop_cpu, others = cpus[0], tuple(cpus[1:])
    policy = "SCHED_OTHER"
    if fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            policy = "SCHED_FIFO 50"
        except OSError as exc:
            policy = f"SCHED_OTHER (SCHED_FIFO refused: {exc.strerror})"
    os.sched_setaffinity(0, {loop_cpu})  # the loop pinned, as the daemon should be
    print(
        f"\n2. Paced 500 Hz loop on CPU {loop_cpu}, {policy}, period error (wake-up minus deadline);"
        f" {rounds} rounds of 1 s per case, interleaved so that the machine's own load falls on every case alike"
    )
    rng = random.Random(2)
    rec = Recorder.start(RecorderConfig(tmp / "loop"), META)
    pinned = Recorder.start(RecorderConfig(tmp / "pinned", writer_cpus=others), META) if others else None
    thread = ThreadMcap(tmp / "thread.mcap")
    cases: dict[str, tuple[object | None, list[int]]] = {
        "no recording": (None, []),
        "process recorder, writer unpinned": (rec, []),
    }
    if pinned is not None:
        cases[f"process recorder, writer on CPU {','.join(map(str, others))}"] = (pinned, [])
    cases["mcap writer in a thread (trap)"] = (thread, [])
    writers = [r for r in (rec, pinned) if r is not None]
    for r in writers:
        os.kill(r.pid, signal.SIGSTOP)  # each writer is idle outside its own rounds
    tick = 0
    try:
        for _ in range(rounds):
            for _name, (writer, errs) in cases.items():
                if writer in writers:
                    os.kill(writer.pid, signal.SIGCONT)  # type: ignore[union-attr]
                errs += paced_loop(1.0, writer, rng, tick)
                tick += 500
                if writer in writers:
                    time.sleep(0.05)  # let it drain what this round queued
                    os.kill(writer.pid, signal.SIGSTOP)  # type: ignore[union-attr]
    finally:
        for r in writers:
            os.kill(r.pid, signal.SIGCONT)
        os.sched_setaffinity(0, set(cpus))
        if fifo:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    drops = sum(r.close().dropped for r in writers)
    thread.close()
    base = None
    for name, (_w, errs) in cases.items():
        a = np.asarray(errs, dtype=float) / 1000.0
        p50, p99, p999 = np.percentile(a, [50, 99, 99.9])
        late = int((a > 1000.0).sum())
        line = f"  {name:36s} p50 {p50:6.0f}  p99 {p99:6.0f}  p99.9 {p999:6.0f}  max {a.max():6.0f} µs  late > 1 ms: {late:4d}"
        if base is None:
            base = (p50, p99, p999)
        else:
            line += f"   ratio p50 {p50 / base[0]:4.2f} p99 {p99 / base[1]:4.2f} p99.9 {p999 / base[2]:4.2f}"
        print(line)
    print(f"  (recorder drops: {drops})")


# ------------------------------------------------------------------- 3. throughput


def bench_throughput(ticks: int, tmp: Path) -> None:
    print("\n3. Writer throughput (the writer process's own code, in this process), tick mix")
    rng = random.Random(3)
    batches = []
    for i in range(ticks):
        b = tick_records(i, 1_000_000_000 + i * PERIOD_NS, rng)
        batches.append([(c, t, TICK_INPUT_CODEC.to_tuple(m) if type(m) is TickInput else m) for c, t, m in b])
    n = sum(len(b) for b in batches)
    for compression in ("zstd", "none"):
        for chunk in (16 * KIB, 64 * KIB, 256 * KIB):
            d = tmp / f"tp-{compression}-{chunk}"
            w = RecordWriter(RecorderConfig(d, chunk_size=chunk, compression=compression), META, fsync=False)
            t0 = time.perf_counter()
            offered = 0
            for b in batches:
                w.handle_records(offered, b)
                offered += len(b)
            w.close()
            dt = time.perf_counter() - t0
            size = sum(Path(p).stat().st_size for p in w.paths)
            print(f"  {compression:5s} chunk {chunk // KIB:4d} KiB: {n / dt / 1000:6.1f} k records/s, {size / n:5.1f} B/record, {size / 1e6 / (ticks * PERIOD_NS / 1e9):5.2f} MB/s at 500 Hz")
            if compression == "zstd" and chunk == 64 * KIB:
                path = w.paths[0]
    t0 = time.perf_counter()
    with open_record(path) as r:
        m = sum(1 for _ in r.messages())
    dt = time.perf_counter() - t0
    print(f"  reader: {m / dt / 1000:6.1f} k messages/s (JSON decoded, zstd, 64 KiB chunks)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000, help="ticks for parts 1 and 3")
    parser.add_argument("--seconds", type=float, default=10.0, help="seconds per case of the paced loop in part 2")
    parser.add_argument("--parts", default="123", help="which parts to run, e.g. 2")
    parser.add_argument("--fifo", action="store_true", help="run part 2's loop as SCHED_FIFO (needs the right)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if "1" in args.parts:
            bench_cost(args.ticks, tmp)
        if "2" in args.parts:
            bench_loop(args.seconds, tmp, args.fifo)
        if "3" in args.parts:
            bench_throughput(args.ticks, tmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())
