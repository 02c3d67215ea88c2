"""Records to JSON-ready values and back, by field name and declared type.

`encode(record)` walks a dataclass: fields by name, enums by member name, tuples as lists, mappings
as objects (keys as strings). Floats stay floats, so json's shortest round-trip repr gives a float64
back bit for bit (NaN and infinities as the JSON5 literals json reads). `decode(cls, value)` rebuilds
the record from `cls`'s type hints and checks every value against its field's type: a wrong type, an
unknown field or a missing field without a default raises RecordError naming the path
(`TickRecord.control.output.velocity[2]: expected float, got str`). A field added later with a
default reads from older logs as that default.

A decoder is compiled once per type (the type hints resolved into nested closures), so reading a
long flight log does not re-inspect annotations for every value.
"""

from __future__ import annotations

import dataclasses
import enum
import types
import typing
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any, TypeVar, Union

T = TypeVar("T")
Decoder = Callable[[Any], Any]


class RecordError(ValueError):
    """A value that is not the record it claims to be; `path` names the field, the text says why."""

    def __init__(self, message: str, path: str = "") -> None:
        self.message = message
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)

    def under(self, prefix: str) -> RecordError:
        return RecordError(self.message, prefix + self.path)


_SCALARS = frozenset({float, int, bool, str, type(None)})


def encode(obj: Any) -> Any:
    """A dataclass record (or any value inside one) as JSON-ready dicts, lists and scalars."""
    enc = _ENCODERS.get(type(obj))
    if enc is None:
        enc = _ENCODERS[type(obj)] = _encoder_for(type(obj))
    return enc(obj)


def _same(obj: Any) -> Any:
    return obj


def _encode_sequence(obj: Any) -> Any:
    # Tuples of floats are most of a tick record: scalars skip the dispatch.
    return [v if type(v) in _SCALARS else encode(v) for v in obj]


def _encode_mapping(obj: Any) -> Any:
    return {str(k): v if type(v) in _SCALARS else encode(v) for k, v in obj.items()}


def _encoder_for(cls: type) -> Callable[[Any], Any]:
    """One encoder per runtime type, chosen once (the per-value dispatch was half of a log line's cost)."""
    if cls in _SCALARS:
        return _same
    if dataclasses.is_dataclass(cls):
        names = tuple(f.name for f in _fields(cls))

        def record(obj: Any) -> Any:
            out = {}
            for n in names:
                v = getattr(obj, n)
                out[n] = v if type(v) in _SCALARS else encode(v)
            return out

        return record
    if issubclass(cls, enum.Enum):
        return lambda obj: obj.name
    if issubclass(cls, tuple | list):
        return _encode_sequence
    if issubclass(cls, Mapping):
        return _encode_mapping
    return _same


_ENCODERS: dict[type, Callable[[Any], Any]] = {}


def decode(cls: type[T], value: Any) -> T:
    """`value` (from `encode`, through JSON) as a `cls`; RecordError naming the path if it does not fit."""
    tp: Any = cls
    try:
        out: T = _compile(tp)(value)
    except RecordError as e:
        raise e.under(cls.__name__) from None
    return out


@cache
def _fields(cls: type) -> tuple[dataclasses.Field[Any], ...]:
    return dataclasses.fields(cls)


@cache
def _compile(tp: Any) -> Decoder:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        return _union([_compile(a) for a in typing.get_args(tp) if a is not type(None)],
                      type(None) in typing.get_args(tp), str(tp))
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return _tuple_of(_compile(args[0]))
        return _fixed_tuple([_compile(a) for a in args])
    if origin in (Mapping, dict):
        key_t, val_t = typing.get_args(tp)
        return _mapping(int if key_t is int else str, _compile(val_t))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _record(tp)
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return _enum(tp)
    if tp is float:
        return _float
    if tp in (int, bool, str):
        return _exact(tp)
    if tp is Any:
        return lambda v: v
    raise TypeError(f"no decoder for type {tp!r}")


def _kind(v: Any) -> str:
    return type(v).__name__


def _float(v: Any) -> float:
    t = type(v)
    if t is float:
        out: float = v
        return out
    if t is int:
        return float(v)
    raise RecordError(f"expected float, got {_kind(v)}")


def _exact(tp: type) -> Decoder:
    def dec(v: Any) -> Any:
        if type(v) is not tp:
            raise RecordError(f"expected {tp.__name__}, got {_kind(v)}")
        return v

    return dec


def _enum(tp: type[enum.Enum]) -> Decoder:
    members = tp.__members__

    def dec(v: Any) -> Any:
        if type(v) is not str or v not in members:
            raise RecordError(f"{v!r} is not a {tp.__name__} ({', '.join(members)})")
        return members[v]

    return dec


def _union(options: list[Decoder], optional: bool, name: str) -> Decoder:
    if len(options) == 1:  # X | None: X's own errors, with their paths
        only = options[0]

        def optional_one(v: Any) -> Any:
            return None if v is None and optional else only(v)

        return optional_one

    def dec(v: Any) -> Any:
        if v is None:
            if optional:
                return None
            raise RecordError(f"expected {name}, got None")
        errors = []
        for opt in options:
            try:
                return opt(v)
            except RecordError as e:
                errors.append(str(e))
        raise RecordError(" or ".join(errors))

    return dec


def _tuple_of(item: Decoder) -> Decoder:
    def dec(v: Any) -> Any:
        if type(v) is not list and type(v) is not tuple:
            raise RecordError(f"expected a list, got {_kind(v)}")
        try:
            return tuple(item(x) for x in v)
        except RecordError as e:
            k = next(k for k, x in enumerate(v) if _fails(item, x))
            raise e.under(f"[{k}]") from None

    return dec


def _fixed_tuple(items: list[Decoder]) -> Decoder:
    def dec(v: Any) -> Any:
        if type(v) is not list and type(v) is not tuple:
            raise RecordError(f"expected a list, got {_kind(v)}")
        if len(v) != len(items):
            raise RecordError(f"expected {len(items)} values, got {len(v)}")
        out = []
        for k, (d, x) in enumerate(zip(items, v, strict=True)):
            try:
                out.append(d(x))
            except RecordError as e:
                raise e.under(f"[{k}]") from None
        return tuple(out)

    return dec


def _fails(d: Decoder, x: Any) -> bool:
    try:
        d(x)
    except RecordError:
        return True
    return False


def _mapping(key: type, val: Decoder) -> Decoder:
    def dec(v: Any) -> Any:
        if type(v) is not dict:
            raise RecordError(f"expected an object, got {_kind(v)}")
        out = {}
        for k, x in v.items():
            try:
                out[key(k)] = val(x)
            except ValueError as e:
                err = e if isinstance(e, RecordError) else RecordError(f"key {k!r} is not {key.__name__}")
                raise err.under(f".{k}") from None
        return out

    return dec


def _record(cls: type) -> Decoder:
    hints = typing.get_type_hints(cls)
    fields = [(f.name, _compile(hints[f.name]),
               f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING) for f in _fields(cls)]
    names = frozenset(name for name, _, _ in fields)

    def dec(v: Any) -> Any:
        if type(v) is not dict:
            raise RecordError(f"expected an object, got {_kind(v)}")
        if not names.issuperset(v):
            unknown = ", ".join(sorted(set(v) - names))
            raise RecordError(f"{cls.__name__} has no field {unknown} (written by a newer version?)")
        kwargs = {}
        for name, d, required in fields:
            if name in v:
                try:
                    kwargs[name] = d(v[name])
                except RecordError as e:
                    raise e.under(f".{name}") from None
            elif required:
                raise RecordError(f"missing field {name}")
        return cls(**kwargs)

    return dec
