"""pbn tune end to end on a tiny study (2 gains, 2 scenarios, 5 s at dt = 0.01): every output,
a resume to a larger trial count, the scenarios reused, a changed spec refused, Ctrl-C."""

from __future__ import annotations

import copy
import csv
import json
import os
import signal
from pathlib import Path

import pytest
import yaml

from pbn.cli import main
from pbn.config import load_config
from pbn.tune import Evaluator, tune
from pbn_interfaces_py.errors import ConfigError

from tune_helpers import CASE1, DISTURBANCE, PLANT_AND_START, tune_spec

REPO = Path(__file__).resolve().parents[2]
SPEC = tune_spec(2, {**DISTURBANCE, **PLANT_AND_START}, trials=3, validate=2, objective={
    "metric": "position_error_mm.rms", "constraints": [{"metric": "bound_violations", "below": 1}]})


def _write_spec(path: Path, spec: dict) -> Path:
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def _trials(out: Path) -> list[dict]:
    with (out / "trials.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def _ran(counter: Path) -> int:
    return len(counter.read_text().split()) if counter.exists() else 0


def _study(out: Path, name: str):
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    return optuna.load_study(study_name=name, storage=JournalStorage(JournalFileBackend(str(out / "journal.log"))))


@pytest.mark.slow  # 6-13 s (3 + 2 trials, the validation and three output writes; the machine's load)
def test_tiny_tune_writes_every_output_and_resumes(tmp_path, monkeypatch):
    counter = tmp_path / "runs.txt"
    monkeypatch.setenv("PBN_SWEEP_COUNTER", str(counter))  # one line per executed run (pbn.sweep.run_one)
    spec = _write_spec(tmp_path / "spec.yaml", SPEC)
    out = tmp_path / "out"
    r = tune(CASE1, spec, out, workers=0, quiet=True, fast=False, argv=["tune", "--spec", str(spec)])
    assert (r.trials, r.target, r.ran, r.stopped) == (3, 3, 3, False)
    assert _ran(counter) == 3 * 2 + 2 * 2  # 3 trials x 2 scenarios, then the best and the base on 2 fresh ones
    for f in ("journal.log", "tune.json", "scenarios.json", "trials.csv", "history.png", "best.yaml", "summary.json"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    rows = _trials(out)
    assert [int(x["trial"]) for x in rows] == [0, 1, 2] and {x["state"] for x in rows} == {"complete"}
    assert rows[0]["baseline"] == "True" and float(rows[0]["hlc.kb"]) == load_config(CASE1).hlc.kb and float(rows[0]["llc.kp[rel]"]) == 1.0
    for x in rows:
        assert 0 < float(x["objective"]) < 10 and x["failed"] == "0" and x["infeasible"] == "0"
        assert float(x["position_error_mm.rms.max"]) >= float(x["position_error_mm.rms.mean"]) > 0
        assert float(x["wall_s"]) > 0 and x["backend"] == "serial"
    best = min(rows, key=lambda x: float(x["objective"]))
    assert float(rows[-1]["best_so_far"]) == float(best["objective"]) == pytest.approx(r.best_value)
    # best.yaml: the base config (not `fixed`) with the best gains, marked, under its provenance
    text = (out / "best.yaml").read_text()
    cfg = load_config(out / "best.yaml")
    assert cfg.hlc.kb == pytest.approx(float(best["hlc.kb"]))
    assert cfg.llc.kp == pytest.approx(load_config(CASE1).llc.kp * float(best["llc.kp[rel]"]))
    assert cfg.sim.dt == load_config(CASE1).sim.dt and cfg.sim.duration == 120.0
    head = [ln for ln in text.splitlines() if ln.startswith("#")]
    for words in ("gains TUNED by `pbn tune`", f"sha256 {__import__('hashlib').sha256(spec.read_bytes()).hexdigest()}",
                  f"study        {r.study}", f"best trial   {r.best_trial} of 3 finished",
                  "over 2 scenarios (seed 3)", "baseline     trial 0", "validation   2 fresh scenarios (seed 1003)",
                  "sim.dt = 0.01", "git ", "command      pbn tune --spec"):
        assert any(words in ln for ln in head), words
    assert any(ln.startswith("  kb: ") and "# TUNED (pbn tune" in ln for ln in text.splitlines())
    s = json.loads((out / "summary.json").read_text())
    assert s["complete"] and s["trials"] == 3 and s["best"]["trial"] == r.best_trial
    assert s["validation"]["scenarios"] == 2 and s["validation"]["best"] > 0 and s["validation"]["base"] > 0
    assert s["baseline"]["trial"] == 0 and s["wall_per_trial_s"]["median"] > 0
    scenarios = (out / "scenarios.json").read_text()
    assert len(json.loads(scenarios)) == 2

    # the same command with --trials 5 continues to 5 trials (2 more), on the same scenarios
    before = _ran(counter)
    assert main(["tune", "--config", str(CASE1), "--spec", str(spec), "--out", str(out), "--trials", "5",
                 "--workers", "0", "--validate", "0", "--no-fast", "--quiet"]) == 0
    assert _ran(counter) - before == 2 * 2
    rows = _trials(out)
    assert [int(x["trial"]) for x in rows] == [0, 1, 2, 3, 4]
    assert (out / "scenarios.json").read_text() == scenarios
    study = _study(out, r.study)
    assert len({t.user_attrs["scenarios"] for t in study.trials}) == 1  # every trial saw the same scenarios
    assert len({(t.params["hlc.kb"], t.params["llc.kp"]) for t in study.trials}) == 5  # no draw repeated
    # and once done, rerunning runs nothing (the validation is reused when the best has not changed)
    before = _ran(counter)
    r3 = tune(CASE1, spec, out, trials=5, workers=0, quiet=True, fast=False, validate=0, figures=False)
    assert r3.ran == 0 and _ran(counter) == before and r3.trials == 5


def test_a_changed_spec_is_refused_and_force_starts_over(tmp_path, capsys):
    out = tmp_path / "out"
    spec = _write_spec(tmp_path / "spec.yaml", {**SPEC, "trials": 1, "validate": 0})
    tune(CASE1, spec, out, workers=0, quiet=True, fast=False)
    changed = copy.deepcopy(SPEC)
    changed.update(trials=1, validate=0)
    changed["objective"]["aggregate"] = "max"
    spec2 = _write_spec(tmp_path / "spec2.yaml", changed)
    with pytest.raises(ConfigError) as ei:
        tune(CASE1, spec2, out, workers=0, quiet=True, fast=False)
    e = ei.value
    assert e.key == "--out" and "a different spec or base config" in str(e) and "--force" in str(e)
    assert "changed: spec.objective" in str(e), str(e)
    before = (out / "journal.log").read_bytes()
    args = ["tune", "--config", str(CASE1), "--spec", str(spec2), "--out", str(out), "--workers", "0", "--no-fast",
            "--quiet"]
    assert main(args) == 2
    assert "holds study tune-" in capsys.readouterr().err
    assert (out / "journal.log").read_bytes() == before  # nothing was touched
    # another base config is another study too
    with pytest.raises(ConfigError):
        tune(REPO / "config" / "case2.yaml", spec, out, workers=0, quiet=True, fast=False)
    assert main(args + ["--force"]) == 0
    rows = _trials(out)
    assert len(rows) == 1 and rows[0]["trial"] == "0"
    assert "max of position_error_mm.rms" in json.loads((out / "summary.json").read_text())["objective"]


def test_ctrl_c_stops_after_the_current_trial(tmp_path, monkeypatch):
    spec = _write_spec(tmp_path / "spec.yaml", {**SPEC, "trials": 4, "validate": 0})
    out = tmp_path / "out"
    real = Evaluator.evaluate
    calls = []

    def interrupted(self, configs):
        rows = real(self, configs)
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C during trial 1
        return rows

    monkeypatch.setattr(Evaluator, "evaluate", interrupted)
    r = tune(CASE1, spec, out, workers=0, quiet=True, fast=False)
    assert r.stopped and r.trials == 2 and r.ran == 2
    assert len(_trials(out)) == 2 and (out / "best.yaml").is_file()
    assert "incomplete" in (out / "best.yaml").read_text()
    assert not json.loads((out / "summary.json").read_text())["complete"]
    monkeypatch.setattr(Evaluator, "evaluate", real)
    _study(out, r.study).ask()  # a process killed in a trial leaves it running in the journal
    said = []
    r = tune(CASE1, spec, out, workers=0, quiet=True, fast=False, log=said.append)
    assert not r.stopped and r.trials == 4 and r.ran == 2
    assert any("trial 2 was cut short earlier; recorded as failed (not counted)" in s for s in said), said
    assert [x["state"] for x in _trials(out)] == ["complete", "complete", "fail", "complete", "complete"]
    # the same spec and config, but scenarios that resolve differently (pbn changed): a warning, not a refusal
    rec = json.loads((out / "scenarios.json").read_text())
    rec[0]["run_id"] = "000000000000"
    (out / "scenarios.json").write_text(json.dumps(rec))
    said.clear()
    assert tune(CASE1, spec, out, workers=0, quiet=True, fast=False, log=said.append).ran == 0
    assert any("scenarios' resolved configs differ" in s for s in said), said


def test_unknown_metric_refused_before_anything_is_written(tmp_path):
    bad = copy.deepcopy(SPEC)
    bad["objective"]["metric"] = "position_error_mm.median"
    with pytest.raises(ConfigError) as ei:
        tune(CASE1, bad, tmp_path / "out", workers=0, quiet=True, fast=False)
    assert ei.value.key == "objective.metric" and "position_error_mm.rms" in str(ei.value)
    bad = copy.deepcopy(SPEC)
    bad["objective"]["constraints"][0]["metric"] = "violations"
    with pytest.raises(ConfigError) as ei:
        tune(CASE1, bad, tmp_path / "out", workers=0, quiet=True, fast=False)
    assert ei.value.key == "objective.constraints[0].metric"
    assert not (tmp_path / "out").exists()


@pytest.mark.graph  # worker processes
def test_the_process_pool_gives_the_serial_rows(tmp_path):
    from pbn.tune.scenarios import draw, with_gains
    from pbn.tune.spec import parse_spec

    base = load_config(CASE1)
    sp = parse_spec(SPEC)
    cfgs = with_gains(draw(base, sp), sp.gains, {"hlc.kb": 4.0, "llc.kp": 1.2})
    cfgs.append({**cfgs[0], "needle": {**cfgs[0]["needle"], "kmax": 0.005}})  # infeasible: a failed row
    with Evaluator(0, fast=False) as serial, Evaluator(2, fast=False) as pool:
        a, b = serial.evaluate(cfgs), pool.evaluate(cfgs)
        assert pool.evaluate(cfgs[:2])[0]["run_id"] == a[0]["run_id"]  # the pool is kept across trials
    strip = lambda rows: [{k: v for k, v in r.items() if k not in ("wall_s", "insertion_wall_time_s",  # noqa: E731
                                                                  "real_time_factor")} for r in rows]
    assert strip(a) == strip(b)
    assert [r["status"] for r in a] == ["ok", "ok", "failed"]
