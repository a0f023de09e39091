"""The control socket's wire format: newline-delimited JSON requests and replies.

One request per line, one reply per request, in order::

    {"id": 7, "cmd": "param.set", "args": {"name": "feedforward.alpha", "value": 1.2}}
    {"id": 7, "ok": true, "result": {...}}
    {"id": 7, "ok": false, "error": {"code": "invalid_param", "message": "...", "data": {...}}}

``id`` is any JSON value, echoed unchanged (``null`` when the request could not be read far
enough to find it); ``args`` may be left out when a command takes none. Lines are UTF-8,
at most :data:`MAX_REQUEST_BYTES` long including the newline. The command table
:data:`COMMANDS` says which arguments each command takes and which privilege it needs; the
server checks both before the daemon's handler sees the request, and the daemon validates
every value again (a client is never trusted). Text of this protocol for users:
docs/operations.md, "Control socket".
"""

from __future__ import annotations

import json
import math
import os
import sys
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

from hfmcd.errors import ConfigError, HfmcdError

DEFAULT_SOCKET_PATH = "/run/hfmcd/control.sock"
SOCKET_ENV = "HFMCD_SOCKET"
MAX_REQUEST_BYTES = 64 * 1024
# sockaddr_un.sun_path is 108 bytes on Linux and holds the terminating NUL (unix(7))
MAX_SOCKET_PATH_BYTES = 107
# the longest integer literal that can be within float range (1.8e308 has 309 digits)
_MAX_INT_DIGITS = 309


class Privilege(IntEnum):
    """What a peer may do; a command needs at least its declared privilege."""

    NONE = 0    # neither root, the service user, nor in the socket's group
    READ = 1    # status and parameters
    WRITE = 2   # set parameters, change mode, reset faults, stop


class ErrorCode:
    """The ``error.code`` of a failed reply (strings on the wire)."""

    BAD_REQUEST = "bad_request"              # not JSON, not an object, missing/extra fields
    UNKNOWN_COMMAND = "unknown_command"
    TOO_LARGE = "too_large"                  # line longer than MAX_REQUEST_BYTES; closes
    PERMISSION_DENIED = "permission_denied"
    REFUSED = "refused"                      # valid, but not now (moving, not STANDBY, ...)
    INVALID_PARAM = "invalid_param"          # unknown parameter, wrong type, out of range
    BUSY = "busy"                            # no slot for this client; closes
    INTERNAL = "internal"                    # a bug in the daemon; the loop carries on
    DUPLICATE_KEY = "duplicate_key"          # an object names a key twice (which one counts?)
    NUMBER_TOO_LARGE = "number_too_large"    # a number beyond a 64-bit float's range

    ALL = frozenset({BAD_REQUEST, UNKNOWN_COMMAND, TOO_LARGE, PERMISSION_DENIED, REFUSED,
                     INVALID_PARAM, BUSY, INTERNAL, DUPLICATE_KEY, NUMBER_TOO_LARGE})


@dataclass(frozen=True, slots=True)
class Arg:
    """One argument of a command: its JSON types and whether it must be given."""

    types: tuple[type, ...]
    required: bool = True
    what: str = ""  # how the types read in an error message

    def accepts(self, value: Any) -> bool:
        if isinstance(value, bool) and bool not in self.types:
            return False  # JSON true is not a number here
        return isinstance(value, self.types)


_STR = Arg((str,), what="a string")
_SCALAR = Arg((str, int, float, bool), what="a number, string or boolean")
_SECONDS = Arg((int, float), required=False, what="a number of seconds")
_BOOL = Arg((bool,), what="true or false")


@dataclass(frozen=True, slots=True)
class Command:
    name: str
    privilege: Privilege
    help: str
    args: dict[str, Arg] = field(default_factory=dict)
    open_args: bool = False  # arguments are the handler's to check (commands of later issues)


COMMANDS: dict[str, Command] = {c.name: c for c in (
    Command("status", Privilege.READ, "safety state, faults, assist mode, nodes, estimate, loop timing, record"),
    Command("param.list", Privilege.READ, "every parameter with type, value, default, range, unit, description, when"),
    Command("param.get", Privilege.READ, "one parameter", {"name": _STR}),
    Command("param.diff", Privilege.READ, "parameters whose value differs from the default"),
    Command("param.list_profiles", Privilege.READ, "names of the saved rider profiles"),
    Command("param.set", Privilege.WRITE, "change one parameter at the next tick boundary",
            {"name": _STR, "value": _SCALAR}),
    Command("param.save", Privilege.WRITE, "persist the current parameters (atomic replace)"),
    Command("param.save_profile", Privilege.WRITE, "save the current parameters as a rider profile",
            {"name": _STR}),
    Command("param.load_profile", Privilege.WRITE, "apply a saved rider profile", {"name": _STR}),
    Command("mode", Privilege.WRITE, "select the assist mode", {"mode": _STR}),
    Command("reset", Privilege.WRITE, "clear a latched fault (only at standstill)"),
    Command("stop", Privilege.WRITE, "controlled stop, then the daemon exits"),
    Command("calibrate", Privilege.WRITE, "start the sensor calibration (STANDBY, chair at rest, level, hands off)",
            {"window_s": _SECONDS}),
    Command("calibrate.status", Privilege.READ, "the running or last calibration: progress, result or refusal"),
    Command("balance", Privilege.WRITE, "start measuring φ0 from a held wheelie: the motors stay off, the rider "
            "(an attendant behind) tips back and holds the balance (STANDBY, calibrated)",
            {"window_s": _SECONDS, "timeout_s": _SECONDS}),
    Command("balance.status", Privilege.READ, "the running or last balance: progress, φ0 or refusal"),
    Command("identify", Privilege.WRITE, "start the model identification: the motors move the chair about 1 m "
            "(STANDBY, calibrated, level floor, hands off)"),
    Command("identify.status", Privilege.READ, "the running or last identification: progress, estimates, proposal"),
    Command("identify.apply", Privilege.WRITE, "apply the last identification's proposal (STANDBY)",
            {"confirm": _BOOL}),
    Command("commission.cancel", Privilege.WRITE, "stop the running calibration, balance or identification (torque zero)"),
)}

_REQUEST_KEYS = frozenset({"id", "cmd", "args"})


@dataclass(frozen=True, slots=True)
class Request:
    id: Any
    cmd: str
    args: dict[str, Any]

    @property
    def command(self) -> Command:
        return COMMANDS[self.cmd]


class RequestRefused(HfmcdError, RuntimeError):
    """A request that got an error reply.

    The daemon's handler raises it to refuse (``code`` one of :class:`ErrorCode`); the
    client raises it on receiving an error reply. ``data`` carries details (for
    ``invalid_param``: name, value, allowed).
    """

    def __init__(self, code: str, message: str, data: dict[str, Any] | None = None,
                 request_id: Any = None) -> None:
        self.code = code
        self.message = message
        self.data = data or {}
        self.request_id = request_id
        super().__init__(f"{code}: {message}")


class SocketPathError(ConfigError):
    """A control socket path a Unix socket cannot have (too long, or with a NUL byte)."""


def check_socket_path(path: str) -> str:
    """``path`` if a Unix socket can be bound or connected there, else SocketPathError
    naming its length and the limit (:data:`MAX_SOCKET_PATH_BYTES` bytes)."""
    raw = os.fsencode(path)
    if b"\0" in raw:
        raise SocketPathError(f"control socket path {path!r} contains a NUL byte")
    if len(raw) > MAX_SOCKET_PATH_BYTES:
        raise SocketPathError(f"control socket path is {len(raw)} bytes long; a Unix socket path may be "
                              f"at most {MAX_SOCKET_PATH_BYTES} (give a shorter --socket or ${SOCKET_ENV}): "
                              f"{path}")
    return path


class _Refusal(Exception):
    """Raised from inside the JSON decoder's hooks; not a ValueError, so that it is not
    taken for a syntax error."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not JSON")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    obj = dict(pairs)
    if len(obj) != len(pairs):
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise _Refusal(ErrorCode.DUPLICATE_KEY, f"key {key!r} appears more than once in an object "
                                                        "(each key may be given once)")
            seen.add(key)
    return obj


def _too_large(text: str) -> _Refusal:
    shown = text if len(text) <= 40 else f"{text[:20]}…({len(text)} characters)"
    return _Refusal(ErrorCode.NUMBER_TOO_LARGE, f"number {shown} is beyond the range of a 64-bit float "
                                                f"(±{sys.float_info.max:.4g})")


def _parse_int(text: str) -> int:
    # the length first: int() of a long literal costs time quadratic in its length and
    # refuses beyond sys.get_int_max_str_digits() with a message about Python, not JSON
    if len(text.lstrip("-")) > _MAX_INT_DIGITS:
        raise _too_large(text)
    value = int(text)
    if abs(value) > sys.float_info.max:
        raise _too_large(text)
    return value


def _parse_float(text: str) -> float:
    value = float(text)
    if math.isinf(value):
        raise _too_large(text)
    return value


# built once: json.loads/json.dumps with options build a new decoder/encoder every call
_DECODER = json.JSONDecoder(parse_constant=_reject_constant, object_pairs_hook=_no_duplicates,
                            parse_int=_parse_int, parse_float=_parse_float)
_ENCODER = json.JSONEncoder(allow_nan=False, separators=(",", ":"), ensure_ascii=False)


def parse_request(line: bytes) -> Request:
    """Parse and check one request line (without or with its newline).

    Raises :class:`RequestRefused` with ``bad_request``, ``unknown_command``,
    ``duplicate_key`` or ``number_too_large`` whose message names what was wrong, and whose
    ``request_id`` is the id when it could be read.
    """
    try:
        text = line.decode("utf-8")  # json.loads(bytes) would also take UTF-16 and UTF-32
    except UnicodeDecodeError as exc:
        raise RequestRefused(ErrorCode.BAD_REQUEST, f"request is not UTF-8: {exc.reason} at byte {exc.start}") from None
    try:
        obj = _DECODER.decode(text)
    except _Refusal as exc:  # the id cannot be trusted: which of two "id" keys is it?
        raise RequestRefused(exc.code, exc.message) from None
    except (ValueError, RecursionError) as exc:  # JSONDecodeError is a ValueError
        raise RequestRefused(ErrorCode.BAD_REQUEST, f"request is not valid JSON: {exc}") from None
    if not isinstance(obj, dict):
        raise RequestRefused(ErrorCode.BAD_REQUEST, f"request must be a JSON object, not {_json_type(obj)}")
    rid = obj.get("id")

    def bad(code: str, message: str) -> RequestRefused:
        return RequestRefused(code, message, request_id=rid)

    extra = sorted(set(obj) - _REQUEST_KEYS)
    if extra:
        raise bad(ErrorCode.BAD_REQUEST, f"unknown field(s) {', '.join(map(repr, extra))} "
                                         "(a request has id, cmd and args)")
    cmd = obj.get("cmd")
    if not isinstance(cmd, str):
        raise bad(ErrorCode.BAD_REQUEST, "missing 'cmd' (a string)" if cmd is None
                  else f"'cmd' must be a string, not {_json_type(cmd)}")
    spec = COMMANDS.get(cmd)
    if spec is None:
        raise bad(ErrorCode.UNKNOWN_COMMAND, f"unknown command {cmd!r}{_suggest(cmd, COMMANDS)}; "
                                             f"commands: {', '.join(COMMANDS)}")
    args = obj.get("args", {})
    if args is None:
        args = {}
    if not isinstance(args, dict):
        raise bad(ErrorCode.BAD_REQUEST, f"'args' must be a JSON object, not {_json_type(args)}")
    if not spec.open_args:
        unknown = sorted(set(args) - set(spec.args))
        if unknown:
            expected = ", ".join(spec.args) or "none"
            raise bad(ErrorCode.BAD_REQUEST, f"{cmd}: unknown argument(s) {', '.join(map(repr, unknown))} "
                                             f"(expected: {expected})")
        for name, arg in spec.args.items():
            if name not in args:
                if arg.required:
                    raise bad(ErrorCode.BAD_REQUEST, f"{cmd}: missing argument {name!r} ({arg.what})")
            elif not arg.accepts(args[name]):
                raise bad(ErrorCode.BAD_REQUEST, f"{cmd}: argument {name!r} must be {arg.what}, "
                                                 f"not {_json_type(args[name])}")
    return Request(rid, cmd, args)


def _json_type(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    return "an object"


def _suggest(word: str, choices: Any) -> str:
    import difflib

    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def ok_reply(request_id: Any, result: Any) -> dict[str, Any]:
    return {"id": request_id, "ok": True, "result": result}


def error_reply(request_id: Any, code: str, message: str, data: dict[str, Any] | None = None) -> dict[str, Any]:
    err: dict[str, Any] = {"code": code, "message": message}
    if data:
        err["data"] = data
    return {"id": request_id, "ok": False, "error": err}


class EncodedJSON(bytes):
    """A result already encoded as JSON, spliced into the reply as it is.

    Encoding a status of ~1 kB costs ~20 µs; a daemon answering many ``status`` requests
    encodes it once per tick (``EncodedJSON.of(status)``) and returns the same bytes to
    every client that asks in that tick.
    """

    __slots__ = ()

    @classmethod
    def of(cls, obj: Any) -> EncodedJSON:
        return cls(encode_line(obj)[:-1])


def encode_ok_reply(request_id: Any, result: Any) -> bytes:
    """The line of a successful reply (``result`` may be EncodedJSON)."""
    if isinstance(result, EncodedJSON):
        return b'{"id":' + encode_line(request_id)[:-1] + b',"ok":true,"result":' + result + b"}\n"
    return encode_line(ok_reply(request_id, result))


def encode_line(obj: Any) -> bytes:
    """One JSON line. Non-finite floats (not JSON) become null rather than breaking a
    client's parser; anything not serialisable raises TypeError."""
    try:
        text = _ENCODER.encode(obj)
    except ValueError:
        text = _ENCODER.encode(_finite(obj))
    return text.encode() + b"\n"


def _finite(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def encode_request(request_id: Any, cmd: str, args: dict[str, Any] | None = None) -> bytes:
    req: dict[str, Any] = {"id": request_id, "cmd": cmd}
    if args:
        req["args"] = args
    return encode_line(req)


def decode_reply(line: bytes) -> dict[str, Any]:
    """Parse one reply line; raises RequestRefused(bad_request) if it is not a reply."""
    try:
        obj = json.loads(line)
    except ValueError as exc:
        raise RequestRefused(ErrorCode.BAD_REQUEST, f"reply is not valid JSON: {exc}") from None
    if not isinstance(obj, dict) or not isinstance(obj.get("ok"), bool):
        raise RequestRefused(ErrorCode.BAD_REQUEST, f"not a reply: {line[:200]!r}")
    if not obj["ok"]:
        err = obj.get("error")
        if not (isinstance(err, dict) and isinstance(err.get("code"), str)):
            raise RequestRefused(ErrorCode.BAD_REQUEST, f"error reply without an error code: {line[:200]!r}")
    return obj
