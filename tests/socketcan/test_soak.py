"""Fault soak on the kernel's CAN stack: ``hfmcd run`` and ``hfmcd sim`` as two processes on
vcan0, a record and a control socket in /dev/shm, while can-utils and the test do to the bus
what a bad day on a chair does (docs/soak.md):

1. ``cangen`` floods random identifiers, lengths and payloads (2000 frames);
2. ``cangen`` babbles on RimTorque_R at 500 Hz with random payloads;
3. ``cansend`` single frames with a bad CRC (MotorStatus_R) and a replayed (stale) alive
   counter (MotorStatus_L), then a burst of each (``cangen`` with the fixed payload);
4. the IMU drops out and comes back (``hfmcd sim --fault-file``), then MOTOR_L does;
5. ``ip link set vcan0 down``, 1 s, ``up``;

then SIGTERM. Per phase: the /safety record shows the documented reason (docs/safety.md),
the control socket's status agrees, both processes are alive; at the end both exit 0 and the
MCAP record, read back with the ``mcap`` library alone, is complete and consistent period
by period (torque bounds below).

The chair stands still the whole time (``--hold 600``: longer than the run; 600 s is its maximum): every stop can then
run to standstill and the daemon re-arms between phases, so each phase starts from ACTIVE.
Timing is relaxed as in test_two_processes.py (the emulated VM computes 8-26 ms of a 20 ms
period); the faults themselves are far beyond those margins. Every wait only bounds a
failing run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from daemon_tools import CAN_ERR_FLAG, START_DEADLINE_S, Capture, Process, hfmcd, scratch
from vcan_tools import VCAN, calibrated, cansend, e2e_crc

pytestmark = [pytest.mark.socketcan, pytest.mark.vcan_daemon]

RATE_HZ = 50
STALE = 4
CONFIG = f"""\
loop: {{rate_hz: {RATE_HZ}, overrun_fraction: 1.0}}
observer: {{dob_cutoff_rad_s: 20}}
onehand: {{derivative_time_constant_s: 0.04}}
safety: {{overrun_stop_count: 25, overrun_fault_count: 100, stale_periods: {STALE}}}
realtime: {{sched_fifo_priority: 50, cpu: 0}}
"""
MAX_TORQUE_NM = 30.0     # limits.max_torque_nm (default): no command may exceed it, ever
SAFE_STOP_RAMP_S = 0.5   # safety.safe_stop_ramp_s (default)
PHASE_S = 60.0           # bound on one phase's wait (a re-arm takes ~3 s on the host)
IDS = {"SYNC": 0x080, "MotorStatus_L": 0x180, "MotorStatus_R": 0x181, "RimTorque_L": 0x190,
       "RimTorque_R": 0x191, "IMU_Data": 0x1A0, "MotorHealth_L": 0x300, "MotorHealth_R": 0x301}
LENGTH = {0x180: 7, 0x181: 7, 0x190: 5, 0x191: 5, 0x1A0: 8, 0x300: 7, 0x301: 7}   # dbc/hfmc.dbc
RX_IDS = set(LENGTH)     # what the daemon receives (its kernel filter)
NODE_INDEX = {"MOTOR_L": 0, "MOTOR_R": 1, "RIM_L": 2, "RIM_R": 3, "IMU": 4}   # hfmcd.types.NodeId


START_S = 400.0          # both processes' imports at once: 25 s each in a quiet VM, minutes on a loaded host


class Daemon:
    """The daemon's control socket (hfmcd.ipc.client), for waits and the reset."""

    def __init__(self, path: Path, proc: Process, sim: Process) -> None:
        from hfmcd.ipc.client import ControlClient
        self._client = ControlClient
        self.path = path
        self.proc = proc
        self.sim = sim

    def request(self, cmd: str) -> dict:
        with self._client(str(self.path), timeout_s=30.0) as c:
            return c.request(cmd)

    def status(self) -> dict:
        return self.request("status")

    def wait(self, what: str, ok: Callable[[dict], bool], timeout_s: float = PHASE_S) -> dict:
        end = time.monotonic() + timeout_s
        last: dict = {}
        while time.monotonic() < end:
            for p in (self.proc, self.sim):
                if p.proc.poll() is not None:
                    raise AssertionError(f"{p.name} exited ({p.proc.returncode}) waiting for {what}:\n"
                                         f"{self.proc.output()}{self.sim.output()}")
            try:
                last = self.status()
            except (ConnectionError, FileNotFoundError, TimeoutError):
                time.sleep(0.5)
                continue
            if ok(last):
                return last
            time.sleep(0.2)
        raise AssertionError(f"{what}: not within {timeout_s} s; last status {json.dumps(last)[:3000]}\n"
                             f"{self.proc.output()}{self.sim.output()}")

    def active(self, why: str) -> int:
        return self.wait(f"ACTIVE ({why})", lambda s: s["state"] == "ACTIVE")["tick"]


def state_is(*states: str) -> Callable[[dict], bool]:
    return lambda s: s["state"] in states


def frame(can_id: int, data: bytes) -> str:
    return f"{can_id:03X}#{data.hex().upper()}"


def cangen(*args: str) -> None:
    subprocess.run(["cangen", VCAN, *args], check=True, timeout=START_DEADLINE_S)


def write_faults(path: Path, lines: list[str]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(f"{x}\n" for x in lines))
    os.replace(tmp, path)


def last_frame(capture: Capture, can_id: int) -> bytes:
    return [d for _, i, d in capture.frames() if i == can_id][-1]


def read_record(path: Path) -> tuple[dict, dict[str, list[tuple[int, dict]]]]:
    """The record through the mcap library alone: its summary statistics and every message
    decoded from JSON, by topic, in log-time order."""
    from mcap.reader import make_reader
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None, "no summary section"
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        f.seek(0)
        out: dict[str, list[tuple[int, dict]]] = {}
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    return counts, out


def test_fault_soak_on_vcan(tmp_path):
    config = tmp_path / "soak.yaml"
    config.write_text(calibrated(CONFIG))
    phases: dict[str, tuple[int, int]] = {}     # name -> (status tick before, after)

    with scratch(tmp_path) as work:
        faults = work / "faults"
        records = work / "records"
        capture = Capture(work)
        procs: list[Process] = [capture]
        try:
            capture.wait_ready()
            sim = Process("sim", ["chrt", "-f", "40", "taskset", "-c", "1", *hfmcd(
                "sim", "--scenario", "standstill", "--interface", "socketcan", "--channel", VCAN,
                "--rate", str(RATE_HZ), "--hold", "600", "--fault-file", str(faults))], work)
            procs.append(sim)
            proc = Process("daemon", hfmcd(
                "run", "--interface", "socketcan", "--channel", VCAN, "--config", str(config),
                "--record-dir", str(records), "--socket", str(work / "control.sock"),
                "--mode", "conventional", "-v"), work)
            procs.append(proc)
            d = Daemon(work / "control.sock", proc, sim)
            t0 = d.wait("the daemon armed", state_is("ACTIVE"), START_S)["tick"]

            # 1. random flood: identifiers the daemon does not receive never reach it (kernel
            # filter); the few on its identifiers are rejected and counted
            cangen("-g", "1", "-I", "r", "-L", "r", "-D", "r", "-n", "2000")
            phases["flood"] = (t0, d.status()["tick"])
            t = d.active("after the random flood")

            # 2. RIM_R babbling: rejected frames stop the assist, the other nodes stay fresh
            cangen("-g", "2", "-I", "191", "-L", "5", "-D", "r", "-n", "400")
            d.wait("RIM_R rejected frames", lambda s: s["state"] != "ACTIVE")
            phases["babble"] = (t, d.status()["tick"])
            t = d.active("after the babbling")

            # 3. a single bad CRC and a single replayed counter are counted and tolerated
            # (the bucket leaks 10 frames/s); a burst of either stops the assist
            good = last_frame(capture, IDS["MotorStatus_R"])
            bad_crc = bytes([good[0] ^ 0x01]) + good[1:]
            assert e2e_crc(IDS["MotorStatus_R"], bad_crc) != bad_crc[0]
            cansend(frame(IDS["MotorStatus_R"], bad_crc))
            single_replay = last_frame(capture, IDS["MotorStatus_L"])
            cansend(frame(IDS["MotorStatus_L"], single_replay))
            time.sleep(1.0)
            s = d.status()
            assert s["state"] == "ACTIVE", s
            phases["single"] = (t, s["tick"])
            t = s["tick"]
            cangen("-g", "5", "-I", "181", "-L", "7", "-D", bad_crc.hex(), "-n", "12")
            d.wait("MOTOR_R rejected frames", lambda s: s["state"] != "ACTIVE")
            phases["crc_burst"] = (t, d.status()["tick"])
            t = d.active("after the bad-CRC burst")
            replay = last_frame(capture, IDS["MotorStatus_L"])
            cangen("-g", "5", "-I", "180", "-L", "7", "-D", replay.hex(), "-n", "12")
            d.wait("MOTOR_L rejected frames", lambda s: s["state"] != "ACTIVE")
            phases["replay_burst"] = (t, d.status()["tick"])
            t = d.active("after the replay burst")

            # 4. the IMU drops out and comes back: a stop, then a fresh start by itself
            write_faults(faults, ["IMU:silent"])
            d.wait("IMU stale", lambda s: s["state"] != "ACTIVE")
            time.sleep(1.0)
            write_faults(faults, [])
            phases["imu_dropout"] = (t, d.status()["tick"])
            t = d.active("after the IMU came back")
            # MOTOR_L drops out: lost after 0.1 s, a latched FAULT that outlives its return
            write_faults(faults, ["MOTOR_L:silent"])
            d.wait("MOTOR_L lost", state_is("FAULT"))
            write_faults(faults, [])
            d.wait("MOTOR_L fresh again", lambda s: s["nodes"]["MOTOR_L"]["fresh"])
            time.sleep(1.0)
            assert d.status()["state"] == "FAULT", "a lost motor's FAULT must latch"
            d.request("reset")
            phases["motor_dropout"] = (t, d.status()["tick"])
            t = d.active("after the reset")

            # 5. the link down and up: every node lost (FAULT), the motors' watchdogs latch;
            # after the link is back, a reset clears the motors (CLEAR_FAULT) and it re-arms.
            # candump would end on the link's loss: its part of the soak is over.
            capture.stop(signal.SIGTERM)
            subprocess.run(["ip", "link", "set", VCAN, "down"], check=True)
            time.sleep(1.0)
            down = d.status()
            subprocess.run(["ip", "link", "set", VCAN, "up"], check=True)
            assert down["state"] == "FAULT", down
            d.wait("every node fresh after the link came back",
                   lambda s: all(n["fresh"] for n in s["nodes"].values()))
            time.sleep(0.5)
            d.request("reset")
            phases["link_down"] = (t, d.status()["tick"])
            d.active("after the link came back and the reset")

            assert sim.proc.poll() is None, sim.output()
            assert proc.stop(signal.SIGTERM) == 0, proc.output()
            assert sim.stop(signal.SIGINT) == 0, sim.output()
        finally:
            subprocess.run(["ip", "link", "set", VCAN, "up"], check=False)
            for p in procs:
                p.kill()
        flood = [(i, dt) for _, i, dt in capture.frames()]
        (path,) = records.glob("*.mcap")
        counts, rec = read_record(path)
        daemon_out = proc.out_path.read_text()

    # -- the record is complete: every period has /tick, /state and /command --------------
    ticks = [m["tick"] for _, m in rec["/tick"]]
    n = len(ticks)
    assert ticks == list(range(n)), "periods missing from /tick"
    assert [m["tick"] for _, m in rec["/command"]] == ticks, "/command does not match /tick"
    assert counts["/tick"] == counts["/command"] == counts["/state"] == n
    assert {"/safety", "/loop", "/can/rx", "/can/tx"} <= set(counts)

    # the state of every period (/safety holds the changes)
    changes = {m["tick"]: m for _, m in rec["/safety"]}
    state, current = [], changes[0]
    for k in ticks:
        current = changes.get(k, current)
        state.append(current)
    transitions = [(m["tick"], m["state"], m["reason"]) for _, m in rec["/safety"] if m["transition"]]

    def first(phase: str, want_state: str, reason: str) -> tuple[int, str, str]:
        lo, hi = phases[phase]
        got = [x for x in transitions if lo <= x[0] <= hi and x[1] == want_state]
        assert got, f"{phase}: no {want_state} in ticks {lo}..{hi}: {transitions}"
        assert reason in got[0][2], f"{phase}: {got[0]} is not {reason!r}"
        return got[0]

    # -- each fault detected, with its reason ----------------------------------------------
    rx = rec["/can/rx"]
    tick_t = [t for t, _ in rec["/tick"]]

    def copies(can_id: int, data: bytes, phase: str | None = None) -> list[str]:
        """E2E statuses of the frames (id, data) the daemon received, in a phase's periods.
        (A good frame recurs: at rest a motor's status repeats its bytes every 256 periods.)"""
        lo, hi = (0, len(tick_t) - 1) if phase is None else phases[phase]
        t_lo, t_hi = tick_t[lo], tick_t[min(hi + 1, len(tick_t) - 1)]
        return [m["status"] for t, m in rx if t_lo <= t <= t_hi
                and m["arbitration_id"] == can_id and m["data"] == data.hex()]

    # 1. every random frame that hit one of the daemon's identifiers with a wrong length or
    # a CRC that does not check (computed here, not by hfmcd) reached the daemon and was
    # rejected; none of them stopped it (a few frames in 2 s: the bucket leaks 10/s)
    hits = [(i, dt) for i, dt in flood if i in RX_IDS and not i & CAN_ERR_FLAG
            and (len(dt) != LENGTH[i] or e2e_crc(i, dt) != dt[0])]
    lo, hi = phases["flood"]
    assert not [x for x in transitions if lo < x[0] <= hi and x[1] != "ACTIVE"
                and "rejected frames" not in x[2]], transitions
    assert hits, "the flood never hit one of the daemon's identifiers"
    for i, dt in hits:
        statuses = copies(i, dt)     # a frame whose CRC fails is never OK, in any phase
        assert statuses and "OK" not in statuses, (hex(i), dt.hex(), statuses)
    # 2.-3. the babbler and both bursts: stopped by the node's rejection bucket
    first("babble", "SAFE_STOP", "RIM_R rejected frames")
    first("crc_burst", "SAFE_STOP", "MOTOR_R rejected frames")
    first("replay_burst", "SAFE_STOP", "MOTOR_L rejected frames")
    lo, hi = phases["babble"]
    # the babbler's frames crowd nobody out: no other node goes stale while it floods
    run = [0] * 5
    for k in range(lo, hi + 1):
        run = [0 if v else c + 1 for v, c in zip(rec["/tick"][k][1]["valid"], run)]
        assert max(c for j, c in enumerate(run) if j != NODE_INDEX["RIM_R"]) < STALE, (k, run)
    # the single frames were rejected with the right E2E status, and tolerated
    assert copies(IDS["MotorStatus_R"], bad_crc, "single") == ["CRC_ERROR"]
    replayed = [x for x in copies(IDS["MotorStatus_L"], single_replay, "single") if x != "OK"]
    assert len(replayed) == 1 and set(replayed) <= {"REPEATED", "WRONG_SEQUENCE"}, replayed
    burst = [x for x in copies(IDS["MotorStatus_L"], replay, "replay_burst") if x != "OK"]
    assert len(burst) == 12 and set(burst) <= {"REPEATED", "WRONG_SEQUENCE"}, burst
    assert copies(IDS["MotorStatus_R"], bad_crc, "crc_burst") == ["CRC_ERROR"] * 12
    lo, hi = phases["single"]
    assert not [x for x in transitions if lo < x[0] <= hi], transitions
    assert sum(m["rejected"][NODE_INDEX["MOTOR_R"]] for _, m in rec["/tick"][lo:hi + 1]) >= 1
    # 4. the dropouts
    first("imu_dropout", "SAFE_STOP", "IMU stale")
    first("motor_dropout", "SAFE_STOP", "MOTOR_L stale")
    first("motor_dropout", "FAULT", "MOTOR_L lost")
    # 5. the link
    first("link_down", "FAULT", " lost")
    first("link_down", "STANDBY", "")

    # -- torque: zero or limited whenever it had to be, in every period --------------------
    stop_entry: int | None = None
    since_valid = [0] * 5
    for k, (_, cmd) in enumerate(rec["/command"]):
        s = state[k]["state"]
        tau = max(abs(cmd["torque_l_nm"]), abs(cmd["torque_r_nm"]))
        assert tau <= MAX_TORQUE_NM + 1e-9, (k, cmd)                     # the hard limit
        valid = rec["/tick"][k][1]["valid"]
        since_valid = [0 if v else c + 1 for v, c in zip(valid, since_valid)]
        if max(since_valid) >= STALE:
            # a node stale: never assisting (conventional mode: every node's stale row is a stop)
            assert s not in ("ACTIVE", "DEGRADED"), (k, s, valid)
        if s in ("STANDBY", "FAULT", "ESTOP"):
            # no torque: the motors damp (DISABLED only for a failed motor path or mode OFF)
            assert tau == 0.0 and cmd["motor_mode"] in ("DAMPING", "DISABLED", "CLEAR_FAULT"), (k, s, cmd)
        if s == "SAFE_STOP":
            # the assist ramps out at 1/safe_stop_ramp_s per second from the stop's first
            # period: |τ| <= scale·|request| (request: the controllers' sum before scale and
            # limits), the scale bound taken one period late (whether the first stopped period
            # already took a step), so zero from ramp + 1 periods on
            if stop_entry is None:
                stop_entry = k
            scale = max(0.0, 1.0 - (k - stop_entry - 1) / (SAFE_STOP_RAMP_S * RATE_HZ))
            request = max(abs(cmd["requested_l_nm"]), abs(cmd["requested_r_nm"]))
            assert tau <= min(scale, 1.0) * request + 1e-9, (k, stop_entry, cmd)   # 1e-9: float rounding
            assert cmd["motor_mode"] == "DAMPING", (k, cmd)
        else:
            stop_entry = None
    assert "record:" in daemon_out and "0 dropped" in daemon_out, daemon_out
