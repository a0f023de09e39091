"""Argument types shared by the sub-commands (argparse ``type=`` callables)."""

from __future__ import annotations

import argparse
import math


def positive(text: str, what: str = "number") -> float:
    """A finite number > 0; ``what`` names it in the message ("number of seconds")."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a {what}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text} must be a {what} > 0")
    return value


def seconds(text: str) -> float:
    """A duration in seconds, > 0."""
    return positive(text, "number of seconds")
