"""Compare the codec with plain cantools on given payloads (``hfmcd dbc check``, tests)."""

from __future__ import annotations

from collections.abc import Iterator
from enum import IntEnum
from typing import Any

from hfmcd.errors import ProtocolError
from hfmcd.protocol.crc import e2e_crc
from hfmcd.protocol.layout import MessageLayout


def with_crc(layout: MessageLayout, data: bytes) -> bytes:
    """``data`` with its E2E CRC byte set correctly (unchanged when unprotected)."""
    if not layout.protected:
        return bytes(data)
    cb = layout.crc_byte
    body = data[1:] if cb == 0 else data[:-1]
    crc = bytes((e2e_crc(layout.data_id, body),))
    return crc + body if cb == 0 else body + crc


def differences(codec: Any, name: str, data: bytes) -> list[str]:
    """Where the codec and cantools disagree on one payload of message ``name`` ([] = agree).

    Checked: the compiled raw unpack equals cantools' raw decode; raw repack gives the same
    bytes as cantools' raw encode; and the sample of ``decode_unchecked`` equals cantools'
    scaled decode field by field, exactly (same float operations), or the codec rejects the
    payload as out of range exactly when cantools' scaled value lies outside the DBC range.
    """
    lay = codec.layout(name)
    msg = codec.database.get_message_by_name(name)
    out = []
    raw = msg.decode(data, decode_choices=False, scaling=False)
    ours = lay.unpack_raw(data)
    theirs = tuple(raw[s.name] for s in lay.signals)
    if ours != theirs:
        out.append(f"{name} {data.hex()}: raw {ours} != cantools {theirs}")
    if lay.pack_raw(theirs) != bytes(msg.encode(raw, scaling=False, strict=False)):
        out.append(f"{name} {data.hex()}: raw pack differs from cantools")
    scaled = msg.decode(data, decode_choices=False, scaling=True)
    outside = [s.name for s in lay.signals if not s.raw_min <= raw[s.name] <= s.raw_max
               or (s.choices and raw[s.name] not in s.choices)]
    try:
        sample = codec.decode_unchecked(lay.frame_id, data)
    except ProtocolError as exc:
        if not outside:
            out.append(f"{name} {data.hex()}: codec rejects ({exc}) but all values are in range")
        return out
    if outside:
        out.append(f"{name} {data.hex()}: codec accepts out-of-range {outside}")
    for field, signal in codec.fields_of(name):
        got, want = getattr(sample, field), scaled[signal]
        if type(got) is not type(want) and not isinstance(got, IntEnum):
            out.append(f"{name}.{signal}: type {type(got).__name__} != cantools {type(want).__name__}")
        if got != want:
            out.append(f"{name}.{signal} {data.hex()}: codec {got!r} != cantools {want!r}")
    return out


def edge_payloads(layout: MessageLayout) -> Iterator[bytes]:
    """Payloads with every signal at its raw minimum, at zero (or its minimum) and at its
    raw maximum, CRC fixed up."""
    for pick in (lambda s: s.raw_min, lambda s: max(s.raw_min, min(0, s.raw_max)), lambda s: s.raw_max):
        raws = [pick(s) for s in layout.signals]
        for i, s in enumerate(layout.signals):
            if s.choices:
                raws[i] = min(s.choices) if pick(s) == s.raw_min else max(s.choices)
        yield with_crc(layout, layout.pack_raw(raws))
