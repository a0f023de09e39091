"""hfmcd — the human-friendly motion control daemon for a power-assist wheelchair."""

from hfmcd import accel as _accel  # first: decides between the compiled and the source core

__version__ = "0.1.0"
BUILD = _accel.BUILD
