"""The python-can plugin for .mcap, found the way python-can finds it: through entry points.

The entry points are declared by a throwaway distribution (a .dist-info folder on
sys.path / PYTHONPATH) with exactly the lines pyproject.toml is to carry, so these tests
check the registration itself, not only the classes, without installing anything.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import can.io.logger
import can.io.player
import pytest

from hfmcd.record.canio import McapCanReader, McapCanWriter
from hfmcd.record.codec import encode_plain_json
from hfmcd.record.channels import can_frame_object
from hfmcd.record.mcapfile import McapFile
from hfmcd.record.reader import open_record
from hfmcd.types import RxStatus

ENTRY_POINTS = """\
[can.io.message_writer]
.mcap = hfmcd.record.canio:McapCanWriter

[can.io.message_reader]
.mcap = hfmcd.record.canio:McapCanReader
"""
BIN = Path(sys.executable).parent


@pytest.fixture
def plugin_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("plugin")
    info = root / "hfmcd_mcap_plugin_check-0.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: hfmcd-mcap-plugin-check\nVersion: 0.0\n")
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    return root


@pytest.fixture
def registered(plugin_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(plugin_path))
    # python-can adds plugins into its module-level tables; give it copies to fill.
    monkeypatch.setattr(can.io.logger, "MESSAGE_WRITERS", dict(can.io.logger.MESSAGE_WRITERS))
    monkeypatch.setattr(can.io.player, "MESSAGE_READERS", dict(can.io.player.MESSAGE_READERS))


def _messages() -> list[can.Message]:
    out = []
    for i in range(50):
        out.append(
            can.Message(
                timestamp=1_700_000_000.0 + i * 0.002,
                arbitration_id=0x100 + i,
                data=bytes(range(i % 9)),
                is_extended_id=i % 7 == 0,
                is_rx=i % 3 != 0,
                channel="can0",
            )
        )
    out.append(can.Message(timestamp=1_700_000_001.0, is_error_frame=True, arbitration_id=0, data=b""))
    out.append(can.Message(timestamp=1_700_000_001.5, arbitration_id=0x7FF, is_remote_frame=True, dlc=4, data=b""))
    out.append(can.Message(timestamp=1_700_000_002.0, arbitration_id=0x55, is_fd=True, bitrate_switch=True, data=bytes(range(12))))
    return out


def _same(a: can.Message, b: can.Message) -> bool:
    # Log times are integer ns. These timestamps are wall-clock times (1.7e9 s), whose
    # float ulp (238 ns) exceeds 1 ns, so they must come back as the very same float.
    return a.equals(b, timestamp_delta=None) and a.timestamp == b.timestamp and a.is_rx == b.is_rx


def test_logger_and_log_reader_round_trip_through_the_entry_points(registered: None, tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    msgs = _messages()
    with can.Logger(path) as writer:
        assert isinstance(writer, McapCanWriter)
        for m in msgs:
            writer.on_message_received(m)
    with can.LogReader(path) as reader:
        assert isinstance(reader, McapCanReader)
        back = list(reader)
    assert len(back) == len(msgs)
    assert all(_same(a, b) for a, b in zip(msgs, back))
    with open_record(path) as r:
        topics = [m.topic for m in r.messages()]
        assert r.complete
    assert topics == ["/can/rx" if m.is_rx else "/can/tx" for m in msgs]


def test_append_is_refused_with_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot be appended"):
        McapCanWriter(tmp_path / "x.mcap", append=True)


def test_the_daemons_records_play_back_as_can_messages(tmp_path: Path) -> None:
    path = tmp_path / "daemon.mcap"
    f = McapFile(path, metadata={}, chunk_size=4096)
    f.add("/can/rx", 5_000_000_123, encode_plain_json(can_frame_object(5_000_000_123, {"arbitration_id": 0x10, "data": b"\x01\x02", "status": RxStatus.CRC_ERROR})))
    f.add("/tick", 5_000_000_200, b'{"tick": 1}')
    f.add("/can/tx", 5_000_000_300, encode_plain_json(can_frame_object(5_000_000_300, {"arbitration_id": 0x20, "data": b"\x03"})))
    f.finish()
    with McapCanReader(path) as reader:
        back = list(reader)
    assert [(m.arbitration_id, bytes(m.data), m.is_rx, m.timestamp) for m in back] == [
        (0x10, b"\x01\x02", True, 5.000000123),
        (0x20, b"\x03", False, 5.0000003),
    ]


def test_a_cut_off_can_logger_file_still_plays_its_complete_chunks(tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with McapCanWriter(path, chunk_size=1024) as writer:
        for m in _messages() * 10:
            writer.on_message_received(m)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])
    with McapCanReader(path) as reader:
        back = list(reader)
        assert reader.truncated
    assert 0 < len(back) < len(_messages()) * 10


def _env(plugin_path: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(plugin_path), env.get("PYTHONPATH")) if p)
    return env


def test_can_player_replays_an_mcap_record(plugin_path: Path, tmp_path: Path) -> None:
    path = tmp_path / "x.mcap"
    with McapCanWriter(path) as writer:
        for m in _messages()[:5]:
            writer.on_message_received(m)
    out = subprocess.run(
        [str(BIN / "can_player"), "-i", "virtual", "--ignore-timestamps", "-v", str(path)],
        capture_output=True, text=True, timeout=60, env=_env(plugin_path),
    )
    assert out.returncode == 0, out.stderr
    printed = [line for line in out.stdout.splitlines() if line.startswith("Timestamp:")]
    assert len(printed) == 5
    assert all(f"ID: {0x100 + i:8x}" in line or f"ID: {0x100 + i:08x}" in line for i, line in enumerate(printed))


def test_can_logger_writes_a_valid_mcap_record(plugin_path: Path, tmp_path: Path) -> None:
    # The virtual bus is per process, so nothing arrives: this checks that can_logger
    # opens the .mcap through the plugin and finishes it cleanly on Ctrl-C.
    path = tmp_path / "log.mcap"
    proc = subprocess.Popen(
        [str(BIN / "can_logger"), "-i", "virtual", "-f", str(path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(plugin_path),
    )
    # The file exists (its header written) once the plugin's writer is open: then Ctrl-C.
    deadline = time.monotonic() + 30.0
    while not (path.exists() and path.stat().st_size > 0):
        assert proc.poll() is None and time.monotonic() < deadline, "can_logger did not open the file"
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    with open_record(path) as r:
        assert list(r.messages()) == [] and r.check().complete
