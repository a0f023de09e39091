"""The client against a hand-made peer: the reply is written into the socket before the
request is sent (one thread, no waiting), so every odd reply can be staged."""

from __future__ import annotations

import errno
import json
import os
import socket

import pytest

from hfmcd.ipc.client import ControlClient, DaemonNotRunning, PermissionDenied, RequestRefused, resolve_socket_path
from hfmcd.ipc.protocol import DEFAULT_SOCKET_PATH


def test_socket_path_argument_then_environment_then_default(monkeypatch):
    monkeypatch.delenv("HFMCD_SOCKET", raising=False)
    assert resolve_socket_path() == DEFAULT_SOCKET_PATH == "/run/hfmcd/control.sock"
    monkeypatch.setenv("HFMCD_SOCKET", "/tmp/env.sock")
    assert resolve_socket_path() == "/tmp/env.sock"
    assert resolve_socket_path("/tmp/arg.sock") == "/tmp/arg.sock"
    monkeypatch.setenv("HFMCD_SOCKET", "")
    assert resolve_socket_path() == DEFAULT_SOCKET_PATH


@pytest.fixture
def staged(tmp_path):
    """(client, server-side socket) connected through a real listening socket."""
    path = str(tmp_path / "s.sock")
    lst = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    lst.bind(path)
    lst.listen(1)
    client = ControlClient(path, timeout_s=0.5)
    client.connect()
    peer, _ = lst.accept()
    yield client, peer
    client.close()
    peer.close()
    lst.close()


def reply(**obj) -> bytes:
    return json.dumps(obj).encode() + b"\n"


def test_result_is_returned_and_the_request_is_one_json_line(staged):
    client, peer = staged
    peer.sendall(reply(id=1, ok=True, result={"state": "STANDBY"}))
    assert client.request("param.get", name="a.b") == {"state": "STANDBY"}
    assert json.loads(peer.recv(4096)) == {"id": 1, "cmd": "param.get", "args": {"name": "a.b"}}


def test_a_reply_split_over_several_reads(staged):
    client, peer = staged
    data = reply(id=1, ok=True, result=list(range(20000)))
    peer.sendall(data)  # > one recv of 64 KiB
    assert client.request("status") == list(range(20000))


def test_error_reply_raises_with_code_message_and_data(staged):
    client, peer = staged
    peer.sendall(reply(id=1, ok=False, error={"code": "invalid_param", "message": "x = 9: too big",
                                              "data": {"name": "x"}}))
    with pytest.raises(RequestRefused) as info:
        client.request("param.set", name="x", value=9)
    assert (info.value.code, info.value.message, info.value.data) == ("invalid_param", "x = 9: too big", {"name": "x"})


def test_permission_denied_reply_raises_permission_denied(staged):
    client, peer = staged
    peer.sendall(reply(id=1, ok=False, error={"code": "permission_denied", "message": "stop needs root"}))
    with pytest.raises(PermissionDenied, match="stop needs root"):
        client.request("stop")


def test_busy_reply_with_null_id_then_close(staged):
    client, peer = staged
    peer.sendall(reply(id=None, ok=False, error={"code": "busy", "message": "too many clients (64)"}))
    peer.close()
    with pytest.raises(RequestRefused) as info:
        client.request("status")
    assert info.value.code == "busy"


def test_reply_to_another_request_is_refused(staged):
    client, peer = staged
    peer.sendall(reply(id=99, ok=True, result=1))
    with pytest.raises(RequestRefused, match="reply to request 99 while waiting for 1"):
        client.request("status")


@pytest.mark.parametrize("data", [b"not json\n", b'{"id": 1}\n', b'{"id": 1, "ok": false, "error": 3}\n'])
def test_garbage_from_the_daemon_is_refused(staged, data):
    client, peer = staged
    peer.sendall(data)
    with pytest.raises(RequestRefused):
        client.request("status")


def test_connection_closed_without_reply(staged):
    client, peer = staged
    peer.close()
    with pytest.raises(DaemonNotRunning, match="closed the connection .* without replying to stop"):
        client.request("stop")


def test_no_reply_in_time_closes_the_connection(staged):
    from hfmcd.ipc.client import DaemonTimeout

    client, peer = staged
    client.timeout_s = 0.05
    with pytest.raises(DaemonTimeout, match="no reply from hfmcd to status within 0.05 s"):
        client.request("status")
    assert client._sock is None  # a late reply must not be taken for the next request's


def test_a_stale_socket_file_is_not_running(tmp_path, monkeypatch):
    # ENXIO is what connect(2) gives for a socket file with no live socket behind it (seen
    # on a path a daemon in the vcan VM left behind); it must read as "not running", not
    # escape as a bare OSError
    def enxio(self, address):
        raise OSError(errno.ENXIO, os.strerror(errno.ENXIO))
    monkeypatch.setattr(socket.socket, "connect", enxio)
    with pytest.raises(DaemonNotRunning, match="stale socket file .*No such device or address"):
        ControlClient(str(tmp_path / "stale.sock")).request("status")


def test_other_connect_errors_are_not_hidden(tmp_path, monkeypatch):
    def eio(self, address):
        raise OSError(errno.EIO, os.strerror(errno.EIO))
    monkeypatch.setattr(socket.socket, "connect", eio)
    with pytest.raises(OSError) as info:
        ControlClient(str(tmp_path / "x.sock")).request("status")
    assert info.value.errno == errno.EIO and not isinstance(info.value, DaemonNotRunning)


def test_missing_socket_is_not_running(tmp_path):
    with pytest.raises(DaemonNotRunning, match="nothing is listening on .*none.sock"):
        ControlClient(str(tmp_path / "none.sock")).request("status")


def test_a_socket_path_too_long_is_refused_before_connecting(tmp_path, monkeypatch):
    from hfmcd.ipc.client import SocketPathError

    path = str(tmp_path / ("x" * 120))
    with pytest.raises(SocketPathError, match="at most 107"):
        ControlClient(path)
    monkeypatch.setenv("HFMCD_SOCKET", path)
    with pytest.raises(SocketPathError, match=r"--socket or \$HFMCD_SOCKET"):
        ControlClient()
