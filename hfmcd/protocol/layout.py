"""Compile a DBC message's layout (from cantools) into fast raw pack/unpack code.

The payload is cut into *chunks*: runs of bytes touched by the same signals. Each chunk maps
to one ``struct`` field (``B``/``H``/``I``/``Q``, or ``Ns`` for 3-, 5-, 6- or 7-byte runs,
read with ``int.from_bytes``); bytes no signal touches are pad bytes (``x``). A signal that
fills its chunk exactly is read straight from the struct field (signed codes ``b``/``h``/…
do the sign); any other is ``(chunk >> shift) & mask``, sign-extended as ``(x ^ s) - s`` with
``s = 1 << (length - 1)``.

Only little-endian (Intel) signals are supported, as DESIGN.md section 2 fixes. The code is
generated as Python source at load time (:attr:`MessageLayout.source`) from the DBC alone:
no identifier, bit position or scale is written in this package by hand. The generated
source contains only numeric literals and local names, never text taken from the DBC.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from hfmcd.errors import ProtocolError
from hfmcd.protocol.samples import COUNTER_SUFFIX, CRC_SUFFIX

_CODES = {1: "B", 2: "H", 4: "I", 8: "Q"}

COUNTER_BITS = 4
CRC_BITS = 8


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """One signal: bits, scaling ``phys = raw * scale + offset`` and its DBC range.

    ``raw_min``/``raw_max`` are the raw values of the DBC minimum/maximum; a raw value is
    in range iff it lies between them (the DBC range is checked to lie on the raw grid).
    """

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    raw_min: int
    raw_max: int
    choices: dict[int, str] | None
    unit: str
    comment: str
    identity: bool   # cantools IdentityConversion: the value is the raw int itself

    @property
    def full_range(self) -> bool:
        """True when every bit pattern of the signal is in its DBC range (no check needed)."""
        lo, hi = natural_range(self.length, self.signed)
        return self.raw_min == lo and self.raw_max == hi and not self.choices

    def to_physical(self, raw: int) -> float:
        """Scaled value, computed exactly as cantools does (raw * scale + offset)."""
        return raw * self.scale + self.offset


@dataclass(frozen=True, slots=True)
class Chunk:
    """A run of payload bytes read as one struct field; ``members`` are signal indices."""

    first_byte: int
    width: int
    members: tuple[int, ...]

    @property
    def is_bytes(self) -> bool:
        return self.width not in _CODES


@dataclass(frozen=True, slots=True)
class MessageLayout:
    """A message compiled from the DBC. ``unpack_raw``/``pack_raw`` work on raw integers in
    DBC signal order; ``crc``/``counter`` index the E2E signals (None when unprotected)."""

    name: str
    frame_id: int
    length: int
    signals: tuple[SignalLayout, ...]
    chunks: tuple[Chunk, ...]
    crc: int | None
    counter: int | None
    data_id: int | None
    cycle_time_ms: int | None
    senders: tuple[str, ...]
    receivers: frozenset[str]
    comment: str
    unpack_raw: Callable[[bytes], tuple[int, ...]]
    pack_raw: Callable[[Sequence[int]], bytes]
    source: str

    @property
    def protected(self) -> bool:
        return self.crc is not None

    @property
    def crc_byte(self) -> int | None:
        return None if self.crc is None else self.signals[self.crc].start // 8

    def signal_index(self, name: str) -> int:
        for i, sig in enumerate(self.signals):
            if sig.name == name:
                return i
        raise ProtocolError(f"{self.name}: no signal {name!r} in the DBC")


def natural_range(length: int, signed: bool) -> tuple[int, int]:
    """Raw range of a ``length``-bit field."""
    if signed:
        return -(1 << (length - 1)), (1 << (length - 1)) - 1
    return 0, (1 << length) - 1


def _raw_bound(msg: str, sig: Any, value: float) -> int:
    """Raw value of a DBC minimum/maximum; it must lie on the raw grid and fit the bits."""
    exact = (value - sig.offset) / sig.scale
    raw = round(exact)
    if abs(exact - raw) > 1e-6 * max(1.0, abs(exact)):
        raise ProtocolError(
            f"{msg}.{sig.name}: range bound {value} is not a multiple of the scale {sig.scale} "
            f"from the offset {sig.offset}")
    lo, hi = natural_range(sig.length, sig.is_signed)
    if not lo <= raw <= hi:
        raise ProtocolError(
            f"{msg}.{sig.name}: range bound {value} needs raw {raw}, outside the "
            f"{sig.length}-bit field [{lo}, {hi}]")
    return raw


def _signal_layout(msg: Any, sig: Any) -> SignalLayout:
    where = f"{msg.name}.{sig.name}"
    if sig.byte_order != "little_endian":
        raise ProtocolError(f"{where}: only little-endian signals are supported")
    if sig.is_float:
        raise ProtocolError(f"{where}: IEEE float signals are not supported")
    if sig.multiplexer_ids or sig.is_multiplexer:
        raise ProtocolError(f"{where}: multiplexed signals are not supported")
    if sig.minimum is None or sig.maximum is None or sig.minimum > sig.maximum:
        raise ProtocolError(f"{where}: needs a range [minimum|maximum] with minimum <= maximum")
    if not sig.comment:
        raise ProtocolError(f"{where}: has no comment (CM_ SG_)")
    conv = type(sig.conversion).__name__
    if conv not in ("IdentityConversion", "LinearConversion", "NamedSignalConversion"):
        # LinearIntegerConversion (integer scale != 1 or integer offset != 0) rounds
        # differently in cantools; write the scale as a float (e.g. 2.0) instead.
        raise ProtocolError(f"{where}: scaling {conv} is not supported")
    return SignalLayout(
        name=sig.name, start=sig.start, length=sig.length, signed=sig.is_signed,
        scale=sig.conversion.scale, offset=sig.conversion.offset,
        minimum=sig.minimum, maximum=sig.maximum,
        raw_min=_raw_bound(msg.name, sig, sig.minimum),
        raw_max=_raw_bound(msg.name, sig, sig.maximum),
        choices={int(k): str(v) for k, v in sig.choices.items()} if sig.choices else None,
        unit=sig.unit or "", comment=sig.comment, identity=conv == "IdentityConversion")


def _chunks(signals: Sequence[SignalLayout], length: int) -> tuple[Chunk, ...]:
    """Merge the byte spans of the signals into non-overlapping runs."""
    spans = sorted((s.start // 8, (s.start + s.length - 1) // 8, i) for i, s in enumerate(signals))
    runs: list[list[Any]] = []
    for first, last, i in spans:
        if last >= length:
            raise ProtocolError(f"{signals[i].name}: ends in byte {last}, beyond the DLC {length}")
        if runs and first <= runs[-1][1]:
            runs[-1][1] = max(runs[-1][1], last)
            runs[-1][2].append(i)
        else:
            runs.append([first, last, [i]])
    return tuple(Chunk(f, l - f + 1, tuple(m)) for f, l, m in runs)


def struct_format(chunks: Sequence[Chunk], signals: Sequence[SignalLayout],
                  begin: int, end: int, skip: int | None = None) -> str:
    """struct format of payload bytes [begin, end), chunks in order; ``skip`` a chunk index
    to leave out (the CRC byte when packing the CRC's input)."""
    fmt = "<"
    pos = begin
    for k, ch in enumerate(chunks):
        if k == skip or ch.first_byte < begin or ch.first_byte >= end:
            continue
        fmt += "x" * (ch.first_byte - pos)
        pos = ch.first_byte + ch.width
        if ch.is_bytes:
            fmt += f"{ch.width}s"
        else:
            code = _CODES[ch.width]
            if _direct(ch, signals) and signals[ch.members[0]].signed:
                code = code.lower()
            fmt += code
    return fmt + "x" * (end - pos)


def _direct(ch: Chunk, signals: Sequence[SignalLayout]) -> bool:
    """A single signal filling its chunk exactly: read straight from a struct field."""
    if len(ch.members) != 1 or ch.is_bytes:
        return False
    sig = signals[ch.members[0]]
    return sig.start == 8 * ch.first_byte and sig.length == 8 * ch.width


def extract_lines(chunks: Sequence[Chunk], signals: Sequence[SignalLayout],
                  chunk_vars: Sequence[str], raw_var: Callable[[int], str]) -> list[str]:
    """Source lines assigning raw_var(i) for every signal from the unpacked chunk variables."""
    lines = []
    for ch, var in zip(chunks, chunk_vars):
        if ch.is_bytes:
            lines.append(f"{var} = _from_bytes({var}, 'little')")
        if _direct(ch, signals):
            lines.append(f"{raw_var(ch.members[0])} = {var}")
            continue
        for i in ch.members:
            sig = signals[i]
            shift = sig.start - 8 * ch.first_byte
            expr = f"({var} >> {shift})" if shift else var
            if shift + sig.length < 8 * ch.width:
                expr = f"({expr} & {hex((1 << sig.length) - 1)})"
            if sig.signed:
                sb = hex(1 << (sig.length - 1))
                expr = f"(({expr} ^ {sb}) - {sb})"
            lines.append(f"{raw_var(i)} = {expr}")
    return lines


def pack_args(chunks: Sequence[Chunk], signals: Sequence[SignalLayout],
              raw_var: Callable[[int], str], skip: int | None = None) -> list[str]:
    """Source expressions, one per struct field, that build each chunk from raw values."""
    args = []
    for k, ch in enumerate(chunks):
        if k == skip:
            continue
        if _direct(ch, signals):
            args.append(raw_var(ch.members[0]))
            continue
        parts = []
        for i in ch.members:
            sig = signals[i]
            shift = sig.start - 8 * ch.first_byte
            part = f"({raw_var(i)} & {hex((1 << sig.length) - 1)})"
            parts.append(f"({part} << {shift})" if shift else part)
        expr = " | ".join(parts)
        args.append(f"({expr}).to_bytes({ch.width}, 'little')" if ch.is_bytes else expr)
    return args


def build(source: str, namespace: dict[str, Any], name: str) -> Callable[..., Any]:
    """Compile generated source and return the function ``name`` defined in it."""
    ns = dict(namespace)
    exec(compile(source, f"<hfmc codec: {name}>", "exec"), ns)  # noqa: S102 - our own source
    return ns[name]


def _role(msg: Any, signals: Sequence[SignalLayout], suffix: str, bits: int) -> int | None:
    name = f"{msg.name}_{suffix}"
    for i, sig in enumerate(signals):
        if sig.name == name:
            if sig.length != bits or sig.signed or sig.raw_min != 0 or sig.raw_max != (1 << bits) - 1:
                raise ProtocolError(
                    f"{msg.name}.{name}: an E2E {suffix} must be {bits}-bit unsigned, "
                    f"range [0|{(1 << bits) - 1}]")
            return i
    return None


def compile_message(msg: Any) -> MessageLayout:
    """Validate one cantools message against the protocol's rules and compile it."""
    if msg.is_extended_frame or not 0 <= msg.frame_id <= 0x7FF:
        raise ProtocolError(f"{msg.name}: frame id {msg.frame_id:#x} is not an 11-bit standard id")
    if msg.is_fd or not 0 <= msg.length <= 8:
        raise ProtocolError(f"{msg.name}: DLC {msg.length} is not classic CAN (0..8)")
    if not msg.comment:
        raise ProtocolError(f"{msg.name}: has no comment (CM_ BO_)")
    signals = tuple(_signal_layout(msg, s) for s in msg.signals)
    crc = _role(msg, signals, CRC_SUFFIX, CRC_BITS)
    counter = _role(msg, signals, COUNTER_SUFFIX, COUNTER_BITS)
    if (crc is None) != (counter is None):
        raise ProtocolError(f"{msg.name}: an E2E-protected message needs both _CRC and _Counter")
    data_id = None
    if crc is not None:
        c = signals[crc]
        if c.start % 8 or c.start // 8 not in (0, msg.length - 1):
            raise ProtocolError(f"{msg.name}: the _CRC must fill byte 0 or the last byte")
        attr = msg.dbc.attributes.get("E2E_DataID") if msg.dbc else None
        if attr is None:
            raise ProtocolError(f"{msg.name}: protected message without an E2E_DataID attribute")
        data_id = int(attr.value)
        if not 0 <= data_id <= 0xFFFF:
            raise ProtocolError(f"{msg.name}: E2E_DataID {data_id} does not fit 2 bytes")
    chunks = _chunks(signals, msg.length)
    n = len(chunks)
    cvars = [f"c{k}" for k in range(n)]
    fmt = struct_format(chunks, signals, 0, msg.length)
    r = lambda i: f"r{i}"  # noqa: E731
    src = [
        "def unpack_raw(d):",
        f"    {', '.join(cvars)}{',' if n == 1 else ''} = _unpack(d)" if n else "    pass",
        *("    " + ln for ln in extract_lines(chunks, signals, cvars, r)),
        f"    return ({', '.join(r(i) for i in range(len(signals)))}{',' if len(signals) == 1 else ''})",
        "",
        "def pack_raw(raws):",
        f"    {', '.join(r(i) for i in range(len(signals)))}{',' if len(signals) == 1 else ''} = raws"
        if signals else "    pass",
        f"    return _pack({', '.join(pack_args(chunks, signals, r))})",
    ]
    source = "\n".join(src) + "\n"
    st = struct.Struct(fmt)
    ns = {"_unpack": st.unpack, "_pack": st.pack, "_from_bytes": int.from_bytes}
    cycle = msg.cycle_time
    return MessageLayout(
        name=msg.name, frame_id=msg.frame_id, length=msg.length, signals=signals, chunks=chunks,
        crc=crc, counter=counter, data_id=data_id, cycle_time_ms=cycle,
        senders=tuple(msg.senders), receivers=frozenset(rx for s in msg.signals for rx in s.receivers),
        comment=msg.comment, unpack_raw=build(source, ns, "unpack_raw"),
        pack_raw=build(source, ns, "pack_raw"), source=source)
