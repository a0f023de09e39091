"""E2E protection: CRC-8 SAE J1850 against published values, every single-bit corruption,
repeated and skipped counters, resynchronisation, reset, and the counts."""

from __future__ import annotations

from pathlib import Path

import pytest

from hfmcd.errors import ProtocolError
from hfmcd.protocol import Codec, RxStatus, Side, Sync, TorqueCommand, crc8_sae_j1850, e2e_crc
from hfmcd.protocol.check import edge_payloads, with_crc
from hfmcd.protocol.crc import TABLE, crc8_start
from hfmcd.protocol.fastpath import crc_table16
from hfmcd.types import MotorMode

DBC = Path(__file__).resolve().parents[2] / "dbc" / "hfmc.dbc"
CODEC = Codec.load(DBC)
PROTECTED = [n for n in CODEC.message_names if CODEC.layout(n).protected]
CMD = TorqueCommand(Side.L, 5.0, MotorMode.TORQUE)


def test_crc_check_value_of_the_catalogue():
    # CRC-8/SAE-J1850 in the CRC catalogue (reveng): check = 0x4B for b"123456789"
    assert crc8_sae_j1850(b"123456789") == 0x4B


@pytest.mark.parametrize("data, crc", [
    # AUTOSAR SWS CRC Library, 8-bit SAE J1850 CRC calculation, table of check values
    ("00000000", 0x59), ("F20183", 0x37), ("0FAA0055", 0x79), ("00FF5511", 0xB8),
    ("332255AABBCCDDEEFF", 0xCB), ("926B55", 0x8C), ("FFFFFFFF", 0x74),
])
def test_crc_autosar_check_values(data, crc):
    assert crc8_sae_j1850(bytes.fromhex(data)) == crc


def test_data_id_enters_low_byte_first():
    assert e2e_crc(0x1A0, b"\x01\x02") == crc8_sae_j1850(b"\xa0\x01\x01\x02")
    assert crc8_start(0x1A0) ^ 0xFF == crc8_sae_j1850(b"\xa0\x01")


def test_two_byte_table_equals_two_byte_steps():
    t2 = crc_table16()
    for x in range(256):
        for word in (0x0000, 0x00FF, 0x1234, 0xABCD, 0xFF00, 0xFFFF, x * 257):
            assert t2[x ^ word] == TABLE[TABLE[x ^ (word & 0xFF)] ^ (word >> 8)]


@pytest.mark.parametrize("name", PROTECTED)
def test_frame_crc_is_over_data_id_and_payload(name):
    """Byte 0 of every protected frame is CRC-8 over (frame id LE, bytes 1..DLC-1)."""
    lay = CODEC.layout(name)
    assert lay.crc_byte == 0 and lay.data_id == lay.frame_id
    for data in edge_payloads(lay):
        assert data[0] == crc8_sae_j1850(lay.frame_id.to_bytes(2, "little") + data[1:])
        assert CODEC.decode_unchecked(lay.frame_id, data, check_crc=True) is not None


@pytest.mark.parametrize("name", PROTECTED)
def test_every_single_bit_corruption_is_detected_counted_and_not_delivered(name):
    codec = Codec.load(DBC)
    lay = codec.layout(name)
    good = list(edge_payloads(lay))
    flips = 0
    for data in good:
        for bit in range(8 * lay.length):
            bad = bytearray(data)
            bad[bit // 8] ^= 1 << (bit % 8)
            got = codec.decode(lay.frame_id, bytes(bad))
            assert got.status == RxStatus.CRC_ERROR and got.sample is None, (data.hex(), bit)
            assert got.name == name and "CRC error" in got.detail
            flips += 1
    assert codec.counters.count(name, RxStatus.CRC_ERROR) == flips
    assert codec.counters.count(name, RxStatus.OK) == 0
    assert codec.counters.rejected(name) == flips


def _frames(counters, codec=CODEC, sample=CMD):
    return [codec.encode(sample, counter=c) for c in counters]


def _statuses(codec, frames):
    return [codec.decode(*f).status.name for f in frames]


def test_first_frame_is_accepted_and_consecutive_counters_wrap():
    codec = Codec.load(DBC)
    assert _statuses(codec, _frames([7, 8, *range(9, 16), 0, 1])) == ["OK"] * 11


def test_repeated_counter_is_detected_counted_and_not_delivered():
    codec = Codec.load(DBC)
    f = codec.encode(CMD, counter=4)
    assert codec.decode(*f).status == RxStatus.OK
    got = codec.decode(*f)
    assert got == (RxStatus.REPEATED, None, "TorqueCmd_L", "TorqueCmd_L: alive counter 4 repeated")
    assert codec.counters.count("TorqueCmd_L", RxStatus.REPEATED) == 1
    assert codec.decode(*codec.encode(CMD, counter=5)).status == RxStatus.OK


@pytest.mark.parametrize("max_delta", [1, 2, 3])
@pytest.mark.parametrize("delta", range(16))
def test_counter_delta_against_max_delta(max_delta, delta):
    codec = Codec.load(DBC, max_delta=max_delta)
    first, nxt = _frames([14, (14 + delta) % 16])
    assert codec.decode(*first).status == RxStatus.OK
    got = codec.decode(*nxt)
    want = RxStatus.REPEATED if delta == 0 else RxStatus.OK if delta <= max_delta else RxStatus.WRONG_SEQUENCE
    assert got.status == want
    assert (got.sample is not None) == (want == RxStatus.OK)
    if want == RxStatus.WRONG_SEQUENCE:
        assert got.detail == (f"TorqueCmd_L: alive counter jumped from 14 to {(14 + delta) % 16} "
                              f"(more than MaxDelta {max_delta})")
        assert codec.counters.count("TorqueCmd_L", RxStatus.WRONG_SEQUENCE) == 1


def test_default_max_delta_tolerates_exactly_one_lost_frame():
    codec = Codec.load(DBC)
    assert _statuses(codec, _frames([0, 2, 5])) == ["OK", "OK", "WRONG_SEQUENCE"]


def test_rejected_frames_never_update_the_stored_counter():
    codec = Codec.load(DBC)
    lay = codec.layout("TorqueCmd_L")
    assert codec.decode(*codec.encode(CMD, counter=5)).status == RxStatus.OK
    f6 = codec.encode(CMD, counter=6)
    corrupt = bytes([f6.data[0] ^ 0x01]) + f6.data[1:]
    assert codec.decode(lay.frame_id, corrupt).status == RxStatus.CRC_ERROR
    assert codec.decode(lay.frame_id, f6.data[:-1]).status == RxStatus.WRONG_LENGTH
    raws = list(lay.unpack_raw(f6.data))
    raws[lay.signal_index("TorqueCmd_L_Torque")] = 5001            # 50.01 N·m > 50
    assert codec.decode(lay.frame_id, with_crc(lay, lay.pack_raw(raws))).status == RxStatus.OUT_OF_RANGE
    # had any of those updated the counter to 6, this would be REPEATED
    assert codec.decode(*f6).status == RxStatus.OK


def test_resynchronises_after_a_gap_with_one_rejected_frame():
    codec = Codec.load(DBC)
    # 3, then the sender rebooted (or 6 frames were lost): 10 is rejected, 11 on are fine
    assert _statuses(codec, _frames([3, 10, 11, 12])) == ["OK", "WRONG_SEQUENCE", "OK", "OK"]
    # an erratic sender never gets in: each jump is its own wrong sequence
    codec = Codec.load(DBC)
    assert _statuses(codec, _frames([3, 10, 2, 9, 1])) == ["OK"] + ["WRONG_SEQUENCE"] * 4
    # a stale resynchronisation candidate is forgotten once the sequence goes on normally
    codec = Codec.load(DBC)
    assert _statuses(codec, _frames([3, 10, 4, 11])) == ["OK", "WRONG_SEQUENCE", "OK",
                                                        "WRONG_SEQUENCE"]
    # the candidate repeated is a repetition, not a resynchronisation
    codec = Codec.load(DBC)
    assert _statuses(codec, _frames([3, 10, 10, 11])) == ["OK", "WRONG_SEQUENCE", "REPEATED", "OK"]


def test_reset_rx_forgets_one_message_or_all():
    codec = Codec.load(DBC)
    right = TorqueCommand(Side.R, 0.0, MotorMode.DISABLED)
    assert _statuses(codec, _frames([3]) + _frames([3], sample=right)) == ["OK", "OK"]
    codec.reset_rx("TorqueCmd_L")
    assert _statuses(codec, _frames([3]) + _frames([3], sample=right)) == ["OK", "REPEATED"]
    codec.reset_rx()
    assert _statuses(codec, _frames([9]) + _frames([12], sample=right)) == ["OK", "OK"]
    with pytest.raises(ProtocolError, match="no message 'Nope'"):
        codec.reset_rx("Nope")


def test_receive_state_belongs_to_the_codec_instance():
    a, b = Codec.load(DBC), Codec.load(DBC)
    f = a.encode(CMD, counter=1)
    assert a.decode(*f).status == RxStatus.OK and a.decode(*f).status == RxStatus.REPEATED
    assert b.decode(*f).status == RxStatus.OK


def test_unprotected_sync_has_no_counter_check():
    codec = Codec.load(DBC)
    f = codec.encode(Sync(9))
    assert _statuses(codec, [f, f]) == ["OK", "OK"]


def test_counts_per_message_and_status():
    codec = Codec.load(DBC)
    for f in _frames([1, 1, 2, 9]):
        codec.decode(*f)
    codec.decode(0x555, b"")
    c = codec.counters
    assert [c.count("TorqueCmd_L", s) for s in RxStatus] == [2, 1, 1, 0, 0, 0, 0]
    assert c.total(RxStatus.OK) == 2 and c.rejected("TorqueCmd_L") == 2
    assert codec.rx_stats() == {"TorqueCmd_L": {"OK": 2, "REPEATED": 1, "WRONG_SEQUENCE": 1},
                                "UNKNOWN_ID": {"0x555": 1}}
    c.clear()
    assert codec.rx_stats() == {}
