"""SafetyConfig: every parameter range and relation is enforced with a named error."""

from __future__ import annotations

import dataclasses

import pytest

from hfmcd.errors import ParameterError
from hfmcd.safety import SafetyConfig
from hfmcd.safety.config import _RANGES

DEFAULT = SafetyConfig()


def test_defaults_are_valid_and_6_kmh() -> None:
    assert DEFAULT.overspeed_m_s == pytest.approx(6.0 / 3.6, rel=1e-15)   # one division
    assert set(_RANGES) == {f.name for f in dataclasses.fields(SafetyConfig)}


@pytest.mark.parametrize("name", sorted(_RANGES))
def test_each_parameter_outside_its_range_is_refused(name: str) -> None:
    lo, hi, _unit = _RANGES[name]
    for bad in (lo - 1, hi + 1, float("nan")):
        with pytest.raises(ParameterError) as err:
            SafetyConfig(**{name: bad})
        assert err.value.name == name and name in str(err.value)


@pytest.mark.parametrize("name", ["stale_periods", "overrun_stop_count", "overrun_fault_count", "clear_fault_repeat"])
def test_counts_must_be_integers(name: str) -> None:
    with pytest.raises(ParameterError, match=name):
        SafetyConfig(**{name: 3.5})
    with pytest.raises(ParameterError, match=name):
        SafetyConfig(**{name: True})


@pytest.mark.parametrize("changes, name", [
    ({"voltage_critical_v": 23.0}, "voltage_critical_v"),
    ({"temp_high_c": 90.0}, "temp_high_c"),
    ({"overrun_stop_count": 20}, "overrun_stop_count"),
    ({"downhill_speed_m_s": 2.0}, "downhill_speed_m_s"),
    ({"tip_hysteresis_rad": 0.1, "balance_pitch_rad": 0.08}, "tip_hysteresis_rad"),
    ({"voltage_hysteresis_v": 2.5}, "voltage_hysteresis_v"),
    ({"temp_hysteresis_c": 20.0}, "temp_hysteresis_c"),
    ({"motor_lost_s": 0.005}, "motor_lost_s"),
    ({"overspeed_hysteresis_m_s": 0.9, "overspeed_m_s": 0.9}, "overspeed_hysteresis_m_s"),
])
def test_relations_between_parameters(changes: dict, name: str) -> None:
    with pytest.raises(ParameterError) as err:
        SafetyConfig(**changes)
    assert err.value.name == name


def test_ticks_rounds_up_and_is_at_least_one() -> None:
    assert DEFAULT.ticks(1.0) == 500
    assert DEFAULT.ticks(0.1) == 50          # 0.1/0.002 is 50.000000000000004 in floats
    assert DEFAULT.ticks(0.0031) == 2
    assert DEFAULT.ticks(0.0) == 1
