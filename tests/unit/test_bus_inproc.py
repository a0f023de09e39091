"""The in-process bus (hfmcd.bus.inproc): python-can's virtual bus semantics without the copy,
and the shared-frame contract that makes the missing copy safe."""

from __future__ import annotations

import itertools
import threading

import can
import pytest

from hfmcd.bus import BusConfig, InProcessBus, open_bus
from hfmcd.bus.inproc import INTERFACE
from hfmcd.protocol import Codec, Side, Sync, TorqueCommand
from hfmcd.types import BusState, MotorMode

_channels = itertools.count()


@pytest.fixture
def channel() -> str:
    return f"test-inproc-{next(_channels)}"


def msg(arb: int, data: bytes = b"\x01\x02") -> can.Message:
    return can.Message(arbitration_id=arb, data=data, is_extended_id=False)


def test_frames_reach_every_other_bus_in_order_and_not_the_sender(channel: str) -> None:
    with InProcessBus(channel) as a, InProcessBus(channel) as b, InProcessBus(channel) as c:
        for i in range(5):
            a.send(msg(0x100 + i))
        for rx in (b, c):
            assert [rx.recv(0).arbitration_id for _ in range(5)] == [0x100 + i for i in range(5)]
            assert rx.recv(0) is None
        assert a.recv(0) is None             # receive_own_messages off


def test_channels_are_apart(channel: str) -> None:
    with InProcessBus(channel) as a, InProcessBus(channel + "-other") as b:
        a.send(msg(1))
        assert b.recv(0) is None


def test_receive_own_messages(channel: str) -> None:
    with InProcessBus(channel, receive_own_messages=True) as a:
        a.send(msg(7))
        got = a.recv(0)
        assert got is not None and got.arbitration_id == 7


def test_receivers_share_one_object_stamped_once(channel: str) -> None:
    """The contract: no copy. Every receiver gets the sent object itself, stamped with
    the channel, is_rx and one send time."""
    with InProcessBus(channel) as a, InProcessBus(channel) as b, InProcessBus(channel) as c:
        m = msg(0x10)
        m.timestamp = 5.0
        a.send(m)
        rb, rc = b.recv(0), c.recv(0)
        assert rb is m and rc is m
        assert m.channel == channel and m.is_rx and m.timestamp != 5.0


def test_preserve_timestamps(channel: str) -> None:
    with InProcessBus(channel, preserve_timestamps=True) as a, InProcessBus(channel) as b:
        m = msg(1)
        m.timestamp = 12.5
        a.send(m)
        got = b.recv(0)
        assert got is not None and got.timestamp == 12.5


def test_a_full_receive_queue_fails_the_send_but_not_the_others(channel: str) -> None:
    with InProcessBus(channel) as a, InProcessBus(channel, rx_queue_size=2) as small, InProcessBus(channel) as big:
        a.send(msg(1))
        a.send(msg(2))
        with pytest.raises(can.CanOperationError, match="receive queue full"):
            a.send(msg(3))
        assert [small.recv(0).arbitration_id for _ in range(2)] == [1, 2] and small.recv(0) is None
        assert [big.recv(0).arbitration_id for _ in range(3)] == [1, 2, 3]


def test_bad_queue_size_is_refused() -> None:
    with pytest.raises(ValueError, match="rx_queue_size"):
        InProcessBus("x", rx_queue_size=-1)


def test_closed_bus_refuses_and_leaves_the_channel(channel: str) -> None:
    a, b = InProcessBus(channel), InProcessBus(channel)
    b.shutdown()
    a.send(msg(1))                           # nobody left to receive: not an error
    with pytest.raises(can.CanOperationError):
        b.send(msg(1))
    with pytest.raises(can.CanOperationError):
        b.recv(0)
    assert {"interface": INTERFACE, "channel": channel} in InProcessBus._detect_available_configs()
    a.shutdown()
    assert {"interface": INTERFACE, "channel": channel} not in InProcessBus._detect_available_configs()


def test_software_filters_go_through_busabc(channel: str) -> None:
    with InProcessBus(channel) as a, InProcessBus(channel, can_filters=[{"can_id": 0x20, "can_mask": 0x7FF}]) as b:
        a.send(msg(0x10))
        a.send(msg(0x20))
        # BusABC.recv skips the filtered frame and tries again while its timeout lasts
        # (with 0 it gives up after one frame, as on python-can's virtual bus); both
        # frames are already queued, so the 5 s is never waited
        got = b.recv(5.0)
        assert got is not None and got.arbitration_id == 0x20
        assert b.recv(0) is None


def test_recv_with_a_timeout_wakes_on_a_frame_from_another_thread(channel: str) -> None:
    with InProcessBus(channel) as a, InProcessBus(channel) as b:
        started = threading.Event()

        def later() -> None:
            started.wait()
            a.send(msg(0x33))

        t = threading.Thread(target=later)
        t.start()
        started.set()
        # a generous timeout: the test does not time anything, it only must not hang
        got = b.recv(10.0)
        t.join()
        assert got is not None and got.arbitration_id == 0x33
        assert b.recv(0.0) is None


def test_config_and_open_bus_name_it() -> None:
    assert BusConfig(interface=INTERFACE, channel="x").interface == INTERFACE
    assert can.interfaces.BACKENDS[INTERFACE] == ("hfmcd.bus.inproc", "InProcessBus")


def test_two_ports_talk_the_protocol_and_error_frames(channel: str) -> None:
    """CanPort on the in-process bus as the daemon and the chair use it: decoded frames,
    the receiving port's filter, error frames folded into bus_state."""
    codec = Codec.load()
    cfg = BusConfig(interface=INTERFACE, channel=channel, kernel_timestamps=False)
    now = [1000]
    with open_bus(cfg, codec=codec, clock_ns=lambda: now[0]) as daemon, \
            open_bus(cfg, node=None, clock_ns=lambda: now[0]) as chair:
        sent = [codec.encode(TorqueCommand(Side.L, 3.5, MotorMode.TORQUE)), codec.encode(Sync(4))]
        assert all(daemon.send(f) for f in sent)
        got = chair.drain(10)
        assert [(f.arbitration_id, f.data, f.t_ns) for f in got] == [
            (f.arbitration_id, bytes(f.data), 1000) for f in sent]
        # the daemon does not receive the SYNC it filters out, nor its own frames
        chair.send(codec.encode(Sync(5)))
        assert daemon.drain(10) == [] and daemon.stats.rx_filtered == 1
        chair.send_error_frame(BusState.ERROR_PASSIVE)
        (err,) = daemon.drain(10)
        assert err.is_error and daemon.bus_state == BusState.ERROR_PASSIVE


def test_a_frame_is_the_same_for_every_receiver_after_the_sender_moves_on(channel: str) -> None:
    """CanPort builds a fresh Message per send, so a later send never changes what an
    earlier receiver holds (the half of the contract the sender keeps)."""
    cfg = BusConfig(interface=INTERFACE, channel=channel, kernel_timestamps=False)
    with open_bus(cfg, node=None) as tx, open_bus(cfg, node=None) as rx1, open_bus(cfg, node=None) as rx2:
        for i in range(3):
            tx.send(can.Message(arbitration_id=0x50, data=bytes([i] * 4), is_extended_id=False))
        a, b = rx1.drain(10), rx2.drain(10)
        assert [f.data for f in a] == [f.data for f in b] == [bytes([i] * 4) for i in range(3)]
        assert all(type(f.data) is bytes for f in a)     # the port copies out: nothing shared left
