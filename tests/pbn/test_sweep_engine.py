"""pbn sweep's batch mode (the default engine "auto"): runs grouped in batches, the ones the
compiled chain (pbn_fast) covers stepped together, the others in pbn.loop.run; the same rows as
the per-run path (--engine python), resumable in the middle of a batch."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from pbn.cli import main
from pbn.sweep import TIMING_COLUMNS, sweep
from pbn_interfaces_py.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
PAPER1 = REPO / "config" / "paper_case1.yaml"  # covered by the compiled chain (no estimator)


def _spec(n=3, grid=None, **extra):
    spec = {"fixed": {"sim.dt": 0.01, "sim.duration": 12.0},
            "grid": grid or {"llc.mode": ["pd", "adaptive"]},
            "random": {"n": n, "seed": 11, "params": {
                "disturbance.scale": {"dist": "uniform", "low": 0.5, "high": 2.0},
                # below a factor 0.951 the paper path is infeasible: a failed row (PathError) on both paths
                "needle.kmax": {"dist": "uniform", "low": 0.9, "high": 1.1, "relative": True},
                "sim.tracker_noise_mm": {"dist": "uniform", "low": 0.0, "high": 0.02},
                "sim.initial_error": {"dist": "normal", "mean": 1.0, "std": 0.2, "relative": True},
                "sim.seed": {"dist": "randint", "low": 0, "high": 1000}}}}
    spec.update(extra)
    return spec


def _rows(out: Path) -> dict[str, dict]:
    with (out / "runs.csv").open(newline="") as f:
        return {r["run_id"]: {c: v for c, v in r.items() if c not in TIMING_COLUMNS} for r in csv.DictReader(f)}


def _sweep(out, spec, **kw):
    return sweep(PAPER1, spec, out, quiet=True, figures=False, log=lambda s: None, **kw)


def test_batches_give_the_rows_of_the_per_run_path(tmp_path):
    # a grid with a backend the chain does not cover: each batch mixes compiled and Python runs
    spec = _spec(n=4, grid={"llc.mode": ["pd", "adaptive"], "allocator.backend": ["closed_form", "qpsolvers"]})
    ref = _sweep(tmp_path / "python", spec, workers=0, engine="python")
    new = _sweep(tmp_path / "auto", spec, workers=0, batch=5)  # the default engine; 16 runs in 4 batches
    assert ref.engines.counts == {"python": 16}
    assert new.engines.counts == {"fast": 8, "python": 8}
    assert list(new.engines.reasons) == ["allocator.backend = 'qpsolvers': the kernel implements 'closed_form'"]
    a, b = _rows(tmp_path / "python"), _rows(tmp_path / "auto")
    assert len(a) == 16 and a == b  # same run ids, same metrics (repr of every float), same errors
    status = [r["status"] for r in a.values()]
    assert "ok" in status and "failed" in status  # (the kmax samples below 0.951)
    assert all("PathError" in r["error"] for r in a.values() if r["status"] == "failed")
    assert float(next(r for r in a.values() if r["status"] == "ok")["position_error_mm.final"]) > 0


@pytest.mark.graph
def test_batches_on_a_local_cluster_give_the_rows_of_the_per_run_path(tmp_path):
    spec = _spec(n=4, grid={"allocator.backend": ["closed_form", "qpsolvers"]})
    _sweep(tmp_path / "python", spec, workers=0, engine="python")
    r = _sweep(tmp_path / "local", spec, workers=2, batch=3)  # tasks: batches of 3 (and 1), 4 single runs
    assert r.engines.counts == {"fast": 4, "python": 4}
    assert _rows(tmp_path / "python") == _rows(tmp_path / "local")


def test_resume_in_the_middle_of_a_batch(tmp_path, monkeypatch):
    from pbn.sweep import store

    counter = tmp_path / "executed.txt"
    monkeypatch.setenv("PBN_SWEEP_COUNTER", str(counter))
    spec, out = _spec(n=4), tmp_path / "out"
    real_add, seen = store.RunsCsv.add, []

    def add(self, row):  # Ctrl-C after the batch's third row reached runs.csv
        if row.get("status") != "invalid" and len(seen) == 3:
            raise KeyboardInterrupt
        seen.append(row["run_id"])
        real_add(self, row)

    monkeypatch.setattr(store.RunsCsv, "add", add)
    with pytest.raises(KeyboardInterrupt):
        _sweep(out, spec, workers=0, batch=8)
    monkeypatch.setattr(store.RunsCsv, "add", real_add)
    first = _rows(out)
    assert list(first) == seen and len(first) == 3  # the rows streamed as the batch produced them
    counter.unlink()
    again = _sweep(out, spec, workers=0, batch=8)
    assert again.skipped == 3 and len(again.executed) == 5 and not set(again.executed) & set(first)
    assert sorted(counter.read_text().split()) == sorted(again.executed)  # the recorded runs did not run again
    rows = _rows(out)
    assert len(rows) == 8 and all(rows[k] == v for k, v in first.items())
    _sweep(tmp_path / "python", spec, workers=0, engine="python")
    assert rows == _rows(tmp_path / "python")


def test_runs_the_kernel_leaves_early_are_redone_in_python(tmp_path):
    fixed = {"sim.dt": 0.01, "sim.duration": 12.0, "sim.tracker_noise_mm": 0.05, "safety.max_jump_mm": 0.15}
    spec = {"fixed": fixed, "grid": {"sim.seed": [1, 2, 3]}}
    ref = _sweep(tmp_path / "python", spec, workers=0, engine="python")
    new = _sweep(tmp_path / "auto", spec, workers=0)
    assert new.engines.counts["redone"] >= 1 and "pose gate" in next(
        w for e, w in new.engines.by_run.values() if e == "redone")
    assert "redone in the Python loop" in new.engines.line() and ref.ok == new.ok and ref.failed == new.failed
    assert _rows(tmp_path / "python") == _rows(tmp_path / "auto")


def test_engine_fast_refuses_a_run_the_chain_does_not_cover(tmp_path, capsys):
    spec = _spec(n=1, grid={"allocator.backend": ["closed_form", "qpsolvers"]})
    with pytest.raises(ConfigError) as exc:
        _sweep(tmp_path / "a", spec, workers=0, engine="fast")
    assert "'--engine'" in str(exc.value) and "allocator.backend = 'qpsolvers'" in str(exc.value)
    assert _rows(tmp_path / "a") == {}  # nothing ran
    ok = _sweep(tmp_path / "b", _spec(n=1), workers=0, engine="fast")
    assert ok.engines.counts == {"fast": 2}


def test_cli_engine_and_batch(tmp_path, capsys):
    import yaml

    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(_spec(n=2)))
    base = ["sweep", "--config", str(PAPER1), "--spec", str(spec), "--workers", "0", "--quiet", "--no-figures"]
    assert main(base + ["--out", str(tmp_path / "a"), "--batch", "3"]) == 0
    err = capsys.readouterr().err
    assert "in-process, 4 in batches of up to 3 runs on the compiled chain" in err
    assert "4 runs on the compiled chain, 0 in the Python loop" in err
    assert main(base + ["--out", str(tmp_path / "b"), "--engine", "python"]) == 0
    assert "4 in the Python loop (--engine python: 4)" in capsys.readouterr().err
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b")
    assert main(base + ["--out", str(tmp_path / "c"), "--batch", "0"]) == 2
    assert "'--batch'" in capsys.readouterr().err
