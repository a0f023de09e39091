"""The group checks of the interlock table (``Interlock.group``) are a speed-up only.

A group check proves a whole group of rows clear on the strict side in one call, so the
monitor may skip their detectors. Two claims: (1) soundness — wherever a group check is True,
every row of its group detects nothing, strict or not; (2) the monitor decides exactly as
without any group check, over arbitrary sequences of inputs.
"""

from __future__ import annotations

import dataclasses
import math

from hypothesis import given, settings
from hypothesis import strategies as st

from test_safety_support import CFG, HEALTHY, Rig, request
from test_safety_properties import EVENTS, NAMES
from hfmcd.safety import SafetyMonitor
from hfmcd.safety.interlocks import INTERLOCKS, Evidence
from hfmcd.types import NODE_COUNT, AssistMode, BusState, MotorState

UNGROUPED = tuple(dataclasses.replace(r, group=None) for r in INTERLOCKS)


def near(*points: float, spread: float) -> st.SearchStrategy[float]:
    """Values at, just either side of, and around the thresholds ``points``."""
    exact = st.sampled_from([p + d for p in points for d in (-1e-9, 0.0, 1e-9)])
    return st.one_of(exact, *(st.floats(p - spread, p + spread) for p in points),
                     st.sampled_from([math.nan, math.inf]))


c = CFG
# Healthy inputs with some fields changed (each optional key is drawn or not): a group check
# is True only where all its rows are near-healthy, so that is where it must be probed.
CHANGES = st.fixed_dictionaries({}, optional=dict(
    ticks_since_valid=st.tuples(*[st.sampled_from([0, 1, 2, 3, 49, 50])] * NODE_COUNT),
    rejected=st.tuples(*[st.integers(0, 5)] * NODE_COUNT),
    motor_health_valid=st.tuples(st.booleans(), st.booleans()),
    motor_fault_bits=st.tuples(st.sampled_from([0, 1, 0x80]), st.sampled_from([0, 4])),
    motor_state=st.tuples(st.sampled_from(MotorState), st.sampled_from(MotorState)),
    motor_temp_c=st.tuples(near(c.temp_high_c - c.temp_hysteresis_c, c.temp_high_c, c.temp_critical_c, spread=6.0),
                           near(c.temp_high_c, spread=20.0)),
    supply_voltage_v=near(c.voltage_critical_v, c.voltage_low_v, c.voltage_low_v + c.voltage_hysteresis_v, spread=1.0),
    bus_state=st.sampled_from(BusState),
    consecutive_overruns=st.integers(0, 25),
    speed_m_s=near(c.downhill_speed_m_s - c.overspeed_hysteresis_m_s, -c.downhill_speed_m_s, c.overspeed_m_s,
                   spread=0.3),
    slope_rad=near(-c.downhill_slope_rad, c.downhill_slope_rad, spread=0.05),
    request=st.builds(request, st.sampled_from(AssistMode), reset=st.booleans(), stop=st.booleans()),
))
INPUTS = CHANGES.map(lambda changes: dataclasses.replace(HEALTHY, **changes))


@settings(max_examples=400, deadline=None)
@given(INPUTS, st.sampled_from([(0.0,) * NODE_COUNT, (0.0, 0.0, 0.5, 0.0, 0.0)]), st.booleans())
def test_a_group_check_is_true_only_where_every_row_of_the_group_is_clear(x, levels, grace):
    ev = Evidence(x, levels, grace)
    for row in INTERLOCKS:
        if row.group is not None and row.group(ev, CFG):
            for strict in (True, False):
                assert row.detect(ev, CFG, strict) is None, (row.code.name, strict, x)


def test_every_group_check_is_true_on_healthy_inputs():
    # otherwise the speed-up would never apply (and the test above would prove little)
    ev = Evidence(HEALTHY, (0.0,) * NODE_COUNT, False)
    groups = {row.group for row in INTERLOCKS if row.group is not None}
    assert len(groups) == 5 and all(g(ev, CFG) for g in groups)


SCRIPT = st.lists(st.tuples(st.sampled_from(NAMES), st.integers(1, 150)), min_size=1, max_size=30)


@settings(max_examples=40, deadline=None)
@given(SCRIPT)
def test_the_monitor_decides_exactly_as_without_group_checks(script):
    fast, ref = Rig(), Rig()
    ref.monitor = SafetyMonitor(CFG, UNGROUPED)
    ref.state = ref.monitor.initial_state()
    for name, periods in [("healthy", 600), *script]:
        for _ in range(periods):
            assert fast.step(EVENTS[name]) == ref.step(EVENTS[name])
            assert fast.state == ref.state
