"""CAN bus adapters (layer L3): open any python-can interface, filter to the protocol,
keep receive timestamps, turn error frames into bus-state events; an in-process bus without
copies for the simulated chair (``hfmcd_inproc``). See docs/bus.md."""

from hfmcd.bus.config import BITRATES, KERNEL_FILTERING, BusConfig
from hfmcd.bus.errorframes import (
    DEFAULT_ERROR_MASK, BusStateEvent, BusStateTracker, decode_error_frame,
    describe_error_frame, error_frame_for,
)
from hfmcd.bus.inproc import InProcessBus
from hfmcd.bus.port import (
    CanPort, FrameLike, PortStats, RxFrame, line_rate_hz, open_bus, rx_budget,
)

__all__ = [
    "BITRATES", "KERNEL_FILTERING", "BusConfig",
    "DEFAULT_ERROR_MASK", "BusStateEvent", "BusStateTracker", "decode_error_frame",
    "describe_error_frame", "error_frame_for",
    "InProcessBus",
    "CanPort", "FrameLike", "PortStats", "RxFrame", "line_rate_hz", "open_bus", "rx_budget",
]
