"""hfmcd/runtime/rebuild.py without a daemon: a batch of changes checked in order on top of
each other and built once; a batch whose core cannot be built built again change by change;
the queue's batches ending at a standby change; the builder thread resting between slices,
handing a job's exception back, and leaving the thread's tracer as it found it."""

from __future__ import annotations

import sys
import time

import pytest

from hfmcd.errors import ParameterError
from hfmcd.ipc.protocol import RequestRefused
from hfmcd.params.tunables import TUNABLES
from hfmcd.runtime.rebuild import Change, CooperativeWorker, ParamChanges, build_batch, default_build

BASE = TUNABLES.defaults()


def change(values, standby=False, outcomes=None):
    return Change(values, "test", None, standby, "STANDBY" if standby else "ACTIVE",
                  outcomes.append if outcomes is not None else (lambda o: None))


class Builds:
    """A core builder that counts its calls and refuses parameters matching ``refuse``."""

    def __init__(self, refuse=lambda p: False) -> None:
        self.calls = []
        self.refuse = refuse

    def __call__(self, params):
        self.calls.append(params)
        if self.refuse(params):
            raise ValueError("no Riccati solution")
        return default_build(params)


def test_a_batch_is_checked_in_order_and_built_once():
    build = Builds()
    batch = [change({"feedforward.alpha": 1.0}), change({"limits.max_torque_nm": 99}),
             change({"feedforward.alpha": 1.2}), change({"lateral.type": 2}),
             change({"feedforward.alpha": 1.2})]
    built = build_batch(BASE, batch, build)
    a, bad, b, standby, same = built.outcomes
    assert a.changes == {"feedforward.alpha": {"old": 1.5, "new": 1.0}} and a.error is None
    assert isinstance(bad.error, ParameterError) and bad.error.name == "limits.max_torque_nm"
    assert b.changes == {"feedforward.alpha": {"old": 1.0, "new": 1.2}} and b.before is a.after
    assert isinstance(standby.error, RequestRefused) and "only in STANDBY (now ACTIVE)" in standby.error.message
    assert same.error is None and same.changes == {}          # the value already in force
    assert len(build.calls) == 1 and built.params["feedforward.alpha"] == 1.2
    assert built.core.config.feedforward.alpha == 1.2 and built.initial is None


def test_a_batch_that_cannot_be_built_is_built_change_by_change():
    build = Builds(refuse=lambda p: p["limits.max_torque_nm"] == 7.0)
    batch = [change({"feedforward.alpha": 1.0}), change({"limits.max_torque_nm": 7.0}),
             change({"feedforward.alpha": 1.1})]
    built = build_batch(BASE, batch, build)
    a, unfit, b = built.outcomes
    assert a.error is None and b.error is None and b.before["feedforward.alpha"] == 1.0
    assert isinstance(unfit.error, ParameterError) and unfit.error.name == "limits.max_torque_nm"
    assert "does not fit the other parameters: no Riccati solution" in str(unfit.error)
    assert len(build.calls) == 1 + 3 and built.params["limits.max_torque_nm"] == 30.0
    assert built.core.config.feedforward.alpha == 1.1


def test_a_standby_change_restarts_from_an_initial_state_made_by_the_builder():
    built = build_batch(BASE, [change({"feedforward.alpha": 1.0}, standby=True),
                               change({"lateral.type": 2}, standby=True)], Builds())
    assert [o.restarted for o in built.outcomes] == [False, True]
    assert built.initial is not None and type(built.initial.lateral) is type(built.core.initial_state().lateral)


def test_the_queue_ends_a_batch_at_each_standby_change_and_keeps_the_order():
    seen: list = []
    swaps: list = []
    changes = ParamChanges(lambda: swaps[-1].params if swaps else BASE, lambda b: swaps.append(b) or len(swaps),
                           build=Builds())
    for values in ({"feedforward.alpha": 1.0}, {"lateral.type": 2}, {"feedforward.alpha": 1.1},
                   {"lateral.type": 1}, {"feedforward.alpha": 1.2}):
        changes.submit(change(values, standby=True, outcomes=seen))
    deadline = time.monotonic() + 30.0
    while changes.busy:
        assert time.monotonic() < deadline
        changes.poll(in_standby=True)
        time.sleep(0.001)
    assert [len(b.outcomes) for b in swaps] == [2, 2, 1]
    assert [o.from_tick for o in seen] == [1, 1, 2, 2, 3]
    assert [o.after["feedforward.alpha"] for o in seen] == [1.0, 1.0, 1.1, 1.1, 1.2]
    assert changes.stats()["applied"] == 5 and changes.stats()["batches"] == 3


def test_the_builder_rests_between_slices_and_hands_errors_back():
    worker = CooperativeWorker("test-builder", slice_ns=200_000, rest_s=100e-6)
    tracer = []

    def one(n: int) -> int:
        return n + 1

    def work(seconds: float) -> int:
        end, n = time.thread_time() + seconds, 0
        while time.thread_time() < end:
            n = one(n)                 # a Python call: the hook's call event
        tracer.append(sys.gettrace())
        return n

    def fail() -> None:
        raise ZeroDivisionError("in a block")

    try:
        jobs = [worker.submit(work, 0.02), worker.submit(fail)]
        deadline = time.monotonic() + 30.0
        while not all(j.done for j in jobs):
            assert time.monotonic() < deadline
            time.sleep(0.001)
    finally:
        worker.shutdown()
    ok, bad = jobs
    assert ok.error is None and ok.result > 0
    assert isinstance(bad.error, ZeroDivisionError)
    # 20 ms of the builder's CPU time, in slices of at most 0.2 ms of wall time each
    # followed by a rest whose own CPU time (the sleep's system calls) is well under
    # 0.2 ms: at least 20 / 0.4 = 50 rests (more when the kernel preempts it mid-slice);
    # without the hook there would be 1
    assert worker.rests >= 50
    assert tracer[0] is not None                       # the hook, while it ran
    assert not worker._thread.is_alive()


def test_the_builder_leaves_the_threads_tracer_as_it_was():
    worker = CooperativeWorker("test-builder")
    worker.shutdown()

    def mine(*_a):
        return None

    before = sys.gettrace()
    sys.settrace(mine)
    try:
        inside = worker._yielding(sys.gettrace, ())     # the hook, in the thread it runs in
        after = sys.gettrace()
    finally:
        sys.settrace(before)
    assert inside is not mine and after is mine


@pytest.mark.parametrize("values", [{"feedforward.alpha": 9.0}, {"no.such": 1}])
def test_a_refused_change_leaves_the_parameters_alone(values):
    built = build_batch(BASE, [change(values)], Builds())
    assert built.core is None and built.params is BASE and built.outcomes[0].error is not None
