"""The control socket's server: non-blocking, polled by the loop at a tick boundary.

No thread: a thread doing work beside the loop costs the loop its timing (the GIL is
handed over only every 5 ms, DESIGN.md section 7). Instead the loop calls :meth:`poll`
once per tick (or every N ticks). One poll

1. asks the selector which sockets are ready, with a zero timeout (one ``epoll_wait``);
2. accepts at most :data:`ACCEPTS_PER_POLL` new clients, each into a slot it may take (see
   below; without one it gets a ``busy`` reply and is closed); the rest wait in the
   listen backlog;
3. reads what each ready client has sent (one ``recv`` each, never blocking);
4. handles at most ``budget_requests`` complete lines (or what fits in ``budget_ns``),
   round robin over clients: parse, check the peer's privilege against the command
   table, call the daemon's ``handler(request, peer)`` — in the loop thread, so a change
   it makes lands exactly at a tick boundary — and queue the reply;
5. writes what each socket accepts.

Slots: at most ``max_clients`` connections; ``reserved_write_slots`` of them only a peer
that may write (root, the service user) may take, and a peer that may only read holds at
most ``max_clients_per_user`` at once (counted by uid). So no reader, nor all readers
together, can keep the operator from ``hfmcd mode off`` or ``hfmcd stop``.

Every misbehaviour costs at most the client its connection: a line over
``max_request_bytes`` gets ``too_large`` and a close; a client must complete each request
(a line that parses) within ``client_timeout_s`` of connecting or of its previous
request, and read each reply within ``client_timeout_s`` of its queueing. Both are
deadlines, not idle timers: bytes trickled without completing a request, blank lines
and malformed lines do not move them. Its reply backlog is bounded by
``max_reply_backlog_bytes``; a handler exception becomes an ``internal`` reply and is
counted. The loop never waits on a client.
"""

from __future__ import annotations

import errno
import logging
import os
import selectors
import socket
import stat
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from hfmcd.errors import HfmcdError, ParameterError
from hfmcd.ipc.peercred import AccessPolicy, Peer, identify_peer, resolve_group
from hfmcd.ipc.protocol import (
    MAX_REQUEST_BYTES, ErrorCode, Privilege, Request, RequestRefused, check_socket_path, encode_line,
    encode_ok_reply, error_reply, parse_request,
)

log = logging.getLogger("hfmcd.ipc")

Handler = Callable[[Request, Peer], Any]
PeerLookup = Callable[[socket.socket], Peer]

ACCEPTS_PER_POLL = 2  # ~1000 connections/s at 500 Hz; more wait in the listen backlog
RECV_BYTES = 64 * 1024
_SWEEP_NS = 100_000_000  # look for timed-out clients every 100 ms, not every tick
_HOLD_BYTES = 64 * 1024  # stop answering a client whose unsent replies exceed this


class SocketInUse(HfmcdError, OSError):
    """Another process is already serving the control socket path."""


class _Client:
    __slots__ = ("sock", "peer", "inbuf", "outbuf", "request_deadline_ns", "reply_deadline_ns", "eof",
                 "closing", "queued", "mask", "pending")

    def __init__(self, sock: socket.socket, peer: Peer, deadline_ns: int) -> None:
        self.sock = sock
        self.peer = peer
        self.inbuf = bytearray()
        self.outbuf = bytearray()
        self.request_deadline_ns = deadline_ns  # the next request must be complete by then
        self.reply_deadline_ns = deadline_ns    # what waits in outbuf must be read by then
        self.eof = False       # the client shut down its sending side
        self.closing = False   # close once outbuf is sent (after too_large)
        self.queued = False    # in the server's ready queue
        self.mask = selectors.EVENT_READ
        self.pending: PendingReply | None = None  # a reply the daemon gives later

    def take_line(self) -> bytes | None:
        """The next complete request line, or at EOF the unterminated rest."""
        buf = self.inbuf
        i = buf.find(b"\n")
        if i >= 0:
            line = bytes(buf[:i + 1])
            del buf[:i + 1]
            return line
        if self.eof and buf.strip():
            line = bytes(buf)
            buf.clear()
            return line
        return None

    def has_line(self) -> bool:
        return b"\n" in self.inbuf or (self.eof and bool(self.inbuf.strip()))


class PendingReply:
    """What a handler returns to answer later, e.g. ``reset`` once the next tick's safety
    decision is known, or ``param.save`` once a writer thread has fsynced the file.

    The daemon keeps it and calls :meth:`resolve` or :meth:`refuse` from the loop thread
    (a later tick, before or after a poll). Until then that client's further requests wait,
    so replies stay in request order; other clients are served as usual. If the client has
    gone meanwhile, resolving is a no-op (see :attr:`client_gone`).
    """

    __slots__ = ("cmd", "_request_id", "_server", "_client", "_line")

    def __init__(self) -> None:
        self.cmd = ""
        self._request_id: Any = None
        self._server: ControlServer | None = None
        self._client: _Client | None = None
        self._line: bytes | None = None

    @property
    def done(self) -> bool:
        return self._line is not None

    @property
    def client_gone(self) -> bool:
        return self._client is not None and self._client.sock.fileno() < 0

    def resolve(self, result: Any) -> None:
        self._finish(lambda: encode_ok_reply(self._request_id, result))

    def refuse(self, code: str, message: str, data: dict[str, Any] | None = None) -> None:
        """An error reply; ``code`` one of ErrorCode (anything else goes out as ``refused``)."""
        code = code if code in ErrorCode.ALL else ErrorCode.REFUSED
        if self._server is not None and self._line is None:
            self._server.errors[code] += 1
        self._finish(lambda: encode_line(error_reply(self._request_id, code, message, data)))

    def _finish(self, make: Callable[[], bytes]) -> None:
        if self._line is not None:
            raise RuntimeError(f"reply to {self.cmd or 'a request'} given twice")
        if self._server is None:
            raise RuntimeError("a PendingReply is resolved after the handler has returned it "
                               "(a result known at once is returned directly)")
        self._line = self._server._encode_or_internal(make, self._request_id, self.cmd)
        self._server._pending_done(self)

    def _bind(self, server: ControlServer, client: _Client, req: Request) -> None:
        self._server, self._client, self._request_id, self.cmd = server, client, req.id, req.cmd


class ControlServer:
    """The control socket. Use as a context manager, or :meth:`open` / :meth:`close`.

    ``handler(request, peer)`` returns the reply's ``result`` (any JSON value, or
    :class:`~hfmcd.ipc.protocol.EncodedJSON`), or a :class:`PendingReply` to answer at a
    later tick; or raises :class:`RequestRefused` (its code and message go to the client)
    or ParameterError (``invalid_param``, naming the parameter, value and allowed range).

    ``peer_lookup(sock) -> Peer`` replaces the SO_PEERCRED check (tests inject it).
    ``reserved_write_slots`` (default an eighth of ``max_clients``) are kept for peers that
    may write; a peer that may only read holds at most ``max_clients_per_user`` (default
    an eighth, at least 1) connections at once.
    """

    def __init__(self, path: str, handler: Handler, *, socket_group: str | int | None = "hfmcd",
                 socket_mode: int = 0o660, policy: AccessPolicy | None = None,
                 peer_lookup: PeerLookup | None = None, max_clients: int = 64,
                 reserved_write_slots: int | None = None, max_clients_per_user: int | None = None,
                 max_request_bytes: int = MAX_REQUEST_BYTES, max_reply_backlog_bytes: int = 1 << 20,
                 client_timeout_s: float = 10.0, backlog: int | None = None) -> None:
        if max_clients < 1 or max_request_bytes < 64 or client_timeout_s <= 0:
            raise ValueError("max_clients >= 1, max_request_bytes >= 64 and client_timeout_s > 0")
        # an eighth of the slots each: of 64, 8 kept for writers and 8 the most for one reader
        if reserved_write_slots is None:
            reserved_write_slots = max_clients // 8
        if max_clients_per_user is None:
            max_clients_per_user = max(1, max_clients // 8)
        if not 0 <= reserved_write_slots < max_clients or max_clients_per_user < 1:
            raise ValueError(f"reserved_write_slots in [0, max_clients) and max_clients_per_user >= 1 "
                             f"(got {reserved_write_slots}, {max_clients_per_user} of {max_clients})")
        self.path = check_socket_path(os.fspath(path))  # SocketPathError: before anything is bound
        self._handler = handler
        self._socket_group = socket_group
        self._socket_mode = socket_mode
        self._policy = policy
        self._peer_lookup = peer_lookup
        self.max_clients = max_clients
        self.reserved_write_slots = reserved_write_slots
        self.max_clients_per_user = max_clients_per_user
        self.max_request_bytes = max_request_bytes
        self.max_reply_backlog_bytes = max_reply_backlog_bytes
        self.client_timeout_ns = int(client_timeout_s * 1e9)
        self._backlog = max_clients if backlog is None else backlog
        self._listener: socket.socket | None = None
        self._sel: selectors.BaseSelector | None = None
        self._clients: dict[int, _Client] = {}
        self._readers_by_uid: dict[int, int] = {}  # connections of peers that may not write
        self._ready: deque[_Client] = deque()
        self._next_sweep_ns = 0
        self._now_ns = 0
        self._inode: tuple[int, int] | None = None
        self.counters: dict[str, int] = dict.fromkeys((
            "accepted", "rejected_busy", "rejected_reserved", "rejected_per_user", "requests",
            "handler_errors", "dropped_idle", "dropped_slow", "disconnected"), 0)
        self.errors: dict[str, int] = dict.fromkeys(sorted(ErrorCode.ALL), 0)

    # -- lifetime ----------------------------------------------------------------------

    def open(self) -> None:
        """Bind the socket (mode ``socket_mode``, group ``socket_group``) and listen.

        Raises SocketInUse if a live server answers on the path (another daemon), and
        refuses to replace anything at the path that is not a socket; a stale socket left
        by a crashed daemon is removed.
        """
        if self._listener is not None:
            return
        self._clear_path()
        parent = os.path.dirname(self.path) or "."
        os.makedirs(parent, mode=0o755, exist_ok=True)
        gid = resolve_group(self._socket_group)
        lst = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            # the socket exists with the umask's mode between bind and chmod; connect needs
            # write permission and the default umask (022) gives it to the owner only
            lst.bind(self.path)
            if os.stat(self.path).st_gid != gid:  # under systemd (Group=hfmcd) it already is:
                os.chown(self.path, -1, gid)       # no chown, which the unit's filter refuses
            os.chmod(self.path, self._socket_mode)
            lst.listen(self._backlog)
            lst.setblocking(False)
        except BaseException:
            lst.close()
            self._unlink_own()
            raise
        st = os.stat(self.path)
        self._inode = (st.st_dev, st.st_ino)
        if self._policy is None:
            self._policy = AccessPolicy.for_daemon(st.st_gid)
        self._listener = lst
        self._sel = selectors.DefaultSelector()
        self._sel.register(lst, selectors.EVENT_READ, None)
        log.info("control socket %s (mode %o, gid %d; %s)", self.path, self._socket_mode, st.st_gid,
                 self._policy.describe())

    def _clear_path(self) -> None:
        try:
            st = os.lstat(self.path)
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(st.st_mode):
            raise SocketInUse(errno.EEXIST, f"{self.path} exists and is not a socket; refusing to replace it")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        probe.settimeout(0.5)
        try:
            probe.connect(self.path)
        except (ConnectionRefusedError, FileNotFoundError):
            log.info("removing stale control socket %s", self.path)
            try:
                os.unlink(self.path)
            except FileNotFoundError:
                pass
            return
        except OSError as exc:  # e.g. EACCES, a timeout: someone's socket we cannot judge
            raise SocketInUse(exc.errno or errno.EADDRINUSE,
                              f"{self.path} exists and cannot be probed ({exc}); refusing to replace it") from None
        finally:
            probe.close()
        raise SocketInUse(errno.EADDRINUSE, f"another process is serving {self.path} "
                                            "(is hfmcd already running? use --socket for a second one)")

    def _unlink_own(self) -> None:
        """Remove the path only if it is still the socket this server bound."""
        try:
            st = os.lstat(self.path)
            if self._inode is None or (st.st_dev, st.st_ino) == self._inode:
                os.unlink(self.path)
        except FileNotFoundError:
            pass

    def close(self) -> None:
        """Send what fits of the pending replies (a ``stop`` reply), close every client and
        the listener, and remove the socket file."""
        for c in list(self._clients.values()):
            self._flush(c)
            self._drop(c, None)
        if self._sel is not None:
            self._sel.close()
            self._sel = None
        if self._listener is not None:
            self._listener.close()
            self._listener = None
            self._unlink_own()
        self._ready.clear()

    def __enter__(self) -> ControlServer:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def stats(self) -> dict[str, Any]:
        """Counters for ``status`` and the record: clients now, totals, errors by code."""
        return {"clients": len(self._clients), **self.counters, "errors": dict(self.errors)}

    # -- the poll ----------------------------------------------------------------------

    def poll(self, now_ns: int, budget_requests: int = 4, timeout_s: float = 0.0,
             budget_ns: int | None = None) -> int:
        """Serve what is ready without blocking; returns the number of requests handled.

        ``now_ns``: the loop's clock (for the client timeouts). ``budget_requests``: at
        most this many requests are handled. ``budget_ns``: stop handling once this much
        wall time has gone since the poll began (at least one request is handled, so a
        client is never starved). ``timeout_s``: how long the selector may wait — 0 in
        the loop; tools and tests may wait.
        """
        sel = self._sel
        if sel is None:
            raise RuntimeError("ControlServer.poll() before open()")
        t0 = time.monotonic_ns() if budget_ns is not None else 0
        self._now_ns = now_ns
        for key, mask in sel.select(timeout_s):
            c = key.data
            if c is None:
                self._accept(now_ns)
                continue
            if mask & selectors.EVENT_READ:
                self._read(c, now_ns)
            if mask & selectors.EVENT_WRITE and c.sock.fileno() >= 0:
                self._flush(c, now_ns)
        handled = 0
        ready = self._ready
        held: list[_Client] = []
        while handled < budget_requests and ready:
            c = ready.popleft()
            if c.sock.fileno() < 0:
                continue
            if len(c.outbuf) > _HOLD_BYTES:  # not reading its replies: answer later
                held.append(c)
                continue
            line = c.take_line()
            if line is not None:
                self._answer(c, line, now_ns)
                handled += 1
                if budget_ns is not None and time.monotonic_ns() - t0 >= budget_ns:
                    budget_requests = handled  # spent: finish this client's bookkeeping, then stop
            if c.sock.fileno() < 0:
                continue
            if not c.closing and self._oversized(c):
                self._too_large(c, now_ns)
                continue
            if not c.closing and c.pending is None and c.has_line():
                ready.append(c)
            else:
                c.queued = False
                self._finish_if_done(c)
        ready.extend(held)
        if now_ns >= self._next_sweep_ns:
            self._next_sweep_ns = now_ns + _SWEEP_NS
            self._sweep(now_ns)
        return handled

    def _accept(self, now_ns: int) -> None:
        assert self._listener is not None and self._sel is not None
        for _ in range(ACCEPTS_PER_POLL):
            try:
                sock, _addr = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # EMFILE and the like: leave it in the backlog
                log.warning("control socket: accept failed: %s", exc)
                return
            sock.setblocking(False)
            if len(self._clients) >= self.max_clients:
                self._busy(sock, None, f"too many clients ({self.max_clients}); try again")
                continue
            try:
                peer = (self._peer_lookup or self._identify)(sock)
            except OSError as exc:
                log.debug("control socket: no peer credentials: %s", exc)
                sock.close()
                continue
            if peer.privilege < Privilege.WRITE and self._no_slot_for_reader(sock, peer):
                continue
            c = _Client(sock, peer, now_ns + self.client_timeout_ns)
            self._clients[sock.fileno()] = c
            if peer.privilege < Privilege.WRITE:
                self._readers_by_uid[peer.uid] = self._readers_by_uid.get(peer.uid, 0) + 1
            self._sel.register(sock, selectors.EVENT_READ, c)
            self.counters["accepted"] += 1
            self._read(c, now_ns)  # a one-shot client has usually sent its request already

    def _no_slot_for_reader(self, sock: socket.socket, peer: Peer) -> bool:
        """Refuse (``busy``) a peer that may not write when the slots open to it are taken."""
        open_to_readers = self.max_clients - self.reserved_write_slots
        held = self._readers_by_uid.get(peer.uid, 0)
        if sum(self._readers_by_uid.values()) >= open_to_readers:
            self._busy(sock, "rejected_reserved",
                       f"the {open_to_readers} connections open to users who may only read are taken "
                       f"(the other {self.reserved_write_slots} are kept for root and the service user); "
                       "try again")
        elif held >= self.max_clients_per_user:
            self._busy(sock, "rejected_per_user",
                       f"{peer.describe()} already holds {held} connections, the most a user who may only "
                       "read may hold; close one")
        else:
            return False
        return True

    def _busy(self, sock: socket.socket, counter: str | None, message: str) -> None:
        self.counters["rejected_busy"] += 1
        if counter:
            self.counters[counter] += 1
        self.errors[ErrorCode.BUSY] += 1
        _send_and_close(sock, error_reply(None, ErrorCode.BUSY, message))

    def _identify(self, sock: socket.socket) -> Peer:
        assert self._policy is not None
        return identify_peer(sock, self._policy)

    def _read(self, c: _Client, now_ns: int) -> None:
        if c.closing or c.eof:
            return
        try:
            data = c.sock.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c, "disconnected")
            return
        if not data:
            c.eof = True
        else:
            c.inbuf += data
            if self._oversized(c):
                self._too_large(c, now_ns)
                return
        if c.has_line():
            if not c.queued and c.pending is None:
                c.queued = True
                self._ready.append(c)
        elif c.eof:
            self._finish_if_done(c)
            if c.sock.fileno() < 0:
                return
        self._update_mask(c)

    def _oversized(self, c: _Client) -> bool:
        """The unterminated rest of the input is already longer than a request may be."""
        return len(c.inbuf) > self.max_request_bytes and b"\n" not in c.inbuf

    def _too_large(self, c: _Client, now_ns: int) -> None:
        self.errors[ErrorCode.TOO_LARGE] += 1
        c.inbuf.clear()
        c.closing = True
        self._queue(c, encode_line(error_reply(None, ErrorCode.TOO_LARGE,
                                               f"request line longer than {self.max_request_bytes} bytes; "
                                               "closing")), now_ns)

    def _answer(self, c: _Client, line: bytes, now_ns: int) -> None:
        if len(line) > self.max_request_bytes:
            self._too_large(c, now_ns)
            return
        if not line.strip():
            return  # a blank line is not a request; no reply
        self.counters["requests"] += 1
        try:
            req = parse_request(line)
            c.request_deadline_ns = now_ns + self.client_timeout_ns  # a request: the next one's time starts
            need = req.command.privilege
            if c.peer.privilege < need:
                raise RequestRefused(ErrorCode.PERMISSION_DENIED, _denied(req.cmd, need, c.peer), request_id=req.id)
        except RequestRefused as exc:
            self.errors[exc.code] += 1
            self._queue(c, encode_line(error_reply(exc.request_id, exc.code, exc.message)), now_ns)
            return
        data = self._call(req, c)
        if data is not None:
            self._queue(c, data, now_ns)

    def _call(self, req: Request, c: _Client) -> bytes | None:
        """The reply line to ``req``, or None when the handler will answer later."""
        try:
            result = self._handler(req, c.peer)
        except RequestRefused as exc:
            code = exc.code if exc.code in ErrorCode.ALL else ErrorCode.REFUSED
            self.errors[code] += 1
            return self._encode_or_internal(lambda: encode_line(error_reply(req.id, code, exc.message, exc.data)),
                                            req.id, req.cmd)
        except ParameterError as exc:
            self.errors[ErrorCode.INVALID_PARAM] += 1
            data = {"name": exc.name, "value": _plain(exc.value), "allowed": exc.allowed}
            return encode_line(error_reply(req.id, ErrorCode.INVALID_PARAM, str(exc), data))
        except Exception as exc:  # a daemon bug must not take the loop down
            log.exception("control socket: handler failed on %s", req.cmd)
            return self._internal(req.id, f"{req.cmd} failed inside hfmcd: {type(exc).__name__}: {exc}")
        if isinstance(result, PendingReply):
            result._bind(self, c, req)
            c.pending = result
            return None
        return self._encode_or_internal(lambda: encode_ok_reply(req.id, result), req.id, req.cmd)

    def _encode_or_internal(self, make: Callable[[], bytes], request_id: Any, cmd: str) -> bytes:
        try:
            return make()
        except (TypeError, ValueError) as exc:
            log.error("control socket: reply to %s not serialisable: %s", cmd, exc)
            return self._internal(request_id, f"the reply to {cmd} is not serialisable: {exc}")

    def _internal(self, request_id: Any, message: str) -> bytes:
        self.counters["handler_errors"] += 1
        self.errors[ErrorCode.INTERNAL] += 1
        return encode_line(error_reply(request_id if _is_plain(request_id) else None, ErrorCode.INTERNAL, message))

    def _pending_done(self, p: PendingReply) -> None:
        c = p._client
        if c is None or c.sock.fileno() < 0 or c.pending is not p:
            return  # the client went away meanwhile
        c.pending = None
        c.request_deadline_ns = self._now_ns + self.client_timeout_ns  # the next request's time starts now
        assert p._line is not None
        self._queue(c, p._line, self._now_ns)
        if c.sock.fileno() >= 0 and not c.queued and c.has_line():
            c.queued = True
            self._ready.append(c)

    def _queue(self, c: _Client, data: bytes, now_ns: int) -> None:
        if not c.outbuf:  # the reply's time starts when output starts waiting; reading part of it moves nothing
            c.reply_deadline_ns = now_ns + self.client_timeout_ns
        c.outbuf += data
        self._flush(c, now_ns)
        if len(c.outbuf) > self.max_reply_backlog_bytes:
            self._drop(c, "dropped_slow")

    def _flush(self, c: _Client, now_ns: int | None = None) -> None:
        if c.outbuf and c.sock.fileno() >= 0:
            try:
                n = c.sock.send(c.outbuf, socket.MSG_NOSIGNAL)
            except (BlockingIOError, InterruptedError):
                n = 0
            except OSError:
                self._drop(c, "disconnected")
                return
            if n:
                del c.outbuf[:n]
        if now_ns is None:
            return
        self._finish_if_done(c)
        if c.sock.fileno() >= 0:
            self._update_mask(c)

    def _finish_if_done(self, c: _Client) -> None:
        if not c.outbuf and (c.closing or (c.eof and c.pending is None and not c.has_line())):
            self._drop(c, None)

    def _update_mask(self, c: _Client) -> None:
        mask = 0
        if not (c.eof or c.closing) and len(c.inbuf) <= self.max_request_bytes:
            mask |= selectors.EVENT_READ
        if c.outbuf:
            mask |= selectors.EVENT_WRITE
        if mask != c.mask and self._sel is not None:
            if mask:
                self._sel.modify(c.sock, mask, c) if c.mask else self._sel.register(c.sock, mask, c)
            else:
                self._sel.unregister(c.sock)
            c.mask = mask

    def _sweep(self, now_ns: int) -> None:
        for c in list(self._clients.values()):
            if c.outbuf:
                if now_ns > c.reply_deadline_ns:
                    self._drop(c, "dropped_slow")
            elif now_ns > c.request_deadline_ns and not c.queued and c.pending is None:
                self._drop(c, "dropped_idle")

    def _drop(self, c: _Client, counter: str | None) -> None:
        if c.sock.fileno() < 0:
            return
        if counter:
            self.counters[counter] += 1
            log.debug("control socket: %s %s", counter, c.peer.describe())
        if self._clients.pop(c.sock.fileno(), None) is not None and c.peer.privilege < Privilege.WRITE:
            left = self._readers_by_uid[c.peer.uid] - 1
            if left:
                self._readers_by_uid[c.peer.uid] = left
            else:
                del self._readers_by_uid[c.peer.uid]
        if c.mask and self._sel is not None:
            self._sel.unregister(c.sock)
            c.mask = 0
        c.sock.close()
        c.queued = False


def _denied(cmd: str, need: Privilege, peer: Peer) -> str:
    if need is Privilege.WRITE:
        what = "root or the hfmcd service user"
        may = "only read status and parameters" if peer.privilege is Privilege.READ else "not use this socket"
        return f"{cmd} needs {what}; {peer.describe()} may {may}"
    return f"{cmd} needs membership of the control socket's group; {peer.describe()} is not a member"


def _send_and_close(sock: socket.socket, reply: dict[str, Any]) -> None:
    try:
        sock.send(encode_line(reply), socket.MSG_NOSIGNAL)
    except OSError:
        pass
    sock.close()


def _is_plain(v: Any) -> bool:
    return v is None or isinstance(v, (str, int, float, bool))


def _plain(v: Any) -> Any:
    return v if _is_plain(v) else repr(v)
