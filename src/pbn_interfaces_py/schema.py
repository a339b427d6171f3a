"""Validation of plain dicts (from YAML) into frozen config dataclasses.

A config dataclass declares each field's allowed range and unit in its metadata:

    v1: float = field(default=1.0, metadata=spec(lo=0.0, hi=10.0, lo_open=True, unit="mm/s"))

`build(cls, data, prefix)` rejects unknown keys, wrong types and out-of-range values with a
:class:`ConfigError` naming the full dotted key and the allowed range.

`spec(..., live=True)` marks a field safe to change while a run goes on (a gain read afresh at
every step, no structure, limit or state built from it): its ROS parameter is writable and a
change is validated by `build` like a config file and applied at the next step
(pbn_interfaces_py.live, pbn_ros.ros_params). Every other field is read-only at run time.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, TypeVar

from .errors import ConfigError

T = TypeVar("T")


def spec(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
         hi_open: bool = False, unit: str = "", choices: tuple | None = None,
         length: int | None = None, doc: str = "", live: bool = False) -> dict:
    """Field metadata: numeric range (closed unless *_open), unit, allowed choices; live: the
    parameter may change at run time (taking effect at the next step), else it is read-only."""
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "unit": unit,
            "choices": choices, "length": length, "doc": doc, "live": live}


def describe_range(md: dict) -> str:
    """Human text of a field's allowed values, e.g. '0 < value <= 10 mm/s'."""
    if md.get("choices"):
        return "one of " + ", ".join(repr(c) for c in md["choices"])
    lo, hi = md.get("lo"), md.get("hi")
    unit = f" {md['unit']}" if md.get("unit") else ""
    parts = []
    if lo is not None:
        parts.append(f"{lo:g} {'<' if md.get('lo_open') else '<='} ")
    parts.append("value")
    if hi is not None:
        parts.append(f" {'<' if md.get('hi_open') else '<='} {hi:g}")
    text = "".join(parts)
    if text == "value":
        text = "any finite number"
    return text + unit


def _check_number(key: str, value: Any, md: dict, want_int: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, value, ("an integer" if want_int else "a number")
                          + f" ({describe_range(md)})")
    if want_int and not float(value).is_integer():
        raise ConfigError(key, value, f"an integer ({describe_range(md)})")
    if not math.isfinite(value):
        raise ConfigError(key, value, f"a finite number ({describe_range(md)})")
    lo, hi = md.get("lo"), md.get("hi")
    bad = (lo is not None and (value < lo or (md.get("lo_open") and value == lo))) or \
          (hi is not None and (value > hi or (md.get("hi_open") and value == hi)))
    if bad:
        raise ConfigError(key, value, describe_range(md))
    return int(value) if want_int else float(value)


def _convert(key: str, value: Any, tp: Any, md: dict) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, key)
    if origin is typing.Union or origin is types.UnionType:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(key, value, args[0], md)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(key, value, "a list" + (f" of {md['length']} items" if md.get("length") else ""))
        if md.get("length") is not None and len(value) != md["length"]:
            raise ConfigError(key, value, f"a list of exactly {md['length']} items")
        item_tp = args[0]
        return tuple(_convert(f"{key}[{i}]", v, item_tp, md) for i, v in enumerate(value))
    if tp is float:
        return _check_number(key, value, md, want_int=False)
    if tp is int:
        return _check_number(key, value, md, want_int=True)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(key, value, "true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(key, value, "a string" + (f", {describe_range(md)}" if md.get("choices") else ""))
        if md.get("choices") and value not in md["choices"]:
            raise ConfigError(key, value, describe_range(md))
        return value
    raise TypeError(f"unsupported config field type {tp!r} for {key}")  # programming error


def build(cls: type[T], data: Any, prefix: str = "") -> T:
    """Validate `data` (a dict, or None for all defaults) into the frozen dataclass `cls`."""
    if data is None:
        data = {}
    if dataclasses.is_dataclass(data) and isinstance(data, cls):
        return data
    where = prefix or "<root>"
    if not isinstance(data, dict):
        raise ConfigError(where, data, "a mapping of keys to values")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{prefix + '.' if prefix else ''}{unknown[0]}", data[unknown[0]],
                          f"known keys of '{where}' are: {', '.join(sorted(fields))}")
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            key = f"{prefix}.{name}" if prefix else name
            kwargs[name] = _convert(key, data[name], hints[name], dict(f.metadata))
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:  # cross-field checks raise plain ValueError
        raise ConfigError(where, data, str(exc)) from exc


def to_dict(obj: Any) -> Any:
    """Inverse of build: a frozen config back to plain YAML-able data."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, tuple):
        return [to_dict(v) for v in obj]
    return obj
