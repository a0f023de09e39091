"""Bus load from the DBC with worst-case bit stuffing; 500 Hz fits 1 Mbit/s, 1 kHz does not."""

from __future__ import annotations

import pytest

from hfmcd.errors import ParameterError
from hfmcd.protocol import MAX_BUS_LOAD, Codec, bus_load, frame_bits, max_rate_hz

CODEC = Codec.load()
PERIOD = ["SYNC", "TorqueCmd_L", "TorqueCmd_R", "MotorStatus_L", "MotorStatus_R",
          "RimTorque_L", "RimTorque_R", "IMU_Data"]


def _stuff_bits(bits: list[int]) -> int:
    """Stuff bits a CAN transmitter inserts: after five equal bits in a row it sends one of
    the opposite level, which itself starts the next run (ISO 11898-1)."""
    count, last, run = 0, None, 0
    for b in bits:
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            count += 1
            last, run = 1 - b, 1
    return count


def _worst_stream(n: int) -> list[int]:
    """11111 0000 1111 0000 ...: each run of four completes a run of five together with the
    stuff bit before it."""
    return ([1] * 5 + ([0] * 4 + [1] * 4) * n)[:n]


@pytest.mark.parametrize("n", range(1, 17))
def test_worst_stream_is_the_worst_of_all_streams(n):
    # exhaustive over every n-bit stream: the stuffing bound is floor((n - 1) / 4)
    worst = max(_stuff_bits([(x >> i) & 1 for i in range(n)]) for x in range(1 << n))
    assert worst == _stuff_bits(_worst_stream(n)) == (n - 1) // 4


@pytest.mark.parametrize("dlc", range(9))
def test_frame_bits_is_the_stuffed_worst_case(dlc):
    stuffable = 34 + 8 * dlc        # SOF .. CRC of a CAN 2.0A data frame; 13 more bits follow
    assert frame_bits(dlc) == 47 + 8 * dlc + _stuff_bits(_worst_stream(stuffable))


def test_eight_byte_frame_is_135_bits():
    assert frame_bits(8) == 135                    # DESIGN.md section 2


def test_per_period_frames_are_the_eight_of_the_cycle():
    load = bus_load(CODEC, 500, 1_000_000)
    assert [f.name for f in load.frames if f.per_period] == PERIOD
    db = CODEC.database
    want = sum(frame_bits(db.get_message_by_name(n).length) for n in PERIOD)
    assert load.period_bits == want
    slow = [f for f in load.frames if not f.per_period]
    assert {f.name for f in slow} == {"MotorHealth_L", "MotorHealth_R", "DaemonStatus"}
    assert all(f.per_second == 10.0 for f in slow)          # GenMsgCycleTime 100 ms


def test_500_hz_fits_1_mbit_and_1_khz_does_not():
    ok = bus_load(CODEC, 500, 1_000_000)
    assert ok.fits and ok.load == pytest.approx(
        (500 * ok.period_bits + ok.slow_bits_per_second) / 1e6, rel=1e-12)
    too_much = bus_load(CODEC, 1000, 1_000_000)
    assert not too_much.fits and too_much.load > MAX_BUS_LOAD
    assert 500 < max_rate_hz(1_000_000) < 1000
    assert not bus_load(CODEC, 500, 500_000).fits           # 500 kbit/s needs a lower rate
    assert bus_load(CODEC, 250, 500_000).fits


def test_max_rate_is_where_the_load_reaches_the_bound():
    for bitrate in (125_000, 250_000, 500_000, 1_000_000):
        rate = max_rate_hz(bitrate, codec_or_db=CODEC)
        assert bus_load(CODEC, rate, bitrate).load == pytest.approx(MAX_BUS_LOAD, rel=1e-9)
    assert max_rate_hz(1_000_000, 0.5, codec_or_db=CODEC.database) < max_rate_hz(1_000_000)


@pytest.mark.parametrize("name, kwargs", [
    ("rate_hz", {"rate_hz": 0, "bitrate": 1_000_000}),
    ("rate_hz", {"rate_hz": float("nan"), "bitrate": 1_000_000}),
    ("bitrate", {"rate_hz": 500, "bitrate": 2_000_000}),
    ("bitrate", {"rate_hz": 500, "bitrate": 1e6}),
    ("max_load", {"rate_hz": 500, "bitrate": 1_000_000, "max_load": 1.5}),
])
def test_bad_arguments_name_the_parameter(name, kwargs):
    with pytest.raises(ParameterError, match=f"^{name} = "):
        bus_load(CODEC, **kwargs)
