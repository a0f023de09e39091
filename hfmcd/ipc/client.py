"""Client of the control socket (what the `hfmcd` commands other than `run` use).

    with ControlClient() as c:          # $HFMCD_SOCKET, else /run/hfmcd/control.sock
        print(c.request("status"))
        c.request("param.set", name="feedforward.alpha", value=1.2)

Failures raise, each a subclass of HfmcdError and of the built-in that fits:
DaemonNotRunning (ConnectionError: no socket, or nobody listening), PermissionDenied
(PermissionError: the socket's mode, or the daemon's privilege check), DaemonTimeout
(TimeoutError: no reply within ``timeout_s``) and RequestRefused (RuntimeError: any other
error reply, with its ``code``). A path no Unix socket can have (longer than 107 bytes)
raises SocketPathError (a ConfigError) when the client is made.
"""

from __future__ import annotations

import errno
import itertools
import os
import socket
import time
from typing import Any

from hfmcd.errors import HfmcdError
from hfmcd.ipc.protocol import (
    DEFAULT_SOCKET_PATH, SOCKET_ENV, ErrorCode, RequestRefused, SocketPathError, check_socket_path, decode_reply,
    encode_request,
)

__all__ = ["ControlClient", "DaemonNotRunning", "DaemonTimeout", "PermissionDenied",
           "RequestRefused", "SocketPathError", "resolve_socket_path"]

MAX_REPLY_BYTES = 16 * 1024 * 1024
_CONNECT_RETRY_S = 0.005


class DaemonNotRunning(HfmcdError, ConnectionError):
    """Nothing is serving the control socket (or it went away before replying)."""


class PermissionDenied(HfmcdError, PermissionError):
    """The socket or the daemon refused this user."""


class DaemonTimeout(HfmcdError, TimeoutError):
    """The daemon accepted the connection but did not reply in time."""


def resolve_socket_path(path: str | os.PathLike[str] | None = None) -> str:
    """``path`` if given, else $HFMCD_SOCKET if set and non-empty, else the default."""
    if path:
        return os.fspath(path)
    return os.environ.get(SOCKET_ENV) or DEFAULT_SOCKET_PATH


class ControlClient:
    """One connection to the daemon; requests are sent one at a time, in order."""

    def __init__(self, path: str | os.PathLike[str] | None = None, timeout_s: float = 2.0) -> None:
        self.path = check_socket_path(resolve_socket_path(path))
        self.timeout_s = timeout_s
        self._sock: socket.socket | None = None
        self._buf = bytearray()
        self._ids = itertools.count(1)

    def connect(self) -> None:
        if self._sock is not None:
            return
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(self.timeout_s)
        deadline = time.monotonic() + self.timeout_s
        try:
            while True:
                try:
                    sock.connect(self.path)
                    break
                except BlockingIOError:
                    # a Unix socket's listen backlog is full (many clients at once, or a
                    # stalled daemon): it fails with EAGAIN at once rather than waiting
                    if time.monotonic() >= deadline:
                        raise socket.timeout from None
                    time.sleep(_CONNECT_RETRY_S)
        except (FileNotFoundError, ConnectionRefusedError) as exc:
            sock.close()
            raise DaemonNotRunning(f"hfmcd is not running: nothing is listening on {self.path} "
                                   f"({exc.strerror}); start it with 'systemctl start hfmcd' "
                                   f"or give the socket with --socket or ${SOCKET_ENV}") from None
        except PermissionError:
            sock.close()
            raise PermissionDenied(f"permission denied on {self.path}: only root and members of "
                                   "the socket's group (hfmcd) may use the control socket") from None
        except socket.timeout:
            sock.close()
            raise DaemonTimeout(f"hfmcd did not accept a connection on {self.path} within "
                                f"{self.timeout_s:g} s (the daemon may be stalled)") from None
        except OSError as exc:
            sock.close()
            if exc.errno != errno.ENXIO:
                raise
            # a socket file with no live socket behind it (left by a daemon in another mount
            # namespace or VM, or on a filesystem that cannot carry sockets)
            raise DaemonNotRunning(f"hfmcd is not running: {self.path} is a stale socket file "
                                   f"({exc.strerror}); start it with 'systemctl start hfmcd' "
                                   f"or give the socket with --socket or ${SOCKET_ENV}") from None
        self._sock = sock

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self._buf.clear()

    def __enter__(self) -> ControlClient:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def request(self, cmd: str, **args: Any) -> Any:
        """Send one request and return its ``result``; raise on an error reply."""
        self.connect()
        assert self._sock is not None
        rid = next(self._ids)
        deadline = time.monotonic() + self.timeout_s
        try:
            self._sock.sendall(encode_request(rid, cmd, args))
        except (BrokenPipeError, ConnectionResetError):
            pass  # the daemon closed at once (busy, or stopping): its reason may be buffered
        except socket.timeout:
            raise self._timeout(cmd) from None
        reply = decode_reply(self._read_line(deadline, cmd))
        if reply.get("id") not in (rid, None):
            self.close()
            raise RequestRefused(ErrorCode.BAD_REQUEST, f"reply to request {reply.get('id')!r} "
                                                        f"while waiting for {rid}")
        if reply["ok"]:
            return reply.get("result")
        err = reply["error"]
        code, message = err["code"], str(err.get("message", ""))
        if code == ErrorCode.PERMISSION_DENIED:
            raise PermissionDenied(message)
        raise RequestRefused(code, message, err.get("data"), reply.get("id"))

    def _read_line(self, deadline: float, cmd: str) -> bytes:
        assert self._sock is not None
        while True:
            i = self._buf.find(b"\n")
            if i >= 0:
                line = bytes(self._buf[:i + 1])
                del self._buf[:i + 1]
                return line
            if len(self._buf) > MAX_REPLY_BYTES:
                self.close()
                raise RequestRefused(ErrorCode.TOO_LARGE, f"reply longer than {MAX_REPLY_BYTES} bytes")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise self._timeout(cmd)
            self._sock.settimeout(remaining)
            try:
                data = self._sock.recv(65536)
            except socket.timeout:
                raise self._timeout(cmd) from None
            except ConnectionResetError:
                data = b""
            if not data:
                self.close()
                raise DaemonNotRunning(f"hfmcd closed the connection on {self.path} without "
                                       f"replying to {cmd} (it may be stopping)")
            self._buf += data

    def _timeout(self, cmd: str) -> DaemonTimeout:
        self.close()  # a late reply would be taken for the next request's
        return DaemonTimeout(f"no reply from hfmcd to {cmd} within {self.timeout_s:g} s on "
                             f"{self.path} (the daemon may be stalled)")
