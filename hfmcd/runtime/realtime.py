"""Optional real-time setup of the loop's process, each step degrading with a warning.

DESIGN.md section 7: SCHED_FIFO alone changes little on this VM because the idle vCPU halts
and wakes late; holding ``/dev/cpu_dma_latency`` open with 0 written to it (PM QoS, as
cyclictest does) together with SCHED_FIFO brings 500 Hz to p99 ≈ 80 µs. So do both where
permitted. Nothing here is required for correct control: the safety layer counts the
consecutive overruns that a badly scheduled loop produces.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
from dataclasses import dataclass, field

log = logging.getLogger("hfmcd.realtime")

_MCL_CURRENT = 1
_MCL_FUTURE = 2


@dataclass(frozen=True)
class RealtimeConfig:
    """Real-time options (all off by default: a desktop test run needs none of them)."""

    sched_fifo_priority: int = 0        # 1..99; 0 = leave the default scheduler
    lock_memory: bool = False           # mlockall(MCL_CURRENT | MCL_FUTURE)
    cpu_affinity: tuple[int, ...] = ()  # CPUs for the loop's process; () = any
    cpu_dma_latency_us: int | None = None  # hold /dev/cpu_dma_latency at this value
    gc_freeze: bool = True              # gc.freeze() after start-up; raise thresholds


@dataclass
class RealtimeReport:
    applied: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    _latency_fd: int | None = None

    def release(self) -> None:
        if self._latency_fd is not None:
            os.close(self._latency_fd)
            self._latency_fd = None


def apply_realtime(cfg: RealtimeConfig) -> RealtimeReport:
    """Apply what ``cfg`` asks for; each refusal becomes a warning, never an exception."""
    rep = RealtimeReport()

    def warn(msg: str) -> None:
        rep.warnings.append(msg)
        log.warning("real-time setup: %s", msg)

    if cfg.cpu_affinity:
        try:
            os.sched_setaffinity(0, set(cfg.cpu_affinity))
            rep.applied.append(f"affinity {sorted(cfg.cpu_affinity)}")
        except (OSError, ValueError) as exc:
            warn(f"cannot set CPU affinity {list(cfg.cpu_affinity)}: {exc}")
    if cfg.lock_memory:
        libc_name = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(libc_name, use_errno=True)
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
                err = ctypes.get_errno()
                warn(f"mlockall refused: {os.strerror(err)} (needs CAP_IPC_LOCK or LimitMEMLOCK=infinity)")
            else:
                rep.applied.append("mlockall")
        except OSError as exc:
            warn(f"mlockall unavailable: {exc}")
    if cfg.sched_fifo_priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.sched_fifo_priority))
            rep.applied.append(f"SCHED_FIFO {cfg.sched_fifo_priority}")
        except (OSError, AttributeError) as exc:
            warn(
                f"SCHED_FIFO priority {cfg.sched_fifo_priority} refused: {exc} "
                "(needs CAP_SYS_NICE or LimitRTPRIO); running with the default scheduler"
            )
    if cfg.cpu_dma_latency_us is not None:
        try:
            fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
            os.write(fd, int(cfg.cpu_dma_latency_us).to_bytes(4, "little"))
            rep._latency_fd = fd
            rep.applied.append(f"cpu_dma_latency {cfg.cpu_dma_latency_us} us")
        except OSError as exc:
            warn(f"cannot hold /dev/cpu_dma_latency: {exc}")
    if cfg.gc_freeze:
        gc.collect()
        gc.freeze()
        # The loop allocates few containers per tick; a high gen-0 threshold keeps
        # collections rare and short instead of stalling a random tick.
        gc.set_threshold(50_000, 50, 100)
        rep.applied.append("gc frozen, threshold 50000")
    return rep
