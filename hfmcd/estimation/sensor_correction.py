"""Calibrated sensor corrections, applied to a tick's readings before anything uses them (L1, pure).

``SensorCorrection(...).apply(tick_input) -> tick_input`` removes what ``hfmcd calibrate``
measured (:mod:`hfmcd.commissioning.calibration`, docs/commissioning.md):

* gyro biases: φ̇' = φ̇ − b_φ, ψ̇' = ψ̇ − b_ψ. The core's standstill estimator
  (:mod:`hfmcd.estimation.gyro_bias`) then tracks only what is left (the bias walk);
* IMU mounting pitch m (the accelerometer's x offset folded in) and the z offset b_z:
  the accelerometer's axes are rotated by −m back to the frame's,

      a_x' = a_x cos m − (a_z − b_z) sin m,     a_z' = a_x sin m + (a_z − b_z) cos m,

  so that at rest a_x' = g sin φ, the observer's (3.12) with the frame pitch φ;
* rim zero offsets: τ_rim' = τ_rim − offset, per side.

It runs at the very top of ``core.step``, on the TickInput the bus delivered (which the
record keeps as it was): the estimation, the controllers and the safety interlocks all see
the corrected values, and a replay with ``--set imu.mount_pitch_rad=...`` re-corrects the
recorded readings exactly as the daemon would have. The all-zero correction is the identity
and costs nothing (:attr:`SensorCorrection.identity`; the core skips it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from hfmcd.types import TickInput, require_range


@dataclass(frozen=True, slots=True)
class SensorCorrection:
    """Calibrated offsets (SI; ranges as the parameters' in hfmcd.params.tunables)."""

    pitch_gyro_bias_rad_s: float = 0.0
    yaw_gyro_bias_rad_s: float = 0.0
    mount_pitch_rad: float = 0.0
    accel_z_offset_m_s2: float = 0.0
    rim_offset_l_nm: float = 0.0
    rim_offset_r_nm: float = 0.0

    def __post_init__(self) -> None:
        require_range("pitch_gyro_bias_rad_s", self.pitch_gyro_bias_rad_s, -1.0, 1.0, "rad/s")
        require_range("yaw_gyro_bias_rad_s", self.yaw_gyro_bias_rad_s, -1.0, 1.0, "rad/s")
        require_range("mount_pitch_rad", self.mount_pitch_rad, -0.5, 0.5, "rad")
        require_range("accel_z_offset_m_s2", self.accel_z_offset_m_s2, -5.0, 5.0, "m/s²")
        require_range("rim_offset_l_nm", self.rim_offset_l_nm, -20.0, 20.0, "N·m")
        require_range("rim_offset_r_nm", self.rim_offset_r_nm, -20.0, 20.0, "N·m")

    @property
    def identity(self) -> bool:
        """Every offset zero: ``apply`` would return its input unchanged."""
        return not any(getattr(self, f.name) for f in dataclasses.fields(self))

    def correct_accel(self, ax_m_s2: float, az_m_s2: float) -> tuple[float, float]:
        """(a_x', a_z'): z offset removed, then the axes rotated by −m (module docstring)."""
        m = self.mount_pitch_rad
        z = az_m_s2 - self.accel_z_offset_m_s2
        if m == 0.0:
            return ax_m_s2, z
        c, s = math.cos(m), math.sin(m)
        return ax_m_s2 * c - z * s, ax_m_s2 * s + z * c

    def apply(self, t: TickInput) -> TickInput:
        """``t`` with the calibrated offsets removed (a new TickInput; ``t`` is unchanged)."""
        ax, az = self.correct_accel(t.accel_x_m_s2, t.accel_z_m_s2)
        return dataclasses.replace(
            t,
            pitch_rate_rad_s=t.pitch_rate_rad_s - self.pitch_gyro_bias_rad_s,
            yaw_rate_rad_s=t.yaw_rate_rad_s - self.yaw_gyro_bias_rad_s,
            accel_x_m_s2=ax, accel_z_m_s2=az,
            rim_torque_l_nm=t.rim_torque_l_nm - self.rim_offset_l_nm,
            rim_torque_r_nm=t.rim_torque_r_nm - self.rim_offset_r_nm,
        )


__all__ = ["SensorCorrection"]
