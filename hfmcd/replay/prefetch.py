"""Reading a record in a second process while the core steps (replay of long records).

Replay is a chain: read the chunks (decompress, parse every record, CAN frames too),
decode each `/tick` (JSON, then the TickInput), step the core, compare. The core's steps
depend on each other, but the reading does not depend on them: :class:`PrefetchSource`
runs a :class:`~hfmcd.replay.source.ReplaySource` in a child process
(``python -m hfmcd.replay.prefetch PATH``, a fresh interpreter as the record writer is:
no ``fork`` of a process that may have threads, and no re-import of the caller's main
module as ``multiprocessing``'s spawn does) and hands its ticks over its standard output
in batches of :data:`BATCH`, each a length-prefixed pickle of RecordedTicks (unpickling
costs about a tenth of reading and decoding them), so that on two CPUs reading overlaps
stepping (bench/replay.py measures it).

It has the ReplaySource's interface. The file is opened here first, so that a file that is
not a record is refused before any process starts; a RecordError in the child comes back
as the same one-line RecordError; a child that dies is a RecordError naming its exit
status and last words. The child ignores SIGINT (the parent's Ctrl-C ends it) and is
ended by :meth:`close`.
"""

from __future__ import annotations

import os
import pickle
import signal
import struct
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import hfmcd
from hfmcd.errors import HfmcdError, RecordError
from hfmcd.replay.source import RecordedTick, ReplaySource

BATCH = 256
_LENGTH = struct.Struct("<I")
_WAIT_S = 5.0


def _send(out: IO[bytes], obj: Any) -> None:
    data = pickle.dumps(obj, protocol=5)
    out.write(_LENGTH.pack(len(data)))
    out.write(data)


def serve(path: str, out: IO[bytes]) -> None:
    """The child's work: every tick of `path` to `out`, then the file's damage."""
    try:
        with ReplaySource(path) as src:
            batch: list[RecordedTick] = []
            for rec in src.ticks():
                batch.append(rec)
                if len(batch) >= BATCH:
                    _send(out, ("ticks", batch, src.position()))
                    batch = []
            _send(out, ("ticks", batch, src.position()))
            _send(out, ("end", (src.truncated, src.lost_bytes, src.lost_chunks, src.damage, src.ticks_read)))
    except HfmcdError as exc:
        _send(out, ("error", str(exc)))
    out.flush()


def _read_exact(f: IO[bytes], n: int) -> bytes:
    data = f.read(n)
    if data is None or len(data) < n:
        raise EOFError
    return data


class PrefetchSource:
    """A ReplaySource whose reading runs in a child process (module docstring)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        with ReplaySource(path) as head:      # refuses a file that is not a record, here
            self.path = head.path
            self.params = head.params
            self.metadata = head.metadata
            self.size_bytes = head.size_bytes
        self.truncated = False
        self.lost_bytes = 0
        self.lost_chunks = 0
        self.damage: str | None = None
        self.ticks_read = 0
        self._position = 0
        env = dict(os.environ)
        package_root = str(Path(hfmcd.__file__).resolve().parent.parent)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "hfmcd.replay.prefetch", self.path],
                                          stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, env=env)
        except OSError as exc:
            raise RecordError(f"cannot start the replay's reader ({sys.executable}): {exc}") from None

    def position(self) -> int:
        return self._position

    def ticks(self) -> Iterator[RecordedTick]:
        out = self._proc.stdout
        assert out is not None
        while True:
            try:
                n = _LENGTH.unpack(_read_exact(out, _LENGTH.size))[0]
                kind, *rest = pickle.loads(_read_exact(out, n))
            except (EOFError, OSError, pickle.UnpicklingError):
                raise RecordError(self._died()) from None
            if kind == "ticks":
                batch, self._position = rest
                yield from batch
            elif kind == "end":
                self.truncated, self.lost_bytes, self.lost_chunks, self.damage, self.ticks_read = rest[0]
                return
            else:
                raise RecordError(rest[0])

    def _died(self) -> str:
        try:
            code = self._proc.wait(_WAIT_S)
        except subprocess.TimeoutExpired:
            code = None
        err = self._proc.stderr.read().decode(errors="replace").strip().splitlines() if self._proc.stderr else []
        last = f": {err[-1]}" if err else ""
        return f"{self.path}: the replay's reader process ended without a result (exit status {code}){last}"

    def close(self) -> None:
        if self._proc.poll() is None:
            self._proc.terminate()
        try:
            self._proc.wait(_WAIT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        for f in (self._proc.stdout, self._proc.stderr):
            if f is not None:
                f.close()

    def __enter__(self) -> PrefetchSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m hfmcd.replay.prefetch RECORD.mcap", file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        serve(args[0], sys.stdout.buffer)
    except BrokenPipeError:        # the parent stopped reading (a check that failed early)
        return 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
