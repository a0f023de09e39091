"""`hfmcd run --sim` as its own process, as systemd runs it: READY=1 once the loop runs,
`hfmcd param set` / `param save` into --state-dir, `hfmcd stop` ending the run with a
controlled stop, STOPPING=1, exit status 0, the socket removed; then a second start reads
the saved value back (`hfmcd param get`).

Skipped until `hfmcd run` has the control service wired in (its --state-dir option).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from hfmcd.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[2]


def _wired() -> bool:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    return any("--state-dir" in a.option_strings for a in sub.choices["run"]._actions)


pytestmark = pytest.mark.skipif(not _wired(), reason="hfmcd run has no --state-dir yet (service not wired in)")


class Systemd:
    """The notify socket, read as it arrives (a datagram queue holds only ~10 messages)."""

    def __init__(self, path: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(path)
        self.sock.settimeout(0.2)
        self.messages: list[str] = []
        self.ready = threading.Event()
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        while not self.done.is_set():
            try:
                msg = self.sock.recv(4096).decode()
            except socket.timeout:
                continue
            self.messages.append(msg)
            if msg.startswith("READY=1"):
                self.ready.set()

    def close(self) -> None:
        self.done.set()
        self.thread.join()
        self.sock.close()


def hfmcd(env: dict[str, str], *argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hfmcd.cli.main", *argv], env=env, capture_output=True,
                          text=True, timeout=60)


def test_run_stop_save_and_restart(tmp_path):
    sock, state = str(tmp_path / "control.sock"), tmp_path / "state"
    systemd = Systemd(str(tmp_path / "notify"))
    env = dict(os.environ, PYTHONPATH=str(ROOT), NOTIFY_SOCKET=str(tmp_path / "notify"),
               WATCHDOG_USEC="1000000", HFMCD_SOCKET=sock)
    # the tour lasts 118 s of chair time, many times what the commands take
    run = ["run", "--sim", "tour", "--no-record", "--state-dir", str(state)]
    try:
        daemon = subprocess.Popen([sys.executable, "-m", "hfmcd.cli.main", *run], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert systemd.ready.wait(60), "no READY=1"
            r = hfmcd(env, "param", "set", "feedforward.alpha", "1.1")
            assert r.returncode == 0, r.stderr
            r = hfmcd(env, "param", "save")
            assert r.returncode == 0 and str(state / "params.yaml") in r.stdout
            r = hfmcd(env, "stop")
            assert r.returncode == 0 and r.stdout.startswith("stopping: ")
            out, err = daemon.communicate(timeout=60)
        finally:
            if daemon.poll() is None:
                daemon.kill()
                daemon.wait()
        assert daemon.returncode == 0, err
        assert "shutdown: controlled stop" in out
        assert not os.path.exists(sock)
        assert systemd.messages[0].startswith("READY=1")
        assert any(m.startswith("STOPPING=1") for m in systemd.messages)
        assert "WATCHDOG=1" in systemd.messages

        # the second start reads the saved value
        daemon = subprocess.Popen([sys.executable, "-m", "hfmcd.cli.main", *run], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            systemd.ready.clear()
            assert systemd.ready.wait(60), "no READY=1 after the restart"
            r = hfmcd(env, "param", "get", "feedforward.alpha")
            assert r.returncode == 0 and r.stdout.startswith("feedforward.alpha = 1.1 "), r.stdout + r.stderr
            assert hfmcd(env, "stop").returncode == 0
            daemon.communicate(timeout=60)
        finally:
            if daemon.poll() is None:
                daemon.kill()
                daemon.wait()
        assert daemon.returncode == 0
    finally:
        systemd.close()
