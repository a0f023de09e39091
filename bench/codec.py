"""Per-frame cost of the hfmcd codec against plain cantools, on the same frames, in one run.

    .venv/bin/python bench/codec.py [--number N] [--repeat R]

Frames: one control period's set (SYNC, 2 torque commands, 2 motor status, 2 rims, IMU)
plus the slow messages (2 motor health, daemon status), 16 consecutive frames of each so
that the alive counter advances and every codec decode is a full E2E-accepted decode.

Compared, per frame (µs, the MINIMUM over R repeats of N passes over all frames — the
minimum is the run least disturbed by the machine, the usual timeit convention):

* decode: ``Codec.decode`` (length, CRC, ranges, counter, typed sample) and
  ``Codec.decode_unchecked`` (no E2E) against ``Database.decode_message`` (cantools
  defaults: choices decoded, scaling on; no E2E, a dict);
* encode: ``Codec.encode`` (range checks, counter, CRC) against
  ``Database.encode_message`` (cantools defaults: strict range checks; the CRC and counter
  are put in the signal dict beforehand, so cantools does less work than the codec).

The ratio is cantools / codec (> 1: the codec is faster). Timing is machine-dependent, so
only the ratios measured here, in the same process, mean anything.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hfmcd.protocol import (  # noqa: E402
    Codec, DaemonStatus, ImuSample, MotorHealth, MotorStatus, RimTorque, Side, Sync, TorqueCommand,
)
from hfmcd.types import AssistMode, MotorMode, MotorState, SafetyState  # noqa: E402


def samples(k: int) -> list[object]:
    """One of every message, values varying with k."""
    t = (k % 7 - 3) * 1.25
    return [
        Sync(k % 256),
        TorqueCommand(Side.L, t, MotorMode.TORQUE), TorqueCommand(Side.R, -t, MotorMode.TORQUE),
        MotorStatus(Side.L, (1000 * k) % 65536, 0.5 * t, k % 256),
        MotorStatus(Side.R, (65535 - 1000 * k) % 65536, -0.5 * t, k % 256),
        RimTorque(Side.L, 2 * t, k % 256), RimTorque(Side.R, -2 * t, k % 256),
        ImuSample(0.01 * k, -0.02 * k, 0.1 * t, 9.8, k % 256),
        MotorHealth(Side.L, 0, MotorState.RUNNING, 30.0 + k, 24.0),
        MotorHealth(Side.R, 0, MotorState.RUNNING, 31.0 + k, 24.1),
        DaemonStatus(SafetyState.ACTIVE, 0, AssistMode.CONVENTIONAL),
    ]


def per_frame_us(ours, theirs, frames: int, number: int, repeat: int) -> list[tuple[float, float]]:
    """(min, median) µs per frame of each of two callables (one call handles all ``frames``),
    their repeats interleaved so that both see the same machine load."""
    runs: list[list[float]] = [[], []]
    for _ in range(repeat):
        for k, fn in enumerate((ours, theirs)):
            runs[k].append(timeit.timeit(fn, number=number))
    scale = 1e6 / (number * frames)
    return [(min(r) * scale, statistics.median(r) * scale) for r in runs]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=300, help="passes over all frames per repeat")
    ap.add_argument("--repeat", type=int, default=9)
    args = ap.parse_args(argv)

    codec = Codec.load()
    db = codec.database
    objs = [s for k in range(16) for s in samples(k)]
    frames = [codec.encode(s) for s in objs]
    dicts = [db.decode_message(f.arbitration_id, f.data) for f in frames]
    n = len(frames)

    # sanity: the same frames give the same values both ways, and every decode is OK
    rx = Codec.load()
    for f, s, d in zip(frames, objs, dicts):
        got = rx.decode(*f)
        assert got.status.name == "OK", got
        assert bytes(db.encode_message(f.arbitration_id, d)) == f.data

    def loop(fn, calls):
        """One pass over all frames; the same loop for the codec and for cantools."""
        def run() -> None:
            for args in calls:
                fn(*args)
        return run

    decode_args = [(f.arbitration_id, f.data) for f in frames]
    codec_decode = loop(rx.decode, decode_args)
    codec_unchecked = loop(codec.decode_unchecked, decode_args)
    cantools_decode = loop(db.decode_message, decode_args)
    codec_encode = loop(codec.encode, [(s,) for s in objs])
    cantools_encode = loop(db.encode_message, [(f.arbitration_id, d) for f, d in zip(frames, dicts)])

    rows = [
        ("decode", "Codec.decode (E2E + sample)", codec_decode, cantools_decode),
        ("decode", "Codec.decode_unchecked", codec_unchecked, cantools_decode),
        ("encode", "Codec.encode (E2E)", codec_encode, cantools_encode),
    ]
    print(f"{n} frames ({n // 16} messages x 16 counters), min (median) of {args.repeat} repeats "
          f"x {args.number} passes, µs per frame")
    print(f"{'':8}{'codec path':32}{'codec':>16}{'cantools':>18}{'ratio':>8}")
    for kind, label, ours, theirs in rows:
        (a, am), (b, bm) = per_frame_us(ours, theirs, n, args.number, args.repeat)
        print(f"{kind:8}{label:32}{a:7.3f} ({am:6.3f}){b:8.3f} ({bm:6.3f}){b / a:7.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
