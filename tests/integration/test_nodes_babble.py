"""A babbling node at full rate does not make the daemon fall behind on the other nodes.

On python-can's virtual bus with a simulated clock (500 Hz, 1 Mbit/s). "Full rate" is the
most frames of the babble's length the bus can carry, back to back without stuff bits
(``line_rate_hz``). A real bus would let a high-priority babbler starve the other nodes
(arbitration); the virtual bus has no arbitration, so every node's answers are there, queued
behind the flood, and the question is only whether the receive path digs them out in time.

The daemon's receive path under test: each period, ``CanPort.drain(rx_budget(bitrate,
period))`` then decode every frame with the codec. Worst case ordering: each period's flood
is queued before that period's SYNC answers.
"""

from __future__ import annotations

import itertools

import pytest

from hfmcd.bus import BusConfig, line_rate_hz, open_bus, rx_budget
from hfmcd.protocol import Codec, Side, Sync, TorqueCommand
from hfmcd.sim.nodes import SimulatedChairNodes
from hfmcd.sim.sources import ConstantSource
from hfmcd.types import MotorMode, RxStatus

BITRATE = 1_000_000
PERIOD_NS = 2_000_000
TICKS = 500                     # one second of a 500 Hz loop
ANSWERS = ("MotorStatus_L", "MotorStatus_R", "RimTorque_L", "RimTorque_R", "IMU_Data")
_channels = itertools.count()


def run(babble: dict, budget: int, ticks: int = TICKS) -> tuple[list[int], dict]:
    """Per tick, how many of this SYNC's answers (other than the babbler's own flood) the
    daemon had decoded OK by the end of the tick; and the daemon port's stats."""
    clock = [0]
    now = lambda: clock[0]  # noqa: E731
    channel = f"babble-{next(_channels)}"
    config = BusConfig(interface="virtual", channel=channel, bitrate=BITRATE, kernel_timestamps=False)
    codec = Codec.load()
    nodes = SimulatedChairNodes.create(ConstantSource(rim_torque_l_nm=1.0))
    nodes["RIM_R"].inject(**babble)
    complete: list[int] = []
    with open_bus(config, codec=codec, clock_ns=now) as daemon, \
            open_bus(config, accept_ids=nodes.rx_ids, clock_ns=now) as node_port:
        for k in range(ticks):
            clock[0] = t = k * PERIOD_NS
            for f in nodes.poll(t):                   # the flood of the last period, first
                node_port.send(f)
            daemon.send(codec.encode(Sync(k % 256)))
            for side in Side:
                daemon.send(codec.encode(TorqueCommand(side, 1.0, MotorMode.TORQUE)))
            for rx in node_port.drain(10 ** 6):
                for f in nodes.on_frame(rx.t_ns, rx.arbitration_id, rx.data):
                    node_port.send(f)
            got = set()
            for rx in daemon.drain(budget):
                d = codec.decode(rx.arbitration_id, rx.data)
                if d.status == RxStatus.OK and d.name in ANSWERS and d.sample.sync_cycle == k % 256:
                    got.add(d.name)
            complete.append(len(got))
        return complete, daemon.stats.as_dict()


@pytest.fixture(scope="module")
def budget() -> int:
    return rx_budget(BITRATE, PERIOD_NS / 1e9)


@pytest.mark.parametrize("babble", [
    # its own identifier (RimTorque_R, 5 bytes), copies of its last frame
    pytest.param({"babble_rate_hz": line_rate_hz(BITRATE, 5)}, id="own-id"),
    # the highest-priority identifier, not in the protocol, empty frames: the densest flood
    pytest.param({"babble_rate_hz": line_rate_hz(BITRATE, 0), "babble_id": 0x000, "babble_data": b""},
                 id="foreign-id-dlc0"),
    # another node's identifier (MotorHealth_L), garbage payload
    pytest.param({"babble_rate_hz": line_rate_hz(BITRATE, 7), "babble_id": 0x300, "babble_data": bytes(7)},
                 id="impersonating"),
])
def test_receiver_keeps_up_with_a_full_rate_babbler(babble: dict, budget: int) -> None:
    complete, stats = run(babble, budget)
    # every tick, all five answers to this tick's SYNC, including the babbler's own answer
    assert complete == [len(ANSWERS)] * TICKS
    assert stats["rx_budget_exhausted"] == 0
    # the flood counts from the first poll (t = 0) to the last (t = (TICKS - 1) periods)
    flood = int(babble["babble_rate_hz"] * (TICKS - 1) * PERIOD_NS / 1e9)
    if babble.get("babble_id") == 0x000:
        # not in the protocol: dropped by the filter (counted here: the virtual bus filters
        # in software; socketcan drops it in the kernel)
        assert stats["rx_filtered"] == flood
    else:
        assert stats["rx_frames"] >= flood


def test_a_budget_below_the_bus_capacity_falls_behind(budget: int) -> None:
    """Control: the same flood with a budget smaller than one period of it. The backlog
    grows and answers arrive late: the test above would have caught a receive path that
    reads too little per period."""
    per_period = line_rate_hz(BITRATE, 0) * PERIOD_NS / 1e9      # ~42.6 frames
    complete, stats = run({"babble_rate_hz": line_rate_hz(BITRATE, 0), "babble_id": 0x000,
                           "babble_data": b""}, budget=int(per_period * 0.9), ticks=100)
    assert complete[-1] < len(ANSWERS)
    assert stats["rx_budget_exhausted"] > 50
