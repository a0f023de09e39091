"""`hfmcd` entry point: one sub-command per module of this package.

Each module in SUBCOMMANDS defines ``register(subparsers)``, which adds its parser and sets
``func(args) -> int`` as the parser default. Exit statuses (documented in the README):
0 success, 1 failure, 2 usage error, 3 the daemon is not running, 4 permission denied,
78 configuration error (EX_CONFIG; systemd does not restart on it).
"""

from __future__ import annotations

import os

# Before numpy loads: a multi-threaded BLAS makes the small matrix work of a parameter change
# (discretisation, Riccati) 20x slower on a loaded 2-core machine, and a daemon wants no
# helper threads beside its loop.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402
from collections.abc import Sequence

from hfmcd import BUILD, __version__
from hfmcd.errors import ConfigError, HfmcdError, ParameterError

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2
EXIT_NOT_RUNNING = 3
EXIT_PERMISSION = 4
EXIT_CONFIG = 78

# name -> module; a module that is missing (not written yet) is left out of the help.
SUBCOMMANDS = {
    "run": "hfmcd.cli.run",
    "sim": "hfmcd.cli.sim",
    "dbc": "hfmcd.cli.dbc",
    "status": "hfmcd.cli.client_commands",   # also registers param, mode, reset, stop
    "replay": "hfmcd.cli.replay",
    "play": "hfmcd.cli.play",
    "log": "hfmcd.cli.log",
    "design": "hfmcd.cli.design",
    "calibrate": "hfmcd.cli.commission",     # also registers identify
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hfmcd", description="Human-friendly motion control daemon for a power-assist wheelchair."
    )
    parser.add_argument("--version", action="version", version=f"hfmcd {__version__} (core: {BUILD})")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        return int(args.func(args) or 0)
    except (ConfigError, ParameterError) as exc:
        print(f"hfmcd {args.command}: configuration error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except HfmcdError as exc:
        print(f"hfmcd {args.command}: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader went away (`hfmcd log info x | head`): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
