"""Parameter changes built off the loop thread, swapped in at a tick boundary (layer L4).

A change (``param set``, a rider profile, a calibration's, a balance's or an identification's
result) needs a new core: ``build_core(core_config(params))`` discretises and solves
Riccati for the blocks whose configuration changed, 0.4–2 ms of pure Python on a quiet
machine and many times that on a loaded one, against a 2 ms period. Built in the loop
thread it made the loop late for several periods in a row (SAFE_STOP, and a stream of
changes latched LOOP_OVERRUN_FAULT). So the loop thread only queues and swaps:

1. :meth:`ParamChanges.submit` (loop thread, in a request handler): the change joins the
   queue, with the safety state it was asked in (the When rules are checked against it).
2. :meth:`ParamChanges.poll` (loop thread, once a period from the control service's tick
   hook): a finished build is handed to the service's ``swap`` (core, parameters, state
   carried over), then each change's ``done`` gets its outcome (the reply, the `/params`
   record). With no build in flight, the changes queued meanwhile go to the builder as one
   batch: changes arriving during a build are coalesced into the next one, in order.
3. The builder thread (:class:`CooperativeWorker`) checks each change of the batch on top
   of the one before (:func:`hfmcd.ipc.commands.apply_changes`: names, types, ranges,
   When rules) and builds one core for the result. If that build fails (a relation no
   single range states, e.g. (5.15) on J_n, B_n), the batch is built again one change at a
   time, so that the refusal names the change that does not fit and the others apply.

Order: one batch in flight at a time, each built on the parameters the one before left,
so changes apply in the order they were asked, none is lost, and a refused one changes
nothing. A batch ends with the first change that names a parameter other than a live one
(it may restart estimation, :func:`fresh_state`): each `/params` record then says truly
whether its change restarted estimation, and replay repeats the daemon's state exactly.

The GIL. The builder is Python sharing the interpreter with the loop. A thread waiting
for the GIL gets it only when the holder blocks or after the switch interval (5 ms), so a
builder holding it when the loop wakes would make that period late by up to 5 ms. The
builder therefore yields: a trace hook (``sys.settrace``, call events of this thread
only) makes it sleep ``REST_S`` once it has run ``SLICE_NS``, which lets a waiting loop
take the GIL. ``sys.setswitchinterval`` is left alone: it is global, and a shorter
interval would also cut into the loop's own compute whenever any other thread runs.
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from queue import SimpleQueue
from dataclasses import dataclass, field
from typing import Any

from hfmcd.core import Core, CoreState, build_core
from hfmcd.errors import ParameterError
from hfmcd.ipc.commands import apply_changes
from hfmcd.ipc.protocol import ErrorCode, RequestRefused
from hfmcd.params.mapping import core_config
from hfmcd.params.schema import ParamSet, When

log = logging.getLogger("hfmcd.rebuild")

# The longest the builder runs before it sleeps: at 500 Hz a period is late (an overrun)
# from 1 ms (loop.overrun_fraction 0.5); a wake-up that finds the builder mid-slice waits
# at most this plus the longest stretch between two of the hook's call events (CPU time
# measured over builds of six parameters: at most 0.25 ms pure, 0.38 ms compiled, for
# chair.J_theta, whose change solves Riccati; 0.1-0.2 ms for live parameters), 0.6 ms in
# all, leaving the rest to the machine's own wake-up latency (70-180 µs on this VM). The
# hook sees only calls of Python functions: a long loop without one is not interrupted.
SLICE_NS = 200_000
# Its sleep then: long enough for a loop thread waiting on the GIL to be woken and take it
# (a few tens of µs), short enough that a build is done within a few periods.
REST_S = 100e-6


def default_build(params: ParamSet) -> Core:
    """The core the loop runs for ``params`` (blocks cached per configuration)."""
    return build_core(core_config(params))


class Job:
    """A job handed to the :class:`CooperativeWorker`: ``done`` turns true once ``result``
    (or ``error``) is set. Plain attributes, so that the loop thread's check each period is
    an attribute read, not a lock (as ``concurrent.futures.Future.done`` takes)."""

    __slots__ = ("fn", "args", "done", "result", "error")

    def __init__(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> None:
        self.fn, self.args = fn, args
        self.done = False
        self.result: Any = None
        self.error: BaseException | None = None


class CooperativeWorker:
    """One thread running jobs in order, sleeping ``rest_s`` after each ``slice_ns`` of
    work (module docstring). ``max_hold_ns``: the longest stretch it ran without a sleep
    (a C call is not interrupted, nor is a thread the kernel preempts: the figure says how
    long it actually held on)."""

    def __init__(self, name: str, slice_ns: int = SLICE_NS, rest_s: float = REST_S) -> None:
        self.slice_ns = slice_ns
        self.rest_s = rest_s
        self.max_hold_ns = 0
        self.rests = 0
        self._jobs: SimpleQueue[Job | None] = SimpleQueue()
        self._thread = threading.Thread(target=self._serve, name=name, daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[..., Any], *args: Any) -> Job:
        job = Job(fn, args)
        self._jobs.put(job)
        return job

    def shutdown(self) -> None:
        """Finish the jobs handed over (a build takes milliseconds), then end the thread."""
        self._jobs.put(None)
        self._thread.join()

    def _serve(self) -> None:
        while (job := self._jobs.get()) is not None:
            try:
                job.result = self._yielding(job.fn, job.args)
            except BaseException as exc:  # noqa: BLE001 - handed to the loop thread with the job
                job.error = exc
            job.done = True

    def _yielding(self, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        clock, sleep, slice_ns, rest = time.monotonic_ns, time.sleep, self.slice_ns, self.rest_s
        resumed = clock()

        def hook(_frame: Any, _event: str, _arg: Any) -> None:
            nonlocal resumed
            now = clock()
            if now - resumed >= slice_ns:
                self._held(now - resumed)
                sleep(rest)
                resumed = clock()

        previous = sys.gettrace()
        sys.settrace(hook)
        try:
            return fn(*args)
        finally:
            sys.settrace(previous)
            self._held(clock() - resumed)

    def _held(self, ns: int) -> None:
        self.rests += 1
        if ns > self.max_hold_ns:
            self.max_hold_ns = ns


@dataclass(eq=False)
class Change:
    """One request to change parameters. ``values``: name -> wanted value (checked in the
    builder); ``standby``, ``state``: whether the loop was in STANDBY when it was asked and
    its state's name (the When rules); ``standby_only``: refused unless the loop is still
    in STANDBY at the swap, with these words (a rider profile); ``done``: called in the
    loop thread with the :class:`Outcome`."""

    values: Mapping[str, Any]
    source: str
    peer: Any
    standby: bool
    state: str
    done: Callable[[Outcome], None]
    standby_only: str | None = None

    def may_restart(self, params: ParamSet) -> bool:
        """It names a parameter that is not live (it may restart estimation)."""
        schema = params.schema
        return any(name in schema and schema[name].when is not When.LIVE for name in self.values)


@dataclass
class Outcome:
    """What became of a change: applied (``error`` None; ``changes`` {name: {old, new}},
    empty when every value was the one already in force) or refused (``error`` a
    ParameterError or RequestRefused). ``before``/``after``: the parameters around it;
    ``from_tick``: the first period run with it (None when refused)."""

    change: Change
    before: ParamSet
    after: ParamSet | None = None
    changes: dict[str, dict[str, Any]] = field(default_factory=dict)
    error: Exception | None = None
    from_tick: int | None = None
    restarted: bool = False


@dataclass
class Built:
    """The builder's answer for a batch: each change's outcome, the parameters after the
    last accepted one, their core (None: nothing changed) and, when the batch restarts
    estimation, that core's initial state (made here, not in the loop thread)."""

    outcomes: list[Outcome]
    params: ParamSet
    core: Core | None = None
    initial: CoreState | None = None

    @property
    def restarts(self) -> bool:
        return self.initial is not None


def _step(params: ParamSet, c: Change) -> Outcome:
    try:
        new = apply_changes(params, c.values, standby=c.standby, state=c.state)
    except (ParameterError, RequestRefused) as exc:
        return Outcome(c, params, error=exc)
    changes = {k: {"old": v, "new": w} for k, (v, w) in params.diff(new).items()}
    restarts = any(params.schema[k].when is not When.LIVE for k in changes)
    return Outcome(c, params, new if changes else params, changes, restarted=restarts)


def _unfit(o: Outcome, exc: ValueError) -> Outcome:
    """The change's core cannot be built: refused, naming its first parameter."""
    assert o.after is not None
    first = next(iter(o.changes))
    err = ParameterError(first, o.after[first], f"does not fit the other parameters: {exc}")
    return Outcome(o.change, o.before, error=err)


def build_batch(base: ParamSet, batch: Sequence[Change], build: Callable[[ParamSet], Core]) -> Built:
    """In the builder thread: ``batch`` in order on top of ``base`` (module docstring).
    ValueError from a block (ParameterError, or numpy's LinAlgError when Riccati has no
    solution) refuses the change; any other exception is a bug and propagates."""
    outcomes, params = [], base
    for c in batch:
        o = _step(params, c)
        outcomes.append(o)
        if o.error is None and o.changes:
            params = o.after                    # type: ignore[assignment]
    if params is base:
        return Built(outcomes, base)
    try:
        core = build(params)
    except ValueError:
        return _build_each(base, batch, build)
    return _built(outcomes, params, core)


def _build_each(base: ParamSet, batch: Sequence[Change], build: Callable[[ParamSet], Core]) -> Built:
    outcomes, params, core = [], base, None
    for c in batch:
        o = _step(params, c)
        if o.error is None and o.changes:
            try:
                core = build(o.after)           # type: ignore[arg-type]
                params = o.after                # type: ignore[assignment]
            except ValueError as exc:
                o = _unfit(o, exc)
        outcomes.append(o)
    return _built(outcomes, params, core) if core is not None else Built(outcomes, base)


def _built(outcomes: list[Outcome], params: ParamSet, core: Core) -> Built:
    restarts = any(o.restarted for o in outcomes if o.error is None)
    return Built(outcomes, params, core, core.initial_state() if restarts else None)


class ParamChanges:
    """The queue of parameter changes and the one build in flight (module docstring).

    ``current()``: the parameters the loop runs with now. ``swap(built)``: puts a built
    batch in force (loop thread, at the tick boundary); returns the first tick it runs.
    ``build``: params -> Core (tests may slow or fail it).
    """

    def __init__(self, current: Callable[[], ParamSet], swap: Callable[[Built], int], *,
                 build: Callable[[ParamSet], Core] = default_build, name: str = "hfmcd-rebuild",
                 inline: bool = False) -> None:
        self._inline = inline             # build in the loop thread: a simulated clock has no period to miss
        self._current = current
        self._swap = swap
        self._build = build
        self._name = name
        self._queue: deque[Change] = deque()
        self._batch: list[Change] = []
        self._job: Job | None = None
        self._worker: CooperativeWorker | None = None
        self.counters = dict.fromkeys(("submitted", "batches", "applied", "refused", "requeued", "errors"), 0)
        self.max_swap_ns = 0          # the loop thread's longest swap (core, state, params)

    @property
    def busy(self) -> bool:
        """A change is queued or being built."""
        return bool(self._queue) or self._job is not None

    @property
    def worker(self) -> CooperativeWorker | None:
        return self._worker

    def submit(self, change: Change) -> None:
        """Queue ``change`` (loop thread): built with the next batch, answered through its
        ``done`` once in force or refused."""
        self.counters["submitted"] += 1
        self._queue.append(change)

    def poll(self, in_standby: bool) -> None:
        """Once a period, in the loop thread: put a finished build in force, start the next."""
        job = self._job
        if job is not None:
            if not job.done:
                return
            self._job, batch, self._batch = None, self._batch, []
            exc = job.error
            if exc is not None:
                # a bug in a block: refused, logged, the loop carries on
                self.counters["errors"] += 1
                log.error("building the core for %d parameter change(s) failed", len(batch), exc_info=exc)
                err = RequestRefused(ErrorCode.INTERNAL, f"the core could not be built inside hfmcd: "
                                     f"{type(exc).__name__}: {exc}")
                self._finish([Outcome(c, self._current(), error=err) for c in batch])
            else:
                self._put_in_force(job.result, in_standby)
        if self._queue:
            self._start()

    def _start(self) -> None:
        base = self._current()
        batch: list[Change] = []
        while self._queue:
            c = self._queue.popleft()
            batch.append(c)
            if c.may_restart(base):
                break                      # one restart per batch, last (module docstring)
        self._batch = batch
        self.counters["batches"] += 1
        if self._inline:
            job = Job(build_batch, (base, batch, self._build))
            try:
                job.result = build_batch(base, batch, self._build)
            except Exception as exc:  # noqa: BLE001 - answered as the worker's would be
                job.error = exc
            job.done = True
            self._job = job
            return
        if self._worker is None:
            self._worker = CooperativeWorker(self._name)
        self._job = self._worker.submit(build_batch, base, batch, self._build)

    def _put_in_force(self, built: Built, in_standby: bool) -> None:
        if not in_standby:
            lost = [o for o in built.outcomes if o.error is None and (o.restarted or o.change.standby_only)]
            if lost:
                # STANDBY was left while it was built: refuse what needs it, build the rest again
                for o in lost:
                    o.error = _left_standby(o)
                rest = [o.change for o in built.outcomes if o.error is None]
                self.counters["requeued"] += len(rest)
                self._queue.extendleft(reversed(rest))
                self._finish([o for o in built.outcomes if o.error is not None])
                return
        tick = None
        if built.core is not None:
            t0 = time.monotonic_ns()
            tick = self._swap(built)
            self.max_swap_ns = max(self.max_swap_ns, time.monotonic_ns() - t0)
        for o in built.outcomes:
            if o.error is None:
                o.from_tick = tick if o.changes else None
        self._finish(built.outcomes)

    def _finish(self, outcomes: list[Outcome]) -> None:
        for o in outcomes:
            self.counters["refused" if o.error is not None else "applied"] += 1
            try:
                o.change.done(o)
            except Exception:  # noqa: BLE001 - one reply's bug must not lose the others'
                self.counters["errors"] += 1
                log.exception("parameter change from %s: answering failed", o.change.source)

    def refuse_all(self, message: str) -> None:
        """The daemon is stopping: every change not yet in force is refused (loop thread,
        after the loop's last period). Waits for a build in flight to end."""
        if self._worker is not None:
            self._worker.shutdown()
            self._worker = None
        pending = [*self._batch, *self._queue]
        self._batch, self._job = [], None
        self._queue.clear()
        base = self._current()
        self._finish([Outcome(c, base, error=RequestRefused(ErrorCode.REFUSED, message)) for c in pending])

    def stats(self) -> dict[str, Any]:
        """For ``status``: counts, queue length, the loop's longest swap and the builder's
        longest hold of the GIL (µs)."""
        w = self._worker
        return {**self.counters, "queued": len(self._queue), "building": len(self._batch),
                "swap_max_us": self.max_swap_ns / 1e3, "builder_hold_max_us": w.max_hold_ns / 1e3 if w else None}


def _left_standby(o: Outcome) -> RequestRefused:
    c = o.change
    if c.standby_only:
        return RequestRefused(ErrorCode.REFUSED, c.standby_only)
    names = ", ".join(o.changes)
    return RequestRefused(ErrorCode.REFUSED, f"{names}: the chair left STANDBY before the change could be put in "
                          "force; select assist mode off, wait for STANDBY and set it again")


def carry_into(initial: CoreState, old: CoreState) -> CoreState:
    """``initial`` (a core's initial state) keeping the safety monitor's memory (latches,
    rejection buckets) and the node freshness of ``old``; the start-up wait begins again."""
    return initial._replace(safety=old.safety._replace(ready_ticks=0), ticks_since_valid=old.ticks_since_valid)


def fresh_state(core: Core, old: CoreState) -> CoreState:
    """``core``'s initial state carried from ``old`` (:func:`carry_into`)."""
    return carry_into(core.initial_state(), old)


__all__ = ["Built", "Change", "CooperativeWorker", "Job", "Outcome", "ParamChanges", "build_batch", "carry_into",
           "default_build", "fresh_state", "REST_S", "SLICE_NS"]
