"""Strict reading of TOML tables into frozen dataclasses.

Every section of a scenario file is described by a dataclass. This module turns a TOML table
into one, rejecting unknown keys, missing required keys and wrong types with a message that
names the file, the key path and the offending value. Range checks ("impossible values") are
the dataclass's own ``check()`` method, which raises :class:`ScenarioError` through
:func:`fail`.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, TypeVar

from .errors import BadInput

T = TypeVar("T")


class ScenarioError(BadInput):
    """A scenario file (or a value in it) is invalid. The message names file, key and value."""


def fail(where: str, key: str, value: Any, problem: str) -> typing.NoReturn:
    """Raise a ScenarioError naming the place (``file: section``), the key and the value."""
    # "file.toml: section.key", or "file.toml: key" for a top-level key; a key that does not print
    # on one line (a quoted key with a newline, say) is shown as its repr, so the message stays one line
    if key and not key.isprintable():
        key = repr(key)
    path = (f"{where}.{key}" if ":" in where else f"{where}: {key}") if key else where
    shown = repr(value)
    if len(shown) > 80:  # a huge value would drown the message
        shown = shown[:60] + f"... ({len(shown)} characters)"
    raise ScenarioError(f"{path} = {shown}: {problem}")


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        args = typing.get_args(tp)
        return f"list of {_type_name(args[0])}" if args else "list"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    return getattr(tp, "__name__", str(tp))


def coerce(tp: Any, value: Any, where: str, key: str) -> Any:
    """Check ``value`` against the annotation ``tp``; return it converted (lists become tuples)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(tp):
            try:
                return coerce(option, value, where, key)
            except ScenarioError:
                continue
        fail(where, key, value, f"expected {_type_name(tp)}")
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            fail(where, key, value, f"expected {_type_name(tp)}")
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                fail(where, key, value, f"expected a list of {len(args)} values")
            return tuple(coerce(a, v, where, key) for a, v in zip(args, value))
        inner = args[0] if args else Any
        return tuple(coerce(inner, v, where, key) for v in value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            fail(where, key, value, "expected a number")
        try:
            value = float(value)
        except OverflowError:
            fail(where, key, value, "too large for a number")
        if math.isnan(value):
            fail(where, key, value, "NaN is not a valid value")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            fail(where, key, value, "expected an integer")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            fail(where, key, value, "expected true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            fail(where, key, value, "expected a string")
        return value
    if tp is Any:
        return value
    raise TypeError(f"unsupported annotation {tp!r} for {where}.{key}")


def from_table(cls: type[T], table: Any, where: str, **fixed: Any) -> T:
    """Build dataclass ``cls`` from a TOML ``table``.

    ``where`` names the table for messages (``"paper.toml: controller.soca"``). ``fixed`` supplies
    fields that do not come from the table (they are not accepted as keys). Nested dataclass
    fields are read recursively. After construction ``check(where)`` is called if defined.
    """
    if not isinstance(table, dict):
        fail(where, "", table, "expected a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init and f.name not in fixed}
    unknown = sorted(set(table) - set(fields))
    if unknown:
        fail(where, unknown[0], table[unknown[0]], f"unknown key (known keys: {', '.join(sorted(fields))})")
    kwargs: dict[str, Any] = dict(fixed)
    for name, f in fields.items():
        if name not in table:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ScenarioError(f"{where}: missing required key '{name}'")
            continue
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            kwargs[name] = from_table(tp, table[name], f"{where}.{name}")
        else:
            kwargs[name] = coerce(tp, table[name], where, name)
    # Infinity is a value only where a field says it means something ("no limit", "full memory").
    allowed_inf = getattr(cls, "INFINITE_OK", ())
    for name, value in kwargs.items():
        if isinstance(value, float) and math.isinf(value) and name not in allowed_inf and name not in fixed:
            fail(where, name, value, "must be finite")
    obj = cls(**kwargs)
    check = getattr(obj, "check", None)
    if check is not None:
        check(where)
    return obj


def check_keys(table: Any, known: tuple[str, ...], where: str) -> dict:
    """``table`` must be a table whose keys are all in ``known``; returns it."""
    if not isinstance(table, dict):
        fail(where, "", table, "expected a table")
    for k in table:
        if k not in known:
            fail(where, k, table[k], f"unknown key (known keys: {', '.join(sorted(known))})")
    return table


def required(table: dict, key: str, where: str) -> Any:
    """``table[key]``, or a ScenarioError naming the missing key."""
    if key not in table:
        raise ScenarioError(f"{where}: missing required key '{key}'")
    return table[key]


def require(condition: bool, where: str, key: str, value: Any, problem: str) -> None:
    """Range check helper for ``check()`` methods."""
    if not condition:
        fail(where, key, value, problem)


def as_table(obj: Any) -> dict[str, Any]:
    """The inverse of :func:`from_table`: a dataclass as a TOML-ready dict (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        if not f.init:
            continue
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = as_table(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out
