"""The distributions of a spec's `random.params` (uniform, normal, choice, randint), validated
frozen dataclasses that draw their samples. `relative: true` makes a sample a factor of the base
config's value (pbn.sweep.plan applies it)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec, to_dict

from .checks import FieldError, build_at, only


def plain(v: Any) -> Any:
    """numpy scalars -> Python (for YAML/JSON/CSV)."""
    if hasattr(v, "item") and not isinstance(v, (list, tuple, dict, str)):
        return v.item()
    return v


class _Ordered:
    """high >= low where both are given."""

    def __post_init__(self) -> None:
        lo, hi = self.low, self.high
        if lo is not None and hi is not None and hi < lo:
            raise FieldError("high", hi, f">= low ({lo})")


@dataclass(frozen=True)
class Uniform(_Ordered):
    low: float
    high: float
    relative: bool = False

    def sample(self, rng) -> float:
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class Normal(_Ordered):
    """Clipped to [low, high] where given."""

    mean: float
    std: float = field(metadata=spec(lo=0.0))
    low: float | None = None
    high: float | None = None
    relative: bool = False

    def sample(self, rng) -> float:
        x = float(rng.normal(self.mean, self.std))
        return min(max(x, -math.inf if self.low is None else self.low), math.inf if self.high is None else self.high)


@dataclass(frozen=True)
class Randint(_Ordered):
    """low..high inclusive."""

    low: int
    high: int
    relative: bool = False

    def sample(self, rng) -> int:
        return int(rng.integers(self.low, self.high, endpoint=True))


@dataclass(frozen=True)
class Choice:
    """One of `values` (any YAML values: schema.build does not type a list of anything, so
    `parse` validates it)."""

    values: tuple
    relative: bool = False

    @classmethod
    def parse(cls, data: dict, where: str) -> Choice:
        only(data, where, ("values", "relative"), "known keys for dist choice")
        if "values" not in data:
            raise ConfigError(f"{where}.values", None, "required for dist choice")
        vals, rel = data["values"], data.get("relative", False)
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"{where}.values", vals, "a non-empty list")
        if not isinstance(rel, bool):
            raise ConfigError(f"{where}.relative", rel, "true or false")
        return cls(tuple(vals), rel)

    def sample(self, rng) -> Any:
        return plain(self.values[int(rng.integers(0, len(self.values)))])


DISTS = {"uniform": Uniform, "normal": Normal, "choice": Choice, "randint": Randint}
Dist = Uniform | Normal | Choice | Randint


def parse_dist(data: Any, where: str) -> tuple[str, Dist]:
    """(name, distribution) of a `random.params.KEY` mapping; ConfigError names the key."""
    if not isinstance(data, dict):
        raise ConfigError(where, data, "a mapping {dist: uniform|normal|choice|randint, ...}")
    name = data.get("dist")
    if name not in DISTS:
        raise ConfigError(f"{where}.dist", name, "one of " + ", ".join(DISTS))
    rest = {k: v for k, v in data.items() if k != "dist"}
    if name == "choice":
        return name, Choice.parse(rest, where)
    return name, build_at(DISTS[name], rest, where, required=f" for dist {name}")


def dist_args(d: Dist) -> dict:
    """The distribution's parameters (no `relative`, none unset), for spec.resolved.json."""
    return {k: v for k, v in to_dict(d).items() if k != "relative" and v is not None}
