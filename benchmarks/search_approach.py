"""The local search that found the shipped HLC gains with the approach bound (issue 14; docs/tuning.md §3.2).

Each candidate perturbs START (log-normal, sigma 0.2 per key; every other candidate with kc = kb) and
is scored on both tuned configs at dt = 0.01 s:

1. nominal: final and RMS (t >= 20 s);
2. margin: every gain of MARGIN alone x0.8 and x1.2: the worst RMS / nominal RMS;
3. Aurora-like: 40 Hz, 0.05 mm / 0.002 rad (study_tune_margin.AURORA), seeds 1, 2, 3, 7: worst final, RMS.

    .venv/bin/python benchmarks/search_approach.py --seed 22 --n 60 --out runs/search_approach/b.jsonl
    .venv/bin/python benchmarks/search_approach.py --rank 'runs/search_approach/*.jsonl'

One JSON line per candidate (resumable: a rerun appends from the candidate after the last one written).
--rank lists the candidates whose finals meet issue 14's targets with slack (0.008 / 0.012 mm) and whose
Aurora-like worst finals are within 0.003 mm of the previous gains', best margin first.

How the start came about (session 10, by hand): a random search over kb, kc in [0.05, 2] 1/s, d in
[15, 300] mm, c2 in [1e-4, 0.03] found a critically damped slow lateral loop (kb ~ 0.1) with margin; its
large initial errors overshot until the approach bound (hlc.approach_limit) came in, and the tracker's angle
noise reached the realised commands until estimator.q_f came down (5e-5 -> 3e-6). config/case1.yaml and
case2.yaml hold seed 22's candidate 11, rounded (studies/tune_margin_result.yaml, `approach`), with the LLC's
Lambda raised from the search's 10 (FIXED) to 40 afterwards: behind a 50 ms actuator lag the LLC's steady
error, ~1/kp, was no longer corrected by the slower HLC (docs/tuning.md §4.1).
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

START = {"hlc.kb": 0.2, "hlc.kc": 0.2, "hlc.d1": 29.0, "hlc.d2": 33.0, "hlc.c2": 0.0038,
         "hlc.approach_limit": 0.06, "estimator.q_f": 3e-6}
# the LLC the search ran with (the config's then); the shipped Lambda 40 was chosen after it, by hand (docs)
FIXED = {"llc.kp": 320.0, "llc.kd": 42.0, "llc.lam": 10.0}
MARGIN = ("hlc.c1", "hlc.c2", "hlc.ka", "hlc.kb", "hlc.kc", "hlc.d1", "hlc.d2", "hlc.approach_limit",
          "llc.kp", "llc.kd")
CASES = ("case1", "case2")


def rms_final(cfg) -> tuple[float, float]:
    import pbn_fast
    from pbn.metrics import compute_metrics

    m = compute_metrics(pbn_fast.run(cfg, fallback=True))["position_error_mm"]
    return m["rms"], m["final"]


def score(gains: dict) -> dict:
    """{case: [rms, final, worst margin ratio, its change, Aurora worst final, Aurora worst RMS]}."""
    from pbn.config import load_config
    from study_tune_margin import AURORA, SEEDS

    out = {}
    for case in CASES:
        base = load_config(ROOT / "config" / f"{case}.yaml").with_values({"sim.dt": 0.01})
        cfg = base.with_values({**FIXED, **gains})
        rms0, fin0 = rms_final(cfg)
        worst = (0.0, "")
        for key in MARGIN:
            v0 = getattr(getattr(cfg, key.split(".")[0]), key.split(".")[1])
            for f in (0.8, 1.2):
                r = rms_final(cfg.with_values({key: v0 * f}))[0] / rms0
                worst = max(worst, (r, f"{key} x{f:g}"))
        au = [rms_final(cfg.with_values({**{f"sim.{k}": v for k, v in AURORA.items()}, "sim.seed": s}))
              for s in SEEDS]
        out[case] = [rms0, fin0, worst[0], worst[1], max(a[1] for a in au), max(a[0] for a in au)]
    return out


def candidates(seed: int, n: int):
    rng = random.Random(seed)
    for i in range(n):
        g = {k: v * math.exp(rng.gauss(0, 0.2)) if i else v for k, v in START.items()}
        if i % 2 == 0:
            g["hlc.kc"] = g["hlc.kb"]
        yield i, g


def search(seed: int, n: int, out: Path) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    done = sum(1 for _ in out.open()) if out.exists() else 0
    with out.open("a") as f:
        for i, g in candidates(seed, n):
            if i < done:
                continue
            rec = {"seed": seed, "candidate": i, "gains": g, "score": score(g)}
            f.write(json.dumps(rec) + "\n")
            f.flush()
            s = rec["score"]
            print(f"seed {seed} candidate {i}: " + " | ".join(
                f"{c} RMS {s[c][0]:.4f} final {s[c][1]:.4f} margin {s[c][2]:.2f} ({s[c][3]}) Aurora {s[c][4]:.4f}"
                for c in CASES), flush=True)


def rank(pattern: str, previous_aurora=(0.0229, 0.0293), top: int = 10) -> list[dict]:
    recs = [json.loads(line) for p in sorted(glob.glob(pattern)) for line in open(p)]
    ok = [r for r in recs if r["score"]["case1"][1] <= 0.008 and r["score"]["case2"][1] <= 0.012
          and all(r["score"][c][4] <= a + 0.003 for c, a in zip(CASES, previous_aurora))]
    ok.sort(key=lambda r: max(r["score"][c][2] for c in CASES))
    for r in ok[:top]:
        print(f"seed {r['seed']} candidate {r['candidate']}: "
              + ", ".join(f"{k} = {v:.4g}" for k, v in r["gains"].items()) + " | "
              + " | ".join(f"{c} RMS {r['score'][c][0]:.3f} final {r['score'][c][1]:.4f} margin "
                           f"{r['score'][c][2]:.2f} Aurora {r['score'][c][4]:.4f}" for c in CASES))
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=22)
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "search_approach" / "search.jsonl")
    ap.add_argument("--rank", metavar="GLOB", help="rank the candidates of these files instead of searching")
    a = ap.parse_args(argv)
    if a.rank:
        rank(a.rank)
    else:
        search(a.seed, a.n, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
