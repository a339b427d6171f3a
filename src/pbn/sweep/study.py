"""One sweep, start to end: plan it, skip what runs.csv already has, run the rest on an
executor, then summary.json and the figures (`sweep(config, spec, out)`, `pbn sweep`)."""

from __future__ import annotations

import itertools
import json
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pbn_interfaces_py.errors import ConfigError

from .._optional import require
from ..outputs import write_text
from .execute import EXECUTORS, Engines, check_fast, coverage, execute, probe_columns
from .figures import write_figures
from .plan import PlannedRun, iter_plan, plan_size
from .spec import SweepSpec, load_spec, parse_spec
from .store import RunsCsv
from .summary import summarize

BASE_COLUMNS = ("run_id", "status", "error", "wall_s")
MAX_RUNS = 100_000  # a plan larger than this needs --limit (building and validating one run takes ~5 ms)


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
    engines: Engines | None = None  # which path the executed runs took (compiled chain / Python loop)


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
    write_text(out / "spec.resolved.json", json.dumps(
        {"config": name, "runs": n_runs, "fixed": sp.fixed,
         "grid": {p.column: list(p.values) for p in sp.grid},
         "random": {"n": sp.n, "seed": sp.seed, "params": {p.column: {"dist": p.dist, **p.args} for p in sp.random}},
         "success": {"metric": sp.metric, "below": sp.below, "above": sp.above}}, indent=2, default=list) + "\n")


def _check_size(sp: SweepSpec, limit: int | None) -> int:
    """The planned run count; ConfigError (naming random.n or grid) above MAX_RUNS without a limit."""
    size = plan_size(sp)
    if size > MAX_RUNS and limit is None:
        key = "random.n" if sp.random and sp.n > MAX_RUNS ** 0.5 else "grid"
        shape = " x ".join([f"{sp.n} samples"] * bool(sp.random) + [f"{len(p.values)} {p.key}" for p in sp.grid])
        raise ConfigError(key, sp.n if key == "random.n" else size, f"a sweep of at most {MAX_RUNS} runs, or "
                          f"--limit N to run part of it (resumable); this spec plans {size:.3g} runs ({shape})")
    return size


@dataclass
class _Walk:
    """What walking the plan found: valid run ids, the runs to execute, the invalid count, and
    whether the walk reached the plan's end."""

    ids: list[str]
    todo: list[PlannedRun]
    invalid: int
    complete: bool


def _walk(runs: Iterator, sink: RunsCsv, retry_failed: bool, limit: int | None) -> _Walk:
    """Walk the plan: the runs runs.csv does not have yet (or has failed, with retry_failed) are
    to do, the invalid ones are recorded as rows now; stops once `limit` runs are to do (so a
    --limit run of a huge plan builds only what it needs)."""
    done = {r["run_id"]: r["status"] for r in sink.rows}
    w = _Walk([], [], 0, True)
    for pr, err in runs:
        if limit is not None and len(w.todo) >= max(0, limit):
            w.complete = False
            break
        if err is not None:
            w.invalid += 1
            w.ids.append(pr.run_id)
            if pr.run_id not in done:
                sink.add({"run_id": pr.run_id, **pr.params, "status": "invalid", "error": err, "wall_s": 0.0})
            continue
        w.ids.append(pr.run_id)
        if pr.run_id not in done or (retry_failed and done[pr.run_id] != "ok"):
            w.todo.append(pr)
    return w


def sweep(config: str | Path | Any, spec: str | Path | SweepSpec | dict, out: str | Path, *,
          workers: int | None = None, scheduler: str | None = None, executor: str | None = None,
          limit: int | None = None, retry_failed: bool = False, figures: bool = True,
          quiet: bool = False, log: Callable[[str], None] | None = None, engine: str = "auto",
          batch: int | None = None) -> SweepResult:
    """Run (or resume) a sweep into `out`. `config`: a YAML path or a RunConfig; `spec`: a YAML
    path, a dict or a SweepSpec. executor: serial | local | dask (default: dask if scheduler,
    serial if workers == 0, else local). `limit`: run at most this many new runs (then stop);
    the plan is streamed, so only the runs up to the limit are built and validated (an invalid
    run later in the plan is found by a later call). Without a limit, a plan of more than
    MAX_RUNS runs is refused before anything is built.

    engine: auto (default: batches of `batch` runs, default execute.batch_size(); in each the
    runs pbn_fast covers stepped together by the compiled chain, the others in pbn.loop.run; each
    task of the local and dask executors a batch), python (the per-run path: pbn.loop.run, one
    task per run) or fast (auto, once every run to do is checked to be covered). Same rows."""
    from ..config import RunConfig, load_config
    from ..engine import check_engine

    check_engine(engine)
    if batch is not None and batch < 1:
        raise ConfigError("--batch", batch, "an integer >= 1 (runs per batch)")
    log = log or (lambda s: print(s, file=sys.stderr))
    base = config if isinstance(config, RunConfig) else load_config(config)
    sp = _spec(spec)
    size = _check_size(sp, limit)
    executor = _executor(executor, workers, scheduler)
    cov = coverage() if engine != "python" else None  # which runs the compiled chain covers, found while planning
    walk = iter_plan(base, sp, on_valid=cov.add if cov is not None else None)
    head = list(itertools.islice(walk, 5))  # the probe's candidates
    columns = list(BASE_COLUMNS) + [p.column for p in sp.params] + _metric_columns([pr for pr, e in head if e is None], sp)
    outp = Path(out)
    outp.mkdir(parents=True, exist_ok=True)
    _write_resolved(outp, base.name, size, sp)
    if retry_failed:  # the failed rows of this plan are dropped: it is walked whole first
        head, limit_walk = list(itertools.chain(head, walk)), None
        drop = {pr.run_id for pr, e in head if e is None}
    else:
        limit_walk, drop = limit, set()
    sink = RunsCsv(outp / "runs.csv", columns, drop_failed=drop)
    found = _walk(itertools.chain(head, walk), sink, retry_failed, limit_walk)
    todo = found.todo if limit is None else found.todo[:max(0, limit)]
    skipped = len(found.ids) - found.invalid - len(found.todo)
    if skipped:
        log(f"[pbn] sweep: {skipped} of {len(found.ids) - found.invalid} runs already in {outp / 'runs.csv'}; "
            f"running {len(todo)}" + ("" if found.complete else f" (of a plan of {size})"))
    executed: list[str] = []

    def on_row(row: dict) -> None:
        sink.add(row)
        executed.append(row["run_id"])

    try:
        if engine == "fast":
            check_fast(todo, cov)
        engines = execute(todo, on_row, executor=executor, workers=workers, scheduler=scheduler, quiet=quiet,
                          log=log, engine=engine, batch=batch, cov=cov)
    finally:
        sink.close()
    if todo:
        log(f"[pbn] sweep: {engines.line()}")
    res = _finish(outp, sp, set(found.ids), len(found.ids) if found.complete else size, sink.rows, skipped,
                  executed, figures)
    res.engines = engines
    return res


def _finish(out: Path, sp: SweepSpec, planned_ids: set[str], planned: int, all_rows: list[dict], skipped: int,
            executed: list[str], figures: bool) -> SweepResult:
    """summary.json and the figures of this sweep's rows (runs.csv may hold others' too)."""
    rows = [r for r in all_rows if r["run_id"] in planned_ids]
    summary = summarize(rows, sp, planned=planned)
    write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    figs = write_figures(rows, sp, out) if figures and rows else []
    return SweepResult(out, planned, skipped, executed, summary["runs_ok"], summary["runs_failed"], summary, figs)
