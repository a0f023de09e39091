"""`hfmcd log info | export | plot LOG.mcap`: look into a record (docs/replay.md).

Exit status: 0 done, 1 a file that is not a usable record (or, for plot, no matplotlib),
2 usage.
"""

from __future__ import annotations

import argparse
import os
import sys


def _fields(text: str) -> list[str]:
    fields = [f.strip() for f in text.split(",") if f.strip()]
    if not fields:
        raise argparse.ArgumentTypeError("give at least one field, e.g. velocity_m_s,pitch_rad")
    return fields


def _window(p: argparse.ArgumentParser) -> None:
    p.add_argument("--start", type=float, metavar="S", help="from S seconds after the first message")
    p.add_argument("--end", type=float, metavar="S", help="up to S seconds after the first message")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("log", help="look into a record: info, export CSV, plot PNG",
                       description="Tools for records (MCAP files written by the daemon).")
    cmds = p.add_subparsers(dest="log_command", metavar="TOOL", required=True)

    q = cmds.add_parser("info", help="channels, counts, duration, safety events, gaps, truncation")
    q.add_argument("log", metavar="LOG.mcap")
    q.set_defaults(func=info)

    q = cmds.add_parser("export", help="fields of one channel as CSV",
                        description="Write chosen fields of one channel as CSV (t_s, t_ns, fields). "
                                    "Nested fields are dotted, array items indexed: request.assist_mode, "
                                    "valid[0].")
    q.add_argument("log", metavar="LOG.mcap")
    q.add_argument("--channel", required=True, metavar="TOPIC", help="e.g. /state, /command, /tick, /can/rx")
    q.add_argument("--fields", type=_fields, metavar="A,B,...",
                   help="comma-separated fields (default: every field of the first message)")
    q.add_argument("-o", "--output", metavar="FILE.csv", help="write here (default: standard output)")
    _window(q)
    q.set_defaults(func=export)

    q = cmds.add_parser("plot", help="PNG of speed, pitch, rider and motor torques, safety state",
                        description="Plot the signals a tuner looks at into a PNG (needs matplotlib: "
                                    "pip install 'hfmcd[plot]').")
    q.add_argument("log", metavar="LOG.mcap")
    q.add_argument("-o", "--output", metavar="FILE.png", help="default: LOG with .png")
    _window(q)
    q.set_defaults(func=plot)


def info(args: argparse.Namespace) -> int:
    from hfmcd.replay.loginfo import log_info

    print(log_info(args.log).text())
    return 0


def export(args: argparse.Namespace) -> int:
    from hfmcd.errors import RecordError
    from hfmcd.replay.export import export_csv

    if args.output is None:
        rows = export_csv(args.log, args.channel, args.fields, sys.stdout, start_s=args.start, end_s=args.end)
    else:
        tmp = f"{args.output}.part"
        try:
            with open(tmp, "w", encoding="utf-8", newline="") as out:
                rows = export_csv(args.log, args.channel, args.fields, out, start_s=args.start, end_s=args.end)
            os.replace(tmp, args.output)
        except OSError as exc:
            raise RecordError(f"{args.output}: cannot write: {exc.strerror or exc}") from None
        finally:
            _remove(tmp)
        print(f"{args.output}: {rows} rows of {args.channel}", file=sys.stderr)
    return 0


def _remove(path: str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def plot(args: argparse.Namespace) -> int:
    from hfmcd.replay.plot import plot_record

    out = args.output or (args.log[:-5] if args.log.endswith(".mcap") else args.log) + ".png"
    sig = plot_record(args.log, out, start_s=args.start, end_s=args.end)
    print(f"{out}: {len(sig.t_state)} samples over {sig.end_s:.1f} s", file=sys.stderr)
    return 0
