"""What the control socket costs the loop: a 500 Hz loop with and without 50 clients
hammering ``status``, as ratios measured in one run.

    .venv/bin/python bench/ipc.py [--seconds S] [--rate HZ] [--clients N] [--budget B]

Scenarios, each run for S seconds by the same loop (absolute-deadline sleeps on
CLOCK_MONOTONIC, ~20 µs of float work per tick standing in for the core):

* ``bare``      no server: the machine's own floor;
* ``idle``      the server polled every tick, nobody connected;
* ``hammer``    N clients on N open connections, each sending ``status`` again the moment
                its reply arrives (a separate process, as real clients are);
* ``one-shot``  N clients each connecting, asking ``status`` once and closing, over and over
                (accept, SO_PEERCRED and the group lookup every time; `hfmcd status --watch`).

The status reply is a realistic ~1.5 kB object. Printed per scenario: period error
(wake-up minus deadline) p50 / p99 / p99.9 / max, overruns (> half a period late, or
compute longer than a period), the cost of ``poll()`` itself (mean / p99 / max) and the
requests served per second; then each scenario's period-error p99 and p99.9 as a ratio to
``bare``. Also ``poll()`` alone by timeit: idle, and with N connected but quiet clients.
Figures are machine-dependent; only the ratios measured together mean anything.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import selectors
import socket
import sys
import tempfile
import time
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hfmcd.ipc.protocol import EncodedJSON, encode_request  # noqa: E402
from hfmcd.ipc.server import ControlServer  # noqa: E402
from hfmcd.runtime.clock import MonotonicClock  # noqa: E402
from hfmcd.runtime.realtime import RealtimeConfig, apply_realtime  # noqa: E402
from hfmcd.runtime.timing import Histogram, LoopTiming  # noqa: E402

STATUS = {
    "state": "ACTIVE", "assist_mode": "CONVENTIONAL", "faults": [],
    "nodes": {n: {"fresh": True, "age_ms": 1.93, "rejected": 0, "crc_errors": 0, "sequence_errors": 0}
              for n in ("MOTOR_L", "MOTOR_R", "RIM_L", "RIM_R", "IMU")},
    "estimate": {k: 0.123456789 for k in ("theta_dot", "phi_dot", "theta", "phi", "d_theta", "d_phi",
                                          "speed_m_s", "slope_rad")},
    "loop": {k: 123.4 for k in ("period_error_p50_us", "period_error_p99_us", "period_error_p999_us",
                                "period_error_max_us", "compute_mean_us", "compute_p99_us", "compute_max_us")},
    "record": {"file": "/var/log/hfmcd/hfmcd-20250101T000000.mcap", "records": 123456789, "drops": 0},
    "ipc": {"clients": 50, "requests": 1234567},
}


class Status:
    """The daemon's status handler, encoding per request or once per tick."""

    def __init__(self, cached: bool):
        self.cached = cached
        self.tick = 0
        self._tick_of_bytes = -1
        self._bytes = EncodedJSON(b"")

    def __call__(self, req, peer):
        if not self.cached:
            return STATUS
        if self._tick_of_bytes != self.tick:
            self._bytes, self._tick_of_bytes = EncodedJSON.of(STATUS), self.tick
        return self._bytes


def handler(req, peer):
    return STATUS


def work() -> float:
    """About 20 µs of float arithmetic: the tick's own compute (DESIGN.md 7: ≈ 18 µs)."""
    x = 0.0
    for i in range(250):
        x = x * 0.999 + i * 1e-3
    return x


class Run:
    """Accumulates one scenario's figures over its rounds."""

    def __init__(self, period_ns: int):
        self.timing = LoopTiming(period_ns)
        self.poll_wall = Histogram()
        self.poll_cpu = Histogram()
        self.served = 0
        self.seconds = 0.0


def run_loop(run: Run, rate_hz: float, seconds: float, server: ControlServer | None, budget: int,
             status: Status | None, budget_ns: int | None = None) -> None:
    period = int(1e9 / rate_hz)
    clock = MonotonicClock()
    deadline = clock.now_ns() + period
    end = deadline + int(seconds * 1e9)
    tick = 0
    while deadline < end:
        clock.sleep_until(deadline)
        start = clock.now_ns()
        tick += 1
        work()
        if server is not None:
            if status is not None:
                status.tick = tick
            t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
            run.served += server.poll(start, budget_requests=budget, budget_ns=budget_ns)
            run.poll_cpu.add(time.thread_time_ns() - c0)
            run.poll_wall.add(time.perf_counter_ns() - t0)
        run.timing.record(start - deadline, clock.now_ns() - start)
        deadline += period
        now = clock.now_ns()
        if now > deadline:  # a missed period is skipped, not caught up in a burst
            deadline += (now - deadline) // period * period
    run.seconds += seconds


def hammer(path: str, clients: int, one_shot: bool, active, stop) -> None:
    """N clients, each with one request outstanding, while ``active`` is set; none while
    it is clear (the bench's separate client process)."""
    sel = selectors.DefaultSelector()
    line = encode_request(1, "status")

    def open_one() -> None:
        while active.is_set() and not stop.is_set():
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                s.connect(path)
            except (BlockingIOError, ConnectionRefusedError):
                s.close()
                time.sleep(0.001)
                continue
            s.sendall(line)
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ, bytearray())
            return

    def close_one(s) -> None:
        sel.unregister(s)
        s.close()

    while not stop.is_set():
        if not active.is_set():
            for key in list(sel.get_map().values()):
                close_one(key.fileobj)
            active.wait(0.05)
            continue
        while len(sel.get_map()) < clients and active.is_set():
            open_one()
        for key, _ in sel.select(0.05):
            s, buf = key.fileobj, key.data
            try:
                data = s.recv(65536)
            except BlockingIOError:
                continue
            if not data:
                close_one(s)
                continue
            buf += data
            while b"\n" in buf:
                del buf[:buf.index(b"\n") + 1]
                if one_shot:
                    close_one(s)
                    break
                s.sendall(line)


def micro(path_dir: str, clients: int) -> tuple[float, float]:
    """poll() alone, µs per call: idle, and with N connected clients that send nothing."""
    with ControlServer(os.path.join(path_dir, "micro.sock"), handler) as srv:
        n = 20000
        idle = min(timeit.repeat(lambda: srv.poll(0), number=n, repeat=5)) / n * 1e6
        socks = []
        for _ in range(clients):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect(srv.path)
            socks.append(s)
        while srv.client_count < clients:
            srv.poll(0)
        quiet = min(timeit.repeat(lambda: srv.poll(0), number=n, repeat=5)) / n * 1e6
        for s in socks:
            s.close()
    return idle, quiet


SCENARIOS = ("bare", "idle", "hammer", "hammer-cached", "one-shot")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="per scenario (split over the rounds)")
    ap.add_argument("--rounds", type=int, default=5, help="scenarios interleaved, so machine load hits all alike")
    ap.add_argument("--rate", type=float, default=500.0, help="loop rate, Hz")
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--budget", type=int, default=4, help="requests handled per poll")
    ap.add_argument("--budget-us", type=float, default=None, help="wall-time budget of a poll, µs")
    ap.add_argument("--rt", action="store_true",
                    help="as the daemon would: SCHED_FIFO 50 and /dev/cpu_dma_latency 0 for the loop's process "
                         "(after the client processes have started, so they stay normal)")
    args = ap.parse_args(argv)
    budget_ns = None if args.budget_us is None else int(args.budget_us * 1e3)

    ctx = mp.get_context("spawn")
    period = int(1e9 / args.rate)
    runs = {name: Run(period) for name in SCENARIOS}
    slice_s = args.seconds / args.rounds
    with tempfile.TemporaryDirectory(prefix="hfmcd-bench-ipc-") as d:
        idle_us, quiet_us = micro(d, args.clients)
        status = Status(cached=False)
        srv = ControlServer(os.path.join(d, "control.sock"), status)
        srv.open()
        stop = ctx.Event()
        procs = {}
        for name, one_shot in (("persistent", False), ("one-shot", True)):
            active = ctx.Event()
            p = ctx.Process(target=hammer, args=(srv.path, args.clients, one_shot, active, stop), daemon=True)
            p.start()
            procs[name] = (p, active)

        rt = apply_realtime(RealtimeConfig(sched_fifo_priority=50, cpu_dma_latency_us=0, gc_freeze=False)) \
            if args.rt else None

        def settle(want_clients: bool) -> None:
            """Poll until the clients have connected (or all gone), plus 0.3 s."""
            t_end = time.monotonic() + 0.3
            while time.monotonic() < t_end or (srv.client_count > 0) != want_clients:
                srv.poll(time.monotonic_ns(), budget_requests=args.budget, timeout_s=0.002)

        try:
            for _ in range(args.rounds):
                for name in SCENARIOS:
                    hammering = {"hammer": "persistent", "hammer-cached": "persistent", "one-shot": "one-shot"}.get(name)
                    for key, (_p, active) in procs.items():
                        active.set() if key == hammering else active.clear()
                    settle(hammering is not None)
                    status.cached = name == "hammer-cached"
                    run_loop(runs[name], args.rate, slice_s, None if name == "bare" else srv, args.budget, status,
                             budget_ns)
            for _p, active in procs.values():
                active.clear()
            settle(False)
            stats = srv.stats()
        finally:
            if rt is not None:
                rt.release()
            stop.set()
            for p, _active in procs.values():
                p.join(5)
            srv.close()

    print(f"{args.rate:g} Hz loop, {args.seconds:g} s per scenario in {args.rounds} interleaved rounds, "
          f"{args.clients} clients, budget {args.budget} requests"
          f"{'' if budget_ns is None else f' or {args.budget_us:g} µs'} per poll, "
          f"load average {os.getloadavg()[0]:.2f}"
          + ("" if rt is None else f"; real-time: {', '.join(rt.applied) or 'none'}"
                                   f"{'; ' + '; '.join(rt.warnings) if rt.warnings else ''}"))
    print(f"poll() alone: idle {idle_us:.2f} µs, {args.clients} quiet clients connected {quiet_us:.2f} µs")
    print(f"{'':14}{'period error µs: p50':>21}{'p99':>7}{'p99.9':>7}{'max':>7}{'overruns':>9}"
          f"{'poll µs wall: mean':>20}{'p99':>6}{'max':>7}{'cpu mean':>10}{'req/s':>7}")
    for name, r in runs.items():
        s, w, c = r.timing.snapshot(), r.poll_wall, r.poll_cpu
        mean = (lambda h: h.sum_ns / h.n / 1e3 if h.n else 0.0)
        print(f"{name:14}{s.period_error_p50_us:21.0f}{s.period_error_p99_us:7.0f}{s.period_error_p999_us:7.0f}"
              f"{s.period_error_max_us:7.0f}{s.overruns:9d}{mean(w):20.1f}{w.percentile_ns(99) / 1e3:6.0f}"
              f"{w.max_ns / 1e3:7.0f}{mean(c):10.1f}{r.served / r.seconds:7.0f}")
    base = runs["bare"].timing.snapshot()
    for name in SCENARIOS[1:]:
        s = runs[name].timing.snapshot()
        print(f"ratio {name:13} / bare: period error p99 {s.period_error_p99_us / max(base.period_error_p99_us, 1):.2f}, "
              f"p99.9 {s.period_error_p999_us / max(base.period_error_p999_us, 1):.2f}; "
              f"overruns {s.overruns} vs {base.overruns}")
    print(f"server totals: accepted {stats['accepted']}, busy {stats['rejected_busy']}, dropped slow/idle "
          f"{stats['dropped_slow']}/{stats['dropped_idle']}, errors {sum(stats['errors'].values())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
