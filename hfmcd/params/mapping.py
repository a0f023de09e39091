"""From a validated ParamSet to the core's CoreConfig (pure; no I/O)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from hfmcd.control import (
    FeedforwardConfig,
    ForwardAttenuationConfig,
    LateralForceConfig,
    LateralPositionConfig,
    OneHandConfig,
    SensorlessAssistConfig,
    TipOverConfig,
)
from hfmcd.control.parking import ParkingHoldConfig
from hfmcd.core import LATERAL_TYPES, CoreConfig
from hfmcd.estimation import ObserverConfig, SituationConfig
from hfmcd.estimation.sensor_correction import SensorCorrection
from hfmcd.params.schema import ParamSet
from hfmcd.params.tunables import TUNABLES
from hfmcd.safety import SafetyConfig
from hfmcd.types import ChairModel


def default_params() -> ParamSet:
    return TUNABLES.defaults()


def _group(p: Mapping[str, Any], group: str) -> dict[str, Any]:
    prefix = group + "."
    return {k[len(prefix):]: v for k, v in p.items() if k.startswith(prefix)}


def sensor_correction(p: ParamSet) -> SensorCorrection:
    """The calibrated offsets of the ``imu.*`` and ``rim.*`` parameters."""
    return SensorCorrection(
        pitch_gyro_bias_rad_s=p["imu.pitch_gyro_bias_rad_s"], yaw_gyro_bias_rad_s=p["imu.yaw_gyro_bias_rad_s"],
        mount_pitch_rad=p["imu.mount_pitch_rad"], accel_z_offset_m_s2=p["imu.accel_z_offset_m_s2"],
        rim_offset_l_nm=p["rim.offset_l_nm"], rim_offset_r_nm=p["rim.offset_r_nm"])


def is_calibrated(p: ParamSet) -> bool:
    """The assist may run: a calibration exists or the operator overrode the need for one."""
    return bool(p["calibration.done"] or p["calibration.override"])


def core_config(p: ParamSet) -> CoreConfig:
    """The CoreConfig a ParamSet describes. Block constructors validate what a single
    parameter's range cannot (e.g. the (5.15) bound on J_n, B_n), raising ParameterError."""
    dt = 1.0 / p["loop.rate_hz"]
    chair = ChairModel(**_group(p, "chair"))
    obs = _group(p, "observer")
    dob_cutoff = obs.pop("dob_cutoff_rad_s")
    sl = _group(p, "sensorless")
    s = _group(p, "safety")
    oh = _group(p, "onehand")
    ff = _group(p, "feedforward")
    tip = _group(p, "tipover")
    att = _group(p, "attenuation")
    lat = _group(p, "lateral")
    return CoreConfig(
        dt=dt,
        chair=chair,
        observer=ObserverConfig(chair=chair, dt=dt, **obs),
        # the classifier's m g r sin φ takes the rider's mass from the identified J_theta
        situation=SituationConfig(chair=chair, dt=dt, mass_kg=chair.mass_kg),
        dob_cutoff_rad_s=dob_cutoff,
        feedforward=FeedforwardConfig(**ff),
        tipover=TipOverConfig(alpha_max=ff["alpha_max"], beta_s=tip["beta_s"],
                              phi0_rad=chair.phi0_rad, guard_band_rad=tip["guard_band_rad"]),
        tipover_enabled=tip["enabled"],
        attenuation=ForwardAttenuationConfig.from_chair(chair, J_d=att["J_d"], B_d=att["B_d"]),
        attenuation_enabled=att["enabled"],
        lateral_type=LATERAL_TYPES[lat["type"]],
        # fig. 4.17's C_1 on the lateral axis is the forward attenuation's per-wheel half
        lateral_force=LateralForceConfig.from_chair(
            chair, tau_s=lat["force_tau_s"], max_torque_nm=lat["max_torque_nm"],
            J_d=att["J_d"] / 2.0 if att["enabled"] else 0.0,
            B_d=att["B_d"] / 2.0 if att["enabled"] else 0.0),
        lateral_position=LateralPositionConfig.from_chair(chair, K_P=lat["K_P"], K_D=lat["K_D"],
                                                          max_angle_error_rad=0.5,
                                                          max_torque_nm=lat["max_torque_nm"]),
        sensorless=SensorlessAssistConfig.for_chair(chair, dt=dt, dob_cutoff_rad_s=dob_cutoff, **sl),
        onehand=OneHandConfig(dt=dt, hand=("left", "right")[oh["hand"]],
                              beta_s_per_nm=oh["beta_s_per_nm"], rate_threshold_nm_s=oh["rate_threshold_nm_s"],
                              derivative_time_constant_s=oh["derivative_time_constant_s"]),
        safety=SafetyConfig(dt_s=dt, balance_pitch_rad=chair.phi0_rad, **s),
        max_torque_nm=p["limits.max_torque_nm"],
        max_torque_rate_nm_s=p["limits.max_torque_rate_nm_s"],
        parking=ParkingHoldConfig(dt=dt, enabled=p["assist.hill_hold"]),
        correction=sensor_correction(p),
        calibrated=is_calibrated(p),
    )
