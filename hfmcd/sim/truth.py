"""The simulated chair's calibration: what `hfmcd calibrate` would find on it.

The simulated sensors' biases and offsets are known (:class:`SensorParameters`), so a
simulated chair counts as calibrated with exactly those values unless a run asks for a new,
uncalibrated chair (``hfmcd run --sim --uncalibrated``, docs/commissioning.md).
"""

from __future__ import annotations

import math

from hfmcd.params.schema import ParamSet
from hfmcd.sim.sensors import SensorParameters
from hfmcd.types import GRAVITY_M_S2


def simulated_calibration(sensors: SensorParameters | None = None) -> dict[str, object]:
    """The calibration parameters of the simulated chair: its sensors' truth
    (:class:`SensorParameters`, the defaults the simulated chair is built with), and
    ``calibration.done``. The accelerometer's x bias is folded into the mounting pitch as
    the calibration does (docs/commissioning.md); a gyro's walk is left to the core's
    standstill estimator, as on a real chair."""
    p = sensors if sensors is not None else SensorParameters()
    bx, bz = p.accel_bias_m_s2
    return {"imu.pitch_gyro_bias_rad_s": p.pitch_gyro.bias_rad_s,
            "imu.yaw_gyro_bias_rad_s": p.yaw_gyro.bias_rad_s,
            "imu.mount_pitch_rad": p.imu_mount_pitch_rad + math.asin(max(-1.0, min(1.0, bx / GRAVITY_M_S2))),
            "imu.accel_z_offset_m_s2": bz, "rim.offset_l_nm": p.rim_torque_offset_nm[0],
            "rim.offset_r_nm": p.rim_torque_offset_nm[1], "calibration.done": True}


def with_simulated_calibration(params: ParamSet) -> ParamSet:
    """``params`` with the simulated chair's calibration, unless it has one already (a
    calibration saved by ``param save``) or the override is set."""
    if params["calibration.done"] or params["calibration.override"]:
        return params
    return params.with_changes(simulated_calibration())
