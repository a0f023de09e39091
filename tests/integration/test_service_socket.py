"""The control socket of a running daemon under abuse: malformed, oversized and silent
clients, 50 clients at once, unprivileged peers (injected, and a real second user). The
loop must keep ticking with its assist undisturbed, and no poll may handle more than its
budget of requests.

On the simulated clock the loop's timing cannot show what the socket costs (nothing the
service does advances that clock), so "no overrun" here means only that nothing in the
service waits on the loop's clock; bench/ipc.py --daemon measures the timing of a real
session with 0 and 50 clients, as a ratio in one run.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import socket
import tempfile
import threading
from pathlib import Path

import pytest

from hfmcd.cli import client_commands
from hfmcd.ipc.client import ControlClient, PermissionDenied, RequestRefused
from hfmcd.ipc.peercred import Peer
from hfmcd.ipc.protocol import Privilege
from hfmcd.safety.codes import FaultCode
from hfmcd.types import SafetyState

from test_ipc_users import NOBODY, as_nobody
from test_service_support import Served, pushing, served  # noqa: F401 - served is a fixture

OVERRUN_CODES = (FaultCode.LOOP_OVERRUN, FaultCode.LOOP_OVERRUN_FAULT)


def count_polls(s: Served) -> list[int]:
    """Requests handled by each poll from now on."""
    handled: list[int] = []
    poll = s.service.server.poll

    def counted(*a, **kw):
        n = poll(*a, **kw)
        handled.append(n)
        return n

    s.service.server.poll = counted  # type: ignore[method-assign]
    return handled


def undisturbed(s: Served, since: int) -> None:
    """The loop ticked on, ACTIVE throughout, no overrun row, the poll within its budget."""
    outs = [o for o in s.outputs if o.tick >= since]
    assert outs and all(o.safety.state == SafetyState.ACTIVE for o in outs)
    assert not any(f.code in OVERRUN_CODES for o in outs for f in o.safety.active_faults)
    assert s.loop.timing.overruns == 0


def read_lines(sock: socket.socket, n: int) -> list[dict]:
    data = b""
    while data.count(b"\n") < n and (chunk := sock.recv(65536)):
        data += chunk
    return [json.loads(x) for x in data.splitlines()]


# -- malformed, oversized, silent ------------------------------------------------------------

BAD_LINES = [
    (b"\xff\xfe not utf-8\n", "bad_request", "request is not UTF-8"),
    (b"status\n", "bad_request", "request is not valid JSON"),
    (b"[1, 2]\n", "bad_request", "request must be a JSON object, not an array"),
    (b'{"id": 3, "cmd": "param.set", "args": {"name": "feedforward.alpha", "value": NaN}}\n',  # no id: unreadable
     "bad_request", "NaN is not JSON"),
    (b'{"id": 4, "cmd": "statsu"}\n', "unknown_command", "unknown command 'statsu' (did you mean 'status'?)"),
    (b'{"id": 5, "cmd": "param.set", "args": {"name": "feedforward.alpha"}}\n',
     "bad_request", "param.set: missing argument 'value'"),
    (b'{"id": 6, "cmd": "status", "verbose": true}\n', "bad_request", "unknown field(s) 'verbose'"),
    (b'{"id": 7, "cmd": "param.set", "args": {"name": "feedforward.alpha", "value": 4}}\n',
     "invalid_param", "feedforward.alpha = 4.0: must be a number in [0.0, 3.0]"),
]


def test_malformed_and_oversized_requests_cost_only_their_own_reply(served):
    s = served()
    pushing(s)
    since, ticks = s.tick, s.tick
    handled = count_polls(s)

    def abuse():
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as c:
            c.settimeout(10.0)
            c.connect(s.socket_path)
            c.sendall(b"".join(line for line, _, _ in BAD_LINES) + b'{"id": 8, "cmd": "status"}\n')
            replies = read_lines(c, len(BAD_LINES) + 1)       # the connection stays open
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as big:
            big.settimeout(10.0)
            big.connect(s.socket_path)
            with contextlib.suppress(BrokenPipeError, ConnectionResetError):
                big.sendall(b'{"cmd": "status", "pad": "' + b"x" * (70 * 1024))
            too_large = read_lines(big, 1)
            closed = big.recv(1) == b""
        with ControlClient(s.socket_path, timeout_s=10.0) as good:
            state = good.request("status")["state"]
        return replies, too_large, closed, state

    replies, too_large, closed, state = s.meanwhile(abuse)
    for (_line, code, words), reply in zip(BAD_LINES, replies):
        assert reply["ok"] is False and reply["error"]["code"] == code and words in reply["error"]["message"], reply
    assert [r["id"] for r in replies] == [None, None, None, None, 4, 5, 6, 7, 8] and replies[-1]["ok"]
    assert too_large[0]["error"]["code"] == "too_large" and closed
    assert state == "ACTIVE" and s.service.params["feedforward.alpha"] == 1.5
    s.run_for(0.2)
    assert s.tick > ticks + 100
    assert max(handled) <= 4
    undisturbed(s, since)
    errors = s.service.server.stats()["errors"]
    assert (errors["bad_request"], errors["unknown_command"], errors["invalid_param"], errors["too_large"]) == (6, 1, 1, 1)


def test_a_silent_client_is_dropped_after_10_s_of_the_loops_clock(served):
    s = served("standstill")
    quiet = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    quiet.connect(s.socket_path)
    quiet.sendall(b'{"cmd": "status"')                        # half a request, then nothing
    try:
        s.run_for(9.8)
        assert s.service.server.client_count == 1
        s.run_for(0.4)                                       # the sweep runs every 100 ms
        assert s.service.server.client_count == 0
        assert s.service.server.stats()["dropped_idle"] == 1
    finally:
        quiet.close()


# -- 50 clients at once -------------------------------------------------------------------------

def test_fifty_clients_at_once_while_the_assist_runs(served):
    s = served()
    pushing(s)
    since = s.tick
    handled = count_polls(s)
    clients, rounds = 50, 4
    failures: list[str] = []

    def one(i: int) -> None:
        try:
            with ControlClient(s.socket_path, timeout_s=15.0) as c:
                for _ in range(rounds):
                    st = c.request("status")
                    if st["state"] != "ACTIVE":
                        failures.append(f"client {i}: state {st['state']}")
                    if c.request("param.get", name="limits.max_torque_nm")["value"] != 30.0:
                        failures.append(f"client {i}: wrong value")
        except Exception as exc:  # noqa: BLE001 - reported below
            failures.append(f"client {i}: {exc!r}")

    def all_at_once() -> int:
        threads = [threading.Thread(target=one, args=(i,)) for i in range(clients)]
        for t in threads:
            t.start()
        peak = 0
        while any(t.is_alive() for t in threads):
            peak = max(peak, s.service.server.client_count)
            threads[0].join(0.001)
        return peak

    peak = s.meanwhile(all_at_once)
    assert failures == []
    stats = s.service.server.stats()
    assert stats["requests"] == clients * rounds * 2 and stats["accepted"] == clients
    assert peak > 10                                          # they were there together
    assert max(handled) <= 4 and s.tick - since >= clients * rounds * 2 // 4
    undisturbed(s, since)


# -- unprivileged peers -------------------------------------------------------------------------

WRITES = [("param.set", {"name": "limits.max_torque_nm", "value": 3.0}), ("mode", {"mode": "off"}),
          ("reset", {}), ("stop", {}), ("param.save", {}), ("param.save_profile", {"name": "x"}),
          ("param.load_profile", {"name": "x"})]


def test_a_reader_may_read_but_not_set_reset_or_stop(served):
    reader = Peer(pid=4242, uid=4242, gid=4242, privilege=Privilege.READ)
    s = served(record=True, peer_lookup=lambda sock: reader)
    pushing(s)
    since = s.tick
    assert s.ask("status")["state"] == "ACTIVE"
    assert s.ask("param.get", name="limits.max_torque_nm")["value"] == 30.0
    for cmd, args in WRITES:
        with pytest.raises(PermissionDenied) as info:
            s.ask(cmd, **args)
        assert str(info.value).startswith(f"{cmd} needs root or the hfmcd service user; uid 4242")
        assert "may only read status and parameters" in str(info.value)
    for argv in (["param", "set", "limits.max_torque_nm", "3"], ["reset"], ["stop"], ["mode", "off"]):
        rc, _out, err = s.cli(*argv)
        assert rc == 4 and "permission denied: " in err
    assert not s.service.stop_requested and s.service.params["limits.max_torque_nm"] == 30.0
    assert not (s.state_dir / "params.yaml").exists()
    undisturbed(s, since)
    assert s.records("/params") == []                         # nothing reached the daemon


def test_a_stranger_may_not_even_read(served):
    stranger = Peer(pid=4343, uid=4343, gid=4343, privilege=Privilege.NONE)
    s = served(peer_lookup=lambda sock: stranger)
    with pytest.raises(PermissionDenied) as info:
        s.ask("status")
    assert "status needs membership of the control socket's group; uid 4343" in str(info.value)


# -- a real second user -----------------------------------------------------------------------

class Stepping:
    """Stands in for the server that test_ipc_users' ``as_nobody`` polls while its child
    runs: each poll is one period of the daemon, which polls its own server."""

    def __init__(self, s: Served) -> None:
        self.s = s

    def poll(self, *_args, **_kw) -> None:
        self.s.step()


def nobody_calls(path: str) -> list:
    out = []
    for cmd, args in [("status", {}), *WRITES[:4]]:
        try:
            result = ControlClient(path, timeout_s=10.0).request(cmd, **args)
            out.append(["ok", result["state"] if cmd == "status" else result])
        except PermissionDenied as exc:
            out.append(["PermissionDenied", str(exc)])
        except RequestRefused as exc:
            out.append([exc.code, exc.message])
    for argv in (["param", "set", "limits.max_torque_nm", "3"], ["stop"]):
        parser = argparse.ArgumentParser(prog="hfmcd")
        client_commands.register(parser.add_subparsers(dest="command"))
        args = parser.parse_args([*argv, "--socket", path])
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as e:
            rc = args.func(args)
        out.append([rc, e.getvalue()])
    return out


@pytest.mark.skipif(os.geteuid() != 0 or NOBODY is None,
                    reason="needs root (to fork a child that becomes nobody) and a nobody user")
def test_a_real_second_user_reads_but_may_not_write(tmp_path):
    public = Path(tempfile.mkdtemp(prefix="hfmcd-service-users-"))  # tmp_path is 0700: nobody cannot enter
    public.chmod(0o755)
    s = Served(tmp_path, socket_dir=public, socket_group=NOBODY.pw_gid)   # nobody reads by its group
    try:
        pushing(s)
        since = s.tick
        got = as_nobody(Stepping(s), lambda: nobody_calls(s.socket_path))
        assert got[0] == ["ok", "ACTIVE"]
        for (cmd, _), (kind, message) in zip(WRITES[:4], got[1:5]):
            assert kind == "PermissionDenied"
            assert message.startswith(f"{cmd} needs root or the hfmcd service user; uid {NOBODY.pw_uid} (nobody)")
        for rc, err in got[5:]:
            assert rc == 4 and "permission denied: " in err
        assert not s.service.stop_requested and s.service.params["limits.max_torque_nm"] == 30.0
        undisturbed(s, since)
    finally:
        s.close()
        shutil.rmtree(public)
