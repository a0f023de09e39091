"""The control socket's wire format: every malformed request gets a named refusal."""

from __future__ import annotations

import json

import pytest

from hfmcd.ipc.protocol import (
    COMMANDS, EncodedJSON, ErrorCode, Privilege, RequestRefused, decode_reply, encode_line,
    encode_ok_reply, encode_request, error_reply, ok_reply, parse_request,
)


def refused(line: bytes) -> RequestRefused:
    with pytest.raises(RequestRefused) as info:
        parse_request(line)
    return info.value


@pytest.mark.parametrize("rid", [1, "abc", None, 2.5, [1, 2], {"k": "v"}])
def test_valid_request_and_its_id_are_kept(rid):
    req = parse_request(json.dumps({"id": rid, "cmd": "param.get", "args": {"name": "a.b"}}).encode() + b"\n")
    assert (req.id, req.cmd, req.args) == (rid, "param.get", {"name": "a.b"})
    assert req.command is COMMANDS["param.get"]


def test_args_may_be_left_out_or_null():
    assert parse_request(b'{"cmd": "status"}').args == {}
    assert parse_request(b'{"cmd": "status", "args": null}').args == {}


def test_encode_request_parses_back():
    req = parse_request(encode_request(9, "param.set", {"name": "x.y", "value": 1.5}))
    assert (req.id, req.cmd, req.args) == (9, "param.set", {"name": "x.y", "value": 1.5})


def test_privileges_of_the_command_table():
    """Issue 5: reading status and parameters needs the group; everything that changes
    the chair's behaviour needs root or the service user."""
    read = {n for n, c in COMMANDS.items() if c.privilege is Privilege.READ}
    write = {n for n, c in COMMANDS.items() if c.privilege is Privilege.WRITE}
    assert read == {"status", "param.list", "param.get", "param.diff", "param.list_profiles",
                    "calibrate.status", "balance.status", "identify.status"}
    assert write == set(COMMANDS) - read
    assert {"param.set", "param.save", "mode", "reset", "stop", "calibrate", "balance", "identify", "identify.apply",
            "commission.cancel"} <= write


@pytest.mark.parametrize("line, code, words", [
    (b"{bad json", ErrorCode.BAD_REQUEST, "not valid JSON"),
    (b"\xff\xfe{}", ErrorCode.BAD_REQUEST, "not UTF-8"),
    (b"[1, 2]", ErrorCode.BAD_REQUEST, "must be a JSON object, not an array"),
    (b'"status"', ErrorCode.BAD_REQUEST, "must be a JSON object, not a string"),
    (b"{}", ErrorCode.BAD_REQUEST, "missing 'cmd'"),
    (b'{"cmd": 5}', ErrorCode.BAD_REQUEST, "'cmd' must be a string, not a number"),
    (b'{"cmd": "status", "arg": {}}', ErrorCode.BAD_REQUEST, "unknown field(s) 'arg'"),
    (b'{"cmd": "stauts"}', ErrorCode.UNKNOWN_COMMAND, "unknown command 'stauts' (did you mean 'status'?)"),
    (b'{"cmd": "format_disk"}', ErrorCode.UNKNOWN_COMMAND, "commands: status, param.list"),
    (b'{"cmd": "status", "args": [1]}', ErrorCode.BAD_REQUEST, "'args' must be a JSON object, not an array"),
    (b'{"cmd": "status", "args": {"x": 1}}', ErrorCode.BAD_REQUEST, "status: unknown argument(s) 'x' (expected: none)"),
    (b'{"cmd": "param.get", "args": {}}', ErrorCode.BAD_REQUEST, "param.get: missing argument 'name' (a string)"),
    (b'{"cmd": "param.get", "args": {"name": true}}', ErrorCode.BAD_REQUEST,
     "argument 'name' must be a string, not a boolean"),
    (b'{"cmd": "param.set", "args": {"name": "a.b"}}', ErrorCode.BAD_REQUEST, "missing argument 'value'"),
    (b'{"cmd": "param.set", "args": {"name": "a.b", "value": [1]}}', ErrorCode.BAD_REQUEST,
     "'value' must be a number, string or boolean, not an array"),
    (b'{"cmd": "param.set", "args": {"name": "a.b", "value": null}}', ErrorCode.BAD_REQUEST,
     "not null"),
    (b'{"cmd": "param.set", "args": {"name": "a.b", "value": NaN}}', ErrorCode.BAD_REQUEST, "NaN is not JSON"),
    (b'{"cmd": "param.set", "args": {"name": "a.b", "value": -Infinity}}', ErrorCode.BAD_REQUEST,
     "-Infinity is not JSON"),
    (b'{"cmd": "mode", "args": {"mode": 1}}', ErrorCode.BAD_REQUEST, "'mode' must be a string"),
])
def test_each_malformed_request_is_refused_with_a_reason(line, code, words):
    err = refused(line)
    assert err.code == code
    assert words in err.message


def test_id_is_returned_with_a_refusal_when_it_could_be_read():
    assert refused(b'{"id": 41, "cmd": "nope"}').request_id == 41
    assert refused(b'{"id": 41, "cmd": "status", "args": {"x": 0}}').request_id == 41
    assert refused(b'{"id": 41, "cmd": ').request_id is None


def test_deep_nesting_is_a_bad_request_not_a_crash():
    """The C JSON scanner recurses; 60 000 nested arrays fit in one 64 KiB line."""
    err = refused(b"[" * 60_000 + b"]" * 60_000)
    assert err.code == ErrorCode.BAD_REQUEST


def test_commissioning_arguments_are_checked():
    assert parse_request(b'{"cmd": "calibrate", "args": {"window_s": 3}}').args == {"window_s": 3}
    assert parse_request(b'{"cmd": "calibrate"}').args == {}
    assert refused(b'{"cmd": "calibrate", "args": {"window_s": "long"}}').code == ErrorCode.BAD_REQUEST
    assert refused(b'{"cmd": "identify.apply", "args": {}}').code == ErrorCode.BAD_REQUEST
    assert refused(b'{"cmd": "identify.apply", "args": {"confirm": 1}}').code == ErrorCode.BAD_REQUEST


def test_replies_are_one_json_line_and_non_finite_floats_become_null():
    line = encode_line(ok_reply(3, {"x": float("nan"), "y": [1.0, float("inf")], "z": 2.0}))
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    assert json.loads(line) == {"id": 3, "ok": True, "result": {"x": None, "y": [1.0, None], "z": 2.0}}
    assert encode_line({"text": "line one\nline two"}).count(b"\n") == 1  # escaped inside the string


def test_unserialisable_reply_raises_type_error():
    with pytest.raises(TypeError):
        encode_line(ok_reply(1, {"obj": object()}))


def test_error_reply_shape():
    assert error_reply(None, ErrorCode.BUSY, "too many") == {
        "id": None, "ok": False, "error": {"code": "busy", "message": "too many"}}
    assert error_reply(1, ErrorCode.INVALID_PARAM, "m", {"name": "a"})["error"]["data"] == {"name": "a"}


@pytest.mark.parametrize("line", [b"nonsense", b"[]", b'{"id": 1}', b'{"ok": false}', b'{"ok": false, "error": "x"}'])
def test_decode_reply_refuses_what_is_not_a_reply(line):
    with pytest.raises(RequestRefused):
        decode_reply(line)


@pytest.mark.parametrize("result", [{"a": [1, 2.5, None], "b": "ü"}, [], 3, "text", None])
def test_encoded_result_gives_the_same_reply_as_encoding_it(result):
    for rid in (1, "x", None, [1]):
        assert encode_ok_reply(rid, EncodedJSON.of(result)) == encode_line(ok_reply(rid, result))


@pytest.mark.parametrize("line, key", [
    (b'{"cmd": "status", "cmd": "stop"}', "cmd"),                      # last-wins would stop the daemon
    (b'{"id": 1, "cmd": "mode", "args": {"mode": "off", "mode": "conventional"}}', "mode"),
    (b'{"id": 1, "id": 2, "cmd": "status"}', "id"),
    (b'{"cmd": "param.set", "args": {"name": "a.b", "value": 1}, "args": {"name": "c.d", "value": 2}}', "args"),
])
def test_a_key_given_twice_is_refused_with_its_own_code(line, key):
    err = refused(line)
    assert err.code == ErrorCode.DUPLICATE_KEY == "duplicate_key"
    assert f"key {key!r} appears more than once" in err.message
    assert err.request_id is None  # which of two ids would it be?


@pytest.mark.parametrize("number", [
    b"1" + b"0" * 400,      # an integer beyond float range (a float parameter would overflow)
    b"-" + b"9" * 400,
    b"9" * 5000,            # beyond Python's int-str limit (4300 digits)
    b"1e400", b"-1e400",    # float literals that overflow to infinity
    b"1" * 400 + b".5",
])
def test_a_number_beyond_float_range_is_refused_with_its_own_code(number):
    for line in (b'{"cmd": "param.set", "args": {"name": "a.b", "value": ' + number + b'}}',
                 b'{"id": ' + number + b', "cmd": "status"}'):
        err = refused(line)
        assert err.code == ErrorCode.NUMBER_TOO_LARGE == "number_too_large"
        assert "beyond the range of a 64-bit float" in err.message and len(err.message) < 200


def test_numbers_within_float_range_are_kept_exactly():
    big = 10 ** 308  # 309 digits: still within float range (1.797e308)
    req = parse_request(b'{"id": ' + str(big).encode() + b', "cmd": "param.set", '
                        b'"args": {"name": "a.b", "value": -1.5e308}}')
    assert req.id == big and req.args["value"] == -1.5e308
    assert parse_request(b'{"cmd": "calibrate", "args": {"window_s": 1e-400}}').args == {"window_s": 0.0}


def test_every_new_code_is_one_of_all():
    assert {ErrorCode.DUPLICATE_KEY, ErrorCode.NUMBER_TOO_LARGE} <= ErrorCode.ALL


@pytest.mark.parametrize("path, words", [
    ("/run/" + "x" * 103, "is 108 bytes long; a Unix socket path may be at most 107"),
    ("/tmp/ü" + "x" * 101, "is 108 bytes long"),   # bytes, not characters: ü is two
    ("/tmp/a\0b", "contains a NUL byte"),
])
def test_a_socket_path_no_unix_socket_can_have_is_a_config_error(path, words):
    from hfmcd.errors import ConfigError
    from hfmcd.ipc.protocol import SocketPathError, check_socket_path

    with pytest.raises(SocketPathError, match=words) as info:
        check_socket_path(path)
    assert isinstance(info.value, ConfigError)
    assert check_socket_path("/run/" + "x" * 102) == "/run/" + "x" * 102   # 107 bytes: the most
