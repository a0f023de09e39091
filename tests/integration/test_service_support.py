"""Shared harness of the control service's integration tests (no tests of its own).

A :class:`Served` is one daemon :class:`~hfmcd.runtime.daemon.Session` on the simulated chair
(virtual bus, simulated clock) with a :class:`~hfmcd.runtime.service.ControlService` on a real
Unix socket in a temporary directory. The test's thread is the loop: it steps the session,
and every client (``ControlClient``, ``hfmcd ...`` through :func:`hfmcd.cli.main.main`, raw
sockets) runs in a thread of its own while the loop keeps stepping, as a client process would
against the running daemon. The simulated clock runs the loop faster than real time (about
0.6 ms of wall time a period here), so a reply takes a few periods of chair time.
"""

from __future__ import annotations

import contextlib
import io
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from hfmcd.cli.main import main as hfmcd_main
from hfmcd.core import CoreState, TickOutput
from hfmcd.ipc.client import ControlClient
from hfmcd.params.schema import ParamSet
from hfmcd.params.tunables import TUNABLES
from hfmcd.record import open_record
from hfmcd.runtime.daemon import DaemonOptions, Session
from hfmcd.runtime.service import ControlService
from hfmcd.runtime.systemd import Notifier
from hfmcd.sim.scenarios import Course, Scenario, Segment
from hfmcd.types import AssistMode, SafetyState, TickInput

# Wall time a client may take, at most, before a test gives up on it (a hang guard, not a
# timing check): a reply comes within a few periods, the poll runs every period.
MAX_WAIT_S = 60.0


def level(name: str, rider: Any, duration_s: float = 60.0, **kw: Any) -> Scenario:
    return Scenario(name, duration_s, Course((Segment(100.0),)), rider, **kw)


class Served:
    """A session and its control service, stepped by the test (the loop's thread)."""

    def __init__(self, tmp: Path, scenario: str | Scenario = "level", *, params: ParamSet | None = None,
                 etc_params: ParamSet | None = None, state_dir: Path | None | bool = True,
                 notifier: Notifier | None = None, record: bool = False, mode: AssistMode | None = None,
                 socket_dir: Path | None = None, sim_calibrated: bool = True, **service_kw: Any) -> None:
        self.tmp = tmp
        params = params or TUNABLES.defaults()
        self.session = Session(DaemonOptions(params=params, etc_params=etc_params, sim_scenario=scenario, mode=mode,
                                             record_dir=str(tmp / "records") if record else None,
                                             shutdown_max_s=0.5, sim_calibrated=sim_calibrated))
        self.loop = self.session.loop
        self.chair = self.session.chair
        self.period_s = self.session.period_ns * 1e-9
        self.state_dir = tmp / "state" if state_dir is True else (state_dir or None)
        self.socket_path = str((socket_dir or tmp) / "control.sock")
        service_kw.setdefault("socket_group", None)     # this process's group: no hfmcd group here
        try:
            self.service = ControlService.attach(self.session, socket_path=self.socket_path,
                                                 etc_params=self.session.options.etc_params or self.session.options.params,
                                                 state_dir=self.state_dir,
                                                 notifier=notifier, **service_kw)
        except BaseException:
            self.session.close()
            raise
        self.outputs: list[TickOutput] = []
        self.inputs: list[TickInput] = []         # of the same periods
        self.states: list[CoreState] = []        # the core's state after each of them
        self.closed = False
        self.summary: Any = None

    # -- the loop --------------------------------------------------------------------------
    @property
    def tick(self) -> int:
        return self.loop.tick

    def step(self) -> TickOutput:
        out = self.session.step()
        self.outputs.append(out)
        self.inputs.append(self.loop.last_input)
        self.states.append(self.loop.state)
        return out

    def run_for(self, seconds: float) -> None:
        for _ in range(round(seconds / self.period_s)):
            self.step()

    def until(self, predicate: Callable[[TickOutput], bool], max_s: float, what: str) -> TickOutput:
        for _ in range(round(max_s / self.period_s)):
            out = self.step()
            if predicate(out):
                return out
        last = self.outputs[-1].safety
        raise AssertionError(f"{what}: not within {max_s} s (last {last.state.name}: {last.reason})")

    def armed(self) -> TickOutput:
        return self.until(lambda o: o.safety.state == SafetyState.ACTIVE and o.safety.assist_scale == 1.0,
                          5.0, "ACTIVE at full scale")

    def output_of(self, tick: int) -> TickOutput:
        return self.outputs[self._index(tick)]

    def input_of(self, tick: int) -> TickInput:
        return self.inputs[self._index(tick)]

    def state_after(self, tick: int) -> CoreState:
        return self.states[self._index(tick)]

    def _index(self, tick: int) -> int:
        i = tick - self.outputs[0].tick
        assert 0 <= i < len(self.outputs) and self.outputs[i].tick == tick, f"tick {tick} not stepped by the test"
        return i

    # -- clients, each in a thread while the loop steps -------------------------------------
    def meanwhile(self, fn: Callable[[], Any], max_s: float = MAX_WAIT_S) -> Any:
        """Run ``fn`` in a thread, stepping the loop until it returns; its result, or its
        exception raised here."""
        box: dict[str, Any] = {}

        def run() -> None:
            try:
                box["result"] = fn()
            except BaseException as exc:  # noqa: BLE001 - re-raised in the test's thread
                box["error"] = exc

        t = threading.Thread(target=run, daemon=True)
        t.start()
        deadline = time.monotonic() + max_s
        while t.is_alive() and time.monotonic() < deadline:
            self.step()
            time.sleep(0)   # let the client threads have the GIL between periods, as processes would
        t.join(1.0)
        assert not t.is_alive(), f"client still waiting after {max_s} s"
        if "error" in box:
            raise box["error"]
        return box["result"]

    def ask(self, cmd: str, **args: Any) -> Any:
        """One request through a ControlClient; its result, or the exception it raised."""
        def call() -> Any:
            with ControlClient(self.socket_path, timeout_s=10.0) as c:
                return c.request(cmd, **args)
        return self.meanwhile(call)

    def cli(self, *argv: str) -> tuple[int, str, str]:
        """``hfmcd ARGV --socket PATH``: (exit status, stdout, stderr)."""
        def call() -> tuple[int, str, str]:
            o, e = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
                rc = hfmcd_main([*argv, "--socket", self.socket_path, "--timeout", "10"])
            return rc, o.getvalue(), e.getvalue()
        return self.meanwhile(call)

    # -- the end -----------------------------------------------------------------------------
    def finish(self) -> Any:
        """Controlled stop, close the service and the session; the RunSummary."""
        if not self.closed:
            self.closed = True
            try:
                self.session.shutdown()
            finally:
                self.service.close()
                self.summary = self.session.close()
        return self.summary

    def records(self, topic: str) -> list[dict[str, Any]]:
        """Every message on ``topic`` in the finished record."""
        path = self.finish().record_path
        assert path, "this session did not record"
        with open_record(path) as r:
            return [m.data for m in r.messages([topic])]

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.service.close()
            self.session.close()


@pytest.fixture
def served(tmp_path):
    """``served(scenario, **kw)`` makes a :class:`Served` in tmp_path; closed at the end."""
    made: list[Served] = []

    def make(*args: Any, **kw: Any) -> Served:
        s = Served(tmp_path, *args, **kw)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def pushing(s: Served) -> None:
    """Armed, and the rider in a push stroke that the assist answers with more than 5 N·m a
    wheel (the level scenario's strokes peak at 18 N·m on each rim, α = 1.5)."""
    s.armed()
    # the feedforward itself above 8 N·m a wheel: its lagged rim torque x above 5 N·m (α = 1.5)
    s.until(lambda o: o.safety.state == SafetyState.ACTIVE and o.contributions.feedforward_l_nm > 8.0
            and o.contributions.feedforward_r_nm > 8.0, 3.0, "an assisted push stroke")
