"""Closed-loop acceptance tests on the paper's path (full 120 s insertions, a few seconds each).

The targets are the issue's: final position error < 0.05 mm at 120 s, RMS over t >= 20 s
< 0.25 mm, no bound or rate violation, dt = 0.01 s and 0.001 s agree. Where the current tuned
set does not meet a target, the test would be a strict xfail naming the gap (docs/tuning.md).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pbn.config import load_config
from pbn.loop import run
from pbn.metrics import compute_metrics

pytestmark = pytest.mark.slow

CONFIG = Path(__file__).resolve().parents[2] / "config"


def metrics(name: str, **over) -> dict:
    cfg = load_config(CONFIG / f"{name}.yaml").with_overrides(**over)
    return compute_metrics(run(cfg))


@pytest.fixture(scope="module")
def ideal_paper():
    """The paper's HLC gains with an ideal inner loop (v = v_ref): the check the issue asks first."""
    return {dt: metrics("paper_case1", llc_mode="ideal", dt=dt) for dt in (0.01, 0.001)}


def test_paper_hlc_converges_with_ideal_inner_loop(ideal_paper):
    m = ideal_paper[0.001]
    assert m["position_error_mm"]["initial"] == pytest.approx(2.782, abs=1e-3)  # |(-2.2, 1.1, 1.3)|
    assert m["position_error_mm"]["final"] < 0.05
    assert m["position_error_mm"]["rms"] < 0.25
    assert m["angle_error_rad"]["final"] < 1e-3


def test_ideal_loop_results_do_not_depend_on_dt(ideal_paper):
    a, b = ideal_paper[0.01], ideal_paper[0.001]
    assert abs(a["position_error_mm"]["rms"] - b["position_error_mm"]["rms"]) < 0.01
    assert abs(a["position_error_mm"]["final"] - b["position_error_mm"]["final"]) < 0.005


def test_printed_signs_of_eqs_3_5_diverge():
    """Evidence for the sign correction of rho_psi (docs/derivation.md): as printed, the error grows."""
    import dataclasses

    from pbn_hlc import HLCConfig

    cfg = load_config(CONFIG / "paper_case1.yaml").with_overrides(llc_mode="ideal", dt=0.01)
    cfg = dataclasses.replace(cfg, hlc=dataclasses.replace(cfg.hlc, printed_signs=True))
    assert isinstance(cfg.hlc, HLCConfig)
    m = compute_metrics(run(cfg))
    assert m["position_error_mm"]["final"] > 5 * m["position_error_mm"]["initial"]


@pytest.mark.parametrize("case", ["case1", "case2"])
@pytest.mark.parametrize("llc", ["adaptive", "pd"])
def test_tuned_sets_respect_bounds_and_reduce_the_error(case, llc):
    m = metrics(case, llc_mode=llc, dt=0.01)
    assert m["bound_violations"] == 0
    assert m["segments"]["min_offset_mm"] >= 0.0 - 1e-9
    assert m["segments"]["max_offset_mm"] <= 35.0 + 1e-9
    assert m["segments"]["max_rate_mm_s"] <= 2.0 * (1 + 1e-6)
    assert m["position_error_mm"]["final"] < 0.2 * m["position_error_mm"]["initial"]


@pytest.mark.parametrize("case", ["case1", "case2"])
def test_tuned_adaptive_meets_the_issue_targets(case):
    for dt in (0.01, 0.001):
        m = metrics(case, llc_mode="adaptive", dt=dt)
        assert m["position_error_mm"]["final"] < 0.05
        assert m["position_error_mm"]["rms"] < 0.25


def test_paper_gains_do_not_converge_through_the_rate_limited_segments():
    """The documented negative result: verbatim gains + 2 mm/s segments lose the path."""
    m = metrics("paper_case1", dt=0.01)
    assert m["bound_violations"] == 0
    assert m["position_error_mm"]["final"] > m["position_error_mm"]["initial"]
    assert m["hlc_saturated_fraction"] > 0.9
