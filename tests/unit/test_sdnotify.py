"""sd_notify against a real datagram socket standing in for systemd, and the watchdog pacing:
READY, STATUS, STOPPING; WATCHDOG=1 at the configured fraction of WATCHDOG_USEC while the
loop is healthy, none once it stalls; failures counted, never raised."""

from __future__ import annotations

import os
import socket
import uuid

import pytest

from hfmcd.runtime.systemd import Notifier, WatchdogPacer, watchdog_interval_ns


def test_ready_status_stopping_as_systemd_receives_them(systemd_socket, received):
    path, sock = systemd_socket
    n = Notifier.from_environment({"NOTIFY_SOCKET": path})
    assert n.enabled
    assert n.ready(status="STANDBY: waiting for nodes")
    assert n.status("ACTIVE\nassist conventional")   # a newline would start a new assignment
    assert n.stopping()
    assert n.watchdog()
    assert received(sock) == ["READY=1\nSTATUS=STANDBY: waiting for nodes", "STATUS=ACTIVE assist conventional",
                              "STOPPING=1", "WATCHDOG=1"]
    assert (n.sent, n.send_failures) == (4, 0)
    n.close()


def test_abstract_socket_address(received):
    name = f"hfmcd-test-{uuid.uuid4().hex}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind("\0" + name)
    s.setblocking(False)
    try:
        n = Notifier.from_environment({"NOTIFY_SOCKET": "@" + name})
        assert n.address == b"\0" + name.encode()
        assert n.ready()
        assert received(s) == ["READY=1"]
    finally:
        s.close()


def test_without_notify_socket_everything_is_a_no_op():
    n = Notifier.from_environment({})
    assert not n.enabled
    assert n.ready() is False and n.watchdog() is False
    assert (n.sent, n.send_failures) == (0, 0)
    assert n.watchdog_interval_ns() is None


@pytest.mark.parametrize("value", ["vsock:2:1234", "relative/path"])
def test_unsupported_addresses_disable_notification(value):
    assert not Notifier.from_environment({"NOTIFY_SOCKET": value}).enabled


def test_send_failure_is_counted_never_raised(tmp_path):
    n = Notifier.from_environment({"NOTIFY_SOCKET": str(tmp_path / "gone")})
    for _ in range(3):
        assert n.watchdog() is False
    assert (n.sent, n.send_failures) == (0, 3)
    assert "No such file" in n.last_error


def test_a_full_supervisor_queue_does_not_block(systemd_socket):
    """MSG_DONTWAIT: when systemd stops reading, sends fail fast instead of blocking the loop."""
    path, sock = systemd_socket
    n = Notifier.from_environment({"NOTIFY_SOCKET": path})
    for _ in range(5000):  # far more than a datagram queue holds (net.unix.max_dgram_qlen)
        n.watchdog()
    assert n.send_failures > 0 and n.sent + n.send_failures == 5000


def test_unset_removes_the_variables_from_the_environment(systemd_socket, monkeypatch):
    path, _ = systemd_socket
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "1000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    n = Notifier.from_environment(unset=True)
    assert n.enabled and n.watchdog_interval_ns() == 1_000_000_000
    assert not {"NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"} & set(os.environ)


@pytest.mark.parametrize("env, expected", [
    ({"WATCHDOG_USEC": "1000000"}, 1_000_000_000),
    ({"WATCHDOG_USEC": "250000", "WATCHDOG_PID": "4242"}, 250_000_000),
    ({"WATCHDOG_USEC": "250000", "WATCHDOG_PID": "4243"}, None),   # meant for another process
    ({"WATCHDOG_USEC": "0"}, None),
    ({"WATCHDOG_USEC": "soon"}, None),
    ({"WATCHDOG_USEC": "1000", "WATCHDOG_PID": "x"}, None),
    ({}, None),
])
def test_watchdog_interval_from_the_environment(env, expected):
    assert watchdog_interval_ns(env, pid=4242) == expected


def test_pacer_rejects_nonsense():
    for args in ((0, 0.5), (-1, 0.5), (10, 0.0), (10, 1.0)):
        with pytest.raises(ValueError):
            WatchdogPacer(*args)


def test_loop_pings_at_the_fraction_of_watchdog_usec_and_stops_when_it_stalls(systemd_socket, received):
    """A 500 Hz loop on a simulated clock: healthy for 1 s, then unhealthy (a stalled
    loop, consecutive overruns) for 1 s, then healthy again."""
    path, sock = systemd_socket
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "100000"}  # 100 ms
    n = Notifier.from_environment(env)
    pacer = WatchdogPacer(n.watchdog_interval_ns(), fraction=0.5)
    period_ns = 2_000_000
    seen_at: list[int] = []  # simulated time of each datagram systemd received

    def run(first_tick: int, ticks: int, healthy: bool) -> None:
        for k in range(first_tick, first_tick + ticks):
            now = k * period_ns
            if pacer.due(now, healthy):
                n.watchdog()
            # systemd reads its socket as datagrams arrive (its queue holds only ~10)
            seen_at.extend(now for msg in received(sock) if msg == "WATCHDOG=1")

    run(0, 500, True)
    gaps = {b - a for a, b in zip(seen_at, seen_at[1:])}
    assert gaps == {50_000_000}  # 0.5 x 100 ms; a multiple of the 2 ms period, so exact
    assert seen_at[0] == 0 and len(seen_at) == 20  # 0, 50, ..., 950 ms
    assert n.send_failures == 0

    run(500, 500, False)
    assert len(seen_at) == 20 and pacer.withheld == 500
    # systemd would have killed the service 100 ms after the last ping (at 1.05 s)

    run(1000, 10, True)
    assert seen_at[20:] == [1000 * period_ns]


def test_pacer_with_a_period_that_does_not_divide_the_interval():
    """Ping spacing is the first tick at or after last + fraction x interval: never
    earlier, and later by less than one loop period."""
    pacer = WatchdogPacer(1_000_000_000, fraction=0.5)
    period_ns = 3_000_000  # 333 Hz: 500 ms is not a multiple of 3 ms
    sent = [k * period_ns for k in range(2000) if pacer.due(k * period_ns, True)]
    gaps = [b - a for a, b in zip(sent, sent[1:])]
    assert gaps and all(500_000_000 <= g < 500_000_000 + period_ns for g in gaps)
    assert pacer.pings == len(sent)
