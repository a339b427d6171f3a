"""pbn's simulation paths against the compiled floor of the same step, every figure a ratio to a
floor measured in the same run (issue 15).

The step: Case 1 (config/case1.yaml) with the controllers at 1 kHz (sim.tracker_rate 0: one
control step per plant step), the tip-state estimator off, the closed-form allocator: RK4 plant
(eqs. 1, 10, 16) + HLC (eqs. 3-5) + adaptive LLC (eqs. 10-12) + allocator (eqs. 8-9). The rows
"estimator on" run the same step with Case 1's tip-state filter (6-DOF ESKF, every control step)
as well: work the floor does not do.

* floor: a minimal numba loop of that step and nothing else (no tracker model, pose gate,
  message round trips or log; the LLC reads the realised v off the plant), written with
  pbn_fast's own kernels so that it computes the same equations; one needle, and a batch of
  --needles needles in a prange on --threads threads.
* pbn.loop.run: the Python loop (the nodes' steppers through pbn.chain).
* pbn_fast.run: one run through the kernel, the kernel's time (result.wall_time_s) and the
  whole call (pack, path table, RunResult; the path given, as a study passes it).
* pbn_fast.iter_batch: --needles runs of --batch-duration s with a study's spread (disturbance
  scale, Kmin/Kmax, initial error, seed) on --threads threads, each run's log dropped once read
  as a study reduces each run to its metrics; with a perfect tracker (the floor's step) and with
  tracker noise of 0-20 um (the tracker model's draws and rotations: work the floor does not do).
  Each batch is beside the floor's batch of the same needles and steps, in wall time and in
  CPU time (the process's, all threads): on a machine other jobs load, the CPU time is what
  the work cost, the wall time also counts the cores taken away.
* compile: the first call's cost in a fresh process, with an empty numba cache (cold) and with
  the cache it left (warm).

    .venv/bin/python benchmarks/bench_fast.py            # ~2 min (with the cold compile)
    .venv/bin/python benchmarks/bench_fast.py --quick    # shorter runs, no compile timing

Writes benchmarks/results/bench_fast.json (git-ignored) and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

import pbn_fast
from pbn import loop
from pbn.config import build_path, load_config
from pbn_fast import kernels as K
from pbn_fast import layout as L
from pbn_fast.pack import pack

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "bench_fast.json"
GOAL_BATCH = 0.5   # batch throughput >= 0.5 x the floor's
GOAL_SINGLE = 3.0  # a single run <= 3 x the floor per step


# ======================================================================= the floor
@njit(cache=True)
def floor_one(sp, hp, lp, ap, pp, P, R, Kt, terms, mu, n_steps):
    """n_steps of plant + HLC + adaptive LLC + closed-form allocator at one control step per plant
    step; the final state (x, S)."""
    dt, v1, off, kmax = sp[L.S_DT], sp[L.V_V1], sp[L.V_OFF], sp[L.V_KMAX]
    B = sp[L.B0:L.B0 + 8]
    x = (sp[L.S_X0], sp[L.S_X0 + 1], sp[L.S_X0 + 2], sp[L.S_X0 + 3], sp[L.S_X0 + 4], sp[L.S_X0 + 5])
    S = (sp[L.S_S0], sp[L.S_S0 + 1], sp[L.S_S0 + 2], sp[L.S_S0 + 3])
    m = mu.shape[0]
    a, G, st = np.zeros((2, m)), np.zeros((2, m)), np.zeros(L.LLC_ST_LEN)
    s, lim = 0.0, False
    for k in range(n_steps):
        t = k * dt
        Rn = K.rotation(x[3], x[4], x[5])
        vy_ref, vz_ref, _, s, _ = K.hlc_step(hp, v1, kmax, pp, P, R, Kt, s, (x[0], x[1], x[2]), Rn, dt)
        dy, dz = K.project(S, B, off)
        fy, fz = K.disturbance(terms, t)
        g = K.gain_of_offset(sp[L.V_KMIN], kmax, dy, dz)
        vy, vz = (g + fy) * dy * v1, (g + fz) * dz * v1
        cdy, cdz = K.llc_step(lp, st, a, G, mu, vy_ref, vz_ref, vy, vz, dy, dz, lim, dt, v1)
        S, lim = K.closed_form(ap, cdy * off, cdz * off, S, dt)
        x = K.plant_step_f0(v1, sp[L.V_KMIN], kmax, terms, t, x, dy, dz, dt, fy, fz)
    return x[0] + S[0]


@njit(cache=True, parallel=True)
def floor_many(sp, hp, lp, ap, pp, P, R, Kt, terms, mu, n_steps):
    """floor_one for each row of sp (the needles), in a prange."""
    out = np.empty(sp.shape[0])
    for i in prange(sp.shape[0]):
        out[i] = floor_one(sp[i], hp, lp, ap, pp, P, R, Kt, terms, mu, n_steps)
    return out


# ======================================================================= configs
def step_config(duration: float, estimator: bool = False):
    cfg = load_config(ROOT / "config" / "case1.yaml")
    return replace(cfg, estimator=replace(cfg.estimator, enabled=estimator),
                   sim=replace(cfg.sim, tracker_rate=0.0, duration=duration),
                   allocator=replace(cfg.allocator, backend="closed_form"))


def study(cfg, n: int, seed: int = 20261214, noise: bool = True):
    """n needles with the spread of studies/robustness.yaml (the estimator as in cfg); noise=False:
    a perfect tracker (the floor's step exactly, without the estimator)."""
    rng, out = random.Random(seed), []
    for _ in range(n):
        e = rng.uniform(0.0, 2.0)
        out.append(replace(
            cfg, needle=replace(cfg.needle, kmin=cfg.needle.kmin * rng.uniform(0.9, 1.1),
                                kmax=cfg.needle.kmax * rng.uniform(0.96, 1.1)),
            disturbance=replace(cfg.disturbance, scale=rng.uniform(0.5, 2.0)),
            sim=replace(cfg.sim, initial_error=tuple(v * e for v in cfg.sim.initial_error),
                        tracker_noise_mm=rng.uniform(0.0, 0.02) * noise, seed=rng.randrange(10**6))))
    return out


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def timed_cpu(fn) -> tuple[float, float]:
    """(wall s, this process's CPU s over all its threads): on a machine other jobs load, the CPU
    time is what the work itself cost (the wall time also counts the cores taken away)."""
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


# ======================================================================= measurements
# The floor and pbn's path alternate, `repeat` times, and each figure is the best of its repeats:
# on a shared machine other load only ever adds time, so the minima are the comparable ones.
def bench_single(cfg, path, repeat: int, est_cfg=None) -> dict:
    """The floor and pbn_fast.run on one needle, alternating; us per step (est_cfg: the same run
    with the tip-state estimator, beside them)."""
    pk = pack(cfg, path)
    args = (pk.hp, pk.lp, pk.ap, pk.pp, pk.P, pk.R, pk.K, pk.terms, pk.mu)
    n = cfg.sim.steps
    floor_one(pk.sp, *args, 10)
    pbn_fast.run(replace(cfg, sim=replace(cfg.sim, duration=0.1)), path=path)
    floor, kernel, whole, est_kernel, est_whole = [], [], [], [], []
    for _ in range(repeat):
        floor.append(timed(lambda: floor_one(pk.sp, *args, n)))
        t0 = time.perf_counter()
        r = pbn_fast.run(cfg, path=path)
        whole.append(time.perf_counter() - t0)
        kernel.append(r.wall_time_s)
        if est_cfg is not None:
            t0 = time.perf_counter()
            r = pbn_fast.run(est_cfg, path=path)
            est_whole.append(time.perf_counter() - t0)
            est_kernel.append(r.wall_time_s)
    out = {"floor_us_per_step": min(floor) / n * 1e6, "kernel_us_per_step": min(kernel) / n * 1e6,
           "call_us_per_step": min(whole) / n * 1e6}
    if est_cfg is not None:
        out.update(est_kernel_us_per_step=min(est_kernel) / n * 1e6, est_call_us_per_step=min(est_whole) / n * 1e6)
    return out


def bench_python(cfg, path, repeat: int) -> dict:
    wall = min(loop.run(cfg, path=path).wall_time_s for _ in range(repeat))
    return {"us_per_step": wall / cfg.sim.steps * 1e6}


def bench_batch(cfg, path, needles: int, threads: int, repeat: int, noise: bool) -> dict:
    """The floor's batch and pbn_fast.iter_batch on `needles` study runs, alternating; us per
    needle-step. iter_batch's time is all of it: supports(), packing, the kernel, the RunResults
    (each run's log dropped once read, as a study keeps only its metrics)."""
    cfgs = study(cfg, needles, noise=noise)
    pk = pack(cfg, path)
    args = (pk.hp, pk.lp, pk.ap, pk.pp, pk.P, pk.R, pk.K, pk.terms, pk.mu)
    sps = np.stack([pack(c, path).sp for c in cfgs])
    numba.set_num_threads(threads)
    floor_many(sps[:threads], *args, 10)
    list(pbn_fast.iter_batch(cfgs[:threads], threads=threads))  # compiled
    steps = sum(c.sim.steps for c in cfgs)
    floor, fast, floor_cpu, fast_cpu, failed = [], [], [], [], 0
    for _ in range(repeat):
        w, c = timed_cpu(lambda: floor_many(sps, *args, cfg.sim.steps))
        floor.append(w)
        floor_cpu.append(c)
        box = []
        w, c = timed_cpu(lambda: box.append(sum(isinstance(res, Exception)
                                                for _, res in pbn_fast.iter_batch(cfgs, threads=threads))))
        failed = box[0]
        fast.append(w)
        fast_cpu.append(c)
    # each repeat's pair ran back to back: their ratio is the least exposed to the load changing
    ratios = sorted(f / fl for f, fl in zip(fast, floor))
    cpu_ratios = sorted(f / fl for f, fl in zip(fast_cpu, floor_cpu))
    return {"floor_us_per_needle_step": min(floor) / steps * 1e6, "us_per_needle_step": min(fast) / steps * 1e6,
            "needle_steps_per_s": steps / min(fast), "floor_needle_steps_per_s": steps / min(floor),
            "ratio_median": ratios[len(ratios) // 2], "ratio_pairs": ratios,
            "floor_cpu_us_per_needle_step": min(floor_cpu) / steps * 1e6,
            "cpu_us_per_needle_step": min(fast_cpu) / steps * 1e6,
            "cpu_ratio_median": cpu_ratios[len(cpu_ratios) // 2], "cpu_ratio_pairs": cpu_ratios,
            "runs": needles, "failed": failed, "wall_s": min(fast)}


COMPILE = """
import time; t0 = time.perf_counter()
import pbn_fast
from dataclasses import replace
from pbn.config import load_config
t1 = time.perf_counter()
cfg = load_config({cfg!r}); cfg = replace(cfg, estimator=replace(cfg.estimator, enabled=False), sim=replace(cfg.sim, duration=0.5))
t2 = time.perf_counter(); pbn_fast.run(cfg); t3 = time.perf_counter(); pbn_fast.run_batch([cfg, cfg]); t4 = time.perf_counter()
print(t1 - t0, t3 - t2, t4 - t3)
"""


def bench_compile() -> dict:
    """First calls in fresh processes: an empty numba cache, then the one it left."""
    out = {}
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "NUMBA_CACHE_DIR": d}
        for label in ("cold", "warm"):
            p = subprocess.run([sys.executable, "-c", COMPILE.format(cfg=str(ROOT / "config" / "case1.yaml"))],
                               env=env, capture_output=True, text=True, check=True)
            imp, first_run, first_batch = map(float, p.stdout.split())
            out[label] = {"import_s": imp, "first_run_s": first_run, "first_batch_s": first_batch}
    return out


# ======================================================================= report
def table(r: dict) -> str:
    one, many, noisy = r["single"], r["batch"], r["batch_noise"]
    f1, fb = one["floor_us_per_step"], many["floor_us_per_needle_step"]
    rows = [
        ("floor, one needle", f1, 1.0, ""),
        ("pbn.loop.run (Python)", r["python"]["us_per_step"], r["python"]["us_per_step"] / f1, ""),
        ("pbn_fast.run, kernel", one["kernel_us_per_step"], one["kernel_us_per_step"] / f1, f"goal <= {GOAL_SINGLE:g}"),
        ("pbn_fast.run, whole call", one["call_us_per_step"], one["call_us_per_step"] / f1, f"goal <= {GOAL_SINGLE:g}"),
        ("pbn.loop.run (Python), estimator on", r["python_est"]["us_per_step"],
         r["python_est"]["us_per_step"] / f1, "(the floor has no estimator)"),
        ("pbn_fast.run, kernel, estimator on", one["est_kernel_us_per_step"], one["est_kernel_us_per_step"] / f1, ""),
        ("pbn_fast.run, whole call, estimator on", one["est_call_us_per_step"], one["est_call_us_per_step"] / f1, ""),
        (f"floor, {r['needles']} needles on {r['threads']} threads", fb, 1.0, "per needle-step"),
        (f"pbn_fast.iter_batch, {r['needles']} runs, perfect tracker", many["us_per_needle_step"],
         many["us_per_needle_step"] / fb, f"per needle-step; goal <= {1 / GOAL_BATCH:g} (throughput >= {GOAL_BATCH:g}x)"),
        (f"pbn_fast.iter_batch, {r['needles']} runs, tracker noise 0-20 um", noisy["us_per_needle_step"],
         noisy["us_per_needle_step"] / noisy["floor_us_per_needle_step"], "(the tracker model's draws: work the floor lacks)"),
        (f"pbn_fast.iter_batch, {r['needles']} runs, noise, estimator on", r["batch_est"]["us_per_needle_step"],
         r["batch_est"]["us_per_needle_step"] / r["batch_est"]["floor_us_per_needle_step"],
         "(the tip-state filter too)"),
    ]
    w = max(len(a) for a, *_ in rows)
    lines = [f"{'path':<{w}}  {'us/step':>9}  {'x floor':>8}", "-" * (w + 21)]
    lines += [f"{a:<{w}}  {b:9.3f}  {c:8.2f}  {d}" for a, b, c, d in rows]
    for label, b in (("perfect tracker", many), ("tracker noise", noisy), ("noise, estimator on", r["batch_est"])):
        lines.append(f"batch throughput, {label}: {b['needle_steps_per_s']:.3g} needle-steps/s = "
                     f"{b['needle_steps_per_s'] / b['floor_needle_steps_per_s']:.2f} x the floor's best "
                     f"({b['floor_needle_steps_per_s']:.3g}); {1 / b['ratio_median']:.2f} x the floor run just "
                     f"before it (median of {len(b['ratio_pairs'])}); {b['failed']} runs failed")
        if "cpu_ratio_median" in b:
            lines.append(f"  in CPU time (all threads; what the load on the machine does not change): "
                         f"{b['cpu_us_per_needle_step']:.3f} against the floor's {b['floor_cpu_us_per_needle_step']:.3f} "
                         f"us per needle-step = {1 / b['cpu_ratio_median']:.2f} x its throughput (median of pairs)")
    for k, v in r.get("compile", {}).items():
        lines.append(f"compile {k}: import {v['import_s']:.2f} s, first run {v['first_run_s']:.2f} s, "
                     f"first batch {v['first_batch_s']:.2f} s")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs, no compile timing")
    ap.add_argument("--needles", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--batch-duration", type=float, default=None, help="s per batch run (default 10, --quick 1)")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    q = a.quick
    cfg = step_config(20.0 if q else 120.0)
    path = build_path(cfg)
    bd = a.batch_duration or (1.0 if q else 10.0)
    batch_cfg = replace(cfg, sim=replace(cfg.sim, duration=bd))
    r = {"needles": a.needles, "threads": a.threads, "step": "case1, 1 kHz control, estimator off, closed_form",
         "machine": {"python": platform.python_version(), "numba": numba.__version__, "cpus": os.cpu_count(),
                     "processor": platform.processor() or platform.machine()}}
    est_cfg = step_config(cfg.sim.duration, estimator=True)
    r["single"] = bench_single(cfg, path, 3 if q else 7, est_cfg)
    r["python"] = bench_python(replace(cfg, sim=replace(cfg.sim, duration=2.0 if q else 5.0)), path, 1 if q else 3)
    r["python_est"] = bench_python(replace(est_cfg, sim=replace(est_cfg.sim, duration=2.0 if q else 5.0)), path,
                                   1 if q else 3)
    r["batch"] = bench_batch(batch_cfg, path, a.needles, a.threads, 2 if q else 3, noise=False)
    r["batch_noise"] = bench_batch(batch_cfg, path, a.needles, a.threads, 2 if q else 3, noise=True)
    r["batch_est"] = bench_batch(replace(batch_cfg, estimator=est_cfg.estimator), path, a.needles, a.threads,
                                 2 if q else 3, noise=True)
    if not q:
        r["compile"] = bench_compile()
    print(table(r))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(r, indent=2))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
