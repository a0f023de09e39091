"""`hfmcd replay LOG.mcap`: re-run the pure core on a record's tick inputs (docs/replay.md).

Exit status: 0 done (and, with --check, every output equal to the record), 1 a check that
failed or a file that is not a usable record, 2 usage, 78 a parameter (--set) refused.
"""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay", help="re-run the core on a record's inputs: check it bit for bit, or what-if",
        description="Re-run the pure core on the tick inputs of a record, as fast as the CPU "
                    "allows, with the record's parameters (and its run-time changes at their "
                    "ticks). Open loop: the recorded chair does not react to replayed torques; "
                    "for closed-loop what-ifs use `hfmcd run --sim`.")
    p.add_argument("log", metavar="LOG.mcap", help="a record written by the daemon")
    p.add_argument("--check", action="store_true",
                   help="verify that every /command, /state and /safety equals the record bit for "
                        "bit; exit 1 naming the first differing tick and field")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="replay with this parameter changed (repeatable; validated by the schema)")
    p.add_argument("--out", metavar="NEW.mcap",
                   help="write the replayed run: the same /tick, the recomputed /command, /state, /safety")
    p.add_argument("--progress", action="store_true",
                   help="show a progress bar on stderr even when it is not a terminal")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from hfmcd.replay import parse_assignments, run_replay

    overrides = parse_assignments(args.set)
    result = run_replay(args.log, overrides=overrides, check=args.check, out=args.out,
                        progress=True if args.progress else None)
    print(result.text(), file=sys.stdout)
    if not result.ok:
        print(f"hfmcd replay: check failed: {result.failure}", file=sys.stderr)
        return 1
    return 0
