"""The record a replay writes (``hfmcd replay --out NEW.mcap``).

The same channels and schemas as the daemon's records (:class:`hfmcd.record.McapFile`,
written directly, without the writer process: a replay has no loop to protect). It holds
the recorded `/tick` messages byte for byte and at their times, the replayed `/command`,
`/state` and `/safety` (written when the loop would have written them), and the `/params`
changes the replay applied. Metadata: the source's ``hfmcd``, ``dbc``, ``run`` and
``record`` records, ``params`` = the replay's starting set, ``core`` = the fingerprint of
the core that replayed it (:mod:`hfmcd.record.fingerprint`), and ``replay`` = the source
file, the overrides and the hfmcd version that replayed it. So the new file replays and
checks like any record: ``hfmcd replay --check NEW.mcap`` passes.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

from hfmcd import __version__
from hfmcd.errors import RecordError
from hfmcd.params.schema import ParamSet
from hfmcd.record import channels as ch
from hfmcd.record.config import KIB
from hfmcd.record.mcapfile import McapFile
from hfmcd.record.metadata import standard_metadata
from hfmcd.replay.source import ParamChange

CHUNK_BYTES = 256 * KIB      # bigger than the daemon's: nobody waits on a replay's chunks
_COPIED = ("hfmcd", "dbc", "run", "record")


class ReplayOutput:
    """One output file; every OSError becomes a RecordError naming the file."""

    def __init__(self, path: str | os.PathLike[str], *, source_path: str,
                 source_metadata: Mapping[str, Mapping[str, str]], params: ParamSet,
                 overrides: Mapping[str, Any], core: object | None = None) -> None:
        self.path = os.fspath(path)
        meta = {name: dict(source_metadata[name]) for name in _COPIED if name in source_metadata}
        new = standard_metadata(params=params.as_dict(), core=core)
        meta["params"] = new["params"]
        if "core" in new:
            meta["core"] = new["core"]
        meta["replay"] = {"source": os.path.abspath(source_path), "hfmcd": __version__,
                          "set": json.dumps(dict(overrides), sort_keys=True)}
        try:
            self._file = McapFile(self.path, metadata=meta, chunk_size=CHUNK_BYTES)
        except FileExistsError:
            raise RecordError(f"{self.path}: exists; a replay never overwrites a file") from None
        except OSError as exc:
            raise RecordError(f"{self.path}: cannot write: {exc.strerror or exc}") from None

    def _add(self, topic: str, t_ns: int, data: bytes) -> None:
        try:
            self._file.add(topic, t_ns, data)
        except OSError as exc:
            self.abandon()
            raise RecordError(f"{self.path}: cannot write: {exc.strerror or exc}") from None

    def tick(self, t_ns: int, tick_json: bytes, changes: tuple[ParamChange, ...], command: bytes,
             state: bytes, safety: bytes | None) -> None:
        """One replayed tick, in the loop's order."""
        for c in changes:
            self._add(ch.PARAMS, c.t_ns, c.raw)
        self._add(ch.TICK, t_ns, tick_json)
        self._add(ch.COMMAND, t_ns, command)
        self._add(ch.STATE, t_ns, state)
        if safety is not None:
            self._add(ch.SAFETY, t_ns, safety)

    def finish(self) -> int:
        """Summary and footer; returns the file's size in bytes."""
        try:
            return self._file.finish({"written": str(self._file.messages), "replay": "true"})
        except OSError as exc:
            self.abandon()
            raise RecordError(f"{self.path}: cannot write: {exc.strerror or exc}") from None

    def abandon(self) -> None:
        self._file.abandon()
