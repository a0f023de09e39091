"""The safety state machine: a pure ``update(state, inputs, tick) -> (state, decision)``.

Modelled on PX4's failsafe framework (src/modules/commander/failsafe/framework.cpp): every
interlock row of :mod:`hfmcd.safety.interlocks` is checked each period; a row whose
condition holds for its onset time becomes active with its action; the most severe active
action selects the state; each row clears by its own condition — after a hold time
(PX4's ``WhenConditionClears`` with a delay, so nothing chatters) or, when latched, only by
an operator reset at standstill with the cause gone (PX4's ``OnDisarm``/``Never``).

States (DESIGN.md section 6, ``SafetyState``)::

    STANDBY --all clear, standing still, mode != OFF for startup_s--> ACTIVE
    ACTIVE <--DERATE active / all DERATE rows clear for clear_hold_s--> DEGRADED
    ACTIVE, DEGRADED --SAFE_STOP--> SAFE_STOP --ramp done and standstill_s--> STANDBY
                                              (--> FAULT when a latched row is active;
                                               no ramp while an ``immediate`` row is active)
    any --FAULT--> FAULT; armed --ESTOP--> ESTOP
    FAULT, ESTOP --reset at standstill, latched causes gone--> STANDBY (CLEAR_FAULT sent)

"Armed" means ACTIVE, DEGRADED or SAFE_STOP: the states with torque to stop. Rows other
than ``always`` ones and DERATE/WARN ones only trip while armed; when not armed they block
the way to ACTIVE instead, evaluated on the clear side of their hysteresis.

Counting is in update calls: call ``update`` exactly once per control period.
"""

from __future__ import annotations

from itertools import compress, repeat
from operator import is_not
from typing import NamedTuple

from hfmcd.safety.codes import ACTION_STATE, Action, FaultCode
from hfmcd.safety.config import SafetyConfig
from hfmcd.safety.decision import Fault, SafetyDecision
from hfmcd.safety.inputs import SafetyInputs
from hfmcd.safety.interlocks import INTERLOCKS, Evidence, Group, Interlock, latches
from hfmcd.types import NODE_COUNT, AssistMode, MotorMode, NodeId, SafetyState

ARMED = frozenset({SafetyState.ACTIVE, SafetyState.DEGRADED, SafetyState.SAFE_STOP})
LATCHED_STATES = frozenset({SafetyState.FAULT, SafetyState.ESTOP})
_SATURATE = 1 << 30


class RowState(NamedTuple):
    """Per-interlock memory."""

    active: bool = False
    latched: bool = False
    onset: int = 0        # consecutive periods the condition held (saturates at the onset)
    clear: int = 0        # consecutive periods clear while active and not latched
    reason: str = ""      # the last line the detector gave while its condition held


IDLE = RowState()
_NONES = repeat(None)
_IDLES = repeat(IDLE)


class SafetyMonitorState(NamedTuple):
    """Everything the monitor remembers between periods (a plain value: replay is exact)."""

    state: SafetyState
    rows: tuple[RowState, ...]
    reject_level: tuple[float, ...]   # rejection bucket per NodeId [frames]
    assist_scale: float
    ready_ticks: int                  # consecutive periods all clear and standing still
    standstill_ticks: int             # consecutive periods |v̂| < standstill_m_s, motors fresh
    reset_held: bool                  # last period's request.reset (a reset is its rising edge)
    grace_ticks: int                  # periods left in which motor latches are ignored
    clear_fault_ticks: int            # periods left to send CLEAR_FAULT
    cause: FaultCode                  # what drove the machine into its present state
    since_tick: int                   # tick at which the present state was entered


class SafetyMonitor:
    """Design object of the safety state machine (block pattern of docs/architecture.md).

    >>> mon = SafetyMonitor(SafetyConfig())
    >>> s = mon.initial_state()
    >>> s, decision = mon.update(s, SafetyInputs(), tick=0)
    >>> decision.state.name, decision.assist_scale, decision.motor_mode.name
    ('STANDBY', 0.0, 'DISABLED')
    """

    def __init__(self, config: SafetyConfig | None = None,
                 interlocks: tuple[Interlock, ...] = INTERLOCKS) -> None:
        cfg = config if config is not None else SafetyConfig()
        self.config = cfg
        self.interlocks = interlocks
        self._onset = tuple(cfg.ticks(getattr(cfg, r.onset)) if r.onset else 1 for r in interlocks)
        self._clear_hold = cfg.ticks(cfg.clear_hold_s)
        self._startup = cfg.ticks(cfg.startup_s)
        self._standstill = cfg.ticks(cfg.standstill_s)
        self._grace = cfg.ticks(cfg.clear_fault_grace_s) if cfg.clear_fault_grace_s > 0 else 0
        self._leak = cfg.rejected_leak_frames_s * cfg.dt_s
        self._ramp_step = cfg.dt_s / cfg.safe_stop_ramp_s
        self._rise_step = cfg.dt_s / cfg.scale_rise_s if cfg.scale_rise_s > 0 else 1.0
        self._actions = {m: tuple(r.action_for(m) for r in interlocks) for m in AssistMode}
        self._can_trip = {
            (armed, m): tuple(not r.gate_only and (armed or r.always or a <= Action.DERATE)
                              for r, a in zip(interlocks, self._actions[m]))
            for armed in (False, True) for m in AssistMode
        }
        self._detects = tuple(r.detect for r in interlocks)
        self._immediate = frozenset(r.code for r in interlocks if r.immediate)
        self._path_failed = frozenset(r.code for r in interlocks if r.motor_path)
        self._idle_rows = (IDLE,) * len(interlocks)
        # rows sharing a group check (Interlock.group), and the rows checked alone
        groups: dict[Group, list[int]] = {}
        for i, r in enumerate(interlocks):
            if r.group is not None:
                groups.setdefault(r.group, []).append(i)
        self._groups = tuple((check, tuple(ix)) for check, ix in groups.items())
        self._alone = tuple(i for i, r in enumerate(interlocks) if r.group is None)
        self._indices = range(len(interlocks))

    def initial_state(self) -> SafetyMonitorState:
        """Switch-on: STANDBY, nothing active, assist scale 0."""
        return SafetyMonitorState(
            state=SafetyState.STANDBY, rows=self._idle_rows,
            reject_level=(0.0,) * NODE_COUNT, assist_scale=0.0, ready_ticks=0, standstill_ticks=0,
            reset_held=False, grace_ticks=0, clear_fault_ticks=0, cause=FaultCode.NONE, since_tick=0)

    def update(self, state: SafetyMonitorState, inputs: SafetyInputs,
               tick: int) -> tuple[SafetyMonitorState, SafetyDecision]:
        """One control period: check every interlock, rank, step the state machine."""
        cfg, x, prev = self.config, inputs, state
        mode = x.request.assist_mode
        armed = prev.state in ARMED
        leak = self._leak
        if any(x.rejected) or any(prev.reject_level):
            levels = tuple(max(0.0, lvl - leak) + max(0, n) for lvl, n in zip(prev.reject_level, x.rejected))
        else:
            levels = prev.reject_level   # all buckets empty and nothing rejected: the common case
        ev = Evidence(x, levels, prev.grace_ticks > 0)

        rows, active, blocking, derate, latched_any, cause_present = self._check_rows(
            ev, prev.rows, self._actions[mode], self._can_trip[(armed, mode)])

        # Standstill needs a speed we can trust: both motor nodes fresh.
        v = x.speed_m_s
        fresh = x.ticks_since_valid[NodeId.MOTOR_L] < cfg.stale_periods and \
            x.ticks_since_valid[NodeId.MOTOR_R] < cfg.stale_periods
        still = fresh and abs(v) < cfg.standstill_m_s
        standstill_ticks = min(prev.standstill_ticks + 1, _SATURATE) if still else 0
        at_standstill = standstill_ticks >= self._standstill

        pressed = x.request.reset
        reset_edge = pressed and not prev.reset_held
        grace_ticks = max(0, prev.grace_ticks - 1)
        clear_left = prev.clear_fault_ticks
        note = None
        top = active[0].action if active else Action.NONE
        new = prev.state
        scale = 0.0

        if prev.state in LATCHED_STATES:
            if top == Action.ESTOP:
                new = SafetyState.ESTOP
            if reset_edge:
                if not at_standstill:
                    note = (f"reset refused: not at standstill (speed {v:.3f} m/s; needs |v| < "
                            f"{cfg.standstill_m_s:g} m/s for {cfg.standstill_s:g} s with both motors fresh)")
                elif cause_present is not None:
                    note = f"reset refused: cause persists: {cause_present}"
                else:
                    new = SafetyState.STANDBY
                    rows = tuple(IDLE if r.latched else r for r in rows)
                    active = [f for f in active if not f.latched]
                    latched_any = False
                    grace_ticks = self._grace
                    clear_left = cfg.clear_fault_repeat
                    note = "reset accepted at standstill: CLEAR_FAULT sent to the motors"
        elif top >= Action.FAULT:
            new = ACTION_STATE[top]
        elif prev.state == SafetyState.SAFE_STOP:
            scale = self._ramp_down(prev.assist_scale)
            if scale == 0.0 and at_standstill:
                new = SafetyState.FAULT if latched_any else SafetyState.STANDBY
        elif prev.state in ARMED:
            new = ACTION_STATE[top] if top >= Action.DERATE else SafetyState.ACTIVE
            if new == SafetyState.SAFE_STOP:
                scale = self._ramp_down(prev.assist_scale)

        if new == SafetyState.SAFE_STOP and scale > 0.0 and self._cuts(active):
            scale = 0.0   # an untrustworthy controller output is not ramped out: cut at once

        sending_clear = clear_left > 0
        clear_left = max(0, clear_left - 1)
        ready = blocking is None and still and grace_ticks == 0 and not sending_clear
        ready_ticks = min(prev.ready_ticks + 1, _SATURATE) if ready and new == prev.state else 0
        if new == SafetyState.STANDBY == prev.state and ready_ticks >= self._startup:
            new = SafetyState.DEGRADED if top == Action.DERATE else SafetyState.ACTIVE

        if new in (SafetyState.ACTIVE, SafetyState.DEGRADED):
            target = derate if new == SafetyState.DEGRADED else 1.0
            scale = target if target <= prev.assist_scale else self._ramp_up(prev.assist_scale, target)

        transition = new != prev.state
        cause = prev.cause
        if transition:
            escalated = new in (SafetyState.DEGRADED, SafetyState.SAFE_STOP, SafetyState.FAULT, SafetyState.ESTOP)
            cause = (active[0].code if active else prev.cause) if escalated else FaultCode.NONE
        fault_code = active[0].code if active else (cause if (new == SafetyState.SAFE_STOP or new in LATCHED_STATES)
                                                    else FaultCode.NONE)

        if note is not None:
            reason = note
        elif new == SafetyState.STANDBY:
            reason = self._waiting_reason(x, blocking, still, grace_ticks > 0 or sending_clear, ready_ticks)
        elif active:
            reason = active[0].reason
        elif new == SafetyState.SAFE_STOP:
            reason = f"controlled stop after {cause.name}: speed {v:.3f} m/s, assist scale {scale:.3f}"
        else:
            reason = "all interlocks clear"

        if sending_clear:
            motor_mode = MotorMode.CLEAR_FAULT
        elif new in (SafetyState.ACTIVE, SafetyState.DEGRADED):
            motor_mode = MotorMode.TORQUE
        elif new == SafetyState.SAFE_STOP and scale > 0.0:
            # the assist ramps out through the torque path; then the motors damp (DAMPING
            # ignores the torque field, so it cannot carry the ramp)
            motor_mode = MotorMode.TORQUE
        else:
            motor_mode = self._resting_mode(new, mode, active)

        next_state = SafetyMonitorState(
            state=new, rows=rows, reject_level=levels, assist_scale=scale, ready_ticks=ready_ticks,
            standstill_ticks=standstill_ticks, reset_held=pressed, grace_ticks=grace_ticks,
            clear_fault_ticks=clear_left, cause=cause, since_tick=tick if transition else prev.since_tick)
        decision = SafetyDecision(
            state=new, assist_scale=scale, motor_mode=motor_mode, active_faults=tuple(active), reason=reason,
            transition=transition, requests_clear_fault=sending_clear, fault_code=fault_code)
        return next_state, decision

    def _resting_mode(self, state: SafetyState, mode: AssistMode, active: list[Fault]) -> MotorMode:
        """The motors' mode when no assist torque flows (docs/safety.md, "Reactions").

        A reaction must never leave the chair worse off than no reaction: on a slope a
        DISABLED chair free-wheels. So the motors DAMP — their own speed loop, which needs no
        estimate from the daemon and holds the chair where it comes to rest — in SAFE_STOP,
        FAULT, ESTOP and while STANDBY waits to arm, and are DISABLED only when the motor
        path itself has failed (a node reporting a fault) or the rider chose no assist
        (STANDBY with the mode OFF: a manual chair, free to push).
        """
        path_failed = self._path_failed
        if path_failed and any(f.code in path_failed for f in active):
            return MotorMode.DISABLED
        if state == SafetyState.STANDBY and mode == AssistMode.OFF:
            return MotorMode.DISABLED
        return MotorMode.DAMPING

    def _cuts(self, active: list[Fault]) -> bool:
        """Whether an active row asks for its stop without the ramp (Interlock.immediate)."""
        immediate = self._immediate
        return any(f.code in immediate for f in active)

    def _ramp_down(self, scale: float) -> float:
        """SAFE_STOP ramp: down by dt/safe_stop_ramp_s a period; the 1e-9 snap absorbs the
        rounding of repeated subtraction, so 1 -> 0 takes exactly safe_stop_ramp_s."""
        scale -= self._ramp_step
        return 0.0 if scale < 1e-9 else scale

    def _ramp_up(self, scale: float, target: float) -> float:
        """Soft start and derate release: up by dt/scale_rise_s a period, to ``target``."""
        scale += self._rise_step
        return target if scale > target - 1e-9 else scale

    def _check_rows(self, ev: Evidence, prev_rows: tuple[RowState, ...], actions: tuple[Action, ...],
                    can_trip: tuple[bool, ...]) -> tuple[tuple[RowState, ...], list[Fault], str | None,
                                                         float, bool, str | None]:
        """Step every row: onset, activation, latch, clear hold. PX4's checkFailsafe per row.

        Returns the new row states, the active faults (most severe first, ties in table
        order), the first reason that blocks activation (a SAFE_STOP-or-worse condition),
        the lowest DERATE scale, whether any row is latched, and the first reason of a
        latched row whose cause persists (motor-clearable rows excepted: CLEAR_FAULT is
        what clears them).

        Cost: a group check proves a whole group of rows clear in one call (their detectors
        are not run), and only rows with a condition or a memory are stepped; every other
        row is idle and stays so.
        """
        cfg = self.config
        detects = self._detects
        idle = prev_rows is self._idle_rows
        whys: list[str | None] = [None] * len(detects)
        # Each row's strict flag: active (stay until well clear) or cannot trip here.
        for check, ix in self._groups:
            if not check(ev, cfg):
                for i in ix:
                    whys[i] = detects[i](ev, cfg, not can_trip[i] or (not idle and prev_rows[i].active))
        for i in self._alone:
            whys[i] = detects[i](ev, cfg, not can_trip[i] or (not idle and prev_rows[i].active))
        # the rows with a condition now or a memory from before, in table order (C-level scans)
        held = compress(self._indices, map(is_not, whys, _NONES))
        if idle:
            busy = list(held)
            if not busy:
                return self._idle_rows, [], None, 1.0, False, None
        else:
            busy = sorted({*held, *compress(self._indices, map(is_not, prev_rows, _IDLES))})
        rows = list(prev_rows)
        ranked: list[tuple[int, int, Fault]] = []
        blocking: str | None = None
        derate = 1.0
        latched_any = False
        cause_present: str | None = None
        clear_hold = self._clear_hold
        interlocks, onsets = self.interlocks, self._onset
        all_idle = True
        for i in busy:
            row, rs, action, trip_ok = interlocks[i], prev_rows[i], actions[i], can_trip[i]
            why = whys[i]
            if why is None:
                if not rs.active:
                    rows[i] = IDLE
                    continue
                if rs.latched:
                    rs = rs._replace(onset=0)
                elif not trip_ok or rs.clear + 1 >= clear_hold:
                    rows[i] = IDLE
                    continue
                else:
                    rs = RowState(True, False, 0, rs.clear + 1, rs.reason)
            else:
                if blocking is None and action >= Action.SAFE_STOP:
                    blocking = why
                onset = min(rs.onset + 1, onsets[i])
                if rs.active and not rs.latched and not trip_ok:
                    # The stop it asked for is over (PX4: removed on disarm); now it only blocks.
                    rows[i] = RowState(False, False, onset, 0, "")
                    all_idle = False
                    continue
                if rs.active:
                    rs = RowState(True, rs.latched or latches(row, action), onset, 0, why)
                elif trip_ok and onset >= onsets[i]:
                    rs = RowState(True, latches(row, action), onset, 0, why)
                else:
                    rows[i] = RowState(False, False, onset, 0, "")
                    all_idle = False
                    continue
            rows[i] = rs
            all_idle = False
            if rs.latched:
                latched_any = True
                action = max(action, Action.SAFE_STOP)   # a latch outranks a later mode change
                if why is not None and cause_present is None and not row.motor_clearable:
                    cause_present = why
            elif action == Action.DERATE and row.scale is not None:
                derate = min(derate, row.scale(ev, cfg))
            shown = why if why is not None else rs.reason + (" [cause gone]" if rs.latched else " [clearing]")
            ranked.append((-action, i, Fault(row.code, action, shown, rs.latched)))
        ranked.sort(key=lambda t: (t[0], t[1]))
        new_rows = self._idle_rows if all_idle else tuple(rows)
        return new_rows, [f for _, _, f in ranked], blocking, derate, latched_any, cause_present

    def _waiting_reason(self, x: SafetyInputs, blocking: str | None, still: bool, clearing: bool,
                        ready_ticks: int) -> str:
        """Why STANDBY has not become ACTIVE yet (switch-on behaviour, ISO 7176-14 8.3)."""
        cfg = self.config
        if x.request.assist_mode == AssistMode.OFF:
            return "waiting: assist mode OFF"
        if x.request.stop:
            return "waiting: operator stop request held"
        if blocking is not None:
            return f"waiting: {blocking}"
        if clearing:
            return "waiting: motors confirming CLEAR_FAULT"
        if not still:
            return f"waiting: not at standstill (speed {x.speed_m_s:.3f} m/s, limit {cfg.standstill_m_s:g} m/s)"
        return f"waiting: all clear for {ready_ticks} of {self._startup} periods"
