"""The codec and the bus adapter against the kernel's CAN stack and can-utils.

- codec -> python-can socketcan -> candump -L -> cantools (an independent decode of the DBC)
  plus a bit-by-bit CRC written here;
- cansend -> kernel filters -> CanPort -> codec (OK for a correct frame, CRC_ERROR for a bad);
- error frames from cansend -> bus-state events; the error mask keeps bus errors out;
- the simulated nodes answer a SYNC sent by cansend, and candump sees their answers.
"""

from __future__ import annotations

import time

import cantools
import pytest

from hfmcd.bus import BusConfig, CanPort, RxFrame, open_bus
from hfmcd.protocol import (
    Codec, DaemonStatus, ImuSample, MotorHealth, MotorStatus, RimTorque, Side, Sync, TorqueCommand,
)
from hfmcd.sim.nodes import NodeRunner, SimulatedChairNodes
from hfmcd.sim.sources import ConstantSource
from hfmcd.types import AssistMode, BusState, MotorMode, MotorState, RxStatus, SafetyState

from vcan_tools import DBC, DEADLINE_S, VCAN, Candump, cansend, crc8_j1850, e2e_crc

pytestmark = pytest.mark.socketcan

CAN_ERR_FLAG = 0x20000000
ANSWERS = ("IMU_Data", "MotorStatus_L", "MotorStatus_R", "RimTorque_L", "RimTorque_R")


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_file(DBC, strict=True)


def socketcan(**kw: object) -> CanPort:
    return open_bus(BusConfig(interface="socketcan", channel=VCAN), **kw)  # type: ignore[arg-type]


def drain_until(port: CanPort, count: int) -> list[RxFrame]:
    got: list[RxFrame] = []
    end = time.monotonic() + DEADLINE_S
    while len(got) < count and time.monotonic() < end:
        got += port.drain(100, timeout_s=0.2)
    return got


def test_crc_reference() -> None:
    assert crc8_j1850(b"123456789") == 0x4B    # the CRC catalogue's check value for CRC-8/SAE-J1850


def test_codec_frames_read_by_candump_and_decoded_by_cantools(candump: Candump, db) -> None:
    codec = Codec.load()
    # every message once, with the signal values cantools must find (written by hand)
    cases = [
        (Sync(7), {"SYNC_Cycle": 7}),
        (TorqueCommand(Side.L, 12.34, MotorMode.TORQUE), {"TorqueCmd_L_Torque": 12.34, "TorqueCmd_L_Mode": 1}),
        (TorqueCommand(Side.R, -0.5, MotorMode.DAMPING), {"TorqueCmd_R_Torque": -0.5, "TorqueCmd_R_Mode": 2}),
        (MotorStatus(Side.L, 65535, -79.99, 255), {"MotorStatus_L_EncoderCount": 65535,
                                                   "MotorStatus_L_Torque": -79.99, "MotorStatus_L_SyncCycle": 255}),
        (MotorHealth(Side.R, 0x09, MotorState.TIMEOUT_LATCHED, 61.5, 23.87),
         {"MotorHealth_R_FaultBits": 9, "MotorHealth_R_State": 3, "MotorHealth_R_Temperature": 61.5,
          "MotorHealth_R_SupplyVoltage": 23.87}),
        (RimTorque(Side.R, 42.0, 3), {"RimTorque_R_Torque": 42.0, "RimTorque_R_SyncCycle": 3}),
        (ImuSample(0.25, -0.5, 1.0, 9.8, 200), {"IMU_Data_PitchRate": 0.25, "IMU_Data_YawRate": -0.5,
                                                "IMU_Data_AccelX": 1.0, "IMU_Data_AccelZ": 9.8,
                                                "IMU_Data_SyncCycle": 200}),
        (DaemonStatus(SafetyState.DEGRADED, 513, AssistMode.SENSORLESS),
         {"DaemonStatus_State": 2, "DaemonStatus_FaultCode": 513, "DaemonStatus_AssistMode": 2}),
    ]
    with socketcan(node=None) as port:
        for sample, _ in cases:
            assert port.send(codec.encode(sample))
            assert port.send(codec.encode(sample))      # twice: the counter must advance
        frames = candump.frames_until_marker()
    assert len(frames) == 2 * len(cases)
    for k, (sample, want) in enumerate(cases):
        for rep in range(2):
            can_id, data = frames[2 * k + rep]
            msg = db.get_message_by_frame_id(can_id)
            assert len(data) == msg.length
            got = msg.decode(data, decode_choices=False, scaling=True)
            for name, value in want.items():
                # tolerance: half an LSB of the signal's scale
                assert got[name] == pytest.approx(value, abs=msg.get_signal_by_name(name).scale / 2), name
            if f"{msg.name}_CRC" in got:
                assert got[f"{msg.name}_Counter"] == rep
                assert got[f"{msg.name}_CRC"] == e2e_crc(can_id, data)


def build(db, name: str, signals: dict[str, float], *, counter: int, good_crc: bool = True) -> str:
    """A frame for cansend, built with cantools and the CRC of this file (not the codec)."""
    msg = db.get_message_by_name(name)
    data = bytearray(msg.encode({**signals, f"{name}_Counter": counter, f"{name}_CRC": 0}, strict=True))
    data[0] = e2e_crc(msg.frame_id, bytes(data)) ^ (0 if good_crc else 0x01)
    return f"{msg.frame_id:03X}#{data.hex().upper()}"


def test_cansend_frames_decoded_by_the_codec_behind_kernel_filters(db) -> None:
    codec = Codec.load()
    status = {"MotorStatus_L_SyncCycle": 9, "MotorStatus_L_EncoderCount": 1234, "MotorStatus_L_Torque": -3.5}
    with socketcan(codec=codec) as port:           # filters: what HFMCD receives, in the kernel
        t_before = time.monotonic_ns()
        cansend(build(db, "MotorStatus_L", status, counter=0))
        cansend(build(db, "MotorStatus_L", status, counter=1, good_crc=False))
        cansend("123#DEADBEEF")                     # not in the protocol
        cansend(build(db, "TorqueCmd_L", {"TorqueCmd_L_Torque": 5.0, "TorqueCmd_L_Mode": 1}, counter=0))
        cansend(build(db, "RimTorque_L", {"RimTorque_L_Torque": 7.25, "RimTorque_L_SyncCycle": 9}, counter=0))
        got = drain_until(port, 3)
        t_after = time.monotonic_ns()
        decoded = [codec.decode(f.arbitration_id, f.data) for f in got]
        assert [d.status for d in decoded] == [RxStatus.OK, RxStatus.CRC_ERROR, RxStatus.OK]
        assert decoded[0].sample == MotorStatus(Side.L, 1234, -3.5, 9)
        assert decoded[2].sample == RimTorque(Side.L, 7.25, 9)
        # 0x123 and TorqueCmd_L (sent by HFMCD, not received by it) never reached the process:
        # the kernel filtered them (the socket keeps order: they were sent before RimTorque_L,
        # so they would be here by now), and the software filter had nothing to count
        assert port.drain(100) == []
        assert port.stats.rx_filtered == 0 and port.stats.rx_frames == 3
        # kernel receive timestamps, on the monotonic clock
        assert all(t_before <= f.t_ns <= t_after for f in got)
        assert [f.t_ns for f in got] == sorted(f.t_ns for f in got)


def test_error_frames_from_can_utils_become_bus_states() -> None:
    with socketcan(codec=Codec.load()) as port:
        for can_id, data in [
            (CAN_ERR_FLAG | 0x004, "0020000000000000"),   # CAN_ERR_CRTL, TX passive
            (CAN_ERR_FLAG | 0x080, "0000000000000000"),   # CAN_ERR_BUSERROR: not subscribed
            (CAN_ERR_FLAG | 0x040, "0000000000000000"),   # CAN_ERR_BUSOFF
            (CAN_ERR_FLAG | 0x100, "0000000000000000"),   # CAN_ERR_RESTARTED
        ]:
            cansend(f"{can_id:08X}#{data}")
        got = drain_until(port, 3)
        assert all(f.is_error for f in got)
        assert [f.arbitration_id for f in got] == [0x004, 0x040, 0x100]   # the error mask kept 0x080 out
        assert [e.state for e in port.take_events()] == [
            BusState.ERROR_PASSIVE, BusState.BUS_OFF, BusState.ERROR_ACTIVE]
        assert port.bus_state == BusState.ERROR_ACTIVE


def test_simulated_nodes_answer_a_cansend_sync(candump: Candump, db) -> None:
    source = ConstantSource(encoder_count_l=1000, rim_torque_r_nm=-4.0, pitch_rate_rad_s=0.1)
    nodes = SimulatedChairNodes.create(source)
    with socketcan(accept_ids=nodes.rx_ids) as port:
        runner = NodeRunner(port, nodes, poll_period_s=0.01)
        runner.start()
        want = {db.get_message_by_name(n).frame_id for n in ANSWERS}
        try:
            cansend("080#2A")                                   # SYNC, cycle 42
            frames = candump.collect(lambda fs: want <= {i for i, _ in fs})
        finally:
            runner.stop()
    answers = {}
    for can_id, data in frames:
        msg = db.get_message_by_frame_id(can_id)
        if msg.name in ANSWERS:
            answers[msg.name] = msg.decode(data, decode_choices=False)
            assert answers[msg.name][f"{msg.name}_CRC"] == e2e_crc(can_id, data)
    assert sorted(answers) == sorted(ANSWERS)
    assert all(a[f"{n}_SyncCycle"] == 42 for n, a in answers.items())
    assert answers["MotorStatus_L"]["MotorStatus_L_EncoderCount"] == 1000
    assert answers["RimTorque_R"]["RimTorque_R_Torque"] == pytest.approx(-4.0)
