"""A real second user: a child forked from this (root) test process drops to `nobody`
(os.setgroups, setgid, setuid) and uses the control socket with the real SO_PEERCRED
check, through the ControlClient and through the CLI functions with their exit statuses.
The parent polls the server meanwhile, as the loop would.

The child cannot import anything after dropping root (this interpreter's stdlib lives in
/root), so everything it uses is imported here first.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import pwd
import shutil
import stat
import tempfile
import time
import traceback

import pytest

from hfmcd.cli import client_commands
from hfmcd.ipc.client import ControlClient, DaemonNotRunning, PermissionDenied, RequestRefused
from hfmcd.ipc.protocol import Privilege
from hfmcd.ipc.server import ControlServer

try:
    NOBODY = pwd.getpwnam("nobody")
except KeyError:  # pragma: no cover
    NOBODY = None

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or NOBODY is None,
                                reason="needs root (to fork a child that becomes nobody) and a nobody user")


@pytest.fixture
def public_dir():
    """A directory `nobody` may enter (pytest's tmp_path is 0700 and would refuse for the
    wrong reason)."""
    d = tempfile.mkdtemp(prefix="hfmcd-ipc-users-")
    os.chmod(d, 0o755)
    yield d
    shutil.rmtree(d)


class Daemon:
    def __init__(self):
        self.calls: list[tuple[str, int, Privilege]] = []

    def handle(self, req, peer):
        self.calls.append((req.cmd, peer.uid, peer.privilege))
        return {"state": "STANDBY", "you": peer.uid}


def as_nobody(server: ControlServer | None, fn):
    """Run fn() in a child that is really `nobody`; return what it returned (JSON)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child
        code = 0
        try:
            os.close(r)
            os.setgroups([])
            os.setgid(NOBODY.pw_gid)
            os.setuid(NOBODY.pw_uid)
            out = fn()
        except BaseException:
            out, code = {"child raised": traceback.format_exc()}, 1
        os.write(w, json.dumps(out).encode())
        os._exit(code)
    os.close(w)
    if server is None:
        os.waitpid(pid, 0)
    else:
        while not os.waitpid(pid, os.WNOHANG)[0]:
            server.poll(time.monotonic_ns(), timeout_s=0.005)
    with os.fdopen(r, "rb") as f:
        result = json.loads(f.read())
    assert "child raised" not in result, result.get("child raised")
    return result


def client_calls(path: str, cmds: list[tuple[str, dict]]):
    def run():
        out = []
        for cmd, args in cmds:
            try:
                out.append(["ok", ControlClient(path).request(cmd, **args)])
            except PermissionDenied as exc:
                out.append(["PermissionDenied", str(exc)])
            except DaemonNotRunning as exc:
                out.append(["DaemonNotRunning", str(exc)])
            except RequestRefused as exc:
                out.append([exc.code, exc.message])
        return out
    return run


def cli_calls(argvs: list[list[str]]):
    def run():
        out = []
        for argv in argvs:
            parser = argparse.ArgumentParser(prog="hfmcd")
            client_commands.register(parser.add_subparsers(dest="command"))
            args = parser.parse_args(argv)
            o, e = io.StringIO(), io.StringIO()
            with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
                rc = args.func(args)
            out.append([rc, o.getvalue(), e.getvalue()])
        return out
    return run


WRITES = [("param.set", {"name": "feedforward.alpha", "value": 1.0}), ("mode", {"mode": "off"}),
          ("reset", {}), ("stop", {}), ("param.save", {})]


def test_a_group_member_reads_but_may_not_write(public_dir):
    """Socket in nobody's primary group (nogroup): nobody is a reader by SO_PEERCRED."""
    daemon = Daemon()
    with ControlServer(os.path.join(public_dir, "control.sock"), daemon.handle,
                       socket_group=NOBODY.pw_gid) as srv:
        got = as_nobody(srv, client_calls(srv.path, [("status", {}), *WRITES]))
        assert got[0] == ["ok", {"state": "STANDBY", "you": NOBODY.pw_uid}]
        for (cmd, _), (kind, message) in zip(WRITES, got[1:]):
            assert kind == "PermissionDenied"
            assert message.startswith(f"{cmd} needs root or the hfmcd service user; uid {NOBODY.pw_uid} (nobody)")
        assert daemon.calls == [("status", NOBODY.pw_uid, Privilege.READ)]  # no write reached it


def test_cli_exit_statuses_for_a_reader(public_dir):
    daemon = Daemon()
    with ControlServer(os.path.join(public_dir, "control.sock"), daemon.handle,
                       socket_group=NOBODY.pw_gid) as srv:
        sock = ["--socket", srv.path]
        got = as_nobody(srv, cli_calls([["status", "--json", *sock], ["param", "set", "feedforward.alpha", "1", *sock],
                                        ["reset", *sock], ["stop", *sock]]))
    assert got[0][0] == 0 and json.loads(got[0][1])["you"] == NOBODY.pw_uid
    for rc, _out, err in got[1:]:
        assert rc == 4 and "permission denied: " in err


def test_a_non_member_cannot_connect_to_the_0660_socket(public_dir):
    daemon = Daemon()
    with ControlServer(os.path.join(public_dir, "control.sock"), daemon.handle, socket_group=0) as srv:
        got = as_nobody(srv, client_calls(srv.path, [("status", {})]))
        rc = as_nobody(srv, cli_calls([["status", "--socket", srv.path]]))
    assert got[0][0] == "PermissionDenied" and "only root and members of the socket's group" in got[0][1]
    assert rc[0][0] == 4
    assert daemon.calls == []


def test_a_socket_widened_by_hand_still_refuses_a_stranger(public_dir):
    """Second line of defence: chmod 0666 lets nobody connect, the peer check still says no."""
    daemon = Daemon()
    with ControlServer(os.path.join(public_dir, "control.sock"), daemon.handle, socket_group=0) as srv:
        os.chmod(srv.path, 0o666)
        assert stat.S_IMODE(os.stat(srv.path).st_mode) == 0o666
        got = as_nobody(srv, client_calls(srv.path, [("status", {}), ("stop", {})]))
    assert [g[0] for g in got] == ["PermissionDenied", "PermissionDenied"]
    assert "needs membership of the control socket's group" in got[0][1]
    assert daemon.calls == []


def test_not_running_as_another_user(public_dir):
    got = as_nobody(None, cli_calls([["status", "--socket", os.path.join(public_dir, "none.sock")]]))
    assert got[0][0] == 3 and "hfmcd is not running" in got[0][2]


def test_a_reader_holding_every_connection_it_can_leaves_root_its_slot(public_dir):
    """By real SO_PEERCRED: nobody (a reader) opens 64 connections and holds what it gets;
    root's `mode off` meanwhile is answered (before: nobody held all 64, root got busy)."""
    import select
    import socket
    import threading

    daemon = Daemon()
    held_r, held_w = os.pipe()   # the child says it holds its connections
    done_r, done_w = os.pipe()   # the parent says root has had its answer
    root_got: list[object] = []

    def hog():
        socks = [socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) for _ in range(64)]
        for s in socks:
            s.connect(srv.path)
        closed, deadline = set(), time.monotonic() + 5.0
        while len(closed) < 56 and time.monotonic() < deadline:   # the busy replies, then EOF
            ready, _, _ = select.select([s for s in socks if s not in closed], [], [], 0.5)
            for s in ready:
                if not s.recv(65536):
                    closed.add(s)
        os.write(held_w, b"h")
        select.select([done_r], [], [], 20.0)
        return {"held": 64 - len(closed)}

    def root_operator():
        if select.select([held_r], [], [], 30.0)[0]:
            try:
                root_got.append(ControlClient(srv.path, timeout_s=5.0).request("mode", mode="off"))
            except Exception as exc:  # noqa: BLE001 - the assertion below shows it
                root_got.append(repr(exc))
        os.write(done_w, b"d")

    try:
        with ControlServer(os.path.join(public_dir, "control.sock"), daemon.handle,
                           socket_group=NOBODY.pw_gid) as srv:
            op = threading.Thread(target=root_operator)
            op.start()
            got = as_nobody(srv, hog)
            op.join()
            stats = srv.stats()
    finally:
        for fd in (held_r, held_w, done_r, done_w):
            os.close(fd)
    assert got == {"held": 8}
    assert root_got == [{"state": "STANDBY", "you": 0}]
    assert ("mode", 0, Privilege.WRITE) in daemon.calls
    assert stats["rejected_per_user"] == 56
