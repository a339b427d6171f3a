"""The LLC's readings of the paper side by side (issue 14; docs/derivation.md, "LLC").

For config/case1.yaml and config/case2.yaml (tuned), in-process, each reading of Sec. II-C
(llc.form, llc.gamma_reading, llc.rbf_layout, llc.adaptation_guard) with llc.mode pd and adaptive:
final position error, its RMS over t >= sim.metrics_after (20 s), the command-tracking RMS
(v - v_ref, t >= 20 s), the share of steps the allocator limited and the largest |a_hat_ij|.
PD runs depend only on the form and its gains, so each is run once and shared.

`--search` first runs the small gain search of the slotine_li form (its u is an acceleration,
so today's kp, kd need not carry over), 30 runs: the matched family kp = Kpd lam, kd = Kpd + lam
(u is then Slotine-Li's -lam e' - Kpd s, poles -Kpd and -lam), Kpd x lam on a 5 x 5 grid, four
points past its high corner, and the paper's (40, 10, 3.5); Case 2, mode pd. `choose` picks the
smallest kp within 3 % of the best position RMS (on that plateau higher gains only chatter
harder against the segments' slew limit).

    .venv/bin/python benchmarks/study_llc_readings.py [--dt 0.01] [--duration 120] [--search]
        [--cases case1 case2] [--out benchmarks/results/study_llc_readings.json]

`table(results)` (and `search_table(rows)`) render the markdown tables, for a docs generator.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
from pathlib import Path

import numpy as np

import pbn_llc.stepper
from pbn.config import load_config
from pbn.loop import run
from pbn.metrics import compute_metrics
from pbn_interfaces_py.schema import build, to_dict
from pbn_llc import AdaptiveLLC, LLCConfig

ROOT = Path(__file__).resolve().parents[1]

# slotine_li's gains from the search (--search; docs/derivation.md, "LLC"): the paper's kp = 40,
# kd = 10, lam = 3.5 (within 3 % of the best RMS, the smallest kp there); and the best point of
# the matched family (Kpd = 32, lam = 10), for which the proof's s-dynamics hold exactly
# every reading starts from the paper's LLC (Sec. III-B gains, today's reading), whatever the
# case config's own llc section holds (the tuned configs run slotine_li with tuned gains)
PAPER = {"form": "rate", "kp": 40.0, "kd": 10.0, "lam": 3.5, "gamma": 15.0, "gamma_reading": "inverse",
         "rbf_layout": "rows", "adaptation_guard": "freeze", "deriv_tau": 0.05}
SLOTINE = {**PAPER, "form": "slotine_li"}
SLOTINE_MATCHED = {**SLOTINE, "kp": 320.0, "kd": 42.0, "lam": 10.0}

# name -> llc overrides (merged into the case's llc section)
READINGS: dict[str, dict] = {
    "original (rate, 1/gamma, rows, freeze)": PAPER,
    "gamma gain": {**PAPER, "gamma_reading": "gain"},
    "grid 5x5": {**PAPER, "rbf_layout": "grid"},
    "guard off": {**PAPER, "adaptation_guard": "off"},
    "projection": {**PAPER, "adaptation_guard": "projection"},
    "gamma gain, guard off": {**PAPER, "gamma_reading": "gain", "adaptation_guard": "off"},
    "gamma gain, projection": {**PAPER, "gamma_reading": "gain", "adaptation_guard": "projection"},
    "slotine_li": SLOTINE,
    "slotine_li, gamma gain": {**SLOTINE, "gamma_reading": "gain"},
    "slotine_li, gamma gain, projection": {**SLOTINE, "gamma_reading": "gain", "adaptation_guard": "projection"},
    "slotine_li, gamma gain, grid, projection": {**SLOTINE, "gamma_reading": "gain", "rbf_layout": "grid",
                                                 "adaptation_guard": "projection"},
    "slotine_li matched (Kpd 32, lam 10)": SLOTINE_MATCHED,
    "slotine_li matched, gamma gain": {**SLOTINE_MATCHED, "gamma_reading": "gain"},
    "the case config's own llc (tuned)": {},
}

# the fields that matter with mode pd (the adaptive term's are left out of the cache key)
ADAPTIVE_ONLY = ("gamma", "gamma_reading", "rbf_layout", "n_rbf", "n_rbf_grid", "rbf_min", "rbf_max", "sigma",
                 "adaptation_guard", "anti_windup", "a_max")


class _Recording(AdaptiveLLC):
    """AdaptiveLLC that remembers the largest |a_hat_ij| it reached."""

    live: list["_Recording"] = []

    def __init__(self, *args, **kwargs):
        self.a_peak = 0.0
        super().__init__(*args, **kwargs)
        _Recording.live.append(self)

    def _adapt(self, G, sy, sz, dt):
        super()._adapt(G, sy, sz, dt)
        self.a_peak = max(self.a_peak, float(np.abs(self._a).max()))


@contextlib.contextmanager
def _recording():
    saved, _Recording.live = pbn_llc.stepper.AdaptiveLLC, []
    pbn_llc.stepper.AdaptiveLLC = _Recording
    try:
        yield _Recording.live
    finally:
        pbn_llc.stepper.AdaptiveLLC = saved


def configure(case: str, over: dict, mode: str, dt: float, duration: float | None):
    """The case's tuned config with llc overrides, llc.mode, sim.dt (and sim.duration)."""
    cfg = load_config(ROOT / "config" / f"{case}.yaml").with_overrides(dt=dt)
    llc = build(LLCConfig, {**to_dict(cfg.llc), **over, "mode": mode}, "llc")
    sim = cfg.sim if duration is None else dataclasses.replace(cfg.sim, duration=duration)
    return dataclasses.replace(cfg, llc=llc, sim=sim)


def measure(cfg) -> dict:
    """One in-process run: the numbers of the table."""
    with _recording() as live:
        m = compute_metrics(run(cfg))
    p, c = m["position_error_mm"], m["command_error"]
    return {"final_mm": p["final"], "rms_mm": p["rms"], "max_mm": p["max"], "cmd_rms_vy": c["rms_vy"],
            "cmd_rms_vz": c["rms_vz"], "limited": m["allocator_limited_fraction"],
            "violations": m["bound_violations"], "a_peak": max((x.a_peak for x in live), default=0.0)}


def _key(llc: LLCConfig) -> tuple:
    d = to_dict(llc)
    if llc.mode == "pd":
        d = {k: v for k, v in d.items() if k not in ADAPTIVE_ONLY}
    return tuple(sorted(d.items()))


def study(cases, dt: float, duration: float | None, readings: dict = READINGS, echo=print) -> list[dict]:
    """Every case x reading x mode (pd, adaptive); runs shared where the LLC is the same."""
    done: dict[tuple, dict] = {}
    rows = []
    for case in cases:
        for name, over in readings.items():
            for mode in ("pd", "adaptive"):
                cfg = configure(case, over, mode, dt, duration)
                key = (case, _key(cfg.llc))
                if key not in done:
                    done[key] = measure(cfg)
                c = cfg.llc
                rows.append({"case": case, "reading": name, "mode": mode, "dt": dt, "form": c.form,
                             "gamma_reading": c.gamma_reading, "rbf_layout": c.rbf_layout, "guard": c.guard,
                             "kp": c.kp, "kd": c.kd, "lam": c.lam, **done[key]})
                if echo:
                    echo(_line(rows[-1]))
    return rows


HEAD = ("| case | reading | LLC | final mm | RMS mm | cmd RMS v_y | cmd RMS v_z | limited | max abs(a) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|")


def _line(r: dict) -> str:
    a = f"{r['a_peak']:.2e}" if r["mode"] == "adaptive" else "-"
    return (f"| {r['case']} | {r['reading']} | {r['mode']} | {r['final_mm']:.4f} | {r['rms_mm']:.4f} | "
            f"{r['cmd_rms_vy']:.3e} | {r['cmd_rms_vz']:.3e} | {r['limited']:.3f} | {a} |")


def table(results: list[dict]) -> str:
    """The markdown table of `study` rows (one row per case, reading and llc.mode)."""
    return "\n".join([*HEAD, *(_line(r) for r in results)])


# --------------------------------------------------------------------------- slotine_li's gains
KPD = (1.0, 2.0, 4.0, 8.0, 16.0)
LAM = (0.5, 1.0, 2.0, 3.5, 6.0)
PAST = ((32.0, 6.0), (16.0, 10.0), (32.0, 10.0), (8.0, 10.0))   # past the grid's best corner


def search(dt: float, duration: float | None, case: str = "case2", echo=print) -> list[dict]:
    """slotine_li, mode pd: kp = Kpd lam, kd = Kpd + lam over KPD x LAM and PAST, plus the paper's gains."""
    matched = [(kpd, lam) for kpd in KPD for lam in LAM] + list(PAST)
    points = [(kpd, lam, kpd * lam, kpd + lam) for kpd, lam in matched] + [(None, 3.5, 40.0, 10.0)]
    rows = []
    for kpd, lam, kp, kd in points:
        over = {"form": "slotine_li", "kp": kp, "kd": kd, "lam": lam}
        rows.append({"case": case, "Kpd": kpd, "lam": lam, "kp": kp, "kd": kd,
                     **measure(configure(case, over, "pd", dt, duration))})
        if echo:
            echo(search_table(rows[-1:]).splitlines()[-1])
    return rows


def search_table(rows: list[dict]) -> str:
    """The markdown table of `search` rows, in their order."""
    out = ["| Kpd | lam | kp | kd | final mm | RMS mm | cmd RMS v_y | cmd RMS v_z | limited | viol |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        kpd = "paper" if r["Kpd"] is None else f"{r['Kpd']:g}"
        out.append(f"| {kpd} | {r['lam']:g} | {r['kp']:g} | {r['kd']:g} | {r['final_mm']:.4f} | {r['rms_mm']:.4f} | "
                   f"{r['cmd_rms_vy']:.3e} | {r['cmd_rms_vz']:.3e} | {r['limited']:.3f} | {r['violations']} |")
    return "\n".join(out)


def choose(rows: list[dict], tol: float = 0.03) -> dict:
    """Among the search points without bound violations, the smallest kp within `tol` of the
    best position RMS (the final error when the runs end before sim.metrics_after)."""
    ok = [r for r in rows if r["violations"] == 0]
    score = (lambda r: r["rms_mm"]) if all(np.isfinite(r["rms_mm"]) for r in ok) else (lambda r: r["final_mm"])
    top = min(map(score, ok))
    return min((r for r in ok if score(r) <= (1 + tol) * top), key=lambda r: (r["kp"], score(r)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=0.01, help="sim.dt [s] (the controllers stay at the tracker rate)")
    ap.add_argument("--duration", type=float, default=None, help="sim.duration [s] (default: the config's)")
    ap.add_argument("--cases", nargs="+", default=["case1", "case2"])
    ap.add_argument("--search", action="store_true", help="run the slotine_li gain search first")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/study_llc_readings.json"))
    args = ap.parse_args()
    out: dict = {"dt": args.dt, "duration": args.duration}
    if args.search:
        print("slotine_li gain search (Case 2, mode pd):")
        out["search"] = rows = search(args.dt, args.duration)
        b = choose(rows)
        print(search_table(sorted(rows, key=lambda r: r["rms_mm"])))
        print(f"chosen: Kpd = {b['Kpd']}, lam = {b['lam']}: kp = {b['kp']:g}, kd = {b['kd']:g} "
              f"(RMS {b['rms_mm']:.4f} mm); the study uses {SLOTINE} and {SLOTINE_MATCHED}\n")
    print("\n".join(HEAD))
    out["results"] = results = study(args.cases, args.dt, args.duration)
    print()
    print(table(results))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
