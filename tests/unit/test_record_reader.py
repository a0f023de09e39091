"""Reading records back: whole, cut off anywhere, zero-filled, damaged, or not MCAP at all."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader

from hfmcd.errors import RecordError
from hfmcd.record.codec import encode_json
from hfmcd.record.mcapfile import McapFile
from hfmcd.record.metadata import standard_metadata
from hfmcd.record.reader import MAGIC, open_record

TOPICS = ("/tick", "/state", "/can/rx")
N_MESSAGES = 300


def _message(i: int) -> tuple[str, int, dict]:
    return TOPICS[i % 3], 1_000_000 + 1000 * i, {"i": i, "x": i / 7.0}


@pytest.fixture(scope="module", params=["none", "zstd"])
def record(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A complete record with small chunks (1 KiB, about 30 of them), so that cuts land in
    every kind of record; uncompressed and with zstd (what the recorder writes)."""
    path = tmp_path_factory.mktemp("rec") / "r.mcap"
    meta = standard_metadata(dbc_text="BO_ 1 X: 8 Y\n", params={"a": 1})
    f = McapFile(path, metadata=meta, chunk_size=1024, compression=request.param)
    for i in range(N_MESSAGES):
        topic, t_ns, data = _message(i)
        if topic == "/can/rx":
            data = {"t_ns": t_ns, "arbitration_id": i, "data": "00", "dlc": 1, "is_error": False, "is_extended_id": False, "is_remote": False, "is_fd": False}
        f.add(topic, t_ns, encode_json(data))
    f.finish({"written": str(N_MESSAGES)})
    return path


def _chunk_ends_and_messages(path: Path) -> list[tuple[int, list[int]]]:
    """From mcap's own index (an independent oracle): for each chunk, the offset where it
    ends and the log times of its messages (times are strictly increasing, so a chunk's
    messages are those within its time range)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    times = [_message(i)[1] for i in range(N_MESSAGES)]
    out = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        in_chunk = [t for t in times if ci.message_start_time <= t <= ci.message_end_time]
        out.append((ci.chunk_start_offset + ci.chunk_length, in_chunk))
    return out


def test_complete_record_reads_back_everything(record: Path) -> None:
    with open_record(record) as r:
        got = [(m.topic, m.t_ns, m.data.get("i", m.data.get("arbitration_id"))) for m in r.messages()]
        assert got == [(t, ns, i) for i, (t, ns, _d) in enumerate(map(_message, range(N_MESSAGES)))]
        assert r.complete and not r.truncated and r.lost_bytes == 0 and r.damage is None
        meta = r.metadata()
        assert meta["dbc"]["text"] == "BO_ 1 X: 8 Y\n" and meta["record_end"] == {"written": str(N_MESSAGES)}
        s = r.summary()
        assert s.message_count == N_MESSAGES and s.channels == {"/tick": 100, "/state": 100, "/can/rx": 100}
        assert (s.first_t_ns, s.last_t_ns) == (_message(0)[1], _message(N_MESSAGES - 1)[1])
        assert not s.truncated


def test_topics_filter(record: Path) -> None:
    with open_record(record) as r:
        assert {m.topic for m in r.messages(["/state"])} == {"/state"}
        assert sum(1 for _ in r.messages(["/state"])) == 100


def _cut_points(size: int, chunk_ends: list[int]) -> list[int]:
    # Every 41 bytes across the whole file (so every record of more than 41 bytes is cut
    # inside at least once), plus the bytes around every chunk's end, where an off-by-one
    # would show: the chunk's last byte, the record header (9 bytes) of what follows.
    points = set(range(1, size, 41))
    for end in chunk_ends:
        points.update(p for p in (end - 10, end - 9, end - 1, end, end + 1, end + 9, end + 10) if 0 < p < size)
    return sorted(points)


def test_a_record_cut_anywhere_gives_back_every_complete_chunk(record: Path, tmp_path: Path) -> None:
    data = record.read_bytes()
    chunks = _chunk_ends_and_messages(record)
    assert len(chunks) > 20  # enough chunks for the cuts to mean something
    cut_file = tmp_path / "cut.mcap"
    for cut in _cut_points(len(data), [end for end, _ in chunks]):
        cut_file.write_bytes(data[:cut])
        expected = [t for end, times in chunks if end <= cut for t in times]
        with open_record(cut_file) as r:
            got = [t_ns for _topic, t_ns, _data in r.raw_messages()]
            assert got == expected, f"cut at {cut}"
            assert r.truncated and not r.complete, f"cut at {cut}"
            assert r.lost_chunks <= 1
            assert 0 <= r.lost_bytes <= cut


def test_a_cut_record_still_has_its_metadata_and_a_summary(record: Path, tmp_path: Path) -> None:
    data = record.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with open_record(cut) as r:
        assert r.metadata()["params"]["json"] == '{"a": 1}'
        s = r.summary()
        assert s.truncated and 0 < s.message_count < N_MESSAGES
        assert sum(s.channels.values()) == s.message_count
        assert s.lost_bytes > 0 and "cut off" in (s.damage or "")


def test_zero_fill_after_a_power_loss_is_read_as_a_cut(record: Path, tmp_path: Path) -> None:
    # ext4 and others may leave a file's tail zero-filled after a power loss.
    data = record.read_bytes()
    chunks = _chunk_ends_and_messages(record)
    end, _ = chunks[10]
    path = tmp_path / "zeros.mcap"
    path.write_bytes(data[:end] + bytes(5000))
    with open_record(path) as r:
        got = [m.t_ns for m in r.messages()]
        assert got == [t for e, times in chunks[:11] for t in times]
        assert r.truncated and r.lost_bytes == 5000
        assert "invalid record" in (r.damage or "")


def test_a_damaged_chunk_is_skipped_and_reported(record: Path, tmp_path: Path) -> None:
    data = bytearray(record.read_bytes())
    chunks = _chunk_ends_and_messages(record)
    end5, _ = chunks[5]
    data[end5 - 100] ^= 0xFF  # inside chunk 5 (the CRC or the decompressor catches it)
    path = tmp_path / "flip.mcap"
    path.write_bytes(bytes(data))
    # Chunk 5 is the one whose end offset is the first end past the flipped byte.
    bad = next(i for i, (e, _) in enumerate(chunks) if e > end5 - 100)
    with open_record(path) as r:
        got = [m.t_ns for m in r.messages()]
        assert got == [t for i, (_e, times) in enumerate(chunks) if i != bad for t in times]
        assert r.lost_chunks == 1 and "damaged chunk" in (r.damage or "")


def test_empty_file_raises_a_one_line_record_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.mcap"
    path.write_bytes(b"")
    with pytest.raises(RecordError, match=r"empty\.mcap: empty file") as info:
        open_record(path)
    assert "\n" not in str(info.value)


def test_non_mcap_file_raises(tmp_path: Path) -> None:
    path = tmp_path / "notes.mcap"
    path.write_text("hello, this is text\n")
    with pytest.raises(RecordError, match=r"notes\.mcap: not an MCAP file"):
        open_record(path)


def test_garbage_after_the_magic_raises(tmp_path: Path) -> None:
    path = tmp_path / "garbage.mcap"
    path.write_bytes(MAGIC + b"\x77" * 100)
    with pytest.raises(RecordError, match=r"garbage\.mcap: corrupt: opcode 0x77 where the Header record belongs"):
        open_record(path)


def test_missing_file_raises_record_error(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match="cannot open"):
        open_record(tmp_path / "nope.mcap")


def test_a_file_cut_inside_the_magic_is_an_empty_truncated_record(tmp_path: Path) -> None:
    path = tmp_path / "tiny.mcap"
    path.write_bytes(MAGIC[:5])
    with open_record(path) as r:
        assert list(r.messages()) == [] and r.truncated
