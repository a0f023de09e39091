"""Offline tools on records: deterministic replay of the core, bus playback, log tools.

* :func:`run_replay` — re-runs the pure core on a record's `/tick` inputs, checks every
  output bit for bit or replays with changed parameters (``hfmcd replay``, docs/replay.md);
* :class:`ReplaySource`, :class:`Replayer` — the parts, for tests and benchmarks;
* :mod:`hfmcd.replay.playback` — recorded frames back onto a bus (``hfmcd play``);
* :mod:`hfmcd.replay.loginfo`, :mod:`~hfmcd.replay.export`, :mod:`~hfmcd.replay.plot` —
  ``hfmcd log info | export | plot``.

This package sits above the runtime (it records replayed outputs in the loop's own shapes,
hfmcd.runtime.loop) and below the CLI.
"""

from hfmcd.replay.compare import Mismatch, compare_message, first_difference
from hfmcd.replay.engine import Replayer, ReplayStep, apply_overrides, parse_assignments
from hfmcd.replay.run import ReplayResult, run_replay
from hfmcd.replay.source import Gap, ParamChange, RecordedTick, ReplaySource
from hfmcd.replay.stats import RunStats

__all__ = [
    "Gap", "Mismatch", "ParamChange", "RecordedTick", "ReplayResult", "ReplaySource",
    "ReplayStep", "Replayer", "RunStats", "apply_overrides", "compare_message",
    "first_difference", "parse_assignments", "run_replay",
]
