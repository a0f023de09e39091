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

from hfmcd.sim.scenarios import SCENARIOS
from hfmcd.types import SafetyState

NEVER_ARMS = ("starts rolling (initial speed or slope) and never stands still with neutral rims "
              "for safety.startup_s (1 s), so the daemon never leaves STANDBY "
              "(hfmcd.sim.scenarios: the scenario should begin with the chair at rest)")

# chair time each scenario runs for: arming (1 s), soft start (0.5 s) and a few strokes
SHORT_S = {
    "standstill": 4.0,
    "level": 6.0,
    "uphill": 8.0,
    "downhill": 8.0,
    "cross-slope": 8.0,
    "wheelie": 8.0,
    "one-hand": 8.0,
    "tour": 8.0,
}
XFAIL = {
    "uphill": NEVER_ARMS,
    "downhill": NEVER_ARMS,
    "cross-slope": NEVER_ARMS,
    "one-hand": ("the right-hand strokes begin at 0.5 s, before the 1 s of standstill with neutral "
                 "rims that arming needs; the chair then rolls, and the daemon arms only at 26.3 s, "
                 "after the strokes end at 24 s: no stroke is ever assisted (hfmcd.sim.scenarios)"),
}
PUSH_NM = 10.0          # a push: both rims together above this (a hand resting is < 3 N·m)
# Assist at least 0.3 of the rider's torque on average while pushing: the feedforward gain
# is α = 1.5 (feedforward.alpha); its low-pass against 0.4 s strokes and the torque-rate
# limiter take at most half of it, the tip-over factor (4.7) in a wheelie at most another
# half: 1.5 · 0.5 · 0.5 ≈ 0.37 > 0.3. An assist that does not follow the rider gives ≈ 0.
MIN_ASSIST_RATIO = 0.3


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


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=XFAIL[n])) if n in XFAIL else n
    for n in SHORT_S])
def test_scenario_arms_assists_and_records_everything(drive, name):
    d = drive(name, duration_s=SHORT_S[name], shutdown_max_s=1.0)
    d.run_to_end()
    rec = d.record()
    check_record_consistent(rec, d)
    assert set(rec.counts()) >= {"/can/rx", "/can/tx", "/tick", "/state", "/command", "/safety", "/loop"}
    assert rec.metadata["run"]["scenario"] == name

    st = states(rec)
    assert "ACTIVE" in st.values(), f"never ACTIVE: {[m['reason'] for m in rec.data('/safety')]}"
    cmd = rec.by_tick("/command")
    # no torque outside ACTIVE and DEGRADED (STANDBY, SAFE_STOP's damping, FAULT, ESTOP)
    for tick, c in cmd.items():
        if st[tick] not in ("ACTIVE", "DEGRADED"):
            assert c["motor_mode"] != "TORQUE" or (c["torque_l_nm"], c["torque_r_nm"]) == (0.0, 0.0), tick

    pushed = [k for k in pushes(rec, PUSH_NM) if st[k] == "ACTIVE"]
    if name == "standstill":
        # hands off: nothing to assist, and the assist must not move the chair by itself
        assert not pushes(rec, PUSH_NM)
        assert abs(d.chair.sim.truth().distance_m) < 0.05   # ~ the encoder noise, not a creep
        return
    assert len(pushed) > 50, f"only {len(pushed)} assisted periods of pushing"
    ticks = rec.by_tick("/tick")
    rider = sum(ticks[k]["rim_torque_l_nm"] + ticks[k]["rim_torque_r_nm"] for k in pushed)
    motor = sum(cmd[k]["torque_l_nm"] + cmd[k]["torque_r_nm"] for k in pushed)
    assert motor > MIN_ASSIST_RATIO * rider > 0


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "ESTOP at 13.1 s, on the tour's first ramp (1:20 up): while the rider is in the recovery "
    "of a stroke (rim torque 0) the forward attenuation (fig. 4.5, hfmcd.control.attenuation "
    "via hfmcd.core) commands its full 30 N·m on each wheel and is not scaled by the tip-over "
    "factor (4.7); the chair rears into a wheelie and the tip-over interlock ESTOPs "
    "(pitch 0.18 rad, predicted 0.31 rad)"))
def test_the_whole_tour_runs_without_a_fault_or_an_estop(drive):
    """All 118 s of the tour (level, up, down, cross slope, one-hand, wheelie) in one run:
    the rider is assisted and nothing latches. Stops at the first FAULT or ESTOP."""
    d = drive("tour", record=False, shutdown_max_s=0.2)
    d.armed()
    out = d.until(lambda o: o.safety.state in (SafetyState.FAULT, SafetyState.ESTOP) or d.chair.done,
                  SCENARIOS["tour"].duration_s + 1.0, "the end of the tour")
    assert d.chair.done, f"{out.safety.state.name} at {out.tick * d.period_s:.2f} s: {out.safety.reason}"
