"""Plant pitch: caster contact, wheelies, anti-tip, impacts, and (3.5)/(3.6) as its linearisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete

from hfmcd.sim.plant import (LEVEL, GroundSlope, PitchContact, PlantParameters, initial_state,
                             plant_step)
from hfmcd.types import GRAVITY_M_S2 as G

H = 0.001


def lossless() -> PlantParameters:
    return PlantParameters(viscous_theta_nm_s_rad=0.0, viscous_yaw_nm_s_rad=0.0,
                           pitch_damping_nm_s_rad=0.0, rolling_coeff_wheel=0.0,
                           rolling_coeff_caster=0.0)


def lift_torque_nm(p: PlantParameters) -> float:
    """Total wheel torque from rest on level ground at which the caster load reaches zero.

    Pinned pitch (φ̈ = 0): θ̈ = τ/J_θ, and the φ row of (3.3) gives the contact torque
    λ = m g l sin φ0 − τ − m l r cos φ0 · τ/J_θ (reaction plus the inertial pitch-up of the
    accelerating axle), zero at τ* = m g l sin φ0 / (1 + m l r cos φ0 / J_θ).
    """
    m, l, r = p.body_mass_kg, p.cog_distance_m, p.wheel_radius_m
    return m * G * l * math.sin(p.phi0_rad) / (1 + m * l * r * math.cos(p.phi0_rad) / p.J_theta)


#: A hard push, as a multiple of the lift torque τ*: its half-sine of 0.3 s is above τ* for
#: the middle 0.16 s (sin > 2/3) and lifts the casters to ≈ 0.3 φ0 before they land again.
#: From ≈ 1.75 τ* the body passes the balance point and tips back (measured, zone C).
HARD_PUSH = 1.5


def energy_and_momentum(p: PlantParameters, st) -> tuple[float, float]:
    """Mechanical energy (level, no yaw) and the generalised momentum p_θ = ∂T/∂θ̇."""
    m, l, r = p.body_mass_kg, p.cog_distance_m, p.wheel_radius_m
    phi_c = st.phi_rad - p.phi0_rad
    m12 = -m * l * r * math.cos(phi_c)
    td, pd = st.theta_dot_rad_s, st.phi_dot_rad_s
    kinetic = 0.5 * p.J_theta * td * td + m12 * td * pd + 0.5 * p.J_phi * pd * pd
    return kinetic + m * G * l * math.cos(phi_c), p.J_theta * td + m12 * pd


def in_wheelie(p: PlantParameters, phi: float):
    return initial_state(p)._replace(phi_rad=phi, contact=PitchContact.WHEELIE,
                                     caster_load_n=0.0)


def test_default_chair_lifts_its_casters_near_34_nm():
    # documented figure (docs/simulator.md): τ* ≈ 34 N·m total for the default chair (φ0 = 0.20)
    assert lift_torque_nm(PlantParameters()) == pytest.approx(34.47, abs=0.05)


@pytest.mark.parametrize("fraction, lifts", [(0.99, False), (1.01, True)])
def test_casters_lift_exactly_at_the_contact_torque_zero(fraction, lifts):
    # lossless: no force depends on the speed, so the contact torque is constant in time and
    # the threshold is sharp; ±1 % either side must decide it
    p = lossless()
    tau = fraction * lift_torque_nm(p)
    st = initial_state(p)
    lifted = False
    for _ in range(500):
        st = plant_step(p, st, tau / 2, tau / 2, 0, 0, 0, LEVEL, H)
        lifted = lifted or st.contact != PitchContact.CASTERS
    assert lifted == lifts
    assert (st.phi_rad > 0.0) == lifts


def test_rider_torque_pitches_like_motor_torque():
    # both act between wheel and frame: the same total gives the same motion, here a
    # wheelie (a steady HARD_PUSH · τ* ≈ 52 N·m total, held 0.3 s)
    p = PlantParameters()
    half = 0.5 * HARD_PUSH * lift_torque_nm(p)
    a = b = initial_state(p)
    for _ in range(300):
        a = plant_step(p, a, half, half, 0.0, 0.0, 0.0, LEVEL, H)
        b = plant_step(p, b, 0.0, 0.0, half, half, 0.0, LEVEL, H)
    assert a == b
    assert a.in_wheelie


def test_hard_push_pops_a_wheelie_and_the_body_returns_to_the_casters():
    # a 0.3 s half-sine of HARD_PUSH · τ* ≈ 52 N·m total (τ* ≈ 34.5): semi-safety zone B
    # of fig. 4.8
    p = PlantParameters()
    half = 0.5 * HARD_PUSH * lift_torque_nm(p)
    st = initial_state(p)
    contacts, peak = set(), 0.0
    for k in range(3000):
        t = k * H
        tau = half * math.sin(math.pi * t / 0.3) if t < 0.3 else 0.0
        st = plant_step(p, st, tau, tau, 0, 0, 0, LEVEL, H)
        contacts.add(st.contact)
        peak = max(peak, st.phi_rad)
    assert PitchContact.WHEELIE in contacts
    assert PitchContact.ANTI_TIP not in contacts
    assert 0.01 < peak < p.phi0_rad        # up, but not past the balance point
    assert st.contact == PitchContact.CASTERS and st.phi_rad == 0.0


def test_a_harder_push_tips_the_chair_onto_the_anti_tip_wheels():
    p = PlantParameters()
    st = initial_state(p)
    for k in range(2000):
        tau = 40.0 if k * H < 0.5 else 0.0
        st = plant_step(p, st, tau, tau, 0, 0, 0, LEVEL, H)
    assert st.contact == PitchContact.ANTI_TIP
    assert st.phi_rad == pytest.approx(p.antitip_pitch_rad)   # resting on them (CoG behind)


def test_free_wheelie_conserves_energy_until_the_inelastic_landing():
    # Lossless, the body released a little ahead of the balance point falls onto the casters.
    # Semi-implicit Euler keeps the energy error O(h ω) ≈ 1e-2 of the energy exchanged
    # (m g l (cos 0.02 − cos φ0) ≈ 7.9 J): 2 % tolerance. No force acts on θ, so the
    # generalised momentum p_θ = J_θ θ̇ + M12 φ̇ is constant (zero, from rest); the kinetic
    # energy is then ½ (J_φ − M12²/J_θ) φ̇² ≥ ½ (J_φ − (m l r)²/J_θ) φ̇², so φ̇ stays below
    # φ̇_max = √(2 · 1.02 · exchanged / (J_φ − (m l r)²/J_θ)) ≈ 1.33 rad/s. The discrete
    # scheme changes p_θ by h·m l r sin φ_c (φ̇²_(k+1) − φ̇²_k) a step, which telescopes to at
    # most h·m l r·|sin φ_c|·φ̇²_max. At the landing the casters' normal impulse has no
    # component along the path, so p_θ is conserved through it too, and kinetic energy is lost.
    p = lossless()
    st = in_wheelie(p, p.phi0_rad - 0.02)
    e0, p0 = energy_and_momentum(p, st)
    exchanged = p.body_mass_kg * G * p.cog_distance_m * (math.cos(0.02) - math.cos(p.phi0_rad))
    mlr = p.body_mass_kg * p.cog_distance_m * p.wheel_radius_m
    phi_dot_max = math.sqrt(2.0 * 1.02 * exchanged / (p.J_phi - mlr * mlr / p.J_theta))
    bound = H * mlr * math.sin(p.phi0_rad) * phi_dot_max ** 2
    for _ in range(3000):
        prev = st
        st = plant_step(p, st, 0, 0, 0, 0, 0, LEVEL, H)
        if st.contact == PitchContact.CASTERS:
            break
        assert abs(st.phi_dot_rad_s) < phi_dot_max
        e, mom = energy_and_momentum(p, st)
        assert abs(e - e0) < 0.02 * exchanged
        assert mom == pytest.approx(p0, abs=bound)
    else:
        pytest.fail("never landed")
    e_before, mom_before = energy_and_momentum(p, prev)
    st = plant_step(p, st, 0, 0, 0, 0, 0, LEVEL, H)   # the impact completes over two steps
    e_after, mom_after = energy_and_momentum(p, st)
    assert mom_after == pytest.approx(mom_before, abs=bound)
    assert e_after < e_before - 0.5 * exchanged
    assert st.phi_dot_rad_s == pytest.approx(0.0, abs=1e-12)


def test_the_body_falls_back_from_behind_the_balance_point():
    # released 0.02 rad behind the balance point it tips back onto the anti-tip wheels
    p = PlantParameters()
    st = in_wheelie(p, p.phi0_rad + 0.02)
    for _ in range(3000):
        st = plant_step(p, st, 0, 0, 0, 0, 0, LEVEL, H)
    assert st.contact == PitchContact.ANTI_TIP


def test_braking_hard_while_rolling_back_lifts_the_casters():
    # decelerating a backward roll accelerates the axle forward: the body pitches up. A hard
    # braking torque (HARD_PUSH · τ*, steady) lifts the casters while the chair still rolls
    # back, and they stay up
    p = PlantParameters()
    half = 0.5 * HARD_PUSH * lift_torque_nm(p)
    st = initial_state(p, speed_m_s=-1.0)
    lifted_rolling_back = False
    for _ in range(200):
        st = plant_step(p, st, half, half, 0, 0, 0, LEVEL, H)
        lifted_rolling_back = lifted_rolling_back or (st.in_wheelie and st.theta_dot_rad_s < 0)
    assert lifted_rolling_back
    assert st.in_wheelie


def test_frame_follows_the_casters_over_a_smooth_transition():
    # the casters reach a ramp first: the frame pitch follows the ground chord (a raised
    # cosine of 0.05 rad over 0.5 s: peak pitch deceleration 1 rad/s², less than the ≈ 7
    # rad/s² gravity can supply at 0.05 rad, so the casters stay down) and the pitch rate the
    # gyro sees integrates to the pitch (semi-implicit Euler: to rounding)
    p = PlantParameters()
    st = initial_state(p, speed_m_s=1.0)
    integral = 0.0
    for k in range(700):
        u = min(1.0, k * H / 0.5)
        chord = 0.05 * (0.5 - 0.5 * math.cos(math.pi * u))
        ground = GroundSlope(along_rad=0.0, caster_pitch_rad=chord)
        st = plant_step(p, st, 0, 0, 0, 0, 0, ground, H)
        integral += H * st.phi_dot_rad_s
        assert st.contact == PitchContact.CASTERS
        assert st.phi_rad == pytest.approx(chord, abs=1e-12)
    assert integral == pytest.approx(st.phi_rad, abs=1e-12)


def test_an_abrupt_transition_makes_the_casters_hop():
    # 0.05 rad at a constant 0.33 rad/s (150 ms): when the chord stops rising the body's
    # pitch momentum carries it off the casters, about 0.33²/(2 · 7.3 rad/s²) ≈ 0.0075 rad
    # against gravity, then it lands (from ≈ 1.15 rad/s it would pass the balance point and
    # tip back)
    p = PlantParameters()
    st = initial_state(p, speed_m_s=1.0)
    contacts = []
    for k in range(1000):
        chord = min(0.05, 0.05 * k / 150)
        st = plant_step(p, st, 0, 0, 0, 0, 0, GroundSlope(caster_pitch_rad=chord), H)
        contacts.append(st.contact)
    assert PitchContact.WHEELIE in contacts
    assert st.contact == PitchContact.CASTERS and st.phi_rad == pytest.approx(0.05)


def test_a_step_in_the_ground_is_climbed_at_a_bounded_pitch_rate():
    from hfmcd.sim.plant import PIN_RATE_MAX_RAD_S
    p = PlantParameters()
    ground = GroundSlope(caster_pitch_rad=0.1)    # ground under the casters jumps by 0.1 rad
    st = plant_step(p, initial_state(p), 0, 0, 0, 0, 0, ground, H)
    assert st.phi_dot_rad_s == pytest.approx(PIN_RATE_MAX_RAD_S)


# --- (3.5)/(3.6) as the linearisation of the plant ---------------------------------------

def linear_model(p: PlantParameters, dt: float):
    """(3.5), (3.6) about φ_c = 0, level, τ acting on θ and φ; x = (θ̇, φ_c, φ̇), ZOH."""
    m, l, r = p.body_mass_kg, p.cog_distance_m, p.wheel_radius_m
    mass = np.array([[p.J_theta, -m * l * r], [-m * l * r, p.J_phi]])
    inv = np.linalg.inv(mass)
    rows = inv @ np.array([[-p.viscous_theta_nm_s_rad, 0.0, 0.0],
                           [0.0, m * G * l, -p.pitch_damping_nm_s_rad]])
    a = np.array([rows[0], [0.0, 0.0, 1.0], rows[1]])
    gain = inv @ np.array([1.0, 1.0])
    b = np.array([[gain[0]], [0.0], [gain[1]]])
    ad, bd, *_ = cont2discrete((a, b, np.eye(3), np.zeros((3, 1))), dt, method="zoh")
    return ad, bd[:, 0]


def compare_with_linear(amplitude_nm: float, substeps: int) -> tuple[float, float]:
    """Peak |φ_c| of the linear model and the largest nonlinear − linear difference.

    Both start at the balance point in a wheelie and are held there by the same sampled
    balance feedback (1 ms, ZOH) plus a half-sine torque pulse of `amplitude_nm`.
    """
    p = PlantParameters(rolling_coeff_wheel=0.0, rolling_coeff_caster=0.0)  # (3.5) has only B
    ts = 0.001
    ad, bd = linear_model(p, ts)
    st = in_wheelie(p, p.phi0_rad)
    x = np.zeros(3)
    peak = err = 0.0
    for k in range(1500):
        t = k * ts
        u = amplitude_nm * math.sin(math.pi * t / 0.3) if t < 0.3 else 0.0
        tau_nl = u - 400.0 * (st.phi_rad - p.phi0_rad) - 33.0 * st.phi_dot_rad_s
        tau_lin = u - 400.0 * x[1] - 33.0 * x[2]
        for _ in range(substeps):
            st = plant_step(p, st, tau_nl / 2, tau_nl / 2, 0, 0, 0, LEVEL, ts / substeps)
        x = ad @ x + bd * tau_lin
        assert st.contact == PitchContact.WHEELIE
        peak = max(peak, abs(x[1]))
        err = max(err, abs(st.phi_rad - p.phi0_rad - x[1]))
    return peak, err


def test_small_signal_response_matches_the_linear_model_3_5_3_6():
    # Neglected terms are O(φ_c²) ≈ 1e-4 relative at φ_c ≈ 0.01 rad; semi-implicit Euler is
    # first order: ≈ 0.4 % at h = 1 ms, ≈ 0.04 % at 0.1 ms (measured). At 0.1 ms the two must
    # agree to 0.2 % of the peak, and refining h by 10 must shrink the error by more than 5
    # (first order: 10).
    peak, err_fine = compare_with_linear(3.0, substeps=10)
    assert 0.005 < peak < 0.02
    assert err_fine < 0.002 * peak
    _, err_coarse = compare_with_linear(3.0, substeps=1)
    assert err_coarse > 5.0 * err_fine


def test_large_signal_response_departs_from_the_linear_model():
    # the plant is the nonlinear (3.2)/(3.3): a pulse 8x larger makes the relative mismatch
    # grow well beyond the integration error (which is the same fraction of the peak)
    peak_s, err_s = compare_with_linear(3.0, substeps=10)
    peak_l, err_l = compare_with_linear(24.0, substeps=10)
    assert peak_l > 0.05
    assert err_l / peak_l > 5.0 * err_s / peak_s
