"""Sweep throughput: runs per second (and per core) of `pbn.sweep.sweep`, serial in-process vs an
embedded dask.distributed LocalCluster, on the same N short Case 1 runs (dt = 0.01 s).

End to end through the sweep API (planning, CSV streaming, no figures); the local-cluster time
includes starting and stopping the cluster, which is also measured on its own. Optionally the
wall time of one full 120 s Case 1 run at dt = 0.01 s (--full), the unit of studies/robustness.yaml.

    .venv/bin/python benchmarks/bench_sweep.py                    # 16 runs of 20 s, 2 workers
    .venv/bin/python benchmarks/bench_sweep.py --runs 8 --duration 10 --workers 2 --full

Results are printed and written as JSON to --out (default benchmarks/results/bench_sweep.json).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from pbn.sweep import TIMING_COLUMNS, sweep


def _spec(n: int, duration: float) -> dict:
    return {"fixed": {"sim.dt": 0.01, "sim.duration": duration},
            "grid": {"llc.mode": ["pd", "adaptive"]},
            "random": {"n": max(1, n // 2), "seed": 3, "params": {
                "disturbance.scale": {"dist": "uniform", "low": 0.5, "high": 2.0},
                "sim.tracker_noise_mm": {"dist": "uniform", "low": 0.0, "high": 0.02},
                "sim.seed": {"dist": "randint", "low": 0, "high": 10**6}}}}


def _rows(out: Path) -> dict:
    import csv

    with (out / "runs.csv").open(newline="") as f:
        return {r["run_id"]: {k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--full", action="store_true", help="also time one full 120 s Case 1 run at dt = 0.01 s")
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "bench_sweep.json"))
    args = ap.parse_args(argv)
    cfg = REPO / "config" / "case1.yaml"
    spec = _spec(args.runs, args.duration)
    res: dict = {"runs": 2 * max(1, args.runs // 2), "duration_s": args.duration, "dt_s": 0.01,
                 "workers": args.workers, "cpu_count": os.cpu_count(), "python": platform.python_version(),
                 "machine": platform.machine()}
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        sweep(cfg, spec, Path(tmp) / "serial", executor="serial", quiet=True, figures=False, log=lambda s: None)
        ts = time.perf_counter() - t
        t = time.perf_counter()
        sweep(cfg, spec, Path(tmp) / "local", workers=args.workers, quiet=True, figures=False, log=lambda s: None)
        tl = time.perf_counter() - t
        same = _rows(Path(tmp) / "serial") == _rows(Path(tmp) / "local")
    from dask.distributed import Client, LocalCluster

    t = time.perf_counter()
    with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=logging.WARNING) as cl, Client(cl) as c:
        c.submit(lambda: 1).result()
    t_start = time.perf_counter() - t
    n = res["runs"]
    res.update({
        "serial": {"wall_s": ts, "runs_per_s": n / ts, "runs_per_s_per_core": n / ts},
        "local_cluster": {"wall_s": tl, "runs_per_s": n / tl, "runs_per_s_per_core": n / tl / args.workers,
                          "startup_and_shutdown_s": t_start,
                          "runs_per_s_excluding_startup": n / max(1e-9, tl - t_start)},
        "speedup": ts / tl,
        "speedup_excluding_startup": ts / max(1e-9, tl - t_start),
        "rows_identical": same,
    })
    if args.full:
        from pbn.config import load_config
        from pbn.loop import run
        from pbn.metrics import compute_metrics

        c1 = load_config(cfg).with_overrides(dt=0.01)
        t = time.perf_counter()
        m = compute_metrics(run(c1))
        res["full_case1_run_s"] = {"adaptive": time.perf_counter() - t}
        c2 = c1.with_overrides(llc_mode="pd")
        t = time.perf_counter()
        compute_metrics(run(c2))
        res["full_case1_run_s"]["pd"] = time.perf_counter() - t
        res["full_case1_final_error_mm"] = m["position_error_mm"]["final"]
        per = sum(res["full_case1_run_s"].values()) / 2
        # every run ok (in studies/robustness.yaml ~1/4 fail at once: Kmax below the path's need)
        res["estimate_1000_runs_s"] = 1000 * per / res["speedup_excluding_startup"] + t_start
    print(f"{n} runs of {args.duration:g} s at dt = 0.01 s")
    print(f"  serial:        {ts:7.2f} s  {n / ts:6.2f} runs/s  {n / ts:6.2f} runs/s/core")
    print(f"  local cluster: {tl:7.2f} s  {n / tl:6.2f} runs/s  {n / tl / args.workers:6.2f} runs/s/core "
          f"({args.workers} workers; start+stop {t_start:.2f} s)")
    print(f"  speed-up {ts / tl:.2f}x end to end, {res['speedup_excluding_startup']:.2f}x excluding cluster start; "
          f"rows identical: {same}")
    if args.full:
        fr = res["full_case1_run_s"]
        print(f"  one full Case 1 run (120 s, dt 0.01): adaptive {fr['adaptive']:.2f} s, pd {fr['pd']:.2f} s; "
              f"1,000-run estimate on {args.workers} workers: {res['estimate_1000_runs_s'] / 60:.1f} min")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
