"""Commissioning sessions against the simulated chair, with the core alongside (L1, pure).

For tests, figures and benches (the daemon feeds the sessions from the bus instead): each
period the simulator's readings become the TickInput a healthy bus delivers
(:func:`hfmcd.sim.closedloop.tick_input_from_readings`), the core (optional) turns it into
its estimate, the session decides, and its torques — plus an ``operator``'s, standing in
for an attendant who turns or holds the chair — drive the plant one period later.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

from hfmcd.core import CoreConfig, Estimate, TickOutput, build_core
from hfmcd.sim.closedloop import tick_input_from_readings
from hfmcd.sim.simulation import ChairSimulation, Truth
from hfmcd.types import MotorMode, OperatorRequest, TickInput

#: ``step(tick_input, core_output) -> (torque_l_nm, torque_r_nm, status)``; core_output is
#: the core's TickOutput for this tick (its estimate and safety decision), or None
SessionStep = Callable[[TickInput, TickOutput | None], tuple[float, float, Any]]
#: ``hook(tick, tick_input) -> tick_input``: inject a fault or a rider's grip
TickHook = Callable[[int, TickInput], TickInput]
#: ``operator(sim) -> (torque_l_nm, torque_r_nm)`` added to the session's commands
Operator = Callable[[ChairSimulation], tuple[float, float]]


class Sample(NamedTuple):
    """One period: what the session saw, what it commanded, what it said, what was true."""

    tick_input: TickInput
    estimate: Estimate | None
    torque_l_nm: float
    torque_r_nm: float
    status: Any
    truth: Truth


class Run(NamedTuple):
    status: Any                  # the last status
    ticks: int
    samples: tuple[Sample, ...]  # empty unless record=True


def status_only(step: Callable[..., Any], with_estimate: bool = False) -> SessionStep:
    """Adapt a session whose step returns a status only (no torque) to a SessionStep;
    ``with_estimate``: pass it the core's estimate too."""
    if with_estimate:
        return lambda t, out: (0.0, 0.0, step(t, None if out is None else out.estimate))
    return lambda t, out: (0.0, 0.0, step(t))


def drive(sim: ChairSimulation, step: SessionStep, *, max_ticks: int,
          core: CoreConfig | None = None, hook: TickHook | None = None,
          operator: Operator | None = None, record: bool = False,
          motor_mode: MotorMode = MotorMode.TORQUE) -> Run:
    """Run ``step`` on ``sim`` until its status is terminal or ``max_ticks`` have passed.

    ``core``: run the core alongside and pass its output (else None). The status must
    have a ``state`` with a ``terminal`` property (every commissioning status has).
    """
    c = build_core(core) if core is not None else None
    state = c.initial_state() if c is not None else None
    request = OperatorRequest()
    samples: list[Sample] = []
    status = None
    tick = 0
    for tick in range(max_ticks):
        t = tick_input_from_readings(tick, sim.readings, request, motor_mode)
        if hook is not None:
            t = hook(tick, t)
        out = None
        if c is not None:
            state, out = c.step(state, t)
        tl, tr, status = step(t, out)
        if record:
            samples.append(Sample(t, None if out is None else out.estimate, tl, tr, status,
                                  sim.truth()))
        if status.state.terminal:
            break
        if operator is not None:
            ol, orr = operator(sim)
            tl, tr = tl + ol, tr + orr
        sim.step(tl, tr)
    return Run(status, tick + 1, tuple(samples))
