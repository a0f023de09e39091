"""``hfmcd log export``: chosen fields of one channel as CSV, one row per message.

Columns: ``t_s`` (seconds since the record's first message), ``t_ns`` (the log time,
monotonic ns), then the fields asked for. A field is named by its path in the message,
nested objects joined with dots and array items indexed: ``velocity_m_s``,
``request.assist_mode``, ``valid[0]``. Without ``fields`` every field of the channel's
first message is exported. A message without a field leaves its cell empty; non-finite
floats are written ``NaN``, ``Infinity``, ``-Infinity`` (as recorded), booleans
``true``/``false``.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from typing import Any, TextIO

from hfmcd.errors import HfmcdError
from hfmcd.record import open_record


class ExportError(HfmcdError, ValueError):
    """A channel or field asked for is not in the record."""


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """``{"a": {"b": 1}, "v": [true, false]}`` -> ``{"a.b": 1, "v[0]": True, "v[1]": False}``."""
    out: dict[str, Any] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = obj
    return out


def in_window(rel_ns: int, start_s: float | None, end_s: float | None) -> bool:
    """`rel_ns` (ns since the first message) within [start_s, end_s] (either may be None);
    compared in integer ns, so that an end of 5.002 s includes the message at 5.002 s."""
    return ((start_s is None or rel_ns >= round(start_s * 1e9))
            and (end_s is None or rel_ns <= round(end_s * 1e9)))


def _cell(value: Any) -> Any:
    if value is True:
        return "true"
    if value is False:
        return "false"
    if value is None:
        return ""
    return value


def export_csv(path: str, channel: str, fields: Iterable[str] | None, out: TextIO, *,
               start_s: float | None = None, end_s: float | None = None) -> int:
    """Write the CSV to `out` in one pass; returns the number of rows. ExportError names
    a channel the record does not have or a field its messages do not have; RecordError if
    the file is not MCAP at all."""
    wanted = None if fields is None else list(fields)
    writer = csv.writer(out, lineterminator="\n")
    seen: set[str] = set()
    t0: int | None = None
    rows = 0
    header = False
    with open_record(path) as r:
        for topic, t_ns, data in r.raw_messages():
            if t0 is None:
                t0 = t_ns
            seen.add(topic)
            if topic != channel:
                continue
            try:
                flat = flatten(json.loads(data))
            except ValueError:
                continue          # not JSON (a damaged message): skipped
            if not header:
                wanted = list(flat) if wanted is None else wanted
                missing = [f for f in wanted if f not in flat]
                if missing:
                    raise ExportError(f"{path}: {channel} has no field(s) {', '.join(missing)} "
                                      f"(fields: {', '.join(flat)})")
                writer.writerow(["t_s", "t_ns", *wanted])
                header = True
            if not in_window(t_ns - t0, start_s, end_s):
                continue
            writer.writerow([f"{(t_ns - t0) * 1e-9:.6f}", t_ns, *(_cell(flat.get(f)) for f in wanted)])
            rows += 1
    if not header:
        have = ", ".join(sorted(seen)) or "none"
        raise ExportError(f"{path}: no {channel} messages (channels: {have})")
    return rows
