"""The record writer: the process that turns the loop's records into MCAP files.

It runs as ``python -m hfmcd.record.writer --status-fd N`` with the frame pipe as standard
input (see :mod:`hfmcd.record.transport`), started by :class:`hfmcd.record.Recorder`.
Everything slow happens here, off the loop's process and its GIL: JSON encoding, the MCAP
chunk index (which holds the GIL for milliseconds at every chunk boundary, DESIGN.md
section 7), compression, file I/O and fsync.

Lifecycle: the first frame is the configuration; records follow until end of file on the
pipe, which comes when the recorder closes it *or when the loop's process dies*: either
way the writer finishes the file (last chunk, summary, footer) and exits, so even a crash
of the daemon leaves a complete file. SIGTERM makes it finish within two seconds even if
the pipe stays open; SIGINT is ignored (its own session keeps a terminal's Ctrl-C away,
so the recorder can flush first). It runs as SCHED_IDLE, so that on a shared core the
loop always comes first, and drains the pipe every 10 ms rather than waking up for every
frame.

Faults: an OSError from the file system (directory unwritable, disk full, EIO) is reported
in the status as ``fault`` with the path and the error, counted, and never stops the
writer: it keeps draining the pipe (so the loop's writes keep succeeding), counts those
records as dropped, and tries a new file every ``retry_interval_s``. A file that failed
before its first chunk reached the disk holds no record and is removed, so a full disk
leaves no empty files however long it stays full. Records it cannot encode are refused
one by one and counted, naming channel and reason.

Budget: the directory is kept within ``max_total_bytes`` and ``max_age_s`` by deleting the
oldest finished records (:mod:`hfmcd.record.retention`), checked after every batch.
"""

from __future__ import annotations

import argparse
import collections
import errno
import os
import queue
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from datetime import datetime, timezone
from typing import Any

from hfmcd.record.channels import CAN_RX, CAN_TX, TICK, can_frame_object
from hfmcd.record.codec import TICK_INPUT_CODEC, encode_json, encode_plain_json, jsonable
from hfmcd.record.config import RecorderConfig
from hfmcd.record.mcapfile import McapFile
from hfmcd.record.retention import Retention
from hfmcd.record.transport import (
    KIND_CONFIG,
    KIND_METADATA,
    KIND_RECORDS,
    FrameDecoder,
    StatusBlock,
    decode_frame,
)

STATUS_INTERVAL_S = 0.1
DRAIN_INTERVAL_S = 0.01
WRITER_NICE = 10
DRAIN_CHUNK_BYTES = 1 << 20
SIGTERM_GRACE_S = 2.0


def encode_message(channel: str, t_ns: int, message: Any) -> bytes:
    """The JSON bytes of one record message (see :mod:`hfmcd.record.channels`).

    bytes are taken as already-encoded JSON; a tuple on `/tick` is a TickInput's
    ``to_tuple`` form; a mapping or tuple on `/can/*` a CAN frame; anything else must encode to a
    JSON object. Raises TypeError or ValueError saying what is wrong.
    """
    if type(message) is bytes:
        return message
    if channel == TICK and type(message) is tuple:
        return encode_plain_json(TICK_INPUT_CODEC.tuple_to_dict(message))
    if (channel == CAN_RX or channel == CAN_TX) and isinstance(message, (Mapping, tuple)):
        return encode_plain_json(can_frame_object(t_ns, message))
    obj = jsonable(message)
    if type(obj) is not dict:
        raise TypeError(f"a message must be a JSON object (dict, dataclass, NamedTuple), not a {type(message).__name__}")
    return encode_json(obj)


def describe_os_error(exc: OSError, what: str) -> str:
    """One line naming what failed, the OS's words and the errno name."""
    name = errno.errorcode.get(exc.errno or 0, "")
    reason = exc.strerror or str(exc)
    return f"{what}: {reason}" + (f" ({name})" if name else "")


class _Syncer:
    """fsyncs files in a helper thread, so a slow disk never holds up draining the pipe.

    The file is handed over as a dup'ed fd, so the writer may close its own meanwhile.
    An error (EIO, ENOSPC at writeback) is kept for the writer to report as a fault.
    """

    def __init__(self) -> None:
        self._queue: queue.Queue[int | None] = queue.Queue(maxsize=1)
        self.error: OSError | None = None
        self._thread = threading.Thread(target=self._run, name="record-fsync", daemon=True)
        self._thread.start()

    def request(self, fd: int) -> None:
        """Sync `fd` (the caller's file) soon; skipped if the last sync is still running."""
        if self._queue.full():
            return
        dup = os.dup(fd)
        try:
            self._queue.put_nowait(dup)
        except queue.Full:
            os.close(dup)

    def _run(self) -> None:
        while (fd := self._queue.get()) is not None:
            try:
                os.fsync(fd)
            except OSError as exc:
                self.error = exc
            finally:
                os.close(fd)

    def stop(self) -> None:
        self._queue.put(None)
        self._thread.join(timeout=5.0)


class RecordWriter:
    """Writes records into rotating MCAP files; every file error becomes a counted fault.

    Driven by :func:`main` from the pipe, or directly (tests): :meth:`handle_records`,
    :meth:`handle_metadata`, :meth:`poll` (time-driven duties: chunk flush, fsync, age
    rotation, retry after a fault), :meth:`close`. Times come from `clock` (monotonic s);
    file names and the ``record`` metadata use `wall_clock` (s since the epoch).
    """

    def __init__(
        self,
        config: RecorderConfig,
        metadata: Mapping[str, Mapping[str, str]],
        *,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        fsync: bool = True,
    ) -> None:
        self.config = config
        self.metadata = {k: dict(v) for k, v in metadata.items()}
        self._clock = clock
        self._wall = wall_clock
        self._monotonic_ns = monotonic_ns
        self._syncer = _Syncer() if fsync and config.sync_interval_s is not None else None
        self.retention = Retention(os.fspath(config.directory), config.prefix, config.max_total_bytes,
                                   config.max_age_s, wall_clock, log=_say)
        self.file: McapFile | None = None
        self.written = 0
        self.dropped_by_channel: collections.Counter[str] = collections.Counter()
        self.rejected = 0
        self.last_error: str | None = None
        self.fault: str | None = None
        self.last_fault: str | None = None
        self.fault_count = 0
        self.files = 0
        self.paths: list[str] = []
        self.bytes_closed = 0
        self.received = 0
        self.upstream_dropped = 0
        self.closed = False
        self._file_index = 0
        self._file_written = 0
        self._file_dropped = 0
        self._opened_at = 0.0
        self._next_retry = 0.0
        now = clock()
        self._last_flush = now
        self._last_sync = now
        self._open(now)

    # ---------------------------------------------------------------- records

    def handle_records(self, offered: int, records: Iterable[tuple[str, int, Any]]) -> None:
        """Write a batch; `offered` is the loop's count of records before this batch."""
        if offered > self.received:
            self.upstream_dropped = offered - self.received
        now = self._clock()
        if self.file is None and now >= self._next_retry:
            self._open(now)
        for channel, t_ns, message in records:
            self.received += 1
            if self.file is None:
                self._drop(channel)
                continue
            try:
                data = encode_message(channel, t_ns, message)
                self.file.add(channel, t_ns, data)
            except OSError as exc:
                self._fail(describe_os_error(exc, f"cannot write {self.file.path}"), now)
                self._drop(channel)
                continue
            except Exception as exc:  # a bad message is refused, never fatal
                self._reject(f"{channel}: {type(exc).__name__}: {exc}")
                continue
            self.written += 1
            self._file_written += 1
        if self.file is not None and self.file.tell() >= self.config.max_file_bytes:
            self._rotate(now)
        self._keep_budget(now)

    def handle_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """Replace one metadata record for later files, and add it to the current file."""
        self.metadata[name] = dict(data)
        if self.file is not None:
            try:
                self.file.add_metadata(name, data)
            except OSError as exc:
                self._fail(describe_os_error(exc, f"cannot write {self.file.path}"), self._clock())

    def handle_undecodable(self, exc: Exception) -> None:
        """A frame that could not be unpickled: its records are counted by the upstream gap."""
        self._reject(f"undecodable frame: {type(exc).__name__}: {exc}")

    def _drop(self, channel: str) -> None:
        self.dropped_by_channel[channel] += 1
        self._file_dropped += 1

    def _reject(self, message: str) -> None:
        self.rejected += 1
        self.last_error = message[:500]

    # ---------------------------------------------------------------- time-driven

    def poll(self) -> None:
        """Time-driven duties: flush the open chunk, fsync, rotate by age, retry after a fault."""
        now = self._clock()
        cfg = self.config
        if self._syncer is not None and self._syncer.error is not None:
            exc, self._syncer.error = self._syncer.error, None
            path = self.file.path if self.file is not None else "record file"
            self._fail(describe_os_error(exc, f"cannot sync {path}"), now)
        if self.file is None:
            if now >= self._next_retry:
                self._open(now)
            return
        try:
            if self.file.unflushed and now - self._last_flush >= cfg.flush_interval_s:
                self.file.flush()
                self._last_flush = now
            if self._syncer is not None and now - self._last_sync >= cfg.sync_interval_s:  # type: ignore[operator]
                self._syncer.request(self.file.fileno())
                self._last_sync = now
        except OSError as exc:
            self._fail(describe_os_error(exc, f"cannot write {self.file.path}"), now)
            return
        if self.file.messages and now - self._opened_at >= cfg.max_file_age_s:
            self._rotate(now)
        self._keep_budget(now)

    def _keep_budget(self, now: float) -> None:
        f = self.file
        self.retention.enforce(f.path if f is not None else None, _size_or_zero(f) if f is not None else 0, now)

    # ---------------------------------------------------------------- files

    def _file_name(self, wall: float) -> str:
        stamp = datetime.fromtimestamp(wall, tz=timezone.utc).strftime("%Y%m%d-%H%M%S")
        return f"{self.config.prefix}-{stamp}-{self._file_index:03d}.mcap"

    def _open(self, now: float) -> None:
        directory = os.fspath(self.config.directory)
        try:
            os.makedirs(directory, exist_ok=True)
        except OSError as exc:
            self._fail(describe_os_error(exc, f"cannot create record directory {directory}"), now)
            return
        wall = self._wall()
        record_meta = {
            "clock": "CLOCK_MONOTONIC",
            "wall_minus_monotonic_ns": str(round(wall * 1e9) - self._monotonic_ns()),
            "opened_utc": datetime.fromtimestamp(wall, tz=timezone.utc).isoformat(),
            "writer": "hfmcd.record.writer",
        }
        for _attempt in range(1000):
            path = os.path.join(directory, self._file_name(wall))
            try:
                self.file = McapFile(
                    path,
                    metadata={**self.metadata, "record": {**record_meta, "file_index": str(self._file_index)}},
                    chunk_size=self.config.chunk_size,
                    compression=self.config.compression,
                )
            except FileExistsError:
                self._file_index += 1
                continue
            except OSError as exc:
                self._fail(describe_os_error(exc, f"cannot open {path}"), now)
                return
            break
        else:
            self._fail(f"cannot open a record file in {directory}: 1000 names taken", now)
            return
        self._file_index += 1
        self.files += 1
        self.paths.append(path)
        self._opened_at = now
        self._last_flush = now
        self._file_written = 0
        self._file_dropped = 0
        if self.fault is not None:
            _say(f"recovered, writing {path}")
        self.fault = None
        self.retention.enforce(path, self.file.tell(), now, rescan=True)

    def _finish_file(self) -> None:
        f = self.file
        if f is None:
            return
        self.file = None
        end = {
            "written": str(self._file_written),
            "dropped_in_writer": str(self._file_dropped),
            "dropped_before_writer_total": str(self.upstream_dropped),
            "closed_utc": datetime.fromtimestamp(self._wall(), tz=timezone.utc).isoformat(),
        }
        try:
            size = f.finish(end)
        except OSError as exc:
            self._give_up(f)
            self._fail(describe_os_error(exc, f"cannot finish {f.path}"), self._clock())
            return
        self.bytes_closed += size
        if f.path is not None:
            self.retention.add_finished(f.path, size)

    def _give_up(self, f: McapFile) -> None:
        """Close a failed file: kept with its complete chunks, or removed if it has none."""
        size = _size_or_zero(f)
        f.abandon()
        if f.path is None:
            self.bytes_closed += size
            return
        if f.holds_chunks():
            try:
                size = os.stat(f.path).st_size     # what reached the disk, not what was handed over
            except OSError:
                pass
            self.bytes_closed += size
            self.retention.add_finished(f.path, size)
            return
        try:
            os.unlink(f.path)
        except OSError:
            self.bytes_closed += size
        else:
            self.paths.remove(f.path)
            self.files -= 1

    def _rotate(self, now: float) -> None:
        self._finish_file()
        if self.fault is None:
            self._open(now)

    def _fail(self, message: str, now: float) -> None:
        if self.file is not None:
            f, self.file = self.file, None
            self._give_up(f)
        if self.fault is None or _without_file_names(message) != _without_file_names(self.fault):
            # once per kind of fault: each retry on a full disk names a new file
            _say(f"fault: {message}")
        self.fault = message
        self.last_fault = message
        self.fault_count += 1
        self._next_retry = now + self.config.retry_interval_s

    def close(self) -> None:
        """Finish the current file cleanly (summary and footer)."""
        if self.closed:
            return
        self._finish_file()
        self._keep_budget(self._clock())
        if self._syncer is not None:
            self._syncer.stop()
        self.closed = True

    # ---------------------------------------------------------------- status

    def status(self, state: str) -> dict[str, Any]:
        current = _size_or_zero(self.file) if self.file is not None else 0
        return {
            "state": state,
            "pid": os.getpid(),
            "written": self.written,
            "received": self.received,
            "dropped_in_writer": sum(self.dropped_by_channel.values()),
            "dropped_by_channel": dict(self.dropped_by_channel),
            "rejected": self.rejected,
            "last_error": self.last_error,
            "bytes": self.bytes_closed + current,
            "files": self.files,
            "current_path": self.file.path if self.file is not None else None,
            "fault": self.fault,
            "last_fault": self.last_fault,
            "fault_count": self.fault_count,
            **self.retention.status(),
        }


def _without_file_names(message: str) -> str:
    return re.sub(r"\S+\.mcap\b", "FILE", message)


def _say(message: str) -> None:
    print(f"hfmcd record: {message}", file=sys.stderr, flush=True)


def _size_or_zero(f: McapFile) -> int:
    try:
        return f.tell()
    except (OSError, ValueError):
        return 0


def _read_config(fd: int, decoder: FrameDecoder) -> tuple[RecorderConfig, dict[str, dict[str, str]]]:
    while True:
        data = os.read(fd, 1 << 20)
        if not data:
            raise EOFError("the pipe closed before the configuration arrived")
        for payload in decoder.feed(data):
            kind, _offered, body = decode_frame(payload)
            if kind != KIND_CONFIG:
                raise ValueError(f"first frame is of kind {kind}, not the configuration")
            return RecorderConfig(**body["config"]), body["metadata"]


def run(fd: int, status_block: StatusBlock) -> int:
    """Serve one recorder: read frames from `fd` until end of file, then finish the file."""
    decoder = FrameDecoder()
    status_block.publish({"state": "starting", "pid": os.getpid()})
    config, metadata = _read_config(fd, decoder)
    if config.writer_cpus is not None:
        try:
            os.sched_setaffinity(0, config.writer_cpus)
        except OSError as exc:
            print(f"hfmcd record: cannot pin the writer to CPUs {config.writer_cpus}: {exc}", file=sys.stderr, flush=True)
    writer = RecordWriter(config, metadata)
    stop_at: list[float] = []

    def on_sigterm(_signo: int, _frame: object) -> None:
        if not stop_at:
            stop_at.append(time.monotonic() + SIGTERM_GRACE_S)

    signal.signal(signal.SIGTERM, on_sigterm)
    status_block.publish(writer.status("running"))
    last_status = time.monotonic()
    for payload in decoder.feed(b""):  # frames that arrived with the configuration
        _handle(writer, payload)
    # Poll the pipe every DRAIN_INTERVAL_S instead of waiting in select(): a writer that
    # is not blocked on the pipe needs no wake-up, so the loop's os.write() is a plain copy
    # into the pipe buffer, and the writer runs 100 times a second, not once per tick.
    os.set_blocking(fd, False)
    eof = False
    while not eof:
        got = 0
        while got < DRAIN_CHUNK_BYTES * 8:
            try:
                data = os.read(fd, DRAIN_CHUNK_BYTES)
            except BlockingIOError:
                break
            if not data:
                eof = True
                break
            got += len(data)
            for payload in decoder.feed(data):
                _handle(writer, payload)
        writer.poll()
        now = time.monotonic()
        if now - last_status >= STATUS_INTERVAL_S or eof:
            status_block.publish(writer.status("running"))
            last_status = now
        if stop_at and now >= stop_at[0]:
            break
        if not eof and got < DRAIN_CHUNK_BYTES:
            time.sleep(DRAIN_INTERVAL_S)
    writer.close()
    status_block.publish(writer.status("closed"))
    return 0


def _handle(writer: RecordWriter, payload: bytes) -> None:
    try:
        kind, offered, body = decode_frame(payload)
    except Exception as exc:  # an unpicklable frame is refused, never fatal
        writer.handle_undecodable(exc)
        return
    if kind == KIND_RECORDS:
        writer.handle_records(offered, body)
    elif kind == KIND_METADATA:
        writer.handle_metadata(*body)
    else:
        writer.handle_undecodable(ValueError(f"unexpected frame kind {kind}"))


def _yield_cpu_to_the_loop() -> None:
    """Run as SCHED_IDLE: the writer gets only CPU time nothing else wants, and any
    normal task that wakes up (the loop) preempts it at once. Under sustained full load
    it falls behind, the pipe fills and records are dropped and counted: control first.
    Where SCHED_IDLE is not available, nice 10."""
    try:
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        try:
            os.nice(WRITER_NICE)
        except OSError:
            pass


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hfmcd.record.writer", description=__doc__.splitlines()[0])
    parser.add_argument("--status-fd", type=int, required=True, help="memfd of the status block")
    args = parser.parse_args(argv)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _yield_cpu_to_the_loop()
    status_block = StatusBlock(args.status_fd)
    try:
        return run(sys.stdin.fileno(), status_block)
    except Exception as exc:
        status_block.publish({"state": "failed", "pid": os.getpid(), "fault": f"record writer failed: {type(exc).__name__}: {exc}"})
        raise


if __name__ == "__main__":
    sys.exit(main())
