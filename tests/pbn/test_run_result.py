"""`pbn run`'s result step on a run that produced no control steps (issue 17): exit 1 with the
reason from the nodes' diagnostics, never a silent 0. GraphRun.result() on a stopped run's state,
without a graph."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from pbn.config import load_config
from pbn.processes import GraphError
from pbn.run import GraphRun

REPO = Path(__file__).resolve().parents[2]


def _stopped_run(tmp_path: Path, diagnostics: dict, **state) -> GraphRun:
    """A GraphRun as stop() leaves it: an empty monitor log and the nodes' last diagnostics."""
    cfg = load_config(REPO / "config" / "case1.yaml")
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, tracker_noise_mm=10.0, duration=2.0))
    g = GraphRun.__new__(GraphRun)
    g.cfg, g.out, g.record, g.figures, g.clock = cfg, tmp_path / "out", None, False, "sim"
    g.log, g.diagnostics, g.failure, g.interrupted = {"t": []}, diagnostics, None, False
    g.insertion_wall, g.total_wall, g.path = 0.0, 1.0, None
    for k, v in state.items():
        setattr(g, k, v)
    return g


def test_every_pose_rejected_by_the_gate_is_a_failure_naming_the_counts_and_the_knob(tmp_path):
    diag = {"estimator": {"steps": 0, "rejected_jump": 180, "rejected_workspace": 20, "rejected_nan": 0},
            "hlc": {"steps": 0, "rejected_jump": 0}}
    with pytest.raises(GraphError) as e:
        _stopped_run(tmp_path, diag).result()
    msg = str(e.value)
    assert "no control steps" in msg and "the estimator's pose gate rejected 180 (jump), 20 (workspace)" in msg
    assert "sim.tracker_noise_mm = 10 mm" in msg and "safety.max_jump_mm" in msg and "safety.workspace_min" in msg
    assert not (tmp_path / "out").exists()


def test_no_steps_without_rejections_names_the_step_counts(tmp_path):
    with pytest.raises(GraphError, match=r"no control steps \(steps per node: estimator 0, hlc 0, llc \?"):
        _stopped_run(tmp_path, {"estimator": {"steps": 0}, "hlc": {"steps": 0}}).result()


def test_an_interrupted_run_without_steps_is_not_a_failure(tmp_path):
    assert _stopped_run(tmp_path, {}, interrupted=True).result().metrics == {}
