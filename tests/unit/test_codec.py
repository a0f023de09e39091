"""The codec: round trips, agreement with cantools (property tests), range and type errors,
unknown identifiers, node filters, the packaged DBC."""

from __future__ import annotations

import dataclasses
import hashlib
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hfmcd.errors import ProtocolError
from hfmcd.protocol import (
    Codec, DaemonStatus, Frame, ImuSample, MotorHealth, MotorStatus, RimTorque, RxStatus, Side,
    Sync, TorqueCommand,
)
from hfmcd.protocol.check import differences, edge_payloads, with_crc
from hfmcd.protocol.samples import BINDINGS
from hfmcd.types import AssistMode, MotorMode, MotorState, SafetyState

DBC = Path(__file__).resolve().parents[2] / "dbc" / "hfmc.dbc"
CODEC = Codec.load(DBC)
DB = CODEC.database
NAMES = CODEC.message_names

SAMPLES = [
    Sync(200),
    TorqueCommand(Side.L, 12.34, MotorMode.TORQUE),
    TorqueCommand(Side.R, -40.0, MotorMode.DAMPING),
    MotorStatus(Side.L, 65535, -3.21, 7),
    MotorStatus(Side.R, 0, 79.99, 255),
    MotorHealth(Side.L, 0b100001, MotorState.TIMEOUT_LATCHED, 55.5, 24.3),
    MotorHealth(Side.R, 0, MotorState.RUNNING, -40.0, 60.0),
    RimTorque(Side.L, 1.5, 0),
    RimTorque(Side.R, -100.0, 17),
    ImuSample(0.1, -0.2, 1.23, 9.8, 17),
    DaemonStatus(SafetyState.ESTOP, 65535, AssistMode.ONE_HAND),
]


def _signals(codec: Codec, name: str, sample: object) -> dict[str, object]:
    return {signal: getattr(sample, field) for field, signal in codec.fields_of(name)}


@pytest.mark.parametrize("sample", SAMPLES, ids=lambda s: type(s).__name__)
def test_round_trip_through_codec_and_cantools(sample):
    codec = Codec.load(DBC)
    frame = codec.encode(sample, counter=9)
    name = codec.message_name(frame.arbitration_id)
    assert isinstance(frame, Frame) and type(frame.data) is bytes
    # codec -> codec: every value above lies on the DBC's raw grid, so it comes back exactly
    got = codec.decode(*frame)
    assert got == (RxStatus.OK, sample, name, "")
    # codec -> cantools: the same values (choices as numbers), the same counter
    theirs = DB.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
    for signal, value in _signals(codec, name, sample).items():
        assert theirs[signal] == value, signal
    if codec.layout(name).protected:
        assert theirs[f"{name}_Counter"] == 9
    # cantools -> the same bytes, CRC included
    assert bytes(DB.encode_message(frame.arbitration_id, theirs)) == frame.data


def test_decoded_samples_are_true_frozen_dataclasses():
    frame = CODEC.encode(SAMPLES[1], counter=0)
    sample = CODEC.decode_unchecked(*frame)
    assert type(sample) is TorqueCommand and sample == SAMPLES[1]
    assert hash(sample) == hash(SAMPLES[1]) and repr(sample) == repr(SAMPLES[1])
    assert type(sample.side) is Side and type(sample.mode) is MotorMode
    with pytest.raises(dataclasses.FrozenInstanceError):
        sample.torque_nm = 0.0  # type: ignore[misc]
    assert not hasattr(sample, "__dict__")


@pytest.mark.parametrize("name", NAMES)
def test_agrees_with_cantools_at_the_range_edges(name):
    for data in edge_payloads(CODEC.layout(name)):
        assert differences(CODEC, name, data) == []


def test_differences_detects_a_disagreement():
    # the comparison used by the property tests must be able to fail: feed it a payload
    # whose torque is out of range, and a codec whose sample would be wrong
    lay = CODEC.layout("TorqueCmd_L")
    raws = [0, 0, 1, lay.signals[lay.signal_index("TorqueCmd_L_Torque")].raw_max + 1]
    data = with_crc(lay, lay.pack_raw(raws))
    assert differences(CODEC, "TorqueCmd_L", data) == []   # both call it out of range

    class Liar:
        database = DB

        def layout(self, name):
            return CODEC.layout(name)

        def fields_of(self, name):
            return CODEC.fields_of(name)

        def decode_unchecked(self, frame_id, data):
            return dataclasses.replace(CODEC.decode_unchecked(frame_id, data), torque_nm=1.0)

    ok = with_crc(lay, lay.pack_raw([0, 0, 1, 250]))
    assert differences(Liar(), "TorqueCmd_L", ok) == [
        f"TorqueCmd_L.TorqueCmd_L_Torque {ok.hex()}: codec 1.0 != cantools 2.5"]


@st.composite
def payloads(draw):
    name = draw(st.sampled_from(NAMES))
    data = draw(st.binary(min_size=CODEC.layout(name).length, max_size=CODEC.layout(name).length))
    return name, data


@settings(max_examples=600, deadline=None)
@given(payloads())
def test_property_compiled_decode_equals_cantools_on_random_payloads(case):
    """Random payload bytes (CRC fixed up, so the value checks are reached): the compiled
    raw unpack equals cantools' raw decode; the codec's sample equals cantools' scaled
    decode exactly — no tolerance, because the codec evaluates cantools' own expression
    raw * scale + offset on the same operands — or, exactly when some raw value lies
    outside its DBC range, the codec rejects the frame."""
    name, data = case
    assert differences(CODEC, name, with_crc(CODEC.layout(name), data)) == []


@settings(max_examples=600, deadline=None)
@given(payloads())
def test_property_hot_path_equals_unchecked_decode(case):
    """The E2E receive path delivers the same sample as the tool path, or rejects with the
    same reason (receive state reset each time: the first frame's counter is accepted)."""
    name, data = case
    codec = CODEC
    codec.reset_rx()
    frame_id = codec.message_id(name)
    data = with_crc(codec.layout(name), data)
    got = codec.decode(frame_id, data)
    try:
        want = codec.decode_unchecked(frame_id, data, check_crc=True)
    except ProtocolError as exc:
        assert got.status == RxStatus.OUT_OF_RANGE and got.detail == str(exc) and got.sample is None
    else:
        assert got == (RxStatus.OK, want, name, "")


def _in_range(sig) -> st.SearchStrategy:
    if sig.choices:
        return st.sampled_from(sorted(sig.choices))
    if sig.identity:
        return st.integers(sig.raw_min, sig.raw_max)
    return st.floats(sig.minimum, sig.maximum, allow_nan=False)


@st.composite
def values(draw):
    name = draw(st.sampled_from(NAMES))
    lay = CODEC.layout(name)
    e2e = (f"{name}_CRC", f"{name}_Counter")
    return name, {s.name: draw(_in_range(s)) for s in lay.signals if s.name not in e2e}, \
        draw(st.integers(0, 15))


def _binding(name: str):
    return next(b for b in BINDINGS if name in (b.message, f"{b.message}_L", f"{b.message}_R"))


@settings(max_examples=600, deadline=None)
@given(values())
def test_property_encode_equals_cantools_on_random_values(case):
    """Random in-range values (floats anywhere in the range, not only on the grid): the
    codec's frame equals cantools' encode_message of the same values with the same counter
    and the CRC cantools is given — the codec rounds with cantools' expression."""
    name, vals, counter = case
    binding = _binding(name)
    kwargs = {"side": Side[name[-1]]} if binding.sided else {}
    for f in binding.fields:
        v = vals[f"{name}_{f.suffix}"]
        kwargs[f.field] = f.enum(v) if f.enum else v
    frame = CODEC.encode(binding.sample_type(**kwargs), counter=counter)   # explicit counter
    lay = CODEC.layout(name)
    theirs = dict(vals)
    if lay.protected:
        theirs[f"{name}_Counter"] = counter
        theirs[f"{name}_CRC"] = frame.data[lay.crc_byte]   # the CRC itself is test_e2e's job
    assert bytes(DB.encode_message(lay.frame_id, theirs)) == frame.data


@pytest.mark.parametrize("sample, signal", [
    (TorqueCommand(Side.L, 50.01, MotorMode.TORQUE), "TorqueCmd_L_Torque"),
    (TorqueCommand(Side.R, -math.inf, MotorMode.TORQUE), "TorqueCmd_R_Torque"),
    (TorqueCommand(Side.L, math.nan, MotorMode.TORQUE), "TorqueCmd_L_Torque"),
    (TorqueCommand(Side.L, 1.0, 7), "TorqueCmd_L_Mode"),  # type: ignore[arg-type]
    (MotorStatus(Side.L, 65536, 0.0, 0), "MotorStatus_L_EncoderCount"),
    (MotorStatus(Side.R, 0, 0.0, -1), "MotorStatus_R_SyncCycle"),
    (MotorHealth(Side.L, 0, MotorState.RUNNING, 25.0, 60.5), "MotorHealth_L_SupplyVoltage"),
    (ImuSample(2.1, 0.0, 0.0, 9.8, 0), "IMU_Data_PitchRate"),
    (ImuSample(0.0, 0.0, 0.0, 20.1, 0), "IMU_Data_AccelZ"),
    (Sync(256), "SYNC_Cycle"),
])
def test_encode_out_of_range_names_signal_value_and_range(sample, signal):
    codec = Codec.load(DBC)
    with pytest.raises(ProtocolError, match=signal) as exc:
        codec.encode(sample)
    sig = next(s for lay in codec.layouts for s in lay.signals if s.name == signal)
    text = str(exc.value)
    assert "out of range" in text
    assert (str(sig.minimum) in text and str(sig.maximum) in text) or "one of" in text


def test_encode_rejects_wrong_types_and_foreign_objects():
    with pytest.raises(ProtocolError, match="TorqueCmd_L"):
        CODEC.encode(TorqueCommand(Side.L, None, MotorMode.TORQUE))  # type: ignore[arg-type]
    with pytest.raises(ProtocolError, match="TorqueCmd_L_Mode"):
        CODEC.encode(TorqueCommand(Side.L, 1.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(ProtocolError, match="side"):
        CODEC.encode(TorqueCommand(2, 1.0, MotorMode.TORQUE))  # type: ignore[arg-type]
    with pytest.raises(ProtocolError, match="not a sample"):
        CODEC.encode(object())
    with pytest.raises(ProtocolError, match="counter"):
        CODEC.encode(SAMPLES[1], counter=16)


def test_tx_counter_advances_per_message_and_explicit_counter_leaves_it():
    codec = Codec.load(DBC)

    def counter(frame):
        return DB.decode_message(*frame)[f"{codec.message_name(frame.arbitration_id)}_Counter"]

    left = TorqueCommand(Side.L, 1.0, MotorMode.TORQUE)
    right = TorqueCommand(Side.R, 1.0, MotorMode.TORQUE)
    assert [counter(codec.encode(left)) for _ in range(3)] == [0, 1, 2]
    assert counter(codec.encode(right)) == 0                        # own counter per message
    assert counter(codec.encode(left, counter=11)) == 11
    assert [counter(codec.encode(left)) for _ in range(14)] == [*range(3, 16), 0]  # wraps
    with pytest.raises(ProtocolError):
        codec.encode(TorqueCommand(Side.L, 99.0, MotorMode.TORQUE))
    assert counter(codec.encode(left)) == 1                         # a failed encode used none


def test_unknown_identifiers_are_ignored_and_counted():
    codec = Codec.load(DBC)
    assert codec.decode(0x7FF, b"\x01") == (RxStatus.UNKNOWN_ID, None, None,
                                            "unknown identifier 0x7FF ignored")
    codec.decode(0x7FF, b"")
    codec.decode(0x123, bytes(8))
    assert codec.counters.unknown_ids == {0x7FF: 2, 0x123: 1}
    assert codec.counters.total(RxStatus.UNKNOWN_ID) == 3
    assert codec.rx_stats() == {"UNKNOWN_ID": {"0x123": 1, "0x7FF": 2}}


@pytest.mark.parametrize("name", NAMES)
def test_wrong_length_is_rejected_with_its_reason(name):
    codec = Codec.load(DBC)
    n = codec.layout(name).length
    for bad in (b"", bytes(n - 1), bytes(n + 1)):
        got = codec.decode(codec.message_id(name), bad)
        assert got.status == RxStatus.WRONG_LENGTH and got.sample is None and got.name == name
        assert got.detail == f"{name}: {len(bad)} data bytes, the DBC says {n}"
        with pytest.raises(ProtocolError, match="data bytes"):
            codec.decode_unchecked(codec.message_id(name), bad)
    assert codec.counters.count(name, RxStatus.WRONG_LENGTH) == 3


def test_out_of_range_value_is_rejected_with_its_reason():
    codec = Codec.load(DBC)
    lay = codec.layout("MotorHealth_L")
    raws = [0] * len(lay.signals)
    raws[lay.signal_index("MotorHealth_L_SupplyVoltage")] = 6001      # 60.01 V > 60 V
    got = codec.decode(lay.frame_id, with_crc(lay, lay.pack_raw(raws)))
    assert got.status == RxStatus.OUT_OF_RANGE and got.sample is None
    assert got.detail == "MotorHealth_L: MotorHealth_L_SupplyVoltage = 60.01 out of range [0, 60] V (raw 6001)"
    raws[lay.signal_index("MotorHealth_L_SupplyVoltage")] = 2400
    raws[lay.signal_index("MotorHealth_L_State")] = 9                 # no such MotorState
    got = codec.decode(lay.frame_id, with_crc(lay, lay.pack_raw(raws)))
    assert got.status == RxStatus.OUT_OF_RANGE and "MotorHealth_L_State = 9" in got.detail
    assert codec.counters.count("MotorHealth_L", RxStatus.OUT_OF_RANGE) == 2


@settings(max_examples=1000, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(max_size=9))
def test_property_decode_never_raises_on_bad_bytes(frame_id, data):
    got = CODEC.decode(frame_id, data)
    assert isinstance(got.status, RxStatus)
    assert (got.sample is None) == (got.status != RxStatus.OK)
    assert got.status == RxStatus.OK or got.detail


def test_decode_accepts_bytearray_and_memoryview():
    frame = CODEC.encode(SAMPLES[3], counter=1)
    for data in (bytearray(frame.data), memoryview(frame.data)):
        assert Codec.load(DBC).decode(frame.arbitration_id, data).sample == SAMPLES[3]


def test_decode_unchecked_checks_crc_only_when_asked():
    frame = CODEC.encode(SAMPLES[9], counter=3)
    corrupt = bytes([frame.data[0] ^ 0xFF]) + frame.data[1:]
    assert CODEC.decode_unchecked(frame.arbitration_id, corrupt) == SAMPLES[9]
    with pytest.raises(ProtocolError, match="CRC error"):
        CODEC.decode_unchecked(frame.arbitration_id, corrupt, check_crc=True)
    with pytest.raises(ProtocolError, match="unknown identifier 0x7FF"):
        CODEC.decode_unchecked(0x7FF, b"")


def test_node_filters_and_names():
    ids = {name: CODEC.message_id(name) for name in NAMES}
    assert CODEC.ids_sent_by("HFMCD") == {ids["SYNC"], ids["TorqueCmd_L"], ids["TorqueCmd_R"],
                                          ids["DaemonStatus"]}
    assert CODEC.ids_received_by("HFMCD") == {ids[n] for n in NAMES} - CODEC.ids_sent_by("HFMCD")
    assert CODEC.ids_received_by("MOTOR_L") == {ids["SYNC"], ids["TorqueCmd_L"], ids["DaemonStatus"]}
    assert CODEC.ids_sent_by("RIM_R") == {ids["RimTorque_R"]}
    with pytest.raises(ProtocolError, match="no node 'MOTOR_X'"):
        CODEC.ids_sent_by("MOTOR_X")
    with pytest.raises(ProtocolError, match="no message"):
        CODEC.message_id("Nope")
    assert list(NAMES) == sorted(NAMES, key=CODEC.message_id)
    assert CODEC.message_name(0x7FF) is None


def test_packaged_dbc_is_the_default_and_hashes():
    packaged = Codec.load()
    assert packaged.dbc_text == DBC.read_text("utf-8")
    assert packaged.dbc_sha256 == hashlib.sha256(DBC.read_bytes()).hexdigest()
    assert packaged.message_names == NAMES


def test_max_delta_must_be_sensible():
    for bad in (0, 15, 2.0, -1):
        with pytest.raises(ProtocolError, match="max_delta"):
            Codec.load(DBC, max_delta=bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("name", NAMES)
def test_generated_source_holds_no_text_from_the_dbc(name):
    """The hot path is generated Python; only numbers and our own names go into it, so a
    DBC cannot inject code through a message or signal name."""
    src = CODEC.generated_source(name)
    assert "def unpack_raw(d):" in src and "def receive(d):" in src and "def encode(s, n):" in src
    for sig in CODEC.layout(name).signals:
        assert sig.name not in src
    assert name not in src
