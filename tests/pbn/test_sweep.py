"""pbn sweep: spec validation, deterministic rows across executors, resume, failed runs."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import yaml

from pbn.cli import main
from pbn.sweep import TIMING_COLUMNS, load_spec, parse_spec, sweep
from pbn_interfaces_py.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
CASE1 = REPO / "config" / "case1.yaml"
FIXED = {"sim.dt": 0.01, "sim.duration": 5.0}


def _spec(n=3, **extra):
    spec = {"fixed": dict(FIXED), "grid": {"llc.mode": ["pd", "adaptive"]},
            "random": {"n": n, "seed": 7, "params": {
                "disturbance.scale": {"dist": "uniform", "low": 0.5, "high": 2.0},
                "sim.tracker_noise_mm": {"dist": "uniform", "low": 0.0, "high": 0.02},
                "sim.initial_error": {"dist": "normal", "mean": 1.0, "std": 0.2, "relative": True},
                "sim.seed": {"dist": "randint", "low": 0, "high": 1000}}}}
    spec.update(extra)
    return spec


def _rows(out: Path) -> dict[str, dict]:
    with (out / "runs.csv").open(newline="") as f:
        return {r["run_id"]: r for r in csv.DictReader(f)}


def _strip(rows: dict[str, dict]) -> dict[str, dict]:
    return {k: {c: v for c, v in r.items() if c not in TIMING_COLUMNS} for k, r in rows.items()}


@pytest.mark.graph
def test_executors_give_identical_rows(tmp_path):
    from dask.distributed import LocalCluster

    spec = _spec()
    a = sweep(CASE1, spec, tmp_path / "serial", executor="serial", quiet=True, figures=False)
    assert a.planned == 6 and len(a.executed) == 6 and a.ok == 6
    with LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0") as cluster:
        b = sweep(CASE1, spec, tmp_path / "cluster", scheduler=cluster.scheduler_address, quiet=True, figures=False)
    assert len(b.executed) == 6
    c = sweep(CASE1, spec, tmp_path / "local", workers=2, quiet=True)
    ra, rb, rc = (_strip(_rows(tmp_path / d)) for d in ("serial", "cluster", "local"))
    assert len(ra) == 6 and ra == rb == rc
    assert {r["status"] for r in ra.values()} == {"ok"}
    assert float(next(iter(ra.values()))["position_error_mm.final"]) > 0
    # same random samples for both LLC modes (paired), different between samples
    assert len({r["disturbance.scale"] for r in ra.values()}) == 3
    assert c.figures and all(f.is_file() for f in c.figures)
    s = c.summary
    assert s["runs_ok"] == 6 and set(s["by_llc_mode"]) == {"pd", "adaptive"}
    assert (tmp_path / "local" / "summary.json").is_file()


def test_resume_skips_finished_runs(tmp_path, monkeypatch):
    counter = tmp_path / "executed.txt"
    monkeypatch.setenv("PBN_SWEEP_COUNTER", str(counter))
    out = tmp_path / "out"
    spec = _spec()
    first = sweep(CASE1, spec, out, workers=0, limit=2, quiet=True, figures=False)
    assert len(first.executed) == 2
    before = _rows(out)
    assert set(before) == set(first.executed)
    # an interrupt in the middle of a row leaves a partial last line: it is dropped and redone
    with (out / "runs.csv").open("a") as f:
        f.write("deadbeef0000,ok,,0.1,pd")
    second = sweep(CASE1, spec, out, workers=0, quiet=True, figures=False)
    assert second.skipped == 2 and len(second.executed) == 4
    assert not set(second.executed) & set(first.executed)
    ran = counter.read_text().split()
    assert len(ran) == 6 and len(set(ran)) == 6  # nothing ran twice
    after = _rows(out)
    assert len(after) == 6 and "deadbeef0000" not in after
    for rid, row in before.items():
        assert after[rid] == row  # finished rows untouched (same wall times)
    third = sweep(CASE1, spec, out, workers=0, quiet=True, figures=False)
    assert third.executed == [] and third.skipped == 6


def test_failed_run_is_recorded_and_sweep_continues(tmp_path):
    # Kmax -10 % makes the paper path infeasible (needs 0.01427 1/mm): build_path raises PathError
    spec = {"fixed": dict(FIXED), "grid": {"needle.kmax": {"values": [0.9, 1.0], "relative": True},
                                           "llc.mode": ["pd"]}}
    r = sweep(CASE1, spec, tmp_path, workers=0, quiet=True)
    rows = list(_rows(tmp_path).values())
    by = {float(x["needle.kmax[rel]"]): x for x in rows}
    assert by[0.9]["status"] == "failed" and "PathError" in by[0.9]["error"] and "Kmax" in by[0.9]["error"]
    assert by[1.0]["status"] == "ok" and by[1.0]["error"] == ""
    assert r.ok == 1 and r.failed == 1 and r.summary["failures_by_error"] == {"PathError": 1}


def test_invalid_combination_recorded_or_refused(tmp_path):
    grid = {"needle.kmin": [0.0125, 0.016], "llc.mode": ["pd"]}  # 0.016 > kmax = 0.015
    with pytest.raises(ConfigError) as exc:
        sweep(CASE1, {"fixed": dict(FIXED), "grid": grid}, tmp_path / "a", workers=0, quiet=True)
    assert "grid.needle.kmin" in str(exc.value) and "on_invalid" in str(exc.value)
    assert not (tmp_path / "a" / "runs.csv").exists()  # refused before any run
    r = sweep(CASE1, {"fixed": dict(FIXED), "grid": grid, "on_invalid": "record"}, tmp_path / "b", workers=0,
              quiet=True, figures=False)
    st = sorted(x["status"] for x in _rows(tmp_path / "b").values())
    assert st == ["invalid", "ok"] and len(r.executed) == 1


@pytest.mark.parametrize("mutate, key", [
    (lambda s: s.update(grdi={}), "grdi"),
    (lambda s: s["random"].update(n=0), "random.n"),
    (lambda s: s["random"]["params"]["disturbance.scale"].update(dist="gauss"), "random.params.disturbance.scale.dist"),
    (lambda s: s["random"]["params"]["disturbance.scale"].update(lo=1), "random.params.disturbance.scale.lo"),
    (lambda s: s["random"]["params"]["disturbance.scale"].update(high=0.1), "random.params.disturbance.scale.high"),
    (lambda s: s["random"]["params"]["sim.seed"].pop("high"), "random.params.sim.seed.high"),
    (lambda s: s["grid"].update({"llc.mode": []}), "grid.llc.mode"),
    (lambda s: s.update(success={"metric": "position_error_mm.final"}), "success.below"),
    (lambda s: s.update(on_invalid="skip"), "on_invalid"),
    (lambda s: s["grid"].update({"needle.kmx": [0.01]}), "grid.needle.kmx"),
    (lambda s: s["fixed"].update({"sim.dtt": 0.01}), "fixed.sim.dtt"),
    (lambda s: s["fixed"].update({"sim.dt": 5.0}), "fixed.sim.dt"),
    (lambda s: s["grid"].update({"llc.mode": ["pd", "fuzzy"]}), "grid.llc.mode"),
    (lambda s: s["grid"].update({"hlc.kb": {"values": [1.0], "relative": True}, "llc.mode": ["pd"]})
     or s["random"]["params"].update({"hlc.kb": {"dist": "uniform", "low": 1, "high": 2}}), "hlc.kb"),
    (lambda s: s.update(success={"metric": "position_error_mm.finale", "below": 0.1}), "success.metric"),
])
def test_spec_errors_name_the_key(tmp_path, mutate, key):
    spec = _spec()
    mutate(spec)
    with pytest.raises(ConfigError) as exc:
        sweep(CASE1, spec, tmp_path, workers=0, quiet=True)
    assert key in str(exc.value), str(exc.value)
    assert not (tmp_path / "runs.csv").exists()


def test_study_spec_and_cli(tmp_path, capsys):
    spec = load_spec(REPO / "studies" / "robustness.yaml")
    assert spec.n == 500 and [p.values for p in spec.grid] == [("pd", "adaptive")]
    assert spec.fixed["sim.dt"] == 0.01
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"grid": {"needle.kmax": "0.015"}}))
    assert main(["sweep", "--config", str(CASE1), "--spec", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "grid.needle.kmax" in capsys.readouterr().err
    small = tmp_path / "small.yaml"
    small.write_text(yaml.safe_dump({"fixed": {"sim.dt": 0.01, "sim.duration": 2.0},
                                     "grid": {"llc.mode": ["pd", "adaptive"]}}))
    assert main(["sweep", "--config", str(CASE1), "--spec", str(small), "--out", str(tmp_path / "o"),
                 "--workers", "0", "--quiet", "--no-figures"]) == 0
    assert "llc pd" in capsys.readouterr().out
    assert parse_spec({"grid": {"llc.mode": ["pd"]}}).metric == "position_error_mm.final"


def test_workers_without_dask_name_the_extra_to_install(monkeypatch):
    import sys

    from pbn._optional import MissingExtraError
    from pbn.sweep.study import _executor

    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # as if the sweep extra were not installed
    with pytest.raises(MissingExtraError, match=r"pbn\[sweep\]"):
        _executor("local", 2, None)
    assert _executor("serial", 0, None) == "serial"  # serial runs need no dask


def test_a_billion_run_grid_is_refused_at_once_naming_the_size(tmp_path, capsys):
    grid = {k: {"values": [0.9 + 0.01 * i for i in range(10)], "relative": True}
            for k in ("hlc.kb", "hlc.kc", "hlc.ka", "hlc.c1", "hlc.d1", "hlc.d2", "llc.kp", "llc.kd", "llc.gamma")}
    spec = tmp_path / "huge.yaml"
    spec.write_text(yaml.safe_dump({"fixed": FIXED, "grid": grid}))
    assert main(["sweep", "--config", str(CASE1), "--spec", str(spec), "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "'grid'" in err and "1e+09 runs" in err and "at most 100000 runs, or --limit N" in err
    assert not (tmp_path / "o").exists()


def test_random_n_of_a_billion_with_limit_streams_the_plan_and_runs_only_the_limit(tmp_path, capsys):
    spec = tmp_path / "huge.yaml"
    spec.write_text(yaml.safe_dump({"fixed": {"sim.dt": 0.01, "sim.duration": 0.1}, "random": {
        "n": 1e9, "seed": 1, "params": {"disturbance.scale": {"dist": "uniform", "low": 0.5, "high": 2.0}}}}))
    args = ["sweep", "--config", str(CASE1), "--spec", str(spec), "--out", str(tmp_path / "o"), "--workers", "0",
            "--quiet", "--no-figures"]
    assert main(args) == 2 and "'random.n'" in capsys.readouterr().err  # without --limit: refused at once
    assert main(args + ["--limit", "2"]) == 0
    assert len(_rows(tmp_path / "o")) == 2
    assert main(args + ["--limit", "1"]) == 0  # resumes: the first two are skipped, the third runs
    rows = _rows(tmp_path / "o")
    assert len(rows) == 3 and len({r["disturbance.scale"] for r in rows.values()}) == 3
    assert "2 of 3 runs already in" in capsys.readouterr().err  # (the 3 it walked of the plan)
