"""Robustness sweeps of the in-process closed loop: `pbn sweep --config C --spec S --out DIR`.

A sweep runs `pbn.loop.run(cfg)` -> `pbn.metrics.compute_metrics` for many variations of one
base configuration and streams one row per run to DIR/runs.csv, then writes summary figures and
DIR/summary.json.

Spec (YAML); every parameter is a dotted key of the run configuration (`needle.kmax`,
`disturbance.scale`, `sim.initial_error`, `llc.mode`, `sim.seed`, an element as
`sim.initial_error.0`):

    fixed:                       # overrides applied to every run
      sim.dt: 0.01
      sim.duration: 120
    grid:                        # cartesian product of value lists
      llc.mode: [pd, adaptive]
      hlc.kb: {values: [0.8, 1.0, 1.2], relative: true}    # factors of the base value
    random:                      # n samples, drawn once with `seed` and crossed with the grid
      n: 500                     # (so every grid point sees the same samples: paired comparison)
      seed: 1
      params:
        disturbance.scale: {dist: uniform, low: 0.5, high: 2.0}
        needle.kmax: {dist: normal, mean: 1.0, std: 0.05, relative: true, low: 0.9, high: 1.1}
        sim.seed: {dist: randint, low: 0, high: 999999}        # inclusive
        sim.tracker_rate: {dist: choice, values: [50, 100]}
    success: {metric: position_error_mm.final, below: 0.1}     # or above:
    on_invalid: error            # error (default): any invalid run config stops the sweep before
                                 # it starts; record: such runs become rows with status "invalid"

`relative: true` multiplies the base config's value (element-wise for a list such as
sim.initial_error); the CSV column is then `KEY[rel]` and holds the factor.

Run ids are the first 12 hex digits of the SHA-256 of the run's complete resolved configuration
(base config + fixed + varied values), so rows are reproducible and an interrupted sweep resumes:
ids already in DIR/runs.csv are skipped (failed ones too, unless retry_failed).

Executors: "local" (default; an embedded dask.distributed.LocalCluster of `workers` processes,
one thread each), "dask" (an existing scheduler: `scheduler="tcp://host:8786"`), "serial"
(in-process, for debugging; also `workers=0`).
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pbn_interfaces_py.errors import ConfigError

SPEC_KEYS = ("fixed", "grid", "random", "success", "on_invalid", "description")
DISTS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "choice": ("values",), "randint": ("low", "high")}
BASE_COLUMNS = ("run_id", "status", "error", "wall_s")
# columns that differ between identical runs (timings)
TIMING_COLUMNS = ("wall_s", "wall_time_s", "real_time_factor")


# --------------------------------------------------------------------------------------------- spec

@dataclass(frozen=True)
class Param:
    """One varied parameter: a dotted config key, whether it is a factor of the base value, and
    its grid values or its random distribution."""

    key: str
    relative: bool = False
    values: tuple = ()                     # grid
    dist: str = ""                         # random
    args: dict = field(default_factory=dict)

    @property
    def column(self) -> str:
        return f"{self.key}[rel]" if self.relative else self.key


@dataclass(frozen=True)
class SweepSpec:
    fixed: dict
    grid: tuple[Param, ...]
    random: tuple[Param, ...]
    n: int
    seed: int
    metric: str
    below: float | None
    above: float | None
    on_invalid: str
    description: str = ""

    @property
    def params(self) -> tuple[Param, ...]:
        return self.grid + self.random

    def succeeded(self, value: float) -> bool:
        if value is None or not math.isfinite(value):
            return False
        return (self.below is None or value < self.below) and (self.above is None or value > self.above)


def _num(key: str, v: Any, allowed: str = "a number") -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ConfigError(key, v, allowed)
    return float(v)


def _grid_param(key: str, v: Any, where: str) -> Param:
    rel = False
    if isinstance(v, dict):
        unknown = sorted(set(v) - {"values", "relative"})
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}", v[unknown[0]], "known keys: values, relative")
        rel = v.get("relative", False)
        if not isinstance(rel, bool):
            raise ConfigError(f"{where}.relative", rel, "true or false")
        v = v.get("values")
        where = f"{where}.values"
    if not isinstance(v, list) or not v:
        raise ConfigError(where, v, "a non-empty list of values (or {values: [...], relative: true})")
    if rel:
        for i, x in enumerate(v):
            _num(f"{where}[{i}]", x, "a number (a factor of the base value)")
    return Param(key, rel, values=tuple(v))


def _random_param(key: str, v: Any, where: str) -> Param:
    if not isinstance(v, dict):
        raise ConfigError(where, v, "a mapping {dist: uniform|normal|choice|randint, ...}")
    dist = v.get("dist")
    if dist not in DISTS:
        raise ConfigError(f"{where}.dist", dist, "one of " + ", ".join(DISTS))
    allowed = set(DISTS[dist]) | {"dist", "relative"} | ({"low", "high"} if dist == "normal" else set())
    unknown = sorted(set(v) - allowed)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}", v[unknown[0]], f"known keys for dist {dist}: {', '.join(sorted(allowed))}")
    for req in DISTS[dist]:
        if req not in v:
            raise ConfigError(f"{where}.{req}", None, f"required for dist {dist}")
    rel = v.get("relative", False)
    if not isinstance(rel, bool):
        raise ConfigError(f"{where}.relative", rel, "true or false")
    args: dict = {}
    if dist == "choice":
        vals = v["values"]
        if not isinstance(vals, list) or not vals:
            raise ConfigError(f"{where}.values", vals, "a non-empty list")
        args["values"] = tuple(vals)
    elif dist == "randint":
        lo, hi = v["low"], v["high"]
        for k, x in (("low", lo), ("high", hi)):
            if isinstance(x, bool) or not isinstance(x, int):
                raise ConfigError(f"{where}.{k}", x, "an integer")
        if hi < lo:
            raise ConfigError(f"{where}.high", hi, f">= low ({lo})")
        args = {"low": lo, "high": hi}
    else:
        for k in allowed - {"dist", "relative"}:
            if k in v:
                args[k] = _num(f"{where}.{k}", v[k])
        if dist == "uniform" and args["high"] < args["low"]:
            raise ConfigError(f"{where}.high", args["high"], f">= low ({args['low']})")
        if dist == "normal" and args["std"] < 0:
            raise ConfigError(f"{where}.std", args["std"], ">= 0")
        if dist == "normal" and "low" in args and "high" in args and args["high"] < args["low"]:
            raise ConfigError(f"{where}.high", args["high"], f">= low ({args['low']})")
    return Param(key, rel, dist=dist, args=args)


def parse_spec(data: Any) -> SweepSpec:
    """Validate a sweep spec (a dict from YAML); errors name the spec key."""
    if not isinstance(data, dict):
        raise ConfigError("<spec>", data, "a mapping with keys " + ", ".join(SPEC_KEYS))
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise ConfigError(unknown[0], data[unknown[0]], "known spec keys are: " + ", ".join(SPEC_KEYS))
    fixed = data.get("fixed") or {}
    if not isinstance(fixed, dict):
        raise ConfigError("fixed", fixed, "a mapping of dotted config keys to values")
    grid_d = data.get("grid") or {}
    if not isinstance(grid_d, dict):
        raise ConfigError("grid", grid_d, "a mapping of dotted config keys to value lists")
    grid = tuple(_grid_param(str(k), v, f"grid.{k}") for k, v in grid_d.items())
    rnd = data.get("random")
    params: tuple[Param, ...] = ()
    n, seed = 1, 0
    if rnd is not None:
        if not isinstance(rnd, dict):
            raise ConfigError("random", rnd, "a mapping {n: N, seed: S, params: {KEY: {dist: ...}}}")
        unknown = sorted(set(rnd) - {"n", "seed", "params"})
        if unknown:
            raise ConfigError(f"random.{unknown[0]}", rnd[unknown[0]], "known keys: n, seed, params")
        n = rnd.get("n")
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError("random.n", n, "an integer >= 1 (samples per grid point)")
        seed = rnd.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError("random.seed", seed, "an integer >= 0")
        pd = rnd.get("params")
        if not isinstance(pd, dict) or not pd:
            raise ConfigError("random.params", pd, "a non-empty mapping of dotted config keys to distributions")
        params = tuple(_random_param(str(k), v, f"random.params.{k}") for k, v in pd.items())
    if not grid and not params:
        raise ConfigError("grid", None, "a grid: and/or a random: section (nothing is varied)")
    dup = sorted({p.key for p in grid} & {p.key for p in params}) or sorted(set(fixed) & {p.key for p in grid + params})
    if dup:
        raise ConfigError(dup[0], None, "each config key in only one of fixed, grid, random.params")
    succ = data.get("success") or {"metric": "position_error_mm.final", "below": 0.1}
    if not isinstance(succ, dict):
        raise ConfigError("success", succ, "a mapping {metric: DOTTED.METRIC, below: X} (or above:)")
    unknown = sorted(set(succ) - {"metric", "below", "above"})
    if unknown:
        raise ConfigError(f"success.{unknown[0]}", succ[unknown[0]], "known keys: metric, below, above")
    metric = succ.get("metric", "position_error_mm.final")
    if not isinstance(metric, str) or not metric:
        raise ConfigError("success.metric", metric, "a dotted key of metrics.json, e.g. position_error_mm.final")
    below = _num("success.below", succ["below"]) if "below" in succ else None
    above = _num("success.above", succ["above"]) if "above" in succ else None
    if below is None and above is None:
        raise ConfigError("success.below", None, "a threshold: below: X and/or above: X")
    oi = data.get("on_invalid", "error")
    if oi not in ("error", "record"):
        raise ConfigError("on_invalid", oi, "error or record")
    desc = data.get("description", "")
    return SweepSpec(dict(fixed), grid, params, n, seed, metric, below, above, oi, str(desc))


def load_spec(path: str | Path) -> SweepSpec:
    from .config import read_yaml

    return parse_spec(read_yaml(Path(path), "--spec", "an existing sweep spec YAML file (see studies/)"))


# --------------------------------------------------------------------------------------------- plan

@dataclass(frozen=True)
class PlannedRun:
    run_id: str
    params: dict            # column -> value (factor if relative)
    config: dict            # the complete run configuration (plain data for parse_config)


def _parts(key: str) -> list:
    return [int(p) if p.isdigit() else p for p in key.split(".")]


def _get(d: Any, key: str) -> Any:
    for p in _parts(key):
        d = d[p]
    return d


def _scaled(base: Any, factor: float) -> Any:
    if isinstance(base, list):
        return [_scaled(b, factor) for b in base]
    if isinstance(base, bool) or not isinstance(base, (int, float)):
        raise TypeError("not a number")
    return float(base) * factor


def _plain(v: Any) -> Any:
    """numpy scalars -> Python (for YAML/JSON/CSV)."""
    if hasattr(v, "item") and not isinstance(v, (list, tuple, dict, str)):
        return v.item()
    return v


def _sample(p: Param, rng) -> Any:
    a = p.args
    if p.dist == "uniform":
        return float(rng.uniform(a["low"], a["high"]))
    if p.dist == "normal":
        x = float(rng.normal(a["mean"], a["std"]))
        return min(max(x, a.get("low", -math.inf)), a.get("high", math.inf))
    if p.dist == "randint":
        return int(rng.integers(a["low"], a["high"], endpoint=True))
    return _plain(a["values"][int(rng.integers(0, len(a["values"])))])


def run_id_of(config: dict) -> str:
    c = {k: v for k, v in config.items() if k != "base_dir"}
    return hashlib.sha256(json.dumps(c, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:12]


def _base_dict(base_cfg) -> dict:
    from pbn_interfaces_py.schema import to_dict

    return to_dict(base_cfg)


def plan(base_cfg, spec: SweepSpec) -> tuple[list[PlannedRun], list[tuple[PlannedRun, str]]]:
    """All runs of a sweep (deterministic order), validated by parse_config.

    Returns (valid runs, [(invalid run, error)]); with on_invalid: error the first invalid run
    raises ConfigError instead (before anything has run)."""
    import numpy as np

    from .config import parse_config

    base = _base_dict(base_cfg)
    name, base_dir = base_cfg.name, base_cfg.base_dir
    for k, v in spec.fixed.items():
        _apply(base, k, v, False, f"fixed.{k}", base)
    # a key the config does not know fails here, naming the spec key
    try:
        parse_config(copy.deepcopy(base), name=name, base_dir=base_dir)
    except ConfigError as exc:
        bad = next((k for k in spec.fixed if exc.key == k or exc.key.startswith(k + "[")), None)
        if bad is not None:
            raise ConfigError(f"fixed.{bad}", spec.fixed[bad], exc.allowed if exc.key == bad else f"{exc.key}: {exc.allowed}") from exc
        raise
    rng = np.random.default_rng(spec.seed)
    samples = [{p.key: _sample(p, rng) for p in spec.random} for _ in range(spec.n)] if spec.random else [{}]
    grid_points = list(itertools.product(*[p.values for p in spec.grid])) if spec.grid else [()]
    runs, invalid, seen = [], [], set()
    # sample-major: the grid points of one sample are adjacent, so a partial sweep stays paired
    for smp in samples:
        for gp in grid_points:
            cfgd = copy.deepcopy(base)
            params = {}
            for p, v in zip(spec.grid, gp):
                _apply(cfgd, p.key, _plain(v), p.relative, f"grid.{p.key}", base)
                params[p.column] = _plain(v)
            for p in spec.random:
                _apply(cfgd, p.key, smp[p.key], p.relative, f"random.params.{p.key}", base)
                params[p.column] = smp[p.key]
            rid = run_id_of(cfgd)
            if rid in seen:
                continue
            seen.add(rid)
            pr = PlannedRun(rid, params, cfgd)
            try:
                parse_config(copy.deepcopy(cfgd), name=name, base_dir=base_dir)
            except ConfigError as exc:
                if spec.on_invalid == "record":
                    invalid.append((pr, str(exc)))
                    continue
                where = _spec_key_of(spec, exc.key, exc.allowed)
                raise ConfigError(where or exc.key, exc.value,
                                  f"{exc.allowed} (config key '{exc.key}' of run {rid}: {_fmt_params(params)}; "
                                  "set on_invalid: record to record such runs as invalid instead)") from exc
            runs.append(pr)
    return runs, invalid


def _spec_key_of(spec: SweepSpec, cfg_key: str, text: str = "") -> str | None:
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


def _apply(cfgd: dict, key: str, value: Any, relative: bool, where: str, base: dict) -> None:
    parts = _parts(key)
    # the section must be a known one and the leaf's parent must exist
    if relative:
        try:
            b = _get(base, key)
        except (KeyError, IndexError, TypeError):
            raise ConfigError(where, value, f"a config key with a numeric base value to scale ('{key}' not in the config)") from None
        try:
            value = _scaled(b, float(value))
        except TypeError:
            raise ConfigError(where, b, "relative: true needs a numeric (or list of numbers) base value") from None
    try:
        parent = _get(cfgd, ".".join(str(p) for p in parts[:-1])) if len(parts) > 1 else cfgd
    except (KeyError, IndexError, TypeError):
        raise ConfigError(where, value, f"a dotted key of the run configuration ('{'.'.join(map(str, parts[:-1]))}' "
                                        "is not a section of it)") from None
    if isinstance(parent, dict):
        if parts[-1] not in parent:
            raise ConfigError(where, value, f"a dotted key of the run configuration; known keys of "
                                            f"'{'.'.join(map(str, parts[:-1])) or '<root>'}' are: {', '.join(sorted(map(str, parent)))}")
        parent[parts[-1]] = value
    elif isinstance(parent, list) and isinstance(parts[-1], int) and parts[-1] < len(parent):
        parent[parts[-1]] = value
    else:
        raise ConfigError(where, value, "a dotted key of the run configuration (index out of range)")


def _fmt_params(params: dict) -> str:
    return ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in params.items())


# ---------------------------------------------------------------------------------------------- run

def run_one(run_id: str, params: dict, config: dict) -> dict:
    """Execute one run (in a worker): a row with status ok/failed and the flattened metrics."""
    from .config import parse_config
    from .loop import run
    from .metrics import compute_metrics, flatten

    t0 = time.perf_counter()
    row: dict = {"run_id": run_id, **params}
    try:
        hook = os.environ.get("PBN_SWEEP_COUNTER")  # test instrumentation: one line per executed run
        if hook:
            with open(hook, "a") as f:
                f.write(run_id + "\n")
        cfg = parse_config(copy.deepcopy(config), name=config.get("name", "run"), base_dir=config.get("base_dir", "."))
        m = compute_metrics(run(cfg))
        row.update(flatten(m))
        row.update(status="ok", error="")
    except Exception as exc:  # noqa: BLE001 - a failed run is a result
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    row["wall_s"] = time.perf_counter() - t0
    return row


def _probe_columns(runs: list[PlannedRun]) -> list[str]:
    """Metric columns (flattened metrics.json keys) from a 2-step run of a planned config."""
    from .config import parse_config
    from .loop import run
    from .metrics import compute_metrics, flatten

    for pr in runs[:5]:
        c = copy.deepcopy(pr.config)
        c["sim"]["duration"] = 2 * c["sim"]["dt"]
        try:
            cfg = parse_config(c, name=c.get("name", "run"), base_dir=c.get("base_dir", "."))
            return list(flatten(compute_metrics(run(cfg))))
        except Exception:  # noqa: BLE001
            continue
    return []


class _Sink:
    """runs.csv, appended one row at a time (flushed), resumable."""

    def __init__(self, path: Path, columns: list[str], drop_failed: set[str] = frozenset()):
        self.path = path
        self.rows: list[dict] = []
        old_cols: list[str] = []
        if path.is_file() and path.stat().st_size > 0:
            with path.open(newline="") as f:
                rd = csv.DictReader(f)
                old_cols = list(rd.fieldnames or [])
                for r in rd:
                    # a row cut short by an interrupt has missing trailing fields
                    if r.get("run_id") and r.get("status") in ("ok", "failed", "invalid") \
                            and None not in r.values() and None not in r \
                            and not (r["status"] != "ok" and r["run_id"] in drop_failed):
                        self.rows.append(r)
        self.columns = old_cols + [c for c in columns if c not in old_cols]
        self._rewrite()

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, self.columns, extrasaction="ignore", restval="")
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.path)
        self._f = self.path.open("a", newline="")
        self._w = csv.DictWriter(self._f, self.columns, extrasaction="ignore", restval="")

    def add(self, row: dict) -> None:
        row = {k: ("" if v is None else (repr(v) if isinstance(v, float) else v)) for k, v in row.items()}
        extra = [k for k in row if k not in self.columns]
        self.rows.append({k: str(v) for k, v in row.items()})
        if extra:
            self._f.close()
            self.columns += extra
            self._rewrite()
        else:
            self._w.writerow(row)
            self._f.flush()

    def close(self) -> None:
        self._f.close()


@dataclass
class SweepResult:
    out: Path
    planned: int
    skipped: int                 # already in runs.csv
    executed: list[str]          # run ids run now
    ok: int
    failed: int
    summary: dict
    figures: list[Path]


def sweep(config: str | Path | Any, spec: str | Path | SweepSpec | dict, out: str | Path, *,
          workers: int | None = None, scheduler: str | None = None, executor: str | None = None,
          limit: int | None = None, retry_failed: bool = False, figures: bool = True,
          quiet: bool = False, log: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or resume) a sweep into `out`. `config`: a YAML path or a RunConfig; `spec`: a YAML
    path, a dict or a SweepSpec. executor: serial | local | dask (default: dask if scheduler,
    serial if workers == 0, else local). `limit`: run at most this many new runs (then stop)."""
    from .config import RunConfig, load_config

    log = log or (lambda s: print(s, file=sys.stderr))
    base = config if isinstance(config, RunConfig) else load_config(config)
    sp = spec if isinstance(spec, SweepSpec) else parse_spec(spec) if isinstance(spec, dict) else load_spec(spec)
    if executor is None:
        executor = "dask" if scheduler else ("serial" if workers == 0 else "local")
    if executor not in ("serial", "local", "dask"):
        raise ConfigError("executor", executor, "serial, local or dask")
    if executor == "dask" and not scheduler:
        raise ConfigError("--scheduler", scheduler, "a scheduler address (tcp://HOST:PORT) for executor dask")
    if workers is not None and workers < 0:
        raise ConfigError("--workers", workers, "an integer >= 0 (0 = serial in-process)")
    runs, invalid = plan(base, sp)
    metric_cols = _probe_columns(runs)
    if metric_cols and sp.metric not in metric_cols:
        raise ConfigError("success.metric", sp.metric, "a metric of metrics.json: " + ", ".join(
            c for c in metric_cols if c not in ("config", "llc")))
    outp = Path(out)
    outp.mkdir(parents=True, exist_ok=True)
    (outp / "spec.resolved.json").write_text(json.dumps(
        {"config": base.name, "runs": len(runs) + len(invalid), "fixed": sp.fixed,
         "grid": {p.column: list(p.values) for p in sp.grid},
         "random": {"n": sp.n, "seed": sp.seed, "params": {p.column: {"dist": p.dist, **p.args} for p in sp.random}},
         "success": {"metric": sp.metric, "below": sp.below, "above": sp.above}}, indent=2, default=list) + "\n")
    columns = list(BASE_COLUMNS) + [p.column for p in sp.params] + metric_cols
    retry = {r.run_id for r in runs} if retry_failed else set()
    sink = _Sink(outp / "runs.csv", columns, drop_failed=retry)
    done = {r["run_id"]: r["status"] for r in sink.rows}
    todo = [r for r in runs if r.run_id not in done or (retry_failed and done[r.run_id] != "ok")]
    for pr, err in invalid:
        if pr.run_id not in done:
            sink.add({"run_id": pr.run_id, **pr.params, "status": "invalid", "error": err, "wall_s": 0.0})
    skipped = len(runs) - len(todo)
    if limit is not None:
        todo = todo[:max(0, limit)]
    if skipped:
        log(f"[pbn] sweep: {skipped} of {len(runs)} runs already in {outp / 'runs.csv'}; running {len(todo)}")
    executed: list[str] = []
    try:
        _execute(todo, sink, executed, executor=executor, workers=workers, scheduler=scheduler, quiet=quiet, log=log)
    finally:
        sink.close()
    planned_ids = {r.run_id for r in runs} | {pr.run_id for pr, _ in invalid}
    rows = [r for r in sink.rows if r["run_id"] in planned_ids]
    summary = summarize(rows, sp, planned=len(planned_ids))
    (outp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figs = write_figures(rows, sp, outp) if figures and rows else []
    return SweepResult(outp, len(planned_ids), skipped, executed, summary["runs_ok"], summary["runs_failed"], summary, figs)


def _bar(total: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="sweep", disable=quiet or total == 0, file=sys.stderr,
                mininterval=0.5 if sys.stderr.isatty() else 5.0, smoothing=0.1)


def _execute(todo: list[PlannedRun], sink: _Sink, executed: list[str], *, executor: str, workers: int | None,
             scheduler: str | None, quiet: bool, log: Callable[[str], None]) -> None:
    if not todo:
        return
    bar = _bar(len(todo), quiet)
    nfail = 0

    def record(row: dict) -> None:
        nonlocal nfail
        sink.add(row)
        executed.append(row["run_id"])
        if row["status"] != "ok":
            nfail += 1
        bar.set_postfix_str(f"done {len(executed)}, failed {nfail}", refresh=False)
        bar.update(1)

    try:
        if executor == "serial":
            for pr in todo:
                record(run_one(pr.run_id, pr.params, pr.config))
            return
        import logging

        from dask.distributed import Client, LocalCluster, as_completed

        cluster = None
        if executor == "local":
            n = workers or os.cpu_count() or 1
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                                   silence_logs=logging.WARNING)
            client = Client(cluster)
            log(f"[pbn] sweep: local cluster of {n} worker processes, {len(todo)} runs")
        else:
            client = Client(scheduler, timeout=30)
            log(f"[pbn] sweep: scheduler {scheduler} ({len(client.scheduler_info().get('workers', {}))} workers), "
                f"{len(todo)} runs")
        try:
            futs, plan_of = {}, {}
            for pr in todo:
                f = client.submit(run_one, pr.run_id, pr.params, pr.config, key=f"pbn-run-{pr.run_id}", pure=False)
                futs[f.key] = f
                plan_of[f.key] = pr
            for fut in as_completed(list(futs.values())):
                pr = plan_of[fut.key]
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - e.g. a worker died
                    row = {"run_id": pr.run_id, **pr.params, "status": "failed",
                           "error": f"{type(exc).__name__}: {exc}", "wall_s": float("nan")}
                fut.release()
                record(row)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    finally:
        bar.close()


# ------------------------------------------------------------------------------------------ summary

def _f(v: Any) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def summarize(rows: list[dict], sp: SweepSpec, planned: int | None = None) -> dict:
    """summary.json: counts, success rate per LLC mode (failed/invalid runs count as not successful)."""
    def stats(rs: list[dict]) -> dict:
        ok = [r for r in rs if r["status"] == "ok"]
        vals = sorted(_f(r.get(sp.metric)) for r in ok)
        succ = sum(sp.succeeded(v) for v in vals)
        fin = [v for v in vals if math.isfinite(v)]
        q = (lambda p: fin[min(len(fin) - 1, int(round(p * (len(fin) - 1))))] if fin else None)
        return {"runs": len(rs), "ok": len(ok), "failed": sum(r["status"] == "failed" for r in rs),
                "invalid": sum(r["status"] == "invalid" for r in rs), "success": succ,
                "success_rate": succ / len(rs) if rs else None,
                "success_rate_of_ok": succ / len(ok) if ok else None,
                f"{sp.metric}": {"median": q(0.5), "p90": q(0.9), "max": fin[-1] if fin else None}}

    mode_col = next((p.column for p in sp.params if p.key == "llc.mode"), None)
    by_mode: dict = {}
    for r in rows:
        m = r.get(mode_col) if mode_col else r.get("llc") or "?"
        by_mode.setdefault(m or "?", []).append(r)
    errors: dict = {}
    for r in rows:
        if r["status"] != "ok":
            e = (r.get("error") or "").split(":")[0]
            errors[e] = errors.get(e, 0) + 1
    s = stats(rows)
    return {"planned": planned if planned is not None else len(rows), "runs": len(rows),
            "runs_ok": s["ok"], "runs_failed": s["failed"] + s["invalid"], "runs_invalid": s["invalid"],
            "success": {"metric": sp.metric, "below": sp.below, "above": sp.above},
            "success_rate": s["success_rate"], "success_rate_of_ok": s["success_rate_of_ok"],
            "failures_by_error": errors,
            "by_llc_mode": {m: stats(rs) for m, rs in sorted(by_mode.items())}}


def write_figures(rows: list[dict], sp: SweepSpec, out: Path) -> list[Path]:
    """Per varied parameter: success rate and final-error boxes vs the parameter (binned), one
    series per LLC mode side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    mode_col = next((p.column for p in sp.params if p.key == "llc.mode"), None)
    modes = sorted({r.get(mode_col) for r in rows}) if mode_col else [None]
    figs = []
    for p in sp.params:
        if p.column == mode_col:
            continue
        raw = [r.get(p.column) for r in rows]
        num = [_f(v) for v in raw]
        numeric = all(math.isfinite(v) for v in num)
        uniq = sorted(set(num if numeric else raw), key=lambda v: (str(type(v)), v))
        if numeric and len(uniq) > 8:
            edges = np.linspace(min(num), max(num), 7)
            idx = np.clip(np.searchsorted(edges, num, side="right") - 1, 0, 5)
            labels = [f"{(edges[i] + edges[i + 1]) / 2:.3g}" for i in range(6)]
        else:
            pos = {v: i for i, v in enumerate(uniq)}
            idx = np.array([pos[v if not numeric else _f(v)] for v in raw])
            labels = [f"{v:.3g}" if isinstance(v, float) else str(v) for v in uniq]
        nb = len(labels)
        fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
        width = 0.8 / len(modes)
        for j, m in enumerate(modes):
            sel = [i for i, r in enumerate(rows) if mode_col is None or r.get(mode_col) == m]
            rate, boxes = [], []
            for b in range(nb):
                rs = [rows[i] for i in sel if idx[i] == b]
                rate.append(sum(r["status"] == "ok" and sp.succeeded(_f(r.get(sp.metric))) for r in rs) / len(rs)
                            if rs else np.nan)
                boxes.append([_f(r.get(sp.metric)) for r in rs if r["status"] == "ok"
                              and math.isfinite(_f(r.get(sp.metric)))])
            lab = m if m is not None else "all"
            a1.plot(range(nb), rate, "o-", label=str(lab))
            xs = np.arange(nb) + (j - (len(modes) - 1) / 2) * width
            keep = [(x, b) for x, b in zip(xs, boxes) if b]
            if keep:
                bp = a2.boxplot([b for _, b in keep], positions=[x for x, _ in keep], widths=width * 0.9,
                                patch_artist=True, manage_ticks=False, showfliers=True)
                for patch in bp["boxes"]:
                    patch.set_facecolor(f"C{j}")
                    patch.set_alpha(0.6)
                a2.plot([], [], "s", color=f"C{j}", label=str(lab))
        for a in (a1, a2):
            a.set_xticks(range(nb))
            a.set_xticklabels(labels, rotation=30)
            a.set_xlabel(p.column + (" (factor of base value)" if p.relative else ""))
            a.grid(alpha=0.3)
        thr = sp.below if sp.below is not None else sp.above
        a1.set_ylabel(f"success rate ({sp.metric} {'<' if sp.below is not None else '>'} {thr:g})")
        a1.set_ylim(-0.05, 1.05)
        a1.legend(title="llc.mode" if mode_col else None)
        a2.set_ylabel(sp.metric)
        a2.axhline(thr, color="k", ls="--", lw=0.8)
        if any(_f(r.get(sp.metric)) > 0 for r in rows if r["status"] == "ok"):
            a2.set_yscale("log")
        a2.legend(title="llc.mode" if mode_col else None)
        fig.suptitle(f"sweep: {p.column}")
        fig.tight_layout()
        f = out / f"sweep_{p.column.replace('[rel]', '_rel').replace('.', '_')}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        figs.append(f)
    return figs
