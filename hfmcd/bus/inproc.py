"""An in-process CAN bus without copies: python-can's ``virtual`` bus, minus the deep copy.

python-can's ``virtual`` interface deep-copies every message for every receiver
(``copy.deepcopy`` of a ``can.Message``: about 20 µs a frame here), which made 23–30 % of
a simulated-clock period of ``hfmcd run --sim`` (docs/daemon.md). The daemon and the
simulated chair run in one thread there, and the frames that cross are never changed after
they are sent, so the copy buys nothing. :class:`InProcessBus` is a ``can.BusABC`` like
any other python-can interface (``can.Bus(interface="hfmcd_inproc", channel=...)`` once
the ``can.interface`` entry point is installed; :func:`hfmcd.bus.open_bus` opens it either
way) that hands the *same* ``can.Message`` object to every receiver.

**The contract** (what the missing copy asks of its users):

* A message passed to :meth:`InProcessBus.send` belongs to the bus from then on: the sender
  does not change it (``CanPort.send`` builds a fresh ``can.Message`` for every frame).
* Receivers treat what :meth:`~can.BusABC.recv` returns as read-only: every receiver of a
  frame gets the same object (``CanPort.drain`` only reads it, copying ``data`` to bytes).
* ``send`` stamps the message once, before delivery: ``timestamp`` (``time.time()``, unless
  ``preserve_timestamps``), ``channel`` and ``is_rx`` (True: what receivers see; the
  sender's own copy, with ``receive_own_messages``, shows it too, as the shared object can
  carry one value only).

Otherwise it behaves as ``virtual``: buses of one process that name the same ``channel``
see each other's frames in order; ``receive_own_messages``; ``rx_queue_size`` (0:
unbounded; a full queue fails the send with ``CanOperationError``, as ``virtual`` does
after its timeout, and the other receivers still get the frame); a ``recv`` with a timeout
waits for a frame from another thread; software filters (``can_filters``) through
``BusABC``. Sending to a closed bus raises ``CanOperationError``.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import can
from can import CanOperationError
from can.bus import BusABC, CanProtocol

#: the python-can interface name (entry point group ``can.interface``)
INTERFACE = "hfmcd_inproc"

# channel -> the receivers joined to it; guarded by _lock (joins and leaves only: a send
# reads a tuple snapshot, so it never takes the lock)
_channels: dict[Any, tuple[_Receiver, ...]] = {}
_lock = threading.Lock()


class _Receiver:
    """One bus's receive queue. ``append``/``popleft`` of a deque are atomic in CPython, so
    the single-thread path takes no lock; a ``recv`` that waits uses the condition."""

    __slots__ = ("queue", "limit", "waiting", "cond")

    def __init__(self, limit: int) -> None:
        self.queue: deque[can.Message] = deque()
        self.limit = limit
        self.waiting = False
        self.cond = threading.Condition(threading.Lock())

    def put(self, msg: can.Message) -> bool:
        if self.limit and len(self.queue) >= self.limit:
            return False
        self.queue.append(msg)
        if self.waiting:               # read after the append: a waiter re-checks under the lock
            with self.cond:
                self.cond.notify()
        return True

    def get(self, timeout: float | None) -> can.Message | None:
        q = self.queue
        if q:
            return q.popleft()
        if timeout is not None and timeout <= 0.0:
            return None
        with self.cond:
            self.waiting = True
            try:
                self.cond.wait_for(lambda: q, timeout)
            finally:
                self.waiting = False
        return q.popleft() if q else None


class InProcessBus(BusABC):
    """An in-process CAN bus whose receivers share each sent message (module docstring).

    channel              any hashable name; buses of one process on the same name connect
    receive_own_messages also receive what this bus sends
    rx_queue_size        most frames waiting in this bus's queue (0: no limit)
    preserve_timestamps  keep the sender's ``timestamp`` instead of stamping ``time.time()``
    """

    def __init__(self, channel: Any = "channel-0", receive_own_messages: bool = False,
                 rx_queue_size: int = 0, preserve_timestamps: bool = False,
                 protocol: CanProtocol = CanProtocol.CAN_20, **kwargs: Any) -> None:
        if not isinstance(rx_queue_size, int) or isinstance(rx_queue_size, bool) or rx_queue_size < 0:
            raise ValueError(f"rx_queue_size must be an integer >= 0, not {rx_queue_size!r}")
        kwargs.pop("bitrate", None)         # meaningless here (python-can passes it through)
        super().__init__(channel=channel, receive_own_messages=receive_own_messages, **kwargs)
        self.channel_id = channel
        self.channel_info = f"in-process bus channel {channel}"
        self._can_protocol = protocol
        self.receive_own_messages = receive_own_messages
        self.preserve_timestamps = preserve_timestamps
        self._rx = _Receiver(rx_queue_size)
        self._open = True
        with _lock:
            _channels[channel] = (*_channels.get(channel, ()), self._rx)

    def _check_open(self) -> None:
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver `msg` itself (not a copy) to every other bus on the channel. `timeout`
        is accepted for the API and not used: a send never waits."""
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        if not self.preserve_timestamps:
            msg.timestamp = time.time()
        msg.channel = self.channel_id
        msg.is_rx = True
        own = self._rx
        refused = 0
        for rx in _channels.get(self.channel_id, ()):
            if rx is own and not self.receive_own_messages:
                continue
            if not rx.put(msg):
                refused += 1
        if refused:
            raise CanOperationError(f"Could not send message to {refused} recipient(s): receive queue full")

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """:meth:`can.BusABC.recv`, with a fast path for the common case (a frame waiting,
        no software filters) that skips its timing and filter loop."""
        if not self._open:
            raise CanOperationError("Cannot operate on a closed bus")
        if self._filters is None and self._rx.queue:
            return self._rx.queue.popleft()
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_open()
        return self._rx.get(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        if self._open:
            self._open = False
            with _lock:
                left = tuple(r for r in _channels.get(self.channel_id, ()) if r is not self._rx)
                if left:
                    _channels[self.channel_id] = left
                else:
                    _channels.pop(self.channel_id, None)

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        with _lock:
            return [{"interface": INTERFACE, "channel": c} for c in _channels]


def register() -> None:
    """Make ``can.Bus(interface=INTERFACE)`` work in this process without the installed
    entry point (``BACKENDS`` is where python-can looks the class up; its
    ``VALID_INTERFACES`` check, a frozenset made at import, still wants the entry point:
    :func:`hfmcd.bus.open_bus` therefore builds the bus itself)."""
    can.interfaces.BACKENDS.setdefault(INTERFACE, (__name__, InProcessBus.__name__))
