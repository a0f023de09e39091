"""Sensor calibration at rest: gyro biases, IMU mounting pitch, accelerometer z offset, rim zeros.

The chair stands on level ground, the rider seated, hands off the rims, motors off.
``CalibrationSession(config).step(tick_input) -> CalibrationStatus`` once per period.

Procedure (per pose): ``settle_s`` of stillness is discarded (the rider has just sat
down), then every channel is averaged over ``window_s``. Each value is the window mean
with standard error s/√n (samples taken as white noise: the sensors' own noise is white
at the loop rate; the gyro's bias walk adds bias_walk·√(T/3) between the window mean and
its end value, 1.6e-4 rad/s for the simulator's default gyro over 2 s).

With the defaults (2 s at 500 Hz, n = 1000) and the simulator's noise (gyro 0.003 rad/s,
accelerometer 0.05 m/s², rim 0.2 N·m per sample) the standard errors are 9.5e-5 rad/s,
1.6e-4 rad of mounting pitch (0.05/(g √n)) and 6.3e-3 N·m: all far below what the
observer and the rim interlock can tell (docs/commissioning.md).

What is measured, and what cannot be:

* Gyro biases (pitch, yaw): the mean reading. At rest the true rate is zero.
* Accelerometer at rest: a_x = g sin(φ + m) + b_x, a_z = g cos(φ + m) + b_z, φ the frame
  pitch, m the mounting pitch, b the offsets. One pose gives two equations for three
  unknowns: **b_x cannot be told from m** (a small b_x is an extra tilt b_x/g). The
  convention here: b_x := 0 and m is the *effective* mounting pitch, m = asin(ā_x/g),
  which is all the observer needs (it uses a_x ≈ r θ̈ + g φ; m and b_x/g differ only by
  r θ̈ (1 − cos m), below 0.5 % for |m| < 0.1 rad). Then b_z = ā_z − g cos m.
  Separating b_x from m needs a known second frame pitch (a tilt measured by the hub
  encoders with the wheels held): not done here.
* Ground slope against mounting pitch: on one heading the IMU sees α + m. Two choices:
  ``heading_reversal=False`` (default): the floor is *assumed* level; the apparent tilt
  must lie within ``level_tolerance_rad`` of the design mounting pitch
  ``mount_nominal_rad`` (refused NOT_LEVEL otherwise), and any slope of the floor ends up
  in m — use a floor level to better than the pitch accuracy you need (a spirit level's
  0.1°). ``heading_reversal=True``: a second pose with the chair turned 180° on the spot
  gives m − α, so m = (t_A + t_B)/2 and α = (t_A − t_B)/2 exactly; then the slope must be
  within ``level_tolerance_rad`` and m within ``mount_tolerance_rad`` of the design value.
  The turn is checked from the encoders: heading r (Δθ_r − Δθ_l)/track within
  ``turn_tolerance_rad`` of ±180°, the axle midpoint within ``max_turn_travel_m``.
* Rim torque zeros: the mean reading with hands off. A hand resting *steadily* on a rim
  looks like an offset; the prompt, the offset bound ``max_rim_offset_nm`` and the noise
  bound (a resting hand trembles) are the guards.
* The centre-of-gravity angle φ0 of (4.5) **cannot be measured at rest**: on the casters
  the frame pitch is set by the ground, not by where the CoG lies, and no sensor sees
  the casters' load. :mod:`hfmcd.commissioning.balance` measures it in a held wheelie.

Refusals (each with the value and its limit): a node without a valid sample
(NODE_INVALID); an encoder count off its start by more than ``max_count_change``, or a
gyro reading more than ``max_gyro_deviation_rad_s`` from its settled mean (MOVED: hub
encoders measure the wheel against the frame, so rocking the frame moves them too); a
rim reading ``max_rim_deviation_nm`` off its settled mean (RIM_LOADED) — the gyro and
rim checks start once the settling mean is known, the encoder check at once; a channel's
standard deviation beyond its bound (NOISY); the tilt (NOT_LEVEL); a bias or offset
beyond what the hardware can have (OUT_OF_RANGE); a failed turn (TURN_FAILED).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from hfmcd.commissioning.session import (
    Measured,
    RefusalCode,
    SessionState,
    SessionStatus,
    Window,
    channel_stats,
    check_dt_and_chair,
    check_positive_fields,
    deg,
    first_invalid_node,
    refused,
    ticks_for,
)
from hfmcd.errors import ParameterError
from hfmcd.estimation import EncoderUnwrapper, counts_to_rad
from hfmcd.types import GRAVITY_M_S2, ChairModel, TickInput, require_range

_G = GRAVITY_M_S2


@dataclass(frozen=True, slots=True)
class CalibrationConfig:
    """Windows, bounds and the procedure (SI; angles in rad). Defaults argued in the module
    docstring and docs/commissioning.md.

    dt                        control period, s
    chair                     wheel radius, track and encoder resolution (for the turn)
    settle_s, window_s        discarded settling time and averaging window per pose, s
    heading_reversal          measure a second pose turned 180° (tells slope from mount)
    max_count_change          encoder counts either wheel may move from the pose's start
                              (1: a count flickering at its edge)
    max_gyro_deviation_rad_s  largest gyro reading off its settled mean (16 σ of 0.003)
    max_gyro_std_rad_s        gyro noise bound over the window (3× a consumer MEMS gyro)
    max_accel_std_m_s2        accelerometer noise bound (4× 0.05 m/s²)
    max_rim_std_nm            rim torque noise bound (3× 0.2 N·m)
    max_rim_deviation_nm      rim reading off its settled mean that means a hand (15 σ)
    max_rim_offset_nm         largest plausible rim zero offset
    max_gyro_bias_rad_s       largest plausible gyro bias (the core's clamp, 0.1 rad/s)
    max_accel_z_offset_m_s2   largest plausible z offset (5 % of g)
    level_tolerance_rad       slope (or apparent tilt off the design mount) allowed: 1.5°
    mount_nominal_rad         the IMU's designed mounting pitch
    mount_tolerance_rad       largest mounting error accepted (heading reversal only)
    turn_tolerance_rad        the turn must be 180° within this
    max_turn_travel_m         the axle midpoint may move this far in the turn
    turn_timeout_s            time allowed for the turn
    """

    dt: float = 0.002
    chair: ChairModel = field(default_factory=ChairModel)
    settle_s: float = 0.5
    window_s: float = 2.0
    heading_reversal: bool = False
    max_count_change: int = 1
    max_gyro_deviation_rad_s: float = 0.05
    max_gyro_std_rad_s: float = 0.01
    max_accel_std_m_s2: float = 0.2
    max_rim_std_nm: float = 0.6
    max_rim_deviation_nm: float = 3.0
    max_rim_offset_nm: float = 5.0
    max_gyro_bias_rad_s: float = 0.1
    max_accel_z_offset_m_s2: float = 0.5
    level_tolerance_rad: float = math.radians(1.5)
    mount_nominal_rad: float = 0.0
    mount_tolerance_rad: float = 0.1
    turn_tolerance_rad: float = math.radians(15.0)
    max_turn_travel_m: float = 0.3
    turn_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        check_dt_and_chair(self.dt, self.chair)
        check_positive_fields(self, (
            "settle_s", "window_s", "max_gyro_deviation_rad_s", "max_gyro_std_rad_s",
            "max_accel_std_m_s2", "max_rim_std_nm", "max_rim_deviation_nm",
            "max_rim_offset_nm", "max_gyro_bias_rad_s", "max_accel_z_offset_m_s2",
            "level_tolerance_rad", "mount_tolerance_rad", "turn_tolerance_rad",
            "max_turn_travel_m", "turn_timeout_s"))
        if round(self.window_s / self.dt) < 10:
            raise ParameterError("window_s", self.window_s, f"must hold >= 10 periods of {self.dt} s")
        if not (isinstance(self.max_count_change, int) and 0 <= self.max_count_change <= 100):
            raise ParameterError("max_count_change", self.max_count_change, "must be an int in [0, 100]")
        require_range("mount_nominal_rad", self.mount_nominal_rad, -0.5, 0.5, "rad")
        require_range("level_tolerance_rad", self.level_tolerance_rad, 0.0, 0.2, "rad")
        require_range("turn_tolerance_rad", self.turn_tolerance_rad, 0.0, 1.0, "rad")


@dataclass(frozen=True, slots=True)
class CalibrationResult:
    """Every calibrated value with its standard error and window(s) (SI units).

    mount_pitch_rad is the effective mounting pitch (the accelerometer's x offset folded
    in, module docstring); ground_slope_rad is None when the floor was assumed level.
    The core corrects a reading with the rotation by −m:
    a_x' = a_x cos m − (a_z − b_z) sin m,  a_z' = a_x sin m + (a_z − b_z) cos m.
    """

    pitch_gyro_bias_rad_s: Measured
    yaw_gyro_bias_rad_s: Measured
    mount_pitch_rad: Measured
    accel_z_offset_m_s2: Measured
    rim_offset_l_nm: Measured
    rim_offset_r_nm: Measured
    apparent_tilt_rad: Measured          # first pose: mount + slope
    ground_slope_rad: Measured | None
    method: str                          # "level floor assumed" | "heading reversal"

    def parameters(self) -> dict[str, float]:
        """The values as parameter names (the lead's proposed names, docs/commissioning.md)."""
        return {
            "imu.pitch_gyro_bias_rad_s": self.pitch_gyro_bias_rad_s.value,
            "imu.yaw_gyro_bias_rad_s": self.yaw_gyro_bias_rad_s.value,
            "imu.mount_pitch_rad": self.mount_pitch_rad.value,
            "imu.accel_z_offset_m_s2": self.accel_z_offset_m_s2.value,
            "rim.offset_l_nm": self.rim_offset_l_nm.value,
            "rim.offset_r_nm": self.rim_offset_r_nm.value,
        }


#: What the session says after a tick (state, phase, prompt, progress, result, refusal).
CalibrationStatus = SessionStatus[CalibrationResult]


# channels of a pose, in this order
_PITCH, _YAW, _AX, _AZ, _RIM_L, _RIM_R = range(6)
_NAMES = ("pitch gyro", "yaw gyro", "accelerometer x", "accelerometer z", "rim L", "rim R")
_UNITS = ("rad/s", "rad/s", "m/s²", "m/s²", "N·m", "N·m")

_KEEP_STILL = "keep still: rider seated, hands off the rims, chair on level ground"
_TURN = "turn the chair 180° on the spot, then keep still"


class _Pose(NamedTuple):
    stats: tuple                   # ChannelStats per channel
    window: Window


def _reading(t: TickInput) -> tuple[float, ...]:
    return (t.pitch_rate_rad_s, t.yaw_rate_rad_s, t.accel_x_m_s2, t.accel_z_m_s2,
            t.rim_torque_l_nm, t.rim_torque_r_nm)


class CalibrationSession:
    """``step(tick_input) -> CalibrationStatus``; see the module docstring.

    Phases: settle → measure (→ turn → settle → measure with heading_reversal) → done.
    """

    def __init__(self, config: CalibrationConfig | None = None) -> None:
        self.config = cfg = CalibrationConfig() if config is None else config
        if not isinstance(cfg, CalibrationConfig):
            raise ParameterError("config", cfg, "must be a CalibrationConfig")
        self._settle_n = ticks_for("settle_s", cfg.settle_s, cfg.dt)
        self._window_n = ticks_for("window_s", cfg.window_s, cfg.dt)
        self._turn_n = ticks_for("turn_timeout_s", cfg.turn_timeout_s, cfg.dt)
        poses = 2 if cfg.heading_reversal else 1
        self._expected = poses * (self._settle_n + self._window_n)
        self._unwrap = EncoderUnwrapper()
        self._enc = (self._unwrap.initial_state(), self._unwrap.initial_state())
        self._phase = "settle"
        self._ticks_in_phase = 0
        self._done_ticks = 0
        self._ref_counts: tuple[int, int] | None = None
        self._turn_start: tuple[int, int] | None = None
        self._last_counts: tuple[int, int] = (0, 0)
        self._still_ticks = 0
        self._samples: list[tuple[float, ...]] = []
        self._settled: np.ndarray | None = None        # settled means, per channel
        self._window_start = 0
        self._poses: list[_Pose] = []
        self._status = SessionStatus(SessionState.RUNNING, "settle", _KEEP_STILL, 0.0)

    @property
    def status(self) -> CalibrationStatus:
        return self._status

    # -- one period ------------------------------------------------------------------------
    def step(self, t: TickInput) -> CalibrationStatus:
        """Feed one period's tick input; returns the status (terminal ones repeat)."""
        if self._status.state.terminal:
            return self._status
        bad = first_invalid_node(t)
        if bad is not None:
            return self._refuse(RefusalCode.NODE_INVALID, f"no valid sample from {bad.name}", t.tick)
        el, n_l = self._unwrap.step(self._enc[0], t.encoder_count_l)
        er, n_r = self._unwrap.step(self._enc[1], t.encoder_count_r)
        self._enc = (el, er)
        if self._phase == "turn":
            return self._turn(t.tick, n_l, n_r)
        if self._ref_counts is None:
            self._ref_counts = (n_l, n_r)
        moved = self._motion(t, n_l, n_r)
        if moved is not None:
            return moved
        self._samples.append(_reading(t))
        self._ticks_in_phase += 1
        self._done_ticks += 1
        if self._phase == "settle" and self._ticks_in_phase >= self._settle_n:
            self._settled = np.mean(np.asarray(self._samples), axis=0)
            self._samples = []
            self._phase, self._ticks_in_phase = "measure", 0
            self._window_start = t.tick + 1
        elif self._phase == "measure" and self._ticks_in_phase >= self._window_n:
            return self._end_pose(t.tick)
        return self._running()

    # -- checks ----------------------------------------------------------------------------
    def _motion(self, t: TickInput, n_l: int, n_r: int) -> CalibrationStatus | None:
        cfg = self.config
        ref_l, ref_r = self._ref_counts  # type: ignore[misc]
        for side, n, ref in (("left", n_l, ref_l), ("right", n_r, ref_r)):
            if abs(n - ref) > cfg.max_count_change:
                return self._refuse(RefusalCode.MOVED,
                                    f"the {side} encoder moved {n - ref:+d} counts "
                                    f"(limit ±{cfg.max_count_change}): the chair moved", t.tick)
        x = _reading(t)
        if not all(math.isfinite(v) for v in x):
            return self._refuse(RefusalCode.NODE_INVALID, "a reading is not finite", t.tick)
        if self._settled is None:
            return None     # settling: the encoders alone guard; the mean is not known yet
        ref = (self._settled[_PITCH], self._settled[_YAW])
        lim_g = cfg.max_gyro_deviation_rad_s
        ref_rim = (self._settled[_RIM_L], self._settled[_RIM_R])
        lim_rim = cfg.max_rim_deviation_nm
        for i, r in zip((_PITCH, _YAW), ref):
            if not abs(x[i] - r) <= lim_g:
                return self._refuse(RefusalCode.MOVED,
                                    f"{_NAMES[i]} read {x[i]:.4f} rad/s, {x[i] - r:+.4f} from its "
                                    f"rest value (limit ±{lim_g:g}): the chair moved or rocked",
                                    t.tick)
        for i, r in zip((_RIM_L, _RIM_R), ref_rim):
            if not abs(x[i] - r) <= lim_rim:
                return self._refuse(RefusalCode.RIM_LOADED,
                                    f"{_NAMES[i]} read {x[i]:.2f} N·m, {x[i] - r:+.2f} from its "
                                    f"rest value (limit ±{lim_rim:g}): hands off the rims", t.tick)
        return None

    def _end_pose(self, tick: int) -> CalibrationStatus:
        cfg = self.config
        data = np.asarray(self._samples)
        stats = tuple(channel_stats(data[:, i]) for i in range(data.shape[1]))
        bounds = (cfg.max_gyro_std_rad_s, cfg.max_gyro_std_rad_s, cfg.max_accel_std_m_s2,
                  cfg.max_accel_std_m_s2, cfg.max_rim_std_nm, cfg.max_rim_std_nm)
        for i, (s, b) in enumerate(zip(stats, bounds)):
            if not s.std <= b:
                hint = " (a hand on the rim, or a noisy sensor)" if i >= _RIM_L else \
                    " (vibration, someone leaning on the chair, or a noisy sensor)"
                return self._refuse(RefusalCode.NOISY,
                                    f"{_NAMES[i]} noise {s.std:.4g} {_UNITS[i]} over the window "
                                    f"exceeds {b:g} {_UNITS[i]}{hint}", tick)
        n = data.shape[0]
        pose = _Pose(stats, Window(self._window_start, tick, n, n * cfg.dt))
        self._poses.append(pose)
        self._samples = []
        self._settled = None
        self._ref_counts = None
        bad = self._plausible(pose, tick)
        if bad is not None:
            return bad
        if cfg.heading_reversal and len(self._poses) == 1:
            self._phase, self._ticks_in_phase = "turn", 0
            self._turn_start = None
            self._still_ticks = 0
            self._status = SessionStatus(SessionState.WAITING, "turn", _TURN, self._progress())
            return self._status
        return self._finish(tick)

    def _plausible(self, pose: _Pose, tick: int) -> CalibrationStatus | None:
        """Ranges every pose must meet on its own (biases, offsets, gravity on z)."""
        cfg = self.config
        s = pose.stats
        for i in (_PITCH, _YAW):
            if not abs(s[i].mean) <= cfg.max_gyro_bias_rad_s:
                return self._refuse(RefusalCode.OUT_OF_RANGE,
                                    f"{_NAMES[i]} bias {s[i].mean:.4g} rad/s exceeds "
                                    f"±{cfg.max_gyro_bias_rad_s:g} rad/s (a faulty gyro?)", tick)
        for i in (_RIM_L, _RIM_R):
            if not abs(s[i].mean) <= cfg.max_rim_offset_nm:
                return self._refuse(RefusalCode.OUT_OF_RANGE,
                                    f"{_NAMES[i]} zero offset {s[i].mean:.3g} N·m exceeds "
                                    f"±{cfg.max_rim_offset_nm:g} N·m (hands on the rim, or a "
                                    "faulty sensor)", tick)
        if not s[_AZ].mean > 0.5 * _G:
            return self._refuse(RefusalCode.OUT_OF_RANGE,
                                f"accelerometer z reads {s[_AZ].mean:.3g} m/s² at rest, not about "
                                f"{_G:.2f} (IMU mounted wrongly, or faulty)", tick)
        return None

    # -- the turn (heading reversal) -------------------------------------------------------
    def _turn(self, tick: int, n_l: int, n_r: int) -> CalibrationStatus:
        cfg = self.config
        chair = cfg.chair
        if self._turn_start is None:
            self._turn_start = self._last_counts = (n_l, n_r)
        self._ticks_in_phase += 1
        d_l = counts_to_rad(n_l - self._turn_start[0], chair.encoder_counts_per_rev)
        d_r = counts_to_rad(n_r - self._turn_start[1], chair.encoder_counts_per_rev)
        heading = chair.wheel_radius_m * (d_r - d_l) / chair.track_m
        travel = chair.wheel_radius_m * 0.5 * (d_l + d_r)
        if abs(travel) > cfg.max_turn_travel_m:
            return self._refuse(RefusalCode.TURN_FAILED,
                                f"the chair moved {travel:+.2f} m in the turn (limit "
                                f"±{cfg.max_turn_travel_m:g} m): turn on the spot", tick)
        if (n_l, n_r) == self._last_counts:
            self._still_ticks += 1
        else:
            self._still_ticks = 0
            self._last_counts = (n_l, n_r)
        turned = abs(abs(heading) - math.pi) <= cfg.turn_tolerance_rad
        if turned and self._still_ticks >= self._settle_n:
            self._phase, self._ticks_in_phase = "settle", 0
            self._status = SessionStatus(SessionState.RUNNING, "settle", _KEEP_STILL,
                                             self._progress())
            return self._status
        if self._ticks_in_phase >= self._turn_n:
            return self._refuse(RefusalCode.TURN_FAILED,
                                f"the heading changed {deg(heading)} in {cfg.turn_timeout_s:g} s, "
                                f"not 180° ± {deg(cfg.turn_tolerance_rad)}", tick)
        return self._status

    # -- results ---------------------------------------------------------------------------
    def _finish(self, tick: int) -> CalibrationStatus:
        cfg = self.config
        poses = self._poses
        last = poses[-1]
        windows = tuple(p.window for p in poses)
        tilts = [self._tilt(p) for p in poses]
        apparent = Measured(tilts[0][0], tilts[0][1], (poses[0].window,))
        if cfg.heading_reversal:
            (ta, sa), (tb, sb) = tilts
            se = 0.5 * math.hypot(sa, sb)
            mount = Measured(0.5 * (ta + tb), se, windows)
            slope: Measured | None = Measured(0.5 * (ta - tb), se, windows)
            if not abs(slope.value) <= cfg.level_tolerance_rad:    # type: ignore[union-attr]
                return self._refuse(RefusalCode.NOT_LEVEL,
                                    f"ground slope {deg(slope.value)} exceeds "  # type: ignore[union-attr]
                                    f"{deg(cfg.level_tolerance_rad)}: calibrate on level ground", tick)
            off = mount.value - cfg.mount_nominal_rad
            if not abs(off) <= cfg.mount_tolerance_rad:
                return self._refuse(RefusalCode.OUT_OF_RANGE,
                                    f"IMU mounting pitch {deg(mount.value)} is {deg(off)} off its "
                                    f"design {deg(cfg.mount_nominal_rad)} (limit "
                                    f"{deg(cfg.mount_tolerance_rad)}): check the IMU bracket", tick)
            method = "heading reversal"
        else:
            mount = Measured(apparent.value, apparent.std_error, windows)
            slope = None
            off = mount.value - cfg.mount_nominal_rad
            if not abs(off) <= cfg.level_tolerance_rad:
                return self._refuse(RefusalCode.NOT_LEVEL,
                                    f"apparent tilt {deg(mount.value)} is {deg(off)} off the IMU's "
                                    f"design mounting pitch {deg(cfg.mount_nominal_rad)} (limit "
                                    f"{deg(cfg.level_tolerance_rad)}): the ground is not level or "
                                    "the IMU is mounted crooked (use a level floor, or the "
                                    "heading reversal)", tick)
            method = "level floor assumed"
        # b_z = ā_z − g cos(tilt) per pose (each pose's own tilt), pooled
        bz = [p.stats[_AZ].mean - _G * math.cos(t[0]) for p, t in zip(poses, tilts)]
        bz_se = math.sqrt(sum(p.stats[_AZ].std_error ** 2 for p in poses)) / len(poses)
        accel_z = Measured(float(np.mean(bz)), bz_se, windows)
        if not abs(accel_z.value) <= cfg.max_accel_z_offset_m_s2:
            return self._refuse(RefusalCode.OUT_OF_RANGE,
                                f"accelerometer z offset {accel_z.value:.3g} m/s² exceeds "
                                f"±{cfg.max_accel_z_offset_m_s2:g} m/s² (faulty or mis-scaled)", tick)
        result = CalibrationResult(
            pitch_gyro_bias_rad_s=self._latest(last, _PITCH),
            yaw_gyro_bias_rad_s=self._latest(last, _YAW),
            mount_pitch_rad=mount,
            accel_z_offset_m_s2=accel_z,
            rim_offset_l_nm=self._pooled(_RIM_L),
            rim_offset_r_nm=self._pooled(_RIM_R),
            apparent_tilt_rad=apparent,
            ground_slope_rad=slope,
            method=method)
        self._status = SessionStatus(SessionState.DONE, "done", "calibration done", 1.0,
                                         result=result)
        return self._status

    @staticmethod
    def _tilt(p: _Pose) -> tuple[float, float]:
        """Effective tilt asin(ā_x/g) of a pose and its standard error, rad."""
        ax = p.stats[_AX]
        s = max(-1.0, min(1.0, ax.mean / _G))
        tilt = math.asin(s)
        return tilt, ax.std_error / (_G * max(math.cos(tilt), 1e-6))

    @staticmethod
    def _latest(p: _Pose, i: int) -> Measured:
        """A gyro bias from the latest pose: the bias walks, so the freshest window wins."""
        s = p.stats[i]
        return Measured(s.mean, s.std_error, (p.window,))

    def _pooled(self, i: int) -> Measured:
        """A rim zero pooled over every pose (it does not drift between them)."""
        poses = self._poses
        n = [p.window.samples for p in poses]
        mean = sum(k * p.stats[i].mean for k, p in zip(n, poses)) / sum(n)
        se = math.sqrt(sum((k * p.stats[i].std_error) ** 2 for k, p in zip(n, poses))) / sum(n)
        return Measured(mean, se, tuple(p.window for p in poses))

    # -- status ----------------------------------------------------------------------------
    def _progress(self) -> float:
        return min(1.0, self._done_ticks / self._expected)

    def _running(self) -> CalibrationStatus:
        self._status = SessionStatus(SessionState.RUNNING, self._phase, _KEEP_STILL,
                                         self._progress())
        return self._status

    def _refuse(self, code: RefusalCode, message: str, tick: int) -> CalibrationStatus:
        self._status = refused(SessionState.REFUSED, self._phase, self._progress(), code,
                               message, tick)
        return self._status
