"""Pitch-gyro bias from standstill (hfmcd.estimation.gyro_bias)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.errors import ParameterError
from hfmcd.estimation import GyroBiasConfig, GyroBiasEstimator

DT = 0.002


def run(est, counts_l, counts_r, gyro, valid=None):
    s = est.initial_state()
    out = np.empty(len(gyro))
    for k in range(len(gyro)):
        v = True if valid is None else bool(valid[k])
        s, out[k] = est.step(s, int(counts_l[k]), int(counts_r[k]), float(gyro[k]), v)
    return out, s


def test_measures_the_bias_at_rest():
    """Bias 6 mrad/s under 3 mrad/s noise. After still_s the running mean over N samples
    has a standard error σ/√N; over the remaining 4.5 s (2250 samples, of which the EMA
    with τ = 2 s keeps an effective ~2000) that is ~7e-5 rad/s. Claim: within 3e-4."""
    rng = np.random.default_rng(1)
    n = int(5 / DT)
    gyro = 0.006 + 0.003 * rng.standard_normal(n)
    z = np.zeros(n, dtype=int)
    out, _ = run(GyroBiasEstimator(), z, z, gyro)
    assert out[int(0.5 / DT) - 1] == 0.0                 # nothing before still_s
    assert abs(out[-1] - 0.006) < 3e-4


def test_holds_while_moving_and_refreshes_at_the_next_stop():
    rng = np.random.default_rng(2)
    n = int(3 / DT)
    still = np.zeros(n, dtype=int)
    moving = np.arange(1, n + 1)                         # a count change every tick
    gyro1 = 0.004 + 0.003 * rng.standard_normal(n)
    gyro_moving = 0.03 * np.sin(np.arange(n) * DT * 6)  # real pitch motion: not bias
    gyro2 = 0.008 + 0.003 * rng.standard_normal(3 * n)
    est = GyroBiasEstimator()
    counts = np.concatenate([still, moving, np.full(3 * n, n)])
    gyro = np.concatenate([gyro1, gyro_moving, gyro2])
    out, _ = run(est, counts, counts, gyro)
    assert abs(out[n - 1] - 0.004) < 5e-4
    assert np.all(out[n:2 * n] == out[n - 1])            # held while moving
    # the second standstill pulls it towards 8 mrad/s with τ = 2 s: after 8.5 s of it,
    # 0.004 e^{-4.25} ≈ 6e-5 of the old value is left
    assert abs(out[-1] - 0.008) < 5e-4


def test_a_large_rate_is_motion_not_bias():
    n = int(2 / DT)
    z = np.zeros(n, dtype=int)
    out, s = run(GyroBiasEstimator(), z, z, np.full(n, 0.2))
    assert np.all(out == 0.0) and s.still_ticks == 0


def test_missing_samples_restart_the_standstill():
    n = int(2 / DT)
    z = np.zeros(n, dtype=int)
    valid = np.ones(n, bool)
    valid[::100] = False                                 # never 0.5 s in a row
    out, _ = run(GyroBiasEstimator(), z, z, np.full(n, 0.005), valid)
    assert np.all(out == 0.0)
    _, v = GyroBiasEstimator().step(GyroBiasEstimator().initial_state(0.003), 0, 0, math.nan)
    assert v == 0.003


@pytest.mark.parametrize("kwargs, name", [
    ({"dt": 0.0}, "dt"), ({"still_s": -1.0}, "still_s"), ({"average_s": 0.0}, "average_s"),
    ({"max_rate_rad_s": 0.0}, "max_rate_rad_s"), ({"max_bias_rad_s": 2.0}, "max_bias_rad_s"),
])
def test_bad_parameters_are_refused(kwargs, name):
    with pytest.raises(ParameterError) as exc:
        GyroBiasConfig(**kwargs)
    assert exc.value.name == name
