"""A record writer process that dies is started again by the recorder, a limited number of
times, counted in the stats; the records meanwhile are dropped and counted."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

import hfmcd.record.recorder as recorder_module
from hfmcd.record import Recorder, RecorderConfig, open_record


def wait_for(predicate: Callable[[], bool], what: str, timeout_s: float = 30.0) -> None:
    """30 s: a writer process starts in well under a second on an idle machine, a few on a
    loaded one; only a writer that is never started again takes longer."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


class Feeder:
    """Writes one /loop record per call, numbered, and remembers which were accepted."""

    def __init__(self, rec: Recorder) -> None:
        self.rec = rec
        self.i = 0
        self.accepted: list[int] = []

    def __call__(self) -> None:
        if self.rec.write("/loop", self.i, {"i": self.i}):
            self.accepted.append(self.i)
        self.i += 1


def _written(rec: Recorder) -> int:
    return rec.stats().written


def test_a_killed_writer_is_restarted_and_recording_goes_on(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(recorder_module, "RESTART_DELAYS_S", (0.2, 0.2))
    rec = Recorder.start(RecorderConfig(tmp_path, flush_interval_s=0.05))
    feed = Feeder(rec)
    try:
        for _ in range(50):
            feed()
        wait_for(lambda: _written(rec) == 50, "the first writer to write 50 records")
        first_pid = rec.pid
        os.kill(first_pid, signal.SIGKILL)
        wait_for(lambda: (feed(), rec.pid != first_pid)[1], "a new writer process")
        st = rec.stats()
        assert st.restarts == 1
        assert st.last_fault is not None and "record writer process" in st.last_fault
        assert "restarting it in 0.2 s (1 of 2)" in st.last_fault
        before = feed.i
        for _ in range(50):
            feed()
        wait_for(lambda: rec.stats().written >= 100, "the new writer to write the next 50")
        st = rec.stats()
        assert st.running and st.fault is None and st.dropped >= 1
    finally:
        final = rec.close()
    assert final.restarts == 1 and final.files == 2
    # counts go on across the restart: what the files hold is what the stats say
    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 2
    got = []
    for f in files:
        with open_record(f) as r:
            got += [m.data["i"] for m in r.messages()]
    assert got[:50] == list(range(50))
    assert list(range(before, before + 50)) == got[-50:]
    assert final.written == len(got)
    assert final.written + final.dropped == feed.i


def test_a_writer_that_keeps_dying_is_given_up_on_after_the_limit(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setattr(recorder_module, "RESTART_DELAYS_S", (0.05, 0.05))
    rec = Recorder.start(RecorderConfig(tmp_path, flush_interval_s=0.05))
    feed = Feeder(rec)
    try:
        for n in range(3):
            pid = rec.pid
            wait_for(lambda: rec.stats().running, "the writer to run")
            os.kill(pid, signal.SIGKILL)
            if n < 2:
                wait_for(lambda: (feed(), rec.pid != pid)[1], f"restart {n + 1}")
        wait_for(lambda: (feed(), not rec.stats().running)[1], "the third death to show")
        time.sleep(0.2)                   # four times the restart delay: no restart comes
        for _ in range(10):
            feed()
        st = rec.stats()
        assert rec.pid == pid and st.restarts == 2 and not st.running
        assert st.fault is not None and "restarted 2 times already, not again" in st.fault
        assert st.fault_count >= 3
        assert not rec.write("/loop", 0, {"i": -1})
    finally:
        rec.close()


def test_a_restart_never_makes_a_write_wait_for_the_new_process(tmp_path: Path, monkeypatch) -> None:
    """The fork/exec runs in a helper thread (it waits for the child's exec): made to take
    SLOW_S here, it must not show in any write's time."""
    slow_s = 0.5
    real_spawn = recorder_module.spawn_writer

    def slow_spawn(*args, **kwargs):
        time.sleep(slow_s)
        return real_spawn(*args, **kwargs)

    monkeypatch.setattr(recorder_module, "RESTART_DELAYS_S", (0.0,))
    monkeypatch.setattr(recorder_module, "spawn_writer", slow_spawn)
    rec = Recorder.start(RecorderConfig(tmp_path))
    try:
        pid = rec.pid
        os.kill(pid, signal.SIGKILL)
        wait_for(lambda: not rec.stats().running, "the death to show")
        calls: list[float] = []

        def timed_write() -> None:
            t0 = time.perf_counter()
            rec.write("/loop", 1, {"i": 1})
            calls.append(time.perf_counter() - t0)

        wait_for(lambda: (timed_write(), rec.pid != pid)[1], "the new writer")
        # a fifth of the spawn's time: a write that waited for it would take all of it
        assert max(calls) < slow_s / 5, max(calls)
        assert len(calls) > 10          # writes went on (dropped) while the writer started
    finally:
        rec.close()
