"""Sensor calibration at rest, on the simulator with known truth (hfmcd.commissioning.calibration).

Tolerances are 4 standard errors of the window mean (argued per test from the sensor's
noise and the window length): the runs are seeded, so a test cannot flake, and 4 σ is
where an honest estimator almost never lands by chance.
"""

from __future__ import annotations

import dataclasses
import math
import re

import pytest

from hfmcd.commissioning.calibration import CalibrationConfig, CalibrationSession
from hfmcd.commissioning.session import RefusalCode, SessionState
from hfmcd.commissioning.simulate import drive, status_only
from hfmcd.errors import ParameterError
from hfmcd.sim.plant import chair_slopes
from hfmcd.sim.rider import RiderInput
from hfmcd.sim.scenarios import Course, Scenario, Segment, level_course, scenario
from hfmcd.sim.sensors import GyroImpulse, GyroParameters, SensorParameters
from hfmcd.sim.simulation import ChairSimulation
from hfmcd.types import GRAVITY_M_S2, NodeId, TickInput

G = GRAVITY_M_S2
N = 1000                      # samples in the default 2 s window at 500 Hz
SE_GYRO = 0.003 / math.sqrt(N)           # 9.5e-5 rad/s: the simulated gyro's white noise
SE_TILT = 0.05 / (G * math.sqrt(N))      # 1.6e-4 rad: accelerometer x noise over g
SE_ACCEL = 0.05 / math.sqrt(N)           # 1.6e-3 m/s²
SE_RIM = 0.2 / math.sqrt(N)              # 6.3e-3 N·m

INJECTED = SensorParameters(
    pitch_gyro=GyroParameters(bias_rad_s=0.012),
    yaw_gyro=GyroParameters(bias_rad_s=-0.007),
    imu_mount_pitch_rad=0.02,
    rim_torque_offset_nm=(0.7, -0.4),
    accel_bias_m_s2=(0.0, 0.2),
)


def calibrate(sim: ChairSimulation, config: CalibrationConfig | None = None, *, hook=None,
              operator=None, max_ticks: int = 20_000, record: bool = False):
    session = CalibrationSession(config)
    return drive(sim, status_only(session.step), max_ticks=max_ticks, hook=hook,
                 operator=operator, record=record)


def degrees_in(message: str) -> list[float]:
    """The angles a message states ('1.98°' → 1.98)."""
    return [float(x) for x in re.findall(r"(-?\d+(?:\.\d+)?)°", message)]


def window_mean(run, window, field: str) -> float:
    """Mean of a truth field over a result window (the biases walk; compare like with like)."""
    vals = [getattr(s.truth, field) for s in run.samples
            if window.start_tick <= s.tick_input.tick <= window.end_tick]
    return sum(vals) / len(vals)


class HoldAndTurn:
    """An attendant holding the chair still on a slope (gravity of (3.2) cancelled, wheels
    damped) who, from ``start_tick``, turns it on the spot by ``turn_rad`` over
    ``duration_s`` (a raised-cosine heading profile tracked by a stiff PD on the heading)."""

    def __init__(self, start_tick: int | None = None, turn_rad: float = math.pi,
                 duration_s: float = 4.0, dt: float = 0.002) -> None:
        self.start, self.turn, self.n = start_tick, turn_rad, round(duration_s / dt)
        self.tick = 0
        self.heading0: float | None = None

    def __call__(self, sim: ChairSimulation) -> tuple[float, float]:
        p, st = sim.plant_params, sim.state
        if self.heading0 is None:
            self.heading0 = st.heading_rad
        along, _, _ = chair_slopes(st, sim.ground)
        hold = 0.5 * p.total_mass_kg * G * p.wheel_radius_m * math.sin(along)
        u = 0.0
        if self.start is not None and self.tick >= self.start:
            x = min(1.0, (self.tick - self.start) / self.n)
            target = self.heading0 + self.turn * 0.5 * (1.0 - math.cos(math.pi * x))
            u = 200.0 * (target - st.heading_rad) - 60.0 * st.yaw_rate_rad_s
        self.tick += 1
        return (hold - 40.0 * st.theta_dot_l_rad_s - u, hold - 40.0 * st.theta_dot_r_rad_s + u)


def slope_sim(slope_rad: float, sensors: SensorParameters = INJECTED) -> ChairSimulation:
    sc = Scenario("slope", 120.0, Course((Segment(100.0, along_slope_rad=slope_rad),)),
                  scenario("standstill").rider, seed=7)
    return ChairSimulation(sc, sensor_params=sensors)


def standstill(sensors: SensorParameters = INJECTED, rider=None, seed: int = 100) -> ChairSimulation:
    sc = scenario("standstill")
    if rider is not None:
        sc = Scenario("standstill", 20.0, level_course(), rider, seed=seed)
    return ChairSimulation(sc, sensor_params=sensors, seed=seed)


# -- recovery of injected values ------------------------------------------------------------
def test_recovers_gyro_biases_mount_pitch_accel_z_offset_and_rim_offsets() -> None:
    run = calibrate(standstill(), record=True)
    assert run.status.state == SessionState.DONE, run.status.prompt
    r = run.status.result
    w = r.pitch_gyro_bias_rad_s.windows[0]
    assert (w.samples, w.duration_s) == (N, 2.0)
    assert w.start_tick == 250                  # after the 0.5 s settling
    # gyro biases: against the true bias averaged over the same window (it walks by
    # 2e-4 rad/s/√s, 1.6e-4 rad/s over 2 s, so the window mean is the thing measured)
    true_pitch = window_mean(run, w, "pitch_gyro_bias_rad_s")
    true_yaw = window_mean(run, w, "yaw_gyro_bias_rad_s")
    assert abs(r.pitch_gyro_bias_rad_s.value - true_pitch) < 4 * SE_GYRO
    assert abs(r.yaw_gyro_bias_rad_s.value - true_yaw) < 4 * SE_GYRO
    # mounting pitch (b_x = 0 here, so the effective pitch is the true one) and b_z
    assert abs(r.mount_pitch_rad.value - 0.02) < 4 * SE_TILT
    assert abs(r.accel_z_offset_m_s2.value - 0.2) < 4 * SE_ACCEL
    assert abs(r.rim_offset_l_nm.value - 0.7) < 4 * SE_RIM
    assert abs(r.rim_offset_r_nm.value + 0.4) < 4 * SE_RIM
    assert r.ground_slope_rad is None and r.method == "level floor assumed"


def test_standard_errors_are_the_noise_over_root_n() -> None:
    # the sample std of 1000 white samples is within ±10 % of σ at 4.5 sigmas of its own
    # spread (σ_s/σ ≈ 1/√(2n) = 2.2 %)
    r = calibrate(standstill()).status.result
    for measured, se in ((r.pitch_gyro_bias_rad_s, SE_GYRO), (r.mount_pitch_rad, SE_TILT),
                         (r.accel_z_offset_m_s2, SE_ACCEL), (r.rim_offset_l_nm, SE_RIM)):
        assert measured.std_error == pytest.approx(se, rel=0.10)


def test_accelerometer_x_offset_is_folded_into_the_effective_mount_pitch() -> None:
    # one pose cannot tell b_x from the mounting pitch: the result is the pitch that zeroes
    # a_x at rest, asin(sin(m) + b_x/g), and b_z follows from it
    sensors = SensorParameters(imu_mount_pitch_rad=0.01, accel_bias_m_s2=(0.1, 0.2))
    r = calibrate(standstill(sensors)).status.result
    m_eff = math.asin(math.sin(0.01) + 0.1 / G)
    assert abs(r.mount_pitch_rad.value - m_eff) < 4 * SE_TILT
    bz = G * math.cos(0.01) + 0.2 - G * math.cos(m_eff)
    assert abs(r.accel_z_offset_m_s2.value - bz) < 4 * SE_ACCEL
    assert "accel.x" not in " ".join(r.parameters())


def test_parameters_name_every_value() -> None:
    r = calibrate(standstill()).status.result
    assert r.parameters() == {
        "imu.pitch_gyro_bias_rad_s": r.pitch_gyro_bias_rad_s.value,
        "imu.yaw_gyro_bias_rad_s": r.yaw_gyro_bias_rad_s.value,
        "imu.mount_pitch_rad": r.mount_pitch_rad.value,
        "imu.accel_z_offset_m_s2": r.accel_z_offset_m_s2.value,
        "rim.offset_l_nm": r.rim_offset_l_nm.value,
        "rim.offset_r_nm": r.rim_offset_r_nm.value,
    }


# -- slope against mounting pitch -----------------------------------------------------------
def test_heading_reversal_separates_ground_slope_from_mount_pitch() -> None:
    slope = math.radians(1.0)
    cfg = CalibrationConfig(heading_reversal=True)
    hold = HoldAndTurn(start_tick=1300)
    run = calibrate(slope_sim(slope), cfg, operator=hold)
    assert run.status.state == SessionState.DONE, run.status.prompt
    r = run.status.result
    assert r.method == "heading reversal"
    assert len(r.mount_pitch_rad.windows) == 2
    # each of m = (t_A + t_B)/2 and α = (t_A − t_B)/2 has the standard error SE_TILT/√2
    se = SE_TILT / math.sqrt(2)
    assert r.mount_pitch_rad.std_error == pytest.approx(se, rel=0.1)
    assert abs(r.mount_pitch_rad.value - 0.02) < 4 * se
    assert abs(r.ground_slope_rad.value - slope) < 4 * se
    # the first pose alone saw their sum
    assert abs(r.apparent_tilt_rad.value - (0.02 + slope)) < 4 * SE_TILT


def test_single_pose_on_a_slope_beyond_the_level_tolerance_is_refused() -> None:
    # 2° of slope (held by the attendant) plus a mount of 0: the apparent tilt is 2°,
    # beyond the 1.5° tolerance about the design mounting pitch
    sensors = SensorParameters()
    run = calibrate(slope_sim(math.radians(2.0), sensors), operator=HoldAndTurn())
    assert run.status.state == SessionState.REFUSED
    assert run.status.refusal.code == RefusalCode.NOT_LEVEL
    tilt, off, design, limit = degrees_in(run.status.refusal.message)
    assert abs(tilt - 2.0) < 4 * math.degrees(SE_TILT) and limit == 1.5


def test_heading_reversal_on_a_slope_beyond_tolerance_is_refused_with_the_slope() -> None:
    cfg = CalibrationConfig(heading_reversal=True)
    run = calibrate(slope_sim(math.radians(2.0)), cfg, operator=HoldAndTurn(start_tick=1300))
    assert run.status.refusal.code == RefusalCode.NOT_LEVEL
    slope, limit = degrees_in(run.status.refusal.message)
    assert run.status.refusal.message.startswith("ground slope")
    assert abs(slope - 2.0) < 4 * math.degrees(SE_TILT) and limit == 1.5


def test_a_turn_of_90_degrees_is_not_a_reversal() -> None:
    cfg = CalibrationConfig(heading_reversal=True, turn_timeout_s=8.0)
    run = calibrate(slope_sim(0.0), cfg, operator=HoldAndTurn(start_tick=1300, turn_rad=math.pi / 2))
    assert run.status.refusal.code == RefusalCode.TURN_FAILED
    turned, want, tolerance = degrees_in(run.status.refusal.message)
    assert abs(turned - 90.0) < 1.0 and (want, tolerance) == (180.0, 15.0)


def test_the_session_waits_for_the_turn_with_a_prompt() -> None:
    cfg = CalibrationConfig(heading_reversal=True, turn_timeout_s=1.0)
    run = calibrate(slope_sim(0.0), cfg, operator=HoldAndTurn(), record=True)
    waiting = [s.status for s in run.samples if s.status.state == SessionState.WAITING]
    assert waiting and waiting[0].phase == "turn" and "180°" in waiting[0].prompt
    assert run.status.refusal.code == RefusalCode.TURN_FAILED


# -- refusals -------------------------------------------------------------------------------
def test_rolling_during_the_window_is_refused_as_moved() -> None:
    def nudge(sim):           # someone pushes the chair 1.5 s into the run
        return (6.0, 6.0) if sim.tick >= 750 else (0.0, 0.0)

    run = calibrate(standstill(), operator=nudge)
    assert run.status.refusal.code == RefusalCode.MOVED
    assert "encoder moved" in run.status.refusal.message
    assert 750 < run.status.refusal.tick < 800      # seen within the counts' resolution


def test_rocking_the_frame_is_refused_as_moved_by_the_gyro() -> None:
    # 0.08 rad/s for 50 ms: a nudge of 4 mrad, less than a count of the encoders
    sensors = SensorParameters(gyro_impulses=(GyroImpulse(1.5, 0.05, 0.08),))
    run = calibrate(standstill(sensors))
    assert run.status.refusal.code == RefusalCode.MOVED
    assert "pitch gyro" in run.status.refusal.message
    assert run.status.refusal.tick == 750


@pytest.mark.parametrize(("sensors", "channel"), [
    (SensorParameters(pitch_gyro=GyroParameters(noise_std_rad_s=0.012)), "pitch gyro"),
    (SensorParameters(accel_noise_m_s2=0.3), "accelerometer x"),
    (SensorParameters(rim_torque_noise_nm=0.65), "rim L"),
])
def test_too_much_noise_is_refused_naming_the_channel(sensors, channel) -> None:
    # each beyond its bound (gyro 4× > 3×, accelerometer 6× > 4×, rim 3.25× > 3×) while
    # the largest of 1000 samples (≈ 3.3 σ) stays inside the per-sample motion and hand
    # thresholds (gyro 0.05 rad/s, rim 3 N·m), so the window's statistics decide
    run = calibrate(standstill(sensors))
    assert run.status.refusal.code == RefusalCode.NOISY
    assert run.status.refusal.message.startswith(channel)


def test_a_hand_taking_the_rim_is_refused() -> None:
    def hand(t_s: float) -> RiderInput:
        return RiderInput(tau_l_nm=5.0 if t_s >= 1.2 else 0.0)

    run = calibrate(standstill(rider=hand))
    assert run.status.refusal.code == RefusalCode.RIM_LOADED
    assert run.status.refusal.tick == 601          # the first reading with the hand on


def test_a_node_without_a_valid_sample_is_refused() -> None:
    def drop_imu(tick, t):
        if tick == 300:
            valid = list(t.valid)
            valid[NodeId.IMU] = False
            return dataclasses.replace(t, valid=tuple(valid))
        return t

    run = calibrate(standstill(), hook=drop_imu)
    assert run.status.refusal.code == RefusalCode.NODE_INVALID
    assert "IMU" in run.status.refusal.message


@pytest.mark.parametrize(("sensors", "what"), [
    (SensorParameters(pitch_gyro=GyroParameters(bias_rad_s=0.2)), "pitch gyro bias"),
    (SensorParameters(rim_torque_offset_nm=(0.0, 7.0)), "rim R zero offset"),
    (SensorParameters(accel_bias_m_s2=(0.0, 1.0)), "accelerometer z offset"),
])
def test_values_beyond_the_hardware_are_refused(sensors, what) -> None:
    run = calibrate(standstill(sensors))
    assert run.status.refusal.code == RefusalCode.OUT_OF_RANGE
    assert run.status.refusal.message.startswith(what)


def test_a_terminal_status_repeats() -> None:
    session = CalibrationSession()
    run = drive(standstill(), status_only(session.step), max_ticks=5000)
    assert run.status.state == SessionState.DONE
    assert session.step(TickInput(tick=run.ticks)) is run.status   # even an invalid tick


@pytest.mark.parametrize(("field", "value"), [
    ("window_s", 0.01), ("settle_s", 0.0), ("max_count_change", -1), ("dt", 1),
    ("level_tolerance_rad", 0.5), ("mount_nominal_rad", 1.0), ("max_rim_std_nm", math.nan),
])
def test_bad_configuration_names_the_parameter(field, value) -> None:
    with pytest.raises(ParameterError) as e:
        CalibrationConfig(**{field: value})
    assert e.value.name == field
