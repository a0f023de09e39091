"""``hfmcd log info``: what a record holds, in one pass.

Channels and message counts, the time span, the record's metadata (version, scenario, the
parameters that differ from the defaults), every safety transition with its reason, the
gaps — ticks missing from `/tick` (batches the recorder dropped, or a damaged chunk) and
silences on `/can/rx` longer than :data:`RX_GAP_PERIODS` control periods — and whether the
file is complete, cut off (and how much was lost) or damaged.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

from hfmcd.errors import HfmcdError
from hfmcd.params.tunables import TUNABLES
from hfmcd.record import open_record
from hfmcd.record import channels as ch
from hfmcd.replay.source import Gap, recorded_params

RX_GAP_PERIODS = 3          # a silence on /can/rx longer than this many periods is a gap
MAX_LISTED = 10
_TICK_PREFIX = b'{"tick":'


def tick_number(data: bytes) -> int:
    """The tick of a `/tick` message; its JSON starts with ``{"tick":N,`` (the field order
    of TickInput), read without decoding the rest. ValueError if it does not parse."""
    if data.startswith(_TICK_PREFIX):
        end = data.find(b",", len(_TICK_PREFIX))
        if end > 0:
            return int(data[len(_TICK_PREFIX):end])
    tick = json.loads(data)["tick"]
    if type(tick) is not int:
        raise ValueError(f"tick {tick!r} is not an integer")
    return tick


@dataclass
class RxGap:
    after_t_ns: int         # last frame before the silence
    length_ns: int


@dataclass
class LogInfo:
    path: str
    size_bytes: int
    counts: dict[str, int] = field(default_factory=dict)
    first_t_ns: int | None = None
    last_t_ns: int | None = None
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    param_diffs: dict[str, tuple[Any, Any]] = field(default_factory=dict)
    period_s: float | None = None
    ticks: int = 0
    first_tick: int | None = None
    last_tick: int | None = None
    tick_gaps: list[Gap] = field(default_factory=list)
    bad_ticks: int = 0
    rx_gaps: list[RxGap] = field(default_factory=list)
    rx_gap_count: int = 0
    longest_rx_gap_ns: int = 0
    safety: list[dict[str, Any]] = field(default_factory=list)
    param_changes: list[dict[str, Any]] = field(default_factory=list)
    complete: bool = False
    truncated: bool = False
    lost_bytes: int = 0
    lost_chunks: int = 0
    damage: str | None = None

    def rel_s(self, t_ns: int) -> float:
        return (t_ns - (self.first_t_ns or 0)) * 1e-9

    def text(self) -> str:
        out = [f"{self.path}: {self.size_bytes / 1e6:.1f} MB"]
        if self.truncated:
            out.append(f"TRUNCATED (no intact footer: a crash or power loss): {self.lost_bytes} bytes lost"
                       + (f", {self.lost_chunks} chunk(s)" if self.lost_chunks else "")
                       + (f"; {self.damage}" if self.damage else ""))
        elif self.damage:
            out.append(f"DAMAGED: {self.damage}")
        else:
            out.append("complete (footer intact)")
        h, run = self.metadata.get("hfmcd", {}), self.metadata.get("run", {})
        if h or run:
            bits = [f"hfmcd {h.get('version', '?')}"] + [f"{k} {v}" for k, v in run.items() if k != "version" and v]
            out.append(", ".join(bits))
        dbc = self.metadata.get("dbc")
        if dbc:
            out.append(f"DBC {dbc.get('name', '?')} sha256 {dbc.get('sha256', '?')[:16]}…")
        if "params" in self.metadata:
            if self.param_diffs:
                out.append(f"parameters: {len(self.param_diffs)} differ from the defaults:")
                out += [f"  {k} = {v!r} (default {d!r})" for k, (v, d) in sorted(self.param_diffs.items())]
            else:
                out.append("parameters: the defaults")
        if self.first_t_ns is None:
            out.append("no messages")
            return "\n".join(out)
        span = (self.last_t_ns - self.first_t_ns) * 1e-9
        out.append(f"duration: {span:.3f} s (log time {self.first_t_ns} .. {self.last_t_ns} ns)")
        if self.ticks:
            rate = f" at {1 / self.period_s:g} Hz" if self.period_s else ""
            out.append(f"ticks: {self.ticks} ({self.first_tick} .. {self.last_tick}){rate}")
        out.append("channels:")
        out += [f"  {topic:<10} {n:>9}" for topic, n in sorted(self.counts.items())]
        out.append(f"safety: {sum(1 for s in self.safety if s.get('transition'))} transitions "
                   f"({len(self.safety)} /safety messages)")
        for s in self.safety:
            if s.get("transition"):
                out.append(f"  {self.rel_s(s['t_ns']):9.3f} s  tick {s.get('tick', '?'):>7}  "
                           f"{s.get('state', '?')}: {s.get('reason', '')}")
        for c in self.param_changes:
            out.append(f"  {self.rel_s(c['t_ns']):9.3f} s  parameter {c.get('name', c.get('changes', '?'))} "
                       f"= {c.get('value', '')!r} from tick {c.get('tick', '?')}")
        out.append(self._gap_text())
        return "\n".join(out)

    def _gap_text(self) -> str:
        lines = []
        if self.ticks:
            missing = sum(g.count for g in self.tick_gaps)
            if self.tick_gaps:
                lines.append(f"gaps in /tick: {len(self.tick_gaps)} ({missing} ticks missing)")
                lines += [f"  {g}" for g in self.tick_gaps[:MAX_LISTED]]
            else:
                lines.append("gaps in /tick: none")
            if self.bad_ticks:
                lines.append(f"  {self.bad_ticks} /tick messages unreadable")
        if self.counts.get(ch.CAN_RX):
            limit = f" longer than {RX_GAP_PERIODS} periods" if self.period_s else ""
            lines.append(f"gaps on /can/rx{limit}: {self.rx_gap_count}; longest silence "
                         f"{self.longest_rx_gap_ns / 1e6:.1f} ms")
            lines += [f"  {self.rel_s(g.after_t_ns):9.3f} s  {g.length_ns / 1e6:.1f} ms"
                      for g in self.rx_gaps[:MAX_LISTED]]
        return "\n".join(lines)


def _period_s(info: LogInfo, records: list[tuple[str, dict[str, str]]]) -> None:
    try:
        params = recorded_params(records, info.path)
    except HfmcdError:
        return          # not the daemon's record (e.g. a can_logger file): no parameters
    defaults = TUNABLES.defaults()
    info.param_diffs = {k: (v, defaults[k]) for k, v in params.items() if defaults[k] != v}
    info.period_s = 1.0 / params["loop.rate_hz"]


def log_info(path: str) -> LogInfo:
    """One pass over the record. RecordError if it is not an MCAP file at all."""
    with open_record(path) as r:
        info = LogInfo(path=r.path, size_bytes=_size(r.path))
        records = r.metadata_records()
        for name, data in records:
            info.metadata.setdefault(name, data)
        _period_s(info, records)
        gap_ns = None if info.period_s is None else round(RX_GAP_PERIODS * info.period_s * 1e9)
        last_rx = None
        for topic, t_ns, data in r.raw_messages():
            info.counts[topic] = info.counts.get(topic, 0) + 1
            if info.first_t_ns is None or t_ns < info.first_t_ns:
                info.first_t_ns = t_ns
            if info.last_t_ns is None or t_ns > info.last_t_ns:
                info.last_t_ns = t_ns
            if topic == ch.CAN_RX:
                if last_rx is not None:
                    d = t_ns - last_rx
                    info.longest_rx_gap_ns = max(info.longest_rx_gap_ns, d)
                    if gap_ns is not None and d > gap_ns:
                        info.rx_gap_count += 1
                        if len(info.rx_gaps) < MAX_LISTED:
                            info.rx_gaps.append(RxGap(last_rx, d))
                last_rx = t_ns
            elif topic == ch.TICK:
                _add_tick(info, data)
            elif topic in (ch.SAFETY, ch.PARAMS):
                try:
                    obj = json.loads(data)
                except ValueError:
                    continue
                if isinstance(obj, dict):
                    obj["t_ns"] = t_ns
                    (info.safety if topic == ch.SAFETY else info.param_changes).append(obj)
        info.complete, info.truncated = r.complete, r.truncated
        info.lost_bytes, info.lost_chunks, info.damage = r.lost_bytes, r.lost_chunks, r.damage
    return info


def _add_tick(info: LogInfo, data: bytes) -> None:
    try:
        tick = tick_number(data)
    except (ValueError, KeyError, TypeError):
        info.bad_ticks += 1
        return
    if info.last_tick is not None and tick > info.last_tick + 1:
        info.tick_gaps.append(Gap(info.last_tick + 1, tick - 1))
    if info.first_tick is None:
        info.first_tick = tick
    info.last_tick = tick if info.last_tick is None else max(info.last_tick, tick)
    info.ticks += 1


def _size(path: str) -> int:
    try:
        return os.stat(path).st_size
    except OSError:
        return 0


