"""SocketCAN error frames -> CAN bus-state events (pure; no I/O).

The Linux CAN stack reports controller state changes as *error frames*: a frame whose
``can_id`` carries ``CAN_ERR_FLAG`` and an *error class* bit mask, with details in the eight
data bytes. The layout is fixed by the kernel header ``include/uapi/linux/can/error.h``
(quoted below by its macro names; on a Debian host, ``/usr/include/linux/can/error.h``):

    can_id & CAN_ERR_MASK   error class (bits below)      data[1]  controller status
    CAN_ERR_TX_TIMEOUT 0x001 TX timeout (netdev driver)   CAN_ERR_CRTL_RX_OVERFLOW 0x01
    CAN_ERR_LOSTARB    0x002 lost arbitration / data[0]   CAN_ERR_CRTL_TX_OVERFLOW 0x02
    CAN_ERR_CRTL       0x004 controller problems / data[1] CAN_ERR_CRTL_RX_WARNING 0x04
    CAN_ERR_PROT       0x008 protocol violation / data[2..3] CAN_ERR_CRTL_TX_WARNING 0x08
    CAN_ERR_TRX        0x010 transceiver status / data[4] CAN_ERR_CRTL_RX_PASSIVE  0x10
    CAN_ERR_ACK        0x020 no ACK on transmission       CAN_ERR_CRTL_TX_PASSIVE  0x20
    CAN_ERR_BUSOFF     0x040 bus off                      CAN_ERR_CRTL_ACTIVE      0x40
    CAN_ERR_BUSERROR   0x080 bus error (may flood!)
    CAN_ERR_RESTARTED  0x100 controller restarted         data[6] TX error counter
    CAN_ERR_CNT        0x200 data[6], data[7] are valid   data[7] RX error counter

python-can delivers such a frame as ``Message(is_error_frame=True)`` whose
``arbitration_id`` is the class mask (``can_id & 0x7FF``: every class fits in 11 bits).
python-can's own ``BusState`` is a *setting* of some interfaces, not a report, so the
daemon decodes the frames itself.

ISO 11898-1 fault confinement knows three states; the controller's *warning* level (an error
counter at 96..127, ``CAN_ERROR_WARNING_THRESHOLD``) is still error-active, so it is reported
as ERROR_ACTIVE with ``warning=True``. Decoding, most severe first (one frame may carry
several classes):

    class / data[1]                              state           note
    CAN_ERR_BUSOFF                               BUS_OFF
    CAN_ERR_CRTL + RX_PASSIVE or TX_PASSIVE      ERROR_PASSIVE   an error counter > 127
    CAN_ERR_CRTL + RX_WARNING or TX_WARNING      ERROR_ACTIVE    warning = True
    CAN_ERR_CRTL + CAN_ERR_CRTL_ACTIVE           ERROR_ACTIVE    recovered
    CAN_ERR_RESTARTED                            ERROR_ACTIVE    restarted after bus-off
    anything else (protocol, ACK, overflow ...)  None            no state information

Frames without explicit state information give no event: error counters alone are not used
to *leave* bus-off (the byte-wide counters cannot represent bus-off at 256).
"""

from __future__ import annotations

from dataclasses import dataclass

from hfmcd.types import BusState

# include/uapi/linux/can.h
CAN_ERR_FLAG = 0x20000000
CAN_ERR_MASK = 0x1FFFFFFF
# include/uapi/linux/can/error.h
CAN_ERR_DLC = 8
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200

CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40

CAN_ERROR_WARNING_THRESHOLD = 96
CAN_ERROR_PASSIVE_THRESHOLD = 128

# Error classes the daemon's socket subscribes to (CAN_RAW_ERR_FILTER): the state changes,
# plus TX timeout and transceiver faults, which are rare and telling. Not CAN_ERR_BUSERROR,
# CAN_ERR_PROT, CAN_ERR_ACK or CAN_ERR_LOSTARB: they come once per faulty frame and flood
# the receive queue exactly when the bus is in trouble (error.h: "may flood!").
DEFAULT_ERROR_MASK = (CAN_ERR_TX_TIMEOUT | CAN_ERR_CRTL | CAN_ERR_TRX | CAN_ERR_BUSOFF
                      | CAN_ERR_RESTARTED)

_CLASS_NAMES = (
    (CAN_ERR_TX_TIMEOUT, "tx-timeout"), (CAN_ERR_LOSTARB, "lost-arbitration"),
    (CAN_ERR_CRTL, "controller"), (CAN_ERR_PROT, "protocol"), (CAN_ERR_TRX, "transceiver"),
    (CAN_ERR_ACK, "no-ack"), (CAN_ERR_BUSOFF, "bus-off"), (CAN_ERR_BUSERROR, "bus-error"),
    (CAN_ERR_RESTARTED, "restarted"), (CAN_ERR_CNT, "counters"),
)
_CRTL_NAMES = (
    (CAN_ERR_CRTL_RX_OVERFLOW, "rx-overflow"), (CAN_ERR_CRTL_TX_OVERFLOW, "tx-overflow"),
    (CAN_ERR_CRTL_RX_WARNING, "rx-warning"), (CAN_ERR_CRTL_TX_WARNING, "tx-warning"),
    (CAN_ERR_CRTL_RX_PASSIVE, "rx-passive"), (CAN_ERR_CRTL_TX_PASSIVE, "tx-passive"),
    (CAN_ERR_CRTL_ACTIVE, "active"),
)
_PASSIVE = CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE
_WARNING = CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING


@dataclass(frozen=True, slots=True)
class BusStateEvent:
    """The controller reported a bus state (from one error frame).

    ``t_ns`` is the receive time (monotonic ns); ``detail`` names the error classes and
    controller bits, e.g. ``"controller: tx-passive; tx=130 rx=0"``. ``tx_errors`` and
    ``rx_errors`` are the error counters when the frame carried them (CAN_ERR_CNT), else None.
    """

    t_ns: int
    state: BusState
    detail: str
    warning: bool = False
    tx_errors: int | None = None
    rx_errors: int | None = None


def describe_error_frame(arbitration_id: int, data: bytes) -> str:
    """Human-readable classes and controller bits of an error frame (for logs)."""
    cls = arbitration_id & CAN_ERR_MASK
    parts = []
    for bit, name in _CLASS_NAMES:
        if cls & bit and bit != CAN_ERR_CNT:
            if bit == CAN_ERR_CRTL and len(data) > 1:
                bits = [n for b, n in _CRTL_NAMES if data[1] & b]
                name = f"{name}: {'+'.join(bits) or 'unspecified'}"
            parts.append(name)
    text = ", ".join(parts) or "no error class"
    if cls & CAN_ERR_CNT and len(data) >= CAN_ERR_DLC:
        text += f"; tx={data[6]} rx={data[7]}"
    return text


def decode_error_frame(arbitration_id: int, data: bytes, t_ns: int = 0) -> BusStateEvent | None:
    """The bus state an error frame reports, or None when it reports no state change.

    ``arbitration_id`` is the error class mask (python-can's ``Message.arbitration_id`` of
    an error frame; a raw ``can_id`` with ``CAN_ERR_FLAG`` is accepted too), ``data`` the
    payload (normally ``CAN_ERR_DLC`` = 8 bytes; a shorter one is read as far as it goes).
    Never raises on odd input. See the module docstring for the table.
    """
    cls = arbitration_id & CAN_ERR_MASK
    crtl = data[1] if (cls & CAN_ERR_CRTL) and len(data) > 1 else 0
    if cls & CAN_ERR_BUSOFF:
        state, warning = BusState.BUS_OFF, False
    elif crtl & _PASSIVE:
        state, warning = BusState.ERROR_PASSIVE, False
    elif crtl & _WARNING:
        state, warning = BusState.ERROR_ACTIVE, True
    elif crtl & CAN_ERR_CRTL_ACTIVE or cls & CAN_ERR_RESTARTED:
        state, warning = BusState.ERROR_ACTIVE, False
    else:
        return None
    tx = rx = None
    if cls & CAN_ERR_CNT and len(data) >= CAN_ERR_DLC:
        tx, rx = data[6], data[7]
    return BusStateEvent(t_ns, state, describe_error_frame(arbitration_id, data), warning, tx, rx)


def error_frame_for(state: BusState, *, warning: bool = False, tx_errors: int | None = None,
                    rx_errors: int | None = None) -> tuple[int, bytes]:
    """``(class mask, data)`` of the error frame a SocketCAN driver sends on entering
    ``state`` — for simulation and tests (the inverse of :func:`decode_error_frame`).

    In the manner of the kernel's ``can_change_state()`` (drivers/net/can/dev/dev.c):
    bus-off is ``CAN_ERR_BUSOFF`` alone; otherwise ``CAN_ERR_CRTL`` with the TX bit of the
    state when the TX counter is at least the RX counter, else the RX bit; error-active is
    ``CAN_ERR_CRTL_ACTIVE``. Counters, when given, go in data[6..7] with ``CAN_ERR_CNT``.
    """
    data = bytearray(CAN_ERR_DLC)
    cls = 0
    tx_side = (tx_errors or 0) >= (rx_errors or 0)
    if state == BusState.BUS_OFF:
        cls = CAN_ERR_BUSOFF
    elif state == BusState.ERROR_PASSIVE:
        cls = CAN_ERR_CRTL
        data[1] = CAN_ERR_CRTL_TX_PASSIVE if tx_side else CAN_ERR_CRTL_RX_PASSIVE
    elif warning:
        cls = CAN_ERR_CRTL
        data[1] = CAN_ERR_CRTL_TX_WARNING if tx_side else CAN_ERR_CRTL_RX_WARNING
    else:
        cls = CAN_ERR_CRTL
        data[1] = CAN_ERR_CRTL_ACTIVE
    if tx_errors is not None or rx_errors is not None:
        cls |= CAN_ERR_CNT
        data[6] = min(max(tx_errors or 0, 0), 255)
        data[7] = min(max(rx_errors or 0, 0), 255)
    return cls, bytes(data)


class BusStateTracker:
    """The current bus state, folded from :class:`BusStateEvent` s.

    Starts ERROR_ACTIVE (a controller comes up error-active). Each event sets the state it
    reports: the kernel sends one on every transition, in both directions.
    """

    __slots__ = ("state", "warning", "events", "transitions")

    def __init__(self) -> None:
        self.state = BusState.ERROR_ACTIVE
        self.warning = False
        self.events = 0
        self.transitions = 0

    def update(self, event: BusStateEvent) -> bool:
        """Apply one event; True when the state changed."""
        self.events += 1
        self.warning = event.warning
        if event.state == self.state:
            return False
        self.state = event.state
        self.transitions += 1
        return True
