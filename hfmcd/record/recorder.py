"""The recorder as the loop sees it: hand records to the writer process without waiting.

Why another process (DESIGN.md section 7): building an MCAP chunk holds the GIL for
milliseconds (1.4-4.5 ms for a 64 KiB chunk), and any thread of the loop's process doing
real work costs the loop up to a GIL switch interval (5 ms). So the loop's process only
pickles plain values and writes them to a pipe; JSON, MCAP, compression and file I/O run
in :mod:`hfmcd.record.writer`, a fresh interpreter started with :mod:`subprocess` (not
``fork``: the daemon has threads; and not :class:`multiprocessing.Queue`, whose feeder
thread would pickle and write *inside* the loop's process, the very contention avoided).

The pipe is the bounded queue: its write end is non-blocking, so a full pipe (a writer
that fell behind) makes :meth:`Recorder.write` return False at once and count a drop.
One ``os.write`` of a frame up to PIPE_BUF (4 KiB) is all or nothing; a larger frame may
go in part, and its rest is sent before anything else, so the stream never loses step.
Status flows back through shared memory (:class:`~hfmcd.record.transport.StatusBlock`).

Nothing in ``write*`` raises: a message that cannot be pickled, an unknown channel, a dead
writer are counted and reported in :meth:`Recorder.stats`. A writer process that dies is
started again, :data:`RESTART_DELAYS_S` after its death (longer each time), at most
``len(RESTART_DELAYS_S)`` times in a recorder's life: the first write after the delay
starts it in a helper thread (the fork/exec waits for the child), a later write swaps it
in. The records meanwhile are dropped and counted, and ``stats().restarts`` says how often
it happened. The new writer begins a new file; the counts of ``stats()`` go on from the
dead one's.

One thread writes: ``write``, ``write_batch`` and ``update_metadata`` are called from the
loop's thread only (a lock would let another thread, waiting for the GIL, hold up the
loop for a switch interval). Other threads hand their records to the loop; ``stats``
may be called from any thread.
"""

from __future__ import annotations

import collections
import os
import pickle
import select
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hfmcd.errors import RecordError
from hfmcd.record.channels import TOPICS
from hfmcd.record.codec import TICK_INPUT_CODEC
from hfmcd.record.config import RecorderConfig
from hfmcd.record.metadata import check_metadata
from hfmcd.record.process import WriterProcess, end_writer, spawn_writer
from hfmcd.record.transport import FRAME_HEADER, KIND_METADATA, KIND_RECORDS, encode_frame, write_all_blocking
from hfmcd.types import TickInput

# Delay before each restart of a dead writer, from its death (s); one restart per entry:
# a writer that keeps dying is given up on rather than restarted forever.
RESTART_DELAYS_S = (1.0, 2.0, 4.0, 8.0, 16.0)

_tick_to_tuple = TICK_INPUT_CODEC.to_tuple
_pack_header = FRAME_HEADER.pack
_dumps = pickle.dumps


@dataclass(frozen=True)
class RecorderStats:
    """What the recorder did so far (a snapshot; counts are since start).

    written: messages in files. dropped: messages lost (queue full, writer down or faulted),
    by channel in dropped_by_channel. rejected: messages refused as malformed (unknown
    channel, unpicklable, no JSON form), last_error says why. bytes/files/current_path: the
    files written. fault: the current fault (None when writing), last_fault and
    fault_count its history. running: the writer process is alive. restarts: how often a
    dead writer process was started again (at most len(RESTART_DELAYS_S)). deleted_files,
    deleted_bytes: old records deleted to keep the budget; retention_error: the last
    deletion that failed.
    """

    written: int = 0
    dropped: int = 0
    dropped_by_channel: dict[str, int] = field(default_factory=dict)
    rejected: int = 0
    last_error: str | None = None
    bytes: int = 0
    files: int = 0
    current_path: str | None = None
    fault: str | None = None
    last_fault: str | None = None
    fault_count: int = 0
    queue_capacity_bytes: int = 0
    running: bool = False
    restarts: int = 0
    deleted_files: int = 0
    deleted_bytes: int = 0
    retention_error: str | None = None


# Counters of a writer's status that go on across a restart (summed over the writers).
_SUMMED = ("written", "dropped_in_writer", "rejected", "bytes", "files", "fault_count",
           "deleted_files", "deleted_bytes")


class Recorder:
    """Records to MCAP from the loop without ever blocking it. Create with :meth:`start`."""

    def __init__(self, writer: WriterProcess, config: RecorderConfig, meta: Mapping[str, Mapping[str, str]]) -> None:
        self._w = writer
        self._proc = writer.proc
        self._fd = writer.fd
        self._status = writer.status
        self._capacity = writer.capacity
        self._config = config
        self._meta = {k: dict(v) for k, v in meta.items()}   # what a restarted writer is given
        self._wait_s = float(config.wait_when_full_s)
        self._stalled = False        # a wait ran out: no more waiting until the writer catches up
        self._pending: memoryview | None = None
        self._offered = 0            # records offered to the current writer
        self._dropped = 0
        self._dropped_by_channel: collections.Counter[str] = collections.Counter()
        self._rejected = 0
        self._last_error: str | None = None
        self._fault: str | None = None
        self._last_loss: str | None = None
        self._losses = 0
        self._down = False
        self._closed = False
        self._final: RecorderStats | None = None
        self._child: dict[str, Any] = {}
        self._base: collections.Counter[str] = collections.Counter()     # of the dead writers
        self._base_by_channel: collections.Counter[str] = collections.Counter()
        self._dead: list[WriterProcess] = []
        self._restarts = 0
        self._restart_at: float | None = None
        self._spawner: threading.Thread | None = None
        self._spawned: list[WriterProcess | RecordError] = []
        self._dropped_at_start = 0

    # ---------------------------------------------------------------- lifecycle

    @classmethod
    def start(
        cls,
        config: RecorderConfig,
        metadata: Mapping[str, Mapping[str, str]] | None = None,
        *,
        start_timeout_s: float = 30.0,
    ) -> Recorder:
        """Start the writer process and wait until it has opened its first file (or
        reported a fault: a record fault never stops the daemon from starting).

        Raises ParameterError for bad metadata and RecordError if the writer process
        cannot be started at all.
        """
        meta = check_metadata(metadata or {})
        self = cls(spawn_writer(config, meta), config, meta)
        proc, status = self._proc, self._status
        deadline = time.monotonic() + start_timeout_s
        while True:
            child = status.read() or {}
            if child.get("state") in ("running", "closed"):
                break
            code = proc.poll()
            if code is not None or child.get("state") == "failed":
                self.close(timeout_s=1.0)
                raise RecordError(f"record writer exited at start (status {code}): {child.get('fault', 'see its stderr')}")
            if time.monotonic() > deadline:
                self.close(timeout_s=1.0)
                raise RecordError(f"record writer did not start within {start_timeout_s} s")
            time.sleep(0.01)
        return self

    def close(self, timeout_s: float = 5.0) -> RecorderStats:
        """Flush, let the writer finish the file (last chunk, summary, footer), join it.

        Waits at most `timeout_s` before terminating the writer (which then still
        finishes its file within two seconds). Returns the final stats. Idempotent.
        """
        if self._final is not None:
            return self._final
        self._closed = True
        if self._pending is not None and not self._down:
            try:
                write_all_blocking(self._fd, bytes(self._pending))
            except OSError:
                pass
            self._pending = None
        if self._spawner is not None:          # a restart under way: wait for it, then end it
            self._spawner.join(timeout=10.0)
            if self._spawned and isinstance(self._spawned[-1], WriterProcess):
                self._dead.append(self._spawned.pop())
        end_writer(self._w, timeout_s)
        for w in self._dead:
            end_writer(w, 0.0)
        self._final = self.stats()
        for w in (*self._dead, self._w):
            w.status.close()
        return self._final

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def pid(self) -> int:
        """Process id of the current writer."""
        return self._proc.pid

    def _begin_restart(self) -> None:
        """Set the dead writer's counts aside and start a new one in a helper thread: the
        fork/exec waits for the child to exec (1-13 ms measured on a loaded machine), which
        the loop's thread must not (the wait releases the GIL)."""
        self._restart_at = None
        self._restarts += 1
        old = self._w
        child = old.status.read() or self._child
        for key in _SUMMED:
            self._base[key] += int(child.get(key, 0) or 0)
        self._base_by_channel.update(child.get("dropped_by_channel", {}))
        # what the dead writer never read from the pipe (its last status is at most 0.1 s old)
        unread = self._offered - (self._dropped - self._dropped_at_start) - int(child.get("received", 0))
        self._base["dropped_in_writer"] += max(0, unread)
        self._offered = 0
        self._dropped_at_start = self._dropped
        self._child = {}
        self._pending = None
        self._dead.append(old)
        old.close_fd()
        config, meta, result = self._config, dict(self._meta), self._spawned

        def spawn() -> None:
            try:
                result.append(spawn_writer(config, meta))
            except RecordError as exc:
                result.append(exc)

        self._spawner = threading.Thread(target=spawn, name="record-writer-start", daemon=True)
        self._spawner.start()

    def _finish_restart(self) -> None:
        """Swap in the writer the helper thread started (loop thread, from a write)."""
        assert self._spawner is not None
        self._spawner.join()
        self._spawner = None
        got = self._spawned.pop() if self._spawned else RecordError("the record writer start gave no result")
        if isinstance(got, RecordError):
            self._loss(f"{got}; restart {self._restarts} of {len(RESTART_DELAYS_S)} failed")
            return
        self._w, self._proc, self._fd, self._status, self._capacity = got, got.proc, got.fd, got.status, got.capacity
        self._down = False
        self._fault = None
        _say(f"started a new record writer (pid {got.proc.pid}, restart {self._restarts} of {len(RESTART_DELAYS_S)})")

    # ---------------------------------------------------------------- hot path

    def write(self, channel: str, t_ns: int, message: Any) -> bool:
        """Queue one message (a dict, NamedTuple, dataclass, JSON bytes, or a TickInput on
        `/tick`) for `channel` at `t_ns` (monotonic ns). Never blocks, never raises.

        Returns True if queued; False if dropped (queue full, writer down: counted) or
        rejected (unknown channel, unpicklable message: counted, see stats().last_error).
        """
        if channel not in TOPICS:
            self._reject(f"unknown channel {channel!r}", ((channel, t_ns, message),))
            return False
        if type(message) is TickInput:
            message = _tick_to_tuple(message)
        return self._send_records(((channel, t_ns, message),))

    def write_batch(self, records: Sequence[tuple[str, int, Any]]) -> bool:
        """Queue several ``(channel, t_ns, message)`` at once (one system call): all are
        queued or all dropped. The cheapest way to record a tick. Never blocks, never raises;
        a malformed entry is rejected alone."""
        out = []
        for record in records:
            try:
                channel, t_ns, message = record
            except (TypeError, ValueError):
                self._reject(f"a batch entry must be (channel, t_ns, message), not {record!r:.80}", ((None, 0, None),))
                continue
            if channel not in TOPICS:
                self._reject(f"unknown channel {channel!r}", (record,))
                continue
            if type(message) is TickInput:
                record = (channel, t_ns, _tick_to_tuple(message))
            out.append(record)
        if not out:
            return False
        return self._send_records(tuple(out))

    def update_metadata(self, name: str, data: Mapping[str, str]) -> bool:
        """Replace one metadata record (e.g. "params" after a change) for the current and
        every later file. Never blocks; returns False if the queue was full (not retried)."""
        try:
            entry = check_metadata({name: data})
        except ValueError as exc:
            self._reject(str(exc), ())
            return False
        self._meta[name] = entry[name]
        frame = encode_frame(KIND_METADATA, self._offered, (name, entry[name]))
        return self._send(frame)

    def _send_records(self, records: tuple[tuple[str, int, Any], ...]) -> bool:
        if self._down:
            if self._spawner is not None:
                if not self._spawner.is_alive():
                    self._finish_restart()
            elif self._restart_at is not None and time.monotonic() >= self._restart_at:
                self._begin_restart()
        offered = self._offered
        self._offered = offered + len(records)
        if self._down:
            self._drop(records)
            return False
        try:
            payload = _dumps((KIND_RECORDS, offered, records), 5)
        except Exception as exc:  # never raise into the loop
            self._reject(f"cannot pickle a record: {type(exc).__name__}: {exc}", records)
            return False
        if self._send(_pack_header(len(payload)) + payload):
            return True
        self._drop(records)
        return False

    def _send(self, frame: bytes) -> bool:
        if self._down or self._closed:
            return False
        if self._wait_s > 0.0 and not self._stalled:
            return self._send_waiting(frame)
        try:
            if self._pending is not None:
                n = os.write(self._fd, self._pending)
                if n < len(self._pending):
                    self._pending = self._pending[n:]
                    return False
                self._pending = None
            n = os.write(self._fd, frame)
        except BlockingIOError:
            return False
        except OSError as exc:  # EPIPE: the writer process is gone
            self._lost(f"record writer process is gone: {exc.strerror or exc}")
            return False
        if n < len(frame):
            self._pending = memoryview(frame)[n:]
        else:
            self._stalled = False    # the writer keeps up again
        return True

    def _send_waiting(self, frame: bytes) -> bool:
        """:meth:`_send` for a loop on a simulated clock (``wait_when_full_s``): wait for
        room up to that long (a writer stopped for good still costs only that), then drop."""
        deadline = time.monotonic() + self._wait_s
        data = bytes(self._pending) + frame if self._pending is not None else frame
        view = memoryview(data)
        while view:
            try:
                view = view[os.write(self._fd, view):]
            except BlockingIOError:
                pass
            except OSError as exc:
                self._lost(f"record writer process is gone: {exc.strerror or exc}")
                return False
            if view:
                left = deadline - time.monotonic()
                if left <= 0.0:
                    self._stalled = True
                    break
                select.select([], [self._fd], [], min(left, 0.1))
        rest = len(view)
        if rest < len(frame):          # all of it, or begun: the rest goes before anything else
            self._pending = view if rest else None
            return True
        # not begun: the frame is dropped; what is left of an earlier frame stays pending
        self._pending = view[:rest - len(frame)] if rest > len(frame) else None
        return False

    def _drop(self, records: Sequence[tuple[str, int, Any]]) -> None:
        self._dropped += len(records)
        counter = self._dropped_by_channel
        for record in records:
            counter[record[0]] += 1

    def _reject(self, message: str, records: Sequence[tuple[str, int, Any]]) -> None:
        self._rejected += max(1, len(records))
        self._last_error = message[:500]

    def _lost(self, message: str) -> None:
        """The writer process is gone: drop from now on, and plan its restart."""
        if self._down:
            return              # already known (stats() and a write may both notice)
        self._down = True
        code = self._proc.poll()
        self._loss(message if code is None else f"{message} (exit status {code})")

    def _loss(self, message: str) -> None:
        self._losses += 1
        if self._restarts < len(RESTART_DELAYS_S):
            delay = RESTART_DELAYS_S[self._restarts]
            self._restart_at = time.monotonic() + delay
            message += f"; restarting it in {delay:g} s ({self._restarts + 1} of {len(RESTART_DELAYS_S)})"
        else:
            message += f"; restarted {self._restarts} times already, not again"
        self._fault = self._last_loss = message
        _say(message)

    # ---------------------------------------------------------------- status

    def stats(self) -> RecorderStats:
        """A snapshot of the counters, merged from this process and the writers' status
        (the current one's and the dead ones' before a restart)."""
        if self._final is not None:
            return self._final
        status = self._status
        child = status.read()
        if child is not None and status is self._status:   # not the dead writer's, read across a restart
            self._child = child
        child = self._child
        running = self._proc.poll() is None
        if not running and not self._closed and not self._down:
            self._lost(f"record writer process exited (status {self._proc.returncode})")

        def total(key: str) -> int:
            return self._base[key] + int(child.get(key, 0) or 0)

        by_channel = collections.Counter(self._dropped_by_channel)
        by_channel.update(self._base_by_channel)
        by_channel.update(child.get("dropped_by_channel", {}))
        return RecorderStats(
            written=total("written"),
            dropped=self._dropped + total("dropped_in_writer"),
            dropped_by_channel=dict(by_channel),
            rejected=self._rejected + total("rejected"),
            last_error=self._last_error or child.get("last_error"),
            bytes=total("bytes"),
            files=total("files"),
            current_path=child.get("current_path"),
            fault=self._fault or child.get("fault"),
            last_fault=self._fault or child.get("last_fault") or self._last_loss,
            fault_count=total("fault_count") + self._losses,
            queue_capacity_bytes=self._capacity,
            running=running,
            restarts=self._restarts,
            deleted_files=total("deleted_files"),
            deleted_bytes=total("deleted_bytes"),
            retention_error=child.get("retention_error"),
        )


def _say(message: str) -> None:
    print(f"hfmcd record: {message}", file=sys.stderr, flush=True)
