"""Chapter 4's forward-axis claims in closed loop: gravity attenuation on an uphill
(fig. 4.9, (4.1)) and tip-over protection on a slope (fig. 4.11, (4.7)).

Experiments in :mod:`hfmcd.sim.experiments`; CONVENTIONAL assist, default parameters.
"""

from __future__ import annotations

import math

import pytest

from hfmcd.sim import experiments as ex


@pytest.mark.slow
def test_uphill_rollback_speed_is_disturbance_over_B_plus_B_d() -> None:
    """Fig. 4.9 (right), (4.1): four strokes onto a 1:20 ramp, then no rider torque.

    Model (referred to the mean wheel angle θ, both wheels' torque): J θ̈ + B θ̇ = τ + d_θ
    with B = B_theta = 1 N·m·s/rad; the attenuation adds τ = B_d (ω_n − θ̇) (J_d = 0), ω_n
    the nominal model driven by the known torque. Once ω_n has decayed (after the last push
    it coasts down with J_n/B_n = 9.2 s), θ̇ = d_θ/(B + B_d), d_θ = −m g r sin α (−14.4 N·m
    for 100 kg on 0.05 rad) plus the rolling resistance, which opposes the roll-back (the
    truth gives it: +3.1 N·m). Reference: r d_θ/(B + B_d) = −0.163 m/s (gravity alone:
    −0.210 m/s; without attenuation the chair would accelerate to ~4 m/s).

    Tolerance: what is left of ω_n at the scored window (60–68 s), v_push · e^(−Δt/9.2 s) ·
    B_d/(B + B_d) with v_push the fastest speed after the strokes and Δt from the strokes'
    end, plus 1 mm/s for the velocity estimate the attenuation acts on (its bias at speed
    is ~0.6 m/s per rad/s of residual gyro bias, < 2 mrad/s here)."""
    tr = ex.rollback_trace(True)
    r = ex.rollback(tr, True)
    t_end_push = ex.HOLD_S + 4.0
    v_push = float(tr.v_true[tr.t >= t_end_push].max())
    memory = v_push * math.exp(-(tr.t[-1] - 8.0 - t_end_push) / 9.2) * r.B_d / (1.0 + r.B_d)
    assert r.rollback_m_s < -0.1                                   # it does roll back
    assert abs(r.rollback_m_s - r.disturbance_ref_m_s) < memory + 1e-3
    assert r.fastest_m_s > r.disturbance_ref_m_s - memory - 1e-3  # never faster than that
    assert not r.downhill_stop


def test_without_attenuation_the_chair_rolls_back_to_the_descent_brake() -> None:
    """The same run with attenuation off: nothing but the core's descent brake holds the
    chair, which accelerates down the ramp ((g sin α − rolling)/(J/(m r)) ≈ 0.36 m/s²) until
    the brake (above the descent speed, SafetyConfig.descent_speed_m_s) holds it. Claim: it
    passes 0.9 m/s backwards, five times the attenuated roll-back of the test above
    (0.163 m/s), and is held short of the downhill stop (1.3 m/s), which does not fire."""
    from hfmcd.safety import SafetyConfig
    r = ex.rollback(ex.rollback_trace(False, duration_s=25.0), False)
    assert r.fastest_m_s < -0.9
    assert r.fastest_m_s > -SafetyConfig().downhill_speed_m_s
    assert not r.downhill_stop


def test_tipover_protection_keeps_a_hard_push_on_a_slope_from_tipping() -> None:
    """Fig. 4.11: on a 1:20 ramp a 12 N·m push (per hand, 0.5 s) lifts the casters. With
    (4.7) the assist falls as the body pitches up and the casters come down: the pitch stays
    below the balance point φ0 = 0.20 rad and the tip-over interlock never fires. Without it
    the same push heads the body for the balance point and the interlock fires (ESTOP: the
    zone lies at the balance point, predicted, so it fires before the chair gets there).
    Deterministic runs; the margin is what (4.7) takes off the peak pitch (measured 0.087
    with, 0.150 rad without)."""
    with_ = ex.tipover(12.0, True)
    without = ex.tipover(12.0, False)
    assert with_.wheelie_s > 0.2                       # the push did lift the casters
    assert with_.min_assist_factor < 0.9               # and (4.7) acted
    assert with_.peak_pitch_rad < 0.20 and not with_.estop
    assert without.estop and without.peak_pitch_rad > with_.peak_pitch_rad + 0.03
    assert without.min_assist_factor == 1.0


def test_tipover_protection_lowers_the_peak_of_a_lighter_push() -> None:
    """10 N·m: the casters lift in both runs, neither tips; with (4.7) the peak pitch is
    lower (measured 0.059 against 0.069 rad): at least 5 mrad lower, far above the plant's
    integration error (0.4 % of a response at 1 ms steps, docs/simulator.md: 0.3 mrad)."""
    with_, without = ex.tipover(10.0, True), ex.tipover(10.0, False)
    assert with_.wheelie_s > 0.1 and without.wheelie_s > with_.wheelie_s
    assert with_.peak_pitch_rad < without.peak_pitch_rad - 0.005
    assert not (with_.estop or without.estop)


def test_switching_the_assist_mode_while_rolling_is_bumpless() -> None:
    """The operator selects ONE_HAND while the chair coasts at ~0.8 m/s, hands off. Both
    modes run the same attenuation; a bumpless switch keeps its torque (≈ 3.4 N·m against
    the rolling loss): in the 0.5 s after the switch the command moves by less than 2 N·m
    (its noise is σ ≈ 0.35 N·m per wheel), and the chair loses less than 0.1 m/s (the coast
    itself loses B θ̇ r/J ≈ 0.085 m/s² · 0.5 s = 0.043 m/s: B_theta is in the nominal model,
    the attenuation leaves it)."""
    r = ex.mode_switch()
    assert r.speed_m_s > 0.5
    assert r.largest_change_nm < 2.0
    assert r.speed_lost_m_s < 0.1
