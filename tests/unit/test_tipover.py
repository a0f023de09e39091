"""Tip-over protection (4.5)–(4.7), fig. 4.8: formula, clamp, guard, monotonicity, shape."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hfmcd.control.tipover import TipOverConfig, TipOverProtection
from hfmcd.errors import ParameterError

CFG = TipOverConfig()           # α_max 2.0, β 0.28 s, φ0 0.20 rad, guard 0.02 rad
TIP = TipOverProtection(CFG)


def alpha(phi, rate):
    return TIP.assist_ratio(phi, rate).alpha


def test_full_assist_at_rest_on_level_ground():
    assert alpha(0.0, 0.0) == CFG.alpha_max


@pytest.mark.parametrize("phi,rate", [(0.0, 0.5), (0.05, 0.2), (-0.1, 2.0), (0.07, 0.05)])
def test_outside_the_guard_it_is_4_7_as_printed(phi, rate):
    printed = CFG.alpha_max * math.exp(CFG.beta_s * rate / (phi - CFG.phi0_rad))   # (4.7)
    assert alpha(phi, rate) == pytest.approx(printed, rel=1e-12)


def test_default_beta_halves_the_assist_at_half_a_radian_per_second():
    # The design point of TipOverConfig's docstring: at rest (m = φ0) α/α_max = e^(−β φ̇/φ0),
    # so β = ln 2 · φ0/0.5 halves it at 0.5 rad/s and quarters it at 1 rad/s. The default is
    # that β rounded to 0.01 s (|Δβ| ≤ 0.005 s), which moves the ratio r by at most
    # r · φ̇/φ0 · 0.005 = 0.5 · 2.5 · 0.005 ≈ 0.006 (and 0.25 · 5 · 0.005 ≈ 0.006): ±0.01.
    phi0 = CFG.phi0_rad
    assert CFG.beta_s == pytest.approx(math.log(2.0) * phi0 / 0.5, abs=0.005)
    assert alpha(0.0, 0.5) / CFG.alpha_max == pytest.approx(0.5, abs=0.01)
    assert alpha(0.0, 1.0) / CFG.alpha_max == pytest.approx(0.25, abs=0.01)


def test_pitching_down_is_clamped_to_alpha_max():
    for rate in (-0.01, -1.0, -50.0):
        assert alpha(0.03, rate) == CFG.alpha_max          # exp(...) > 1 is clamped


@given(st.floats(-3.0, 3.0), st.floats(-1e3, 1e3))
def test_alpha_is_always_within_0_and_alpha_max(phi, rate):
    a = alpha(phi, rate)
    assert 0.0 <= a <= CFG.alpha_max and math.isfinite(a)


@pytest.mark.parametrize("phi", [math.nan, math.inf, -math.inf])
def test_non_finite_input_gives_no_assist(phi):
    assert alpha(phi, 0.1) == 0.0
    assert alpha(0.0, phi) == 0.0


def test_more_pitch_up_rate_gives_less_assist():
    rates = np.linspace(0.0, 5.0, 200)
    phi0, g = CFG.phi0_rad, CFG.guard_band_rad
    for phi in (-0.05, 0.0, 0.05, phi0 - g - 0.001, phi0 - g / 2, phi0 - 0.001):  # guard too
        a = np.array([alpha(phi, r) for r in rates])
        assert np.all(np.diff(a) < 0)                       # strictly for φ̇ > 0
    # and, at a given pitch-up rate, nearer the balance point gives less
    phis = np.linspace(-0.2, CFG.phi0_rad, 300)
    a = np.array([alpha(p, 0.3) for p in phis])
    assert np.all(np.diff(a) <= 0)


def test_guard_near_the_balance_point():
    phi0, g = CFG.phi0_rad, CFG.guard_band_rad
    # no blow-up and continuous at the guard's edge (m = g) ...
    for rate in (0.0, 0.3, -0.3):
        inside, outside = alpha(phi0 - g + 1e-9, rate), alpha(phi0 - g - 1e-9, rate)
        assert abs(inside - outside) < 1e-6
    # ... falling linearly to 0 at the balance point, even at rest (φ̇ = 0)
    for m in (0.015, 0.01, 0.005, 1e-6, 1e-12):
        assert alpha(phi0 - m, 0.0) == pytest.approx(CFG.alpha_max * m / g, rel=1e-9)
    assert alpha(phi0, 0.0) == 0.0


def test_no_sign_flip_past_the_balance_point():
    """(4.7) as printed gives full assist while the chair tips over; the guard gives none."""
    phi, rate = CFG.phi0_rad + 0.01, 1.0
    printed = min(CFG.alpha_max, CFG.alpha_max * math.exp(CFG.beta_s * rate / (phi - CFG.phi0_rad)))
    assert printed == CFG.alpha_max                         # the hazard the guard removes
    for r in (1.0, 0.0, -1.0):
        assert alpha(phi, r) == 0.0
    assert TIP.assist_ratio(phi, rate).margin_rad < 0


def test_phase_plane_shape_of_fig_4_8():
    """Lines of equal α are rays through the balance point; zones A, B, C of fig. 4.8."""
    phi0 = CFG.phi0_rad
    for c in (0.5, 2.0, 10.0):                  # ray φ̇ = c·m, m = φ0 − φ̂ ≥ guard band
        values = [alpha(phi0 - m, c * m) for m in np.linspace(CFG.guard_band_rad, 0.5, 25)]
        assert np.allclose(values, CFG.alpha_max * math.exp(-CFG.beta_s * c), rtol=1e-12)
    # steeper rays, less assist
    assert alpha(0.0, 2.0 * phi0) > alpha(0.0, 10.0 * phi0)
    # zone A (φ_CG < 0, falling back or still): full assist
    assert alpha(0.0, -0.5) == CFG.alpha_max
    # zone B (φ_CG < 0, φ̇_CG > 0): reduced, not removed
    assert 0.0 < alpha(0.05, 0.5) < CFG.alpha_max
    # zone C (φ_CG ≥ 0): none
    assert alpha(phi0 + 0.05, 0.5) == alpha(phi0 + 0.05, -0.5) == 0.0


def test_step_pattern():
    s = TIP.initial_state()
    s2, out = TIP.step(s, 0.0, 0.5)
    assert s2 == () and out == TIP.assist_ratio(0.0, 0.5)


@pytest.mark.parametrize("kw,name", [
    (dict(guard_band_rad=TipOverConfig().phi0_rad), "guard_band_rad"),   # must stay below φ0
    (dict(guard_band_rad=0.0), "guard_band_rad"),
    (dict(beta_s=0.0), "beta_s"),
    (dict(phi0_rad=-0.1), "phi0_rad"),
    (dict(alpha_max=-1.0), "alpha_max"),
])
def test_bad_parameters_are_refused_by_name(kw, name):
    with pytest.raises(ParameterError) as e:
        TipOverConfig(**kw)
    assert e.value.name == name
