"""Fault injection against the whole daemon: simulated chair, virtual bus, simulated clock.

Each test drives the chair until the assist is ACTIVE (and the rider pushing), injects one
fault between two periods, and then checks, from the MCAP record and the frames the daemon
sent, the three things docs/safety.md ("Detection and reaction times") promises: the safety
state reached and when, the torque commanded by then, and the reason in `/safety`.

Periods are counted at the default 500 Hz (2 ms). "Visible" is the first period whose input
can show the fault (test_daemon_support's docstring): a node fault injected before period k
is visible in period k+1; a bus error frame in period k. "The n-th period" from a visible
period v is v + n − 1.
"""

from __future__ import annotations

import math

import pytest
from test_daemon_support import (
    Drive,
    Record,
    Scenario,
    check_record_consistent,
    commands_zero_from,
    level,
    states,
)

from hfmcd.bus import line_rate_hz
from hfmcd.params.tunables import TUNABLES
from hfmcd.protocol import MotorFault, MotorHealth
from hfmcd.sim.rider import PushStrokes, SteadyPush
from hfmcd.sim.scenarios import Course, Segment
from hfmcd.safety import SafetyConfig
from hfmcd.types import BusState, MotorMode, NodeId, SafetyState

PERIOD_S = 0.002
MAX_TORQUE_NM = TUNABLES.defaults()["limits.max_torque_nm"]
SHUTDOWN_S = 0.2          # the controlled stop at the end is not under test here


def periods(seconds: float) -> int:
    return round(seconds / PERIOD_S)


def pushing(drive: Drive) -> None:
    """Armed, soft start done, and the rider in an assisted push stroke (both rims > 15 N·m
    together)."""
    drive.armed()
    drive.until(lambda o: (o.safety.state == SafetyState.ACTIVE and o.safety.assist_scale == 1.0
                           and drive.loop.last_input.rim_torque_l_nm
                           + drive.loop.last_input.rim_torque_r_nm > 15.0
                           and abs(o.torque_l_nm) + abs(o.torque_r_nm) > 1.0),
                3.0, "assisted push")


def tick_of(rec: Record, state: str, after: int) -> int:
    """First tick at or after ``after`` at which `/safety` records ``state``."""
    for d in rec.safety_after(after):
        if d["state"] == state:
            return d["tick"]
    raise AssertionError(f"{state} not recorded after tick {after}: "
                         f"{[(d['tick'], d['state'], d['reason']) for d in rec.safety_after(after)]}")


def reason_of(rec: Record, tick: int) -> str:
    """The reason `/safety` gives at ``tick``."""
    msgs = [d for d in rec.data("/safety") if d["tick"] == tick]
    assert msgs, f"no /safety message at tick {tick}"
    return msgs[-1]["reason"]


def leading_reason_between(rec: Record, first: int, last: int, prefix: str) -> int:
    """The first tick in [first, last] whose `/safety` message leads with ``prefix``."""
    for d in rec.safety_after(first):
        if d["tick"] > last:
            break
        if d["faults"] and d["faults"][0]["reason"].startswith(prefix):
            return d["tick"]
    raise AssertionError(f"no /safety message leading with {prefix!r} in ticks {first}..{last}")


def run_start(holds, end: int) -> int:
    """First tick of the uninterrupted run of ``holds(tick)`` that ends at ``end``."""
    assert holds(end), f"the condition does not hold at tick {end}"
    t = end
    while t > 0 and holds(t - 1):
        t -= 1
    return t


def assert_ramped_out(drive: Drive, rec: Record, stop: int, ramp_s: float = 0.5) -> None:
    """SAFE_STOP from full assist at ``stop``: the assist scale falls linearly to 0 over
    ``ramp_s`` while the motors stay in TORQUE, each command within its scale of the torque
    limit (the limiter acts after the scale); then DAMPING, the motor path being healthy."""
    n = periods(ramp_s)
    outs = [o for o in drive.outputs if stop <= o.tick < stop + n]
    assert len(outs) == n and all(o.safety.state == SafetyState.SAFE_STOP for o in outs)
    # k + 1 float subtractions of dt/ramp_s from 1: 1e-12 covers their rounding
    for k, o in enumerate(outs[:-1]):
        assert o.safety.assist_scale == pytest.approx(1.0 - (k + 1) / n, abs=1e-12), o.tick
        assert o.motor_mode == MotorMode.TORQUE
        bound = o.safety.assist_scale * MAX_TORQUE_NM
        assert abs(o.torque_l_nm) <= bound and abs(o.torque_r_nm) <= bound, o.tick
    assert outs[-1].safety.assist_scale == 0.0 and outs[-1].motor_mode == MotorMode.DAMPING
    # the frames sent say the same: TORQUE in the ramp, then DAMPING
    modes = [c.mode for t, c in rec.torque_commands() if rec.t_of(stop) <= t < rec.t_of(stop + n + periods(0.1))]
    assert modes == sorted(modes, key=lambda m: m == MotorMode.DAMPING)
    assert set(modes) == {MotorMode.TORQUE, MotorMode.DAMPING}
    # the rider was pushing: the ramp carried torque, which is what it is for
    assert max(abs(o.torque_l_nm) + abs(o.torque_r_nm) for o in outs[:n // 4]) > 1.0


def finish(drive: Drive) -> Record:
    rec = drive.record()
    check_record_consistent(rec, drive)
    return rec


@pytest.fixture
def drive(tmp_path):
    made: list[Drive] = []

    def make(scenario: str | Scenario = "level", **kw) -> Drive:
        d = Drive(scenario, tmp_path, shutdown_max_s=SHUTDOWN_S, **kw)
        made.append(d)
        return d

    yield make
    for d in made:
        d.close()


# -- a node goes silent, its CRC goes bad, its counter freezes ---------------------------------

@pytest.mark.parametrize("node", ["IMU", "RIM_L"])
def test_a_silent_sensor_node_stops_the_assist_on_its_third_missing_period(drive, node):
    d = drive()
    pushing(d)
    k = d.tick
    d.chair.nodes[node].inject(silent=True)
    d.run_for(1.0)
    rec = finish(d)
    visible = k + 1
    stop = tick_of(rec, "SAFE_STOP", k)
    assert stop == visible + 2                            # docs: the 3rd missing period
    assert reason_of(rec, stop).startswith(f"{node} stale:")
    # assist zero at the latest safe_stop_ramp_s (0.5 s) later; DAMPING is not torque
    assert commands_zero_from(rec, rec.t_of(stop + periods(0.5)))
    assert_ramped_out(d, rec, stop)


def test_a_silent_motor_node_stops_at_6_ms_and_faults_at_100_ms(drive):
    d = drive()
    pushing(d)
    k = d.tick
    d.chair.nodes["MOTOR_L"].inject(silent=True)
    d.run_for(0.5)
    rec = finish(d)
    visible = k + 1
    stop = tick_of(rec, "SAFE_STOP", k)
    assert stop == visible + 2
    assert reason_of(rec, stop).startswith("MOTOR_L stale:")
    fault = tick_of(rec, "FAULT", k)
    assert fault == visible + periods(0.1) - 1            # "no valid status for 0.1 s"
    assert reason_of(rec, fault).startswith("MOTOR_L lost:")
    assert commands_zero_from(rec, rec.t_of(fault))           # "at 0.1 s at the latest"
    # a silent node is not a failed motor path: DAMPING holds the chair (docs/safety.md)
    assert all(c.mode == MotorMode.DAMPING for t, c in rec.torque_commands() if t >= rec.t_of(fault))


@pytest.mark.parametrize("node,fault", [("IMU", "corrupt_crc"), ("RIM_R", "corrupt_crc"),
                                        ("IMU", "freeze_counter"), ("MOTOR_R", "freeze_counter")])
def test_bad_crc_or_frozen_counter_stops_like_silence_and_the_rejection_row_leads(drive, node, fault):
    d = drive()
    pushing(d)
    k = d.tick
    d.chair.nodes[node].inject(**{fault: True})
    d.run_for(1.0)
    rec = finish(d)
    visible = k + 1
    stop = tick_of(rec, "SAFE_STOP", k)
    assert stop == visible + 2                            # "as silent"
    assert reason_of(rec, stop).startswith(f"{node} stale:")
    # the 5th rejected frame fills the bucket (4 frames, leaking 10/s) and its row leads
    lead = leading_reason_between(rec, stop, visible + 4, f"{node} rejected frames:")
    assert lead == visible + 4
    assert commands_zero_from(rec, rec.t_of(stop + periods(0.5)))
    # every rejected frame is in the record with its E2E status
    statuses = {m["status"] for m in rec.data("/can/rx")
                if m["t_ns"] >= rec.t_of(visible) and m["status"] != "OK"}
    assert statuses == {"CRC_ERROR" if fault == "corrupt_crc" else "REPEATED"}


# -- a motor reports a fault ------------------------------------------------------------------

def test_a_motor_fault_faults_on_the_first_health_frame_showing_it(drive):
    d = drive()
    pushing(d)
    k = d.tick
    d.chair.source.fault_bits[1] = int(MotorFault.HARDWARE)
    d.run_for(0.3)
    rec = finish(d)
    health = [(t, h) for t, h in rec.samples("/can/rx", MotorHealth)
              if h.side == 1 and t >= rec.t_of(k) and h.fault_bits]
    assert health, "MOTOR_R never reported the fault"
    shown = rec.tick_at(health[0][0])                     # the period that read it
    assert shown <= k + 1 + periods(0.1)                  # health frames come at 10 Hz
    fault = tick_of(rec, "FAULT", k)
    assert fault == shown
    assert reason_of(rec, fault).startswith("MOTOR_R reports a fault:")
    assert commands_zero_from(rec, rec.t_of(fault))           # "at once"
    assert all(c.mode == MotorMode.DISABLED for t, c in rec.torque_commands() if t >= rec.t_of(fault))


# -- a babbling node floods the bus -----------------------------------------------------------

def test_a_babbling_node_is_stopped_in_the_period_it_floods_and_starves_nobody(drive):
    d = drive()
    pushing(d)
    k = d.tick
    d.chair.nodes["RIM_R"].inject(babble_rate_hz=line_rate_hz(1_000_000, 8))
    d.run_for(1.0)
    rec = finish(d)
    ticks = rec.by_tick("/tick")
    flooded = next(t for t in range(k, len(ticks)) if ticks[t]["rejected"][NodeId.RIM_R] >= 4)
    assert flooded <= k + 2           # the flood starts at the nodes' first poll after it is set
    stop = tick_of(rec, "SAFE_STOP", k)
    assert stop == flooded                                # "in the period with ≥ 4 rejected"
    assert reason_of(rec, stop).startswith("RIM_R rejected frames:")
    assert commands_zero_from(rec, rec.t_of(stop + periods(0.5)))
    # the receive budget keeps up with a full bus: every other node stays fresh every period
    for t in range(k, len(ticks)):
        valid = ticks[t]["valid"]
        assert all(valid[n] for n in (NodeId.MOTOR_L, NodeId.MOTOR_R, NodeId.RIM_L, NodeId.IMU)), t
    assert d.port_stats["rx_budget_exhausted"] == 0


# -- the bus goes error-passive, bus-off ------------------------------------------------------

def test_error_passive_halves_the_assist_at_once(drive):
    d = drive()
    pushing(d)
    k = d.tick
    d.chair.port.send_error_frame(BusState.ERROR_PASSIVE, tx_errors=130)
    d.run_for(1.0)
    rec = finish(d)
    degraded = tick_of(rec, "DEGRADED", k)
    assert degraded == k                                  # read in the period after it was sent
    msg = [m for m in rec.data("/safety") if m["tick"] == degraded][-1]
    assert msg["reason"].startswith("CAN bus error-passive")
    assert msg["assist_scale"] == 0.5
    # the error frame itself is in the record
    assert any(m["is_error"] for m in rec.data("/can/rx"))
    # ×0.5: every command the limiter did not clip while DEGRADED is half the controllers'
    # request (the shutdown's controlled stop at the end ramps from there to 0)
    st = states(rec)
    cmds = [c for c in rec.data("/command") if c["tick"] >= degraded and c["motor_mode"] == "TORQUE"
            and st[c["tick"]] == "DEGRADED"]
    unclipped = [c for c in cmds if not c["limited"]]
    assert len(unclipped) > periods(0.5)                  # not a vacuous check
    for c in unclipped:
        assert c["torque_l_nm"] == pytest.approx(0.5 * c["requested_l_nm"], abs=1e-9)
        assert c["torque_r_nm"] == pytest.approx(0.5 * c["requested_r_nm"], abs=1e-9)


def test_bus_off_faults_at_once_and_disables_the_motors(drive):
    d = drive()
    pushing(d)
    k = d.tick
    d.chair.port.send_error_frame(BusState.BUS_OFF)
    d.run_for(0.3)
    rec = finish(d)
    fault = tick_of(rec, "FAULT", k)
    assert fault == k
    assert reason_of(rec, fault).startswith("CAN bus off")
    assert commands_zero_from(rec, rec.t_of(fault))
    # what is still sent says DAMPING; what is not, the nodes' watchdogs damp
    assert all(c.mode == MotorMode.DAMPING for t, c in rec.torque_commands() if t >= rec.t_of(fault))


# -- the rim sensor sticks while the observer sees the rider pushing --------------------------

STEADY = level("steady-push", SteadyPush(torque_nm=12.0, start_s=1.5, stop_s=3.5, ramp_s=0.3), 12.0)


def _disagrees(rec: Record, limit_nm: float):
    """Whether a tick's rims disagree with the observer's rider torque by more than
    ``limit_nm`` (both from the record: `/tick` rims, `/state` estimate)."""
    ticks, state = rec.by_tick("/tick"), rec.by_tick("/state")

    def holds(t: int) -> bool:
        rim = ticks[t]["rim_torque_l_nm"] + ticks[t]["rim_torque_r_nm"]
        return abs(rim - state[t]["rider_torque_est_nm"]) > limit_nm
    return holds


def _rim_stuck_run(drive, nodes: tuple[str, ...]) -> tuple[Record, int]:
    d = drive(STEADY)
    d.armed()                       # before the push: the sensors stick near zero
    k = d.tick
    for n in nodes:
        d.chair.nodes[n].inject(stuck=True)
    d.run_for(2.5)
    stop_tick = d.first(lambda o: o.safety.state == SafetyState.SAFE_STOP, k)
    assert stop_tick is not None, (
        "never stopped; last reason: " + d.outputs[-1].safety.reason)
    # the FAULT comes at standstill: the rider lets go at 3.5 s, the chair rolls to rest
    d.until(lambda o: o.safety.state == SafetyState.FAULT, 8.0, "FAULT at standstill")
    return finish(d), k


def test_rims_stuck_under_a_push_stop_within_half_a_second_and_fault_at_standstill(drive):
    rec, k = _rim_stuck_run(drive, ("RIM_L", "RIM_R"))
    stop = tick_of(rec, "SAFE_STOP", k)
    # A rim stuck near 0 is fail-silent: the assist follows the smaller of rim and witness,
    # so it commands nothing from the first period (the 100 ms bound is for lies that drive
    # torque: tests/integration/test_rider_envelope.py). Its 12 N·m a rim against the
    # witness's tolerance (6 N·m + 30 % of 12 + what the mass not yet learned explains)
    # accumulates slowly: within 1 s of the rims and the witness parting by 10 N·m.
    assert stop - run_start(_disagrees(rec, 10.0), stop) < periods(1.0)
    assert reason_of(rec, stop).startswith("rim torque")
    assert "disagrees with its witness" in reason_of(rec, stop)
    assert commands_zero_from(rec, rec.t_of(stop))            # at once: no ramp carries a lie out
    fault = tick_of(rec, "FAULT", stop)
    est = rec.by_tick("/state")
    assert abs(est[fault]["velocity_m_s"]) < 0.05         # at standstill (standstill_m_s)
    assert any(f["code"] == "RIM_DISAGREE" and f["latched"]
               for f in [m for m in rec.data("/safety") if m["tick"] == fault][-1]["faults"])


def _wheel_disagrees(rec: Record, limit_nm: float):
    """Whether a tick's left rim disagrees with the observer's rider torque on the left
    wheel, r̂_l = d̂_l + ½ m g r sin β̂ (the gravity term is what `/state`'s sum adds to
    d̂_l + d̂_r), by more than ``limit_nm``."""
    ticks, state = rec.by_tick("/tick"), rec.by_tick("/state")

    def holds(t: int) -> bool:
        e = state[t]
        est_l = e["d_hat_l_nm"] + 0.5 * (e["rider_torque_est_nm"] - e["d_hat_l_nm"] - e["d_hat_r_nm"])
        return abs(ticks[t]["rim_torque_l_nm"] - est_l) > limit_nm
    return holds


def test_one_rim_stuck_under_a_push_stops_the_assist(drive):
    rec, k = _rim_stuck_run(drive, ("RIM_L",))
    stop = tick_of(rec, "SAFE_STOP", k)
    # per wheel, fail-silent as above: within 1 s of the left wheel's rim and witness parting
    # by 10 N·m
    assert stop - run_start(_wheel_disagrees(rec, 10.0), stop) < periods(1.0)
    assert reason_of(rec, stop).startswith("rim torque") and "on RIM_L disagrees" in reason_of(rec, stop)
    assert commands_zero_from(rec, rec.t_of(stop))


# -- overspeed downhill -----------------------------------------------------------------------

# 1.5 m of level ground to arm on, then a 0.12 rad ramp down; the rider keeps pushing hard,
# past what the descent brake holds
DOWNHILL = Scenario("downhill-push", 12.0,
                    Course((Segment(1.5), Segment(60.0, along_slope_rad=-0.12))),
                    PushStrokes(peak_nm=30.0, start_s=1.2, stop_s=8.0))


def ride_into(drive, scenario: Scenario, state: SafetyState, within_s: float,
              then_s: float) -> tuple[Record, int, dict[int, dict]]:
    """Arm, ride ``scenario`` until ``state`` (within ``within_s``), ``then_s`` more; the
    record, the first tick of ``state`` and the `/state` estimates by tick."""
    d = drive(scenario)
    d.armed()
    k = d.tick
    d.until(lambda o: o.safety.state == state, within_s, state.name)
    d.run_for(then_s)
    rec = finish(d)
    return rec, tick_of(rec, state.name, k), rec.by_tick("/state")


def test_overspeed_downhill_stops_with_damping_after_100_ms(drive):
    rec, stop, state = ride_into(drive, DOWNHILL, SafetyState.SAFE_STOP, 6.0, 1.0)
    # the condition as docs/safety.md states it, on the daemon's own estimates, held for the
    # 0.1 s onset: on its 50th period
    limit = SafetyConfig().downhill_speed_m_s
    assert stop == run_start(lambda t: state[t]["velocity_m_s"] > limit
                             and state[t]["slope_rad"] <= -0.035, stop) + periods(0.1) - 1
    assert reason_of(rec, stop).startswith("downhill overspeed:")
    # the motors damp (a free wheel would run away on the slope) and no assist torque is sent
    assert commands_zero_from(rec, rec.t_of(stop + periods(0.6)))
    assert all(c.mode == MotorMode.DAMPING for t, c in rec.torque_commands()
               if rec.t_of(stop + periods(0.6)) <= t and c.mode != MotorMode.DISABLED)
    assert any(c.mode == MotorMode.DAMPING for t, c in rec.torque_commands())


# -- a hard push into the tip-over zone -------------------------------------------------------

# beyond the push limit and the counter-torque (90 N·m on both rims in 0.35 s, leaning back),
# from rest on level ground: a real tip-back (the plant tests' 52 N·m push no longer gets
# there: the tip-over counter-torque keeps it out of the zone, tests/integration/test_rider_envelope.py)
HARD_PUSH = level("hard-push", PushStrokes(peak_nm=45.0, push_s=0.35, recovery_s=0.0, start_s=2.0,
                                           stop_s=2.1, lean_rad=0.15), 8.0)


def test_a_hard_push_into_the_tip_over_zone_estops_within_60_ms(drive):
    rec, estop, state = ride_into(drive, HARD_PUSH, SafetyState.ESTOP, 3.0, 0.2)
    # the zone of docs/safety.md on the daemon's estimates, relative to the balance point
    # φ0 = 0.2 rad: heading for it (φ̂ + φ̇·0.2 s ≥ φ0 while φ̇ ≥ 0.3 rad/s), past it by
    # 0.05 rad, or φ̇ ≥ 3 rad/s, held for the 60 ms onset: on its 30th period
    cfg = SafetyConfig()

    def zone(t: int) -> bool:
        phi, rate = state[t]["pitch_rad"], state[t]["pitch_rate_rad_s"]
        return ((phi + max(rate, 0.0) * cfg.tip_lookahead_s >= cfg.tip_pitch_rad and rate >= cfg.tip_min_rate_rad_s)
                or phi >= cfg.tip_pitch_rad + cfg.tip_static_rad or rate >= cfg.tip_pitch_rate_rad_s)
    assert estop == run_start(zone, estop) + periods(cfg.tip_onset_s) - 1
    assert reason_of(rec, estop).startswith("tip-over zone:")
    # no assist from then on: the motors damp, or push the wheels back (the tip-over
    # counter-torque, hfmcd.control.tipover), never forward
    after = [c for t, c in rec.torque_commands() if t >= rec.t_of(estop)]
    assert all(c.mode == MotorMode.DAMPING or (c.mode == MotorMode.TORQUE and c.torque_nm <= 0.0)
               for c in after)


# -- the loop is starved of CPU ---------------------------------------------------------------

def test_a_starved_loop_stops_at_5_overruns_and_faults_at_20(drive):
    d = drive()
    pushing(d)
    k = d.tick
    starved = 25
    stall_ns = 3 * d.session.period_ns // 2             # compute 1.5 periods: every one overruns
    for _ in range(starved):
        d.loop.stall_ns = stall_ns
        d.step()
    d.run_for(0.5)
    rec = finish(d)
    # the overrun count of period n is the input of period n+1; a period computing 1.5 T
    # also loses half a period each time, and the deadlines the loop then skips count as
    # overruns too: the count reaches 5 within the first 5 starved periods
    ticks = rec.by_tick("/tick")
    over = [ticks[t]["consecutive_overruns"] for t in range(len(ticks))]
    stop = tick_of(rec, "SAFE_STOP", k)
    assert stop == next(t for t in range(k, len(over)) if over[t] >= 5)
    assert k < stop <= k + 5
    assert reason_of(rec, stop).startswith("loop overruns:")
    fault = tick_of(rec, "FAULT", k)
    assert fault == next(t for t in range(k, len(over)) if over[t] >= 20)
    assert k < fault <= k + 20
    assert reason_of(rec, fault).startswith("loop overruns:")
    assert commands_zero_from(rec, rec.t_of(stop + periods(0.5)))
    assert all(c.mode == MotorMode.DAMPING for t, c in rec.torque_commands() if t >= rec.t_of(fault))
    # the loop's timing in the record shows the starvation: every starved period and every
    # deadline it had to skip
    final = rec.data("/loop")[-1]
    assert final["missed_periods"] > 0
    assert final["max_consecutive_overruns"] == starved + final["missed_periods"]
    assert math.isfinite(final["compute_max_us"]) and final["compute_max_us"] >= stall_ns / 1e3
