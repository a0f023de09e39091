"""Signals to `hfmcd run --sim` (a real subprocess). SIGTERM, SIGINT, SIGHUP and SIGQUIT
stop the assist under control (SAFE_STOP, no torque), DAMPING goes to both motors, the
record is finished (readable to its end, with its closing metadata), the control socket is
removed and the daemon exits 0; SIGUSR1, SIGUSR2, SIGPIPE, SIGALRM and the others of
hfmcd.runtime.signals leave it running.

Most runs use the simulated clock as fast as it goes, so the torque ramp can be checked
period by period; the --realtime runs check the same path on the monotonic clock (on a
shared host the pure core may keep too little time there for torque commands to begin,
so those check the stop in the record's safety messages, and signal the daemon once its
loop answers on the control socket, whatever its safety state). The simulated-clock tests
wait for the log line "safety ACTIVE" and signal after that. Waits are bounded only to end
a hanging run; nothing here measures time.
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


def start(record_dir: Path, *, realtime: bool = False) -> tuple[subprocess.Popen[str], queue.Queue[str]]:
    # the level rider pushes from 1 s to 20 s; with the overspeed derate out of the way
    # (2.5 m/s, the chair peaks at 1.9) the assist works all that time, whenever the signal
    # comes
    config = record_dir / "hfmcd.yaml"
    config.write_text("safety:\n  overspeed_m_s: 2.5\n")
    proc = subprocess.Popen(
        [sys.executable, "-c", "import sys; from hfmcd.cli.main import main; sys.exit(main())",
         "run", "--sim", "level", "--config", str(config), "--record-dir", str(record_dir), "-v",
         *(["--realtime"] if realtime else [])],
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


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT])
def test_a_signal_stops_the_assist_damps_the_motors_finishes_the_record_and_exits_0(tmp_path, signum):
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
    assert not (tmp_path / "control.sock").exists()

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
    # the last commands: DAMPING, the nodes hold the chair (never free-wheeling on a slope)
    assert [c.mode for _, c in last_two] == [MotorMode.DAMPING] * 2
    assert {int(c.side) for _, c in last_two} == {0, 1}
    # every period of the run is in the record, up to the last commands
    ticks = [d["tick"] for d in rec.data("/tick")]
    assert ticks == list(range(len(ticks))) and ticks[-1] > stop["tick"]


def finish(proc: subprocess.Popen[str], lines: queue.Queue[str], seen: list[str]) -> str:
    """The daemon's stdout once it has exited; its stderr lines added to ``seen``."""
    err = ""
    try:
        out, err = proc.communicate(timeout=DEADLINE_S)   # the rest of stderr, with the reader thread's
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        while not lines.empty():
            seen.append(lines.get())
        seen.append(err)
    return out


def wait_serving(record_dir: Path, proc: subprocess.Popen[str], tick: int = 750) -> dict:
    """The first ``status`` the daemon's loop answers from period ``tick`` on (750: 1.5 s
    into the run, when the rider pushes)."""
    from hfmcd.ipc.client import ControlClient, DaemonNotRunning

    end = time.monotonic() + DEADLINE_S
    while time.monotonic() < end and proc.poll() is None:
        try:
            status = ControlClient(str(record_dir / "control.sock"), timeout_s=5.0).request("status")
            if (status["tick"] or 0) >= tick:   # None before the first period
                return status
        except DaemonNotRunning:
            pass
        time.sleep(0.1)
    raise AssertionError(f"the daemon's loop never reached period {tick} (exit status {proc.poll()})")


def the_finished_record(record_dir: Path) -> Record:
    [path] = sorted(record_dir.glob("*.mcap"))
    rec = Record.read(str(path))
    assert not rec.truncated and "record_end" in rec.metadata   # finished cleanly, not cut off
    return rec


def operator_stopped(rec: Record) -> bool:
    """The record shows the shutdown's operator stop raised during the run (not from its
    first period) and held to its last period, every period recorded."""
    ticks = rec.data("/tick")
    stop = [d["request"]["stop"] for d in ticks]
    first = stop.index(True) if True in stop else len(stop)
    return ([d["tick"] for d in ticks] == list(range(len(ticks)))
            and 0 < first < len(stop) and all(stop[first:]))


def test_sighup_in_real_time_is_a_controlled_stop_not_a_kill(tmp_path):
    """Before: SIGHUP's default action, exit 129 at once, the socket left behind."""
    proc, lines = start(tmp_path, realtime=True)
    seen: list[str] = []
    try:
        wait_serving(tmp_path, proc)
    finally:
        proc.send_signal(signal.SIGHUP)
    out = finish(proc, lines, seen)
    assert proc.returncode == 0, "".join(seen)
    assert "SIGHUP: controlled stop, then exit" in "".join(seen)
    assert "shutdown: controlled stop for " in out
    assert not (tmp_path / "control.sock").exists()
    rec = the_finished_record(tmp_path)
    assert operator_stopped(rec)
    commands = rec.torque_commands()
    if commands:   # when torque commands began: the last of each motor carries no torque
        assert {(int(c.side), c.mode != MotorMode.TORQUE) for _, c in commands[-2:]} == {(0, True), (1, True)}


def test_stray_signals_leave_the_daemon_running_then_sigterm_stops_it(tmp_path):
    from hfmcd.ipc.client import ControlClient

    proc, lines = start(tmp_path, realtime=True)
    seen: list[str] = []
    try:
        wait_serving(tmp_path, proc)
        for sig in (signal.SIGUSR1, signal.SIGUSR2, signal.SIGPIPE, signal.SIGALRM, signal.SIGRTMIN + 1,
                    signal.SIGTSTP, signal.SIGUSR1):
            proc.send_signal(sig)
        wait_for(lines, "SIGRTMIN+1 ignored", seen)   # the handlers ran: the loop has logged them
        status = ControlClient(str(tmp_path / "control.sock"), timeout_s=10.0).request("status")
        assert proc.poll() is None
        assert not any(f.get("code") == "OPERATOR_STOP" for f in status["faults"])
        proc.send_signal(signal.SIGTERM)
    finally:
        out = finish(proc, lines, seen)
    log = "".join(seen)
    assert proc.returncode == 0, log
    for name in ("SIGUSR1", "SIGUSR2", "SIGALRM", "SIGRTMIN+1", "SIGTSTP"):
        assert log.count(f"{name} ignored") == 1, log   # once each, however often it comes
    assert "SIGPIPE" not in log   # ignored outright: a closed pipe is an EPIPE where it happens
    assert "SIGTERM: controlled stop, then exit" in log
    assert "shutdown: controlled stop for " in out
    assert not (tmp_path / "control.sock").exists()
    assert operator_stopped(the_finished_record(tmp_path))


def test_every_signal_that_would_end_the_daemon_is_caught():
    """In this process: after install, no signal whose default action ends a process is
    left at that default, except those that cannot or must not be caught."""
    from hfmcd.runtime.signals import IGNORED_SIGNALS, NOTED_SIGNALS, STOP_SIGNALS, SignalPolicy

    left_at_default = {signal.SIGKILL, signal.SIGSTOP, signal.SIGSEGV, signal.SIGBUS, signal.SIGFPE,
                       signal.SIGILL, signal.SIGTRAP, signal.SIGSYS, signal.SIGABRT}
    default_ignore = {signal.SIGCHLD, signal.SIGCONT, signal.SIGURG, signal.SIGWINCH}
    before = {s: signal.getsignal(s) for s in STOP_SIGNALS + IGNORED_SIGNALS + NOTED_SIGNALS}
    with SignalPolicy() as policy:
        for sig in range(1, signal.SIGRTMAX + 1):
            if sig in left_at_default or sig in default_ignore or sig in (32, 33):  # 32, 33: glibc's own
                continue
            assert signal.getsignal(sig) not in (signal.SIG_DFL, None), signal.Signals(sig).name \
                if sig < signal.SIGRTMIN else sig
        os.kill(os.getpid(), signal.SIGUSR2)
        os.kill(os.getpid(), signal.SIGUSR2)
        assert not policy.should_stop() and policy.noted == {"SIGUSR2": 2}
        os.kill(os.getpid(), signal.SIGHUP)
        os.kill(os.getpid(), signal.SIGTERM)
        assert policy.should_stop() and policy.stop_signal == signal.SIGHUP   # the first one counts
    assert {s: signal.getsignal(s) for s in before} == before
