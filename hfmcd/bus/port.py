"""The daemon's CAN port: a thin wrapper around ``can.Bus`` (python-can).

What it adds to python-can, and nothing more:

- **Filters** to the identifiers one DBC node receives (``Codec.ids_received_by``). On
  socketcan they are kernel filters (``CAN_RAW_FILTER``), so other identifiers never reach
  the process; on every other interface (``virtual`` included) the port filters in software
  and counts what it drops (``PortStats.rx_filtered``).
- **Error frames**: subscribed with ``CAN_RAW_ERR_FILTER`` = ``BusConfig.error_mask`` on
  socketcan, decoded to :class:`~hfmcd.bus.errorframes.BusStateEvent` and folded into
  :attr:`CanPort.bus_state` (error-active / error-passive / bus-off).
- **Timestamps**: ``RxFrame.t_ns`` is the interface's receive time — for socketcan the
  kernel's ``SO_TIMESTAMPNS`` (CLOCK_REALTIME, as a float: ~0.25 µs resolution) — moved onto
  the monotonic clock by the realtime-minus-monotonic offset read at each drain.
- **A bounded, non-blocking receive** (:meth:`CanPort.drain`) and a **send that never
  raises** (:meth:`CanPort.send`): a full transmit queue (ENOBUFS) is counted, not thrown.

Receive budget. A bus carries at most ``bitrate / 47`` frames per second (the shortest
CAN 2.0A data frame, DLC 0, is 47 bits with its 3-bit intermission and no stuff bits; see
``hfmcd.protocol.busload``). If each control period drains at least that many frames, no
backlog can build up, whatever a babbling node does: :func:`rx_budget` is twice that. A drain
that uses its whole budget is counted (``rx_budget_exhausted``); the rest waits, in order,
for the next period.
"""

from __future__ import annotations

import errno
import math
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple, Protocol

import can

from hfmcd.bus.config import BusConfig
from hfmcd.bus.inproc import INTERFACE as INPROC_INTERFACE
from hfmcd.bus.inproc import InProcessBus
from hfmcd.bus.errorframes import (
    CAN_ERR_DLC, BusStateEvent, BusStateTracker, decode_error_frame, error_frame_for,
)
from hfmcd.errors import BusError, ParameterError
from hfmcd.types import BusState

# CAN 2.0A data frame with n data bytes, without stuff bits: 47 + 8 n bits (SOF, 11-bit id,
# RTR, IDE, r0, 4-bit DLC, data, 15-bit CRC, CRC delimiter, ACK slot and delimiter, 7-bit EOF,
# 3-bit intermission). The fewest bits a frame can take: the most frames a bus can carry.
MIN_FRAME_BITS = 47

# A timestamp further than this from the port's clock is not believed (an interface whose
# timestamps count from device power-up, or a wall-clock step) and replaced by the read time.
TIMESTAMP_WINDOW_NS = 60_000_000_000

_SOL_CAN_RAW = 101          # linux/can.h: SOL_CAN_BASE + CAN_RAW
_CAN_RAW_ERR_FILTER = 2     # linux/can/raw.h
_SFF_MASK = 0x7FF
_FULL_ERRNOS = frozenset({errno.ENOBUFS, errno.EAGAIN, errno.EWOULDBLOCK})
_EVENT_QUEUE = 256


class FrameLike(Protocol):
    """Anything with an 11-bit ``arbitration_id`` and ``data`` (e.g. ``hfmcd.protocol.Frame``)."""

    arbitration_id: int
    data: bytes


class RxFrame(NamedTuple):
    """One received frame. ``t_ns``: receive time, monotonic ns. ``is_error``: an error
    frame (``arbitration_id`` is then the error class mask of linux/can/error.h)."""

    t_ns: int
    arbitration_id: int
    data: bytes
    is_error: bool = False


@dataclass
class PortStats:
    """Counters of a :class:`CanPort` (monotonic; reset only by reopening)."""

    rx_frames: int = 0            # data frames delivered by drain()
    rx_error_frames: int = 0      # error frames received (delivered too, is_error=True)
    rx_filtered: int = 0          # dropped in software: identifier not received by this node
    rx_unsupported: int = 0       # dropped: extended-id, remote or CAN FD frame (not in the protocol)
    rx_budget_exhausted: int = 0  # drains that read their whole budget (frames may be left)
    rx_read_errors: int = 0       # the interface failed a read
    tx_frames: int = 0            # frames handed to the interface
    tx_buffer_full: int = 0       # frames dropped: transmit queue full (ENOBUFS)
    tx_errors: int = 0            # frames dropped: any other send failure (e.g. ENETDOWN)
    timestamp_fallbacks: int = 0  # receive timestamps not believed, replaced by the read time
    bus_state_events: int = 0     # error frames that reported a bus state
    events_dropped: int = 0       # bus-state events not taken before the event queue filled
    last_error: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def line_rate_hz(bitrate: int, dlc: int = 0) -> float:
    """Most frames per second of ``dlc`` data bytes a bus at ``bitrate`` carries (no stuff
    bits, frames back to back): ``bitrate / (47 + 8 dlc)``. A babbling node's full rate."""
    if not 0 <= dlc <= 8:
        raise ParameterError("dlc", dlc, "must be an integer in [0, 8]")
    return bitrate / (MIN_FRAME_BITS + 8 * dlc)


def rx_budget(bitrate: int, period_s: float, margin: float = 2.0) -> int:
    """Frames to drain per control period so that no backlog can form:
    ``ceil(margin * period_s * bitrate / 47)`` (86 at 1 Mbit/s and 2 ms)."""
    if not (math.isfinite(period_s) and period_s > 0):
        raise ParameterError("period_s", period_s, "must be a finite number > 0 s")
    if not (math.isfinite(margin) and margin >= 1.0):
        raise ParameterError("margin", margin, "must be >= 1 (below 1 a full bus outruns the drain)")
    return math.ceil(margin * period_s * line_rate_hz(bitrate))


def _kernel_filters(ids: Iterable[int]) -> list[dict[str, Any]]:
    return [{"can_id": i, "can_mask": _SFF_MASK, "extended": False} for i in sorted(ids)]


class CanPort:
    """A python-can bus with the daemon's filters, timestamps, error-frame handling and
    counters. Open with :func:`open_bus`; close with :meth:`close` (or ``with``).

    Not thread-safe: one thread drains and sends (python-can's own rule for most interfaces).
    """

    def __init__(self, bus: can.BusABC, config: BusConfig, accept_ids: frozenset[int] | None,
                 clock_ns: Callable[[], int] = time.monotonic_ns,
                 wall_ns: Callable[[], int] = time.time_ns) -> None:
        self._bus = bus
        self.config = config
        self.accept_ids = accept_ids
        self._clock_ns = clock_ns
        self._wall_ns = wall_ns
        self._tx_timeout = float(config.tx_timeout_s)
        self.stats = PortStats()
        self._tracker = BusStateTracker()
        self._events: deque[BusStateEvent] = deque(maxlen=_EVENT_QUEUE)

    # ------------------------------------------------------------------ receive
    def drain(self, max_frames: int, timeout_s: float = 0.0) -> list[RxFrame]:
        """Read up to ``max_frames`` frames without blocking (or waiting at most
        ``timeout_s`` for the first one). Every frame read counts against the budget,
        delivered or dropped, so a drain's work is bounded.

        Returns data frames of accepted identifiers and error frames, in arrival order.
        Bus-state events from error frames update :attr:`bus_state` and queue for
        :meth:`take_events`. Never raises on a read failure: it is counted and ends the drain.
        """
        out: list[RxFrame] = []
        stats = self.stats
        recv = self._bus.recv
        accept = self.accept_ids
        kernel_ts = self.config.kernel_timestamps
        now = self._clock_ns()
        offset = self._wall_ns() - now if kernel_ts else 0
        timeout: float = timeout_s
        n = 0
        while n < max_frames:
            try:
                msg = recv(timeout)
            except (can.CanError, OSError, ValueError) as exc:
                stats.rx_read_errors += 1
                stats.last_error = f"receive: {exc}"
                break
            if msg is None:
                break
            n += 1
            timeout = 0.0
            if kernel_ts:
                t_ns = round(msg.timestamp * 1e9) - offset
                if abs(t_ns - now) > TIMESTAMP_WINDOW_NS:
                    stats.timestamp_fallbacks += 1
                    t_ns = self._clock_ns()
            else:
                t_ns = self._clock_ns()
            if msg.is_error_frame:
                stats.rx_error_frames += 1
                data = bytes(msg.data)
                out.append(RxFrame(t_ns, msg.arbitration_id, data, True))
                self._on_error_frame(t_ns, msg.arbitration_id, data)
                continue
            if msg.is_extended_id or msg.is_remote_frame or msg.is_fd:
                stats.rx_unsupported += 1
                continue
            arb = msg.arbitration_id
            if accept is not None and arb not in accept:
                stats.rx_filtered += 1
                continue
            out.append(RxFrame(t_ns, arb, bytes(msg.data)))
            stats.rx_frames += 1
        if n >= max_frames:
            stats.rx_budget_exhausted += 1
        return out

    def _on_error_frame(self, t_ns: int, arbitration_id: int, data: bytes) -> None:
        event = decode_error_frame(arbitration_id, data, t_ns)
        if event is None:
            return
        self.stats.bus_state_events += 1
        self._tracker.update(event)
        if len(self._events) == self._events.maxlen:
            self.stats.events_dropped += 1
        self._events.append(event)

    @property
    def bus_state(self) -> BusState:
        """The bus state last reported by an error frame (ERROR_ACTIVE until one arrives)."""
        return self._tracker.state

    @property
    def bus_warning(self) -> bool:
        """True while the controller reports its warning level (still error-active)."""
        return self._tracker.warning

    def take_events(self) -> list[BusStateEvent]:
        """Bus-state events since the last call, oldest first."""
        events = list(self._events)
        self._events.clear()
        return events

    # ------------------------------------------------------------------ transmit
    def send(self, frame: FrameLike) -> bool:
        """Transmit one classic 11-bit frame; False (and counted) when it could not be sent.

        Never raises for a full transmit queue or a failed write: the loop goes on and the
        motor nodes' watchdogs make a bus that swallows commands safe.
        """
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data,
                          is_extended_id=False)
        return self._send(msg)

    def send_error_frame(self, state: BusState, *, warning: bool = False,
                         tx_errors: int | None = None, rx_errors: int | None = None) -> bool:
        """Put the error frame a controller sends on entering ``state`` on the bus.

        For simulation and tests: on the ``virtual`` interface (and on vcan) every other port
        receives it as if its own controller had reported the state.
        """
        cls, data = error_frame_for(state, warning=warning, tx_errors=tx_errors, rx_errors=rx_errors)
        msg = can.Message(arbitration_id=cls, data=data, dlc=CAN_ERR_DLC,
                          is_extended_id=False, is_error_frame=True)
        return self._send(msg)

    def _send(self, msg: can.Message) -> bool:
        try:
            self._bus.send(msg, timeout=self._tx_timeout)
        except can.CanOperationError as exc:
            # socketcan: ENOBUFS from write(), or "Transmit buffer full" (no errno) when the
            # socket is not writable; virtual: a full receive queue (no errno).
            if exc.error_code is None or exc.error_code in _FULL_ERRNOS:
                self.stats.tx_buffer_full += 1
            else:
                self.stats.tx_errors += 1
            self.stats.last_error = f"send 0x{msg.arbitration_id:03X}: {exc}"
            return False
        except (can.CanError, OSError, ValueError, TypeError) as exc:
            self.stats.tx_errors += 1
            self.stats.last_error = f"send 0x{msg.arbitration_id:03X}: {exc}"
            return False
        self.stats.tx_frames += 1
        return True

    # ------------------------------------------------------------------ misc
    @property
    def bus(self) -> can.BusABC:
        """The underlying python-can bus (for tools; the daemon uses drain/send)."""
        return self._bus

    def fileno(self) -> int:
        """File descriptor to wait on with select/poll (-1 where the interface has none)."""
        try:
            return int(self._bus.fileno())
        except (NotImplementedError, AttributeError, OSError):
            return -1

    def close(self) -> None:
        self._bus.shutdown()

    def __enter__(self) -> CanPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"CanPort({self.config.interface}:{self.config.channel}, "
                f"{'all ids' if self.accept_ids is None else f'{len(self.accept_ids)} ids'}, "
                f"{self.bus_state.name})")


def open_bus(config: BusConfig, *, codec: Any = None, node: str | None = "HFMCD",
             accept_ids: Iterable[int] | None = None,
             clock_ns: Callable[[], int] = time.monotonic_ns) -> CanPort:
    """Open the bus of ``config`` as a :class:`CanPort`.

    Filter: ``accept_ids`` when given; else, with a ``codec`` and a ``node`` name, the
    identifiers the DBC says that node receives (``codec.ids_received_by(node)``); else none
    (every identifier: tools and monitors). Error frames always pass.

    ``clock_ns`` is the port's monotonic clock (a simulated clock for in-process tests, with
    ``config.kernel_timestamps`` off). Raises BusError when python-can cannot open the bus.
    """
    if accept_ids is not None:
        accept: frozenset[int] | None = frozenset(int(i) for i in accept_ids)
    elif codec is not None and node is not None:
        accept = frozenset(codec.ids_received_by(node))
    else:
        accept = None
    bad = sorted(i for i in accept or () if not 0 <= i <= _SFF_MASK)
    if bad:
        raise ParameterError("accept_ids", bad, "must be 11-bit identifiers in [0, 0x7FF]")
    kwargs: dict[str, Any] = dict(config.options)
    if config.kernel_filtering and accept:
        kwargs["can_filters"] = _kernel_filters(accept)
    try:
        if config.interface == INPROC_INTERFACE:
            # built here: python-can's can.Bus knows it only with the entry point installed
            bus: can.BusABC = InProcessBus(channel=config.channel,
                                           receive_own_messages=config.receive_own_messages, **kwargs)
        else:
            bus = can.Bus(interface=config.interface, channel=config.channel, bitrate=config.bitrate,
                          receive_own_messages=config.receive_own_messages, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusError(f"cannot open {config.interface} channel {config.channel!r}: {exc}") from exc
    if config.interface == "socketcan":
        _set_error_mask(bus, config.error_mask)
    return CanPort(bus, config, accept, clock_ns=clock_ns)


def _set_error_mask(bus: can.BusABC, mask: int) -> None:
    """Subscribe the raw socket to the error classes of ``mask`` (python-can subscribes to
    all of them, CAN_ERR_BUSERROR's flood included)."""
    sock = getattr(bus, "socket", None)
    if sock is None:
        return
    try:
        sock.setsockopt(_SOL_CAN_RAW, _CAN_RAW_ERR_FILTER, mask)
    except OSError as exc:
        bus.shutdown()
        raise BusError(f"cannot set the CAN error filter 0x{mask:X}: {exc}") from exc
