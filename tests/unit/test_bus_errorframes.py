"""Error frames -> bus-state events, on frames built by hand from linux/can/error.h.

Every frame below is written as the bytes a SocketCAN driver puts in ``struct can_frame``
(error class in can_id, controller status in data[1], counters in data[6..7]), not built with
the code under test.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hfmcd.bus import errorframes as ef
from hfmcd.bus.errorframes import BusStateTracker, decode_error_frame, error_frame_for
from hfmcd.types import BusState

ERROR_H = Path("/usr/include/linux/can/error.h")


def frame(*data: int) -> bytes:
    return bytes(data) + bytes(8 - len(data))


@pytest.mark.parametrize(("can_id", "data", "state", "warning"), [
    # CAN_ERR_CRTL (0x4) with CAN_ERR_CRTL_TX_PASSIVE (0x20) in data[1]
    (0x004, frame(0, 0x20), BusState.ERROR_PASSIVE, False),
    # CAN_ERR_CRTL_RX_PASSIVE (0x10)
    (0x004, frame(0, 0x10), BusState.ERROR_PASSIVE, False),
    # both warning bits (0x04 | 0x08): still error-active in ISO 11898-1 terms
    (0x004, frame(0, 0x0C), BusState.ERROR_ACTIVE, True),
    # CAN_ERR_CRTL_ACTIVE (0x40): back to error-active
    (0x004, frame(0, 0x40), BusState.ERROR_ACTIVE, False),
    # CAN_ERR_BUSOFF (0x40 in can_id), no data
    (0x040, frame(), BusState.BUS_OFF, False),
    # CAN_ERR_RESTARTED (0x100): the controller came back after bus-off
    (0x100, frame(), BusState.ERROR_ACTIVE, False),
    # bus-off together with a passive report: the more severe wins
    (0x044, frame(0, 0x20), BusState.BUS_OFF, False),
    # passive with a warning bit of the other direction: passive wins
    (0x004, frame(0, 0x24), BusState.ERROR_PASSIVE, False),
    # the raw can_id, CAN_ERR_FLAG (0x20000000) included, as a C program would read it
    (0x20000040, frame(), BusState.BUS_OFF, False),
])
def test_state_reports(can_id: int, data: bytes, state: BusState, warning: bool) -> None:
    ev = decode_error_frame(can_id, data, t_ns=123)
    assert ev is not None
    assert (ev.state, ev.warning, ev.t_ns) == (state, warning, 123)
    assert ev.tx_errors is None and ev.rx_errors is None   # no CAN_ERR_CNT


@pytest.mark.parametrize(("can_id", "data"), [
    (0x008, frame(0, 0, 0x04, 0x0A)),   # CAN_ERR_PROT: stuff error in the data field
    (0x020, frame()),                   # CAN_ERR_ACK: nobody acknowledged
    (0x080, frame()),                   # CAN_ERR_BUSERROR
    (0x002, frame(12)),                 # CAN_ERR_LOSTARB in bit 12
    (0x004, frame(0, 0x01)),            # controller: RX overflow only
    (0x004, frame(0, 0x00)),            # controller: unspecified
    (0x010, frame(0, 0, 0, 0, 0x04)),   # CAN_ERR_TRX: CANH no wire
    (0x004, b""),                       # truncated: data[1] missing
    (0x000, b""),                       # no class at all
])
def test_no_state_information_gives_no_event(can_id: int, data: bytes) -> None:
    assert decode_error_frame(can_id, data) is None


def test_error_counters_are_read_when_present() -> None:
    # CAN_ERR_CRTL | CAN_ERR_CNT, TX passive, TX counter 136, RX counter 5
    ev = decode_error_frame(0x204, frame(0, 0x20, 0, 0, 0, 0, 136, 5))
    assert ev is not None and ev.state == BusState.ERROR_PASSIVE
    assert (ev.tx_errors, ev.rx_errors) == (136, 5)
    assert "tx-passive" in ev.detail and "tx=136 rx=5" in ev.detail


def test_detail_names_every_class() -> None:
    text = ef.describe_error_frame(0x04C, frame(0, 0x30, 0x04))
    assert {"controller: rx-passive+tx-passive", "protocol", "bus-off"} <= set(text.split(", "))


@given(state=st.sampled_from(list(BusState)), warning=st.booleans(),
       tx=st.none() | st.integers(0, 255), rx=st.none() | st.integers(0, 255))
def test_simulated_error_frames_decode_to_their_state(state: BusState, warning: bool,
                                                       tx: int | None, rx: int | None) -> None:
    cls, data = error_frame_for(state, warning=warning, tx_errors=tx, rx_errors=rx)
    assert len(data) == ef.CAN_ERR_DLC
    ev = decode_error_frame(cls, data)
    assert ev is not None and ev.state == state
    assert ev.warning == (warning and state == BusState.ERROR_ACTIVE)
    if tx is not None or rx is not None:
        assert (ev.tx_errors, ev.rx_errors) == (tx or 0, rx or 0)


def test_tracker_follows_the_kernel_reports() -> None:
    tr = BusStateTracker()
    assert tr.state == BusState.ERROR_ACTIVE
    seq = [(0x004, frame(0, 0x08)), (0x004, frame(0, 0x20)), (0x040, frame()),
           (0x100, frame()), (0x004, frame(0, 0x40))]
    states, changed = [], []
    for can_id, data in seq:
        ev = decode_error_frame(can_id, data)
        assert ev is not None
        changed.append(tr.update(ev))
        states.append(tr.state)
    assert states == [BusState.ERROR_ACTIVE, BusState.ERROR_PASSIVE, BusState.BUS_OFF,
                      BusState.ERROR_ACTIVE, BusState.ERROR_ACTIVE]
    assert changed == [False, True, True, True, False]
    assert (tr.events, tr.transitions) == (5, 3)


@pytest.mark.skipif(not ERROR_H.exists(), reason="no linux/can/error.h on this host")
def test_constants_match_the_kernel_header() -> None:
    defines = dict(re.findall(r"#define\s+(CAN_ERR\w*|CAN_ERROR\w*)\s+(0x[0-9A-Fa-f]+|\d+)U?", ERROR_H.read_text()))
    can_h = ERROR_H.parent.parent / "can.h"
    defines.update(re.findall(r"#define\s+(CAN_ERR_FLAG|CAN_ERR_MASK)\s+(0x[0-9A-Fa-f]+)U?", can_h.read_text()))
    names = [n for n in dir(ef) if n.startswith(("CAN_ERR_", "CAN_ERROR_"))]
    assert len(names) >= 20      # the filter above found the module's constants
    for name in names:
        assert int(defines[name], 0) == getattr(ef, name), name
