"""The core's calibration: offsets off before the observer (SensorCorrection), and no assist
without a calibration (the gate), both from the parameters."""

from __future__ import annotations

import math

import pytest

from hfmcd.core import NOT_CALIBRATED_REASON, build_core
from hfmcd.errors import ParameterError
from hfmcd.estimation.sensor_correction import SensorCorrection
from hfmcd.params.mapping import core_config, default_params
from hfmcd.types import GRAVITY_M_S2, NODE_COUNT, AssistMode, OperatorRequest, SafetyState, TickInput

ALL = (True,) * NODE_COUNT


def test_identity_correction_changes_nothing_and_is_skipped():
    c = SensorCorrection()
    t = TickInput(tick=3, pitch_rate_rad_s=0.1, accel_x_m_s2=0.2, accel_z_m_s2=9.7, rim_torque_l_nm=1.0)
    assert c.identity and c.apply(t) == t
    assert build_core(core_config(default_params())).correction is None


def test_correction_removes_biases_and_rotates_the_accelerometer_back_to_the_frame():
    m, bz, phi = 0.03, 0.2, 0.05
    c = SensorCorrection(0.012, -0.007, m, bz, 0.7, -0.4)
    # at rest with the frame pitched φ: the IMU reads g sin(φ + m), g cos(φ + m) + b_z
    t = TickInput(tick=0, pitch_rate_rad_s=0.012, yaw_rate_rad_s=-0.007,
                  accel_x_m_s2=GRAVITY_M_S2 * math.sin(phi + m), accel_z_m_s2=GRAVITY_M_S2 * math.cos(phi + m) + bz,
                  rim_torque_l_nm=0.7, rim_torque_r_nm=-0.4)
    u = c.apply(t)
    # exact up to rounding of a few float operations on 10 m/s²
    assert u.accel_x_m_s2 == pytest.approx(GRAVITY_M_S2 * math.sin(phi), abs=1e-12)
    assert u.accel_z_m_s2 == pytest.approx(GRAVITY_M_S2 * math.cos(phi), abs=1e-12)
    assert (u.pitch_rate_rad_s, u.yaw_rate_rad_s, u.rim_torque_l_nm, u.rim_torque_r_nm) == (0.0, 0.0, 0.0, 0.0)
    assert t.accel_x_m_s2 != u.accel_x_m_s2          # the input is left as it was (the record keeps it)


def test_out_of_range_correction_names_the_value():
    with pytest.raises(ParameterError, match="mount_pitch_rad"):
        SensorCorrection(mount_pitch_rad=1.0)


def test_parameters_map_to_the_correction_and_the_gate():
    p = default_params()
    assert core_config(p).calibrated is False
    q = p.with_changes({"imu.mount_pitch_rad": 0.02, "rim.offset_l_nm": 0.7, "calibration.done": True})
    cfg = core_config(q)
    assert cfg.calibrated and cfg.correction == SensorCorrection(mount_pitch_rad=0.02, rim_offset_l_nm=0.7)
    assert core_config(p.with_changes({"calibration.override": True})).calibrated


def _run(params, mode: AssistMode, ticks: int):
    core = build_core(core_config(params))
    s = core.initial_state()
    out = None
    for k in range(ticks):
        s, out = core.step(s, TickInput(tick=k, accel_z_m_s2=GRAVITY_M_S2, valid=ALL, health_valid=(True, True),
                                        request=OperatorRequest(mode)))
    return out


def test_uncalibrated_core_withholds_the_assist_and_says_why():
    # 2 s: twice safety.startup_s at 500 Hz, at rest with every node fresh
    out = _run(default_params(), AssistMode.CONVENTIONAL, 1000)
    assert out.safety.state == SafetyState.STANDBY and out.safety.reason == NOT_CALIBRATED_REASON
    assert _run(default_params(), AssistMode.OFF, 10).safety.reason == "waiting: assist mode OFF"
    armed = _run(default_params().with_changes({"calibration.done": True}), AssistMode.CONVENTIONAL, 1000)
    assert armed.safety.state == SafetyState.ACTIVE
