"""`hfmcd replay`: the core re-run on recorded inputs is exact, a changed input is caught at
its tick, run-time parameter changes are replayed at theirs, and what-if replays move the
outputs the way the theory says (docs/replay.md)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_replay_support import (
    SLOPE_PARAMS,
    assert_one_line_error,
    cut,
    edit_tick,
    hfmcd,
    make_record,
    metadata_of,
    rewrite,
    slope_scenario,
)

from hfmcd.errors import ParameterError, RecordError
from hfmcd.params.tunables import TUNABLES
from hfmcd.record import open_record
from hfmcd.record.mcapfile import McapFile
from hfmcd.replay import ReplaySource, Replayer, run_replay
from hfmcd.sim.rider import PushStrokes
from hfmcd.types import AssistMode

TOUR_S = 5.0          # arms at 1 s, strokes (assisted, below the overspeed): ~2500 ticks


@pytest.fixture(scope="module")
def tour(tmp_path_factory) -> Path:
    return make_record(tmp_path_factory.mktemp("tour"), "tour", duration_s=TOUR_S)


@pytest.fixture(scope="module")
def slope(tmp_path_factory) -> Path:
    params = TUNABLES.defaults().with_changes(SLOPE_PARAMS)
    return make_record(tmp_path_factory.mktemp("slope"), slope_scenario(), params=params)


def _count(path: Path, topic: str) -> int:
    with open_record(path) as r:
        return sum(1 for _ in r.raw_messages([topic]))


def _active_tick(path: Path) -> int:
    """A tick in the middle of the armed part of the record, with the motors valid."""
    with open_record(path) as r:
        armed = [m.data["tick"] for m in r.messages(["/safety"]) if m.data["state"] == "ACTIVE"]
    return armed[0] + 300


# -- exact replay ---------------------------------------------------------------------------

def test_a_recorded_tour_replays_bit_for_bit(tour):
    res = run_replay(tour, check=True)
    assert res.ok and res.failure is None, res.text()
    assert res.ticks == _count(tour, "/tick") and res.first_tick == 0
    assert res.first_difference is None and not res.truncated
    # the replay saw the safety transitions the daemon made (arming, the shutdown's stop)
    assert [s for _, s, _ in res.replayed.transitions][:2] == ["ACTIVE", "SAFE_STOP"]


def test_hfmcd_replay_check_passes_with_exit_status_0(tour):
    rc, out, err = hfmcd("replay", "--check", str(tour))
    assert rc == 0, err
    assert "check passed: every /command, /state and /safety equals the record bit for bit" in out


def test_one_changed_input_fails_the_check_at_that_tick(tour, tmp_path):
    k = _active_tick(tour)
    bad = rewrite(tour, tmp_path / "bad.mcap", edit_tick(k, "encoder_count_l", lambda n: (n + 1) % 65536))
    res = run_replay(bad, check=True)
    assert not res.ok
    assert res.first_difference is not None and res.first_difference.tick == k
    assert res.first_difference.field, "the differing field is named"
    assert res.failure.startswith(f"tick {k}: /")
    rc, out, err = hfmcd("replay", "--check", str(bad))
    assert rc == 1
    assert f"check failed: tick {k}: /" in err and "recorded" in err and "replayed" in err


def test_an_unchanged_rewrite_still_passes(tour, tmp_path):
    """The rewriting itself (new chunks, same messages) changes nothing: so the test above
    fails because of the one changed count, not because of the copy."""
    same = rewrite(tour, tmp_path / "same.mcap", lambda *_: None)
    assert run_replay(same, check=True).ok


def test_a_dropped_batch_fails_the_check_naming_the_missing_tick(tour, tmp_path):
    k = _active_tick(tour)

    def drop(topic, t_ns, data):
        if topic in ("/tick", "/command", "/state", "/safety") and json.loads(data)["tick"] == k:
            return []
        return None

    gap = rewrite(tour, tmp_path / "gap.mcap", drop)
    res = run_replay(gap, check=True)
    assert not res.ok and res.failure == f"tick {k}: tick {k} missing from the record (dropped or damaged)"
    loose = run_replay(gap)            # without --check: goes on, and says why it is inexact
    assert loose.ticks == _count(tour, "/tick") - 1
    assert any(f"tick {k} missing" in n and f"not exact after tick {k - 1}" in n for n in loose.notes)


def test_a_truncated_record_replays_to_its_last_complete_chunk(tour, tmp_path):
    size = tour.stat().st_size
    short = cut(tour, tmp_path / "cut.mcap", size * 6 // 10)
    res = run_replay(short, check=True)
    assert res.ok, res.text()
    assert res.truncated and 0 < res.ticks < _count(tour, "/tick")
    assert any("truncated" in n and f"up to tick {res.last_tick}" in n for n in res.notes)
    rc, out, err = hfmcd("replay", "--check", str(short))
    assert rc == 0 and "truncated" in out and "check passed" in out


def test_a_record_cut_inside_the_last_batch_is_not_a_difference(tour, tmp_path):
    """The file ends with a complete chunk that holds a /tick but not its /command and
    /state (they were in the chunk the crash cut off): that tick is not compared."""
    k = _active_tick(tour)
    whole = tmp_path / "whole.mcap"
    f = McapFile(whole, metadata=metadata_of(tour), chunk_size=64 * 1024)
    boundary = None
    with open_record(tour) as r:
        for topic, t_ns, data in r.raw_messages():
            f.add(topic, t_ns, data)
            if topic == "/tick" and json.loads(data)["tick"] == k:
                f.flush()                   # the chunk ends right after /tick k
                boundary = f.tell()
    f.finish()
    short = cut(whole, tmp_path / "short.mcap", boundary + 100)   # and the next chunk is cut off
    res = run_replay(short, check=True)
    assert res.ok, res.text()
    assert res.truncated and res.last_tick == k
    assert f"tick {k}: its batch is cut off, not compared" in res.notes


# -- parameters -----------------------------------------------------------------------------

def test_set_is_validated_by_the_schema(tour):
    for sets, words in (({"attenuation.B_dd": "40"}, "unknown parameter (did you mean attenuation.B_d?)"),
                        ({"attenuation.B_d": "400"}, "attenuation.B_d = 400.0: must be a number in [0.0, 200.0]"),
                        ({"loop.rate_hz": "250"}, "cannot be changed in a replay")):
        with pytest.raises(ParameterError) as e:
            run_replay(tour, overrides=sets)
        assert words in str(e.value)
    rc, out, err = hfmcd("replay", str(tour), "--set", "attenuation.B_d=400")
    assert rc == 78
    assert_one_line_error(rc, err, "attenuation.B_d = 400.0")


def test_a_parameter_the_core_does_not_use_leaves_the_replay_exact(tour):
    res = run_replay(tour, overrides={"bus.bitrate": "500000"}, check=True)
    assert res.ok and any("not used by the core" in n for n in res.notes)


def test_run_time_parameter_changes_are_replayed_at_their_ticks(tmp_path):
    """A live change (the assist ratio, while pushing) and a standby change that restarts
    estimation (the lateral type, before arming), made through the daemon's own service:
    the replay must apply each at the tick the record names, or the check fails there."""
    from test_service_support import Served, level

    s = Served(tmp_path, level("strokes", PushStrokes(peak_nm=18.0, start_s=2.0)), record=True,
               mode=AssistMode.CONVENTIONAL)
    try:
        s.run_for(0.3)
        standby_tick = s.ask("param.set", name="lateral.type", value=2)["from_tick"]
        s.run_for(2.3)                  # armed 1 s after the change, pushing from 2 s
        assert s.outputs[-1].safety.state.name == "ACTIVE"
        live_tick = s.ask("param.set", name="feedforward.alpha", value=0.8)["from_tick"]
        s.run_for(0.5)
        path = Path(s.finish().record_path)
    finally:
        s.close()
    res = run_replay(path, check=True)
    assert res.ok, res.text()
    assert [(c.tick, c.restarted) for c in res.applied] == [(standby_tick, True), (live_tick, False)]

    # without the /params entries, the replay differs first exactly at the first change
    bare = rewrite(path, tmp_path / "bare.mcap", lambda topic, *_: [] if topic == "/params" else None)
    res = run_replay(bare, check=True)
    assert not res.ok and res.first_difference.tick == standby_tick, res.failure

    # --set of a parameter that was changed at run time: the recorded change is not applied
    res = run_replay(path, overrides={"feedforward.alpha": "1.5"})
    assert [c.tick for c in res.ignored] == [live_tick]
    assert res.first_difference.tick == live_tick    # the record ran with 0.8 from there


# -- what-if ----------------------------------------------------------------------------------

def test_a_larger_attenuation_damping_pushes_harder_against_gravity_uphill(slope):
    """Open loop, the same recorded motion: the forward attenuation's torque is
    B_d·(ω_n − θ̇) (J_d = 0, (4.1)), with ω_n and θ̇ fixed by the record, so doubling B_d
    must double the uphill counter-torque. The ratio is exactly linear wherever the
    replayed torque leaves the safety decisions and controller resets as recorded; 5 %
    allows for the ticks where the larger torque changes them (the limiter flag)."""
    base = run_replay(slope)
    assert base.first_difference is None, base.text()   # the record itself replays exactly
    rec = base.replayed
    assert rec.uphill_ticks * rec.dt > 3.0, "the record holds no armed climb"
    assert "ACTIVE" in {s for _, s, _ in rec.transitions}
    what_if = run_replay(slope, overrides={"attenuation.B_d": "40"})
    new = what_if.replayed
    assert rec.uphill_attenuation_mean_nm > 1.0, "forward (uphill) counter-torque expected"
    assert new.uphill_attenuation_mean_nm > rec.uphill_attenuation_mean_nm
    assert new.uphill_attenuation_mean_nm / rec.uphill_attenuation_mean_nm == pytest.approx(2.0, rel=0.05)
    # open loop: the recorded chair did not move differently, so speed and pitch are the record's
    assert (new.peak_speed_m_s, new.mean_speed_m_s, new.peak_pitch_rad) == \
        (rec.peak_speed_m_s, rec.mean_speed_m_s, rec.peak_pitch_rad)
    assert what_if.first_difference.channel == "/command"
    text = what_if.text()
    assert "attenuation.B_d = 40.0 (recorded 20.0)" in text and "mean attenuation torque uphill" in text


def test_out_writes_a_record_that_replays_and_checks(slope, tmp_path):
    out = tmp_path / "what-if.mcap"
    rc, text, err = hfmcd("replay", str(slope), "--set", "attenuation.B_d=40", "--out", str(out))
    assert rc == 0, err
    assert f"written: {out}" in text
    with open_record(out) as r, open_record(slope) as s:
        assert [d for _, _, d in r.raw_messages(["/tick"])] == [d for _, _, d in s.raw_messages(["/tick"])]
        meta = r.metadata()
        assert json.loads(meta["params"]["json"])["attenuation.B_d"] == 40.0
        assert json.loads(meta["replay"]["set"]) == {"attenuation.B_d": 40.0}
    assert run_replay(out, check=True).ok
    # a replay never overwrites a file
    rc, _, err = hfmcd("replay", str(slope), "--out", str(out))
    assert_one_line_error(rc, err, str(out), "exists")


def test_the_replayer_steps_tick_by_tick(slope):
    """The parts for tests and tools: ReplaySource + Replayer give the loop's record shapes."""
    with ReplaySource(slope) as src:
        rep = Replayer(src.params)
        for rec in src.ticks():
            step = rep.step(rec)
            assert json.loads(rec.command) == step.command
            if rec.tick == 600:
                break


# -- files that are not records ------------------------------------------------------------------

@pytest.mark.parametrize("content, words", [
    (b"", "empty file"),
    (b"hello, not a record\n", "not an MCAP file"),
    (b"\x89MCAP0\r\n" + b"\x00" * 64, "corrupt"),
    (b"\x89MCAP0\r\n", "no 'params' metadata"),          # the magic, then nothing
])
def test_files_that_are_not_records_get_one_line(tmp_path, content, words):
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    rc, _, err = hfmcd("replay", "--check", str(p))
    assert_one_line_error(rc, err, str(p), words)


def test_a_record_of_frames_only_is_not_replayable(tmp_path):
    """An MCAP file of python-can's (can_logger): valid, but no /tick and no parameters."""
    import can

    from hfmcd.record.canio import McapCanWriter

    p = tmp_path / "frames.mcap"
    w = McapCanWriter(str(p))
    w.on_message_received(can.Message(arbitration_id=0x101, data=b"\x01\x02", is_extended_id=False))
    w.stop()
    rc, _, err = hfmcd("replay", str(p))
    assert_one_line_error(rc, err, str(p), "no 'params' metadata")


def test_a_missing_file_gets_one_line(tmp_path):
    rc, _, err = hfmcd("replay", str(tmp_path / "none.mcap"))
    assert_one_line_error(rc, err, "none.mcap", "cannot open")


def test_a_record_cut_before_its_first_tick_gets_one_line(tour, tmp_path):
    short = cut(tour, tmp_path / "head.mcap", 2000)       # header and part of the metadata
    rc, _, err = hfmcd("replay", str(short))
    assert_one_line_error(rc, err, str(short))
    with pytest.raises(RecordError):
        run_replay(short)


# -- reading ahead in a second process ----------------------------------------------------------

def test_reading_ahead_in_a_second_process_replays_the_same(tour):
    near = run_replay(tour, check=True, prefetch=False)
    ahead = run_replay(tour, check=True, prefetch=True)
    assert ahead.ok and (ahead.ticks, ahead.last_tick) == (near.ticks, near.last_tick)
    assert ahead.replayed == near.replayed


def test_a_bad_tick_read_ahead_comes_back_as_one_line(tour, tmp_path):
    k = _active_tick(tour)

    def spoil(topic, t_ns, data):
        if topic == "/tick" and json.loads(data)["tick"] == k:
            return [(topic, t_ns, data.replace(b'"encoder_count_l":', b'"encoder_count_x":'))]
        return None

    bad = rewrite(tour, tmp_path / "spoilt.mcap", spoil)
    for prefetch in (False, True):
        with pytest.raises(RecordError) as e:
            run_replay(bad, prefetch=prefetch)
        assert str(e.value).startswith(f"{bad}: /tick at t_ns ") and "encoder_count_x" in str(e.value)


def test_a_last_bits_difference_is_named_as_such(tour, tmp_path):
    """A recorded output one ulp off (as a record from a machine whose libraries discretise
    the blocks with other rounding gives): the check fails there and says what it looks like."""
    import math

    k = _active_tick(tour)

    def nudge(topic, t_ns, data):
        if topic == "/command" and json.loads(data)["tick"] == k:
            obj = json.loads(data)
            obj["torque_l_nm"] = math.nextafter(obj["torque_l_nm"], math.inf)
            return [(topic, t_ns, json.dumps(obj, separators=(",", ":")).encode())]
        return None

    res = run_replay(rewrite(tour, tmp_path / "ulp.mcap", nudge), check=True)
    assert not res.ok and res.first_difference.tick == k
    assert res.first_difference.field == "torque_l_nm"
    assert any("the first difference is in the last bits" in n for n in res.notes)
    # a changed input gives no such note: its difference is not a rounding
    bad = rewrite(tour, tmp_path / "bad.mcap", edit_tick(k, "encoder_count_l", lambda n: (n + 1) % 65536))
    assert not any("last bits" in n for n in run_replay(bad, check=True).notes)
