"""Plant: parameters, forward dynamics (3.7), slopes, yaw and cross slope (§4.3.1)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from hfmcd.errors import ParameterError
from hfmcd.sim.plant import (LEVEL, GroundSlope, PitchContact, PlantParameters, chair_slopes,
                             disturbances, initial_state, plant_step)
from hfmcd.types import GRAVITY_M_S2 as G, ChairModel

H = 0.001   # integration step used throughout (the simulation's default: 2 ms / 2 substeps)


def lossless(**changes: float) -> PlantParameters:
    """Default chair without viscous or rolling losses (closed forms become exact)."""
    base = dict(viscous_theta_nm_s_rad=0.0, viscous_yaw_nm_s_rad=0.0,
                pitch_damping_nm_s_rad=0.0, rolling_coeff_wheel=0.0, rolling_coeff_caster=0.0)
    base.update(changes)
    return PlantParameters(**base)


def run(p, st, seconds, tau_l=0.0, tau_r=0.0, ground=LEVEL, push=0.0):
    for _ in range(round(seconds / H)):
        st = plant_step(p, st, tau_l, tau_r, 0.0, 0.0, push, ground, H)
    return st


# --- parameters ---------------------------------------------------------------------------

def test_defaults_reproduce_the_nominal_chair_model():
    nominal = PlantParameters().nominal_chair_model()
    ref = ChairModel()
    # J_θ is exact by construction: 100 kg · 0.3² + 2 · 0.1 kg·m²
    assert nominal.J_theta == pytest.approx(100.0 * 0.3 ** 2 + 2 * 0.1, rel=1e-12)
    assert nominal.J_theta == pytest.approx(ref.J_theta, rel=1e-12)
    # J_φ, φ0, J_yaw come from assumed body geometry fitted to the nominal values: 1 %
    for name in ("J_phi", "phi0_rad", "J_yaw"):
        assert getattr(nominal, name) == pytest.approx(getattr(ref, name), rel=0.01), name
    for name in ("B_theta", "B_yaw", "B_phi", "wheel_radius_m", "track_m",
                 "encoder_counts_per_rev"):
        assert getattr(nominal, name) == getattr(ref, name), name


@pytest.mark.parametrize("rider_kg", [40.0, 75.0, 120.0])
def test_for_rider_changes_the_inertias_with_the_mass(rider_kg):
    p = PlantParameters()
    q = p.for_rider(rider_kg)
    chair_kg = p.total_mass_kg - p.rider_mass_kg
    assert q.total_mass_kg == pytest.approx(chair_kg + rider_kg)
    assert q.J_theta == pytest.approx((chair_kg + rider_kg) * 0.09 + 2 * p.wheel_inertia_kg_m2)
    assert (q.J_phi > p.J_phi) == (rider_kg > p.rider_mass_kg)
    assert q.nominal_chair_model().J_theta == pytest.approx(q.J_theta)


@pytest.mark.parametrize("field, value", [
    ("rider_mass_kg", -1.0), ("rider_mass_kg", 0.0), ("rider_mass_kg", 400.0),
    ("wheel_radius_m", 0.0), ("frame_mass_kg", -5.0), ("rolling_coeff_wheel", -0.01),
    ("antitip_pitch_rad", 2.0), ("viscous_theta_nm_s_rad", math.nan),
])
def test_bad_parameters_are_named(field, value):
    with pytest.raises(ParameterError) as err:
        PlantParameters(**{field: value})
    assert err.value.name == field
    with pytest.raises(ValueError):        # ParameterError is a ValueError too
        PlantParameters(**{field: value})


def test_for_rider_rejects_impossible_mass():
    with pytest.raises(ParameterError, match="rider_mass_kg"):
        PlantParameters().for_rider(-70.0)


def test_plant_step_rejects_non_positive_dt():
    p = PlantParameters()
    with pytest.raises(ParameterError, match="dt"):
        plant_step(p, initial_state(p), 0, 0, 0, 0, 0, LEVEL, 0.0)


# --- forward: (3.7) on the casters ---------------------------------------------------------

def test_torque_step_on_the_casters_is_the_first_order_model_3_7():
    # On the casters the pitch is held, so J_θ θ̈ + B_θ θ̇ = τ exactly (no rolling loss here);
    # the semi-implicit Euler solution of a first-order lag is (1 − hB/J)^k, whose exponent
    # differs from the exact one by ½ hB/J ≈ 5e-5 relative: 1e-4 tolerance.
    p = lossless(viscous_theta_nm_s_rad=1.0)
    tau = 6.0                                  # total; well below the caster-lift torque
    st = run(p, initial_state(p), 3.0, tau / 2, tau / 2)
    assert st.contact == PitchContact.CASTERS and st.phi_rad == 0.0
    expected = tau / 1.0 * (1.0 - math.exp(-1.0 * 3.0 / p.J_theta))
    assert st.theta_dot_rad_s == pytest.approx(expected, rel=1e-4)


def test_free_roll_on_level_decays_by_viscous_and_coulomb_rolling_loss():
    # Equal rolling coefficients for wheels and casters: the Coulomb loss is c·(M+m)·g·r
    # however the load splits between them. J θ̈ = −B θ̇ − C gives
    # θ̇(t) = (θ̇0 + C/B) e^(−Bt/J) − C/B while θ̇ > 0. Above 0.3 m/s the sign regularisation
    # (tanh(v/0.02 m/s), v/√(v² + ε²)) is within 0.3 % of 1 on the small caster share, and
    # the integration error is ~1e-4: 1e-3 relative.
    c = 0.01
    p = PlantParameters(rolling_coeff_wheel=c, rolling_coeff_caster=c)
    big_c = c * p.total_mass_kg * G * p.wheel_radius_m
    b, j = p.viscous_theta_nm_s_rad, p.J_theta
    w0 = 1.5 / p.wheel_radius_m
    st = initial_state(p, speed_m_s=1.5)
    for t in (1.0, 2.0, 3.0, 4.0):
        st = run(p, st, 1.0)
        expected = (w0 + big_c / b) * math.exp(-b * t / j) - big_c / b
        assert st.theta_dot_rad_s == pytest.approx(expected, rel=1e-3), t
    assert st.contact == PitchContact.CASTERS


def test_coasting_chair_comes_to_rest_and_stays():
    p = PlantParameters()
    st = run(p, initial_state(p, speed_m_s=1.0), 20.0)
    assert abs(st.theta_dot_rad_s) < 1e-3
    assert st.heading_rad == 0.0 and st.y_m == 0.0


def test_static_caster_load_is_the_body_gravity_torque_over_the_caster_distance():
    # the casters hold m g l sin φ0 about the axle (φ_c = −φ0 on level ground)
    p = PlantParameters()
    st = run(p, initial_state(p), 0.01)
    expected = p.body_mass_kg * G * p.cog_distance_m * math.sin(p.phi0_rad) / p.caster_ahead_m
    assert st.caster_load_n == pytest.approx(expected, rel=1e-9)


# --- slopes --------------------------------------------------------------------------------

@pytest.mark.parametrize("slope", [0.05, -0.05, 0.1])
def test_on_a_slope_without_torque_the_chair_rolls_with_the_predicted_acceleration(slope):
    # all of M+m moves along the slope while only J_θ = (M+m) r² + 2 I_w resists:
    # θ̈ = −(M+m) g r sin α / J_θ, i.e. a = −g sin α · (M+m) r² / J_θ. Lossless and uniform,
    # on the casters the coupling is zero and constant acceleration integrates exactly.
    p = lossless()
    ground = GroundSlope(along_rad=slope)
    st0 = initial_state(p, ground)
    assert st0.phi_rad == slope                  # the frame lies on the slope, nose-up uphill
    st = run(p, st0, 1.0, ground=ground)
    j = p.total_mass_kg * p.wheel_radius_m ** 2 + 2 * p.wheel_inertia_kg_m2
    accel = -G * math.sin(slope) * p.total_mass_kg * p.wheel_radius_m ** 2 / j
    assert p.wheel_radius_m * st.theta_dot_rad_s == pytest.approx(accel * 1.0, rel=1e-9)
    assert st.contact == PitchContact.CASTERS
    d = disturbances(p, st, ground)
    assert d.gravity_theta_nm == pytest.approx(-p.total_mass_kg * G * p.wheel_radius_m
                                               * math.sin(slope), rel=1e-12)
    assert (d.d_theta_nm < 0) == (slope > 0)    # uphill: gravity gives d_θ < 0 (rolls back)


def test_uphill_roll_back_with_losses_matches_the_ode():
    # backward roll: Coulomb loss acts forward, +c·(M+m)·g·cos α·r; same tolerance argument
    # as the level free-roll test (1e-3)
    from scipy.integrate import solve_ivp
    c, slope = 0.01, 0.05
    p = PlantParameters(rolling_coeff_wheel=c, rolling_coeff_caster=c)
    ground = GroundSlope(along_rad=slope)
    m, r, j, b = p.total_mass_kg, p.wheel_radius_m, p.J_theta, p.viscous_theta_nm_s_rad
    coulomb = c * m * G * math.cos(slope) * r
    st = run(p, initial_state(p, ground, speed_m_s=-0.5), 3.0, ground=ground)
    sol = solve_ivp(lambda t, w: [(-m * G * r * math.sin(slope) - b * w[0] + coulomb) / j],
                    (0.0, 3.0), [-0.5 / r], rtol=1e-10, atol=1e-12)
    assert st.theta_dot_rad_s == pytest.approx(sol.y[0, -1], rel=1e-3)


def test_helper_push_moves_the_chair_without_rim_torque():
    # F at the handles, parallel to the path: J_θ θ̈ = F r (lossless); it also presses the
    # casters down (handles above the axle)
    p = lossless()
    st = run(p, initial_state(p), 1.0, push=40.0)
    assert st.theta_dot_rad_s == pytest.approx(40.0 * p.wheel_radius_m / p.J_theta, rel=1e-9)
    base = run(p, initial_state(p), 0.01)
    assert st.caster_load_n > base.caster_load_n


# --- yaw -------------------------------------------------------------------------------------

def test_equal_torques_drive_straight():
    p = PlantParameters()
    st = run(p, initial_state(p), 3.0, 5.0, 5.0)
    assert st.heading_rad == 0.0 and st.y_m == 0.0 and st.yaw_rate_rad_s == 0.0
    assert st.x_m > 0.5


def test_unequal_torques_turn_with_the_yaw_model():
    # J_yaw δ̈ + B_yaw δ̇ = Δτ (lossless but for B_yaw): δ̇ = Δτ/B (1 − e^(−Bt/J_yaw)),
    # ψ̇ = r δ̇ / W, left positive when the right wheel pushes harder. Tolerance as for (3.7).
    p = lossless(viscous_yaw_nm_s_rad=1.0)
    dtau = 2.0
    st = run(p, initial_state(p), 2.0, 2.0, 2.0 + dtau)
    delta_dot = dtau / 1.0 * (1.0 - math.exp(-1.0 * 2.0 / p.J_yaw))
    assert st.theta_dot_r_rad_s - st.theta_dot_l_rad_s == pytest.approx(delta_dot, rel=1e-4)
    assert st.yaw_rate_rad_s == pytest.approx(p.wheel_radius_m * delta_dot / p.track_m,
                                              rel=1e-4)
    # heading is the integrated wheel difference, ψ = r (θ_r − θ_l) / W
    assert st.heading_rad == pytest.approx(
        p.wheel_radius_m * (st.theta_r_rad - st.theta_l_rad) / p.track_m, rel=1e-9)
    assert st.heading_rad > 0.0 and st.y_m > 0.0


def test_caster_drag_resists_turning_but_produces_no_cornering_force():
    # spinning in place: the casters' drag (c_c N_c along their velocity) adds yaw resistance
    # only through their rolling loss; with c_c = 0 nothing but B_yaw resists
    free = lossless(viscous_yaw_nm_s_rad=1.0)
    dragged = replace(free, rolling_coeff_caster=0.03)
    a = run(free, initial_state(free), 1.0, -2.0, 2.0)
    b = run(dragged, initial_state(dragged), 1.0, -2.0, 2.0)
    assert 0.0 < b.yaw_rate_rad_s < a.yaw_rate_rad_s
    assert abs(b.theta_dot_rad_s) < 1e-9      # a pure spin stays a pure spin


def test_cross_slope_turns_the_chair_downhill():
    # Right side lower (β > 0): the lateral gravity component on the CoG, l sin φ0 ahead of
    # the axle, and the load it shifts onto the right wheel both yaw the chair to the right.
    beta = 0.05
    ground = GroundSlope(cross_rad=beta)
    p = PlantParameters()
    st0 = initial_state(p, ground, speed_m_s=1.0)
    st1 = plant_step(p, st0, 0, 0, 0, 0, 0, ground, H)
    # initial yaw acceleration against the closed form of the two causes (in δ units)
    m_body, l, r, w = p.body_mass_kg, p.cog_distance_m, p.wheel_radius_m, p.track_m
    ahead = l * math.sin(p.phi0_rad)
    gravity_lat = -2 * r / w * m_body * G * math.sin(beta) * ahead
    n_w = p.total_mass_kg * G * math.cos(beta) - st0.caster_load_n
    h_cg = (2 * p.wheel_mass_kg * r + m_body * (r + l * math.cos(p.phi0_rad))) / p.total_mass_kg
    dn = p.total_mass_kg * G * math.sin(beta) * h_cg / w
    rolling_lat = -p.rolling_coeff_wheel * r * 2 * dn       # both wheels rolling forward
    delta_ddot = (st1.theta_dot_r_rad_s - st1.theta_dot_l_rad_s) / H
    assert delta_ddot == pytest.approx((gravity_lat + rolling_lat) / p.J_yaw, rel=1e-6)
    d = disturbances(p, st0, ground)
    assert d.d_lat_nm == pytest.approx(gravity_lat + rolling_lat, rel=1e-9)
    st = run(p, st0, 5.0, ground=ground)
    assert st.heading_rad < -0.1             # turned right, downhill, without rider input


def test_a_chair_turned_on_a_cross_slope_meets_an_along_slope():
    ground = GroundSlope(cross_rad=0.05)
    facing_right = initial_state(PlantParameters())._replace(heading_rad=-math.pi / 2)
    along, cross, caster = chair_slopes(facing_right, ground)
    assert along == pytest.approx(-0.05) and caster == pytest.approx(-0.05)   # downhill
    assert cross == pytest.approx(0.0, abs=1e-12)
