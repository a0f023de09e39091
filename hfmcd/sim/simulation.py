"""Closed-loop chair simulation: plant, drive, sensors and rider stepped per control period (L1).

``ChairSimulation.step(torque_cmd_l_nm, torque_cmd_r_nm)`` applies the commands for one
control period `dt` (the motors follow through their current-loop lag, `substeps` plant
integration steps per period) and returns the sensor readings sampled at the end of the
period — what the nodes answer to the next SYNC. Before the first step, `readings` holds the
sample at t = 0.

The rider's pattern is evaluated once per period at its start and held (ZOH); two things the
rider does depend on the chair and are applied here: the hands cannot push rims that run away
from them (`rider.hand_limited`, also for a helper's walking speed), and a rider in a wheelie
balances it (`rider.balance_torque_nm`) about a target between the casters' pitch (balance
level 0) and the balance point φ0 − lean (level 1); a braking grip is friction
(`rider.grip_torque_nm`); a rider with a target speed (`RiderInput.cruise_m_s`) sizes each
stroke at its catch by the speed the chair lacks and what the last stroke gave
(`rider.cruise_push_scale`, `rider.stroke_gain_m_s`, `rider.cruise_brake_scale`) and holds
that size for the stroke, and grips the rims while the chair runs faster
(`rider.cruise_hold_grip_nm`). The rim sensors see all of it.

No clock: time is tick · dt. Randomness: one numpy Generator, seeded from `seed` (or the
scenario's seed), owned by the sensor model.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hfmcd.errors import ParameterError
from hfmcd.sim.plant import (DriveState, GroundSlope, PitchContact, PlantParameters, PlantState,
                             chair_slopes, disturbances, drive_step, initial_drive,
                             initial_state, plant_step)
from hfmcd.sim.rider import (CRUISE_BAND_M_S, HANDS_OFF, RiderInput, balance_torque_nm, cruise_brake_scale,
                             cruise_hold_grip_nm, cruise_push_scale, grip_torque_nm,
                             hand_limited, stroke_gain_m_s)
from hfmcd.sim.scenarios import Scenario
from hfmcd.sim.sensors import SensorModel, SensorParameters, SensorReadings
from hfmcd.types import require_positive


class Truth(NamedTuple):
    """True values at the simulation's current time, to compare estimates against (SI)."""

    t_s: float
    tick: int
    speed_m_s: float                 # r θ̇, forward
    theta_rad: float                 # mean wheel angle θ
    theta_dot_rad_s: float           # mean wheel rate θ̇
    theta_dot_l_rad_s: float
    theta_dot_r_rad_s: float
    distance_m: float                # path distance s = r θ
    pitch_rad: float                 # φ, frame pitch from the vertical
    pitch_rate_rad_s: float
    heading_rad: float               # ψ, left positive
    yaw_rate_rad_s: float
    x_m: float
    y_m: float
    contact: PitchContact
    in_wheelie: bool
    caster_load_n: float
    along_slope_rad: float           # ground at the chair, along its heading (uphill positive)
    cross_slope_rad: float           # right side lower positive
    d_theta_nm: float                # (3.7): J_θ θ̈ + B_θ θ̇ − τ_motor − τ_rider, see Disturbances
    gravity_theta_nm: float
    rolling_theta_nm: float
    helper_theta_nm: float
    coupling_theta_nm: float
    d_lat_nm: float                  # (4.8): J_yaw δ̈ + B_yaw δ̇ − Δτ
    rider_torque_l_nm: float         # what the hands applied this period
    rider_torque_r_nm: float
    push_force_n: float
    lean_rad: float
    motor_torque_l_nm: float         # what the motors applied at the end of the period
    motor_torque_r_nm: float
    pitch_gyro_bias_rad_s: float
    yaw_gyro_bias_rad_s: float
    supply_voltage_v: float
    battery_charge_ah: float
    motor_temp_l_c: float
    motor_temp_r_c: float


class ChairSimulation:
    """A scenario run: ``step(torque_cmd_l_nm, torque_cmd_r_nm) -> SensorReadings``."""

    def __init__(self, scenario: Scenario, plant_params: PlantParameters | None = None,
                 sensor_params: SensorParameters | None = None, seed: int | None = None,
                 dt: float = 0.002, substeps: int = 2) -> None:
        if not isinstance(scenario, Scenario):
            raise ParameterError("scenario", scenario, "must be a Scenario")
        require_positive("dt", dt)
        if dt > 0.02:
            raise ParameterError("dt", dt, "must be <= 0.02 s (50 Hz) for the plant's integration")
        if not (isinstance(substeps, int) and 1 <= substeps <= 100):
            raise ParameterError("substeps", substeps, "must be an int in [1, 100]")
        if dt / substeps > 0.0025:
            raise ParameterError("substeps", substeps,
                                 f"must make dt/substeps <= 2.5 ms (dt = {dt} s)")
        self.scenario = scenario
        self.plant_params = PlantParameters() if plant_params is None else plant_params
        self.sensor_params = SensorParameters() if sensor_params is None else sensor_params
        self.seed = scenario.seed if seed is None else int(seed)
        self.dt = float(dt)
        self.substeps = substeps
        p = self.plant_params
        self._h = self.dt / substeps
        self._sensors = SensorModel(self.sensor_params, np.random.default_rng(self.seed),
                                    wheel_radius_m=p.wheel_radius_m, dt_s=self.dt)
        self._ground = scenario.course.ground_at(0.0, p.caster_ahead_m)
        self._state = initial_state(p, self._ground, scenario.initial_speed_m_s)
        self._drive = initial_drive(p.drive, scenario.initial_charge,
                                    scenario.initial_motor_temp_c)
        self._tick = 0
        self._applied = HANDS_OFF
        self._stroking = False          # the pattern's hands were on the rims last period
        self._stroke_scale = 1.0        # size of the current stroke, set at its catch
        self._stroke_push = False       # the current stroke is a push (not a braking grip)
        self._catch_speed = 0.0         # chair speed at the current stroke's catch, m/s
        self._stroke_gain = CRUISE_BAND_M_S   # the rider's idea of a full push's speed gain
        self._readings = self._read()

    # -- what callers look at ---------------------------------------------------------------
    @property
    def t_s(self) -> float:
        """Simulated time, s (tick · dt)."""
        return self._tick * self.dt

    @property
    def tick(self) -> int:
        """Control periods stepped so far."""
        return self._tick

    @property
    def state(self) -> PlantState:
        """True plant state."""
        return self._state

    @property
    def drive(self) -> DriveState:
        """True motor and battery state."""
        return self._drive

    @property
    def ground(self) -> GroundSlope:
        """The ground under the chair (road frame) at the last integration step."""
        return self._ground

    @property
    def readings(self) -> SensorReadings:
        """The latest sensor sample (at t_s)."""
        return self._readings

    @property
    def done(self) -> bool:
        """True once the scenario's duration has been simulated (stepping on is allowed)."""
        return self.t_s >= self.scenario.duration_s - 1e-9

    def truth(self) -> Truth:
        """True velocity, pitch, heading, disturbances and inputs now."""
        st = self._state
        p = self.plant_params
        a = self._applied
        d = disturbances(p, st, self._ground, a.push_force_n, a.lean_rad)
        r = p.wheel_radius_m
        drv = self._drive
        return Truth(
            t_s=self.t_s, tick=self._tick, speed_m_s=r * st.theta_dot_rad_s,
            theta_rad=st.theta_rad, theta_dot_rad_s=st.theta_dot_rad_s,
            theta_dot_l_rad_s=st.theta_dot_l_rad_s, theta_dot_r_rad_s=st.theta_dot_r_rad_s,
            distance_m=r * st.theta_rad, pitch_rad=st.phi_rad, pitch_rate_rad_s=st.phi_dot_rad_s,
            heading_rad=st.heading_rad, yaw_rate_rad_s=st.yaw_rate_rad_s, x_m=st.x_m, y_m=st.y_m,
            contact=PitchContact(st.contact), in_wheelie=st.in_wheelie,
            caster_load_n=st.caster_load_n, along_slope_rad=d.along_rad,
            cross_slope_rad=d.cross_rad, d_theta_nm=d.d_theta_nm,
            gravity_theta_nm=d.gravity_theta_nm, rolling_theta_nm=d.rolling_theta_nm,
            helper_theta_nm=d.helper_theta_nm, coupling_theta_nm=d.coupling_theta_nm,
            d_lat_nm=d.d_lat_nm, rider_torque_l_nm=a.tau_l_nm, rider_torque_r_nm=a.tau_r_nm,
            push_force_n=a.push_force_n, lean_rad=a.lean_rad,
            motor_torque_l_nm=drv.applied_l_nm, motor_torque_r_nm=drv.applied_r_nm,
            pitch_gyro_bias_rad_s=self._sensors.pitch_gyro_bias_rad_s,
            yaw_gyro_bias_rad_s=self._sensors.yaw_gyro_bias_rad_s,
            supply_voltage_v=drv.supply_voltage_v, battery_charge_ah=drv.charge_ah,
            motor_temp_l_c=drv.temp_l_c, motor_temp_r_c=drv.temp_r_c)

    # -- stepping -----------------------------------------------------------------------------
    def _rider(self, t_s: float) -> RiderInput:
        """The rider's pattern at t_s with the hand limits and the wheelie balance applied."""
        p = self.plant_params
        st = self._state
        x = self.scenario.rider(t_s)
        tau_l, tau_r = x.tau_l_nm, x.tau_r_nm
        brake_l, brake_r = x.brake_l_nm, x.brake_r_nm
        stroking = bool(tau_l or tau_r or brake_l or brake_r)
        cruise = x.cruise_m_s
        v = p.wheel_radius_m * st.theta_dot_rad_s
        if cruise == cruise:                          # not NaN: the rider holds a speed
            if stroking and not self._stroking:       # the catch: size this stroke
                self._stroke_push = not (brake_l or brake_r)
                self._catch_speed = v
                self._stroke_scale = (cruise_push_scale(v, cruise, self._stroke_gain)
                                      if self._stroke_push else cruise_brake_scale(v, cruise))
            s = self._stroke_scale
            hold = cruise_hold_grip_nm(v, cruise)
            tau_l, tau_r = tau_l * s, tau_r * s
            brake_l, brake_r = brake_l * s + hold, brake_r * s + hold
        elif stroking and not self._stroking:
            self._stroke_push = False                 # a stroke without a target teaches nothing
        if self._stroking and not stroking and self._stroke_push:   # the release: learn
            self._stroke_gain = stroke_gain_m_s(self._stroke_gain, self._stroke_scale,
                                                self._catch_speed, v)
        self._stroking = stroking
        if x.balance == x.balance:                    # not NaN: the rider balances
            caster = chair_slopes(st, self._ground)[2]
            balance_point = p.phi0_rad - x.lean_rad
            target = caster + x.balance * (balance_point - caster)
            half = 0.5 * balance_torque_nm(target, st.phi_rad, st.phi_dot_rad_s)
            tau_l += half
            tau_r += half
        rim = p.pushrim_radius_m
        hand = p.hand_speed_max_m_s
        v_l = rim * st.theta_dot_l_rad_s
        v_r = rim * st.theta_dot_r_rad_s
        tau_l = hand_limited(tau_l, v_l, hand)
        tau_r = hand_limited(tau_r, v_r, hand)
        if brake_l:
            tau_l += grip_torque_nm(brake_l, v_l)
        if brake_r:
            tau_r += grip_torque_nm(brake_r, v_r)
        push = x.push_force_n
        if push != 0.0:
            push = hand_limited(push, p.wheel_radius_m * st.theta_dot_rad_s,
                                p.helper_speed_max_m_s)
        return RiderInput(tau_l, tau_r, push, x.lean_rad, x.balance, brake_l, brake_r, cruise)

    def _read(self) -> SensorReadings:
        a = self._applied
        slope = chair_slopes(self._state, self._ground)[0]
        return self._sensors.read(self._state, self._drive, a.tau_l_nm, a.tau_r_nm, self.t_s,
                                  slope)

    def step(self, torque_cmd_l_nm: float, torque_cmd_r_nm: float) -> SensorReadings:
        """Apply the torque commands (N·m at each wheel) for one period; return the readings."""
        if not math.isfinite(torque_cmd_l_nm):
            raise ParameterError("torque_cmd_l_nm", torque_cmd_l_nm, "must be a finite number")
        if not math.isfinite(torque_cmd_r_nm):
            raise ParameterError("torque_cmd_r_nm", torque_cmd_r_nm, "must be a finite number")
        p = self.plant_params
        drive_params = p.drive
        course = self.scenario.course
        caster_ahead = p.caster_ahead_m
        r = p.wheel_radius_m
        h = self._h
        a = self._applied = self._rider(self._tick * self.dt)
        st = self._state
        drv = self._drive
        ground = self._ground
        for _ in range(self.substeps):
            ground = course.ground_at(r * 0.5 * (st.theta_l_rad + st.theta_r_rad), caster_ahead)
            drv = drive_step(drive_params, drv, torque_cmd_l_nm, torque_cmd_r_nm,
                             st.theta_dot_l_rad_s, st.theta_dot_r_rad_s, h)
            st = plant_step(p, st, drv.applied_l_nm, drv.applied_r_nm, a.tau_l_nm, a.tau_r_nm,
                            a.push_force_n, ground, h, a.lean_rad)
        self._state = st
        self._drive = drv
        self._ground = ground
        self._tick += 1
        self._readings = self._read()
        return self._readings
