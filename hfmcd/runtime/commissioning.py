"""Commissioning sessions inside the running daemon (layer L4): ``hfmcd calibrate``,
``hfmcd calibrate --balance`` and ``hfmcd identify`` (docs/commissioning.md, "In the daemon").

A :class:`CommissioningRun` joins one pure session of :mod:`hfmcd.commissioning` to the
control loop. While it runs it stands in for the loop's core (``loop.core``, the same seam
a parameter change uses): each period ``step(state, tick_input)`` runs the real core first
(estimation and the safety monitor as always), then feeds the session *the same period's*
tick input, as the bus delivered it (the sessions measure raw readings: a second
calibration measures the offsets again, not what is left of them), and the core's output.

* Calibration commands nothing: the core's output goes out unchanged (STANDBY, DISABLED).
* The wheelie balance (φ0 of (4.5)) commands nothing either: the rider, with an attendant
  behind the chair, holds it on its rear wheels with the motors off; the session reads the
  core's estimate φ̂ (of the corrected readings: the frame the tip-over protection compares
  with φ0) and the raw rim torques less the calibrated zeros.
* Identification commands the session's excitation torques, in ``MotorMode.TORQUE``, each
  clamped to ``limits.max_torque_nm`` (the session's own bound is 8 N·m, rate-limited to
  80 N·m/s). The safety machine stays in STANDBY (assist mode OFF), where most interlocks
  only *block* arming; so that none is bypassed, a **shadow safety monitor** — the daemon's
  own :class:`~hfmcd.safety.SafetyMonitor`, same configuration — runs beside it as if the
  chair were ACTIVE in the conventional mode, fed the same inputs the core's monitor gets.
  Any row of it asking for a derate or worse (node stale or rejected, motor fault or
  timeout, overspeed, downhill, tip-over, rim disagreement, loop overruns, bus
  error-passive or bus-off, supply voltage, motor temperature), any active row of the real
  monitor (:func:`~hfmcd.commissioning.safety_event_reason`), a real state other than
  STANDBY, or the operator's stop request aborts the session *in that period*: the period's
  command is the core's own (zero torque, DISABLED), and so is every one after it. The
  session's own bounds (rider torque on a rim beyond 3 N·m, speed 0.75 m/s, travel 1.5 m,
  heading 1.2 rad, frame pitch, a node without a valid sample, 60 s) abort it the same way.

The daemon's control service starts a run, answers its status, restores the real core once
it is over and applies a result through the validated parameter path.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from hfmcd.commissioning import (
    BalanceConfig,
    BalanceSession,
    CalibrationConfig,
    CalibrationSession,
    IdentificationConfig,
    IdentificationSession,
    Measured,
    ProposalConfig,
    SessionState,
    SessionStatus,
    safety_event_reason,
)
from hfmcd.core import Core, CoreState, TickOutput
from hfmcd.params.schema import ParamSet
from hfmcd.safety import SafetyInputs, SafetyMonitor
from hfmcd.safety.codes import Action
from hfmcd.types import AssistMode, MotorMode, OperatorRequest, SafetyState, TickInput

CALIBRATE, BALANCE, IDENTIFY = "calibrate", "balance", "identify"
KINDS = (CALIBRATE, BALANCE, IDENTIFY)
_SHADOW_REQUEST = OperatorRequest(AssistMode.CONVENTIONAL)


def calibration_config(params: ParamSet, dt: float, window_s: float | None = None) -> CalibrationConfig:
    """The calibration's configuration for the daemon's parameters (chair, period) and an
    averaging window (None: the session's default, 2 s)."""
    from hfmcd.params.mapping import core_config

    chair = core_config(params).chair
    kw: dict[str, Any] = {} if window_s is None else {"window_s": float(window_s)}
    return CalibrationConfig(dt=dt, chair=chair, **kw)


def balance_config(params: ParamSet, dt: float, window_s: float | None = None,
                   timeout_s: float | None = None) -> BalanceConfig:
    """The wheelie balance's configuration: the chair (its J_theta, r give the default m g l
    of the torque correction), the calibrated rim zeros, the steady window (None: 2 s) and
    the time allowed for the tip-back and the held window (None: 60 s)."""
    from hfmcd.params.mapping import core_config

    kw: dict[str, Any] = {k: float(v) for k, v in (("window_s", window_s), ("timeout_s", timeout_s))
                          if v is not None}
    return BalanceConfig(dt=dt, chair=core_config(params).chair, rim_offset_l_nm=params["rim.offset_l_nm"],
                         rim_offset_r_nm=params["rim.offset_r_nm"], **kw)


def identification_config(params: ParamSet, dt: float) -> IdentificationConfig:
    """The identification's configuration: the chair, the calibrated rim zeros and pitch
    gyro bias (the rider threshold is measured from them), and the assist design the
    proposal is for (the sensorless assist's J_M, B_M, A and the observer cut-off)."""
    from hfmcd.params.mapping import core_config

    chair = core_config(params).chair
    proposal = ProposalConfig(J_M=params["sensorless.J_M"], B_M=params["sensorless.B_M"], A=params["sensorless.A"],
                              dob_cutoff_rad_s=params["observer.dob_cutoff_rad_s"])
    return IdentificationConfig(dt=dt, chair=chair, rim_offset_l_nm=params["rim.offset_l_nm"],
                                rim_offset_r_nm=params["rim.offset_r_nm"],
                                pitch_gyro_bias_rad_s=params["imu.pitch_gyro_bias_rad_s"], proposal=proposal)


class CommissioningRun:
    """One calibration or identification in the daemon; see the module docstring.

    ``kind``: CALIBRATE, BALANCE or IDENTIFY; ``core``: the loop's core when it started (restored
    afterwards); ``tick``: the first period it sees. ``status`` is the session's latest
    (None before its first period); ``terminal`` once it is over (done, refused, aborted
    or cancelled).
    """

    def __init__(self, kind: str, session: CalibrationSession | BalanceSession | IdentificationSession, core: Core, *,
                 tick: int, max_torque_nm: float, peer: Any = None) -> None:
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, not {kind!r}")
        self.kind = kind
        self.session = session
        self.core = core
        self.peer = peer
        self.start_tick = tick
        self.end_tick: int | None = None
        self.max_torque_nm = max_torque_nm
        self.status: SessionStatus | None = None
        self.applied: dict[str, Any] | None = None     # the parameter changes made from its result
        self.apply_error: str | None = None
        self.applying = False                          # its result is being built and put in force
        self.finished = False                          # the service has handled its end
        self._cancel: str | None = None
        self._shadow = SafetyMonitor(core.safety.config) if kind == IDENTIFY else None
        self._shadow_state = (self._shadow.initial_state()._replace(state=SafetyState.ACTIVE, assist_scale=1.0)
                              if self._shadow is not None else None)
        self.commanded_ticks = 0                        # periods with an excitation torque sent

    # -- the stand-in for the loop's core ------------------------------------------------
    @property
    def terminal(self) -> bool:
        return self._cancel is not None or (self.status is not None and self.status.state.terminal)

    def cancel(self, reason: str) -> None:
        """Stop from the next period on (zero torque); the status says ``reason``."""
        if not self.terminal:
            self._cancel = reason

    def step(self, state: CoreState, t: TickInput) -> tuple[CoreState, TickOutput]:
        """The loop's ``core.step`` while the run lasts."""
        state, out = self.core.step(state, t)
        if self.terminal:
            return state, out
        if self.kind == CALIBRATE:
            self.status = self.session.step(t)            # type: ignore[call-arg]
        elif self.kind == BALANCE:
            self.status = self.session.step(t, out.estimate)   # type: ignore[call-arg]
        else:
            event = self._safety_event(state, t, out)
            tl, tr, self.status = self.session.step(t, out.estimate, event)   # type: ignore[misc]
            if not self.status.state.terminal:
                lim = self.max_torque_nm
                out = out._replace(torque_l_nm=max(-lim, min(lim, tl)), torque_r_nm=max(-lim, min(lim, tr)),
                                   motor_mode=MotorMode.TORQUE)
                self.commanded_ticks += 1
        if self.status.state.terminal:
            self.end_tick = t.tick
        return state, out

    def _safety_event(self, state: CoreState, t: TickInput, out: TickOutput) -> str | None:
        """Why the excitation must stop this period (module docstring), or None."""
        if t.request.stop:
            return "operator stop requested"
        d = out.safety
        if d.state != SafetyState.STANDBY:
            return f"safety state {d.state.name}: {d.reason}"
        real = safety_event_reason(d)
        if real is not None:
            return real
        assert self._shadow is not None
        corrected = self.core.correction.apply(t) if self.core.correction is not None else t
        e = out.estimate
        inputs = SafetyInputs.from_tick(
            corrected, state.ticks_since_valid, speed_m_s=e.velocity_m_s, pitch_rad=e.pitch_rad,
            pitch_rate_rad_s=e.pitch_rate_rad_s, slope_rad=e.slope_rad, rider_torque_est_nm=e.rider_torque_est_nm,
            torque_limited=False)
        inputs = dataclasses.replace(inputs, request=_SHADOW_REQUEST)
        self._shadow_state, shadow = self._shadow.update(self._shadow_state, inputs, t.tick)
        for f in shadow.active_faults:
            if f.action >= Action.DERATE:
                return f"{f.code.name} (armed interlock): {f.reason}"
        return None

    def __getattr__(self, name: str) -> Any:
        # everything else (config, initial_state, blocks) is the real core's
        return getattr(self.core, name)

    # -- for the control socket ----------------------------------------------------------
    def describe(self) -> dict[str, Any]:
        """The run as ``calibrate.status`` / ``identify.status`` answer it (JSON)."""
        st = self.status
        if self._cancel is not None and (st is None or not st.state.terminal):
            state, phase, prompt = "ABORTED", st.phase if st else "start", f"cancelled: {self._cancel}"
            refusal: dict[str, Any] | None = {"code": "CANCELLED", "message": self._cancel, "tick": self.end_tick}
            progress = st.progress if st else 0.0
        elif st is None:
            state, phase, prompt, refusal, progress = "RUNNING", "start", "starting", None, 0.0
        else:
            state, phase, prompt, progress = st.state.name, st.phase, st.prompt, st.progress
            refusal = None if st.refusal is None else {"code": st.refusal.code.name, "message": st.refusal.message,
                                                       "tick": st.refusal.tick}
        result = None
        if st is not None and st.result is not None:
            result = _RESULT_JSON[self.kind](st.result)
        # terminal for a client only once its result is in force (or refused): it reads
        # ``applied`` next, and may ask for an assisting mode on the strength of it
        return {"kind": self.kind, "state": state, "terminal": self.terminal and not self.applying,
                "phase": phase, "prompt": prompt,
                "progress": progress, "start_tick": self.start_tick, "end_tick": self.end_tick,
                "refusal": refusal, "result": result, "applied": self.applied, "apply_error": self.apply_error}


# -- results as JSON ---------------------------------------------------------------------

def _measured(m: Measured | None) -> dict[str, Any] | None:
    if m is None:
        return None
    return {"value": m.value, "std_error": m.std_error,
            "windows": [w._asdict() for w in m.windows]}


def calibration_json(r: Any) -> dict[str, Any]:
    """A CalibrationResult: every value with its standard error and window, and the
    parameters it sets."""
    fields = ("pitch_gyro_bias_rad_s", "yaw_gyro_bias_rad_s", "mount_pitch_rad", "accel_z_offset_m_s2",
              "rim_offset_l_nm", "rim_offset_r_nm", "apparent_tilt_rad", "ground_slope_rad")
    out: dict[str, Any] = {f: _measured(getattr(r, f)) for f in fields}
    out["method"] = r.method
    out["parameters"] = r.parameters()
    return out


def balance_json(r: Any) -> dict[str, Any]:
    """A BalanceResult: φ0 with its standard error and window, the terms that made it
    (held pitch, mean torque and acceleration, their correction and what the guess of m g l
    may cost of it) and the parameter it sets."""
    out: dict[str, Any] = {"phi0_rad": _measured(r.phi0_rad)}
    out.update({f: getattr(r, f) for f in ("mean_pitch_rad", "mean_torque_nm", "mean_accel_m_s2", "correction_rad",
                                           "correction_bound_rad", "pitch_std_rad")})
    out["parameters"] = r.parameters()
    return out


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _axis(a: Any) -> dict[str, Any] | None:
    if a is None:
        return None
    f = a.fit
    return {"J": f.J, "J_std": f.J_std, "J_ci": list(a.J_ci), "B": f.B, "B_std": f.B_std, "B_ci": list(a.B_ci),
            "rolling_nm": _finite(f.rolling_nm), "offset_nm": _finite(f.offset_nm), "delay_s": f.delay_s,
            "load_coupling": f.load_coupling, "residual_rms_nm": f.residual_rms_nm, "samples": f.samples}


def identification_json(r: Any) -> dict[str, Any]:
    """An IdentificationResult: each axis's estimate with its 95 % intervals, the proposal
    with the design metrics at the estimate and at the box's lower corner, and the
    robust-stability verdict."""
    p = r.proposal
    proposal = None
    if p is not None:
        proposal = {"parameters": dict(p.parameters), "J_n": p.J_n, "B_n": p.B_n, "J_box": list(p.J_box),
                    "B_box": list(p.B_box), "metrics": dataclasses.asdict(p.metrics),
                    "worst_case": dataclasses.asdict(p.worst_case), "robust": dataclasses.asdict(p.robust),
                    "stable": p.stable}
    return {"forward": _axis(r.forward), "yaw": _axis(r.yaw), "proposal": proposal, "pitch_note": r.pitch_note}


_RESULT_JSON = {CALIBRATE: calibration_json, BALANCE: balance_json, IDENTIFY: identification_json}

__all__ = ["BALANCE", "CALIBRATE", "IDENTIFY", "KINDS", "CommissioningRun", "balance_config", "balance_json",
           "calibration_config", "calibration_json", "identification_config", "identification_json"]
