"""Helpers for the safety tests: healthy inputs and a rig that steps time forward.

PX4's failsafe tests step a fake clock and call ``update``; here time is the tick count:
one ``Rig.step`` is one control period of ``SafetyConfig.dt_s``.
"""

from __future__ import annotations

import dataclasses
import functools

from hfmcd.safety import SafetyConfig, SafetyDecision, SafetyInputs, SafetyMonitor
from hfmcd.types import NODE_COUNT, AssistMode, MotorState, NodeId, OperatorRequest, SafetyState

CFG = SafetyConfig()
T = CFG.ticks  # seconds -> periods at the default 500 Hz


def request(mode: AssistMode = AssistMode.CONVENTIONAL, *, reset: bool = False, stop: bool = False) -> OperatorRequest:
    return OperatorRequest(assist_mode=mode, reset=reset, stop=stop)


HEALTHY = SafetyInputs(
    ticks_since_valid=(0,) * NODE_COUNT,
    rejected=(0,) * NODE_COUNT,
    motor_health_valid=(True, True),
    motor_state=(MotorState.RUNNING, MotorState.RUNNING),
    request=request(),
)


def healthy(**changes: object) -> SafetyInputs:
    """Every node fresh, motors healthy, standing still, CONVENTIONAL selected."""
    return dataclasses.replace(HEALTHY, **changes)


def stale(node: NodeId, periods: int, base: SafetyInputs = HEALTHY) -> SafetyInputs:
    """``base`` with ``node`` silent for ``periods`` periods."""
    t = list(base.ticks_since_valid)
    t[node] = periods
    return dataclasses.replace(base, ticks_since_valid=tuple(t))


def rejected(node: NodeId, frames: int, base: SafetyInputs = HEALTHY) -> SafetyInputs:
    r = list(base.rejected)
    r[node] = frames
    return dataclasses.replace(base, rejected=tuple(r))


class Rig:
    """A monitor, its state and a tick counter; records every decision."""

    def __init__(self, config: SafetyConfig = CFG) -> None:
        self.monitor = SafetyMonitor(config)
        self.state = self.monitor.initial_state()
        self.tick = 0
        self.decisions: list[SafetyDecision] = []

    def step(self, x: SafetyInputs) -> SafetyDecision:
        self.state, d = self.monitor.update(self.state, x, self.tick)
        self.tick += 1
        self.decisions.append(d)
        return d

    def run(self, x: SafetyInputs, periods: int) -> list[SafetyDecision]:
        return [self.step(x) for _ in range(periods)]

    def run_until(self, x: SafetyInputs, state: SafetyState, limit: int) -> int:
        """Step until the decision is ``state``; return how many periods it took (1-based)."""
        for n in range(1, limit + 1):
            if self.step(x).state == state:
                return n
        raise AssertionError(f"not {state.name} within {limit} periods; last: {self.decisions[-1]}")

    def activate(self, x: SafetyInputs = HEALTHY) -> None:
        """Start-up at rest to ACTIVE at full assist, then one period of ``x`` (which may move)."""
        rest = dataclasses.replace(x, speed_m_s=0.0)
        self.run_until(rest, SafetyState.ACTIVE, T(CFG.startup_s) + 1)
        self.run(rest, T(CFG.scale_rise_s))
        assert self.decisions[-1].assist_scale == 1.0
        self.step(x)


@functools.lru_cache(maxsize=None)
def _activated(x: SafetyInputs) -> tuple[object, int]:
    rig = Rig()
    rig.activate(x)
    return rig.state, rig.tick


def active_rig(x: SafetyInputs = HEALTHY) -> Rig:
    """A rig already ACTIVE at full assist under ``x``.

    The monitor state is a plain immutable value, so one start-up is computed per ``x`` and
    shared: each rig continues from the same value, untouched by the others.
    """
    rig = Rig()
    rig.state, rig.tick = _activated(x)
    return rig


def codes(d: SafetyDecision) -> list[str]:
    return [f.code.name for f in d.active_faults]


def test_healthy_inputs_describe_a_ready_chair() -> None:
    # The helpers are used by every other safety test; check what they claim.
    assert HEALTHY.ticks_since_valid == (0, 0, 0, 0, 0)
    assert stale(NodeId.IMU, 7).ticks_since_valid[NodeId.IMU] == 7
    assert rejected(NodeId.RIM_L, 2).rejected[NodeId.RIM_L] == 2
    rig = Rig()
    rig.activate()
    assert rig.decisions[-1].state == SafetyState.ACTIVE
