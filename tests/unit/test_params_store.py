"""Parameter files: every kind of bad configuration refused with file, line, key, value and
the allowed range; flat and nested names; atomic saves that round-trip; rider profiles."""

from __future__ import annotations

import os
import textwrap

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from hfmcd.errors import ConfigError, ParameterError
from hfmcd.params.docs import render_param_table
from hfmcd.params.schema import ParamSpec, Schema, When
from hfmcd.params.store import (
    ConfigProblems, ConfigValueError, dump_config, list_profiles, load_config, load_config_text,
    load_profile, save_config, save_profile,
)

SCHEMA = Schema([
    ParamSpec("loop.rate_hz", float, 500.0, 20.0, 1000.0, "Hz", "loop rate", "loop", When.RESTART),
    ParamSpec("observer.Q_dtheta", float, 1e3, 0.0, 1e8, "(N·m/s)²·s", "random walk of d_θ", "observer"),
    ParamSpec("observer.R_gyro", float, 2.5e-5, 1e-12, 1.0, "(rad/s)²", "gyro noise", "observer",
              min_exclusive=True),
    ParamSpec("feedforward.alpha", float, 1.5, 0.0, 3.0, "", "assist ratio | α", "feedforward", When.LIVE),
    ParamSpec("lateral.type", int, 1, 0, 2, "", "0 none, 1 force, 2 position", "lateral"),
    ParamSpec("tipover.enabled", bool, True, None, None, "", "tip-over protection", "tipover"),
])


def load(text: str, **kw):
    return load_config_text(textwrap.dedent(text), SCHEMA, origin="/etc/hfmcd/hfmcd.yaml", **kw)


def refusal(text: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load(text)
    return info.value


# -- accepted forms ----------------------------------------------------------------------

def test_empty_file_and_comments_only_give_the_defaults():
    assert load("") == SCHEMA.defaults()
    assert load("# nothing tuned yet\n") == SCHEMA.defaults()


def test_flat_nested_and_mixed_names_mean_the_same():
    flat = load("""
        observer.Q_dtheta: 2000
        feedforward.alpha: 1.2
        tipover.enabled: false
    """)
    nested = load("""
        observer:
          Q_dtheta: 2000
        feedforward: {alpha: 1.2}
        tipover:
          enabled: no
    """)
    assert flat == nested
    assert flat["observer.Q_dtheta"] == 2000.0 and isinstance(flat["observer.Q_dtheta"], float)
    assert flat["tipover.enabled"] is False
    assert flat["loop.rate_hz"] == 500.0  # not given: keeps the default


def test_values_apply_on_a_given_base():
    base = SCHEMA.defaults().with_changes({"feedforward.alpha": 0.5, "lateral.type": 2})
    p = load("lateral.type: 0\n", base=base)
    assert p["feedforward.alpha"] == 0.5 and p["lateral.type"] == 0


# -- every kind of bad configuration ---------------------------------------------------

def test_unknown_key_names_file_line_and_the_nearest_name():
    err = refusal("""
        feedforward.alpha: 1.0

        observer.Q_dteta: 1
    """)
    assert str(err) == ("unknown parameter 'observer.Q_dteta' in /etc/hfmcd/hfmcd.yaml line 4 "
                        "(did you mean observer.Q_dtheta?)")


def test_unknown_key_inside_a_group_names_its_dotted_name():
    err = refusal("""
        observer:
          R_gyr: 1.0e-5
    """)
    assert "'observer.R_gyr'" in str(err) and "line 3" in str(err) and "observer.R_gyro" in str(err)


def test_unknown_group():
    err = refusal("obsrver:\n  Q_dtheta: 1\n")
    assert "unknown parameter 'obsrver (a group)'" in str(err) and "line 1" in str(err)


def test_out_of_range_names_key_value_range_file_and_line():
    err = refusal("""
        loop.rate_hz: 500
        feedforward:
          alpha: 4.5
    """)
    assert isinstance(err, ConfigValueError) and isinstance(err, ParameterError)
    assert (err.name, err.value, err.line) == ("feedforward.alpha", 4.5, 4)
    assert str(err) == "/etc/hfmcd/hfmcd.yaml line 4: feedforward.alpha = 4.5: must be a number in [0.0, 3.0]"


def test_exclusive_lower_bound_is_refused_at_the_bound():
    err = refusal("observer.R_gyro: 1.0e-12\n")
    assert isinstance(err, ConfigValueError) and "(1e-12, 1.0]" in str(err)


@pytest.mark.parametrize("text, name, value", [
    ("feedforward.alpha: fast\n", "feedforward.alpha", "fast"),        # a string for a number
    ("feedforward.alpha: true\n", "feedforward.alpha", True),          # a boolean for a number
    ("lateral.type: 1.5\n", "lateral.type", 1.5),                       # a fraction for an integer
    ("tipover.enabled: 2\n", "tipover.enabled", 2),                     # a number for a boolean
    ("feedforward.alpha: .nan\n", "feedforward.alpha", None),           # NaN (checked below)
    ("feedforward.alpha:\n", "feedforward.alpha", None),                # nothing given
    ("feedforward.alpha: 2020-01-01\n", "feedforward.alpha", None),     # a date (YAML 1.1)
])
def test_wrong_type_names_key_value_and_what_is_allowed(text, name, value):
    err = refusal(text)
    assert isinstance(err, ConfigValueError) and err.name == name and err.line == 1
    if value is not None:
        assert err.value == value
    assert err.allowed == SCHEMA[name].allowed()


def test_list_or_mapping_where_a_value_belongs():
    err = refusal("feedforward.alpha: [1, 2]\n")
    assert isinstance(err, ConfigValueError) and "<list>" in str(err)
    err = refusal("feedforward:\n  alpha:\n    x: 1\n")
    assert isinstance(err, ConfigValueError) and "<mapping at line 3>" in str(err) and "line 2" in str(err)


def test_a_group_given_a_scalar_names_its_members():
    err = refusal("observer: 5\n")
    assert "'observer' is a group of parameters (observer.Q_dtheta, observer.R_gyro)" in str(err)


def test_name_given_twice_flat_and_nested():
    err = refusal("""
        feedforward.alpha: 1.0
        feedforward:
          alpha: 2.0
    """)
    assert str(err) == "/etc/hfmcd/hfmcd.yaml line 4: feedforward.alpha is given twice (first at line 2)"


def test_non_string_key():
    err = refusal("1: 2\n")
    assert "key '1' is not a parameter name" in str(err) and "line 1" in str(err)


@pytest.mark.parametrize("text", ["- a\n- b\n", "just words\n", "42\n"])
def test_top_level_must_be_a_mapping(text):
    assert "the top level must be a mapping" in str(refusal(text))


@pytest.mark.parametrize("text, line, column, kind", [
    ("feedforward.alpha: 1\n  bad indent: 2\n", 2, 13, "YAML syntax error"),
    ("observer: {Q_dtheta: 1\n", 2, 1, "YAML syntax error"),
    ("a: b\n---\nc: d\n", 2, 1, "YAML syntax error"),             # two documents
    ("feedforward.alpha: !!python/object:os.system x\n", 1, 20, "YAML error"),  # no code from YAML
])
def test_bad_yaml_names_file_line_and_column(text, line, column, kind):
    err = refusal(text)
    assert not isinstance(err, ParameterError)
    assert str(err).startswith(f"/etc/hfmcd/hfmcd.yaml line {line}, column {column}: {kind}: ")


def test_all_problems_of_a_file_are_reported_together():
    err = refusal("""
        feedforward.alpha: 9
        lateral.type: x
        observer.Q_dteta: 1
    """)
    assert isinstance(err, ConfigProblems) and len(err.problems) == 3
    assert [("line 2" in str(p), "line 3" in str(p), "line 4" in str(p)) for p in err.problems] == [
        (True, False, False), (False, True, False), (False, False, True)]
    assert str(err).startswith("3 problems in /etc/hfmcd/hfmcd.yaml:\n  ")


def test_missing_and_unreadable_files(tmp_path):
    missing = tmp_path / "none.yaml"
    with pytest.raises(ConfigError, match=f"{missing} does not exist"):
        load_config(missing, SCHEMA)
    assert load_config(missing, SCHEMA, missing_ok=True) == SCHEMA.defaults()
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(ConfigError, match="cannot read configuration file"):
        load_config(binary, SCHEMA)
    with pytest.raises(ConfigError, match="cannot read"):  # a directory
        load_config(tmp_path, SCHEMA)


def test_file_name_appears_in_messages(tmp_path):
    f = tmp_path / "hfmcd.yaml"
    f.write_text("feedforward.alpha: -1\n")
    with pytest.raises(ConfigValueError, match=f"^{f} line 1: feedforward.alpha = -1"):
        load_config(f, SCHEMA)


# -- saving --------------------------------------------------------------------------------

def test_save_writes_only_changes_with_header_and_comments(tmp_path):
    p = SCHEMA.defaults().with_changes({"feedforward.alpha": 1.2, "observer.R_gyro": 1e-5})
    path = tmp_path / "params.yaml"
    save_config(path, p, header="saved by param save\non the chair")
    text = path.read_text()
    assert text.startswith("# saved by param save\n# on the chair\n")
    assert "alpha: 1.2  # must be a number in [0.0, 3.0]; default 1.5" in text
    assert "rate_hz" not in text and "lateral" not in text  # defaults left out
    assert yaml.safe_load(text) == {"observer": {"R_gyro": 1e-5}, "feedforward": {"alpha": 1.2}}
    assert load_config(path, SCHEMA) == p
    assert oct(os.stat(path).st_mode & 0o777) == "0o640"


def test_save_against_a_reference_keeps_a_value_reset_to_its_default(tmp_path):
    """The state file is loaded on top of /etc/hfmcd/hfmcd.yaml: a value the rider set back
    to its default must still be written, or the /etc value would win on restart."""
    etc = SCHEMA.defaults().with_changes({"feedforward.alpha": 0.8})
    now = etc.with_changes({"feedforward.alpha": 1.5})  # == the schema default
    path = tmp_path / "state.yaml"
    save_config(path, now, reference=etc)
    assert load_config(path, SCHEMA, base=etc) == now
    save_config(path, now)  # against the defaults, nothing would be written
    assert load_config(path, SCHEMA, base=etc) != now


def test_every_parameter_when_asked(tmp_path):
    path = tmp_path / "all.yaml"
    save_config(path, SCHEMA.defaults(), only_changed=False)
    assert load_config(path, SCHEMA) == SCHEMA.defaults()
    assert sum(1 for line in path.read_text().splitlines() if ": " in line and not line.startswith("#")) == len(SCHEMA)


def test_atomic_replace_leaves_the_old_file_when_writing_fails(tmp_path, monkeypatch):
    path = tmp_path / "params.yaml"
    save_config(path, SCHEMA.defaults().with_changes({"lateral.type": 2}))
    before = path.read_text()

    def fail(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", fail)
    with pytest.raises(OSError, match="No space"):
        save_config(path, SCHEMA.defaults().with_changes({"lateral.type": 0}))
    assert path.read_text() == before
    assert os.listdir(tmp_path) == ["params.yaml"]  # no temporary file left behind


def test_save_into_a_missing_directory_raises_oserror(tmp_path):
    with pytest.raises(FileNotFoundError):
        save_config(tmp_path / "no" / "params.yaml", SCHEMA.defaults())


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(q=finite.filter(lambda x: 0 <= x <= 1e8), r=st.floats(1e-12, 1.0, exclude_min=True),
       a=st.floats(0.0, 3.0), t=st.integers(0, 2), e=st.booleans())
def test_save_then_load_round_trips_exactly(tmp_path_factory, q, r, a, t, e):
    """Floats go through PyYAML's representer (1e-05 is a string to YAML 1.1, 1.0e-05 is not)."""
    p = SCHEMA.defaults().with_changes({"observer.Q_dtheta": q, "observer.R_gyro": r,
                                        "feedforward.alpha": a, "lateral.type": t, "tipover.enabled": e})
    assert load_config_text(dump_config(p), SCHEMA) == p


FREE = Schema([ParamSpec("x.free", float, 0.0, None, None, "", "any finite number", "x")])


@settings(max_examples=300, deadline=None)
@given(x=finite)
def test_any_finite_float_survives_yaml_1_1(x):
    """Including 5e-324 and 1e+17, which repr() writes without a '.'."""
    p = FREE.defaults().with_changes({"x.free": x})
    assert load_config_text(dump_config(p, only_changed=False), FREE)["x.free"] == x


# -- profiles ------------------------------------------------------------------------------

def test_profiles_save_list_load(tmp_path):
    d = tmp_path / "profiles"
    assert list_profiles(d) == []
    anna = SCHEMA.defaults().with_changes({"feedforward.alpha": 2.0})
    written = save_profile(d, "anna", anna)
    assert written == d / "anna.yaml" and written.read_text().startswith("# hfmcd rider profile 'anna'")
    save_profile(d, "ben-2", SCHEMA.defaults())
    (d / "notes.txt").write_text("not a profile")
    assert list_profiles(d) == ["anna", "ben-2"]
    assert load_profile(d, "anna", SCHEMA) == anna


@pytest.mark.parametrize("name", ["../etc/passwd", "a/b", "", ".hidden", "x" * 65, "sp ace", "é"])
def test_profile_names_are_never_paths(tmp_path, name):
    with pytest.raises(ParameterError, match="profile = .*must be 1 to 64 letters"):
        save_profile(tmp_path, name, SCHEMA.defaults())
    with pytest.raises(ParameterError):
        load_profile(tmp_path, name, SCHEMA)
    assert os.listdir(tmp_path) == []


def test_missing_profile_names_those_there_are(tmp_path):
    save_profile(tmp_path, "anna", SCHEMA.defaults())
    with pytest.raises(ConfigError, match=r"no rider profile 'bob' in .* \(profiles: anna\)"):
        load_profile(tmp_path, "bob", SCHEMA)


def test_a_bad_profile_is_refused_like_a_bad_configuration(tmp_path):
    (tmp_path / "anna.yaml").write_text("feedforward:\n  alpha: 7\n")
    with pytest.raises(ConfigValueError, match=r"anna.yaml line 2: feedforward.alpha = 7"):
        load_profile(tmp_path, "anna", SCHEMA)


# -- the README's table --------------------------------------------------------------------

def test_param_table_has_every_parameter_once_with_its_range_and_when():
    table = render_param_table(SCHEMA)
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == [s.name for s in SCHEMA]
    by_name = {r.split("`")[1]: r for r in rows}
    assert "| float | 1.5 | [0, 3] |  | live | assist ratio \\| α |" in by_name["feedforward.alpha"]
    assert "| (1e-12, 1] |" in by_name["observer.R_gyro"]
    assert "| int | 1 | [0, 2] |" in by_name["lateral.type"]
    assert "| bool | true | true / false |" in by_name["tipover.enabled"]
    assert "| restart |" in by_name["loop.rate_hz"]
    assert table.count("### ") == len({s.group for s in SCHEMA})
