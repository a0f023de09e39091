"""Scenarios, the course, and the ChairSimulation that runs them."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import pytest

from hfmcd.errors import ConfigError, ParameterError
from hfmcd.sim.plant import PitchContact, PlantParameters
from hfmcd.sim.rider import (HandsOff, HelperPush, OneHandStrokes, Overlay, PushStrokes,
                             Sequence, WheelieAction)
from hfmcd.sim.scenario_file import (ScenarioFileError, load_scenario, parse_scenario,
                                     resolve_scenario, shipped_names, shipped_scenario)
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


# --- scenario files ------------------------------------------------------------------------------

def _same(a, b, path: str) -> None:
    """a and b equal field for field, of the same types, down to floats and ints (dataclass
    fields including the derived ones, tuples element by element)."""
    assert type(a) is type(b), (path, type(a), type(b))
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, tuple):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), path
    else:
        assert a == b, (path, a, b)


def test_shipped_files_give_exactly_the_old_python_scenarios():
    from frozen_scenarios import FROZEN

    assert ARM_S == 1.5                  # the frozen copy was written with it
    assert sorted(SCENARIOS) == sorted(FROZEN) == sorted(shipped_names())
    for name, old in FROZEN.items():
        _same(SCENARIOS[name], old, name)
        _same(shipped_scenario(name).scenario, old, name)


def test_shipped_specs_are_the_default_chair_uncommissioned_without_faults():
    # what every existing closed-loop figure ran: the default plant, sensors and daemon
    for name in shipped_names():
        spec = shipped_scenario(name)
        assert spec.plant_params() == PlantParameters()
        assert spec.sensor_params() == SensorParameters()
        assert spec.daemon_changes() == {} and spec.faults == ()


GOOD = """\
duration_s: 60
seed: 1
course:                      # slopes in rad
  - {length_m: 2}
  - {length_m: 40, slope_rad: 0.08, camber_rad: 0.0}
rider: {mass_kg: 120, hands: both, peak_nm: 15, cruise_m_s: 0.9, lean_rad: -0.08, stop_s: 40}
chair: {encoder_counts_per_rev: 256}
commissioned: true
faults:
  - {at_s: 12, node: IMU, kind: gyro_impulse, rate_rad_s: 1.0, duration_s: 0.1}
  - {at_s: 20, node: RIM_L, kind: bias, torque_nm: 40}
  - {at_s: 25, node: MOTOR_R, kind: motor_fault, bits: [overcurrent, encoder], until_s: 26}
  - {at_s: 30, node: RIM_R, kind: counter_jump}
"""


def test_the_example_file_builds_the_chair_rider_and_faults_it_says():
    spec = parse_scenario(GOOD, "good.yaml", default_name="good")
    sc = spec.scenario
    assert sc.name == "good" and sc.duration_s == 60.0 and sc.seed == 1
    assert sc.course.segments == (Segment(2.0), Segment(40.0, along_slope_rad=0.08))
    # the simple form: at rest hands off until ARM_S, then push strokes
    assert sc.rider == PushStrokes(peak_nm=15.0, start_s=ARM_S, stop_s=40.0, lean_rad=-0.08,
                                   cruise_m_s=0.9)
    assert spec.plant_params() == PlantParameters().for_rider(120.0)
    sensors = spec.sensor_params()
    assert sensors.encoder_counts_per_rev == 256
    (imp,) = sensors.gyro_impulses
    assert (imp.start_s, imp.rate_rad_s) == (12.0, 1.0)
    assert imp.start_s + imp.duration_s == pytest.approx(12.1, abs=1e-12)
    bias, motor, jump = spec.node_faults()
    assert (bias.node, bias.at_s, bias.until_s, dict(bias.injection)) == (
        "RIM_L", 20.0, math.inf, {"bias": {"torque_nm": 40.0}})
    assert (motor.motor_fault_bits, motor.until_s) == (0b101, 26.0)
    assert jump.injection == {"counter_jump": 5} and jump.line == 13


def test_commissioned_gives_the_daemon_the_riders_true_model():
    spec = parse_scenario(GOOD, "good.yaml")
    truth = PlantParameters().for_rider(120.0).nominal_chair_model()
    ch = spec.daemon_changes()
    assert ch["chair.encoder_counts_per_rev"] == 256
    for name in ("J_theta", "B_theta", "J_yaw", "B_yaw", "J_phi", "B_phi", "phi0_rad"):
        assert ch[f"chair.{name}"] == getattr(truth, name), name
    # the proposal's nominal values: on the stability side of (5.15), per wheel below the truth
    assert ch["sensorless.J_n"] < truth.J_theta / 2 and ch["sensorless.B_n"] < truth.B_theta / 2
    # and the daemon's parameters take them (every value within its range)
    from hfmcd.params.tunables import TUNABLES
    TUNABLES.defaults().with_changes(ch)
    uncommissioned = parse_scenario(GOOD.replace("commissioned: true", "commissioned: false"))
    assert uncommissioned.daemon_changes() == {"chair.encoder_counts_per_rev": 256}


def test_rich_rider_forms_build_overlays_and_sequences():
    text = """\
duration_s: 30
course: [{length_m: 100}]
rider:
  sequence:
    - {at_s: 0, kind: hands_off}
    - at_s: 5
      patterns:
        - {kind: one_hand, side: left, peak_nm: 9}
        - {kind: helper, force_n: 30}
    - {at_s: 20, kind: wheelie, hold_s: 2}
"""
    rider = parse_scenario(text).scenario.rider
    assert rider == Sequence(((0.0, HandsOff()),
                              (5.0, Overlay((OneHandStrokes(side="left", peak_nm=9.0),
                                             HelperPush(force_n=30.0)))),
                              (20.0, WheelieAction(hold_s=2.0))))


def _problems(text: str) -> list[str]:
    with pytest.raises(ScenarioFileError) as info:
        parse_scenario(text, "scenario.yaml")
    assert isinstance(info.value, ConfigError)           # hfmcd exits 78 on it
    return info.value.problems


BASE = "duration_s: 10\ncourse: [{length_m: 10}]\n"


@pytest.mark.parametrize("text, expected", [
    # the line of the value and the key's path
    (BASE + "rider:\n  hands: both\n  mass_kg: 400\n",
     "scenario.yaml:5: rider.mass_kg: 400 out of range [30, 200] kg"),
    (BASE + "rider: {}\nchair: {encoder_counts_per_rev: 8}\n",
     "scenario.yaml:4: chair.encoder_counts_per_rev: 8 out of range [16, 65535] counts"),
    (BASE + "rider: {}\nwind_m_s: 3\n", "scenario.yaml:4: wind_m_s: unknown key"),
    (BASE + "rider: {cadence_hz: 1}\n", "scenario.yaml:3: rider.cadence_hz: unknown key"),
    (BASE + "rider: {peak_nm: fast}\n", "scenario.yaml:3: rider.peak_nm: 'fast' must be a number"),
    (BASE + "rider: {}\ncommissioned: 1\n", "scenario.yaml:4: commissioned: 1 must be true or false"),
    # the rider class's own range check, reported at its key
    (BASE + "rider:\n  patterns:\n    - kind: push\n      lean_rad: 0.9\n",
     "scenario.yaml:6: rider.patterns[0].lean_rad: 0.9 must be in [-0.5, 0.5] rad"),
    (BASE + "rider: {patterns: [{kind: moonwalk}]}\n",
     "scenario.yaml:3: rider.patterns[0].kind: 'moonwalk' must be one of push, one_hand"),
    ("duration_s: 10\ncourse:\n  - {length_m: 10, slope_rad: 0.5}\nrider: {}\n",
     "scenario.yaml:3: course[0].slope_rad: 0.5 must be in [-0.35, 0.35] rad"),
    ("duration_s: 10\ncourse:\n  - {length_m: 2}\n  - {length_m: 0.1}\n  - {length_m: 3}\nrider: {}\n",
     "scenario.yaml:4: course[1].length_m: 0.1 must be >= transition_m = 0.5 m"),
    ("duration_s: 1e3\ncourse: [{length_m: 10}]\nrider: {}\n",
     "scenario.yaml:1: duration_s: '1e3' must be a number (YAML reads an exponent"),
    (BASE + "rider: {}\nfaults:\n  - {at_s: 1, node: RIM_X, kind: silent}\n",
     "scenario.yaml:5: faults[0].node: 'RIM_X' must be one of MOTOR_L"),
    (BASE + "rider: {}\nfaults:\n  - {at_s: 1, node: RIM_L, kind: bias, pitch_rate_rad_s: 1}\n",
     "scenario.yaml:5: faults[0].pitch_rate_rad_s: unknown key"),
    (BASE + "rider: {}\nfaults:\n  - {at_s: 1, node: RIM_L, kind: gyro_impulse, rate_rad_s: 1, "
     "duration_s: 1}\n", "scenario.yaml:5: faults[0].node: gyro_impulse is a fault of the IMU"),
    (BASE + "rider: {}\nfaults:\n  - {at_s: 5, node: IMU, kind: silent, until_s: 4}\n",
     "scenario.yaml:5: faults[0].until_s: 4.0 must be after at_s = 5.0 s"),
    (BASE + "rider: {}\nfaults:\n  - {at_s: 1, node: IMU, kind: counter_jump, frames: 20}\n",
     "scenario.yaml:5: faults[0].frames: 20 out of range [1, 14] frames"),
    ("duration_s: 10\nrider: {}\n", "scenario.yaml:1: 'course' is required"),
    ("duration_s: [10\n", "scenario.yaml:2: YAML syntax error"),
])
def test_bad_files_name_the_line_and_the_key(text, expected):
    problems = _problems(text)
    assert any(p.startswith(expected) for p in problems), problems


def test_every_problem_of_a_file_is_reported_at_once():
    problems = _problems(BASE + "rider: {mass_kg: 10, peak_nm: x}\nseed: -1\n")
    assert len(problems) == 3, problems


def test_the_fault_tables_match_the_simulated_nodes():
    # written out in scenario_file so that reading a scenario needs no bus side (import layers)
    from hfmcd.protocol.samples import MotorFault
    from hfmcd.sim import nodes
    from hfmcd.sim import scenario_file as sf

    assert sf.NODE_NAMES == nodes.NODE_NAMES
    classes = {"MOTOR_L": nodes.MotorNode, "MOTOR_R": nodes.MotorNode, "RIM_L": nodes.RimNode,
               "RIM_R": nodes.RimNode, "IMU": nodes.ImuNode}
    for name, cls in classes.items():
        assert set(sf.VALUE_FIELDS[name]) == cls.VALUE_FIELDS, name
    assert sf.MOTOR_FAULT_BITS == {f.name.lower(): int(f) for f in MotorFault}


def test_a_file_is_named_after_itself_and_missing_files_are_refused(tmp_path, monkeypatch):
    path = tmp_path / "my-ramp.yaml"
    path.write_text(BASE + "rider: {}\n")
    assert load_scenario(path).name == "my-ramp"
    assert resolve_scenario(str(path)).name == "my-ramp"
    # a shipped name is the shipped scenario, even beside a file of that name
    monkeypatch.chdir(tmp_path)
    (tmp_path / "uphill").write_text(BASE + "rider: {}\n")
    (tmp_path / "mine").write_text(BASE + "rider: {}\n")
    assert resolve_scenario("uphill").scenario is SCENARIOS["uphill"]
    assert resolve_scenario("mine").name == "mine"
    with pytest.raises(ScenarioFileError, match="cannot read"):
        load_scenario(tmp_path / "none.yaml")
    with pytest.raises(ParameterError, match="standstill"):
        resolve_scenario("moon")
