"""Parameter changes built off the loop thread (hfmcd/runtime/rebuild.py): every kind of
change (``param set``, a rider profile, a calibration's result) is built in the builder
thread, never the loop's; changes arriving while a build is in flight are coalesced into
the next build in the order they came, none lost; a change that cannot be built is refused
with its reason while the rest of its batch applies; a standby change overtaken by the
chair leaving STANDBY is refused, the live change behind it still applied; a bug in a
block is answered and the loop carries on. Simulated chair and clock, the real socket.

The builder is gated (a threading.Event the test opens), so that the test knows which
changes arrive while a build is in flight.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import pytest

from hfmcd.ipc.client import ControlClient, RequestRefused
from hfmcd.params.schema import ParamSet
from hfmcd.record import open_record
from hfmcd.replay import run_replay
from hfmcd.runtime.rebuild import default_build
from hfmcd.types import AssistMode, SafetyState

from test_service_support import MAX_WAIT_S, Served, served  # noqa: F401 - served is a fixture


class Gate:
    """A core builder that waits for ``open`` before building; records each call's thread
    and parameters."""

    def __init__(self, opened: bool = False) -> None:
        self.open = threading.Event()
        if opened:
            self.open.set()
        self.calls: list[tuple[int, ParamSet]] = []
        self.fail: Exception | None = None

    def __call__(self, params: ParamSet):
        self.calls.append((threading.get_ident(), params))
        if not self.open.wait(MAX_WAIT_S):
            raise RuntimeError("the test never opened the gate")
        if self.fail is not None:
            raise self.fail
        return default_build(params)


class Asked:
    """One client request in a thread of its own (as a client process would)."""

    def __init__(self, s: Served, cmd: str, **args: Any) -> None:
        self.box: dict[str, Any] = {}

        def run() -> None:
            try:
                with ControlClient(s.socket_path, timeout_s=MAX_WAIT_S) as c:
                    self.box["result"] = c.request(cmd, **args)
            except BaseException as exc:  # noqa: BLE001 - handed to the test
                self.box["error"] = exc

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()

    @property
    def done(self) -> bool:
        return not self.thread.is_alive()

    def result(self) -> Any:
        assert self.done
        if "error" in self.box:
            raise self.box["error"]
        return self.box["result"]


def step_until(s: Served, cond, what: str) -> None:
    deadline = time.monotonic() + MAX_WAIT_S
    while not cond():
        assert time.monotonic() < deadline, f"{what}: not within {MAX_WAIT_S} s"
        s.step()
        time.sleep(0)    # the client threads' turn, as processes would have it


def queued(s: Served, n: int) -> Any:
    return lambda: s.service.changes.stats()["queued"] == n


def building(s: Served) -> Any:
    return lambda: s.service.changes.stats()["building"] > 0


def test_every_kind_of_change_is_built_off_the_loop_thread(served):
    gate = Gate(opened=True)
    s = served("standstill", mode=AssistMode.OFF, sim_calibrated=False, core_builder=gate)
    loop_thread = threading.get_ident()      # the test's thread steps the loop
    s.run_for(0.2)
    got = s.ask("param.set", name="feedforward.alpha", value=1.23)
    assert got["changed"] and s.loop.core.config.feedforward.alpha == 1.23
    s.ask("param.save_profile", name="anna")
    s.ask("param.set", name="feedforward.alpha", value=1.5)
    got = s.ask("param.load_profile", name="anna")
    assert got["changes"] == {"feedforward.alpha": {"old": 1.5, "new": 1.23}}
    rc, out, err = s.cli("calibrate", "--window", "0.5")
    assert rc == 0, out + err
    assert s.service.params["calibration.done"] is True and s.loop.core.config.calibrated
    assert len(gate.calls) == 4 and all(t != loop_thread for t, _p in gate.calls)
    assert gate.calls[-1][1]["calibration.done"] is True


def test_changes_during_a_build_are_coalesced_in_order_and_none_is_lost(served):
    gate = Gate()
    s = served(record=True, core_builder=gate)
    s.armed()
    core = s.loop.core
    first = Asked(s, "param.set", name="feedforward.alpha", value=1.0)
    step_until(s, building(s), "the first change being built")
    later = []
    for name, value in (("feedforward.alpha", 1.1), ("limits.max_torque_nm", 20.0), ("feedforward.alpha", 1.2)):
        later.append(Asked(s, "param.set", name=name, value=value))
        step_until(s, queued(s, len(later)), f"{name} queued")
    s.run_for(0.05)
    assert s.loop.core is core and not first.done         # the old core runs while the build waits
    gate.open.set()
    step_until(s, lambda: first.done and all(a.done for a in later), "every reply")
    a, (b, c, d) = first.result(), [x.result() for x in later]
    assert a["from_tick"] < b["from_tick"] == c["from_tick"] == d["from_tick"]   # the three in one build
    assert (b["old"], b["value"], d["old"], d["value"]) == (1.0, 1.1, 1.1, 1.2)
    assert len(gate.calls) == 2
    cfg = s.loop.core.config
    assert cfg.feedforward.alpha == 1.2 and cfg.max_torque_nm == 20.0
    s.run_for(0.1)
    assert s.outputs[-1].safety.state == SafetyState.ACTIVE
    records = s.records("/params")
    assert [(r["tick"], r["changes"]) for r in records] == [
        (a["from_tick"], {"feedforward.alpha": {"old": 1.5, "new": 1.0}}),
        (b["from_tick"], {"feedforward.alpha": {"old": 1.0, "new": 1.1}}),
        (b["from_tick"], {"limits.max_torque_nm": {"old": 30.0, "new": 20.0}}),
        (b["from_tick"], {"feedforward.alpha": {"old": 1.1, "new": 1.2}})]


def test_a_change_that_cannot_be_built_is_refused_and_the_rest_of_its_batch_applies(served):
    gate = Gate()
    s = served(core_builder=gate)
    s.armed()
    first = Asked(s, "param.set", name="limits.max_torque_nm", value=25.0)
    step_until(s, building(s), "the first change being built")
    later = []
    for name, value in (("feedforward.alpha", 1.1), ("safety.downhill_speed_m_s", 2.0),
                        ("limits.max_torque_nm", 20.0)):
        later.append(Asked(s, "param.set", name=name, value=value))
        step_until(s, queued(s, len(later)), f"{name} queued")
    gate.open.set()
    step_until(s, lambda: first.done and all(a.done for a in later), "every reply")
    assert first.result()["value"] == 25.0
    b, d = later[0].result(), later[2].result()
    with pytest.raises(RequestRefused) as info:
        later[1].result()
    assert info.value.code == "invalid_param"
    assert "safety.downhill_speed_m_s = 2.0: does not fit the other parameters" in info.value.message
    assert b["from_tick"] == d["from_tick"] and d["old"] == 25.0
    cfg, params = s.loop.core.config, s.service.params
    assert (cfg.feedforward.alpha, cfg.max_torque_nm) == (1.1, 20.0)
    assert params["safety.downhill_speed_m_s"] != 2.0
    # the batch failed whole, then one change at a time: 1 + 1 + 3 builds
    assert len(gate.calls) == 5
    s.run_for(0.1)
    assert s.outputs[-1].safety.state == SafetyState.ACTIVE


def test_a_standby_change_overtaken_by_the_chair_arming_is_refused(served):
    """Asked in STANDBY, built once the chair is ACTIVE: the standby change is refused, the
    live change built with it in one batch is built again and applied."""
    gate = Gate()
    s = served("standstill", mode=AssistMode.OFF, core_builder=gate)
    s.run_for(0.2)
    first = Asked(s, "param.set", name="feedforward.alpha", value=1.05)
    step_until(s, building(s), "the first change being built")
    live = Asked(s, "param.set", name="feedforward.alpha", value=1.1)
    step_until(s, queued(s, 1), "the live change queued")
    lateral = Asked(s, "param.set", name="lateral.type", value=2)
    step_until(s, queued(s, 2), "the standby change queued")
    assert s.ask("mode", mode="conventional")["mode"] == "CONVENTIONAL"
    s.until(lambda o: o.safety.state == SafetyState.ACTIVE, 3.0, "ACTIVE")
    gate.open.set()
    step_until(s, lambda: first.done and lateral.done and live.done, "every reply")
    with pytest.raises(RequestRefused) as info:
        lateral.result()
    assert info.value.code == "refused" and "left STANDBY before the change could be put in force" in info.value.message
    assert first.result()["from_tick"] < live.result()["from_tick"]
    assert live.result()["value"] == 1.1 and s.loop.core.config.feedforward.alpha == 1.1
    assert s.service.params["lateral.type"] == 1 and s.loop.core.config.lateral_type == "force"
    assert s.service.changes.stats()["requeued"] == 1
    assert s.outputs[-1].safety.state == SafetyState.ACTIVE


def test_a_bug_in_a_block_is_answered_and_the_loop_carries_on(served):
    gate = Gate(opened=True)
    gate.fail = ZeroDivisionError("a block divided by zero")
    s = served(core_builder=gate)
    s.armed()
    core = s.loop.core
    with pytest.raises(RequestRefused) as info:
        s.ask("param.set", name="feedforward.alpha", value=1.1)
    assert info.value.code == "internal" and "ZeroDivisionError: a block divided by zero" in info.value.message
    assert s.loop.core is core and s.service.params["feedforward.alpha"] == 1.5
    gate.fail = None
    assert s.ask("param.set", name="feedforward.alpha", value=1.1)["changed"]
    s.run_for(0.1)
    assert s.outputs[-1].safety.state == SafetyState.ACTIVE and s.service.changes.stats()["errors"] == 1


def test_a_change_not_in_force_when_the_daemon_stops_is_refused(served):
    gate = Gate()
    s = served(core_builder=gate)
    s.run_for(0.1)
    asked = Asked(s, "param.set", name="feedforward.alpha", value=1.1)
    step_until(s, building(s), "the change being built")
    threading.Timer(0.2, gate.open.set).start()      # the build ends while the service closes
    s.service.close()
    asked.thread.join(MAX_WAIT_S)
    with pytest.raises(RequestRefused) as info:
        asked.result()
    assert info.value.code == "refused" and "the daemon is stopping" in info.value.message


def test_a_batch_with_a_standby_change_is_recorded_so_that_replay_is_exact(served):
    """A live change and a standby change built as one batch (one tick): only the standby
    change's record says it restarted estimation, and the record replays bit for bit."""
    gate = Gate()
    s = served("standstill", mode=AssistMode.OFF, record=True, core_builder=gate)
    s.run_for(0.2)
    first = Asked(s, "param.set", name="feedforward.alpha", value=1.05)
    step_until(s, building(s), "the first change being built")
    live = Asked(s, "param.set", name="feedforward.alpha", value=1.1)
    step_until(s, queued(s, 1), "the live change queued")
    lateral = Asked(s, "param.set", name="lateral.type", value=2)
    step_until(s, queued(s, 2), "the standby change queued")
    gate.open.set()
    step_until(s, lambda: first.done and live.done and lateral.done, "every reply")
    tick = lateral.result()["from_tick"]
    assert live.result()["from_tick"] == tick > first.result()["from_tick"]
    s.run_for(0.2)
    path = s.finish().record_path
    with open_record(path) as r:
        records = [m.data for m in r.messages(["/params"])]
    assert [(r["tick"], r["restarted_estimation"]) for r in records] == [
        (first.result()["from_tick"], False), (tick, False), (tick, True)]
    assert run_replay(path, check=True).ok
