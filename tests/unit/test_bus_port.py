"""CanPort on python-can's virtual bus (and on fakes for failures the virtual bus can't make)."""

from __future__ import annotations

import errno
import itertools
import time
from typing import Any

import can
import pytest

from hfmcd.bus import BusConfig, CanPort, RxFrame, line_rate_hz, open_bus, rx_budget
from hfmcd.bus.errorframes import DEFAULT_ERROR_MASK
from hfmcd.errors import BusError, ConfigError, ParameterError
from hfmcd.protocol import Codec, Frame
from hfmcd.types import BusState

_channels = itertools.count()


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec.load()


@pytest.fixture
def channel() -> str:
    return f"test-bus-{next(_channels)}"


def virtual(channel: str, **kw: Any) -> BusConfig:
    return BusConfig(interface="virtual", channel=channel, **kw)


# ---------------------------------------------------------------------- configuration
def test_config_defaults_are_the_chair_bus() -> None:
    c = BusConfig()
    assert (c.interface, c.channel, c.bitrate, c.receive_own_messages) == ("socketcan", "can0", 1_000_000, False)
    assert c.kernel_filtering and c.error_mask == DEFAULT_ERROR_MASK


@pytest.mark.parametrize(("changes", "name"), [
    ({"interface": "nosuch"}, "bus.interface"),
    ({"channel": ""}, "bus.channel"),
    ({"bitrate": 123_456}, "bus.bitrate"),
    ({"bitrate": True}, "bus.bitrate"),
    ({"tx_timeout_s": 0.5}, "bus.tx_timeout_s"),
    ({"tx_timeout_s": float("nan")}, "bus.tx_timeout_s"),
    ({"error_mask": -1}, "bus.error_mask"),
    ({"kernel_timestamps": "yes"}, "bus.kernel_timestamps"),
    ({"options": {"can_filters": []}}, "bus.options"),
    ({"options": {"channel": "x"}}, "bus.options"),
])
def test_config_rejects_bad_values_by_name(changes: dict[str, Any], name: str) -> None:
    with pytest.raises(ParameterError) as info:
        BusConfig(**changes)
    assert info.value.name == name


def test_config_from_mapping() -> None:
    c = BusConfig.from_mapping({"interface": "virtual", "channel": "x", "bitrate": 500_000})
    assert (c.interface, c.bitrate) == ("virtual", 500_000) and not c.kernel_filtering
    with pytest.raises(ConfigError, match="bitrat"):
        BusConfig.from_mapping({"bitrat": 500_000})
    with pytest.raises(ConfigError):
        BusConfig.from_mapping(["socketcan"])  # type: ignore[arg-type]


def test_open_failure_is_a_bus_error() -> None:
    # Host without AF_CAN: the socket cannot be made; host with it: no such device.
    with pytest.raises(BusError, match="hfmcdnosuch0"):
        open_bus(BusConfig(interface="socketcan", channel="hfmcdnosuch0"), node=None)


def test_socketcan_gets_kernel_filters_and_error_mask(monkeypatch: pytest.MonkeyPatch, codec: Codec) -> None:
    """What open_bus asks of python-can and of the raw socket (no kernel needed here; the
    socketcan tier checks the kernel really filters)."""
    seen: dict[str, Any] = {}

    class FakeSocket:
        def setsockopt(self, level: int, opt: int, value: int) -> None:
            seen["sockopt"] = (level, opt, value)

    class FakeBus:
        socket = FakeSocket()

        def __init__(self, **kwargs: Any) -> None:
            seen["kwargs"] = kwargs

    monkeypatch.setattr(can, "Bus", FakeBus)
    port = open_bus(BusConfig(channel="can0"), codec=codec)
    want = codec.ids_received_by("HFMCD")
    filters = seen["kwargs"]["can_filters"]
    assert {f["can_id"] for f in filters} == want
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in filters)
    # SOL_CAN_RAW = SOL_CAN_BASE (100) + CAN_RAW (1); CAN_RAW_ERR_FILTER = 2 (linux/can/raw.h)
    assert seen["sockopt"] == (101, 2, DEFAULT_ERROR_MASK)
    assert port.accept_ids == want


# ---------------------------------------------------------------------- filters
def test_only_the_nodes_identifiers_reach_the_daemon(channel: str, codec: Codec) -> None:
    with open_bus(virtual(channel), codec=codec) as daemon, open_bus(virtual(channel), node=None) as peer:
        assert daemon.accept_ids == codec.ids_received_by("HFMCD")
        all_ids = sorted(codec.message_id(n) for n in codec.message_names) + [0x7FF, 0x123]
        for arb in all_ids:
            assert peer.send(Frame(arb, b"\x01"))
        got = daemon.drain(100)
        assert [f.arbitration_id for f in got] == sorted(codec.ids_received_by("HFMCD"))
        assert daemon.stats.rx_filtered == len(all_ids) - len(got)
        assert daemon.stats.rx_frames == len(got)


def test_extended_remote_and_fd_frames_are_dropped_and_counted(channel: str) -> None:
    with open_bus(virtual(channel), node=None) as rx, can.Bus(interface="virtual", channel=channel) as tx:
        tx.send(can.Message(arbitration_id=0x180, is_extended_id=True, data=b"x"))
        tx.send(can.Message(arbitration_id=0x180, is_extended_id=False, is_remote_frame=True))
        tx.send(can.Message(arbitration_id=0x180, is_extended_id=False, is_fd=True, data=bytes(12)))
        tx.send(can.Message(arbitration_id=0x180, is_extended_id=False, data=b"ok"))
        got = rx.drain(10)
        assert [(f.arbitration_id, f.data) for f in got] == [(0x180, b"ok")]
        assert rx.stats.rx_unsupported == 3


def test_bad_accept_ids(channel: str) -> None:
    with pytest.raises(ParameterError):
        open_bus(virtual(channel), accept_ids=[0x800])


# ---------------------------------------------------------------------- error frames
def test_error_frames_become_bus_state_events(channel: str, codec: Codec) -> None:
    with open_bus(virtual(channel), codec=codec) as daemon, open_bus(virtual(channel), node=None) as sim:
        assert daemon.bus_state == BusState.ERROR_ACTIVE
        sim.send_error_frame(BusState.ERROR_ACTIVE, warning=True, tx_errors=100)
        sim.send_error_frame(BusState.ERROR_PASSIVE, tx_errors=130)
        got = daemon.drain(10)
        assert all(f.is_error for f in got) and len(got) == 2   # error frames pass the id filter
        assert daemon.bus_state == BusState.ERROR_PASSIVE
        sim.send_error_frame(BusState.BUS_OFF)
        daemon.drain(10)
        assert daemon.bus_state == BusState.BUS_OFF
        sim.send_error_frame(BusState.ERROR_ACTIVE)
        daemon.drain(10)
        events = daemon.take_events()
        assert [(e.state, e.warning) for e in events] == [
            (BusState.ERROR_ACTIVE, True), (BusState.ERROR_PASSIVE, False),
            (BusState.BUS_OFF, False), (BusState.ERROR_ACTIVE, False)]
        assert events[1].tx_errors == 130
        assert daemon.take_events() == []
        assert daemon.bus_state == BusState.ERROR_ACTIVE
        assert (daemon.stats.rx_error_frames, daemon.stats.bus_state_events) == (4, 4)


# ---------------------------------------------------------------------- drain
def test_drain_is_bounded_and_keeps_order(channel: str) -> None:
    with open_bus(virtual(channel), node=None) as rx, open_bus(virtual(channel), node=None) as tx:
        for i in range(5):
            tx.send(Frame(0x100 + i, bytes([i])))
        first = rx.drain(3)
        assert rx.stats.rx_budget_exhausted == 1
        rest = rx.drain(3)
        assert rx.stats.rx_budget_exhausted == 1
        assert [f.arbitration_id for f in first + rest] == [0x100 + i for i in range(5)]
        assert rx.drain(3) == []


def test_kernel_timestamps_are_moved_to_the_monotonic_clock(channel: str) -> None:
    # The virtual bus stamps a frame with time.time() when it is sent (python-can), as the
    # kernel stamps it on receive; the port subtracts (wall - monotonic) read at the drain.
    # Slack 2 µs: a float epoch time near 1.8e9 s resolves 2^-22 s = 0.24 µs, plus the
    # rounding of two clock reads (1 ns each); NTP slewing in between is ppm-level.
    with open_bus(virtual(channel), node=None) as rx, open_bus(virtual(channel), node=None) as tx:
        before = time.monotonic_ns()
        tx.send(Frame(0x100, b""))
        after = time.monotonic_ns()
        (f,) = rx.drain(1)
        assert before - 2_000 <= f.t_ns <= after + 2_000


class FakeBus:
    """Just enough of can.BusABC to make failures the virtual bus cannot."""

    def __init__(self, messages: list[Any] | None = None, send_error: Exception | None = None,
                 recv_error: Exception | None = None) -> None:
        self.messages = list(messages or [])
        self.send_error = send_error
        self.recv_error = recv_error

    def recv(self, timeout: float | None = None) -> Any:
        if self.messages:
            return self.messages.pop(0)
        if self.recv_error:
            raise self.recv_error
        return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.send_error:
            raise self.send_error

    def shutdown(self) -> None:
        pass


def msg(arb: int, timestamp: float) -> can.Message:
    return can.Message(arbitration_id=arb, data=b"\x00", is_extended_id=False, timestamp=timestamp)


def test_unbelievable_timestamps_fall_back_to_the_read_time() -> None:
    # An interface stamping from its own power-up (t = 5 s) is 60+ s off the wall clock.
    clock = iter(range(1_000, 10_000, 1_000))
    port = CanPort(FakeBus([msg(1, 5.0)]), BusConfig(interface="virtual", channel="f"), None,
                   clock_ns=lambda: next(clock), wall_ns=lambda: 1_700_000_000 * 10**9)
    (f,) = port.drain(5)
    assert port.stats.timestamp_fallbacks == 1
    assert f.t_ns == 2_000          # the read-time clock, not 5 s


def test_without_kernel_timestamps_the_port_clock_stamps() -> None:
    port = CanPort(FakeBus([msg(1, 1e9)]), BusConfig(interface="virtual", channel="f", kernel_timestamps=False),
                   None, clock_ns=lambda: 42)
    assert port.drain(5) == [RxFrame(42, 1, b"\x00", False)]


def test_read_failure_is_counted_and_ends_the_drain() -> None:
    port = CanPort(FakeBus([msg(1, time.time())], recv_error=can.CanOperationError("down", errno.ENETDOWN)),
                   BusConfig(interface="virtual", channel="f"), None)
    got = port.drain(5)
    assert [f.arbitration_id for f in got] == [1]
    assert port.stats.rx_read_errors == 1 and "down" in port.stats.last_error


# ---------------------------------------------------------------------- send
@pytest.mark.parametrize(("error", "field"), [
    (can.CanOperationError("Failed to transmit: No buffer space available", errno.ENOBUFS), "tx_buffer_full"),
    (can.CanOperationError("Transmit buffer full"), "tx_buffer_full"),
    (can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN), "tx_errors"),
    (OSError(errno.EIO, "I/O error"), "tx_errors"),
])
def test_send_never_raises_and_counts(error: Exception, field: str) -> None:
    port = CanPort(FakeBus(send_error=error), BusConfig(interface="virtual", channel="f"), None)
    assert port.send(Frame(0x100, b"\x00")) is False
    assert getattr(port.stats, field) == 1 and port.stats.tx_frames == 0
    assert "0x100" in port.stats.last_error


def test_full_queue_on_the_virtual_bus_is_counted(channel: str) -> None:
    with open_bus(virtual(channel, options={"rx_queue_size": 1}), node=None) as slow, \
            open_bus(virtual(channel), node=None) as tx:
        assert tx.send(Frame(0x100, b"1"))
        assert not tx.send(Frame(0x100, b"2"))      # the slow reader's queue is full
        assert (tx.stats.tx_frames, tx.stats.tx_buffer_full) == (1, 1)
        assert [f.data for f in slow.drain(5)] == [b"1"]


# ---------------------------------------------------------------------- budget
@pytest.mark.parametrize("bitrate", [125_000, 500_000, 1_000_000])
@pytest.mark.parametrize("period_s", [0.002, 0.004, 0.02])
def test_rx_budget_covers_a_full_bus(bitrate: int, period_s: float) -> None:
    budget = rx_budget(bitrate, period_s)
    full_bus = period_s * line_rate_hz(bitrate, 0)     # DLC-0 frames back to back
    assert 2 * full_bus <= budget < 2 * full_bus + 1


def test_line_rate_and_budget_arguments() -> None:
    # 8-byte frame without stuff bits: 47 + 64 = 111 bits
    assert line_rate_hz(1_000_000, 8) == pytest.approx(1_000_000 / 111)
    with pytest.raises(ParameterError):
        line_rate_hz(1_000_000, 9)
    with pytest.raises(ParameterError, match="margin"):
        rx_budget(1_000_000, 0.002, margin=0.5)
    with pytest.raises(ParameterError, match="period_s"):
        rx_budget(1_000_000, 0.0)

