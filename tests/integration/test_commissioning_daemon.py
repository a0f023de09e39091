"""Commissioning through the running daemon: ``hfmcd calibrate`` and ``hfmcd identify`` on
the simulated chair (virtual bus, simulated clock, the real control socket), with the
simulator's truth to compare against, and every refusal: no assist without a calibration,
motion, a tilted IMU (the apparent slope), noise, a rider taking hold during the
excitation (abort in that very period, torque zero in its command), identify in ACTIVE.
Profiles (out-of-range values, ACTIVE) are in test_service.py.
"""

from __future__ import annotations

import json
import math

import pytest

from hfmcd.core import NOT_CALIBRATED_REASON
from hfmcd.ipc.client import RequestRefused
from hfmcd.sim.plant import PlantParameters
from hfmcd.sim.rider import HANDS_OFF, RiderInput
from hfmcd.sim.sensors import GyroParameters, SensorParameters
from hfmcd.sim.simulation import ChairSimulation
from hfmcd.types import AssistMode, MotorMode, SafetyState

from test_service_support import level, served  # noqa: F401 - served is a fixture

G = 9.80665
# Injected sensor errors (walk-free gyros, so that the truth is one number over the window).
TRUTH = SensorParameters(
    pitch_gyro=GyroParameters(bias_rad_s=0.012, bias_walk_rad_s_sqrt_s=0.0),
    yaw_gyro=GyroParameters(bias_rad_s=-0.007, bias_walk_rad_s_sqrt_s=0.0),
    imu_mount_pitch_rad=0.02, accel_bias_m_s2=(0.0, 0.2), rim_torque_offset_nm=(0.7, -0.4))
# Standard errors of a 2 s window at 500 Hz (n = 1000): σ/√n with σ the simulator's noise
# per sample (gyro 0.003 rad/s, accelerometer 0.05 m/s², rim 0.2 N·m) and the bus's rounding
# to the DBC's step q added as q²/12 (hfmc.dbc: yaw rate 0.005 rad/s, accel z 0.04 m/s²; the
# others' steps add < 1 %). Each value is held to 4 of them (a false failure 6e-5 per value
# for a Gaussian mean), as in tests/unit/test_calibration.py.
N = 1000


def _se(sigma: float, q: float = 0.0) -> float:
    return math.sqrt(sigma ** 2 + q ** 2 / 12.0) / math.sqrt(N)


SE = {"pitch_gyro_bias_rad_s": _se(0.003), "yaw_gyro_bias_rad_s": _se(0.003, 0.005),
      "mount_pitch_rad": _se(0.05) / G, "accel_z_offset_m_s2": _se(0.05, 0.04),
      "rim_offset_l_nm": _se(0.2), "rim_offset_r_nm": _se(0.2)}
WANT = {"pitch_gyro_bias_rad_s": 0.012, "yaw_gyro_bias_rad_s": -0.007, "mount_pitch_rad": 0.02,
        "accel_z_offset_m_s2": 0.2, "rim_offset_l_nm": 0.7, "rim_offset_r_nm": -0.4}


def with_sensors(s, sensors: SensorParameters, plant: PlantParameters | None = None) -> None:
    """Give the served chair other sensors (or plant) before its first period."""
    old = s.chair.sim
    assert old.tick == 0
    sim = ChairSimulation(old.scenario, plant_params=plant, sensor_params=sensors, seed=old.seed, dt=old.dt,
                          substeps=old.substeps)
    s.chair.sim = s.chair.source.sim = sim


def uncalibrated(served, scenario="standstill", sensors=TRUTH, **kw):
    s = served(scenario, sim_calibrated=False, mode=AssistMode.OFF, **kw)
    with_sensors(s, sensors)
    s.run_for(0.2)
    return s


def calibrate(s, *argv):
    rc, out, err = s.cli("calibrate", "--json", *argv)
    return rc, json.loads(out) if out else None, err


# -- the gate ---------------------------------------------------------------------------------

def test_no_assist_without_a_calibration_and_the_reason_says_so(served):
    s = served("standstill", sim_calibrated=False, mode=AssistMode.CONVENTIONAL)   # asked for at start
    s.run_for(2.0)                                       # twice the start-up wait
    assert all(o.safety.state == SafetyState.STANDBY for o in s.outputs)
    assert s.outputs[-1].safety.reason == NOT_CALIBRATED_REASON
    st = s.ask("status")
    assert st["state"] == "STANDBY" and st["reason"] == NOT_CALIBRATED_REASON
    assert st["calibrated"] == {"done": False, "override": False}
    s.ask("mode", mode="off")
    rc, _out, err = s.cli("mode", "sensorless")
    assert rc == 1 and "assist mode sensorless refused: not calibrated" in err
    assert s.loop.request.assist_mode == AssistMode.OFF
    # the explicit override arms it
    s.ask("param.set", name="calibration.override", value=True)
    assert s.ask("mode", mode="conventional")["mode"] == "CONVENTIONAL"
    s.armed()


# -- calibration ------------------------------------------------------------------------------

def test_calibrate_recovers_the_injected_sensor_errors_and_sets_the_parameters(served):
    s = uncalibrated(served, record=True)
    rc, st, err = calibrate(s)
    assert rc == 0, err
    assert st["state"] == "DONE" and st["result"]["method"] == "level floor assumed"
    for name, want in WANT.items():
        m = st["result"][name]
        assert abs(m["value"] - want) <= 4 * SE[name], (name, m["value"], want)
        assert m["std_error"] == pytest.approx(SE[name], rel=0.1), name      # the SE it reports is σ/√n
        assert m["windows"][0]["samples"] == N
    p = s.service.params
    assert p["calibration.done"] is True
    got = {k: p[k] for k in ("imu.pitch_gyro_bias_rad_s", "imu.mount_pitch_rad", "rim.offset_l_nm")}
    assert got == {k: st["result"]["parameters"][k] for k in got}
    corr = s.loop.core.config.correction
    assert corr.rim_offset_r_nm == p["rim.offset_r_nm"] and s.loop.core.config.calibrated
    # the core now sees corrected readings: rim zero within noise, a_x ≈ g sin φ (level: 0)
    s.run_for(0.5)
    assert abs(s.outputs[-1].estimate.pitch_rad) < 0.005
    # and the chair may be armed
    assert s.ask("mode", mode="conventional")["mode"] == "CONVENTIONAL"
    s.armed()
    params = [m for m in s.records("/params") if m["source"] == "calibrate"]
    assert len(params) == 1 and params[0]["accepted"] and params[0]["restarted_estimation"]
    assert set(params[0]["changes"]) == {*(f"imu.{k}" for k in ("pitch_gyro_bias_rad_s", "yaw_gyro_bias_rad_s",
                                           "mount_pitch_rad", "accel_z_offset_m_s2")),
                                         "rim.offset_l_nm", "rim.offset_r_nm", "calibration.done"}


def test_calibration_is_persisted_by_param_save(served, tmp_path):
    s = uncalibrated(served)
    assert calibrate(s, "--window", "0.5")[0] == 0
    saved = s.ask("param.save")
    text = (tmp_path / "state" / "params.yaml").read_text()
    assert saved["parameters"] == 7 and "calibration:\n  done: true" in text and "mount_pitch_rad: 0.0" in text


def test_calibrate_refuses_motion(served):
    # a rider who starts pushing gently 0.4 s in: inside the 0.5 s settling, where the
    # encoders guard (a count off its start by more than one)
    pushes = level("pushes", lambda t: RiderInput(3.0, 3.0) if t >= 0.4 else HANDS_OFF)
    s = uncalibrated(served, pushes)
    rc, st, err = calibrate(s)
    assert rc == 1 and st["state"] == "REFUSED" and st["refusal"]["code"] == "MOVED"
    assert "encoder moved" in st["refusal"]["message"] and "refused: moved" in err
    assert s.service.params["calibration.done"] is False


def test_calibrate_refuses_an_apparent_slope(served):
    """The simulated chair cannot stand on a slope (its rolling friction has no stiction:
    it rolls, which is MOVED); what the level bound sees is the apparent tilt, slope plus
    mounting pitch, so a 2.3° tilted IMU on level ground stands for a 2.3° floor."""
    s = uncalibrated(served, sensors=SensorParameters(imu_mount_pitch_rad=0.04))
    rc, st, err = calibrate(s)
    assert rc == 1 and st["refusal"]["code"] == "NOT_LEVEL" and "limit 1.50°" in st["refusal"]["message"]
    assert "not level" in err


def test_calibrate_refuses_a_noisy_accelerometer(served):
    s = uncalibrated(served, sensors=SensorParameters(accel_noise_m_s2=0.4))     # bound 0.2 m/s²
    rc, st, _err = calibrate(s)
    assert rc == 1 and st["refusal"]["code"] == "NOISY" and "accelerometer x noise" in st["refusal"]["message"]


def test_calibrate_needs_standby(served):
    s = served("standstill")
    s.armed()
    rc, _out, err = s.cli("calibrate")
    assert rc == 1 and "calibrate needs STANDBY (now ACTIVE)" in err
    with pytest.raises(RequestRefused) as info:
        s.ask("calibrate", window_s=100.0)
    assert info.value.code == "invalid_param" and "window_s" in info.value.message


# -- identification ---------------------------------------------------------------------------

def test_identify_is_refused_in_active(served):
    s = served("standstill")
    s.armed()
    rc, _out, err = s.cli("identify", "--yes")
    assert rc == 1 and "identify needs STANDBY (now ACTIVE)" in err
    assert s.outputs[-1].safety.state == SafetyState.ACTIVE


def test_identify_estimates_the_chair_and_applies_on_confirmation(served):
    s = served("standstill", mode=AssistMode.OFF, record=True)
    s.run_for(0.2)
    rc, out, err = s.cli("identify", "--yes")
    assert rc == 0, err
    truth = PlantParameters()
    ticks = [o for o in s.outputs if o.motor_mode == MotorMode.TORQUE]
    assert ticks and max(max(abs(o.torque_l_nm), abs(o.torque_r_nm)) for o in ticks) <= 8.0 + 1e-9
    assert all(o.safety.state == SafetyState.STANDBY for o in s.outputs)     # never armed meanwhile
    st = s.ask("identify.status")
    fwd = st["result"]["forward"]
    # the session's own bound on the simulator (docs/commissioning.md): J within 0.5 %
    assert fwd["J"] == pytest.approx(truth.J_theta, rel=0.005)
    assert fwd["J_ci"][0] < fwd["J"] < fwd["J_ci"][1]
    proposal = st["result"]["proposal"]
    assert proposal["stable"] and proposal["J_n"] < truth.J_theta / 2
    assert "design metrics with the proposal" in out and "K'" in out and "applied: " not in err
    assert "identification applied" in out
    assert s.service.params["sensorless.J_n"] == proposal["J_n"]
    assert s.service.params["chair.J_theta"] == fwd["J"]
    changes = [m for m in s.records("/params") if m["source"] == "identify"]
    assert len(changes) == 1 and "sensorless.J_n" in changes[0]["changes"]


def test_identify_without_a_terminal_does_not_apply(served):
    s = served("standstill", mode=AssistMode.OFF)
    s.run_for(0.2)
    before = s.service.params
    rc, out, _err = s.cli("identify")
    assert rc == 0 and "not applied: no terminal to confirm on" in out
    assert s.service.params == before
    rc, out, _err = s.cli("identify", "--last", "--yes")
    assert rc == 0 and "identification applied" in out and s.service.params != before


class Grip:
    """A rider who takes hold of both rims when told (``on``): 10 N·m a side."""

    on = False

    def __call__(self, _t: float) -> RiderInput:
        return RiderInput(10.0, 10.0) if self.on else HANDS_OFF


def test_a_rider_taking_hold_aborts_the_excitation_in_the_same_period(served):
    grip = Grip()
    s = served(level("grip", grip), mode=AssistMode.OFF)
    s.run_for(0.2)
    got = s.ask("identify")
    s.until(lambda o: o.motor_mode == MotorMode.TORQUE and abs(o.torque_l_nm) > 4.0, 10.0, "excitation")
    grip.on = True
    out = s.until(lambda o: o.motor_mode != MotorMode.TORQUE, 1.0, "abort")
    seen = out.tick
    # the first period whose rim reading is beyond the 3 N·m bound is the abort's period,
    # and its own command carries no torque
    first = next(t.tick for t in s.inputs if t.tick >= got["from_tick"]
                 and max(abs(t.rim_torque_l_nm), abs(t.rim_torque_r_nm)) > 3.0)
    assert first == seen
    assert out.torque_l_nm == 0.0 and out.torque_r_nm == 0.0 and out.motor_mode == MotorMode.DISABLED
    assert s.output_of(seen - 1).motor_mode == MotorMode.TORQUE
    s.run_for(0.2)
    assert all(o.motor_mode != MotorMode.TORQUE for o in s.outputs if o.tick >= seen)
    st = s.ask("identify.status")
    assert st["state"] == "ABORTED" and st["refusal"]["code"] == "RIDER_TORQUE" and st["end_tick"] == seen
    assert s.service.run is None and s.loop.core is s.service.last_runs["identify"].core


def test_commands_are_refused_while_a_session_runs_and_cancel_stops_it(served):
    s = served("standstill", mode=AssistMode.OFF)
    s.run_for(0.2)
    s.ask("identify")
    s.until(lambda o: o.motor_mode == MotorMode.TORQUE, 5.0, "excitation")
    for cmd, args in (("mode", {"mode": "conventional"}), ("param.set", {"name": "feedforward.alpha", "value": 1.0}),
                      ("calibrate", {})):
        with pytest.raises(RequestRefused) as info:
            s.ask(cmd, **args)
        assert info.value.code == "refused" and "while the identify is running" in info.value.message, cmd
    assert s.ask("commission.cancel")["cancelled"]
    s.run_for(0.05)
    assert s.outputs[-1].motor_mode != MotorMode.TORQUE and s.service.run is None
    assert s.ask("identify.status")["refusal"]["code"] == "CANCELLED"
