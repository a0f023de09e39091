"""The writer process's logic, driven in-process on a fake clock: rotation, names,
faults and recovery, refused messages, flushing, metadata updates."""

from __future__ import annotations

from pathlib import Path

import pytest

from hfmcd.errors import ParameterError
from hfmcd.record.codec import TICK_INPUT_CODEC, decode_json, tick_input_from_dict
from hfmcd.record.config import KIB, RecorderConfig
from hfmcd.record.reader import open_record
from hfmcd.record.writer import RecordWriter, encode_message
from hfmcd.types import TickInput

WALL_2026 = 1_780_000_000.0  # 2026-05-28 20:26:40 UTC, a fixed wall clock for file names


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _writer(tmp_path: Path, clock: FakeClock, **cfg: object) -> RecordWriter:
    config = RecorderConfig(directory=tmp_path / "rec", **cfg)  # type: ignore[arg-type]
    return RecordWriter(
        config,
        {"hfmcd": {"version": "test"}},
        clock=clock,
        wall_clock=lambda: WALL_2026,
        monotonic_ns=lambda: 5,
        fsync=False,
    )


def _records(start: int, n: int) -> list[tuple[str, int, object]]:
    return [("/state", 1000 + i, {"i": i, "pad": "x" * 200}) for i in range(start, start + n)]


def _read_all(paths: list[str]) -> list[int]:
    out = []
    for p in paths:
        with open_record(p) as r:
            out += [m.data["i"] for m in r.messages()]
            assert r.complete, p
    return out


def test_rotation_by_size_gives_complete_files_that_together_hold_everything(tmp_path: Path) -> None:
    clock = FakeClock()
    w = _writer(tmp_path, clock, max_file_bytes=64 * KIB, chunk_size=4 * KIB, compression="none")
    for k in range(10):
        w.handle_records(k * 100, _records(k * 100, 100))
    w.close()
    assert w.files >= 3
    assert _read_all(w.paths) == list(range(1000))
    for k, p in enumerate(w.paths):
        assert p.endswith(f"-{k:03d}.mcap")
        with open_record(p) as r:
            assert r.metadata()["hfmcd"] == {"version": "test"}  # every file has its metadata
            assert r.metadata()["record"]["file_index"] == str(k)


def test_file_names_follow_prefix_utc_stamp_and_index(tmp_path: Path) -> None:
    w = _writer(tmp_path, FakeClock(), prefix="chair")
    w.close()
    assert [Path(p).name for p in w.paths] == ["chair-20260528-202640-000.mcap"]


def test_an_existing_file_is_never_overwritten(tmp_path: Path) -> None:
    (tmp_path / "rec").mkdir()
    taken = tmp_path / "rec" / "hfmcd-20260528-202640-000.mcap"
    taken.write_bytes(b"keep me")
    w = _writer(tmp_path, FakeClock())
    w.close()
    assert taken.read_bytes() == b"keep me"
    assert Path(w.paths[0]).name == "hfmcd-20260528-202640-001.mcap"


def test_rotation_by_age(tmp_path: Path) -> None:
    clock = FakeClock()
    w = _writer(tmp_path, clock, max_file_age_s=60.0)
    w.handle_records(0, _records(0, 5))
    clock.t += 59.0
    w.poll()
    assert w.files == 1
    clock.t += 1.0
    w.poll()
    assert w.files == 2
    w.handle_records(5, _records(5, 5))
    clock.t += 120.0
    w.poll()
    w.close()
    assert w.files == 3
    assert _read_all(w.paths[:2]) == list(range(10))


def test_an_idle_file_is_not_rotated_by_age(tmp_path: Path) -> None:
    clock = FakeClock()
    w = _writer(tmp_path, clock, max_file_age_s=60.0)
    clock.t += 600.0
    w.poll()
    w.close()
    assert w.files == 1


def test_flush_interval_puts_the_open_chunk_on_disk(tmp_path: Path) -> None:
    clock = FakeClock()
    w = _writer(tmp_path, clock, flush_interval_s=0.5)
    w.handle_records(0, _records(0, 3))  # far less than a chunk: still in memory
    with open_record(w.paths[0]) as r:
        assert list(r.messages()) == []
    clock.t += 0.5
    w.poll()
    with open_record(w.paths[0]) as r:  # the live file reads as a cut-off one
        assert [m.data["i"] for m in r.messages()] == [0, 1, 2]
        assert r.truncated
    w.close()


def test_unwritable_directory_is_a_fault_that_drops_and_counts_then_recovers(tmp_path: Path) -> None:
    clock = FakeClock()
    (tmp_path / "rec").write_text("a file where the directory should be")
    w = _writer(tmp_path, clock, retry_interval_s=5.0)
    assert w.fault is not None and "cannot create record directory" in w.fault and str(tmp_path / "rec") in w.fault
    assert "ENOTDIR" in w.fault or "EEXIST" in w.fault
    w.handle_records(0, _records(0, 7))
    assert w.dropped_by_channel == {"/state": 7} and w.written == 0
    clock.t += 5.0
    w.poll()  # retries, fails again
    assert w.fault_count == 2
    (tmp_path / "rec").unlink()
    clock.t += 5.0
    w.handle_records(7, _records(7, 3))  # the retry is due: opens a file, writes these
    assert w.fault is None and w.written == 3
    w.close()
    assert _read_all(w.paths) == [7, 8, 9]
    assert w.last_fault is not None


def test_write_error_mid_file_abandons_it_readable_and_recovers_in_a_new_file(tmp_path: Path) -> None:
    clock = FakeClock()
    w = _writer(tmp_path, clock, chunk_size=4 * KIB, compression="none", retry_interval_s=1.0)
    w.handle_records(0, _records(0, 50))
    assert w.file is not None
    first = w.paths[0]

    def full(*_a: object) -> int:
        raise OSError(28, "No space left on device")

    w.file._file.write = full  # type: ignore[method-assign]  # the disk fills up now
    w.handle_records(50, _records(50, 50))
    assert w.fault is not None and "No space left on device (ENOSPC)" in w.fault and first in w.fault
    assert w.dropped_by_channel["/state"] > 0
    assert w.written + w.dropped_by_channel["/state"] <= 100
    clock.t += 1.0
    w.handle_records(100, _records(100, 5))
    w.close()
    assert w.fault is None and len(w.paths) == 2
    with open_record(first) as r:
        got = [m.data["i"] for m in r.messages()]
        assert r.truncated and got == list(range(len(got))) and len(got) > 0  # its complete chunks
    assert _read_all(w.paths[1:]) == list(range(100, 105))


def test_bad_messages_are_refused_one_by_one_and_named(tmp_path: Path) -> None:
    w = _writer(tmp_path, FakeClock())
    w.handle_records(
        0,
        [
            ("/state", 1, {"ok": 1}),
            ("/state", 2, [1, 2]),
            ("/state", -3, {"ok": 2}),
            ("/nope", 4, {"ok": 3}),
            ("/can/rx", 5, {"arbitration_id": 1}),
            ("/state", 6, {"ok": 4}),
        ],
    )
    w.close()
    assert w.rejected == 4 and w.written == 2
    assert w.last_error is not None and w.last_error.startswith("/can/rx: ValueError: CAN frame without 'data'")
    with open_record(w.paths[0]) as r:
        assert [m.data for m in r.messages()] == [{"ok": 1}, {"ok": 4}]


def test_update_metadata_reaches_the_current_and_later_files(tmp_path: Path) -> None:
    clock = FakeClock()
    w = _writer(tmp_path, clock, max_file_age_s=10.0)
    w.handle_records(0, _records(0, 1))
    w.handle_metadata("params", {"json": '{"alpha": 2.0}'})
    clock.t += 10.0
    w.poll()
    w.close()
    with open_record(w.paths[0]) as r:
        assert r.metadata()["params"] == {"json": '{"alpha": 2.0}'}
    with open_record(w.paths[1]) as r:
        assert r.metadata_records()[1] == ("params", {"json": '{"alpha": 2.0}'})


def test_upstream_drops_are_known_from_the_offered_count(tmp_path: Path) -> None:
    w = _writer(tmp_path, FakeClock())
    w.handle_records(0, _records(0, 2))
    w.handle_records(10, _records(10, 2))  # the loop dropped 8 in between
    w.close()
    assert w.upstream_dropped == 8
    with open_record(w.paths[0]) as r:
        assert r.metadata()["record_end"]["dropped_before_writer_total"] == "8"


def test_tick_tuple_form_is_encoded_as_the_tick_input() -> None:
    ti = TickInput(tick=9, rim_torque_r_nm=1.25)
    data = encode_message("/tick", 0, TICK_INPUT_CODEC.to_tuple(ti))
    assert tick_input_from_dict(decode_json(data)) == ti


def test_json_bytes_are_written_as_given() -> None:
    assert encode_message("/loop", 0, b'{"a":1}') == b'{"a":1}'


@pytest.mark.parametrize(
    "bad",
    [{"chunk_size": 10}, {"compression": "gzip"}, {"max_file_age_s": 0}, {"prefix": "a/b"}, {"writer_cpus": (-1,)}, {"writer_cpus": [0]}],
)
def test_config_errors_name_the_parameter(tmp_path: Path, bad: dict) -> None:
    name = next(iter(bad))
    with pytest.raises(ParameterError, match=name):
        RecorderConfig(directory=tmp_path, **bad)
