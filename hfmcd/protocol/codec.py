"""The protocol codec: CAN frame <-> typed sample, with E2E protection.

The DBC is loaded once with cantools and every message compiled into generated ``struct``
code (:mod:`hfmcd.protocol.layout`, :mod:`hfmcd.protocol.fastpath`); cantools is not used
on the hot path but the compiled code agrees with it bit for bit (tests/unit/test_codec.py).

E2E (AUTOSAR E2E profile 1 in spirit), per protected message, checked in this order:

1. length: the frame's DLC must equal the DBC's (else WRONG_LENGTH);
2. CRC-8 SAE J1850 over the data ID (2 bytes LE) and the payload without the CRC byte
   (else CRC_ERROR);
3. every signal within its DBC range, VAL_ signals one of their choices (else OUT_OF_RANGE);
4. alive counter: with ``delta = (counter - last) mod 16``, delta 0 is REPEATED, delta in
   1..MaxDelta is OK, larger is WRONG_SEQUENCE. The first frame after :meth:`Codec.reset_rx`
   (or after start) is accepted. A frame rejected for any reason never updates the stored
   counter. To resynchronise after a longer gap (the sender rebooted, many frames lost), the
   counter of the last WRONG_SEQUENCE frame is kept as a candidate: the next frame that
   advances 1..MaxDelta from the candidate is accepted, so a gap costs exactly one rejected
   frame once the sender is steady again.

Only OK delivers a sample. Every status is counted per message (:attr:`Codec.counters`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from hfmcd.errors import ProtocolError
from hfmcd.protocol.dbcfile import DbcSource, parse_dbc, read_dbc
from hfmcd.protocol.e2e import COUNTER_MODULO, DEFAULT_MAX_DELTA, RxCounters
from hfmcd.protocol.fastpath import NO_COUNTER, compile_encoder, compile_receiver, compile_unchecked
from hfmcd.protocol.layout import MessageLayout, compile_message
from hfmcd.protocol.samples import BINDINGS, Binding, Decoded, Frame, Side
from hfmcd.types import RxStatus

_OK = RxStatus.OK
_UNKNOWN_ID = RxStatus.UNKNOWN_ID
_COUNTER_MASK = COUNTER_MODULO - 1


def _bind(layouts: dict[str, MessageLayout]) -> list[tuple[MessageLayout, Binding, int | None]]:
    """Pair every DBC message with its sample type; check the DBC against the bindings."""
    pairs = []
    for b in BINDINGS:
        sides: tuple[tuple[str, int | None], ...] = (
            tuple((f"{b.message}_{s.name}", s) for s in Side) if b.sided else ((b.message, None),))
        for name, side in sides:
            lay = layouts.get(name)
            if lay is None:
                raise ProtocolError(f"the DBC has no message {name} (for {b.sample_type.__name__})")
            bound = set()
            for f in b.fields:
                i = lay.signal_index(f"{name}_{f.suffix}")
                bound.add(i)
                sig = lay.signals[i]
                if f.enum is not None:
                    want = {m.value: m.name for m in f.enum}
                    if sig.choices != want:
                        raise ProtocolError(
                            f"{name}.{sig.name}: VAL_ {sig.choices} differ from "
                            f"{f.enum.__module__}.{f.enum.__name__} {want}")
            e2e = {lay.crc, lay.counter} - {None}
            extra = [s.name for i, s in enumerate(lay.signals) if i not in bound | e2e]
            if extra:
                raise ProtocolError(f"{name}: signals {extra} have no field in {b.sample_type.__name__}")
            pairs.append((lay, b, side))
    unbound = set(layouts) - {lay.name for lay, _, _ in pairs}
    if unbound:
        raise ProtocolError(f"the DBC has messages the codec does not know: {sorted(unbound)}")
    return pairs


class Codec:
    """Frames <-> samples for one DBC, with this instance's E2E transmit and receive state.

    Create with :meth:`load` (a file, or the packaged DBC) or :meth:`from_text`.
    Not thread-safe: give each thread (the loop, a tool) its own Codec.
    """

    def __init__(self, source: DbcSource, max_delta: int = DEFAULT_MAX_DELTA) -> None:
        if not isinstance(max_delta, int) or not 1 <= max_delta < COUNTER_MODULO - 1:
            raise ProtocolError(f"max_delta = {max_delta!r}: must be an integer in [1, {COUNTER_MODULO - 2}]")
        self._source = source
        self._max_delta = max_delta
        layouts: dict[str, MessageLayout] = {}
        for msg in source.database.messages:
            lay = compile_message(msg)
            if lay.cycle_time_ms is None:
                raise ProtocolError(f"{source.origin}: {lay.name} has no GenMsgCycleTime attribute")
            layouts[lay.name] = lay
        pairs = _bind(layouts)
        pairs.sort(key=lambda p: p[0].frame_id)
        self._layouts = {lay.name: lay for lay, _, _ in pairs}
        self._names: tuple[str, ...] = tuple(lay.name for lay, _, _ in pairs)
        self._index = {lay.frame_id: k for k, (lay, _, _) in enumerate(pairs)}
        if len(self._index) != len(pairs):
            raise ProtocolError(f"{source.origin}: two messages share a frame id")
        self._rx = RxCounters(self._names)
        # E2E receive state per message: [last accepted counter, resync candidate]
        self._state: list[list[int | None]] = [[NO_COUNTER, None] for _ in pairs]
        self._receivers = {
            lay.frame_id: compile_receiver(lay, b, side, row=self._rx.table[k],
                                           state=self._state[k], max_delta=max_delta)
            for k, (lay, b, side) in enumerate(pairs)}
        self._unchecked = {lay.frame_id: (compile_unchecked(lay, b, side), lay)
                           for lay, b, side in pairs}
        self._encoders_by_type: dict[type, Any] = {}
        self._sources: dict[str, str] = {}
        for k, (lay, b, side) in enumerate(pairs):
            entry = (compile_encoder(lay, b, side), k)
            self._sources[lay.name] = "\n".join(
                (lay.source, self._receivers[lay.frame_id].source, entry[0].source))
            if side is None:
                self._encoders_by_type[b.sample_type] = entry
            else:
                self._encoders_by_type.setdefault(b.sample_type, [None, None])[side] = entry
        self._tx = [0] * len(pairs)
        self._fields = {
            lay.name: tuple((f.field, f"{lay.name}_{f.suffix}") for f in b.fields)
            for lay, b, _ in pairs}

    # ------------------------------------------------------------------ construction
    @classmethod
    def load(cls, path: str | Path | None = None, max_delta: int = DEFAULT_MAX_DELTA) -> Codec:
        """Load a DBC file (None: the DBC packaged with hfmcd) and compile it."""
        return cls(read_dbc(path), max_delta)

    @classmethod
    def from_text(cls, text: str, max_delta: int = DEFAULT_MAX_DELTA, origin: str = "<string>") -> Codec:
        return cls(parse_dbc(text, origin), max_delta)

    # ------------------------------------------------------------------ hot path
    def decode(self, arbitration_id: int, data: bytes) -> Decoded:
        """Decode and E2E-check one received frame; never raises on bad bytes.

        Returns ``Decoded(status, sample, name, detail)``; only ``RxStatus.OK`` carries a
        sample. Updates this instance's receive state and counters.
        """
        receive = self._receivers.get(arbitration_id)
        if receive is None:
            unknown = self._rx.unknown
            unknown[arbitration_id] = unknown.get(arbitration_id, 0) + 1
            return Decoded(_UNKNOWN_ID, None, None, f"unknown identifier 0x{arbitration_id:03X} ignored")
        return receive(data)

    def encode(self, sample: Any, *, counter: int | None = None) -> Frame:
        """Frame of a sample or command, with alive counter and CRC when protected.

        ``counter=None`` uses and advances this instance's counter for the message; an
        explicit counter (0..15, tests and fault injection) leaves it untouched.
        Raises ProtocolError naming signal, value and range for a value outside the DBC.
        """
        entry = self._encoders_by_type.get(type(sample))
        if entry is None:
            raise ProtocolError(f"cannot encode {type(sample).__name__}: not a sample of the protocol")
        if type(entry) is list:
            side = sample.side
            if side not in (0, 1):
                raise ProtocolError(f"{type(sample).__name__}: side = {side!r}: must be Side.L or Side.R")
            entry = entry[side]
        fn, k = entry
        if counter is None:
            n = self._tx[k]
            frame = self._call_encoder(fn, k, sample, n)
            self._tx[k] = (n + 1) & _COUNTER_MASK
            return frame
        if type(counter) is not int or not 0 <= counter <= _COUNTER_MASK:
            raise ProtocolError(f"{self._names[k]}: counter = {counter!r}: must be an integer in [0, 15]")
        return self._call_encoder(fn, k, sample, counter)

    def _call_encoder(self, fn: Callable[..., Frame], k: int, sample: Any, n: int) -> Frame:
        try:
            return fn(sample, n)
        except TypeError as exc:   # e.g. None or a string where a number belongs
            raise ProtocolError(f"{self._names[k]}: cannot encode {sample!r}: {exc}") from exc

    # ------------------------------------------------------------------ tools
    def decode_unchecked(self, arbitration_id: int, data: bytes, *, check_crc: bool = False) -> Any:
        """Sample of a frame without E2E counter state (tools, logs).

        Raises ProtocolError for an unknown identifier, a wrong length, a value out of
        range, or (with ``check_crc``) a CRC error.
        """
        entry = self._unchecked.get(arbitration_id)
        if entry is None:
            raise ProtocolError(f"unknown identifier 0x{arbitration_id:03X}")
        fn, lay = entry
        if len(data) != lay.length:
            raise ProtocolError(f"{lay.name}: {len(data)} data bytes, the DBC says {lay.length}")
        status, result = fn(data, check_crc)
        if status is not _OK:
            raise ProtocolError(result)
        return result

    def reset_rx(self, name: str | None = None) -> None:
        """Forget the receive counter state of one message (None: all), e.g. after the
        sending node rebooted or the link was down; its next frame is accepted as first."""
        ks = range(len(self._names)) if name is None else (self._names.index(self._known(name)),)
        for k in ks:
            self._state[k][:] = [NO_COUNTER, None]

    def _known(self, name: str) -> str:
        if name not in self._layouts:
            raise ProtocolError(f"no message {name!r} in the DBC")
        return name

    @property
    def max_delta(self) -> int:
        """MaxDelta of the alive counter check (fixed when the Codec is made)."""
        return self._max_delta

    @property
    def counters(self) -> RxCounters:
        """Receive counts per message and status (live object)."""
        return self._rx

    def rx_stats(self) -> dict[str, dict[str, int]]:
        """Snapshot of :attr:`counters` as plain dicts (non-zero counts only)."""
        return self._rx.as_dict()

    # ------------------------------------------------------------------ DBC facts
    @property
    def message_names(self) -> tuple[str, ...]:
        """Message names, in frame id (priority) order."""
        return self._names

    def message_id(self, name: str) -> int:
        return self._layouts[self._known(name)].frame_id

    def message_name(self, arbitration_id: int) -> str | None:
        k = self._index.get(arbitration_id)
        return None if k is None else self._names[k]

    def layout(self, name: str) -> MessageLayout:
        """Compiled layout of a message (signals, ranges, E2E roles, period, generated source)."""
        return self._layouts[self._known(name)]

    def generated_source(self, name: str) -> str:
        """The Python this Codec generated for a message (layout, receive, encode), to read."""
        return self._sources[self._known(name)]

    def fields_of(self, name: str) -> tuple[tuple[str, str], ...]:
        """(sample field, DBC signal) pairs of a message, E2E signals left out."""
        return self._fields[self._known(name)]

    @property
    def layouts(self) -> tuple[MessageLayout, ...]:
        return tuple(self._layouts[n] for n in self._names)

    def ids_sent_by(self, node: str) -> frozenset[int]:
        self._node(node)
        return frozenset(lay.frame_id for lay in self._layouts.values() if node in lay.senders)

    def ids_received_by(self, node: str) -> frozenset[int]:
        self._node(node)
        return frozenset(lay.frame_id for lay in self._layouts.values() if node in lay.receivers)

    def _node(self, node: str) -> None:
        nodes = {n.name for n in self.database.nodes}
        if node not in nodes:
            raise ProtocolError(f"no node {node!r} in the DBC (nodes: {', '.join(sorted(nodes))})")

    @property
    def database(self) -> Any:
        """The cantools database (for tools; the hot path does not use it)."""
        return self._source.database

    @property
    def dbc_origin(self) -> str:
        return self._source.origin

    @property
    def dbc_text(self) -> str:
        return self._source.text

    @property
    def dbc_sha256(self) -> str:
        return self._source.sha256
