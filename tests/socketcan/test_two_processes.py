"""The daemon and the simulated chair as two processes on vcan, as on the chair:

    hfmcd sim --scenario level --interface socketcan --channel vcan0 --rate 50 --hold 3
    hfmcd run --interface socketcan --channel vcan0 --config <50 Hz> --duration 10 \
              --mode conventional --no-record

with ``candump -L vcan0`` capturing the bus beside them: everything is checked on the
capture (the record is the integration tests' business; the writer process would only take
CPU from the two processes in a small VM). The daemon must arm, assist the
rider's strokes and never let a motor's command watchdog latch (at start-up above all);
the capture must decode cleanly with cantools, every E2E-protected frame's CRC must check
with hfmcd.protocol's CRC, and every alive counter must step by one (vcan loses nothing).

50 Hz, not 500: in the emulated VM Python computes about ten times slower than on the host
(DESIGN.md section 9: this tier tests function, not timing). The blocks refuse poles with
|p|·dt > 0.5, so the config slows the two that 50 Hz would break.
"""

from __future__ import annotations

import signal
from pathlib import Path

import cantools
import pytest
from daemon_tools import CAN_ERR_FLAG, Capture, Process, hfmcd, scratch
from vcan_tools import DBC, VCAN, calibrated

from hfmcd.protocol import Codec, MotorHealth, TorqueCommand, e2e_crc
from hfmcd.types import MotorMode, MotorState, SafetyState

pytestmark = pytest.mark.socketcan

RATE_HZ = 50
RUN_S = 10.0         # the hold (3 s), then the level scenario's first 7 s: assisted strokes
# The real-time setup a chair would have: the loop SCHED_FIFO on CPU 0, the simulated
# chair (standing in for the nodes' own processors, which never wait for anyone) SCHED_FIFO
# on CPU 1, so that neither is preempted by the other or by candump in the VM's two CPUs.
# Timing relaxed to what the VM holds: measured there, the daemon computes 8-26 ms of a
# 20 ms period and the chair answers a SYNC after 4-9 ms (p50; p99 up to 25 ms) depending
# on the host's load (Python ~15x slower than on the host), so a wake-up counts as late only after a whole period, the loop-overrun
# interlocks stop at 0.5 s and fault at 2 s of consecutive overruns instead of 0.1 / 0.4 s,
# and a node is stale after 4 periods without an answer (80 ms; it must stay under the
# motor-lost time, 100 ms) instead of 3.
# The simulated motors keep their 100 ms watchdog: that it never latches, at start-up above
# all, is what this test is for. Otherwise this tier tests function (DESIGN.md section 9):
# default timing is the integration tests' business, on the host.
CONFIG = f"""\
loop: {{rate_hz: {RATE_HZ}, overrun_fraction: 1.0}}
observer: {{dob_cutoff_rad_s: 20}}
onehand: {{derivative_time_constant_s: 0.04}}
safety: {{overrun_stop_count: 25, overrun_fault_count: 100, stale_periods: 4}}
realtime: {{sched_fifo_priority: 50, cpu: 0}}
"""
WATCHDOG_S = 0.1
# The level rider pushes from 1 s of chair time on, and the daemon arms only after 1 s of
# every node fresh with the chair at rest: a disturbed first second in the VM (a few late
# answers) and the chair is rolling before the daemon armed, which then never arms. So the
# chair stands still for the first 3 s of SYNCs, then the scenario starts.
HOLD_S = 3.0


def run_both(work: Path, config: Path, health_ids: set[int]) -> tuple[Process, Process, Capture]:
    """candump, then the chair, then the daemon for RUN_S; returns them all finished."""
    capture = Capture(work)
    procs: list[Process] = [capture]
    try:
        capture.wait_ready()
        # the chair first: its plant only moves on a SYNC, so it may wait for the daemon;
        # the daemon then starts against nodes that are there (health frames at 10 Hz)
        sim = Process("sim", ["chrt", "-f", "40", "taskset", "-c", "1", *hfmcd("sim", "--scenario", "level", "--interface",
                                                            "socketcan", "--channel", VCAN, "--rate",
                                                            str(RATE_HZ), "--watchdog", str(WATCHDOG_S),
                                                            "--hold", str(HOLD_S))],
                      work)
        procs.append(sim)
        capture.wait_for("the simulated motors' health frames",
                         lambda fs: health_ids <= {i for _, i, _ in fs}, [sim])
        daemon = Process("daemon", hfmcd("run", "--interface", "socketcan", "--channel", VCAN,
                                         "--config", str(config), "--duration", str(RUN_S),
                                         "--mode", "conventional", "--no-record", "-v"), work)
        procs.append(daemon)
        rc = daemon.wait(timeout_s=240.0)
        assert rc == 0, daemon.output()
        assert sim.stop(signal.SIGINT) == 0, sim.output()
        capture.stop(signal.SIGTERM)
    finally:
        for p in procs:
            p.kill()
    return daemon, sim, capture


@pytest.mark.vcan_daemon
def test_daemon_and_simulated_chair_as_two_processes_on_vcan(tmp_path):
    db = cantools.database.load_file(DBC, strict=True)

    def ids(*names: str) -> set[int]:
        return {db.get_message_by_name(n).frame_id for n in names}
    health_ids = ids("MotorHealth_L", "MotorHealth_R")
    command_ids = ids("TorqueCmd_L", "TorqueCmd_R")
    (status_id,) = ids("DaemonStatus")
    (sync_id,) = ids("SYNC")
    config = tmp_path / "hfmcd-50hz.yaml"
    config.write_text(calibrated(CONFIG))

    with scratch(tmp_path) as work:
        daemon, sim, capture = run_both(work, config, health_ids)
        summary = daemon.out_path.read_text() + sim.out_path.read_text()
        frames = capture.frames()

    # -- the capture decodes cleanly -------------------------------------------------------
    assert not [f for f in frames if f[1] & CAN_ERR_FLAG], "error frames on the bus"
    assert {i for _, i, _ in frames} <= {m.frame_id for m in db.messages}, "identifiers outside the protocol"
    counters: dict[int, int] = {}
    syncs = 0
    for _, can_id, data in frames:
        msg = db.get_message_by_frame_id(can_id)
        values = msg.decode(data, decode_choices=False, scaling=True)   # raises on a bad frame
        if can_id == sync_id:
            syncs += 1
            continue
        crc = next(s for s in msg.signals if s.name.endswith("_CRC"))
        assert crc.start == 0 and crc.length == 8                      # byte 0 in this DBC
        data_id = msg.dbc.attributes["E2E_DataID"].value
        assert data[0] == e2e_crc(data_id, data[1:]), f"{msg.name}: CRC does not check"
        counter = values[f"{msg.name}_Counter"]
        if can_id in counters:
            assert counter == (counters[can_id] + 1) % 16, f"{msg.name}: alive counter skipped"
        counters[can_id] = counter
    # the daemon ran RUN_S at RATE_HZ, then its controlled stop (at most 5 s)
    assert RUN_S * RATE_HZ <= syncs <= (RUN_S + 5.0) * RATE_HZ + 1

    # -- no motor watchdog latched while the daemon ran, at start-up or later -------------
    # (after its last commands the daemon sends nothing more: then the watchdogs latch,
    # as they should, so only the health frames before the last command count)
    codec = Codec.load()
    last_command = max(t for t, i, _ in frames if i in command_ids)
    health = [codec.decode_unchecked(i, d, check_crc=True) for t, i, d in frames
              if i in health_ids and t < last_command]
    assert health and all(isinstance(h, MotorHealth) for h in health)
    assert not [h for h in health if h.state in (MotorState.TIMEOUT_LATCHED, MotorState.FAULT)], \
        f"a motor latched:\n{summary}"

    # -- the daemon armed and assisted: its status and commands as candump saw them --------
    status = [codec.decode_unchecked(i, d, check_crc=True) for _, i, d in frames if i == status_id]
    states = [d.state for d in status]
    assert SafetyState.ACTIVE in states, summary
    assert not {SafetyState.FAULT, SafetyState.ESTOP} & set(states), summary
    commands = [codec.decode_unchecked(i, d, check_crc=True) for _, i, d in frames if i in command_ids]
    assert all(isinstance(c, TorqueCommand) for c in commands)
    assert any(c.mode == MotorMode.TORQUE and c.torque_nm > 1.0 for c in commands), summary
    # the last commands: DAMPING, the nodes hold the chair (docs/safety.md, "Reactions")
    assert [c.mode for c in commands[-2:]] == [MotorMode.DAMPING] * 2
    assert {int(c.side) for c in commands[-2:]} == {0, 1}
