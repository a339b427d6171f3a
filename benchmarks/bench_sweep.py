"""The 1,000-run Case 1 study (studies/robustness.yaml) in its issue-15 form, dt = 0.001 s and
the full 120 s: `pbn sweep`'s default path (batches, the compiled chain where it covers a run)
against the per-run path (--engine python, pbn.loop.run per run), in the same run.

A sample (the plan's first --sample runs, 40 by default: 20 conditions x {pd, adaptive}, the
infeasible Kmax draws included as in the study) goes through both paths on the same executor;
each is timed end to end through the sweep API (planning, cluster start, CSV streaming, no
figures) and extrapolated to the study's size: wall(N) ~ start + (wall(sample) - start) * N /
sample, `start` being the cluster's start and stop measured on its own (for the default path
with the workers importing pbn_fast and loading its kernels). Both paths' rows are
compared (every column but the timings; the position metrics to 1e-9 mm), and the path each run
took is printed.

When the study's config is not covered by the compiled chain (config/case1.yaml enables the
tip-state estimator: until pbn_fast.supports() accepts it, every run takes the Python loop and
the two paths are the same), the same sample is also measured on the covered twin of the study,
`estimator.enabled: false` added to its fixed section (--no-twin skips it); the report says
which is which.

    .venv/bin/python benchmarks/bench_sweep.py                 # 40-run sample, both paths
    .venv/bin/python benchmarks/bench_sweep.py --full          # + the whole study on the default path
    .venv/bin/python benchmarks/bench_sweep.py --layouts 1000  # + local 2 workers x 1 numba thread vs
                                                               #   1 worker x 2 threads vs in-process

--full runs the whole study (each covered variant: the twin, and the study itself once the chain
covers it) through the default path when its estimate is under 10 min, reports the wall time and
checks its rows of the sample's runs against the per-run path's. Results are printed and written
as JSON to --out (default benchmarks/results/bench_sweep.json).

Measured on this 2-core VM (shared with other jobs: load 2-5), config/case1.yaml with the
estimator, covered since pbn_fast's ESKF twin: the 40-run sample 17.7 s (default) vs 234.7 s
(per-run), 13.2x, rows to 4e-13 mm; the whole study 149 s = 2.5 min on the default path (the
per-run path extrapolates to ~97 min). Layouts, 1,000 runs: 2 workers x 1 thread 191 s, 1 worker x
2 threads 187 s, in-process 176 s (within the load's noise; without the estimator, at a lower
load: 86 s, 101 s, 141 s, so the default stays one single-threaded worker per core).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import platform
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

import yaml  # noqa: E402

from pbn.sweep import TIMING_COLUMNS, sweep  # noqa: E402

FULL_LIMIT_S = 600.0  # run the whole study only if the estimate is below this
TOL_MM = 1e-9


def _spec(path: Path, dt: float, duration: float, twin: bool) -> dict:
    spec = yaml.safe_load(path.read_text())
    spec.setdefault("fixed", {}).update({"sim.dt": dt, "sim.duration": duration})
    if twin:
        spec["fixed"]["estimator.enabled"] = False
    return spec


def _size(spec: dict) -> int:
    from pbn.sweep.plan import plan_size
    from pbn.sweep.spec import parse_spec

    return plan_size(parse_spec(spec))


def _rows(out: Path) -> dict[str, dict]:
    with (out / "runs.csv").open(newline="") as f:
        return {r["run_id"]: {k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in csv.DictReader(f)}


def _compare(a: dict, b: dict) -> dict:
    """Rows of the same run ids: identical strings? the largest difference of a position metric (mm)."""
    common = sorted(set(a) & set(b))
    worst = 0.0
    for rid in common:
        for col, va in a[rid].items():
            if col.startswith("position_error_mm.") and va not in ("", "nan") and b[rid].get(col) not in ("", "nan"):
                worst = max(worst, abs(float(va) - float(b[rid][col])))
    return {"runs_compared": len(common), "identical": all(a[r] == b[r] for r in common),
            "max_position_diff_mm": worst, "within_1e-9_mm": worst <= TOL_MM,
            "same_status": all(a[r]["status"] == b[r]["status"] for r in common)}


def _cluster_start(workers: int) -> dict:
    """Seconds to start and stop the local cluster: bare (the per-run path's fixed cost), and with
    every worker importing pbn_fast and loading its kernels (the default path's)."""
    from dask.distributed import Client, LocalCluster

    def load() -> float:
        import pbn_fast

        return pbn_fast.warm_up()

    out = {}
    for key in ("python", "auto"):
        t = time.perf_counter()
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                          silence_logs=logging.WARNING) as cl, Client(cl) as c:
            c.submit(lambda: 1).result()
            if key == "auto":
                c.run(load)
        out[key] = time.perf_counter() - t
    return out


def _timed(config: Path, spec: dict, out: Path, **kw):
    t = time.perf_counter()
    r = sweep(config, spec, out, quiet=True, figures=False, log=lambda s: None, **kw)
    return r, time.perf_counter() - t


def _paths(r) -> dict:
    """run id -> the path it took, as printed."""
    from pbn.engine import reason_text

    names = {"fast": "compiled chain", "redone": "compiled chain, redone in the Python loop",
             "python": "Python loop"}
    return {rid: names[e] + (f" ({reason_text(w)})" if w and e != "fast" else "") for rid, (e, w) in r.engines.by_run.items()}


def _measure(name: str, config: Path, spec: dict, sample: int, workers: int, start_s: dict, tmp: Path) -> dict:
    """The sample through both paths; the extrapolation to the whole study."""
    n_study = _size(spec)
    exe = {"workers": workers} if workers else {"workers": 0}
    fast, t_fast = _timed(config, spec, tmp / f"{name}-auto", limit=sample, **exe)
    slow, t_slow = _timed(config, spec, tmp / f"{name}-python", limit=sample, engine="python", **exe)
    n = len(fast.executed)
    start = start_s if workers else {"auto": 0.0, "python": 0.0}
    est = {k: start[k] + max(0.0, t - start[k]) * n_study / max(1, n) for k, t in (("auto", t_fast), ("python", t_slow))}
    rows_a, rows_p = _rows(tmp / f"{name}-auto"), _rows(tmp / f"{name}-python")
    paths = _paths(fast)
    status = Counter(r["status"] for r in rows_a.values())
    print(f"\n{name}: {n} runs of the plan's {n_study} ({dict(status)}), dt = {spec['fixed']['sim.dt']:g} s, "
          f"{spec['fixed']['sim.duration']:g} s each, {'%d local workers' % workers if workers else 'in-process'}")
    for rid in fast.executed:
        r = rows_a[rid]
        print(f"  {rid}  llc {r.get('llc.mode', '?'):<8} {r['status']:<6}  default path: {paths.get(rid, '?')}")
    cmp_ = _compare(rows_a, rows_p)
    print(f"  default path (--engine auto): {t_fast:7.2f} s  {n / t_fast:6.2f} runs/s   "
          f"[{fast.engines.line()}]")
    print(f"  per-run path (--engine python): {t_slow:5.2f} s  {n / t_slow:6.2f} runs/s")
    print(f"  speed-up {t_slow / t_fast:.2f}x; rows identical: {cmp_['identical']}, largest position difference "
          f"{cmp_['max_position_diff_mm']:.3g} mm ({cmp_['runs_compared']} runs)")
    print(f"  {n_study} runs, extrapolated: default {est['auto'] / 60:.1f} min, per-run {est['python'] / 60:.1f} min")
    return {"runs": n, "study_runs": n_study, "status": dict(status), "workers": workers,
            "auto": {"wall_s": t_fast, "runs_per_s": n / t_fast, "paths": dict(fast.engines.counts),
                     "python_reasons": dict(fast.engines.reasons)},
            "python": {"wall_s": t_slow, "runs_per_s": n / t_slow},
            "speedup": t_slow / t_fast, "rows": cmp_, "estimate_study_s": est,
            "paths_by_run": paths}


def _full(name: str, config: Path, spec: dict, workers: int, estimate: float, tmp: Path) -> dict:
    if estimate > FULL_LIMIT_S:
        print(f"\n{name}: the whole study is estimated at {estimate / 60:.1f} min (> {FULL_LIMIT_S / 60:.0f} min): "
              "not run")
        return {"run": False, "estimate_s": estimate}
    out = tmp / f"{name}-full"
    r, t = _timed(config, spec, out, workers=workers)
    cmp_ = _compare(_rows(out), _rows(tmp / f"{name}-python"))
    print(f"\n{name}: the whole study, {len(r.executed)} runs executed ({r.ok} ok; {r.failed} failed or invalid of "
          f"the plan's {r.planned}), on the default path: "
          f"{t:.1f} s = {t / 60:.2f} min (goal: <= 5 min on 2 cores) [{r.engines.line()}]")
    print(f"  against the per-run path on the sample's {cmp_['runs_compared']} runs: identical {cmp_['identical']}, "
          f"largest position difference {cmp_['max_position_diff_mm']:.3g} mm")
    return {"run": True, "wall_s": t, "runs": len(r.executed), "ok": r.ok, "failed": r.failed,
            "paths": dict(r.engines.counts), "python_reasons": dict(r.engines.reasons), "vs_per_run_sample": cmp_,
            "estimate_s": estimate}


def _layouts(config: Path, spec: dict, sample: int, tmp: Path) -> dict:
    """The default path on `sample` runs: local N workers x 1 numba thread, 1 worker x N threads, in-process."""
    cpus = os.cpu_count() or 1
    res = {}
    print(f"\nlayouts (the default path, {sample} runs):")
    for label, workers in ((f"{cpus} workers x 1 numba thread", cpus), (f"1 worker x {cpus} numba threads", 1),
                           (f"in-process, {cpus} numba threads", 0)):
        r, t = _timed(config, spec, tmp / f"layout-{workers}", limit=sample, workers=workers)
        res[label] = t
        print(f"  {label:<32} {t:7.2f} s  {len(r.executed) / t:6.2f} runs/s")
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=str(REPO / "config" / "case1.yaml"))
    ap.add_argument("--study", default=str(REPO / "studies" / "robustness.yaml"))
    ap.add_argument("--sample", type=int, default=40, help="runs timed through both paths")
    ap.add_argument("--dt", type=float, default=0.001, help="sim.dt [s] (the issue: 0.001; the study file: 0.01)")
    ap.add_argument("--duration", type=float, default=120.0, help="sim.duration [s]")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local workers (0: in-process)")
    ap.add_argument("--full", action="store_true", help="also the whole study on the default path (if < 10 min)")
    ap.add_argument("--layouts", type=int, metavar="N", default=0,
                    help="also the default path's worker/thread layouts on N runs of the (covered) study")
    ap.add_argument("--no-twin", action="store_true", help="not the covered twin (estimator.enabled: false)")
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "bench_sweep.json"))
    args = ap.parse_args(argv)

    import pbn_fast
    from pbn.config import load_config

    config = Path(args.config)
    t = time.perf_counter()
    warm = pbn_fast.warm_up()  # (the workers load the kernels from the cache it leaves)
    print(f"pbn_fast.warm_up(): {warm:.2f} s ({time.perf_counter() - t:.2f} s with the import)")
    study = _spec(Path(args.study), args.dt, args.duration, twin=False)
    covered, why = pbn_fast.supports(load_config(config))
    res: dict = {"study": str(args.study), "config": str(config), "dt_s": args.dt, "duration_s": args.duration,
                 "sample": args.sample, "workers": args.workers, "cpu_count": os.cpu_count(),
                 "python": platform.python_version(), "machine": platform.machine(), "warm_up_s": warm,
                 "study_covered": covered, "study_not_covered_because": why}
    if not covered:
        print(f"the compiled chain does not cover {config.name}: {why}; its runs take the Python loop on both paths")
    start = _cluster_start(args.workers) if args.workers else {"auto": 0.0, "python": 0.0}
    res["cluster_start_stop_s"] = start
    if args.workers:
        print(f"local cluster of {args.workers} workers, start + stop: {start['python']:.2f} s, with the workers "
              f"loading the kernels {start['auto']:.2f} s (the extrapolations' fixed costs)")
    variants = [("study", study)]
    if not covered and not args.no_twin:
        variants.append(("twin", _spec(Path(args.study), args.dt, args.duration, twin=True)))
        print("twin: the same study with estimator.enabled: false (covered), to measure the compiled path")
    with tempfile.TemporaryDirectory() as tmp:
        for name, spec in variants:
            res[name] = _measure(name, config, spec, args.sample, args.workers, start, Path(tmp))
        if args.layouts:
            res["layouts_s"] = _layouts(config, variants[-1][1], args.layouts, Path(tmp))
        if args.full:
            for name, spec in variants:
                est = res[name]["estimate_study_s"]["auto"]
                if name == "study" and not covered and len(variants) > 1:
                    print(f"\nstudy: not covered (every run in the Python loop), estimated {est / 60:.1f} min: "
                          "the whole study is run on its covered twin")
                    continue
                res[name]["full"] = _full(name, config, spec, args.workers, est, Path(tmp))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2, default=str) + "\n")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
