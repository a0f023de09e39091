"""The built core's fingerprint (hfmcd.record.fingerprint): stable for the same numbers,
changed by one ulp of one coefficient, and the sentences a replay prints."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import hfmcd
from hfmcd import core as core_module
from hfmcd.core import Core, CoreConfig, build_core
from hfmcd.record.fingerprint import (
    coefficients_sha256,
    code_sha256,
    compare_fingerprints,
    core_fingerprint,
)
from hfmcd.record.metadata import standard_metadata

CORE = build_core(CoreConfig())


def test_the_same_core_gives_the_same_hash_in_another_process() -> None:
    # no ids, no set or dict order, no hash seed in it: a fresh interpreter (another
    # PYTHONHASHSEED) builds and hashes the same numbers
    code = ("from hfmcd.core import CoreConfig, build_core; from hfmcd.record.fingerprint import "
            "coefficients_sha256; print(coefficients_sha256(build_core(CoreConfig())))")
    root = str(Path(hfmcd.__file__).resolve().parent.parent)     # this tree's hfmcd, not another
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONHASHSEED": "12345", "PYTHONPATH": root}, cwd=root)
    assert out.stdout.strip() == coefficients_sha256(CORE)


def _fresh_core() -> Core:
    """A core whose blocks are all built anew, shared with no other core. (Not a deepcopy:
    a compiled Core, hfmcd/accel.py, cannot be copied.) The block cache is emptied before
    and after, so that no other test gets these blocks."""
    core_module._make.cache_clear()
    try:
        return Core(CoreConfig())
    finally:
        core_module._make.cache_clear()


def test_blocks_shared_through_the_cache_hash_as_fresh_ones() -> None:
    # found by CI: a core built after another one reuses its blocks (the core's block
    # cache), and a walk that skipped objects it had met before hashed the sharing, not
    # the numbers; a core whose blocks are all fresh must hash the same
    fresh = _fresh_core()
    assert fresh.speed is not CORE.speed
    assert coefficients_sha256(fresh) == coefficients_sha256(CORE)
    assert coefficients_sha256(Core(CoreConfig())) == coefficients_sha256(CORE)


def test_one_ulp_in_one_coefficient_changes_it() -> None:
    other = _fresh_core()
    a = list(other.speed._a)
    a[0] = math.nextafter(a[0], math.inf)
    other.speed._a = tuple(a)
    assert coefficients_sha256(other) != coefficients_sha256(CORE)
    other.speed._a = CORE.speed._a
    assert coefficients_sha256(other) == coefficients_sha256(CORE)


def test_another_configuration_changes_it() -> None:
    assert coefficients_sha256(build_core(CoreConfig(dt=0.004))) != coefficients_sha256(CORE)


def test_the_metadata_record_is_strings_with_the_code_and_the_machine() -> None:
    meta = standard_metadata(params={"a": 1}, core=CORE)
    fp = meta["core"]
    assert fp == core_fingerprint(CORE)
    assert set(fp) == {"coefficients", "code", "numpy", "scipy", "python", "machine", "cpu"}
    assert all(isinstance(v, str) and v for v in fp.values())
    assert fp["code"] == code_sha256() and len(fp["coefficients"]) == 64
    assert "core" not in standard_metadata(params={"a": 1})


def test_compare_says_nothing_when_equal_or_unknown() -> None:
    here = core_fingerprint(CORE)
    assert compare_fingerprints(dict(here), here) is None
    assert compare_fingerprints(None, here) is None
    assert compare_fingerprints({}, here) is None


def test_compare_names_what_differs() -> None:
    here = core_fingerprint(CORE)
    vm = {**here, "coefficients": "0" * 64, "cpu": "QEMU TCG; sse4_2"}
    text = compare_fingerprints(vm, here)
    assert text is not None and text.startswith("the record's core fingerprint differs")
    assert "discretised coefficients differ" in text and f"cpu QEMU TCG; sse4_2 here {here['cpu']}" in text
    assert text.endswith("bit-exactness is not expected") and "code differs" not in text
    build = compare_fingerprints({**here, "code": "f" * 64}, here)
    assert build is not None and "the core's code differs" in build and "coefficients" not in build
