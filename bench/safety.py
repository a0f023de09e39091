"""Cost of ``SafetyMonitor.update`` (and its ``_check_rows``) against the previous implementation.

    .venv/bin/python bench/safety.py [--seconds S] [--repeat R]

Inputs: the SafetyInputs the core built in closed loop with the simulator, S seconds of each
of 'level' (CONVENTIONAL: ACTIVE pushing, overspeed derates, the limiter's warnings),
'standstill' (STANDBY, then ACTIVE at rest) and the start of 'tour', recorded once and
replayed through both monitors from their initial state.

Baseline ("before"): the monitor as it was before the group checks (`ReferenceMonitor`
below: every detector called every period, every row stepped once any row is busy), on the
table with its group checks removed. The bench checks that both make identical decisions
and reach identical states on every period, and prints per period: update, the share of it
spent in _check_rows (update with _check_rows replaced by a stub returning the idle answer
is the rest), and the ratio before / after. Timing: the minimum over R interleaved repeats
of a whole replay (the run least disturbed by the machine's load).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hfmcd.core import build_core  # noqa: E402
from hfmcd.params.mapping import core_config, default_params  # noqa: E402
from hfmcd.safety import SafetyConfig, SafetyInputs, SafetyMonitor  # noqa: E402
from hfmcd.safety.codes import Action  # noqa: E402
from hfmcd.safety.decision import Fault  # noqa: E402
from hfmcd.safety.interlocks import INTERLOCKS, Evidence, latches  # noqa: E402
from hfmcd.safety.monitor import IDLE, RowState  # noqa: E402
from hfmcd.sim.closedloop import run_closed_loop  # noqa: E402
from hfmcd.sim.scenarios import scenario  # noqa: E402
from hfmcd.types import AssistMode  # noqa: E402

RUNS = (("level", AssistMode.CONVENTIONAL), ("standstill", AssistMode.CONVENTIONAL),
        ("tour", AssistMode.CONVENTIONAL))


class ReferenceMonitor(SafetyMonitor):
    """The monitor before the group checks: its ``_check_rows`` verbatim."""

    def _check_rows(self, ev, prev_rows, actions, can_trip):  # type: ignore[override]
        cfg = self.config
        whys: list[str | None] | None = None
        if prev_rows is self._idle_rows:
            # Fast path, the usual period: nothing active or counting, so each row's strict
            # flag is just "cannot trip here"; when no condition holds, nothing changes.
            whys = [detect(ev, cfg, not ok) for detect, ok in zip(self._detects, can_trip)]
            if not any(whys):
                return self._idle_rows, [], None, 1.0, False, None
        rows: list[RowState] = []
        ranked: list[tuple[int, int, Fault]] = []
        blocking: str | None = None
        derate = 1.0
        latched_any = False
        cause_present: str | None = None
        clear_hold = self._clear_hold
        for i, (row, rs, action, trip_ok, onset_need) in enumerate(
                zip(self.interlocks, prev_rows, actions, can_trip, self._onset)):
            why = whys[i] if whys is not None else row.detect(ev, cfg, rs.active or not trip_ok)
            if why is None:
                if not rs.active:
                    rows.append(IDLE)
                    continue
                if rs.latched:
                    rs = rs._replace(onset=0)
                elif not trip_ok or rs.clear + 1 >= clear_hold:
                    rows.append(IDLE)
                    continue
                else:
                    rs = RowState(True, False, 0, rs.clear + 1, rs.reason)
            else:
                if blocking is None and action >= Action.SAFE_STOP:
                    blocking = why
                onset = min(rs.onset + 1, onset_need)
                if rs.active and not rs.latched and not trip_ok:
                    # The stop it asked for is over (PX4: removed on disarm); now it only blocks.
                    rows.append(RowState(False, False, onset, 0, ""))
                    continue
                if rs.active:
                    rs = RowState(True, rs.latched or latches(row, action), onset, 0, why)
                elif trip_ok and onset >= onset_need:
                    rs = RowState(True, latches(row, action), onset, 0, why)
                else:
                    rows.append(RowState(False, False, onset, 0, ""))
                    continue
            rows.append(rs)
            if rs.latched:
                latched_any = True
                action = max(action, Action.SAFE_STOP)   # a latch outranks a later mode change
                if why is not None and cause_present is None and not row.motor_clearable:
                    cause_present = why
            elif action == Action.DERATE and row.scale is not None:
                derate = min(derate, row.scale(ev, cfg))
            shown = why if why is not None else rs.reason + (" [cause gone]" if rs.latched else " [clearing]")
            ranked.append((-action, i, Fault(row.code, action, shown, rs.latched)))
        ranked.sort(key=lambda t: (t[0], t[1]))
        new_rows = self._idle_rows if all(r is IDLE for r in rows) else tuple(rows)
        return new_rows, [f for _, _, f in ranked], blocking, derate, latched_any, cause_present



class Recorder:
    """Stands in for the core's monitor while the closed loop runs: keeps every input."""

    def __init__(self, monitor: SafetyMonitor) -> None:
        self.monitor, self.seen = monitor, []

    def __getattr__(self, name):
        return getattr(self.monitor, name)

    def update(self, state, inputs: SafetyInputs, tick: int):
        self.seen.append((inputs, tick))
        return self.monitor.update(state, inputs, tick)


def record_inputs(seconds: float) -> tuple[SafetyConfig, list[list[tuple[SafetyInputs, int]]]]:
    params = default_params().with_changes({"calibration.override": True})
    core = build_core(core_config(params))
    original = core.safety
    runs = []
    try:
        for name, mode in RUNS:
            core.safety = Recorder(original)
            for _ in run_closed_loop(scenario(name), core.config, mode, duration_s=seconds):
                pass
            runs.append(core.safety.seen)
    finally:
        core.safety = original
    return original.config, runs


def replay(monitor: SafetyMonitor, runs) -> list:
    out = []
    for run in runs:
        st = monitor.initial_state()
        for x, tick in run:
            st, d = monitor.update(st, x, tick)
            out.append((st, d))
    return out


def per_period_us(fns, n: int, repeat: int) -> list[float]:
    """Minimum µs per period of each callable (one call replays all n periods), interleaved."""
    runs: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            runs[k].append(timeit.timeit(fn, number=1))
    return [min(r) * 1e6 / n for r in runs]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds of each run")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args(argv)

    cfg, runs = record_inputs(args.seconds)
    n = sum(len(r) for r in runs)
    after = SafetyMonitor(cfg)
    before = ReferenceMonitor(cfg, tuple(dataclasses.replace(r, group=None) for r in INTERLOCKS))
    a, b = replay(after, runs), replay(before, runs)
    same = a == b

    class NoRows(SafetyMonitor):        # update without _check_rows: what the rest costs
        def _check_rows(self, ev, prev_rows, actions, can_trip):  # type: ignore[override]
            return prev_rows, [], None, 1.0, False, None

    rest = NoRows(cfg)
    t_after, t_before, t_rest = per_period_us(
        (lambda: replay(after, runs), lambda: replay(before, runs), lambda: replay(rest, runs)), n, args.repeat)
    states = statistics.multimode(d.state.name for _, d in a)
    busy = sum(1 for st, _ in a if st.rows is not after._idle_rows)
    print(f"SafetyMonitor.update over {n} periods ({', '.join(n for n, _ in RUNS)}, {args.seconds:g} s each; "
          f"most common state {states[0]}; {busy} periods with a row busy); min of {args.repeat} interleaved replays")
    print(f"{'':32s}{'µs/period':>10s}{'_check_rows µs':>16s}")
    print(f"{'before (every detector)':32s}{t_before:10.2f}{t_before - t_rest:16.2f}")
    print(f"{'after (group checks)':32s}{t_after:10.2f}{t_after - t_rest:16.2f}")
    print(f"ratio before / after: update {t_before / t_after:.2f}, _check_rows "
          f"{(t_before - t_rest) / (t_after - t_rest):.2f}")
    print(f"decisions and states identical on every period: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
