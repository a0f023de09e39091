"""Frames over the pipe and the shared status block."""

from __future__ import annotations

import random

import pytest

from hfmcd.record.transport import (
    FRAME_HEADER,
    KIND_RECORDS,
    FrameDecoder,
    StatusBlock,
    decode_frame,
    encode_frame,
)


def test_frames_survive_any_split_of_the_byte_stream() -> None:
    rng = random.Random(7)
    bodies = [tuple(("/state", i, {"x": i * 0.5, "s": "y" * rng.randrange(0, 3000)}) for i in range(k)) for k in range(40)]
    stream = b"".join(encode_frame(KIND_RECORDS, n, body) for n, body in enumerate(bodies))
    for _trial in range(20):
        decoder = FrameDecoder()
        got = []
        pos = 0
        while pos < len(stream):
            step = rng.choice((1, 2, 3, 7, 100, 4096, 65536))
            got += [decode_frame(p) for p in decoder.feed(stream[pos : pos + step])]
            pos += step
        assert got == [(KIND_RECORDS, n, body) for n, body in enumerate(bodies)]
        assert decoder.buffered == 0


def test_an_absurd_frame_length_is_an_error_not_a_huge_allocation() -> None:
    with pytest.raises(ValueError, match="stream out of step"):
        list(FrameDecoder().feed(FRAME_HEADER.pack(2**32 - 1) + b"x"))


def test_status_block_gives_the_newest_intact_status() -> None:
    writer = StatusBlock.create()
    reader = StatusBlock(writer.fd)  # a second mapping of the same memory, as in the parent
    assert reader.read() is None
    writer.publish({"written": 1})
    writer.publish({"written": 2})
    assert reader.read() == {"written": 2}
    # A read racing a write sees a slot whose CRC does not match, and falls back to the
    # other slot (the previous status) instead of returning torn data.
    newest = (2 % 2) * StatusBlock.SLOT_BYTES + 16
    writer._map[newest] ^= 0xFF
    assert reader.read() == {"written": 1}
    writer.publish({"written": 3})
    assert reader.read() == {"written": 3}
    reader._map.close()
    writer.close()
