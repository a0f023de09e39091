"""JSON encoding of record messages, exact for floats, and the TickInput codec.

Every message of a record is one JSON object (MCAP message encoding ``json``), so Foxglove
opens the file as it is. Two rules make the encoding exact for replay (issue 6):

* Finite floats are written with ``repr`` (what :func:`json.dumps` does), the shortest text
  that parses back to the same IEEE-754 double, so ``float(text) == value`` bit for bit,
  ``-0.0`` included. Integers are written as integers, so an ``int`` stays an ``int``.
* JSON has no NaN or infinity. They are written as the strings ``"NaN"``, ``"Infinity"``
  and ``"-Infinity"`` (the spellings of JavaScript and of Python's own non-standard JSON),
  which keeps the file valid JSON for Foxglove. A typed decoder (:class:`DataclassCodec`)
  turns them back into floats where the field is a float; the sign and payload bits of a
  NaN are not kept (every NaN compares unequal anyway). A generic reader sees the strings.

Other values: enums are written as their integer value (an ``IntEnum`` is an ``int``),
tuples and lists as arrays, NamedTuples and dataclasses as objects, ``bytes`` as lowercase
hex, numpy scalars and arrays through ``tolist()``.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import typing
from collections.abc import Callable, Mapping
from typing import Any

from hfmcd.types import TickInput

NAN_TEXT = "NaN"
POS_INF_TEXT = "Infinity"
NEG_INF_TEXT = "-Infinity"
NON_FINITE_FROM_TEXT: dict[str, float] = {
    NAN_TEXT: math.nan,
    POS_INF_TEXT: math.inf,
    NEG_INF_TEXT: -math.inf,
}

_SCALARS = (str, int, bool, type(None))


def _float_json(value: float) -> float | str:
    if math.isfinite(value):
        return value
    if math.isnan(value):
        return NAN_TEXT
    return POS_INF_TEXT if value > 0 else NEG_INF_TEXT


def jsonable(obj: Any) -> Any:
    """Return `obj` as plain JSON values (dict, list, str, int, float, bool, None).

    Raises TypeError naming the type that has no JSON form.
    """
    t = type(obj)
    if t is float:
        return _float_json(obj)
    if t in _SCALARS:
        return obj
    if t is dict:
        return {k if type(k) is str else str(k): jsonable(v) for k, v in obj.items()}
    if t is list or t is tuple:
        return [jsonable(v) for v in obj]
    if isinstance(obj, enum.Enum):
        return jsonable(obj.value)
    if isinstance(obj, bool):  # a bool subclass, before int
        return bool(obj)
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):  # numpy.float64 and other float subclasses
        return _float_json(float(obj))
    if isinstance(obj, tuple) and hasattr(obj, "_asdict"):
        return jsonable(dict(obj._asdict()))
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return bytes(obj).hex()
    if isinstance(obj, Mapping):
        return jsonable(dict(obj))
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [jsonable(v) for v in obj]
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return jsonable(tolist())
    raise TypeError(f"a {t.__name__} has no JSON form")


# one encoder for every message: json.dumps with options other than its defaults builds a
# new JSONEncoder per call (2 µs of a 10 µs message); the bytes are the same
_ENCODE = json.JSONEncoder(allow_nan=False, separators=(",", ":"), ensure_ascii=False).encode


def encode_json(obj: Any) -> bytes:
    """Encode one message as compact UTF-8 JSON (floats exact, non-finite as strings)."""
    return _ENCODE(jsonable(obj)).encode()


def encode_plain_json(obj: Any) -> bytes:
    """:func:`encode_json` for values known to hold only dicts, lists, tuples, str, int,
    float, bool and None (a TickInput's tuple form, a CAN frame): lets :func:`json.dumps`
    do the walk, and falls back to :func:`encode_json` only for a non-finite float."""
    try:
        return _ENCODE(obj).encode()
    except ValueError:
        return encode_json(obj)


def decode_json(data: bytes | str) -> Any:
    """Decode one JSON message (the inverse of :func:`encode_json` up to the types above)."""
    return json.loads(data)


def float_from_json(value: Any) -> Any:
    """A float field's JSON value back to a float: the non-finite strings become floats."""
    if type(value) is str:
        try:
            return NON_FINITE_FROM_TEXT[value]
        except KeyError:
            raise ValueError(f"{value!r} is not a number") from None
    return value


# --------------------------------------------------------------------------------------
# Dataclass <-> JSON dict, driven by the dataclass's own type hints


def _decoder(hint: Any) -> Callable[[Any], Any]:
    """A function turning the JSON value of a field of type `hint` back into that type."""
    if hint is float:
        return float_from_json
    if hint in (int, bool, str):
        return _identity
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return hint
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return DataclassCodec(hint).from_dict
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            item = _decoder(args[0])
            return lambda v: tuple(item(x) for x in v)
        items = [_decoder(a) for a in args]

        def fixed(v: Any) -> tuple[Any, ...]:
            if len(v) != len(items):
                raise ValueError(f"expected {len(items)} items, got {len(v)}")
            return tuple(f(x) for f, x in zip(items, v))

        return fixed
    raise TypeError(f"no JSON decoder for a field of type {hint!r}")


def _identity(value: Any) -> Any:
    return value


def _value_code(hint: Any, src: str, names: dict[str, Any]) -> str:
    """Expression decoding the JSON value `src` of a field of type `hint`, exactly as
    :func:`_decoder` does; a value of another shape raises (then the generic walk runs)."""
    if hint is float:
        names["_nf"] = float_from_json
        return f"({src} if type({src}) is not str else _nf({src}))"
    if hint in (int, bool, str):
        return src
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            if args[0] in (int, bool, str):
                return f"tuple({src})"
        elif all(a in (int, bool, str, float) or (isinstance(a, type) and issubclass(a, enum.Enum)) for a in args):
            items = ", ".join(_value_code(a, f"{src}[{i}]", names) for i, a in enumerate(args))
            names["_bad_length"] = _bad_length
            return f"(({items},) if len({src}) == {len(args)} else _bad_length())"
    key = f"_d{len(names)}"
    names[key] = _decoder(hint)     # enums, nested dataclasses, other tuples: as the walk does
    return f"{key}({src})"


def _bad_length() -> Any:
    raise ValueError("wrong number of items")


def _fast_decoder(cls: type, field_names: tuple[str, ...], hints: dict[str, Any],
                  decoders: dict[str, Callable[[Any], Any]]) -> Callable[[Mapping[str, Any]], Any]:
    """``from_dict`` generated for an object with exactly the fields of `cls` (as
    dataclasses generates ``__init__``). Raises on anything else (a missing or unknown
    key, a value of the wrong shape): the caller then runs the generic walk."""
    names: dict[str, Any] = {"_cls": cls}
    lines = [f"def _from(d):", f"    if len(d) != {len(field_names)}: raise KeyError"]
    for i, n in enumerate(field_names):
        lines.append(f"    v = d[{n!r}]")
        lines.append(f"    a{i} = {_value_code(hints[n], 'v', names)}")
    args = ", ".join(f"{n}=a{i}" for i, n in enumerate(field_names))
    lines.append(f"    return _cls({args})")
    exec("\n".join(lines), names)  # noqa: S102 - generated from the dataclass's own fields
    return names["_from"]  # type: ignore[no-any-return]


def _tuple_expr(hint: Any, expr: str) -> str:
    """Python expression giving the plain-value form of `expr`, a value of type `hint`."""
    if isinstance(hint, type) and issubclass(hint, enum.IntEnum):
        return f"int({expr})"  # several times faster than .value
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return f"{expr}.value"
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        nested = typing.get_type_hints(hint)
        items = "".join(f"{_tuple_expr(nested[f.name], f'{expr}.{f.name}')}, " for f in dataclasses.fields(hint))
        return f"({items})"
    if typing.get_origin(hint) is tuple:
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        if args and all(isinstance(a, type) and issubclass(a, enum.IntEnum) for a in args):
            return f"tuple(map(int, {expr}))"
        if any(isinstance(a, type) and issubclass(a, enum.Enum) for a in args):
            return f"tuple(x.value if isinstance(x, _Enum) else x for x in {expr})"
    return expr


def _json_schema_for(hint: Any) -> dict[str, Any]:
    if hint is float:
        return {"oneOf": [{"type": "number"}, {"enum": list(NON_FINITE_FROM_TEXT)}]}
    if hint is bool:
        return {"type": "boolean"}
    if hint is int:
        return {"type": "integer"}
    if hint is str:
        return {"type": "string"}
    if isinstance(hint, type) and issubclass(hint, enum.IntEnum):
        names = ", ".join(f"{m.value} {m.name}" for m in hint)
        return {"type": "integer", "enum": [m.value for m in hint], "description": f"{hint.__name__}: {names}"}
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return DataclassCodec(hint).json_schema()
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _json_schema_for(args[0])}
        return {
            "type": "array",
            "prefixItems": [_json_schema_for(a) for a in args],
            "minItems": len(args),
            "maxItems": len(args),
        }
    raise TypeError(f"no JSON schema for a field of type {hint!r}")


class DataclassCodec:
    """Exact JSON form of a (frozen) dataclass of floats, ints, bools, enums, tuples and
    nested dataclasses, driven by its type hints.

    * ``to_dict(obj)`` / ``from_dict(d)``: the JSON object (field name -> value) and back;
      ``from_dict(decode_json(encode_json(to_dict(x)))) == x`` with every float bit-exact.
    * ``to_tuple(obj)``: a flat tuple of plain values (enums as ints, nested dataclasses as
      tuples), cheap to pickle: what the loop sends to the writer process.
      ``tuple_to_dict(t)`` turns it into the JSON object on the writer's side.
    """

    def __init__(self, cls: type) -> None:
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"{cls!r} is not a dataclass")
        self.cls = cls
        hints = typing.get_type_hints(cls)
        self.names: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(cls))
        self._hints = {n: hints[n] for n in self.names}
        self._decoders = {n: _decoder(h) for n, h in self._hints.items()}
        # to_tuple is on the loop's hot path: a generated straight-line function (as
        # dataclasses generates __init__) is several times faster than a generic walk.
        body = "".join(f"{_tuple_expr(self._hints[n], f'o.{n}')}, " for n in self.names)
        self._to_tuple: Callable[[Any], tuple[Any, ...]] = eval(f"lambda o: ({body})", {"_Enum": enum.Enum})  # noqa: S307
        self._nested = {
            i: DataclassCodec(self._hints[n])
            for i, n in enumerate(self.names)
            if isinstance(self._hints[n], type) and dataclasses.is_dataclass(self._hints[n])
        }
        # from_dict is on replay's hot path (one `/tick` a period): a generated function
        # for the usual object (every field present, values of the right shapes); anything
        # else falls back to the generic walk, which names what is wrong
        self._fast_from_dict = _fast_decoder(cls, self.names, self._hints, self._decoders)

    def to_dict(self, obj: Any) -> dict[str, Any]:
        """The JSON object of `obj`: field name -> plain JSON value."""
        return {n: jsonable(getattr(obj, n)) for n in self.names}

    def from_dict(self, data: Mapping[str, Any]) -> Any:
        """Rebuild the dataclass from its JSON object; unknown keys are an error.

        A missing key takes the field's default (records written before a field was added).
        """
        try:
            return self._fast_from_dict(data)
        except Exception:    # not the usual shape: the generic walk decides (and explains)
            return self._from_dict(data)

    def _from_dict(self, data: Mapping[str, Any]) -> Any:
        unknown = set(data) - set(self.names)
        if unknown:
            raise ValueError(f"{self.cls.__name__}: unknown field(s) {sorted(unknown)}")
        kwargs = {}
        for name in self.names:
            if name in data:
                try:
                    kwargs[name] = self._decoders[name](data[name])
                except (TypeError, ValueError) as exc:
                    raise ValueError(f"{self.cls.__name__}.{name} = {data[name]!r}: {exc}") from None
        return self.cls(**kwargs)

    def to_tuple(self, obj: Any) -> tuple[Any, ...]:
        """Flat tuple of the field values in declaration order, enums as their values."""
        return self._to_tuple(obj)

    def tuple_to_dict(self, values: tuple[Any, ...]) -> dict[str, Any]:
        """The object (field name -> value) of a tuple made by :meth:`to_tuple`, ready for
        :func:`encode_json` (values are not converted here, so that it is done once)."""
        if len(values) != len(self.names):
            raise ValueError(f"{self.cls.__name__}: expected {len(self.names)} values, got {len(values)}")
        out = {}
        for i, (name, value) in enumerate(zip(self.names, values)):
            nested = self._nested.get(i)
            out[name] = nested.tuple_to_dict(value) if nested is not None else value
        return out

    def json_schema(self) -> dict[str, Any]:
        """JSON schema (draft 2020-12) of the JSON object, from the type hints."""
        return {
            "type": "object",
            "title": self.cls.__name__,
            "properties": {n: _json_schema_for(h) for n, h in self._hints.items()},
            "required": list(self.names),
            "additionalProperties": False,
        }


TICK_INPUT_CODEC = DataclassCodec(TickInput)


def tick_input_to_dict(tick_input: TickInput) -> dict[str, Any]:
    """The `/tick` JSON object of a TickInput (tuples as arrays, enums as ints)."""
    return TICK_INPUT_CODEC.to_dict(tick_input)


def tick_input_from_dict(data: Mapping[str, Any]) -> TickInput:
    """Rebuild a TickInput from its `/tick` JSON object, exactly (tuples, enums, floats)."""
    return TICK_INPUT_CODEC.from_dict(data)  # type: ignore[no-any-return]
