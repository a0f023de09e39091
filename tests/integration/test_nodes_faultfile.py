"""`hfmcd sim --fault-file`: faults switched on and off while the chair runs (a node
dropping out and coming back), on a fake clock."""

from __future__ import annotations

import io
import os

import pytest

from hfmcd.cli.sim import FaultFile
from hfmcd.sim.nodes import NO_FAULTS, SimulatedChairNodes
from hfmcd.sim.sources import ConstantSource


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def write(path, text: str, mtime_ns: int) -> None:
    """Atomically (rename), with a distinct mtime: a fast test can rewrite within the
    filesystem's timestamp granularity, which a real run at 0.1 s never does."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(text)
    os.utime(tmp, ns=(mtime_ns, mtime_ns))
    os.replace(tmp, path)


@pytest.fixture
def setup(tmp_path):
    nodes = SimulatedChairNodes.create(ConstantSource())
    clock = Clock()
    log = io.StringIO()
    ff = FaultFile(tmp_path / "faults", nodes, ["RIM_R:stuck"], 1_000_000, clock=clock, every_s=1.0, log=log)
    return nodes, clock, ff, tmp_path / "faults", log


def test_a_node_drops_out_and_comes_back(setup) -> None:
    nodes, clock, ff, path, log = setup
    assert ff.check() is False                    # no file: nothing beyond --fault (applied by the caller)
    write(path, "MOTOR_L:silent  # dropped out\n\n", 1)
    clock.t = 0.5
    assert ff.check() is False                    # not yet time to look
    assert not nodes["MOTOR_L"].faults.silent
    clock.t = 1.0
    assert ff.check() is True
    assert nodes["MOTOR_L"].faults.silent and nodes["RIM_R"].faults.stuck   # --fault kept
    assert ff.specs == ["MOTOR_L:silent"]
    write(path, "", 2)                            # back
    clock.t = 2.0
    assert ff.check() is True
    assert nodes["MOTOR_L"].faults == NO_FAULTS and nodes["RIM_R"].faults.stuck
    assert ff.changes == 2 and "none" in log.getvalue()


def test_a_bad_file_is_refused_and_the_faults_in_force_stay(setup) -> None:
    nodes, clock, ff, path, log = setup
    write(path, "IMU:silent\n", 1)
    clock.t = 1.0
    assert ff.check()
    write(path, "IMU:silent\nIMU:melted\n", 2)
    clock.t = 2.0
    assert ff.check() is False
    assert ff.errors == 1 and nodes["IMU"].faults.silent and "refused" in log.getvalue()
    path.unlink()                                 # removed: the file's faults end
    clock.t = 3.0
    assert ff.check() is True and nodes["IMU"].faults == NO_FAULTS


def test_an_unchanged_file_is_not_read_again(setup) -> None:
    nodes, clock, ff, path, _ = setup
    write(path, "IMU:corrupt_crc\n", 1)
    clock.t = 1.0
    assert ff.check()
    nodes["IMU"].inject(corrupt_crc=False)        # someone else changed the node meanwhile
    clock.t = 2.0
    assert ff.check() is False and not nodes["IMU"].faults.corrupt_crc
