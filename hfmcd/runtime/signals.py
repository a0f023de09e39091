"""What each signal does to the daemon: none but SIGKILL ends it without a controlled stop.

A signal's default action ends a process at once: the motors get no further command (their
own 100 ms watchdog then drops them to zero torque, mid-push), the record is cut off and
the control socket is left behind. So while the daemon runs, every signal whose default is
to end it is caught (docs/operations.md, "Signals"):

* **stop** (SIGTERM, SIGINT, SIGHUP, SIGQUIT, SIGXCPU, SIGPWR): the controlled shutdown
  that SIGTERM starts, and exit 0. SIGHUP does not reload the configuration: a reload
  would change parameters of a running chair outside the control socket's checks and
  record; ``hfmcd param set`` and ``param load`` are the live path. SIGXCPU is the
  kernel's warning that a real-time limit (RLIMIT_RTTIME) is near; SIGPWR, a UPS's
  power-failure notice.
* **ignored, logged once each** (SIGUSR1, SIGUSR2, SIGALRM, SIGVTALRM, SIGPROF, SIGIO,
  SIGSTKFLT, SIGTSTP, SIGTTIN, SIGTTOU and the real-time signals): nothing in hfmcd
  sends them; a stray one must neither stop the rider's assist nor freeze the loop.
* **SIG_IGN** (SIGPIPE, SIGXFSZ): a closed pipe or a file-size limit becomes an error
  (EPIPE, EFBIG) where it happens, which the control socket and the recorder handle.

Left at their defaults: SIGKILL and SIGSTOP (cannot be caught), the synchronous faults
(SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGTRAP, SIGSYS: the process is broken, the motors'
watchdog takes over) and SIGABRT (``abort()``, and systemd's watchdog kill of a stalled
loop, which could not run a handler anyway).

A handler only notes the signal (Python runs it in the loop's thread between two
bytecodes); the loop asks :meth:`SignalPolicy.should_stop` once a period, which also logs
what came.
"""

from __future__ import annotations

import logging
import signal
from collections.abc import Callable
from types import FrameType
from typing import Any

log = logging.getLogger("hfmcd.daemon")

STOP_SIGNALS: tuple[signal.Signals, ...] = (
    signal.SIGTERM, signal.SIGINT, signal.SIGHUP, signal.SIGQUIT, signal.SIGXCPU, signal.SIGPWR)
NOTED_SIGNALS: tuple[int, ...] = (
    signal.SIGUSR1, signal.SIGUSR2, signal.SIGALRM, signal.SIGVTALRM, signal.SIGPROF, signal.SIGIO,
    signal.SIGSTKFLT, signal.SIGTSTP, signal.SIGTTIN, signal.SIGTTOU,
    *range(signal.SIGRTMIN, signal.SIGRTMAX + 1))
IGNORED_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGPIPE, signal.SIGXFSZ)


def signal_name(signum: int) -> str:
    """``SIGHUP``; ``SIGRTMIN+3`` for a real-time signal."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"SIGRTMIN+{signum - signal.SIGRTMIN}"


class SignalPolicy:
    """The daemon's signal handlers, installed by :meth:`install` and put back by
    :meth:`restore` (a context manager does both).

    ``stop_signal``: the first stop signal that came (None: none yet). ``noted``: how many
    of each ignored signal came, by name.
    """

    def __init__(self) -> None:
        self.stop_signal: int | None = None
        self.noted: dict[str, int] = {}
        self._unlogged: list[int] = []
        self._stop_logged = False
        self._old: dict[int, Any] = {}

    def install(self) -> None:
        """Install the handlers; call from the main thread (Python's rule for signals)."""
        for sig in STOP_SIGNALS:
            self._set(sig, self._on_stop)
        for sig in NOTED_SIGNALS:
            self._set(sig, self._on_noted)
        for sig in IGNORED_SIGNALS:
            self._set(sig, signal.SIG_IGN)

    def restore(self) -> None:
        """Put back the handlers that were there before :meth:`install`."""
        for sig, old in self._old.items():
            signal.signal(sig, signal.SIG_DFL if old is None else old)  # None: set outside Python
        self._old.clear()

    def __enter__(self) -> SignalPolicy:
        self.install()
        return self

    def __exit__(self, *exc: object) -> None:
        self.restore()

    def should_stop(self) -> bool:
        """True once a stop signal came; logs (once each) what came since the last call."""
        while self._unlogged:
            signum = self._unlogged.pop(0)
            log.warning("%s ignored: hfmcd stops on SIGTERM, SIGINT or SIGHUP (docs/operations.md, "
                        "\"Signals\")", signal_name(signum))
        if self.stop_signal is None:
            return False
        if not self._stop_logged:
            self._stop_logged = True
            log.info("%s: controlled stop, then exit", signal_name(self.stop_signal))
        return True

    def _set(self, sig: int, handler: Callable[[int, FrameType | None], Any] | int) -> None:
        self._old.setdefault(sig, signal.getsignal(sig))
        signal.signal(sig, handler)

    def _on_stop(self, signum: int, _frame: FrameType | None) -> None:
        if self.stop_signal is None:
            self.stop_signal = signum

    def _on_noted(self, signum: int, _frame: FrameType | None) -> None:
        name = signal_name(signum)
        count = self.noted.get(name, 0)
        self.noted[name] = count + 1
        if count == 0:
            self._unlogged.append(signum)
