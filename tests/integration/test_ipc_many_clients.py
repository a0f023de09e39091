"""50 clients at once while a loop polls the server, with hostile ones among them: every
well-behaved request is answered correctly and in order, no poll handles more than its
budget, and the garbage, oversized and stuck clients cost only themselves.
(Timing with 50 clients is measured by bench/ipc.py, not asserted here.)"""

from __future__ import annotations

import socket
import threading
import time

from hfmcd.ipc.client import ControlClient
from hfmcd.ipc.commands import param_get, param_set
from hfmcd.ipc.server import ControlServer
from hfmcd.params.schema import ParamSpec, Schema, When

SCHEMA = Schema([ParamSpec(f"client.p{i}", int, 0, 0, 10_000, "", "one per client", "client", When.LIVE)
                 for i in range(50)])
CLIENTS, REQUESTS, BUDGET = 50, 20, 4


def test_fifty_clients_and_hostile_ones_while_the_loop_runs(tmp_path):
    params = [SCHEMA.defaults()]
    ticks = [0]

    def handle(req, peer):
        if req.cmd == "param.set":
            params[0], result = param_set(params[0], req.args["name"], req.args["value"], standby=True)
            return result
        if req.cmd == "param.get":
            return param_get(params[0], req.args["name"])
        return {"tick": ticks[0]}

    srv = ControlServer(str(tmp_path / "control.sock"), handle, max_request_bytes=4096)
    srv.open()
    failures: list[str] = []
    hostile_replies: list[bytes] = []

    def good(i: int) -> None:
        name = f"client.p{i}"
        try:
            with ControlClient(srv.path, timeout_s=30.0) as c:
                for k in range(REQUESTS // 2):
                    c.request("param.set", name=name, value=k)
                    got = c.request("param.get", name=name)["value"]
                    if got != k:  # only this client writes its parameter
                        failures.append(f"{name}: set {k}, got {got}")
        except Exception as exc:  # noqa: BLE001 - reported below
            failures.append(f"{name}: {exc!r}")

    def hostile(kind: int) -> None:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(srv.path)  # blocking: waits while the listen backlog is full
        s.settimeout(30.0)
        if kind == 0:
            s.sendall(b"\x00\xff garbage\n" * 5)
        elif kind == 1:
            s.sendall(b"{" + b" " * 10_000)          # oversized, no newline
        else:
            s.sendall(b'{"cmd": "status"')           # half a request, then silence
            s.close()
            return
        data = b""
        # garbage: the connection stays open, read its 5 error replies; oversized: closed
        while (kind == 1 or data.count(b"\n") < 5) and (chunk := s.recv(65536)):
            data += chunk
        hostile_replies.append(data)
        s.close()

    threads = [threading.Thread(target=good, args=(i,)) for i in range(CLIENTS)]
    threads += [threading.Thread(target=hostile, args=(k % 3,)) for k in range(9)]
    for t in threads:
        t.start()
    max_handled = 0
    try:
        while any(t.is_alive() for t in threads):
            ticks[0] += 1
            max_handled = max(max_handled, srv.poll(time.monotonic_ns(), budget_requests=BUDGET, timeout_s=0.002))
        stats = srv.stats()
    finally:
        srv.close()
        for t in threads:
            t.join()
    assert failures == []
    assert max_handled <= BUDGET
    # 3 garbage clients x 5 lines, and the 3 half requests (cut off by EOF: not JSON)
    assert stats["errors"]["too_large"] == 3 and stats["errors"]["bad_request"] == 3 * 5 + 3
    assert stats["requests"] >= CLIENTS * REQUESTS
    assert stats["errors"]["internal"] == 0 and stats["handler_errors"] == 0
    assert stats["accepted"] == len(threads) and stats["rejected_busy"] == 0
    assert stats["dropped_slow"] == 0 and stats["dropped_idle"] == 0
    assert all(params[0][f"client.p{i}"] == REQUESTS // 2 - 1 for i in range(CLIENTS))
    kinds = sorted((r.count(b'"bad_request"'), r.count(b'"too_large"')) for r in hostile_replies)
    assert kinds == [(0, 1)] * 3 + [(5, 0)] * 3
