"""Helpers of the two-process tier: `hfmcd sim` and `hfmcd run` as real processes on vcan,
`candump -L` capturing the bus into a file beside them.

Every wait here only bounds a failing run (Python in the emulated VM imports for tens of
seconds and computes ten times slower than on the host); nothing measures time.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from vcan_tools import LOG_LINE, PROBE_ID, VCAN, cansend

START_DEADLINE_S = 120.0   # imports in the VM: 25–65 s measured
CAN_ERR_FLAG = 0x20000000


@contextlib.contextmanager
def scratch(keep: Path) -> Iterator[Path]:
    """A directory in memory (/dev/shm) for the capture and the processes' output, copied
    to ``keep`` at the end. The vcan VM's root is a 9p share of the host: candump writing a
    line per frame there measured 32 ms of daemon compute a period instead of 14 ms (the
    share's traffic holds up the whole emulated machine)."""
    shm = Path("/dev/shm")
    base = str(shm) if shm.is_dir() and os.access(shm, os.W_OK) else None
    d = Path(tempfile.mkdtemp(prefix="hfmcd-vcan-", dir=base))
    try:
        yield d
    finally:
        for f in d.iterdir():
            shutil.copy(f, keep / f.name)
        shutil.rmtree(d, ignore_errors=True)


def hfmcd(*args: str) -> list[str]:
    """The command line of `hfmcd ARGS` with this interpreter (no console script needed)."""
    return [sys.executable, "-c", "import sys; from hfmcd.cli.main import main; sys.exit(main())", *args]


class Process:
    """A subprocess with its stdout and stderr in files (nothing can block on a full pipe)."""

    def __init__(self, name: str, argv: Sequence[str], directory: Path) -> None:
        self.name = name
        self.out_path = directory / f"{name}.out"
        self.err_path = directory / f"{name}.err"
        self._out = self.out_path.open("w")
        self._err = self.err_path.open("w")
        # a control socket of its own: never the system's /run/hfmcd
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "HFMCD_SOCKET": str(directory / f"{name}.sock")}
        self.proc = subprocess.Popen(list(argv), stdout=self._out, stderr=self._err, text=True, env=env)

    def stop(self, signum: int = signal.SIGINT, timeout_s: float = START_DEADLINE_S) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signum)
        return self.wait(timeout_s)

    def wait(self, timeout_s: float) -> int:
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"{self.name} did not finish within {timeout_s} s:\n{self.output()}") from None
        finally:
            self._out.close()
            self._err.close()

    def output(self) -> str:
        for f in (self._out, self._err):
            if not f.closed:
                f.flush()
        return (f"--- {self.name} stdout\n{self.out_path.read_text()}"
                f"--- {self.name} stderr\n{self.err_path.read_text()}")

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


class Capture(Process):
    """``candump -L`` of every frame and error class on the vcan, into a file."""

    def __init__(self, directory: Path) -> None:
        super().__init__("candump", ["stdbuf", "-oL", "candump", "-L", f"{VCAN},0:0,#FFFFFFFF"], directory)

    def frames(self) -> list[tuple[float, int, bytes]]:
        """``(timestamp_s, can_id, data)`` of every line so far (the can_id keeps its flags),
        without the probe frames of :meth:`wait_ready`."""
        out = []
        for line in self.out_path.read_text().splitlines():
            m = LOG_LINE.match(line.strip())
            assert m, f"not a candump -L line: {line!r}"
            can_id = int(m.group(3), 16)
            if can_id != PROBE_ID:
                out.append((float(m.group(1)), can_id, bytes.fromhex(m.group(4))))
        return out

    def wait_ready(self) -> None:
        """Send probe frames until candump has written one: then it is bound and filtering."""
        end = time.monotonic() + START_DEADLINE_S
        while time.monotonic() < end:
            cansend(f"{PROBE_ID:03X}#")
            time.sleep(0.2)
            if f"{PROBE_ID:03X}#" in self.out_path.read_text():
                return
        raise AssertionError("candump never wrote a probe frame")

    def wait_for(self, what: str, found: Callable[[list[tuple[float, int, bytes]]], bool],
                 others: Sequence[Process] = ()) -> None:
        end = time.monotonic() + START_DEADLINE_S
        while time.monotonic() < end:
            if found(self.frames()):
                return
            for p in others:
                if p.proc.poll() is not None:
                    raise AssertionError(f"{p.name} exited ({p.proc.returncode}) before {what}:\n{p.output()}")
            time.sleep(0.2)
        raise AssertionError(f"{what}: not seen on {VCAN} within {START_DEADLINE_S} s")
