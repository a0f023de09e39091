"""E2E receive bookkeeping: per-message counts of every receive status.

The check itself (CRC, then range, then the alive counter) lives in the codec's hot path;
its rules are written out in :meth:`hfmcd.protocol.Codec.decode`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from hfmcd.types import RxStatus

COUNTER_MODULO = 16     # 4-bit alive counter
DEFAULT_MAX_DELTA = 2   # counter may advance by 1..MaxDelta: one lost frame tolerated


class RxCounters:
    """How many frames of each message were received with each :class:`RxStatus`.

    Frames with an identifier not in the DBC are counted per identifier under
    :attr:`unknown_ids` (and in :meth:`total` of ``UNKNOWN_ID``).
    """

    __slots__ = ("_names", "_index", "table", "unknown")

    def __init__(self, names: Sequence[str]) -> None:
        self._names = tuple(names)
        self._index = {n: i for i, n in enumerate(self._names)}
        # table[message index][status] — written directly by the codec's hot path
        self.table: list[list[int]] = [[0] * len(RxStatus) for _ in self._names]
        self.unknown: dict[int, int] = {}

    def count(self, name: str, status: RxStatus) -> int:
        """Frames of message ``name`` received with ``status``."""
        try:
            return self.table[self._index[name]][status]
        except KeyError:
            raise KeyError(f"no message {name!r} in the DBC") from None

    def total(self, status: RxStatus) -> int:
        """Frames of all messages received with ``status``."""
        if status == RxStatus.UNKNOWN_ID:
            return sum(self.unknown.values())
        return sum(row[status] for row in self.table)

    def rejected(self, name: str) -> int:
        """Frames of message ``name`` not delivered (every status but OK)."""
        row = self.table[self._index[name]]
        return sum(row) - row[RxStatus.OK]

    @property
    def unknown_ids(self) -> Mapping[int, int]:
        return dict(self.unknown)

    def as_dict(self) -> dict[str, dict[str, int]]:
        """Snapshot ``{message: {status name: count}}`` with zero counts left out; unknown
        identifiers appear as ``{"UNKNOWN_ID": {"0x123": n}}``."""
        out = {n: {RxStatus(s).name: c for s, c in enumerate(row) if c}
               for n, row in zip(self._names, self.table)}
        out = {n: d for n, d in out.items() if d}
        if self.unknown:
            out[RxStatus.UNKNOWN_ID.name] = {f"0x{i:03X}": c for i, c in sorted(self.unknown.items())}
        return out

    def clear(self) -> None:
        for row in self.table:
            row[:] = [0] * len(row)
        self.unknown.clear()
