"""``core.step`` is a pure function: the same tick inputs give the same outputs bit for bit
(DESIGN.md section 3; what makes replay exact).

60 s of the 'tour' scenario (level, a 1:20 ramp up, level, the ramp down, the start of the
camber) in closed loop with the simulator records every TickInput and TickOutput. The
recorded inputs are then replayed, open loop, through a *new* Core built from the same
config (not the cached one) and through the module-level ``step(state, tick_input, config)``;
every field of every output, floats included, must be identical. Floats are compared by
``repr`` (exact round-trip, tells −0.0 from 0.0 and shows NaN, which ``==`` would call
unequal to itself) as well as by ``==``.
"""

from __future__ import annotations

import pytest

from hfmcd.core import Core, step
from hfmcd.params.mapping import core_config, default_params
from hfmcd.sim.closedloop import run_closed_loop
from hfmcd.sim.scenarios import scenario
from hfmcd.types import AssistMode, SafetyState

# calibrated, with offsets: the correction at the top of core.step is replayed too
CONFIG = core_config(default_params().with_changes({
    "calibration.done": True, "imu.pitch_gyro_bias_rad_s": 0.005, "imu.mount_pitch_rad": 0.01,
    "rim.offset_l_nm": 0.1}))


@pytest.fixture(scope="module")
def recorded() -> list:
    return [(s.tick_input, s.output)
            for s in run_closed_loop(scenario("tour"), CONFIG, AssistMode.CONVENTIONAL,
                                     duration_s=60.0)]


@pytest.fixture(scope="module")
def replayed(recorded) -> list:
    """The recorded inputs through a new Core (not the cached one): its outputs."""
    core = Core(CONFIG)
    state = core.initial_state()
    outs = []
    for ti, _ in recorded:
        state, out = core.step(state, ti)
        outs.append(out)
    return outs


def assert_identical(a, b, what: str) -> None:
    assert a == b and repr(a) == repr(b), f"{what}: {a!r} != {b!r}"


@pytest.mark.slow
def test_replay_through_a_new_core_is_bit_identical(recorded, replayed) -> None:
    outs = replayed
    assert len(recorded) == len(outs) == 30_000
    for (ti, out), again in zip(recorded, outs):
        assert_identical(again, out, f"tick {ti.tick}")
    # the run exercised the core: it armed, assisted and left ACTIVE at least once
    states = {out.safety.state for _, out in recorded}
    assert SafetyState.ACTIVE in states and len(states) >= 2
    assert max(abs(out.torque_l_nm) for _, out in recorded) > 5.0


def test_the_module_step_function_replays_identically(recorded) -> None:
    """``step(state, tick_input, config)`` (the cached core) gives the same outputs as the
    closed loop, and its state after the first 10 s — the core's whole memory — equals that
    of a new Core fed the same inputs (10 s: the claim here is the cache, not the length)."""
    head = recorded[:5000]
    state = Core(CONFIG).initial_state()
    for ti, out in head:
        state, again = step(state, ti, CONFIG)
        assert_identical(again, out, f"tick {ti.tick}")
    core = Core(CONFIG)
    other = core.initial_state()
    for ti, _ in head:
        other, _ = core.step(other, ti)
    assert_identical(state, other, "state after 10 s")
