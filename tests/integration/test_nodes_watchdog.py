"""The simulated motor node's command watchdog, on a fake clock (direct on_frame/poll calls).

Requirement (DESIGN.md section 2, issue 2): fed only by valid torque commands of its own side;
on expiry (default 100 ms) zero torque within 100 ms ± one period, latched TIMEOUT_LATCHED,
cleared only by CLEAR_FAULT. "One period" is the period at which the node is polled and
commands arrive, so every timing tolerance below is exactly one such period.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import pytest

from hfmcd.protocol import (
    Codec, DaemonStatus, Frame, MotorFault, MotorHealth, MotorStatus, Side, Sync, TorqueCommand,
)
from hfmcd.sim.nodes import MotorNode
from hfmcd.sim.sources import ConstantSource
from hfmcd.types import AssistMode, MotorMode, MotorState, RxStatus, SafetyState

MS = 1_000_000
TORQUE_NM = 10.0


class Rig:
    """A motor node, its source and a daemon-side codec that makes its commands."""

    def __init__(self, side: Side = Side.L, period_ns: int = 2 * MS, **motor: object) -> None:
        self.source = ConstantSource()
        self.node = MotorNode(side, Codec.load(), self.source, **motor)  # type: ignore[arg-type]
        self.daemon = Codec.load()
        self.side = side
        self.period_ns = period_ns
        self.t = 0
        self.last_good_ns: int | None = None

    def cmd(self, mode: MotorMode = MotorMode.TORQUE, torque: float = TORQUE_NM, side: Side | None = None) -> Frame:
        return self.daemon.encode(TorqueCommand(self.side if side is None else side, torque, mode))

    def tick(self, frames: Iterable[Frame] = ()) -> list[Frame]:
        out = []
        for f in frames:
            out += self.node.on_frame(self.t, f.arbitration_id, f.data)
        out += self.node.poll(self.t)
        self.t += self.period_ns
        return out

    def command_for(self, duration_ns: int, make: Callable[[], Frame] | None = None) -> None:
        end = self.t + duration_ns
        while self.t < end:
            self.last_good_ns = self.t
            self.tick([(make or self.cmd)()])

    def run_until_zero(self, frames: Callable[[], list[Frame]] = list, limit_ns: int = 1000 * MS) -> int:
        """Tick (with ``frames()`` each period) until the applied torque is zero; its time."""
        end = self.t + limit_ns
        while self.t < end:
            now = self.t
            self.tick(frames())
            if self.source.applied_torque_nm[self.side] == 0.0:
                return now
        raise AssertionError("torque never dropped")


def assert_trip_within_one_period(rig: Rig, t_zero: int, watchdog_ns: int = 100 * MS) -> None:
    assert rig.last_good_ns is not None
    dt = t_zero - rig.last_good_ns
    assert watchdog_ns - rig.period_ns <= dt <= watchdog_ns + rig.period_ns, dt / MS
    assert rig.node.state == MotorState.TIMEOUT_LATCHED
    assert rig.node.torque_nm == 0.0 and rig.node.watchdog_trips == 1


@pytest.mark.parametrize("period_ms", [1, 2, 10])
@pytest.mark.parametrize("watchdog_s", [0.1, 0.05])
def test_commands_stop(period_ms: int, watchdog_s: float) -> None:
    rig = Rig(period_ns=period_ms * MS, watchdog_s=watchdog_s)
    rig.command_for(200 * MS)
    assert rig.source.applied_torque_nm[Side.L] == TORQUE_NM
    assert rig.node.state == MotorState.RUNNING
    assert_trip_within_one_period(rig, rig.run_until_zero(), round(watchdog_s * 1e9))


def test_commands_with_bad_crc_do_not_feed() -> None:
    rig = Rig()
    rig.command_for(200 * MS)

    def corrupted() -> list[Frame]:
        f = rig.cmd()
        return [Frame(f.arbitration_id, bytes([f.data[0] ^ 0x01]) + f.data[1:])]   # CRC is byte 0

    assert_trip_within_one_period(rig, rig.run_until_zero(corrupted))
    assert rig.node.stats.rejected["CRC_ERROR"] >= 49      # one per 2 ms period for ~100 ms


@pytest.mark.parametrize("kind", ["sync", "daemon_status", "other_side", "garbage", "replay", "short"])
def test_other_frames_do_not_feed(kind: str) -> None:
    rig = Rig()
    rig.command_for(100 * MS)
    last = rig.cmd()                       # one more valid command: the one replayed below
    rig.last_good_ns = rig.t
    rig.tick([last])
    status = DaemonStatus(SafetyState.ACTIVE, 0, AssistMode.CONVENTIONAL)
    cycle = iter(range(10**6))

    def garbage() -> list[Frame]:
        # a fresh command with one payload bit flipped: CRC-8 detects every single-bit error
        f = rig.cmd()
        return [Frame(f.arbitration_id, f.data[:2] + bytes([f.data[2] ^ 0x40]) + f.data[3:])]

    make = {
        "sync": lambda: [rig.daemon.encode(Sync(next(cycle) % 256))],
        "daemon_status": lambda: [rig.daemon.encode(status)],
        "other_side": lambda: [rig.cmd(side=Side.R)],                     # TorqueCmd_R
        "garbage": garbage,
        "replay": lambda: [last],          # a hung sender repeating its last frame
        "short": lambda: [Frame(last.arbitration_id, last.data[:3])],
    }[kind]
    assert_trip_within_one_period(rig, rig.run_until_zero(make))


def test_latched_until_clear_fault() -> None:
    rig = Rig()
    rig.command_for(50 * MS)
    rig.run_until_zero()
    # valid commands of every other mode, for a long time: nothing moves it
    for mode in (MotorMode.TORQUE, MotorMode.DAMPING, MotorMode.DISABLED, MotorMode.TORQUE):
        rig.command_for(300 * MS, lambda: rig.cmd(mode))
        assert rig.node.state == MotorState.TIMEOUT_LATCHED
        assert rig.source.applied_torque_nm[Side.L] == 0.0
    rig.tick([rig.cmd(MotorMode.CLEAR_FAULT)])
    assert rig.node.state == MotorState.DISABLED and rig.node.torque_nm == 0.0
    rig.command_for(10 * MS)
    assert rig.node.state == MotorState.RUNNING
    assert rig.source.applied_torque_nm[Side.L] == TORQUE_NM
    assert rig.node.watchdog_trips == 1


def test_late_command_after_a_gap_finds_the_node_latched() -> None:
    # No poll in between: the frame handler itself sees that the deadline passed.
    rig = Rig()
    rig.node.on_frame(0, *rig.cmd())
    rig.node.on_frame(150 * MS, *rig.cmd())
    assert rig.node.state == MotorState.TIMEOUT_LATCHED and rig.node.torque_nm == 0.0


def test_not_armed_before_the_first_command() -> None:
    rig = Rig()
    for _ in range(500):
        rig.tick()
    assert rig.node.state == MotorState.DISABLED and rig.node.watchdog_trips == 0


def test_health_reports_the_latch_at_10_hz() -> None:
    rig = Rig()
    rig.command_for(100 * MS)
    frames = []
    for _ in range(500):                       # 1 s at 2 ms
        frames += rig.tick()
    health = [rig.daemon.decode(*f) for f in frames]
    assert all(d.status == RxStatus.OK and type(d.sample) is MotorHealth for d in health)
    assert len(health) == 10                   # 100 ms period over 1 s
    assert health[-1].sample.state == MotorState.TIMEOUT_LATCHED  # type: ignore[union-attr]


def test_damping_opposes_the_wheel_speed() -> None:
    rig = Rig(damping_nm_s_rad=3.0, hold_nm_rad=0.0)      # the proportional part alone
    rig.source.set(wheel_rate_l_rad_s=2.0)
    rig.tick([rig.cmd(MotorMode.DAMPING)])
    assert rig.node.state == MotorState.DAMPING
    assert rig.source.applied_torque_nm[Side.L] == pytest.approx(-6.0)
    rig.source.set(wheel_rate_l_rad_s=-1.0)
    rig.tick([rig.daemon.encode(Sync(1))])     # the node samples on SYNC
    assert rig.source.applied_torque_nm[Side.L] == pytest.approx(3.0)


def test_status_answers_sync_with_encoder_and_applied_torque() -> None:
    rig = Rig(side=Side.R, max_torque_nm=20.0)
    rig.source.set(encoder_count_r=65536 * 3 + 1234)
    rig.tick([rig.cmd(torque=35.0)])           # clamped to max_torque_nm
    (f,) = rig.tick([rig.daemon.encode(Sync(77))])
    d = rig.daemon.decode(*f)
    assert d.status == RxStatus.OK
    assert d.sample == MotorStatus(Side.R, 1234, 20.0, 77)


def test_source_hardware_fault_latches_until_gone_and_cleared() -> None:
    rig = Rig()
    rig.command_for(10 * MS)
    rig.source.set(motor_fault_bits_l=int(MotorFault.ENCODER))
    rig.tick([rig.daemon.encode(Sync(0))])
    assert rig.node.state == MotorState.FAULT and rig.node.torque_nm == 0.0
    rig.tick([rig.cmd(MotorMode.CLEAR_FAULT)])
    assert rig.node.state == MotorState.FAULT      # the fault is still there
    rig.source.set(motor_fault_bits_l=0)
    rig.tick([rig.cmd(MotorMode.CLEAR_FAULT)])
    assert rig.node.state == MotorState.DISABLED


def test_health_fault_bits_from_thresholds() -> None:
    rig = Rig(overtemp_c=80.0, undervoltage_v=21.0)
    rig.source.set(motor_temp_l_c=85.0, supply_voltage_v=20.0)
    (f,) = rig.tick()
    d = rig.daemon.decode(*f)
    assert d.sample.fault_bits == MotorFault.OVERTEMPERATURE | MotorFault.UNDERVOLTAGE  # type: ignore[union-attr]
    assert d.sample.temperature_c == pytest.approx(85.0)  # type: ignore[union-attr]


def test_damping_holds_the_wheel_where_it_stopped() -> None:
    # the integral of the speed loop (hfmcd.sim.damping): a wheel turned forward since DAMPING
    # began is pushed back, though it turns no more
    rig = Rig(damping_nm_s_rad=0.0, hold_nm_rad=50.0)
    rig.source.set(wheel_rate_l_rad_s=1.0)
    rig.tick([rig.cmd(MotorMode.DAMPING)])
    for k in range(1, 41):                       # 80 ms at 1 rad/s: 0.08 rad turned
        rig.tick([rig.daemon.encode(Sync(k % 256))])
    rig.source.set(wheel_rate_l_rad_s=0.0)
    rig.tick([rig.daemon.encode(Sync(41))])
    # 50 N·m/rad × 0.08 rad; 2.5 %: one period of the integral either way (its first step has dt 0)
    assert rig.source.applied_torque_nm[Side.L] == pytest.approx(-4.0, rel=0.025)


def test_a_watchdog_timeout_damps_instead_of_letting_go() -> None:
    rig = Rig(damping_nm_s_rad=3.0, hold_nm_rad=0.0)
    rig.command_for(50 * MS)
    rig.run_until_zero()                         # the daemon fell silent: the commanded torque goes
    assert rig.node.state == MotorState.TIMEOUT_LATCHED
    rig.source.set(wheel_rate_l_rad_s=2.0)       # and the chair rolls: the node brakes it
    rig.tick([rig.daemon.encode(Sync(1))])
    assert rig.source.applied_torque_nm[Side.L] == pytest.approx(-6.0)
