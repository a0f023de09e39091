"""Requests a lenient JSON parser would misread, against a real daemon session (the
simulated chair, its control service on a real socket): a key given twice does not stop
the daemon, a number beyond float range is refused by name and is not a daemon bug
(``internal``), and the assist carries on through both."""

from __future__ import annotations

import json
import socket

from test_service_support import Served, pushing, served  # noqa: F401 - served is a fixture

from hfmcd.types import SafetyState


def exchange(s: Served, lines: list[bytes]) -> list[dict]:
    """Send ``lines`` on one connection while the loop steps; their replies."""
    def talk() -> list[dict]:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as c:
            c.settimeout(10.0)
            c.connect(s.socket_path)
            c.sendall(b"".join(lines))
            data = b""
            while data.count(b"\n") < len(lines) and (chunk := c.recv(65536)):
                data += chunk
        return [json.loads(x) for x in data.splitlines()]
    return s.meanwhile(talk)


def test_a_duplicate_cmd_key_does_not_stop_the_daemon_and_a_huge_number_is_not_internal(served):
    s = served()
    pushing(s)
    alpha = s.service.params["feedforward.alpha"]
    replies = exchange(s, [
        b'{"id": 1, "cmd": "status", "cmd": "stop"}\n',   # last-wins would be a stop
        b'{"id": 2, "cmd": "param.set", "args": {"name": "feedforward.alpha", "value": 1' + b"0" * 400 + b'}}\n',
        b'{"id": 3, "cmd": "param.set", "args": {"name": "feedforward.alpha", "value": 1e400}}\n',
        b'{"id": 4, "cmd": "status"}\n',
    ])
    assert [r["error"]["code"] for r in replies[:3]] == ["duplicate_key", "number_too_large", "number_too_large"]
    assert "key 'cmd' appears more than once" in replies[0]["error"]["message"]
    assert replies[3]["ok"] and replies[3]["result"]["state"] == "ACTIVE"
    assert not s.service.stop_requested
    assert s.service.params["feedforward.alpha"] == alpha
    errors = s.service.server.stats()["errors"]
    assert errors["internal"] == 0 and s.service.server.stats()["handler_errors"] == 0
    s.run_for(0.1)
    assert s.outputs[-1].safety.state == SafetyState.ACTIVE
