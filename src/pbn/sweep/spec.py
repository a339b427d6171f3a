"""The sweep spec (YAML, see pbn.sweep): what is fixed, the grid, the random samples, the success
criterion and what an invalid run config does. `parse_spec` validates it; every error names the
spec key and what is allowed. Sections that fit a dataclass are built by schema.build
(pbn.sweep.checks); `fixed`, grid values and choice values are any YAML values, checked here."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build, spec

from .checks import FieldError, build_at, only
from .dists import Dist, dist_args, parse_dist

SPEC_KEYS = ("fixed", "grid", "random", "success", "on_invalid", "description")
DEFAULT_SUCCESS = {"metric": "position_error_mm.final", "below": 0.1}


@dataclass(frozen=True)
class Param:
    """One varied parameter: a dotted config key, whether it is a factor of the base value, and
    its grid values or its random distribution."""

    key: str
    relative: bool = False
    values: tuple = ()          # grid
    dist: str = ""              # random: the distribution's name ...
    sampler: Dist | None = None  # ... and the distribution

    @property
    def column(self) -> str:
        return f"{self.key}[rel]" if self.relative else self.key

    @property
    def args(self) -> dict:
        return dist_args(self.sampler) if self.sampler is not None else {}

    def sample(self, rng) -> Any:
        return self.sampler.sample(rng)


@dataclass(frozen=True)
class Success:
    """A run succeeds if the metric (a dotted key of metrics.json) is below and/or above these."""

    metric: str = "position_error_mm.final"
    below: float | None = None
    above: float | None = None

    def __post_init__(self) -> None:
        if not self.metric:
            raise FieldError("metric", self.metric, "a dotted key of metrics.json, e.g. position_error_mm.final")
        if self.below is None and self.above is None:
            raise FieldError("below", None, "a threshold: below: X and/or above: X")

    def succeeded(self, value: float) -> bool:
        if value is None or not math.isfinite(value):
            return False
        return (self.below is None or value < self.below) and (self.above is None or value > self.above)


@dataclass(frozen=True)
class RandomSection:
    n: int = field(metadata=spec(lo=1, doc="samples per grid point"))
    seed: int = field(default=0, metadata=spec(lo=0))


@dataclass(frozen=True)
class Options:
    on_invalid: str = field(default="error", metadata=spec(choices=("error", "record")))
    description: str = ""


@dataclass(frozen=True)
class Factors:
    """The values of a relative grid parameter: factors of the base value."""

    values: tuple[float, ...]


@dataclass(frozen=True)
class SweepSpec:
    fixed: dict
    grid: tuple[Param, ...]
    random: tuple[Param, ...]
    n: int
    seed: int
    success: Success
    on_invalid: str
    description: str = ""

    @property
    def params(self) -> tuple[Param, ...]:
        return self.grid + self.random

    @property
    def metric(self) -> str:
        return self.success.metric

    @property
    def below(self) -> float | None:
        return self.success.below

    @property
    def above(self) -> float | None:
        return self.success.above

    def succeeded(self, value: float) -> bool:
        return self.success.succeeded(value)


def _grid_param(key: str, v: Any, where: str) -> Param:
    rel, at = False, where
    if isinstance(v, dict):
        only(v, where, ("values", "relative"))
        rel = v.get("relative", False)
        if not isinstance(rel, bool):
            raise ConfigError(f"{where}.relative", rel, "true or false")
        v, at = v.get("values"), f"{where}.values"
    if not isinstance(v, list) or not v:
        raise ConfigError(at, v, "a non-empty list of values (or {values: [...], relative: true})")
    if rel:
        build(Factors, {"values": v}, where)  # (the values stay as written: they are the CSV column)
    return Param(key, rel, values=tuple(v))


def _random_param(key: str, v: Any, where: str) -> Param:
    name, dist = parse_dist(v, where)
    return Param(key, dist.relative, dist=name, sampler=dist)


def random_section(rnd: Any, where: str = "random") -> tuple[tuple[Param, ...], int, int]:
    """(random params, n, seed) of the `random:` section (none: (), 1, 0); errors name `where`
    (pbn.tune parses its `scenarios:` with it)."""
    if rnd is None:
        return (), 1, 0
    if not isinstance(rnd, dict):
        raise ConfigError(where, rnd, "a mapping {n: N, seed: S, params: {KEY: {dist: ...}}}")
    only(rnd, where, ("n", "seed", "params"))
    sec = build_at(RandomSection, {k: v for k, v in rnd.items() if k != "params"}, where)
    pd = rnd.get("params")
    if not isinstance(pd, dict) or not pd:
        raise ConfigError(f"{where}.params", pd, "a non-empty mapping of dotted config keys to distributions")
    return tuple(_random_param(str(k), v, f"{where}.params.{k}") for k, v in pd.items()), sec.n, sec.seed


def _mapping(data: dict, key: str, allowed: str) -> dict:
    v = data.get(key) or {}
    if not isinstance(v, dict):
        raise ConfigError(key, v, allowed)
    return v


def _check_varied(fixed: dict, grid: tuple[Param, ...], rnd: tuple[Param, ...]) -> None:
    if not grid and not rnd:
        raise ConfigError("grid", None, "a grid: and/or a random: section (nothing is varied)")
    dup = sorted({p.key for p in grid} & {p.key for p in rnd}) or sorted(set(fixed) & {p.key for p in grid + rnd})
    if dup:
        raise ConfigError(dup[0], None, "each config key in only one of fixed, grid, random.params")


def parse_spec(data: Any) -> SweepSpec:
    """Validate a sweep spec (a dict from YAML); errors name the spec key."""
    if not isinstance(data, dict):
        raise ConfigError("<spec>", data, "a mapping with keys " + ", ".join(SPEC_KEYS))
    only(data, "", SPEC_KEYS, "known spec keys are")
    fixed = _mapping(data, "fixed", "a mapping of dotted config keys to values")
    grid_d = _mapping(data, "grid", "a mapping of dotted config keys to value lists")
    grid = tuple(_grid_param(str(k), v, f"grid.{k}") for k, v in grid_d.items())
    rnd, n, seed = random_section(data.get("random"))
    _check_varied(fixed, grid, rnd)
    success = build_at(Success, data.get("success") or DEFAULT_SUCCESS, "success")
    opts = build(Options, {k: str(data[k]) if k == "description" else data[k]
                           for k in ("on_invalid", "description") if k in data})
    return SweepSpec(dict(fixed), grid, rnd, n, seed, success, opts.on_invalid, opts.description)


def load_spec(path: str | Path) -> SweepSpec:
    from ..config import read_yaml

    return parse_spec(read_yaml(Path(path), "--spec", "an existing sweep spec YAML file (see studies/)"))
