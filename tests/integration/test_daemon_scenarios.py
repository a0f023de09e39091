"""Closed loop, every scenario of the simulator: the daemon on python-can's virtual bus with
the simulated clock (hfmcd.runtime.daemon.Session, as `hfmcd run --sim` runs it).

For each scenario, shortened to the part that shows it (the whole tour is the slow test):
the daemon arms (ACTIVE), assists (the motors push the way the rider pushes while ACTIVE),
commands no torque in any other state, and the record holds every channel with consistent
counts (every period one `/tick`, `/state`, `/command`; every frame on `/can/*`).
"""

from __future__ import annotations

import pytest
from test_daemon_support import Drive, check_record_consistent, pushes, states

from hfmcd.params.tunables import TUNABLES
from hfmcd.sim.scenarios import SCENARIOS
from hfmcd.types import SafetyState

# chair time each scenario runs for: arming (≈ 1 s at rest, hfmcd.sim.scenarios.ARM_S),
# soft start (0.5 s) and the part that shows the scenario: on the ramp (uphill from ≈ 4 s,
# downhill from ≈ 3 s), on the camber (from ≈ 3 s), the one-hand jab strokes (from 9.5 s);
# the wheelie's balance (2–8 s) but not its hard push at 13 s, whose tip-over ESTOP is that
# scenario's own event; the whole tour is the slow test
SHORT_S = {
    "standstill": 4.0,
    "level": 10.0,
    "uphill": 14.0,
    "downhill": 12.0,
    "cross-slope": 12.0,
    "wheelie": 8.0,
    "one-hand": 14.0,
    "tour": 8.0,
}
# where the chair must be at the end of its window: on the ground the scenario is about
# (truth: slope along and across its heading, rad; the ramps and the camber are 0.05)
ON_GROUND = {
    "uphill": lambda t: t.along_slope_rad > 0.04,
    "downhill": lambda t: t.along_slope_rad < -0.04,
    "cross-slope": lambda t: abs(t.cross_slope_rad) > 0.04,
}
PUSH_NM = 10.0          # a push: both rims together above this (a hand resting is < 3 N·m)
# one hand on one rim: strokes of 10 N·m peak, read lower as the rim runs away from the hand
# (hfmcd.sim.rider.hand_limited): 9 N·m at most once the assist rolls the chair; still twice
# a resting hand
PUSH_NM_OF = {"one-hand": 6.0}
# Assist at least 0.3 of the rider's torque on average while pushing: the feedforward gain
# is α = 1.5 (feedforward.alpha); its low-pass against 0.4 s strokes and the torque-rate
# limiter take at most half of it, the tip-over factor (4.7) in a wheelie at most another
# half: 1.5 · 0.5 · 0.5 ≈ 0.37 > 0.3. An assist that does not follow the rider gives ≈ 0.
MIN_ASSIST_RATIO = 0.3
MAX_TORQUE_NM = TUNABLES.defaults()["limits.max_torque_nm"]


def test_every_scenario_of_the_simulator_is_covered():
    assert set(SHORT_S) == set(SCENARIOS)


@pytest.fixture
def drive(tmp_path):
    made: list[Drive] = []

    def make(name: str, record: bool = True, **kw) -> Drive:
        d = Drive(name, tmp_path if record else None, **kw)
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


@pytest.mark.parametrize("name", list(SHORT_S))
def test_scenario_arms_assists_and_records_everything(drive, name):
    d = drive(name, duration_s=SHORT_S[name], shutdown_max_s=1.0)
    d.run_to_end()
    rec = d.record()
    check_record_consistent(rec, d)
    assert set(rec.counts()) >= {"/can/rx", "/can/tx", "/tick", "/state", "/command", "/safety", "/loop"}
    assert rec.metadata["run"]["scenario"] == name

    st = states(rec)
    assert "ACTIVE" in st.values(), f"never ACTIVE: {[m['reason'] for m in rec.data('/safety')]}"
    # the riders hold speeds below the safety limits (hfmcd.sim.scenarios, cruise_m_s): from
    # arming to the end of the window the chair is assisted in every period, no event at all
    # (the shutdown's controlled stop after the window is not part of the scenario)
    end = round(SHORT_S[name] / d.period_s)
    run = [st[o.tick] for o in d.outputs if o.tick < end]
    first = run.index("ACTIVE")
    assert first * d.period_s < 1.5
    assert set(run[first:]) == {"ACTIVE"}, [m["reason"] for m in rec.data("/safety")]
    if name in ON_GROUND:
        assert ON_GROUND[name](d.chair.sim.truth()), d.chair.sim.truth()
    cmd = rec.by_tick("/command")
    # no torque outside ACTIVE and DEGRADED (STANDBY, FAULT, ESTOP) but the assist ramping
    # out in SAFE_STOP (the shutdown's controlled stop): there within its scale of the limit,
    # but for braking (against the motion), which no derate or stop withdraws
    for out in d.outputs:
        c = cmd[out.tick]
        assert c["motor_mode"] == out.motor_mode.name, out.tick
        if st[out.tick] in ("ACTIVE", "DEGRADED") or c["motor_mode"] != "TORQUE":
            continue
        assert st[out.tick] == "SAFE_STOP", out.tick
        bound = out.safety.assist_scale * MAX_TORQUE_NM
        v = out.estimate.velocity_m_s
        for tq in (c["torque_l_nm"], c["torque_r_nm"]):
            assert tq * v < 0.0 or abs(tq) <= bound, out.tick

    pushed = [k for k in pushes(rec, PUSH_NM_OF.get(name, PUSH_NM)) if st[k] == "ACTIVE"]
    if name == "standstill":
        # hands off: nothing to assist, and the assist must not move the chair by itself
        assert not pushes(rec, PUSH_NM)
        assert abs(d.chair.sim.truth().distance_m) < 0.05   # ~ the encoder noise, not a creep
        return
    assert len(pushed) > 50, f"only {len(pushed)} assisted periods of pushing"
    ticks = rec.by_tick("/tick")
    rider = sum(ticks[k]["rim_torque_l_nm"] + ticks[k]["rim_torque_r_nm"] for k in pushed)
    motor = sum(cmd[k]["torque_l_nm"] + cmd[k]["torque_r_nm"] for k in pushed)
    if name == "wheelie":
        # a balanced wheelie withholds the assist (docs/safety.md): the motors add nothing to
        # the rider's lift, and the tip-over counter-torque may push the wheels back
        assert motor <= 0.0 < rider
        return
    assert motor > MIN_ASSIST_RATIO * rider > 0


@pytest.mark.slow
def test_the_whole_tour_is_assisted_from_arming_to_its_end(drive):
    """All 118 s of the tour (level, up, down, cross slope, one-hand, wheelie) in one run:
    no trip from arming to the end, ACTIVE in every period before the wheelie (its riders
    hold speeds below the limits; part by part in tests/integration/test_closed_loop_tour.py).
    In the wheelie (from 98 s) the assist is withheld and the tip-over counter-torque lowers
    the body, which the simulated rider's stiff balancing answers by driving the chair into
    the overspeed derate: DEGRADED may come there. Stops at the first period in a state it
    must not be in."""
    d = drive("tour", record=False, shutdown_max_s=0.2)
    d.armed()

    def wrong(o) -> bool:
        allowed = (SafetyState.ACTIVE, SafetyState.DEGRADED) if o.tick * d.period_s >= 98.0 else (SafetyState.ACTIVE,)
        return o.safety.state not in allowed
    out = d.until(lambda o: wrong(o) or d.chair.done, SCENARIOS["tour"].duration_s + 1.0, "the end of the tour")
    assert d.chair.done, f"{out.safety.state.name} at {out.tick * d.period_s:.2f} s: {out.safety.reason}"
    camber_end = sum(g.length_m for g in SCENARIOS["tour"].course.segments[:6])
    assert d.chair.sim.truth().distance_m > camber_end    # past the camber: every part run
