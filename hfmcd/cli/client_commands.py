"""The commands that talk to a running daemon over its control socket.

    hfmcd status [--json] [--watch [SECONDS]]
    hfmcd param list [--json] | get NAME [--json] | set NAME VALUE | diff [--json]
    hfmcd param save [--profile NAME] | load NAME | profiles
    hfmcd mode MODE
    hfmcd reset
    hfmcd stop

Each takes ``--socket PATH`` (default $HFMCD_SOCKET, else /run/hfmcd/control.sock) and
``--timeout SECONDS``. Exit statuses: 0 done, 1 refused by the daemon (the message says
why) or no reply, 2 usage, 3 the daemon is not running, 4 permission denied.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from typing import Any

from hfmcd.cli.args import seconds
from hfmcd.cli.main import EXIT_FAILURE, EXIT_NOT_RUNNING, EXIT_OK, EXIT_PERMISSION
from hfmcd.ipc.client import ControlClient, DaemonNotRunning, DaemonTimeout, PermissionDenied, RequestRefused
from hfmcd.ipc.protocol import DEFAULT_SOCKET_PATH, SOCKET_ENV
from hfmcd.types import AssistMode

COMMANDS = ("status", "param", "mode", "reset", "stop")
MODES = tuple(m.name.lower() for m in AssistMode)  # the daemon maps them back: AssistMode[m.upper()]


def add_socket_option(parser: argparse.ArgumentParser) -> None:
    """``--socket PATH``, shared with ``hfmcd run``."""
    parser.add_argument("--socket", metavar="PATH", default=None,
                        help=f"control socket (default: ${SOCKET_ENV}, else {DEFAULT_SOCKET_PATH})")


def register(subparsers: Any) -> None:
    """Add all of COMMANDS (once, whichever SUBCOMMANDS entry names this module)."""
    if "status" in subparsers.choices:
        return
    common = argparse.ArgumentParser(add_help=False)
    add_socket_option(common)
    common.add_argument("--timeout", type=seconds, default=2.0, metavar="SECONDS",
                        help="how long to wait for the daemon's reply (default 2)")

    def leaf(sub: Any, name: str, help_: str, func: Callable[..., int]) -> argparse.ArgumentParser:
        p = sub.add_parser(name, parents=[common], help=help_, description=help_)
        p.set_defaults(func=func)
        return p

    st = leaf(subparsers, "status", "safety state, faults, assist mode, nodes, estimate, loop timing, record", cmd_status)
    st.add_argument("--json", action="store_true", help="the daemon's status reply as JSON")
    st.add_argument("--watch", type=seconds, nargs="?", const=1.0, default=None, metavar="SECONDS",
                    help="repeat every SECONDS (default 1) until interrupted")

    pp = subparsers.add_parser("param", help="list, get, set, save and compare parameters",
                               description="Parameters of the running daemon (validated by the daemon).")
    ps = pp.add_subparsers(dest="action", metavar="ACTION", required=True)
    p = leaf(ps, "list", "every parameter with its value, default, unit and when it may change", cmd_param_list)
    p.add_argument("--json", action="store_true",
                   help="name, type, value, default, min, max, unit, description, when of each")
    p = leaf(ps, "get", "one parameter", cmd_param_get)
    p.add_argument("name", metavar="NAME")
    p.add_argument("--json", action="store_true")
    p = leaf(ps, "set", "change a parameter (applied at the next tick; not saved until 'param save')",
             cmd_param_set)
    p.add_argument("name", metavar="NAME")
    p.add_argument("value", metavar="VALUE")
    p = leaf(ps, "diff", "parameters that differ from their defaults", cmd_param_diff)
    p.add_argument("--json", action="store_true")
    p = leaf(ps, "save", "persist the current parameters (or save them as a rider profile)", cmd_param_save)
    p.add_argument("--profile", metavar="NAME", help="save as rider profile NAME instead")
    p = leaf(ps, "load", "apply rider profile NAME", cmd_param_load)
    p.add_argument("profile", metavar="NAME")
    leaf(ps, "profiles", "list the saved rider profiles", cmd_param_profiles)

    p = leaf(subparsers, "mode", "select the assist mode", cmd_mode)
    p.add_argument("mode", metavar="MODE", choices=MODES, help=" | ".join(MODES))
    leaf(subparsers, "reset", "clear a latched fault (only at standstill; says why when refused)", cmd_reset)
    leaf(subparsers, "stop", "controlled stop: assist to zero, then the daemon exits", cmd_stop)


# -- running a request -------------------------------------------------------------------

def with_client(args: argparse.Namespace, body: Callable[[ControlClient], int]) -> int:
    """``body(client)`` on a connection to the daemon; each failure to its exit status and
    message (shared with hfmcd.cli.commission)."""
    try:
        with ControlClient(args.socket, timeout_s=args.timeout) as client:
            return body(client)
    except DaemonNotRunning as exc:
        return _fail(args, exc, EXIT_NOT_RUNNING)
    except PermissionDenied as exc:
        return _fail(args, f"permission denied: {exc}", EXIT_PERMISSION)
    except RequestRefused as exc:
        return _fail(args, f"refused ({exc.code}): {exc.message}", EXIT_FAILURE)
    except DaemonTimeout as exc:
        return _fail(args, exc, EXIT_FAILURE)


def _call(args: argparse.Namespace, cmd: str, show: Callable[[Any], None], **req: Any) -> int:
    """One request; its result to ``show``."""
    def body(client: ControlClient) -> int:
        show(client.request(cmd, **req))
        return EXIT_OK
    return with_client(args, body)


def _fail(args: argparse.Namespace, message: object, status: int) -> int:
    name = args.command + (f" {args.action}" if getattr(args, "action", None) else "")
    print(f"hfmcd {name}: {message}", file=sys.stderr)
    return status


def _print_json(result: Any) -> None:
    print(json.dumps(result, indent=2, ensure_ascii=False))


def _print_message(result: Any) -> None:
    """A result the daemon phrased (``message``), else its JSON."""
    if isinstance(result, dict) and isinstance(result.get("message"), str):
        print(result["message"])
    elif isinstance(result, str):
        print(result)
    elif result is not None:
        _print_json(result)


# -- status ------------------------------------------------------------------------------

def cmd_status(args: argparse.Namespace) -> int:
    show = _print_json if args.json else lambda r: print(format_status(r), end="")
    if args.watch is None:
        return _call(args, "status", show)
    clear = "\x1b[H\x1b[2J" if sys.stdout.isatty() and not args.json else ""
    try:
        while True:
            print(clear, end="")
            rc = _call(args, "status", show)
            if rc != EXIT_OK:
                return rc
            sys.stdout.flush()
            time.sleep(args.watch)
    except KeyboardInterrupt:
        return EXIT_OK


_FIRST = ("state", "assist_mode", "faults")


def format_status(status: Any) -> str:
    """Readable text of a status reply: state, assist mode and faults first, then every
    other section as indented ``key: value`` lines (whatever the daemon reports)."""
    if not isinstance(status, dict):
        return f"{status}\n"
    out = [f"state: {status.get('state', '?')}    assist: {status.get('assist_mode', '?')}"]
    faults = status.get("faults") or []
    if not faults:
        out.append("faults: none")
    else:
        out.append("faults:")
        for f in faults:
            if isinstance(f, dict):
                code = f.get("code") or f.get("name") or "?"
                out.append(f"  {code}: {f.get('reason', '')}".rstrip(": "))
            else:
                out.append(f"  {f}")
    for key, value in status.items():
        if key not in _FIRST:
            _lines(out, key, value, 0)
    return "\n".join(out) + "\n"


def _lines(out: list[str], key: str, value: Any, depth: int) -> None:
    pad = "  " * depth
    if isinstance(value, dict):
        if value and all(not isinstance(v, (dict, list)) for v in value.values()) and len(value) <= 6:
            out.append(f"{pad}{key}: " + ", ".join(f"{k} {_fmt(v)}" for k, v in value.items()))
            return
        out.append(f"{pad}{key}:")
        for k, v in value.items():
            _lines(out, str(k), v, depth + 1)
    elif isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        out.append(f"{pad}{key}:")
        for i, v in enumerate(value):
            _lines(out, str(i), v, depth + 1)
    else:
        out.append(f"{pad}{key}: {_fmt(value)}")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v) or "none"
    if v is None:
        return "-"
    return str(v)


# -- param -------------------------------------------------------------------------------

def _value_unit(p: dict[str, Any], key: str = "value") -> str:
    unit = p.get("unit") or ""
    return f"{_fmt(p.get(key))}{' ' + unit if unit else ''}"


def _range(p: dict[str, Any]) -> str:
    if p.get("type") == "bool":
        return "true/false"
    lo = "-inf" if p.get("min") is None else _fmt(p["min"])
    hi = "inf" if p.get("max") is None else _fmt(p["max"])
    return f"{'(' if p.get('min_exclusive') else '['}{lo}, {hi}]"


def _table(rows: list[dict[str, Any]], reference_key: str) -> None:
    if not rows:
        print("(none)")
        return
    width = max(len(r["name"]) for r in rows)
    for r in rows:
        mark = "*" if r.get("value") != r.get(reference_key) else " "
        print(f"{mark} {r['name']:<{width}}  {_value_unit(r):<22} {reference_key} {_fmt(r.get(reference_key)):<10} "
              f"{r.get('when', '')}")


def cmd_param_list(args: argparse.Namespace) -> int:
    return _call(args, "param.list", _print_json if args.json else lambda r: _table(r, "default"))


def cmd_param_get(args: argparse.Namespace) -> int:
    def show(p: dict[str, Any]) -> None:
        print(f"{p['name']} = {_value_unit(p)}  (default {_fmt(p.get('default'))}, range {_range(p)}, "
              f"changes: {p.get('when')})\n  {p.get('description', '')}")
    return _call(args, "param.get", _print_json if args.json else show, name=args.name)


def cmd_param_set(args: argparse.Namespace) -> int:
    def show(r: Any) -> None:
        if isinstance(r, dict) and "old" in r:
            note = "applied at the next tick; 'hfmcd param save' keeps it" if r.get("changed", True) else "unchanged"
            print(f"{r.get('name', args.name)}: {_fmt(r['old'])} -> {_fmt(r.get('value'))} ({note})")
        else:
            _print_message(r)
    # sent as typed: the daemon converts and validates it against the schema
    return _call(args, "param.set", show, name=args.name, value=args.value)


def cmd_param_diff(args: argparse.Namespace) -> int:
    return _call(args, "param.diff", _print_json if args.json else lambda r: _table(r, "reference"))


def cmd_param_save(args: argparse.Namespace) -> int:
    if args.profile:
        return _call(args, "param.save_profile", _print_message, name=args.profile)
    return _call(args, "param.save", _print_message)


def cmd_param_load(args: argparse.Namespace) -> int:
    return _call(args, "param.load_profile", _print_message, name=args.profile)


def cmd_param_profiles(args: argparse.Namespace) -> int:
    return _call(args, "param.list_profiles", lambda r: print("\n".join(r) if r else "(no profiles)"))


# -- mode, reset, stop -------------------------------------------------------------------

def cmd_mode(args: argparse.Namespace) -> int:
    return _call(args, "mode", _print_message, mode=args.mode)


def cmd_reset(args: argparse.Namespace) -> int:
    return _call(args, "reset", _print_message)


def cmd_stop(args: argparse.Namespace) -> int:
    return _call(args, "stop", _print_message)
