"""Parameter files: YAML in, validated ParamSet out; atomic saves (layer L3).

A file sets any subset of the schema; what it leaves out keeps the value of ``base``
(the schema's defaults unless given). Names may be written flat and dotted or nested by
group, or mixed::

    loop.rate_hz: 500
    observer:
      Q_d_theta: 1000.0
      R_gyro: 2.5e-05

Every problem is refused with the file and line: bad YAML syntax, a top level that is not
a mapping, a key that is not a string, an unknown parameter (with the nearest known name),
a name given twice, a group written as a value, and each value of the wrong type or out
of range (a :class:`ConfigValueError`: a ParameterError naming the parameter, the value
and the allowed range, and a ConfigError). All problems of a file are reported at once, the
first :data:`MAX_PROBLEMS` in full and the rest as a count.

Only a regular file of at most :data:`MAX_CONFIG_BYTES` is read (a FIFO or a device never
hangs the start, a runaway file never fills the memory), and anything else that is wrong
with its content (a NUL byte, an integer too long to convert, nesting too deep for the
parser) is a ConfigError naming the file, never a traceback: ``hfmcd run`` exits 78 and
systemd does not restart it.

Saving writes a temporary file in the target's directory, fsyncs it, renames it over the
target and fsyncs the directory, so a power cut leaves the old file or the new one, never
half of either.
"""

from __future__ import annotations

import difflib
import errno
import os
import re
import stat
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import yaml

from hfmcd.errors import ConfigError, ParameterError
from hfmcd.params.schema import ParamSet, Schema

DEFAULT_CONFIG_PATH = "/etc/hfmcd/hfmcd.yaml"
SAVED_PARAMS_NAME = "params.yaml"   # in the state directory: what `param save` wrote
PROFILES_DIR_NAME = "profiles"      # in the state directory: the rider profiles
PROFILE_SUFFIX = ".yaml"
MAX_CONFIG_BYTES = 256 * 1024      # every parameter with its comment is 6 KiB: 40 times that is a mistake
MAX_PROBLEMS = 20                   # problems of one file given in full; the rest are counted
_PROFILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
PROFILE_NAME_RULE = "1 to 64 letters, digits, '-' or '_', starting with a letter or digit"


class ConfigValueError(ParameterError, ConfigError):
    """A parameter's value in a file is of the wrong type or out of range."""

    def __init__(self, name: str, value: object, allowed: str, path: str, line: int | None) -> None:
        super().__init__(name, value, allowed)
        self.path = path
        self.line = line
        self.args = (f"{_where(path, line)}: {name} = {_short(value)}: {allowed}",)


class ConfigProblems(ConfigError):
    """More than one problem in one file: ``problems`` holds the first :data:`MAX_PROBLEMS`
    (each a ConfigError), ``count`` how many there are in all."""

    def __init__(self, path: str, problems: list[ConfigError], count: int | None = None) -> None:
        self.path = path
        self.problems = problems
        self.count = len(problems) if count is None else count
        lines = "\n".join(f"  {p}" for p in problems)
        rest = self.count - len(problems)
        more = f"\n  ... and {rest} more" if rest > 0 else ""
        super().__init__(f"{self.count} problems in {path}:\n{lines}{more}")


class _Problems:
    """The problems of one file: the first MAX_PROBLEMS built and kept, the rest counted
    (a file of 200 000 unknown keys must not cost a nearest-name search each)."""

    def __init__(self) -> None:
        self.kept: list[ConfigError] = []
        self.count = 0

    def add(self, make: Callable[[], ConfigError]) -> None:
        """Count one problem; `make` builds its error, called here and now or never (so a
        lambda over the caller's loop variables is safe)."""
        self.count += 1
        if len(self.kept) < MAX_PROBLEMS:
            self.kept.append(make())


def _short(value: object, limit: int = 80) -> str:
    """``repr(value)``, cut to about `limit` characters (a message must stay one line)."""
    text = repr(value)
    n = len(value) if isinstance(value, str) else len(text)
    return text if len(text) <= limit else f"{text[:limit - 20]}... ({n} characters)"


def _where(path: str, line: int | None) -> str:
    return f"{path} line {line}" if line is not None else path


# -- loading -----------------------------------------------------------------------------

def load_config(path: str | os.PathLike[str], schema: Schema, *, base: ParamSet | None = None,
                missing_ok: bool = False) -> ParamSet:
    """The ParamSet a YAML file describes, on top of ``base`` (default: the defaults).

    ``missing_ok``: a file that does not exist gives ``base`` unchanged (the default
    path may be absent on a fresh install); any other read error is a ConfigError.
    """
    p = os.fspath(path)
    base = schema.defaults() if base is None else base
    text = read_config_file(p, missing_ok=missing_ok)
    if text is None:
        return base
    return load_config_text(text, schema, base=base, origin=p)


_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
               (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def read_config_file(path: str, *, missing_ok: bool = False) -> str | None:
    """The UTF-8 text of a parameter file; None if it is missing and ``missing_ok``.

    Only a regular file of at most MAX_CONFIG_BYTES is read: a FIFO or a device is refused
    before it is opened (opening a FIFO would wait for a writer, a device may act on being
    opened) and checked again on the open descriptor. Every refusal is a ConfigError.
    """
    def refuse(why: str) -> ConfigError:
        return ConfigError(f"cannot read configuration file {path}: {why}")

    try:
        _check_regular(os.stat(path).st_mode, refuse)
        # O_NONBLOCK: should the path become a FIFO after the check, open() must not wait
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except FileNotFoundError:
        if missing_ok:
            return None
        raise ConfigError(f"configuration file {path} does not exist") from None
    except OSError as exc:
        raise refuse(exc.strerror or str(exc)) from None
    try:
        info = os.fstat(fd)
        _check_regular(info.st_mode, refuse)
        data = b""
        if info.st_size <= MAX_CONFIG_BYTES:
            with os.fdopen(os.dup(fd), "rb") as f:
                data = f.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise refuse(exc.strerror or errno.errorcode.get(exc.errno or 0, str(exc))) from None
    finally:
        os.close(fd)
    if info.st_size > MAX_CONFIG_BYTES or len(data) > MAX_CONFIG_BYTES:
        raise refuse(f"larger than {MAX_CONFIG_BYTES} bytes ({max(info.st_size, len(data))}); "
                     "a parameter file is a few KiB")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise refuse(f"not UTF-8 text (byte {data[exc.start:exc.start + 1]!r} at line {line})") from None


def _check_regular(mode: int, refuse: Callable[[str], ConfigError]) -> None:
    if stat.S_ISREG(mode):
        return
    kind = next((name for test, name in _FILE_KINDS if test(mode)), "not a file")
    raise refuse(f"{kind}, not a regular file")


def load_run_params(config_path: str | os.PathLike[str] | None, state_dir: str | os.PathLike[str] | None,
                    schema: Schema) -> tuple[ParamSet, ParamSet]:
    """What ``hfmcd run`` starts with: ``(configured, params)``.

    ``configured``: the defaults with the configuration file on top (``config_path``; None:
    :data:`DEFAULT_CONFIG_PATH`, which may be absent). ``params``: ``configured`` with
    ``state_dir``/params.yaml on top (what ``param save`` wrote; may be absent). The daemon
    keeps ``configured`` as the reference of the next ``param save``, so that file always
    holds everything tuned at run time, not only what changed since the last start.
    Any problem in either file raises ConfigError (``hfmcd run`` exits 78).
    """
    if config_path is None:
        configured = load_config(DEFAULT_CONFIG_PATH, schema, missing_ok=True)
    else:
        configured = load_config(config_path, schema)
    if state_dir is None:
        return configured, configured
    return configured, load_config(Path(state_dir) / SAVED_PARAMS_NAME, schema, base=configured, missing_ok=True)


def load_config_text(text: str, schema: Schema, *, base: ParamSet | None = None,
                     origin: str = "<text>") -> ParamSet:
    """As :func:`load_config`, from a string; ``origin`` names it in messages."""
    base = schema.defaults() if base is None else base
    values, problems = _read_values(text, schema, origin)
    if problems.count == 1:
        raise problems.kept[0]
    if problems.count:
        raise ConfigProblems(origin, problems.kept, problems.count)
    return base.with_changes(values)


def _read_values(text: str, schema: Schema, origin: str) -> tuple[dict[str, Any], _Problems]:
    loader: yaml.SafeLoader | None = None
    try:
        loader = yaml.SafeLoader(text)   # checks the characters: a NUL byte is refused here
        root = loader.get_single_node()
        problems = _Problems()
        if root is None:
            return {}, problems  # empty file (or only comments): nothing changes
        if not isinstance(root, yaml.MappingNode):
            raise ConfigError(f"{_where(origin, _line(root))}: the top level must be a mapping "
                              f"of parameter names to values, not a {_kind(root)}")
        values: dict[str, Any] = {}
        seen: dict[str, int | None] = {}
        groups = {s.name.rsplit(".", 1)[0] for s in schema if "." in s.name}
        _walk(root, "", loader, schema, groups, origin, values, seen, problems)
        return values, problems
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        char = f"#x{exc.character:04x}" if isinstance(exc.character, int) else repr(exc.character)
        raise ConfigError(f"{origin} line {line}: not YAML text: character {char} is not allowed "
                          f"({exc.reason})") from None
    except RecursionError:
        # PyYAML composes nested collections recursively; a parameter file is two levels deep
        raise ConfigError(f"{origin}: nested too deeply to be a parameter file "
                          "(names are group.name, at most a mapping of mappings)") from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{origin} line {mark.line + 1}, column {mark.column + 1}" if mark else origin
        problem = exc.problem or exc.context or "syntax error"
        kind = "YAML error" if isinstance(exc, yaml.constructor.ConstructorError) else "YAML syntax error"
        raise ConfigError(f"{where}: {kind}: {problem}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{origin}: YAML error: {str(exc)[:200]}") from None
    finally:
        if loader is not None:
            loader.dispose()


def _construct(loader: yaml.SafeLoader, node: yaml.Node) -> tuple[bool, Any]:
    """``(True, value)`` of a scalar node, or ``(False, why)`` when PyYAML cannot build it
    (an integer of more than 4300 digits, a date like 2026-13-45)."""
    try:
        return True, loader.construct_object(node)
    except (ValueError, TypeError, OverflowError) as exc:
        if isinstance(exc, yaml.YAMLError):
            raise
        return False, str(exc).split(";")[0][:120]


def _walk(node: yaml.MappingNode, prefix: str, loader: yaml.SafeLoader, schema: Schema,
          groups: set[str], origin: str, values: dict[str, Any], seen: dict[str, int | None],
          problems: _Problems) -> None:
    for knode, vnode in node.value:
        line = _line(knode)
        ok, key = _construct(loader, knode) if isinstance(knode, yaml.ScalarNode) else (True, None)
        if not ok or not isinstance(key, str):
            problems.add(lambda: ConfigError(f"{_where(origin, line)}: key {_short(_text(knode))} is not a "
                                             "parameter name (names are strings like group.name)"))
            continue
        name = prefix + knode.value
        if isinstance(vnode, yaml.MappingNode):
            if name in schema:
                problems.add(lambda: ConfigValueError(name, f"<mapping at line {_line(vnode)}>",
                                                      schema[name].allowed(), origin, line))
            elif name in groups or any(g.startswith(name + ".") for g in groups):
                _walk(vnode, name + ".", loader, schema, groups, origin, values, seen, problems)
            else:
                problems.add(lambda: _unknown(name + " (a group)", name, groups, origin, line))
            continue
        if name not in schema:
            if name in groups:
                members = ", ".join(s.name for s in schema if s.name.startswith(name + "."))
                problems.add(lambda: ConfigError(f"{_where(origin, line)}: {name!r} is a group of parameters "
                                                 f"({members}); give it a mapping of names to values"))
            else:
                problems.add(lambda: _unknown(name, name, (s.name for s in schema), origin, line))
            continue
        if name in seen:
            problems.add(lambda: ConfigError(f"{_where(origin, line)}: {name} is given twice "
                                             f"(first at line {seen[name]})"))
            continue
        seen[name] = line
        if not isinstance(vnode, yaml.ScalarNode):
            problems.add(lambda: ConfigValueError(name, f"<{_kind(vnode)}>", schema[name].allowed(), origin, line))
            continue
        ok, raw = _construct(loader, vnode)
        if not ok:
            problems.add(lambda: ConfigValueError(name, vnode.value, f"cannot be read ({raw}); "
                                                  f"{schema[name].allowed()}", origin, _line(vnode)))
            continue
        try:
            values[name] = schema[name].coerce(raw)
        except ParameterError as exc:
            problems.add(lambda: ConfigValueError(name, raw, exc.allowed, origin, _line(vnode)))


def _unknown(label: str, name: str, known: Iterable[str], origin: str, line: int | None) -> ConfigError:
    # a name far longer than any parameter's has no near match worth the search
    close = difflib.get_close_matches(name, list(known), n=1) if len(name) <= 100 else []
    hint = f" (did you mean {close[0]}?)" if close else ""
    return ConfigError(f"unknown parameter {_short(label)} in {_where(origin, line)}{hint}")


def _line(node: yaml.Node) -> int | None:
    return node.start_mark.line + 1 if node.start_mark is not None else None


def _kind(node: yaml.Node) -> str:
    return {yaml.MappingNode: "mapping", yaml.SequenceNode: "list"}.get(type(node), "scalar")


def _text(node: yaml.Node) -> str:
    return node.value if isinstance(node, yaml.ScalarNode) else f"<{_kind(node)}>"


# -- saving ------------------------------------------------------------------------------

def dump_config(params: ParamSet, *, reference: ParamSet | None = None, only_changed: bool = True,
                header: str | None = None) -> str:
    """YAML text for ``params``, nested by group, each value with its unit and range in a
    comment. ``only_changed``: only the parameters whose value differs from ``reference``
    (default: the schema's defaults), so the file says what was tuned, and a default that
    improves in a later version reaches every parameter nobody tuned."""
    schema = params.schema
    ref = schema.defaults() if reference is None else reference
    lines = [f"# {h}".rstrip() for h in (header or "hfmcd parameters").splitlines()]
    if only_changed:
        against = "the defaults" if reference is None else "the configuration it was loaded on"
        lines.append(f"# Written by hfmcd: the values that differ from {against}.")
    else:
        lines.append("# Written by hfmcd: every parameter.")
    group = None
    for spec in schema:
        value = params[spec.name]
        if only_changed and value == ref[spec.name]:
            continue
        g, _, leaf = spec.name.rpartition(".")
        if g != group:
            if g:
                lines.append(f"{g}:")
            group = g
        indent = "  " if g else ""
        lines.append(f"{indent}{leaf}: {_scalar(value)}  # {spec.allowed()}; default {_scalar(spec.default)}")
    return "\n".join(lines) + "\n"


def _scalar(v: Any) -> str:
    """A value as YAML 1.1 reads it back. Floats as PyYAML's representer writes them:
    YAML 1.1 takes ``1e-05`` for a string, so a '.0' goes before the exponent. (Values of a
    ParamSet are finite: the schema refuses inf and NaN.)"""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        text = repr(v).lower()
        return text.replace("e", ".0e", 1) if "." not in text and "e" in text else text
    return str(v)


def save_config(path: str | os.PathLike[str], params: ParamSet, *, reference: ParamSet | None = None,
                only_changed: bool = True, header: str | None = None, mode: int = 0o640) -> None:
    """Write :func:`dump_config` to ``path`` by atomic replace (see the module docstring).
    Raises OSError naming the path if it cannot be written; the old file is then intact."""
    atomic_write_text(path, dump_config(params, reference=reference, only_changed=only_changed,
                                        header=header), mode=mode)


def atomic_write_text(path: str | os.PathLike[str], text: str, mode: int = 0o640) -> None:
    target = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(target))
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(target)}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fchmod(f.fileno(), mode)
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    dfd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


# -- rider profiles ----------------------------------------------------------------------

def check_profile_name(name: str) -> str:
    """``name`` if it is a valid profile name (never a path); ParameterError otherwise."""
    if not isinstance(name, str) or not _PROFILE_NAME.fullmatch(name):
        raise ParameterError("profile", name, f"must be {PROFILE_NAME_RULE}")
    return name


def profile_path(directory: str | os.PathLike[str], name: str) -> Path:
    return Path(directory) / (check_profile_name(name) + PROFILE_SUFFIX)


def list_profiles(directory: str | os.PathLike[str]) -> list[str]:
    """Names of the profiles saved in ``directory`` (empty if it does not exist)."""
    try:
        entries = os.listdir(directory)
    except FileNotFoundError:
        return []
    names = (e[:-len(PROFILE_SUFFIX)] for e in entries if e.endswith(PROFILE_SUFFIX))
    return sorted(n for n in names if _PROFILE_NAME.fullmatch(n))


def save_profile(directory: str | os.PathLike[str], name: str, params: ParamSet, *,
                 reference: ParamSet | None = None) -> Path:
    """Save a rider profile (the parameters that differ from ``reference``); creates
    ``directory`` if needed. Returns the file written."""
    path = profile_path(directory, name)
    os.makedirs(directory, mode=0o750, exist_ok=True)
    save_config(path, params, reference=reference, header=f"hfmcd rider profile {name!r}")
    return path


def load_profile(directory: str | os.PathLike[str], name: str, schema: Schema, *,
                 base: ParamSet | None = None) -> ParamSet:
    """The ParamSet of profile ``name`` applied on ``base``; ConfigError naming the
    profiles there are if it does not exist."""
    path = profile_path(directory, name)
    if not path.exists():
        have = ", ".join(list_profiles(directory)) or "none"
        raise ConfigError(f"no rider profile {name!r} in {directory} (profiles: {have})")
    return load_config(path, schema, base=base)
