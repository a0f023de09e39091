"""Encoder counts: unwrapping the bus's wrapping counter, counts to radians (L1, pure).

The motor nodes report a 16-bit unsigned count that wraps (TickInput.encoder_count_l/r,
0..65535). The core unwraps it so that the record keeps what the bus said
(docs/architecture.md). Between two samples the count is taken to have moved by the
shortest signed distance modulo 2^16, so a gap is unambiguous while the wheel turns
less than 32768 counts between samples: 8 revolutions at 4096 counts/rev, about 7 s at
the 6 km/h speed limit.

Implausible steps. With ``max_step_counts`` (the most a wheel can turn in one period) a
change larger than ``periods`` × max_step_counts, ``periods`` being the periods since the
last sample, is no motion the wheel made in that time: a loop starved of CPU (ticks are
then not time: the wheel turned for seconds between two samples one tick apart) or a bad
count. It is not added: the unwrapped count carries on from where it was (re-anchored),
and ``discontinuities`` counts it. A step that no wheel could fake would otherwise reach
every estimator in one period (the speed observer's gain turns an angle error into
~200 N·m of d̂ per rad, appendix B). The same holds after a gap so long that the wheel may
have turned half a wrap: the shortest distance is then a guess (possibly backwards), and
the count re-anchors rather than adding it. The absolute angle since switch-on carries
no meaning for any block (the heading reference restarts with the controllers).
"""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple

from hfmcd.errors import ParameterError

ENCODER_MODULUS = 1 << 16


class EncoderUnwrapperState(NamedTuple):
    initialised: bool = False
    last_raw: int = 0        # last raw count, 0..modulus-1
    unwrapped: int = 0       # counts since the first sample (plus that sample's raw value)
    discontinuities: int = 0  # implausible steps not added (module docstring)


class EncoderUnwrapper:
    """Wrapping counter -> unbounded integer count; pure, state in a NamedTuple."""

    def __init__(self, modulus: int = ENCODER_MODULUS, max_step_counts: float | None = None) -> None:
        if not (isinstance(modulus, int) and modulus >= 4):
            raise ParameterError("modulus", modulus, "must be an int >= 4")
        if max_step_counts is not None and not (isinstance(max_step_counts, (int, float))
                                                and 1.0 <= max_step_counts < modulus // 2):
            raise ParameterError("max_step_counts", max_step_counts,
                                 f"must be None or a number in [1, {modulus // 2}) counts per period")
        self.modulus = modulus
        self._half = modulus // 2
        self.max_step_counts = max_step_counts

    def initial_state(self) -> EncoderUnwrapperState:
        """Not yet initialised: the first sample sets the unwrapped count to its raw value."""
        return EncoderUnwrapperState()

    def step(self, state: EncoderUnwrapperState, raw_count: int, periods: int = 1
             ) -> tuple[EncoderUnwrapperState, int]:
        """Feed one raw count (0..modulus-1); return the unwrapped count.

        periods: control periods since the last sample (1: the previous period had one);
        with ``max_step_counts`` it bounds the plausible step (module docstring).

        A raw count outside the range raises ParameterError (the codec rejects such a
        frame before it gets here, so this is a caller's bug, not a bus fault).
        """
        if not (type(raw_count) is int and 0 <= raw_count < self.modulus):
            # the general check only off the hot path (an ABC isinstance costs ~1 µs)
            if not (isinstance(raw_count, numbers.Integral) and not isinstance(raw_count, bool)
                    and 0 <= raw_count < self.modulus):
                raise ParameterError("raw_count", raw_count, f"must be an int in [0, {self.modulus})")
            raw_count = int(raw_count)
        if not state.initialised:
            return EncoderUnwrapperState(True, raw_count, raw_count), raw_count
        delta = (raw_count - state.last_raw + self._half) % self.modulus - self._half
        jumps = state.discontinuities
        if self.max_step_counts is not None:
            limit = periods * self.max_step_counts
            if limit >= self._half or not -limit <= delta <= limit:
                if delta:
                    delta, jumps = 0, jumps + 1      # re-anchored: not a motion
        unwrapped = state.unwrapped + delta
        return EncoderUnwrapperState(True, raw_count, unwrapped, jumps), unwrapped


def counts_to_rad(count: int, counts_per_rev: int) -> float:
    """Wheel angle in rad of an (unwrapped) count."""
    return count * (2.0 * math.pi / counts_per_rev)
