"""Helpers of the SocketCAN tier: can-utils as independent peers, an independent CRC."""

from __future__ import annotations

import os
import queue
import re
import shutil
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

VCAN = os.environ.get("HFMCD_VCAN", "vcan0")
HAVE_VCAN = Path(f"/sys/class/net/{VCAN}").exists()
HAVE_TOOLS = all(shutil.which(t) for t in ("candump", "cansend"))
DBC = Path(__file__).resolve().parents[2] / "dbc" / "hfmc.dbc"

# Every wait below only bounds a failing test (Python in the VM is slow); nothing measures time.
DEADLINE_S = 20.0
MARKER_ID = 0x7FE        # not in the protocol: ends a capture
PROBE_ID = 0x7FF         # not in the protocol: shows candump is listening

# candump -L (log file format): "(1700000000.123456) vcan0 180#0011223344"; an error frame
# has the 8-digit can_id with CAN_ERR_FLAG: "20000004#0020000000000000".
LOG_LINE = re.compile(r"^\((\d+\.\d+)\) (\S+) ([0-9A-Fa-f]+)#([0-9A-Fa-f]*)$")


def calibrated(config: str) -> str:
    """``config`` (YAML text) with the simulated chair's calibration added, as `hfmcd
    calibrate` and `param save` would have left it on that chair: the daemon on a bus
    withholds the assist from an uncalibrated chair (docs/commissioning.md), and `hfmcd sim`
    is the default simulated chair, whose sensors' truth is known."""
    from hfmcd.params.store import dump_config, load_config_text
    from hfmcd.params.tunables import TUNABLES
    from hfmcd.sim.truth import with_simulated_calibration

    return dump_config(with_simulated_calibration(load_config_text(config, TUNABLES)))


def cansend(frame: str) -> None:
    """``cansend vcan0 ID#DATA`` (ID: 3 hex digits, or 8 for error/extended frames)."""
    subprocess.run(["cansend", VCAN, frame], check=True, timeout=DEADLINE_S)


class Candump:
    """``candump -L`` on the vcan, all identifiers and every error class, line-buffered."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            ["stdbuf", "-oL", "candump", "-L", f"{VCAN},0:0,#FFFFFFFF"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.strip())

    def wait_ready(self) -> None:
        """Send probe frames until candump prints one: then it is bound and filtering."""
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            cansend(f"{PROBE_ID:03X}#")
            try:
                while True:
                    if f"{PROBE_ID:03X}#" in self.lines.get(timeout=0.5):
                        return
            except queue.Empty:
                continue
        raise AssertionError("candump never printed a probe frame")

    def collect(self, done: Callable[[list[tuple[int, bytes]]], bool]) -> list[tuple[int, bytes]]:
        """``(can_id, data)`` of the frames after the probes, until ``done(frames)``."""
        out: list[tuple[int, bytes]] = []
        end = time.monotonic() + DEADLINE_S
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=1.0)
            except queue.Empty:
                continue
            m = LOG_LINE.match(line)
            assert m, f"not a candump -L line: {line!r}"
            can_id = int(m.group(3), 16)
            if can_id != PROBE_ID:
                out.append((can_id, bytes.fromhex(m.group(4))))
                if done(out):
                    return out
        raise AssertionError(f"candump: gave up after {DEADLINE_S} s with {len(out)} frames")

    def frames_until_marker(self) -> list[tuple[int, bytes]]:
        """Every frame after the probes, up to a marker frame sent now (frames keep order)."""
        cansend(f"{MARKER_ID:03X}#")
        return self.collect(lambda fs: fs[-1][0] == MARKER_ID)[:-1]

    def close(self) -> None:
        self.proc.terminate()
        self.proc.wait(timeout=DEADLINE_S)


def crc8_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (poly 0x1D, init 0xFF, xor-out 0xFF), bit by bit: an implementation
    independent of hfmcd.protocol.crc. Check value of b"123456789" is 0x4B."""
    crc = 0xFF
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def e2e_crc(frame_id: int, data: bytes) -> int:
    """The DBC's E2E CRC: over the data ID (= frame id, 2 bytes little-endian) and the
    payload without its CRC byte (byte 0 in every protected message of dbc/hfmc.dbc)."""
    return crc8_j1850(frame_id.to_bytes(2, "little") + data[1:])
