"""Situation classifier of §3.4.4 / fig. 3.14 (hfmcd.estimation.situation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hfmcd.errors import ParameterError
from hfmcd.estimation import (
    OperationalEstimate,
    OperationalStateObserver,
    Situation,
    SituationClassifier,
    SituationConfig,
)
from hfmcd.estimation.synthetic import run_observer, simulate
from hfmcd.types import ChairModel

DT = 0.002
CHAIR = ChairModel()
MGR = 100.0 * 9.80665 * CHAIR.wheel_radius_m          # m g r, N·m
ROLLING_NM = -0.015 * MGR                             # rolling resistance, C_rr = 0.015


def estimate(phi: float, d_theta: float) -> OperationalEstimate:
    return OperationalEstimate(0.0, 0.0, 0.0, 0.0, phi, d_theta, 0.0, 0.0, 0.0, 0.0)


def classify(phis, ds, clf=None):
    clf = clf or SituationClassifier()
    s = clf.initial_state()
    out = np.empty(len(phis), dtype=int)
    slopes = np.empty(len(phis))
    for k, (p, d) in enumerate(zip(phis, ds)):
        s, out[k] = clf.step(s, estimate(float(p), float(d)))
        slopes[k] = s.slope_rad
    return out, slopes, s


def test_gravity_torque_sign_and_size():
    clf = SituationClassifier()
    beta = math.radians(6.0)
    assert clf.gravity_torque_nm(beta) == pytest.approx(-MGR * math.sin(beta), rel=1e-12)
    assert clf.gravity_torque_nm(beta) < 0 < clf.gravity_torque_nm(-beta)   # uphill: d_θ < 0


@pytest.mark.parametrize("deg", [-8.0, -3.0, 3.0, 8.0])
def test_slope_is_a_slope(deg):
    """Estimates as the observer gives them on a slope: φ̂ = β with its noise (σ 0.08°),
    d̂_θ = gravity + rolling resistance with its noise (σ 1.2 N·m)."""
    rng = np.random.default_rng(1)
    n = int(5 / DT)
    beta = math.radians(deg)
    phis = beta + math.radians(0.08) * rng.standard_normal(n)
    ds = -MGR * math.sin(beta) + ROLLING_NM + 1.2 * rng.standard_normal(n)
    out, slopes, _ = classify(phis, ds)
    settled = slice(int(2 / DT), None)
    assert np.all(out[settled] == Situation.SLOPE)
    assert abs(slopes[-1] - beta) < math.radians(0.1)


def test_wheelie_is_not_a_slope():
    """A wheelie on level ground: φ̂ = 0.2 ± 0.05 rad at 0.5 Hz, while d̂_θ only holds the
    pendulum coupling m l r φ̈ (l = 0.3 m, ±3 N·m here) and rolling resistance — nowhere
    near the −58 N·m a 0.2 rad slope would give. The ground slope reported stays ~0."""
    rng = np.random.default_rng(2)
    n = int(6 / DT)
    t = np.arange(n) * DT
    w = 2 * math.pi * 0.5
    phis = 0.2 + 0.05 * np.sin(w * t) + math.radians(0.08) * rng.standard_normal(n)
    ds = ROLLING_NM + 100 * 0.3 * 0.3 * (-0.05 * w ** 2 * np.sin(w * t)) \
        + 1.2 * rng.standard_normal(n)
    out, slopes, _ = classify(phis, ds)
    settled = slice(int(2 / DT), None)
    assert np.all(out[settled] == Situation.WHEELIE)
    assert abs(slopes[-1]) < math.radians(1.5)     # rolling resistance reads as ~0.9°


def test_wheelie_on_a_slope_reports_the_ground_slope():
    beta = math.radians(4.0)
    n = int(4 / DT)
    out, slopes, _ = classify(np.full(n, beta + 0.2), np.full(n, -MGR * math.sin(beta)))
    assert out[-1] == Situation.WHEELIE
    assert slopes[-1] == pytest.approx(beta, rel=1e-9)


def test_level_with_hysteresis():
    clf = SituationClassifier()
    cfg = clf.config
    n = int(2 / DT)
    # inside the exit band a LEVEL chair stays LEVEL ...
    phi = 0.5 * (cfg.level_enter_rad + cfg.level_exit_rad)
    out, _, s = classify(np.full(n, phi), np.full(n, clf.gravity_torque_nm(phi)), clf)
    assert np.all(out == Situation.LEVEL)
    # ... but a chair on a slope needs to come below the enter band to be LEVEL again
    beta = 0.1
    out, _, s = classify(np.full(n, beta), np.full(n, clf.gravity_torque_nm(beta)), clf)
    assert out[-1] == Situation.SLOPE
    state = s
    for _ in range(n):
        state, sit = clf.step(state, estimate(phi, clf.gravity_torque_nm(phi)))
    assert sit == Situation.SLOPE
    for _ in range(n):
        state, sit = clf.step(state, estimate(0.0, 0.0))
    assert sit == Situation.LEVEL


def test_a_change_must_persist_for_the_settling_time():
    """Filtered estimates jump to a wheelie; the report changes only once the candidate
    has held for settle_s (filter_tau_s = dt makes the filter transparent here)."""
    cfg = SituationConfig(settle_s=0.5, filter_tau_s=DT)
    clf = SituationClassifier(cfg)
    s = clf.initial_state()
    for _ in range(100):
        s, sit = clf.step(s, estimate(0.0, 0.0))
    settle = round(0.5 / DT)
    history = []
    for _ in range(settle + 5):
        s, sit = clf.step(s, estimate(0.3, 0.0))
        history.append(sit)
    first = history.index(Situation.WHEELIE)
    # the filter with τ = dt reaches 63 % in one tick, 0.3 rad (far beyond the band) at once;
    # so the candidate holds from tick 0 or 1 and is reported settle ticks later
    assert settle - 1 <= first <= settle
    # a blip shorter than settle_s changes nothing
    for _ in range(settle // 2):
        s, sit = clf.step(s, estimate(0.0, 0.0))
        assert sit == Situation.WHEELIE


@pytest.mark.parametrize("situation", ["slope", "wheelie"])
def test_through_the_observer(situation):
    """Fig. 3.14 end to end on the observer's own model: 5° uphill at 0.4 m/s, or a
    wheelie on level ground. The classifier sees the observer's (φ̂, d̂_θ). Claim: after
    3 s (observer 0.12 s + filter 0.5 s + settle 0.5 s, with margin) every sample is
    classified right."""
    n = int(10 / DT)
    t = np.arange(n + 1) * DT
    w0 = 0.4 / CHAIR.wheel_radius_m
    if situation == "slope":
        beta = math.radians(5.0)
        d_theta = np.full(n + 1, -MGR * math.sin(beta) + ROLLING_NM)
        tau = -d_theta + CHAIR.B_theta * w0
        d_phi = np.zeros(n + 1)
        phi0, phid0, want = beta, 0.0, Situation.SLOPE
    else:
        wb = 2 * math.pi * 0.5
        phi = 0.2 + 0.05 * np.sin(wb * t)
        phidd = -0.05 * wb ** 2 * np.sin(wb * t)
        d_phi = CHAIR.J_phi * phidd + CHAIR.B_phi * 0.05 * wb * np.cos(wb * t)
        d_theta = ROLLING_NM + 100 * 0.3 * 0.3 * phidd
        tau = -d_theta + CHAIR.B_theta * w0
        phi0, phid0, want = 0.2, 0.05 * wb, Situation.WHEELIE
    run = simulate(CHAIR, DT, tau, d_theta, d_phi, rng=np.random.default_rng(8),
                   phi0_rad=phi0, phi_dot0_rad_s=phid0, theta_dot0_rad_s=w0)
    est = run_observer(OperationalStateObserver(), run)
    out, _, _ = classify(est[:, 3], est[:, 4])
    assert np.all(out[int(3 / DT):] == want)


@pytest.mark.parametrize("kwargs, name", [
    ({"mass_kg": 150.0}, "mass_kg"),                 # m r² would exceed J_theta
    ({"mass_kg": -1.0}, "mass_kg"),
    ({"dt": 0.0}, "dt"),
    ({"filter_tau_s": 0.0}, "filter_tau_s"),
    ({"level_exit_rad": 0.01}, "level_exit_rad"),    # below level_enter_rad
    ({"mass_low": 2.0}, "mass_low"),
    ({"mass_high": 0.5}, "mass_high"),
    ({"settle_s": -1.0}, "settle_s"),
    ({"chair": None}, "chair"),
])
def test_bad_parameters_are_refused(kwargs, name):
    with pytest.raises(ParameterError) as exc:
        SituationConfig(**kwargs)
    assert exc.value.name == name and "must" in exc.value.allowed


def test_non_finite_estimate_changes_nothing():
    clf = SituationClassifier()
    s, _ = clf.step(clf.initial_state(), estimate(0.1, -30.0))
    s2, sit = clf.step(s, estimate(math.nan, 0.0))
    assert s2 == s and sit == s.situation
