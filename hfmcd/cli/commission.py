"""`hfmcd calibrate` and `hfmcd identify`: commissioning a chair through the running daemon.

    hfmcd calibrate [--window SECONDS] [--json]
    hfmcd calibrate --balance [--window SECONDS] [--within SECONDS] [--json]
    hfmcd identify [--yes] [--last] [--json]

Each starts a session in the daemon (which needs STANDBY and selects assist mode off), follows
its progress until it ends, and prints the result or the refusal with its reason.
``calibrate``'s values become parameters at once (``hfmcd param save`` keeps them).
``calibrate --balance`` measures φ0 of (4.5), the pitch at which the centre of gravity of
rider and chair is over the axle, from a held wheelie (motors off, an attendant behind the
chair); it is a flag of ``calibrate`` because φ0 is one of the calibration's values (the
chair's geometry, measured, moved by nothing), but a run of its own because its posture is
the opposite of the one at rest. It waits on the casters for the tip-back (``--within``,
chair time), so the command may be given before the rider tips back.
``identify`` prints the estimates with their 95 % intervals, the proposed nominal values
and the design metrics of the proposal (as ``hfmcd design`` prints them), then asks before
applying; ``--yes`` applies without asking, and without a terminal to ask on nothing is
applied (``hfmcd identify --last`` shows the last result again and asks again).

Exit statuses: 0 done (and, for identify, applied or declined), 1 refused, aborted or not
finished in time, 2 usage, 3 the daemon is not running, 4 permission denied.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from typing import Any

from hfmcd.cli.args import seconds
from hfmcd.cli.client_commands import add_socket_option, with_client
from hfmcd.cli.main import EXIT_FAILURE, EXIT_OK, EXIT_USAGE
from hfmcd.ipc.client import ControlClient

POLL_S = 0.1          # status poll while a session runs (wall time)


def register(sub: Any) -> None:
    common = argparse.ArgumentParser(add_help=False)
    add_socket_option(common)
    common.add_argument("--timeout", type=seconds, default=2.0, metavar="SECONDS",
                        help="how long to wait for each reply of the daemon (default 2)")
    common.add_argument("--max-wait", type=seconds, default=300.0, metavar="SECONDS",
                        help="give up following the session after this long (default 300; it keeps running)")
    common.add_argument("--json", action="store_true", help="print the final status as JSON")
    p = sub.add_parser("calibrate", parents=[common], help="calibrate the sensors (chair at rest, level, hands off); "
                       "--balance: φ0 from a held wheelie",
                       description="Measure the gyro biases, the IMU mounting pitch, the accelerometer z offset "
                                   "and the rim sensor zeros with the chair at rest on level ground, the rider "
                                   "seated, hands off the rims. Needs STANDBY; sets the calibration parameters. "
                                   "With --balance (after the calibration): the motors stay off, an attendant "
                                   "stands behind the chair, the rider tips back to the balance point and holds "
                                   "it still for the window, then lowers the casters; sets chair.phi0_rad.")
    p.add_argument("--window", type=seconds, default=None, metavar="SECONDS",
                   help="averaging window after 0.5 s of settling (default 2; 0.5 to 30); with --balance the "
                        "steady part of the held wheelie (default 2; 1 to 10)")
    p.add_argument("--balance", action="store_true",
                   help="measure φ0 (chair.phi0_rad) from a held wheelie instead of the sensors at rest")
    p.add_argument("--within", type=seconds, default=None, metavar="SECONDS",
                   help="with --balance: time allowed for the tip-back and the steady window, chair time "
                        "(default 60; 5 to 600)")
    p.set_defaults(func=cmd_calibrate)
    p = sub.add_parser("identify", parents=[common], help="identify J, B of the chair with its rider (the motors "
                       "move it about 1 m and turn it)",
                       description="A short bounded excitation by the motors (8 N·m, 0.55 m/s, 1 m, aborted by "
                                   "any rider torque or safety event) estimates the forward and yaw inertia and "
                                   "damping, proposes nominal values on the stable side of (5.15), shows the "
                                   "design metrics, and applies them on confirmation. Needs STANDBY and a "
                                   "calibration; room of 1.5 m ahead and a level floor.")
    p.add_argument("--yes", action="store_true", help="apply the proposal without asking")
    p.add_argument("--last", action="store_true", help="do not run: show the last identification and offer it again")
    p.set_defaults(func=cmd_identify)


# -- talking to the daemon ---------------------------------------------------------------

def _fail(args: argparse.Namespace, message: object, status: int) -> int:
    print(f"hfmcd {args.command}: {message}", file=sys.stderr)
    return status


def follow(client: ControlClient, kind: str, max_wait_s: float, out: Any = None) -> dict[str, Any] | None:
    """Poll ``KIND.status`` until the session is over (its final status) or ``max_wait_s``
    of wall time passed (None). Progress goes to ``out`` (stderr): one line per phase or
    prompt, rewritten in place on a terminal."""
    out = sys.stderr if out is None else out
    tty = out.isatty()
    deadline = time.monotonic() + max_wait_s
    shown = None
    while True:
        st = client.request(f"{kind}.status")
        if st is not None:
            key = (st["phase"], st["prompt"])
            if tty:
                print(f"\r{kind}: {st['phase']:<9} {st['progress']:4.0%}  {st['prompt']}\x1b[K", end="", file=out)
            elif key != shown:
                print(f"{kind}: {st['phase']}: {st['prompt']}", file=out)
            shown = key
            if st["terminal"]:
                if tty:
                    print(file=out)
                return st
        if time.monotonic() > deadline:
            return None
        time.sleep(POLL_S)


def _ended(args: argparse.Namespace, st: dict[str, Any] | None, kind: str) -> int | None:
    """The exit status for a session that did not finish DONE (message printed), else None."""
    if st is None:
        return _fail(args, f"still running after {args.max_wait:g} s (see `hfmcd status`; "
                           f"`hfmcd {kind}` again follows a new one)", EXIT_FAILURE)
    if st["state"] != "DONE":
        r = st.get("refusal") or {}
        return _fail(args, f"{st['state'].lower()}: {r.get('code', '?').lower()}: {r.get('message', st['prompt'])}",
                     EXIT_FAILURE)
    return None


# -- calibrate ---------------------------------------------------------------------------

_CAL_ROWS = (("pitch gyro bias", "pitch_gyro_bias_rad_s", "rad/s"), ("yaw gyro bias", "yaw_gyro_bias_rad_s", "rad/s"),
             ("IMU mounting pitch", "mount_pitch_rad", "rad"), ("accelerometer z offset", "accel_z_offset_m_s2", "m/s²"),
             ("rim zero L", "rim_offset_l_nm", "N·m"), ("rim zero R", "rim_offset_r_nm", "N·m"))


def calibration_text(st: dict[str, Any]) -> str:
    r = st["result"]
    w = r["pitch_gyro_bias_rad_s"]["windows"][0]
    lines = [f"calibration done ({r['method']}; window {w['duration_s']:g} s, {w['samples']} samples, "
             f"ticks {w['start_tick']}..{w['end_tick']}):"]
    for label, key, unit in _CAL_ROWS:
        m = r[key]
        lines.append(f"  {label:<23} {m['value']:+.6f} {unit:<5} ± {m['std_error']:.1e} (standard error)")
    if r.get("ground_slope_rad"):
        lines.append(f"  ground slope            {r['ground_slope_rad']['value']:+.6f} rad")
    if st.get("applied") is not None:
        lines.append(f"applied: {len(st['applied'])} parameter(s) changed, calibration.done true "
                     "('hfmcd param save' keeps them)")
    elif st.get("apply_error"):
        lines.append(f"NOT applied: {st['apply_error']}")
    return "\n".join(lines)


def balance_text(st: dict[str, Any]) -> str:
    r = st["result"]
    m = r["phi0_rad"]
    w = m["windows"][0]
    lines = [f"balance done (held wheelie; window {w['duration_s']:g} s, {w['samples']} samples, "
             f"ticks {w['start_tick']}..{w['end_tick']}):",
             f"  φ0 (chair.phi0_rad)     {m['value']:+.5f} rad ({math.degrees(m['value']):.2f}°) "
             f"± {m['std_error']:.1e} (standard error)",
             f"  held pitch              {r['mean_pitch_rad']:+.5f} rad, std {r['pitch_std_rad']:.1e} rad",
             f"  correction              {r['correction_rad']:+.5f} rad (mean torque {r['mean_torque_nm']:+.2f} N·m, "
             f"acceleration {r['mean_accel_m_s2']:+.3f} m/s²), of which m g l's guess may cost "
             f"± {r['correction_bound_rad']:.1e} rad"]
    applied = st.get("applied")
    if applied is not None:
        ch = applied.get("chair.phi0_rad")
        lines.append("applied: chair.phi0_rad " + (f"{ch['old']:.5f} -> {ch['new']:.5f}" if ch else "unchanged")
                     + " ('hfmcd param save' keeps it)")
    elif st.get("apply_error"):
        lines.append(f"NOT applied: {st['apply_error']}")
    return "\n".join(lines)


def _measure(args: argparse.Namespace, client: ControlClient, kind: str, req: dict[str, Any],
             what: Callable[[dict[str, Any]], str], text: Callable[[dict[str, Any]], str]) -> int:
    """Start ``kind`` with ``req``, say ``what`` the operator does (from the reply), follow it
    and print ``text`` of its result; exit 0 only once its values were applied."""
    started = client.request(kind, **req)
    print(f"{started['message']}: {what(started)}", file=sys.stderr)
    st = follow(client, kind, args.max_wait)
    if args.json and st is not None:
        print(json.dumps(st, indent=2, ensure_ascii=False))
    bad = _ended(args, st, "calibrate --balance" if kind == "balance" else kind)
    if bad is not None:
        return bad
    if not args.json:
        print(text(st))       # type: ignore[arg-type]
    return EXIT_OK if st["applied"] is not None else EXIT_FAILURE   # type: ignore[index]


def cmd_calibrate(args: argparse.Namespace) -> int:
    def body(client: ControlClient) -> int:
        if args.balance:
            req = {k: v for k, v in (("window_s", args.window), ("timeout_s", args.within)) if v is not None}
            return _measure(args, client, "balance", req, lambda r: (
                "motors off, an attendant behind the chair; tip back to the balance point within "
                f"{r['timeout_s']:g} s, hold it still for {r['window_s']:g} s, then lower the casters"), balance_text)
        if args.within is not None:
            return _fail(args, "--within is for --balance", EXIT_USAGE)
        return _measure(args, client, "calibrate", {} if args.window is None else {"window_s": args.window},
                        lambda r: (f"keep still, rider seated, hands off the rims ({r['settle_s']:g} s settling, "
                                   f"{r['window_s']:g} s window)"), calibration_text)
    return with_client(args, body)


# -- identify ----------------------------------------------------------------------------

def _axis_line(name: str, a: dict[str, Any] | None, unit_j: str = "kg·m²") -> list[str]:
    if a is None:
        return [f"  {name}: not identified"]
    return [f"  {name}: J = {a['J']:.4g} {unit_j} (95 % {a['J_ci'][0]:.4g} .. {a['J_ci'][1]:.4g}), "
            f"B = {a['B']:.4g} N·m·s/rad (95 % {a['B_ci'][0]:.4g} .. {a['B_ci'][1]:.4g})",
            f"      rolling resistance {_num(a['rolling_nm'])} N·m, offset {_num(a['offset_nm'])} N·m, "
            f"delay {a['delay_s'] * 1e3:.2f} ms, residual {a['residual_rms_nm']:.3g} N·m rms, {a['samples']} rows"]


def _num(x: Any) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.3g}"


def identification_text(st: dict[str, Any], design: str | None) -> str:
    r = st["result"]
    lines = ["identification (forward model referred to the mean wheel angle, yaw to θ_r − θ_l):"]
    lines += _axis_line("forward", r["forward"]) + _axis_line("yaw", r["yaw"])
    lines.append(f"  {r['pitch_note']}")
    p = r.get("proposal")
    if p is not None:
        lines.append(f"proposal (below the estimate by 2 σ and 10 %, the stable side of (5.15)): "
                     f"per wheel J_n = {p['J_n']:.4g}, B_n = {p['B_n']:.4g}; "
                     f"{'robustly stable' if p['stable'] else 'NOT robustly stable'} over J in "
                     f"[{p['J_box'][0]:.4g}, {p['J_box'][1]:.4g}], B in [{p['B_box'][0]:.4g}, {p['B_box'][1]:.4g}]")
        for name, value in p["parameters"].items():
            lines.append(f"  {name} = {value:.6g}")
        if design:
            lines += ["", "design metrics with the proposal (as `hfmcd design` prints them):", design]
    return "\n".join(lines)


def proposal_design(client: ControlClient, proposal: dict[str, Any]) -> str:
    """`hfmcd design`'s report for the daemon's parameters with the proposal applied."""
    from hfmcd.cli.design import design_report, report_text
    from hfmcd.errors import ParameterError
    from hfmcd.params.tunables import TUNABLES

    current = {p["name"]: p["value"] for p in client.request("param.list")}
    try:
        params = TUNABLES.defaults().with_changes(current).with_changes(proposal["parameters"])
        return report_text(design_report(params))
    except (ParameterError, ValueError) as exc:
        return f"(the design report refuses the proposal: {exc})"


def _confirm(args: argparse.Namespace) -> bool | None:
    """True: apply; False: declined; None: no terminal to ask on."""
    if args.yes:
        return True
    if not sys.stdin.isatty():
        return None
    try:
        answer = input("apply the proposal? [y/N] ")
    except EOFError:
        return None
    return answer.strip().lower() in ("y", "yes")


def cmd_identify(args: argparse.Namespace) -> int:
    def body(client: ControlClient) -> int:
        if args.last:
            st = client.request("identify.status")
            if st is None:
                return _fail(args, "no identification has run since the daemon started", EXIT_FAILURE)
        else:
            started = client.request("identify")
            print(f"{started['message']}: stay seated, hands off the rims; the chair moves about 1 m and turns",
                  file=sys.stderr)
            st = follow(client, "identify", args.max_wait)
        result = st.get("result") if st is not None else None
        design = proposal_design(client, result["proposal"]) if result and result.get("proposal") else None
        if args.json:
            print(json.dumps(st, indent=2, ensure_ascii=False))
        elif result is not None:
            print(identification_text(st, design))    # type: ignore[arg-type]
        bad = _ended(args, st, "identify")
        if bad is not None:
            return bad
        if st["applied"] is not None:             # type: ignore[index]
            print("this proposal was applied already")
            return EXIT_OK
        ok = _confirm(args)
        if ok is None:
            print("not applied: no terminal to confirm on (`hfmcd identify --last --yes` applies it)")
            return EXIT_OK
        if not ok:
            print("not applied")
            return EXIT_OK
        done = client.request("identify.apply", confirm=True)
        print(done["message"])
        return EXIT_OK
    return with_client(args, body)


__all__ = ["balance_text", "calibration_text", "cmd_calibrate", "cmd_identify", "follow", "identification_text", "register"]
