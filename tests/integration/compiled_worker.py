"""Worker of test_compiled_core.py: digests of closed-loop runs in this process's build.

    python tests/integration/compiled_worker.py SECONDS MODE[,MODE...] [SCENARIO ...]

Prints one JSON object: the build (hfmcd.BUILD), the built core's fingerprint, and for
each scenario and mode the SHA-256 of the repr of every period's TickOutput (repr of a
float is the shortest text that reads back to the same double, so equal digests mean the
outputs are equal bit for bit) with the number of periods.
"""

from __future__ import annotations

import hashlib
import json
import sys

import hfmcd
from hfmcd.core import CoreConfig, build_core
from hfmcd.record.fingerprint import core_fingerprint
from hfmcd.sim.closedloop import run_closed_loop
from hfmcd.sim.scenarios import SCENARIOS
from hfmcd.types import AssistMode


def main(argv: list[str]) -> None:
    seconds = float(argv[0])
    modes = [AssistMode[m.upper()] for m in argv[1].split(",")]
    names = argv[2:] or sorted(SCENARIOS)
    config = CoreConfig()
    runs = {}
    for name in names:
        for mode in modes:
            h = hashlib.sha256()
            n = 0
            for sample in run_closed_loop(SCENARIOS[name], config, mode, duration_s=seconds):
                h.update(repr(sample.output).encode())
                n += 1
            runs[f"{name}/{mode.name}"] = [h.hexdigest(), n]
    print(json.dumps({"build": hfmcd.BUILD, "fingerprint": core_fingerprint(build_core(config)), "runs": runs}))


if __name__ == "__main__":
    main(sys.argv[1:])
