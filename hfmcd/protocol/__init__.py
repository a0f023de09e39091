"""The hfmc CAN protocol (layer L2): DBC via cantools, E2E, frame <-> typed sample.

The DBC (``dbc/hfmc.dbc``, shipped as ``hfmcd/protocol/hfmc.dbc``) is the single source of
truth; see docs/protocol.md. This package never touches a bus.
"""

from hfmcd.protocol.busload import (
    MAX_BUS_LOAD, BusLoad, FrameLoad, bus_load, frame_bits, max_rate_hz,
)
from hfmcd.protocol.codec import Codec
from hfmcd.protocol.crc import crc8_sae_j1850, e2e_crc
from hfmcd.protocol.e2e import DEFAULT_MAX_DELTA, RxCounters
from hfmcd.protocol.samples import (
    DaemonStatus, Decoded, Frame, ImuSample, MotorFault, MotorHealth, MotorStatus, RimTorque,
    Sample, Side, Sync, TorqueCommand,
)
from hfmcd.types import RxStatus

__all__ = [
    "MAX_BUS_LOAD", "BusLoad", "FrameLoad", "bus_load", "frame_bits", "max_rate_hz",
    "Codec", "crc8_sae_j1850", "e2e_crc", "DEFAULT_MAX_DELTA", "RxCounters",
    "DaemonStatus", "Decoded", "Frame", "ImuSample", "MotorFault", "MotorHealth", "MotorStatus",
    "RimTorque", "Sample", "Side", "Sync", "TorqueCommand", "RxStatus",
]
