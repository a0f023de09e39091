"""`hfmcd log info | export | plot` and `hfmcd play` on real records, damaged records and
files that are not records at all (docs/replay.md)."""

from __future__ import annotations

import csv
import io
import json
import sys
import threading
from pathlib import Path

import can
import pytest
from test_replay_support import assert_one_line_error, cut, hfmcd, make_record, rewrite

from hfmcd.protocol import Codec, Sync
from hfmcd.record import open_record
from hfmcd.replay.loginfo import log_info
from hfmcd.replay.playback import LogFrames, PlayStats, play, play_synced

DURATION_S = 3.0      # arms at 1 s and pushes: ~1500 ticks, ~8 frames each


@pytest.fixture(scope="module")
def record(tmp_path_factory) -> Path:
    return make_record(tmp_path_factory.mktemp("rec"), "tour", duration_s=DURATION_S)


def _messages(path: Path, topic: str) -> list[tuple[int, dict]]:
    with open_record(path) as r:
        return [(m.t_ns, m.data) for m in r.messages([topic])]


# -- info -------------------------------------------------------------------------------------

def test_info_lists_channels_counts_duration_and_safety_events(record):
    rc, out, err = hfmcd("log", "info", str(record))
    assert rc == 0, err
    with open_record(record) as r:
        summary = r.summary()
    for topic, n in summary.channels.items():
        assert any(line.split() == [topic, str(n)] for line in out.splitlines()), topic
    span = (summary.last_t_ns - summary.first_t_ns) * 1e-9
    assert f"duration: {span:.3f} s" in out
    assert "complete (footer intact)" in out and "gaps in /tick: none" in out
    transitions = [d for _, d in _messages(record, "/safety") if d["transition"]]
    assert transitions, "the record has safety transitions"
    for d in transitions:
        assert f"tick {d['tick']:>7}  {d['state']}: {d['reason']}" in out


def test_info_reports_missing_ticks_and_silences_on_the_bus(record, tmp_path):
    ticks = [d["tick"] for _, d in _messages(record, "/tick")]
    lost = set(range(ticks[600], ticks[600] + 3))
    rx = [t for t, _ in _messages(record, "/can/rx")]
    quiet_from, quiet_to = rx[2000], rx[2000] + 50_000_000        # 50 ms without frames

    def drop(topic, t_ns, data):
        if topic == "/tick" and json.loads(data)["tick"] in lost:
            return []
        if topic == "/can/rx" and quiet_from < t_ns <= quiet_to:
            return []
        return None

    damaged = rewrite(record, tmp_path / "gaps.mcap", drop)
    info = log_info(str(damaged))
    assert [(g.first, g.last) for g in info.tick_gaps] == [(min(lost), max(lost))]
    assert info.rx_gap_count == 1
    gap = info.rx_gaps[0]
    # the silence runs from the last frame before it to the first after it
    after = min(t for t in rx if t > quiet_to)
    assert (gap.after_t_ns, gap.length_ns) == (quiet_from, after - quiet_from)
    text = info.text()
    assert f"ticks {min(lost)}..{max(lost)} missing (3)" in text
    assert "gaps on /can/rx longer than 3 periods: 1" in text


def test_info_says_a_record_is_truncated_and_how_much_was_lost(record, tmp_path):
    short = cut(record, tmp_path / "cut.mcap", record.stat().st_size // 2)
    rc, out, err = hfmcd("log", "info", str(short))
    assert rc == 0, err
    assert "TRUNCATED" in out and "bytes lost" in out
    info = log_info(str(short))
    assert info.truncated and info.lost_bytes > 0 and 0 < info.ticks


# -- export -----------------------------------------------------------------------------------

def test_export_writes_the_recorded_values_exactly(record, tmp_path):
    out = tmp_path / "state.csv"
    rc, _, err = hfmcd("log", "export", str(record), "--channel", "/state",
                       "--fields", "velocity_m_s,pitch_rad", "-o", str(out))
    assert rc == 0, err
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t_s", "t_ns", "velocity_m_s", "pitch_rad"]
    recorded = _messages(record, "/state")
    assert len(rows) - 1 == len(recorded)
    t0 = recorded[0][0]
    for row, (t_ns, d) in zip(rows[1:], recorded):
        # floats are written with repr: they read back bit for bit
        assert (int(row[1]), float(row[2]), float(row[3])) == (t_ns, d["velocity_m_s"], d["pitch_rad"])
        assert row[0] == f"{(t_ns - t0) * 1e-9:.6f}"
    assert not (tmp_path / "state.csv.part").exists()


def test_export_of_nested_fields_and_a_time_window(record):
    rc, out, err = hfmcd("log", "export", str(record), "--channel", "/tick",
                         "--fields", "request.assist_mode,valid[0]", "--start", "2", "--end", "2.004")
    assert rc == 0, err
    rows = list(csv.reader(io.StringIO(out)))
    assert rows[0] == ["t_s", "t_ns", "request.assist_mode", "valid[0]"]
    assert [r[0] for r in rows[1:]] == ["2.000000", "2.002000", "2.004000"]
    assert all(r[2] == "1" and r[3] == "true" for r in rows[1:])


def test_export_names_an_unknown_channel_or_field(record):
    rc, _, err = hfmcd("log", "export", str(record), "--channel", "/stat")
    assert_one_line_error(rc, err, "no /stat messages", "/state")
    rc, _, err = hfmcd("log", "export", str(record), "--channel", "/state", "--fields", "speed")
    assert_one_line_error(rc, err, "has no field(s) speed", "velocity_m_s")


# -- plot -------------------------------------------------------------------------------------

def test_plot_writes_a_png(record, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "plot.png"
    rc, _, err = hfmcd("log", "plot", str(record), "-o", str(out))
    assert rc == 0, err
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_plot_without_matplotlib_says_how_to_get_it(record, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)     # import matplotlib raises ImportError
    rc, _, err = hfmcd("log", "plot", str(record), "-o", str(tmp_path / "p.png"))
    assert rc == 1
    assert_one_line_error(rc, err, "pip install 'hfmcd[plot]'")


# -- play -------------------------------------------------------------------------------------

def _receive_all(channel: str, expect: int, timeout_s: float = 20.0) -> tuple[list[can.Message], threading.Thread]:
    """Frames arriving on a virtual channel, collected by a thread until `expect` came."""
    got: list[can.Message] = []
    bus = can.Bus(interface="virtual", channel=channel)

    def run() -> None:
        try:
            while len(got) < expect:
                m = bus.recv(timeout_s)
                if m is None:
                    return
                got.append(m)
        finally:
            bus.shutdown()

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return got, t


def test_play_puts_the_chairs_frames_from_a_record_on_the_bus(record):
    rx = _messages(record, "/can/rx")
    nodes = [d for _, d in rx if not d["is_error"]]
    got, t = _receive_all("play-mcap", len(nodes))
    rc, out, err = hfmcd("play", str(record), "--interface", "virtual", "--channel", "play-mcap", "--fast")
    t.join(20.0)
    assert rc == 0, err
    assert [(m.arbitration_id, bytes(m.data).hex()) for m in got] == \
        [(d["arbitration_id"], d["data"]) for d in nodes]
    assert f"played {len(nodes)} of {len(rx)} frames" in out


def test_play_of_a_candump_log_leaves_out_the_daemons_own_frames(record, tmp_path):
    """A candump log of the whole bus (nodes and daemon): by default only the nodes'."""
    log = tmp_path / "bus.log"
    frames = [m for topic in ("/can/rx", "/can/tx") for m in _messages(record, topic)]
    frames.sort(key=lambda m: m[0])
    with can.Logger(str(log)) as w:
        for t_ns, d in frames:
            w.on_message_received(can.Message(timestamp=t_ns * 1e-9, arbitration_id=d["arbitration_id"],
                                              data=bytes.fromhex(d["data"]), is_extended_id=False,
                                              channel="vcan0"))
    daemon = Codec.load().ids_sent_by("HFMCD")
    nodes = [d for _, d in frames if d["arbitration_id"] not in daemon]
    assert 0 < len(nodes) < len(frames)
    stats = PlayStats()
    sent: list[can.Message] = []
    play(LogFrames(log, stats=stats), sent.append, stats, fast=True)
    assert [m.arbitration_id for m in sent] == [d["arbitration_id"] for d in nodes]
    assert stats.skipped_daemon == len(frames) - len(nodes) and stats.dropped == 0
    assert all(m.channel is None for m in sent)       # the bus played on decides
    stats = PlayStats()
    sent.clear()
    play(LogFrames(log, all_frames=True, stats=stats), sent.append, stats, fast=True)
    assert len(sent) == len(frames)


def test_play_keeps_the_recorded_spacing_scaled_by_the_rate(tmp_path):
    """What MessageSync is given: the timestamps divided by --rate from the first frame
    (the sleeping itself is python-can's; timing is not asserted in tests)."""
    from hfmcd.replay.playback import _scaled

    msgs = [can.Message(timestamp=10.0 + 0.5 * i, arbitration_id=0x101) for i in range(4)]
    st = PlayStats()
    out = list(_scaled(iter(msgs), 2.0, st))
    assert [m.timestamp for m in out] == [10.0, 10.25, 10.5, 10.75]
    assert st.span_s == 1.5


def test_play_refuses_all_frames_on_a_bus_that_may_have_motors(record):
    rc, _, err = hfmcd("play", str(record), "--interface", "socketcan", "--channel", "can0", "--all")
    assert rc == 78
    assert_one_line_error(rc, err, "--all", "torque commands")


def test_play_drops_what_the_bus_refuses_and_goes_on(record):
    stats = PlayStats()
    calls = []

    def refusing(msg: can.Message) -> None:
        calls.append(msg)
        if len(calls) % 2:
            raise can.CanOperationError("Transmit buffer full")

    play(LogFrames(record, stats=stats), refusing, stats, fast=True)
    assert stats.sent + stats.dropped == len(calls) and stats.dropped == (len(calls) + 1) // 2
    assert "Transmit buffer full" in stats.text()


# -- every command against files that are not (whole) records ----------------------------------

COMMANDS = {
    "replay": lambda p, tmp: ("replay", "--check", p),
    "play": lambda p, tmp: ("play", p, "--interface", "virtual", "--channel", "bad-files", "--fast"),
    "info": lambda p, tmp: ("log", "info", p),
    "export": lambda p, tmp: ("log", "export", p, "--channel", "/state", "-o", str(tmp / "o.csv")),
    "plot": lambda p, tmp: ("log", "plot", p, "-o", str(tmp / "o.png")),
}

BAD = {
    "empty": (b"", "empty file"),
    "text": (b"timestamp,id,data\n1,2,3\n", "not an MCAP file"),
    "garbage after the magic": (b"\x89MCAP0\r\n" + bytes(range(256)) * 4, "corrupt"),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("kind", sorted(BAD))
def test_every_command_gives_one_line_for_a_file_that_is_not_a_record(tmp_path, command, kind):
    content, words = BAD[kind]
    p = tmp_path / "bad.mcap"
    p.write_bytes(content)
    rc, _, err = hfmcd(*COMMANDS[command](str(p), tmp_path))
    assert_one_line_error(rc, err, str(p), words)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_gives_one_line_for_a_missing_file(tmp_path, command):
    p = str(tmp_path / "none.mcap")
    rc, _, err = hfmcd(*COMMANDS[command](p, tmp_path))
    assert_one_line_error(rc, err, p)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_reads_a_truncated_record_to_its_last_chunk(record, tmp_path, command):
    if command == "plot":
        pytest.importorskip("matplotlib")
    short = cut(record, tmp_path / "cut.mcap", record.stat().st_size * 6 // 10)
    rc, out, err = hfmcd(*COMMANDS[command](str(short), tmp_path))
    assert rc == 0, err
    assert "Traceback" not in err
    if command in ("replay", "play", "info"):
        assert "truncated" in out.lower()


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_gives_one_line_for_a_record_cut_in_its_header(record, tmp_path, command):
    short = cut(record, tmp_path / "head.mcap", 40)        # the magic and part of the header
    rc, _, err = hfmcd(*COMMANDS[command](str(short), tmp_path))
    if command == "info":
        assert rc == 0 and "TRUNCATED" in hfmcd("log", "info", str(short))[1]
    else:
        assert_one_line_error(rc, err, str(short))


@pytest.mark.parametrize("suffix, content", [
    (".log", b"garbage line\n"),
    (".blf", bytes(range(256))),
    (".asc", b"\xff\xfe not text"),
    (".xyz", b"unknown format"),
    (".log", b""),
])
def test_play_of_a_damaged_python_can_log_gets_one_line(tmp_path, suffix, content):
    p = tmp_path / f"bad{suffix}"
    p.write_bytes(content)
    rc, _, err = hfmcd("play", str(p), "--interface", "virtual", "--channel", "bad-logs")
    assert_one_line_error(rc, err, str(p))


# -- the Foxglove layout ------------------------------------------------------------------------

def test_the_foxglove_layout_plots_fields_a_record_has(record):
    """Every panel in the mosaic is configured, and every plotted path names a channel and
    a field the daemon's records hold (so the layout opens on data, not on empty plots)."""
    layout = json.loads((Path(__file__).parents[2] / "foxglove" / "hfmcd-layout.json").read_text())
    panels = layout["configById"]

    def leaves(node):
        if isinstance(node, str):
            return [node]
        assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    fields = {}
    with open_record(record) as r:
        for m in r.messages(["/state", "/command", "/tick", "/safety"]):
            fields.setdefault(m.topic, set(m.data))
    paths = [p["value"] for cfg in panels.values() for p in cfg.get("paths", [])]
    assert len(paths) >= 10
    for path in paths:
        topic, _, field = path.partition(".")
        assert field in fields[topic], path
    assert panels["RawMessages!safety"]["topicPath"] in fields


# -- SYNC-paced playback ---------------------------------------------------------------------------

class _SyncingBus:
    """A daemon's side of the bus, scripted: each recv() gives its next SYNC frame."""

    def __init__(self, codec: Codec, cycles: list[int]) -> None:
        self.frames = [codec.encode(Sync(c)) for c in cycles]

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if not self.frames:
            return None
        f = self.frames.pop(0)
        return can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False)


def test_sync_paced_playback_answers_each_sync_with_the_recorded_answers_to_its_cycle(record):
    """The recorded answers to SYNC c are the frames after the record's SYNC c (on
    /can/tx) up to its next one; a daemon whose cycles run 3, 4, 6 (a period it never sent)
    gets exactly those of 3, 4 and 6, each right after its SYNC."""
    codec = Codec.load()
    frames = LogFrames(record)
    periods = list(frames.periods())
    assert [c for c, _ in periods[:5]] == [0, 1, 2, 3, 4]
    by_cycle = {c: [(m.arbitration_id, bytes(m.data)) for m in fs] for c, fs in periods[:10]}
    # the loop reads the answers to SYNC k in period k + 1: the /can/rx frames of its batch
    batch: dict[int, list[tuple[int, bytes]]] = {}
    pending: list[tuple[int, bytes]] = []
    with open_record(record) as r:
        for m in r.messages(["/can/rx", "/tick"]):
            if m.topic == "/tick":
                batch[m.data["tick"]], pending = pending, []
            elif not m.data["is_error"]:
                pending.append((m.data["arbitration_id"], bytes.fromhex(m.data["data"])))
    for c in range(10):
        assert by_cycle[c] == batch[c + 1], c
    assert by_cycle[3] and all(i not in codec.ids_sent_by("HFMCD") for i, _ in by_cycle[3])

    sent: list[tuple[int, bytes]] = []
    stats = PlayStats()
    play_synced(LogFrames(record).periods(), _SyncingBus(codec, [3, 4, 6]),
                lambda m: sent.append((m.arbitration_id, bytes(m.data))), stats,
                sync_id=frames.sync_id, codec=codec, first_sync_s=1.0, sync_gap_s=1.0)
    assert sent == by_cycle[3] + by_cycle[4] + by_cycle[6]
    assert (stats.periods, stats.skipped_periods) == (3, 4)     # 0, 1, 2 before 3; 5 before 6


def test_sync_paced_playback_without_a_daemon_says_so(record):
    rc, _, err = hfmcd("play", str(record), "--interface", "virtual", "--channel", "no-daemon", "--sync",
                       "--wait", "0.2")
    assert_one_line_error(rc, err, "no SYNC on virtual:no-daemon within 0.2 s")
