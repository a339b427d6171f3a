"""`pbn simulate --engine auto|fast|python`: the compiled chain (pbn_fast) where it is exact, the
Python loop otherwise; the same metrics.json either way, and one line saying which path ran."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pbn.cli import main
from pbn.sweep import TIMING_COLUMNS

REPO = Path(__file__).resolve().parents[2]


def _config(tmp_path: Path, name: str, extra: str = "") -> Path:
    p = tmp_path / f"{name}.yaml"
    p.write_text(f"extends: {REPO / 'config' / 'paper_case1.yaml'}\nsim: {{duration: 12.0}}\n{extra}")
    return p


def _metrics(out: Path) -> dict:
    m = json.loads((out / "metrics.json").read_text())
    return {k: v for k, v in m.items() if k not in TIMING_COLUMNS}


def _simulate(cfg: Path, out: Path, *extra: str) -> int:
    return main(["simulate", "--config", str(cfg), "--dt", "0.01", "--out", str(out), "--no-figures", "--quiet",
                 *extra])


def test_fast_and_python_engines_write_the_same_metrics(tmp_path, capsys):
    cfg = _config(tmp_path, "short")
    assert _simulate(cfg, tmp_path / "fast", "--engine", "fast") == 0
    assert "[pbn] simulating with the compiled chain" in capsys.readouterr().out
    assert _simulate(cfg, tmp_path / "python", "--engine", "python") == 0
    assert "[pbn] --engine python: running the Python loop" in capsys.readouterr().out
    assert _simulate(cfg, tmp_path / "auto") == 0  # the default: the compiled chain, as it covers the config
    assert "[pbn] simulating with the compiled chain" in capsys.readouterr().out
    fast, python, auto = (_metrics(tmp_path / d) for d in ("fast", "python", "auto"))
    assert fast["steps"] == 1200 and fast["position_error_mm"]["final"] > 0
    assert fast == python == auto


def test_a_config_the_chain_does_not_cover_runs_in_python_or_is_refused_with_fast(tmp_path, capsys):
    cfg = _config(tmp_path, "qp", "allocator: {backend: qpsolvers}\n")
    assert _simulate(cfg, tmp_path / "fast", "--engine", "fast") == 2
    err = capsys.readouterr().err
    assert "'--engine'" in err and "allocator.backend = 'qpsolvers'" in err and "Traceback" not in err
    assert not (tmp_path / "fast" / "metrics.json").exists()
    assert _simulate(cfg, tmp_path / "auto") == 0
    out = capsys.readouterr().out
    assert "[pbn] compiled chain does not cover allocator.backend = 'qpsolvers' (the kernel implements " \
           "'closed_form'): running the Python loop" in out


def test_choose_engine():
    from pbn.config import load_config
    from pbn.engine import choose
    from pbn_interfaces_py.errors import ConfigError

    cfg = load_config(REPO / "config" / "paper_case1.yaml")
    assert choose(cfg, "auto")[0] is not None and choose(cfg, "python") == (None, "--engine python")
    with pytest.raises(ConfigError):
        choose(cfg, "numba")


def test_a_fault_of_the_compiled_chain_falls_back_to_python_unless_fast(tmp_path, capsys, monkeypatch):
    import pbn_fast

    def broken(cfg, **kw):
        raise RuntimeError("kernel fault")

    monkeypatch.setattr(pbn_fast, "run", broken)
    cfg = _config(tmp_path, "short")
    assert _simulate(cfg, tmp_path / "auto") == 0
    out = capsys.readouterr().out
    assert "[pbn] the compiled chain failed (RuntimeError: kernel fault): running the Python loop" in out
    assert _metrics(tmp_path / "auto")["steps"] == 1200
    assert _simulate(cfg, tmp_path / "fast", "--engine", "fast") == 1
    err = capsys.readouterr().err
    assert "the compiled chain failed (RuntimeError: kernel fault)" in err and "Traceback" not in err


def test_a_run_the_kernel_leaves_early_is_redone_in_python_and_said(tmp_path, capsys):
    # tracker noise against a tight pose gate: the kernel stops at the first rejection, pbn.loop.run redoes the run
    cfg = _config(tmp_path, "gate", "safety: {max_jump_mm: 0.15}\n")
    cfg.write_text(cfg.read_text().replace("duration: 12.0", "duration: 12.0, tracker_noise_mm: 0.05, seed: 3"))
    assert _simulate(cfg, tmp_path / "auto") == 0
    out = capsys.readouterr().out
    assert "[pbn] simulating with the compiled chain" in out
    assert "[pbn] pbn_fast: gate (the pose gate rejected" in out and "running it in pbn.loop.run" in out
    assert _simulate(cfg, tmp_path / "python", "--engine", "python") == 0
    assert _metrics(tmp_path / "auto") == _metrics(tmp_path / "python")
