"""The client commands (`hfmcd status | param | mode | reset | stop`) against a real control
server whose handler is a fake daemon state (no bus, no loop), polled from a thread that
stands in for the loop. Exit statuses: 0 ok, 1 refused, 3 not running, 4 permission denied.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import pytest

from hfmcd.cli import client_commands
from hfmcd.ipc.client import ControlClient, DaemonNotRunning, DaemonTimeout, PermissionDenied, RequestRefused
from hfmcd.ipc.commands import param_diff, param_get, param_list, param_set
from hfmcd.ipc.peercred import Peer
from hfmcd.ipc.protocol import ErrorCode, Privilege
from hfmcd.ipc.server import ControlServer
from hfmcd.params.schema import ParamSpec, Schema, When
from hfmcd.params.store import list_profiles, load_config, load_profile, save_config, save_profile
from hfmcd.types import AssistMode

SCHEMA = Schema([
    ParamSpec("loop.rate_hz", float, 500.0, 20.0, 1000.0, "Hz", "loop rate", "loop", When.RESTART),
    ParamSpec("feedforward.alpha", float, 1.5, 0.0, 3.0, "", "assist ratio", "feedforward", When.LIVE),
    ParamSpec("chair.J_theta", float, 9.2, 0.5, 50.0, "kg·m²", "forward inertia", "chair", When.STANDBY),
])


class FakeDaemon:
    """The daemon's side of every command, on a fake state (what runtime.daemon does with
    the real one): validation by the schema, the When rule, refusals with reasons."""

    def __init__(self, state_dir: Path):
        self.params = SCHEMA.defaults()
        self.state = "STANDBY"
        self.speed_m_s = 0.0
        self.fault: str | None = None
        self.mode = AssistMode.OFF
        self.stopping = False
        self.state_file = state_dir / "params.yaml"
        self.profiles = state_dir / "profiles"

    def handle(self, req, peer):
        a = req.args
        standby = self.state == "STANDBY"
        if req.cmd == "status":
            return {"state": self.state, "assist_mode": self.mode.name,
                    "faults": [{"code": self.fault, "reason": "motor L timeout"}] if self.fault else [],
                    "nodes": {"MOTOR_L": {"fresh": True, "age_ms": 1.9, "rejected": 0},
                              "IMU": {"fresh": False, "age_ms": 120.0, "rejected": 3}},
                    "estimate": {"speed_m_s": self.speed_m_s, "pitch_rad": 0.01},
                    "loop": {"ticks": 1234, "period_error_p99_us": 310.0, "overruns": 2},
                    "record": {"file": "/var/log/hfmcd/run.mcap", "drops": 0}}
        if req.cmd == "param.list":
            return param_list(self.params)
        if req.cmd == "param.get":
            return param_get(self.params, a["name"])
        if req.cmd == "param.set":
            self.params, result = param_set(self.params, a["name"], a["value"], standby=standby, state=self.state)
            return result
        if req.cmd == "param.diff":
            return param_diff(self.params)
        if req.cmd == "param.save":
            save_config(self.state_file, self.params)
            return {"message": f"saved to {self.state_file}", "path": str(self.state_file)}
        if req.cmd == "param.save_profile":
            path = save_profile(self.profiles, a["name"], self.params)
            return {"message": f"saved rider profile {a['name']} to {path}"}
        if req.cmd == "param.load_profile":
            self.params = load_profile(self.profiles, a["name"], SCHEMA)
            return {"message": f"loaded rider profile {a['name']}"}
        if req.cmd == "param.list_profiles":
            return list_profiles(self.profiles)
        if req.cmd == "mode":
            try:
                self.mode = AssistMode[a["mode"].upper()]
            except KeyError:
                raise RequestRefused(ErrorCode.INVALID_PARAM, f"unknown assist mode {a['mode']!r}") from None
            return {"message": f"assist mode {self.mode.name}"}
        if req.cmd == "reset":
            if self.speed_m_s != 0.0:
                raise RequestRefused(ErrorCode.REFUSED, f"the chair is moving ({self.speed_m_s} m/s): "
                                                        "a fault is reset only at standstill")
            self.fault = None
            return {"message": "fault cleared"}
        if req.cmd == "stop":
            self.stopping = True
            return {"message": "stopping: assist ramps to zero, then hfmcd exits"}
        raise RequestRefused(ErrorCode.REFUSED, f"{req.cmd} is not available")


class Served:
    """A ControlServer polled by a background thread (the loop's stand-in)."""

    def __init__(self, path: str, handler, **kw):
        self.server = ControlServer(path, handler, **kw)
        self.server.open()
        self.done = threading.Event()
        self.max_handled = 0
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.done.is_set():
            handled = self.server.poll(time.monotonic_ns(), budget_requests=4, timeout_s=0.002)
            self.max_handled = max(self.max_handled, handled)

    def close(self):
        self.done.set()
        self.thread.join()
        self.server.close()


@pytest.fixture
def daemon(tmp_path):
    return FakeDaemon(tmp_path)


@pytest.fixture
def served(tmp_path, daemon):
    s = Served(str(tmp_path / "control.sock"), daemon.handle)
    yield s
    s.close()


def hfmcd(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="hfmcd")
    sub = parser.add_subparsers(dest="command")
    client_commands.register(sub)
    args = parser.parse_args(argv)
    return args.func(args)


def test_status_text_and_json(served, daemon, capsys):
    daemon.fault = "MOTOR_TIMEOUT"
    assert hfmcd("status", "--socket", served.server.path) == 0
    out = capsys.readouterr().out
    assert out.startswith("state: STANDBY    assist: OFF\nfaults:\n  MOTOR_TIMEOUT: motor L timeout\n")
    assert "  MOTOR_L: fresh True, age_ms 1.9, rejected 0" in out
    assert "record: file /var/log/hfmcd/run.mcap, drops 0" in out
    assert hfmcd("status", "--json", "--socket", served.server.path) == 0
    assert json.loads(capsys.readouterr().out)["faults"][0]["code"] == "MOTOR_TIMEOUT"


def test_status_watch_repeats_until_interrupted(served, capsys, monkeypatch):
    naps = []

    def nap(seconds):
        naps.append(seconds)
        if len(naps) == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(client_commands.time, "sleep", nap)
    assert hfmcd("status", "--watch", "0.5", "--socket", served.server.path) == 0
    assert naps == [0.5, 0.5, 0.5] and capsys.readouterr().out.count("state: STANDBY") == 3


def test_socket_from_the_environment(served, capsys, monkeypatch):
    monkeypatch.setenv("HFMCD_SOCKET", served.server.path)
    assert hfmcd("status") == 0


def test_param_list_json_has_every_field(served, capsys):
    assert hfmcd("param", "list", "--json", "--socket", served.server.path) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows] == [s.name for s in SCHEMA]
    assert set(rows[0]) >= {"name", "type", "value", "default", "min", "max", "unit", "description", "when"}


def test_param_set_get_diff_save(served, daemon, capsys):
    sock = ("--socket", served.server.path)
    assert hfmcd("param", "set", "feedforward.alpha", "1.2", *sock) == 0
    assert capsys.readouterr().out == "feedforward.alpha: 1.5 -> 1.2 (applied at the next tick; 'hfmcd param save' keeps it)\n"
    assert hfmcd("param", "get", "feedforward.alpha", *sock) == 0
    assert capsys.readouterr().out.startswith("feedforward.alpha = 1.2  (default 1.5, range [0, 3], changes: live)")
    assert hfmcd("param", "diff", *sock) == 0
    assert capsys.readouterr().out.split() == ["*", "feedforward.alpha", "1.2", "reference", "1.5", "live"]
    assert not daemon.state_file.exists()  # persisted only on param save
    assert hfmcd("param", "save", *sock) == 0
    assert load_config(daemon.state_file, SCHEMA)["feedforward.alpha"] == 1.2


@pytest.mark.parametrize("name, value, words", [
    ("feedforward.alpha", "4", "refused (invalid_param): feedforward.alpha = 4.0: must be a number in [0.0, 3.0]"),
    ("feedforward.alpha", "fast", "refused (invalid_param): feedforward.alpha = 'fast'"),
    ("feedforward.alpah", "1", "unknown parameter (did you mean feedforward.alpha?)"),
    ("chair.J_theta", "10", "refused (refused): chair.J_theta may change only in STANDBY (now ACTIVE)"),
    ("loop.rate_hz", "250", "loop.rate_hz is read at start only"),
])
def test_param_set_refusals_exit_1_with_the_reason(served, daemon, capsys, name, value, words):
    daemon.state = "ACTIVE"
    assert hfmcd("param", "set", name, value, "--socket", served.server.path) == 1
    err = capsys.readouterr().err
    assert err.startswith("hfmcd param set: ") and words in err
    assert daemon.params == SCHEMA.defaults()


def test_profiles(served, daemon, capsys):
    sock = ("--socket", served.server.path)
    assert hfmcd("param", "set", "chair.J_theta", "12", *sock) == 0
    assert hfmcd("param", "save", "--profile", "anna", *sock) == 0
    assert hfmcd("param", "set", "chair.J_theta", "9.2", *sock) == 0
    assert hfmcd("param", "load", "anna", *sock) == 0
    assert daemon.params["chair.J_theta"] == 12.0
    capsys.readouterr()
    assert hfmcd("param", "profiles", *sock) == 0
    assert capsys.readouterr().out == "anna\n"
    assert hfmcd("param", "save", "--profile", "../x", *sock) == 1
    assert "profile = '../x': must be 1 to 64 letters" in capsys.readouterr().err


def test_mode_reset_stop(served, daemon, capsys):
    sock = ("--socket", served.server.path)
    assert hfmcd("mode", "sensorless", *sock) == 0 and daemon.mode is AssistMode.SENSORLESS
    daemon.fault, daemon.speed_m_s = "MOTOR_TIMEOUT", 0.4
    assert hfmcd("reset", *sock) == 1
    assert "the chair is moving (0.4 m/s): a fault is reset only at standstill" in capsys.readouterr().err
    daemon.speed_m_s = 0.0
    assert hfmcd("reset", *sock) == 0 and daemon.fault is None
    assert hfmcd("stop", *sock) == 0 and daemon.stopping
    assert capsys.readouterr().out.endswith("stopping: assist ramps to zero, then hfmcd exits\n")


def test_mode_choices_are_checked_by_the_cli_too(capsys):
    with pytest.raises(SystemExit) as info:
        hfmcd("mode", "turbo")
    assert info.value.code == 2


def test_not_running_exits_3(tmp_path, capsys):
    assert hfmcd("status", "--socket", str(tmp_path / "none.sock")) == 3
    err = capsys.readouterr().err
    assert err.startswith("hfmcd status: hfmcd is not running: nothing is listening on ")


def test_stale_socket_is_not_running_too(tmp_path, capsys):
    import socket as socket_mod

    path = str(tmp_path / "stale.sock")
    s = socket_mod.socket(socket_mod.AF_UNIX)
    s.bind(path)
    s.close()
    assert hfmcd("status", "--socket", path) == 3


def test_permission_denied_by_the_daemon_exits_4(tmp_path, daemon, capsys):
    s = Served(str(tmp_path / "ro.sock"), daemon.handle, peer_lookup=lambda sock: Peer(7, 1000, 1000, Privilege.READ))
    try:
        assert hfmcd("status", "--socket", s.server.path) == 0
        for argv in (("param", "set", "feedforward.alpha", "1"), ("mode", "off"), ("reset",), ("stop",)):
            assert hfmcd(*argv, "--socket", s.server.path) == 4
            assert "permission denied: " in capsys.readouterr().err
        assert daemon.params == SCHEMA.defaults() and not daemon.stopping
    finally:
        s.close()


def test_a_daemon_that_does_not_answer_times_out(tmp_path):
    """A server that is never polled (a stalled loop): the client gives up after timeout_s."""
    srv = ControlServer(str(tmp_path / "stalled.sock"), lambda r, p: None)
    srv.open()
    try:
        with pytest.raises(DaemonTimeout, match="no reply from hfmcd to status within 0.2 s"):
            ControlClient(srv.path, timeout_s=0.2).request("status")
    finally:
        srv.close()


def test_a_full_listen_backlog_is_waited_for_then_a_timeout(tmp_path):
    """A Unix socket whose backlog is full refuses connect() with EAGAIN at once; the client
    retries until its timeout, then says the daemon did not accept."""
    import socket as socket_mod

    path = str(tmp_path / "full.sock")
    listener = socket_mod.socket(socket_mod.AF_UNIX)
    listener.bind(path)
    listener.listen(0)
    pending = []
    try:
        while True:
            s = socket_mod.socket(socket_mod.AF_UNIX)
            s.setblocking(False)
            try:
                s.connect(path)
            except BlockingIOError:
                s.close()
                break
            pending.append(s)
        with pytest.raises(DaemonTimeout, match="did not accept a connection on .* within 0.1 s"):
            ControlClient(path, timeout_s=0.1).connect()
    finally:
        for s in pending:
            s.close()
        listener.close()


def test_client_exceptions_are_the_fitting_builtins():
    assert issubclass(DaemonNotRunning, ConnectionError)
    assert issubclass(PermissionDenied, PermissionError)
    assert issubclass(DaemonTimeout, TimeoutError)
    assert issubclass(RequestRefused, RuntimeError)


def test_one_connection_many_requests(served):
    with ControlClient(served.server.path) as c:
        for v in ("1.0", "2.0", "0.5"):
            c.request("param.set", name="feedforward.alpha", value=v)
            assert c.request("param.get", name="feedforward.alpha")["value"] == float(v)
        with pytest.raises(RequestRefused) as info:
            c.request("param.get", name="nope")
        assert info.value.code == "invalid_param" and info.value.data["name"] == "nope"
        assert c.request("status")["state"] == "STANDBY"  # still usable after a refusal


def test_a_socket_path_too_long_is_a_clear_error_not_a_traceback(tmp_path, capsys):
    """Client and daemon: exit 78 (EX_CONFIG: systemd does not restart a daemon whose
    configuration cannot work) with a message naming the length and the limit."""
    from hfmcd.cli.main import main
    from hfmcd.ipc.protocol import SocketPathError

    long_path = str(tmp_path / ("s" * 120))
    assert main(["status", "--socket", long_path]) == 78
    err = capsys.readouterr().err
    assert err.startswith("hfmcd status: configuration error: control socket path is ")
    assert "a Unix socket path may be at most 107" in err and "Traceback" not in err
    with pytest.raises(SocketPathError):
        ControlServer(long_path, lambda req, peer: None)
    assert main(["run", "--sim", "level", "--duration", "0.1", "--no-record", "--socket", long_path]) == 78
    err = capsys.readouterr().err
    assert "hfmcd run: configuration error: control socket path is " in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # nothing was bound
