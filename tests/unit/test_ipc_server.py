"""The control server on a real Unix socket, driven by hand: one thread, the test calls
poll() like the loop does, with a simulated clock for the timeouts. Nothing sleeps: a Unix
socket delivers in the kernel at send time, so after a client's send the next poll sees it.
"""

from __future__ import annotations

import json
import os
import socket
import stat

import pytest

from hfmcd.errors import ParameterError
from hfmcd.ipc.peercred import Peer
from hfmcd.ipc.protocol import EncodedJSON, Privilege, RequestRefused
from hfmcd.ipc.server import ControlServer, PendingReply, SocketInUse

MS = 1_000_000
S = 1_000_000_000


class Recorder:
    """A fake daemon: answers status, refuses on demand, remembers what it was asked."""

    def __init__(self):
        self.calls: list[tuple[str, dict, Peer]] = []
        self.result: object = {"state": "STANDBY"}

    def __call__(self, req, peer):
        self.calls.append((req.cmd, req.args, peer))
        if req.cmd == "reset":
            raise RequestRefused("refused", "the chair is moving (0.4 m/s); reset only at standstill")
        if req.cmd == "param.set":
            raise ParameterError(req.args["name"], req.args["value"], "must be a number in [0.0, 3.0]")
        if req.cmd == "param.save":
            raise OSError(30, "Read-only file system")
        if req.cmd == "param.diff":
            return {"not json": object()}
        return self.result


def peer_with(priv: Privilege):
    return lambda sock: Peer(1, 1000, 1000, priv)


@pytest.fixture
def handler():
    return Recorder()


@pytest.fixture
def make_server(tmp_path, handler):
    servers = []

    def make(**kw) -> ControlServer:
        kw.setdefault("peer_lookup", peer_with(Privilege.WRITE))
        srv = ControlServer(str(tmp_path / "control.sock"), kw.pop("handler", handler), **kw)
        srv.open()
        servers.append(srv)
        return srv

    yield make
    for s in servers:
        s.close()


class Conn:
    """A raw client socket; reads what is there without blocking."""

    def __init__(self, path: str):
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.connect(path)
        self.sock.setblocking(False)
        self.buf = b""
        self.eof = False

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def request(self, rid, cmd, **args) -> None:
        self.send(json.dumps({"id": rid, "cmd": cmd, "args": args}).encode() + b"\n")

    def replies(self) -> list[dict]:
        while True:
            try:
                data = self.sock.recv(1 << 20)
            except BlockingIOError:
                break
            except ConnectionResetError:
                data = b""
            if not data:
                self.eof = True
                break
            self.buf += data
        *lines, self.buf = self.buf.split(b"\n")
        return [json.loads(line) for line in lines]

    def close(self):
        self.sock.close()


def test_request_reply_round_trip(make_server, handler):
    srv = make_server()
    c = Conn(srv.path)
    c.request("a1", "status")
    assert srv.poll(0) == 1
    assert c.replies() == [{"id": "a1", "ok": True, "result": {"state": "STANDBY"}}]
    assert [(cmd, args) for cmd, args, _ in handler.calls] == [("status", {})]
    assert srv.stats()["clients"] == 1 and srv.stats()["requests"] == 1


def test_pipelined_requests_answered_in_order_within_the_budget(make_server):
    srv = make_server()
    c = Conn(srv.path)
    for i in range(10):
        c.request(i, "status")
    handled = [srv.poll(0, budget_requests=4) for _ in range(4)]
    assert handled == [4, 4, 2, 0]
    assert [r["id"] for r in c.replies()] == list(range(10))


def test_time_budget_stops_after_the_request_that_spends_it(make_server):
    """budget_ns=0 is spent by the first request: one per poll, never none."""
    srv = make_server()
    c = Conn(srv.path)
    for i in range(3):
        c.request(i, "status")
    assert [srv.poll(0, budget_requests=4, budget_ns=0) for _ in range(4)] == [1, 1, 1, 0]
    assert [r["id"] for r in c.replies()] == [0, 1, 2]


def test_budget_is_shared_round_robin_between_clients(make_server, handler):
    srv = make_server()
    a, b = Conn(srv.path), Conn(srv.path)
    srv.poll(0)  # accept both
    for i in range(3):
        a.request(f"a{i}", "status")
        b.request(f"b{i}", "status")
    assert srv.poll(0, budget_requests=2) == 2
    assert [r["id"] for r in a.replies()] == ["a0"] and [r["id"] for r in b.replies()] == ["b0"]


def test_a_malformed_request_gets_an_error_and_the_connection_stays_usable(make_server):
    srv = make_server()
    c = Conn(srv.path)
    c.send(b'{not json\n{"id": 2, "cmd": "nope"}\n{"id": 3, "cmd": "param.get"}\n\n{"id": 4, "cmd": "status"}\n')
    while srv.poll(0):
        pass
    replies = c.replies()
    assert [(r["id"], r["ok"], r.get("error", {}).get("code")) for r in replies] == [
        (None, False, "bad_request"), (2, False, "unknown_command"), (3, False, "bad_request"), (4, True, None)]
    assert srv.stats()["errors"]["bad_request"] == 2 and not c.eof


def test_oversized_line_without_newline_is_refused_before_it_ends(make_server):
    srv = make_server(max_request_bytes=1024)
    c = Conn(srv.path)
    c.send(b'{"cmd": "status", "pad": "' + b"x" * 2000)
    srv.poll(0)
    [reply] = c.replies()
    assert reply["error"]["code"] == "too_large" and "1024 bytes" in reply["error"]["message"]
    c.replies()
    assert c.eof and srv.client_count == 0


def test_oversized_complete_line_after_a_good_one(make_server, handler):
    srv = make_server(max_request_bytes=1024)
    c = Conn(srv.path)
    c.send(b'{"id": 1, "cmd": "status"}\n{"id": 2, "pad": "' + b"x" * 1500 + b'"}\n{"id": 3, "cmd": "status"}\n')
    while srv.poll(0):
        pass
    replies = c.replies()
    assert [(r["id"], r.get("error", {}).get("code")) for r in replies] == [(1, None), (None, "too_large")]
    assert c.eof and len(handler.calls) == 1  # nothing after the oversized line is read


def test_request_without_final_newline_before_eof_is_answered(make_server):
    """`printf '{"cmd":"status"}' | socat - UNIX-CONNECT:...` works."""
    srv = make_server()
    c = Conn(srv.path)
    c.send(b'{"id": 5, "cmd": "status"}')
    c.sock.shutdown(socket.SHUT_WR)
    srv.poll(0)
    srv.poll(0)
    assert [r["id"] for r in c.replies()] == [5]
    assert c.eof and srv.client_count == 0


def test_handler_refusal_parameter_error_and_bugs_become_error_replies(make_server):
    srv = make_server()
    c = Conn(srv.path)
    c.request(1, "reset")
    c.request(2, "param.set", name="feedforward.alpha", value=9)
    c.request(3, "param.save")
    c.request(4, "param.diff")
    c.request(5, "status")
    while srv.poll(0):
        pass
    r = {x["id"]: x for x in c.replies()}
    assert r[1]["error"] == {"code": "refused", "message": "the chair is moving (0.4 m/s); reset only at standstill"}
    assert r[2]["error"]["code"] == "invalid_param"
    assert r[2]["error"]["message"] == "feedforward.alpha = 9: must be a number in [0.0, 3.0]"
    assert r[2]["error"]["data"] == {"name": "feedforward.alpha", "value": 9, "allowed": "must be a number in [0.0, 3.0]"}
    assert r[3]["error"]["code"] == "internal" and "OSError" in r[3]["error"]["message"]
    assert r[4]["error"]["code"] == "internal" and "not serialisable" in r[4]["error"]["message"]
    assert r[5]["ok"]  # and the server carries on
    assert srv.stats()["handler_errors"] == 2


@pytest.mark.parametrize("cmd, args", [
    ("param.set", {"name": "feedforward.alpha", "value": 1.0}), ("param.save", {}), ("mode", {"mode": "off"}),
    ("reset", {}), ("stop", {}), ("param.load_profile", {"name": "anna"}), ("param.save_profile", {"name": "a"}),
])
def test_a_reader_may_not_write_and_the_daemon_never_sees_it(make_server, handler, cmd, args):
    srv = make_server(peer_lookup=peer_with(Privilege.READ))
    c = Conn(srv.path)
    c.request(1, cmd, **args)
    c.request(2, "status")
    while srv.poll(0):
        pass
    denied, ok = c.replies()
    assert denied["error"]["code"] == "permission_denied"
    assert denied["error"]["message"].startswith(f"{cmd} needs root or the hfmcd service user; uid 1000")
    assert "may only read status and parameters" in denied["error"]["message"]
    assert ok["ok"] and [call[0] for call in handler.calls] == ["status"]


def test_a_stranger_may_not_even_read(make_server, handler):
    srv = make_server(peer_lookup=peer_with(Privilege.NONE))
    c = Conn(srv.path)
    c.request(1, "status")
    srv.poll(0)
    [r] = c.replies()
    assert r["error"]["code"] == "permission_denied" and "is not a member" in r["error"]["message"]
    assert handler.calls == []


def test_clients_beyond_the_limit_get_busy_and_are_closed(make_server):
    srv = make_server(max_clients=2)
    a, b = Conn(srv.path), Conn(srv.path)
    srv.poll(0)
    c = Conn(srv.path)
    srv.poll(0)
    [r] = c.replies()
    assert r["error"]["code"] == "busy" and c.eof
    a.request(1, "status")
    srv.poll(0)
    assert a.replies()[0]["ok"] and srv.stats()["rejected_busy"] == 1
    b.close()
    srv.poll(0)  # b's EOF frees its slot
    d = Conn(srv.path)
    d.request(1, "status")
    srv.poll(0)
    srv.poll(0)
    assert d.replies()[0]["ok"]


def test_idle_client_is_dropped_after_the_timeout(make_server):
    srv = make_server(client_timeout_s=10.0)
    c = Conn(srv.path)
    srv.poll(0)
    srv.poll(9 * S)
    assert srv.client_count == 1
    srv.poll(10 * S + 200 * MS)  # the sweep runs every 100 ms
    assert srv.client_count == 0 and srv.stats()["dropped_idle"] == 1
    c.replies()
    assert c.eof


def test_client_that_does_not_read_is_held_then_dropped(make_server, handler):
    """Replies of 10 kB, 200 requests pipelined, none read: the kernel buffer fills, the
    server stops answering this client (held, not growing), then drops it as stuck."""
    handler.result = {"blob": "x" * 10_000}
    srv = make_server(client_timeout_s=5.0)
    stuck = Conn(srv.path)
    other = Conn(srv.path)
    for i in range(200):
        stuck.request(i, "status")
    for _ in range(100):
        srv.poll(0)
    assert srv.client_count == 2 and len(handler.calls) < 200
    answered = len(handler.calls)
    other.request("o", "status")
    srv.poll(1 * S)
    assert [r["id"] for r in other.replies()] == ["o"]  # others are served meanwhile
    srv.poll(6 * S)
    assert srv.client_count == 1 and srv.stats()["dropped_slow"] == 1
    assert len(handler.calls) == answered + 1


def test_reply_backlog_bound_drops_the_client(make_server, handler):
    handler.result = {"blob": "x" * 600_000}
    srv = make_server(max_reply_backlog_bytes=256 * 1024)
    c = Conn(srv.path)
    c.request(1, "status")
    c.request(2, "status")
    srv.poll(0)
    assert srv.client_count == 0 and srv.stats()["dropped_slow"] == 1
    c.close()


def test_client_vanishing_mid_reply_harms_nothing(make_server, handler):
    handler.result = {"blob": "x" * 500_000}
    srv = make_server()
    c = Conn(srv.path)
    c.request(1, "status")
    srv.poll(0)
    c.close()
    for _ in range(3):
        srv.poll(0)
    assert srv.client_count == 0
    d = Conn(srv.path)
    handler.result = {"state": "ACTIVE"}
    d.request(2, "status")
    srv.poll(0)
    srv.poll(0)
    assert d.replies() == [{"id": 2, "ok": True, "result": {"state": "ACTIVE"}}]


def test_socket_file_mode_group_and_removal(tmp_path, handler):
    if os.geteuid() != 0:
        pytest.skip("giving the socket another group (nogroup) needs root")
    path = str(tmp_path / "s.sock")
    srv = ControlServer(path, handler, socket_group=65534)
    with srv:
        st = os.stat(path)
        assert stat.S_ISSOCK(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o660 and st.st_gid == 65534
    assert not os.path.exists(path)


def test_a_live_server_on_the_path_is_not_replaced(make_server, handler):
    first = make_server()
    second = ControlServer(first.path, handler)
    with pytest.raises(SocketInUse, match="another process is serving"):
        second.open()
    c = Conn(first.path)  # the first still serves
    c.request(1, "status")
    first.poll(0)
    assert c.replies()[0]["ok"]


def test_a_stale_socket_is_removed(tmp_path, handler):
    path = str(tmp_path / "s.sock")
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(path)
    dead.close()  # the file stays, nobody listens: a crashed daemon's leftover
    with ControlServer(path, handler, peer_lookup=peer_with(Privilege.READ)) as srv:
        c = Conn(path)
        c.request(1, "status")
        srv.poll(0)
        assert c.replies()[0]["ok"]


def test_a_file_that_is_not_a_socket_is_left_alone(tmp_path, handler):
    path = tmp_path / "s.sock"
    path.write_text("precious")
    with pytest.raises(SocketInUse, match="is not a socket"):
        ControlServer(str(path), handler).open()
    assert path.read_text() == "precious"


def test_close_does_not_remove_a_socket_that_replaced_ours(tmp_path, handler):
    path = str(tmp_path / "s.sock")
    srv = ControlServer(path, handler)
    srv.open()
    os.unlink(path)
    other = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    other.bind(path)
    srv.close()
    assert os.path.exists(path)
    other.close()


def test_real_peer_credentials_root_may_write(tmp_path, handler):
    """No injected lookup: SO_PEERCRED of this (root) process gives WRITE."""
    if os.geteuid() != 0:
        pytest.skip("needs root: the default policy lets uid 0 and the daemon's uid write")
    with ControlServer(str(tmp_path / "s.sock"), handler) as srv:
        c = Conn(srv.path)
        c.request(1, "stop")
        srv.poll(0)
        assert c.replies()[0]["ok"]
        [(_, _, peer)] = handler.calls
        assert (peer.pid, peer.uid, peer.privilege) == (os.getpid(), 0, Privilege.WRITE)


def test_poll_before_open_is_a_programming_error(tmp_path, handler):
    with pytest.raises(RuntimeError):
        ControlServer(str(tmp_path / "s"), handler).poll(0)


def test_encoded_result_is_spliced_unchanged(make_server, handler):
    handler.result = EncodedJSON.of({"state": "ACTIVE", "speed_m_s": 0.25})
    srv = make_server()
    c = Conn(srv.path)
    c.request({"n": 1}, "status")
    c.request(2, "status")
    srv.poll(0)
    assert c.replies() == [{"id": {"n": 1}, "ok": True, "result": {"state": "ACTIVE", "speed_m_s": 0.25}},
                           {"id": 2, "ok": True, "result": {"state": "ACTIVE", "speed_m_s": 0.25}}]


def test_pending_reply_answers_at_a_later_tick_and_keeps_the_order(make_server):
    """reset: the safety decision comes from the next core.step, so the reply waits for it."""
    pending: list[PendingReply] = []

    def handle(req, peer):
        if req.cmd == "reset":
            pending.append(PendingReply())
            return pending[-1]
        return {"cmd": req.cmd}

    srv = make_server(handler=handle)
    a, b = Conn(srv.path), Conn(srv.path)
    a.request(1, "reset")
    a.request(2, "status")   # must wait behind the pending reset
    b.request(3, "status")   # another client is not held up
    for _ in range(3):
        srv.poll(0)
    assert a.replies() == [] and [r["id"] for r in b.replies()] == [3]
    assert not pending[0].done and pending[0].cmd == "reset"
    pending[0].refuse("refused", "the chair is moving")  # the daemon, a tick later
    assert pending[0].done
    srv.poll(0)
    assert [(r["id"], r["ok"]) for r in a.replies()] == [(1, False), (2, True)]
    with pytest.raises(RuntimeError, match="given twice"):
        pending[0].resolve({})


def test_pending_reply_to_a_client_that_left_is_dropped_quietly(make_server):
    pending: list[PendingReply] = []
    srv = make_server(handler=lambda req, peer: pending.append(PendingReply()) or pending[-1])
    c = Conn(srv.path)
    c.request(1, "param.save")
    c.sock.shutdown(socket.SHUT_WR)
    srv.poll(0)
    assert srv.client_count == 1  # EOF, but a reply is still owed
    c.close()
    srv.poll(0)
    pending[0].resolve({"saved": True})  # no error, nobody to tell: the send fails, the slot is freed
    srv.poll(0)
    assert srv.client_count == 0 and pending[0].client_gone


def test_pending_client_is_not_idle(make_server):
    pending: list[PendingReply] = []
    srv = make_server(handler=lambda req, peer: pending.append(PendingReply()) or pending[-1],
                      client_timeout_s=1.0)
    c = Conn(srv.path)
    c.request(1, "identify")
    srv.poll(0)
    srv.poll(5 * S)
    assert srv.client_count == 1
    pending[0].resolve({"J_theta": 9.1})
    assert c.replies() == [{"id": 1, "ok": True, "result": {"J_theta": 9.1}}]


def test_pending_reply_resolved_before_it_is_returned_is_a_programming_error():
    with pytest.raises(RuntimeError, match="after the handler has returned it"):
        PendingReply().resolve(1)


@pytest.mark.parametrize("line, code", [
    (b'{"id": 1, "cmd": "status", "cmd": "stop"}\n', "duplicate_key"),
    (b'{"id": 2, "cmd": "param.set", "args": {"name": "feedforward.alpha", "value": 1' + b"0" * 400 + b'}}\n',
     "number_too_large"),
])
def test_duplicate_keys_and_huge_numbers_never_reach_the_daemon(make_server, handler, line, code):
    srv = make_server()
    c = Conn(srv.path)
    c.send(line)
    c.request(3, "status")   # the connection stays usable
    srv.poll(0)
    first, second = c.replies()
    assert first["ok"] is False and first["error"]["code"] == code and first["id"] is None
    assert second == {"id": 3, "ok": True, "result": {"state": "STANDBY"}}
    assert [cmd for cmd, _, _ in handler.calls] == ["status"]
    assert srv.stats()["errors"][code] == 1 and srv.stats()["errors"]["internal"] == 0


# -- slots: no reader can crowd out the operator --------------------------------------------

ROOT = Peer(1, 0, 0, Privilege.WRITE)


def reader(uid: int) -> Peer:
    return Peer(4000 + uid, uid, 1000, Privilege.READ)


@pytest.fixture
def queued_peers():
    """peer_lookup that hands out the queued peers in connection order (accept order)."""
    from collections import deque

    peers: deque[Peer] = deque()
    return peers, lambda sock: peers.popleft()


def connect_as(srv, peers, peer) -> Conn:
    peers.append(peer)
    c = Conn(srv.path)
    srv.poll(0)
    return c


def test_one_reader_holding_every_connection_cannot_lock_out_root(make_server, handler, queued_peers):
    peers, lookup = queued_peers
    srv = make_server(peer_lookup=lookup)   # 64 slots: a reader may hold 8
    conns = [connect_as(srv, peers, reader(1000)) for _ in range(64)]
    assert srv.client_count == 8
    refused = [c.replies() for c in conns[8:]]
    assert all(r[0]["error"]["code"] == "busy" and c.eof for r, c in zip(refused, conns[8:]))
    assert "uid 1000" in refused[0][0]["error"]["message"]
    assert "the most a user who may only read may hold" in refused[0][0]["error"]["message"]
    assert srv.stats()["rejected_per_user"] == 56 == srv.stats()["rejected_busy"]
    op = connect_as(srv, peers, ROOT)
    op.request(1, "mode", mode="off")
    srv.poll(0)
    assert op.replies() == [{"id": 1, "ok": True, "result": {"state": "STANDBY"}}]
    assert handler.calls[-1][0] == "mode"


def test_readers_together_leave_the_reserved_slots_to_writers(make_server, queued_peers):
    peers, lookup = queued_peers
    srv = make_server(peer_lookup=lookup, max_clients=8, reserved_write_slots=2, max_clients_per_user=4)
    readers = [connect_as(srv, peers, reader(uid))    # the 6 slots open to readers
               for uid in (1000, 1000, 1000, 1001, 1001, 1001)]
    late = connect_as(srv, peers, reader(1002))
    [r] = late.replies()
    assert r["error"]["code"] == "busy" and "kept for root and the service user" in r["error"]["message"]
    writers = [connect_as(srv, peers, ROOT) for _ in range(2)]
    assert srv.client_count == 8 and srv.stats()["rejected_reserved"] == 1
    full = Conn(srv.path)   # writers are bounded by the total only (refused before its peer is looked up)
    srv.poll(0)
    [r] = full.replies()
    assert r["error"]["code"] == "busy" and "too many clients (8)" in r["error"]["message"]
    writers[0].close()
    srv.poll(0)                                      # a writer's slot frees: still not a reader's
    [r] = connect_as(srv, peers, reader(1002)).replies()
    assert r["error"]["code"] == "busy"
    assert srv.stats()["rejected_reserved"] == 2 and srv.stats()["rejected_busy"] == 3
    assert srv.client_count == 7 and all(not c.replies() and not c.eof for c in readers)


def test_a_reader_leaving_frees_its_slot_for_the_same_user(make_server, queued_peers):
    peers, lookup = queued_peers
    srv = make_server(peer_lookup=lookup, max_clients_per_user=2)
    a, _b = connect_as(srv, peers, reader(1000)), connect_as(srv, peers, reader(1000))
    assert connect_as(srv, peers, reader(1000)).replies()[0]["error"]["code"] == "busy"
    a.close()
    srv.poll(0)
    c = connect_as(srv, peers, reader(1000))
    c.request(1, "status")
    srv.poll(0)
    assert c.replies()[0]["ok"] and srv.client_count == 2


def test_slot_limits_are_checked():
    with pytest.raises(ValueError, match="reserved_write_slots"):
        ControlServer("/tmp/x.sock", lambda r, p: None, max_clients=4, reserved_write_slots=4)
    with pytest.raises(ValueError, match="max_clients_per_user"):
        ControlServer("/tmp/x.sock", lambda r, p: None, max_clients_per_user=0)


# -- deadlines: trickled bytes do not keep a slot -------------------------------------------

@pytest.mark.parametrize("first, trickle", [
    (b'{"cmd": "status"', b" "),    # a request that never ends
    (b"", b"\n"),                    # blank lines: not requests
    (b"", b"nonsense\n"),            # malformed lines: answered, but not requests
])
def test_a_client_trickling_without_completing_a_request_loses_its_slot(make_server, handler, first, trickle):
    srv = make_server(client_timeout_s=10.0)
    c = Conn(srv.path)
    c.send(first)
    srv.poll(0)
    for t in (4, 8):                  # a byte (or a line) every 4 s: inside any idle timer
        c.send(trickle)
        srv.poll(t * S)
        assert srv.client_count == 1
    c.send(trickle)
    srv.poll(12 * S)                  # 10 s after connecting, whatever came meanwhile
    assert srv.client_count == 0 and srv.stats()["dropped_idle"] == 1
    assert handler.calls == []


def test_a_client_making_requests_keeps_its_slot(make_server, handler):
    srv = make_server(client_timeout_s=10.0)
    c = Conn(srv.path)
    srv.poll(0)
    for t in range(4, 40, 4):         # a request every 4 s, for 36 s
        c.request(t, "status")
        srv.poll(t * S)
        assert c.replies()[0]["id"] == t
    srv.poll(45 * S)                  # then 9 s of nothing: still within the deadline
    assert srv.client_count == 1
    srv.poll(46 * S + 200 * MS)       # 10 s after its last request
    assert srv.client_count == 0 and len(handler.calls) == 9


def test_a_client_reading_its_reply_a_little_at_a_time_loses_its_slot(make_server, handler):
    """The reply's deadline runs from its queueing: a client that reads a large reply bit
    by bit, each bit inside any stall timer, is dropped at that deadline."""
    handler.result = {"blob": "x" * 800_000}   # more than the socket buffers hold
    srv = make_server(client_timeout_s=10.0)
    c = Conn(srv.path)
    c.request(1, "status")
    srv.poll(0)
    kept = []
    for t in (3, 6, 9, 12):          # 64 KiB every 3 s
        c.sock.recv(64 * 1024)
        srv.poll(t * S)
        kept.append(srv.client_count)
    assert kept == [1, 1, 1, 0] and srv.stats()["dropped_slow"] == 1
