"""A record read back tick by tick for replay: the core's inputs and what it decided.

The loop writes one batch per period, in this order (hfmcd.runtime.loop): the frames
received and sent, then `/tick` (the core's input), `/command`, `/state`, and `/safety`
when the safety decision changed. So in file order every `/command`, `/state` and
`/safety` after `/tick` k and before `/tick` k+1 belongs to tick k; the recorder drops
whole batches, never part of one. A :class:`RecordedTick` is yielded once the next `/tick`
(or the end of the file) shows that its batch is complete.

`/params` entries are the parameter changes made at run time (hfmcd.runtime.service):
``{"tick", "changes": {name: {"old", "new"}}, "accepted", "restarted_estimation", "source",
"peer_uid", ...}``, ``tick`` being the first period stepped with the new values (the service
writes the entry after period ``tick - 1``'s batch); ``restarted_estimation`` says the
change began estimation and control afresh (a STANDBY change). An entry with
``"accepted": false`` (a refused write) changed nothing and is skipped. The single-change
form ``{"name", "value", "tick"}`` is read too. Each entry is handed out with the first
tick at or after its own.

What the source cannot give back is said, not hidden: ticks missing from `/tick` (a batch
the recorder dropped, a damaged chunk) show as a jump of the tick number (the replay
reports it, :class:`Gap`), and after the last tick :attr:`ReplaySource.truncated`,
:attr:`~ReplaySource.lost_chunks` and :attr:`~ReplaySource.damage` say whether the file
was cut off (replay then ends with the last complete chunk). Ticks that go backwards are
a RecordError.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

from hfmcd.errors import ParameterError, RecordError
from hfmcd.params.schema import ParamSet
from hfmcd.params.tunables import TUNABLES
from hfmcd.record import open_record, tick_input_from_dict
from hfmcd.record import channels as ch
from hfmcd.types import TickInput

REPLAY_TOPICS = (ch.TICK, ch.COMMAND, ch.STATE, ch.SAFETY, ch.PARAMS)


class ParamChange(NamedTuple):
    """One recorded run-time change: from tick ``tick`` on, ``values`` (name -> value) are
    in force; ``restarted`` says the daemon began estimation and control afresh with it."""

    tick: int
    values: dict[str, Any]
    restarted: bool
    t_ns: int
    raw: bytes          # the `/params` message as recorded (copied into --out files)


class RecordedTick(NamedTuple):
    """One period of a record: the core's input and the outputs recorded with it.

    ``command``, ``state`` and ``safety`` are the recorded JSON messages (None when the
    record has none for this tick; `/safety` is written only when the decision changes).
    ``changes`` are the parameter changes that take effect at this tick (one whose own
    ``tick`` is earlier was recorded late, after its tick had been stepped).
    """

    tick: int
    t_ns: int
    input: TickInput
    tick_json: bytes
    command: bytes | None
    state: bytes | None
    safety: bytes | None
    changes: tuple[ParamChange, ...]


@dataclass(frozen=True)
class Gap:
    """Ticks ``first``..``last`` (inclusive) are missing from `/tick`."""

    first: int
    last: int

    @property
    def count(self) -> int:
        return self.last - self.first + 1

    def __str__(self) -> str:
        if self.first == self.last:
            return f"tick {self.first} missing"
        return f"ticks {self.first}..{self.last} missing ({self.count})"


def param_change(data: Any, t_ns: int, raw: bytes) -> ParamChange | None:
    """The change of one `/params` message (None: a refused write, nothing changed);
    RecordError when it has no usable form."""
    if not isinstance(data, dict):
        raise RecordError(f"/params at t_ns {t_ns}: not a JSON object")
    if data.get("accepted", True) is False:
        return None
    tick = data.get("tick")
    if type(tick) is not int or tick < 0:
        raise RecordError(f"/params at t_ns {t_ns}: no valid 'tick' (the first period with the new value)")
    restarted = data.get("restarted_estimation") is True
    if "name" in data:
        if "value" not in data:
            raise RecordError(f"/params at t_ns {t_ns}: change of {data['name']!r} without a 'value'")
        return ParamChange(tick, {str(data["name"]): data["value"]}, restarted, t_ns, raw)
    changes = data.get("changes")
    if not isinstance(changes, dict):
        raise RecordError(f"/params at t_ns {t_ns}: neither 'changes' nor 'name'/'value'")
    values = {}
    for name, c in changes.items():
        if not isinstance(c, dict) or "new" not in c:
            raise RecordError(f"/params at t_ns {t_ns}: change of {name!r} without 'new'")
        values[str(name)] = c["new"]
    return ParamChange(tick, values, restarted, t_ns, raw)


def recorded_params(metadata_records: list[tuple[str, dict[str, str]]], path: str) -> ParamSet:
    """The parameter set the record was made with: its *first* ``params`` metadata record
    (a later one, appended after a run-time change, describes the file's end, not its
    start), validated by the schema (a RecordError names a value it refuses: a record of
    another version)."""
    for name, data in metadata_records:
        if name == "params":
            try:
                values = json.loads(data["json"])
            except (KeyError, ValueError) as exc:
                raise RecordError(f"{path}: the 'params' metadata is not JSON ({exc})") from None
            if not isinstance(values, dict):
                raise RecordError(f"{path}: the 'params' metadata is not a JSON object")
            try:
                return TUNABLES.defaults().with_changes(values)
            except ParameterError as exc:   # another version's schema: the record's problem
                raise RecordError(f"{path}: the record's parameters do not fit this version of "
                                  f"hfmcd: {exc}") from None
    raise RecordError(f"{path}: no 'params' metadata: not a record of the hfmcd daemon")


class ReplaySource:
    """Reads one record for replay. Raises RecordError for a file that is not a record.

    Attributes known at once: ``path``, ``params`` (the ParamSet the record started
    with), ``metadata`` (name -> first record of that name), ``size_bytes``. After
    :meth:`ticks` has run to its end: ``truncated``, ``lost_chunks``, ``lost_bytes``,
    ``damage``, ``ticks_read``.
    ``position()`` is how far into the file reading has got, in bytes (for progress).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise RecordError(f"{self.path}: cannot open: {exc.strerror or exc}") from None
        try:
            self.size_bytes = os.fstat(self._file.fileno()).st_size
            self._reader = open_record(self._file)   # its messages name self.path
            records = self._reader.metadata_records()
            self.metadata: dict[str, dict[str, str]] = {}
            for name, data in records:
                self.metadata.setdefault(name, data)
            self.params = recorded_params(records, self.path)
        except BaseException:
            self._file.close()
            raise
        self.ticks_read = 0
        self._last_tick: int | None = None

    # damage, after a full pass ---------------------------------------------------------
    @property
    def truncated(self) -> bool:
        return self._reader.truncated

    @property
    def lost_chunks(self) -> int:
        return self._reader.lost_chunks

    @property
    def lost_bytes(self) -> int:
        return self._reader.lost_bytes

    @property
    def damage(self) -> str | None:
        return self._reader.damage

    def position(self) -> int:
        try:
            return self._file.tell()
        except (OSError, ValueError):
            return 0

    # the ticks -------------------------------------------------------------------------
    def ticks(self) -> Iterator[RecordedTick]:
        """Every complete tick of the record in order (see the module docstring)."""
        pending: list[ParamChange] = []       # recorded, not yet in force
        cur: list[Any] | None = None          # [tick, t_ns, input, json, command, state, safety]
        for topic, t_ns, data in self._reader.raw_messages(REPLAY_TOPICS):
            if topic == ch.TICK:
                if cur is not None:
                    yield self._finish(cur, pending)
                cur = self._start(t_ns, data)
            elif topic == ch.PARAMS:
                try:
                    decoded = json.loads(data)
                except ValueError:
                    raise RecordError(f"{self.path}: /params at t_ns {t_ns} is not JSON") from None
                change = param_change(decoded, t_ns, data)
                if change is not None:
                    pending.append(change)
            elif cur is not None:
                slot = 4 if topic == ch.COMMAND else 5 if topic == ch.STATE else 6
                if cur[slot] is None:
                    cur[slot] = data
        if cur is not None:
            yield self._finish(cur, pending)
        if self.ticks_read == 0:
            raise RecordError(f"{self.path}: no /tick messages: nothing to replay"
                              + (f" ({self.damage})" if self.damage else ""))

    def _start(self, t_ns: int, data: bytes) -> list[Any]:
        try:
            ti = tick_input_from_dict(json.loads(data))
        except (ValueError, TypeError) as exc:
            raise RecordError(f"{self.path}: /tick at t_ns {t_ns} cannot be read: {exc}") from None
        if self._last_tick is not None and ti.tick <= self._last_tick:
            raise RecordError(f"{self.path}: /tick {ti.tick} follows tick {self._last_tick}: "
                              "ticks out of order")
        self._last_tick = ti.tick
        return [ti.tick, t_ns, ti, data, None, None, None]

    def _finish(self, cur: list[Any], pending: list[ParamChange]) -> RecordedTick:
        tick = cur[0]
        due: tuple[ParamChange, ...] = ()
        if pending:
            due = tuple(c for c in pending if c.tick <= tick)
            pending[:] = [c for c in pending if c.tick > tick]
        self.ticks_read += 1
        return RecordedTick(tick, cur[1], cur[2], cur[3], cur[4], cur[5], cur[6], due)

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> ReplaySource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
