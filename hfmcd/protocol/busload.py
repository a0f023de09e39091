"""Bus load of the protocol, from the DBC, with worst-case bit stuffing.

A classic CAN 2.0A data frame with n data bytes has 47 + 8n bits including the 3-bit
intermission; 34 + 8n of them (SOF to the CRC) are subject to stuffing, one stuff bit after
every 5 equal bits and stuff bits themselves counting, so at worst one per 4 after the first
5 (Davis, Burns, Bril, Lukkien 2007, "Controller Area Network (CAN) schedulability analysis:
refuted, revisited and revised", eq. (1)):

    bits(n) = 47 + 8n + floor((34 + 8n - 1) / 4)          # 135 bits for n = 8

The per-period frames are the messages with the shortest GenMsgCycleTime in the DBC (the
DBC marks them 2 ms; they really run at the daemon's loop rate); every other message runs at
its own GenMsgCycleTime.

Admissible load :data:`MAX_BUS_LOAD` = 70 %: the rest is margin for error frames and the
retransmissions they cause (a retransmitted 8-byte frame plus a 23-bit error frame is ~160
bits), for the sequence inside one period (SYNC, then the answers, then the commands, with
the daemon's computation in between, must all fit one period) and for tools on the bus.
At 1 Mbit/s it admits 500 Hz (about 43 %) and refuses 1 kHz (about 86 %).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from hfmcd.errors import ParameterError

MAX_BUS_LOAD = 0.70


def frame_bits(dlc: int) -> int:
    """Worst-case length in bits of a CAN 2.0A data frame with ``dlc`` bytes, stuffed."""
    if not 0 <= dlc <= 8:
        raise ParameterError("dlc", dlc, "must be an integer in [0, 8]")
    return 47 + 8 * dlc + (34 + 8 * dlc - 1) // 4


@dataclass(frozen=True, slots=True)
class FrameLoad:
    """One message's share: ``per_second`` frames/s of ``bits`` worst-case bits each."""

    name: str
    frame_id: int
    dlc: int
    bits: int
    per_second: float
    per_period: bool

    @property
    def bits_per_second(self) -> float:
        return self.bits * self.per_second


@dataclass(frozen=True, slots=True)
class BusLoad:
    """Bus load of the whole protocol at a loop rate and bit rate."""

    rate_hz: float
    bitrate: int
    frames: tuple[FrameLoad, ...]
    period_bits: int            # worst-case bits of one period's frame set
    slow_bits_per_second: float  # messages with their own cycle time
    max_load: float

    @property
    def bits_per_second(self) -> float:
        return self.period_bits * self.rate_hz + self.slow_bits_per_second

    @property
    def load(self) -> float:
        """Fraction of the bus's bit time used (0..1; above 1 does not fit at all)."""
        return self.bits_per_second / self.bitrate

    @property
    def fits(self) -> bool:
        return self.load <= self.max_load

    @property
    def max_rate_hz(self) -> float:
        """Highest loop rate whose load stays within ``max_load`` at this bit rate."""
        return max(0.0, (self.max_load * self.bitrate - self.slow_bits_per_second) / self.period_bits)

    @property
    def period_time_s(self) -> float:
        """Time the per-period frames occupy the bus, back to back, in one period."""
        return self.period_bits / self.bitrate


def _messages(codec_or_db: Any) -> list[Any]:
    if codec_or_db is None:
        from hfmcd.protocol.dbcfile import read_dbc
        return list(read_dbc().database.messages)
    db = getattr(codec_or_db, "database", codec_or_db)
    return list(db.messages)


def bus_load(codec_or_db: Any, rate_hz: float, bitrate: int,
             max_load: float = MAX_BUS_LOAD) -> BusLoad:
    """Load of the protocol (a Codec, a cantools Database, or None for the packaged DBC)."""
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ParameterError("rate_hz", rate_hz, "must be a finite number > 0 Hz")
    if not (isinstance(bitrate, int) and 10_000 <= bitrate <= 1_000_000):
        raise ParameterError("bitrate", bitrate, "must be an integer in [10000, 1000000] bit/s")
    if not 0 < max_load <= 1:
        raise ParameterError("max_load", max_load, "must be in (0, 1]")
    msgs = _messages(codec_or_db)
    missing = [m.name for m in msgs if not m.cycle_time]
    if missing:
        raise ParameterError("GenMsgCycleTime", missing, "every message needs a cycle time > 0 ms")
    fastest = min(m.cycle_time for m in msgs)
    frames = []
    for m in sorted(msgs, key=lambda m: m.frame_id):
        per_period = m.cycle_time == fastest
        frames.append(FrameLoad(m.name, m.frame_id, m.length, frame_bits(m.length),
                                float(rate_hz) if per_period else 1000.0 / m.cycle_time, per_period))
    return BusLoad(
        rate_hz=float(rate_hz), bitrate=bitrate, frames=tuple(frames),
        period_bits=sum(f.bits for f in frames if f.per_period),
        slow_bits_per_second=sum(f.bits_per_second for f in frames if not f.per_period),
        max_load=max_load)


def max_rate_hz(bitrate: int, max_load: float = MAX_BUS_LOAD, *, codec_or_db: Any = None) -> float:
    """Highest loop rate (Hz) the protocol admits at ``bitrate`` within ``max_load``."""
    return bus_load(codec_or_db, 1.0, bitrate, max_load).max_rate_hz
