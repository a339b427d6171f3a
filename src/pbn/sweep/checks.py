"""Spec validation on pbn_interfaces_py.schema.build, with every error naming its full key:
`build_at` names a missing required field (`random.params.sim.seed.high`) and re-keys a
cross-field check (a `FieldError` raised by the dataclass for one of its fields); `only`
rejects unknown keys of a mapping that is not a dataclass."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Any, TypeVar

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build

T = TypeVar("T")


class FieldError(ConfigError):
    """A dataclass's own check of one of its fields: `key` is the field's name, which `build_at`
    turns into the full dotted key."""


def build_at(cls: type[T], data: Any, where: str, required: str = "") -> T:
    """schema.build(cls, data, where); a field without a default that `data` lacks is
    ConfigError(`where.field`, None, "required" + `required`)."""
    if isinstance(data, dict):
        for f in dataclasses.fields(cls):
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING and f.name not in data:
                doc = f.metadata.get("doc")
                raise ConfigError(f"{where}.{f.name}", None, f"required{required}" + (f" ({doc})" if doc else ""))
    try:
        return build(cls, data, where)
    except FieldError as exc:
        raise ConfigError(f"{where}.{exc.key}", exc.value, exc.allowed) from None


def only(data: dict, where: str, allowed: Iterable[str], label: str = "known keys") -> None:
    """ConfigError naming the first key of `data` not in `allowed` (sorted), and the allowed ones."""
    allowed = tuple(allowed)
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        key = f"{where}.{unknown[0]}" if where else str(unknown[0])
        raise ConfigError(key, data[unknown[0]], f"{label}: {', '.join(allowed)}")
