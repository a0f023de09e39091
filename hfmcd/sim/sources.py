"""Where the simulated CAN nodes get their physical values: pluggable sources.

A source is anything with the :class:`PhysicalSource` methods: ``sample(t_ns)`` gives every
sensor's value at a time, ``apply_torque(side, torque_nm)`` hands it a motor's torque. The
nodes (:mod:`hfmcd.sim.nodes`) do the bus side; a source does the physics, or none:

- :class:`ConstantSource`: fixed values (changeable between calls with :meth:`~ConstantSource.set`);
- :class:`TraceSource`: a recorded sequence, zero-order hold, from rows or a CSV file;
- the plant (issue 4, written by the lead): a ``PlantSource`` wrapping
  ``hfmcd.sim.plant``/``hfmcd.sim.sensors`` — ``sample(t_ns)`` steps the plant to ``t_ns`` with
  the torques last applied and returns its sensor readings. :class:`SensorValues` uses the
  field names of ``hfmcd.sim.sensors.SensorReadings``, so
  ``SensorValues(**readings._asdict(), wheel_rate_l_rad_s=..., wheel_rate_r_rad_s=...)``
  converts one.

Sides are ints: 0 left, 1 right (``hfmcd.protocol.Side``). Time is monotonic ns, passed in.
"""

from __future__ import annotations

import bisect
import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

from hfmcd.errors import ConfigError, ParameterError
from hfmcd.types import GRAVITY_M_S2


@dataclass(frozen=True, slots=True)
class SensorValues:
    """Every physical value a node puts on the bus, in SI units, at one instant.

    ``motor_torque_*_nm`` is what a motor node measures from its current; None (the default)
    means "the torque it applies" (an ideal current loop). ``wheel_rate_*_rad_s`` is the
    wheel's speed, which a motor in DAMPING mode opposes. ``motor_fault_bits_*`` are
    ``hfmcd.protocol.MotorFault`` bits the source asserts (a hardware fault to simulate).
    """

    encoder_count_l: int = 0          # raw counts; the motor node wraps them to 16 bits
    encoder_count_r: int = 0
    motor_torque_l_nm: float | None = None
    motor_torque_r_nm: float | None = None
    rim_torque_l_nm: float = 0.0      # forward positive
    rim_torque_r_nm: float = 0.0
    pitch_rate_rad_s: float = 0.0     # nose-up positive
    yaw_rate_rad_s: float = 0.0       # left positive
    accel_x_m_s2: float = 0.0         # forward
    accel_z_m_s2: float = GRAVITY_M_S2  # up; gravity included
    supply_voltage_v: float = 24.0
    motor_temp_l_c: float = 25.0
    motor_temp_r_c: float = 25.0
    wheel_rate_l_rad_s: float = 0.0
    wheel_rate_r_rad_s: float = 0.0
    motor_fault_bits_l: int = 0
    motor_fault_bits_r: int = 0

    def encoder_count(self, side: int) -> int:
        return self.encoder_count_r if side else self.encoder_count_l

    def motor_torque_nm(self, side: int) -> float | None:
        return self.motor_torque_r_nm if side else self.motor_torque_l_nm

    def rim_torque_nm(self, side: int) -> float:
        return self.rim_torque_r_nm if side else self.rim_torque_l_nm

    def motor_temp_c(self, side: int) -> float:
        return self.motor_temp_r_c if side else self.motor_temp_l_c

    def wheel_rate_rad_s(self, side: int) -> float:
        return self.wheel_rate_r_rad_s if side else self.wheel_rate_l_rad_s

    def motor_fault_bits(self, side: int) -> int:
        return self.motor_fault_bits_r if side else self.motor_fault_bits_l


FIELDS: dict[str, Any] = {f.name: f.type for f in fields(SensorValues)}
_INT_FIELDS = frozenset(n for n, t in FIELDS.items() if t == "int")
_OPTIONAL_FIELDS = frozenset(n for n, t in FIELDS.items() if "None" in str(t))


@runtime_checkable
class PhysicalSource(Protocol):
    """What a simulated node needs from the physical world.

    Nodes call ``sample`` at SYNC, at health polls and on commands, so several times for the
    same or nearby ``t_ns``; a frame's receive time may be a little older than the last poll.
    A source that integrates (the plant) should hold its state when asked for a time it has
    already passed, never step backwards.
    """

    def sample(self, t_ns: int) -> SensorValues:
        """Every sensor's value at monotonic time ``t_ns``."""
        ...

    def apply_torque(self, side: int, torque_nm: float) -> None:
        """The motor of ``side`` (0 left, 1 right) now applies ``torque_nm`` (N·m at the wheel)."""
        ...


class _TorqueSink:
    """Remembers the torque each motor applies (ConstantSource and TraceSource are open loop)."""

    def __init__(self) -> None:
        self.applied_torque_nm = [0.0, 0.0]
        self.torque_updates = 0

    def apply_torque(self, side: int, torque_nm: float) -> None:
        if side not in (0, 1):
            raise ParameterError("side", side, "must be 0 (left) or 1 (right)")
        self.applied_torque_nm[side] = float(torque_nm)
        self.torque_updates += 1


class ConstantSource(_TorqueSink):
    """The same values at every time; :meth:`set` changes some of them (tests, the CLI)."""

    def __init__(self, values: SensorValues | None = None, **changes: Any) -> None:
        super().__init__()
        self.values = replace(values or SensorValues(), **_checked(changes))

    def set(self, **changes: Any) -> None:
        """Change fields of the values returned from now on (unknown names raise)."""
        self.values = replace(self.values, **_checked(changes))

    def sample(self, t_ns: int) -> SensorValues:
        return self.values


class TraceSource(_TorqueSink):
    """A recorded sequence of values, held from each row's time to the next (zero-order hold).

    Before the first row the first row's values hold; after the last, the last row's (or,
    with ``loop=True``, the trace repeats with the period of its last time stamp).
    """

    def __init__(self, times_ns: Sequence[int], values: Sequence[SensorValues], *, loop: bool = False) -> None:
        super().__init__()
        if len(times_ns) != len(values) or not values:
            raise ParameterError("trace", f"{len(times_ns)} times, {len(values)} rows",
                                 "needs as many times as rows, at least one")
        if any(b < a for a, b in zip(times_ns, times_ns[1:])):
            raise ParameterError("trace times", list(times_ns)[:8], "must not decrease")
        if loop and times_ns[-1] <= 0:
            raise ParameterError("trace", times_ns[-1], "a looping trace must end after t = 0")
        self.times_ns = [int(t) for t in times_ns]
        self.rows = list(values)
        self.loop = loop

    @classmethod
    def from_rows(cls, rows: Iterable[Mapping[str, Any]], *, loop: bool = False,
                  origin: str = "trace") -> TraceSource:
        """From mappings with ``t_s`` (seconds from the trace's start) and any SensorValues
        fields; a field a row leaves out keeps the previous row's value (defaults first)."""
        times: list[int] = []
        values: list[SensorValues] = []
        current = SensorValues()
        for n, row in enumerate(rows, start=1):
            row = dict(row)
            if "t_s" not in row:
                raise ConfigError(f"{origin}: row {n} has no t_s")
            t_s = _number(row.pop("t_s"), f"{origin}: row {n}, t_s")
            current = replace(current, **_checked(
                {k: _convert(k, v, f"{origin}: row {n}, {k}") for k, v in row.items() if v != ""}))
            times.append(round(t_s * 1e9))
            values.append(current)
        if not values:
            raise ConfigError(f"{origin}: no rows")
        return cls(times, values, loop=loop)

    @classmethod
    def from_csv(cls, path: str | Path, *, loop: bool = False) -> TraceSource:
        """Read a CSV file with a header: ``t_s`` and SensorValues field names; empty cells
        keep the previous row's value."""
        path = Path(path)
        try:
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                unknown = sorted(set(reader.fieldnames or ()) - set(FIELDS) - {"t_s"})
                if unknown:
                    raise ConfigError(f"{path}: unknown column(s) {', '.join(unknown)}; "
                                      f"known: t_s, {', '.join(FIELDS)}")
                return cls.from_rows(list(reader), loop=loop, origin=str(path))
        except OSError as exc:
            raise ConfigError(f"cannot read trace {path}: {exc}") from exc

    def sample(self, t_ns: int) -> SensorValues:
        times = self.times_ns
        if self.loop and t_ns > times[-1]:
            t_ns = t_ns % times[-1]
        i = bisect.bisect_right(times, t_ns) - 1
        return self.rows[max(i, 0)]


def _checked(changes: Mapping[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(changes) - set(FIELDS))
    if unknown:
        raise ParameterError("sensor value", unknown, f"must be among {', '.join(FIELDS)}")
    return dict(changes)


def _number(value: Any, where: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {value!r} is not a number") from None
    if not math.isfinite(x):
        raise ConfigError(f"{where}: {value!r} is not finite")
    return x


def _convert(name: str, value: Any, where: str) -> Any:
    if name in _OPTIONAL_FIELDS and value is None:
        return None
    x = _number(value, where)
    if name in _INT_FIELDS:
        if x != int(x):
            raise ConfigError(f"{where}: {value!r} is not an integer")
        return int(x)
    return x
