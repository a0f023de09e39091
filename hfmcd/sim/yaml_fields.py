"""Typed reading of a YAML mapping with the line of every value, for messages (no I/O).

A :class:`Reader` holds the file's name, the YAML loader that built the node tree (to
construct scalars as ``yaml.safe_load`` would) and the problems found; a :class:`Fields`
takes a mapping's keys one by one, checks each value's type and range, and reports the keys
nobody took as unknown. Every problem reads ``FILE:LINE: key.path: what is wrong``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import yaml

from hfmcd.errors import ParameterError

NO_DEFAULT = object()      # Fields.value: the key is required


class Reader:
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
        """The Python value of a scalar node, as yaml.safe_load reads it."""
        return self.loader.construct_object(node)

    def build(self, where: Fields | yaml.Node, path: str, make: Callable[[], Any],
              keys: Mapping[str, str] | None = None) -> Any:
        """``make()``, or None with the problem recorded when it raises ParameterError
        (the class's own check, naming its field: reported at that field's key when
        ``where`` is the mapping that holds it)."""
        try:
            return make()
        except ParameterError as exc:
            name = (keys or {}).get(exc.name, exc.name)      # the file's name of the field
            node = where
            if isinstance(where, Fields):
                node = where.items[name][1] if name in where.items else where.where
            self.problem(node, join(path, name) if name else path,
                         f"{exc.value!r} {exc.allowed}")
            return None


def join(path: str, key: str) -> str:
    """``path.key`` (``key`` at the top level)."""
    return f"{path}.{key}" if path else key


def kind_of(node: yaml.Node) -> str:
    """What a node is, for messages: "a mapping", "a list" or "a value"."""
    return {yaml.MappingNode: "a mapping", yaml.SequenceNode: "a list"}.get(type(node), "a value")


class Fields:
    """A YAML mapping whose keys are taken one by one; :meth:`finish` reports the rest."""

    def __init__(self, ctx: Reader, node: yaml.MappingNode, path: str) -> None:
        self.ctx, self.where, self.path = ctx, node, path
        self.items: dict[str, tuple[yaml.Node, yaml.Node]] = {}
        for knode, vnode in node.value:
            key = knode.value if isinstance(knode, yaml.ScalarNode) else None
            if not isinstance(key, str) or knode.tag != "tag:yaml.org,2002:str":
                ctx.problem(knode, path, f"key {key!r} is not a name")
            elif key in self.items:
                first = self.items[key][0].start_mark.line + 1
                ctx.problem(knode, join(path, key), f"given twice (first at line {first})")
            else:
                self.items[key] = (knode, vnode)
        self.taken: set[str] = set()

    def has(self, key: str) -> bool:
        """The mapping gives ``key`` (it is not taken by asking)."""
        return key in self.items

    def node(self, key: str) -> yaml.Node | None:
        """Take ``key``: its value's node, None when absent."""
        self.taken.add(key)
        item = self.items.get(key)
        return None if item is None else item[1]

    def key_node(self, key: str) -> yaml.Node:
        """The node of ``key`` itself (its line), or the mapping's when absent."""
        item = self.items.get(key)
        return self.where if item is None else item[0]

    def value(self, key: str, kind: type, default: Any = NO_DEFAULT, *,
              lo: float | None = None, hi: float | None = None, unit: str = "",
              choices: tuple[str, ...] = ()) -> Any:
        """The key's value checked for ``kind`` (float, int, bool, str), the range
        [lo, hi] and ``choices``; ``default`` when absent (required when not given).
        None with the problem recorded when wrong."""
        path = join(self.path, key)
        vnode = self.node(key)
        if vnode is None:
            if default is NO_DEFAULT:
                self.ctx.problem(self.where, self.path, f"{key!r} is required")
                return None
            return default
        return typed(self.ctx, vnode, path, kind, lo=lo, hi=hi, unit=unit, choices=choices)

    def skip_rest(self) -> None:
        """Take every key unchecked (their checks depend on a value that was wrong)."""
        self.taken.update(self.items)

    def finish(self, known: list[str] | tuple[str, ...] | set[str]) -> None:
        """Report every key not taken, naming the known ones."""
        for key, (knode, _) in self.items.items():
            if key not in self.taken:
                names = ", ".join(sorted(known))
                self.ctx.problem(knode, join(self.path, key), f"unknown key (known here: {names})")


def typed(ctx: Reader, vnode: yaml.Node, path: str, kind: type, *, lo: float | None = None,
           hi: float | None = None, unit: str = "", choices: tuple[str, ...] = ()) -> Any:
    """A scalar node's value as ``kind`` (float: any number but NaN; int: a whole number;
    bool; str), within [lo, hi] and ``choices``; None with the problem recorded."""
    if not isinstance(vnode, yaml.ScalarNode):
        ctx.problem(vnode, path, f"must be {_what(kind)}, not {kind_of(vnode)}")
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


def mapping(ctx: Reader, node: yaml.Node | None, path: str) -> Fields | None:
    """The node as Fields; None when absent or (recorded) not a mapping."""
    if node is None:
        return None
    if not isinstance(node, yaml.MappingNode):
        ctx.problem(node, path, f"must be a mapping, not {kind_of(node)}")
        return None
    return Fields(ctx, node, path)


def sequence(ctx: Reader, node: yaml.Node | None, path: str) -> list[yaml.Node]:
    """The node's items; empty when absent or (recorded) not a non-empty list."""
    if node is None:
        return []
    if not isinstance(node, yaml.SequenceNode):
        ctx.problem(node, path, f"must be a list, not {kind_of(node)}")
        return []
    if not node.value:
        ctx.problem(node, path, "must not be empty")
    return list(node.value)
