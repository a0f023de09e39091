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

from hfmcd.bus import BusConfig, CanPort, open_bus
from hfmcd.sim.nodes import SimulatedChairNodes
from hfmcd.sim.scenarios import Scenario
from hfmcd.sim.simulation import ChairSimulation
from hfmcd.sim.sources import SensorValues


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


class SimulatedChair:
    """Plant + nodes + their CAN port (any python-can interface)."""

    def __init__(self, scenario: Scenario, bus: BusConfig, *, clock_ns: Callable[[], int],
                 dt: float, seed: int | None = None, watchdog_s: float = 0.1,
                 hold_syncs: int = 0) -> None:
        # the plant integrates in steps of at most 2 ms, whatever the loop rate
        self.sim = ChairSimulation(scenario, seed=seed, dt=dt, substeps=max(2, math.ceil(dt / 0.002 - 1e-9)))
        self.source = PlantSource(self.sim)
        self.nodes = SimulatedChairNodes.create(self.source, seed=0 if seed is None else seed,
                                                watchdog_s=watchdog_s)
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
                        self.source.advance()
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
