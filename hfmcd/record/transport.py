"""What passes between the loop's process and the record writer process.

Two channels, neither of which can block the loop:

* **Frames, loop -> writer**, over a pipe whose write end is non-blocking. A frame is a
  4-byte little-endian length and a pickle (protocol 5) of ``(kind, offered, body)``:
  ``offered`` is how many records the loop had offered before this frame (accepted or
  dropped), so the writer can tell how many never reached it. Pickling plain values
  (tuples, dicts, floats) is what the loop pays; JSON is made in the writer.
* **Status, writer -> loop**, in a small shared memory block (a memfd both processes map).
  Two slots, each ``seq u64, length u32, crc32 u32, JSON``; the writer fills the older slot
  and the reader takes the newest slot whose CRC matches, so a read racing a write falls
  back to the previous status instead of reading a torn one. Reading costs no system call.
"""

from __future__ import annotations

import json
import mmap
import os
import pickle
import struct
import zlib
from collections.abc import Iterator
from typing import Any

KIND_CONFIG = 0      # body: {"config": {...}, "metadata": {...}}; the first frame
KIND_RECORDS = 1     # body: tuple of (channel, t_ns, message)
KIND_METADATA = 2    # body: (name, {key: value}) for this and later files

FRAME_HEADER = struct.Struct("<I")
MAX_FRAME_BYTES = 256 * 1024 * 1024


def encode_frame(kind: int, offered: int, body: Any) -> bytes:
    """One frame (header and pickle). Raises whatever pickle raises for an unpicklable body."""
    payload = pickle.dumps((kind, offered, body), 5)
    return FRAME_HEADER.pack(len(payload)) + payload


class FrameDecoder:
    """Splits the byte stream from the pipe back into frames."""

    def __init__(self) -> None:
        self._buf = bytearray()

    @property
    def buffered(self) -> int:
        """Bytes of an incomplete frame held back."""
        return len(self._buf)

    def feed(self, data: bytes) -> Iterator[bytes]:
        """Add bytes; yield the payload of every frame now complete."""
        buf = self._buf
        buf += data
        size = FRAME_HEADER.size
        while len(buf) >= size:
            (n,) = FRAME_HEADER.unpack_from(buf)
            if n > MAX_FRAME_BYTES:
                raise ValueError(f"frame of {n} bytes exceeds {MAX_FRAME_BYTES}: stream out of step")
            if len(buf) < size + n:
                break
            payload = bytes(buf[size : size + n])
            del buf[: size + n]
            yield payload


def decode_frame(payload: bytes) -> tuple[int, int, Any]:
    """(kind, offered, body) of a frame payload."""
    kind, offered, body = pickle.loads(payload)
    return kind, offered, body


def write_all_blocking(fd: int, data: bytes) -> None:
    """Write every byte to a blocking or non-blocking fd, waiting for room (start and close only)."""
    import select

    view = memoryview(data)
    while view:
        try:
            n = os.write(fd, view)
        except BlockingIOError:
            select.select([], [fd], [], 1.0)
            continue
        view = view[n:]


_SLOT_HEADER = struct.Struct("<QII")


class StatusBlock:
    """The writer's status, shared through a memfd (see the module docstring)."""

    SLOT_BYTES = 16 * 1024
    SIZE = 2 * SLOT_BYTES

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._map = mmap.mmap(fd, self.SIZE)
        self._seq = 0

    @classmethod
    def create(cls) -> StatusBlock:
        """A new, zeroed block (close-on-exec fd: pass it to a child with ``pass_fds``)."""
        fd = os.memfd_create("hfmcd-record-status")
        os.ftruncate(fd, cls.SIZE)
        return cls(fd)

    def publish(self, status: dict[str, Any]) -> None:
        """Write a new status into the older slot (writer side)."""
        payload = json.dumps(status, separators=(",", ":")).encode()
        limit = self.SLOT_BYTES - _SLOT_HEADER.size
        if len(payload) > limit:
            payload = json.dumps({**status, "current_path": None, "last_error": "status too long"}).encode()[:limit]
        self._seq += 1
        crc = zlib.crc32(payload, zlib.crc32(struct.pack("<QI", self._seq, len(payload))))
        off = (self._seq % 2) * self.SLOT_BYTES
        self._map[off + _SLOT_HEADER.size : off + _SLOT_HEADER.size + len(payload)] = payload
        self._map[off : off + _SLOT_HEADER.size] = _SLOT_HEADER.pack(self._seq, len(payload), crc)

    def read(self) -> dict[str, Any] | None:
        """The newest intact status, or None if none was published yet (reader side)."""
        best: tuple[int, bytes] | None = None
        for slot in range(2):
            off = slot * self.SLOT_BYTES
            seq, n, crc = _SLOT_HEADER.unpack_from(self._map, off)
            if seq == 0 or n > self.SLOT_BYTES - _SLOT_HEADER.size:
                continue
            payload = bytes(self._map[off + _SLOT_HEADER.size : off + _SLOT_HEADER.size + n])
            if zlib.crc32(payload, zlib.crc32(struct.pack("<QI", seq, n))) != crc:
                continue
            if best is None or seq > best[0]:
                best = (seq, payload)
        if best is None:
            return None
        status: dict[str, Any] = json.loads(best[1])
        return status

    def close(self) -> None:
        self._map.close()
        os.close(self.fd)
