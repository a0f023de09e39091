"""Physical-value sources of the simulated nodes."""

from __future__ import annotations

from pathlib import Path

import pytest

from hfmcd.errors import ConfigError, ParameterError
from hfmcd.protocol import Codec, Sync
from hfmcd.sim.nodes import SimulatedChairNodes
from hfmcd.sim.sources import ConstantSource, PhysicalSource, SensorValues, TraceSource

S = 1_000_000_000


def test_sources_satisfy_the_protocol() -> None:
    assert isinstance(ConstantSource(), PhysicalSource)
    assert isinstance(TraceSource([0], [SensorValues()]), PhysicalSource)


def test_constant_source_set_and_torque_sink() -> None:
    src = ConstantSource(rim_torque_l_nm=2.0)
    assert src.sample(0).rim_torque_l_nm == 2.0
    src.set(rim_torque_l_nm=-1.0)
    assert src.sample(5 * S).rim_torque_l_nm == -1.0
    src.apply_torque(1, 3.5)
    assert src.applied_torque_nm == [0.0, 3.5]
    with pytest.raises(ParameterError, match="rim_torque_x"):
        src.set(rim_torque_x=1.0)
    with pytest.raises(ParameterError, match="side"):
        src.apply_torque(2, 1.0)


def test_trace_holds_each_row_until_the_next() -> None:
    tr = TraceSource.from_rows([{"t_s": 0.0, "rim_torque_l_nm": 1.0},
                                {"t_s": 0.5, "rim_torque_l_nm": 2.0, "encoder_count_l": 10},
                                {"t_s": 1.0, "pitch_rate_rad_s": 0.1}])
    at = lambda t_s: tr.sample(round(t_s * S))  # noqa: E731
    assert at(-1.0).rim_torque_l_nm == 1.0          # before the start: the first row
    assert at(0.4999).rim_torque_l_nm == 1.0
    assert at(0.5).rim_torque_l_nm == 2.0 and at(0.5).encoder_count_l == 10
    assert at(7.0).rim_torque_l_nm == 2.0 and at(7.0).pitch_rate_rad_s == 0.1  # carried forward
    looped = TraceSource(tr.times_ns, tr.rows, loop=True)
    assert looped.sample(round(1.25 * S)).rim_torque_l_nm == 1.0


def test_trace_from_csv(tmp_path: Path) -> None:
    p = tmp_path / "trace.csv"
    p.write_text("t_s,rim_torque_l_nm,encoder_count_r\n0,1.5,100\n0.01,,200\n")
    tr = TraceSource.from_csv(p)
    assert [(r.rim_torque_l_nm, r.encoder_count_r) for r in tr.rows] == [(1.5, 100), (1.5, 200)]
    assert tr.times_ns == [0, 10_000_000]


@pytest.mark.parametrize(("text", "message"), [
    ("t_s,rim_torque\n0,1\n", "unknown column"),
    ("t_s,rim_torque_l_nm\n0,abc\n", "row 1, rim_torque_l_nm"),
    ("t_s,encoder_count_l\n0,1.5\n", "not an integer"),
    ("t_s,rim_torque_l_nm\n0,nan\n", "not finite"),
    ("rim_torque_l_nm\n1\n", "no t_s"),
    ("t_s\n", "no rows"),
])
def test_bad_trace_files_name_the_problem(tmp_path: Path, text: str, message: str) -> None:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(ConfigError, match=message):
        TraceSource.from_csv(p)


def test_trace_times_must_not_decrease() -> None:
    with pytest.raises(ParameterError, match="trace times"):
        TraceSource([0, 2, 1], [SensorValues()] * 3)
    with pytest.raises(ConfigError, match="cannot read"):
        TraceSource.from_csv("/nonexistent/trace.csv")


def test_nodes_report_the_trace() -> None:
    tr = TraceSource.from_rows([{"t_s": 0.0, "yaw_rate_rad_s": 0.0}, {"t_s": 0.01, "yaw_rate_rad_s": 0.5}])
    nodes = SimulatedChairNodes.create(tr, names=("IMU",))
    daemon = Codec.load()
    got = []
    for k, t_ns in enumerate((0, 5_000_000, 10_000_000)):
        (f,) = nodes.on_frame(t_ns, *daemon.encode(Sync(k)))
        got.append(daemon.decode(*f).sample.yaw_rate_rad_s)  # type: ignore[union-attr]
    assert got == [0.0, 0.0, 0.5]
