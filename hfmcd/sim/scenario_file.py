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

What a spec gives its users:

- ``spec.scenario``: the :class:`~hfmcd.sim.scenarios.Scenario` (course, rider pattern,
  duration, seed), for :class:`~hfmcd.sim.simulation.ChairSimulation` or
  :func:`~hfmcd.sim.closedloop.run_closed_loop`;
- ``spec.plant_params()``, ``spec.sensor_params()``: the simulated chair with this rider's
  mass (``PlantParameters.for_rider``), its encoder and the sensor-level faults (gyro
  impulses);
- ``spec.daemon_changes()``: the daemon's parameters this chair implies (its encoder; with
  ``commissioned: true`` the rider's identified model, see :func:`commissioned_changes`);
- ``spec.faults``: the scheduled faults (:class:`FaultSpec`), which the simulated nodes
  apply at chair time (``hfmcd.runtime.simworld``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import MISSING, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from hfmcd.errors import ConfigError, ParameterError
from hfmcd.sim.plant import PlantParameters
from hfmcd.sim.rider import (HandsOff, HelperPush, OneHandStrokes, Overlay, PushStrokes,
                             RiderPattern, Sequence, SteadyPush, WheelieAction)
from hfmcd.sim.sensors import GyroImpulse, SensorParameters

if TYPE_CHECKING:
    from hfmcd.params.schema import ParamSet
    from hfmcd.sim.scenarios import Scenario

#: Where the shipped scenario files live (package data).
SHIPPED_DIR = "scenario_files"
SUFFIX = ".yaml"

#: The rider's mass a file may give, kg: from a light adult to a heavy one (the plant's
#: inertias scale with it, docs/simulator.md).
MASS_RANGE_KG = (30.0, 200.0)
#: The simulated encoder's resolution: the daemon's chair.encoder_counts_per_rev range.
ENCODER_RANGE = (16, 65535)
#: Longest scenario a file may ask for, s.
MAX_DURATION_S = 3600.0
#: Chair time at which a scheduled fault may start, s (within the longest scenario).
MAX_FAULT_AT_S = MAX_DURATION_S

#: The rider pattern kinds and the classes of hfmcd.sim.rider they build.
PATTERN_KINDS: dict[str, type] = {
    "push": PushStrokes, "one_hand": OneHandStrokes, "wheelie": WheelieAction,
    "hands_off": HandsOff, "steady": SteadyPush, "helper": HelperPush,
}

#: Fault kinds the simulated nodes show on the bus (FaultInjection), as ``hfmcd sim --fault``
#: names them, plus ``bias`` and ``noise`` on named sample fields.
NODE_FAULT_KINDS = ("silent", "stuck", "corrupt_crc", "freeze_counter", "counter_jump",
                    "wrong_dlc", "babble", "bias", "noise")
#: Faults at the physical value: an added pitch-gyro rate (fig. 3.11) and motor hardware faults.
SENSOR_FAULT_KINDS = ("gyro_impulse", "motor_fault")
FAULT_KINDS = NODE_FAULT_KINDS + SENSOR_FAULT_KINDS

# What the simulated nodes have (hfmcd.sim.nodes: NODE_NAMES, each class's VALUE_FIELDS;
# hfmcd.protocol.MotorFault), written out so that reading a scenario needs neither the bus
# side nor the codec (the import layers); tests/unit/test_scenarios.py checks they agree.
NODE_NAMES = ("MOTOR_L", "MOTOR_R", "RIM_L", "RIM_R", "IMU")
_MOTOR_FIELDS = ("encoder_count", "supply_voltage_v", "temperature_c", "torque_nm")
VALUE_FIELDS: dict[str, tuple[str, ...]] = {
    "MOTOR_L": _MOTOR_FIELDS, "MOTOR_R": _MOTOR_FIELDS, "RIM_L": ("torque_nm",),
    "RIM_R": ("torque_nm",),
    "IMU": ("accel_x_m_s2", "accel_z_m_s2", "pitch_rate_rad_s", "yaw_rate_rad_s")}
MOTOR_FAULT_BITS = {"overcurrent": 1 << 0, "overtemperature": 1 << 1, "encoder": 1 << 2,
                    "undervoltage": 1 << 3, "overvoltage": 1 << 4, "hardware": 1 << 5}
_NO_VALUE = object()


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


@dataclass(frozen=True)
class FaultSpec:
    """One scheduled fault: on ``node`` from chair time ``at_s`` until ``until_s`` (inf: to
    the end of the run).

    injection         FaultInjection fields for the node-level kinds (None as
                      ``babble_rate_hz``: the bus's full line rate)
    gyro_rate_rad_s   gyro_impulse: added to the true pitch rate, rad/s
    motor_fault_bits  motor_fault: MotorFault bits the motor's hardware reports
    line              the fault's line in its file (for messages)
    """

    at_s: float
    node: str
    kind: str
    until_s: float = math.inf
    injection: Mapping[str, Any] = field(default_factory=dict)
    gyro_rate_rad_s: float = 0.0
    motor_fault_bits: int = 0
    line: int | None = field(default=None, compare=False)

    def active(self, t_s: float) -> bool:
        """True while the fault is in force at chair time ``t_s``."""
        return self.at_s <= t_s < self.until_s


@dataclass(frozen=True)
class ScenarioSpec:
    """A scenario file's content, validated.

    scenario                the course, the rider pattern, duration, seed
    rider_mass_kg           None: the plant's default rider (70 kg, PlantParameters)
    encoder_counts_per_rev  None: the default (4096) for the chair and the daemon alike
    commissioned            the daemon runs with this rider's identified model
    faults                  scheduled faults, in the file's order
    origin                  the file it came from (for messages)
    """

    scenario: Scenario
    rider_mass_kg: float | None = None
    encoder_counts_per_rev: int | None = None
    commissioned: bool = False
    faults: tuple[FaultSpec, ...] = ()
    origin: str = field(default="", compare=False)

    @property
    def name(self) -> str:
        return self.scenario.name

    @property
    def duration_s(self) -> float:
        return self.scenario.duration_s

    def with_duration(self, duration_s: float) -> ScenarioSpec:
        """The same spec run for ``duration_s`` of chair time (the rider's pattern carries on)."""
        return replace(self, scenario=replace(self.scenario, duration_s=duration_s))

    def plant_params(self) -> PlantParameters:
        """The simulated chair with this rider."""
        p = PlantParameters()
        return p if self.rider_mass_kg is None else p.for_rider(self.rider_mass_kg)

    def sensor_params(self) -> SensorParameters:
        """The simulated sensors: the default ones with this encoder and the gyro impulses."""
        changes: dict[str, Any] = {}
        if self.encoder_counts_per_rev is not None:
            changes["encoder_counts_per_rev"] = self.encoder_counts_per_rev
        impulses = tuple(GyroImpulse(f.at_s, f.until_s - f.at_s, f.gyro_rate_rad_s)
                         for f in self.faults if f.kind == "gyro_impulse")
        if impulses:
            changes["gyro_impulses"] = impulses
        base = SensorParameters()
        return replace(base, **changes) if changes else base

    def node_faults(self) -> tuple[FaultSpec, ...]:
        """The faults the nodes apply on the bus (every kind but gyro_impulse)."""
        return tuple(f for f in self.faults if f.kind != "gyro_impulse")

    def daemon_changes(self, params: ParamSet | None = None) -> dict[str, Any]:
        """Parameter changes for the daemon that drives this chair: its encoder's
        resolution, and with ``commissioned`` the rider's identified model
        (:func:`commissioned_changes`, designed with ``params``' sensorless.* values)."""
        out: dict[str, Any] = {}
        if self.encoder_counts_per_rev is not None:
            out["chair.encoder_counts_per_rev"] = self.encoder_counts_per_rev
        if self.commissioned:
            out.update(commissioned_changes(self.plant_params(), params))
        return out


def commissioned_changes(plant: PlantParameters, params: ParamSet | None = None) -> dict[str, float]:
    """What commissioning this chair sets (docs/commissioning.md), from the plant's truth.

    The identification measures J_θ and J_yaw exactly (to 0.5 %) and a damping at least the
    plant's viscous B (its rolling loss adds a little, tests/integration/
    test_commissioning_sim.py); the balance measures φ0. This takes the plant's own model
    (``nominal_chair_model``: J_θ, B_θ, J_yaw, B_yaw, J_φ, B_φ, φ0, both wheels' inertia)
    and the nominal sensorless values the proposal puts below it on the stability side of
    (5.15) (``hfmcd.commissioning.proposal.propose`` with no estimation error).
    """
    from hfmcd.commissioning.proposal import ProposalConfig, propose
    from hfmcd.commissioning.regression import AxisFit

    m = plant.nominal_chair_model()
    config = ProposalConfig() if params is None else ProposalConfig(
        J_M=params["sensorless.J_M"], B_M=params["sensorless.B_M"], A=params["sensorless.A"],
        dob_cutoff_rad_s=params["observer.dob_cutoff_rad_s"])
    nan = math.nan
    exact = AxisFit(m.J_theta, m.B_theta, nan, nan, 0.0, 0.0, 0.0, 0.0, nan, nan, 0.0, 0,
                    np.full((6, 6), nan))
    proposal = propose(exact, None, config)
    return {"chair.J_theta": m.J_theta, "chair.B_theta": m.B_theta, "chair.J_yaw": m.J_yaw,
            "chair.B_yaw": m.B_yaw, "chair.J_phi": m.J_phi, "chair.B_phi": m.B_phi,
            "chair.phi0_rad": m.phi0_rad, "chair.wheel_inertia_kg_m2": 2.0 * plant.wheel_inertia_kg_m2,
            "sensorless.J_n": proposal.J_n, "sensorless.B_n": proposal.B_n}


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


def shipped_scenario(name: str) -> ScenarioSpec:
    """The spec of a shipped scenario; ParameterError listing the names when unknown."""
    names = shipped_names()
    if name not in names:
        raise ParameterError("scenario", name, f"must be one of {names} or a scenario file (.yaml)")
    entry = resources.files("hfmcd.sim").joinpath(SHIPPED_DIR, name + SUFFIX)
    return parse_scenario(entry.read_text(encoding="utf-8"), f"{SHIPPED_DIR}/{name}{SUFFIX}",
                          default_name=name)


def resolve_scenario(name_or_path: str | Path) -> ScenarioSpec:
    """A shipped scenario by name, or a file by its path (anything ending in .yaml/.yml or
    naming an existing file)."""
    text = str(name_or_path)
    if text.endswith((".yaml", ".yml")) or Path(text).is_file():
        return load_scenario(text)
    return shipped_scenario(text)


# -- parsing -------------------------------------------------------------------------------

def parse_scenario(text: str, origin: str = "<text>", *, default_name: str = "") -> ScenarioSpec:
    """The validated spec a scenario file's text describes (no I/O)."""
    loader_class = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    loader = loader_class(text)
    ctx = _Context(origin, loader)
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


class _Context:
    """The file being read: its name, the YAML loader (to construct scalars) and the
    problems found so far."""

    def __init__(self, origin: str, loader: Any) -> None:
        self.origin = origin
        self.loader = loader
        self._found: list[tuple[int, str]] = []

    def problem(self, node: yaml.Node | None, path: str, message: str) -> None:
        n = node.start_mark.line + 1 if node is not None and node.start_mark else 0
        line = f":{n}" if n else ""
        self._found.append((n, f"{self.origin}{line}: {path}: {message}" if path
                            else f"{self.origin}{line}: {message}"))

    @property
    def problems(self) -> list[str]:
        """The problems found, in the order of their lines."""
        return [text for _, text in sorted(self._found, key=lambda p: p[0])]

    def scalar(self, node: yaml.Node) -> Any:
        return self.loader.construct_object(node)

    def build(self, where: _Map | yaml.Node, path: str, make: Callable[[], Any],
              keys: Mapping[str, str] | None = None) -> Any:
        """``make()``, or None with the problem recorded when it raises ParameterError
        (the class's own check, naming its field: reported at that field's key when
        ``where`` is the mapping that holds it)."""
        try:
            return make()
        except ParameterError as exc:
            name = (keys or {}).get(exc.name, exc.name)      # the file's name of the field
            node = where
            if isinstance(where, _Map):
                node = where.items[name][1] if name in where.items else where.where
            self.problem(node, _join(path, name) if name else path,
                         f"{exc.value!r} {exc.allowed}")
            return None


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _kind(node: yaml.Node) -> str:
    return {yaml.MappingNode: "a mapping", yaml.SequenceNode: "a list"}.get(type(node), "a value")


class _Map:
    """A YAML mapping whose keys are taken one by one; :meth:`finish` reports the rest."""

    def __init__(self, ctx: _Context, node: yaml.MappingNode, path: str) -> None:
        self.ctx, self.where, self.path = ctx, node, path
        self.items: dict[str, tuple[yaml.Node, yaml.Node]] = {}
        for knode, vnode in node.value:
            key = knode.value if isinstance(knode, yaml.ScalarNode) else None
            if not isinstance(key, str) or knode.tag != "tag:yaml.org,2002:str":
                ctx.problem(knode, path, f"key {key!r} is not a name")
            elif key in self.items:
                first = self.items[key][0].start_mark.line + 1
                ctx.problem(knode, _join(path, key), f"given twice (first at line {first})")
            else:
                self.items[key] = (knode, vnode)
        self.taken: set[str] = set()

    def has(self, key: str) -> bool:
        return key in self.items

    def node(self, key: str) -> yaml.Node | None:
        self.taken.add(key)
        item = self.items.get(key)
        return None if item is None else item[1]

    def key_node(self, key: str) -> yaml.Node:
        """The node of ``key`` itself (its line), or the mapping's when absent."""
        item = self.items.get(key)
        return self.where if item is None else item[0]

    def value(self, key: str, kind: type, default: Any = _NO_VALUE, *,
              lo: float | None = None, hi: float | None = None, unit: str = "",
              choices: tuple[str, ...] = ()) -> Any:
        """The key's value checked for ``kind`` (float, int, bool, str), the range
        [lo, hi] and ``choices``; ``default`` when absent (required when not given).
        None with the problem recorded when wrong."""
        path = _join(self.path, key)
        vnode = self.node(key)
        if vnode is None:
            if default is _NO_VALUE:
                self.ctx.problem(self.where, self.path, f"{key!r} is required")
                return None
            return default
        return _typed(self.ctx, vnode, path, kind, lo=lo, hi=hi, unit=unit, choices=choices)

    def finish(self, known: list[str] | tuple[str, ...] | set[str]) -> None:
        """Report every key not taken, naming the known ones."""
        for key, (knode, _) in self.items.items():
            if key not in self.taken:
                names = ", ".join(sorted(known))
                self.ctx.problem(knode, _join(self.path, key), f"unknown key (known here: {names})")


def _typed(ctx: _Context, vnode: yaml.Node, path: str, kind: type, *, lo: float | None = None,
           hi: float | None = None, unit: str = "", choices: tuple[str, ...] = ()) -> Any:
    if not isinstance(vnode, yaml.ScalarNode):
        ctx.problem(vnode, path, f"must be {_what(kind)}, not {_kind(vnode)}")
        return None
    raw = ctx.scalar(vnode)
    value: Any = raw
    if kind is float and isinstance(raw, (int, float)) and not isinstance(raw, bool):
        value = float(raw)
    elif kind is int and isinstance(raw, float) and raw.is_integer():
        value = int(raw)
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
        hint = ""
        if kind in (float, int) and isinstance(raw, str) and _numeric(raw):
            hint = " (YAML reads an exponent without a '.' as text: write 1.0e3)"
        ctx.problem(vnode, path, f"{raw!r} must be {_what(kind)}{hint}")
        return None
    if kind is float and math.isnan(value):
        ctx.problem(vnode, path, f"{raw!r} must be a number")
        return None
    if choices and value not in choices:
        ctx.problem(vnode, path, f"{raw!r} must be one of {', '.join(choices)}")
        return None
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        ctx.problem(vnode, path, f"{raw!r} out of range [{_num(lo)}, {_num(hi)}]"
                                 + (f" {unit}" if unit else ""))
        return None
    return value


def _numeric(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _what(kind: type) -> str:
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}[kind]


def _num(x: float | None) -> str:
    if x is None:
        return "inf"
    return f"{x:g}"


def _mapping(ctx: _Context, node: yaml.Node | None, path: str) -> _Map | None:
    if node is None:
        return None
    if not isinstance(node, yaml.MappingNode):
        ctx.problem(node, path, f"must be a mapping, not {_kind(node)}")
        return None
    return _Map(ctx, node, path)


def _sequence(ctx: _Context, node: yaml.Node | None, path: str) -> list[yaml.Node]:
    if node is None:
        return []
    if not isinstance(node, yaml.SequenceNode):
        ctx.problem(node, path, f"must be a list, not {_kind(node)}")
        return []
    if not node.value:
        ctx.problem(node, path, "must not be empty")
    return list(node.value)


_TOP_KEYS = ("name", "description", "duration_s", "seed", "initial_speed_m_s", "initial_charge",
             "initial_motor_temp_c", "course", "rider", "chair", "commissioned", "faults")


def _spec(ctx: _Context, root: yaml.Node | None, default_name: str) -> ScenarioSpec | None:
    from hfmcd.sim.scenarios import Scenario

    if root is None:
        return None
    top = _mapping(ctx, root, "")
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
        temp = _typed(ctx, temp_node, "initial_motor_temp_c", float, lo=-40.0, hi=200.0, unit="°C")
    course = _course(ctx, top.node("course"), top)
    mass, rider = _rider(ctx, top.node("rider"), top)
    encoder = _chair(ctx, top.node("chair"))
    commissioned = top.value("commissioned", bool, False)
    faults = _faults(ctx, top.node("faults"))
    top.finish(_TOP_KEYS)
    if ctx.problems or None in (name, duration, course, rider):
        return None
    scen = ctx.build(root, "", lambda: Scenario(
        name, duration, course, rider, seed=seed, initial_speed_m_s=speed, initial_charge=charge,
        initial_motor_temp_c=temp, description=description))
    if scen is None:
        return None
    return ScenarioSpec(scen, mass, encoder, bool(commissioned), tuple(faults), ctx.origin)


# -- course --------------------------------------------------------------------------------

_SEGMENT_KEYS = {"length_m": "length_m", "slope_rad": "along_slope_rad",
                 "camber_rad": "cross_slope_rad", "heading_rad": "heading_rad"}


def _course(ctx: _Context, node: yaml.Node | None, top: _Map) -> Any:
    from hfmcd.sim.scenarios import Course, Segment

    if node is None:
        ctx.problem(top.where, "", "'course' is required (a list of segments)")
        return None
    segments = []
    for i, snode in enumerate(_sequence(ctx, node, "course")):
        path = f"course[{i}]"
        m = _mapping(ctx, snode, path)
        if m is None:
            continue
        kw = {}
        for key, attr in _SEGMENT_KEYS.items():
            v = m.value(key, float, None if key != "length_m" else _NO_VALUE,
                        unit="m" if key == "length_m" else "rad")
            if v is not None:
                kw[attr] = v
        m.finish(_SEGMENT_KEYS)
        if "length_m" in kw:
            segments.append((snode, ctx.build(m, path, lambda kw=kw: Segment(**kw),
                                              {a: k for k, a in _SEGMENT_KEYS.items()})))
    if not segments or any(s is None for _, s in segments):
        return None
    built = tuple(s for _, s in segments)
    return ctx.build(node, "course", lambda: Course(built))


# -- rider ---------------------------------------------------------------------------------

_HANDS = ("both", "left", "right", "none")


def _rider(ctx: _Context, node: yaml.Node | None, top: _Map) -> tuple[float | None, Any]:
    if node is None:
        ctx.problem(top.where, "", "'rider' is required")
        return None, None
    m = _mapping(ctx, node, "rider")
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


def _simple(ctx: _Context, m: _Map) -> Any:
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


def _fields(ctx: _Context, m: _Map, cls: type, skip: tuple[str, ...] = ()) -> dict[str, Any] | None:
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


def _pattern(ctx: _Context, node: yaml.Node, path: str, extra: tuple[str, ...] = ()
             ) -> tuple[_Map | None, RiderPattern | None]:
    """One ``{kind: ..., fields}`` pattern; ``extra`` keys are left to the caller."""
    m = _mapping(ctx, node, path)
    if m is None:
        return None, None
    return m, _pattern_of(ctx, m, path, extra)


def _pattern_of(ctx: _Context, m: _Map, path: str, extra: tuple[str, ...] = ()
                ) -> RiderPattern | None:
    kind = m.value("kind", str, choices=tuple(PATTERN_KINDS))
    if kind is None:
        m.taken.update(m.items)            # the fields cannot be checked without the kind
        return None
    cls = PATTERN_KINDS[kind]
    kw = _fields(ctx, m, cls)
    m.finish(["kind", *extra, *_field_types(cls)])
    if kw is None:
        return None
    return ctx.build(m, path, lambda: cls(**kw))


def _overlay(ctx: _Context, node: yaml.Node | None, path: str) -> RiderPattern | None:
    """A list of patterns at once: one pattern as itself, several as an Overlay."""
    built = [_pattern(ctx, p, f"{path}[{i}]")[1] for i, p in enumerate(_sequence(ctx, node, path))]
    if not built or any(p is None for p in built):
        return None
    return built[0] if len(built) == 1 else Overlay(tuple(built))


def _parts(ctx: _Context, node: yaml.Node | None, path: str) -> RiderPattern | None:
    """A Sequence: parts ``{at_s, kind, ...}`` or ``{at_s, patterns: [...]}``, each seeing
    time from its own at_s."""
    parts: list[tuple[float, RiderPattern | None]] = []
    for i, pnode in enumerate(_sequence(ctx, node, path)):
        ppath = f"{path}[{i}]"
        m = _mapping(ctx, pnode, ppath)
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

def _chair(ctx: _Context, node: yaml.Node | None) -> int | None:
    m = _mapping(ctx, node, "chair")
    if m is None:
        return None
    lo, hi = ENCODER_RANGE
    counts = m.value("encoder_counts_per_rev", int, None, lo=lo, hi=hi, unit="counts")
    m.finish(("encoder_counts_per_rev",))
    return counts


# -- faults --------------------------------------------------------------------------------

_FAULT_COMMON = ("at_s", "node", "kind", "duration_s", "until_s")


def _faults(ctx: _Context, node: yaml.Node | None) -> list[FaultSpec]:
    out = []
    for i, fnode in enumerate(_sequence(ctx, node, "faults")):
        spec = _fault(ctx, fnode, f"faults[{i}]")
        if spec is not None:
            out.append(spec)
    return out


def _fault(ctx: _Context, node: yaml.Node, path: str) -> FaultSpec | None:
    m = _mapping(ctx, node, path)
    if m is None:
        return None
    at = m.value("at_s", float, lo=0.0, hi=MAX_FAULT_AT_S, unit="s")
    name = m.value("node", str, choices=NODE_NAMES)
    kind = m.value("kind", str, choices=FAULT_KINDS)
    if m.has("duration_s") and m.has("until_s"):
        ctx.problem(m.key_node("until_s"), path, "give 'duration_s' or 'until_s', not both")
        m.taken.update(m.items)
        return None
    duration = m.value("duration_s", float, None, lo=0.0, hi=MAX_DURATION_S, unit="s")
    until = m.value("until_s", float, None, lo=0.0, unit="s")
    if kind is None or name is None:
        m.taken.update(m.items)
        return None
    handler = _FAULT_HANDLERS[kind]
    result = handler(ctx, m, path, name)
    if at is None or result is None:
        m.taken.update(m.items)
        return None
    extra, keys = result
    m.finish((*_FAULT_COMMON, *keys))
    if until is not None and until <= at:
        ctx.problem(m.key_node("until_s"), _join(path, "until_s"),
                    f"{until!r} must be after at_s = {at!r} s")
        return None
    end = at + duration if duration is not None else (until if until is not None else math.inf)
    if kind == "gyro_impulse" and not math.isfinite(end):
        ctx.problem(node, path, "gyro_impulse needs duration_s (or until_s)")
        return None
    return FaultSpec(at, name, kind, end, line=node.start_mark.line + 1, **extra)


_Handler = Callable[[_Context, _Map, str, str], "tuple[dict[str, Any], tuple[str, ...]] | None"]


def _injection(ctx: _Context, m: _Map, path: str, changes: dict[str, Any],
               keys: tuple[str, ...]) -> tuple[dict[str, Any], tuple[str, ...]]:
    """FaultInjection fields (checked here within FaultInjection's own ranges)."""
    return {"injection": changes}, keys


def _flag(field_name: str) -> _Handler:
    def handler(ctx: _Context, m: _Map, path: str, node: str):
        return _injection(ctx, m, path, {field_name: True}, ())
    return handler


def _counter_jump(ctx: _Context, m: _Map, path: str, node: str):
    frames = m.value("frames", int, 5, lo=1, hi=14, unit="frames")
    return None if frames is None else _injection(ctx, m, path, {"counter_jump": frames}, ("frames",))


def _wrong_dlc(ctx: _Context, m: _Map, path: str, node: str):
    # the defaults of `hfmcd sim --fault NODE:wrong_dlc`: a length the node's messages lack
    dlc = m.value("dlc", int, 8 if node == "IMU" else 2, lo=0, hi=8, unit="bytes")
    return None if dlc is None else _injection(ctx, m, path, {"wrong_dlc": dlc}, ("dlc",))


def _babble(ctx: _Context, m: _Map, path: str, node: str):
    rate = m.value("rate_hz", float, None, lo=1.0, hi=1e6, unit="Hz")
    arb = m.value("id", int, None, lo=0, hi=0x7FF)
    if (m.has("rate_hz") and rate is None) or (m.has("id") and arb is None):
        return None
    return _injection(ctx, m, path, {"babble_rate_hz": rate, "babble_id": arb}, ("rate_hz", "id"))


def _per_field(table: str, lo: float | None) -> _Handler:
    """bias / noise: values keyed by the node's sample fields (SI units)."""
    def handler(ctx: _Context, m: _Map, path: str, node: str):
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
        return _injection(ctx, m, path, {table: values}, names)
    return handler


def _gyro_impulse(ctx: _Context, m: _Map, path: str, node: str):
    if node != "IMU":
        ctx.problem(m.key_node("node"), _join(path, "node"), "gyro_impulse is a fault of the IMU")
        return None
    rate = m.value("rate_rad_s", float, lo=-10.0, hi=10.0, unit="rad/s")
    return None if rate is None else ({"gyro_rate_rad_s": rate}, ("rate_rad_s",))


def _motor_fault(ctx: _Context, m: _Map, path: str, node: str):
    if not node.startswith("MOTOR_"):
        ctx.problem(m.key_node("node"), _join(path, "node"), "motor_fault is a fault of MOTOR_L or MOTOR_R")
        return None
    bnode = m.node("bits")
    bits = 0
    items = [bnode] if isinstance(bnode, yaml.ScalarNode) else _sequence(ctx, bnode, _join(path, "bits"))
    if bnode is None:
        ctx.problem(m.where, path, f"'bits' is required (one or more of {', '.join(MOTOR_FAULT_BITS)})")
        return None
    for b in items:
        v = _typed(ctx, b, _join(path, "bits"), str, choices=tuple(MOTOR_FAULT_BITS))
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


def iter_node_changes(faults: tuple[FaultSpec, ...], node: str, t_s: float) -> Iterator[FaultSpec]:
    """The faults of ``node`` in force at chair time ``t_s``, in the file's order."""
    return (f for f in faults if f.node == node and f.active(t_s))


__all__ = ["FAULT_KINDS", "FaultSpec", "PATTERN_KINDS", "ScenarioFileError", "ScenarioSpec",
           "commissioned_changes", "load_scenario", "parse_scenario", "resolve_scenario",
           "shipped_names", "shipped_scenario"]
