"""Which CAN bus to open and how: :class:`BusConfig` (validated, from a config mapping).

Any python-can interface can be named (``can.interfaces.VALID_INTERFACES``), and
``hfmcd_inproc`` (:mod:`hfmcd.bus.inproc`: in one process, without python-can's per-frame
deep copy); ``socketcan`` is the default (the chair's Linux computer), ``virtual`` and
``hfmcd_inproc`` serve tests and simulation.
Interface-specific arguments (a PCAN device, a virtual ``rx_queue_size`` ...) go in
``options`` and are passed to ``can.Bus`` unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import can

from hfmcd.bus import inproc
from hfmcd.bus.errorframes import CAN_ERR_MASK, DEFAULT_ERROR_MASK
from hfmcd.errors import ConfigError, ParameterError

# Interfaces whose can_filters are applied by the kernel (CAN_RAW_FILTER), so filtered-out
# frames never reach the process. Every other interface is filtered in software by CanPort,
# which counts what it drops (python-can's own software filter drops silently).
KERNEL_FILTERING = frozenset({"socketcan"})

# Bit rates of DESIGN.md section 2 (1 Mbit/s nominal, 500 kbit/s supported) and the usual
# slower CiA rates for bench set-ups.
BITRATES = (125_000, 250_000, 500_000, 1_000_000)

MAX_TX_TIMEOUT_S = 0.01   # the loop must never wait long on a full transmit queue

# python-can's interfaces and this project's own (registered with python-can's BACKENDS)
inproc.register()
INTERFACES = frozenset(can.interfaces.VALID_INTERFACES) | {inproc.INTERFACE}


@dataclass(frozen=True)
class BusConfig:
    """How to open the CAN bus.

    interface            python-can interface name (``socketcan``, ``virtual``, ``pcan`` ...,
                         ``hfmcd_inproc``)
    channel              e.g. ``can0``, ``vcan0``, or any name for ``virtual``
    bitrate              bit/s; one of :data:`BITRATES`. For socketcan the kernel's setting
                         (``ip link set can0 type can bitrate 1000000``) is what counts; this
                         value sizes the receive budget and is passed to interfaces that set it.
    receive_own_messages see our own transmissions (off: the daemon must not read its commands)
    kernel_timestamps    stamp frames with the interface's receive time (for socketcan the
                         kernel's SO_TIMESTAMPNS) converted to monotonic ns; off: the port's
                         clock at read time (a simulated clock in in-process tests)
    tx_timeout_s         longest wait for room in a full transmit queue, s (0: never wait)
    error_mask           CAN_RAW_ERR_FILTER classes to subscribe to (socketcan); see errorframes
    options              further keyword arguments for ``can.Bus``
    """

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 1_000_000
    receive_own_messages: bool = False
    kernel_timestamps: bool = True
    tx_timeout_s: float = 0.0
    error_mask: int = DEFAULT_ERROR_MASK
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.interface not in INTERFACES:
            raise ParameterError("bus.interface", self.interface,
                                 f"must be one of {', '.join(sorted(INTERFACES))}")
        if not isinstance(self.channel, str) or not self.channel:
            raise ParameterError("bus.channel", self.channel, "must be a non-empty string")
        if self.bitrate not in BITRATES or isinstance(self.bitrate, bool):
            raise ParameterError("bus.bitrate", self.bitrate,
                                 f"must be one of {', '.join(map(str, BITRATES))} bit/s")
        for name in ("receive_own_messages", "kernel_timestamps"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(f"bus.{name}", getattr(self, name), "must be true or false")
        t = self.tx_timeout_s
        if not (isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
                and 0.0 <= t <= MAX_TX_TIMEOUT_S):
            raise ParameterError("bus.tx_timeout_s", t, f"must be in [0, {MAX_TX_TIMEOUT_S}] s")
        m = self.error_mask
        if not (isinstance(m, int) and not isinstance(m, bool) and 0 <= m <= CAN_ERR_MASK):
            raise ParameterError("bus.error_mask", m, f"must be an integer in [0, 0x{CAN_ERR_MASK:X}]")
        if not isinstance(self.options, Mapping):
            raise ParameterError("bus.options", self.options, "must be a mapping of can.Bus arguments")
        clash = sorted(set(self.options) & (_FIELD_NAMES | {"can_filters"}))
        if clash:
            raise ParameterError("bus.options", dict(self.options),
                                 f"must not repeat {', '.join(clash)} (set them directly)")

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any]) -> BusConfig:
        """Build from a configuration section (e.g. the ``bus:`` mapping of the YAML file).

        Raises ConfigError for an unknown key, ParameterError for a bad value.
        """
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"bus: expected a mapping, got {type(mapping).__name__}")
        unknown = sorted(set(mapping) - _FIELD_NAMES)
        if unknown:
            raise ConfigError(f"bus: unknown key(s) {', '.join(map(str, unknown))}; "
                              f"known: {', '.join(sorted(_FIELD_NAMES))}")
        return cls(**dict(mapping))

    @property
    def kernel_filtering(self) -> bool:
        """True when the interface filters identifiers in the kernel."""
        return self.interface in KERNEL_FILTERING


_FIELD_NAMES = frozenset(f.name for f in fields(BusConfig))
