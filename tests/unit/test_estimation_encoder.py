"""Unwrapping the bus's 16-bit encoder counts (hfmcd.estimation.encoder)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hfmcd.errors import ParameterError
from hfmcd.estimation import ENCODER_MODULUS, EncoderUnwrapper, counts_to_rad


def feed(unwrapper, raws):
    s = unwrapper.initial_state()
    out = []
    for r in raws:
        s, u = unwrapper.step(s, r)
        out.append(u)
    return out


def test_first_sample_is_taken_as_is():
    assert feed(EncoderUnwrapper(), [65000]) == [65000]


def test_wraps_forward_and_backward():
    assert feed(EncoderUnwrapper(), [65534, 65535, 0, 1, 0, 65535, 65530]) == \
        [65534, 65535, 65536, 65537, 65536, 65535, 65530]


@given(st.integers(-10**7, 10**7), st.lists(st.integers(-32767, 32767), max_size=50))
def test_recovers_any_path_whose_steps_are_under_half_the_modulus(start, steps):
    true = np.cumsum([start] + steps)
    raws = [int(c) % ENCODER_MODULUS for c in true]
    got = feed(EncoderUnwrapper(), raws)
    offset = got[0] - int(true[0])                 # the first raw sample fixes the offset
    assert [g - offset for g in got] == [int(c) for c in true]


@pytest.mark.parametrize("raw", [-1, 65536, 1.5, "12", True, None])
def test_out_of_range_raw_count_is_refused(raw):
    u = EncoderUnwrapper()
    with pytest.raises(ParameterError) as exc:
        u.step(u.initial_state(), raw)
    assert exc.value.name == "raw_count"


def test_numpy_integers_are_accepted():
    u = EncoderUnwrapper()
    _, v = u.step(u.initial_state(), np.uint16(7))
    assert v == 7 and type(v) is int


def test_modulus_is_checked():
    with pytest.raises(ParameterError):
        EncoderUnwrapper(modulus=2)


def test_counts_to_rad():
    assert counts_to_rad(4096, 4096) == pytest.approx(2 * math.pi, rel=1e-15)
    assert counts_to_rad(-1024, 4096) == pytest.approx(-math.pi / 2, rel=1e-15)
