"""The margin term of a tune's objective (spec `margin:`): the trial's gains on ONE nominal run
(the base config with `fixed`, no scenario draw, no jitter) and on that run with each listed gain
alone scaled by 1 - factor and 1 + factor, the others as the trial has them. This is the check of
issue 14 ("every single gain +-20 % keeps the RMS within 1.3x of the tuned value") made part of
the score, so the tuner is pushed away from points on an edge, which gain_jitter (all gains
jittered together, averaged) does not see.

    margin:
      factor: 0.2          # each gain x0.8 and x1.2, one at a time
      weight: 1.0          # objective = aggregate over the scenarios + weight * term
      measure: worst       # term: the worst change's metric (worst), or worst / nominal (ratio)
      gains: [hlc.c1, ...] # default: the searched gains (a key the spec does not search is scaled
                           # from the base config's value)
      constraints: [...]   # default: the objective's; e.g. only bound_violations when the objective
                           # also bounds the metric itself (the changes are allowed to be worse)

A change that makes an invalid config (e.g. eq. (6) fails for c2 x1.2) or a run that fails or
breaks a constraint counts as the objective's failure_penalty, as a scenario would.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace

from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec

from ..sweep.checks import build_at
from ..sweep.plan import apply, get_key, validate_config
from ..sweep.spec import Success
from .objective import Objective, _value

MEASURES = ("worst", "ratio")


@dataclass(frozen=True)
class Margin:
    """The margin term's settings (validated); `gains` empty = the searched gains; `constraints`
    None = the objective's."""

    factor: float = field(default=0.2, metadata=spec(0.0, 1.0, lo_open=True, hi_open=True,
                                                      doc="each gain x (1 - factor) and x (1 + factor)"))
    weight: float = field(default=1.0, metadata=spec(lo=0.0, doc="objective = aggregate + weight * term"))
    measure: str = field(default="worst", metadata=spec(choices=MEASURES))
    gains: tuple[str, ...] = ()
    constraints: tuple[Success, ...] | None = None

    def describe(self) -> str:
        what = "worst" if self.measure == "worst" else "worst / nominal"
        return f"{self.weight:g} x {what} single-gain x{1 - self.factor:g}/x{1 + self.factor:g}"


def parse_margin(data, searched: tuple[str, ...]) -> Margin | None:
    """The spec's `margin:` section (None if absent); ConfigError naming margin.KEY."""
    if data is None:
        return None
    if not isinstance(data, dict):
        raise ConfigError("margin", data, "a mapping {factor: 0.2, weight: 1.0, measure: worst|ratio, "
                          "gains: [dotted keys], constraints: [{metric: M, below: X}]}")
    gains = data.get("gains")
    if gains is not None and (not isinstance(gains, list) or not gains
                              or not all(isinstance(g, str) and g for g in gains)):
        raise ConfigError("margin.gains", gains, "a non-empty list of dotted config keys (default: the searched gains)")
    cons = data.get("constraints")
    if cons is not None:
        if not isinstance(cons, list):
            raise ConfigError("margin.constraints", cons, "a list of {metric: M, below: X and/or above: X} "
                              "(default: the objective's constraints)")
        cons = tuple(build_at(Success, c, f"margin.constraints[{i}]") for i, c in enumerate(cons))
    m = build_at(Margin, {k: v for k, v in data.items() if k not in ("gains", "constraints")}, "margin")
    keys = tuple(dict.fromkeys(gains or searched))
    return Margin(m.factor, m.weight, m.measure, keys, cons)


def changes(m: Margin) -> list[tuple[str, float]]:
    """(gain key, factor) of every single-gain change, in order."""
    return [(k, f) for k in m.gains for f in (1.0 - m.factor, 1.0 + m.factor)]


def label(key: str, factor: float) -> str:
    return f"{key} x{factor:g}"


def margin_configs(base: dict, base_cfg, m: Margin, gains, values: dict) -> list[dict | None]:
    """[the nominal config with the trial's gains, then one config per change] (None: a change
    whose config is not valid; ConfigError if the nominal itself is not, or a margin gain is not
    a numeric key of the config)."""
    nominal = copy.deepcopy(base)
    for g in gains:
        apply(nominal, g.key, float(values[g.key]), g.relative, f"gains.{g.key}", base)
    validate_config(nominal, base_cfg)
    out: list[dict | None] = [nominal]
    for key, f in changes(m):
        try:
            v = get_key(nominal, key)
        except (KeyError, IndexError, TypeError):
            raise ConfigError(f"margin.gains.{key}", None, "a dotted key of the run configuration") from None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"margin.gains.{key}", v, "a numeric config value (a gain)")
        c = copy.deepcopy(nominal)
        apply(c, key, float(v) * f, False, f"margin.gains.{key}", base)
        try:
            validate_config(c, base_cfg)
        except ConfigError:
            c = None
        out.append(c)
    return out


def margin_summary(rows: list[dict | None], m: Margin, obj: Objective) -> dict:
    """{term, nominal, worst, worst_change, ratio, within_1.3} from the rows of margin_configs'
    configs (None: an invalid change: the failure penalty)."""
    if m.constraints is not None:
        obj = replace(obj, constraints=m.constraints)
    vals = [obj.failure_penalty if r is None else _value(r, obj)[0] for r in rows]
    nominal, rest = vals[0], vals[1:]
    labels = [label(k, f) for k, f in changes(m)]
    i = max(range(len(rest)), key=lambda j: rest[j])
    worst = rest[i]
    ratio = worst / nominal if nominal > 0 else math.inf
    term = worst if m.measure == "worst" else min(ratio, obj.failure_penalty)
    return {"term": term, "nominal": nominal, "worst": worst, "worst_change": labels[i], "ratio": ratio,
            "within_1.3": sum(1 for v in rest if nominal > 0 and v <= 1.3 * nominal), "changes": len(rest)}
