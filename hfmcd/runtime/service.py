"""The daemon's side of the control socket and of systemd (layer L4): one object, driven by
the control loop's ``on_tick`` hook, so that everything it changes lands at a tick boundary.

    service = ControlService.attach(session, socket_path=..., etc_params=etc_params,
                                    state_dir=state_dir, notifier=notifier)
    try:
        session.run(lambda: stopped() or service.stop_requested)
    finally:
        service.close()

Each period, after the loop's write phase (in the loop thread):

1. finished file jobs (``param.save``, profiles) are answered, a loaded profile applied;
2. a ``reset`` asked for last period is answered from the safety decision it produced;
3. the control socket is polled: at most ``budget_requests`` requests, or what fits in a
   tenth of a period (:meth:`ControlServer.poll`); a parameter change is queued;
4. the parameter changes (:mod:`hfmcd.runtime.rebuild`): a core built meanwhile by the
   builder thread is swapped into ``loop.core`` (state carried over), so the *next* period
   runs with it, and its changes are recorded and answered; queued changes go to the
   builder as the next batch. The loop thread never builds a core: that takes 0.4-16 ms;
5. sd_notify: READY=1 after the first period, STATUS= when the safety state, the assist
   mode or the leading fault changes, WATCHDOG=1 at the pacer's fraction of
   ``$WATCHDOG_USEC`` while the loop is healthy, STOPPING=1 when the shutdown begins.

Parameter changes. A live change keeps the core's state (its layout does not depend on
live parameters; tests/integration/test_service.py checks every one). A standby change may
change the layout (``lateral.type`` swaps the lateral block) or the meaning of a state
(``chair.encoder_counts_per_rev``), so it starts estimation and control afresh, keeping the
safety monitor's memory and the node freshness, and restarts the start-up wait: with no
assist in STANDBY nothing is lost but that wait. Every change, and every refused write, is
recorded on `/params` with the tick it applies from and the peer who asked.

Commissioning (``calibrate``, ``balance``, ``identify``; :mod:`hfmcd.runtime.commissioning`). A run
needs STANDBY; the service selects assist mode OFF for it and puts the run in the loop's
core seat, so it sees every period's input in that period; while it lasts, mode changes,
parameter writes and profile loads are refused. Once it is over the real core is back
and a calibration's values are applied through :meth:`ControlService.submit`, as any change
(recorded on `/params`, kept by ``param save``), with ``calibration.done`` true, a balance's φ0 the same way
(``chair.phi0_rad``, source ``balance``; it needs a calibration first, as φ̂ is measured in
the calibrated IMU's frame); an identification's
proposal waits for ``identify.apply`` with ``confirm: true``. Without a calibration (or
``calibration.override``) ``mode`` refuses every assisting mode, with the reason.

Files (``param.save``, profiles) are read and written by one worker thread, answered with
a :class:`PendingReply` once done: an fsync can take tens of milliseconds (12-19 ms on
this VM), which the loop cannot wait for. The worker only touches immutable ParamSets.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from hfmcd.commissioning import BalanceSession, CalibrationSession, IdentificationSession
from hfmcd.core import NOT_CALIBRATED_REASON, Core
from hfmcd.errors import ConfigError, ParameterError
from hfmcd.ipc.commands import apply_changes, param_diff, param_get, param_list, param_set
from hfmcd.ipc.peercred import Peer
from hfmcd.ipc.protocol import EncodedJSON, ErrorCode, Request, RequestRefused
from hfmcd.ipc.server import ControlServer, PeerLookup, PendingReply
from hfmcd.params.mapping import is_calibrated
from hfmcd.params.schema import ParamSet
from hfmcd.params.store import (
    PROFILES_DIR_NAME, SAVED_PARAMS_NAME, ConfigProblems, check_profile_name, list_profiles, load_profile, save_config,
    save_profile,
)
from hfmcd.record import channels as ch
from hfmcd.runtime.commissioning import (
    BALANCE, CALIBRATE, IDENTIFY, CommissioningRun, balance_config, calibration_config, identification_config,
)
from hfmcd.runtime.loop import ControlLoop
from hfmcd.runtime.rebuild import Built, Change, Outcome, ParamChanges, carry_into, default_build, fresh_state
from hfmcd.runtime.systemd import Notifier, WatchdogPacer
from hfmcd.safety.inputs import NEVER_SEEN
from hfmcd.types import AssistMode, NodeId, SafetyState

log = logging.getLogger("hfmcd.service")

MODES = {m.name.lower(): m for m in AssistMode}
_LATCHED = (SafetyState.FAULT, SafetyState.ESTOP)
WATCHDOG_FRACTION = 0.5   # sd_watchdog_enabled(3): ping at half the interval
STATUS_MAX_AGE_NS = 10_000_000
# the calibration's averaging window: at least 0.5 s (250 samples at 500 Hz: standard errors
# within 1.5x the default's), at most 30 s (the gyro bias walks: 2e-4·√(30/3) = 6e-4 rad/s)
MIN_WINDOW_S, MAX_WINDOW_S = 0.5, 30.0   # a status answered to many clients is rebuilt every 10 ms
# the balance's steady window: at least 1 s (10 batches of 50 samples for its standard error),
# at most 10 s (longer than a rider holds a wheelie still); the time allowed for the tip-back
# and that window: at least 5 s, at most 10 min (the session waits on the casters meanwhile)
MIN_BALANCE_WINDOW_S, MAX_BALANCE_WINDOW_S = 1.0, 10.0
MIN_BALANCE_TIMEOUT_S, MAX_BALANCE_TIMEOUT_S = 5.0, 600.0


class ControlService:
    """The control socket's commands and sd_notify, for one :class:`Session`.

    Build it with :meth:`attach`. ``params`` is the parameter set the loop runs with now;
    ``etc_params`` the one the daemon started from before ``params.yaml`` (the reference
    of ``param save``). ``stop_requested`` turns true once a ``stop`` was answered.
    """

    def __init__(self, loop: ControlLoop, server_factory: Callable[[Any], ControlServer] | None, *,
                 params: ParamSet, etc_params: ParamSet, state_dir: Path | None,
                 params_path: Path | None, notifier: Notifier | None, recorder: Any,
                 budget_requests: int, core_builder: Callable[[ParamSet], Core] = default_build,
                 inline_builds: bool = False) -> None:
        self.loop = loop
        self.params = params
        self.etc_params = etc_params
        self.state_dir = state_dir
        self.params_path = params_path or (state_dir / SAVED_PARAMS_NAME if state_dir else None)
        self.profiles_dir = state_dir / PROFILES_DIR_NAME if state_dir else None
        self.notifier = notifier
        self.recorder = recorder          # the Recorder (stats for status), or None
        self.budget_requests = budget_requests
        self.budget_ns = loop.period_ns // 10
        self.period_ns = loop.period_ns
        interval = notifier.watchdog_interval_ns() if notifier is not None else None
        self.pacer = WatchdogPacer(interval, WATCHDOG_FRACTION) if interval else None
        self.counters = dict.fromkeys(("param_changes", "refused_writes", "tick_errors", "saves",
                                       "record_refused"), 0)
        self._stop = False
        self._ready_sent = False
        self._stopping_sent = False
        self._status_key: tuple[Any, ...] | None = None
        self._status_cache: tuple[int, EncodedJSON] | None = None
        self._list_cache: tuple[ParamSet, EncodedJSON] | None = None
        self._differ: tuple[ParamSet, int] | None = None
        self._resets: list[tuple[int, PendingReply]] = []
        self._jobs: list[tuple[Future[Any], Callable[[Future[Any]], None]]] = []
        self._worker: ThreadPoolExecutor | None = None
        self.changes = ParamChanges(lambda: self.params, self._swap, build=core_builder, inline=inline_builds)
        self._handlers: dict[str, Callable[[Request, Peer], Any]] = {
            "status": self._status, "param.list": self._param_list,
            "param.get": lambda req, _p: param_get(self.params, req.args["name"]),
            "param.diff": lambda _r, _p: param_diff(self.params),
            "param.list_profiles": self._list_profiles, "param.set": self._param_set,
            "param.save": self._save, "param.save_profile": self._save_profile,
            "param.load_profile": self._load_profile, "mode": self._mode, "reset": self._reset,
            "stop": self._stop_cmd,
            "calibrate": self._calibrate, "identify": self._identify, "balance": self._balance,
            "calibrate.status": lambda _r, _p: self._run_status(CALIBRATE),
            "balance.status": lambda _r, _p: self._run_status(BALANCE),
            "identify.status": lambda _r, _p: self._run_status(IDENTIFY),
            "identify.apply": self._identify_apply, "commission.cancel": self._cancel,
        }
        self.run: CommissioningRun | None = None          # the calibration, balance or identification running
        self.last_runs: dict[str, CommissioningRun] = {}  # the latest of each kind
        self.server = server_factory(self._handle) if server_factory is not None else None
        self._chained = loop.on_tick

    @classmethod
    def attach(cls, session: Any, *, socket_path: str | None, etc_params: ParamSet, state_dir: Path | None,
               notifier: Notifier | None, params_path: Path | None = None,
               socket_group: str | int | None = "hfmcd", peer_lookup: PeerLookup | None = None,
               budget_requests: int = 4, core_builder: Callable[[ParamSet], Core] = default_build,
               inline_builds: bool = False, **server_options: Any) -> ControlService:
        """Open the control socket at ``socket_path`` (None: none, sd_notify only) and hook
        into ``session.loop``.

        ``etc_params``: the parameters of the configuration file (without params.yaml).
        ``state_dir``: where ``param save`` writes params.yaml (or ``params_path``) and the
        rider profiles live; None refuses those commands. ``notifier``: sd_notify, or None.
        ``socket_group``, ``peer_lookup`` and ``server_options`` go to :class:`ControlServer`.
        ``core_builder``: params -> Core, run in the builder thread (tests slow or fail it).
        ``inline_builds``: build in the loop thread instead — for a simulated clock, which has
        no real period to miss, and where a busy loop would starve the builder thread.
        Raises SocketInUse when another daemon serves the path.
        """
        def server(handler: Any) -> ControlServer:
            assert socket_path is not None
            return ControlServer(socket_path, handler, socket_group=socket_group, peer_lookup=peer_lookup,
                                 **server_options)

        svc = cls(session.loop, server if socket_path is not None else None,
                  params=session.options.params, etc_params=etc_params,
                  state_dir=Path(state_dir) if state_dir is not None else None,
                  params_path=Path(params_path) if params_path is not None else None,
                  notifier=notifier, recorder=getattr(session, "recorder", None),
                  budget_requests=budget_requests, core_builder=core_builder,
                  inline_builds=inline_builds)
        if svc.server is not None:
            svc.server.open()
        session.loop.on_tick = svc.on_tick
        return svc

    @property
    def stop_requested(self) -> bool:
        return self._stop

    def close(self) -> None:
        """Answer what fits, close the socket, wait for a file being written, STOPPING=1."""
        if self.loop.on_tick == self.on_tick:
            self.loop.on_tick = self._chained
        self.changes.refuse_all("the daemon is stopping: the change was not put in force")
        if self._worker is not None:
            self._worker.shutdown(wait=True)   # a save in progress ends (atomic either way)
            self._worker = None
            self._finish_jobs()                # and is answered
        if self.server is not None:
            self.server.close()
        self._send_stopping()

    # -- the per-tick function -------------------------------------------------------------

    def on_tick(self, loop: ControlLoop) -> None:
        """The loop's ``on_tick`` hook. A bug here is logged and counted, never raised into
        the loop: the chair's control must carry on without its control socket."""
        if self._chained is not None:
            self._chained(loop)
        try:
            now = loop.clock.now_ns()
            if self._jobs:
                self._finish_jobs()
            if self._resets:
                self._finish_resets()
            if self.run is not None and self.run.terminal:
                self._finish_run()
            if self.server is not None:
                self.server.poll(now, budget_requests=self.budget_requests, budget_ns=self.budget_ns)
            if self.changes.busy:
                self.changes.poll(self._standby()[0])
            self._notify(now)
        except Exception:  # noqa: BLE001 - see docstring
            self.counters["tick_errors"] += 1
            if self.counters["tick_errors"] == 1 or self.counters["tick_errors"] % 1000 == 0:
                log.exception("control service failed in tick %d (%d times)", loop.tick,
                              self.counters["tick_errors"])

    def _notify(self, now_ns: int) -> None:
        n = self.notifier
        if n is None:
            return
        out = self.loop.last_output
        if out is not None:
            faults = out.safety.active_faults
            key = (out.safety.state, self.loop.request.assist_mode, faults[0].code if faults else None)
            if key != self._status_key:
                self._status_key = key
                if self._ready_sent:
                    n.status(self._status_line())
        if not self._ready_sent:
            self._ready_sent = True
            n.ready(self._status_line())
        if self.loop.request.stop:
            self._send_stopping()
        if self.pacer is not None and self.pacer.due(now_ns, self._healthy()):
            n.watchdog()

    def _healthy(self) -> bool:
        """The loop ran this period (we are called from it) and is not starving: fewer
        consecutive overruns than ``safety.overrun_fault_count``, the condition of the
        loop-starved row (LOOP_OVERRUN_FAULT). A fault the row latched does not stop the
        pings once the loop is fed again: a restart would clear, unasked, a FAULT that
        waits for the rider's reset at standstill."""
        return self.loop.timing.consecutive_overruns < self.params["safety.overrun_fault_count"]

    def _status_line(self) -> str:
        out = self.loop.last_output
        mode = self.loop.request.assist_mode.name.lower()
        if out is None:
            return f"STANDBY, assist {mode}: starting"
        faults = out.safety.active_faults
        text = f"{out.safety.state.name}, assist {mode}"
        return text + (f", {faults[0].code.name}: {faults[0].reason}" if faults else "")

    def _send_stopping(self) -> None:
        if self.notifier is not None and not self._stopping_sent:
            self._stopping_sent = True
            self.notifier.stopping("stopping: controlled stop, then exit")

    # -- dispatch ------------------------------------------------------------------------

    def _handle(self, req: Request, peer: Peer) -> Any:
        fn = self._handlers.get(req.cmd)
        if fn is None:
            raise RequestRefused(ErrorCode.REFUSED, f"{req.cmd} is not available in this version of hfmcd")
        return fn(req, peer)

    def _standby(self) -> tuple[bool, str]:
        state = self.loop.state.safety.state
        return state == SafetyState.STANDBY, state.name

    # -- status --------------------------------------------------------------------------

    def _status(self, _req: Request, _peer: Peer) -> EncodedJSON:
        """Built and encoded at most once per STATUS_MAX_AGE_NS of the loop's clock, however
        many clients ask (building and encoding it costs ~150 µs; ``tick`` says its age)."""
        now = self.loop.clock.now_ns()
        if self._status_cache is None or now - self._status_cache[0] >= STATUS_MAX_AGE_NS:
            self._status_cache = (now, EncodedJSON.of(self.status()))
        return self._status_cache[1]

    def status(self) -> dict[str, Any]:
        """What ``hfmcd status`` shows: the last period's decision and everything around it."""
        loop = self.loop
        out, ti = loop.last_output, loop.last_input
        result: dict[str, Any] = {
            "state": out.safety.state.name if out else SafetyState.STANDBY.name,
            "assist_mode": loop.request.assist_mode.name,
            "faults": [{"code": f.code.name, "action": f.action.name, "reason": f.reason, "latched": f.latched}
                       for f in (out.safety.active_faults if out else ())],
            "reason": out.safety.reason if out else "starting",
            "tick": out.tick if out else None,
            "uptime_s": loop.tick * self.period_ns * 1e-9,
        }
        if out is not None:
            result["motors"] = {"mode": out.motor_mode.name, "torque_l_nm": out.torque_l_nm,
                                "torque_r_nm": out.torque_r_nm, "limited": out.limited,
                                "assist_scale": out.safety.assist_scale}
            e = out.estimate
            result["estimate"] = {"speed_m_s": e.velocity_m_s, "pitch_rad": e.pitch_rad,
                                  "pitch_rate_rad_s": e.pitch_rate_rad_s, "slope_rad": e.slope_rad,
                                  "heading_rad": e.heading_rad, "rider_torque_est_nm": e.rider_torque_est_nm,
                                  "situation": e.situation.name}
        stale = self.params["safety.stale_periods"]
        counts = loop.builder.counts
        since = loop.state.ticks_since_valid
        result["nodes"] = {
            n.name: {"fresh": since[n] < stale, "ticks_since_valid": None if since[n] >= NEVER_SEEN else since[n],
                     "valid": counts.valid_by_node[n], "rejected": counts.rejected_by_node[n]}
            for n in NodeId}
        result["bus"] = {"state": ti.bus_state.name if ti else None, "frames": counts.frames,
                         "unknown_id": counts.unknown_id, "late": counts.late,
                         "last_reject": counts.last_reject or None}
        snap = loop.timing.snapshot()
        result["loop"] = {"rate_hz": 1e9 / self.period_ns, **{f: getattr(snap, f) for f in snap.__slots__}}
        result["record"] = self._record_status()
        result["calibrated"] = {"done": self.params["calibration.done"],
                                "override": self.params["calibration.override"]}
        if self.run is not None:
            result["commissioning"] = {k: v for k, v in self.run.describe().items() if k != "result"}
        result["params"] = {"differ_from_configuration": self._differ_count(),
                            "saved_to": str(self.params_path) if self.params_path else None,
                            "changes": self.changes.stats()}
        result["ipc"] = self.server.stats() if self.server is not None else None
        n = self.notifier
        if n is not None and n.enabled:
            result["systemd"] = {"sent": n.sent, "failures": n.send_failures,
                                 "watchdog_pings": self.pacer.pings if self.pacer else None,
                                 "watchdog_withheld": self.pacer.withheld if self.pacer else None}
        return result

    def _differ_count(self) -> int:
        if self._differ is None or self._differ[0] is not self.params:
            self._differ = (self.params, len(self.params.diff(self.etc_params)))
        return self._differ[1]

    def _record_status(self) -> dict[str, Any] | None:
        if self.recorder is None:
            return None
        st = self.recorder.stats()
        return {"file": st.current_path, "written": st.written, "drops": st.dropped,
                "rejected": st.rejected, "fault": st.fault}

    # -- parameters ----------------------------------------------------------------------

    def _param_list(self, _req: Request, _peer: Peer) -> EncodedJSON:
        if self._list_cache is None or self._list_cache[0] is not self.params:
            self._list_cache = (self.params, EncodedJSON.of(param_list(self.params)))
        return self._list_cache[1]

    def _param_set(self, req: Request, peer: Peer) -> PendingReply:
        """Answered once the change is in force (from ``from_tick`` on) or refused."""
        name, value = req.args["name"], req.args["value"]
        try:
            self._not_commissioning("param set")
        except RequestRefused as exc:
            self._record_refusal("param.set", {name: {"old": self.params.get(name), "new": value}}, exc, peer)
            raise
        pending = PendingReply()

        def answer(o: Outcome) -> dict[str, Any]:
            after = o.after if o.after is not None else o.before
            return {"name": name, "old": o.before[name], "value": after[name],
                    "changed": after[name] != o.before[name], "from_tick": self._from_tick(o)}

        self.submit({name: value}, "param.set", peer, pending=pending, answer=answer)
        return pending

    def submit(self, values: Mapping[str, Any], source: str, peer: Peer | None, *,
               pending: PendingReply | None = None, answer: Callable[[Outcome], Any] | None = None,
               then: Callable[[Outcome], None] | None = None, standby_only: str | None = None) -> None:
        """Queue a change of ``values`` (:mod:`hfmcd.runtime.rebuild`: built off the loop
        thread, in force from a tick boundary). Once decided: recorded on `/params` (with the
        tick it applies from, or the refusal), ``then(outcome)`` called, and ``pending``
        resolved with ``answer(outcome)`` or refused with the reason."""
        standby, state = self._standby()

        def done(o: Outcome) -> None:
            if o.error is not None:
                asked = {k: {"old": o.before.get(k), "new": v} for k, v in values.items() if o.before.get(k) != v}
                self._record_refusal(source, asked, o.error, peer)
            elif o.changes:
                self._applied(o, source, peer)
            if then is not None:
                then(o)
            if pending is not None:
                if o.error is not None:
                    _refuse(pending, source, o.error)
                else:
                    pending.resolve(answer(o) if answer is not None else None)

        self.changes.submit(Change(values, source, peer, standby, state, done, standby_only))

    def _swap(self, built: Built) -> int:
        """The builder's core in force from the next period (loop thread, tick boundary):
        a live change keeps the core's state (its layout does not depend on live
        parameters), a standby change starts estimation and control afresh (module
        docstring). Returns the first tick that runs it."""
        loop = self.loop
        if built.initial is not None:
            loop.state = carry_into(built.initial, loop.state)
        loop.core = built.core                      # type: ignore[assignment]
        self.params = built.params
        return loop.tick + 1

    def _applied(self, o: Outcome, source: str, peer: Peer | None) -> None:
        self.counters["param_changes"] += 1
        for k, c in o.changes.items():
            log.info("parameter %s: %r -> %r from tick %d (%s by %s)", k, c["old"], c["new"], o.from_tick, source,
                     peer.describe() if peer else "the daemon")
        self._record({"tick": o.from_tick, "source": source, "changes": o.changes, "accepted": True,
                      "restarted_estimation": o.restarted, **_who(peer)})

    def _from_tick(self, o: Outcome) -> int:
        """The first period with the change (a change to the values in force: the next)."""
        return o.from_tick if o.from_tick is not None else self.loop.tick + 1

    def _record_refusal(self, source: str, changes: dict[str, Any], exc: Exception, peer: Peer | None) -> None:
        self.counters["refused_writes"] += 1
        message = exc.message if isinstance(exc, RequestRefused) else str(exc)
        self._record({"tick": self.loop.tick + 1, "source": source, "changes": changes, "accepted": False,
                      "error": message, **_who(peer)})

    def _record(self, msg: dict[str, Any]) -> None:
        if not self.loop.recorder.write_batch([(ch.PARAMS, self.loop.clock.now_ns(), msg)]):
            self.counters["record_refused"] += 1   # the recorder counts the drop itself too

    # -- files, off the loop thread --------------------------------------------------------

    def _job(self, fn: Callable[[], Any], done: Callable[[Future[Any]], None]) -> None:
        if self._worker is None:
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hfmcd-files")
        self._jobs.append((self._worker.submit(fn), done))

    def _finish_jobs(self) -> None:
        still = []
        for fut, done in self._jobs:
            if fut.done():
                done(fut)
            else:
                still.append((fut, done))
        self._jobs = still

    def _file_job(self, what: str, fn: Callable[[], Any], answer: Callable[[Any], Any],
                  pending: PendingReply | None = None) -> PendingReply:
        """Run ``fn`` in the worker; reply ``answer(its result)`` in the loop thread, unless
        it returns DEFERRED (it has passed ``pending`` on). OSError and ConfigError become
        ``refused``; ParameterError and a file's bad values ``invalid_param``."""
        pending = pending or PendingReply()

        def done(fut: Future[Any]) -> None:
            try:
                result = answer(fut.result())
                if result is not DEFERRED:
                    pending.resolve(result)
            except Exception as exc:  # noqa: BLE001 - every failure is answered (_refuse)
                _refuse(pending, what, exc)

        self._job(fn, done)
        return pending

    def _need_state_dir(self, what: str, path: Path | None) -> Path:
        if path is None:
            raise RequestRefused(ErrorCode.REFUSED, f"{what}: hfmcd has no state directory (under systemd "
                                 "StateDirectory=hfmcd gives it /var/lib/hfmcd)")
        return path

    def _save(self, _req: Request, peer: Peer) -> PendingReply:
        path = self._need_state_dir("param save", self.params_path)
        params, ref = self.params, self.etc_params
        n = len(params.diff(ref))

        def write() -> None:
            path.parent.mkdir(mode=0o750, parents=True, exist_ok=True)
            save_config(path, params, reference=ref, header="hfmcd parameters saved by `hfmcd param save`; "
                                                            "read at start on top of the configuration file")

        def answer(_: None) -> dict[str, Any]:
            self.counters["saves"] += 1
            log.info("parameters saved to %s (%d differ from the configuration) by %s", path, n, peer.describe())
            return {"message": f"saved to {path}: {n} parameter(s) that differ from the configuration file",
                    "path": str(path), "parameters": n}

        return self._file_job(f"param save to {path}", write, answer)

    def _save_profile(self, req: Request, peer: Peer) -> PendingReply:
        name = check_profile_name(req.args["name"])
        directory = self._need_state_dir("param save --profile", self.profiles_dir)
        params, ref = self.params, self.etc_params

        def answer(path: Path) -> dict[str, Any]:
            log.info("rider profile %s saved to %s by %s", name, path, peer.describe())
            return {"message": f"saved rider profile {name} to {path}", "path": str(path)}

        return self._file_job(f"saving rider profile {name}",
                              lambda: save_profile(directory, name, params, reference=ref), answer)

    def _load_profile(self, req: Request, peer: Peer) -> PendingReply:
        """Read in the worker on top of the configuration; checked against the state when
        the reading is done, then built and put in force whole (every value the profile
        gives, so a change queued before it cannot leave one of its values behind), only
        while the chair is still in STANDBY."""
        name = check_profile_name(req.args["name"])
        directory = self._need_state_dir("param load", self.profiles_dir)
        base, schema = self.etc_params, self.params.schema
        source = f"param.load_profile {name}"
        pending = PendingReply()

        def answer(loaded: ParamSet) -> object:
            standby, state = self._standby()
            try:
                self._not_commissioning("param load")
                if not standby:
                    # a profile is a rider's whole set: never swapped under a rider, live
                    # parameters included
                    raise RequestRefused(ErrorCode.REFUSED, f"param load {name}: a rider profile loads only in "
                                         f"STANDBY (now {state}): select assist mode off and wait for STANDBY",
                                         {"state": state})
            except RequestRefused as exc:
                current = self.params
                self._record_refusal(source, {k: {"old": v, "new": w} for k, (v, w) in current.diff(loaded).items()},
                                     exc, peer)
                raise
            self.submit(loaded, source, peer, pending=pending, answer=lambda o: {
                "message": f"loaded rider profile {name}: {len(o.changes)} parameter(s) changed",
                "changes": o.changes, "from_tick": self._from_tick(o)},
                standby_only=f"param load {name}: a rider profile loads only in STANDBY, and the chair left it "
                             "before the profile was put in force: select assist mode off and wait for STANDBY")
            return DEFERRED

        return self._file_job(f"loading rider profile {name}",
                              lambda: load_profile(directory, name, schema, base=base), answer, pending)

    def _list_profiles(self, _req: Request, _peer: Peer) -> PendingReply | list[str]:
        if self.profiles_dir is None:
            return []
        return self._file_job("listing rider profiles", lambda: list_profiles(self.profiles_dir), lambda r: r)

    # -- mode, reset, stop ---------------------------------------------------------------

    def _mode(self, req: Request, peer: Peer) -> dict[str, Any]:
        wanted = req.args["mode"]
        mode = MODES.get(wanted.lower()) if isinstance(wanted, str) else None
        if mode is None:
            raise ParameterError("mode", wanted, f"must be one of {', '.join(MODES)}")
        old = self.loop.request.assist_mode
        if mode != old:
            self._not_commissioning("mode")
        if mode != AssistMode.OFF and not is_calibrated(self.params):
            raise RequestRefused(ErrorCode.REFUSED, f"assist mode {mode.name.lower()} refused: {NOT_CALIBRATED_REASON}",
                                 {"calibration.done": False, "calibration.override": False})
        self.loop.set_mode(mode)
        if mode != old:
            log.info("assist mode %s -> %s from tick %d by %s", old.name, mode.name, self.loop.tick + 1,
                     peer.describe())
        return {"message": f"assist mode {mode.name.lower()}", "mode": mode.name, "previous": old.name,
                "from_tick": self.loop.tick + 1}

    def _reset(self, _req: Request, peer: Peer) -> PendingReply | dict[str, Any]:
        """Answered once the safety state machine has seen the request: the period after
        this one decides, and says why when it refuses (not at standstill, cause persists)."""
        state = self.loop.state.safety.state
        if state not in _LATCHED:
            return {"message": f"nothing to reset: {state.name} has no latched fault", "cleared": False,
                    "state": state.name}
        log.info("reset requested in %s by %s", state.name, peer.describe())
        self.loop.request_reset()
        pending = PendingReply()
        self._resets.append((self.loop.tick + 1, pending))
        return pending

    def _finish_resets(self) -> None:
        out = self.loop.last_output
        if out is None:
            return
        waiting = []
        for tick, pending in self._resets:
            if out.tick < tick:
                waiting.append((tick, pending))
            elif out.safety.state in _LATCHED:
                pending.refuse(ErrorCode.REFUSED, out.safety.reason, {"state": out.safety.state.name})
            else:
                pending.resolve({"message": out.safety.reason, "cleared": True, "state": out.safety.state.name})
        self._resets = waiting

    # -- commissioning -------------------------------------------------------------------

    def _not_commissioning(self, what: str) -> None:
        if self.run is not None:
            raise RequestRefused(ErrorCode.REFUSED, f"{what}: refused while the {self.run.kind} is running "
                                 "(`hfmcd status` shows it; `commission.cancel` stops it)", {"running": self.run.kind})

    def _start_run(self, kind: str, peer: Peer) -> None:
        """The checks every run shares, then assist mode OFF (STANDBY stays STANDBY)."""
        self._not_commissioning(kind)
        standby, state = self._standby()
        if not standby:
            raise RequestRefused(ErrorCode.REFUSED, f"{kind} needs STANDBY (now {state}): select assist mode off "
                                 "and wait for STANDBY, at rest", {"state": state})
        if self.loop.request.stop:
            raise RequestRefused(ErrorCode.REFUSED, f"{kind}: the daemon is stopping")
        if self.changes.busy:
            # the run takes the core's seat; a core being built now would land in it
            raise RequestRefused(ErrorCode.REFUSED, f"{kind}: a parameter change is being put in force; "
                                 "try again in a moment")

    def _begin(self, run: CommissioningRun) -> dict[str, Any]:
        if self.loop.request.assist_mode != AssistMode.OFF:
            self.loop.set_mode(AssistMode.OFF)
        self.loop.core = run          # type: ignore[assignment]  # the run stands in for the core
        self.run = run
        self.last_runs[run.kind] = run
        log.info("%s started at tick %d by %s", run.kind, run.start_tick, run.peer.describe() if run.peer else "?")
        return {"message": f"{run.kind} started (assist mode off)", "kind": run.kind, "from_tick": run.start_tick}

    def _calibrate(self, req: Request, peer: Peer) -> dict[str, Any]:
        window = req.args.get("window_s")
        if window is not None and not (MIN_WINDOW_S <= window <= MAX_WINDOW_S):
            raise ParameterError("window_s", window, f"must be in [{MIN_WINDOW_S:g}, {MAX_WINDOW_S:g}] s")
        self._start_run(CALIBRATE, peer)
        cfg = calibration_config(self.params, self.period_ns * 1e-9, window)   # ParameterError names window_s
        run = CommissioningRun(CALIBRATE, CalibrationSession(cfg), self.loop.core, tick=self.loop.tick + 1,
                               max_torque_nm=0.0, peer=peer)
        result = self._begin(run)
        result.update(window_s=cfg.window_s, settle_s=cfg.settle_s)
        return result

    def _balance(self, req: Request, peer: Peer) -> dict[str, Any]:
        window, timeout = req.args.get("window_s"), req.args.get("timeout_s")
        if window is not None and not (MIN_BALANCE_WINDOW_S <= window <= MAX_BALANCE_WINDOW_S):
            raise ParameterError("window_s", window, f"must be in [{MIN_BALANCE_WINDOW_S:g}, "
                                 f"{MAX_BALANCE_WINDOW_S:g}] s")
        if timeout is not None and not (MIN_BALANCE_TIMEOUT_S <= timeout <= MAX_BALANCE_TIMEOUT_S):
            raise ParameterError("timeout_s", timeout, f"must be in [{MIN_BALANCE_TIMEOUT_S:g}, "
                                 f"{MAX_BALANCE_TIMEOUT_S:g}] s")
        self._start_run(BALANCE, peer)
        # φ̂ is the core's estimate from the corrected IMU; φ0 measured before a calibration
        # would be off by whatever the calibration later changes in the mounting pitch
        self._need_calibration(BALANCE, "φ0 is measured in the calibrated IMU's frame, the one the tip-over "
                                        "protection compares it in")
        cfg = balance_config(self.params, self.period_ns * 1e-9, window, timeout)
        if cfg.timeout_s <= cfg.window_s:
            raise ParameterError("timeout_s", cfg.timeout_s, f"must be longer than the window ({cfg.window_s:g} s)")
        run = CommissioningRun(BALANCE, BalanceSession(cfg), self.loop.core, tick=self.loop.tick + 1,
                               max_torque_nm=0.0, peer=peer)
        result = self._begin(run)
        result.update(window_s=cfg.window_s, timeout_s=cfg.timeout_s, min_lift_rad=cfg.min_lift_rad)
        return result

    def _need_calibration(self, kind: str, why: str) -> None:
        if not is_calibrated(self.params):
            raise RequestRefused(ErrorCode.REFUSED, f"{kind} needs a calibration first ({why}): run "
                                 "`hfmcd calibrate`, or set calibration.override")

    def _identify(self, _req: Request, peer: Peer) -> dict[str, Any]:
        self._start_run(IDENTIFY, peer)
        self._need_calibration(IDENTIFY, "the rider check is measured from the rim zeros")
        cfg = identification_config(self.params, self.period_ns * 1e-9)
        run = CommissioningRun(IDENTIFY, IdentificationSession(cfg), self.loop.core, tick=self.loop.tick + 1,
                               max_torque_nm=self.params["limits.max_torque_nm"], peer=peer)
        return self._begin(run)

    def _run_status(self, kind: str) -> dict[str, Any] | None:
        run = self.last_runs.get(kind)
        return None if run is None else run.describe()

    def _cancel(self, _req: Request, peer: Peer) -> dict[str, Any]:
        run = self.run
        if run is None:
            return {"message": "nothing to cancel: no calibration, balance or identification is running",
                    "cancelled": False}
        run.cancel(f"cancelled by {peer.describe()}")
        return {"message": f"{run.kind} cancelled: torque zero from the next period", "cancelled": True,
                "kind": run.kind}

    def _finish_run(self) -> None:
        """The run is over: the real core back in its seat, a calibration's or a balance's
        result applied (recorded on /params with the run's kind as its source)."""
        run = self.run
        assert run is not None
        self.run = None
        if self.loop.core is run:
            self.loop.core = run.core
        run.finished = True
        st = run.describe()
        log.info("%s ended at tick %s: %s", run.kind, run.end_tick, st["prompt"])
        if run.kind in (CALIBRATE, BALANCE) and st["state"] == "DONE":
            values = dict(run.status.result.parameters())    # type: ignore[union-attr]
            if run.kind == CALIBRATE:
                values["calibration.done"] = True
            run.applying = True
            self.submit(values, run.kind, run.peer, then=lambda o: _settle(run, o))

    def _identify_apply(self, req: Request, peer: Peer) -> PendingReply:
        if req.args["confirm"] is not True:
            raise RequestRefused(ErrorCode.REFUSED, "identify.apply needs confirm: true (the operator's confirmation)")
        self._not_commissioning("identify.apply")
        run = self.last_runs.get(IDENTIFY)
        st = run.status if run is not None else None
        if st is None or st.state.name != "DONE" or st.result is None or st.result.proposal is None:
            raise RequestRefused(ErrorCode.REFUSED, "identify.apply: no finished identification with a proposal "
                                 "(run `hfmcd identify` first)")
        if run.applied is not None:   # type: ignore[union-attr]
            raise RequestRefused(ErrorCode.REFUSED, "identify.apply: this proposal was applied already")
        if run.applying:   # type: ignore[union-attr]
            raise RequestRefused(ErrorCode.REFUSED, "identify.apply: this proposal is being applied")
        run.applying = True   # type: ignore[union-attr]
        pending = PendingReply()
        self.submit(dict(st.result.proposal.parameters), "identify", peer, pending=pending,
                    then=lambda o: _settle(run, o, keep_error=False), answer=lambda o: {   # type: ignore[arg-type]
                        "message": f"identification applied: {len(o.changes)} parameter(s) changed "
                                   "('hfmcd param save' keeps them)",
                        "changes": o.changes, "from_tick": self._from_tick(o)})
        return pending

    def _stop_cmd(self, _req: Request, peer: Peer) -> dict[str, Any]:
        log.info("stop requested by %s", peer.describe())
        self._stop = True
        return {"message": "stopping: the assist ramps to zero, the record is finished, then hfmcd exits"}


def _settle(run: CommissioningRun, o: Outcome, keep_error: bool = True) -> None:
    """A run's result is in force (``applied``: the changes) or refused (``apply_error``;
    not kept for ``identify.apply``, whose client gets the refusal and may ask again)."""
    run.applying = False
    if o.error is None:
        run.applied = o.changes
    elif keep_error:
        run.apply_error = o.error.message if isinstance(o.error, RequestRefused) else str(o.error)


DEFERRED = object()   # a file job's answer has handed its PendingReply on


def _refuse(pending: PendingReply, what: str, exc: Exception) -> None:
    """Answer ``pending`` with the error reply for ``exc``: ParameterError and a file's bad
    values ``invalid_param`` (naming the parameter), RequestRefused its own code, OSError
    and ConfigError ``refused``; anything else is a bug, logged and answered ``internal``."""
    if isinstance(exc, ParameterError):
        pending.refuse(ErrorCode.INVALID_PARAM, str(exc),
                       {"name": exc.name, "value": _plain(exc.value), "allowed": exc.allowed})
    elif isinstance(exc, RequestRefused):
        pending.refuse(exc.code, exc.message, exc.data)
    elif isinstance(exc, ConfigProblems):      # several bad values in a profile
        pending.refuse(ErrorCode.INVALID_PARAM, f"{what}: {exc}")
    elif isinstance(exc, (OSError, ConfigError)):  # no such profile, unreadable, bad YAML
        pending.refuse(ErrorCode.REFUSED, f"{what}: {exc}")
    else:
        log.error("control service: %s failed", what, exc_info=exc)
        pending.refuse(ErrorCode.INTERNAL, f"{what} failed inside hfmcd: {type(exc).__name__}: {exc}")


def _who(peer: Peer | None) -> dict[str, Any]:
    return {"peer_uid": peer.uid, "peer_pid": peer.pid} if peer is not None else {"peer_uid": None}


def _plain(v: Any) -> Any:
    return v if v is None or isinstance(v, (str, int, float, bool)) else repr(v)


__all__ = ["ControlService", "fresh_state", "MODES"]
