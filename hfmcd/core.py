"""The pure core: one control period, ``step(state, tick_input, params) -> (state, output)``.

read → update → write happens in the runtime; this module is the *update*. It runs, in
order (docs/architecture.md, DESIGN.md sections 3–6):

1. estimation — encoder unwrapping; appendix B's speed observer per wheel; chapter 3's
   operational state observer (3.9)–(3.19); the reaction torque observer of figs. 5.6/5.7
   per wheel; the situation classifier of §3.4.4;
2. control — the controllers of the selected :class:`~hfmcd.types.AssistMode`
   (table of DESIGN.md section 5), each contribution kept so that a log explains every
   torque;
3. safety — :class:`~hfmcd.safety.SafetyMonitor` ranks every interlock and sets the
   state, the assist scale and the motor mode;
4. limits — :class:`~hfmcd.control.TorqueLimiter` clamps magnitude and rate, last.

Nothing here reads a clock or does I/O: the same tick inputs give the same outputs bit for
bit, which is what makes ``hfmcd replay --check`` exact.

Wheel speeds. The hub motors' encoders measure the wheel against the frame
(θ_enc = θ + φ, see :mod:`hfmcd.estimation.operational_observer`), so the per-wheel
ground speed used by the per-wheel blocks is ω_i = ω̂_enc,i − φ̇̂.

Tip-over protection (4.7) gives an assist ratio α ∈ [0, α_max]; the core applies it as the
factor α/α_max on every forward contribution (feedforward, sensorless, one-hand and the
forward attenuation, which pushes uphill on a slope), not on the lateral feedback, whose
torques sum to zero and do not pitch the body.

Calibration. The calibrated offsets (``CoreConfig.correction``, from ``hfmcd calibrate``)
come off the tick's readings before step 1 (:mod:`hfmcd.estimation.sensor_correction`),
so every block, the safety interlocks included, sees corrected values, while the record
keeps what the bus said. Until a calibration exists (``calibrated`` false: the parameters
``calibration.done`` and ``calibration.override`` both false) the assist is not allowed:
the core runs every block with the effective assist mode OFF, which keeps the safety
machine in STANDBY (it arms only with a mode other than OFF), and says why in the
decision's reason (:data:`NOT_CALIBRATED_REASON`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache
from typing import Any, NamedTuple

from hfmcd.control.parking import ParkingHold, ParkingHoldConfig, ParkingHoldState
from hfmcd.control import (
    FeedforwardAssist,
    FeedforwardConfig,
    ForwardAttenuation,
    ForwardAttenuationConfig,
    LateralForceConfig,
    LateralForceType,
    LateralPositionConfig,
    LateralPositionType,
    OneHandConfig,
    OneHandPropulsion,
    SensorlessAssist,
    SensorlessAssistConfig,
    TipOverConfig,
    TipOverProtection,
    TorqueLimiter,
)
from hfmcd.errors import ParameterError
from hfmcd.estimation import (
    DisturbanceObserver,
    EncoderUnwrapper,
    GyroBiasConfig,
    GyroBiasEstimator,
    InstantaneousSpeedObserver,
    ObserverConfig,
    OperationalStateObserver,
    Situation,
    SituationClassifier,
    SituationConfig,
    SpeedObserverConfig,
    counts_to_rad,
)
from hfmcd.estimation.encoder import EncoderUnwrapperState
from hfmcd.estimation.gyro_check import GyroCheck, GyroCheckConfig, GyroCheckState
from hfmcd.estimation.rim_witness import RimWitness, RimWitnessConfig, RimWitnessState
from hfmcd.estimation.sensor_correction import SensorCorrection
from hfmcd.safety import SafetyConfig, SafetyDecision, SafetyInputs, SafetyMonitor, advance_staleness
from hfmcd.safety.inputs import NEVER_SEEN
from hfmcd.types import (
    NODE_COUNT,
    AssistMode,
    ChairModel,
    MotorMode,
    NodeId,
    OperatorRequest,
    SafetyState,
    TickInput,
)

LATERAL_TYPES = ("none", "force", "position")
#: Bound on a wheel's rate against the frame (rad/s) that an encoder step is held to. The
#: chair is limited to 6 km/h (5.6 rad/s at r = 0.3 m), a wheel spun by hand in the air
#: reaches ~15 rad/s, and a hub motor's count also moves with the pitch rate (< 3 rad/s
#: below the tip-over trip): 40 rad/s keeps a margin of 2 over all of them together.
MAX_WHEEL_RATE_RAD_S = 40.0
#: Pitch above its own slow mean (the classifier's φ̄, which follows the ground) that shows
#: the casters lifting, or the ground's slope changing under them (rad): the wheels'
#: observers then carry the body's reaction, and the rim witness does not judge.
CASTER_LIFT_RAD = 0.01
#: Within this of the balance point φ0 the casters carry almost nothing and the body pitches
#: at the least torque: the wheels' observers hold its reaction, and the rim witness does not judge.
NEAR_BALANCE_RAD = 0.05
#: Gain of the descent brake, per wheel (N·m per m/s over the descent speed): 0.1 m/s over
#: it brakes with 10 N·m a wheel, the 30 N·m limit at 0.3 m/s over, short of the downhill stop.
DESCENT_GAIN_NM_S_M = 100.0
_ATTENUATED = frozenset({AssistMode.CONVENTIONAL, AssistMode.ONE_HAND})  # modes running fig. 4.5
#: The STANDBY reason while an assist is asked for on a chair without a calibration.
NOT_CALIBRATED_REASON = ("not calibrated: assist withheld; run `hfmcd calibrate` (chair at rest, "
                         "level, hands off), or set calibration.override true to drive without")


@dataclass(frozen=True)
class CoreConfig:
    """Every design choice of the core, validated once (each block validates its own).

    Built from the parameter schema by :func:`hfmcd.params.core_config.core_config`, or
    directly in tests. Frozen and hashable: the core built from it is cached.
    """

    dt: float = 0.002
    chair: ChairModel = field(default_factory=ChairModel)
    observer: ObserverConfig | None = None           # None: defaults for chair and dt
    speed_observer: SpeedObserverConfig | None = None
    gyro_bias: GyroBiasConfig | None = None
    situation: SituationConfig | None = None
    dob_cutoff_rad_s: float = 50.0
    feedforward: FeedforwardConfig = field(default_factory=FeedforwardConfig)
    tipover: TipOverConfig | None = None
    tipover_enabled: bool = True
    attenuation: ForwardAttenuationConfig | None = None
    attenuation_enabled: bool = True
    lateral_type: str = "force"
    lateral_force: LateralForceConfig | None = None
    lateral_position: LateralPositionConfig | None = None
    sensorless: SensorlessAssistConfig | None = None
    onehand: OneHandConfig | None = None
    safety: SafetyConfig | None = None
    max_torque_nm: float = 30.0
    max_torque_rate_nm_s: float = 300.0
    parking: ParkingHoldConfig | None = None     # None: defaults (hill-hold on)
    correction: SensorCorrection = field(default_factory=SensorCorrection)
    calibrated: bool = True       # False: no assist (module docstring); the daemon maps the parameters

    def __post_init__(self) -> None:
        if not (isinstance(self.dt, float) and 1e-4 <= self.dt <= 0.05):
            raise ParameterError("dt", self.dt, "must be a float in [0.0001, 0.05] s")
        if self.lateral_type not in LATERAL_TYPES:
            raise ParameterError("lateral_type", self.lateral_type, f"must be one of {LATERAL_TYPES}")
        if not (0.0 < self.max_torque_nm <= 80.0):
            raise ParameterError("max_torque_nm", self.max_torque_nm, "must be in (0, 80] N·m")
        if not (0.0 < self.max_torque_rate_nm_s <= 10_000.0):
            raise ParameterError("max_torque_rate_nm_s", self.max_torque_rate_nm_s, "must be in (0, 10000] N·m/s")
        if not isinstance(self.correction, SensorCorrection):
            raise ParameterError("correction", self.correction, "must be a SensorCorrection")
        if not isinstance(self.calibrated, bool):
            raise ParameterError("calibrated", self.calibrated, "must be true or false")


class Estimate(NamedTuple):
    """What the chair is doing (recorded on `/state`)."""

    velocity_m_s: float        # v̂ = r θ̇̂, forward
    theta_dot_rad_s: float     # mean wheel speed, ground-referenced
    omega_l_rad_s: float       # per-wheel ground speed (speed observer − φ̇̂)
    omega_r_rad_s: float
    pitch_rad: float           # φ̂, nose-up positive
    pitch_rate_rad_s: float
    d_theta_nm: float          # d̂_θ of (3.7)
    d_phi_nm: float
    d_hat_l_nm: float          # reaction torque observer per wheel (figs. 5.6/5.7)
    d_hat_r_nm: float
    rider_torque_est_nm: float  # d̂_l + d̂_r less the gravity of the slope estimate
    heading_rad: float         # ψ = r (θ_r − θ_l) / track, positive left
    situation: Situation
    slope_rad: float


class Contributions(NamedTuple):
    """Each controller's torque per wheel before the safety gate (recorded on `/command`)."""

    feedforward_l_nm: float = 0.0
    feedforward_r_nm: float = 0.0
    sensorless_l_nm: float = 0.0
    sensorless_r_nm: float = 0.0
    onehand_l_nm: float = 0.0
    onehand_r_nm: float = 0.0
    attenuation_l_nm: float = 0.0
    attenuation_r_nm: float = 0.0
    lateral_l_nm: float = 0.0
    lateral_r_nm: float = 0.0
    tipover_factor: float = 1.0   # α/α_max of (4.7) applied to the assist terms
    requested_l_nm: float = 0.0   # sum, before scale and limits
    requested_r_nm: float = 0.0
    protect_nm: float = 0.0       # the tip-over counter-torque per wheel, after the limits
    descent_nm: float = 0.0       # the descent brake per wheel (part of requested_*)


class TickOutput(NamedTuple):
    """Everything one period decided: the commands and why."""

    tick: int
    torque_l_nm: float
    torque_r_nm: float
    motor_mode: MotorMode
    limited: bool
    estimate: Estimate
    contributions: Contributions
    safety: SafetyDecision


class CoreState(NamedTuple):
    """The core's whole memory: a plain value (tuples of floats and ints)."""

    enc_l: EncoderUnwrapperState
    enc_r: EncoderUnwrapperState
    speed_l: tuple
    speed_r: tuple
    gyro_bias: tuple
    observer: tuple
    observer_started: bool
    dob_l: tuple
    dob_r: tuple
    situation: tuple
    feedforward: tuple
    attenuation: tuple
    lateral: Any                  # LateralForceState or LateralPositionState, by configuration
    sensorless_l: tuple
    sensorless_r: tuple
    onehand: tuple
    safety: tuple
    limiter: tuple
    ticks_since_valid: tuple[int, ...]
    last_torque_l_nm: float
    last_torque_r_nm: float
    last_lateral_nm: float
    last_limited: bool
    mode: AssistMode          # the mode whose controller states are live
    witness: RimWitnessState  # the rim witness (mass estimate, disagreement sums)
    gyro_check: GyroCheckState   # the last plausible gyro reading
    parking: ParkingHoldState    # the hill-hold (hands-off time, parked)


class Core:
    """The core built once from a :class:`CoreConfig` (block pattern of docs/architecture.md)."""

    def __init__(self, config: CoreConfig) -> None:
        c = config
        self.config = c
        chair = c.chair
        self.r = chair.wheel_radius_m
        self.track = chair.track_m
        self.correction = None if c.correction.identity else c.correction
        self.calibrated = c.calibrated
        self.counts_per_rev = chair.encoder_counts_per_rev
        self._phi0 = chair.phi0_rad
        # the most a wheel turns in one period against the frame: MAX_WHEEL_RATE_RAD_S
        self.unwrap = EncoderUnwrapper(max_step_counts=max(
            1.0, MAX_WHEEL_RATE_RAD_S * c.dt * chair.encoder_counts_per_rev / (2.0 * math.pi)))
        J_w, B_w = chair.J_theta / 2.0, chair.B_theta / 2.0
        # appendix B's observer poles follow the encoder's resolution (and are slowed at
        # low loop rates): speed_observer.resolution_poles, the config's default
        spd = c.speed_observer or SpeedObserverConfig(
            J_n=J_w, B_n=B_w, counts_per_rev=chair.encoder_counts_per_rev, dt=c.dt)
        with _block("speed observer (appendix B)"):
            self.speed = _make(InstantaneousSpeedObserver, spd)
        with _block("gyro plausibility"):
            self.gyro_check = _make(GyroCheck, GyroCheckConfig(dt=c.dt))
        with _block("gyro bias estimator"):
            self.gyro_bias = _make(GyroBiasEstimator, c.gyro_bias or GyroBiasConfig(dt=c.dt))
        with _block("operational state observer (ch. 3)"):
            self.observer = _make(OperationalStateObserver, c.observer or ObserverConfig(chair=chair, dt=c.dt))
        with _block("sensorless assist (ch. 5)"):
            sens = c.sensorless or SensorlessAssistConfig.for_chair(chair, dt=c.dt)
            self.sensorless = _make(SensorlessAssist, sens)
        with _block("reaction torque observer (fig. 5.7)"):
            self.dob = _make(DisturbanceObserver, *_dob_args(sens))
        with _block("situation classifier (§3.4.4)"):
            self.situation = _make(SituationClassifier, c.situation or SituationConfig(chair=chair, dt=c.dt))
        with _block("feedforward assist (4.2)-(4.4)"):
            self.feedforward = _make(FeedforwardAssist, c.feedforward, c.dt)
        with _block("tip-over protection (4.7)"):
            self.tipover = _make(TipOverProtection, c.tipover or TipOverConfig(
                alpha_max=c.feedforward.alpha_max, phi0_rad=chair.phi0_rad))
        with _block("forward attenuation (fig. 4.5)"):
            self.attenuation = _make(ForwardAttenuation,
                c.attenuation or ForwardAttenuationConfig.from_chair(chair), c.dt)
        if c.lateral_type == "position":
            with _block("lateral rejection (4.9)-(4.13)"):
                self.lateral = _make(LateralPositionType, c.lateral_position or LateralPositionConfig.from_chair(chair), c.dt)
        else:
            with _block("lateral rejection (4.9)-(4.13)"):
                self.lateral = _make(LateralForceType, c.lateral_force or LateralForceConfig.from_chair(chair), c.dt)
        with _block("one-hand propulsion (ch. 6)"):
            self.onehand = _make(OneHandPropulsion, c.onehand or OneHandConfig(dt=c.dt))
        with _block("safety monitor"):
            self.safety = _make(SafetyMonitor, c.safety or SafetyConfig(dt_s=c.dt, balance_pitch_rad=chair.phi0_rad))
        with _block("rim witness"):
            sc = self.safety.config
            self.witness = _make(RimWitness, RimWitnessConfig(
                dt=c.dt, wheel_radius_m=chair.wheel_radius_m, cutoff_rad_s=sens.dob_cutoff_rad_s,
                tol_nm=sc.rim_disagree_nm, tol_rel=sc.rim_disagree_rel, budget_nm_s=sc.rim_disagree_budget_nm_s))
        with _block("hill-hold"):
            self.parking = _make(ParkingHold, c.parking or ParkingHoldConfig(dt=c.dt))
        with _block("torque limiter"):
            self.limiter = _make(TorqueLimiter, c.max_torque_nm, c.max_torque_rate_nm_s, c.dt)
        # gravity torque on both wheels per unit sin(slope): M_g of (5.16) for two wheels
        self._gravity_nm = 2.0 * sens.M_gravity_nm

    # -- state ---------------------------------------------------------------------------

    def initial_state(self) -> CoreState:
        return CoreState(
            enc_l=self.unwrap.initial_state(), enc_r=self.unwrap.initial_state(),
            speed_l=self.speed.initial_state(), speed_r=self.speed.initial_state(),
            gyro_bias=self.gyro_bias.initial_state(),
            observer=self.observer.initial_state(), observer_started=False,
            dob_l=self.dob.initial_state(), dob_r=self.dob.initial_state(),
            situation=self.situation.initial_state(),
            feedforward=self.feedforward.initial_state(),
            attenuation=self.attenuation.initial_state(),
            lateral=self.lateral.initial_state(),
            sensorless_l=self.sensorless.initial_state(), sensorless_r=self.sensorless.initial_state(),
            onehand=self.onehand.initial_state(),
            safety=self.safety.initial_state(),
            limiter=self.limiter.initial_state(),
            ticks_since_valid=(NEVER_SEEN,) * NODE_COUNT,
            last_torque_l_nm=0.0, last_torque_r_nm=0.0, last_lateral_nm=0.0,
            last_limited=False, mode=AssistMode.OFF, witness=self.witness.initial_state(),
            gyro_check=self.gyro_check.initial_state(),
            parking=self.parking.initial_state(),
        )

    def _reset_controllers(self, s: CoreState, theta_dot: float, omega_l: float, omega_r: float,
                           heading: float) -> CoreState:
        """Controller states start afresh when the assist mode changes or assist resumes,
        so that no filter carries a torque from a different situation. Each starts where
        the chair is (its nominal models at the present speeds and heading): bumpless, so
        switching mode while rolling does not brake the chair."""
        rate_diff = omega_r - omega_l
        if isinstance(self.lateral, LateralPositionType):
            lateral = self.lateral.initial_state(rate_diff, heading)
        else:
            lateral = self.lateral.initial_state(rate_diff)
        return s._replace(
            feedforward=self.feedforward.initial_state(),
            attenuation=self.attenuation.initial_state(theta_dot),
            lateral=lateral,
            sensorless_l=self.sensorless.initial_state(omega_l),
            sensorless_r=self.sensorless.initial_state(omega_r),
            onehand=self.onehand.initial_state(),
        )

    def _descent_brake(self, v: float, slope: float) -> float:
        """Braking torque per wheel while the chair rolls down a slope faster than the
        descent speed (SafetyConfig.descent_speed_m_s): −K (|v| − v_d) against the motion, so
        a rider who lets go on a ramp is held at walking pace instead of being stopped by the
        downhill interlock. A braking torque, which no derate withdraws."""
        sc = self.safety.config
        if abs(slope) < sc.downhill_slope_rad or v * slope >= 0.0:
            return 0.0
        excess = abs(v) - sc.descent_speed_m_s
        if excess <= 0.0:
            return 0.0
        brake = min(DESCENT_GAIN_NM_S_M * excess, self.config.max_torque_nm)
        return -brake if v > 0.0 else brake

    def _dob_step(self, dob: tuple, speed: tuple, torque_nm: float, omega_rad_s: float
                  ) -> tuple[tuple, float]:
        """One wheel's reaction torque observer (figs. 5.6/5.7) on that wheel's speed.

        (5.14) differentiates ω (d̂ ≈ g J_n ω on a step of ω), so it is only fed a measured
        speed: while the wheel's speed estimate is lost (its encoder missing for longer
        than the speed observer predicts, appendix B) it gives no estimate, 0 N·m, and
        waits restarted at the held speed, so that the estimate resumes without a kick.
        """
        if self.speed.lost(speed):
            return self.dob.initial_state(omega_rad_s), 0.0
        return self.dob.step(dob, torque_nm, omega_rad_s)

    # -- one period ----------------------------------------------------------------------

    def step(self, s: CoreState, t: TickInput) -> tuple[CoreState, TickOutput]:
        if self.correction is not None:
            t = self.correction.apply(t)     # calibrated offsets off, before anything uses them
        valid = t.valid
        mot_l, mot_r = valid[NodeId.MOTOR_L], valid[NodeId.MOTOR_R]
        rims_ok = valid[NodeId.RIM_L] and valid[NodeId.RIM_R]
        imu_ok = valid[NodeId.IMU]

        # torque that acted over the period ending now: measured where fresh, else commanded
        tq_l = t.motor_torque_l_nm if mot_l else s.last_torque_l_nm
        tq_r = t.motor_torque_r_nm if mot_r else s.last_torque_r_nm
        rim_l = t.rim_torque_l_nm if valid[NodeId.RIM_L] else 0.0
        rim_r = t.rim_torque_r_nm if valid[NodeId.RIM_R] else 0.0
        # what the observers take as the rims' known torque: not a value the witness doubts
        # (a lie must not reach the witness through the observers' model)
        mod_l, mod_r = self.witness.model_input(s.witness, rim_l, rim_r) if rims_ok else (rim_l, rim_r)

        # 1. estimation ----------------------------------------------------------------
        enc_l, enc_r = s.enc_l, s.enc_r
        since = s.ticks_since_valid      # periods since each node's last sample, less one
        if mot_l:
            enc_l, _ = self.unwrap.step(enc_l, t.encoder_count_l, since[NodeId.MOTOR_L] + 1)
        if mot_r:
            enc_r, _ = self.unwrap.step(enc_r, t.encoder_count_r, since[NodeId.MOTOR_R] + 1)
        n_l, n_r = enc_l.unwrapped, enc_r.unwrapped
        speed_l, w_enc_l = self.speed.step(s.speed_l, n_l, tq_l + mod_l, valid=mot_l)
        speed_r, w_enc_r = self.speed.step(s.speed_r, n_r, tq_r + mod_r, valid=mot_r)
        th_l = counts_to_rad(n_l, self.counts_per_rev)
        th_r = counts_to_rad(n_r, self.counts_per_rev)
        y_theta = 0.5 * (th_l + th_r)
        enc_ok = mot_l and mot_r and enc_l.initialised and enc_r.initialised

        # the observer has no bias state (3.9): take the standstill-measured bias off the gyro
        # a pitch rate the encoders do not see is a glitch: the observer runs without it
        # (hfmcd.estimation.gyro_check; last period's encoder rates)
        gcheck, gyro_ok, gyro_raw = self.gyro_check.step(
            s.gyro_check, t.pitch_rate_rad_s, 0.5 * (s.speed_l[0] + s.speed_r[0]), imu_ok)
        bias_state, bias = self.gyro_bias.step(s.gyro_bias, n_l, n_r, gyro_raw, gyro_ok and enc_ok)
        gyro = gyro_raw - bias
        obs = s.observer
        started = s.observer_started
        if not started and enc_ok:
            # start at the first encoder reading, so θ̂ does not have to slew to it
            obs = self.observer.initial_state(theta0=y_theta)
            started = True
        u_theta = self.observer.input_torque(tq_l, tq_r, mod_l, mod_r, rims_ok)
        obs, est = self.observer.step(
            obs, u_theta, y_theta, gyro, t.accel_x_m_s2,
            valid_encoder=enc_ok, valid_gyro=imu_ok, valid_accel=imu_ok)
        phi_dot = est.phi_dot_rad_s
        om_l = w_enc_l - phi_dot
        om_r = w_enc_r - phi_dot
        dob_l, d_l = self._dob_step(s.dob_l, speed_l, tq_l, om_l)
        dob_r, d_r = self._dob_step(s.dob_r, speed_r, tq_r, om_r)
        # the slope test with the chair's mass as the rim witness learned it (last period's)
        sit_state, situation = self.situation.step(s.situation, est, s.witness.mass_kg,
                                                   self.witness.mass_confidence(s.witness))
        slope = sit_state.slope_rad
        sin_slope = math.sin(slope)
        half_gravity = 0.5 * self._gravity_nm * sin_slope
        # the rims' witness: each wheel's observer plus half the slope's gravity ((5.16)-(5.17))
        # with the chair's estimated mass; the assist acts on what the two agree on
        casters_up = (situation == Situation.WHEELIE
                      or abs(est.phi_rad - sit_state.pitch_f_rad) > CASTER_LIFT_RAD
                      or est.phi_rad > self._phi0 - NEAR_BALANCE_RAD)
        wit_state, wit = self.witness.step(s.witness, rim_l, rim_r, d_l + half_gravity, d_r + half_gravity,
                                           om_l, om_r, sin_slope, phi_dot, rims_ok, casters_up)
        rider_est = d_l + d_r + 2.0 * half_gravity      # the nominal estimate, (5.17)
        if rims_ok:
            rim_l, rim_r = wit.assist_l_nm, wit.assist_r_nm
        heading = self.r * (th_r - th_l) / self.track

        # 2. control -------------------------------------------------------------------
        mode = t.request.assist_mode
        gated = mode != AssistMode.OFF and not self.calibrated
        if gated:
            mode = AssistMode.OFF            # no calibration: no assist (module docstring)
        if mode != s.mode:
            if s.mode == AssistMode.OFF or mode == AssistMode.OFF:
                s = self._reset_controllers(s, est.theta_dot_rad_s, om_l, om_r, heading)
            else:
                # the attenuation and lateral feedback run in every assisting mode: they
                # carry on untouched, so the switch does not change the torque they hold
                s = s._replace(feedforward=self.feedforward.initial_state(),
                               sensorless_l=self.sensorless.initial_state(om_l),
                               sensorless_r=self.sensorless.initial_state(om_r),
                               onehand=self.onehand.initial_state())
                if (mode in _ATTENUATED) != (s.mode in _ATTENUATED):
                    s = s._replace(attenuation=self.attenuation.initial_state(est.theta_dot_rad_s))
        tip = self.tipover.assist_ratio(est.phi_rad, phi_dot)
        tip_factor = (tip.alpha / self.tipover.config.alpha_max) if self.config.tipover_enabled else 1.0
        protect = 0.0
        if self.config.tipover_enabled and mode != AssistMode.OFF:
            if situation == Situation.WHEELIE:
                tip_factor = 0.0         # a wheelie: the assist is withheld, not held up
            if not self.gyro_check.pending(gcheck):
                protect = 0.5 * self.tipover.protective_torque(est.phi_rad, phi_dot, est.velocity_m_s)

        ff_state, att_state, lat_state = s.feedforward, s.attenuation, s.lateral
        sl_l, sl_r, oh_state = s.sensorless_l, s.sensorless_r, s.onehand
        ff_l = ff_r = sl_tl = sl_tr = oh_l = oh_r = at_l = at_r = la_l = la_r = 0.0
        if mode in _ATTENUATED:
            in_l, in_r = rim_l, rim_r
            if mode == AssistMode.ONE_HAND:
                oh_state, oh = self.onehand.step(s.onehand, rim_l, rim_r, est.theta_dot_rad_s)
                in_l, in_r = oh.assist_input_l_nm, oh.assist_input_r_nm
                oh_l, oh_r = oh.torque_l_nm * tip_factor, oh.torque_r_nm * tip_factor
            ff_state, ff = self.feedforward.step(s.feedforward, in_l, in_r)
            ff_l, ff_r = ff.torque_l_nm * tip_factor, ff.torque_r_nm * tip_factor
            if self.config.attenuation_enabled:
                known = rim_l + rim_r + ff_l + ff_r + oh_l + oh_r
                att_state, att = self.attenuation.step(s.attenuation, known, est.theta_dot_rad_s)
                # scaled by the tip-over factor too: on a slope it pushes uphill, which
                # pitches the body nose-up like any forward torque (4.6)
                at_l, at_r = att.torque_l_nm * tip_factor, att.torque_r_nm * tip_factor
        elif mode == AssistMode.SENSORLESS:
            v_ref = self.sensorless.reference_rad_s    # (5.4)-(5.6), sensorless.v_ref_rad_s
            sl_l, o_l = self.sensorless.step(s.sensorless_l, d_l, om_l, v_ref, slope)
            sl_r, o_r = self.sensorless.step(s.sensorless_r, d_r, om_r, v_ref, slope)
            sl_tl, sl_tr = o_l.torque_nm * tip_factor, o_r.torque_nm * tip_factor
        if mode != AssistMode.OFF and self.config.lateral_type != "none":
            rate_diff = om_r - om_l
            # the lateral torque the rider asks for: the rims' difference and the assist's,
            # which the nominal yaw models of (4.11)-(4.13) and fig. 4.17's C_1 follow
            known = (rim_r - rim_l) + (ff_r - ff_l) + (oh_r - oh_l) + (sl_tr - sl_tl)
            if isinstance(self.lateral, LateralForceType):
                applied = s.last_lateral_nm + (rim_r - rim_l)
                lat_state, lat = self.lateral.step(s.lateral, rate_diff, applied, known)
            else:
                lat_state, lat = self.lateral.step(s.lateral, known, rate_diff, heading)
            la_l, la_r = lat.torque_l_nm, lat.torque_r_nm

        descent = self._descent_brake(est.velocity_m_s, slope) if mode != AssistMode.OFF else 0.0
        req_l = ff_l + sl_tl + oh_l + at_l + la_l + descent
        req_r = ff_r + sl_tr + oh_r + at_r + la_r + descent

        # 3. safety --------------------------------------------------------------------
        stale = advance_staleness(s.ticks_since_valid, valid)
        inputs = SafetyInputs.from_tick(
            t, stale, speed_m_s=est.velocity_m_s, pitch_rad=est.phi_rad,
            pitch_rate_rad_s=phi_dot, slope_rad=slope, rider_torque_est_nm=rider_est,
            torque_limited=s.last_limited,
            rider_torque_est_lr_nm=(wit.expected_l_nm, wit.expected_r_nm), rim_witness=wit)
        if gated:
            req = t.request
            inputs = dataclasses.replace(inputs, request=OperatorRequest(AssistMode.OFF, req.reset, req.stop))
        safety_state, decision = self.safety.update(s.safety, inputs, t.tick)
        if gated and decision.state == SafetyState.STANDBY:
            decision = decision._replace(reason=NOT_CALIBRATED_REASON)

        # 4. limits, last --------------------------------------------------------------
        torque_mode = decision.motor_mode == MotorMode.TORQUE
        scale = decision.assist_scale if torque_mode else 0.0
        # a derate withdraws propulsion, never braking: torque against the motion passes whole
        # (overspeed downhill keeps braking)
        limiter, (out_l, out_r), limited = self.limiter.step(s.limiter, req_l, req_r, scale,
                                                             velocity=est.velocity_m_s)
        motor_mode = decision.motor_mode
        # hill-hold: hands off and slow while assisted, the motor nodes hold the chair
        park_state, parked = self.parking.step(
            s.parking, rim_l, rim_r, est.velocity_m_s,
            rims_ok and torque_mode and mode != AssistMode.SENSORLESS)
        if parked:
            torque_mode = False
            motor_mode = MotorMode.DAMPING
        if not torque_mode:
            # DAMPING, DISABLED and CLEAR_FAULT carry no torque; the limiter restarts at 0
            out_l = out_r = 0.0
            limiter = self.limiter.initial_state()
        if protect < 0.0 and motor_mode in (MotorMode.TORQUE, MotorMode.DAMPING):
            # the tip-over counter-torque acts in every state whose motor path is sound,
            # ESTOP included: damping a chair that rolls back in a wheelie would tip it over
            tmax = self.config.max_torque_nm
            out_l = max(-tmax, out_l + protect)
            out_r = max(-tmax, out_r + protect)
            motor_mode = MotorMode.TORQUE

        estimate = Estimate(
            est.velocity_m_s, est.theta_dot_rad_s, om_l, om_r, est.phi_rad, phi_dot,
            est.d_theta_nm, est.d_phi_nm, d_l, d_r, rider_est, heading, situation, slope)
        contrib = Contributions(ff_l, ff_r, sl_tl, sl_tr, oh_l, oh_r, at_l, at_r, la_l, la_r,
                                tip_factor, req_l, req_r, protect, descent)
        # the lateral torque that will act: the limited output's right-minus-left part
        lateral_applied = (out_r - out_l) if torque_mode else 0.0
        new = CoreState(
            enc_l, enc_r, speed_l, speed_r, bias_state, obs, started, dob_l, dob_r, sit_state,
            ff_state, att_state, lat_state, sl_l, sl_r, oh_state, safety_state, limiter,
            stale, out_l, out_r, lateral_applied, limited, mode, wit_state, gcheck, park_state)
        if not torque_mode and decision.state != SafetyState.SAFE_STOP:
            # no assist is acting: controller filters must not integrate a torque nobody applies
            new = self._reset_controllers(new, est.theta_dot_rad_s, om_l, om_r, heading)
        out = TickOutput(t.tick, out_l, out_r, motor_mode, limited, estimate, contrib, decision)
        return new, out


@lru_cache(maxsize=128)
def _make(cls: type, *args: object):
    """Blocks are immutable design objects: one per (class, config) is built and shared, so
    a parameter changed at run time rebuilds (discretises, solves Riccati for) only the
    blocks whose configuration it changed, at a tick boundary."""
    return cls(*args)


def _dob_args(sens: SensorlessAssistConfig) -> tuple:
    p = sens.observer_parameters()
    return (p["J_n"], p["B_n"], p["cutoff_rad_s"], p["dt"])


@contextmanager
def _block(label: str) -> Iterator[None]:
    """Say which block refused a parameter: the same name (dt, J_n …) occurs in several."""
    try:
        yield
    except ParameterError as exc:
        raise ParameterError(exc.name, exc.value, f"{exc.allowed} (in the {label})") from None


@lru_cache(maxsize=8)
def build_core(config: CoreConfig) -> Core:
    """The Core for a config, built once (discretisation, Riccati) and cached."""
    return Core(config)


def step(state: CoreState, tick_input: TickInput, config: CoreConfig) -> tuple[CoreState, TickOutput]:
    """One control period: the pure function of DESIGN.md section 3."""
    return build_core(config).step(state, tick_input)
