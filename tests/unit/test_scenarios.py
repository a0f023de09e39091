"""Scenarios, the course, and the ChairSimulation that runs them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from hfmcd.errors import ParameterError
from hfmcd.sim.plant import PitchContact, PlantParameters
from hfmcd.sim.rider import HandsOff, PushStrokes
from hfmcd.sim.scenarios import ARM_S, SCENARIOS, Course, Scenario, Segment, level_course, scenario
from hfmcd.sim.sensors import SensorParameters
from hfmcd.sim.simulation import ChairSimulation

REQUIRED = {"standstill", "level", "uphill", "downhill", "cross-slope", "wheelie", "one-hand",
            "tour"}


@dataclass
class Trace:
    """Every 10th truth of an open-loop run (no motor torque) and all readings."""

    truths: list = field(default_factory=list)
    readings: list = field(default_factory=list)

    def of(self, name: str) -> list:
        return [getattr(t, name) for t in self.truths]


@pytest.fixture(scope="module")
def traces() -> dict[str, Trace]:
    out = {}
    for name, sc in SCENARIOS.items():
        sim = ChairSimulation(sc)
        tr = Trace()
        while not sim.done:
            tr.readings.append(sim.step(0.0, 0.0))
            if sim.tick % 10 == 0:
                tr.truths.append(sim.truth())
        out[name] = tr
    return out


# --- the registry ------------------------------------------------------------------------------

def test_registry_holds_the_required_scenarios_at_test_friendly_lengths():
    assert REQUIRED <= set(SCENARIOS)
    for name, sc in SCENARIOS.items():
        assert sc.name == name
        limit = 120.0 if name == "tour" else 40.0
        assert 10.0 <= sc.duration_s <= limit, name
        assert sc.description


def test_unknown_scenario_names_the_choices():
    with pytest.raises(ParameterError, match="standstill"):
        scenario("moon")
    assert scenario("level") is SCENARIOS["level"]


def test_every_scenario_but_standstill_and_level_begins_at_rest_hands_off_for_arming(traces):
    # The daemon arms only at standstill with neutral rims for safety.startup_s, then
    # soft-starts: every scenario gives a rider the time to arm the assist on level ground.
    for name, sc in SCENARIOS.items():
        tr = traces[name]
        assert sc.initial_speed_m_s == 0.0, name
        quiet_s = 1.0 if name in ("level", "tour") else ARM_S   # these two arm at 1.0 s and push
        early = [t for t in tr.truths if t.t_s < quiet_s]
        assert early and all(t.speed_m_s == 0.0 and t.along_slope_rad == 0.0 and t.cross_slope_rad == 0.0
                             and t.rider_torque_l_nm == 0.0 and t.rider_torque_r_nm == 0.0
                             for t in early), name


def test_every_scenario_runs_to_its_end_without_nans(traces):
    for name, tr in traces.items():
        sc = SCENARIOS[name]
        assert len(tr.readings) == round(sc.duration_s / 0.002), name
        for r in tr.readings:
            assert all(math.isfinite(v) for v in r), (name, r)
            assert 0 <= r.encoder_count_l < 65536 and 0 <= r.encoder_count_r < 65536
        for t in tr.truths:
            assert all(math.isfinite(v) for v in t if isinstance(v, float)), (name, t)


# --- each scenario does what it says (open loop: no assist) ------------------------------------

def test_standstill_does_not_move(traces):
    tr = traces["standstill"]
    assert max(abs(v) for v in tr.of("speed_m_s")) == 0.0
    assert set(tr.of("contact")) == {PitchContact.CASTERS}
    assert len({(r.encoder_count_l, r.encoder_count_r) for r in tr.readings}) == 1


def test_level_pushes_then_coasts_to_rest(traces):
    tr = traces["level"]
    speed = tr.of("speed_m_s")
    assert 0.8 < max(speed) < 1.6                   # an everyday pushing speed
    assert abs(speed[-1]) < 0.05
    assert max(abs(a) for a in tr.of("along_slope_rad")) == 0.0
    assert max(tr.of("rider_torque_l_nm")) > 10.0


def test_uphill_pitches_the_chair_with_the_slope_and_it_rolls_back(traces):
    tr = traces["uphill"]
    on_ramp = [t for t in tr.truths if t.along_slope_rad == pytest.approx(0.05)
               and t.contact == PitchContact.CASTERS]
    assert on_ramp and all(t.pitch_rad == pytest.approx(0.05, abs=1e-9) for t in on_ramp)
    assert all(t.d_theta_nm < 0 for t in on_ramp)           # gravity: rolls back
    after = [t for t in tr.truths if t.t_s > 25.5]
    assert min(t.speed_m_s for t in after) < -0.5          # let go at 23.5 s: rolls back


def test_downhill_accelerates_over_the_crest(traces):
    tr = traces["downhill"]
    assert min(tr.of("along_slope_rad")) == pytest.approx(-0.05)
    assert max(tr.of("speed_m_s")) > 1.2 > max(t.speed_m_s for t in tr.truths if t.along_slope_rad == 0.0)
    brakes = [t for t in tr.truths if t.t_s > 8.0 and t.rider_torque_l_nm < -1.0]
    assert brakes                                          # braking grips act backward


def test_cross_slope_turns_the_chair_downhill_with_equal_pushes(traces):
    tr = traces["cross-slope"]
    rider = SCENARIOS["cross-slope"].rider                 # the rider means equal strokes
    assert all(rider(t.t_s).tau_l_nm == rider(t.t_s).tau_r_nm for t in tr.truths)
    assert tr.truths[-1].heading_rad < -0.5                # right, downhill
    assert min(tr.of("d_lat_nm")) < 0.0


def test_wheelie_is_held_then_lowered_and_a_push_pops_the_casters(traces):
    tr = traces["wheelie"]
    held = [t for t in tr.truths if 3.0 < t.t_s < 6.0]
    assert all(t.contact == PitchContact.WHEELIE for t in held)
    phi0 = PlantParameters().phi0_rad
    assert all(abs(t.pitch_rad - phi0) < 0.02 for t in held)        # near the balance point
    assert PitchContact.ANTI_TIP not in tr.of("contact")
    pop = [t for t in tr.truths if 13.0 < t.t_s < 14.0]
    assert any(t.in_wheelie for t in pop)
    assert tr.truths[-1].contact == PitchContact.CASTERS


def test_one_hand_pushes_the_right_rim_only_and_turns_without_assist(traces):
    tr = traces["one-hand"]
    assert all(t.rider_torque_l_nm == 0.0 for t in tr.truths)
    assert max(tr.of("rider_torque_r_nm")) > 10.0
    assert tr.truths[-1].heading_rad > 1.0                 # left: only the right wheel drives


def test_tour_without_assist_reaches_its_hill_but_not_its_camber(traces):
    # The tour's timeline is the assisted chair's (its riders hold speeds, cruise_m_s; the
    # assisted run passes every part: tests/integration/test_closed_loop_tour.py). Without
    # assist the same rider reaches the 1:20 hill and gets over it only later, after the
    # timeline's descent part has begun, and does not reach the camber.
    tr = traces["tour"]
    segs = SCENARIOS["tour"].course.segments
    hill_end = sum(g.length_m for g in segs[:2])
    camber_start = sum(g.length_m for g in segs[:5])
    assert max(tr.of("along_slope_rad")) > 0.04
    assert hill_end < max(tr.of("distance_m")) < camber_start
    assert any(tr.of("in_wheelie"))


# --- the course ----------------------------------------------------------------------------

def test_course_segments_and_smooth_transitions():
    c = Course((Segment(10.0), Segment(10.0, along_slope_rad=0.05, cross_slope_rad=0.02),
                Segment(10.0)), transition_m=0.5)
    assert c.ground_at(5.0, 0.45) == (0.0, 0.0, 0.0, 0.0)
    assert c.ground_at(-3.0, 0.45).along_rad == 0.0            # first segment extends back
    g = c.ground_at(15.0, 0.45)
    assert (g.along_rad, g.cross_rad, g.caster_pitch_rad) == (0.05, 0.02, 0.05)
    mid = c.ground_at(10.0, 0.45)                              # half way through the blend
    assert mid.along_rad == pytest.approx(0.025) and mid.cross_rad == pytest.approx(0.01)
    # the casters reach the ramp first: their chord is the slope half way to them
    early = c.ground_at(9.6, 0.45)
    assert early.along_rad == 0.0                              # blend starts at 9.75 m
    assert early.caster_pitch_rad == pytest.approx(0.05 * (9.6 + 0.225 - 9.75) / 0.5)
    assert c.ground_at(100.0, 0.45).along_rad == 0.0          # last segment extends forward


def test_course_rejects_bad_segments():
    with pytest.raises(ParameterError, match="along_slope_rad"):
        Segment(5.0, along_slope_rad=1.0)
    with pytest.raises(ParameterError, match="length_m"):
        Segment(0.0)
    with pytest.raises(ParameterError, match="length_m"):
        Course((Segment(5.0), Segment(0.2), Segment(5.0)), transition_m=0.5)
    with pytest.raises(ParameterError, match="segments"):
        Course(())


# --- the simulation --------------------------------------------------------------------------

def short_scenario(**changes) -> Scenario:
    base = dict(name="t", duration_s=2.0, course=level_course(),
                rider=PushStrokes(start_s=0.2, variability=0.1, seed=3))
    base.update(changes)
    return Scenario(**base)


def test_same_seed_is_bit_identical_and_another_seed_differs():
    def record(seed):
        sim = ChairSimulation(short_scenario(), seed=seed)
        return [sim.step(1.0, 1.5) for _ in range(600)], sim.truth()

    a, b, c = record(7), record(7), record(8)
    assert a == b
    assert a[0] != c[0]
    assert a[1].speed_m_s == c[1].speed_m_s           # the plant is deterministic; noise isn't


def test_default_seed_is_the_scenarios():
    sc = short_scenario(seed=42)
    assert ChairSimulation(sc).seed == 42 and ChairSimulation(sc, seed=1).seed == 1


def test_time_tick_and_done():
    sim = ChairSimulation(short_scenario(duration_s=1.0), dt=0.004)
    assert (sim.tick, sim.t_s, sim.done) == (0, 0.0, False)
    for _ in range(250):
        sim.step(0.0, 0.0)
    assert sim.tick == 250 and sim.t_s == pytest.approx(1.0) and sim.done
    sim.step(0.0, 0.0)                                  # stepping on is allowed
    assert sim.tick == 251


def test_motor_torque_drives_the_chair_and_is_measured():
    sim = ChairSimulation(short_scenario(rider=HandsOff()),
                          sensor_params=SensorParameters(motor_torque_noise_nm=0.0))
    for _ in range(500):
        r = sim.step(5.0, 5.0)
    assert sim.truth().speed_m_s > 0.1
    assert r.motor_torque_l_nm == pytest.approx(5.0, rel=1e-6)
    assert sim.truth().motor_torque_l_nm == pytest.approx(5.0, rel=1e-6)


def test_truth_d_theta_is_what_an_exact_model_3_7_sees():
    # on the casters on a uniform slope: d_θ = J_θ θ̈ + B_θ θ̇ − τ_motor − τ_rider. θ̈ over the
    # last integration step and d_θ at the end of it differ by one step of the slowly varying
    # rolling loss and rider torque: 1 % of the gravity torque (≈ 14.7 N·m)
    sc = short_scenario(course=Course((Segment(50.0, along_slope_rad=0.05),)),
                        rider=HandsOff())
    sim = ChairSimulation(sc)
    p = sim.plant_params
    for _ in range(400):
        sim.step(3.0, 3.0)
    t = sim.truth()
    st = sim.state
    lhs = (p.J_theta * st.accel_along_m_s2 / p.wheel_radius_m
           + p.viscous_theta_nm_s_rad * st.theta_dot_rad_s)
    tau = t.motor_torque_l_nm + t.motor_torque_r_nm
    assert t.d_theta_nm == pytest.approx(lhs - tau, abs=0.15)
    assert t.gravity_theta_nm == pytest.approx(-p.total_mass_kg * 9.80665 * 0.3 * math.sin(0.05))


def test_rider_torques_reach_the_rim_sensors():
    sim = ChairSimulation(short_scenario(rider=PushStrokes(start_s=0.0)),
                          sensor_params=SensorParameters(rim_torque_noise_nm=0.0))
    for _ in range(100):                                   # to 0.2 s: the stroke's peak
        r = sim.step(0.0, 0.0)
    t = sim.truth()
    assert r.rim_torque_l_nm == t.rider_torque_l_nm > 15.0


def test_encoder_readings_follow_the_true_wheel_angle():
    sim = ChairSimulation(short_scenario(), sensor_params=SensorParameters(
        encoder_relative_to_frame=False))
    for _ in range(800):
        r = sim.step(2.0, 2.0)
    counts = 4096 / (2 * math.pi)
    assert r.encoder_count_l == math.floor(sim.state.theta_l_rad * counts) % 65536


@pytest.mark.parametrize("kwargs, name", [
    (dict(dt=0.0), "dt"), (dict(dt=0.05), "dt"), (dict(substeps=0), "substeps"),
    (dict(dt=0.01, substeps=1), "substeps"),
])
def test_bad_simulation_settings_are_named(kwargs, name):
    with pytest.raises(ParameterError) as err:
        ChairSimulation(short_scenario(), **kwargs)
    assert err.value.name == name


def test_non_finite_torque_commands_are_refused():
    sim = ChairSimulation(short_scenario())
    with pytest.raises(ParameterError, match="torque_cmd_r_nm"):
        sim.step(0.0, math.nan)
    assert sim.tick == 0                                   # nothing happened


def test_scenario_validation():
    with pytest.raises(ParameterError, match="duration_s"):
        short_scenario(duration_s=0.0)
    with pytest.raises(ParameterError, match="rider"):
        short_scenario(rider=3)
    with pytest.raises(ParameterError, match="initial_charge"):
        short_scenario(initial_charge=1.5)
