"""A trial's score: the objective metric of each scenario's run, failed and constraint-breaking
runs counted as `failure_penalty` (and a finished run's value capped at it, so a failure never
scores better than a run), aggregated over the scenarios (mean, max or a quantile); beside it the
mean and max of the reported metrics over the runs that finished."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pbn_interfaces_py.schema import spec

from ..sweep.spec import Success
from ..sweep.summary import number

AGGREGATES = ("mean", "max", "quantile")
# reported for every trial (trials.csv, summary.json) besides the objective's and the constraints' metrics
DEFAULT_REPORT = ("position_error_mm.final", "position_error_mm.rms", "position_error_mm.max",
                  "command_error.rms_vy", "command_error.rms_vz", "bound_violations", "allocator_limited_fraction")


@dataclass(frozen=True)
class Objective:
    """What a trial minimises. `constraints` (metric + below/above, as a sweep's `success`) must
    hold in a run, else the run counts as `failure_penalty`."""

    metric: str = field(default="position_error_mm.rms", metadata=spec(doc="a dotted key of metrics.json"))
    aggregate: str = field(default="mean", metadata=spec(choices=AGGREGATES))
    q: float = field(default=0.9, metadata=spec(0.0, 1.0, doc="the quantile, for aggregate: quantile"))
    failure_penalty: float = field(default=10.0, metadata=spec(0.0, None, lo_open=True,
                                                              doc="the value of a failed run, in the metric's unit"))
    constraints: tuple[Success, ...] = ()

    def describe(self) -> str:
        agg = f"{self.q:g}-quantile" if self.aggregate == "quantile" else self.aggregate
        return f"{agg} of {self.metric}"

    def combine(self, values: list[float]) -> float:
        """The aggregate of per-scenario values (penalties included)."""
        import numpy as np

        if not values:
            return self.failure_penalty
        if self.aggregate == "mean":
            return float(np.mean(values))
        if self.aggregate == "max":
            return float(np.max(values))
        return float(np.quantile(values, self.q))


@dataclass(frozen=True)
class Score:
    """A trial's objective value, its per-scenario values, how many runs failed (an error or a
    non-finite metric) and how many broke a constraint, and {metric: {mean, max}} over the
    finished runs."""

    value: float
    values: tuple[float, ...]
    failed: int
    infeasible: int
    aggregates: dict
    errors: tuple[str, ...] = ()
    margin: dict | None = None       # pbn.tune.margin.margin_summary, when the spec has `margin:`

    def flat(self) -> dict:
        """{"objective", "failed", "infeasible", "METRIC.mean", "METRIC.max", ...} for a CSV row."""
        out = {"objective": self.value, "failed": self.failed, "infeasible": self.infeasible}
        for m, a in self.aggregates.items():
            out[f"{m}.mean"], out[f"{m}.max"] = a["mean"], a["max"]
        for k, v in (self.margin or {}).items():
            out[f"margin.{k}"] = v
        return out


def _value(row: dict, obj: Objective) -> tuple[float, str]:
    """(the run's value, 'failed' | 'infeasible' | 'ok')."""
    v = number(row.get(obj.metric))
    if row.get("status") != "ok" or not math.isfinite(v):
        return obj.failure_penalty, "failed"
    if not all(c.succeeded(number(row.get(c.metric))) for c in obj.constraints):
        return obj.failure_penalty, "infeasible"
    return min(v, obj.failure_penalty), "ok"


def report_metrics(obj: Objective, extra: tuple[str, ...] = DEFAULT_REPORT) -> tuple[str, ...]:
    """The metrics a trial reports: the objective's, the constraints', then `extra` (no repeats)."""
    return tuple(dict.fromkeys((obj.metric, *(c.metric for c in obj.constraints), *extra)))


def score(rows: list[dict], obj: Objective, report: tuple[str, ...] = ()) -> Score:
    """The Score of one trial's rows (one per scenario, pbn.sweep.run_one's form)."""
    values, kinds = [], []
    for r in rows:
        v, k = _value(r, obj)
        values.append(v)
        kinds.append(k)
    ok = [r for r in rows if r.get("status") == "ok"]
    aggs = {}
    for m in report or report_metrics(obj):
        fin = [x for x in (number(r.get(m)) for r in ok) if math.isfinite(x)]
        aggs[m] = {"mean": sum(fin) / len(fin) if fin else None, "max": max(fin) if fin else None}
    errors = tuple(dict.fromkeys((r.get("error") or "failed") if r.get("status") != "ok" else
                                 f"{obj.metric} is not a finite number (a run shorter than sim.metrics_after?)"
                                 for r, k in zip(rows, kinds) if k == "failed"))
    return Score(obj.combine(values), tuple(values), kinds.count("failed"), kinds.count("infeasible"), aggs,
                 errors)


def penalty_score(obj: Objective, n: int, error: str, report: tuple[str, ...] = ()) -> Score:
    """The Score of a trial whose gains make no valid run config: every scenario failed."""
    vals = (obj.failure_penalty,) * n
    return Score(obj.combine(list(vals)), vals, n, 0,
                 {m: {"mean": None, "max": None} for m in report or report_metrics(obj)}, (error,))
