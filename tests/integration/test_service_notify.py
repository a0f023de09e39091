"""sd_notify through the control service on a running daemon, against a real datagram socket
standing in for systemd: READY=1 once the loop runs, STATUS= with the safety state as it
changes, WATCHDOG=1 every half of WATCHDOG_USEC while the loop ticks healthily, none while
it is starved or stopped, STOPPING=1 when the shutdown begins."""

from __future__ import annotations

import pytest

from hfmcd.runtime.systemd import Notifier
from hfmcd.types import SafetyState

from test_service_support import Served

WATCHDOG_USEC = 1_000_000     # WatchdogSec=1s of systemd/hfmcd.service
PING_EVERY_TICKS = 250        # half of it at 2 ms periods


@pytest.fixture
def systemd(systemd_socket):
    """systemd's notify socket (tests/conftest.py) and a Notifier for it."""
    path, sock = systemd_socket
    notifier = Notifier.from_environment({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": str(WATCHDOG_USEC)})
    yield sock, notifier
    notifier.close()


def test_ready_status_watchdog_and_stopping(tmp_path, systemd, received):
    sock, notifier = systemd
    s = Served(tmp_path, "standstill", notifier=notifier)
    try:
        assert received(sock) == []                      # nothing before the loop has run
        s.step()
        first = received(sock)
        assert first[0].startswith("READY=1\nSTATUS=STANDBY, assist conventional")
        assert first[1:] == ["WATCHDOG=1"]               # the first healthy tick pings
        active = s.until(lambda o: o.safety.state == SafetyState.ACTIVE, 3.0, "ACTIVE")
        s.run_for(2.0)
        msgs = received(sock)
        statuses = [m for m in msgs if m.startswith("STATUS=")]
        assert statuses[-1] == "STATUS=ACTIVE, assist conventional"
        assert all(m.startswith("STATUS=STANDBY") for m in statuses[:-1])
        # every 0.5 s of loop time: ticks 250, 500, ... up to the last one stepped
        pings = msgs.count("WATCHDOG=1")
        assert pings == (s.tick - 1) // PING_EVERY_TICKS
        assert s.service.pacer.pings == pings + 1 and active.tick < s.tick

        # starved: every period computes for 1.5 periods; from 20 overruns in a row no ping,
        # though at least 3 would be due in the 1.5 s of loop time that follow
        for _ in range(20):
            s.loop.stall_ns = 3 * s.session.period_ns // 2
            s.step()
        # each 1.5-period stall also misses the next deadline, and the loop counts every
        # missed deadline as an overrun: the FAULT can come within these 20 periods already
        onset = received(sock)
        for _ in range(2 * PING_EVERY_TICKS):
            s.loop.stall_ns = 3 * s.session.period_ns // 2
            s.step()
        starved = received(sock)
        assert "WATCHDOG=1" not in starved
        assert any(m.startswith("STATUS=FAULT, assist conventional, LOOP_OVERRUN_FAULT") for m in onset + starved)
        assert s.service.pacer.withheld >= 2 * PING_EVERY_TICKS

        # fed again: the loop is healthy, the ping resumes (the FAULT stays latched for a reset)
        s.run_for(0.1)
        assert received(sock).count("WATCHDOG=1") == 1

        # a loop that stops calling step pings nothing: nothing else sends
        assert received(sock) == []

        s.session.shutdown()
        assert received(sock)[0].startswith("STOPPING=1")
    finally:
        s.close()
    assert "STOPPING=1" not in "".join(received(sock))   # once only, not again at close
    assert notifier.send_failures == 0


def test_stopping_at_close_when_the_loop_never_shut_down(tmp_path, systemd, received):
    sock, notifier = systemd
    s = Served(tmp_path, "standstill", notifier=notifier)
    s.step()
    received(sock)
    s.close()
    assert received(sock) == ["STOPPING=1\nSTATUS=stopping: controlled stop, then exit"]


def test_no_watchdog_without_watchdog_usec(tmp_path, systemd, received):
    sock, _ = systemd
    notifier = Notifier.from_environment({"NOTIFY_SOCKET": sock.getsockname()})
    s = Served(tmp_path, "standstill", notifier=notifier)
    try:
        s.run_for(1.2)
        msgs = received(sock)
        assert msgs[0].startswith("READY=1") and "WATCHDOG=1" not in msgs and s.service.pacer is None
    finally:
        s.close()
        notifier.close()


def test_notify_without_a_control_socket(tmp_path, systemd, received):
    """``socket_path=None``: sd_notify only (``hfmcd run --sim`` from a shell, say)."""
    from hfmcd.params.tunables import TUNABLES
    from hfmcd.runtime.daemon import DaemonOptions, Session
    from hfmcd.runtime.service import ControlService

    sock, notifier = systemd
    session = Session(DaemonOptions(params=TUNABLES.defaults(), sim_scenario="standstill"))
    try:
        svc = ControlService.attach(session, socket_path=None, etc_params=TUNABLES.defaults(), state_dir=None,
                                    notifier=notifier)
        for _ in range(PING_EVERY_TICKS + 1):
            session.step()
        assert svc.server is None and svc.status()["ipc"] is None
        msgs = received(sock)
        assert msgs[0].startswith("READY=1") and msgs.count("WATCHDOG=1") == 2
        svc.close()
        assert received(sock)[0].startswith("STOPPING=1")
    finally:
        session.close()
