"""`hfmcd replay --check` and the record's core fingerprint (issue 6): a record from a machine
whose libraries built the core to other coefficients is named as such, not only by its
first differing tick."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from test_replay_support import hfmcd, make_record, metadata_of, rewrite

from hfmcd.core import build_core
from hfmcd.params.mapping import core_config
from hfmcd.record.fingerprint import core_fingerprint
from hfmcd.replay import ReplaySource, run_replay


@pytest.fixture(scope="module")
def tour(tmp_path_factory) -> Path:
    # 2.5 s: it arms at 1 s, so the torques after that are the assist's (nonzero)
    return make_record(tmp_path_factory.mktemp("tour"), "tour", duration_s=2.5)


@pytest.fixture(scope="module")
def here(tour) -> dict[str, str]:
    """The fingerprint of the core this machine builds from the record's parameters (what
    the daemon's `core` metadata holds when the record is made here)."""
    with ReplaySource(tour) as src:
        return core_fingerprint(build_core(core_config(src.params)))


@pytest.fixture(scope="module")
def elsewhere(here) -> dict[str, str]:
    """What the vcan VM's record would carry: other coefficients (its emulated CPU rounds
    differently), the same code."""
    return {**here, "coefficients": "0" * 64, "cpu": "QEMU TCG CPU; sse4_2"}


def _active_tick(path: Path) -> int:
    """A tick whose left torque command is nonzero (to nudge by one ulp)."""
    from hfmcd.record import open_record

    with open_record(path) as r:
        for topic, _t, data in r.raw_messages(("/command",)):
            obj = json.loads(data)
            if obj["torque_l_nm"] != 0.0:
                return int(obj["tick"])
    raise AssertionError("no tick with torque in the record")


def _with(tour: Path, dst: Path, fingerprint: dict[str, str] | None, nudge_tick: int | None = None) -> Path:
    """The tour with `fingerprint` as its `core` metadata (None: none, as an earlier
    version wrote) and, optionally, one recorded torque one ulp off (what a machine with
    other coefficients records)."""
    def nudge(topic, t_ns, data):
        if nudge_tick is not None and topic == "/command" and json.loads(data)["tick"] == nudge_tick:
            obj = json.loads(data)
            obj["torque_l_nm"] = math.nextafter(obj["torque_l_nm"], math.inf)
            return [(topic, t_ns, json.dumps(obj, separators=(",", ":")).encode())]
        return None
    return rewrite(tour, dst, nudge, metadata={"core": fingerprint})


def test_a_record_from_another_machine_says_so_when_the_check_fails(tour, elsewhere, tmp_path):
    k = _active_tick(tour)
    res = run_replay(_with(tour, tmp_path / "vm.mcap", elsewhere, k), check=True)
    assert not res.ok and res.fingerprint_matches is False
    assert res.failure.startswith("the record's core fingerprint differs")
    assert "discretised coefficients differ" in res.failure and "bit-exactness is not expected" in res.failure
    assert "cpu QEMU TCG CPU; sse4_2 here" in res.failure          # what differs is shown
    assert f"first difference: tick {k}: /command.torque_l_nm differs" in res.failure
    # the generic "looks like another machine" guess gives way to the fingerprint's answer
    assert not any("the mark of a record" in n for n in res.notes)
    rc, out, err = hfmcd("replay", "--check", str(tmp_path / "vm.mcap"))
    assert rc == 1 and "bit-exactness is not expected" in err and err.count("\n") == 1


def test_another_machine_whose_outputs_agree_still_passes_with_a_note(tour, elsewhere, tmp_path):
    res = run_replay(_with(tour, tmp_path / "vm-equal.mcap", elsewhere), check=True)
    assert res.ok and res.fingerprint_matches is False
    assert any("fingerprint differs" in n for n in res.notes)


def test_the_same_fingerprint_makes_a_difference_a_real_one(tour, here, tmp_path):
    k = _active_tick(tour)
    res = run_replay(_with(tour, tmp_path / "here.mcap", here, k), check=True)
    assert not res.ok and res.fingerprint_matches is True and res.fingerprint is None
    assert res.failure.startswith(f"tick {k}: /command.torque_l_nm differs")
    assert any("yet the record's core was built to the same coefficients" in n for n in res.notes)
    assert run_replay(_with(tour, tmp_path / "here-ok.mcap", here), check=True).ok


def test_another_build_is_named_by_its_code(tour, here, tmp_path):
    other = {**here, "code": "f" * 64}
    k = _active_tick(tour)
    res = run_replay(_with(tour, tmp_path / "build.mcap", other, k), check=True)
    assert not res.ok and "the core's code differs" in res.failure
    assert "coefficients differ" not in res.failure


def test_a_what_if_compares_code_only(tour, here, tmp_path):
    # --set changes the coefficients on purpose: no fingerprint note for that
    res = run_replay(_with(tour, tmp_path / "wi.mcap", here), overrides={"attenuation.B_d": 40.0})
    assert res.fingerprint is None and res.fingerprint_matches is True


def test_a_record_without_a_fingerprint_is_checked_as_before(tour, tmp_path):
    k = _active_tick(tour)
    old = _with(tour, tmp_path / "old.mcap", None, k)
    assert "core" not in metadata_of(old)
    res = run_replay(old, check=True)
    assert not res.ok and res.fingerprint_matches is None and res.fingerprint is None
    assert res.failure.startswith(f"tick {k}: ")
    assert any("the mark of a record" in n for n in res.notes)    # the old guess, as before


def test_out_carries_the_fingerprint_of_the_core_that_replayed_it(tour, here, tmp_path):
    out = tmp_path / "out.mcap"
    run_replay(tour, out=out)
    assert metadata_of(out)["core"] == here
    again = run_replay(out, check=True)
    assert again.ok and again.fingerprint_matches is True


def test_the_daemon_records_the_fingerprint_of_its_core(tour, here):
    assert metadata_of(tour).get("core") == here
    res = run_replay(tour, check=True)
    assert res.ok and res.fingerprint_matches is True
