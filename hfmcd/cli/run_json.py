"""``hfmcd run --sim ... --json``: a simulated run's summary as one JSON object.

Keys (SI units; docs/simulator.md, "hfmcd run --sim --json"):

- ``scenario``, ``simulated_s``, ``final_state``;
- ``transitions``: every safety transition, ``{t_s, state, reason, code}`` (daemon time);
- ``faults``: each scheduled fault of the scenario with ``at_s`` (chair time), ``until_s``
  (null: to the end), ``node``, ``kind``, and the first safety transition at or after
  ``at_s``: ``detected_s`` and its ``reason`` and ``code`` (null when none followed before
  the controlled stop that ends the run);
- the simulated chair's truth (hfmcd.runtime.simworld.ChairTruth): ``peak_speed_m_s``,
  ``peak_pitch_rad``, ``tipped``, ``freewheel_on_slope_s``, ``distance_m``.
"""

from __future__ import annotations

import math
from typing import Any

from hfmcd.runtime.daemon import RunSummary
from hfmcd.sim.scenario_spec import ScenarioSpec


def fault_report(spec: ScenarioSpec | None, transitions: list[dict],
                 run_end_s: float = math.inf) -> list[dict[str, Any]]:
    """Each scheduled fault with the first safety transition at or after its start and
    before ``run_end_s`` (daemon time; the controlled stop that ends a run detects nothing)."""
    out = []
    for f in spec.faults if spec is not None else ():
        after = next((t for t in transitions if f.at_s <= t["t_s"] < run_end_s - 1e-9), None)
        out.append({"at_s": f.at_s, "until_s": f.until_s if math.isfinite(f.until_s) else None,
                    "node": f.node, "kind": f.kind,
                    "detected_s": None if after is None else after["t_s"],
                    "reason": None if after is None else after["reason"],
                    "code": None if after is None else after["code"]})
    return out


def run_json(summary: RunSummary, spec: ScenarioSpec | None) -> dict[str, Any]:
    """The JSON object of a simulated run (see the module docstring)."""
    truth = summary.truth
    return {
        "scenario": spec.name if spec is not None else None,
        "simulated_s": round(summary.simulated_s, 6),
        "transitions": summary.transitions,
        "faults": fault_report(spec, summary.transitions, summary.simulated_s - summary.shutdown_s),
        "peak_speed_m_s": truth.get("peak_speed_m_s"),
        "peak_pitch_rad": truth.get("peak_pitch_rad"),
        "tipped": truth.get("tipped"),
        "freewheel_on_slope_s": truth.get("freewheel_on_slope_s"),
        "distance_m": truth.get("distance_m"),
        "final_state": summary.final_state,
    }
