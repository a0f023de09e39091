"""Sensor models of the chair's CAN nodes (L1, pure; randomness from a caller's Generator).

Outputs follow Table 3.1 of the dissertation (encoder θ, gyro φ̇, accelerometer a_x, a_z) with
the imperfections a real sensor has:

- encoder: wheel angle quantised to `counts_per_rev`, floor like an incremental counter,
  wrapped to 16 bits unsigned as the CAN frame carries it. A hub motor's encoder measures the
  rotor against the stator, i.e. the wheel against the frame, θ_enc = θ + φ (the wheel's
  forward rotation and the frame's nose-up pitch turn in opposite senses seen from the side);
  ``encoder_relative_to_frame=False`` gives the idealised θ of Table 3.1.
- gyro (pitch and yaw): rate + bias + a random-walk drift of the bias + white noise, plus
  scheduled impulses (the injected noise of fig. 3.11). The yaw gyro is tilted with the frame
  and sees ψ̇ cos φ.
- accelerometer: specific force at the IMU in its own axes. At the axle, with the IMU aligned
  to the frame and on level ground this is exactly Table 3.1:
  a_x = r θ̈ cos φ + g sin φ, a_z = g cos φ − r θ̈ sin φ. On a slope α the path acceleration
  enters as r θ̈ cos(φ − α); an IMU away from the axle adds the lever-arm terms φ̈ × ρ − φ̇² ρ
  and −ψ̇² x; the mounting pitch offset rotates the axes.
- rim torque: the rider's torque + white noise + offset; motor torque: the applied torque (as
  the node measures it from its current) + white noise; supply voltage and motor temperature
  with small white noise.

Noise is drawn from the Generator in blocks (one call per 512 readings); each reading consumes
the same number of draws whatever the parameters, so a seed fixes the whole record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hfmcd.errors import ParameterError
from hfmcd.sim.plant import DriveState, PlantState
from hfmcd.types import GRAVITY_M_S2, require_positive, require_range

_TWO_PI = 2.0 * math.pi
_DRAWS_PER_READ = 13
_BLOCK_READS = 512
_ENCODER_MODULUS = 1 << 16


class GyroImpulse(NamedTuple):
    """An added gyro error: `rate_rad_s` during [start_s, start_s + duration_s) (fig. 3.11)."""

    start_s: float
    duration_s: float
    rate_rad_s: float


@dataclass(frozen=True, slots=True)
class GyroParameters:
    """One gyro axis. Defaults: a consumer MEMS gyro, uncalibrated.

    noise_std_rad_s is per sample (≈ 0.01 °/s/√Hz over a 250 Hz band); the bias walks as
    b_(k+1) = b_k + bias_walk · √dt · N(0, 1), so var(b(t) − b(0)) = bias_walk² t.
    """

    noise_std_rad_s: float = 0.003
    bias_rad_s: float = 0.005
    bias_walk_rad_s_sqrt_s: float = 2e-4

    def __post_init__(self) -> None:
        require_range("noise_std_rad_s", self.noise_std_rad_s, 0.0, 1.0, "rad/s")
        require_range("bias_rad_s", self.bias_rad_s, -1.0, 1.0, "rad/s")
        require_range("bias_walk_rad_s_sqrt_s", self.bias_walk_rad_s_sqrt_s, 0.0, 0.1)


@dataclass(frozen=True, slots=True)
class SensorParameters:
    """All sensors of the chair. Positions in frame coordinates from the axle (ahead, above)."""

    encoder_counts_per_rev: int = 4096
    encoder_offset_counts: tuple[int, int] = (0, 0)     # count at θ = 0, left and right
    encoder_relative_to_frame: bool = True
    motor_torque_noise_nm: float = 0.05
    rim_torque_noise_nm: float = 0.2
    rim_torque_offset_nm: tuple[float, float] = (0.0, 0.0)
    pitch_gyro: GyroParameters = GyroParameters()
    yaw_gyro: GyroParameters = GyroParameters(bias_rad_s=-0.004)
    gyro_impulses: tuple[GyroImpulse, ...] = ()         # on the pitch gyro
    accel_noise_m_s2: float = 0.05
    accel_bias_m_s2: tuple[float, float] = (0.0, 0.0)   # x, z
    imu_mount_pitch_rad: float = 0.0                    # IMU axes pitched nose-up from the frame
    imu_position_m: tuple[float, float] = (0.0, 0.0)    # ahead of, above the axle
    voltage_noise_v: float = 0.02
    temperature_noise_c: float = 0.1

    def __post_init__(self) -> None:
        n = self.encoder_counts_per_rev
        if not (isinstance(n, int) and 1 <= n <= 1 << 20):
            raise ParameterError("encoder_counts_per_rev", n, "must be an int in [1, 2**20]")
        for name in ("encoder_offset_counts", "rim_torque_offset_nm", "accel_bias_m_s2",
                     "imu_position_m"):
            v = getattr(self, name)
            if not (isinstance(v, tuple) and len(v) == 2):
                raise ParameterError(name, v, "must be a pair (left, right) / (x, z)")
        for name in ("motor_torque_noise_nm", "rim_torque_noise_nm", "accel_noise_m_s2",
                     "voltage_noise_v", "temperature_noise_c"):
            require_range(name, getattr(self, name), 0.0, 10.0)
        require_range("imu_mount_pitch_rad", self.imu_mount_pitch_rad, -0.5, 0.5, "rad")
        for imp in self.gyro_impulses:
            if not (isinstance(imp, tuple) and len(imp) == 3 and imp[1] >= 0.0):
                raise ParameterError("gyro_impulses", imp,
                                     "must hold GyroImpulse(start_s, duration_s >= 0, rate)")


class SensorReadings(NamedTuple):
    """One sample of every sensor, as the nodes would put it on the bus (before scaling)."""

    encoder_count_l: int          # 0..65535, wrapping
    encoder_count_r: int
    motor_torque_l_nm: float      # measured from the motor current
    motor_torque_r_nm: float
    rim_torque_l_nm: float        # pushrim torsion sensors, forward positive
    rim_torque_r_nm: float
    pitch_rate_rad_s: float       # nose-up positive
    yaw_rate_rad_s: float         # left positive
    accel_x_m_s2: float           # forward (IMU axes)
    accel_z_m_s2: float           # up
    supply_voltage_v: float
    motor_temp_l_c: float
    motor_temp_r_c: float


class SensorModel:
    """Samples the sensors from the true state. Stateful only in its noise and bias drift.

    ``SensorModel(params, rng, wheel_radius_m, dt_s)``: rng a numpy Generator owned by this
    model; dt_s the sample period (bias random walk); wheel_radius_m for the path acceleration.
    """

    def __init__(self, params: SensorParameters, rng: np.random.Generator,
                 wheel_radius_m: float = 0.30, dt_s: float = 0.002) -> None:
        if not isinstance(params, SensorParameters):
            raise ParameterError("params", params, "must be a SensorParameters")
        if not isinstance(rng, np.random.Generator):
            raise ParameterError("rng", rng, "must be a numpy.random.Generator")
        require_positive("wheel_radius_m", wheel_radius_m)
        require_positive("dt_s", dt_s)
        self.params = params
        self._rng = rng
        self._r = wheel_radius_m
        self._counts_per_rad = params.encoder_counts_per_rev / _TWO_PI
        self._walk_pitch = params.pitch_gyro.bias_walk_rad_s_sqrt_s * math.sqrt(dt_s)
        self._walk_yaw = params.yaw_gyro.bias_walk_rad_s_sqrt_s * math.sqrt(dt_s)
        self._bias_pitch = params.pitch_gyro.bias_rad_s
        self._bias_yaw = params.yaw_gyro.bias_rad_s
        self._buf: list[float] = []
        self._i = 0

    @property
    def pitch_gyro_bias_rad_s(self) -> float:
        """The pitch gyro's true bias now (initial bias plus drift)."""
        return self._bias_pitch

    @property
    def yaw_gyro_bias_rad_s(self) -> float:
        """The yaw gyro's true bias now."""
        return self._bias_yaw

    def encoder_counts(self, state: PlantState) -> tuple[int, int]:
        """Wrapped 16-bit counts of both wheels for `state` (no noise: quantisation only)."""
        p = self.params
        frame = state.phi_rad if p.encoder_relative_to_frame else 0.0
        k = self._counts_per_rad
        off_l, off_r = p.encoder_offset_counts
        return ((math.floor((state.theta_l_rad + frame) * k) + off_l) % _ENCODER_MODULUS,
                (math.floor((state.theta_r_rad + frame) * k) + off_r) % _ENCODER_MODULUS)

    def read(self, state: PlantState, drive: DriveState, rider_torque_l_nm: float,
             rider_torque_r_nm: float, t_s: float, path_slope_rad: float = 0.0
             ) -> SensorReadings:
        """Sample every sensor at time `t_s` (s) for the true `state` and `drive`.

        path_slope_rad: the slope of the path under the rear wheels along the chair's heading
        (uphill positive), the direction of the axle's acceleration.
        """
        i = self._i
        if i + _DRAWS_PER_READ > len(self._buf):
            self._buf = self._rng.standard_normal(_DRAWS_PER_READ * _BLOCK_READS).tolist()
            i = 0
        n = self._buf
        self._i = i + _DRAWS_PER_READ
        p = self.params
        enc_l, enc_r = self.encoder_counts(state)

        phi = state.phi_rad
        phid = state.phi_dot_rad_s
        impulse = 0.0
        for imp in p.gyro_impulses:
            if imp.start_s <= t_s < imp.start_s + imp.duration_s:
                impulse += imp.rate_rad_s
        pitch_rate = phid + self._bias_pitch + p.pitch_gyro.noise_std_rad_s * n[i] + impulse
        yaw_rate = (state.yaw_rate_rad_s * math.cos(phi) + self._bias_yaw
                    + p.yaw_gyro.noise_std_rad_s * n[i + 1])
        self._bias_pitch += self._walk_pitch * n[i + 2]
        self._bias_yaw += self._walk_yaw * n[i + 3]

        # specific force f = a − g at the IMU, world axes (forward, up); the axle accelerates
        # along the path
        acc = state.accel_along_m_s2
        if path_slope_rad == 0.0:
            fx = acc
            fz = GRAVITY_M_S2
        else:
            fx = acc * math.cos(path_slope_rad)
            fz = acc * math.sin(path_slope_rad) + GRAVITY_M_S2
        px, pz = p.imu_position_m
        if px != 0.0 or pz != 0.0:
            cp, sp = math.cos(phi), math.sin(phi)
            rx, rz = px * cp - pz * sp, px * sp + pz * cp        # lever arm, world axes
            phidd = state.phi_ddot_rad_s2
            yaw2 = state.yaw_rate_rad_s * state.yaw_rate_rad_s
            fx += -phidd * rz - phid * phid * rx - yaw2 * px
            fz += phidd * rx - phid * phid * rz
        ang = phi + p.imu_mount_pitch_rad
        ca, sa = math.cos(ang), math.sin(ang)
        bx, bz = p.accel_bias_m_s2
        sigma_a = p.accel_noise_m_s2
        sm = p.motor_torque_noise_nm
        sr = p.rim_torque_noise_nm
        off_l, off_r = p.rim_torque_offset_nm
        st = p.temperature_noise_c
        return SensorReadings(                                    # positional: hot path
            enc_l, enc_r,                                         # encoder_count_l/r
            drive.applied_l_nm + sm * n[i + 6],                   # motor_torque_l_nm
            drive.applied_r_nm + sm * n[i + 7],                   # motor_torque_r_nm
            rider_torque_l_nm + off_l + sr * n[i + 8],            # rim_torque_l_nm
            rider_torque_r_nm + off_r + sr * n[i + 9],            # rim_torque_r_nm
            pitch_rate, yaw_rate,                                 # pitch/yaw_rate_rad_s
            fx * ca + fz * sa + bx + sigma_a * n[i + 4],          # accel_x_m_s2
            -fx * sa + fz * ca + bz + sigma_a * n[i + 5],         # accel_z_m_s2
            drive.supply_voltage_v + p.voltage_noise_v * n[i + 10],   # supply_voltage_v
            drive.temp_l_c + st * n[i + 11],                      # motor_temp_l_c
            drive.temp_r_c + st * n[i + 12],                      # motor_temp_r_c
        )
