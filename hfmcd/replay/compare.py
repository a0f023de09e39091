"""Bit-for-bit comparison of a recorded message with its replayed counterpart.

Records write floats with ``repr`` (the shortest text that parses back to the same double,
``-0.0`` kept) and keep ints as ints (docs/record.md), so equal JSON bytes mean equal
values. When the bytes differ, both messages are decoded and walked to name the first
field that differs; a float counts as equal only if its 64 bits are (so ``0.0`` is not
``-0.0`` and ``1`` is not ``1.0``); the strings ``"NaN"``, ``"Infinity"`` and
``"-Infinity"`` stand for the non-finite floats and compare as text.
"""

from __future__ import annotations

import json
import struct
from typing import Any, NamedTuple

_MISSING = object()
_DOUBLE = struct.Struct("<d")


class Mismatch(NamedTuple):
    """The first difference: at ``tick``, in ``channel``, the ``field`` (dotted path;
    empty when a whole message is missing on one side)."""

    tick: int
    channel: str
    field: str
    recorded: Any
    replayed: Any

    def __str__(self) -> str:
        where = f"{self.channel}.{self.field}" if self.field else self.channel
        return (f"tick {self.tick}: {where} differs: recorded {_show(self.recorded)}, "
                f"replayed {_show(self.replayed)}")


def _show(value: Any) -> str:
    if value is _MISSING:
        return "(absent)"
    if isinstance(value, float):
        return f"{value!r} (0x{_DOUBLE.pack(value).hex()})"
    text = repr(value)
    return text if len(text) <= 160 else text[:157] + "..."


def same(a: Any, b: Any) -> bool:
    """Exact equality of two decoded JSON values (floats by their bits, types kept)."""
    return first_difference(a, b) is None


def first_difference(a: Any, b: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """``(path, a_part, b_part)`` of the first place where `a` and `b` differ, or None.

    Objects are walked in the key order of `a` (then keys only `b` has), arrays by index.
    """
    ta, tb = type(a), type(b)
    if ta is not tb:
        return path, a, b
    if ta is float:
        return None if _DOUBLE.pack(a) == _DOUBLE.pack(b) else (path, a, b)
    if ta is dict:
        for key in list(a) + [k for k in b if k not in a]:
            sub = f"{path}.{key}" if path else str(key)
            d = first_difference(a.get(key, _MISSING), b.get(key, _MISSING), sub)
            if d is not None:
                return d
        return None
    if ta is list:
        for i in range(max(len(a), len(b))):
            d = first_difference(a[i] if i < len(a) else _MISSING,
                                 b[i] if i < len(b) else _MISSING, f"{path}[{i}]")
            if d is not None:
                return d
        return None
    return None if a == b else (path, a, b)


def compare_message(tick: int, channel: str, recorded: bytes | None,
                    replayed: bytes | None) -> Mismatch | None:
    """None if the replayed message equals the recorded one exactly, else the first
    difference (a message present on one side only is a difference too)."""
    if recorded == replayed:
        return None
    if recorded is None or replayed is None:
        return Mismatch(tick, channel, "", "(no message)" if recorded is None else "(a message)",
                        "(no message)" if replayed is None else "(a message)")
    try:
        a = json.loads(recorded)
    except ValueError as exc:
        return Mismatch(tick, channel, "", f"(not JSON: {exc})", "(a message)")
    d = first_difference(a, json.loads(replayed))
    if d is None:
        return None     # the same values written differently (key order, spacing)
    return Mismatch(tick, channel, d[0], d[1], d[2])
