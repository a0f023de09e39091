"""The simulated chair and the pure core in closed loop, with no bus in between (pure, L1).

This is the fastest closed loop there is: the plant's sensor readings become the
:class:`~hfmcd.types.TickInput` a perfect bus would deliver, the core decides, and its
torque commands drive the plant one period later (the one-period delay of the real
read → update → write loop). Tests of each controller's headline behaviour and
``bench/accuracy.py`` use it; the daemon's own loop on the virtual bus is tested
separately (tests/integration).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from hfmcd.core import CoreConfig, CoreState, TickOutput, build_core
from hfmcd.sim.damping import SpeedHold
from hfmcd.sim.scenarios import Scenario
from hfmcd.sim.sensors import SensorReadings
from hfmcd.sim.simulation import ChairSimulation, Truth
from hfmcd.types import (
    NODE_COUNT,
    AssistMode,
    MotorMode,
    MotorState,
    OperatorRequest,
    TickInput,
)

ALL_VALID = (True,) * NODE_COUNT
NONE_REJECTED = (0,) * NODE_COUNT


def tick_input_from_readings(tick: int, r: SensorReadings, request: OperatorRequest,
                             motor_mode: MotorMode = MotorMode.TORQUE) -> TickInput:
    """What a healthy bus delivers for one period of readings."""
    state = MotorState.RUNNING if motor_mode == MotorMode.TORQUE else MotorState.DISABLED
    return TickInput(
        tick=tick,
        encoder_count_l=r.encoder_count_l, encoder_count_r=r.encoder_count_r,
        motor_torque_l_nm=r.motor_torque_l_nm, motor_torque_r_nm=r.motor_torque_r_nm,
        rim_torque_l_nm=r.rim_torque_l_nm, rim_torque_r_nm=r.rim_torque_r_nm,
        pitch_rate_rad_s=r.pitch_rate_rad_s, yaw_rate_rad_s=r.yaw_rate_rad_s,
        accel_x_m_s2=r.accel_x_m_s2, accel_z_m_s2=r.accel_z_m_s2,
        valid=ALL_VALID, rejected=NONE_REJECTED,
        motor_temp_c=(r.motor_temp_l_c, r.motor_temp_r_c),
        supply_voltage_v=r.supply_voltage_v, health_valid=(True, True),
        motor_state=(state, state),
        request=request,
    )


@dataclass(frozen=True)
class LoopSample:
    """One period of a closed-loop run: what the core saw, what it did, what was true."""

    tick_input: TickInput
    output: TickOutput
    truth: Truth


TickHook = Callable[[int, TickInput], TickInput]


def run_closed_loop(scenario: Scenario, config: CoreConfig, mode: AssistMode, *,
                    seed: int | None = None, duration_s: float | None = None,
                    plant_params=None, sensor_params=None,
                    tick_hook: TickHook | None = None,
                    assist: bool = True) -> Iterator[LoopSample]:
    """Drive ``scenario`` with the core in ``mode``; yield one LoopSample per period.

    ``assist=False`` runs the same core (observers, safety) but never applies its torque:
    the uncontrolled chair of the reference's "without control" runs. In DAMPING the
    wheels get what the motor nodes' own speed loop gives (:mod:`hfmcd.sim.damping`).
    ``tick_hook(tick, tick_input) -> tick_input`` injects faults (stale nodes, bias …).
    """
    core = build_core(config)
    sim = ChairSimulation(scenario, plant_params=plant_params, sensor_params=sensor_params,
                          seed=seed, dt=config.dt)
    state: CoreState = core.initial_state()
    request = OperatorRequest(assist_mode=mode)
    readings = sim.readings
    mode_applied = MotorMode.DISABLED
    end_tick = None if duration_s is None else round(duration_s / config.dt)
    tick = 0
    hold = SpeedHold(max_torque_nm=config.max_torque_nm)
    held_l = held_r = 0.0           # the nodes' DAMPING integrals
    truth = sim.truth()
    while not sim.done and (end_tick is None or tick < end_tick):
        ti = tick_input_from_readings(tick, readings, request, mode_applied)
        if tick_hook is not None:
            ti = tick_hook(tick, ti)
        state, out = core.step(state, ti)
        motor_mode = out.motor_mode if assist else MotorMode.DISABLED
        if motor_mode == MotorMode.TORQUE:
            cmd_l, cmd_r = out.torque_l_nm, out.torque_r_nm
        elif motor_mode == MotorMode.DAMPING:
            # what the motor nodes do on their own (hfmcd.sim.damping): hold the wheels
            if mode_applied != MotorMode.DAMPING:
                held_l = held_r = 0.0
            held_l, cmd_l = hold.step(held_l, truth.theta_dot_l_rad_s, config.dt)
            held_r, cmd_r = hold.step(held_r, truth.theta_dot_r_rad_s, config.dt)
        else:
            cmd_l = cmd_r = 0.0
        mode_applied = motor_mode
        readings = sim.step(cmd_l, cmd_r)
        truth = sim.truth()
        yield LoopSample(ti, out, truth)
        tick += 1
