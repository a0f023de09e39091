"""`hfmcd play` of a candump log into a daemon running on vcan: the daemon, fed the
recorded chair through the kernel's CAN stack, arms and assists, and the offline replay of
its own record makes the same safety decisions, bit for bit (docs/replay.md).

The chair's frames come from a simulated run at 50 Hz (virtual bus, in this process),
written as a candump log of the whole bus (the nodes' frames and the daemon's SYNCs); the
daemon is ``hfmcd run`` on vcan0 in a process of its own; the playback (``hfmcd play
--sync``'s code, here in the test's process) answers each of the daemon's SYNCs with the
recorded answers to a SYNC of the same cycle, as the nodes would, so the test holds in the
emulated VM too (it runs in `.ci/run`'s VM tier; not marked vcan_daemon). Timed playback cannot do
this in the VM: Python there runs several times slower (DESIGN.md section 9), the daemon
overruns its 20 ms periods now and then, skips the missed deadlines, and a chair played by
the clock is out of step for good after the first (measured: 4 of 651 periods with every
node valid). Generous bounds on the waits only bound a failing test.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from vcan_tools import VCAN, calibrated

from hfmcd.params.store import load_config_text
from hfmcd.params.tunables import TUNABLES
from hfmcd.protocol import Codec, Sync
from hfmcd.record import open_record
from hfmcd.replay import run_replay
from hfmcd.replay.playback import LogFrames, PlayStats, bus_sender, play_synced
from hfmcd.runtime.daemon import DaemonOptions, Session
from hfmcd.sim.rider import PushStrokes
from hfmcd.sim.scenarios import Course, Scenario, Segment
from hfmcd.types import AssistMode

pytestmark = pytest.mark.socketcan

# 50 Hz with the VM's timing margins of test_two_processes.py (a late wake-up counts only
# after a whole period; a node stale after 4 periods); the daemon SCHED_FIFO on CPU 0, the
# playback (this process) SCHED_FIFO on CPU 1 while it plays, as the nodes' own processors
# would never wait for anyone. Measured in the VM without them: 129 of 651 periods had every
# node valid.
CONFIG = """\
loop:
  rate_hz: 50
  overrun_fraction: 1.0
observer:
  dob_cutoff_rad_s: 20
onehand:
  derivative_time_constant_s: 0.04
safety:
  stale_periods: 4
  overrun_stop_count: 25
  overrun_fault_count: 100
realtime:
  sched_fifo_priority: 50
  cpu: 0
"""
PLAY_S = 10.0            # the recorded chair: still until 2.5 s (the daemon arms), then strokes
DAEMON_S = 13.0          # the daemon's run, from its first period: the playback and a margin
START_DEADLINE_S = 600.0  # the daemon's imports take about 100 s in the VM
ROOT = Path(__file__).resolve().parents[2]


def _chair_log(tmp: Path) -> Path:
    """The simulated bus at 50 Hz (frames received and sent), as a candump log of vcan0."""
    params = load_config_text(calibrated(CONFIG), TUNABLES)
    scen = Scenario("play-level", PLAY_S, Course((Segment(100.0),)),
                    PushStrokes(peak_nm=14.0, start_s=2.5, stop_s=8.0), seed=3)
    session = Session(DaemonOptions(params=params, record_dir=str(tmp / "source"), sim_scenario=scen,
                                    mode=AssistMode.CONVENTIONAL, shutdown_max_s=0.2))
    try:
        session.run()
    finally:
        summary = session.close()
    log = tmp / "chair.log"
    with open_record(summary.record_path) as r, can.Logger(str(log)) as w:
        for m in r.messages(["/can/rx", "/can/tx"]):
            d = m.data
            w.on_message_received(can.Message(timestamp=m.t_ns * 1e-9, arbitration_id=d["arbitration_id"],
                                              data=bytes.fromhex(d["data"]), is_extended_id=False,
                                              channel=VCAN))
    return log


@contextlib.contextmanager
def _realtime_here(priority: int = 40, cpu: int = 1) -> Iterator[None]:
    """This process SCHED_FIFO on ``cpu`` while the block runs, where it is allowed (root in
    the VM); elsewhere it runs as it is."""
    try:
        old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
        old_cpus = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {cpu} & os.sched_getaffinity(0) or old_cpus)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        yield
        return
    try:
        yield
    finally:
        os.sched_setscheduler(0, old_policy, old_param)
        os.sched_setaffinity(0, old_cpus)


def _wait_for_sync(bus: can.BusABC, sync_id: int, daemon: subprocess.Popen) -> None:
    end = time.monotonic() + START_DEADLINE_S
    while time.monotonic() < end:
        if daemon.poll() is not None:
            raise AssertionError(f"hfmcd run ended before its first SYNC: {daemon.communicate()[1][-2000:]}")
        m = bus.recv(1.0)
        if m is not None and m.arbitration_id == sync_id:
            return
    raise AssertionError(f"no SYNC from hfmcd run within {START_DEADLINE_S} s")


def test_playback_into_a_daemon_on_vcan_replays_to_the_same_safety_decisions(tmp_path):
    log = _chair_log(tmp_path)
    cfg = tmp_path / "hfmcd.yaml"
    cfg.write_text(calibrated(CONFIG))
    records = tmp_path / "records"
    codec = Codec.load()
    sync_id = codec.encode(Sync(0)).arbitration_id
    listen = can.Bus(interface="socketcan", channel=VCAN, can_filters=[{"can_id": sync_id, "can_mask": 0x7FF}])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))
    daemon = subprocess.Popen(
        [sys.executable, "-m", "hfmcd.cli.main", "run", "--config", str(cfg), "--interface", "socketcan",
         "--channel", VCAN, "--record-dir", str(records), "--duration", str(DAEMON_S),
         "--mode", "conventional", "--socket", str(tmp_path / "control.sock")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        stats = PlayStats()
        frames = LogFrames(log, stats=stats)
        try:
            periods = list(frames.periods())        # parsed before the daemon's first SYNC
            _wait_for_sync(listen, sync_id, daemon)
            with _realtime_here():
                play_synced(periods, listen, bus_sender(listen), stats, sync_id=sync_id,
                            codec=frames.codec, first_sync_s=START_DEADLINE_S, sync_gap_s=5.0)
        finally:
            listen.shutdown()
            frames.close()
        out, err = daemon.communicate(timeout=START_DEADLINE_S)
    finally:
        if daemon.poll() is None:
            daemon.kill()
            daemon.communicate()
    assert daemon.returncode == 0, err[-2000:]
    assert stats.periods > 0.9 * PLAY_S * 50 and stats.dropped == 0, stats.text()
    (path,) = records.glob("*.mcap")

    # the daemon really was fed the chair: its nodes answered and it armed
    with open_record(path) as r:
        ticks = [m.data for m in r.messages(["/tick"])]
        recorded = [(m.data["tick"], m.data["state"], m.data["reason"])
                    for m in r.messages(["/safety"]) if m.data["transition"]]
    fed = sum(all(t["valid"]) for t in ticks)
    assert fed > 0.5 * PLAY_S * 50, f"only {fed} of {len(ticks)} periods had every node valid"
    assert "ACTIVE" in {s for _, s, _ in recorded}, recorded

    res = run_replay(path, check=True)
    assert res.ok, res.text()
    assert res.replayed.transitions == recorded
