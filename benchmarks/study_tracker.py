"""Steering with a real EM tracker: the closed loop under tracker noise, latency, 40 Hz and 5 DOF,
with and without the tip-state estimator; every noisy run seeded, the worst seed reported.

    .venv/bin/python benchmarks/study_tracker.py [--seeds 10] [--graph] [--quick]

1. The noise table of the estimation issue (config/case2.yaml at its 100 Hz, adaptive LLC): white
   tracker noise on position and orientation, estimator off (the LLC differentiates orientations)
   and on; final error, RMS over t >= 20 s, HLC saturated fraction.
2. config/case1_aurora.yaml and case2_aurora.yaml (40 Hz, 0.05 mm / 0.002 rad, 25 ms, 5-DOF), PD
   and adaptive, seeds 1..N through `pbn simulate`'s loop (and, with --graph, through `pbn run`'s
   lockstep graph): the worst final, the worst RMS, the most bound violations.
3. Three times the Aurora noise (the filter told so): the worst final error and the smallest share
   of NIS inside its 95 % band.
Writes benchmarks/results/study_tracker.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from multiprocessing import Pool
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from pbn.config import load_config  # noqa: E402
from pbn.loop import run  # noqa: E402
from pbn.metrics import compute_metrics  # noqa: E402

NOISE = [(0.0, 0.0), (0.05, 0.0), (0.01, 0.0), (0.02, 0.0005), (0.0, 0.002), (0.05, 0.002)]
GOAL_FINAL, GOAL_RMS = 0.1, 0.3


def configure(name: str, *, seed: int = 1, llc: str | None = None, noise=None, estimator: bool | None = None,
              scale: float = 1.0, duration: float | None = None):
    cfg = load_config(ROOT / "config" / f"{name}.yaml")
    sim, est = cfg.sim, cfg.estimator
    sim = dataclasses.replace(sim, seed=seed, **({"duration": duration} if duration else {}))
    if noise is not None:
        sim = dataclasses.replace(sim, tracker_noise_mm=noise[0], tracker_noise_rad=noise[1])
    if scale != 1.0:
        sim = dataclasses.replace(sim, tracker_noise_mm=sim.tracker_noise_mm * scale,
                                  tracker_noise_rad=sim.tracker_noise_rad * scale)
        est = dataclasses.replace(est, sigma_p_mm=est.sigma_p_mm * scale, sigma_theta_rad=est.sigma_theta_rad * scale)
    if estimator is not None:
        est = dataclasses.replace(est, enabled=estimator)
    cfg = dataclasses.replace(cfg, sim=sim, estimator=est)
    return cfg.with_overrides(llc_mode=llc) if llc else cfg


def summary(m: dict) -> dict:
    e = m["position_error_mm"]
    return {"final": e["final"], "rms": e["rms"], "violations": m["bound_violations"],
            "hlc_saturated": m["hlc_saturated_fraction"], "nis_in_95": (m.get("estimator") or {}).get("nis_in_95")}


def simulate(cfg) -> dict:
    return summary(compute_metrics(run(cfg)))


def graph(cfg) -> dict:
    from pbn.run import run_graph

    with tempfile.TemporaryDirectory() as d:
        return summary(run_graph(cfg, out=Path(d), quiet=True, figures=False).metrics)


def _job(args):
    kind, kw = args
    return kind, kw, (graph if kind == "graph" else simulate)(configure(**kw))


def noise_table(pool, duration) -> list:
    jobs = [("sim", dict(name="case2", noise=n, estimator=e, seed=7, duration=duration)) for n in NOISE
            for e in (False, True)]
    rows = [r for r in pool.imap(_job, jobs)]
    print("\n1. config/case2.yaml, 100 Hz, adaptive LLC, seed 7: white tracker noise (1-sigma)")
    print(f"{'noise mm / rad':>16}  {'estimator':>9}  {'final mm':>9}  {'RMS mm':>8}  {'HLC sat':>7}")
    for _, kw, s in rows:
        n = kw["noise"]
        print(f"{n[0]:>7g} / {n[1]:<6g}  {'on' if kw['estimator'] else 'off':>9}  {s['final']:9.4f}  "
              f"{s['rms']:8.4f}  {s['hlc_saturated']:7.2f}")
    return rows


def aurora(pool, seeds, kinds, duration) -> dict:
    jobs = [(k, dict(name=c, llc=llc, seed=s, duration=duration)) for k in kinds for c in ("case1_aurora", "case2_aurora")
            for llc in ("adaptive", "pd") for s in range(1, seeds + 1)]
    res: dict = {}
    for kind, kw, s in pool.imap(_job, jobs):
        res.setdefault(f"{kind} {kw['name']} {kw['llc']}", []).append({"seed": kw["seed"], **s})
    print(f"\n2. Aurora-like tracker (40 Hz, 0.05 mm / 0.002 rad, 25 ms, 5-DOF), seeds 1..{seeds}: the worst seed")
    print(f"{'run':>36}  {'worst final':>11}  {'worst RMS':>9}  {'violations':>10}  goal final <= {GOAL_FINAL}, RMS <= {GOAL_RMS}")
    for key, rows in res.items():
        wf, wr = max(rows, key=lambda r: r["final"]), max(rows, key=lambda r: r["rms"])
        ok = wf["final"] <= GOAL_FINAL and wr["rms"] <= GOAL_RMS and all(r["violations"] == 0 for r in rows)
        print(f"{key:>36}  {wf['final']:8.4f} (s{wf['seed']})  {wr['rms']:.4f} (s{wr['seed']})  "
              f"{max(r['violations'] for r in rows):>10}  {'ok' if ok else 'MISS'}")
    return res


def triple(pool, seeds, duration) -> list:
    jobs = [("sim", dict(name=c, seed=s, scale=3.0, duration=duration)) for c in ("case1_aurora", "case2_aurora")
            for s in range(1, seeds + 1)]
    rows = list(pool.imap(_job, jobs))
    worst = max(rows, key=lambda r: r[2]["final"])
    least = min(rows, key=lambda r: r[2]["nis_in_95"])
    print(f"\n3. Three times the Aurora noise, seeds 1..{seeds}: worst final {worst[2]['final']:.4f} mm "
          f"({worst[1]['name']} seed {worst[1]['seed']}; goal <= 0.5), smallest NIS share in its 95 % band "
          f"{least[2]['nis_in_95']:.3f} ({least[1]['name']} seed {least[1]['seed']}; goal >= 0.9)")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--graph", action="store_true", help="also through pbn run's lockstep graph (slow)")
    ap.add_argument("--quick", action="store_true", help="30 s insertions, 3 seeds (a smoke run)")
    args = ap.parse_args()
    seeds, duration = (3, 30.0) if args.quick else (args.seeds, None)
    t0 = time.perf_counter()
    with Pool(2) as pool:
        out = {"noise_table": noise_table(pool, duration), "aurora": aurora(pool, seeds, ("sim",), duration),
               "triple_noise": triple(pool, seeds, duration)}
    if args.graph:  # one graph at a time: each is six processes
        with Pool(1) as pool:
            out["aurora_graph"] = aurora(pool, seeds, ("graph",), duration)
    out["wall_s"] = time.perf_counter() - t0
    dest = ROOT / "benchmarks" / "results" / "study_tracker.json"
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(out, indent=1, default=str))
    print(f"\nwrote {dest} ({out['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
