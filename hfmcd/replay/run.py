"""``hfmcd replay``: a record's ticks through the core again, checked or changed.

:func:`run_replay` reads the record (:class:`~hfmcd.replay.source.ReplaySource`), steps
the core on every tick (:class:`~hfmcd.replay.engine.Replayer`), compares each replayed
`/command`, `/state` and `/safety` with the recorded one (:mod:`hfmcd.replay.compare`),
keeps the statistics of both runs (:mod:`hfmcd.replay.stats`) and, with ``out``, writes
the replayed run (:mod:`hfmcd.replay.output`).

A tick's comparison is settled when the next tick arrives: the last tick of a file cut off
by a crash may have lost the end of its batch, which is then reported, not counted as a
difference. With ``check`` the run stops at the first failure: an output that differs, a
tick missing from the record (the core's state after it is unknown), a record that does
not start at tick 0 (a later file of a rotated run), or a parameter change recorded after
its tick had been stepped.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from hfmcd.params.mapping import core_config
from hfmcd.record import channels as ch
from hfmcd.record.fingerprint import compare_fingerprints, core_fingerprint
from hfmcd.replay.compare import Mismatch, compare_message
from hfmcd.replay.engine import Replayer, apply_overrides, encode
from hfmcd.replay.output import ReplayOutput
from hfmcd.replay.prefetch import PrefetchSource
from hfmcd.replay.progress import Progress
from hfmcd.replay.source import Gap, ParamChange, RecordedTick, ReplaySource
from hfmcd.replay.stats import RunStats, comparison, summary_lines


PREFETCH_MIN_BYTES = 4 << 20    # about 15 s of a 500 Hz record


@dataclass
class ReplayResult:
    """What a replay found. ``ok`` is False when a check was asked for and failed."""

    path: str
    period_s: float
    checked: bool
    ticks: int = 0
    first_tick: int | None = None
    last_tick: int | None = None
    elapsed_s: float = 0.0
    failure: str | None = None           # why the check failed (first difference, gap, ...)
    first_difference: Mismatch | None = None
    differing_ticks: int = 0
    notes: list[str] = field(default_factory=list)
    overrides: dict[str, Any] = field(default_factory=dict)
    overridden_from: dict[str, Any] = field(default_factory=dict)
    applied: list[ParamChange] = field(default_factory=list)
    ignored: list[ParamChange] = field(default_factory=list)
    truncated: bool = False
    fingerprint: str | None = None       # why bit-exactness is not expected (core fingerprints differ)
    fingerprint_matches: bool | None = None   # None: the record has none, or overrides change the core
    out_path: str | None = None
    recorded: RunStats | None = None
    replayed: RunStats | None = None

    @property
    def ok(self) -> bool:
        return not self.checked or self.failure is None

    @property
    def real_time_factor(self) -> float:
        return self.ticks * self.period_s / self.elapsed_s if self.elapsed_s > 0 else 0.0

    def text(self) -> str:
        span = self.ticks * self.period_s
        first = "" if self.first_tick in (None, 0) else f", from tick {self.first_tick}"
        lines = [f"replay of {self.path}: {self.ticks} ticks ({span:.1f} s at {1 / self.period_s:g} Hz{first}) "
                 f"in {self.elapsed_s:.1f} s, {self.real_time_factor:.1f}x real time"]
        if self.overrides:
            sets = ", ".join(f"{k} = {v!r} (recorded {self.overridden_from[k]!r})" for k, v in self.overrides.items())
            lines.append(f"parameters: the record's, with {sets}")
        if self.applied:
            lines.append(f"applied {len(self.applied)} recorded parameter change(s): "
                         + ", ".join(f"{k} = {v!r} from tick {c.tick}" for c in self.applied[:5]
                                     for k, v in c.values.items())
                         + (" …" if len(self.applied) > 5 else ""))
        if self.ignored:
            lines.append(f"not applied (overridden by --set): {len(self.ignored)} recorded change(s) of "
                         + ", ".join(sorted({k for c in self.ignored for k in c.values if k in self.overrides})))
        lines += self.notes
        if self.checked:
            lines.append(f"check FAILED: {self.failure}" if self.failure else
                         "check passed: every /command, /state and /safety equals the record bit for bit")
        elif self.first_difference is None:
            lines.append("outputs: identical to the record")
        else:
            lines.append(f"outputs: {self.differing_ticks} of {self.ticks} ticks differ from the record; "
                         f"first: {self.first_difference}")
        if self.recorded is not None and self.replayed is not None:
            if self.first_difference is None and not self.checked:
                lines += summary_lines(self.replayed)
            elif not self.checked:
                lines += comparison(self.recorded, self.replayed)
        if self.out_path:
            lines.append(f"written: {self.out_path}")
        return "\n".join(lines)


def _decoded(data: bytes | None) -> dict[str, Any] | None:
    if data is None:
        return None
    try:
        obj = json.loads(data)
    except ValueError:
        return None
    return obj if isinstance(obj, dict) else None


def run_replay(path: str | os.PathLike[str], *, overrides: Mapping[str, Any] | None = None,
               check: bool = False, out: str | os.PathLike[str] | None = None,
               progress: bool | None = False, prefetch: bool | None = None) -> ReplayResult:
    """Replay one record (module docstring). Raises RecordError for a file that is not a
    usable record, ParameterError for an override the schema or a block refuses.

    `progress`: a progress bar on stderr (None: when stderr is a terminal). `prefetch`:
    read the record in a second process while the core steps (:mod:`hfmcd.replay.prefetch`);
    None: when :func:`prefetch_pays`."""
    t0 = time.monotonic()
    if prefetch is None:
        prefetch = prefetch_pays(path)
    with (PrefetchSource(path) if prefetch else ReplaySource(path)) as src:
        params, sets = apply_overrides(src.params, overrides or {})
        rep = Replayer(src.params, sets)
        period = 1.0 / params["loop.rate_hz"]
        res = ReplayResult(src.path, period, check, overrides=sets,
                           overridden_from={k: src.params[k] for k in sets})
        if sets and core_config(params) == core_config(src.params):
            res.notes.append(f"{', '.join(sets)}: not used by the core (or unchanged), so the replay "
                             "is the record's")
        _fingerprint(res, src.metadata.get("core"), rep.core, sets)
        res.replayed = RunStats(period)
        recorded: RunStats | None = None    # kept apart from the first difference on
        writer = None
        if out is not None:
            writer = ReplayOutput(out, source_path=src.path, source_metadata=src.metadata,
                                  params=params, overrides=sets, core=rep.core)
        bar = Progress("replay", src.size_bytes, period, enabled=progress)   # None: on a terminal
        held: Mismatch | None = None       # the last tick's difference, not yet settled
        last: int | None = None
        try:
            for rec in src.ticks():
                if held is not None:
                    if _settle(res, held):
                        break
                    held = None
                failure = _continuity(res, rec, last)
                last = rec.tick
                if failure is not None and check:
                    res.failure = failure
                    break
                step = rep.step(rec)
                cmd, st, sf = encode(step.command), encode(step.state), encode(step.safety)
                held = (compare_message(rec.tick, ch.COMMAND, rec.command, cmd)
                        or compare_message(rec.tick, ch.STATE, rec.state, st)
                        or compare_message(rec.tick, ch.SAFETY, rec.safety, sf))
                if held is not None and recorded is None:
                    recorded = res.replayed.copy()     # the runs were the same up to here
                if recorded is not None:
                    recorded.add(_decoded(rec.command), _decoded(rec.state), _decoded(rec.safety))
                res.replayed.add(step.command, step.state, step.safety)
                if writer is not None:
                    writer.tick(rec.t_ns, rec.tick_json, rec.changes, cmd, st, sf)
                res.ticks += 1
                res.last_tick = rec.tick
                if res.first_tick is None:
                    res.first_tick = rec.tick
                if res.ticks % 512 == 0:
                    bar.update(src.position(), res.ticks)
            else:
                _finish(res, src, held)
            if writer is not None:
                writer.finish()
                res.out_path = writer.path
                writer = None
        finally:
            bar.close()
            if writer is not None:
                writer.abandon()
        res.applied, res.ignored = rep.applied, rep.ignored
        res.recorded = recorded if recorded is not None else res.replayed
    res.elapsed_s = time.monotonic() - t0
    return res


def prefetch_pays(path: str | os.PathLike[str]) -> bool:
    """Reading ahead in a second process pays only with a CPU to spare (it costs about a
    third more CPU time in all: pickling, the pipe) and a record long enough to repay the
    process's start: at least :data:`PREFETCH_MIN_BYTES`, two CPUs this process may use,
    and a load average that leaves one of them idle."""
    try:
        big = os.path.getsize(path) >= PREFETCH_MIN_BYTES
        cpus = len(os.sched_getaffinity(0))
        load = os.getloadavg()[0]
    except (OSError, AttributeError):
        return False                    # ReplaySource says what is wrong with the file
    return big and cpus >= 2 and load < cpus - 1.0


def _fingerprint(res: ReplayResult, recorded: Any, core: object, sets: Mapping[str, Any]) -> None:
    """Compare the record's core fingerprint with the core built here (docs/replay.md)."""
    if not isinstance(recorded, Mapping) or "coefficients" not in recorded:
        return                          # a record made before fingerprints: nothing to say
    here = core_fingerprint(core)
    if sets:                            # overrides change the coefficients on purpose: the code tells
        here = {**here, "coefficients": str(recorded["coefficients"])}
    why = compare_fingerprints(recorded, here)
    res.fingerprint_matches = why is None
    if why is not None:
        res.fingerprint = why
        res.notes.append(why)


def _continuity(res: ReplayResult, rec: RecordedTick, last: int | None) -> str | None:
    """Why the replay cannot be exact from `rec` on (noted in `res`), or None: the record
    does not start at tick 0, ticks are missing before it, or a parameter change for an
    earlier tick arrives with it."""
    failure = None
    if last is None and rec.tick != 0:
        res.notes.append(f"the record starts at tick {rec.tick}, not 0 (a later file of a rotated "
                         "record?): the core starts afresh there, so the replay is not exact")
        failure = f"tick {rec.tick}: the record does not start at tick 0"
    elif last is not None and rec.tick != last + 1:
        gap = Gap(last + 1, rec.tick - 1)
        res.notes.append(f"{gap} from the record: the replay is not exact after tick {last}")
        failure = f"tick {gap.first}: {gap} from the record (dropped or damaged)"
    late = [c for c in rec.changes if c.tick < rec.tick]
    if late and failure is None:
        names = ", ".join(late[0].values)
        res.notes.append(f"the change of {names} for tick {late[0].tick} was recorded late and "
                         f"applied at tick {rec.tick}")
        failure = f"tick {late[0].tick}: parameter change of {names} recorded late"
    return failure


LAST_BITS_REL = 1e-9     # a float difference this small is rounding, not a changed input


def _last_bits(m: Mismatch) -> float | None:
    """The relative size of a float difference in the last bits, else None."""
    a, b = m.recorded, m.replayed
    if type(a) is float and type(b) is float and math.isfinite(a) and math.isfinite(b):
        rel = abs(a - b) / max(abs(a), abs(b), 1e-300)
        if rel <= LAST_BITS_REL:
            return rel
    return None


def _settle(res: ReplayResult, mismatch: Mismatch) -> bool:
    """Count a settled difference; True when the check must stop here."""
    res.differing_ticks += 1
    if res.first_difference is None:
        res.first_difference = mismatch
        rel = _last_bits(mismatch)
        if rel is not None and not res.overrides and res.fingerprint is None:
            if res.fingerprint_matches:
                res.notes.append(
                    f"the first difference is in the last bits (relative {rel:.1g}), yet the record's "
                    "core was built to the same coefficients from the same code as here: not a "
                    "machine's rounding")
            else:
                res.notes.append(
                    f"the first difference is in the last bits (relative {rel:.1g}): the mark of a record "
                    "made where the numerical libraries round differently (numpy/scipy and BLAS/LAPACK, "
                    "which discretise the core's blocks at start-up, pick code paths by CPU features); "
                    "replay is bit for bit on a machine that computes the same block coefficients")
    if res.checked:
        res.failure = (str(mismatch) if res.fingerprint is None else
                       f"{res.fingerprint}; first difference: {mismatch}")
        return True
    return False


def _finish(res: ReplayResult, src: ReplaySource | PrefetchSource, held: Mismatch | None) -> None:
    """After the last tick: the file's damage, and the last tick's comparison."""
    res.truncated = src.truncated
    if src.truncated:
        lost = f"{src.lost_bytes} bytes" + (f", {src.lost_chunks} chunk(s)" if src.lost_chunks else "")
        res.notes.append(f"the record is truncated (a crash or power loss): replayed up to tick "
                         f"{res.last_tick}, the end of its last complete chunk; lost {lost}")
        if held is not None:
            res.notes.append(f"tick {held.tick}: its batch is cut off, not compared")
            held = None
    elif src.damage:
        res.notes.append(f"the record is damaged: {src.damage}")
    if held is not None:
        _settle(res, held)
