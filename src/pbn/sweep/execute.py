"""Running a sweep's planned runs: one run (`run_one`, in a worker: pbn.loop.run ->
compute_metrics, a failed run is a row with its error) and the backends that run many:
"serial" (in-process), "local" (an embedded dask.distributed.LocalCluster of `workers`
processes, one thread each) and "dask" (an existing scheduler). Rows reach `record` as runs
finish, in any order."""

from __future__ import annotations

import copy
import os
import sys
import time
from collections.abc import Callable

from .plan import PlannedRun

EXECUTORS = ("serial", "local", "dask")


def run_one(run_id: str, params: dict, config: dict) -> dict:
    """Execute one run (in a worker): a row with status ok/failed and the flattened metrics."""
    from ..config import parse_config
    from ..loop import run
    from ..metrics import compute_metrics, flatten

    t0 = time.perf_counter()
    row: dict = {"run_id": run_id, **params}
    try:
        hook = os.environ.get("PBN_SWEEP_COUNTER")  # test instrumentation: one line per executed run
        if hook:
            with open(hook, "a") as f:
                f.write(run_id + "\n")
        cfg = parse_config(copy.deepcopy(config), name=config.get("name", "run"), base_dir=config.get("base_dir", "."))
        row.update(flatten(compute_metrics(run(cfg))))
        row.update(status="ok", error="")
    except Exception as exc:  # noqa: BLE001 - a failed run is a result
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    row["wall_s"] = time.perf_counter() - t0
    return row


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


def _client(executor: str, workers: int | None, scheduler: str | None, n_runs: int, log: Callable[[str], None]):
    """(dask client, the cluster it started or None)."""
    import logging

    from dask.distributed import Client, LocalCluster

    if executor == "local":
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.WARNING)
        log(f"[pbn] sweep: local cluster of {n} worker processes, {n_runs} runs")
        return Client(cluster), cluster
    client = Client(scheduler, timeout=30)
    log(f"[pbn] sweep: scheduler {scheduler} ({len(client.scheduler_info().get('workers', {}))} workers), "
        f"{n_runs} runs")
    return client, None


def _on_cluster(todo: list[PlannedRun], record: Callable[[dict], None], client) -> None:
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
            row = {"run_id": pr.run_id, **pr.params, "status": "failed",
                   "error": f"{type(exc).__name__}: {exc}", "wall_s": float("nan")}
        fut.release()
        record(row)


def execute(todo: list[PlannedRun], on_row: Callable[[dict], None], *, executor: str, workers: int | None,
            scheduler: str | None, quiet: bool, log: Callable[[str], None]) -> None:
    """Run `todo` on `executor`, passing each finished row to `on_row` (with a progress bar)."""
    if not todo:
        return
    bar = _bar(len(todo), quiet)
    done = {"runs": 0, "failed": 0}

    def record(row: dict) -> None:
        on_row(row)
        done["runs"] += 1
        done["failed"] += row["status"] != "ok"
        bar.set_postfix_str(f"done {done['runs']}, failed {done['failed']}", refresh=False)
        bar.update(1)

    try:
        if executor == "serial":
            _serial(todo, record)
            return
        client, cluster = _client(executor, workers, scheduler, len(todo), log)
        try:
            _on_cluster(todo, record, client)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    finally:
        bar.close()
