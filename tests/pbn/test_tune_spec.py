"""pbn tune without runs: the spec's validation messages, a trial's score (aggregates, failures,
constraints), the gains and scenarios checked against the base config, CMA-ES resumed."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from pbn.config import load_config
from pbn.tune import Objective, parse_spec, score
from pbn.tune.objective import penalty_score
from pbn.tune.scenarios import base_values, check_gains, draw, with_gains
from pbn.tune.spec import load_spec
from pbn.sweep.spec import Success
from pbn_interfaces_py.errors import ConfigError

from tune_helpers import CASE1, DISTURBANCE, PLANT_AND_START, spec_error as _err, tune_spec

REPO = Path(__file__).resolve().parents[2]


def _spec(**extra) -> dict:
    return tune_spec(3, {**DISTURBANCE, **PLANT_AND_START}, **extra)


# ------------------------------------------------------------------ the spec
def test_a_valid_spec_and_its_defaults():
    sp = parse_spec(_spec())
    assert [g.key for g in sp.gains] == ["hlc.kb", "llc.kp"] and sp.gains[0].log and sp.gains[1].relative
    assert sp.gains[1].column == "llc.kp[rel]"
    assert sp.n == 3 and sp.scenario_seed == 3 and [p.key for p in sp.scenarios][0] == "disturbance.scale"
    assert sp.objective == Objective() and sp.objective.describe() == "mean of position_error_mm.rms"
    assert (sp.trials, sp.sampler, sp.seed, sp.baseline) == (3, "tpe", 0, True)
    assert (sp.validate_n, sp.validate_seed) == (3, 1003)  # default: as many fresh scenarios, seed + 1000
    assert parse_spec(_spec(validate=5)).validate_n == 5
    # trials, description, validate and report do not change the study; the objective does
    assert parse_spec(_spec(trials=50, description="x", validate=0)).identity() == sp.identity()
    assert parse_spec(_spec(objective={"aggregate": "max"})).identity() != sp.identity()


def test_shipped_specs_parse():
    for case in ("1", "2"):
        sp = load_spec(REPO / "studies" / f"tune_case{case}.yaml")
        assert {g.key for g in sp.gains} == {"hlc.c2", "hlc.kb", "hlc.kc", "hlc.d1", "hlc.d2", "llc.kp", "llc.kd",
                                             "llc.lam", "llc.deriv_tau"}
        assert sp.n == 16 and sp.fixed["sim.dt"] == 0.01 and sp.sampler == "tpe"
        base = load_config(REPO / "config" / f"case{case}.yaml")
        scen = draw(base, sp)
        check_gains(base, scen, sp.gains)  # every range's ends make valid configs
        assert len(scen) == 16


@pytest.mark.parametrize("change, key, words", [
    ({"gains": None}, "gains", "non-empty mapping"),
    ({"gains": {"hlc.kb": 5}}, "gains.hlc.kb", "a range {low: L, high: H}"),
    ({"gains": {"hlc.kb": {"low": 5, "high": 2}}}, "gains.hlc.kb.high", "> low (5)"),
    ({"gains": {"hlc.kb": {"low": 0, "high": 2, "log": True}}}, "gains.hlc.kb.low", "> 0 for log: true"),
    ({"gains": {"hlc.kb": {"high": 2}}}, "gains.hlc.kb.low", "required"),
    ({"gains": {"hlc.kb": {"low": 1, "high": 2, "step": 1}}}, "gains.hlc.kb.step", "known keys"),
    ({"bogus": 1}, "bogus", "known spec keys are: gains"),
    ({"scenarios": None}, "scenarios", "required: {n: N"),
    ({"scenarios": {"n": 0, "params": {"sim.seed": {"dist": "randint", "low": 0, "high": 9}}}}, "scenarios.n", "1 <= value"),
    ({"scenarios": {"n": 2, "params": {"sim.seed": {"dist": "gauss"}}}}, "scenarios.params.sim.seed.dist",
     "one of uniform, normal, choice, randint"),
    ({"scenarios": {"n": 2, "params": {}}}, "scenarios.params", "non-empty mapping"),
    ({"objective": {"aggregate": "median"}}, "objective.aggregate", "'mean', 'max', 'quantile'"),
    ({"objective": {"q": 0.5}}, "objective.q", "only with aggregate: quantile"),
    ({"objective": {"aggregate": "quantile", "q": 1.5}}, "objective.q", "value <= 1"),
    ({"objective": {"failure_penalty": 0}}, "objective.failure_penalty", "0 < value"),
    ({"objective": {"constraints": [{"metric": "bound_violations"}]}}, "objective.constraints[0].below",
     "a threshold"),
    ({"objective": {"constraints": {"metric": "x"}}}, "objective.constraints", "a list"),
    ({"sampler": "nsga"}, "sampler", "'tpe', 'random', 'cma'"),
    ({"trials": 0}, "trials", "1 <= value"),
    ({"validate": {"n": -1}}, "validate.n", "0 <= value"),
    ({"report": "position_error_mm.rms"}, "report", "a list of metric names"),
    ({"fixed": {"hlc.kb": 3.0}}, "fixed.hlc.kb", "only one of gains, fixed, scenarios.params (also in gains)"),
    ({"gains": {"disturbance.scale": {"low": 1, "high": 2}}}, "scenarios.params.disturbance.scale",
     "only one of gains, fixed, scenarios.params"),
    ({"gains": {"hlc.kb": {"low": 1, "high": 2}}, "sampler": "cma"}, "sampler", "two or more"),
])
def test_spec_errors_name_the_key(change, key, words):
    e = _err(_spec(**change))
    assert e.key == key, str(e)
    assert words in str(e), str(e)


def test_not_a_mapping():
    assert _err([1, 2]).key == "<spec>"


# ------------------------------------------------------------------ gains and scenarios against the config
def test_gains_and_scenarios_checked_against_the_base_config():
    base = load_config(CASE1)
    for gains, key, words in [
        ({"hlc.nope": {"low": 1, "high": 2}}, "gains.hlc.nope", "known keys of 'hlc' are"),
        ({"hlc.epsilon": {"low": 0.05, "high": 2.0}}, "gains.hlc.epsilon.high", "value < 1.5708"),
        ({"llc.kp": {"low": -1.0, "high": 2.0}}, "gains.llc.kp.low", "a value the run config allows"),
    ]:
        sp = parse_spec(_spec(gains=gains))
        with pytest.raises(ConfigError) as ei:
            check_gains(base, draw(base, sp), sp.gains)
        assert ei.value.key == key and words in str(ei.value), str(ei.value)
    # a scenario distribution that draws an invalid config (kmin above kmax) names the scenario
    bad = _spec()
    bad["scenarios"]["params"]["needle.kmin"] = {"dist": "uniform", "low": 1.3, "high": 1.4, "relative": True}
    with pytest.raises(ConfigError) as ei:
        draw(base, parse_spec(bad))
    assert ei.value.key == "scenarios.params" and "scenario 0 (" in str(ei.value), str(ei.value)
    bad["scenarios"]["params"]["needle.kmin"] = {"dist": "uniform", "low": 1, "high": 1.1, "relative": True}
    bad["scenarios"]["params"]["needle.nope"] = {"dist": "uniform", "low": 1, "high": 1.1}
    with pytest.raises(ConfigError) as ei:
        draw(base, parse_spec(bad))
    assert ei.value.key == "scenarios.params.needle.nope", str(ei.value)


def test_scenarios_are_drawn_once_and_gains_go_on_top():
    base = load_config(CASE1)
    sp = parse_spec(_spec())
    a, b = draw(base, sp), draw(base, sp)
    assert a.ids == b.ids and len(set(a.ids)) == 3  # deterministic, distinct
    assert draw(base, sp, seed=4).ids != a.ids
    assert base_values(a, sp.gains) == {"hlc.kb": base.hlc.kb, "llc.kp": 1.0}
    cfgs = with_gains(a, sp.gains, {"hlc.kb": 3.0, "llc.kp": 1.5})
    for c, r in zip(cfgs, a.runs):
        assert c["hlc"]["kb"] == 3.0 and c["llc"]["kp"] == pytest.approx(1.5 * base.llc.kp)  # 1.5 x the base's
        assert c["disturbance"]["scale"] == r.config["disturbance"]["scale"] and c["sim"]["dt"] == 0.01
    assert a.runs[0].config["hlc"]["kb"] == base.hlc.kb  # the scenarios themselves are untouched


# ------------------------------------------------------------------ the score
def _row(v, status="ok", viol=0, **kw):
    return {"status": status, "error": "" if status == "ok" else "PathError: too curved",
            "position_error_mm.rms": v, "bound_violations": viol, **kw}


def test_aggregates():
    rows = [_row(0.1), _row(0.2), _row(0.3), _row(0.4)]
    assert score(rows, Objective()).value == pytest.approx(0.25)
    assert score(rows, Objective(aggregate="max")).value == pytest.approx(0.4)
    assert score(rows, Objective(aggregate="quantile", q=0.5)).value == pytest.approx(0.25)
    assert score(rows, Objective(aggregate="quantile", q=1.0)).value == pytest.approx(0.4)
    s = score(rows, Objective(), ("position_error_mm.rms", "bound_violations"))
    assert s.aggregates["position_error_mm.rms"] == {"mean": pytest.approx(0.25), "max": 0.4}
    assert s.flat()["position_error_mm.rms.max"] == 0.4 and s.failed == s.infeasible == 0


def test_failures_and_constraints_count_as_the_penalty():
    obj = Objective(failure_penalty=5.0, constraints=(Success("bound_violations", below=1),))
    rows = [_row(0.2), _row(float("nan")), _row(None, status="failed"), _row(0.1, viol=3), _row(50.0)]
    s = score(rows, obj)
    # failed run, non-finite metric: the penalty; a broken constraint: the penalty; 50 is capped at it
    assert s.values == (0.2, 5.0, 5.0, 5.0, 5.0)
    assert (s.failed, s.infeasible) == (2, 1)
    assert s.value == pytest.approx((0.2 + 4 * 5.0) / 5)
    assert "PathError: too curved" in s.errors and any("not a finite number" in e for e in s.errors)
    # the reported aggregates are over the runs that finished (the broken constraint's too)
    assert s.aggregates["position_error_mm.rms"]["max"] == 50.0
    assert s.aggregates["bound_violations"]["max"] == 3
    assert score([], obj).value == 5.0
    p = penalty_score(obj, 4, "invalid gains: x")
    assert p.value == 5.0 and p.failed == 4 and p.errors == ("invalid gains: x",)
    assert math.isnan(float("nan")) and p.aggregates["position_error_mm.rms"]["mean"] is None


# ------------------------------------------------------------------ CMA-ES through pycma, resumed
def test_cma_sampler_resumes_where_it_stopped():
    import optuna

    from pbn.tune.sampler import CmaSampler, distributions

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sp = parse_spec(_spec(sampler="cma"))
    dists = distributions(sp.gains)

    def f(p):
        return (math.log(p["hlc.kb"]) + 1.6) ** 2 + (p["llc.kp"] - 1.7) ** 2  # kb = 0.2, inside the range

    def run(study, n):
        for _ in range(n):
            t = study.ask(dists)
            assert 0.05 <= t.params["hlc.kb"] <= 0.6 and 0.5 <= t.params["llc.kp"] <= 2.0
            study.tell(t, f(t.params))

    start = {"hlc.kb": 0.5, "llc.kp": 1.0}
    whole = optuna.create_study(sampler=CmaSampler(sp.gains, start, seed=3))
    run(whole, 14)
    part = optuna.create_study(sampler=CmaSampler(sp.gains, start, seed=3))
    run(part, 8)
    part.sampler = CmaSampler(sp.gains, start, seed=3)  # a new process: the strategy is rebuilt from the trials
    run(part, 6)
    assert [t.params for t in part.trials] == [t.params for t in whole.trials]
    assert whole.best_value < f(start)  # and it does optimise


def test_no_baseline_trial_for_a_base_value_outside_its_range():
    import optuna

    from pbn.tune.study import _enqueue_baseline

    said = []
    study = optuna.create_study()
    sp = parse_spec(_spec(gains={"hlc.kb": {"low": 6, "high": 10}}))
    _enqueue_baseline(study, sp, {"hlc.kb": 5.0}, said.append)
    assert not study.trials and "hlc.kb = 5 is outside [6, 10]" in said[0]
    _enqueue_baseline(study, parse_spec(_spec()), {"hlc.kb": 0.3, "llc.kp": 1.0}, said.append)
    assert len(study.trials) == 1 and study.trials[0].user_attrs == {"baseline": True}


def test_gain_jitter_multiplies_each_scenarios_gains_by_a_fixed_factor_within_the_bound():
    """gain_jitter (margin): every scenario holds one factor per gain in [1 - j, 1 + j], drawn once."""
    base = load_config(REPO / "config" / "case1.yaml")
    sp = parse_spec(_spec(gain_jitter=0.2))
    scen, again = draw(base, sp), draw(base, sp)
    assert scen.jitter == again.jitter and len(scen.jitter) == len(scen)
    cfgs = with_gains(scen, sp.gains, {g.key: 2.0 for g in sp.gains})
    for c, jit in zip(cfgs, scen.jitter):
        assert all(0.8 <= f <= 1.2 for f in jit.values())
        assert c["hlc"]["kb"] == pytest.approx(2.0 * jit["hlc.kb"])
        assert c["llc"]["kp"] == pytest.approx(2.0 * jit["llc.kp"] * base.llc.kp)  # relative: of the base's
    assert len({round(j[sp.gains[0].key], 9) for j in scen.jitter}) == len(scen)
    assert parse_spec(_spec()).identity() != sp.identity()


@pytest.mark.parametrize("bad", [-0.1, 1.0, "x", True])
def test_gain_jitter_out_of_range_names_the_key(bad):
    with pytest.raises(ConfigError) as exc:
        parse_spec(_spec(gain_jitter=bad))
    assert "gain_jitter" in str(exc.value)
