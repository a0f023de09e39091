"""`hfmcd run --sim FILE.yaml --json`: scenario files through the daemon on the simulated chair.

The CLI is called in-process (``hfmcd.cli.main.main``) and its one JSON object read back.
Most runs are cut short with --duration where the point is the JSON's shape; the standstill
runs whole.
"""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import pytest

from hfmcd.cli.main import EXIT_CONFIG, main
from hfmcd.sim.scenario_file import shipped_names

KEYS = {"scenario", "simulated_s", "transitions", "faults", "peak_speed_m_s", "peak_pitch_rad",
        "tipped", "freewheel_on_slope_s", "distance_m", "final_state"}


def run_json(capsys, *argv: str) -> dict:
    rc = main(["run", "--no-record", "--json", *argv])
    out, err = capsys.readouterr()
    assert rc == 0, err
    return json.loads(out)          # one object and nothing else on stdout


def check_shape(d: dict) -> None:
    assert set(d) == KEYS
    for t in d["transitions"]:
        assert set(t) == {"t_s", "state", "reason", "code"}
        assert isinstance(t["t_s"], float) and t["state"] and t["reason"] and t["code"]
    assert [t["t_s"] for t in d["transitions"]] == sorted(t["t_s"] for t in d["transitions"])
    for k in ("peak_speed_m_s", "peak_pitch_rad", "freewheel_on_slope_s", "distance_m"):
        assert isinstance(d[k], float) and math.isfinite(d[k]), k
    assert isinstance(d["tipped"], bool) and d["final_state"]


@pytest.mark.parametrize("name", shipped_names())
def test_json_of_every_shipped_scenario(capsys, name):
    whole = name == "standstill"
    # cut after the start (the wheelie: after its lift to the balance point, 2.0-2.5 s)
    cut = 2.6 if name == "wheelie" else 2.0
    d = run_json(capsys, "--sim", name, *(() if whole else ("--duration", str(cut))))
    check_shape(d)
    assert d["scenario"] == name and d["faults"] == []
    # every shipped scenario arms at rest on level ground at 1.0 s (safety.startup_s)
    assert d["transitions"][0]["state"] == "ACTIVE" and d["transitions"][0]["t_s"] == 1.0
    # the run is the scenario's (or the cut), then the controlled stop of at most 5 s and
    # the period that sends the last commands (2 ms; 0.01 s allows five)
    end = 20.0 if whole else cut
    assert end <= d["simulated_s"] <= end + 5.0 + 0.01
    # past φ0 counts as tipped, the edge of falling back; the wheelie too stays short of its balance point: the assist is withheld in a wheelie
    # and the tip-over counter-torque acts just before φ0 (docs/safety.md)
    assert not d["tipped"], d["peak_pitch_rad"]
    assert d["freewheel_on_slope_s"] == 0.0
    if whole:
        # seated hands off for 20 s, assisted: the chair stands (seeded run: the assist's
        # response to the sensors' noise moves it 1.7 mm/s at most, 1.6 cm in all); a
        # standing chair's bounds: under 1 cm/s, under 2 cm
        assert d["peak_speed_m_s"] < 0.01 and d["distance_m"] < 0.02
        assert [t["state"] for t in d["transitions"]] == ["ACTIVE", "SAFE_STOP", "STANDBY"]
        assert d["final_state"] == "STANDBY"


FAULTY = """\
name: rim-drop
duration_s: 4
seed: 3
course: [{length_m: 50}]
rider: {hands: none}
faults:
  - {at_s: 2.0, node: RIM_L, kind: silent, duration_s: 0.5}
  - {at_s: 3.0, node: IMU, kind: corrupt_crc}
"""


def test_scheduled_faults_start_at_chair_time_and_their_detection_is_reported(capsys, tmp_path):
    path = tmp_path / "rim-drop.yaml"
    path.write_text(FAULTY)
    d = run_json(capsys, "--sim", str(path))
    check_shape(d)
    silent, crc = d["faults"]
    assert (silent["at_s"], silent["until_s"], silent["node"], silent["kind"]) == (
        2.0, 2.5, "RIM_L", "silent")
    assert (crc["at_s"], crc["until_s"]) == (3.0, None)
    # a node gone quiet is stale on its 3rd missing period (6 ms, docs/safety.md), plus one
    # period (2 ms) between the chair's time and the daemon's tick: not before the fault
    # (it began at chair time 2.0 s, not at start-up) and by 2.008 s
    assert 2.0 < silent["detected_s"] <= 2.008 + 1e-9, d["transitions"]
    assert silent["code"] == "STALE_RIM_L" and "RIM_L" in silent["reason"]
    # the IMU's bad CRCs begin while the chair is stopped (STANDBY until 1 s all clear after
    # the rim came back at 2.5 s): no transition follows, and the report says so
    assert (crc["detected_s"], crc["reason"], crc["code"]) == (None, None, None)
    assert d["final_state"] == "STANDBY"
    # nothing tripped before the first fault
    assert [t["state"] for t in d["transitions"] if t["t_s"] < 2.0] == ["ACTIVE"]


KIND_FILE = """\
duration_s: 3
course: [{length_m: 50}]
rider: {hands: both, peak_nm: 12, cruise_m_s: 0.8}
faults:
  - {at_s: 2.0, node: %s, kind: %s}
"""


@pytest.mark.parametrize("node, kind, code", [
    ("IMU", "wrong_dlc", "STALE_IMU"),                  # default 2 bytes: every frame refused
    ("IMU", "babble", "REJECTED_IMU"),                  # the flood's copies repeat counters
    ("MOTOR_L", "motor_fault, bits: hardware", "MOTOR_L_FAULT"),
    ("MOTOR_R", "stuck", None),                         # valid frames: the daemon cannot tell
])
def test_fault_kinds_reach_the_daemon_at_chair_time(capsys, tmp_path, node, kind, code):
    path = tmp_path / "kind.yaml"
    path.write_text(KIND_FILE % (node, kind))
    (f,) = run_json(capsys, "--sim", str(path))["faults"]
    assert f["code"] == code, f
    if code is None:
        # the end of the run (3.0 s, its controlled stop) is not a detection
        assert f["detected_s"] is None and f["reason"] is None
    else:
        # the 3rd missing period (6 ms) at the latest, never before the fault's chair time
        assert 2.0 < f["detected_s"] <= 2.008 + 1e-9, f


ROLL = """\
duration_s: 9
course:
  - {length_m: 0.6}
  - {length_m: 60, slope_rad: -0.05}
rider:
  patterns:
    - {kind: push, peak_nm: 15, start_s: 1.5, stop_s: 3.5, cruise_m_s: 0.5}
"""


def test_freewheeling_on_a_slope_is_counted_only_with_the_motors_disabled(capsys, tmp_path):
    path = tmp_path / "roll.yaml"
    path.write_text(ROLL)
    off = run_json(capsys, "--sim", str(path), "--mode", "off")
    # assist off: both motors DISABLED throughout; the two strokes roll the chair over the
    # crest (≈ 4.5 s) and down the 1:20 ramp to the end (9 s): 4.53 s measured. Not the
    # level before the crest (rolling from 1.5 s: > 5 s would count it), and all the way
    # down (> 4 s)
    assert 4.0 < off["freewheel_on_slope_s"] < 5.0, off
    on = run_json(capsys, "--sim", str(path))
    # assisted, the motors are in TORQUE the whole way down (the attenuation holds the speed
    # the rider left it at, fig. 4.10), then DAMPING in the controlled stop: held all along,
    # none counts; and it did go down the ramp (the crest is at 0.6 m)
    assert on["freewheel_on_slope_s"] == 0.0 and on["distance_m"] > 2.0, on


def test_a_long_rider_and_commissioned_chair_run(capsys, tmp_path):
    path = tmp_path / "heavy.yaml"
    path.write_text("duration_s: 3\ncourse: [{length_m: 50}]\n"
                    "rider: {mass_kg: 120, hands: both, peak_nm: 15, cruise_m_s: 0.9}\n"
                    "chair: {encoder_counts_per_rev: 256}\ncommissioned: true\n")
    d = run_json(capsys, "--sim", str(path))
    check_shape(d)
    assert d["scenario"] == "heavy" and d["distance_m"] > 0.1


@pytest.mark.parametrize("text, expected", [
    ("duration_s: 10\ncourse: [{length_m: 10}]\nrider:\n  hands: both\n  mass_kg: 400\n",
     ":5: rider.mass_kg: 400 out of range [30, 200] kg"),
    ("duration_s: 10\ncourse: [{length_m: 10}]\nrider: {}\nfaults:\n"
     "  - {at_s: 1, node: IMU, kind: melt}\n", ":5: faults[0].kind: 'melt' must be one of"),
    ("duration_s: 10\ncourse: [{length_m: 10}]\nrider: {}\nwind: 3\n", ":4: wind: unknown key"),
])
def test_a_bad_file_exits_78_naming_the_line_and_the_key(capsys, tmp_path, text, expected):
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    rc = main(["run", "--no-record", "--json", "--sim", str(path)])
    out, err = capsys.readouterr()
    assert rc == EXIT_CONFIG and out == ""
    assert f"{path}{expected}" in err, err


def test_the_chair_and_the_daemon_take_the_files_rider_encoder_and_commissioning(tmp_path):
    from hfmcd.params.tunables import TUNABLES
    from hfmcd.runtime.daemon import DaemonOptions, Session
    from hfmcd.sim.plant import PlantParameters

    path = tmp_path / "heavy.yaml"
    text = ("duration_s: 3\ncourse: [{length_m: 50}]\nrider: {mass_kg: 120, hands: none}\n"
            "chair: {encoder_counts_per_rev: 256}\ncommissioned: true\n")
    path.write_text(text)
    truth = PlantParameters().for_rider(120.0)
    session = Session(DaemonOptions(params=TUNABLES.defaults(), sim_scenario=str(path)))
    try:
        chair, daemon = session.chair.sim, session.config.chair
        assert chair.plant_params == truth
        assert chair.sensor_params.encoder_counts_per_rev == 256 == daemon.encoder_counts_per_rev
        assert daemon.J_theta == truth.J_theta and daemon.phi0_rad == truth.phi0_rad
        assert session.options.etc_params is None       # none given: nothing to change there
    finally:
        session.close()
    path.write_text(text.replace("commissioned: true", "commissioned: false"))
    session = Session(DaemonOptions(params=TUNABLES.defaults(), sim_scenario=str(path)))
    try:
        # uncommissioned: the daemon keeps its defaults (the 70 kg rider's model)
        assert session.config.chair.J_theta == TUNABLES.defaults()["chair.J_theta"] != truth.J_theta
        assert session.config.chair.encoder_counts_per_rev == 256
    finally:
        session.close()


def test_the_schedule_merges_the_faults_of_a_node_and_ends_each_on_time():
    from hfmcd.runtime.simworld import FaultSchedule
    from hfmcd.sim.nodes import NO_FAULTS, SimulatedChairNodes
    from hfmcd.sim.scenario_file import parse_scenario
    from hfmcd.sim.sources import ConstantSource

    spec = parse_scenario("""\
duration_s: 10
course: [{length_m: 50}]
rider: {hands: none}
faults:
  - {at_s: 1, node: RIM_L, kind: bias, torque_nm: 40, until_s: 3}
  - {at_s: 2, node: RIM_L, kind: bias, torque_nm: 5, duration_s: 2}
  - {at_s: 2.5, node: RIM_L, kind: silent, duration_s: 0.1}
  - {at_s: 1, node: MOTOR_R, kind: motor_fault, bits: hardware, until_s: 2}
  - {at_s: 1, node: IMU, kind: babble}
""")
    nodes = SimulatedChairNodes.create(ConstantSource())
    source = SimpleNamespace(fault_bits=[0, 0])         # the plant source's motor fault bits
    schedule = FaultSchedule(spec.node_faults(), nodes, source, bitrate=1_000_000)
    rim = nodes["RIM_L"]

    def at(t):
        schedule.apply(t)
        return rim.faults

    assert at(0.5) == NO_FAULTS and source.fault_bits == [0, 0]
    assert dict(at(1.0).bias) == {"torque_nm": 40.0}
    assert source.fault_bits == [0, 32]                 # MotorFault.HARDWARE on the right
    assert nodes["IMU"].faults.babble_rate_hz == pytest.approx(1e6 / (47 + 64))   # line rate
    assert dict(at(2.0).bias) == {"torque_nm": 45.0}    # both in force: added
    assert source.fault_bits == [0, 0]                  # until_s 2: ended
    f = at(2.55)
    assert f.silent and dict(f.bias) == {"torque_nm": 45.0}
    f = at(2.7)
    assert not f.silent and dict(f.bias) == {"torque_nm": 45.0}    # the others stay
    assert dict(at(3.5).bias) == {"torque_nm": 5.0}
    assert at(4.0) == NO_FAULTS
    assert nodes["IMU"].faults.babble_rate_hz > 0.0     # to the end
