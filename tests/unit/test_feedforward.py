"""Feedforward assist α/(τs + 1) with τ switching, (1.1), (4.2)–(4.4).

ZOH is exact at the samples for a held input, so the step responses below are compared
with the closed forms 1 − e^{−t/τ} to round-off (1e-12: a few ulp per step on O(10) N·m,
not amplified by a stable first-order recursion).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.control.feedforward import FeedforwardAssist, FeedforwardConfig
from hfmcd.errors import ParameterError

DT = 0.002
ROUND_OFF = 1e-12


def run(ff, u_l, u_r=None, state=None, alpha=None):
    u_r = np.zeros(len(u_l)) if u_r is None else u_r
    s = ff.initial_state() if state is None else state
    outs = []
    for ul, ur in zip(u_l, u_r):
        s, out = ff.step(s, float(ul), float(ur), alpha)
        outs.append(out)
    return s, outs


def col(outs, name):
    return np.array([getattr(o, name) for o in outs])


CFG = FeedforwardConfig()       # α = 1.5, τ_fast = 0.08 s, τ_slow = 1.0 s (4.4)
FF = FeedforwardAssist(CFG, DT)
K = np.arange(1000)


def test_defaults_are_4_4():
    assert (CFG.tau_fast_s, CFG.tau_slow_s) == (0.08, 1.0)


def test_rising_push_uses_tau_fast():
    _, outs = run(FF, np.full(1000, 20.0))
    x = col(outs, "filtered_l_nm")
    assert np.max(np.abs(x - 20.0 * (1 - np.exp(-K * DT / CFG.tau_fast_s)))) < ROUND_OFF * 20
    assert np.all(col(outs, "fast_l"))
    assert np.allclose(col(outs, "torque_l_nm"), CFG.alpha * x, rtol=0, atol=ROUND_OFF)


@pytest.mark.parametrize("hold", [0.0, 5.0])
def test_release_uses_tau_slow(hold):
    s, _ = run(FF, np.full(5000, 20.0))                 # 10 s: settled at 20 (e^{-125})
    _, outs = run(FF, np.full(1000, hold), state=s)
    x = col(outs, "filtered_l_nm")
    expected = hold + (20.0 - hold) * np.exp(-K * DT / CFG.tau_slow_s)
    assert np.max(np.abs(x - expected)) < ROUND_OFF * 20
    assert not np.any(col(outs, "fast_l"))


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_braking_against_the_assist_is_fast(sign):
    """Pulling the rim back while the assist pushes: the assist must not linger τ_slow."""
    s, _ = run(FF, np.full(5000, sign * 20.0))
    _, outs = run(FF, np.full(1000, -sign * 10.0), state=s)
    x = col(outs, "filtered_l_nm")
    expected = sign * (-10.0 + 30.0 * np.exp(-K * DT / CFG.tau_fast_s))
    assert np.max(np.abs(x - expected)) < ROUND_OFF * 30
    assert np.all(col(outs, "fast_l"))


def test_backward_push_is_symmetric():
    _, fwd = run(FF, np.full(300, 15.0))
    _, back = run(FF, np.full(300, -15.0))
    assert np.array_equal(col(fwd, "torque_l_nm"), -col(back, "torque_l_nm"))


def test_switching_is_continuous_fig_4_6():
    """Pushes of a half-sine shape (fig. 4.6): τ switches inside each push without a jump."""
    t = np.arange(3000) * DT
    push = np.where((t % 1.2) < 0.5, 30.0 * np.sin(np.pi * (t % 1.2) / 0.5), 0.0)
    _, outs = run(FF, push)
    x = col(outs, "filtered_l_nm")
    fast = col(outs, "fast_l")
    assert fast.any() and (~fast).any()                   # it did switch, both ways
    switches = np.flatnonzero(fast[1:] != fast[:-1]) + 1
    assert len(switches) >= 4
    # Each tick is exactly one step of the filter chosen at that tick, from the kept state:
    # x[k+1] = a x[k] + (1 − a) u[k], a = e^{−dt/τ_k}. No reset, no jump at a switch.
    a = np.where(fast[:-1], math.exp(-DT / CFG.tau_fast_s), math.exp(-DT / CFG.tau_slow_s))
    assert np.max(np.abs(x[1:] - (a * x[:-1] + (1 - a) * push[:-1]))) < ROUND_OFF * 30
    # hence no step is larger than the fast filter's largest step towards the input
    assert np.all(np.abs(np.diff(x)) <= (1 - math.exp(-DT / CFG.tau_fast_s))
                  * np.abs(push[:-1] - x[:-1]) + ROUND_OFF)
    # after each push the assist decays with τ_slow from where the push left it (fig. 4.6)
    k_end = int(0.5 / DT) + 2
    rest = x[k_end:int(1.2 / DT)]
    j = np.arange(len(rest))
    assert np.max(np.abs(rest - rest[0] * np.exp(-j * DT / CFG.tau_slow_s))) < ROUND_OFF * 30


def test_alpha_per_tick_is_applied_after_the_lag_and_clamped():
    s, outs = run(FF, np.full(2000, 10.0))
    x = outs[-1].filtered_l_nm
    _, o = FF.step(s, 10.0, 10.0, alpha=0.5)
    assert o.torque_l_nm == pytest.approx(0.5 * o.filtered_l_nm) and o.alpha == 0.5
    assert o.filtered_l_nm == pytest.approx(x, rel=1e-6)   # α does not touch the filter
    for asked, applied in ((9.0, CFG.alpha_max), (-1.0, 0.0), (math.nan, 0.0)):
        _, o = FF.step(s, 10.0, 10.0, alpha=asked)
        assert o.alpha == applied and o.torque_l_nm == pytest.approx(applied * o.filtered_l_nm)


def test_wheels_are_independent():
    _, outs = run(FF, np.full(500, 20.0), np.zeros(500))
    assert np.all(col(outs, "torque_r_nm") == 0.0)
    assert col(outs, "torque_l_nm")[-1] > 0


@pytest.mark.parametrize("kw,name", [
    (dict(tau_fast_s=0.5, tau_slow_s=0.2), "tau_slow_s"),
    (dict(tau_fast_s=0.0), "tau_fast_s"),
    (dict(alpha=2.5, alpha_max=2.0), "alpha"),
    (dict(alpha=-0.1), "alpha"),
    (dict(alpha_max=6.0), "alpha_max"),
])
def test_bad_parameters_are_refused_by_name(kw, name):
    with pytest.raises(ParameterError) as e:
        FeedforwardConfig(**kw)
    assert e.value.name == name


def test_dt_too_coarse_for_tau_fast():
    with pytest.raises(ParameterError) as e:
        FeedforwardAssist(FeedforwardConfig(tau_fast_s=0.002), DT)    # |p|·dt = 1 > 0.5
    assert e.value.name == "dt"


def test_a_non_finite_rim_torque_is_no_push():
    s, _ = run(FF, np.full(100, 20.0))
    s2, out = FF.step(s, math.nan, math.inf)
    ref, ref_out = FF.step(s, 0.0, 0.0)
    assert s2 == ref and out == ref_out
    assert math.isfinite(s2.left[0]) and math.isfinite(s2.right[0])
