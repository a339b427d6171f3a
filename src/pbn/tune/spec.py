"""The tune spec (YAML, see pbn.tune): the searched gains and their ranges, what is fixed, the
scenarios (a sweep's `random:` section: n, seed, params), the objective, the trial count, the
sampler. `parse_spec` validates it; every error names the spec key and what is allowed.

`TuneSpec.identity()` is what makes two studies the same (everything but `trials`,
`description`, `validate` and `report`); its hash names the study in OUT/journal.log."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build, spec, to_dict

from ..sweep.checks import FieldError, build_at, only
from ..sweep.spec import Param, Success, random_section
from .margin import Margin, parse_margin
from .objective import DEFAULT_REPORT, Objective

SPEC_KEYS = ("gains", "fixed", "scenarios", "objective", "trials", "sampler", "seed", "baseline", "validate",
             "report", "description", "gain_jitter", "margin")
SAMPLERS = ("tpe", "random", "cma")


@dataclass(frozen=True)
class GainRange:
    """The search range of one gain: [low, high], log-uniform if `log`; `relative`: factors of
    the base config's value."""

    low: float
    high: float
    log: bool = False
    relative: bool = False

    def __post_init__(self) -> None:
        if self.high <= self.low:
            raise FieldError("high", self.high, f"> low ({self.low:g})")
        if self.log and self.low <= 0:
            raise FieldError("low", self.low, "> 0 for log: true (or log: false)")


@dataclass(frozen=True)
class Gain:
    key: str                 # dotted config key, e.g. hlc.kb
    low: float
    high: float
    log: bool = False
    relative: bool = False

    @property
    def column(self) -> str:
        return f"{self.key}[rel]" if self.relative else self.key


@dataclass(frozen=True)
class Validate:
    """The overfitting check: the best gains (and the base config's) on `n` fresh scenarios
    drawn with `seed` (default: the scenarios' seed + 1000); n: 0 skips it."""

    n: int | None = field(default=None, metadata=spec(lo=0, doc="default: scenarios.n"))
    seed: int | None = field(default=None, metadata=spec(lo=0, doc="default: scenarios.seed + 1000"))


@dataclass(frozen=True)
class Options:
    trials: int = field(default=100, metadata=spec(lo=1))
    sampler: str = field(default="tpe", metadata=spec(choices=SAMPLERS))
    seed: int = field(default=0, metadata=spec(lo=0))
    baseline: bool = field(default=True, metadata=spec(doc="trial 0 = the base config's gains"))
    description: str = ""


@dataclass(frozen=True)
class TuneSpec:
    gains: tuple[Gain, ...]
    fixed: dict
    scenarios: tuple[Param, ...]     # pbn.sweep.spec.Param with a distribution each
    n: int                           # scenarios
    scenario_seed: int
    objective: Objective
    trials: int = 100
    sampler: str = "tpe"
    seed: int = 0
    baseline: bool = True
    validate_n: int = 0
    validate_seed: int = 0
    report: tuple[str, ...] = DEFAULT_REPORT
    description: str = ""
    gain_jitter: float = 0.0         # each scenario's gains times a factor in [1 - j, 1 + j] (margin)
    margin: Margin | None = None     # the single-gain +-factor term of the objective (pbn.tune.margin)

    def describe_objective(self) -> str:
        """The objective in words: the aggregate, and the margin term if any."""
        text = self.objective.describe()
        return f"{text} + {self.margin.describe()}" if self.margin is not None else text

    def identity(self) -> dict:
        """What makes two studies the same (plain data): not trials, description, validate, report."""
        return {"gains": [to_dict(g) for g in self.gains], "fixed": self.fixed,
                "scenarios": {"n": self.n, "seed": self.scenario_seed,
                              "params": {p.key: {"dist": p.dist, "relative": p.relative, **p.args}
                                         for p in self.scenarios}},
                "objective": to_dict(self.objective), "sampler": self.sampler, "seed": self.seed,
                "baseline": self.baseline, **({"gain_jitter": self.gain_jitter} if self.gain_jitter else {}),
                **({"margin": {k: v for k, v in to_dict(self.margin).items() if v is not None}}
                   if self.margin is not None else {})}


def digest(data: Any) -> str:
    """SHA-256 (hex) of plain data in canonical JSON."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":"), default=list).encode()).hexdigest()


# ------------------------------------------------------------------ sections
def _gains(data: Any) -> tuple[Gain, ...]:
    if not isinstance(data, dict) or not data:
        raise ConfigError("gains", data, "a non-empty mapping of dotted config keys to ranges, "
                          "e.g. {hlc.kb: {low: 1, high: 15, log: true}}")
    out = []
    for k, v in data.items():
        where = f"gains.{k}"
        if not isinstance(v, dict):
            raise ConfigError(where, v, "a range {low: L, high: H} (log: true, relative: true optional)")
        r = build_at(GainRange, v, where)
        out.append(Gain(str(k), r.low, r.high, r.log, r.relative))
    return tuple(out)


def _objective(data: Any) -> Objective:
    if data is None:
        return Objective()
    if not isinstance(data, dict):
        raise ConfigError("objective", data, "a mapping {metric: M, aggregate: mean|max|quantile, q: Q, "
                          "failure_penalty: P, constraints: [{metric: M, below: X}]}")
    cons = data.get("constraints") or []
    if not isinstance(cons, list):
        raise ConfigError("objective.constraints", cons, "a list of {metric: M, below: X and/or above: X}")
    parsed = tuple(build_at(Success, c, f"objective.constraints[{i}]") for i, c in enumerate(cons))
    obj = build_at(Objective, {k: v for k, v in data.items() if k != "constraints"}, "objective")
    if obj.aggregate != "quantile" and "q" in data:
        raise ConfigError("objective.q", data["q"], "only with aggregate: quantile")
    return Objective(obj.metric, obj.aggregate, obj.q, obj.failure_penalty, parsed)


def _report(data: Any) -> tuple[str, ...]:
    if data is None:
        return DEFAULT_REPORT
    if not isinstance(data, list) or not all(isinstance(m, str) and m for m in data):
        raise ConfigError("report", data, "a list of metric names (dotted keys of metrics.json)")
    return tuple(data)


def _check_keys(gains: tuple[Gain, ...], fixed: dict, scenarios: tuple[Param, ...]) -> None:
    seen: dict[str, str] = {}
    for where, keys in (("gains", [g.key for g in gains]), ("fixed", list(fixed)),
                        ("scenarios.params", [p.key for p in scenarios])):
        for k in keys:
            if k in seen:
                raise ConfigError(f"{where}.{k}", None, f"each config key in only one of gains, fixed, "
                                  f"scenarios.params (also in {seen[k]})")
            seen[k] = where


def parse_spec(data: Any) -> TuneSpec:
    """Validate a tune spec (a dict from YAML); errors name the spec key."""
    if not isinstance(data, dict):
        raise ConfigError("<spec>", data, "a mapping with keys " + ", ".join(SPEC_KEYS))
    only(data, "", SPEC_KEYS, "known spec keys are")
    gains = _gains(data.get("gains"))
    fixed = data.get("fixed") or {}
    if not isinstance(fixed, dict):
        raise ConfigError("fixed", fixed, "a mapping of dotted config keys to values")
    if data.get("scenarios") is None:
        raise ConfigError("scenarios", None, "required: {n: N, seed: S, params: {KEY: {dist: ...}}} (the same "
                          "scenarios for every trial)")
    scen, n, sseed = random_section(data["scenarios"], "scenarios")
    _check_keys(gains, fixed, scen)
    obj = _objective(data.get("objective"))
    opts = build(Options, {k: str(data[k]) if k == "description" else data[k]
                           for k in ("trials", "sampler", "seed", "baseline", "description") if k in data})
    if opts.sampler == "cma" and len(gains) < 2:
        raise ConfigError("sampler", "cma", "tpe or random for a single gain (CMA-ES needs two or more)")
    jit = data.get("gain_jitter", 0.0)
    if isinstance(jit, bool) or not isinstance(jit, (int, float)) or not 0.0 <= jit < 1.0:
        raise ConfigError("gain_jitter", jit, "a number in [0, 1): each scenario's gains times a factor in "
                          "[1 - gain_jitter, 1 + gain_jitter], e.g. 0.2 for the +-20 % margin")
    val = data.get("validate")
    if isinstance(val, int) and not isinstance(val, bool):
        val = {"n": val}
    v = build_at(Validate, val or {}, "validate")
    return TuneSpec(gains, dict(fixed), scen, n, sseed, obj, opts.trials, opts.sampler, opts.seed, opts.baseline,
                    n if v.n is None else v.n, sseed + 1000 if v.seed is None else v.seed,
                    _report(data.get("report")), opts.description, float(jit),
                    parse_margin(data.get("margin"), tuple(g.key for g in gains)))


def load_spec(path: str | Path) -> TuneSpec:
    from ..config import read_yaml

    return parse_spec(read_yaml(Path(path), "--spec", "an existing tune spec YAML file (see studies/tune_case1.yaml)"))
