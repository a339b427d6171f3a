"""Issue 14's acceptance checks of the shipped tuned configs (docs/tuning.md §3.2), in CI's short form:
dt = 0.01 s (agrees with 0.001 s to ~1e-5 mm, tuning.results), through the compiled chain where it covers
the config (pbn_fast: bit for bit or 1e-9 mm of pbn.loop.run, tests/pbn_fast)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pbn.config import load_config
from pbn.metrics import compute_metrics

pytestmark = pytest.mark.slow

CONFIG = Path(__file__).resolve().parents[2] / "config"
FINAL = {"case1": 0.01, "case2": 0.015}                    # issue 14: tuned final error [mm]
MARGIN = ("hlc.c1", "hlc.c2", "hlc.ka", "hlc.kb", "hlc.kc", "hlc.d1", "hlc.d2", "hlc.approach_limit",
          "llc.kp", "llc.kd")                              # every single gain (the bound is one)


def config(case: str, values: dict | None = None):
    """The shipped config at dt = 0.01 s with dotted keys replaced."""
    return load_config(CONFIG / f"{case}.yaml").with_values({"sim.dt": 0.01, **(values or {})})


def position(cfgs) -> list[dict]:
    import pbn_fast

    return [compute_metrics(r)["position_error_mm"] for r in pbn_fast.run_batch(cfgs, threads=2, fallback=True)]


@pytest.mark.parametrize("case", ["case1", "case2"])
def test_every_single_gain_20_percent_off_keeps_the_rms_within_1_3x(case):
    """Issue 14's margin: each gain of MARGIN alone at x0.8 and x1.2 keeps the RMS over t >= 20 s
    within 1.3x of the tuned run's (the earlier tuned gains: 3.4x for c1 x0.8, docs/tuning.md §3)."""
    base = config(case)
    keys = [(k, f) for k in MARGIN for f in (0.8, 1.2)]
    changed = [config(case, {k: getattr(getattr(base, k.split(".")[0]), k.split(".")[1]) * f}) for k, f in keys]
    nominal, *others = position([base, *changed])
    assert nominal["final"] <= FINAL[case]
    ratios = {f"{k} x{f}": m["rms"] / nominal["rms"] for (k, f), m in zip(keys, others)}
    assert max(ratios.values()) <= 1.3, ratios


def test_the_approach_bound_brings_large_initial_errors_in():
    """tuning.approach: the paper's initial error x1.5 and x2 end within 0.01 mm with the bound and
    0.1 mm or more off without it (the heading eq. 5 steers to grows with the error and overshoots
    where the path takes the curvature); at x1 the bound changes the final by less than 0.005 mm."""
    base = config("case1")
    ie = base.sim.initial_error
    runs = []
    for f in (1.0, 1.5, 2.0):
        scaled = tuple(x * f for x in ie)
        runs += [config("case1", {"sim.initial_error": scaled}),
                 config("case1", {"sim.initial_error": scaled, "hlc.approach_limit": 0.0})]
    (on1, off1), (on15, off15), (on2, off2) = zip(*[iter(position(runs))] * 2)
    assert on15["final"] < 0.01 and on2["final"] < 0.01
    assert off15["final"] >= 0.1 and off2["final"] >= 0.1
    assert abs(on1["final"] - off1["final"]) < 0.005
