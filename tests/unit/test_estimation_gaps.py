"""Estimation blocks across missing samples: the speed observer's horizon, the unwrapper's
plausibility gate (hfmcd.estimation.speed_observer, .encoder)."""

from __future__ import annotations

import pytest

from hfmcd.errors import ParameterError
from hfmcd.estimation import EncoderUnwrapper, InstantaneousSpeedObserver, SpeedObserverConfig


def rolling(obs: InstantaneousSpeedObserver, ticks: int, counts_per_tick: int = 2):
    s = obs.initial_state()
    for k in range(ticks):
        s, _ = obs.step(s, 1000 + counts_per_tick * k, 1.0)
    return s


def test_the_horizon_is_contracting_and_a_long_one_is_shortened_until_it_is():
    obs = InstantaneousSpeedObserver()
    assert obs.max_predict_periods == 10                   # 0.02 s at 2 ms
    assert obs.gap_spectral_radius(obs.max_predict_periods) < 1.0
    # the soak's pattern: 500 periods predicted then updated is far from contracting
    assert obs.gap_spectral_radius(500) > 1.0
    for cfg in (SpeedObserverConfig(max_predict_s=0.2), SpeedObserverConfig(latched_error=False)):
        o = InstantaneousSpeedObserver(cfg)
        n = o.max_predict_periods
        assert 0 <= n < round(cfg.max_predict_s / cfg.dt)
        assert o.gap_spectral_radius(n) < 1.0 <= o.gap_spectral_radius(n + 1)
    with pytest.raises(ParameterError, match="max_predict_s"):
        SpeedObserverConfig(max_predict_s=-0.1)


def test_within_the_horizon_a_missing_sample_is_the_latched_prediction_unchanged():
    obs = InstantaneousSpeedObserver()
    s = rolling(obs, 300)
    for k in range(obs.max_predict_periods):
        expected = obs.advance(s, 1.0, None)
        s, w = obs.step(s, 0, 1.0, valid=False)
        assert s == expected and w == expected.omega and s.missed == k + 1
    assert not obs.lost(s)


def test_past_the_horizon_the_estimate_is_held_and_restarts_at_the_next_count():
    obs = InstantaneousSpeedObserver()
    s = rolling(obs, 300)
    for _ in range(obs.max_predict_periods):
        s, _ = obs.step(s, 0, 1.0, valid=False)
    held = s
    for _ in range(1000):
        s, w = obs.step(s, 0, 1.0, valid=False)
        assert w == held.omega
    assert obs.lost(s) and (s.omega, s.theta, s.d) == (held.omega, held.theta, held.d)
    s, w = obs.step(s, 5000, 1.0)
    q = obs.resolution_rad
    assert not obs.lost(s) and w == held.omega
    assert s.theta == (5000 + 0.5) * q and s.d == 0.0 and s.last_count == 5000


def test_the_unwrapper_re_anchors_implausible_steps_and_counts_them():
    u = EncoderUnwrapper(max_step_counts=50.0)
    s, n = u.step(u.initial_state(), 100)
    s, n = u.step(s, 150)                     # 50 in one period: plausible
    assert n == 150 and s.discontinuities == 0
    s, n = u.step(s, 251)                     # 101 in one period: not
    assert n == 150 and s.discontinuities == 1 and s.last_raw == 251
    s, n = u.step(s, 351, periods=2)          # 100 over two periods: plausible again
    assert n == 250 and s.discontinuities == 1
    s, n = u.step(s, 10, periods=1000)        # 50 000 counts possible: the wrap is a guess
    assert n == 250 and s.discontinuities == 2
    # without a bound: the shortest distance, as before
    plain = EncoderUnwrapper()
    s, _ = plain.step(plain.initial_state(), 100)
    assert plain.step(s, 20100)[1] == 20100


def test_the_unwrapper_refuses_a_bound_it_cannot_serve():
    with pytest.raises(ParameterError, match="max_step_counts"):
        EncoderUnwrapper(max_step_counts=40000)
