"""The declared parameter schema (layer L0).

Every tunable of hfmcd is one :class:`ParamSpec`: name, type, default, range, unit, what it
does, and when it may change. A :class:`ParamSet` is an immutable, validated assignment of
values to the whole schema; every change goes through :meth:`ParamSet.with_changes`, which
refuses unknown names, wrong types and out-of-range values with a ParameterError naming the
parameter, the value and the allowed range. The daemon validates; a client is never trusted.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

from hfmcd.errors import ParameterError


class When(str, Enum):
    """When a parameter may change."""

    LIVE = "live"          # any time, applied at the next tick boundary
    STANDBY = "standby"    # only while the safety state is STANDBY
    RESTART = "restart"    # read at start only (e.g. loop rate, bus); change needs a restart


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    type: type  # float, int or bool
    default: float | int | bool
    min: float | None
    max: float | None
    unit: str
    description: str
    group: str
    when: When = When.LIVE
    min_exclusive: bool = False

    def allowed(self) -> str:
        if self.type is bool:
            return "must be true or false"
        lo = "-inf" if self.min is None else repr(self.min)
        hi = "inf" if self.max is None else repr(self.max)
        left = "(" if self.min_exclusive else "["
        unit = f" {self.unit}" if self.unit else ""
        kind = "an integer" if self.type is int else "a number"
        return f"must be {kind} in {left}{lo}, {hi}]{unit}"

    def coerce(self, value: Any) -> float | int | bool:
        """Validate one value (from YAML, the socket or the CLI) and return it typed."""
        if self.type is bool:
            if isinstance(value, bool):
                return value
            if isinstance(value, str) and value.lower() in ("true", "false", "yes", "no", "on", "off", "1", "0"):
                return value.lower() in ("true", "yes", "on", "1")
            raise ParameterError(self.name, value, self.allowed())
        if isinstance(value, bool):
            raise ParameterError(self.name, value, self.allowed())
        if isinstance(value, str):
            try:
                value = int(value) if self.type is int else float(value)
            except ValueError:
                raise ParameterError(self.name, value, self.allowed()) from None
        if self.type is int:
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if not isinstance(value, int):
                raise ParameterError(self.name, value, self.allowed())
        else:
            if not isinstance(value, (int, float)):
                raise ParameterError(self.name, value, self.allowed())
            value = float(value)
            if not math.isfinite(value):
                raise ParameterError(self.name, value, self.allowed())
        if self.min is not None and (value < self.min or (self.min_exclusive and value == self.min)):
            raise ParameterError(self.name, value, self.allowed())
        if self.max is not None and value > self.max:
            raise ParameterError(self.name, value, self.allowed())
        return value


class Schema:
    """An ordered, name-indexed collection of ParamSpecs."""

    def __init__(self, specs: Iterable[ParamSpec]) -> None:
        self._specs: dict[str, ParamSpec] = {}
        for s in specs:
            if s.name in self._specs:
                raise ValueError(f"parameter {s.name} declared twice")
            s.coerce(s.default)  # a default outside its own range is a programming error
            self._specs[s.name] = s

    def __iter__(self) -> Iterator[ParamSpec]:
        return iter(self._specs.values())

    def __len__(self) -> int:
        return len(self._specs)

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __getitem__(self, name: str) -> ParamSpec:
        try:
            return self._specs[name]
        except KeyError:
            raise ParameterError(name, None, "unknown parameter" + _suggest(name, self._specs)) from None

    def defaults(self) -> ParamSet:
        return ParamSet(self, {s.name: s.default for s in self})


def _suggest(name: str, names: Iterable[str]) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(names), n=1)
    return f" (did you mean {close[0]}?)" if close else ""


class ParamSet(Mapping[str, Any]):
    """An immutable, validated value for every parameter of a schema."""

    __slots__ = ("schema", "_values", "_hash")

    def __init__(self, schema: Schema, values: Mapping[str, Any]) -> None:
        self.schema = schema
        self._values = dict(values)
        self._hash: int | None = None

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __hash__(self) -> int:
        if self._hash is None:
            self._hash = hash(tuple(sorted(self._values.items())))
        return self._hash

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ParamSet) and self._values == other._values

    def __repr__(self) -> str:
        return f"ParamSet({len(self)} parameters)"

    def with_changes(self, changes: Mapping[str, Any]) -> ParamSet:
        """Return a new ParamSet with ``changes`` validated and applied (self is unchanged)."""
        values = dict(self._values)
        for name, value in changes.items():
            values[name] = self.schema[name].coerce(value)
        return ParamSet(self.schema, values)

    def diff(self, other: ParamSet) -> dict[str, tuple[Any, Any]]:
        """Names whose values differ: name -> (self's value, other's value)."""
        return {k: (v, other._values.get(k)) for k, v in self._values.items() if other._values.get(k) != v}

    def as_dict(self) -> dict[str, Any]:
        return dict(self._values)
