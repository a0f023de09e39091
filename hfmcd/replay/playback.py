"""``hfmcd play``: recorded frames back onto a bus, for testing a live daemon against a
recorded chair.

Sources: this project's records (``.mcap``: the frames the daemon received, `/can/rx`;
with ``all_frames`` also the frames it sent, `/can/tx`) and every format python-can
reads (``can.LogReader``: candump ``.log``, ``.asc``, ``.blf``, ``.trc``, ``.csv``, ...).
By default only the frames the chair's nodes send are played: the identifiers the DBC says
HFMCD sends (TorqueCmd, SYNC, DaemonStatus; ``Codec.ids_sent_by("HFMCD")``) are left out,
as are error frames (a controller's state, not something a node sends), so that the
daemon under test answers for itself. The DBC is the record's own (its ``dbc``
metadata) when it has one, else the packaged one.

Timing: either SYNC-paced (:func:`play_synced`, ``hfmcd play --sync``: each SYNC of the
live daemon answered with the recorded answers to a SYNC of the same cycle, as the nodes
do, so that the recorded chair keeps step with a daemon that overruns), or timed: the
recorded spacing, scaled by ``rate`` (2.0 plays twice as fast), through
python-can's :class:`can.MessageSync` (which sleeps to absolute wake-up times, so errors do
not accumulate, and cuts silences longer than a minute); ``fast`` sends back to back. A
frame the bus cannot take (transmit queue full) is waited for up to :data:`SEND_TIMEOUT_S` and then
counted as dropped: playback never stops for one frame.

Reading errors become one-line RecordErrors naming the file (python-can's parsers raise
assorted exceptions on damaged input, none of which may escape as a traceback).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import can

from hfmcd.errors import ProtocolError, RecordError
from hfmcd.protocol import Codec, Sync
from hfmcd.record import open_record
from hfmcd.record import channels as ch
from hfmcd.record.canio import message_from_json

DAEMON_NODE = "HFMCD"
SEND_TIMEOUT_S = 0.05


@dataclass
class PlayStats:
    read: int = 0              # frames read from the log
    sent: int = 0
    skipped_daemon: int = 0    # the daemon's own identifiers (without --all)
    skipped_error: int = 0     # error frames (without --all)
    dropped: int = 0           # the bus refused them
    periods: int = 0           # SYNC-paced: the daemon's SYNCs answered
    skipped_periods: int = 0   # SYNC-paced: recorded periods passed over to match a cycle
    skipped_before_sync: int = 0   # SYNC-paced: frames before the log's first SYNC
    last_error: str | None = None
    span_s: float = 0.0        # recorded time from the first to the last frame played
    elapsed_s: float = 0.0

    def text(self) -> str:
        parts = [f"played {self.sent} of {self.read} frames ({self.span_s:.2f} s recorded) "
                 f"in {self.elapsed_s:.2f} s"]
        if self.skipped_daemon:
            parts.append(f"{self.skipped_daemon} of the daemon's own frames left out (--all plays them)")
        if self.skipped_error:
            parts.append(f"{self.skipped_error} error frames left out")
        if self.periods:
            parts.append(f"answered {self.periods} SYNCs of the daemon"
                         + (f" ({self.skipped_periods} recorded periods passed over to match its cycle)"
                            if self.skipped_periods else ""))
        if self.dropped:
            parts.append(f"{self.dropped} dropped by the bus ({self.last_error})")
        return "; ".join(parts)


class LogFrames:
    """The frames of a log to play, in file order, as python-can Messages (channel
    cleared, so that the bus they are sent on decides). Opening checks the file: a
    RecordError names a file that cannot be read at all."""

    def __init__(self, path: str | os.PathLike[str], *, all_frames: bool = False,
                 stats: PlayStats | None = None) -> None:
        self.path = os.fspath(path)
        self.all_frames = all_frames
        self.stats = stats if stats is not None else PlayStats()
        self._record = None
        dbc_text = None
        if self.path.endswith(".mcap"):
            self._record = open_record(self.path)
            dbc_text = self._record.metadata().get("dbc", {}).get("text")
        else:
            if not os.path.isfile(self.path):
                raise RecordError(f"{self.path}: no such file")
            try:
                self._reader: Any = can.LogReader(self.path)
            except Exception as exc:   # noqa: BLE001 - python-can's parsers raise anything
                raise RecordError(f"{self.path}: cannot read: {_describe(exc)}") from None
        self.codec = _codec(dbc_text)
        self.daemon_ids = self.codec.ids_sent_by(DAEMON_NODE)
        self.sync_id = self.codec.encode(Sync(0)).arbitration_id

    def _raw(self, with_tx: bool) -> Iterator[can.Message]:
        if self._record is not None:
            topics = (ch.CAN_RX, ch.CAN_TX) if with_tx else (ch.CAN_RX,)
            for m in self._record.messages(topics):
                yield message_from_json(m.topic, m.t_ns, m.data)
        else:
            yield from self._reader

    def _frames(self, with_tx: bool, keep: frozenset[int] = frozenset()) -> Iterator[can.Message]:
        """The log's frames as played (filtered unless ``all_frames``); identifiers in
        `keep` pass the filter (the SYNC frames that pace :meth:`periods`)."""
        st = self.stats
        it = self._raw(with_tx)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                return
            except Exception as exc:   # noqa: BLE001 - a damaged line or record
                raise RecordError(f"{self.path}: unreadable after {st.read} frames: {_describe(exc)}") from None
            st.read += 1
            if not self.all_frames and not (msg.arbitration_id in keep and not msg.is_extended_id):
                if msg.is_error_frame:
                    st.skipped_error += 1
                    continue
                if not msg.is_extended_id and msg.arbitration_id in self.daemon_ids:
                    st.skipped_daemon += 1
                    continue
            msg.channel = None
            yield msg

    def __iter__(self) -> Iterator[can.Message]:
        return self._frames(self.all_frames)

    def periods(self) -> Iterator[tuple[int, list[can.Message]]]:
        """``(cycle, frames)`` for each SYNC in the log: the frames after the daemon's SYNC
        of that cycle up to its next SYNC — the nodes' answers to it — filtered as for
        playback (the SYNC frames themselves are not played). Frames before the first SYNC
        are left out. A record's SYNC frames are on `/can/tx`; a candump log of the bus
        holds them among the rest."""
        cycle: int | None = None
        group: list[can.Message] = []
        for msg in self._frames(True, keep=frozenset((self.sync_id,))):
            if msg.arbitration_id == self.sync_id and not msg.is_extended_id:
                if cycle is not None:
                    yield cycle, group
                cycle, group = sync_cycle(self.codec, msg), []
            elif cycle is not None:
                group.append(msg)
            else:
                self.stats.skipped_before_sync += 1
        if cycle is not None:
            yield cycle, group

    @property
    def truncated(self) -> bool:
        """A record cut off by a crash (known once read to its end); False for other formats."""
        return self._record is not None and self._record.truncated

    def close(self) -> None:
        if self._record is not None:
            self._record.close()
        else:
            stop = getattr(self._reader, "stop", None)
            if stop is not None:
                stop()


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _codec(dbc_text: str | None) -> Codec:
    if dbc_text:
        try:
            return Codec.from_text(dbc_text, origin="the record's dbc metadata")
        except (ProtocolError, ValueError):
            pass    # a record from another protocol version: fall back to the packaged DBC
    return Codec.load()


def sync_cycle(codec: Codec, msg: can.Message) -> int:
    """The cycle counter of a SYNC frame; RecordError for one the DBC cannot read."""
    try:
        return int(codec.decode_unchecked(msg.arbitration_id, bytes(msg.data)).cycle)
    except (ProtocolError, AttributeError) as exc:
        raise RecordError(f"a SYNC frame that does not decode: {exc}") from None


def _scaled(messages: Iterator[can.Message], rate: float, stats: PlayStats) -> Iterator[can.Message]:
    first = None
    for msg in messages:
        if first is None:
            first = msg.timestamp
        stats.span_s = msg.timestamp - first
        if rate != 1.0:
            msg.timestamp = first + (msg.timestamp - first) / rate
        yield msg


def play(frames: Iterable[can.Message], send: Callable[[can.Message], None], stats: PlayStats, *,
         fast: bool = False, rate: float = 1.0,
         should_stop: Callable[[], bool] = lambda: False) -> PlayStats:
    """Send every frame with `send` (which raises can.CanError or OSError when the bus
    refuses one), timed as recorded (module docstring); counts into `stats`."""
    if not (0.0 < rate < float("inf")):
        raise ValueError(f"rate = {rate!r}: must be a finite number > 0")
    t0 = time.monotonic()
    timed = can.MessageSync(_scaled(iter(frames), rate, stats), timestamps=not fast, gap=0.0)
    for msg in timed:
        if should_stop():
            break
        _send_counted(send, msg, stats)
    stats.elapsed_s = time.monotonic() - t0
    return stats


def _send_counted(send: Callable[[can.Message], None], msg: can.Message, stats: PlayStats) -> None:
    """One frame; a refusal is counted (and its reason kept), never raised: playback goes on."""
    try:
        send(msg)
        stats.sent += 1
    except (can.CanError, OSError) as exc:
        stats.dropped += 1
        stats.last_error = str(exc)


def play_synced(periods: Iterable[tuple[int, list[can.Message]]], bus: can.BusABC,
                send: Callable[[can.Message], None], stats: PlayStats, *, sync_id: int, codec: Codec,
                first_sync_s: float = 60.0, sync_gap_s: float = 1.0,
                should_stop: Callable[[], bool] = lambda: False) -> PlayStats:
    """SYNC-paced playback: each SYNC the daemon sends on `bus` is answered at once with
    the recorded answers to a SYNC of the same cycle (the next such period of the log), as
    the chair's nodes answer it. So the recorded chair keeps step with a daemon that does
    not keep time (a slow machine, overruns), where timed playback would fall out of step
    for good at its first skipped deadline. Ends when the log has no period left, or when
    no SYNC comes for `sync_gap_s` (`first_sync_s` for the first)."""
    t0 = time.monotonic()
    pending = iter(periods)
    timeout = first_sync_s
    first_t = None
    while not should_stop():
        msg = _next_sync(bus, sync_id, timeout)
        if msg is None:
            break
        timeout = sync_gap_s
        cycle = sync_cycle(codec, msg)
        for recorded_cycle, frames in pending:
            if recorded_cycle == cycle:
                break
            stats.skipped_periods += 1
        else:
            break                    # the log is played out
        for f in frames:
            _send_counted(send, f, stats)
            first_t = f.timestamp if first_t is None else first_t
            stats.span_s = f.timestamp - first_t
        stats.periods += 1
    stats.elapsed_s = time.monotonic() - t0
    return stats


def _next_sync(bus: can.BusABC, sync_id: int, timeout_s: float) -> can.Message | None:
    end = time.monotonic() + timeout_s
    while True:
        left = end - time.monotonic()
        if left <= 0.0:
            return None
        msg = bus.recv(left)
        if msg is None:
            return None
        if msg.arbitration_id == sync_id and not msg.is_extended_id and not msg.is_error_frame:
            return msg


def bus_sender(bus: can.BusABC, timeout_s: float = SEND_TIMEOUT_S) -> Callable[[can.Message], None]:
    """``send(msg)`` on a python-can bus, waiting at most `timeout_s` for room."""
    def send(msg: can.Message) -> None:
        bus.send(msg, timeout=timeout_s)
    return send
