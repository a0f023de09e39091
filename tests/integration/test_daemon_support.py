"""Shared harness of the daemon's integration tests (no tests of its own).

A :class:`Drive` is one daemon :class:`~hfmcd.runtime.daemon.Session` against the simulated
chair on python-can's ``virtual`` bus with the simulated clock, driven period by period so
that a test can inject a fault between two periods; it keeps every TickOutput. After
:meth:`Drive.finish` (controlled stop, DISABLED, record closed) :class:`Record` reads the
MCAP file back: every check of what the daemon *did* is made on the record and on the frames
it sent, the way a reviewer of a field log would.

Timing convention of the fault tests: a fault injected into a node between period k−1 and
period k first shows in the answers to SYNC k, which the daemon reads in period k+1 (the
loop reads in period k what the nodes answered to the SYNC of period k−1). So "the first
period in which the fault is visible" of docs/safety.md is k+1 for node faults; a bus
error frame put on the bus between k−1 and k is read in period k.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hfmcd.core import TickOutput
from hfmcd.params.schema import ParamSet
from hfmcd.params.tunables import TUNABLES
from hfmcd.protocol import Codec, TorqueCommand
from hfmcd.record import open_record
from hfmcd.runtime.daemon import DaemonOptions, RunSummary, Session
from hfmcd.sim.scenarios import Course, Scenario, Segment
from hfmcd.types import AssistMode, MotorMode, SafetyState

CODEC = Codec.load()


def level(name: str, rider: Any, duration_s: float = 30.0, **kw: Any) -> Scenario:
    """A scenario on level ground (tests build their own riders)."""
    return Scenario(name, duration_s, Course((Segment(100.0),)), rider, **kw)


class Drive:
    """One daemon session on the simulated chair, stepped by the test."""

    def __init__(self, scenario: str | Scenario, record_dir: Path | str | None, *,
                 duration_s: float | None = None, params_: ParamSet | None = None,
                 mode: AssistMode | None = None, shutdown_max_s: float | None = None) -> None:
        opt = DaemonOptions(params=params_ or TUNABLES.defaults(), sim_scenario=scenario,
                            record_dir=None if record_dir is None else str(record_dir),
                            duration_s=duration_s, mode=mode)
        if shutdown_max_s is not None:
            opt.shutdown_max_s = shutdown_max_s
        self.session = Session(opt)
        self.loop = self.session.loop
        self.chair = self.session.chair
        self.period_s = self.session.period_ns * 1e-9
        self.outputs: list[TickOutput] = []
        self.summary: RunSummary | None = None
        self.port_stats: dict[str, Any] = {}
        # keep every period's output, the shutdown's included (Session.shutdown steps itself)
        session_step = self.session.step

        def step() -> TickOutput:
            out = session_step()
            self.outputs.append(out)
            return out

        self.session.step = step  # type: ignore[method-assign]

    # -- driving ---------------------------------------------------------------------------
    @property
    def tick(self) -> int:
        """The index of the next period."""
        return self.loop.tick

    def step(self) -> TickOutput:
        return self.session.step()

    def run_for(self, seconds: float) -> list[TickOutput]:
        n = round(seconds / self.period_s)
        return [self.step() for _ in range(n)]

    def until(self, predicate: Callable[[TickOutput], bool], max_s: float, what: str) -> TickOutput:
        """Step until ``predicate(out)``; fail naming ``what`` after ``max_s`` of chair time."""
        for _ in range(round(max_s / self.period_s)):
            out = self.step()
            if predicate(out):
                return out
        last = self.outputs[-1].safety if self.outputs else None
        raise AssertionError(f"{what}: not within {max_s} s (last state "
                             f"{last.state.name if last else '-'}: {last.reason if last else ''})")

    def armed(self, max_s: float = 3.0) -> TickOutput:
        return self.until(lambda o: o.safety.state == SafetyState.ACTIVE, max_s, "ACTIVE")

    def run_to_end(self) -> RunSummary:
        """As :meth:`Session.run`: to the duration or the scenario's end, then shut down."""
        end = round(self.session.duration_s / self.period_s)
        while self.tick < end and not self.chair.done:
            self.step()
        return self.finish()

    def finish(self) -> RunSummary:
        """Controlled stop, DISABLED, record closed (idempotent)."""
        if self.summary is None:
            if self.session.port is not None:
                self.session.shutdown()
                self.port_stats = self.session.port.stats.as_dict()
            self.summary = self.session.close()
        return self.summary

    def close(self) -> None:
        if self.summary is None:
            self.summary = self.session.close()

    # -- reading what happened -------------------------------------------------------------
    def first(self, predicate: Callable[[TickOutput], bool], after: int = 0) -> TickOutput | None:
        return next((o for o in self.outputs if o.tick >= after and predicate(o)), None)

    def record(self) -> Record:
        s = self.finish()
        assert s.record_path, "this drive did not record"
        return Record.read(s.record_path)


@dataclass
class Record:
    """A finished record, read back: messages by topic, in file order."""

    path: str
    topics: dict[str, list[tuple[int, Any]]] = field(default_factory=lambda: defaultdict(list))
    truncated: bool = False
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    @classmethod
    def read(cls, path: str) -> Record:
        rec = cls(path)
        with open_record(path) as r:
            for m in r.messages():
                rec.topics[m.topic].append((m.t_ns, m.data))
            rec.truncated = r.truncated
            rec.metadata = r.metadata()
        return rec

    def counts(self) -> Counter[str]:
        return Counter({t: len(v) for t, v in self.topics.items()})

    def data(self, topic: str) -> list[Any]:
        return [d for _, d in self.topics.get(topic, [])]

    def by_tick(self, topic: str) -> dict[int, Any]:
        return {d["tick"]: d for d in self.data(topic)}

    def samples(self, topic: str, kind: type) -> list[tuple[int, Any]]:
        """``(t_ns, sample)`` of every frame on ``topic`` decoding to a ``kind`` sample
        (CRC checked; no counter state, so the order of reading does not matter)."""
        ids = {i for i in CODEC.ids_received_by("HFMCD") | CODEC.ids_sent_by("HFMCD")}
        out = []
        for t, d in self.topics.get(topic, []):
            if d["is_error"] or d["arbitration_id"] not in ids:
                continue
            sample = CODEC.decode_unchecked(d["arbitration_id"], bytes.fromhex(d["data"]), check_crc=True)
            if isinstance(sample, kind):
                out.append((t, sample))
        return out

    def torque_commands(self) -> list[tuple[int, TorqueCommand]]:
        """Every TorqueCmd frame the daemon sent, decoded from `/can/tx`: (t_ns, command)."""
        return self.samples("/can/tx", TorqueCommand)

    def t_of(self, tick: int) -> int:
        """When period ``tick`` began (its `/tick` log time; the simulated clock)."""
        return self.topics["/tick"][tick][0]

    def tick_at(self, t_ns: int) -> int:
        """The period that began at ``t_ns`` (frames are stamped when the period drains them)."""
        return next(k for k, (t, _) in enumerate(self.topics["/tick"]) if t == t_ns)

    def safety_after(self, tick: int) -> list[dict[str, Any]]:
        return [d for d in self.data("/safety") if d["tick"] >= tick]


def commands_zero_from(rec: Record, t_ns: int) -> bool:
    """Every torque command sent at or after ``t_ns`` carries no torque."""
    cmds = [c for t, c in rec.torque_commands() if t >= t_ns]
    assert cmds, "no torque command sent after the given time"
    return all(c.mode != MotorMode.TORQUE or c.torque_nm == 0.0 for c in cmds)


def check_record_consistent(rec: Record, drive: Drive) -> None:
    """Every tick has one `/tick`, `/state` and `/command`, in order; `/can/*` hold every
    frame the daemon's port received and sent; `/safety` starts at tick 0 and holds every
    transition; `/loop` every second plus the final one."""
    assert not rec.truncated
    ticks = drive.summary.ticks
    for topic in ("/tick", "/state", "/command"):
        got = [d["tick"] for d in rec.data(topic)]
        assert got == list(range(ticks)), f"{topic}: {len(got)} messages for {ticks} ticks"
    st = drive.port_stats
    assert len(rec.topics["/can/rx"]) == st["rx_frames"] + st["rx_error_frames"]
    assert len(rec.topics["/can/tx"]) == st["tx_frames"]
    # per period SYNC, 2 torque commands once the loop kept time for 0.1 s (from then on),
    # DaemonStatus every 0.1 s; 2 DISABLED at the end
    first = drive.loop.counters.first_command_tick
    assert first == round(0.1 / drive.period_s)      # the simulated clock is always on time
    status_every = round(0.1 / drive.period_s)
    assert st["tx_frames"] == ticks + 2 * (ticks - first) + math.ceil(ticks / status_every) + 2
    safety = rec.data("/safety")
    assert safety[0]["tick"] == 0
    transitions = [o.tick for o in drive.outputs if o.safety.transition]
    assert transitions == [d["tick"] for d in safety if d["transition"]]
    loop_every = round(1.0 / drive.period_s)
    assert len(rec.data("/loop")) == math.ceil(ticks / loop_every) + 1


def pushes(rec: Record, threshold_nm: float) -> list[int]:
    """Ticks whose `/tick` shows the rider pushing forward on both rims together by more
    than ``threshold_nm`` (from the rim frames the daemon received)."""
    return [d["tick"] for d in rec.data("/tick")
            if d["rim_torque_l_nm"] + d["rim_torque_r_nm"] > threshold_nm]


def states(rec: Record) -> dict[int, str]:
    """The safety state of every tick, from the `/safety` messages (a state holds until the
    next message)."""
    out: dict[int, str] = {}
    msgs = rec.data("/safety")
    ticks = len(rec.data("/tick"))
    for i, d in enumerate(msgs):
        end = msgs[i + 1]["tick"] if i + 1 < len(msgs) else ticks
        for k in range(d["tick"], end):
            out[k] = d["state"]
    return out
