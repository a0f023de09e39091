"""The recorder with its real writer process: exact round trip through the file, a stalled,
killed or faulted writer, a full disk, a crash of the loop's process.

Nothing here asserts timing; waits poll a condition with a generous deadline.
"""

from __future__ import annotations

import dataclasses
import math
import os
import random
import resource
import signal
import struct
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from hfmcd.errors import ParameterError
from hfmcd.record import Recorder, RecorderConfig, open_record, standard_metadata, tick_input_from_dict
from hfmcd.record.config import KIB
from hfmcd.types import NODE_COUNT, AssistMode, BusState, MotorState, OperatorRequest, RxStatus, TickInput

DEADLINE_S = 20.0  # generous: only a hung writer takes this long


def wait_for(predicate: Callable[[], bool], what: str, timeout_s: float = DEADLINE_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.01)


def _files(directory: Path) -> list[Path]:
    return sorted(directory.glob("*.mcap"))


def _random_float(rng: random.Random) -> float:
    kind = rng.randrange(10)
    if kind == 0:
        return rng.choice((math.nan, math.inf, -math.inf, -0.0, 5e-324, 1.7976931348623157e308))
    if kind == 1:
        return struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0]  # any bit pattern
    return rng.uniform(-100.0, 100.0)


def _random_tick_input(rng: random.Random, tick: int) -> TickInput:
    f = lambda: _random_float(rng)  # noqa: E731
    return TickInput(
        tick=tick,
        encoder_count_l=rng.randrange(65536),
        encoder_count_r=rng.randrange(65536),
        motor_torque_l_nm=f(),
        motor_torque_r_nm=f(),
        rim_torque_l_nm=f(),
        rim_torque_r_nm=f(),
        pitch_rate_rad_s=f(),
        yaw_rate_rad_s=f(),
        accel_x_m_s2=f(),
        accel_z_m_s2=f(),
        valid=tuple(rng.random() < 0.9 for _ in range(NODE_COUNT)),
        rejected=tuple(rng.randrange(3) for _ in range(NODE_COUNT)),
        motor_fault_bits=(rng.randrange(256), rng.randrange(256)),
        motor_state=(rng.choice(list(MotorState)), rng.choice(list(MotorState))),
        motor_temp_c=(f(), f()),
        supply_voltage_v=f(),
        health_valid=(rng.random() < 0.5, rng.random() < 0.5),
        bus_state=rng.choice(list(BusState)),
        consecutive_overruns=rng.randrange(5),
        request=OperatorRequest(rng.choice(list(AssistMode)), rng.random() < 0.1, rng.random() < 0.1),
    )


def _bits(value: object) -> object:
    """Floats by their IEEE-754 bits (NaN as one class: its payload is not kept)."""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else struct.pack("<d", value)
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    if dataclasses.is_dataclass(value):
        return tuple(_bits(getattr(value, f.name)) for f in dataclasses.fields(value))
    return (type(value), value)


def test_tick_inputs_round_trip_through_recorder_and_file_bit_for_bit(tmp_path: Path) -> None:
    rng = random.Random(2024)
    sent: list[TickInput] = []
    meta = standard_metadata(dbc_text="VERSION \"\"\n", params={"alpha": 0.5})
    with Recorder.start(RecorderConfig(tmp_path, chunk_size=8 * KIB), meta) as rec:
        for tick in range(2000):
            ti = _random_tick_input(rng, tick)
            t_ns = 1_000_000_000 + tick * 2_000_000
            frame = {"arbitration_id": 0x100 + tick % 5, "data": bytes([tick % 256] * 8), "status": RxStatus.OK}
            ok = rec.write_batch([("/can/rx", t_ns, frame), ("/tick", t_ns, ti), ("/state", t_ns, {"tick": tick})])
            if ok:
                sent.append(ti)
            else:  # the writer fell behind this burst; dropped records are counted, not lost silently
                time.sleep(0.01)
        stats = rec.close()
    assert len(sent) > 1000  # most got through; the rest are counted below
    assert stats.written == 3 * len(sent) and stats.dropped == 3 * (2000 - len(sent))
    assert stats.fault is None and stats.rejected == 0 and not stats.running
    (path,) = _files(tmp_path)
    with open_record(path) as r:
        got = [tick_input_from_dict(m.data) for m in r.messages(["/tick"])]
        assert r.complete
        assert r.metadata()["params"]["json"] == '{"alpha": 0.5}'
    assert [_bits(t) for t in got] == [_bits(t) for t in sent]


def test_write_never_blocks_on_a_stalled_writer_and_counts_every_drop(tmp_path: Path) -> None:
    rec = Recorder.start(RecorderConfig(tmp_path, queue_capacity_bytes=64 * KIB))
    os.kill(rec.pid, signal.SIGSTOP)  # the writer stops draining the pipe
    try:
        results = [rec.write("/loop", i, {"i": i, "pad": "x" * 100}) for i in range(5000)]
    finally:
        os.kill(rec.pid, signal.SIGCONT)
    accepted = results.count(True)
    assert 0 < accepted < 5000  # the pipe filled up, and write() said so instead of waiting
    stats = rec.stats()
    assert stats.dropped == 5000 - accepted and stats.dropped_by_channel == {"/loop": 5000 - accepted}
    final = rec.close()
    assert final.written == accepted and final.dropped == 5000 - accepted
    (path,) = _files(tmp_path)
    with open_record(path) as r:
        assert [m.data["i"] for m in r.messages()] == [i for i, ok in enumerate(results) if ok]


def test_on_a_simulated_clock_the_loop_waits_for_a_stopped_writer_instead_of_dropping(tmp_path: Path) -> None:
    """wait_when_full_s (the simulated clock's recorder): a writer that falls behind for a
    while costs the loop time, not records; one stopped for good costs one wait, then
    drops are counted as ever."""
    import threading

    rec = Recorder.start(RecorderConfig(tmp_path, queue_capacity_bytes=64 * KIB, wait_when_full_s=30.0))
    os.kill(rec.pid, signal.SIGSTOP)
    # resume it once the loop has had to wait: the pipe (64 KiB) holds ~400 of these
    resume = threading.Timer(0.3, os.kill, (rec.pid, signal.SIGCONT))
    resume.start()
    try:
        results = [rec.write("/loop", i, {"i": i, "pad": "x" * 100}) for i in range(3000)]
    finally:
        resume.join()
        os.kill(rec.pid, signal.SIGCONT)
    assert all(results) and rec.stats().dropped == 0
    final = rec.close()
    assert final.written == 3000 and final.dropped == 0
    (path,) = _files(tmp_path)
    with open_record(path) as r:
        assert [m.data["i"] for m in r.messages()] == list(range(3000))

    stuck = Recorder.start(RecorderConfig(tmp_path / "stuck", queue_capacity_bytes=64 * KIB,
                                          wait_when_full_s=0.05))
    os.kill(stuck.pid, signal.SIGSTOP)
    try:
        results = [stuck.write("/loop", i, {"i": i, "pad": "x" * 100}) for i in range(3000)]
    finally:
        os.kill(stuck.pid, signal.SIGCONT)
    accepted = results.count(True)
    assert 0 < accepted < 3000
    final = stuck.close()
    assert final.written == accepted and final.dropped == 3000 - accepted
    (path,) = _files(tmp_path / "stuck")
    with open_record(path) as r:      # the stream kept step: what was accepted is all there
        assert [m.data["i"] for m in r.messages()] == [i for i, ok in enumerate(results) if ok]


def test_wait_when_full_is_validated() -> None:
    for bad in (-1.0, math.nan, 61.0, True):
        with pytest.raises(ParameterError) as e:
            RecorderConfig("/tmp/x", wait_when_full_s=bad)
        assert e.value.name == "wait_when_full_s"


def test_a_frame_larger_than_the_pipe_goes_in_parts_and_keeps_the_stream_in_step(tmp_path: Path) -> None:
    with Recorder.start(RecorderConfig(tmp_path, queue_capacity_bytes=64 * KIB)) as rec:
        big = {"blob": "z" * (300 * KIB)}
        assert rec.write("/params", 1, big)
        accepted = [i for i in range(200) if rec.write("/loop", 2 + i, {"i": i})]
        wait_for(lambda: rec.write("/loop", 10_000, {"i": -1}), "the big frame to drain")
        stats = rec.close()
    assert stats.written == len(accepted) + 2 and stats.rejected == 0
    with open_record(_files(tmp_path)[0]) as r:
        msgs = list(r.messages())
    assert msgs[0].data == big
    assert [m.data["i"] for m in msgs[1:]] == [*accepted, -1]


def test_unwritable_directory_is_a_fault_and_every_record_is_counted(tmp_path: Path) -> None:
    blocked = tmp_path / "records"
    blocked.write_text("a file where the record directory should be")
    rec = Recorder.start(RecorderConfig(blocked, retry_interval_s=60.0))
    try:
        stats = rec.stats()
        assert stats.fault is not None and str(blocked) in stats.fault and stats.files == 0
        for i in range(100):
            assert rec.write("/tick", i, TickInput(tick=i))  # queued: the writer drains and counts
        wait_for(lambda: rec.stats().dropped == 100, "the writer to count 100 drops")
        assert rec.stats().dropped_by_channel == {"/tick": 100}
    finally:
        rec.close()


def test_disk_full_is_reported_counted_and_recovered_from(tmp_path: Path) -> None:
    # RLIMIT_FSIZE on the writer makes writes past 200 KiB fail with EFBIG, as a full disk
    # fails with ENOSPC (Python ignores SIGXFSZ, so the writer sees the error).
    cfg = RecorderConfig(tmp_path, chunk_size=4 * KIB, retry_interval_s=0.2, flush_interval_s=0.05)
    rec = Recorder.start(cfg)
    limit = 200 * KIB
    resource.prlimit(rec.pid, resource.RLIMIT_FSIZE, (limit, limit))
    try:
        i = 0
        while rec.stats().fault_count < 2:
            rec.write_batch([("/state", i, {"i": i, "noise": random.random()}) for _ in range(20)])
            i += 1
            time.sleep(0.001)
            if i > 200_000:
                pytest.fail("no fault after writing well past the file size limit")
        stats = rec.stats()
        assert "File too large (EFBIG)" in (stats.last_fault or "")
        assert stats.dropped > 0
    finally:
        final = rec.close()
    assert final.files >= 2  # it recovered into a new file after the first fault
    first = _files(tmp_path)[0]
    with open_record(first) as r:
        n = sum(1 for _ in r.messages())
        assert r.truncated and n > 0  # every complete chunk of the failed file is there


def test_killed_writer_is_a_fault_not_an_exception(tmp_path: Path) -> None:
    rec = Recorder.start(RecorderConfig(tmp_path, flush_interval_s=0.05))
    for i in range(50):
        rec.write("/loop", i, {"i": i})
    path = _files(tmp_path)[0]

    def flushed() -> bool:
        with open_record(path) as r:
            return sum(1 for _ in r.messages()) == 50

    wait_for(flushed, "the writer to flush")
    os.kill(rec.pid, signal.SIGKILL)
    wait_for(lambda: not rec.write("/loop", 0, {"i": -1}) and not rec.stats().running, "the loss to show")
    stats = rec.stats()
    assert stats.fault is not None and "record writer" in stats.fault
    assert stats.dropped >= 1
    rec.close()
    with open_record(path) as r:
        assert [m.data["i"] for m in r.messages()] == list(range(50))
        assert r.truncated


def test_sigterm_makes_the_writer_finish_its_file(tmp_path: Path) -> None:
    rec = Recorder.start(RecorderConfig(tmp_path))
    for i in range(10):
        rec.write("/loop", i, {"i": i})
    os.kill(rec.pid, signal.SIGTERM)
    wait_for(lambda: not rec.stats().running, "the writer to finish after SIGTERM")
    rec.close()
    with open_record(_files(tmp_path)[0]) as r:
        assert [m.data["i"] for m in r.messages()] == list(range(10))
        assert r.complete


_CRASHING_LOOP = textwrap.dedent(
    """
    import os, signal, sys
    from hfmcd.record import Recorder, RecorderConfig
    rec = Recorder.start(RecorderConfig(sys.argv[1]))
    n = sum(rec.write("/tick", 1000 + i, {"i": i}) for i in range(3000))
    print(n, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)  # the daemon dies without closing anything
    """
)


def test_a_crash_of_the_loop_process_still_leaves_a_complete_file(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-c", _CRASHING_LOOP, str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    accepted = int(proc.stdout)
    (path,) = _files(tmp_path)

    def finished() -> bool:
        with open_record(path) as r:
            return r.check().complete

    # The writer sees end of file on its pipe and finishes the file on its own.
    wait_for(finished, "the orphaned writer to finish the file")
    with open_record(path) as r:
        assert sum(1 for _ in r.messages()) == accepted > 0


def test_update_metadata_reaches_the_file(tmp_path: Path) -> None:
    with Recorder.start(RecorderConfig(tmp_path), standard_metadata(params={"a": 1})) as rec:
        rec.write("/params", 5, {"changes": {"a": {"old": 1, "new": 2}}, "source": "test"})
        assert rec.update_metadata("params", {"json": '{"a": 2}'})
    with open_record(_files(tmp_path)[0]) as r:
        assert [v for k, v in r.metadata_records() if k == "params"] == [{"json": '{"a": 1}'}, {"json": '{"a": 2}'}]


def test_bad_records_are_refused_and_named_without_raising(tmp_path: Path) -> None:
    with Recorder.start(RecorderConfig(tmp_path)) as rec:
        assert not rec.write("/speed", 1, {"v": 1.0})
        assert not rec.write("/state", 2, {"f": lambda: None})
        assert "cannot pickle" in (rec.stats().last_error or "")
        assert rec.write("/state", 3, {"ok": True})
        assert rec.write_batch([("/state", 4, {"ok": 2}), ("/state", 5), "junk", ("/x", 6, {})])  # type: ignore[list-item]
        stats = rec.close()
    assert stats.rejected == 5 and stats.written == 2
    assert stats.last_error == "unknown channel '/x'"


def test_start_rejects_bad_metadata(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="metadata"):
        Recorder.start(RecorderConfig(tmp_path), {"dbc": {"sha256": 5}})  # type: ignore[dict-item]
    assert _files(tmp_path) == []



def test_writer_yields_the_cpu_and_can_be_pinned(tmp_path: Path) -> None:
    with Recorder.start(RecorderConfig(tmp_path, writer_cpus=(0,))) as rec:
        assert os.sched_getaffinity(rec.pid) == {0}
        assert os.sched_getscheduler(rec.pid) == os.SCHED_IDLE
