"""Configuration of the recorder, checked once when it starts."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hfmcd.errors import ParameterError
from hfmcd.record.mcapfile import COMPRESSIONS

KIB = 1024
MIB = 1024 * KIB
DAY_S = 86400.0
# The budget holds at least this many files, so that rotating never deletes the only one
# finished before the current: the budget is at most a file's size from being full.
MIN_FILES_IN_BUDGET = 4
DEFAULT_MAX_FILE_BYTES = 256 * MIB


@dataclass(frozen=True)
class RecorderConfig:
    """Where and how a record is written.

    directory: folder of the record files (created if missing).
    prefix: file names are ``{prefix}-YYYYmmdd-HHMMSS-NNN.mcap`` (UTC; NNN counts the files
        of this run).
    max_file_bytes, max_file_age_s: a file is finished and the next one begun at the first
        chunk boundary past either limit.
    max_total_bytes, max_age_s: the budget of the directory (None: no limit). The oldest
        finished records are deleted while all of them and the file being written exceed
        max_total_bytes, and any finished record older than max_age_s (its modification
        time by the wall clock); never the file being written
        (:mod:`hfmcd.record.retention`). max_total_bytes must hold at least
        MIN_FILES_IN_BUDGET files of max_file_bytes.
    chunk_size: uncompressed bytes per MCAP chunk. Small chunks lose little on power loss
        (a chunk is the unit a cut-off file gives back) and cost the writer process only.
    compression: "zstd", "lz4" or "none", per chunk.
    queue_capacity_bytes: capacity of the pipe between the loop and the writer (the
        kernel may round it up to a power of two pages; above
        /proc/sys/fs/pipe-max-size it needs CAP_SYS_RESOURCE and is cut to that size).
        When it is full the loop's records are dropped and counted.
    flush_interval_s: the open chunk is closed at least this often, so a crash of the
        writer or power loss loses at most this much data (plus what is not yet synced).
    sync_interval_s: fsync the file this often (in a helper thread of the writer); None:
        never, leaving it to the kernel's writeback (about 30 s).
    retry_interval_s: after a write error (full disk, unwritable directory, EIO), the writer
        drops records (counting them) and tries a new file after this long.
    wait_when_full_s: how long the loop may wait for room when the pipe is full before
        dropping (0, the default: never wait, logging must not cost control). Only for a
        loop on a simulated clock (``hfmcd run --sim``), which has no deadline to miss:
        there a writer slowed by other work on the machine would otherwise cost the record
        whole periods and replay could no longer check it.
    writer_cpus: CPUs the writer process may run on (sched_setaffinity), or None to
        inherit. Measured (bench/record.py): the writer's bursts on the loop's CPU delay
        the loop's wake-ups even though it runs as SCHED_IDLE, unless the loop is
        SCHED_FIFO; keep it off the loop's CPU where there is another.
    """

    directory: str | os.PathLike[str]
    prefix: str = "hfmcd"
    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES
    max_file_age_s: float = 3600.0
    chunk_size: int = 64 * KIB
    compression: str = "zstd"
    queue_capacity_bytes: int = 1 * MIB
    flush_interval_s: float = 1.0
    sync_interval_s: float | None = 1.0
    retry_interval_s: float = 5.0
    max_total_bytes: int | None = None
    max_age_s: float | None = None
    writer_cpus: tuple[int, ...] | None = None
    wait_when_full_s: float = 0.0

    def __post_init__(self) -> None:
        if not os.fspath(self.directory):
            raise ParameterError("directory", self.directory, "must be a non-empty path")
        if not self.prefix or "/" in self.prefix or self.prefix.startswith("."):
            raise ParameterError("prefix", self.prefix, "must be a non-empty file name part without '/'")
        _int_in("chunk_size", self.chunk_size, KIB, 64 * MIB)
        _int_in("max_file_bytes", self.max_file_bytes, max(self.chunk_size, 64 * KIB), 2**62)
        _int_in("queue_capacity_bytes", self.queue_capacity_bytes, 4 * KIB, 256 * MIB)
        _positive("max_file_age_s", self.max_file_age_s)
        _positive("flush_interval_s", self.flush_interval_s)
        _positive("retry_interval_s", self.retry_interval_s)
        total = self.max_total_bytes
        if total is not None and (type(total) is not int or not MIN_FILES_IN_BUDGET * self.max_file_bytes <= total):
            raise ParameterError("max_total_bytes", total, f"must be None or an int of at least {MIN_FILES_IN_BUDGET} "
                                 f"times max_file_bytes ({MIN_FILES_IN_BUDGET * self.max_file_bytes} bytes)")
        if self.max_age_s is not None:
            _positive("max_age_s", self.max_age_s)
        if self.sync_interval_s is not None:
            _positive("sync_interval_s", self.sync_interval_s)
        w = self.wait_when_full_s
        if not (isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and 0.0 <= w <= 60.0):
            raise ParameterError("wait_when_full_s", w, "must be a number of seconds in [0, 60]")
        if self.writer_cpus is not None:
            cpus = self.writer_cpus
            if not isinstance(cpus, tuple) or not cpus or not all(type(c) is int and c >= 0 for c in cpus):
                raise ParameterError("writer_cpus", cpus, "must be None or a non-empty tuple of CPU numbers >= 0")
        if self.compression not in COMPRESSIONS:
            raise ParameterError("compression", self.compression, f"must be one of {sorted(COMPRESSIONS)}")

    def to_dict(self) -> dict[str, Any]:
        """Plain values (the directory as str), as sent to the writer process."""
        d = dataclasses.asdict(self)
        d["directory"] = os.fspath(self.directory)
        return d


def _int_in(name: str, value: object, lo: int, hi: int) -> None:
    if type(value) is not int or not lo <= value <= hi:
        raise ParameterError(name, value, f"must be an int in [{lo}, {hi}] bytes")


def _positive(name: str, value: object) -> None:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    if not ok:
        raise ParameterError(name, value, "must be a finite number of seconds > 0")


def retention_from_params(params: Mapping[str, Any]) -> dict[str, Any]:
    """RecorderConfig's budget from the parameters ``record.max_total_mb`` (MiB) and
    ``record.max_age_days``: ``max_total_bytes``, ``max_age_s``, and ``max_file_bytes`` made
    small enough that the budget holds MIN_FILES_IN_BUDGET files (at least 64 KiB)."""
    total = int(params["record.max_total_mb"]) * MIB
    file_bytes = max(64 * KIB, min(DEFAULT_MAX_FILE_BYTES, total // MIN_FILES_IN_BUDGET))
    return {"max_total_bytes": total, "max_age_s": float(params["record.max_age_days"]) * DAY_S,
            "max_file_bytes": file_bytes}
