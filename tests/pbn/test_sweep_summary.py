"""pbn.sweep.summary: infeasible samples (the true needle cannot follow the path) are counted apart
from controller failures (issue 14)."""

from __future__ import annotations

from pbn.sweep import parse_spec
from pbn.sweep.summary import summarize

SPEC = parse_spec({"grid": {"llc.mode": ["pd", "adaptive"]}, "success": {"metric": "position_error_mm.final",
                                                                         "below": 0.1}})
COL = next(p.column for p in SPEC.params if p.key == "llc.mode")


def _row(mode, final, feasible):
    return {"status": "ok", COL: mode, "position_error_mm.final": final, "feasibility.feasible": feasible}


def test_infeasible_runs_are_reported_apart_and_left_out_of_the_feasible_rate():
    rows = [_row("pd", 0.01, True), _row("pd", 0.5, True), _row("pd", 3.0, False), _row("pd", 4.0, "False"),
            _row("adaptive", 0.01, True), {"status": "failed", COL: "adaptive", "error": "PathError: x"}]
    s = summarize(rows, SPEC)
    pd = s["by_llc_mode"]["pd"]
    assert pd["infeasible"] == 2 and pd["success"] == 1 and pd["success_rate"] == 0.25
    assert pd["success_rate_of_feasible"] == 0.5
    ad = s["by_llc_mode"]["adaptive"]
    assert ad["infeasible"] == 0 and ad["success_rate_of_feasible"] == 1.0
    assert s["runs_infeasible"] == 2 and s["success_rate_of_feasible"] == 2 / 3


def test_runs_beyond_the_segments_reach_are_counted_apart_among_the_feasible():
    """feasibility.shortfall_mm >= the success bound: a follower of the path would end that far off."""
    rows = [{**_row("pd", 0.01, True), "feasibility.shortfall_mm": 0.0},
            {**_row("pd", 0.5, True), "feasibility.shortfall_mm": "0.25"},   # beyond reach, failed
            {**_row("pd", 0.3, True), "feasibility.shortfall_mm": 0.02},     # within reach, failed
            {**_row("pd", 0.05, True), "feasibility.shortfall_mm": 0.1},     # at the bound: beyond
            _row("pd", 0.02, True)]                                          # an older CSV: within
    pd = summarize(rows, SPEC)["by_llc_mode"]["pd"]
    assert pd["beyond_reach"] == 2 and pd["success_within_reach"] == 2
    assert pd["success_rate_within_reach"] == 2 / 3 and pd["success_rate_of_feasible"] == 3 / 5
    other = parse_spec({"grid": {"llc.mode": ["pd"]}, "success": {"metric": "position_error_mm.rms", "below": 0.1}})
    assert summarize(rows, other)["by_llc_mode"]["pd"]["beyond_reach"] == 0  # another metric: not applied
