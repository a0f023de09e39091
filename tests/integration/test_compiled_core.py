"""The compiled core computes what the source computes, bit for bit (setup.py, hfmcd/accel.py).

The same closed-loop runs (the simulated chair and the core, every scenario, three assist
modes) in two processes: one with this build, one with ``HFMCD_PURE=1`` (every compiled
module imported from its .py). Their outputs must be equal to the last bit in every period,
and the core's fingerprint the same (a record made by one replays with ``--check`` in the
other). Where the core is not compiled (a machine without a C compiler) there is nothing
to compare and the test says so; `.ci/run` refuses a build that is not compiled, so CI
always compares.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import hfmcd

WORKER = Path(__file__).with_name("compiled_worker.py")
ROOT = Path(__file__).resolve().parents[2]

needs_compiled = pytest.mark.skipif(hfmcd.BUILD != "compiled",
                                    reason=f"the core is not compiled here (hfmcd.BUILD = {hfmcd.BUILD!r})")


def _run(pure: bool, *args: str) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "HFMCD_PURE"}
    if pure:
        env["HFMCD_PURE"] = "1"
    out = subprocess.run([sys.executable, str(WORKER), *args], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=1800)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


def _compare(*args: str) -> None:
    compiled, pure = _run(False, *args), _run(True, *args)
    assert compiled["build"] == "compiled"
    assert pure["build"] == "pure (HFMCD_PURE)"
    assert compiled["fingerprint"] == pure["fingerprint"]
    assert compiled["runs"].keys() == pure["runs"].keys()
    differ = [k for k in compiled["runs"] if compiled["runs"][k] != pure["runs"][k]]
    assert not differ, f"compiled and pure outputs differ in {differ}"
    assert all(n > 0 for _, n in compiled["runs"].values())


@needs_compiled
def test_compiled_and_pure_cores_agree_bit_for_bit():
    _compare("6", "conventional,sensorless,one_hand")


@needs_compiled
@pytest.mark.slow
def test_compiled_and_pure_cores_agree_over_whole_scenarios():
    _compare("1000", "conventional,sensorless,one_hand")
