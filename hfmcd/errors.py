"""Exceptions of hfmcd (layer L0).

Like python-can's, every exception subclasses both :class:`HfmcdError` and the built-in
that describes it, so callers may catch either.
"""

from __future__ import annotations


class HfmcdError(Exception):
    """Base of every hfmcd exception."""


class ParameterError(HfmcdError, ValueError):
    """A parameter is missing, of the wrong type or outside its allowed range.

    The message always names the parameter, the value given and what is allowed, e.g.
    ``J_n = -1.0 kg·m²: must be in (0, 50]``.
    """

    def __init__(self, name: str, value: object, allowed: str) -> None:
        self.name = name
        self.value = value
        self.allowed = allowed
        super().__init__(f"{name} = {value!r}: {allowed}")


class ConfigError(HfmcdError, ValueError):
    """A configuration file cannot be used (unknown key, wrong type, bad YAML)."""


class ProtocolError(HfmcdError, ValueError):
    """A frame does not fit the DBC protocol (unknown identifier, wrong length, bad value)."""


class BusError(HfmcdError, OSError):
    """The CAN bus cannot be opened, read or written."""


class RecordError(HfmcdError, OSError):
    """A record (MCAP file) cannot be written or read."""
