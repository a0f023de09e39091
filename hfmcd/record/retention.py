"""Keeping the record directory within its budget: the oldest finished records go first.

At 500 Hz a chair records about 1.2 GB an hour; nothing else would ever delete it. The
writer keeps an inventory of the finished record files in its directory (``{prefix}-*.mcap``,
regular files only; anything else there is never touched) and deletes, oldest first:

* while the finished files and the file being written together exceed ``max_total_bytes``;
* every finished file last modified more than ``max_age_s`` ago (by the wall clock).

Never deleted: the file being written, and a file found on disk that changed in the last
:data:`BUSY_ELSEWHERE_S` (another writer, say a second daemon, may be writing it). "Oldest"
is the file's modification time, then its name. The check of the budget is arithmetic on
the inventory, cheap enough for every batch; the directory is listed again when a file is
opened and every :data:`RESCAN_INTERVAL_S`, so files added or removed by someone else are
seen; the age limit is applied then too. A deletion that fails is counted and reported,
never a fault of the recording.
"""

from __future__ import annotations

import os
import stat
from collections.abc import Callable
from dataclasses import dataclass

RESCAN_INTERVAL_S = 60.0
BUSY_ELSEWHERE_S = 60.0


@dataclass
class _Entry:
    size: int
    mtime: float
    ours: bool          # finished by this writer: known not to be written any more


class Retention:
    """The budget of one record directory (see the module docstring).

    `max_total_bytes` / `max_age_s`: None for no limit. `wall_clock`: seconds since the
    epoch, compared with the files' modification times. `log`: where a deletion is said.
    """

    def __init__(self, directory: str, prefix: str, max_total_bytes: int | None, max_age_s: float | None,
                 wall_clock: Callable[[], float], log: Callable[[str], None] = lambda _m: None) -> None:
        self.directory = directory
        self.prefix = prefix
        self.max_total_bytes = max_total_bytes
        self.max_age_s = max_age_s
        self._wall = wall_clock
        self._log = log
        self._files: dict[str, _Entry] = {}
        self._total = 0
        self.deleted = 0
        self.deleted_bytes = 0
        self.errors = 0
        self.last_error: str | None = None
        self._next_scan = float("-inf")

    @property
    def enabled(self) -> bool:
        return self.max_total_bytes is not None or self.max_age_s is not None

    @property
    def finished_bytes(self) -> int:
        """Bytes of the finished record files in the inventory."""
        return self._total

    def _is_record(self, name: str) -> bool:
        return name.startswith(self.prefix + "-") and name.endswith(".mcap")

    def scan(self, current: str | None, now: float) -> None:
        """List the directory again (`now`: the writer's monotonic clock, for the next scan)."""
        self._next_scan = now + RESCAN_INTERVAL_S
        try:
            entries = list(os.scandir(self.directory))
        except OSError as exc:
            self._error(f"cannot list {self.directory}: {exc.strerror or exc}")
            return
        found: dict[str, _Entry] = {}
        for e in entries:
            if not self._is_record(e.name) or e.path == current:
                continue
            try:
                st = e.stat(follow_symlinks=False)
            except OSError:
                continue        # gone meanwhile
            if stat.S_ISREG(st.st_mode):
                old = self._files.get(e.path)
                found[e.path] = _Entry(st.st_size, st.st_mtime, old is not None and old.ours)
        self._files = found
        self._total = sum(f.size for f in found.values())

    def add_finished(self, path: str, size: int) -> None:
        """A file this writer finished (or gave up on): from now on it may be deleted."""
        old = self._files.pop(path, None)
        if old is not None:
            self._total -= old.size
        self._files[path] = _Entry(size, self._wall(), True)
        self._total += size

    def enforce(self, current: str | None, current_bytes: int, now: float, *, rescan: bool = False) -> None:
        """Delete what is over the budget or too old; `current` is never deleted. The age
        limit is checked when the directory is listed (`rescan`, or every RESCAN_INTERVAL_S
        of `now`): a minute late at most, and no walk over every file for every batch."""
        if not self.enabled:
            return
        if rescan or now >= self._next_scan:
            self.scan(current, now)
            if self.max_age_s is not None:
                limit = self._wall() - self.max_age_s
                for path in [p for p, f in self._files.items() if f.mtime < limit]:
                    self._delete(path, "older than the record age limit")
        if self.max_total_bytes is not None and self._total + current_bytes > self.max_total_bytes:
            for path in self._oldest_first(current):
                if self._total + current_bytes <= self.max_total_bytes:
                    break
                self._delete(path, "over the record budget")

    def _oldest_first(self, current: str | None) -> list[str]:
        busy_since = self._wall() - BUSY_ELSEWHERE_S
        ok = [(f.mtime, p) for p, f in self._files.items()
              if p != current and (f.ours or f.mtime < busy_since)]
        return [p for _mtime, p in sorted(ok)]

    def _delete(self, path: str, why: str) -> None:
        entry = self._files.pop(path)
        self._total -= entry.size
        try:
            os.unlink(path)
        except FileNotFoundError:
            return              # someone else removed it: nothing to count
        except OSError as exc:
            self._error(f"cannot delete {path}: {exc.strerror or exc}")
            return
        self.deleted += 1
        self.deleted_bytes += entry.size
        self._log(f"deleted {path} ({entry.size} bytes, {why})")

    def _error(self, message: str) -> None:
        self.errors += 1
        if message != self.last_error:
            self._log(message)
        self.last_error = message

    def status(self) -> dict[str, object]:
        """For the writer's status: what was deleted and the last deletion error."""
        return {"deleted_files": self.deleted, "deleted_bytes": self.deleted_bytes,
                "retention_errors": self.errors, "retention_error": self.last_error,
                "finished_bytes": self._total}
