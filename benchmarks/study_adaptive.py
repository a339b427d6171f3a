"""PD vs adaptive LLC: when does the RBF term help? (docs/tuning.md, section 4)

Runs config/case2.yaml (tuned) in-process for each condition with --llc pd and adaptive and
prints position and command-tracking errors side by side. Conditions vary one thing at a time:
disturbance amplitude (disturbance.scale), adaptation gain (llc.gamma: the update rate is
1/gamma), anti-windup, and the EFM's nonlinearity (needle.kmin).

    .venv/bin/python benchmarks/study_adaptive.py [--dt 0.01] [--out benchmarks/results/study_adaptive.json]

Importable: CONDITIONS and `overrides(over, mode, dt)` (a condition's changes to config/case2.yaml
as nested config sections) are what tools/gen_tuning_docs.py runs for docs/tuning.md, section 4.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from pbn.config import load_config
from pbn.loop import run
from pbn.metrics import compute_metrics

ROOT = Path(__file__).resolve().parents[1]
BASE = "case2"  # config/case2.yaml: the conditions below change it
MODES = ("pd", "adaptive")

CONDITIONS = [
    ("Case 2 as tuned", {}),
    ("disturbances x2", {"disturbance": {"scale": 2.0}}),
    ("disturbances x4", {"disturbance": {"scale": 4.0}}),
    ("gamma = 1.5 (10x faster adaptation)", {"llc": {"gamma": 1.5}}),
    ("gamma = 0.15 (100x faster)", {"llc": {"gamma": 0.15}}),
    ("gamma = 1.5, anti-windup off", {"llc": {"gamma": 1.5, "anti_windup": False}}),
    ("kmin = 0.008 (stronger EFM nonlinearity)", {"needle": {"kmin": 0.008}}),
    ("disturbances x2, gamma = 1.5", {"disturbance": {"scale": 2.0}, "llc": {"gamma": 1.5}}),
    ("segments 20 mm/s (not slew-limited)", {"allocator": {"rate_max": 20.0}}),
    ("20 mm/s, disturbances x4", {"allocator": {"rate_max": 20.0}, "disturbance": {"scale": 4.0}}),
    ("20 mm/s, disturbances x4, gamma = 1.5", {"allocator": {"rate_max": 20.0}, "disturbance": {"scale": 4.0},
                                               "llc": {"gamma": 1.5}}),
    ("20 mm/s, disturbances x4, kp = 3, kd = 1", {"allocator": {"rate_max": 20.0}, "disturbance": {"scale": 4.0},
                                                 "llc": {"kp": 3.0, "kd": 1.0}}),
    ("20 mm/s, dist. x4, kp = 3, kd = 1, gamma = 1.5", {"allocator": {"rate_max": 20.0},
                                                       "disturbance": {"scale": 4.0},
                                                       "llc": {"kp": 3.0, "kd": 1.0, "gamma": 1.5}}),
]


def overrides(over: dict, mode: str, dt: float) -> dict:
    """A condition's changes to config/case2.yaml as nested sections: the condition's own, the LLC
    mode, the closed-form allocator (the QP's result, faster) and the plant step dt."""
    out: dict = {"allocator": {"backend": "closed_form"}, "sim": {"dt": dt}}
    for section, kv in over.items():
        out[section] = {**out.get(section, {}), **kv}
    out["llc"] = {**out.get("llc", {}), "mode": mode}
    return out


def with_overrides(cfg, over: dict):
    for section, kv in over.items():
        cfg = dataclasses.replace(cfg, **{section: dataclasses.replace(getattr(cfg, section), **kv)})
    return cfg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/study_adaptive.json"))
    args = ap.parse_args()
    base = load_config(ROOT / "config" / f"{BASE}.yaml")
    rows = []
    head = (f"{'condition':48s} {'LLC':8s} {'final mm':>9s} {'RMS mm':>8s} {'cmd RMS vy':>11s} "
            f"{'cmd RMS vz':>11s} {'viol':>4s}")
    print(head)
    print("-" * len(head))
    for name, over in CONDITIONS:
        for mode in MODES:
            cfg = with_overrides(base, overrides(over, mode, args.dt))
            m = compute_metrics(run(cfg))
            p, c = m["position_error_mm"], m["command_error"]
            rows.append({"condition": name, "llc": mode, **{k: m[k] for k in
                         ("position_error_mm", "command_error", "bound_violations")}})
            print(f"{name:48s} {mode:8s} {p['final']:9.4f} {p['rms']:8.4f} {c['rms_vy']:11.3e} "
                  f"{c['rms_vz']:11.3e} {m['bound_violations']:4d}", flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
