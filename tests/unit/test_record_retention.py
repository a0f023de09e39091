"""The record directory stays within its budget: the writer deletes the oldest finished
records first, never the file being written, and files too old; nothing but its own
record files is ever touched. Driven in-process on a fake monotonic clock."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from hfmcd.errors import ParameterError
from hfmcd.params.tunables import TUNABLES
from hfmcd.record.config import KIB, MIB, MIN_FILES_IN_BUDGET, RecorderConfig, retention_from_params
from hfmcd.record.reader import open_record
from hfmcd.record.retention import BUSY_ELSEWHERE_S
from hfmcd.record.writer import RecordWriter


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class Wall:
    """The real wall clock plus a skew: file modification times are real."""

    def __init__(self) -> None:
        self.skew = 0.0

    def __call__(self) -> float:
        return time.time() + self.skew


def _writer(directory: Path, clock: FakeClock, wall: Wall, **cfg: object) -> RecordWriter:
    config = RecorderConfig(directory=directory, chunk_size=4 * KIB, compression="none", **cfg)  # type: ignore[arg-type]
    return RecordWriter(config, {"hfmcd": {"version": "test"}}, clock=clock, wall_clock=wall,
                        monotonic_ns=lambda: 5, fsync=False)


def _batch(start: int, n: int = 20) -> list[tuple[str, int, object]]:
    return [("/state", 1000 + i, {"i": i, "pad": "x" * 200}) for i in range(start, start + n)]


def _on_disk(directory: Path) -> dict[str, int]:
    return {p.name: p.stat().st_size for p in directory.glob("*.mcap")}


def test_writing_past_the_budget_deletes_the_oldest_and_holds_the_budget(tmp_path: Path) -> None:
    directory = tmp_path / "rec"
    budget = 256 * KIB
    w = _writer(directory, FakeClock(), Wall(), max_file_bytes=64 * KIB, max_total_bytes=budget)
    first = w.file.path
    largest = 0
    i = 0
    while i < 5000:          # about 1.2 MB of records: almost five budgets
        w.handle_records(i, _batch(i))
        i += 20
        sizes = _on_disk(directory)
        largest = max(largest, sum(sizes.values()))
        # exact: finished files are counted at their size on disk, the current one at what
        # was handed to the OS, which is at least what is on disk
        assert sum(sizes.values()) <= budget, sizes
        assert os.path.basename(w.file.path) in sizes          # the current file is never deleted
    current = w.file.path
    w.close()
    assert largest > budget - 64 * KIB, "the budget was never approached: the test wrote too little"
    assert not os.path.exists(first)
    status = w.status("closed")
    assert status["deleted_files"] == w.files - len(_on_disk(directory)) > 0
    # what is left is the newest records, every file complete, in one unbroken run to the last
    left = sorted(directory.glob("*.mcap"))
    assert str(left[-1]) == current
    got = []
    for p in left:
        with open_record(p) as r:
            got += [m.data["i"] for m in r.messages()]
            assert r.complete, p
    assert got == list(range(got[0], 5000)) and got[0] > 0


def test_files_older_than_the_age_limit_are_deleted_but_not_the_current(tmp_path: Path) -> None:
    directory = tmp_path / "rec"
    clock, wall = FakeClock(), Wall()
    w = _writer(directory, clock, wall, max_file_bytes=64 * KIB, max_age_s=3600.0)
    for i in range(0, 1000, 20):
        w.handle_records(i, _batch(i))
    old = sorted(_on_disk(directory))
    assert len(old) >= 3
    wall.skew = 3599.0               # not yet an hour: nothing goes
    clock.t += 61.0                  # past the rescan interval
    w.poll()
    assert sorted(_on_disk(directory)) == old
    wall.skew = 3601.0 + 1.0         # 1 s of slack for the test's own run time
    clock.t += 61.0
    w.poll()
    assert list(_on_disk(directory)) == [os.path.basename(w.file.path)]
    assert w.status("running")["deleted_files"] == len(old) - 1
    w.close()


def test_only_own_record_files_are_deleted_and_a_busy_one_is_left(tmp_path: Path) -> None:
    directory = tmp_path / "rec"
    directory.mkdir()
    long_ago = time.time() - 10 * 86400
    strangers = {"notes.txt": long_ago, "other-20200101-000000-000.mcap": long_ago}
    for name, mtime in strangers.items():
        (directory / name).write_bytes(b"x" * 100 * KIB)
        os.utime(directory / name, (mtime, mtime))
    (directory / "hfmcd-dir.mcap").mkdir()                       # not a regular file
    (directory / "hfmcd-link.mcap").symlink_to(directory / "notes.txt")
    old = directory / "hfmcd-20200101-000000-000.mcap"           # an earlier run's, long finished
    old.write_bytes(b"y" * 100 * KIB)
    os.utime(old, (long_ago, long_ago))
    busy = directory / "hfmcd-20200101-000001-000.mcap"          # changed just now: maybe another writer's
    busy.write_bytes(b"z" * 100 * KIB)
    w = _writer(directory, FakeClock(), Wall(), max_file_bytes=64 * KIB, max_total_bytes=256 * KIB)
    for i in range(0, 400, 20):
        w.handle_records(i, _batch(i))
    assert not old.exists()
    assert busy.exists()
    for name in [*strangers, "hfmcd-dir.mcap", "hfmcd-link.mcap"]:
        assert os.path.lexists(directory / name), name
    w.close()
    assert busy.stat().st_mtime > time.time() - BUSY_ELSEWHERE_S


def test_the_budget_must_hold_several_files() -> None:
    with pytest.raises(ParameterError, match=r"max_total_bytes = 1048576: must be None or an int of at least 4 times"):
        RecorderConfig("/tmp/x", max_file_bytes=1 * MIB, max_total_bytes=1 * MIB)
    with pytest.raises(ParameterError, match=r"max_age_s = 0.0"):
        RecorderConfig("/tmp/x", max_age_s=0.0)


def test_the_parameters_give_the_budget_and_a_file_size_that_fits_it() -> None:
    params = TUNABLES.defaults()
    got = retention_from_params(params)
    assert got == {"max_total_bytes": 2048 * MIB, "max_age_s": 30 * 86400.0, "max_file_bytes": 256 * MIB}
    small = retention_from_params(params.with_changes({"record.max_total_mb": 16}))
    assert small["max_file_bytes"] == 16 * MIB // MIN_FILES_IN_BUDGET
    RecorderConfig("/tmp/x", **small)     # accepted as it is
