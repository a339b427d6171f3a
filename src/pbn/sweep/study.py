"""One sweep, start to end: plan it, skip what runs.csv already has, run the rest on an
executor, then summary.json and the figures (`sweep(config, spec, out)`, `pbn sweep`)."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pbn_interfaces_py.errors import ConfigError

from .._optional import require
from .execute import EXECUTORS, execute, probe_columns
from .figures import write_figures
from .plan import PlannedRun, plan
from .spec import SweepSpec, load_spec, parse_spec
from .store import RunsCsv
from .summary import summarize

BASE_COLUMNS = ("run_id", "status", "error", "wall_s")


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


def _executor(executor: str | None, workers: int | None, scheduler: str | None) -> str:
    """The executor (default: dask if scheduler, serial if workers == 0, else local), checked."""
    if executor is None:
        executor = "dask" if scheduler else ("serial" if workers == 0 else "local")
    if executor not in EXECUTORS:
        raise ConfigError("executor", executor, "serial, local or dask")
    if executor == "dask" and not scheduler:
        raise ConfigError("--scheduler", scheduler, "a scheduler address (tcp://HOST:PORT) for executor dask")
    if workers is not None and workers < 0:
        raise ConfigError("--workers", workers, "an integer >= 0 (0 = serial in-process)")
    if executor != "serial":  # before any run starts or runs.csv is written
        require("dask.distributed", "sweep", "pbn sweep on worker processes or a dask cluster "
                "(--workers 0 runs serially without it)")
    return executor


def _spec(spec: str | Path | SweepSpec | dict) -> SweepSpec:
    if isinstance(spec, SweepSpec):
        return spec
    return parse_spec(spec) if isinstance(spec, dict) else load_spec(spec)


def _metric_columns(runs: list[PlannedRun], sp: SweepSpec) -> list[str]:
    cols = probe_columns(runs)
    if cols and sp.metric not in cols:
        raise ConfigError("success.metric", sp.metric, "a metric of metrics.json: " + ", ".join(
            c for c in cols if c not in ("config", "llc")))
    return cols


def _write_resolved(out: Path, name: str, n_runs: int, sp: SweepSpec) -> None:
    (out / "spec.resolved.json").write_text(json.dumps(
        {"config": name, "runs": n_runs, "fixed": sp.fixed,
         "grid": {p.column: list(p.values) for p in sp.grid},
         "random": {"n": sp.n, "seed": sp.seed, "params": {p.column: {"dist": p.dist, **p.args} for p in sp.random}},
         "success": {"metric": sp.metric, "below": sp.below, "above": sp.above}}, indent=2, default=list) + "\n")


def _todo(runs: list[PlannedRun], invalid: list, sink: RunsCsv, retry_failed: bool) -> list[PlannedRun]:
    """The planned runs runs.csv does not have yet (or has failed, with retry_failed); the invalid
    ones are recorded as rows now."""
    done = {r["run_id"]: r["status"] for r in sink.rows}
    for pr, err in invalid:
        if pr.run_id not in done:
            sink.add({"run_id": pr.run_id, **pr.params, "status": "invalid", "error": err, "wall_s": 0.0})
    return [r for r in runs if r.run_id not in done or (retry_failed and done[r.run_id] != "ok")]


def sweep(config: str | Path | Any, spec: str | Path | SweepSpec | dict, out: str | Path, *,
          workers: int | None = None, scheduler: str | None = None, executor: str | None = None,
          limit: int | None = None, retry_failed: bool = False, figures: bool = True,
          quiet: bool = False, log: Callable[[str], None] | None = None) -> SweepResult:
    """Run (or resume) a sweep into `out`. `config`: a YAML path or a RunConfig; `spec`: a YAML
    path, a dict or a SweepSpec. executor: serial | local | dask (default: dask if scheduler,
    serial if workers == 0, else local). `limit`: run at most this many new runs (then stop)."""
    from ..config import RunConfig, load_config

    log = log or (lambda s: print(s, file=sys.stderr))
    base = config if isinstance(config, RunConfig) else load_config(config)
    sp = _spec(spec)
    executor = _executor(executor, workers, scheduler)
    runs, invalid = plan(base, sp)
    columns = list(BASE_COLUMNS) + [p.column for p in sp.params] + _metric_columns(runs, sp)
    outp = Path(out)
    outp.mkdir(parents=True, exist_ok=True)
    _write_resolved(outp, base.name, len(runs) + len(invalid), sp)
    sink = RunsCsv(outp / "runs.csv", columns, drop_failed={r.run_id for r in runs} if retry_failed else set())
    todo = _todo(runs, invalid, sink, retry_failed)
    skipped = len(runs) - len(todo)
    todo = todo if limit is None else todo[:max(0, limit)]
    if skipped:
        log(f"[pbn] sweep: {skipped} of {len(runs)} runs already in {outp / 'runs.csv'}; running {len(todo)}")
    executed: list[str] = []

    def on_row(row: dict) -> None:
        sink.add(row)
        executed.append(row["run_id"])

    try:
        execute(todo, on_row, executor=executor, workers=workers, scheduler=scheduler, quiet=quiet, log=log)
    finally:
        sink.close()
    return _finish(outp, sp, runs, invalid, sink.rows, skipped, executed, figures)


def _finish(out: Path, sp: SweepSpec, runs: list[PlannedRun], invalid: list, all_rows: list[dict], skipped: int,
            executed: list[str], figures: bool) -> SweepResult:
    """summary.json and the figures of this sweep's rows (runs.csv may hold others' too)."""
    planned_ids = {r.run_id for r in runs} | {pr.run_id for pr, _ in invalid}
    rows = [r for r in all_rows if r["run_id"] in planned_ids]
    summary = summarize(rows, sp, planned=len(planned_ids))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    figs = write_figures(rows, sp, out) if figures and rows else []
    return SweepResult(out, len(planned_ids), skipped, executed, summary["runs_ok"], summary["runs_failed"], summary, figs)
