"""Each fault injection does what it says, as the daemon's codec sees it (RxStatus)."""

from __future__ import annotations

import statistics

import pytest

from hfmcd.bus import line_rate_hz
from hfmcd.errors import ParameterError
from hfmcd.protocol import Codec, Decoded, Side, Sync, TorqueCommand
from hfmcd.sim.nodes import NODE_NAMES, FaultInjection, SimulatedChairNodes
from hfmcd.sim.sources import ConstantSource
from hfmcd.types import MotorMode, MotorState, RxStatus

MS = 1_000_000
ANSWER = {"MOTOR_L": "MotorStatus_L", "MOTOR_R": "MotorStatus_R", "RIM_L": "RimTorque_L",
          "RIM_R": "RimTorque_R", "IMU": "IMU_Data"}


class Chair:
    def __init__(self, seed: int = 0, names: tuple[str, ...] = NODE_NAMES, **values: float) -> None:
        self.source = ConstantSource(**values)
        self.nodes = SimulatedChairNodes.create(self.source, seed=seed, names=names)
        self.daemon = Codec.load()
        self.cycle = 0

    def sync(self) -> dict[str, list[Decoded]]:
        """One SYNC at the next 2 ms tick; the daemon's decode of every answer, by message."""
        t = self.cycle * 2 * MS
        out: dict[str, list[Decoded]] = {}
        for f in self.nodes.on_frame(t, *self.daemon.encode(Sync(self.cycle % 256))):
            d = self.daemon.decode(*f)
            out.setdefault(d.name or hex(f.arbitration_id), []).append(d)
        self.cycle += 1
        return out

    def statuses(self, node: str, n: int) -> list[RxStatus]:
        return [self.sync()[ANSWER[node]][0].status for _ in range(n)]


@pytest.fixture(scope="module")
def chair() -> Chair:
    return Chair()


@pytest.fixture
def fresh() -> Chair:
    return Chair(rim_torque_l_nm=3.0, rim_torque_r_nm=-2.0, pitch_rate_rad_s=0.2)


def test_healthy_nodes_answer_every_sync_with_its_cycle(fresh: Chair) -> None:
    for _ in range(20):
        answers = fresh.sync()
        assert sorted(answers) == sorted(ANSWER.values())
        for (d,) in answers.values():
            assert d.status == RxStatus.OK
            assert d.sample.sync_cycle == (fresh.cycle - 1) % 256  # type: ignore[union-attr]


@pytest.mark.parametrize("node", NODE_NAMES)
@pytest.mark.parametrize(("fault", "status"), [
    ({"corrupt_crc": True}, RxStatus.CRC_ERROR),
    ({"wrong_dlc": 2}, RxStatus.WRONG_LENGTH),
])
def test_frame_faults_give_their_status(fresh: Chair, node: str, fault: dict, status: RxStatus) -> None:
    fresh.nodes[node].inject(**fault)
    for _ in range(5):
        answers = fresh.sync()
        for name, (d,) in answers.items():
            assert d.status == (status if name == ANSWER[node] else RxStatus.OK), name


@pytest.mark.parametrize("node", NODE_NAMES)
def test_frozen_counter_is_repeated(fresh: Chair, node: str) -> None:
    assert fresh.statuses(node, 3) == [RxStatus.OK] * 3
    fresh.nodes[node].inject(freeze_counter=True)
    assert fresh.statuses(node, 4) == [RxStatus.REPEATED] * 4
    fresh.nodes[node].inject(freeze_counter=False)
    assert fresh.statuses(node, 2) == [RxStatus.OK] * 2


def test_counter_jump_costs_one_frame(fresh: Chair) -> None:
    # codec: a jump beyond MaxDelta (2) is WRONG_SEQUENCE once; the next frame that advances
    # 1..MaxDelta from it is accepted (hfmcd/protocol/codec.py, resynchronisation).
    assert fresh.statuses("RIM_L", 2) == [RxStatus.OK] * 2
    fresh.nodes["RIM_L"].inject(counter_jump=5)
    assert fresh.statuses("RIM_L", 4) == [RxStatus.WRONG_SEQUENCE, RxStatus.OK, RxStatus.OK, RxStatus.OK]


def test_small_counter_jump_within_max_delta_is_accepted(fresh: Chair) -> None:
    fresh.statuses("IMU", 2)
    fresh.nodes["IMU"].inject(counter_jump=1)       # one frame "lost": delta 2 <= MaxDelta
    assert fresh.statuses("IMU", 2) == [RxStatus.OK] * 2


def test_silent_node_sends_nothing_but_still_runs_its_watchdog(fresh: Chair) -> None:
    motor = fresh.nodes.motor(Side.L)
    motor.on_frame(0, *fresh.daemon.encode(TorqueCommand(Side.L, 5.0, MotorMode.TORQUE)))
    motor.inject(silent=True)
    answers = fresh.sync()
    assert "MotorStatus_L" not in answers and len(answers) == 4
    ids = {f.arbitration_id for f in fresh.nodes.poll(150 * MS)}
    assert fresh.daemon.message_id("MotorHealth_L") not in ids
    assert fresh.daemon.message_id("MotorHealth_R") in ids
    assert motor.state == MotorState.TIMEOUT_LATCHED and motor.stats.silenced >= 1


def test_stuck_values_freeze_but_stay_valid(fresh: Chair) -> None:
    fresh.nodes["RIM_L"].inject(stuck=True)
    fresh.sync()
    fresh.source.set(rim_torque_l_nm=9.0, rim_torque_r_nm=9.0)
    answers = fresh.sync()
    (left,), (right,) = answers["RimTorque_L"], answers["RimTorque_R"]
    assert left.status == RxStatus.OK and left.sample.torque_nm == pytest.approx(3.0)  # type: ignore[union-attr]
    assert right.sample.torque_nm == pytest.approx(9.0)  # type: ignore[union-attr]
    fresh.nodes["RIM_L"].inject(stuck=False)
    assert fresh.sync()["RimTorque_L"][0].sample.torque_nm == pytest.approx(9.0)  # type: ignore[union-attr]


def test_bias_shifts_the_named_field(fresh: Chair) -> None:
    fresh.nodes["RIM_L"].inject(bias={"torque_nm": 1.5})
    fresh.nodes["IMU"].inject(bias={"pitch_rate_rad_s": -0.05})
    answers = fresh.sync()
    # tolerance: half an LSB of the signal (0.01 N·m, 0.0005 rad/s scale in the DBC)
    assert answers["RimTorque_L"][0].sample.torque_nm == pytest.approx(4.5, abs=0.005)  # type: ignore[union-attr]
    assert answers["IMU_Data"][0].sample.pitch_rate_rad_s == pytest.approx(0.15, abs=0.00025)  # type: ignore[union-attr]
    assert answers["RimTorque_R"][0].sample.torque_nm == pytest.approx(-2.0, abs=0.005)  # type: ignore[union-attr]


def test_noise_has_the_asked_deviation_and_is_seeded() -> None:
    n, std = 2000, 0.5

    def run(seed: int) -> list[float]:
        c = Chair(seed=seed, names=("RIM_L",), rim_torque_l_nm=3.0)
        c.nodes["RIM_L"].inject(noise_std={"torque_nm": std})
        return [c.sync()["RimTorque_L"][0].sample.torque_nm for _ in range(n)]  # type: ignore[union-attr]

    a = run(1)
    # sample std of n normal draws has relative standard error 1/sqrt(2n) = 1.6 %: 10 % is > 6 sigma;
    # the mean's standard error is std/sqrt(n) = 0.011 N·m: 0.06 is > 5 sigma. Quantisation
    # (0.01 N·m, variance 0.01²/12) is negligible against 0.5².
    assert statistics.stdev(a) == pytest.approx(std, rel=0.10)
    assert statistics.fmean(a) == pytest.approx(3.0, abs=0.06)
    assert run(1)[:50] == a[:50]
    assert run(2)[:50] != a[:50]


def test_out_of_range_values_saturate_at_the_dbc_limit(fresh: Chair) -> None:
    fresh.source.set(rim_torque_l_nm=150.0, pitch_rate_rad_s=-5.0)
    answers = fresh.sync()
    assert answers["RimTorque_L"][0].sample.torque_nm == pytest.approx(100.0)  # type: ignore[union-attr]
    assert answers["IMU_Data"][0].sample.pitch_rate_rad_s == pytest.approx(-2.048)  # type: ignore[union-attr]


def test_babbling_floods_at_its_rate(fresh: Chair) -> None:
    rim = fresh.nodes["RIM_R"]
    fresh.sync()
    rate = line_rate_hz(1_000_000, 5)            # RimTorque_R is 5 bytes
    rim.inject(babble_rate_hz=rate)
    assert rim.poll(0) == []                      # the flood starts counting here
    flood = rim.poll(10 * MS)
    assert len(flood) == int(rate * 0.010)
    own = fresh.daemon.message_id("RimTorque_R")
    assert {f.arbitration_id for f in flood} == {own}
    # copies of its last frame: the receiver sees them as repeated counters
    assert {fresh.daemon.decode(*f).status for f in flood} == {RxStatus.REPEATED}
    rim.inject(babble_rate_hz=line_rate_hz(1_000_000, 0), babble_id=0x001, babble_data=b"")
    rim.poll(20 * MS)
    flood = rim.poll(30 * MS)
    assert {(f.arbitration_id, f.data) for f in flood} == {(0x001, b"")}
    assert len(flood) == int(line_rate_hz(1_000_000, 0) * 0.010)


def test_bad_fault_settings_name_the_parameter(chair: Chair) -> None:
    with pytest.raises(ParameterError, match="bias"):
        chair.nodes["RIM_L"].inject(bias={"pitch_rate_rad_s": 1.0})
    with pytest.raises(ParameterError, match="counter_jump"):
        FaultInjection(counter_jump=20)
    with pytest.raises(ParameterError, match="noise_std"):
        FaultInjection(noise_std={"torque_nm": -1.0})
    with pytest.raises(ParameterError, match="babble_id"):
        FaultInjection(babble_id=0x800)
