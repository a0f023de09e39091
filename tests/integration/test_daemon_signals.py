"""SIGTERM and SIGINT to `hfmcd run --sim` (a real subprocess): the assist stops under
control (SAFE_STOP, no torque), DISABLED goes to both motors, the record is finished
(readable to its end, with its closing metadata) and the daemon exits 0.

The subprocess runs the simulated clock as fast as it can; the test waits for its log line
"safety ACTIVE", then for the rider to be assisted for a while, and signals it. Waits are
bounded only to end a hanging run; nothing here measures time.
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from test_daemon_support import Record

from hfmcd.params.tunables import TUNABLES
from hfmcd.types import MotorMode

DEADLINE_S = 60.0
PERIOD_S = 0.002        # the default loop.rate_hz, 500 Hz


def start(record_dir: Path) -> tuple[subprocess.Popen[str], queue.Queue[str]]:
    # the level rider pushes from 1 s to 20 s; with the overspeed derate out of the way
    # (2.5 m/s, the chair peaks at 1.9) the assist works all that time, whenever the signal
    # comes
    config = record_dir / "hfmcd.yaml"
    config.write_text("safety:\n  overspeed_m_s: 2.5\n")
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from hfmcd.cli.main import main; sys.exit(main())",
         "run", "--sim", "level", "--config", str(config), "--record-dir", str(record_dir), "-v"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "HFMCD_SOCKET": str(record_dir / "control.sock")})
    lines: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.put(line)

    threading.Thread(target=read, daemon=True).start()
    return proc, lines


def wait_for(lines: queue.Queue[str], text: str, seen: list[str]) -> None:
    end = time.monotonic() + DEADLINE_S
    while time.monotonic() < end:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            continue
        seen.append(line)
        if text in line:
            return
    raise AssertionError(f"{text!r} never logged; stderr so far:\n{''.join(seen)}")


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_assist_disables_the_motors_finishes_the_record_and_exits_0(tmp_path, signum):
    proc, lines = start(tmp_path)
    seen: list[str] = []
    try:
        wait_for(lines, "safety ACTIVE", seen)
        # a second or more of chair time later (the record holds ~600 B a period): assisted
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end and not any(
                p.stat().st_size > 300_000 for p in tmp_path.glob("*.mcap")):
            time.sleep(0.05)
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=DEADLINE_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, "".join(seen)
    assert "shutdown: controlled stop" in out

    files = sorted(tmp_path.glob("*.mcap"))
    assert len(files) == 1
    rec = Record.read(str(files[0]))
    assert not rec.truncated
    assert "record_end" in rec.metadata                   # finished cleanly, not cut off
    stop = next(m for m in rec.data("/safety") if m["reason"].startswith("operator stop"))
    assert stop["state"] == "SAFE_STOP"
    commands = rec.torque_commands()
    t_stop = rec.t_of(stop["tick"])
    before = [c for t, c in commands if t_stop - 500_000_000 <= t < t_stop]
    assert any(c.mode == MotorMode.TORQUE and c.torque_nm != 0.0 for c in before), \
        "the signal came while nothing was assisted: the test shows nothing"
    # from the stop on, the assist ramps out: TORQUE within the falling scale of the torque
    # limit for safety.safe_stop_ramp_s (0.5 s, 250 periods), then no torque at all
    ramp = round(TUNABLES.defaults()["safety.safe_stop_ramp_s"] / PERIOD_S)
    limit_nm = TUNABLES.defaults()["limits.max_torque_nm"]
    for t, c in commands:
        if t >= t_stop and c.mode == MotorMode.TORQUE:
            k = rec.tick_at(t) - stop["tick"] + 1          # the stop period is the ramp's first
            # + 0.005 N·m: half the frame's 0.01 N·m step (DBC TorqueCmd_L_Torque), the frame's rounding
            assert k < ramp and abs(c.torque_nm) <= (1.0 - k / ramp) * limit_nm + 0.005, (k, c)
    last_two = commands[-2:]
    assert [c.mode for _, c in last_two] == [MotorMode.DISABLED] * 2
    assert {int(c.side) for _, c in last_two} == {0, 1}
    # every period of the run is in the record, up to the DISABLED commands
    ticks = [d["tick"] for d in rec.data("/tick")]
    assert ticks == list(range(len(ticks))) and ticks[-1] > stop["tick"]
