"""The record's JSON encoding: exact floats, the TickInput codec, JSON schemas."""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from typing import NamedTuple

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hfmcd.record.channels import CHANNELS
from hfmcd.record.codec import (
    TICK_INPUT_CODEC,
    decode_json,
    encode_json,
    encode_plain_json,
    jsonable,
    tick_input_from_dict,
    tick_input_to_dict,
)
from hfmcd.types import (
    NODE_COUNT,
    AssistMode,
    BusState,
    MotorState,
    OperatorRequest,
    TickInput,
)

any_float = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True)
ints = st.integers(min_value=-(2**63), max_value=2**64)


def _pair(s):
    return st.tuples(s, s)


tick_inputs = st.builds(
    TickInput,
    tick=st.integers(min_value=0, max_value=2**63),
    encoder_count_l=ints,
    encoder_count_r=ints,
    motor_torque_l_nm=any_float,
    motor_torque_r_nm=any_float,
    rim_torque_l_nm=any_float,
    rim_torque_r_nm=any_float,
    pitch_rate_rad_s=any_float,
    yaw_rate_rad_s=any_float,
    accel_x_m_s2=any_float,
    accel_z_m_s2=any_float,
    valid=st.tuples(*[st.booleans()] * NODE_COUNT),
    rejected=st.tuples(*[st.integers(0, 255)] * NODE_COUNT),
    motor_fault_bits=_pair(st.integers(0, 2**16)),
    motor_state=_pair(st.sampled_from(MotorState)),
    motor_temp_c=_pair(any_float),
    supply_voltage_v=any_float,
    health_valid=_pair(st.booleans()),
    bus_state=st.sampled_from(BusState),
    consecutive_overruns=st.integers(0, 2**31),
    request=st.builds(OperatorRequest, st.sampled_from(AssistMode), st.booleans(), st.booleans()),
)


def _bits(value: object) -> object:
    """Compare floats by their IEEE-754 bits (so -0.0 != 0.0), NaN as a class of its own
    (its payload is documented as not kept), enums by type and value, recursively."""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else struct.pack("<d", value)
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    if dataclasses.is_dataclass(value):
        return (type(value), tuple(_bits(getattr(value, f.name)) for f in dataclasses.fields(value)))
    return (type(value), value)


@settings(max_examples=300, deadline=None)
@given(tick_inputs)
def test_tick_input_round_trips_bit_for_bit_through_json(ti: TickInput) -> None:
    back = tick_input_from_dict(decode_json(encode_json(tick_input_to_dict(ti))))
    assert _bits(back) == _bits(ti)


@settings(max_examples=200, deadline=None)
@given(tick_inputs)
def test_tuple_form_gives_the_same_json_as_the_dict_form(ti: TickInput) -> None:
    # The loop sends to_tuple(); the writer makes JSON from it. It must equal to_dict's.
    via_tuple = encode_plain_json(TICK_INPUT_CODEC.tuple_to_dict(TICK_INPUT_CODEC.to_tuple(ti)))
    assert via_tuple == encode_json(tick_input_to_dict(ti))


@settings(max_examples=100, deadline=None)
@given(tick_inputs)
def test_encoded_tick_input_validates_against_its_schema(ti: TickInput) -> None:
    jsonschema.validate(decode_json(encode_json(tick_input_to_dict(ti))), CHANNELS["/tick"].json_schema)


@settings(max_examples=300, deadline=None)
@given(tick_inputs)
def test_the_generated_decoder_equals_the_generic_walk(ti: TickInput) -> None:
    # from_dict takes a generated straight-line path for the usual `/tick` object (replay's
    # hot path); it must give what the generic walk gives, bit for bit and type for type
    d = decode_json(encode_json(tick_input_to_dict(ti)))
    fast, slow = TICK_INPUT_CODEC._fast_from_dict(d), TICK_INPUT_CODEC._from_dict(d)
    assert _bits(fast) == _bits(slow) == _bits(ti)
    assert [type(getattr(fast, n)) for n in TICK_INPUT_CODEC.names] == \
        [type(getattr(slow, n)) for n in TICK_INPUT_CODEC.names]


def test_the_generated_decoder_refuses_what_it_does_not_know() -> None:
    # every refusal makes from_dict fall back to the walk, which names the fault (below)
    good = tick_input_to_dict(TickInput(tick=1))
    fast = TICK_INPUT_CODEC._fast_from_dict
    for bad in ({**good, "speed": 1.0}, {k: v for k, v in good.items() if k != "tick"},
                {**good, "motor_state": [0]}, {**good, "bus_state": 7}, {**good, "accel_x_m_s2": "fast"}):
        with pytest.raises((KeyError, ValueError, TypeError)):
            fast(bad)


def test_non_finite_floats_are_json_strings_and_the_file_stays_valid_json() -> None:
    data = encode_json({"a": math.nan, "b": math.inf, "c": -math.inf, "d": [math.nan]})
    assert data == b'{"a":"NaN","b":"Infinity","c":"-Infinity","d":["NaN"]}'
    json.loads(data, parse_constant=lambda name: pytest.fail(f"non-standard JSON token {name}"))
    ti = tick_input_from_dict(decode_json(encode_json(tick_input_to_dict(TickInput(tick=1, accel_x_m_s2=-math.inf)))))
    assert ti.accel_x_m_s2 == -math.inf


def test_ints_stay_ints_and_floats_stay_floats() -> None:
    # Replay must feed the core the very types it saw: 24 and 24.0 differ in type.
    back = tick_input_from_dict(decode_json(encode_json(tick_input_to_dict(TickInput(tick=1, supply_voltage_v=24)))))
    assert type(back.supply_voltage_v) is int
    back = tick_input_from_dict(decode_json(encode_json(tick_input_to_dict(TickInput(tick=1, supply_voltage_v=24.0)))))
    assert type(back.supply_voltage_v) is float


def test_from_dict_names_the_bad_field() -> None:
    good = tick_input_to_dict(TickInput(tick=1))
    with pytest.raises(ValueError, match="unknown field"):
        tick_input_from_dict({**good, "speed": 1.0})
    with pytest.raises(ValueError, match=r"TickInput\.bus_state = 7"):
        tick_input_from_dict({**good, "bus_state": 7})
    with pytest.raises(ValueError, match=r"TickInput\.motor_state"):
        tick_input_from_dict({**good, "motor_state": [0]})
    with pytest.raises(ValueError, match=r"TickInput\.accel_x_m_s2 = 'fast'"):
        tick_input_from_dict({**good, "accel_x_m_s2": "fast"})


def test_missing_fields_take_their_defaults() -> None:
    assert tick_input_from_dict({"tick": 5}) == TickInput(tick=5)


class _Pair(NamedTuple):
    left: float
    right: float


@dataclasses.dataclass
class _Out:
    torque: _Pair
    mode: MotorState


def test_jsonable_converts_the_shapes_the_core_may_hand_over() -> None:
    obj = {
        "np": np.float32(0.5),
        "arr": np.array([1.0, 2.0]),
        "nt": _Pair(1.0, -0.0),
        "dc": _Out(_Pair(0.1, 0.2), MotorState.RUNNING),
        "raw": b"\x01\xff",
        7: "int key",
    }
    assert jsonable(obj) == {
        "np": 0.5,
        "arr": [1.0, 2.0],
        "nt": {"left": 1.0, "right": -0.0},
        "dc": {"torque": {"left": 0.1, "right": 0.2}, "mode": 1},
        "raw": "01ff",
        "7": "int key",
    }


def test_jsonable_refuses_what_has_no_json_form() -> None:
    with pytest.raises(TypeError, match="a object has no JSON form"):
        jsonable({"x": object()})
