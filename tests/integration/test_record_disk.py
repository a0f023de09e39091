"""A full disk, for real: a small tmpfs filled by another file. The writer reports ENOSPC,
leaves no empty or header-only file however often it retries, and records again once
there is space. (Mounting needs root; elsewhere these tests are skipped.)"""

from __future__ import annotations

import errno
import os
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from tmpfs_support import tmpfs

from hfmcd.record import Recorder, RecorderConfig, open_record
from hfmcd.record.config import KIB
from hfmcd.record.writer import RecordWriter


def fill(directory: Path) -> Path:
    """Fill the file system with one file, to the last block."""
    filler = directory / "filler"
    block = b"\0" * (4 * KIB)
    with open(filler, "wb", buffering=0) as f:
        while True:
            try:
                f.write(block)
            except OSError as exc:
                assert exc.errno == errno.ENOSPC
                break
    return filler


def records_on(directory: Path) -> dict[str, int]:
    return {p.name: p.stat().st_size for p in directory.glob("*.mcap")}


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _batch(start: int, n: int = 20) -> list[tuple[str, int, object]]:
    return [("/state", 1000 + i, {"i": i, "pad": "x" * 100}) for i in range(start, start + n)]


def _writer(directory: Path, clock: FakeClock) -> RecordWriter:
    config = RecorderConfig(directory=directory, chunk_size=4 * KIB, compression="none", retry_interval_s=5.0)
    # the metadata's size: a real one carries the DBC and the parameters, some 20 KiB
    return RecordWriter(config, {"dbc": {"text": "x" * 20 * KIB}}, clock=clock, fsync=False)


def test_a_full_disk_leaves_no_empty_file_and_recording_resumes(tmp_path: Path, capfd) -> None:
    with tmpfs(tmp_path / "full") as full:
        filler = fill(full)
        clock = FakeClock()
        w = _writer(full, clock)
        assert w.fault is not None and "ENOSPC" in w.fault
        i = 0
        for _ in range(7):                       # 35 s of retries on a full disk
            w.handle_records(i, _batch(i))
            i += 20
            clock.t += 5.0
            w.poll()
        assert records_on(full) == {}
        assert w.fault_count == 8 and sum(w.dropped_by_channel.values()) == i
        said = [line for line in capfd.readouterr().err.splitlines() if "fault:" in line]
        assert len(said) == 1 and "ENOSPC" in said[0]    # counted, but said once, not every retry
        filler.unlink()
        clock.t += 5.0
        w.handle_records(i, _batch(i, 100))
        assert w.fault is None and w.written == 100
        w.close()
        (name,) = records_on(full)
        with open_record(full / name) as r:
            assert [m.data["i"] for m in r.messages()] == list(range(i, i + 100))
            assert r.complete


def test_a_disk_that_fills_while_writing_keeps_the_chunks_and_no_empty_retry(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "full") as full:
        clock = FakeClock()
        w = _writer(full, clock)
        first = w.file.path
        i = 0
        while i < 400:
            w.handle_records(i, _batch(i))
            i += 20
        w.file.flush()
        filler = fill(full)
        while w.fault is None:
            w.handle_records(i, _batch(i))
            i += 20
        assert "ENOSPC" in w.fault
        for _ in range(5):                        # retries while still full: nothing new
            clock.t += 5.0
            w.poll()
        assert list(records_on(full)) == [os.path.basename(first)]
        with open_record(first) as r:              # the failed file: its complete chunks
            got = [m.data["i"] for m in r.messages()]
            assert r.truncated and got[:400] == list(range(400))
        filler.unlink()
        clock.t += 5.0
        w.poll()
        assert w.fault is None and w.file is not None and w.file.path != first
        w.close()


def wait_for(predicate: Callable[[], bool], what: str, timeout_s: float = 20.0) -> None:
    """20 s: the writer starts in under a second and retries every 0.2 s; only a writer
    that never recovers takes longer."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.02)


def test_the_writer_process_on_a_full_disk_resumes_when_space_returns(tmp_path: Path) -> None:
    with tmpfs(tmp_path / "full") as full:
        filler = fill(full)
        rec = Recorder.start(RecorderConfig(full, retry_interval_s=0.2, flush_interval_s=0.05),
                             {"dbc": {"text": "x" * 20 * KIB}})
        try:
            i = 0

            def write_some() -> None:
                nonlocal i
                rec.write_batch([("/loop", i, {"i": i})])
                i += 1

            wait_for(lambda: (write_some(), rec.stats().fault_count >= 5)[1], "five failed retries")
            st = rec.stats()
            assert st.fault is not None and "ENOSPC" in st.fault and st.written == 0
            assert records_on(full) == {}
            filler.unlink()
            wait_for(lambda: (write_some(), rec.stats().written > 0)[1], "records written again")
            assert rec.stats().fault is None
        finally:
            final = rec.close()
        (name,) = records_on(full)
        with open_record(full / name) as r:
            assert sum(1 for _ in r.messages()) == final.written and r.complete
