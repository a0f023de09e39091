"""Shared harness of the replay and log-tool tests (no tests of its own).

* :func:`make_record` runs the daemon on the simulated chair (virtual bus, simulated clock,
  as fast as the CPU allows) with recording on and returns the finished record's path;
* :func:`rewrite` copies a record message by message through a transform (to flip one
  input, drop a tick's batch, insert a `/params` entry), keeping its metadata;
* :func:`cut` writes the first bytes of a file (a crash or power loss mid-write);
* :func:`hfmcd` runs ``hfmcd ARGV`` in-process with the offline tools registered and
  returns (exit status, stdout, stderr);
* :func:`slope_scenario` is a rider climbing a 1:20 ramp with the daemon armed on it.
"""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hfmcd.cli import main as cli_main
from hfmcd.params.schema import ParamSet
from hfmcd.params.tunables import TUNABLES
from hfmcd.record import open_record
from hfmcd.record.mcapfile import McapFile
from hfmcd.runtime.daemon import DaemonOptions, Session
from hfmcd.sim.rider import PushStrokes
from hfmcd.sim.scenarios import Course, Scenario, Segment
from hfmcd.types import AssistMode

OFFLINE_TOOLS = {"replay": "hfmcd.cli.replay", "play": "hfmcd.cli.play", "log": "hfmcd.cli.log",
                 "design": "hfmcd.cli.design"}

# The rim-against-observer interlock trips on entering a slope with the present estimator
# (reported to the lead); the slope record lifts its limit to its maximum so that the daemon
# stays armed on the ramp, which is what the what-if replay needs.
SLOPE_PARAMS = {"safety.rim_disagree_nm": 100.0}


def slope_scenario(duration_s: float = 10.0) -> Scenario:
    """1.5 m level, then a 1:20 ramp: strokes of 14 N·m from 1.5 s (after arming at 1 s) to
    7 s, then hands off: the chair slows and the forward attenuation holds it against
    gravity (fig. 4.9)."""
    return Scenario("replay-uphill", duration_s,
                    Course((Segment(1.5), Segment(60.0, along_slope_rad=0.05), Segment(50.0))),
                    PushStrokes(peak_nm=14.0, push_s=0.5, recovery_s=0.45, start_s=1.5, stop_s=7.0,
                                lean_rad=-0.08, base_lean_rad=-0.12), seed=7)


def make_record(directory: Path, scenario: str | Scenario = "tour", *, duration_s: float | None = None,
                params: ParamSet | None = None, mode: AssistMode | None = None,
                during: Callable[[Session], None] | None = None) -> Path:
    """Run a simulated daemon with recording into `directory`; the record's path.

    `during(session)`, if given, is called before every period (to make run-time changes).
    """
    directory.mkdir(parents=True, exist_ok=True)
    opt = DaemonOptions(params=params or TUNABLES.defaults(), record_dir=str(directory),
                        sim_scenario=scenario, duration_s=duration_s, mode=mode, shutdown_max_s=0.5)
    session = Session(opt)
    try:
        if during is None:
            session.run()
        else:
            end = round((duration_s or session.duration_s) * session.rate_hz)
            while session.loop.tick < end:
                during(session)
                session.step()
            session.shutdown()
    finally:
        summary = session.close()
    assert summary.record_path and summary.record_dropped == 0, summary.text()
    return Path(summary.record_path)


def metadata_of(path: Path) -> dict[str, dict[str, str]]:
    """The first metadata record of each name (what a replay starts from)."""
    out: dict[str, dict[str, str]] = {}
    with open_record(path) as r:
        for name, data in r.metadata_records():
            if name != "record_end":
                out.setdefault(name, data)
    return out


Transform = Callable[[str, int, bytes], "list[tuple[str, int, bytes]] | None"]


def rewrite(src: Path, dst: Path, transform: Transform | None = None, *, chunk_size: int = 64 * 1024,
            metadata: dict[str, dict[str, str]] | None = None) -> Path:
    """Copy `src` to `dst`; ``transform(topic, t_ns, data)`` returns the messages to write
    in its place (None: the message unchanged, [] drops it); `metadata` replaces records
    of those names (None: leaves the record out)."""
    meta = {**metadata_of(src), **(metadata or {})}
    f = McapFile(dst, metadata={k: v for k, v in meta.items() if v is not None}, chunk_size=chunk_size)
    transform = transform or (lambda topic, t_ns, data: None)
    with open_record(src) as r:
        for topic, t_ns, data in r.raw_messages():
            out = transform(topic, t_ns, data)
            for t2, n2, d2 in ([(topic, t_ns, data)] if out is None else out):
                f.add(t2, n2, d2)
    f.finish()
    return dst


def edit_tick(tick: int, field: str, change: Callable[[Any], Any]) -> Transform:
    """A transform that re-encodes `/tick` `tick` with ``field = change(field)``."""
    def transform(topic: str, t_ns: int, data: bytes) -> list[tuple[str, int, bytes]] | None:
        if topic != "/tick":
            return None
        obj = json.loads(data)
        if obj["tick"] != tick:
            return None
        obj[field] = change(obj[field])
        return [(topic, t_ns, json.dumps(obj, separators=(",", ":")).encode())]
    return transform


def cut(src: Path, dst: Path, size: int) -> Path:
    dst.write_bytes(src.read_bytes()[:size])
    return dst


def hfmcd(*argv: str, monkeypatch: Any = None) -> tuple[int, str, str]:
    """``hfmcd ARGV`` in-process: (exit status, stdout, stderr)."""
    saved = dict(cli_main.SUBCOMMANDS)
    cli_main.SUBCOMMANDS.update(OFFLINE_TOOLS)
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli_main.main(list(argv))
            except SystemExit as exc:        # argparse: usage errors
                rc = int(exc.code or 0)
    finally:
        cli_main.SUBCOMMANDS.clear()
        cli_main.SUBCOMMANDS.update(saved)
    return rc, out.getvalue(), err.getvalue()


def assert_one_line_error(rc: int, err: str, *words: str) -> None:
    """A clear one-line error on stderr (no traceback) and a failing exit status."""
    assert rc != 0
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    for w in words:
        assert w in lines[0], (w, lines[0])
