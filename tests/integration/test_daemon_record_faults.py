"""Logging never costs control: whatever happens to the record, the daemon's commands are
the same, period for period, as with recording off, and the fault is reported and the lost
records are counted (docs/record.md, "Faults").

The simulated clock makes the loop deterministic, so "the same" is exact: the torque and
mode of both commands and the safety state of every period. (That recording costs the loop
no *time* is a benchmark, bench/loop.py, not a test.)
"""

from __future__ import annotations

import os
import resource
import signal
from pathlib import Path

import pytest
from tmpfs_support import tmpfs
from test_daemon_support import Drive

from hfmcd.record import open_record

SCENARIO, SECONDS = "level", 5.0      # arms at 1 s, assisted strokes from 1.5 s


def control(drive: Drive) -> list[tuple]:
    return [(o.tick, o.torque_l_nm, o.torque_r_nm, o.motor_mode, o.safety.state) for o in drive.outputs]


def drive_with(record_dir: Path | None, fault=None, at_s: float = 1.0) -> Drive:
    """The level scenario for SECONDS; ``fault(drive)`` is called at ``at_s``."""
    d = Drive(SCENARIO, record_dir, duration_s=SECONDS, shutdown_max_s=0.5)
    try:
        d.run_for(at_s)
        if fault is not None:
            fault(d)
        d.run_to_end()
    finally:
        d.close()
    return d


@pytest.fixture(scope="module")
def reference() -> list[tuple]:
    d = drive_with(None)
    assert d.summary.record_path is None
    return control(d)


def assert_same_control(d: Drive, reference: list[tuple]) -> None:
    got = control(d)
    assert len(got) == len(reference)
    first = next((a for a, b in zip(got, reference) if a != b), None)
    assert first is None, f"control differs from recording off at {first}"
    assert any(state.name == "ACTIVE" and tq != 0.0 for _, tq, _, _, state in got)


def test_a_file_where_the_directory_should_be(tmp_path, reference):
    blocked = tmp_path / "records"
    blocked.write_text("not a directory")
    d = drive_with(blocked)
    assert_same_control(d, reference)
    s = d.summary
    assert s.record_fault and str(blocked) in s.record_fault
    assert s.record_written == 0
    # every record the loop offered is counted as dropped: at least /tick, /state, /command
    assert s.record_dropped >= 3 * s.ticks
    assert "fault:" in s.text()


def test_a_full_disk(tmp_path, reference):
    with tmpfs(tmp_path / "full", "64k") as full:
        d = drive_with(full)
        files = sorted(full.glob("*.mcap"))
        # the cut-off file keeps its complete chunks and reads without an exception
        for f in files:
            with open_record(f) as r:
                sum(1 for _ in r.messages())
    assert_same_control(d, reference)
    s = d.summary
    assert s.record_fault and "ENOSPC" in s.record_fault
    assert s.record_dropped > 0
    assert files, "the writer never opened a file"


def test_a_file_size_limit_on_the_live_writer(tmp_path, reference):
    # RLIMIT_FSIZE makes the writer's writes past 100 KiB fail with EFBIG, as a full disk would
    def limit(d: Drive) -> None:
        n = 100 * 1024
        resource.prlimit(d.session.recorder.pid, resource.RLIMIT_FSIZE, (n, n))

    d = drive_with(tmp_path / "rec", limit)
    assert_same_control(d, reference)
    s = d.summary
    assert s.record_fault and "EFBIG" in s.record_fault
    assert s.record_dropped > 0 and s.record_written > 0


def test_a_stalled_writer(tmp_path, reference):
    # SIGSTOP: the writer stops draining, the pipe fills, every later write is dropped at once
    stopped: list[int] = []

    def stall(d: Drive) -> None:
        pid = d.session.recorder.pid
        os.kill(pid, signal.SIGSTOP)
        stopped.append(pid)

    try:
        d = Drive(SCENARIO, tmp_path / "rec", duration_s=SECONDS, shutdown_max_s=0.5)
        d.run_for(1.0)
        stall(d)
        end = round(SECONDS / d.period_s)
        while d.tick < end:
            d.step()
        dropped = d.session.recorder.stats().dropped
        os.kill(stopped.pop(), signal.SIGCONT)
        d.finish()
    finally:
        for pid in stopped:
            os.kill(pid, signal.SIGCONT)
    assert_same_control(d, reference)
    assert dropped > 0
    assert d.summary.record_dropped >= dropped
    assert d.loop.counters.record_refused > 0
    with open_record(d.summary.record_path) as r:       # what got through is a good file
        assert sum(1 for _ in r.messages(["/tick"])) < d.summary.ticks
        assert not r.truncated


def test_a_killed_writer(tmp_path, reference):
    d = drive_with(tmp_path / "rec", lambda d: os.kill(d.session.recorder.pid, signal.SIGKILL))
    assert_same_control(d, reference)
    s = d.summary
    assert s.record_fault and "writer" in s.record_fault
    assert s.record_dropped > 0
