"""Torque and torque-rate limiter (hfmcd.control.limits)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hfmcd.control.limits import LimiterState, TorqueLimiter
from hfmcd.errors import ParameterError

DT = 0.002
TMAX = 30.0          # N·m
RATE = 500.0         # N·m/s -> 1.0 N·m per tick at 500 Hz


def limiter() -> TorqueLimiter:
    return TorqueLimiter(max_torque_nm=TMAX, max_rate_nm_s=RATE, dt=DT)


@pytest.mark.parametrize("field, value", [
    ("max_torque_nm", 0.0), ("max_torque_nm", -1.0), ("max_torque_nm", math.inf),
    ("max_rate_nm_s", 0.0), ("max_rate_nm_s", math.nan), ("dt", 0.0), ("dt", -0.002),
])
def test_bad_parameters_refused_naming_them(field: str, value: float) -> None:
    kwargs = dict(max_torque_nm=TMAX, max_rate_nm_s=RATE, dt=DT)
    kwargs[field] = value
    with pytest.raises(ParameterError) as exc:
        TorqueLimiter(**kwargs)
    assert exc.value.name == field
    assert "> 0" in str(exc.value)


def test_small_requests_pass_unchanged() -> None:
    lim = limiter()
    s, out, limited = lim.step(lim.initial_state(), 0.4, -0.7)
    assert out == (0.4, -0.7) and not limited
    assert s == LimiterState(0.4, -0.7, 0)


def test_rate_limit_ramps_at_exactly_max_rate_then_holds_at_clamp() -> None:
    lim = limiter()
    s = lim.initial_state()
    outs = []
    flags = []
    for _ in range(40):
        s, (ol, orr), limited = lim.step(s, 100.0, -100.0)
        outs.append((ol, orr))
        flags.append(limited)
    step = RATE * DT
    # each tick moves by exactly Ṫ_max·dt until the clamp ±τ_max is reached (30 ticks)
    for k, (ol, orr) in enumerate(outs):
        expect = min((k + 1) * step, TMAX)
        assert ol == pytest.approx(expect, abs=1e-9)
        assert orr == pytest.approx(-expect, abs=1e-9)
    assert all(flags)     # the request 100 N·m is never delivered: always limited


def test_rate_limit_applies_to_decreasing_torque_too() -> None:
    lim = limiter()
    s = LimiterState(20.0, 20.0, 0)
    s, out, limited = lim.step(s, 0.0, 19.5)
    assert out == pytest.approx((19.0, 19.5))
    assert limited


def test_scale_derates_requests_beyond_the_limit_as_well() -> None:
    lim = limiter()
    s = LimiterState(15.0, -15.0, 0)   # already at the derated level
    s, out, limited = lim.step(s, 100.0, -100.0, scale=0.5)
    assert out == (15.0, -15.0)        # 0.5·clamp(±100, ±30), not clamp(±50, ±30)
    assert limited                     # the magnitude clamp acted
    s, out, limited = lim.step(LimiterState(5.0, 0.0, 0), 10.0, 0.0, scale=0.5)
    assert out == (5.0, 0.0) and not limited   # derating alone is not "limited"


def test_scale_outside_unit_interval_is_clamped_and_reported() -> None:
    lim = limiter()
    s, out, limited = lim.step(LimiterState(2.0, 2.0, 0), 2.0, 2.0, scale=3.0)
    assert out == (2.0, 2.0) and limited
    s, out, limited = lim.step(LimiterState(0.0, 0.0, 0), 2.0, 2.0, scale=-1.0)
    assert out == (0.0, 0.0) and limited


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", ["l", "r", "scale"])
def test_non_finite_input_gives_zero_torque_on_both_wheels_at_once(bad: float, where: str) -> None:
    lim = limiter()
    s = LimiterState(25.0, 25.0, 3)
    args = {"l": 10.0, "r": 10.0, "scale": 1.0}
    args[where] = bad
    s, out, limited = lim.step(s, args["l"], args["r"], scale=args["scale"])
    assert out == (0.0, 0.0)
    assert limited
    assert s == LimiterState(0.0, 0.0, 4)   # counted, restarts from zero
    # a good request afterwards ramps up from zero again
    s, out, limited = lim.step(s, 10.0, 10.0)
    assert out == (pytest.approx(RATE * DT),) * 2


def test_state_from_outside_the_limits_is_brought_back_inside() -> None:
    lim = limiter()
    _, (ol, orr), limited = lim.step(LimiterState(80.0, -80.0, 0), 80.0, -80.0)
    assert (ol, orr) == (TMAX, -TMAX) and limited
    _, out, limited = lim.step(LimiterState(math.nan, 0.0, 0), 1.0, 1.0)
    assert out == (0.0, 0.0) and limited


finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(finite, finite, st.floats(min_value=-0.5, max_value=1.5)),
                min_size=1, max_size=60))
def test_invariants_hold_for_any_request_sequence(seq: list[tuple[float, float, float]]) -> None:
    # |out| ≤ τ_max and |Δout| ≤ Ṫ_max·dt (plus rounding) for every finite request sequence
    lim = limiter()
    s = lim.initial_state()
    prev = (0.0, 0.0)
    for rl, rr, sc in seq:
        s, out, limited = lim.step(s, rl, rr, sc)
        for o, p, r in zip(out, prev, (rl, rr)):
            assert abs(o) <= TMAX
            assert abs(o - p) <= RATE * DT * (1 + 1e-12)
        # not limited implies delivered exactly the scaled request
        if not limited:
            assert out == (sc * rl, sc * rr)
        prev = out
