"""sd_notify, spoken directly, and the pacing of watchdog pings (layer L3).

The protocol (sd_notify(3)) is one datagram of newline-separated ``KEY=value`` lines to
the AF_UNIX socket named by ``$NOTIFY_SOCKET`` (a leading ``@`` names an abstract socket:
the ``@`` becomes a NUL byte). What hfmcd sends:

* ``READY=1`` once the bus is open and the loop runs (Type=notify start-up completes);
* ``STATUS=...`` a one-line safety summary, shown by ``systemctl status hfmcd``;
* ``WATCHDOG=1`` only while the loop is healthy, paced by :class:`WatchdogPacer` to a
  fraction of ``$WATCHDOG_USEC``; a stalled or unhealthy loop stops pinging and systemd
  kills and restarts the service (the motors' own command watchdog has already dropped
  them to zero torque by then);
* ``STOPPING=1`` when the daemon begins to shut down.

Sending never blocks (MSG_DONTWAIT) and never raises: a failure is counted in
``send_failures``, because a missing supervisor must not stop the chair's control loop.
Without ``$NOTIFY_SOCKET`` (run from a shell) every call is a no-op returning False.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger("hfmcd.systemd")


def _address(value: str | None) -> str | bytes | None:
    if not value:
        return None
    if value.startswith("@"):
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    return None  # vsock: and other transports of later systemd versions: not supported


def watchdog_interval_ns(environ: Mapping[str, str] | None = None, pid: int | None = None) -> int | None:
    """The watchdog timeout systemd set (``$WATCHDOG_USEC``), in ns; None when disabled,
    malformed, or meant for another process (``$WATCHDOG_PID`` not ours)."""
    env = os.environ if environ is None else environ
    usec = env.get("WATCHDOG_USEC")
    if not usec:
        return None
    try:
        value = int(usec)
    except ValueError:
        return None
    if value <= 0:
        return None
    wpid = env.get("WATCHDOG_PID")
    if wpid:
        try:
            if int(wpid) != (os.getpid() if pid is None else pid):
                return None
        except ValueError:
            return None
    return value * 1000


class Notifier:
    """Sends sd_notify messages to ``address`` (a path, or bytes starting with NUL)."""

    def __init__(self, address: str | bytes | None, watchdog_ns: int | None = None) -> None:
        self.address = address
        self._watchdog_ns = watchdog_ns
        self._sock: socket.socket | None = None
        self.sent = 0
        self.send_failures = 0
        self.last_error: str | None = None

    @classmethod
    def from_environment(cls, environ: Mapping[str, str] | None = None, *, unset: bool = False) -> Notifier:
        """A Notifier for ``$NOTIFY_SOCKET``; a no-op one when it is unset.

        ``unset``: remove NOTIFY_SOCKET, WATCHDOG_USEC and WATCHDOG_PID from os.environ
        (like sd_notify's ``unset_environment``), so that child processes (the record
        writer) do not inherit them.
        """
        env = os.environ if environ is None else environ
        raw = env.get("NOTIFY_SOCKET")
        addr = _address(raw)
        if raw and addr is None:
            log.warning("NOTIFY_SOCKET=%r is not a path or abstract socket; not notifying", raw)
        n = cls(addr, watchdog_interval_ns(env))
        if unset and environ is None:
            for k in ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID"):
                os.environ.pop(k, None)
        return n

    @property
    def enabled(self) -> bool:
        return self.address is not None

    def watchdog_interval_ns(self) -> int | None:
        """The watchdog timeout read at construction (None: no watchdog)."""
        return self._watchdog_ns if self.enabled else None

    def notify(self, *assignments: str) -> bool:
        """Send ``KEY=value`` lines in one datagram; True if the kernel took it."""
        if self.address is None:
            return False
        data = "\n".join(assignments).encode()
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self._sock.sendto(data, socket.MSG_DONTWAIT, self.address)
        except OSError as exc:
            self.send_failures += 1
            if self.last_error is None:  # once: a missing supervisor would repeat it every ping
                log.warning("sd_notify to %r failed: %s (counted, not retried)", self.address, exc)
            self.last_error = str(exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        return self.notify("READY=1", *([f"STATUS={_one_line(status)}"] if status else []))

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={_one_line(text)}")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str | None = None) -> bool:
        return self.notify("STOPPING=1", *([f"STATUS={_one_line(status)}"] if status else []))

    def extend_timeout(self, usec: int) -> bool:
        """Ask for more start-up (or stop) time: e.g. while waiting for can0 to come up."""
        return self.notify(f"EXTEND_TIMEOUT_USEC={int(usec)}")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


class WatchdogPacer:
    """When to send WATCHDOG=1: every ``fraction`` of the watchdog interval, only while the
    loop is healthy (pure: the loop passes its clock).

    sd_watchdog_enabled(3) recommends pinging at half the interval, so one late ping
    still lands in time. The daemon defines healthy: a tick ran within the last few
    periods and no consecutive-overrun fault is latched. The pacer is asked from the loop
    itself, so a loop that has stopped ticking never asks, and never pings.
    """

    __slots__ = ("interval_ns", "period_ns", "_last_ns", "pings", "withheld")

    def __init__(self, interval_ns: int, fraction: float = 0.5) -> None:
        if interval_ns <= 0 or not 0.0 < fraction < 1.0:
            raise ValueError(f"interval_ns > 0 and fraction in (0, 1) (got {interval_ns}, {fraction})")
        self.interval_ns = interval_ns
        self.period_ns = int(interval_ns * fraction)
        self._last_ns: int | None = None
        self.pings = 0
        self.withheld = 0  # asks refused because the loop was unhealthy

    def due(self, now_ns: int, loop_healthy: bool) -> bool:
        """True when a ping should go now (and counts it as sent)."""
        if not loop_healthy:
            self.withheld += 1
            return False
        if self._last_ns is not None and now_ns - self._last_ns < self.period_ns:
            return False
        self._last_ns = now_ns
        self.pings += 1
        return True
