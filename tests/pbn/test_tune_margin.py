"""pbn tune's margin term (spec `margin:`, pbn.tune.margin): the spec's validation, the nominal
run and its single-gain changes built from the trial's gains, the term from their rows (a failed,
constraint-breaking or invalid change counted as the penalty), and a trial's objective with it."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pbn.config import load_config
from pbn.sweep.plan import get_key
from pbn.tune import Evaluator, Objective, parse_spec
from pbn.tune.margin import Margin, changes, margin_configs, margin_summary
from pbn.tune.scenarios import base_values, draw
from pbn.tune.spec import load_spec
from pbn.tune.study import _evaluate
from pbn.sweep.spec import Success
from pbn_interfaces_py.errors import ConfigError

from tune_helpers import CASE1, DISTURBANCE, spec_error as _err, tune_spec

REPO = Path(__file__).resolve().parents[2]


def _spec(**extra) -> dict:
    return tune_spec(2, dict(DISTURBANCE), **{"objective": {"constraints": [{"metric": "bound_violations", "below": 1}]},
                                              **extra})


def test_margin_section_defaults_to_the_searched_gains_and_is_part_of_the_study():
    assert parse_spec(_spec()).margin is None
    sp = parse_spec(_spec(margin={}))
    assert sp.margin == Margin(0.2, 1.0, "worst", ("hlc.kb", "llc.kp"))
    own = parse_spec(_spec(margin={"constraints": [{"metric": "bound_violations", "below": 1}]})).margin
    assert own.constraints == (Success(metric="bound_violations", below=1),)
    assert changes(sp.margin) == [("hlc.kb", 0.8), ("hlc.kb", 1.2), ("llc.kp", 0.8), ("llc.kp", 1.2)]
    assert sp.describe_objective() == "mean of position_error_mm.rms + 1 x worst single-gain x0.8/x1.2"
    # a gain the spec does not search can be in the check; a changed margin is another study
    other = parse_spec(_spec(margin={"gains": ["hlc.ka", "hlc.kb"], "factor": 0.1, "measure": "ratio"}))
    assert other.margin.gains == ("hlc.ka", "hlc.kb") and other.margin.factor == 0.1
    assert len({repr(s.identity()) for s in (parse_spec(_spec()), sp, other)}) == 3


@pytest.mark.parametrize("margin, key", [
    ({"factor": 0.0}, "margin.factor"), ({"factor": 1.0}, "margin.factor"), ({"weight": -1}, "margin.weight"),
    ({"measure": "mean"}, "margin.measure"), ({"gains": "hlc.kb"}, "margin.gains"), ({"gains": []}, "margin.gains"),
    ({"typo": 1}, "margin"), ("worst", "margin"), ({"constraints": {"metric": "x"}}, "margin.constraints"),
    ({"constraints": [{"metric": "bound_violations"}]}, "margin.constraints[0]"),
])
def test_a_bad_margin_section_is_refused_naming_the_key(margin, key):
    e = _err(_spec(margin=margin))
    assert e.key.startswith(key), (e.key, str(e))


def test_margin_configs_scale_one_gain_at_a_time_from_the_trials_gains():
    cfg = load_config(CASE1)
    sp = parse_spec(_spec(margin={"gains": ["hlc.kb", "llc.kp", "hlc.ka"]}))
    scen = draw(cfg, sp)
    values = {"hlc.kb": 4.0, "llc.kp": 1.5}  # llc.kp relative: 1.5 x the config's
    out = margin_configs(scen.base, cfg, sp.margin, sp.gains, values)
    assert len(out) == 1 + 2 * 3 and all(c is not None for c in out)
    nominal = out[0]
    want = {"hlc.kb": 4.0, "llc.kp": 1.5 * cfg.llc.kp, "hlc.ka": cfg.hlc.ka}
    assert {k: get_key(nominal, k) for k in want} == pytest.approx(want)
    assert get_key(nominal, "sim.dt") == 0.01  # the spec's fixed, not a scenario's draw
    assert get_key(nominal, "disturbance.scale") == cfg.disturbance.scale
    for (key, f), c in zip(changes(sp.margin), out[1:]):
        got = {k: get_key(c, k) for k in want}
        assert got == pytest.approx({**want, key: want[key] * f}), (key, f)


def test_margin_configs_name_a_bad_key_and_mark_an_invalid_change():
    cfg = load_config(CASE1)
    sp = parse_spec(_spec(margin={"gains": ["hlc.nope"]}))
    scen = draw(cfg, sp)
    with pytest.raises(ConfigError) as ei:
        margin_configs(scen.base, cfg, sp.margin, sp.gains, base_values(scen, sp.gains))
    assert ei.value.key.startswith("margin.gains.hlc.nope")
    # a change the config validation refuses (needle.kmin x1.9 > kmax) is None: the penalty
    sp = parse_spec(_spec(margin={"gains": ["needle.kmin"], "factor": 0.9}))
    out = margin_configs(scen.base, cfg, sp.margin, sp.gains, base_values(scen, sp.gains))
    assert len(out) == 3 and out[0] is not None and out[1] is not None and out[2] is None


def _row(rms: float, violations: int = 0, status: str = "ok") -> dict:
    return {"status": status, "position_error_mm.rms": rms, "bound_violations": violations}


def test_margin_summary_is_the_worst_change_and_counts_failures_as_the_penalty():
    obj = Objective(failure_penalty=10.0, constraints=(Success(metric="bound_violations", below=1),))
    m = Margin(0.2, 1.0, "worst", ("a", "b"))
    s = margin_summary([_row(0.2), _row(0.25), _row(0.5), _row(0.21), _row(0.19)], m, obj)
    assert (s["term"], s["nominal"], s["worst"], s["worst_change"]) == (0.5, 0.2, 0.5, "a x1.2")
    assert s["ratio"] == pytest.approx(2.5) and (s["within_1.3"], s["changes"]) == (3, 4)
    ratio = margin_summary([_row(0.2), _row(0.25), _row(0.5), _row(0.21), _row(0.19)],
                           Margin(0.2, 1.0, "ratio", ("a", "b")), obj)
    assert ratio["term"] == pytest.approx(2.5)
    for bad in (None, _row(0.1, violations=3), _row(0.1, status="failed"), _row(math.nan)):
        s = margin_summary([_row(0.2), _row(0.2), bad, _row(0.2), _row(0.2)], m, obj)
        assert s["worst"] == 10.0 and s["worst_change"] == "a x1.2", bad
    # its own constraints replace the objective's: a bound on the metric itself constrains the
    # nominal scenario, not the changes (they may be worse: that is what the term measures)
    strict = Objective(failure_penalty=10.0, constraints=(Success(metric="position_error_mm.rms", below=0.21),))
    rows = [_row(0.2), _row(0.25), _row(0.5), _row(0.21), _row(0.19, violations=1)]
    assert margin_summary(rows, m, strict)["worst"] == 10.0
    own = Margin(0.2, 1.0, "worst", ("a", "b"), (Success(metric="bound_violations", below=1),))
    s = margin_summary(rows[:4] + [_row(0.19)], own, strict)
    assert (s["worst"], s["nominal"]) == (0.5, 0.2)
    assert margin_summary(rows, own, strict)["worst_change"] == "b x1.2"


@pytest.mark.slow  # ~10 runs of 5 s at dt = 0.01 (a few seconds)
def test_a_trials_objective_adds_the_weighted_margin_term():
    cfg = load_config(CASE1)
    plain = parse_spec(_spec())
    sp = parse_spec(_spec(margin={"weight": 0.5}))
    scen = draw(cfg, sp)
    vals = base_values(scen, sp.gains)
    with Evaluator(0, fast=False) as ev:
        a = _evaluate(ev, cfg, scen, plain, vals, sp.report)
        b = _evaluate(ev, cfg, scen, sp, vals, sp.report)
    assert a.margin is None and b.margin["changes"] == 4
    assert b.value == pytest.approx(a.value + 0.5 * b.margin["worst"])
    assert b.margin["worst"] >= b.margin["nominal"] * 0.5 > 0 and b.flat()["margin.worst"] == b.margin["worst"]
    # invalid gains (every scenario failed): the margin is the penalty too
    bad = _evaluate(Evaluator(0, fast=False), cfg, scen, sp, {**vals, "hlc.kb": -1.0}, sp.report)
    assert bad.value == pytest.approx(10.0 + 0.5 * 10.0)


def test_the_margin_specs_hold_the_aurora_tracker_c1_and_the_margin_checks_gains():
    for case in ("1", "2"):
        sp = load_spec(REPO / "studies" / f"tune_margin_case{case}.yaml")
        assert "hlc.c1" in {g.key for g in sp.gains}
        params = {p.key: p for p in sp.scenarios}
        assert params["sim.tracker_rate"].args["values"] in ([40.0], (40.0,))
        assert params["sim.tracker_noise_mm"].args["values"] in ([0.05], (0.05,))
        assert params["sim.tracker_noise_rad"].args["values"] in ([0.002], (0.002,))
        assert sp.margin is not None and sp.margin.factor == 0.2
        assert set(sp.margin.gains) == {f"hlc.{k}" for k in ("c1", "c2", "ka", "kb", "kc", "d1", "d2")} | {"llc.kp", "llc.kd"}
        assert sp.gain_jitter == 0.2
