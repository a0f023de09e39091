"""Generate, per message, the hot-path functions frame <-> typed sample.

Three functions per message, generated as Python source at load time from the compiled
layout (:mod:`hfmcd.protocol.layout`) and the sample binding (:mod:`hfmcd.protocol.samples`):

``receive(d) -> Decoded``
    The receive path with E2E, in the order of :mod:`hfmcd.protocol.codec`: length, CRC,
    ranges (on raw integers, exact), alive counter against this Codec's state; counts every
    status in the message's row of :class:`~hfmcd.protocol.e2e.RxCounters`.
``unchecked(d, check_crc) -> (status, sample_or_detail)``
    The same decode without length check or counter state, for tools.
``encode(s, n) -> Frame``
    Range-checks every field (raising ProtocolError naming signal, value and range), scales
    with cantools' ``round((value - offset) / scale)``, packs, adds counter ``n`` and CRC.

Samples are built with cantools' own scaling expression ``raw * scale + offset`` and the
same operands, so the floats are bit-identical to ``cantools decode_message``.

CRC: the register after the data ID is folded into a constant (``_S0``); the payload is
then taken two bytes at a time through a 65536-entry table ``T2[lo | hi << 8] =
T[T[lo] ^ hi]``, so that, with ``h`` a little-endian 16-bit word of the payload and ``x`` the
8-bit register, ``x' = T2[x ^ h]`` (x only touches the low byte) — half the lookups of the
byte-wise loop.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import fields
from functools import cache
from typing import Any

from hfmcd.errors import ProtocolError
from hfmcd.protocol import crc as crc8
from hfmcd.protocol.layout import (
    MessageLayout, SignalLayout, build, extract_lines, pack_args, struct_format,
)
from hfmcd.protocol.samples import Binding, Decoded, Frame
from hfmcd.types import RxStatus

_BYTE = tuple(bytes((i,)) for i in range(256))
_COUNTER_MASK = 0xF
NO_COUNTER = 16   # receive state before the first accepted frame (after reset)


@cache
def sequence_table(max_delta: int) -> tuple[tuple[RxStatus, ...], ...]:
    """SEQ[last][counter]: status of a frame by its alive counter alone.

    delta = (counter - last) mod 16: 0 REPEATED, 1..max_delta OK, else WRONG_SEQUENCE;
    row NO_COUNTER (nothing accepted yet) is all OK.
    """
    def status(last: int, counter: int) -> RxStatus:
        delta = (counter - last) & _COUNTER_MASK
        if delta == 0:
            return RxStatus.REPEATED
        return RxStatus.OK if delta <= max_delta else RxStatus.WRONG_SEQUENCE
    rows = [tuple(status(last, c) for c in range(16)) for last in range(16)]
    return (*rows, (RxStatus.OK,) * 16)


@cache
def crc_table16(xor_out: int = 0) -> tuple[int, ...]:
    """T2[lo | hi << 8] = T[T[lo] ^ hi] ^ xor_out: two payload bytes per lookup."""
    t = crc8.TABLE
    return tuple(t[t[i & 0xFF] ^ (i >> 8)] ^ xor_out for i in range(1 << 16))


@cache
def builder_class(cls: type) -> type | None:
    """A plain class with exactly the slots of the frozen dataclass ``cls``.

    A sample is filled as an instance of it with ordinary (specialised, fast) attribute
    stores and then relabelled ``o.__class__ = cls``, which Python allows between classes
    of identical layout; the result is indistinguishable from ``cls(...)`` (tests compare
    them). None when this interpreter refuses the relabelling: the caller then sets the
    slots through their descriptors instead.
    """
    names = tuple(f.name for f in fields(cls))
    if getattr(cls, "__slots__", None) != names or not all(n.isidentifier() for n in names):
        return None
    builder = type(f"_{cls.__name__}Builder", (), {"__slots__": names})
    probe = object.__new__(builder)
    for n in names:
        setattr(probe, n, None)
    try:
        probe.__class__ = cls
    except TypeError:
        return None
    return builder


def range_text(sig: SignalLayout) -> str:
    """The allowed values of a signal, for error messages."""
    if sig.choices:
        return "one of " + ", ".join(f"{k} ({v})" for k, v in sorted(sig.choices.items()))
    unit = f" {sig.unit}" if sig.unit else ""
    return f"[{sig.minimum}, {sig.maximum}]{unit}"


class _Plan:
    """What to generate for one message: its signals, which field each feeds, the CRC."""

    def __init__(self, layout: MessageLayout, binding: Binding, side: int | None) -> None:
        self.layout = layout
        self.cls = binding.sample_type
        self.side = side
        self.by_field = {f.field: (layout.signal_index(f"{layout.name}_{f.suffix}"), f.enum)
                         for f in binding.fields}
        self.order = [f.name for f in fields(self.cls)]
        if hasattr(self.cls, "__post_init__"):
            raise ProtocolError(f"{self.cls.__name__}: the fast constructor needs no __post_init__")
        self.ns: dict[str, Any] = {
            "_T": crc8.TABLE, "_T2": crc_table16(), "_from_bytes": int.from_bytes,
            "_TX": tuple(v ^ crc8.XOR_OUT for v in crc8.TABLE),
            "_T2X": crc_table16(crc8.XOR_OUT), "_struct_error": struct.error,
            "_S0": crc8.crc8_start(layout.data_id) if layout.protected else None,
        }

    @staticmethod
    def r(i: int) -> str:
        return f"r{i}"

    def crc_lines(self, src: str, offset: int) -> list[str]:
        """Lines computing the CRC register ``x`` over the payload without the CRC byte,
        read from buffer ``src`` starting at byte ``offset``."""
        n = self.layout.length - 1
        words, odd = divmod(n, 2)
        fmt = "<" + "x" * offset + "H" * words + "B" * odd
        name = f"_crc_unpack_{src}"
        self.ns[name] = struct.Struct(fmt).unpack_from
        hs = [f"h{k}" for k in range(words + odd)]
        tables = ["_T2"] * words + ["_T"] * odd
        tables[-1] += "X"        # the last step's table has the final xor folded in
        lines = [f"{', '.join(hs)}, = {name}({src})"]
        reg = "_S0"
        for table, h in zip(tables, hs):
            lines.append(f"x = {table}[{reg} ^ {h}]")
            reg = "x"
        return lines

    def decode_lines(self, fail: Callable[[str, str], str], optional_crc: bool,
                     length_fail: str | None = None) -> tuple[list[str], list[str]]:
        """Lines that unpack, check the CRC (when ``check_crc``) and the ranges, and lines
        that then build the sample ``o``; ``fail(status, detail_expr)`` gives the statement
        that rejects; ``length_fail`` the statement for a payload of the wrong length (the
        unpack raises struct.error: cheaper than testing len() first on every frame)."""
        lay, sigs, r = self.layout, self.layout.signals, self.r
        cvars = [f"c{k}" for k in range(len(lay.chunks))]
        self.ns["_unpack"] = struct.Struct(struct_format(lay.chunks, sigs, 0, lay.length)).unpack
        lines = [f"{', '.join(cvars)}, = _unpack(d)"]
        if length_fail is not None:
            lines = ["try:", "    " + lines[0], "except _struct_error:", "    " + length_fail]
        lines += extract_lines(lay.chunks, sigs, cvars, r)
        if lay.protected:
            first = 1 if lay.crc_byte == 0 else 0
            crc = [*self.crc_lines("d", first), f"if x != {r(lay.crc)}:",
                   "    " + fail("_CRC_ERROR", f"_crc_detail({r(lay.crc)}, x)")]
            if optional_crc:
                crc = ["if check_crc:", *("    " + ln for ln in crc)]
            lines += crc
        values = {}
        for field_name, (i, enum) in self.by_field.items():
            sig = sigs[i]
            if enum is not None:
                self.ns[f"_E{i}"] = {m.value: m for m in enum}
                lines.append(f"e{i} = _E{i}.get({r(i)})")
                lines.append(f"if e{i} is None:")
                lines.append("    " + fail("_OUT_OF_RANGE", f"_range_detail({i}, {r(i)})"))
                values[field_name] = f"e{i}"
                continue
            if not sig.full_range:
                lines.append(f"if not {sig.raw_min} <= {r(i)} <= {sig.raw_max}:")
                lines.append("    " + fail("_OUT_OF_RANGE", f"_range_detail({i}, {r(i)})"))
            values[field_name] = r(i) if sig.identity else f"{r(i)} * {sig.scale!r} + {sig.offset!r}"
        # The frozen sample is built without its __init__, which goes through
        # object.__setattr__ once per field (about 2x slower); see builder_class().
        # _Plan refuses classes with a __post_init__.
        self.ns.update(_new=object.__new__, _C=self.cls, _SIDE=self.side)
        value = {name: "_SIDE" if name == "side" else values[name] for name in self.order}
        builder = builder_class(self.cls)
        if builder is not None:
            self.ns["_B"] = builder
            make = ["o = _new(_B)", *(f"o.{n} = {v}" for n, v in value.items()), "o.__class__ = _C"]
        else:
            make = ["o = _new(_C)"]
            for k, name in enumerate(self.order):
                self.ns[f"_set{k}"] = getattr(self.cls, name).__set__
                make.append(f"_set{k}(o, {value[name]})")
        self.ns["_crc_detail"] = lambda got, want: (
            f"{lay.name}: CRC error: frame carries {got:#04x}, data ID {lay.data_id:#05x} and "
            f"payload give {want:#04x}")
        self.ns["_range_detail"] = lambda i, raw: (
            f"{lay.name}: {sigs[i].name} = {sigs[i].to_physical(raw):g} out of range "
            f"{range_text(sigs[i])} (raw {raw})")
        return lines, make


def _define(head: str, body: list[str], ns: dict[str, Any]) -> Callable[..., Any]:
    """Compile ``def <head>`` with ``body``; the function keeps its source as ``.source``."""
    source = head + "\n" + "".join(f"    {ln}\n" for ln in body)
    fn = build(source, ns, head[4:head.index("(")])
    fn.source = source  # type: ignore[attr-defined]
    return fn


def compile_receiver(layout: MessageLayout, binding: Binding, side: int | None, *,
                     row: list[int], state: list[int | None], max_delta: int) -> Callable[[bytes], Decoded]:
    """``receive(d) -> Decoded`` bound to a message's counts ``row`` and E2E ``state``
    ``[last accepted counter or NO_COUNTER, resynchronisation candidate or None]``."""
    plan = _Plan(layout, binding, side)
    name = layout.name

    def fail(status: RxStatus, detail: str) -> Decoded:
        row[status] += 1
        return Decoded(status, None, name, detail)

    def sequence_error(counter: int) -> Decoded | None:
        """Cold path of the counter check: None accepts the frame (resynchronised)."""
        last, candidate = state
        if counter == last or counter == candidate:
            return fail(RxStatus.REPEATED, f"{name}: alive counter {counter} repeated")
        if candidate is not None and 0 < (counter - candidate) & _COUNTER_MASK <= max_delta:
            return None
        state[1] = counter
        return fail(RxStatus.WRONG_SEQUENCE, f"{name}: alive counter jumped from {last} to "
                                             f"{counter} (more than MaxDelta {max_delta})")

    plan.ns.update(
        _fail=fail, _sequence_error=sequence_error, _row=row, _st=state, _NAME=name,
        _Decoded=Decoded, _tuple_new=tuple.__new__, _OK=RxStatus.OK,
        _CRC_ERROR=RxStatus.CRC_ERROR, _OUT_OF_RANGE=RxStatus.OUT_OF_RANGE,
        _WRONG_LENGTH=RxStatus.WRONG_LENGTH, _REPEATED=RxStatus.REPEATED,
        _len_detail=lambda n: f"{name}: {n} data bytes, the DBC says {layout.length}")
    checks, make = plan.decode_lines(lambda status, detail: f"return _fail({status}, {detail})", False,
                                     "return _fail(_WRONG_LENGTH, _len_detail(len(d)))")
    body = checks
    if layout.counter is not None:
        n = plan.r(layout.counter)
        plan.ns["_SEQ"] = sequence_table(max_delta)
        body += [
            f"if _SEQ[_st[0]][{n}] is not _OK:",
            f"    rejected = _sequence_error({n})",
            "    if rejected is not None:",
            "        return rejected",
            f"_st[0] = {n}",
            "_st[1] = None",
        ]
    body += make
    body += ["_row[0] += 1", "return _tuple_new(_Decoded, (_OK, o, _NAME, ''))"]
    return _define("def receive(d):", body, plan.ns)


def compile_unchecked(layout: MessageLayout, binding: Binding, side: int | None) -> Callable[..., Any]:
    """``unchecked(d, check_crc) -> (RxStatus, sample or detail)``; d of the right length."""
    plan = _Plan(layout, binding, side)
    plan.ns.update(_OK=RxStatus.OK, _CRC_ERROR=RxStatus.CRC_ERROR, _OUT_OF_RANGE=RxStatus.OUT_OF_RANGE)
    checks, make = plan.decode_lines(lambda status, detail: f"return {status}, {detail}", True)
    body = checks + make + ["return _OK, o"]
    return _define("def unchecked(d, check_crc):", body, plan.ns)


def compile_encoder(layout: MessageLayout, binding: Binding, side: int | None) -> Callable[..., Frame]:
    """``encode(s, n) -> Frame`` with alive counter ``n`` (ignored when unprotected)."""
    plan = _Plan(layout, binding, side)
    sigs, r = layout.signals, plan.r
    plan.ns.update(
        _Frame=Frame, _tuple_new=tuple.__new__, _ID=layout.frame_id, _BYTE=_BYTE,
        _range_error=lambda i, v: ProtocolError(
            f"{layout.name}: {sigs[i].name} = {v!r} out of range {range_text(sigs[i])}"))
    body = []
    for field_name, (i, enum) in plan.by_field.items():
        sig = sigs[i]
        body.append(f"{r(i)} = s.{field_name}")
        if enum is not None:
            plan.ns[f"_E{i}"] = frozenset(m.value for m in enum)
            body.append(f"if {r(i)} not in _E{i} or type({r(i)}) is float:")
            body.append(f"    raise _range_error({i}, {r(i)})")
            continue
        # the comparison is False for NaN, so NaN is out of range too
        body.append(f"if not {sig.minimum!r} <= {r(i)} <= {sig.maximum!r}:")
        body.append(f"    raise _range_error({i}, {r(i)})")
        if sig.identity:
            body.append(f"{r(i)} = round({r(i)})")   # cantools IdentityConversion
        else:
            body.append(f"{r(i)} = round(({r(i)} - {sig.offset!r}) / {sig.scale!r})")
    if layout.protected:
        body.append(f"{r(layout.counter)} = n")
        skip = next(k for k, ch in enumerate(layout.chunks) if layout.crc in ch.members)
        begin, end = (1, layout.length) if layout.crc_byte == 0 else (0, layout.length - 1)
        plan.ns["_pack"] = struct.Struct(struct_format(layout.chunks, sigs, begin, end, skip=skip)).pack
        body.append(f"b = _pack({', '.join(pack_args(layout.chunks, sigs, r, skip=skip))})")
        body += plan.crc_lines("b", 0)
        data = "_BYTE[x] + b" if layout.crc_byte == 0 else "b + _BYTE[x]"
    else:
        plan.ns["_pack"] = struct.Struct(struct_format(layout.chunks, sigs, 0, layout.length)).pack
        data = f"_pack({', '.join(pack_args(layout.chunks, sigs, r))})"
    body.append(f"return _tuple_new(_Frame, (_ID, {data}))")
    return _define("def encode(s, n):", body, plan.ns)
