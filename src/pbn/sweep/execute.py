"""Running a sweep's planned runs, one run or a batch of runs per task, and the backends that
run many: "serial" (in-process), "local" (an embedded dask.distributed.LocalCluster of `workers`
processes, one thread each) and "dask" (an existing scheduler). Rows reach `record` as runs (or
batches) finish, in any order.

Engines (`pbn.engine`): "auto" (the default): the runs `pbn_fast.supports()` accepts (found
while the plan is validated: `Coverage`) go in batches, each stepped together by the compiled
chain (`pbn_fast.iter_batch`, numba threads over the needles; on the local and dask executors
each task is a batch), the others run one per task in `run_one` (pbn.loop.run). "python" is the
per-run path: `run_one` for every run, one task per run. Both give the same rows (the compiled
chain is bit-identical to the loop on what it supports; tested on runs.csv). "fast" is "auto"
once every run is checked to be covered (`check_fast`).

A row of a batch carries `_engine` ("fast"; "redone": the kernel left the run early, e.g. a pose
gate rejection, and pbn.loop.run ran it again; "python") and `_why` (the reason for "python" and
"redone"); `execute` counts them (Engines) and drops them before the row is recorded.
"""

from __future__ import annotations

import copy
import math
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from .plan import PlannedRun

EXECUTORS = ("serial", "local", "dask")
BATCH_MAX = 128      # runs per batch at most: a batch's rows arrive together (progress), its configs travel together
BATCHES_PER_SLOT = 8  # aim for this many batches per worker slot (smooth progress, the last batches balanced)


def _count(run_id: str) -> None:
    hook = os.environ.get("PBN_SWEEP_COUNTER")  # test instrumentation: one line per executed run
    if hook:
        with open(hook, "a") as f:
            f.write(run_id + "\n")


def _config(config: dict):
    from ..config import parse_config

    return parse_config(copy.deepcopy(config), name=config.get("name", "run"), base_dir=config.get("base_dir", "."))


def run_one(run_id: str, params: dict, config: dict) -> dict:
    """Execute one run (in a worker): a row with status ok/failed and the flattened metrics."""
    from ..loop import run
    from ..metrics import compute_metrics, flatten

    t0 = time.perf_counter()
    row: dict = {"run_id": run_id, **params}
    try:
        _count(run_id)
        cfg = _config(config)
        row.update(flatten(compute_metrics(run(cfg))))
        row.update(status="ok", error="")
    except Exception as exc:  # noqa: BLE001 - a failed run is a result
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    row["wall_s"] = time.perf_counter() - t0
    return row


# ------------------------------------------------------------------ batches
Job = tuple  # (run_id, params, config): run_one's arguments


def iter_rows(jobs: list[Job], *, threads: int | None = None, engine: str = "auto") -> Iterator[dict]:
    """The rows of a batch of runs, as they finish: the runs pbn_fast covers stepped together on
    `threads` numba threads (default: numba's, all cores), the others in run_one. Rows as
    run_one's (same metrics, same error text), plus `_engine` and `_why`."""
    from ..engine import Redone, fast_module

    fast, why_not = (None, "--engine python") if engine == "python" else fast_module()
    if fast is None:
        for j in jobs:
            yield {**run_one(*j), "_engine": "python", "_why": why_not}
        return
    covered: list[tuple[Job, object, float]] = []
    python: list[tuple[Job, str]] = []
    for j in jobs:
        t0 = time.perf_counter()
        try:
            cfg = _config(j[2])
        except Exception:  # noqa: BLE001 - run_one records it as run_one does
            python.append((j, "the config does not build"))
            continue
        ok, why = fast.supports(cfg)
        if ok:
            covered.append((j, cfg, time.perf_counter() - t0))
        else:
            python.append((j, why))
    yield from _fast_rows(fast, covered, threads, Redone)
    for j, why in python:
        yield {**run_one(*j), "_engine": "python", "_why": why}


def _fast_rows(fast, covered: list, threads: int | None, redone_cls) -> Iterator[dict]:
    from ..metrics import compute_metrics, flatten

    if not covered:
        return
    if threads is not None:
        import numba

        threads = max(1, min(threads, numba.config.NUMBA_NUM_THREADS))
    done: set[int] = set()
    it = fast.iter_batch([cfg for _, cfg, _ in covered], threads=threads)
    try:
        while True:
            with redone_cls() as redone:
                try:
                    i, res = next(it)
                except StopIteration:
                    break
            (run_id, params, _), _, t_parse = covered[i]
            done.add(i)
            _count(run_id)
            t0 = time.perf_counter()
            row: dict = {"run_id": run_id, **params}
            if isinstance(res, Exception):
                row.update(status="failed", error=f"{type(res).__name__}: {res}")
                wall = 0.0
            else:
                row.update(flatten(compute_metrics(res)))
                row.update(status="ok", error="")
                wall = res.wall_time_s
            # the run's share: its config, its kernel time (the chunk's, per needle a thread ran), its metrics
            row["wall_s"] = t_parse + wall + time.perf_counter() - t0
            row["_engine"], row["_why"] = ("redone", "; ".join(redone.notes)) if redone.notes else ("fast", "")
            yield row
    except Exception as exc:  # noqa: BLE001 - a fault of the compiled path: the per-run path is the reference
        why = f"pbn_fast failed ({type(exc).__name__}: {exc})"
        for i, (j, _, _) in enumerate(covered):
            if i not in done:
                yield {**run_one(*j), "_engine": "python", "_why": why}


def run_rows(jobs: list[Job], threads: int | None = 1, engine: str = "auto") -> list[dict]:
    """One task of the local and dask executors: the rows of a batch (iter_rows)."""
    return list(iter_rows(jobs, threads=threads, engine=engine))


def batch_size(n_runs: int, slots: int, limit: int | None = None) -> int:
    """Runs per batch: about BATCHES_PER_SLOT batches per worker slot, at most BATCH_MAX (or `limit`)."""
    size = math.ceil(n_runs / max(1, BATCHES_PER_SLOT * slots))
    return max(1, min(limit or BATCH_MAX, size))


def batches(todo: list[PlannedRun], size: int) -> list[list[Job]]:
    jobs = [(pr.run_id, pr.params, pr.config) for pr in todo]
    return [jobs[i:i + size] for i in range(0, len(jobs), size)]


@dataclass
class Engines:
    """Which path the executed runs took: counts by engine ("fast", "redone", "python"), the
    reasons of the Python runs, and each run's (engine, why)."""

    counts: Counter = field(default_factory=Counter)
    reasons: Counter = field(default_factory=Counter)
    by_run: dict = field(default_factory=dict)  # run id -> (engine, why)

    def add(self, run_id: str, engine: str, why: str) -> None:
        self.by_run[run_id] = (engine, why)
        self.counts[engine] += 1
        if engine == "python" and why:
            self.reasons[why] += 1

    def line(self) -> str:
        """E.g. "40 runs on the compiled chain, 2 in the Python loop (estimator.enabled = True (...): 2)"."""
        from ..engine import reason_text

        c = self.counts
        text = ""
        if c["fast"] + c["redone"]:
            text = f"{c['fast'] + c['redone']} runs on the compiled chain"
            if c["redone"]:
                text += f" ({c['redone']} of them left early by the kernel and redone in the Python loop)"
            text += ", "
        text += f"{c['python']} in the Python loop"
        if self.reasons:
            text += " (" + ", ".join(f"{reason_text(w)}: {n}" for w, n in self.reasons.most_common(3)) + ")"
        return text


@dataclass
class Coverage:
    """Which planned runs pbn_fast covers (from the configs the plan's validation built, so no
    run is parsed twice for it): `add` is pbn.sweep.plan.iter_plan's on_valid."""

    fast: object  # the pbn_fast module
    covered: set = field(default_factory=set)
    why: dict = field(default_factory=dict)  # run id -> why not, for the runs it does not cover

    def add(self, pr: PlannedRun, cfg) -> None:
        ok, why = self.fast.supports(cfg)
        if ok:
            self.covered.add(pr.run_id)
        else:
            self.why[pr.run_id] = why


def coverage() -> Coverage | None:
    """A Coverage to fill while planning, or None if pbn_fast cannot be imported."""
    from ..engine import fast_module

    fast, _ = fast_module()
    return Coverage(fast) if fast is not None else None


def check_fast(todo: list[PlannedRun], cov: Coverage | None) -> None:
    """For engine "fast": ConfigError naming the first run pbn_fast does not cover (before any runs)."""
    from pbn_interfaces_py.errors import ConfigError

    from ..engine import fast_module, reason_text

    for pr in todo:
        if cov is not None and pr.run_id in cov.covered:
            continue
        why = cov.why.get(pr.run_id) if cov is not None else fast_module()[1]
        raise ConfigError("--engine", "fast", f"runs the compiled chain covers; run {pr.run_id} ({pr.params}) is not "
                          f"covered: {reason_text(why or '?')}; --engine auto runs such runs in the Python loop")


def probe_columns(runs: list[PlannedRun]) -> list[str]:
    """Metric columns (flattened metrics.json keys) from a 2-step run of a planned config."""
    from ..config import parse_config
    from ..loop import run
    from ..metrics import compute_metrics, flatten

    for pr in runs[:5]:
        c = copy.deepcopy(pr.config)
        c["sim"]["duration"] = 2 * c["sim"]["dt"]
        try:
            cfg = parse_config(c, name=c.get("name", "run"), base_dir=c.get("base_dir", "."))
            return list(flatten(compute_metrics(run(cfg))))
        except Exception:  # noqa: BLE001
            continue
    return []


def _bar(total: int, quiet: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="sweep", disable=quiet or total == 0, file=sys.stderr,
                mininterval=0.5 if sys.stderr.isatty() else 5.0, smoothing=0.1)


def _serial(todo: list[PlannedRun], record: Callable[[dict], None]) -> None:
    for pr in todo:
        record(run_one(pr.run_id, pr.params, pr.config))


def _serial_batches(todo: list[PlannedRun], single: list[PlannedRun], why: dict, record: Callable[[dict], None],
                    size: int, engine: str) -> None:
    for jobs in batches(todo, size):
        for row in iter_rows(jobs, threads=None, engine=engine):  # in-process: numba's threads, all cores
            record(row)
    for pr in single:
        record({**run_one(pr.run_id, pr.params, pr.config), "_engine": "python", "_why": why.get(pr.run_id, "")})


def _client(executor: str, workers: int | None, scheduler: str | None, n_runs: int, log: Callable[[str], None],
            what: str = ""):
    """(dask client, the cluster it started or None)."""
    import logging

    from dask.distributed import Client, LocalCluster

    if executor == "local":
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.WARNING)
        log(f"[pbn] sweep: local cluster of {n} worker processes, {n_runs} runs{what}")
        return Client(cluster), cluster
    client = Client(scheduler, timeout=30)
    log(f"[pbn] sweep: scheduler {scheduler} ({len(client.scheduler_info().get('workers', {}))} workers), "
        f"{n_runs} runs{what}")
    return client, None


def _failed_row(pr_or_job, exc: BaseException) -> dict:
    run_id, params = (pr_or_job.run_id, pr_or_job.params) if isinstance(pr_or_job, PlannedRun) else pr_or_job[:2]
    return {"run_id": run_id, **params, "status": "failed", "error": f"{type(exc).__name__}: {exc}",
            "wall_s": float("nan")}


def _on_cluster(todo: list[PlannedRun], record: Callable[[dict], None], client, why: dict | None = None) -> None:
    """One task per run (run_one); with `why` (run id -> why not the compiled chain), the rows say so."""
    from dask.distributed import as_completed

    plan_of = {}
    for pr in todo:
        f = client.submit(run_one, pr.run_id, pr.params, pr.config, key=f"pbn-run-{pr.run_id}", pure=False)
        plan_of[f.key] = (pr, f)
    for fut in as_completed([f for _, f in plan_of.values()]):
        pr = plan_of[fut.key][0]
        try:
            row = fut.result()
        except Exception as exc:  # noqa: BLE001 - e.g. a worker died
            row = _failed_row(pr, exc)
        fut.release()
        if why is not None:
            row.update(_engine="python", _why=why.get(pr.run_id, ""))
        record(row)


def _batches_on_cluster(todo: list[PlannedRun], single: list[PlannedRun], why: dict, record: Callable[[dict], None],
                        client, size: int, threads: int, engine: str) -> None:
    """Each task a batch of `todo` (run_rows), then one task per run of `single` (run_one, the
    runs pbn_fast does not cover: the small tasks last, so the workers finish together); a
    batch's rows are recorded when it returns."""
    from dask.distributed import as_completed

    jobs_of = {}
    for jobs in batches(todo, size):
        f = client.submit(run_rows, jobs, threads, engine, key=f"pbn-batch-{jobs[0][0]}-{len(jobs)}", pure=False)
        jobs_of[f.key] = (jobs, f)
    for pr in single:
        f = client.submit(run_one, pr.run_id, pr.params, pr.config, key=f"pbn-run-{pr.run_id}", pure=False)
        jobs_of[f.key] = ([(pr.run_id, pr.params, pr.config)], f)
    for fut in as_completed([f for _, f in jobs_of.values()]):
        jobs = jobs_of[fut.key][0]
        try:
            rows = fut.result()
        except Exception as exc:  # noqa: BLE001 - e.g. a worker died: the task's runs are failed rows
            rows = [{**_failed_row(j, exc), "_engine": "python", "_why": "the task's worker failed"} for j in jobs]
        fut.release()
        if isinstance(rows, dict):  # a run_one task
            rows = [{**rows, "_engine": "python", "_why": why.get(rows["run_id"], "")}]
        for row in rows:
            record(row)


def _slots(executor: str, workers: int | None, client=None) -> int:
    if executor == "serial":
        return 1
    if executor == "local":
        return workers or os.cpu_count() or 1
    info = client.scheduler_info().get("workers", {}) if client is not None else {}
    return max(1, sum(int(w.get("nthreads", 1)) for w in info.values()))


def execute(todo: list[PlannedRun], on_row: Callable[[dict], None], *, executor: str, workers: int | None,
            scheduler: str | None, quiet: bool, log: Callable[[str], None], engine: str = "auto",
            batch: int | None = None, cov: Coverage | None = None) -> Engines:
    """Run `todo` on `executor`, passing each finished row to `on_row` (with a progress bar per
    run). engine "python": one run per task (run_one); "auto"/"fast": the runs `cov` says pbn_fast
    covers in batches of `batch` runs (default: batch_size()), the others one per task (run_one);
    without `cov` every run goes in a batch (each batch sorts its runs). Returns which path the
    runs took."""
    engines = Engines()
    if not todo:
        return engines
    bar = _bar(len(todo), quiet)
    done = {"runs": 0, "failed": 0}
    per_run = engine == "python"

    def record(row: dict) -> None:
        engines.add(row["run_id"], row.pop("_engine", "python"), row.pop("_why", "--engine python" if per_run else ""))
        on_row(row)
        done["runs"] += 1
        done["failed"] += row["status"] != "ok"
        bar.set_postfix_str(f"done {done['runs']}, failed {done['failed']}", refresh=False)
        bar.update(1)

    if per_run or cov is None:
        batched, single, why = ([] if per_run else todo), (todo if per_run else []), {}
    else:
        batched = [pr for pr in todo if pr.run_id in cov.covered]
        single, why = [pr for pr in todo if pr.run_id not in cov.covered], cov.why
    what = (f"{len(batched)} in batches of up to {{size}} run{{s}} on the compiled chain ({{how}}), "
            f"{len(single)} one by one in the Python loop")
    try:
        if executor == "serial":
            if per_run:
                _serial(todo, record)
            else:
                size = batch or batch_size(len(batched), 1)
                log("[pbn] sweep: in-process, " + what.format(size=size, s="s" * (size > 1), how="numba threads on "
                                                              "all cores"))
                _serial_batches(batched, single, why, record, size, engine)
            return engines
        client, cluster = _client(executor, workers, scheduler, len(todo), log,
                                  ", one run per task (--engine python)" if per_run else "")
        try:
            if per_run:
                _on_cluster(todo, record, client)
            elif not batched:  # nothing for the compiled chain: the per-run tasks
                log("[pbn] sweep: " + what.format(size=0, s="s", how="-"))
                _on_cluster(single, record, client, why)
            else:
                slots = _slots(executor, workers, client)
                size = batch or batch_size(len(batched), slots)
                # a local worker's share of the cores as numba threads (one each when workers >= cores:
                # measured faster than one worker on all of them, benchmarks/bench_sweep.py --layouts);
                # on a cluster, one per dask thread
                threads = max(1, (os.cpu_count() or 1) // slots) if executor == "local" else 1
                log("[pbn] sweep: " + what.format(size=size, s="s" * (size > 1), how=f"{threads} numba thread"
                                                  f"{'s' * (threads > 1)} per task"))
                _batches_on_cluster(batched, single, why, record, client, size, threads, engine)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    finally:
        bar.close()
    return engines
