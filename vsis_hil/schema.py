"""Validated configuration from plain data: nested dataclasses, unknown keys rejected.

Every part of the bench describes its parameters as a frozen dataclass with defaults. Field
constraints live in the field's ``metadata``::

    @dataclass(frozen=True)
    class ServoAxisParams:
        i_max_a: float = field(default=3.0, metadata={"gt": 0, "unit": "A"})
        model: str = field(default="nonlinear", metadata={"choices": ("nonlinear", "first_order")})

Recognised metadata keys: ``gt``, ``ge``, ``lt``, ``le`` (numbers), ``choices`` (a collection),
``unit`` and ``doc`` (documentation only). :func:`from_dict` builds such a dataclass from a mapping
(YAML, JSON, CLI overrides), checking types and constraints, and raises :class:`ConfigError` whose
message names the key path, what was expected and what came in::

    servo.elevator.i_max_a: expected > 0, got -1.0

Supported field types: ``bool``, ``int``, ``float`` (ints accepted), ``str``, ``typing.Literal``,
``Optional[X]``, nested dataclasses, ``tuple[X, ...]``, ``tuple[X, Y]``, ``list[X]`` and
``dict[str, X]``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

from vsis_hil.errors import ConfigError

__all__ = ["ConfigError", "from_dict", "to_dict", "merge", "check_constraints"]


def _fmt(value: Any) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}"
    return repr(value)


def _join(path: str, key: Any) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


def check_constraints(path: str, value: Any, meta: Mapping[str, Any]) -> None:
    """Raise :class:`ConfigError` when ``value`` breaks a ``gt/ge/lt/le/choices`` constraint."""
    if "choices" in meta and value not in meta["choices"]:
        allowed = ", ".join(repr(c) for c in meta["choices"])
        raise ConfigError(path, f"expected one of {allowed}, got {_fmt(value)}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(path, f"expected a finite number, got {value!r}")
        checks = (("gt", lambda v, b: v > b, ">"), ("ge", lambda v, b: v >= b, ">="),
                  ("lt", lambda v, b: v < b, "<"), ("le", lambda v, b: v <= b, "<="))
        for key, ok, sym in checks:
            if key in meta and not ok(value, meta[key]):
                raise ConfigError(path, f"expected {sym} {meta[key]}, got {value!r}")


def _convert(tp: Any, value: Any, path: str) -> Any:
    try:
        origin, args = _type_parts(tp)
    except TypeError:  # a type that cannot be a cache key
        origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        errors = []
        for candidate in inner:
            try:
                return _convert(candidate, value, path)
            except ConfigError as err:
                errors.append(err.detail)
        raise ConfigError(path, errors[0] if len(errors) == 1 else
                          f"expected one of ({', '.join(_type_name(a) for a in inner)}), got {_fmt(value)}")
    if origin is typing.Literal:
        if value not in args:
            allowed = ", ".join(repr(a) for a in args)
            raise ConfigError(path, f"expected one of {allowed}, got {_fmt(value)}")
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        return from_dict(tp, value, path)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {_fmt(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"expected an integer, got {_fmt(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(path, f"expected a number, got {_fmt(value)}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_fmt(value)}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(path, f"expected a list, got {_fmt(value)}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(path, f"expected a list of {len(args)}, got {_fmt(value)}")
            items = [_convert(a, v, _join(path, i)) for i, (a, v) in enumerate(zip(args, value))]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, _join(path, i)) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(path, f"expected a mapping, got {_fmt(value)}")
        key_tp, val_tp = args if args else (Any, Any)
        return {_convert(key_tp, k, _join(path, k)): _convert(val_tp, v, _join(path, k))
                for k, v in value.items()}
    raise TypeError(f"{path}: unsupported configuration type {tp!r}")


def _type_name(tp: Any) -> str:
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return {bool: "bool", int: "integer", float: "number", str: "string"}.get(tp, str(tp))


@functools.lru_cache(maxsize=None)
def _type_hints(cls: type) -> dict[str, Any]:
    """The resolved field types of dataclass ``cls`` (resolving the annotations is most of what a
    configuration load costs; they do not change)."""
    return typing.get_type_hints(cls)


@functools.lru_cache(maxsize=None)
def _init_fields(cls: type) -> dict[str, dataclasses.Field]:
    """Dataclass ``cls``'s fields set by its ``__init__``, by name (they do not change either)."""
    return {f.name: f for f in dataclasses.fields(cls) if f.init}


@functools.lru_cache(maxsize=None)
def _default_dict(cls: type, name: str) -> dict | None:
    """The plain-data form of field ``name``'s ``default_factory()`` value (a section's own
    defaults), None where it is no dataclass or dict. Kept per field: a factory builds the same
    default every time, and building it runs its validation. Callers only read it (:func:`merge`
    copies what it changes; :func:`from_dict` builds new values from it)."""
    default = _init_fields(cls)[name].default_factory()
    if dataclasses.is_dataclass(default) or isinstance(default, dict):
        return to_dict(default)
    return None


@functools.lru_cache(maxsize=None)
def _type_parts(tp: Any) -> tuple[Any, tuple]:
    """``typing.get_origin`` and ``typing.get_args`` of a field type."""
    return typing.get_origin(tp), typing.get_args(tp)


def from_dict(cls: type, data: Mapping[str, Any] | None, path: str = "") -> Any:
    """Build dataclass ``cls`` from ``data``; missing keys take their defaults.

    Raises :class:`ConfigError` naming the key path for an unknown key, a wrong type, a
    constraint broken, or a required key missing.
    """
    data, fields = _given(cls, data, path)
    hints = _type_hints(cls)
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            kwargs[name] = _field_value(cls, hints, f, data[name], _join(path, name))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(_join(path, name), "required key missing")
    return _build(cls, kwargs, path)


def updated(obj: Any, data: Mapping[str, Any], path: str = "") -> Any:
    """Dataclass ``obj`` with the fields ``data`` names converted and checked as :func:`from_dict`
    converts them, the others kept: ``updated(from_dict(C, a), b) == from_dict(C, {**a, **b})``
    for top-level keys ``b``. A grid of configurations that differ in a few sections builds each
    from the first this way."""
    cls = type(obj)
    data, fields = _given(cls, data, path)
    hints = _type_hints(cls)
    kwargs = {name: _field_value(cls, hints, fields[name], given, _join(path, name)) for name, given in data.items()}
    return _build(lambda **kw: dataclasses.replace(obj, **kw), kwargs, path)


def _given(cls: type, data: Mapping[str, Any] | None, path: str) -> tuple[Mapping[str, Any], dict]:
    """``data`` for dataclass ``cls`` (None: empty) and ``cls``'s fields; a value that is no mapping,
    or an unknown key, is refused before anything is converted."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(path, f"expected a mapping, got {_fmt(data)}")
    fields = _init_fields(cls)
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(_join(path, unknown[0]), f"unknown key (expected one of: {', '.join(sorted(fields))})")
    return data, fields


def _field_value(cls: type, hints: Mapping[str, Any], f: dataclasses.Field, given: Any, path: str) -> Any:
    """Field ``f`` of ``cls`` from its given value, converted and checked."""
    # a partial mapping for a nested section keeps the section's own defaults (a default_factory
    # can set other values than the nested class's field defaults)
    if isinstance(given, Mapping) and f.default_factory is not dataclasses.MISSING:
        default = _default_dict(cls, f.name)
        if default is not None:
            given = merge(default, given)
    value = _convert(hints[f.name], given, path)
    check_constraints(path, value, f.metadata)
    return value


def _build(make: Any, kwargs: dict[str, Any], path: str) -> Any:
    """``make(**kwargs)``, its validation's errors named by their key path."""
    try:
        return make(**kwargs)
    except ConfigError as err:
        if path and not err.path.startswith(path):
            raise ConfigError(_join(path, err.path), err.detail) from None
        raise
    except ValueError as err:
        raise ConfigError(path, str(err)) from None


#: type -> its dataclass field names, or None: :func:`to_dict`'s one lookup per value
_FIELD_NAMES: dict[type, tuple[str, ...] | None] = {}
_UNSEEN = object()


def to_dict(obj: Any) -> Any:
    """Plain-data (YAML/JSON-ready) form of a configuration dataclass."""
    cls = type(obj)
    names = _FIELD_NAMES.get(cls, _UNSEEN)
    if names is _UNSEEN:
        # a dataclass instance's field names, None for anything else (a class object's type is
        # its metaclass, never a dataclass)
        names = _FIELD_NAMES[cls] = (tuple(f.name for f in dataclasses.fields(cls))
                                     if dataclasses.is_dataclass(cls) else None)
    if names is not None:
        return {n: to_dict(getattr(obj, n)) for n in names}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge two plain mappings; ``override`` wins, nested mappings merge key by key."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out
