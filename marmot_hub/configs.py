"""Dataclass configs from YAML (presets, recipes) through draccus, then checked against their type
hints, as draccus lets a null or a string through where a number belongs."""

from __future__ import annotations

import dataclasses
import types
import typing

import draccus

from marmot_hub.errors import MarmotError, one_line


def _type_error(value, hint, at: str) -> str | None:
    """Where value does not fit hint, a description of the mismatch; None where it fits."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return None if any(_type_error(value, a, at) is None for a in args) else f"{at}: {value!r:.40} is not {hint}"
    if origin is typing.Literal:
        return None if value in args else f"{at}: {value!r:.40} is not one of {list(args)}"
    if dataclasses.is_dataclass(hint):
        return check_types(value, at) if isinstance(value, hint) else f"{at}: expected a mapping"
    if origin in (list, tuple):
        if not isinstance(value, origin):
            return f"{at}: expected a list, got {value!r:.40}"
        items = args[:1] * len(value) if origin is list or (len(args) == 2 and args[1] is Ellipsis) else args
        return next((e for i, (v, a) in enumerate(zip(value, items)) if (e := _type_error(v, a, f"{at}[{i}]"))), None)
    if origin is dict:
        if not isinstance(value, dict):
            return f"{at}: expected a mapping, got {value!r:.40}"
        return next((e for k, v in value.items() if (e := _type_error(k, args[0], at) or _type_error(v, args[1], f"{at}.{k}"))), None)
    if hint is type(None):
        return None if value is None else f"{at}: expected null"
    if hint is float:
        return None if isinstance(value, (int, float)) and not isinstance(value, bool) else f"{at}: expected a number, got {value!r:.40}"
    if hint in (int, str, bool):
        ok = isinstance(value, hint) and (hint is bool or not isinstance(value, bool))
        return None if ok else f"{at}: expected {hint.__name__}, got {value!r:.40}"
    return None  # other annotations (Any, classes) are left to the code that uses them


def check_types(config, at: str = "") -> str | None:
    """The first field of a dataclass instance (nested ones too) whose value does not fit its hint."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        problem = _type_error(getattr(config, f.name), hints[f.name], f"{at}.{f.name}" if at else f.name)
        if problem:
            return problem
    return None


def decode_config(cls, data, where: str):
    """An instance of the dataclass cls from parsed YAML, or a one-line MarmotError naming `where`
    and the field (unknown keys, wrong types)."""
    try:
        config = draccus.decode(cls, data if data is not None else {})
    except Exception as exc:  # draccus names the field; keep one line
        raise MarmotError(f"{where}: {one_line(exc)}") from None
    problem = check_types(config)
    if problem:
        raise MarmotError(f"{where}: {problem}")
    return config
