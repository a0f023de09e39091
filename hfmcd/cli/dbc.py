"""`hfmcd dbc check` and `hfmcd dbc load`: the protocol's DBC, validated and costed.

    hfmcd dbc check [--dbc PATH]
    hfmcd dbc load --rate HZ --bitrate BPS [--max-load FRACTION] [--dbc PATH]

``check`` loads the DBC through the codec (which enforces the protocol's rules: 11-bit ids,
little-endian, ranges on the raw grid, E2E roles, cycle times, VAL_ equal to hfmcd's enums),
compares the codec with cantools on every message at the edges of its ranges, and prints
each message with its period and size. ``load`` prints one control period's frames with
their worst-case stuffed bits and the bus load; it exits 1 when the load exceeds the
admissible bound.
"""

from __future__ import annotations

import argparse
from typing import Any

from hfmcd.cli.args import positive
from hfmcd.errors import ProtocolError
from hfmcd.protocol import MAX_BUS_LOAD, Codec, bus_load
from hfmcd.protocol.check import differences, edge_payloads

EXIT_OK = 0
EXIT_FAILURE = 1


def _bitrate(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer bit rate") from None
    if not 10_000 <= value <= 1_000_000:
        raise argparse.ArgumentTypeError(f"{value} must be in [10000, 1000000] bit/s (classic CAN)")
    return value


def _fraction(text: str) -> float:
    value = positive(text)
    if value > 1:
        raise argparse.ArgumentTypeError(f"{text} must be in (0, 1]")
    return value


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("dbc", help="validate the protocol's DBC and compute its bus load",
                              description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    dbc_help = "DBC file (default: the one shipped with hfmcd, identical to dbc/hfmc.dbc)"

    c = sub.add_parser("check", help="validate the DBC and list its messages")
    c.add_argument("--dbc", metavar="PATH", help=dbc_help)
    c.set_defaults(func=cmd_check)

    ld = sub.add_parser("load", help="bus load of one control period's frames")
    ld.add_argument("--rate", type=positive, required=True, metavar="HZ", help="control loop rate")
    ld.add_argument("--bitrate", type=_bitrate, required=True, metavar="BPS", help="CAN bit rate")
    ld.add_argument("--max-load", type=_fraction, default=MAX_BUS_LOAD, metavar="FRACTION",
                    help=f"admissible bus load (default {MAX_BUS_LOAD})")
    ld.add_argument("--dbc", metavar="PATH", help=dbc_help)
    ld.set_defaults(func=cmd_load)


def _period(ms: int, fastest: int) -> str:
    return "loop rate" if ms == fastest else f"{ms} ms"


def cmd_check(args: argparse.Namespace) -> int:
    codec = Codec.load(args.dbc)
    problems = [d for name in codec.message_names
                for data in edge_payloads(codec.layout(name))
                for d in differences(codec, name, data)]
    fastest = min(lay.cycle_time_ms for lay in codec.layouts)
    print(f"{codec.dbc_origin}: sha256 {codec.dbc_sha256}")
    print(f"{'id':>5}  {'message':<14} {'sender':<8} {'receivers':<32} {'period':>10} "
          f"{'DLC':>3}  {'E2E':<4} signals")
    for lay in codec.layouts:
        e2e = "yes" if lay.protected else "no"
        signals = ", ".join(s.name[len(lay.name) + 1:] for s in lay.signals)
        print(f"0x{lay.frame_id:03X}  {lay.name:<14} {','.join(lay.senders):<8} "
              f"{','.join(sorted(lay.receivers)):<32} {_period(lay.cycle_time_ms, fastest):>10} "
              f"{lay.length:>3}  {e2e:<4} {signals}")
    print(f"per-period messages (GenMsgCycleTime {fastest} ms) run at the daemon's loop rate")
    if problems:
        for p in problems:
            print(f"MISMATCH {p}")
        raise ProtocolError(f"{codec.dbc_origin}: codec and cantools disagree ({len(problems)} cases)")
    print(f"OK: {len(codec.message_names)} messages; codec agrees with cantools at every range edge")
    return EXIT_OK


def cmd_load(args: argparse.Namespace) -> int:
    codec = Codec.load(args.dbc)
    load = bus_load(codec, args.rate, args.bitrate, args.max_load)
    print(f"{'id':>5}  {'message':<14} {'DLC':>3} {'bits':>5} {'frames/s':>9} {'bit/s':>9}")
    for f in load.frames:
        print(f"0x{f.frame_id:03X}  {f.name:<14} {f.dlc:>3} {f.bits:>5} {f.per_second:>9g} "
              f"{f.bits_per_second:>9.0f}")
    n_period = sum(f.per_period for f in load.frames)
    print(f"one period: {n_period} frames, {load.period_bits} bits worst case (stuffed), "
          f"{load.period_time_s * 1e6:.0f} µs of a {1e6 / load.rate_hz:.0f} µs period")
    print(f"load at {load.rate_hz:g} Hz, {load.bitrate} bit/s: {load.bits_per_second:.0f} bit/s = "
          f"{100 * load.load:.1f} % (admissible {100 * load.max_load:.0f} %)")
    print(f"maximum loop rate at {load.bitrate} bit/s: {load.max_rate_hz:.0f} Hz")
    if not load.fits:
        print(f"DOES NOT FIT: {load.rate_hz:g} Hz needs {100 * load.load:.1f} % of the bus")
        return EXIT_FAILURE
    print("fits")
    return EXIT_OK
