"""A sweep's plan: every run's complete config (base + fixed + its grid point and random sample),
its deterministic id, validated before anything runs.

Run ids are the first 12 hex digits of the SHA-256 of the run's resolved configuration, so rows
are reproducible and an interrupted sweep resumes. The random samples are drawn once (seed) and
crossed with the grid, sample-major, so that every grid point sees the same samples (paired).
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from pbn_interfaces_py.errors import ConfigError

from .dists import plain
from .spec import Param, SweepSpec


@dataclass(frozen=True)
class PlannedRun:
    run_id: str
    params: dict            # column -> value (factor if relative)
    config: dict            # the complete run configuration (plain data for parse_config)


def run_id_of(config: dict) -> str:
    c = {k: v for k, v in config.items() if k != "base_dir"}
    return hashlib.sha256(json.dumps(c, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:12]


# ------------------------------------------------------------------ dotted keys
def _parts(key: str) -> list:
    return [int(p) if p.isdigit() else p for p in key.split(".")]


def get_key(d: Any, key: str) -> Any:
    """The value of the dotted `key` (`sim.initial_error.0`) in the config dict `d`."""
    for p in _parts(key):
        d = d[p]
    return d


def _scaled(base: Any, factor: float) -> Any:
    if isinstance(base, list):
        return [_scaled(b, factor) for b in base]
    if isinstance(base, bool) or not isinstance(base, (int, float)):
        raise TypeError("not a number")
    return float(base) * factor


def _relative(key: str, value: Any, where: str, base: dict) -> Any:
    """`value` (a factor) times the base config's value of `key`."""
    try:
        b = get_key(base, key)
    except (KeyError, IndexError, TypeError):
        raise ConfigError(where, value, f"a config key with a numeric base value to scale ('{key}' not in the config)") from None
    try:
        return _scaled(b, float(value))
    except TypeError:
        raise ConfigError(where, b, "relative: true needs a numeric (or list of numbers) base value") from None


def apply(cfgd: dict, key: str, value: Any, relative: bool, where: str, base: dict) -> None:
    """Set the dotted `key` of the config dict `cfgd` (a factor of `base`'s value if `relative`);
    ConfigError naming the spec key `where` if the config has no such key."""
    parts = _parts(key)
    if relative:
        value = _relative(key, value, where, base)
    section = ".".join(map(str, parts[:-1]))
    try:
        parent = get_key(cfgd, section) if len(parts) > 1 else cfgd
    except (KeyError, IndexError, TypeError):
        raise ConfigError(where, value, f"a dotted key of the run configuration ('{section}' "
                                        "is not a section of it)") from None
    if isinstance(parent, dict):
        if parts[-1] not in parent:
            raise ConfigError(where, value, f"a dotted key of the run configuration; known keys of "
                                            f"'{section or '<root>'}' are: {', '.join(sorted(map(str, parent)))}")
        parent[parts[-1]] = value
    elif isinstance(parent, list) and isinstance(parts[-1], int) and parts[-1] < len(parent):
        parent[parts[-1]] = value
    else:
        raise ConfigError(where, value, "a dotted key of the run configuration (index out of range)")


# ------------------------------------------------------------------ errors named by the spec key
def spec_key_of(spec: SweepSpec, cfg_key: str, text: str = "") -> str | None:
    """The spec key (grid.KEY / random.params.KEY) a config error is about."""
    def where(p: Param) -> str:
        return f"grid.{p.key}" if p in spec.grid else f"random.params.{p.key}"

    for p in spec.params:
        if cfg_key == p.key or cfg_key.startswith(p.key + "[") or cfg_key.startswith(p.key + "."):
            return where(p)
    # a cross-field check names the section (e.g. 'needle' for kmin > kmax)
    inside = [p for p in spec.params if p.key.startswith(cfg_key + ".") or cfg_key == "<root>"]
    named = [p for p in inside if p.key in text]
    return where((named or inside)[0]) if inside else None


def _fmt_params(params: dict) -> str:
    return ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in params.items())


# ------------------------------------------------------------------ the plan
def validate_config(cfgd: dict, base_cfg):
    """The RunConfig of the config dict `cfgd`, or ConfigError if it is not a valid run config
    (named and located as `base_cfg`)."""
    from ..config import parse_config

    return parse_config(copy.deepcopy(cfgd), name=base_cfg.name, base_dir=base_cfg.base_dir)


def fixed_base(base_cfg, spec: SweepSpec) -> dict:
    """The base config with the spec's `fixed` overrides; a key the config does not know fails
    here, naming the spec key."""
    from pbn_interfaces_py.schema import to_dict

    base = to_dict(base_cfg)
    for k, v in spec.fixed.items():
        apply(base, k, v, False, f"fixed.{k}", base)
    try:
        validate_config(base, base_cfg)
    except ConfigError as exc:
        bad = next((k for k in spec.fixed if exc.key == k or exc.key.startswith(k + "[")), None)
        if bad is not None:
            raise ConfigError(f"fixed.{bad}", spec.fixed[bad], exc.allowed if exc.key == bad else f"{exc.key}: {exc.allowed}") from exc
        raise
    return base


def _samples(spec: SweepSpec) -> Iterator[dict]:
    """The random samples, drawn one at a time (the same sequence as drawing them all at once)."""
    import numpy as np

    if not spec.random:
        yield {}
        return
    rng = np.random.default_rng(spec.seed)
    for _ in range(spec.n):
        yield {p.key: p.sample(rng) for p in spec.random}


def plan_size(spec: SweepSpec) -> int:
    """The number of runs the spec plans (samples x grid points; duplicates counted), without
    building any."""
    return (spec.n if spec.random else 1) * math.prod(len(p.values) for p in spec.grid)


def _planned(base: dict, spec: SweepSpec, grid_point: tuple, sample: dict) -> PlannedRun:
    cfgd = copy.deepcopy(base)
    params = {}
    for p, v in zip(spec.grid, grid_point):
        apply(cfgd, p.key, plain(v), p.relative, f"grid.{p.key}", base)
        params[p.column] = plain(v)
    for p in spec.random:
        apply(cfgd, p.key, sample[p.key], p.relative, f"random.params.{p.key}", base)
        params[p.column] = sample[p.key]
    return PlannedRun(run_id_of(cfgd), params, cfgd)


def _invalid(spec: SweepSpec, pr: PlannedRun, exc: ConfigError) -> ConfigError:
    where = spec_key_of(spec, exc.key, exc.allowed)
    return ConfigError(where or exc.key, exc.value,
                       f"{exc.allowed} (config key '{exc.key}' of run {pr.run_id}: {_fmt_params(pr.params)}; "
                       "set on_invalid: record to record such runs as invalid instead)")


def iter_plan(base_cfg, spec: SweepSpec, on_valid: Callable[[PlannedRun, Any], None] | None = None
              ) -> Iterator[tuple[PlannedRun, str | None]]:
    """The runs of a sweep in their deterministic order, built and validated one at a time:
    (run, None) for a valid run, (run, error) for an invalid one with on_invalid: record; with
    on_invalid: error an invalid run raises ConfigError when it is reached. A run id seen before
    (a duplicate) is skipped. `on_valid(run, its RunConfig)` is called for each valid run (the
    config the validation built: e.g. to ask pbn_fast whether it covers the run)."""
    base = fixed_base(base_cfg, spec)
    seen: set[str] = set()
    # sample-major: the grid points of one sample are adjacent, so a partial sweep stays paired
    for smp in _samples(spec):
        for gp in itertools.product(*[p.values for p in spec.grid]):
            pr = _planned(base, spec, gp, smp)
            if pr.run_id in seen:
                continue
            seen.add(pr.run_id)
            try:
                cfg = validate_config(pr.config, base_cfg)
            except ConfigError as exc:
                if spec.on_invalid != "record":
                    raise _invalid(spec, pr, exc) from exc
                yield pr, str(exc)
                continue
            if on_valid is not None:
                on_valid(pr, cfg)
            yield pr, None


def plan(base_cfg, spec: SweepSpec) -> tuple[list[PlannedRun], list[tuple[PlannedRun, str]]]:
    """All runs of a sweep (deterministic order), validated by parse_config (`iter_plan`, all of it).

    Returns (valid runs, [(invalid run, error)]); with on_invalid: error the first invalid run
    raises ConfigError instead (before anything has run)."""
    runs, invalid = [], []
    for pr, err in iter_plan(base_cfg, spec):
        (runs.append(pr) if err is None else invalid.append((pr, err)))
    return runs, invalid
