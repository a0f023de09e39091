"""hfmcd — the human-friendly motion control daemon for a power-assist wheelchair."""

__version__ = "0.1.0"
