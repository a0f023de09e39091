"""The control service on a running daemon: status, parameters changed at run time (next
tick's behaviour, `/params` in the record, persistence only through ``param save``), every
refusal of ``param set``, profiles, mode, reset and stop. Simulated chair, simulated clock,
the real ControlServer on a Unix socket; clients through ControlClient and ``hfmcd ...``.
"""

from __future__ import annotations

import json
import os

import pytest

from hfmcd.control import LateralPositionType
from hfmcd.core import build_core
from hfmcd.errors import ConfigError
from hfmcd.ipc.client import RequestRefused
from hfmcd.params.mapping import core_config
from hfmcd.params.schema import When
from hfmcd.params.store import load_run_params
from hfmcd.params.tunables import TUNABLES
from hfmcd.runtime.daemon import DaemonOptions, Session
from hfmcd.sim.rider import HandsOff
from hfmcd.sim.truth import simulated_calibration
from hfmcd.types import AssistMode, MotorMode, SafetyState

from test_service_support import level, pushing, served  # noqa: F401 - served is a fixture


# -- status --------------------------------------------------------------------------------

def test_status_reports_the_running_loop(served):
    s = served(record=True)
    pushing(s)
    rc, out, err = s.cli("status", "--json")
    assert (rc, err) == (0, "")
    st = json.loads(out)
    assert st["state"] == "ACTIVE" and st["assist_mode"] == "CONVENTIONAL" and st["faults"] == []
    assert st["tick"] >= 500                                   # start-up takes 1 s of 2 ms periods
    assert all(n["fresh"] and n["ticks_since_valid"] == 0 and n["valid"] > 500 and n["rejected"] == 0
               for n in st["nodes"].values()), st["nodes"]
    assert st["loop"]["rate_hz"] == 500.0 and st["loop"]["ticks"] >= st["tick"]
    assert st["record"]["file"].endswith(".mcap") and st["record"]["drops"] == 0
    assert st["ipc"]["clients"] == 1 and st["ipc"]["requests"] == 1
    assert st["estimate"]["speed_m_s"] > 0.0                  # the rider is pushing
    rc, text, _ = s.cli("status")
    assert rc == 0 and text.startswith("state: ACTIVE    assist: CONVENTIONAL\nfaults: none\n")


def test_status_names_an_active_fault_with_its_reason(served):
    s = served("standstill", mode=AssistMode.CONVENTIONAL)
    s.armed()
    s.chair.source.fault_bits[0] = 1
    s.until(lambda o: o.safety.state == SafetyState.FAULT, 1.0, "FAULT")
    st = s.ask("status")
    assert st["state"] == "FAULT" and st["faults"][0]["code"] == "MOTOR_L_FAULT"
    assert st["faults"][0]["reason"].startswith("MOTOR_L reports a fault")


# -- a change at run time --------------------------------------------------------------------

def test_a_lowered_torque_limit_holds_from_the_next_tick_and_is_recorded(served):
    s = served(record=True)
    pushing(s)
    before = s.tick
    got = s.ask("param.set", name="limits.max_torque_nm", value=3.0)
    assert got == {"name": "limits.max_torque_nm", "old": 30.0, "value": 3.0, "changed": True,
                   "from_tick": got["from_tick"]}
    first = got["from_tick"]
    s.run_for(0.5)
    # the push was above 5 N·m a wheel when asked; the limit holds from exactly `first` on
    assert max(abs(s.output_of(first - 1).torque_l_nm), abs(s.output_of(first - 1).torque_r_nm)) > 3.0
    after = [o for o in s.outputs if o.tick >= first]
    assert all(abs(o.torque_l_nm) <= 3.0 and abs(o.torque_r_nm) <= 3.0 for o in after)
    assert any(o.limited for o in after)
    assert first > before and s.loop.core.config.max_torque_nm == 3.0
    assert s.outputs[-1].safety.state == SafetyState.ACTIVE    # a live change does not disturb the assist
    params = s.records("/params")
    assert params == [{"tick": first, "source": "param.set", "accepted": True, "restarted_estimation": False,
                       "changes": {"limits.max_torque_nm": {"old": 30.0, "new": 3.0}},
                       "peer_uid": os.getuid(), "peer_pid": os.getpid()}]
    commands = {d["tick"]: d for d in s.records("/command")}
    assert abs(commands[first]["torque_l_nm"]) <= 3.0 < abs(commands[first - 1]["torque_l_nm"])


def test_the_assist_ratio_scales_the_feedforward_from_the_next_tick(served):
    """The feedforward is α·x, x the lagged rim torque in the filter's state (4.2): a live
    change keeps x, so the contribution of the first period with the new α is exactly
    0.5·x (times the tip-over factor the core applies), against 1.5·x the period before."""
    s = served()
    pushing(s)
    first = s.ask("param.set", name="feedforward.alpha", value=0.5)["from_tick"]
    s.step()
    for tick, alpha in ((first - 1, 1.5), (first, 0.5)):
        x = s.state_after(tick - 1).feedforward.left[0]       # what this period's output is made of
        c = s.output_of(tick).contributions
        assert x > 5.0, "not in a push stroke"
        assert c.feedforward_l_nm == alpha * x * c.tipover_factor, tick


def test_a_saved_change_survives_a_restart_and_an_unsaved_one_does_not(served, tmp_path):
    etc = tmp_path / "hfmcd.yaml"
    etc.write_text("limits.max_torque_rate_nm_s: 250\n")
    etc_params, params = load_run_params(etc, tmp_path / "state", TUNABLES)
    s = served(params=params, etc_params=etc_params)
    s.armed()
    assert s.ask("param.set", name="feedforward.alpha", value=1.2)["changed"]
    saved = s.ask("param.save")
    assert saved["path"] == str(tmp_path / "state" / "params.yaml") and saved["parameters"] == 1
    assert s.ask("param.set", name="limits.max_torque_nm", value=20.0)["changed"]   # not saved
    s.finish()
    text = (tmp_path / "state" / "params.yaml").read_text()
    assert "alpha: 1.2" in text and "max_torque_rate" not in text     # only what differs from the file
    etc2, restarted = load_run_params(etc, tmp_path / "state", TUNABLES)
    assert etc2 == etc_params
    assert restarted["feedforward.alpha"] == 1.2                       # saved: kept
    assert restarted["limits.max_torque_nm"] == 30.0                   # not saved: the default
    assert restarted["limits.max_torque_rate_nm_s"] == 250.0           # the configuration file
    session = Session(DaemonOptions(params=restarted, sim_scenario="level"))
    try:
        assert session.loop.core.config.feedforward.alpha == 1.2
        assert session.loop.core.config.max_torque_nm == 30.0
    finally:
        session.close()


def test_a_bad_saved_file_refuses_the_start(tmp_path):
    (tmp_path / "params.yaml").write_text("feedforward:\n  alpha: 9\n")
    with pytest.raises(ConfigError) as info:
        load_run_params(tmp_path / "missing.yaml", tmp_path, TUNABLES)
    assert "missing.yaml does not exist" in str(info.value)     # an explicit --config must exist
    with pytest.raises(ConfigError) as info:
        load_run_params(None, tmp_path, TUNABLES)
    assert str(info.value) == f"{tmp_path / 'params.yaml'} line 2: feedforward.alpha = 9: must be a number in [0.0, 3.0]"


def test_param_list_and_diff_show_a_change(served):
    s = served()
    s.ask("param.set", name="limits.max_torque_nm", value=12)
    rc, out, _ = s.cli("param", "list", "--json")
    rows = {r["name"]: r for r in json.loads(out)}
    assert rc == 0 and list(rows) == [spec.name for spec in TUNABLES]
    assert rows["limits.max_torque_nm"]["value"] == 12.0 and rows["limits.max_torque_nm"]["default"] == 30.0
    rc, out, _ = s.cli("param", "diff")
    lines = {line.split()[1]: line.split() for line in out.splitlines()}
    assert rc == 0 and lines.pop("limits.max_torque_nm") == ["*", "limits.max_torque_nm", "12", "N·m", "reference",
                                                             "30", "live"]
    # the rest: the simulated chair's calibration (its sensors' truth, not defaults)
    assert set(lines) == {k for k, v in simulated_calibration().items() if v != TUNABLES[k].default}
    rc, out, _ = s.cli("param", "get", "limits.max_torque_nm")
    assert rc == 0 and out.startswith("limits.max_torque_nm = 12 N·m  (default 30, range [1, 50], changes: live)")


def test_save_is_refused_without_a_state_directory(served):
    s = served(state_dir=None)
    with pytest.raises(RequestRefused) as info:
        s.ask("param.save")
    assert info.value.code == "refused" and "no state directory" in info.value.message


def test_every_live_parameter_keeps_the_state_layout():
    """Why a live change may keep ``loop.state``: no live parameter changes the layout of the
    core's state (the field types, tuple lengths, all the way down)."""
    base = TUNABLES.defaults()
    core = build_core(core_config(base))

    def shape(x):
        return (type(x).__name__, tuple(shape(y) for y in x)) if isinstance(x, tuple) else type(x).__name__

    live = [spec for spec in TUNABLES if spec.when is When.LIVE]
    assert len(live) >= 8
    for spec in live:
        value = spec.max if spec.max != base[spec.name] else spec.min
        try:
            changed = build_core(core_config(base.with_changes({spec.name: value})))
        except ValueError:  # a relation to another parameter (downhill < overspeed): try the other end
            changed = build_core(core_config(base.with_changes({spec.name: spec.min})))
        assert shape(changed.initial_state()) == shape(core.initial_state()), spec.name


def test_a_standby_change_swaps_the_lateral_block_and_restarts_the_startup_wait(served):
    s = served("standstill")                       # conventional assist, waiting in STANDBY
    s.run_for(0.6)
    got = s.ask("param.set", name="lateral.type", value=2)
    first = got["from_tick"]
    assert got["changed"] and isinstance(s.loop.core.lateral, LateralPositionType)
    # swapped at the end of period first - 1 (the hook runs inside it): what period first starts from
    old, new = s.state_after(first - 2), s.state_after(first - 1)
    assert type(new.lateral) is type(s.loop.core.lateral.initial_state()) is not type(old.lateral)
    assert s.output_of(first - 1).safety.state == SafetyState.STANDBY
    assert old.safety.ready_ticks > 250 and new.safety.ready_ticks == 0
    active = s.until(lambda o: o.safety.state == SafetyState.ACTIVE, 3.0, "ACTIVE")
    # 1 s of 2 ms periods again with the new configuration (period first is the 1st of the 500),
    # not the fewer than 250 the old one had left
    assert active.tick >= first + 499


# -- every refusal of param set -------------------------------------------------------------

@pytest.mark.parametrize("name, value, code, words", [
    ("limits.max_torque_nm", "60", "invalid_param", "limits.max_torque_nm = 60.0: must be a number in [1.0, 50.0] N·m"),
    ("limits.max_torque_nm", "strong", "invalid_param", "limits.max_torque_nm = 'strong': must be a number"),
    ("lateral.type", "1.5", "invalid_param", "lateral.type = '1.5': must be an integer in [0, 2]"),
    ("limits.max_torqe_nm", "10", "invalid_param", "unknown parameter (did you mean limits.max_torque_nm?)"),
    ("chair.J_theta", "10", "refused", "chair.J_theta may change only in STANDBY (now ACTIVE)"),
    ("loop.rate_hz", "250", "refused", "loop.rate_hz is read at start only"),
    ("safety.downhill_speed_m_s", "2.0", "invalid_param",
     "safety.downhill_speed_m_s = 2.0: does not fit the other parameters: downhill_speed_m_s = 2.0: must be < overspeed_m_s"),
])
def test_param_set_refusals_change_nothing_and_say_why(served, name, value, code, words):
    s = served(record=True)
    s.armed()
    core, params = s.loop.core, s.service.params
    rc, out, err = s.cli("param", "set", name, value)
    assert (rc, out) == (1, "")
    assert err.startswith(f"hfmcd param set: refused ({code}): ") and words in err, err
    assert s.loop.core is core and s.service.params is params
    s.run_for(0.1)
    assert s.outputs[-1].safety.state == SafetyState.ACTIVE
    (rec,) = s.records("/params")
    assert rec["accepted"] is False and words.split(": ")[-1] in rec["error"] and name in rec["changes"]


def test_param_set_of_the_wrong_type_over_json(served):
    s = served()
    with pytest.raises(RequestRefused) as info:
        s.ask("param.set", name="lateral.type", value=1.5)
    assert info.value.code == "invalid_param" and info.value.data == {
        "name": "lateral.type", "value": 1.5, "allowed": "must be an integer in [0, 2]"}
    with pytest.raises(RequestRefused) as info:
        s.ask("param.set", name="tipover.enabled", value=2)
    assert info.value.code == "invalid_param" and "tipover.enabled = 2: must be true or false" in info.value.message
    with pytest.raises(RequestRefused) as info:
        s.ask("param.set", name="feedforward.alpha", value=[1])
    assert info.value.code == "bad_request" and "argument 'value' must be a number, string or boolean" in info.value.message
    assert s.service.params == s.session.options.params     # nothing changed


# -- profiles ------------------------------------------------------------------------------

def test_profiles_load_whole_or_not_at_all(served, tmp_path):
    s = served("standstill", mode=AssistMode.OFF)
    s.run_for(0.2)
    s.ask("param.set", name="lateral.type", value=2)          # standby parameter
    s.ask("param.set", name="feedforward.alpha", value=1.0)   # live parameter
    assert s.ask("param.save_profile", name="anna")["path"] == str(tmp_path / "state" / "profiles" / "anna.yaml")
    s.ask("param.set", name="lateral.type", value=1)
    s.ask("param.set", name="feedforward.alpha", value=1.5)
    s.ask("mode", mode="conventional")
    s.armed()
    # in ACTIVE no profile loads: a rider's set is never swapped under the rider
    rc, _out, err = s.cli("param", "load", "anna")
    assert rc == 1 and "a rider profile loads only in STANDBY (now ACTIVE)" in err
    assert s.service.params["feedforward.alpha"] == 1.5 and s.service.params["lateral.type"] == 1
    # a profile with an out-of-range value is refused whole, naming key, value and range
    (tmp_path / "state" / "profiles" / "bad.yaml").write_text("feedforward.alpha: 1.1\nlimits.max_torque_nm: 99\n")
    with pytest.raises(RequestRefused) as info:
        s.ask("param.load_profile", name="bad")
    assert info.value.code == "invalid_param"
    assert "limits.max_torque_nm = 99: must be a number in [1.0, 50.0] N·m" in info.value.message
    assert s.service.params["feedforward.alpha"] == 1.5
    (tmp_path / "state" / "profiles" / "worse.yaml").write_text("feedforward.alpha: -1\nlimits.max_torque_nm: 99\n")
    with pytest.raises(RequestRefused) as info:
        s.ask("param.load_profile", name="worse")
    assert info.value.code == "invalid_param" and "2 problems in" in info.value.message
    assert s.service.params["feedforward.alpha"] == 1.5
    # not even a profile of live parameters only
    (tmp_path / "state" / "profiles" / "gentle.yaml").write_text("feedforward:\n  alpha: 0.8\n")
    with pytest.raises(RequestRefused) as info:
        s.ask("param.load_profile", name="gentle")
    assert info.value.code == "refused" and "loads only in STANDBY (now ACTIVE)" in info.value.message
    assert s.loop.core.config.feedforward.alpha == 1.5
    # back in STANDBY gentle, then anna load whole (on top of the configuration: alpha 1.0 and lateral 2)
    s.ask("mode", mode="off")
    s.until(lambda o: o.safety.state == SafetyState.STANDBY, 5.0, "STANDBY")
    got = s.ask("param.load_profile", name="gentle")
    assert got["changes"] == {"feedforward.alpha": {"old": 1.5, "new": 0.8}}
    got = s.ask("param.load_profile", name="anna")
    assert got["changes"] == {"feedforward.alpha": {"old": 0.8, "new": 1.0}, "lateral.type": {"old": 1, "new": 2}}
    assert isinstance(s.loop.core.lateral, LateralPositionType)
    assert s.ask("param.list_profiles") == ["anna", "bad", "gentle", "worse"]
    with pytest.raises(RequestRefused) as info:
        s.ask("param.load_profile", name="nobody")
    assert info.value.code == "refused" and "no rider profile 'nobody'" in info.value.message
    with pytest.raises(RequestRefused) as info:
        s.ask("param.save_profile", name="../etc/passwd")
    assert info.value.code == "invalid_param"


# -- mode, reset, stop ------------------------------------------------------------------------

def test_mode_by_name_from_the_next_tick(served):
    s = served()
    s.armed()
    got = s.ask("mode", mode="sensorless")
    assert got["mode"] == "SENSORLESS" and got["previous"] == "CONVENTIONAL"
    s.step()
    assert s.input_of(got["from_tick"] - 1).request.assist_mode == AssistMode.CONVENTIONAL
    assert s.input_of(got["from_tick"]).request.assist_mode == AssistMode.SENSORLESS
    with pytest.raises(RequestRefused) as info:
        s.ask("mode", mode="turbo")
    assert info.value.code == "invalid_param" and "mode = 'turbo': must be one of off, conventional" in info.value.message
    rc, out, _ = s.cli("mode", "off")
    assert rc == 0 and out == "assist mode off\n"
    s.until(lambda o: o.safety.state == SafetyState.SAFE_STOP, 0.1, "SAFE_STOP after assist off")


def test_reset_is_answered_after_the_next_tick_with_the_reason(served):
    rolling = level("rolling", HandsOff(), initial_speed_m_s=1.0)
    s = served(rolling, mode=AssistMode.CONVENTIONAL)
    assert s.ask("reset")["cleared"] is False                  # nothing latched yet
    s.chair.source.fault_bits[0] = 1                           # a motor fault while rolling
    s.until(lambda o: o.safety.state == SafetyState.FAULT, 1.0, "FAULT")
    s.chair.source.fault_bits[0] = 0
    rc, _out, err = s.cli("reset")
    assert rc == 1 and "refused (refused): reset refused: not at standstill (speed" in err, err
    assert s.outputs[-1].safety.state == SafetyState.FAULT
    # unpowered, the chair rolls to rest in about 6 s (fig. of the plant's rolling loss)
    s.until(lambda o: abs(o.estimate.velocity_m_s) < 0.001, 15.0, "at rest")
    s.run_for(1.0)
    asked = s.tick
    rc, out, _ = s.cli("reset")
    assert rc == 0 and out == "reset accepted at standstill: CLEAR_FAULT sent to the motors\n"
    assert s.outputs[-1].safety.state == SafetyState.STANDBY
    assert any(o.motor_mode == MotorMode.CLEAR_FAULT for o in s.outputs if o.tick > asked)


def test_stop_ends_the_session_with_a_controlled_stop(served):
    s = served()
    pushing(s)
    rc, out, _ = s.cli("stop")
    assert rc == 0 and out.startswith("stopping: ")
    assert s.service.stop_requested
    s.session.run(lambda: s.service.stop_requested)            # returns at once, after the shutdown
    assert s.session.summary.shutdown_state in ("STANDBY", "SAFE_STOP")
    assert s.loop.request.stop


# -- a bad configuration file ends `hfmcd run` with 78 ------------------------------------------

@pytest.mark.parametrize("text, words", [
    ("feedforward.alpah: 1.0\n", "unknown parameter 'feedforward.alpah' in {path} line 1 (did you mean feedforward.alpha?)"),
    ("limits:\n  max_torque_nm: strong\n", "{path} line 2: limits.max_torque_nm = 'strong': must be a number in [1.0, 50.0] N·m"),
    ("lateral.type: 5\n", "{path} line 1: lateral.type = 5: must be an integer in [0, 2]"),
])
def test_hfmcd_run_refuses_a_bad_configuration_with_exit_status_78(tmp_path, capsys, text, words):
    from hfmcd.cli.main import main

    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["run", "--sim", "level", "--config", str(path), "--no-record", "--duration", "0.1"]) == 78
    err = capsys.readouterr().err
    assert err.startswith("hfmcd run: configuration error: ") and words.format(path=path) in err, err
