"""Issue 14's checks of a gain set, the shipped gains beside a tune's candidate, on the SAME runs:

1. nominal: config/caseN.yaml as shipped (dt = 0.001 s, perfect 100 Hz tracker): final, RMS
   (t >= 20 s), bound violations;
2. Aurora-like: the config at dt = 0.01 s with the controllers at 40 Hz and 0.05 mm / 0.002 rad of
   white tracker noise (estimator on, 6-DOF: what pbn_fast runs), seeds 1, 2, 3, 7: the worst final,
   the worst RMS, the most violations;
3. margin: every gain of the margin check (the tune spec's margin.gains: hlc c1, c2, ka, kb, kc, d1,
   d2, llc kp, kd) alone x0.8 and x1.2 on the nominal run: the worst RMS / nominal RMS;
4. robustness (Case 1 only): studies/robustness.yaml's 500 samples with the adaptive LLC (PD
   succeeds on the same samples, docs/tuning.md §5) at dt = 0.01 s: the success rate (final < 0.1
   mm) over the feasible samples (pbn.feasibility), the invalid ones (true Kmin > Kmax) left out.

    .venv/bin/python benchmarks/study_tune_margin.py [--candidate studies/tune_margin_result.yaml]
        [--screen runs/tune_margin_case1/trials.csv --top 10] [--no-robustness] [--jobs 2]

The candidate's gains are `studies/tune_margin_result.yaml` (case -> gains, from `pbn tune`'s
best.yaml), `--screen` ranks a tune's best trials by checks 1-3. The runs are (config, overrides)
pairs, so tools/gen_tuning_docs.py (table tuning.candidate) submits the same ones to its pool;
here they run on pbn_fast's batch (pbn.loop.run where it does not cover a config).
Targets (issue 14): Case 1 final <= 0.01 mm and RMS <= 0.15 mm, Case 2 <= 0.015 / <= 0.15 mm, 0
violations; margin ratio <= 1.3; robustness >= 90 % of the feasible samples.
"""

from __future__ import annotations

import argparse
import copy
import csv
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

CASES = ("case1", "case2")
SEEDS = (1, 2, 3, 7)
AURORA = {"dt": 0.01, "tracker_rate": 40.0, "tracker_noise_mm": 0.05, "tracker_noise_rad": 0.002}
FACTORS = (0.8, 1.2)
ROBUSTNESS = ROOT / "studies" / "robustness.yaml"
RESULT = ROOT / "studies" / "tune_margin_result.yaml"
TARGETS = {"case1": {"final": 0.01, "rms": 0.15}, "case2": {"final": 0.015, "rms": 0.15},
           "margin": 1.3, "robustness": 0.9}


# Hand-picked gain sets beside the tunes' candidates (factors on `previous`, both cases): probes of the
# trade-off the tunes found, run through the same checks (tools/gen_tuning_docs.py, tuning.candidate).
PROBES = {"kb, kc x1.3": {"hlc.kb": 1.3, "hlc.kc": 1.3}}  # a slower angle loop: the large initial errors (§5)


def probe_gains(previous: dict, factors: dict) -> dict:
    """{case: gains} of a probe: `previous` with each gain in `factors` multiplied."""
    return {c: {k: v * factors.get(k, 1.0) for k, v in g.items()} for c, g in previous.items()}


# Keys of a gain set the margin tunes did not search (they came later): recorded with `previous` so that a
# set is run on the config it was tuned on. The approach bound is also a gain of the margin check.
UNTUNED = ("hlc.approach_limit", "estimator.q_f")


def margin_gains(case: str) -> tuple[str, ...]:
    """The margin check's gains: the tune spec's margin.gains (one list for the tune and the check) and the
    approach bound (docs/derivation.md; a bound of 0, none, is left out: x0.8 of nothing is nothing)."""
    from pbn.tune.spec import load_spec

    return (*load_spec(ROOT / "studies" / f"tune_margin_{case}.yaml").margin.gains, "hlc.approach_limit")


def nested(dotted: dict) -> dict:
    """{"hlc.c1": 1.2} -> {"hlc": {"c1": 1.2}}."""
    out: dict = {}
    for k, v in dotted.items():
        d = out
        *head, last = k.split(".")
        for h in head:
            d = d.setdefault(h, {})
        d[last] = v
    return out


def merge(a: dict, b: dict) -> dict:
    out = copy.deepcopy(a)
    for k, v in b.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def base_gains(case: str) -> dict:
    """The shipped config's values of the margin gains (dotted keys)."""
    from pbn.config import load_config

    cfg = load_config(ROOT / "config" / f"{case}.yaml")
    return {k: getattr(getattr(cfg, k.split(".")[0]), k.split(".")[1]) for k in margin_gains(case)}


# ------------------------------------------------------------------ the checks' runs: (config, overrides)
def check_runs(case: str, gains: dict) -> dict[str, list[tuple[str, dict]]]:
    """{"nominal": [..], "aurora": [one per seed], "margin": [(label, ...) per change]}: each run a
    (config name, nested overrides) with `gains` (dotted; {} = as shipped) applied."""
    g = nested(gains)
    values = {**base_gains(case), **gains}
    margin = []
    for k in margin_gains(case):
        if not values[k]:
            continue
        for f in FACTORS:
            margin.append((f"{k} x{f:g}", (case, merge(g, nested({k: round(values[k] * f, 12)})))))
    return {"nominal": [("nominal", (case, g))],
            "aurora": [(f"seed {s}", (case, merge(g, {"sim": {**AURORA, "seed": s}}))) for s in SEEDS],
            "margin": margin}


def robustness_runs(gains: dict, mode: str = "adaptive") -> list[tuple[str, dict] | None]:
    """studies/robustness.yaml's samples of one LLC mode on config/case1.yaml with `gains`: (config,
    the run's whole config as overrides), None for a sample the config validation refuses."""
    from pbn.config import parse_config, resolve_extends
    from pbn.sweep.plan import iter_plan
    from pbn.sweep.spec import load_spec

    path = ROOT / "config" / "case1.yaml"
    base = parse_config(merge(resolve_extends(path), nested(gains)), name="case1", base_dir=str(path.parent))
    sp = load_spec(ROBUSTNESS)
    out = []
    for pr, err in iter_plan(base, sp):
        if pr.config["llc"]["mode"] != mode:
            continue
        out.append(None if err else ("case1", {k: v for k, v in pr.config.items() if k not in ("name", "base_dir")}))
    return out


# ------------------------------------------------------------------ the summaries
def pos(m: dict, k: str) -> float:
    return m["position_error_mm"][k]


def summarise(case: str, got: dict[str, list[dict]]) -> dict:
    """The check's numbers from the metrics of check_runs' runs (same keys, same order)."""
    nom = got["nominal"][0]
    au = got["aurora"]
    rms0 = pos(nom, "rms")
    changes = [(pos(m, "rms") / rms0 if "refused" not in m else math.inf, m) for m in got["margin"]]
    i = max(range(len(changes)), key=lambda j: changes[j][0])
    return {"final": pos(nom, "final"), "rms": rms0, "violations": nom["bound_violations"],
            "aurora_final": max(pos(m, "final") for m in au), "aurora_rms": max(pos(m, "rms") for m in au),
            "aurora_violations": max(m["bound_violations"] for m in au),
            "margin_worst_ratio": changes[i][0], "margin_worst_index": i,
            "margin_within": sum(r <= TARGETS["margin"] for r, _ in changes), "margin_changes": len(changes),
            "margin_violations": sum(m.get("bound_violations", 0) > 0 for _, m in changes)}


def robustness_summary(ms: list[dict | None], success_below: float = 0.1) -> dict:
    valid = [m for m in ms if m is not None and "refused" not in m]
    feas = [m for m in valid if (m.get("feasibility") or {}).get("feasible", True)]
    succ = sum(pos(m, "final") < success_below for m in feas)
    from pbn.feasibility import beyond_reach

    reach = [m for m in feas if not beyond_reach((m.get("feasibility") or {}).get("shortfall_mm"), success_below)]
    succ_reach = sum(pos(m, "final") < success_below for m in reach)
    return {"samples": len(ms), "invalid": len(ms) - len(valid), "feasible": len(feas), "success_of_feasible": succ,
            "rate_of_feasible": succ / len(feas) if feas else float("nan"),
            "within_reach": len(reach), "success_within_reach": succ_reach,
            "rate_within_reach": succ_reach / len(reach) if reach else float("nan"),
            "success_all": sum(pos(m, "final") < success_below for m in valid)}


NEAR = 0.10  # the ship rule's tolerance on a check the candidate has no met target for


def targets_met(r: dict) -> dict[str, bool]:
    """Issue 14's targets (TARGETS) for one gain set's checks: {name: met}."""
    T = TARGETS
    out = {}
    for c in CASES:
        out[f"{c}.final"] = r[c]["final"] <= T[c]["final"]
        out[f"{c}.rms"] = r[c]["rms"] <= T[c]["rms"]
        out[f"{c}.violations"] = r[c]["violations"] == 0 and r[c]["aurora_violations"] == 0 \
            and r[c]["margin_violations"] == 0
        out[f"{c}.margin"] = r[c]["margin_worst_ratio"] <= T["margin"]
    if "robustness" in r:
        out["robustness"] = r["robustness"]["rate_of_feasible"] >= T["robustness"]
    return out


def verdict(shipped: dict, cand: dict) -> dict:
    """The ship rule, targets first: a candidate ships when it keeps every issue-14 target the shipped
    gains meet, meets more of them, and on each check it has no met target for (the nominal RMS while
    0.15 mm is out of reach, the Aurora-like worst final and RMS, which have none) is within NEAR (10 %)
    of the shipped gains, or better. (Until the approach bound it was "no worse on every check":
    no gain set passed it, because each gain that bought margin or robustness cost nominal error.)"""
    tol = 1e-4
    was, now = targets_met(shipped), targets_met(cand)
    no_worse = {f"target {k}": now.get(k, False) for k, ok in was.items() if ok}
    for c in CASES:
        for key in ("final", "rms", "aurora_final", "aurora_rms"):
            if not now.get(f"{c}.{key}", False):
                no_worse[f"{c}.{key}"] = cand[c][key] <= shipped[c][key] * (1 + NEAR) + tol
    better = sum(now.values()) > sum(was.values())
    return {"no_worse": no_worse, "worse_on": [k for k, v in no_worse.items() if not v], "better": better,
            "targets_met": [k for k, v in now.items() if v], "ship": all(no_worse.values()) and better}


# ------------------------------------------------------------------ running them here
def run_metrics(runs: list[tuple[str, dict] | None], threads: int) -> list[dict | None]:
    """compute_metrics of each (config, overrides) run: pbn_fast's batch where it covers them."""
    from pbn.config import parse_config, resolve_extends
    from pbn.loop import run
    from pbn.metrics import compute_metrics
    from pbn_interfaces_py.errors import ConfigError

    cfgs, out = [], []
    for r in runs:
        if r is None:
            cfgs.append(None)
            continue
        path = ROOT / "config" / f"{r[0]}.yaml"
        try:
            cfgs.append(parse_config(merge(resolve_extends(path), r[1]), name=r[0], base_dir=str(path.parent)))
        except ConfigError as exc:
            cfgs.append(str(exc))
    try:
        import pbn_fast
    except ImportError:
        pbn_fast = None
    ok = [c for c in cfgs if c is not None and not isinstance(c, str)]
    if pbn_fast is not None:
        results = iter(pbn_fast.run_batch(ok, threads=threads, fallback=True))
    else:
        results = iter(run(c) for c in ok)
    for c in cfgs:
        out.append(None if c is None else {"refused": c} if isinstance(c, str) else compute_metrics(next(results)))
    return out


def evaluate(gains_by_case: dict[str, dict], robustness: bool, threads: int) -> dict:
    out = {}
    for c in CASES:
        runs = check_runs(c, gains_by_case.get(c, {}))
        flat = [r for rs in runs.values() for _, r in rs]
        ms = iter(run_metrics(flat, threads))
        got = {k: [next(ms) for _ in rs] for k, rs in runs.items()}
        out[c] = summarise(c, got)
        out[c]["margin_worst"] = runs["margin"][out[c]["margin_worst_index"]][0]
    if robustness:
        out["robustness"] = robustness_summary(run_metrics(robustness_runs(gains_by_case.get("case1", {})), threads))
    return out


def load_result(path: Path = RESULT) -> dict:
    """studies/tune_margin_result.yaml: {"previous": {case: gains}, "candidate": {case: {gains, study,
    trial, ...}}} (gains: dotted keys)."""
    import yaml

    return yaml.safe_load(path.read_text())


def tradeoff(out_dir: Path) -> dict:
    """What a tune's finished trials say about nominal RMS against margin (the margin term's runs,
    dt = 0.01 s): how many trials, how many keep every single-gain change within 1.3x, the lowest
    nominal RMS among those, and the lowest worst ratio among the trials whose nominal RMS is at most
    the base gains' (trial 0's) + 1e-4 mm."""
    rows = [r for r in csv.DictReader((out_dir / "trials.csv").open()) if r["state"] == "complete" and r.get("margin.nominal")]
    base = next(r for r in rows if r["baseline"] == "True")
    nom0 = float(base["margin.nominal"])
    within = [r for r in rows if float(r["margin.ratio"]) <= TARGETS["margin"]]
    as_good = [r for r in rows if float(r["margin.nominal"]) <= nom0 + 1e-4]
    low = min(within, key=lambda r: float(r["margin.nominal"])) if within else None
    best = min(as_good, key=lambda r: float(r["margin.ratio"]))
    return {"trials": len(rows), "base_nominal_rms": nom0, "base_ratio": float(base["margin.ratio"]),
            "within_1.3": len(within),
            "lowest_nominal_within_1.3": float(low["margin.nominal"]) if low else None,
            "lowest_nominal_within_1.3_trial": int(low["trial"]) if low else None,
            "as_good_nominal": len(as_good), "best_ratio_as_good_nominal": float(best["margin.ratio"]),
            "best_ratio_as_good_nominal_trial": int(best["trial"]),
            "best_ratio_as_good_nominal_change": best["margin.worst_change"]}


def record(trials: dict[str, int | None], runs_dir: Path, path: Path = RESULT) -> Path:
    """Write studies/tune_margin_result.yaml from the tunes in runs_dir/tune_margin_CASE: each case's
    trial (None: the study's best) with its gains, objective and the study's provenance, beside the
    searched gains' values in config/CASE.yaml now (`previous`: what the candidate is compared with)."""
    import yaml

    from pbn.config import load_config
    from pbn.tune.spec import load_spec

    out = {"previous": {}, "candidate": {}}
    for case, trial in trials.items():
        d = runs_dir / f"tune_margin_{case}"
        study = json.loads((d / "tune.json").read_text())["study"]
        try:
            val = json.loads((d / "summary.json").read_text()).get("validation")
        except OSError:
            val = None
        rows = {int(r["trial"]): r for r in csv.DictReader((d / "trials.csv").open()) if r["state"] == "complete"}
        best = min(rows.values(), key=lambda r: (float(r["objective"]), int(r["trial"])))
        base = next((r for r in rows.values() if r["baseline"] == "True"), None)
        t = int(best["trial"]) if trial is None else trial
        sp = load_spec(ROOT / "studies" / f"tune_margin_{case}.yaml")
        cfg = load_config(ROOT / "config" / f"{case}.yaml")
        keys = list(dict.fromkeys([g.key for g in sp.gains] + list(sp.margin.gains) + list(UNTUNED)))
        out["previous"][case] = {k: getattr(getattr(cfg, k.split(".")[0]), k.split(".")[1]) for k in keys}
        out["candidate"][case] = {
            "study": study, "spec": f"studies/tune_margin_{case}.yaml", "trial": t, "trials": len(rows),
            "objective": float(rows[t]["objective"]),
            "baseline_objective": float(base["objective"]) if base else None,
            "best_trial": int(best["trial"]), "best_objective": float(best["objective"]),
            "validation": ({k: val[k] for k in ("trial", "n", "best", "base")} if val and val.get("trial") == t
                           else None),
            "gains": {g.key: float(rows[t][g.key]) for g in sp.gains}}
    loc = runs_dir / "tune_local_case1"
    if (loc / "trials.csv").exists():
        rows = [r for r in csv.DictReader((loc / "trials.csv").open()) if r["state"] == "complete"]
        best = min(rows, key=lambda r: (float(r["objective"]), int(r["trial"])))
        sp = load_spec(ROOT / "studies" / "tune_local_case1.yaml")
        out["local"] = {"study": json.loads((loc / "tune.json").read_text())["study"],
                        "spec": "studies/tune_local_case1.yaml", "trial": int(best["trial"]), "trials": len(rows),
                        "objective": float(best["objective"]),
                        "baseline_objective": float(next(r for r in rows if r["baseline"] == "True")["objective"]),
                        "gains": {g.key: float(best[g.key]) for g in sp.gains}}  # for both cases (same gains shipped)
    out["tradeoff"] = {name: tradeoff(runs_dir / name) for name in
                       [f"tune_margin_{c}" for c in trials] + ["tune_local_case1"] if (runs_dir / name / "trials.csv").exists()}
    if path.exists():  # the approach search's record is not a tune's: kept as it is
        kept = yaml.safe_load(path.read_text()) or {}
        if "approach" in kept:
            out["approach"] = kept["approach"]
    head = ("# The margin tune's candidate gains (benchmarks/study_tune_margin.py --record, from runs/tune_margin_CASE/:\n"
            "# summary.json and trials.csv of `pbn tune --spec studies/tune_margin_CASE.yaml`), and `previous`: the\n"
            "# gains config/CASE.yaml held when they were recorded. tools/gen_tuning_docs.py (tuning.candidate) runs\n"
            "# both through issue 14's checks. Rerun the tune and --record rather than editing this file.\n")
    path.write_text(head + yaml.safe_dump(out, sort_keys=False, width=120))
    return path


def line(name: str, r: dict) -> str:
    parts = []
    for c in CASES:
        x = r[c]
        parts.append(f"{c}: nominal {x['final']:.4f} / {x['rms']:.4f} mm ({x['violations']} viol), Aurora worst "
                     f"{x['aurora_final']:.4f} / {x['aurora_rms']:.4f} mm, margin worst {x['margin_worst_ratio']:.2f}x "
                     f"({x['margin_worst']}; {x['margin_within']}/{x['margin_changes']} within 1.3x)")
    if "robustness" in r:
        rb = r["robustness"]
        parts.append(f"robustness {100 * rb['rate_of_feasible']:.1f} % of {rb['feasible']} feasible")
    return f"{name}: " + "; ".join(parts)


def screen(trials_csv: Path, case: str, top: int, threads: int) -> list[dict]:
    """The `top` best trials of a tune, each through checks 1-3 of its case."""
    rows = [r for r in csv.DictReader(trials_csv.open()) if r["state"] == "complete" and r["objective"]]
    rows.sort(key=lambda r: float(r["objective"]))
    out = []
    for r in rows[:top]:
        gains = {k: float(r[k]) for k in r if "." in k and k.split(".")[0] in ("hlc", "llc")
                 and not k.endswith((".mean", ".max")) and r[k] != ""}
        runs = check_runs(case, gains)
        flat = [x for rs in runs.values() for _, x in rs]
        ms = iter(run_metrics(flat, threads))
        s = summarise(case, {k: [next(ms) for _ in rs] for k, rs in runs.items()})
        s["margin_worst"] = runs["margin"][s["margin_worst_index"]][0]
        out.append({"trial": int(r["trial"]), "objective": float(r["objective"]), "gains": gains, **s})
        print(f"trial {r['trial']:>4} obj {float(r['objective']):.4f}: nominal {s['final']:.4f} / {s['rms']:.4f}, "
              f"Aurora {s['aurora_final']:.4f} / {s['aurora_rms']:.4f}, margin {s['margin_worst_ratio']:.2f}x "
              f"({s['margin_worst']}), viol {s['violations']}/{s['aurora_violations']}  "
              + ", ".join(f"{k.split('.')[1]}={gains[k]:.4g}" for k in gains), flush=True)
    return out


def tradeoff_figure(runs_dir: Path, dest: Path, result: dict | None = None) -> Path:
    """docs/img/tune_margin_tradeoff.png: every finished trial of both tunes, its nominal RMS against
    its worst single-gain RMS ratio (the margin term's runs, dt = 0.01 s), the gains before the tune
    (trial 0) and the candidate marked, the 1.3x target and the previous nominal RMS as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, len(CASES), figsize=(11, 4.5), dpi=100, sharey=True)
    for ax, case in zip(axes, CASES):
        rows = [r for r in csv.DictReader((runs_dir / f"tune_margin_{case}" / "trials.csv").open())
                if r["state"] == "complete" and r.get("margin.nominal")]
        x = [float(r["margin.nominal"]) for r in rows]
        y = [float(r["margin.ratio"]) for r in rows]
        sc = ax.scatter(x, y, c=[float(r["objective"]) for r in rows], cmap="viridis_r", s=16,
                        vmax=sorted(float(r["objective"]) for r in rows)[len(rows) * 3 // 4])
        loc = runs_dir / "tune_local_case1" / "trials.csv"
        if case == "case1" and loc.exists():
            lr = [r for r in csv.DictReader(loc.open()) if r["state"] == "complete" and r.get("margin.nominal")]
            ax.plot([float(r["margin.nominal"]) for r in lr], [float(r["margin.ratio"]) for r in lr], "x", ms=4,
                    color="0.5", label="the local study's trials (tune_local_case1)")
            if result and result.get("local"):
                t = str(result["local"]["trial"])
                r = next(r for r in lr if r["trial"] == t)
                ax.plot(float(r["margin.nominal"]), float(r["margin.ratio"]), "P", ms=11, color="C2",
                        label=f"the local candidate (trial {t})")
        base = next(r for r in rows if r["baseline"] == "True")
        ax.plot(float(base["margin.nominal"]), float(base["margin.ratio"]), "s", ms=10, mfc="none", mec="C3", mew=2,
                label="the gains before the tune (trial 0)")
        if result and case in result.get("candidate", {}):
            t = str(result["candidate"][case]["trial"])
            r = next(r for r in rows if r["trial"] == t)
            ax.plot(float(r["margin.nominal"]), float(r["margin.ratio"]), "*", ms=14, color="C1",
                    label=f"the tune's candidate (trial {t}, best objective)")
        ax.axhline(TARGETS["margin"], color="0.3", ls="--", lw=1, label="margin target 1.3x")
        ax.axvline(float(base["margin.nominal"]), color="C3", ls=":", lw=1, label="nominal RMS before the tune")
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xticks([0.1, 0.2, 0.5, 1, 2, 5])
        ax.set_yticks([1, 1.3, 2, 3, 5])
        ax.set_xlabel("nominal RMS over t >= 20 s [mm]")
        ax.set_title(f"{case}: {len(rows)} trials")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("worst single-gain x0.8/x1.2 RMS / nominal RMS")
    axes[0].legend(fontsize=7, loc="upper right")
    fig.colorbar(sc, ax=axes, label="objective (colour capped at the 75th percentile)")
    dest.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(dest)
    plt.close(fig)
    return dest


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--candidate", type=Path, default=RESULT)
    ap.add_argument("--screen", type=Path, help="a tune's trials.csv: rank its best trials by the checks")
    ap.add_argument("--case", default="case1")
    ap.add_argument("--top", type=int, default=10)
    ap.add_argument("--no-robustness", action="store_true")
    ap.add_argument("--jobs", type=int, default=2, help="pbn_fast batch threads")
    ap.add_argument("--record", nargs="*", metavar="CASE[=TRIAL]",
                    help="write studies/tune_margin_result.yaml from runs/tune_margin_CASE (default trial: the best)")
    ap.add_argument("--runs", type=Path, default=ROOT / "runs")
    ap.add_argument("--figure", action="store_true",
                    help="write docs/img/tune_margin_tradeoff.png from runs/tune_margin_CASE/trials.csv")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "study_tune_margin.json")
    a = ap.parse_args(argv)
    if a.screen:
        screen(a.screen, a.case, a.top, a.jobs)
        return 0
    if a.figure:
        print(f"wrote {tradeoff_figure(a.runs, ROOT / 'docs' / 'img' / 'tune_margin_tradeoff.png', load_result() if RESULT.exists() else None)}")
        return 0
    if a.record is not None:
        picks = {c.partition("=")[0]: int(c.partition("=")[2]) if c.partition("=")[2] else None
                 for c in (a.record or CASES)}
        print(f"wrote {record(picks, a.runs)}")
        return 0
    t0 = time.perf_counter()
    res = load_result(a.candidate)
    cand = {c: v["gains"] for c, v in res["candidate"].items()}
    shipped = evaluate(res["previous"], not a.no_robustness, a.jobs)
    print(line("previous", shipped), flush=True)
    tuned = evaluate(cand, not a.no_robustness, a.jobs)
    print(line("candidate", tuned), flush=True)
    v = verdict(shipped, tuned)
    print(f"verdict: ship = {v['ship']} (better on margin or robustness: {v['better']}; worse on: "
          f"{', '.join(v['worse_on']) or 'nothing'}); {time.perf_counter() - t0:.0f} s")
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps({"shipped": shipped, "candidate": tuned, "gains": cand, "verdict": v}, indent=1,
                                 default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
