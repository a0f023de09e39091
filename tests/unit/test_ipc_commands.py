"""The daemon side of the parameter commands: every refusal of `param set`, and the shape
of `param list --json` and `param diff`."""

from __future__ import annotations

import pytest

from hfmcd.errors import ParameterError
from hfmcd.ipc.commands import apply_changes, param_diff, param_get, param_list, param_set
from hfmcd.ipc.protocol import RequestRefused
from hfmcd.params.schema import ParamSpec, Schema, When

SCHEMA = Schema([
    ParamSpec("loop.rate_hz", float, 500.0, 20.0, 1000.0, "Hz", "loop rate", "loop", When.RESTART),
    ParamSpec("feedforward.alpha", float, 1.5, 0.0, 3.0, "", "assist ratio", "feedforward", When.LIVE),
    ParamSpec("chair.J_theta", float, 9.2, 0.5, 50.0, "kg·m²", "forward inertia", "chair", When.STANDBY),
    ParamSpec("lateral.type", int, 1, 0, 2, "", "lateral rejection", "lateral", When.STANDBY),
    ParamSpec("tipover.enabled", bool, True, None, None, "", "tip-over protection", "tipover", When.LIVE),
])
P = SCHEMA.defaults()


def test_live_parameter_changes_in_any_state():
    new, result = param_set(P, "feedforward.alpha", "1.2", standby=False, state="ACTIVE")
    assert new["feedforward.alpha"] == 1.2 and P["feedforward.alpha"] == 1.5  # P is unchanged
    assert result == {"name": "feedforward.alpha", "old": 1.5, "value": 1.2, "changed": True}


def test_standby_parameter_changes_in_standby():
    new, _ = param_set(P, "chair.J_theta", 10, standby=True, state="STANDBY")
    assert new["chair.J_theta"] == 10.0


@pytest.mark.parametrize("name, value, allowed", [
    ("feedforward.alpha", 3.5, "must be a number in [0.0, 3.0]"),       # out of range
    ("feedforward.alpha", -0.1, "must be a number in [0.0, 3.0]"),
    ("feedforward.alpha", "fast", "must be a number in [0.0, 3.0]"),    # wrong type
    ("feedforward.alpha", True, "must be a number in [0.0, 3.0]"),
    ("lateral.type", 1.5, "must be an integer in [0, 2]"),
    ("tipover.enabled", "maybe", "must be true or false"),
])
def test_out_of_range_and_wrong_type_name_the_parameter_value_and_range(name, value, allowed):
    with pytest.raises(ParameterError) as info:
        param_set(P, name, value, standby=True)
    assert (info.value.name, info.value.value, info.value.allowed) == (name, value, allowed)


def test_unknown_parameter_suggests_the_nearest():
    with pytest.raises(ParameterError, match=r"unknown parameter \(did you mean feedforward.alpha\?\)"):
        param_set(P, "feedforward.alpah", 1.0, standby=True)


def test_standby_only_parameter_is_refused_while_active():
    with pytest.raises(RequestRefused) as info:
        param_set(P, "chair.J_theta", 10.0, standby=False, state="ACTIVE")
    err = info.value
    assert err.code == "refused"
    assert err.message.startswith("chair.J_theta may change only in STANDBY (now ACTIVE)")
    assert err.data == {"name": "chair.J_theta", "when": "standby", "state": "ACTIVE"}


def test_validation_comes_before_the_state_check():
    """An out-of-range value is reported as such even when the state would refuse it too."""
    with pytest.raises(ParameterError):
        param_set(P, "chair.J_theta", 1e9, standby=False, state="ACTIVE")


def test_restart_parameter_is_refused_at_run_time_in_every_state():
    for standby in (True, False):
        with pytest.raises(RequestRefused, match="loop.rate_hz is read at start only"):
            param_set(P, "loop.rate_hz", 250.0, standby=standby)


def test_setting_the_value_it_already_has_is_always_allowed():
    new, result = param_set(P, "loop.rate_hz", "500", standby=False, state="ACTIVE")
    assert new == P and result["changed"] is False


def test_a_set_of_changes_applies_whole_or_not_at_all():
    with pytest.raises(RequestRefused, match="lateral.type"):
        apply_changes(P, {"feedforward.alpha": 1.0, "lateral.type": 2}, standby=False, state="ACTIVE")
    new = apply_changes(P, {"feedforward.alpha": 1.0, "lateral.type": 2}, standby=True)
    assert (new["feedforward.alpha"], new["lateral.type"]) == (1.0, 2)


def test_param_list_gives_every_field_the_issue_asks_for():
    rows = param_list(P)
    assert [r["name"] for r in rows] == [s.name for s in SCHEMA]
    alpha = rows[1]
    assert alpha == {"name": "feedforward.alpha", "type": "float", "value": 1.5, "default": 1.5, "min": 0.0,
                     "max": 3.0, "min_exclusive": False, "unit": "", "description": "assist ratio",
                     "group": "feedforward", "when": "live"}
    assert rows[-1]["type"] == "bool" and rows[-1]["min"] is None
    assert param_get(P, "chair.J_theta")["when"] == "standby"
    with pytest.raises(ParameterError):
        param_get(P, "chair.J")


def test_param_diff_against_defaults_and_a_reference():
    changed = P.with_changes({"feedforward.alpha": 2.0, "tipover.enabled": False})
    assert [(d["name"], d["value"], d["reference"]) for d in param_diff(changed)] == [
        ("feedforward.alpha", 2.0, 1.5), ("tipover.enabled", False, True)]
    assert param_diff(changed, reference=changed) == []
