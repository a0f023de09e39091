"""Scenario files: a course, a rider, the chair and scheduled faults, written as YAML.

``parse_scenario(text, origin)`` turns the text of a scenario file into a validated
:class:`ScenarioSpec`; it does no I/O. :func:`load_scenario` reads a file and
:func:`shipped_scenario` one of the files inside the package (``hfmcd/sim/scenario_files``:
the named scenarios of :data:`hfmcd.sim.scenarios.SCENARIOS`); :func:`resolve_scenario`
takes either (what ``hfmcd run --sim NAME|FILE.yaml`` does). The format is described in
docs/simulator.md ("Scenario files").

Every problem is refused as a :class:`ScenarioFileError` (a ConfigError: ``hfmcd`` exits
78) naming the file, the line and the key, e.g. ``uphill.yaml:7: rider.mass_kg: 400 out of
range [30, 200] kg``; all problems of a file are reported at once. Values are checked by the
classes they build (Segment, Course, PushStrokes …), so a file accepts exactly what
the Python API accepts, with the line added.

The spec (:class:`~hfmcd.sim.scenario_spec.ScenarioSpec`, re-exported here) is pure: a
closed-loop harness or a bench takes ``spec.scenario``, ``spec.plant_params()`` and
``spec.sensor_params()``; the daemon's simulated chair also applies ``spec.node_faults()``
and the daemon ``spec.daemon_changes()``. Reading the YAML with lines is
:mod:`hfmcd.sim.yaml_fields`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import fields
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from hfmcd.errors import ConfigError, ParameterError
from hfmcd.sim.rider import (HandsOff, OneHandStrokes, Overlay, PushStrokes, RiderPattern,
                             Sequence)
from hfmcd.sim.scenario_spec import (ENCODER_RANGE, FAULT_KINDS, MASS_RANGE_KG,
                                     MAX_DURATION_S, MAX_FAULT_AT_S, MOTOR_FAULT_BITS,
                                     NODE_NAMES, PATTERN_KINDS, VALUE_FIELDS, FaultSpec,
                                     ScenarioSpec, commissioned_changes)
from hfmcd.sim.yaml_fields import NO_DEFAULT, Fields, Reader, join, mapping, sequence, typed

#: Where the shipped scenario files live (package data).
SHIPPED_DIR = "scenario_files"
SUFFIX = ".yaml"


class ScenarioFileError(ConfigError):
    """One or more problems in a scenario file; ``problems`` holds each line of the message."""

    def __init__(self, origin: str, problems: list[str]) -> None:
        self.origin = origin
        self.problems = problems
        if len(problems) == 1:
            super().__init__(problems[0])
        else:
            body = "\n".join(f"  {p}" for p in problems)
            super().__init__(f"{len(problems)} problems in {origin}:\n{body}")


# -- loading -------------------------------------------------------------------------------

def load_scenario(path: str | Path) -> ScenarioSpec:
    """The spec of a scenario file; ScenarioFileError when it cannot be read or is wrong.
    A file without ``name`` is named after the file (its stem)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioFileError(str(p), [f"{p}: cannot read the scenario file: {exc}"]) from None
    return parse_scenario(text, str(p), default_name=p.stem)


def shipped_names() -> list[str]:
    """Names of the scenario files inside the package."""
    folder = resources.files("hfmcd.sim").joinpath(SHIPPED_DIR)
    return sorted(e.name[:-len(SUFFIX)] for e in folder.iterdir() if e.name.endswith(SUFFIX))


@functools.cache
def shipped_scenario(name: str) -> ScenarioSpec:
    """The spec of a shipped scenario (read once); ParameterError listing the names when
    unknown."""
    names = shipped_names()
    if name not in names:
        raise ParameterError("scenario", name, f"must be one of {names} or a scenario file (.yaml)")
    entry = resources.files("hfmcd.sim").joinpath(SHIPPED_DIR, name + SUFFIX)
    return parse_scenario(entry.read_text(encoding="utf-8"), f"{SHIPPED_DIR}/{name}{SUFFIX}",
                          default_name=name)


def resolve_scenario(name_or_path: str | Path) -> ScenarioSpec:
    """A scenario file by its path (ending in .yaml or .yml, or with a directory in it), else
    a shipped scenario by name, else a file of that name; ParameterError listing the
    shipped names when there is neither."""
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith((".yaml", ".yml")) or "/" in text:
        return load_scenario(text)
    if text not in shipped_names() and Path(text).is_file():
        return load_scenario(text)
    return shipped_scenario(text)


# -- parsing -------------------------------------------------------------------------------

def parse_scenario(text: str, origin: str = "<text>", *, default_name: str = "") -> ScenarioSpec:
    """The validated spec a scenario file's text describes (no I/O)."""
    loader_class = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    loader = loader_class(text)
    ctx = Reader(origin, loader)
    try:
        root = loader.get_single_node()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark else ""
        raise ScenarioFileError(origin, [f"{origin}{line}: YAML syntax error: "
                                         f"{exc.problem or exc.context}"]) from None
    except yaml.YAMLError as exc:
        raise ScenarioFileError(origin, [f"{origin}: YAML error: {exc}"]) from None
    try:
        spec = _spec(ctx, root, default_name)
    finally:
        loader.dispose()
    if ctx.problems or spec is None:
        raise ScenarioFileError(origin, ctx.problems or [f"{origin}: empty scenario file"])
    return spec


_TOP_KEYS = ("name", "description", "duration_s", "seed", "initial_speed_m_s", "initial_charge",
             "initial_motor_temp_c", "course", "rider", "chair", "commissioned", "faults")


def _spec(ctx: Reader, root: yaml.Node | None, default_name: str) -> ScenarioSpec | None:
    from hfmcd.sim.scenarios import Scenario

    if root is None:
        return None
    top = mapping(ctx, root, "")
    if top is None:
        return None
    name = top.value("name", str, default_name or "scenario")
    description = top.value("description", str, "")
    duration = top.value("duration_s", float, lo=1e-3, hi=MAX_DURATION_S, unit="s")
    seed = top.value("seed", int, 0, lo=0, hi=2 ** 32 - 1)
    speed = top.value("initial_speed_m_s", float, 0.0, lo=-3.0, hi=3.0, unit="m/s")
    charge = top.value("initial_charge", float, 0.9, lo=0.0, hi=1.0)
    temp_node = top.node("initial_motor_temp_c")
    temp = None
    if temp_node is not None and not (isinstance(temp_node, yaml.ScalarNode)
                                      and ctx.scalar(temp_node) is None):
        temp = typed(ctx, temp_node, "initial_motor_temp_c", float, lo=-40.0, hi=200.0, unit="°C")
    course = _course(ctx, top.node("course"), top)
    mass, rider = _rider(ctx, top.node("rider"), top)
    encoder = _chair(ctx, top.node("chair"))
    commissioned = top.value("commissioned", bool, False)
    faults = _faults(ctx, top.node("faults"))
    top.finish(_TOP_KEYS)
    if ctx.problems or None in (name, duration, course, rider):
        return None
    scen = ctx.build(top, "", lambda: Scenario(
        name, duration, course, rider, seed=seed, initial_speed_m_s=speed, initial_charge=charge,
        initial_motor_temp_c=temp, description=description))
    if scen is None:
        return None
    return ScenarioSpec(scen, mass, encoder, bool(commissioned), tuple(faults), ctx.origin)


# -- course --------------------------------------------------------------------------------

_SEGMENT_KEYS = {"length_m": "length_m", "slope_rad": "along_slope_rad",
                 "camber_rad": "cross_slope_rad", "heading_rad": "heading_rad"}


def _course(ctx: Reader, node: yaml.Node | None, top: Fields) -> Any:
    from hfmcd.sim.scenarios import Course, Segment

    if node is None:
        ctx.problem(top.where, "", "'course' is required (a list of segments)")
        return None
    segments = []
    for i, snode in enumerate(sequence(ctx, node, "course")):
        path = f"course[{i}]"
        m = mapping(ctx, snode, path)
        if m is None:
            continue
        kw = {}
        for key, attr in _SEGMENT_KEYS.items():
            v = m.value(key, float, None if key != "length_m" else NO_DEFAULT,
                        unit="m" if key == "length_m" else "rad")
            if v is not None:
                kw[attr] = v
        m.finish(_SEGMENT_KEYS)
        if "length_m" in kw:
            segments.append((m, ctx.build(m, path, lambda kw=kw: Segment(**kw),
                                          {a: k for k, a in _SEGMENT_KEYS.items()})))
    if not segments or any(s is None for _, s in segments):
        return None
    built = tuple(s for _, s in segments)
    try:
        return Course(built)
    except ParameterError as exc:
        # a segment too short for the transitions around it: said at that segment
        at = next((i for i, g in enumerate(built) if exc.name == "length_m"
                   and g.length_m == exc.value and 0 < i < len(built) - 1), None)
        where = node if at is None else segments[at][0].items["length_m"][1]
        ctx.problem(where, "course" if at is None else f"course[{at}].length_m",
                    f"{exc.value!r} {exc.allowed}")
        return None


# -- rider ---------------------------------------------------------------------------------

_HANDS = ("both", "left", "right", "none")


def _rider(ctx: Reader, node: yaml.Node | None, top: Fields) -> tuple[float | None, Any]:
    if node is None:
        ctx.problem(top.where, "", "'rider' is required")
        return None, None
    m = mapping(ctx, node, "rider")
    if m is None:
        return None, None
    lo, hi = MASS_RANGE_KG
    mass = m.value("mass_kg", float, None, lo=lo, hi=hi, unit="kg")
    if m.has("patterns") and m.has("sequence"):
        ctx.problem(m.key_node("sequence"), "rider", "give 'patterns' or 'sequence', not both")
        return mass, None
    if m.has("patterns"):
        pattern = _overlay(ctx, m.node("patterns"), "rider.patterns")
        m.finish(("mass_kg", "patterns"))
        return mass, pattern
    if m.has("sequence"):
        pattern = _parts(ctx, m.node("sequence"), "rider.sequence")
        m.finish(("mass_kg", "sequence"))
        return mass, pattern
    return mass, _simple(ctx, m)


def _simple(ctx: Reader, m: Fields) -> Any:
    """The simple form: at rest hands off for ARM_S, then strokes with both hands (push
    strokes) or one (one-hand strokes) from start_s (default ARM_S) until stop_s."""
    from hfmcd.sim.scenarios import ARM_S

    hands = m.value("hands", str, "both", choices=_HANDS)
    if hands is None:
        m.finish(("mass_kg", "hands"))
        return None
    if hands == "none":
        m.finish(("mass_kg", "hands"))
        return HandsOff()
    cls = PushStrokes if hands == "both" else OneHandStrokes
    kw = _fields(ctx, m, cls, skip=("side",))
    m.finish(["mass_kg", "hands", *_field_types(cls, skip=("side",))])
    if kw is None:
        return None
    kw.setdefault("start_s", ARM_S)
    if cls is OneHandStrokes:
        kw["side"] = hands
    return ctx.build(m, "rider", lambda: cls(**kw))


def _field_types(cls: type, skip: tuple[str, ...] = ()) -> dict[str, type]:
    """A pattern class's settable fields and their types (float, int, bool, str)."""
    kinds = {"float": float, "int": int, "bool": bool, "str": str}
    return {f.name: kinds[str(f.type)] for f in fields(cls)
            if f.init and not f.name.startswith("_") and f.name not in skip}


def _fields(ctx: Reader, m: Fields, cls: type, skip: tuple[str, ...] = ()) -> dict[str, Any] | None:
    """The class's fields present in ``m``, typed; None when one is wrong."""
    kw: dict[str, Any] = {}
    ok = True
    for name, kind in _field_types(cls, skip).items():
        if not m.has(name):
            continue
        v = m.value(name, kind)
        if v is None:
            ok = False
        else:
            kw[name] = v
    return kw if ok else None


def _pattern(ctx: Reader, node: yaml.Node, path: str) -> RiderPattern | None:
    """One ``{kind: ..., fields}`` pattern."""
    m = mapping(ctx, node, path)
    return None if m is None else _pattern_of(ctx, m, path)


def _pattern_of(ctx: Reader, m: Fields, path: str, extra: tuple[str, ...] = ()
                ) -> RiderPattern | None:
    """The pattern of ``m``'s kind and fields; ``extra`` keys are the caller's (taken)."""
    kind = m.value("kind", str, choices=tuple(PATTERN_KINDS))
    if kind is None:
        m.skip_rest()            # the fields cannot be checked without the kind
        return None
    cls = PATTERN_KINDS[kind]
    kw = _fields(ctx, m, cls)
    m.finish(["kind", *extra, *_field_types(cls)])
    if kw is None:
        return None
    return ctx.build(m, path, lambda: cls(**kw))


def _overlay(ctx: Reader, node: yaml.Node | None, path: str) -> RiderPattern | None:
    """A list of patterns at once: one pattern as itself, several as an Overlay."""
    built = [_pattern(ctx, p, f"{path}[{i}]") for i, p in enumerate(sequence(ctx, node, path))]
    if not built or any(p is None for p in built):
        return None
    return built[0] if len(built) == 1 else Overlay(tuple(built))


def _parts(ctx: Reader, node: yaml.Node | None, path: str) -> RiderPattern | None:
    """A Sequence: parts ``{at_s, kind, ...}`` or ``{at_s, patterns: [...]}``, each seeing
    time from its own at_s."""
    parts: list[tuple[float, RiderPattern | None]] = []
    for i, pnode in enumerate(sequence(ctx, node, path)):
        ppath = f"{path}[{i}]"
        m = mapping(ctx, pnode, ppath)
        if m is None:
            parts.append((None, None))
            continue
        at = m.value("at_s", float, lo=0.0, unit="s")
        if m.has("patterns"):
            pattern = _overlay(ctx, m.node("patterns"), f"{ppath}.patterns")
            m.finish(("at_s", "patterns"))
        else:
            pattern = _pattern_of(ctx, m, ppath, extra=("at_s",))
        parts.append((at, pattern))
    if not parts or any(a is None or p is None for a, p in parts):
        return None
    return ctx.build(node, path, lambda: Sequence(tuple(parts)))


# -- chair ---------------------------------------------------------------------------------

def _chair(ctx: Reader, node: yaml.Node | None) -> int | None:
    m = mapping(ctx, node, "chair")
    if m is None:
        return None
    lo, hi = ENCODER_RANGE
    counts = m.value("encoder_counts_per_rev", int, None, lo=lo, hi=hi, unit="counts")
    m.finish(("encoder_counts_per_rev",))
    return counts


# -- faults --------------------------------------------------------------------------------

_FAULT_COMMON = ("at_s", "node", "kind", "duration_s", "until_s")


def _faults(ctx: Reader, node: yaml.Node | None) -> list[FaultSpec]:
    out = []
    for i, fnode in enumerate(sequence(ctx, node, "faults")):
        spec = _fault(ctx, fnode, f"faults[{i}]")
        if spec is not None:
            out.append(spec)
    return out


def _fault(ctx: Reader, node: yaml.Node, path: str) -> FaultSpec | None:
    m = mapping(ctx, node, path)
    if m is None:
        return None
    at = m.value("at_s", float, lo=0.0, hi=MAX_FAULT_AT_S, unit="s")
    name = m.value("node", str, choices=NODE_NAMES)
    kind = m.value("kind", str, choices=FAULT_KINDS)
    if m.has("duration_s") and m.has("until_s"):
        ctx.problem(m.key_node("until_s"), path, "give 'duration_s' or 'until_s', not both")
        m.skip_rest()
        return None
    duration = m.value("duration_s", float, None, lo=0.0, hi=MAX_DURATION_S, unit="s")
    until = m.value("until_s", float, None, lo=0.0, unit="s")
    if kind is None or name is None:
        m.skip_rest()
        return None
    handler = _FAULT_HANDLERS[kind]
    result = handler(ctx, m, path, name)
    if at is None or result is None:
        m.skip_rest()
        return None
    extra, keys = result
    m.finish((*_FAULT_COMMON, *keys))
    if until is not None and until <= at:
        ctx.problem(m.key_node("until_s"), join(path, "until_s"),
                    f"{until!r} must be after at_s = {at!r} s")
        return None
    end = at + duration if duration is not None else (until if until is not None else math.inf)
    if kind == "gyro_impulse" and not math.isfinite(end):
        ctx.problem(node, path, "gyro_impulse needs duration_s (or until_s)")
        return None
    return FaultSpec(at, name, kind, end, line=node.start_mark.line + 1, **extra)


# A kind's handler reads its own keys: (FaultSpec fields, the keys it took), None when wrong.
_Result = "tuple[dict[str, Any], tuple[str, ...]] | None"
_Handler = Callable[[Reader, Fields, str, str], _Result]


def _injection(changes: dict[str, Any], keys: tuple[str, ...]) -> tuple[dict[str, Any], tuple[str, ...]]:
    """FaultInjection fields for a node-level kind (values within FaultInjection's ranges)."""
    return {"injection": changes}, keys


def _flag(field_name: str) -> _Handler:
    def handler(ctx: Reader, m: Fields, path: str, node: str) -> _Result:
        return _injection({field_name: True}, ())
    return handler


def _counter_jump(ctx: Reader, m: Fields, path: str, node: str) -> _Result:
    frames = m.value("frames", int, 5, lo=1, hi=14, unit="frames")
    return None if frames is None else _injection({"counter_jump": frames}, ("frames",))


def _wrong_dlc(ctx: Reader, m: Fields, path: str, node: str) -> _Result:
    # default 2: shorter than every message the nodes send (5 to 8 bytes, the DBC)
    dlc = m.value("dlc", int, 2, lo=0, hi=8, unit="bytes")
    return None if dlc is None else _injection({"wrong_dlc": dlc}, ("dlc",))


def _babble(ctx: Reader, m: Fields, path: str, node: str) -> _Result:
    rate = m.value("rate_hz", float, None, lo=1.0, hi=1e6, unit="Hz")
    arb = m.value("id", int, None, lo=0, hi=0x7FF)
    if (m.has("rate_hz") and rate is None) or (m.has("id") and arb is None):
        return None
    return _injection({"babble_rate_hz": rate, "babble_id": arb}, ("rate_hz", "id"))


def _per_field(table: str, lo: float | None) -> _Handler:
    """bias / noise: values keyed by the node's sample fields (SI units)."""
    def handler(ctx: Reader, m: Fields, path: str, node: str) -> _Result:
        names = VALUE_FIELDS[node]
        values = {}
        for name in names:
            if m.has(name):
                v = m.value(name, float, lo=lo)
                if v is None:
                    return None
                values[name] = v
        if not values:
            m.finish((*_FAULT_COMMON, *names))     # a field of another node: say which
            ctx.problem(m.where, path, f"no sample field of {node} given "
                                       f"(one or more of {', '.join(names)})")
            return None
        return _injection({table: values}, names)
    return handler


def _gyro_impulse(ctx: Reader, m: Fields, path: str, node: str) -> _Result:
    if node != "IMU":
        ctx.problem(m.key_node("node"), join(path, "node"), "gyro_impulse is a fault of the IMU")
        return None
    rate = m.value("rate_rad_s", float, lo=-10.0, hi=10.0, unit="rad/s")
    return None if rate is None else ({"gyro_rate_rad_s": rate}, ("rate_rad_s",))


def _motor_fault(ctx: Reader, m: Fields, path: str, node: str) -> _Result:
    if not node.startswith("MOTOR_"):
        ctx.problem(m.key_node("node"), join(path, "node"), "motor_fault is a fault of MOTOR_L or MOTOR_R")
        return None
    bnode = m.node("bits")
    bits = 0
    items = [bnode] if isinstance(bnode, yaml.ScalarNode) else sequence(ctx, bnode, join(path, "bits"))
    if bnode is None:
        ctx.problem(m.where, path, f"'bits' is required (one or more of {', '.join(MOTOR_FAULT_BITS)})")
        return None
    for b in items:
        v = typed(ctx, b, join(path, "bits"), str, choices=tuple(MOTOR_FAULT_BITS))
        if v is None:
            return None
        bits |= MOTOR_FAULT_BITS[v]
    return {"motor_fault_bits": bits}, ("bits",)


_FAULT_HANDLERS: dict[str, _Handler] = {
    "silent": _flag("silent"), "stuck": _flag("stuck"), "corrupt_crc": _flag("corrupt_crc"),
    "freeze_counter": _flag("freeze_counter"), "counter_jump": _counter_jump,
    "wrong_dlc": _wrong_dlc, "babble": _babble, "bias": _per_field("bias", None),
    "noise": _per_field("noise_std", 0.0), "gyro_impulse": _gyro_impulse,
    "motor_fault": _motor_fault,
}


__all__ = ["FAULT_KINDS", "FaultSpec", "PATTERN_KINDS", "ScenarioFileError", "ScenarioSpec",
           "commissioned_changes", "load_scenario", "parse_scenario", "resolve_scenario",
           "shipped_names", "shipped_scenario"]
