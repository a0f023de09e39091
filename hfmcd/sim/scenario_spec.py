"""What a scenario file describes, validated: :class:`ScenarioSpec` (pure, no I/O).

A spec is a :class:`~hfmcd.sim.scenarios.Scenario` (course, rider pattern, duration, seed)
with the chair it runs on and the faults scheduled on it. ``hfmcd.sim.scenario_file``
builds one from a YAML file (docs/simulator.md, "Scenario files"); code may build one
directly. What a spec gives:

- ``spec.scenario`` for :class:`~hfmcd.sim.simulation.ChairSimulation` or
  :func:`~hfmcd.sim.closedloop.run_closed_loop`;
- ``spec.plant_params()``, ``spec.sensor_params()``: the simulated chair with this rider's
  mass (``PlantParameters.for_rider``), its encoder and the sensor-level faults (gyro
  impulses), for the same;
- ``spec.daemon_changes()``: the daemon's parameters this chair implies (its encoder; with
  ``commissioned`` the rider's identified model, :func:`commissioned_changes`);
- ``spec.node_faults()``: the faults the simulated CAN nodes apply at chair time
  (``hfmcd.runtime.simworld.FaultSchedule``; a closed loop without a bus has none).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from hfmcd.sim.plant import PlantParameters
from hfmcd.sim.rider import (HandsOff, HelperPush, OneHandStrokes, PushStrokes, SteadyPush,
                             WheelieAction)
from hfmcd.sim.sensors import GyroImpulse, SensorParameters

if TYPE_CHECKING:
    from hfmcd.params.schema import ParamSet
    from hfmcd.sim.scenarios import Scenario

#: The rider's mass a file may give, kg: from a light adult to a heavy one (the plant's
#: inertias scale with it, docs/simulator.md).
MASS_RANGE_KG = (30.0, 200.0)
#: The simulated encoder's resolution: the daemon's chair.encoder_counts_per_rev range.
ENCODER_RANGE = (16, 65535)
#: Longest scenario a file may ask for, s.
MAX_DURATION_S = 3600.0
#: Chair time at which a scheduled fault may start, s (within the longest scenario).
MAX_FAULT_AT_S = MAX_DURATION_S

#: The rider pattern kinds and the classes of hfmcd.sim.rider they build.
PATTERN_KINDS: dict[str, type] = {
    "push": PushStrokes, "one_hand": OneHandStrokes, "wheelie": WheelieAction,
    "hands_off": HandsOff, "steady": SteadyPush, "helper": HelperPush,
}

#: Fault kinds the simulated nodes show on the bus (FaultInjection), as ``hfmcd sim --fault``
#: names them, plus ``bias`` and ``noise`` on named sample fields.
NODE_FAULT_KINDS = ("silent", "stuck", "corrupt_crc", "freeze_counter", "counter_jump",
                    "wrong_dlc", "babble", "bias", "noise")
#: Faults at the physical value: an added pitch-gyro rate (fig. 3.11) and motor hardware faults.
SENSOR_FAULT_KINDS = ("gyro_impulse", "motor_fault")
FAULT_KINDS = NODE_FAULT_KINDS + SENSOR_FAULT_KINDS

# What the simulated nodes have (hfmcd.sim.nodes: NODE_NAMES, each class's VALUE_FIELDS;
# hfmcd.protocol.MotorFault), written out so that reading a scenario needs neither the bus
# side nor the codec (the import layers); tests/unit/test_scenarios.py checks they agree.
NODE_NAMES = ("MOTOR_L", "MOTOR_R", "RIM_L", "RIM_R", "IMU")
_MOTOR_FIELDS = ("encoder_count", "supply_voltage_v", "temperature_c", "torque_nm")
VALUE_FIELDS: dict[str, tuple[str, ...]] = {
    "MOTOR_L": _MOTOR_FIELDS, "MOTOR_R": _MOTOR_FIELDS, "RIM_L": ("torque_nm",),
    "RIM_R": ("torque_nm",),
    "IMU": ("accel_x_m_s2", "accel_z_m_s2", "pitch_rate_rad_s", "yaw_rate_rad_s")}
MOTOR_FAULT_BITS = {"overcurrent": 1 << 0, "overtemperature": 1 << 1, "encoder": 1 << 2,
                    "undervoltage": 1 << 3, "overvoltage": 1 << 4, "hardware": 1 << 5}


@dataclass(frozen=True)
class FaultSpec:
    """One scheduled fault: on ``node`` from chair time ``at_s`` until ``until_s`` (inf: to
    the end of the run).

    injection         FaultInjection fields for the node-level kinds (None as
                      ``babble_rate_hz``: the bus's full line rate)
    gyro_rate_rad_s   gyro_impulse: added to the true pitch rate, rad/s
    motor_fault_bits  motor_fault: MotorFault bits the motor's hardware reports
    line              the fault's line in its file (for messages)
    """

    at_s: float
    node: str
    kind: str
    until_s: float = math.inf
    injection: Mapping[str, Any] = field(default_factory=dict)
    gyro_rate_rad_s: float = 0.0
    motor_fault_bits: int = 0
    line: int | None = field(default=None, compare=False)

    def active(self, t_s: float) -> bool:
        """True while the fault is in force at chair time ``t_s``."""
        return self.at_s <= t_s < self.until_s


@dataclass(frozen=True)
class ScenarioSpec:
    """A scenario file's content, validated.

    scenario                the course, the rider pattern, duration, seed
    rider_mass_kg           None: the plant's default rider (70 kg, PlantParameters)
    encoder_counts_per_rev  None: the default (4096) for the chair and the daemon alike
    commissioned            the daemon runs with this rider's identified model
    faults                  scheduled faults, in the file's order
    origin                  the file it came from (for messages)
    """

    scenario: Scenario
    rider_mass_kg: float | None = None
    encoder_counts_per_rev: int | None = None
    commissioned: bool = False
    faults: tuple[FaultSpec, ...] = ()
    origin: str = field(default="", compare=False)

    @property
    def name(self) -> str:
        """The scenario's name."""
        return self.scenario.name

    @property
    def duration_s(self) -> float:
        """The scenario's chair time, s."""
        return self.scenario.duration_s

    def with_duration(self, duration_s: float) -> ScenarioSpec:
        """The same spec run for ``duration_s`` of chair time (the rider's pattern carries on)."""
        return replace(self, scenario=replace(self.scenario, duration_s=duration_s))

    def plant_params(self) -> PlantParameters:
        """The simulated chair with this rider."""
        p = PlantParameters()
        return p if self.rider_mass_kg is None else p.for_rider(self.rider_mass_kg)

    def sensor_params(self) -> SensorParameters:
        """The simulated sensors: the default ones with this encoder and the gyro impulses."""
        changes: dict[str, Any] = {}
        if self.encoder_counts_per_rev is not None:
            changes["encoder_counts_per_rev"] = self.encoder_counts_per_rev
        impulses = tuple(GyroImpulse(f.at_s, f.until_s - f.at_s, f.gyro_rate_rad_s)
                         for f in self.faults if f.kind == "gyro_impulse")
        if impulses:
            changes["gyro_impulses"] = impulses
        base = SensorParameters()
        return replace(base, **changes) if changes else base

    def node_faults(self) -> tuple[FaultSpec, ...]:
        """The faults the nodes apply on the bus (every kind but gyro_impulse)."""
        return tuple(f for f in self.faults if f.kind != "gyro_impulse")

    def daemon_changes(self, params: ParamSet | None = None) -> dict[str, Any]:
        """Parameter changes for the daemon that drives this chair: its encoder's
        resolution, and with ``commissioned`` the rider's identified model
        (:func:`commissioned_changes`, designed with ``params``' sensorless.* values)."""
        out: dict[str, Any] = {}
        if self.encoder_counts_per_rev is not None:
            out["chair.encoder_counts_per_rev"] = self.encoder_counts_per_rev
        if self.commissioned:
            out.update(commissioned_changes(self.plant_params(), params))
        return out


def commissioned_changes(plant: PlantParameters, params: ParamSet | None = None) -> dict[str, float]:
    """What commissioning this chair sets (docs/commissioning.md), from the plant's truth.

    The identification measures J_θ and J_yaw exactly (to 0.5 %) and a damping at least the
    plant's viscous B (its rolling loss adds a little, tests/integration/
    test_commissioning_sim.py); the balance measures φ0. This takes the plant's own model
    (``nominal_chair_model``: J_θ, B_θ, J_yaw, B_yaw, J_φ, B_φ, φ0, both wheels' inertia)
    and the nominal sensorless values the proposal puts below it on the stability side of
    (5.15) (``hfmcd.commissioning.proposal.propose`` with no estimation error).
    """
    from hfmcd.commissioning.proposal import ProposalConfig, propose
    from hfmcd.commissioning.regression import AxisFit

    m = plant.nominal_chair_model()
    config = ProposalConfig() if params is None else ProposalConfig(
        J_M=params["sensorless.J_M"], B_M=params["sensorless.B_M"], A=params["sensorless.A"],
        dob_cutoff_rad_s=params["observer.dob_cutoff_rad_s"])
    nan = math.nan
    exact = AxisFit(m.J_theta, m.B_theta, nan, nan, 0.0, 0.0, 0.0, 0.0, nan, nan, 0.0, 0,
                    np.full((6, 6), nan))
    proposal = propose(exact, None, config)
    return {"chair.J_theta": m.J_theta, "chair.B_theta": m.B_theta, "chair.J_yaw": m.J_yaw,
            "chair.B_yaw": m.B_yaw, "chair.J_phi": m.J_phi, "chair.B_phi": m.B_phi,
            "chair.phi0_rad": m.phi0_rad, "chair.wheel_inertia_kg_m2": 2.0 * plant.wheel_inertia_kg_m2,
            "sensorless.J_n": proposal.J_n, "sensorless.B_n": proposal.B_n}


__all__ = ["ENCODER_RANGE", "FAULT_KINDS", "FaultSpec", "MASS_RANGE_KG", "NODE_NAMES",
           "PATTERN_KINDS", "ScenarioSpec", "VALUE_FIELDS", "commissioned_changes"]
