"""The simulated chair as CAN nodes on a bus: the plant behind the DBC.

:class:`PlantSource` adapts :class:`~hfmcd.sim.simulation.ChairSimulation` to the nodes'
:class:`~hfmcd.sim.sources.PhysicalSource`; :class:`SimulatedChair` owns the plant, the
five nodes and their port. ``advance()`` is one control period of the chair: the nodes
handle what the daemon sent (torque commands, then SYNC, answered from the plant's state
at the SYNC), then the plant integrates one period under the torques the motors now apply.
On a simulated clock the daemon's loop calls it as its ``between`` hook, so the closed loop
runs in one thread; ``hfmcd sim`` runs the same chair in real time as its own process.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from hfmcd.bus import BusConfig, CanPort, line_rate_hz, open_bus
from hfmcd.sim.nodes import NO_FAULTS, SimulatedChairNodes
from hfmcd.sim.plant import PitchContact, chair_slopes
from hfmcd.sim.scenario_spec import FaultSpec, ScenarioSpec
from hfmcd.sim.scenarios import Scenario
from hfmcd.sim.simulation import ChairSimulation
from hfmcd.sim.sources import SensorValues
from hfmcd.types import MotorMode

#: A slope the chair rolls down by itself (rad): what the freewheel time counts.
FREEWHEEL_SLOPE_RAD = 0.02
#: A speed at which a chair that should be held is rolling, m/s.
FREEWHEEL_SPEED_M_S = 0.1
_DRIVING = (MotorMode.TORQUE, MotorMode.DAMPING)


class PlantSource:
    """PhysicalSource over a ChairSimulation: samples its readings, collects motor torques."""

    def __init__(self, sim: ChairSimulation) -> None:
        self.sim = sim
        self.torque_nm = [0.0, 0.0]
        self.fault_bits = [0, 0]
        self._cached_tick = -1
        self._values = SensorValues()

    def sample(self, t_ns: int) -> SensorValues:
        if self._cached_tick != self.sim.tick:
            r = self.sim.readings
            st = self.sim.state
            self._values = SensorValues(
                encoder_count_l=r.encoder_count_l, encoder_count_r=r.encoder_count_r,
                motor_torque_l_nm=r.motor_torque_l_nm, motor_torque_r_nm=r.motor_torque_r_nm,
                rim_torque_l_nm=r.rim_torque_l_nm, rim_torque_r_nm=r.rim_torque_r_nm,
                pitch_rate_rad_s=r.pitch_rate_rad_s, yaw_rate_rad_s=r.yaw_rate_rad_s,
                accel_x_m_s2=r.accel_x_m_s2, accel_z_m_s2=r.accel_z_m_s2,
                supply_voltage_v=r.supply_voltage_v,
                motor_temp_l_c=r.motor_temp_l_c, motor_temp_r_c=r.motor_temp_r_c,
                wheel_rate_l_rad_s=st.theta_dot_l_rad_s, wheel_rate_r_rad_s=st.theta_dot_r_rad_s,
                motor_fault_bits_l=self.fault_bits[0], motor_fault_bits_r=self.fault_bits[1],
            )
            self._cached_tick = self.sim.tick
        return self._values

    def apply_torque(self, side: int, torque_nm: float) -> None:
        self.torque_nm[side] = torque_nm

    def advance(self) -> None:
        self.sim.step(self.torque_nm[0], self.torque_nm[1])


@dataclass
class ChairTruth:
    """What really happened to the simulated chair over a run (SI units), from the plant's
    state after every period (docs/simulator.md, "hfmcd run --sim --json").

    peak_speed_m_s        largest |r θ̇|
    peak_pitch_rad        largest frame pitch φ from the vertical (nose-up)
    tipped                the chair reached the anti-tip wheels, or its pitch passed the
                          balance point φ0 (the CoG of an upright rider over the axle)
    freewheel_on_slope_s  chair time with neither motor driving nor damping (both in
                          DISABLED) while |slope| > FREEWHEEL_SLOPE_RAD and |speed| >
                          FREEWHEEL_SPEED_M_S: the chair rolling on a slope unheld
    distance_m            path length travelled, ∫ |r θ̇| dt
    """

    peak_speed_m_s: float = 0.0
    peak_pitch_rad: float = 0.0
    tipped: bool = False
    freewheel_on_slope_s: float = 0.0
    distance_m: float = 0.0

    def update(self, sim: ChairSimulation, motors_free: bool) -> None:
        """Account one period of ``sim`` just stepped; ``motors_free``: no motor drives."""
        st = sim.state
        p = sim.plant_params
        v = abs(p.wheel_radius_m * st.theta_dot_rad_s)
        self.peak_speed_m_s = max(self.peak_speed_m_s, v)
        self.peak_pitch_rad = max(self.peak_pitch_rad, st.phi_rad)
        if st.contact == PitchContact.ANTI_TIP or st.phi_rad >= p.phi0_rad:
            self.tipped = True
        self.distance_m += v * sim.dt
        if motors_free and v > FREEWHEEL_SPEED_M_S:
            if abs(chair_slopes(st, sim.ground)[0]) > FREEWHEEL_SLOPE_RAD:
                self.freewheel_on_slope_s += sim.dt


class FaultSchedule:
    """Scheduled faults (a scenario file's) applied to the nodes at chair time.

    At each period the faults in force are looked at; a node whose set changed gets a new
    FaultInjection: the node-level faults in force merged in the file's order (flags and
    numbers from the latest, bias and noise fields added up), so a fault that ends leaves
    the others of that node in force. Motor hardware faults go to the plant source's fault
    bits. The pitch gyro's impulses are in the sensor model (ScenarioSpec.sensor_params).
    """

    def __init__(self, faults: tuple[FaultSpec, ...], nodes: SimulatedChairNodes,
                 source: PlantSource, bitrate: int) -> None:
        self.faults = faults
        self.nodes = nodes
        self.source = source
        self.line_rate_hz = line_rate_hz(bitrate, 8)
        self._in_force: dict[str, tuple[int, ...]] = {}
        self.changes = 0                 # node settings applied

    def apply(self, t_s: float) -> None:
        """Bring the nodes to the faults in force at chair time ``t_s``."""
        active: dict[str, list[int]] = {}
        for i, f in enumerate(self.faults):
            if f.active(t_s):
                active.setdefault(f.node, []).append(i)
        for name in set(active) | set(self._in_force):
            now = tuple(active.get(name, ()))
            if now != self._in_force.get(name, ()):
                self._set(name, [self.faults[i] for i in now])
                self._in_force[name] = now
                self.changes += 1

    def _set(self, name: str, faults: list[FaultSpec]) -> None:
        changes: dict[str, object] = {}
        bias: dict[str, float] = {}
        noise: dict[str, float] = {}
        bits = 0
        for f in faults:
            bits |= f.motor_fault_bits
            for key, value in f.injection.items():
                if key == "bias":
                    for k, x in value.items():
                        bias[k] = bias.get(k, 0.0) + x
                elif key == "noise_std":
                    for k, x in value.items():
                        noise[k] = math.hypot(noise.get(k, 0.0), x)
                elif key == "babble_rate_hz" and value is None:
                    changes[key] = self.line_rate_hz
                else:
                    changes[key] = value
        node = self.nodes[name]
        node.faults = replace(NO_FAULTS, **changes, bias=bias, noise_std=noise) \
            if (changes or bias or noise) else NO_FAULTS
        if name.startswith("MOTOR_"):
            self.source.fault_bits[0 if name.endswith("L") else 1] = bits


class SimulatedChair:
    """Plant + nodes + their CAN port (any python-can interface).

    ``scenario`` is a Scenario (the default chair) or a ScenarioSpec (a scenario file: its
    rider's mass, encoder, sensor-level faults, and the faults the nodes show at chair
    time). ``truth`` accumulates what really happened (:class:`ChairTruth`).
    """

    def __init__(self, scenario: Scenario | ScenarioSpec, bus: BusConfig, *,
                 clock_ns: Callable[[], int], dt: float, seed: int | None = None,
                 watchdog_s: float = 0.1, hold_syncs: int = 0) -> None:
        spec = scenario if isinstance(scenario, ScenarioSpec) else ScenarioSpec(scenario)
        self.spec = spec
        # the plant integrates in steps of at most 2 ms, whatever the loop rate
        self.sim = ChairSimulation(spec.scenario, plant_params=spec.plant_params(),
                                   sensor_params=spec.sensor_params(), seed=seed, dt=dt,
                                   substeps=max(2, math.ceil(dt / 0.002 - 1e-9)))
        self.source = PlantSource(self.sim)
        self.nodes = SimulatedChairNodes.create(self.source, seed=0 if seed is None else seed,
                                                watchdog_s=watchdog_s)
        self.schedule = FaultSchedule(spec.node_faults(), self.nodes, self.source, bus.bitrate)
        self.schedule.apply(self.sim.t_s)
        self.truth = ChairTruth()
        self._motors = (self.nodes.motor(0), self.nodes.motor(1))
        self.port: CanPort = open_bus(bus, accept_ids=self.nodes.rx_ids, clock_ns=clock_ns)
        self.clock_ns = clock_ns
        self.sync_id = next(iter(self.nodes.nodes.values())).codec.message_id("SYNC")
        self.syncs = 0
        # the first hold_syncs SYNCs are answered from the chair at rest at t = 0, without
        # moving the plant: the scenario starts once a daemon in real time had time to arm
        self.hold_syncs = hold_syncs
        self.sent = 0
        self.send_failures = 0

    def step(self, timeout_s: float = 0.0, budget: int = 1000) -> None:
        """Handle every frame waiting: the nodes react, and each SYNC moves the plant one
        period on (after the nodes answered it from the state at the SYNC), so the chair's
        time is the daemon's SYNC count, on a simulated clock and in real time alike."""
        frames = self.port.drain(budget, timeout_s)
        left = budget
        while frames:
            left -= len(frames)
            for rx in frames:
                if rx.is_error:
                    continue
                for frame in self.nodes.on_frame(rx.t_ns, rx.arbitration_id, rx.data):
                    if self.port.send(frame):
                        self.sent += 1
                    else:
                        self.send_failures += 1
                if rx.arbitration_id == self.sync_id:
                    if self.syncs >= self.hold_syncs:
                        self._advance()
                    self.syncs += 1
            # Handling takes time (the plant's period: milliseconds in the emulated VM):
            # take what arrived meanwhile before the nodes look at their timers, as a real
            # node's receive interrupt would have, so that a command waiting in the socket
            # never counts as missing to the motors' 100 ms watchdog. (The budget bounds
            # it: a flooded bus still gets the nodes' timers looked at.)
            frames = self.port.drain(left, 0.0) if left > 0 else []
        for frame in self.nodes.poll(self.clock_ns()):
            if self.port.send(frame):
                self.sent += 1
            else:
                self.send_failures += 1

    def _advance(self) -> None:
        """One plant period, its truth accounted, then the faults due at the new time."""
        self.source.advance()
        free = all(m.mode not in _DRIVING for m in self._motors)
        self.truth.update(self.sim, free)
        if self.schedule.faults:
            self.schedule.apply(self.sim.t_s)

    def advance(self, _tick: int = 0) -> None:
        """The simulated-clock loop's ``between`` hook."""
        self.step()

    def serve(self, duration_s: float | None, should_stop: Callable[[], bool],
              poll_period_s: float = 0.005, between: Callable[[], None] | None = None) -> None:
        """Real time (``hfmcd sim``): react to the bus until the scenario ends, ``duration_s``
        passes or ``should_stop()``.

        Each round waits for the first frame at most ``poll_period_s``: a SYNC is answered
        as soon as it arrives, and the nodes' own timers (health frames at 10 Hz, the 100 ms
        command watchdog) are looked at least that often. A longer wait costs no answer
        latency and spares the CPU the daemon needs on a small machine: idle, the chair
        took 6.9 % of a CPU at a 1 ms poll and 2.2 % at 5 ms on this host, and Python in
        the emulated vcan VM runs about ten times slower. ``between()``, if given, runs after
        every round (``hfmcd sim --fault-file`` looks at its file there).
        """
        end = None if duration_s is None else self.clock_ns() + round(duration_s * 1e9)
        while not should_stop() and not self.done and (end is None or self.clock_ns() < end):
            self.step(timeout_s=poll_period_s)
            if between is not None:
                between()

    @property
    def done(self) -> bool:
        return self.sim.done

    def close(self) -> None:
        self.port.close()
