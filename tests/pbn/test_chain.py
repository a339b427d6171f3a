"""StepChain: the per-role steppers composed on plain values, as the in-process loop and
`pbn replay` run them; and the loop's log, one row per control step."""

from __future__ import annotations

import dataclasses

import numpy as np

from pbn.chain import StepChain
from pbn.config import build_path, load_config
from pbn.loop import run
from pbn.metrics import compute_metrics, tracking_errors

from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
Q = (0.0, 0.0, 0.0, 1.0)
S0 = (0.0, 0.0, 0.0, 0.0)


def short(duration: float = 2.0, **llc):
    return dataclasses.replace(CFG, sim=dataclasses.replace(CFG.sim, duration=duration),
                               llc=dataclasses.replace(CFG.llc, **llc))


def test_a_lockstep_step_gives_one_command_one_offset_and_one_target_with_its_stamp():
    chain = StepChain(CFG, build_path(CFG))
    for ns in (0, 10_000_000):
        out = chain.step(ns, ((0.01 * ns * 1e-6, 0.5, 0.0), Q), S0)
        assert [c.ns for c in out.commands] == [o.ns for o in out.offsets] == [n for n, _ in out.targets] == [ns]


def test_a_missing_pose_gives_no_targets_and_the_ideal_chain_only_commands():
    chain = StepChain(CFG, build_path(CFG))
    assert chain.step(0, None, S0).targets == []
    ideal = StepChain(short(mode="ideal"), build_path(CFG))
    out = ideal.step(0, ((0.0, 0.5, 0.0), Q), S0)
    assert len(out.commands) == 1 and out.offsets == [] and out.targets == []


def test_the_loop_logs_one_row_per_control_step_with_the_hlcs_own_errors():
    cfg = short()
    seen: list[tuple[float, float]] = []
    r = run(cfg, progress=lambda t, e: seen.append((t, e)))
    every = cfg.sim.control_every
    assert len(r.log["t"]) == cfg.sim.steps // every
    assert np.allclose(np.diff(r.log["t"]), cfg.sim.control_period)
    # the metrics' error (true tip vs the virtual target the HLC compared it with) is the HLC's own
    pos, _ = tracking_errors(r.path, r.log)
    for t, e in seen:
        i = int(round(t / cfg.sim.control_period))
        assert abs(pos[i] - e) < 1e-9
    assert compute_metrics(r)["position_error_mm"]["final"] == pos[-1]
