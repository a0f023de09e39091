"""NodeRunner on python-can's virtual bus, and the `hfmcd sim` command."""

from __future__ import annotations

import itertools
import time

import pytest

from hfmcd.bus import BusConfig, open_bus
from hfmcd.cli.main import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK
from hfmcd.cli.main import main as hfmcd
from hfmcd.cli.sim import run_demo
from hfmcd.protocol import Codec, Sync
from hfmcd.sim.nodes import NodeRunner, SimulatedChairNodes
from hfmcd.sim.sources import ConstantSource
from hfmcd.types import MotorState, RxStatus

_channels = itertools.count()
ANSWERS = {"MotorStatus_L", "MotorStatus_R", "RimTorque_L", "RimTorque_R", "IMU_Data"}


def test_runner_thread_answers_sync_in_real_time() -> None:
    """The real-time binding (as `hfmcd sim` runs it on vcan0). The deadline only bounds a
    failing test; nothing here measures time."""
    config = BusConfig(interface="virtual", channel=f"runner-{next(_channels)}")
    codec = Codec.load()
    nodes = SimulatedChairNodes.create(ConstantSource())
    with open_bus(config, codec=codec) as daemon, open_bus(config, accept_ids=nodes.rx_ids) as port:
        runner = NodeRunner(port, nodes)
        runner.start()
        try:
            daemon.send(codec.encode(Sync(42)))
            got: dict[str, RxStatus] = {}
            deadline = time.monotonic() + 5.0
            while set(got) != ANSWERS and time.monotonic() < deadline:
                for rx in daemon.drain(100, timeout_s=0.05):
                    d = codec.decode(rx.arbitration_id, rx.data)
                    if d.name in ANSWERS:
                        assert d.sample.sync_cycle == 42  # type: ignore[union-attr]
                        got[d.name] = d.status
        finally:
            runner.stop()
        assert got == dict.fromkeys(ANSWERS, RxStatus.OK)
        assert runner.send_failures == 0 and runner.sent >= len(ANSWERS)


def test_demo_shows_traffic_and_the_watchdog_latch() -> None:
    r = run_demo(duration_s=0.6, rate_hz=100, faults=["RIM_R:corrupt_crc"])
    assert dict(r.received["RimTorque_R"]) == {"CRC_ERROR": 60}
    assert dict(r.received["MotorStatus_L"]) == {"OK": 60}
    assert r.health_state == {"MOTOR_L": MotorState.TIMEOUT_LATCHED, "MOTOR_R": MotorState.TIMEOUT_LATCHED}
    motor = r.nodes.motor(0)  # type: ignore[union-attr]
    # commands every 10 ms until 0.4 s, the node handled at half periods: trip within 100 ms + 5 ms
    assert 100e6 < motor.latched_at_ns - motor.last_valid_command_ns <= 105e6  # type: ignore[operator]


def test_sim_demo_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert hfmcd(["sim", "--demo", "--duration", "0.5", "--fault", "IMU:babble"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "MotorStatus_L" in out and "TIMEOUT_LATCHED" in out and "babbled" in out


def test_sim_on_a_virtual_channel_runs_for_its_duration(capsys: pytest.CaptureFixture[str]) -> None:
    assert hfmcd(["sim", "--interface", "virtual", "--channel", "cli-x", "--duration", "0.05"]) == EXIT_OK
    assert "MOTOR_L" in capsys.readouterr().out


@pytest.mark.parametrize(("argv", "status", "message"), [
    (["sim", "--scenario", "slope"], EXIT_CONFIG, "uphill"),  # names the valid scenarios
    (["sim", "--demo", "--fault", "RIM_X:silent"], EXIT_CONFIG, "--fault"),
    (["sim", "--demo", "--source", "trace"], EXIT_CONFIG, "--trace"),
    (["sim", "--channel", "hfmcdnosuch0", "--duration", "0.1"], EXIT_FAILURE, "hfmcdnosuch0"),
])
def test_sim_errors(capsys: pytest.CaptureFixture[str], argv: list[str], status: int, message: str) -> None:
    assert hfmcd(argv) == status
    assert message in capsys.readouterr().err
