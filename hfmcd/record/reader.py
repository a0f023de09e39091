"""Reading records back, whole or cut off anywhere (a crash, a power loss, a full disk).

A record is read in file order, record by record, with mcap's record parsers. mcap's own
readers are not enough for a damaged file: the seeking reader needs the summary at the end,
and the stream reader, asked for more bytes than a cut-off file has, hands back the short
read as if it were whole (a chunk then fails deep inside decompression) or raises its
``EndOfFile``. So this module frames the records itself: a record whose length runs past
the end of the file, a zero opcode (the zero fill a file system may leave after a power
loss) or a chunk whose CRC or compression is wrong ends or skips that part and is
reported, while every complete chunk before it is given back:

* :attr:`RecordReader.truncated` is True when the file has no intact footer;
* :attr:`RecordReader.lost_bytes` counts bytes after the last whole record plus those of
  damaged chunks, :attr:`RecordReader.lost_chunks` the chunks lost (a cut-off chunk or a
  damaged one), :attr:`RecordReader.damage` says what was wrong and where.

These are known after a pass over the file (:meth:`~RecordReader.messages` run to its
end, :meth:`~RecordReader.summary`, or :meth:`~RecordReader.check`). A file that is not
MCAP at all (empty, wrong magic, no header) raises :class:`hfmcd.errors.RecordError` with
one line naming the file and the fault; nothing from mcap's internals escapes.
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Message, Metadata
from mcap.stream_reader import get_chunk_data_stream

from hfmcd.errors import RecordError

MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEADER = struct.Struct("<BQ")
MAX_RECORD_BYTES = 1 << 30       # a longer record is corruption, not data
MAX_CHUNK_UNCOMPRESSED = 1 << 30
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)
_MESSAGE_HEADER = struct.Struct("<HIQQ")    # channel_id, sequence, log_time, publish_time
_MESSAGE = int(Opcode.MESSAGE)
_CHANNEL = int(Opcode.CHANNEL)


@dataclass(frozen=True)
class RecordMessage:
    """One message: its topic, its log time (monotonic ns) and its decoded JSON object."""

    topic: str
    t_ns: int
    data: Any


@dataclass(frozen=True)
class RecordSummary:
    """What a record holds: message count per topic, time span, chunks, and its damage."""

    path: str
    channels: dict[str, int]
    message_count: int
    first_t_ns: int | None
    last_t_ns: int | None
    chunks: int
    truncated: bool
    lost_bytes: int
    lost_chunks: int
    damage: str | None = None
    metadata_names: tuple[str, ...] = field(default=())


def _op_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"opcode 0x{opcode:02x}"


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _chunk_data(body: bytes) -> bytes:
    """A chunk record's records, decompressed and CRC-checked by mcap's own code."""
    chunk = Chunk.read(_stream(body))
    if chunk.uncompressed_size > MAX_CHUNK_UNCOMPRESSED:
        raise ValueError(f"claims {chunk.uncompressed_size} bytes uncompressed")
    stream, length = get_chunk_data_stream(chunk, validate_crc=True)
    return stream.read(length) if length else b""


@dataclass
class _Pass:
    """What one pass over the file found."""

    truncated: bool = False
    complete: bool = False
    lost_bytes: int = 0
    lost_chunks: int = 0
    chunks: int = 0
    damage: str | None = None

    def note(self, damage: str) -> None:
        if self.damage is None:
            self.damage = damage
        elif damage not in self.damage and len(self.damage) < 400:
            self.damage += f"; {damage}"

    def cut(self, offset: int, size: int | None, damage: str | None, opcode: int | None = None) -> None:
        self.truncated = True
        self.lost_bytes += max(0, (size if size is not None else offset) - offset)
        if opcode == Opcode.CHUNK:
            self.lost_chunks += 1
        if damage is not None:
            self.note(damage)


class RecordReader:
    """Reads one record file (see the module docstring). Use :func:`open_record`."""

    def __init__(self, source: str | os.PathLike[str] | IO[bytes]) -> None:
        if isinstance(source, (str, os.PathLike)):
            self.path = os.fspath(source)
            try:
                self._file: IO[bytes] = open(self.path, "rb")  # noqa: SIM115 - closed in close()
            except OSError as exc:
                raise RecordError(f"{self.path}: cannot open: {exc.strerror or exc}") from None
            self._owns = True
        else:
            self.path = str(getattr(source, "name", "<stream>"))
            self._file = source
            self._owns = False
        self._full: _Pass | None = None   # the last complete pass that read every chunk
        self._pass = _Pass()
        self._channels: dict[int, str] = {}
        try:
            self._check_start()
        except BaseException:
            self.close()       # a refused file is closed at once, not left to the collector
            raise

    # ---------------------------------------------------------------- damage

    @property
    def truncated(self) -> bool:
        """The file has no intact footer (known after a full pass, see :meth:`check`)."""
        return self._full is not None and self._full.truncated

    @property
    def complete(self) -> bool:
        """The file ends with an intact footer and magic (known after a full pass)."""
        return self._full is not None and self._full.complete

    @property
    def lost_bytes(self) -> int:
        """Bytes after the last whole record, plus those of damaged records."""
        return self._full.lost_bytes if self._full is not None else 0

    @property
    def lost_chunks(self) -> int:
        """Chunks lost: one cut off at the end, and every damaged one skipped."""
        return self._full.lost_chunks if self._full is not None else 0

    @property
    def damage(self) -> str | None:
        """What was wrong, and at which offset; None for an intact file."""
        return self._full.damage if self._full is not None else None

    # ---------------------------------------------------------------- public

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[RecordMessage]:
        """Every message in file order (optionally only `topics`), JSON decoded.

        A message whose JSON does not parse is skipped and reported in :attr:`damage`.
        """
        for topic, t_ns, data in self.raw_messages(topics):
            try:
                decoded = json.loads(data)
            except ValueError as exc:
                self._pass.note(f"{topic} at t_ns {t_ns}: bad JSON ({exc})")
                continue
            yield RecordMessage(topic, t_ns, decoded)

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, t_ns, JSON bytes)`` of every message in file order.

        Inside a chunk only the messages of `topics` are cut out of the decompressed data
        (a replay wants 1 record in 5: the CAN frames are skipped unparsed)."""
        wanted = None if topics is None else frozenset(topics)
        for kind, value in self._records(read_chunks=True, wanted=wanted):
            if kind == "raw":
                yield value
                continue
            if kind != "message":
                continue
            message: Message = value
            topic = self._channels.get(message.channel_id)
            if topic is None:
                self._pass.note(f"message on unknown channel id {message.channel_id}")
                continue
            if wanted is None or topic in wanted:
                yield topic, message.log_time, message.data

    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records by name (a name written twice: the later one)."""
        return dict(self.metadata_records())

    def metadata_records(self) -> list[tuple[str, dict[str, str]]]:
        """Every metadata record in file order (chunks are skipped, not read)."""
        return [value for kind, value in self._records(read_chunks=False) if kind == "metadata"]

    def summary(self) -> RecordSummary:
        """Counts per topic, time span and damage: from the summary section when the file
        is complete and intact, else from a pass over every chunk."""
        names = tuple(name for name, _ in self.metadata_records())
        fast = self._summary_from_index(names) if self._pass.complete else None
        if fast is not None:
            return fast
        counts: dict[str, int] = {}
        first = last = None
        n = 0
        for topic, t_ns, _data in self.raw_messages():
            counts[topic] = counts.get(topic, 0) + 1
            n += 1
            first = t_ns if first is None else min(first, t_ns)
            last = t_ns if last is None else max(last, t_ns)
        assert self._full is not None
        return self._make_summary(self._full, counts, n, first, last, self._full.chunks, names)

    def check(self) -> RecordReader:
        """Read the whole file once (without decoding JSON) to learn its damage."""
        for _ in self.raw_messages():
            pass
        return self

    def close(self) -> None:
        """Close the file if this reader opened it (a stream passed in stays open)."""
        if self._owns:
            self._file.close()

    def __enter__(self) -> RecordReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- scanning

    def _fail(self, what: str) -> RecordError:
        return RecordError(f"{self.path}: {what}")

    def _check_start(self) -> None:
        try:
            self._file.seek(0)
            head = self._file.read(len(MAGIC))
            rest = self._file.read(_RECORD_HEADER.size) if len(head) == len(MAGIC) else b""
        except OSError as exc:
            raise self._fail(f"cannot read: {exc.strerror or exc}") from None
        if not head:
            raise self._fail("empty file, not an MCAP record")
        if head != MAGIC[: len(head)]:
            raise self._fail(f"not an MCAP file (starts with {head!r})")
        if len(rest) == _RECORD_HEADER.size and rest[0] != Opcode.HEADER:
            raise self._fail(f"corrupt: {_op_name(rest[0])} where the Header record belongs")

    def _size(self) -> int | None:
        try:
            return os.fstat(self._file.fileno()).st_size
        except (OSError, AttributeError, io.UnsupportedOperation):
            return None

    def _frames(self, want_body: Any, p: _Pass) -> Iterator[tuple[int, int, bytes | None]]:
        """``(offset, opcode, body)`` of every whole record; notes the damage in `p`.

        `want_body(opcode)` says whether to read a record's body or skip over it.
        """
        f = self._file
        size = self._size()
        f.seek(0)
        offset = len(f.read(len(MAGIC)))
        if offset < len(MAGIC):
            p.cut(offset, size, "the file ends inside the magic")
            return
        while True:
            head = f.read(_RECORD_HEADER.size)
            if len(head) < _RECORD_HEADER.size:
                p.cut(offset, size, f"record header at offset {offset} is cut off" if head else None)
                return
            opcode, length = _RECORD_HEADER.unpack(head)
            name = _op_name(opcode)
            if opcode == 0 or length > MAX_RECORD_BYTES:
                p.cut(offset, size, f"invalid record ({name}, {length} bytes) at offset {offset}")
                return
            end = offset + _RECORD_HEADER.size + length
            if size is not None and end > size:
                have = size - offset - _RECORD_HEADER.size
                p.cut(offset, size, f"{name} record at offset {offset} is cut off ({have} of {length} bytes)", opcode)
                return
            body: bytes | None = None
            if want_body(opcode) or size is None:
                body = f.read(length)
                if len(body) < length:
                    p.cut(offset, offset + 9 + len(body), f"{name} record at offset {offset} is cut off", opcode)
                    return
            else:
                f.seek(length, io.SEEK_CUR)
            yield offset, opcode, body
            offset = end
            if opcode == Opcode.FOOTER:
                if f.read(len(MAGIC)) == MAGIC:
                    p.complete = True
                else:
                    p.cut(offset, size, "the footer is not followed by the magic")
                return

    def _records(self, read_chunks: bool, wanted: frozenset[str] | None = None) -> Iterator[tuple[str, Any]]:
        """("message", Message), ("raw", (topic, t_ns, data)) from chunks and
        ("metadata", (name, data)) in file order."""
        p = self._pass = _Pass()

        def want(opcode: int) -> bool:
            return opcode in (Opcode.CHANNEL, Opcode.METADATA, Opcode.FOOTER) or (
                read_chunks and opcode in (Opcode.CHUNK, Opcode.MESSAGE)
            )

        for offset, opcode, body in self._frames(want, p):
            if body is None or not want(opcode):
                continue
            try:
                if opcode == Opcode.CHUNK:
                    for m in self._chunk_messages(body, offset, p, wanted):
                        yield "raw", m
                elif opcode == Opcode.CHANNEL:
                    channel = Channel.read(_stream(body))
                    self._channels[channel.id] = channel.topic
                elif opcode == Opcode.MESSAGE:
                    yield "message", Message.read(_stream(body), len(body))
                elif opcode == Opcode.METADATA:
                    meta = Metadata.read(_stream(body))
                    yield "metadata", (meta.name, dict(meta.metadata))
                elif opcode == Opcode.FOOTER:
                    Footer.read(_stream(body))
            except Exception as exc:
                # A record that parses wrongly inside an intact frame is skipped; mcap's
                # parsers raise assorted exceptions on garbage, none of which may escape.
                p.note(f"unreadable {_op_name(opcode)} record at offset {offset} ({type(exc).__name__})")
                p.lost_bytes += len(body) + _RECORD_HEADER.size
        if read_chunks:
            self._full = p

    def _chunk_messages(self, body: bytes, offset: int, p: _Pass,
                        wanted: frozenset[str] | None) -> list[tuple[str, int, bytes]]:
        """``(topic, t_ns, data)`` of the chunk's messages on `wanted` topics (None: all).

        The chunk is decompressed and its CRC checked whole by mcap's code (a damaged chunk
        is skipped and noted); then its records are walked by their frames (MCAP spec:
        opcode u8, length u64; a Message is channel_id u16, sequence u32, log_time u64,
        publish_time u64, then its data), and only Channel records and the wanted messages
        are cut out: a replay wants one record in five, the CAN frames stay unparsed.
        """
        try:
            data = _chunk_data(body)
        except Exception as exc:  # CRC mismatch, bad compression, garbage: skip this chunk
            return self._lost_chunk(body, offset, p, exc)
        out: list[tuple[str, int, bytes]] = []
        channels = self._channels
        skip: set[int] = set()            # known channels not wanted
        pos, end = 0, len(data)
        head, msg_head = _RECORD_HEADER.unpack_from, _MESSAGE_HEADER.unpack_from
        append = out.append
        try:
            while pos < end:
                opcode, length = head(data, pos)
                start = pos + _RECORD_HEADER.size
                pos = start + length
                if pos > end:
                    raise ValueError(f"a record runs {pos - end} bytes past the chunk's end")
                if opcode == _MESSAGE:
                    channel_id, _seq, log_time, _pub = msg_head(data, start)
                    if channel_id in skip:
                        continue
                    topic = channels.get(channel_id)
                    if topic is None:
                        p.note(f"message on unknown channel id {channel_id}")
                        continue
                    if wanted is not None and topic not in wanted:
                        skip.add(channel_id)
                        continue
                    append((topic, log_time, data[start + _MESSAGE_HEADER.size:pos]))
                elif opcode == _CHANNEL:
                    channel = Channel.read(_stream(data[start:pos]))
                    channels[channel.id] = channel.topic
                    skip.discard(channel.id)
        except Exception as exc:  # a frame that does not parse inside an intact chunk
            return self._lost_chunk(body, offset, p, exc)
        p.chunks += 1
        return out

    @staticmethod
    def _lost_chunk(body: bytes, offset: int, p: _Pass, exc: Exception) -> list[Any]:
        p.lost_chunks += 1
        p.lost_bytes += len(body) + _RECORD_HEADER.size
        p.note(f"damaged chunk at offset {offset} ({type(exc).__name__}: {str(exc)[:80]})")
        return []

    # ---------------------------------------------------------------- summary

    def _make_summary(
        self,
        p: _Pass,
        counts: dict[str, int],
        n: int,
        first: int | None,
        last: int | None,
        chunks: int,
        names: tuple[str, ...],
    ) -> RecordSummary:
        return RecordSummary(
            path=self.path,
            channels=counts,
            message_count=n,
            first_t_ns=first,
            last_t_ns=last,
            chunks=chunks,
            truncated=p.truncated,
            lost_bytes=p.lost_bytes,
            lost_chunks=p.lost_chunks,
            damage=p.damage,
            metadata_names=names,
        )

    def _summary_from_index(self, names: tuple[str, ...]) -> RecordSummary | None:
        """The summary from the file's own summary section, if it parses."""
        try:
            self._file.seek(0)
            summary = make_reader(self._file).get_summary()
        except Exception:  # a summary section that does not parse: fall back to a full pass
            return None
        if summary is None or summary.statistics is None:
            return None
        stats = summary.statistics
        counts: dict[str, int] = {}
        for channel_id, count in stats.channel_message_counts.items():
            channel = summary.channels.get(channel_id)
            if channel is None:
                return None
            counts[channel.topic] = counts.get(channel.topic, 0) + count
        n = stats.message_count
        first = stats.message_start_time if n else None
        last = stats.message_end_time if n else None
        return self._make_summary(self._pass, counts, n, first, last, stats.chunk_count, names)


def open_record(path: str | os.PathLike[str] | IO[bytes]) -> RecordReader:
    """Open a record for reading; raises RecordError if it is not an MCAP file at all."""
    return RecordReader(path)
