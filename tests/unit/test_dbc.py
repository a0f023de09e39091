"""dbc/hfmc.dbc: loads cleanly, follows the protocol's rules, round-trips in cantools, and the
codec refuses DBCs that break the rules (with an error naming what is wrong)."""

from __future__ import annotations

import re
import subprocess
import sys
import warnings
from pathlib import Path

import cantools
import pytest

from hfmcd.errors import ProtocolError
from hfmcd.protocol import Codec, MotorFault
from hfmcd.protocol.dbcfile import packaged_dbc_text
from hfmcd.types import AssistMode, MotorMode, MotorState, SafetyState

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "hfmc.dbc"
TEXT = DBC.read_text("utf-8")

PER_PERIOD = {"SYNC", "TorqueCmd_L", "TorqueCmd_R", "MotorStatus_L", "MotorStatus_R",
              "RimTorque_L", "RimTorque_R", "IMU_Data"}
SLOW = {"MotorHealth_L", "MotorHealth_R", "DaemonStatus"}


@pytest.fixture(scope="module")
def db():
    with warnings.catch_warnings():
        warnings.simplefilter("error")   # any cantools warning fails the test
        return cantools.database.load_file(DBC, strict=True)


def test_loads_in_cantools_without_warnings_and_has_every_message(db):
    assert {m.name for m in db.messages} == PER_PERIOD | SLOW


def test_cantools_dump_works():
    out = subprocess.run([sys.executable, "-m", "cantools", "dump", str(DBC)],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for name in PER_PERIOD | SLOW:
        assert f"Name:           {name}" in out.stdout


def test_packaged_copy_is_identical_to_the_checkout():
    # the wheel ships hfmcd/protocol/hfmc.dbc; it must never drift from dbc/hfmc.dbc
    assert packaged_dbc_text() == TEXT


def test_nodes_and_classic_can_frames(db):
    assert {n.name for n in db.nodes} == {"HFMCD", "MOTOR_L", "MOTOR_R", "RIM_L", "RIM_R", "IMU"}
    ids = [m.frame_id for m in db.messages]
    assert len(set(ids)) == len(ids)
    for m in db.messages:
        assert not m.is_extended_frame and 0 <= m.frame_id <= 0x7FF, m.name
        assert 1 <= m.length <= 8 and not m.is_fd, m.name
        assert all(s.byte_order == "little_endian" for s in m.signals), m.name


def test_priority_order(db):
    """SYNC first, then torque commands, then the answers, then health, daemon status last."""
    rank = {"SYNC": 0, "TorqueCmd_L": 1, "TorqueCmd_R": 1, "MotorStatus_L": 2, "MotorStatus_R": 2,
            "RimTorque_L": 2, "RimTorque_R": 2, "IMU_Data": 2, "MotorHealth_L": 3,
            "MotorHealth_R": 3, "DaemonStatus": 4}
    by_id = sorted(db.messages, key=lambda m: m.frame_id)
    assert [rank[m.name] for m in by_id] == sorted(rank[m.name] for m in by_id)


def test_cycle_times(db):
    for m in db.messages:
        assert m.cycle_time == (2 if m.name in PER_PERIOD else 100), m.name


def test_senders(db):
    sender = {m.name: m.senders for m in db.messages}
    assert sender["SYNC"] == sender["DaemonStatus"] == sender["TorqueCmd_L"] == ["HFMCD"]
    assert sender["MotorStatus_R"] == sender["MotorHealth_R"] == ["MOTOR_R"]
    assert sender["RimTorque_L"] == ["RIM_L"] and sender["IMU_Data"] == ["IMU"]


def test_every_safety_relevant_message_has_counter_crc_and_data_id(db):
    for m in db.messages:
        names = {s.name for s in m.signals}
        if m.name == "SYNC":   # carries no command; a stale cycle echo is caught by the answers
            assert not any(n.endswith(("_CRC", "_Counter")) for n in names)
            continue
        crc, ctr = m.get_signal_by_name(f"{m.name}_CRC"), m.get_signal_by_name(f"{m.name}_Counter")
        assert (crc.start, crc.length) == (0, 8), m.name          # CRC in byte 0
        assert (ctr.start, ctr.length) == (8, 4), m.name          # counter: low nibble of byte 1
        assert m.dbc.attributes["E2E_DataID"].value == m.frame_id, m.name


def test_every_message_and_signal_is_commented_and_has_a_range(db):
    for m in db.messages:
        assert m.comment, m.name
        for s in m.signals:
            assert s.comment, s.name
            assert s.minimum is not None and s.maximum is not None, s.name


def test_units(db):
    unit = {s.name: s.unit for m in db.messages for s in m.signals}
    assert unit["TorqueCmd_L_Torque"] == unit["MotorStatus_R_Torque"] == unit["RimTorque_L_Torque"] == "N.m"
    assert unit["IMU_Data_PitchRate"] == unit["IMU_Data_YawRate"] == "rad/s"
    assert unit["IMU_Data_AccelX"] == unit["IMU_Data_AccelZ"] == "m/s^2"
    assert unit["MotorHealth_L_Temperature"] == "degC" and unit["MotorHealth_L_SupplyVoltage"] == "V"


def test_resolutions_and_ranges(db):
    sig = {s.name: s for m in db.messages for s in m.signals}
    for side in "LR":
        t = sig[f"TorqueCmd_{side}_Torque"]
        assert t.scale <= 0.01 and t.minimum <= -40 and t.maximum >= 40
        e = sig[f"MotorStatus_{side}_EncoderCount"]
        assert (e.length, e.is_signed, e.minimum, e.maximum) == (16, False, 0, 65535)
    assert sig["SYNC_Cycle"].length == 8
    assert sig["IMU_Data_PitchRate"].scale <= 0.0005
    assert sig["IMU_Data_AccelX"].scale <= 0.005
    # The observer reads pitch rate and a_x (3.14); yaw rate and a_z are coarser so that
    # the IMU frame fits 8 bytes with CRC, counter and cycle echo (docs/protocol.md).
    assert sig["IMU_Data_AccelZ"].minimum < 0 < 9.8 < 2 * 9.80665 <= sig["IMU_Data_AccelZ"].maximum


@pytest.mark.parametrize("signal, enum", [
    ("TorqueCmd_L_Mode", MotorMode), ("TorqueCmd_R_Mode", MotorMode),
    ("MotorHealth_L_State", MotorState), ("MotorHealth_R_State", MotorState),
    ("DaemonStatus_State", SafetyState), ("DaemonStatus_AssistMode", AssistMode),
])
def test_value_tables_equal_the_enums(db, signal, enum):
    msg = db.get_message_by_name(signal.rsplit("_", 1)[0])
    s = msg.get_signal_by_name(signal)
    assert {int(k): str(v) for k, v in s.choices.items()} == {m.value: m.name for m in enum}
    assert (s.minimum, s.maximum) == (min(enum), max(enum))


def test_fault_bits_match_the_dbc_comment(db):
    comment = db.get_message_by_name("MotorHealth_L").get_signal_by_name("MotorHealth_L_FaultBits").comment
    documented = {int(b): name for b, name in re.findall(r"bit (\d) (\w+)", comment)}
    assert documented == {f.bit_length() - 1: f.name.lower() for f in MotorFault}


@pytest.mark.parametrize("pick", ["minimum", "maximum", "zero"])
def test_every_message_round_trips_in_cantools(db, pick):
    for m in db.messages:
        values = {}
        for s in m.signals:
            v = {"minimum": s.minimum, "maximum": s.maximum}.get(pick, max(s.minimum, min(0, s.maximum)))
            values[s.name] = v
        back = m.decode(m.encode(values), decode_choices=False)
        for name, v in values.items():
            scale = m.get_signal_by_name(name).scale
            # the DBC bounds lie on the raw grid, so they come back to within float rounding
            # of raw * scale (far below half a step)
            assert back[name] == pytest.approx(v, abs=scale * 1e-6), (m.name, name)


# ---------------------------------------------------------------- the codec refuses bad DBCs
def _broken(old: str, new: str) -> str:
    assert old in TEXT, old
    return TEXT.replace(old, new)


@pytest.mark.parametrize("old, new, expect", [
    ("SG_ TorqueCmd_L_Torque : 16|16@1-", "SG_ TorqueCmd_L_Torque : 23|16@0-", "little-endian"),
    ('BA_ "E2E_DataID" BO_ 256 256;\n', "", "E2E_DataID"),
    ('BA_ "GenMsgCycleTime" BO_ 416 2;\n', "", "GenMsgCycleTime"),
    ('VAL_ 256 TorqueCmd_L_Mode 0 "DISABLED" 1 "TORQUE" 2 "DAMPING" 3 "CLEAR_FAULT" ;',
     'VAL_ 256 TorqueCmd_L_Mode 0 "DISABLED" 1 "TORQUE" 2 "DAMPING" 3 "RESET" ;', "MotorMode"),
    ("[-50|50] \"N.m\" MOTOR_L", "[-50.005|50] \"N.m\" MOTOR_L", "multiple of the scale"),
    ("[-50|50] \"N.m\" MOTOR_L", "[-400|400] \"N.m\" MOTOR_L", "outside the 16-bit field"),
    ("TorqueCmd_L_Counter : 8|4@1+ (1,0) [0|15]", "TorqueCmd_L_Counter : 8|3@1+ (1,0) [0|7]", "4-bit"),
    ("RimTorque_L_CRC", "RimTorque_L_Check", "_CRC and _Counter"),
    ("BO_ 1024 DaemonStatus: 5 HFMCD", "BO_ 1024 HostStatus: 5 HFMCD", "DaemonStatus"),
    (" 1024 ", " 2147484672 ", "11-bit"),   # every reference to the frame id, made extended
    (" SG_ IMU_Data_AccelZ", " SG_ IMU_Data_Spare : 0|1@1+ (1,0) [0|1] \"\" HFMCD\n SG_ IMU_Data_AccelZ",
     "Spare"),
])
def test_codec_refuses_a_dbc_breaking_the_rules(old, new, expect):
    with pytest.raises(ProtocolError, match=re.escape(expect)):
        Codec.from_text(_broken(old, new), origin="broken.dbc")


def test_missing_and_unparsable_files_name_the_file(tmp_path):
    with pytest.raises(ProtocolError, match="nope.dbc: cannot read the DBC"):
        Codec.load(tmp_path / "nope.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a DBC\n")
    with pytest.raises(ProtocolError, match="bad.dbc: not a valid DBC"):
        Codec.load(bad)
