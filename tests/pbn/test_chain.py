"""StepChain: the per-role steppers composed on plain values, as the in-process loop and
`pbn replay` run them; and the loop's log, one row per control step."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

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
    cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, enabled=False))  # the raw poses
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


def aurora(name: str = "case2_aurora", *, seed: int = 1, duration: float | None = None, scale: float = 1.0,
           llc: str | None = None, **sim):
    """A shipped Aurora-like config, optionally shorter, another seed, `scale` x the noise (the
    filter told so), or other sim keys."""
    cfg = load_config(ROOT / "config" / f"{name}.yaml")
    s = dataclasses.replace(cfg.sim, seed=seed, tracker_noise_mm=cfg.sim.tracker_noise_mm * scale,
                            tracker_noise_rad=cfg.sim.tracker_noise_rad * scale, **sim,
                            **({"duration": duration} if duration else {}))
    e = dataclasses.replace(cfg.estimator, sigma_p_mm=cfg.estimator.sigma_p_mm * scale,
                            sigma_theta_rad=cfg.estimator.sigma_theta_rad * scale)
    cfg = dataclasses.replace(cfg, sim=s, estimator=e)
    return cfg.with_overrides(llc_mode=llc) if llc else cfg


def test_with_an_aurora_like_tracker_the_estimator_steers_and_its_nis_is_consistent():
    m = compute_metrics(run(aurora(duration=30.0)))
    e = m["position_error_mm"]
    assert e["final"] < 0.2 * e["initial"] and m["bound_violations"] == 0
    assert m["estimator"]["nis_in_95"] > 0.9 and m["estimator"]["rejected_gate"] == 0


def test_without_the_estimator_the_same_tracker_loses_the_path():
    # the evidence the estimator is for: the LLC differentiating 0.002 rad noise at 40 Hz
    cfg = aurora(duration=60.0)
    cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, enabled=False))
    m = compute_metrics(run(cfg))
    assert m["position_error_mm"]["final"] > 5.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["case1_aurora", "case2_aurora"])
@pytest.mark.parametrize("llc", ["adaptive", "pd"])
def test_aurora_configs_meet_the_bounds_on_three_seeds(name, llc):
    # (benchmarks/study_tracker.py runs ten seeds each and reports the worst)
    for seed in (1, 2, 3):
        m = compute_metrics(run(aurora(name, seed=seed, llc=llc)))
        e = m["position_error_mm"]
        assert e["final"] <= 0.1 and e["rms"] <= 0.3 and m["bound_violations"] == 0, (seed, e)


@pytest.mark.slow
def test_three_times_the_aurora_noise_still_converges_and_the_filter_is_consistent():
    for seed in (1, 2):
        m = compute_metrics(run(aurora(seed=seed, scale=3.0)))
        assert m["position_error_mm"]["final"] <= 0.5 and m["estimator"]["nis_in_95"] >= 0.9, (seed, m["estimator"])


@pytest.mark.slow
def test_a_late_tracker_steers_as_well_as_a_prompt_one_when_the_filter_knows_the_latency():
    late = compute_metrics(run(aurora(seed=4)))["position_error_mm"]
    cfg = aurora(seed=4, tracker_latency=0.0)
    prompt = compute_metrics(run(dataclasses.replace(cfg, estimator=dataclasses.replace(
        cfg.estimator, latency=0.0))))["position_error_mm"]
    assert late["rms"] <= 1.2 * prompt["rms"] and late["final"] <= 0.1, (late, prompt)
