"""`hfmcd play LOG`: recorded frames back onto a bus, with their original timing or paced by
the live daemon's SYNCs (docs/replay.md), to test a live daemon against a recorded chair.

Exit status: 0 played, 1 a log that cannot be read, a bus that cannot be opened or (with
--sync) no SYNC from a daemon, 2 usage, 78 a bad option value.
"""

from __future__ import annotations

import argparse
import itertools
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "play", help="put a log's frames back on a bus, timed as recorded or paced by the daemon's SYNCs",
        description="Play the frames of a record (.mcap: what the daemon received, /can/rx) or of a "
                    "python-can log (candump .log, .asc, .blf, ...) onto a bus. By default only the "
                    "frames the chair's nodes sent: the daemon's own identifiers (torque commands, "
                    "SYNC, status) and error frames are left out.")
    p.add_argument("log", metavar="LOG", help=".mcap record or a python-can log file")
    p.add_argument("--interface", default="socketcan", help="python-can interface (default socketcan)")
    p.add_argument("--channel", required=True, help="CAN channel, e.g. vcan0")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--sync", action="store_true",
                      help="answer each SYNC of the live daemon with the recorded answers to a SYNC of the "
                           "same cycle, as the nodes do (keeps step with a daemon that overruns)")
    pace.add_argument("--fast", action="store_true", help="send back to back, ignoring the timing")
    pace.add_argument("--rate", type=float, default=1.0, metavar="X",
                      help="play X times as fast as recorded (default 1)")
    p.add_argument("--wait", type=float, default=60.0, metavar="S",
                   help="with --sync: wait this long for the daemon's first SYNC (default 60)")
    p.add_argument("--all", action="store_true",
                   help="play every frame, the daemon's own (torque commands!) and error frames too; "
                        "only on a vcan or virtual bus")
    p.set_defaults(func=main)


def _virtual(interface: str, channel: str) -> bool:
    return interface == "virtual" or channel.startswith("vcan")


def main(args: argparse.Namespace) -> int:
    from hfmcd.bus import BusConfig, open_bus
    from hfmcd.errors import BusError, ParameterError, RecordError
    from hfmcd.replay.playback import LogFrames, PlayStats, bus_sender, play, play_synced

    if not (0.0 < args.rate < float("inf")):
        raise ParameterError("--rate", args.rate, "must be a finite number > 0")
    if not (0.0 < args.wait < float("inf")):
        raise ParameterError("--wait", args.wait, "must be a finite number of seconds > 0")
    if args.all and not _virtual(args.interface, args.channel):
        raise ParameterError("--all", f"{args.interface}:{args.channel}",
                             "plays the daemon's torque commands: only on a vcan or virtual bus, never "
                             "on a bus that may have live motors")
    stats = PlayStats()
    frames = LogFrames(args.log, all_frames=args.all, stats=stats)
    try:
        it = iter(frames.periods() if args.sync else frames)
        first = next(it, None)
        if first is None:
            what = "no SYNC frames to pace by" if args.sync else "no frames to play"
            raise RecordError(f"{args.log}: {what} ({stats.read} read, "
                              f"{stats.skipped_daemon + stats.skipped_error} left out)")
        accept = (frames.sync_id,) if args.sync else ()
        port = open_bus(BusConfig(interface=args.interface, channel=args.channel,
                                  kernel_timestamps=False), accept_ids=accept)
        try:
            rest = itertools.chain((first,), it)
            if args.sync:
                play_synced(rest, port.bus, bus_sender(port.bus), stats, sync_id=frames.sync_id,
                            codec=frames.codec, first_sync_s=args.wait)
            else:
                play(rest, bus_sender(port.bus), stats, fast=args.fast, rate=args.rate)
        finally:
            port.close()
        truncated = frames.truncated
    finally:
        frames.close()
    if args.sync and stats.periods == 0:
        raise BusError(f"no SYNC on {args.interface}:{args.channel} within {args.wait:g} s: is the daemon "
                       "running on this bus?")
    print(stats.text() + (" (the record is truncated: played up to its last complete chunk)"
                          if truncated else ""), file=sys.stdout)
    return 0
