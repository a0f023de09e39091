"""The centre-of-gravity angle φ0 of (4.5), from a held wheelie balance (L1, pure).

Why not at rest: on the casters the frame's pitch is set by the ground and the casters
carry whatever torque the CoG puts on them; no sensor of the chair sees that load, so a
static reading says nothing about where the CoG lies (docs/commissioning.md). At the
balance point of a wheelie it does: with the casters up, the pitch equation (3.3) averaged
over a steady window (⟨φ̈⟩, ⟨φ̇⟩ ≈ 0, pitch near φ0) reads

    −m l r ⟨θ̈⟩ − m g l sin(φ̄ − φ0) = τ̄         (τ = motor + rim torque, both wheels)

so  φ0 = φ̄ + τ̄/(m g l) + r⟨θ̈⟩/g,   since m l r/(m g l) = r/g exactly.

τ̄ is what the rider (or an attendant's push through the rims) needs to hold the balance
against rolling resistance — a few N·m — and the only term that needs the chair's m g l,
which is not measured: ``mgl_nm_per_rad`` (default from the chair model,
(J_theta/r²)·g·``cog_distance_m``, l = 0.45 m assumed; the wheels' mass in J_theta/r²
and the guess of l make it uncertain by about ±35 %, so the correction's error is 35 % of
its size, reported as ``correction_bound_rad``). r⟨θ̈⟩ = (v̂_end − v̂_start)/T is measured.

Procedure: the rider (motors off, an attendant standing behind) tips the chair back,
holds the balance as still as they can for longer than ``window_s``, then lowers the
casters. Of the windows that are a wheelie throughout (φ̂ above its start by
``min_lift_rad``) and within the bounds (|τ̄| ≤ ``max_mean_torque_nm``, |mean
acceleration| ≤ ``max_accel_m_s2``, |v̄| ≤ ``max_speed_m_s``, pitch standard deviation ≤
``max_pitch_std_rad``), the steadiest (least pitch spread) is used once the casters are
down again: the terms left out of the average above (J_φ⟨φ̈⟩, B_φ⟨φ̇⟩, the curvature of
sin) are smallest there; on the simulator they are below 0.2 mrad in a held window and up
to 20 mrad in one that catches the lift. φ̂ is the core's estimate, the same one the
tip-over protection (4.7) compares with φ0, so a bias they share cancels in φ̂ − φ0.
Standard error: batch means over ``batches`` sub-windows (the balance oscillation is
correlated over a second; s/√n would claim far too much).

Refused (REFUSED): a node without a valid sample; no estimate; the chair not on its
casters at the start (NOT_STILL); no steady window within ``timeout_s`` (NO_BALANCE, with
the steadiest window's figures).
"""

from __future__ import annotations

import math
from collections import deque
from itertools import islice
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from hfmcd.commissioning.session import (
    Measured,
    RefusalCode,
    SessionState,
    SessionStatus,
    Window,
    check_dt_and_chair,
    check_positive_fields,
    deg,
    first_invalid_node,
    refused,
    ticks_for,
)
from hfmcd.core import Estimate
from hfmcd.errors import ParameterError
from hfmcd.types import GRAVITY_M_S2, ChairModel, TickInput, require_range

_G = GRAVITY_M_S2

#: Relative uncertainty of the default m g l = (J_theta/r²) g l: the wheels' mass counted
#: in J_theta/r² (12 kg of 70–150 kg on the simulated chair) and l = 0.45 m against
#: 0.42–0.47 m give the simulated riders' (40–120 kg) true m g l 0.77–1.0 of the default.
MGL_UNCERTAINTY = 0.35


@dataclass(frozen=True, slots=True)
class BalanceConfig:
    """The balance test's window and bounds (SI; angles in rad).

    chair               J_theta and r for the default m g l
    mgl_nm_per_rad      m g l of the pitching body, N·m/rad; None: (J_theta/r²) g l
    cog_distance_m      l for that default (an assumption: seated adult, folding chair)
    rim_offset_l/r_nm   calibrated rim zero offsets
    min_lift_rad        pitch above the start that counts as a wheelie (casters up)
    start_pitch_max_rad the chair must start on its casters: |φ̂| below this
    window_s            the steady window, s
    batches             sub-windows for the standard error
    max_pitch_std_rad   a steady balance (the simulated rider holds 0.5–3 mrad)
    max_mean_torque_nm  bound on τ̄ (its correction τ̄/mgl ≤ 0.03 rad for a 40 kg rider)
    max_accel_m_s2      bound on the mean acceleration over the window
    max_speed_m_s       bound on the mean speed over the window
    timeout_s           time allowed to find the window
    """

    dt: float = 0.002
    chair: ChairModel = field(default_factory=ChairModel)
    mgl_nm_per_rad: float | None = None
    cog_distance_m: float = 0.45
    rim_offset_l_nm: float = 0.0
    rim_offset_r_nm: float = 0.0
    min_lift_rad: float = 0.08
    start_pitch_max_rad: float = 0.05
    window_s: float = 2.0
    batches: int = 10
    max_pitch_std_rad: float = 0.005
    max_mean_torque_nm: float = 8.0
    max_accel_m_s2: float = 0.05
    max_speed_m_s: float = 1.0
    timeout_s: float = 60.0

    def __post_init__(self) -> None:
        check_dt_and_chair(self.dt, self.chair)
        check_positive_fields(self, (
            "cog_distance_m", "min_lift_rad", "start_pitch_max_rad", "window_s",
            "max_pitch_std_rad", "max_mean_torque_nm", "max_accel_m_s2", "max_speed_m_s",
            "timeout_s"))
        if self.mgl_nm_per_rad is not None:
            require_range("mgl_nm_per_rad", self.mgl_nm_per_rad, 10.0, 5000.0, "N·m/rad")
        if not (isinstance(self.batches, int) and 2 <= self.batches <= 100):
            raise ParameterError("batches", self.batches, "must be an int in [2, 100]")
        if round(self.window_s / self.dt) < 10 * self.batches:
            raise ParameterError("window_s", self.window_s,
                                 f"must hold >= 10 periods per batch ({self.batches} batches)")

    @property
    def mgl(self) -> float:
        """m g l used for the torque correction, N·m/rad."""
        if self.mgl_nm_per_rad is not None:
            return self.mgl_nm_per_rad
        c = self.chair
        return c.J_theta / c.wheel_radius_m ** 2 * _G * self.cog_distance_m


class BalanceResult(NamedTuple):
    """φ0 with its standard error and the window; the terms that made it (rad, N·m, m/s²)."""

    phi0_rad: Measured
    mean_pitch_rad: float
    mean_torque_nm: float
    mean_accel_m_s2: float
    correction_rad: float        # τ̄/mgl + ā/g, added to the mean pitch
    correction_bound_rad: float  # MGL_UNCERTAINTY · |τ̄|/mgl: what the guess of m g l may cost
    pitch_std_rad: float

    def parameters(self) -> dict[str, float]:
        return {"chair.phi0_rad": self.phi0_rad.value}


#: What the session says after a tick (state, phase, prompt, progress, result, refusal).
BalanceStatus = SessionStatus[BalanceResult]


_PROMPT = ("motors off, an attendant behind the chair: tip back to the balance point and "
           "hold it still")


class BalanceSession:
    """``step(tick_input, estimate) -> BalanceStatus``; see the module docstring."""

    def __init__(self, config: BalanceConfig | None = None) -> None:
        self.config = cfg = BalanceConfig() if config is None else config
        if not isinstance(cfg, BalanceConfig):
            raise ParameterError("config", cfg, "must be a BalanceConfig")
        self._n = ticks_for("window_s", cfg.window_s, cfg.dt)
        self._timeout_n = ticks_for("timeout_s", cfg.timeout_s, cfg.dt)
        self._mgl = cfg.mgl
        self._window: deque[tuple[float, float, float]] = deque(maxlen=self._n)
        self._sum_p = self._sum_p2 = self._sum_tq = self._sum_v = 0.0
        self._low = 0                    # samples in the window not lifted
        self._start_pitch: float | None = None
        self._ticks = 0
        self._best: BalanceResult | None = None            # steadiest window within bounds
        self._steadiest: tuple[float, float, float] | None = None   # any: (std, τ̄, ā)
        self._status = SessionStatus(SessionState.WAITING, "waiting", _PROMPT, 0.0)

    @property
    def status(self) -> BalanceStatus:
        return self._status

    def step(self, t: TickInput, estimate: Estimate | None) -> BalanceStatus:
        """Feed one period's tick input and the core's estimate for it."""
        if self._status.state.terminal:
            return self._status
        cfg = self.config
        self._ticks += 1
        bad = first_invalid_node(t)
        if bad is not None:
            return self._refuse(RefusalCode.NODE_INVALID, f"no valid sample from {bad.name}", t.tick)
        if estimate is None:
            return self._refuse(RefusalCode.NODE_INVALID, "no estimate from the core", t.tick)
        pitch = estimate.pitch_rad
        if self._start_pitch is None:
            if not abs(pitch) <= cfg.start_pitch_max_rad:
                return self._refuse(RefusalCode.NOT_STILL,
                                    f"pitch {deg(pitch)} at the start: begin on the casters "
                                    f"(|φ̂| ≤ {deg(cfg.start_pitch_max_rad)})", t.tick)
            self._start_pitch = pitch
        torque = (t.motor_torque_l_nm + t.rim_torque_l_nm - cfg.rim_offset_l_nm
                  + t.motor_torque_r_nm + t.rim_torque_r_nm - cfg.rim_offset_r_nm)
        self._push(pitch, torque, estimate.velocity_m_s)
        lifted = pitch - self._start_pitch >= cfg.min_lift_rad
        if len(self._window) == self._n:
            self._consider(t.tick)
        if self._best is not None and (not lifted or self._ticks >= self._timeout_n):
            return self._finish()          # the casters are down again (or time is up)
        if self._ticks >= self._timeout_n:
            best = ("no wheelie was held for a whole window" if self._steadiest is None else
                    f"the steadiest wheelie window had pitch std {deg(self._steadiest[0])}, mean "
                    f"torque {self._steadiest[1]:+.1f} N·m, acceleration "
                    f"{self._steadiest[2]:+.3f} m/s²")
            return self._refuse(RefusalCode.NO_BALANCE,
                                f"no steady balance for {cfg.window_s:g} s within "
                                f"{cfg.timeout_s:g} s (limits: std {deg(cfg.max_pitch_std_rad)}, "
                                f"|τ̄| {cfg.max_mean_torque_nm:g} N·m, |a| "
                                f"{cfg.max_accel_m_s2:g} m/s²): {best}", t.tick)
        held = self._best is not None
        self._status = SessionStatus(
            SessionState.RUNNING if lifted else SessionState.WAITING,
            "holding" if held else ("balancing" if lifted else "waiting"),
            "balance held: lower the casters when ready" if held else _PROMPT,
            min(0.99, self._ticks / self._timeout_n))
        return self._status

    def _push(self, pitch: float, torque: float, speed: float) -> None:
        w = self._window
        lifted_min = self._start_pitch + self.config.min_lift_rad  # type: ignore[operator]
        if len(w) == w.maxlen:
            p, tq, v = w[0]
            self._sum_p -= p
            self._sum_p2 -= p * p
            self._sum_tq -= tq
            self._sum_v -= v
            self._low -= p < lifted_min
        w.append((pitch, torque, speed))
        self._sum_p += pitch
        self._sum_p2 += pitch * pitch
        self._sum_tq += torque
        self._sum_v += speed
        self._low += pitch < lifted_min

    def _consider(self, tick: int) -> None:
        """Keep the steadiest window (least pitch spread) that meets every bound."""
        cfg = self.config
        n = self._n
        if self._low:
            return
        mean_p = self._sum_p / n
        std = math.sqrt(max(0.0, self._sum_p2 / n - mean_p * mean_p) * n / (n - 1))
        mean_tq = self._sum_tq / n
        mean_v = self._sum_v / n
        # mean acceleration: the speeds at the two ends, each averaged over 5 % of the window
        k = max(1, n // 20)
        w = self._window
        head = sum(v for _, _, v in islice(w, 0, k))
        tail = sum(v for _, _, v in islice(w, n - k, n))
        accel = (tail - head) / k / ((n - k) * cfg.dt)
        if self._steadiest is None or std < self._steadiest[0]:
            self._steadiest = (std, mean_tq, accel)
        if not (std <= cfg.max_pitch_std_rad and abs(mean_tq) <= cfg.max_mean_torque_nm
                and abs(mean_v) <= cfg.max_speed_m_s and abs(accel) <= cfg.max_accel_m_s2):
            return
        if self._best is not None and std >= self._best.pitch_std_rad:
            return
        pitches = np.fromiter((p for p, _, _ in w), dtype=float, count=n)
        b = cfg.batches
        m = n // b
        se = float(np.std(pitches[: m * b].reshape(b, m).mean(axis=1), ddof=1) / math.sqrt(b))
        correction = mean_tq / self._mgl + accel / _G
        window = Window(tick - n + 1, tick, n, n * cfg.dt)
        self._best = BalanceResult(Measured(mean_p + correction, se, (window,)), mean_p,
                                   mean_tq, accel, correction,
                                   MGL_UNCERTAINTY * abs(mean_tq) / self._mgl, std)

    def _finish(self) -> BalanceStatus:
        self._status = SessionStatus(SessionState.DONE, "done", "φ0 measured", 1.0,
                                     result=self._best)
        return self._status

    def _refuse(self, code: RefusalCode, message: str, tick: int) -> BalanceStatus:
        self._status = refused(SessionState.REFUSED, self._status.phase, self._status.progress,
                               code, message, tick)
        return self._status
