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

``--daemon``: the same with a real daemon Session instead of the stand-in loop: the core,
the simulated chair on the virtual bus and the ControlService (status built from the loop,
cached per tick), paced in real time on CLOCK_MONOTONIC (the simulated clock's deadlines
are slept to on the wall clock). Scenarios ``idle`` (0 clients), ``hammer`` and
``one-shot`` (N clients, as above); printed: period error, the step's wall time, the
service's poll, and the ratios to ``idle`` — what 50 clients cost a real loop.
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


class Clients:
    """The two client processes (``persistent`` and ``one-shot``), each with N clients that
    run while it is selected."""

    def __init__(self, ctx, path: str, clients: int) -> None:
        self.stop = ctx.Event()
        self.procs = {}
        for name, one_shot in (("persistent", False), ("one-shot", True)):
            active = ctx.Event()
            p = ctx.Process(target=hammer, args=(path, clients, one_shot, active, self.stop), daemon=True)
            p.start()
            self.procs[name] = (p, active)

    def select(self, name: str | None) -> None:
        for key, (_p, active) in self.procs.items():
            active.set() if key == name else active.clear()

    def end(self, rt) -> None:
        if rt is not None:
            rt.release()
        self.stop.set()
        for p, _active in self.procs.values():
            p.join(5)


def realtime(args: argparse.Namespace):
    """--rt: SCHED_FIFO 50 and /dev/cpu_dma_latency 0 for this (the loop's) process."""
    return apply_realtime(RealtimeConfig(sched_fifo_priority=50, cpu_dma_latency_us=0, gc_freeze=False)) \
        if args.rt else None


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
    ap.add_argument("--daemon", action="store_true",
                    help="measure a real daemon Session (core, simulated chair, control service) instead")
    args = ap.parse_args(argv)
    if args.daemon:
        return daemon_main(args)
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
        clients = Clients(ctx, srv.path, args.clients)
        rt = realtime(args)

        def settle(want_clients: bool) -> None:
            """Poll until the clients have connected (or all gone), plus 0.3 s."""
            t_end = time.monotonic() + 0.3
            while time.monotonic() < t_end or (srv.client_count > 0) != want_clients:
                srv.poll(time.monotonic_ns(), budget_requests=args.budget, timeout_s=0.002)

        try:
            for _ in range(args.rounds):
                for name in SCENARIOS:
                    hammering = {"hammer": "persistent", "hammer-cached": "persistent", "one-shot": "one-shot"}.get(name)
                    clients.select(hammering)
                    settle(hammering is not None)
                    status.cached = name == "hammer-cached"
                    run_loop(runs[name], args.rate, slice_s, None if name == "bare" else srv, args.budget, status,
                             budget_ns)
            clients.select(None)
            settle(False)
            stats = srv.stats()
        finally:
            clients.end(rt)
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


# -- --daemon: a real Session ------------------------------------------------------------

class PacedClock:
    """The session's simulated clock, paced in real time: ``sleep_until`` sleeps to the
    deadline's wall-clock time (absolute, on CLOCK_MONOTONIC), and records the wake-up's
    lateness and the wall time the step took before it asked to sleep."""

    def __init__(self, sim, period_ns: int) -> None:
        self.sim = sim
        self.period_ns = period_ns
        self.wall = MonotonicClock()
        self.offset_ns: int | None = None     # wall time minus simulated time
        self.woke_ns = 0
        self.run: Run | None = None

    def now_ns(self) -> int:
        return self.sim.now_ns()

    def advance(self, ns: int) -> None:
        self.sim.advance(ns)

    def sleep_until(self, deadline_ns: int) -> None:
        now = time.monotonic_ns()
        if self.offset_ns is None:
            self.offset_ns = now - self.sim.now_ns()
        elif self.run is not None:
            self.run.step_wall.add(now - self.woke_ns)
        target = deadline_ns + self.offset_ns
        if now > target + self.period_ns:     # a missed period is skipped, as the loop does
            self.offset_ns += (now - target) // self.period_ns * self.period_ns
            target = deadline_ns + self.offset_ns
        self.wall.sleep_until(target)
        self.woke_ns = time.monotonic_ns()
        if self.run is not None:
            self.run.timing.record(self.woke_ns - target, 0)
        self.sim.sleep_until(deadline_ns)


DAEMON_SCENARIOS = ("idle", "hammer", "one-shot")


def daemon_main(args: argparse.Namespace) -> int:
    from hfmcd.params.tunables import TUNABLES
    from hfmcd.runtime.daemon import DaemonOptions, Session
    from hfmcd.runtime.service import ControlService
    from hfmcd.sim.rider import PushStrokes
    from hfmcd.sim.scenarios import Course, Scenario, Segment

    params = TUNABLES.defaults().with_changes({"loop.rate_hz": args.rate})
    # pushing on and on, the assist running: the loop's ordinary work
    scenario = Scenario("bench", 3600.0, Course((Segment(10_000.0),)),
                        PushStrokes(peak_nm=10.0, start_s=1.0, recovery_s=1.0))
    ctx = mp.get_context("spawn")
    session = Session(DaemonOptions(params=params, sim_scenario=scenario))
    period = session.period_ns
    runs = {name: Run(period) for name in DAEMON_SCENARIOS}
    for r in runs.values():
        r.step_wall = Histogram()
    slice_s = args.seconds / args.rounds
    with tempfile.TemporaryDirectory(prefix="hfmcd-bench-ipc-") as d:
        svc = ControlService.attach(session, socket_path=os.path.join(d, "control.sock"), etc_params=params,
                                    state_dir=None, notifier=None, socket_group=None,
                                    budget_requests=args.budget)
        poll = svc.server.poll
        current: list[Run | None] = [None]

        def timed_poll(*a, **kw):
            t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
            n = poll(*a, **kw)
            r = current[0]
            if r is not None:
                r.poll_wall.add(time.perf_counter_ns() - t0)
                r.poll_cpu.add(time.thread_time_ns() - c0)
                r.served += n
            return n

        svc.server.poll = timed_poll
        clock = PacedClock(session.clock, period)
        session.loop.clock = clock
        clients = Clients(ctx, svc.server.path, args.clients)
        rt = realtime(args)

        def steps(seconds: float) -> None:
            for _ in range(round(seconds * args.rate)):
                session.step()

        try:
            steps(2.0)                              # start-up: ACTIVE, the rider pushing
            for _ in range(args.rounds):
                for name in DAEMON_SCENARIOS:
                    clients.select({"hammer": "persistent", "one-shot": "one-shot"}.get(name))
                    clock.run = current[0] = None
                    steps(0.3)                      # clients connect (or leave)
                    while (svc.server.client_count > 0) != (name != "idle"):
                        steps(0.05)
                    clock.run = current[0] = runs[name]
                    steps(slice_s)
                    runs[name].seconds += slice_s
            clock.run = current[0] = None
            clients.select(None)
            steps(0.3)
            stats = svc.server.stats()
            state = session.loop.safety_state.name
        finally:
            clients.end(rt)
            svc.close()
            session.close()

    print(f"daemon session at {args.rate:g} Hz, {args.seconds:g} s per scenario in {args.rounds} interleaved "
          f"rounds, {args.clients} clients, budget {args.budget} requests or a tenth of a period per poll, "
          f"load average {os.getloadavg()[0]:.2f}; state at the end {state}"
          + ("" if rt is None else f"; real-time: {', '.join(rt.applied) or 'none'}"))
    print(f"{'':10}{'period error µs: p50':>21}{'p99':>7}{'p99.9':>7}{'max':>7}{'overruns':>9}"
          f"{'step µs: mean':>15}{'p99':>6}{'poll µs: mean':>15}{'p99':>6}{'max':>7}{'cpu mean':>10}{'req/s':>7}")
    mean = (lambda h: h.sum_ns / h.n / 1e3 if h.n else 0.0)
    for name, r in runs.items():
        s, w, st = r.timing.snapshot(), r.poll_wall, r.step_wall
        print(f"{name:10}{s.period_error_p50_us:21.0f}{s.period_error_p99_us:7.0f}{s.period_error_p999_us:7.0f}"
              f"{s.period_error_max_us:7.0f}{s.overruns:9d}{mean(st):15.0f}{st.percentile_ns(99) / 1e3:6.0f}"
              f"{mean(w):15.1f}{w.percentile_ns(99) / 1e3:6.0f}{w.max_ns / 1e3:7.0f}{mean(r.poll_cpu):10.1f}"
              f"{r.served / r.seconds:7.0f}")
    base, base_step = runs["idle"].timing.snapshot(), runs["idle"].step_wall
    for name in DAEMON_SCENARIOS[1:]:
        s, st = runs[name].timing.snapshot(), runs[name].step_wall
        print(f"ratio {name:8} / idle: period error p99 {s.period_error_p99_us / max(base.period_error_p99_us, 1):.2f}, "
              f"p99.9 {s.period_error_p999_us / max(base.period_error_p999_us, 1):.2f}; step mean "
              f"{mean(st) / max(mean(base_step), 1e-3):.2f}, p99 "
              f"{st.percentile_ns(99) / max(base_step.percentile_ns(99), 1):.2f}; overruns {s.overruns} vs {base.overruns}")
    print(f"server totals: accepted {stats['accepted']}, busy {stats['rejected_busy']}, dropped slow/idle "
          f"{stats['dropped_slow']}/{stats['dropped_idle']}, errors {sum(stats['errors'].values())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
