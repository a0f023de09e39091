"""Sensor models: encoder quantisation and wrap, gyro noise/bias/drift/impulses, accelerometer
output equations of Table 3.1, torque sensors, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.errors import ParameterError
from hfmcd.sim.plant import DriveState, PlantState
from hfmcd.sim.sensors import (GyroImpulse, GyroParameters, SensorModel, SensorParameters)
from hfmcd.types import GRAVITY_M_S2 as G

DT = 0.002
QUIET = GyroParameters(noise_std_rad_s=0.0, bias_rad_s=0.0, bias_walk_rad_s_sqrt_s=0.0)


def noiseless(**changes) -> SensorParameters:
    base = dict(motor_torque_noise_nm=0.0, rim_torque_noise_nm=0.0, pitch_gyro=QUIET,
                yaw_gyro=QUIET, accel_noise_m_s2=0.0, voltage_noise_v=0.0,
                temperature_noise_c=0.0)
    base.update(changes)
    return SensorParameters(**base)


def model(params: SensorParameters, seed: int = 0) -> SensorModel:
    return SensorModel(params, np.random.default_rng(seed), wheel_radius_m=0.3, dt_s=DT)


DRIVE = DriveState()


# --- encoder -------------------------------------------------------------------------------

def test_encoder_step_is_two_pi_over_counts():
    counts = 4096
    m = model(noiseless(encoder_counts_per_rev=counts))
    step = 2 * math.pi / counts
    for k in range(-5, 6):
        inside = PlantState(theta_l_rad=(k + 0.5) * step, theta_r_rad=(k + 0.999) * step)
        assert m.encoder_counts(inside) == (k % 65536, k % 65536)
    # one count per step, floor like an incremental counter
    assert m.encoder_counts(PlantState(theta_l_rad=step * 1.000001))[0] == 1
    assert m.encoder_counts(PlantState(theta_l_rad=step * 0.999999))[0] == 0


@pytest.mark.parametrize("counts", [500, 1024, 4096, 10000])
def test_encoder_resolution_is_configurable(counts):
    m = model(noiseless(encoder_counts_per_rev=counts))
    one_rev = PlantState(theta_l_rad=2 * math.pi + 1e-9, theta_r_rad=-2 * math.pi + 1e-9)
    assert m.encoder_counts(one_rev) == (counts, 65536 - counts)


def test_encoder_wraps_at_16_bits_unsigned_with_its_offset():
    m = model(noiseless(encoder_offset_counts=(65530, 0)))
    step = 2 * math.pi / 4096
    assert m.encoder_counts(PlantState(theta_l_rad=5.5 * step))[0] == 65535
    assert m.encoder_counts(PlantState(theta_l_rad=6.5 * step))[0] == 0      # wrapped
    assert m.encoder_counts(PlantState(theta_r_rad=-0.5 * step))[1] == 65535  # backwards


def test_hub_motor_encoder_measures_the_wheel_against_the_frame():
    # θ_enc = θ + φ: pitching the frame back (a wheelie without rolling) turns the encoder
    st = PlantState(phi_rad=2 * math.pi / 4096 * 10.5)
    assert model(noiseless()).encoder_counts(st) == (10, 10)
    assert model(noiseless(encoder_relative_to_frame=False)).encoder_counts(st) == (0, 0)


# --- gyro --------------------------------------------------------------------------------

def gyro_run(params: SensorParameters, n: int, seed: int = 1):
    m = model(params, seed)
    rates, biases = [], []
    for _ in range(n):
        biases.append(m.pitch_gyro_bias_rad_s)
        rates.append(m.read(PlantState(phi_dot_rad_s=0.1), DRIVE, 0.0, 0.0, 0.0)
                     .pitch_rate_rad_s)
    return np.array(rates), np.array(biases), m


def test_gyro_white_noise_has_the_stated_std():
    # reading − true rate − current bias is the white noise; 20000 samples estimate its std
    # to 1/√(2N) = 0.5 %: 3 % is six standard errors
    g = GyroParameters(noise_std_rad_s=0.003, bias_rad_s=0.01, bias_walk_rad_s_sqrt_s=2e-4)
    rates, biases, _ = gyro_run(noiseless(pitch_gyro=g), 20000)
    noise = rates - 0.1 - biases
    assert np.std(noise) == pytest.approx(0.003, rel=0.03)
    assert abs(np.mean(noise)) < 5 * 0.003 / math.sqrt(20000)


def test_gyro_bias_drift_is_a_random_walk_of_the_stated_density():
    # increments are iid N(0, walk² dt): their variance is estimated to √(2/N) = 1 % with
    # N = 20000 (5 % = five standard errors) and their lag-1 correlation is within 5/√N
    walk = 2e-4
    g = GyroParameters(noise_std_rad_s=0.003, bias_rad_s=0.01, bias_walk_rad_s_sqrt_s=walk)
    _, biases, m = gyro_run(noiseless(pitch_gyro=g), 20001)
    inc = np.diff(biases)
    assert np.var(inc) == pytest.approx(walk ** 2 * DT, rel=0.05)
    rho = np.corrcoef(inc[:-1], inc[1:])[0, 1]
    assert abs(rho) < 5 / math.sqrt(len(inc))
    assert biases[0] == 0.01 and m.pitch_gyro_bias_rad_s != 0.01


def test_gyro_bias_spread_grows_with_the_square_root_of_time():
    # across 400 independent gyros the spread of b(T) − b(0) is walk·√T; the std estimate
    # has a standard error of 1/√(2·400) = 3.5 %: 15 % tolerance
    walk, n_reads = 1e-3, 500
    ends = [gyro_run(noiseless(pitch_gyro=GyroParameters(bias_walk_rad_s_sqrt_s=walk,
                                                          bias_rad_s=0.0)), n_reads, s)[2]
            .pitch_gyro_bias_rad_s for s in range(400)]
    assert np.std(ends) == pytest.approx(walk * math.sqrt(n_reads * DT), rel=0.15)


def test_gyro_without_drift_keeps_its_bias():
    _, biases, _ = gyro_run(noiseless(pitch_gyro=GyroParameters(bias_rad_s=0.02,
                                                                 bias_walk_rad_s_sqrt_s=0.0)),
                            100)
    assert np.all(biases == 0.02)


def test_gyro_impulse_noise_is_added_only_inside_its_window():
    # fig. 3.11: the same seed with and without the impulse differs by exactly the impulse
    plain = model(SensorParameters(), seed=3)
    hit = model(SensorParameters(gyro_impulses=(GyroImpulse(10.0, 0.1, 0.5),)), seed=3)
    st = PlantState(phi_dot_rad_s=0.05)
    for k in range(100):
        t = 9.95 + k * 0.002
        a = plain.read(st, DRIVE, 0, 0, t).pitch_rate_rad_s
        b = hit.read(st, DRIVE, 0, 0, t).pitch_rate_rad_s
        assert b - a == pytest.approx(0.5 if 10.0 <= t < 10.1 else 0.0, abs=1e-12)


def test_yaw_gyro_sees_the_yaw_rate_tilted_with_the_frame():
    r = model(noiseless()).read(PlantState(yaw_rate_rad_s=0.5, phi_rad=0.3), DRIVE, 0, 0, 0)
    assert r.yaw_rate_rad_s == pytest.approx(0.5 * math.cos(0.3), rel=1e-12)


# --- accelerometer: Table 3.1 ----------------------------------------------------------------

@pytest.mark.parametrize("phi, accel", [(0.0, 0.0), (0.1, 0.0), (0.1, 1.5), (-0.2, -0.8)])
def test_accelerometer_is_table_3_1_at_the_axle_on_level_ground(phi, accel):
    st = PlantState(phi_rad=phi, accel_along_m_s2=accel)
    r = model(noiseless()).read(st, DRIVE, 0, 0, 0)
    assert r.accel_x_m_s2 == pytest.approx(accel * math.cos(phi) + G * math.sin(phi), abs=1e-12)
    assert r.accel_z_m_s2 == pytest.approx(G * math.cos(phi) - accel * math.sin(phi), abs=1e-12)


def test_accelerometer_at_rest_on_a_slope_sees_gravity_at_the_slope_angle():
    st = PlantState(phi_rad=0.06)
    r = model(noiseless()).read(st, DRIVE, 0, 0, 0, path_slope_rad=0.06)
    assert r.accel_x_m_s2 == pytest.approx(G * math.sin(0.06), abs=1e-12)
    # accelerating along the slope with the frame on it: r θ̈ along the frame's x axis
    st = st._replace(accel_along_m_s2=1.0)
    r = model(noiseless()).read(st, DRIVE, 0, 0, 0, path_slope_rad=0.06)
    assert r.accel_x_m_s2 == pytest.approx(1.0 + G * math.sin(0.06), abs=1e-12)


def test_imu_mounting_pitch_rotates_the_measured_axes():
    r = model(noiseless(imu_mount_pitch_rad=0.02)).read(PlantState(), DRIVE, 0, 0, 0)
    assert r.accel_x_m_s2 == pytest.approx(G * math.sin(0.02), abs=1e-12)


def test_imu_above_the_axle_sees_the_centripetal_pitch_acceleration():
    # pure pitch rotation ω about the axle, IMU 0.4 m above it: −ω² 0.4 along the frame's z
    st = PlantState(phi_dot_rad_s=2.0)
    r = model(noiseless(imu_position_m=(0.0, 0.4))).read(st, DRIVE, 0, 0, 0)
    assert r.accel_z_m_s2 == pytest.approx(G - 4.0 * 0.4, abs=1e-12)
    # and the tangential one for φ̈: the point above the axle accelerates backward
    st = PlantState(phi_ddot_rad_s2=3.0)
    r = model(noiseless(imu_position_m=(0.0, 0.4))).read(st, DRIVE, 0, 0, 0)
    assert r.accel_x_m_s2 == pytest.approx(-3.0 * 0.4, abs=1e-12)


# --- torque, supply, noise and determinism -------------------------------------------------

def test_rim_and_motor_torque_readings():
    params = noiseless(rim_torque_offset_nm=(0.5, -0.25))
    drive = DriveState(applied_l_nm=3.0, applied_r_nm=-2.0, supply_voltage_v=23.5,
                       temp_l_c=41.0, temp_r_c=42.0)
    r = model(params).read(PlantState(), drive, 10.0, 12.0, 0.0)
    assert (r.rim_torque_l_nm, r.rim_torque_r_nm) == (10.5, 11.75)
    assert (r.motor_torque_l_nm, r.motor_torque_r_nm) == (3.0, -2.0)
    assert (r.supply_voltage_v, r.motor_temp_l_c, r.motor_temp_r_c) == (23.5, 41.0, 42.0)


def test_rim_torque_noise_has_the_stated_std():
    m = model(SensorParameters(rim_torque_noise_nm=0.2), seed=5)
    x = np.array([m.read(PlantState(), DRIVE, 4.0, 0.0, 0.0).rim_torque_l_nm
                  for _ in range(10000)])
    assert np.std(x) == pytest.approx(0.2, rel=0.04)    # 1/√(2N) = 0.7 %: six errors
    assert np.mean(x) == pytest.approx(4.0, abs=5 * 0.2 / 100)


def test_same_seed_same_readings_and_noise_draws_do_not_depend_on_other_channels():
    st = PlantState(phi_dot_rad_s=0.1, theta_l_rad=1.0)
    a = model(SensorParameters(), seed=9)
    b = model(SensorParameters(), seed=9)
    c = model(SensorParameters(rim_torque_noise_nm=0.0), seed=9)
    for _ in range(1200):                       # crosses a noise-block refill
        ra, rb, rc = (m.read(st, DRIVE, 1.0, 1.0, 0.0) for m in (a, b, c))
        assert ra == rb
        assert ra.pitch_rate_rad_s == rc.pitch_rate_rad_s
        assert rc.rim_torque_l_nm == 1.0
    d = model(SensorParameters(), seed=10)
    assert d.read(st, DRIVE, 1.0, 1.0, 0.0) != a.read(st, DRIVE, 1.0, 1.0, 0.0)


@pytest.mark.parametrize("changes, name", [
    (dict(encoder_counts_per_rev=0), "encoder_counts_per_rev"),
    (dict(encoder_counts_per_rev=4096.0), "encoder_counts_per_rev"),
    (dict(rim_torque_noise_nm=-1.0), "rim_torque_noise_nm"),
    (dict(encoder_offset_counts=(1, 2, 3)), "encoder_offset_counts"),
    (dict(gyro_impulses=(GyroImpulse(1.0, -1.0, 0.1),)), "gyro_impulses"),
])
def test_bad_sensor_parameters_are_named(changes, name):
    with pytest.raises(ParameterError) as err:
        SensorParameters(**changes)
    assert err.value.name == name


def test_sensor_model_needs_a_generator():
    with pytest.raises(ParameterError, match="rng"):
        SensorModel(SensorParameters(), 42)                   # type: ignore[arg-type]
