"""Whole runs with the tip-state estimator (estimator.enabled) in the kernel against pbn.loop.run:
every log column (est_err and est_sd too) to <= 1e-9 and estimator_summary's counters exactly.

The compiled filter agrees with pbn_estimator to round-off, not bit for bit (numpy's 8x8 products
and inverse go through BLAS/LAPACK: test_eskf_kernels.py), so every run here is held to 1e-9.
With the paper's rate-form LLC gains the closed loop amplifies round-off about tenfold every
0.6 s at times: pbn.loop.run itself, its initial error moved by one ulp, leaves 1e-9 mm at ~17 s
(Case 2) and ~26 s (Case 1) with a perfect tracker, ~56-60 s with the Aurora-like one
(test_the_loop_itself_amplifies_one_ulp); with the matched slotine_li LLC (docs/tuning.md §4.1)
it does not, and whole 120 s runs agree to ~1e-11. The runs on the configs as they are are
therefore shortened; the full-length ones name their LLC. (Bit-equality would need the filter's
products as numpy computes them: on this machine its matmuls are natural-order FMA chains, which
a kernel can repeat, but np.linalg.inv is LAPACK's LU.)
"""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import pbn_fast
from pbn.config import load_config
from pbn.loop import COLUMNS, run as loop_run

from test_fast_runs import kernel_status
from pbn_fast import layout as L

CONFIG = Path(__file__).resolve().parents[2] / "config"
TOL = 1e-9


def load(name: str, duration: float | None = None, **sim):
    cfg = load_config(CONFIG / f"{name}.yaml")
    if duration is not None:
        sim["duration"] = duration
    return replace(cfg, sim=replace(cfg.sim, **sim)) if sim else cfg


def with_est(cfg, **est):
    return replace(cfg, estimator=replace(cfg.estimator, **est))


def assert_same(fast, ref, tol: float = TOL) -> float:
    assert fast.steps == ref.steps and set(fast.log) == set(COLUMNS)
    worst = 0.0
    for c in COLUMNS:
        a, b = fast.log[c], ref.log[c]
        assert a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b)), c
        err = float(np.nanmax(np.abs(a - b), initial=0.0))
        assert err <= tol, f"{c}: |fast - loop| = {err:.3g}"
        worst = max(worst, err)
    fs, rs = fast.estimator, ref.estimator
    assert (fs is None) == (rs is None)
    if rs is not None:
        assert list(fs) == list(rs)
        for k, v in rs.items():
            assert fs[k] == v or (k == "nis_in_95" and abs(fs[k] - v) <= 1e-12), (k, fs[k], v)
    return worst


def assert_same_run(cfg, tol: float = TOL):
    ok, why = pbn_fast.supports(cfg)
    assert ok, why
    status = kernel_status(cfg)
    assert status[0] == L.ST_OK, f"the kernel left the run: {L.STATUS[status[0]]} at control step {status[1]}"
    ref = loop_run(cfg)
    assert_same(pbn_fast.run(cfg), ref, tol)
    return ref


# ---------------------------------------------------------------- the shipped configs
@pytest.mark.parametrize("name,duration", [("case1", 15.0), ("case2", 12.0)])
def test_shipped_case(name, duration):
    """As shipped: the 6-DOF filter on a perfect 100 Hz tracker."""
    ref = assert_same_run(load(name, duration))
    assert ref.estimator["updates"] == int(duration * 100)


@pytest.mark.parametrize("name", ["case1_aurora", "case2_aurora"])
def test_aurora_6dof_sensor(name):
    """The Aurora-like tracker (40 Hz, noise, 25 ms late) and the 5-DOF filter, on a 6-DOF sensor
    (sim.tracker_five_dof false; the 5-DOF sensor as shipped: test_fast_five_dof.py)."""
    assert_same_run(load(name, 30.0, tracker_five_dof=False))


def test_case2_mismatch_with_its_estimator():
    assert_same_run(load("case2_mismatch", 12.0))


# ---------------------------------------------------------------- the prediction path and the gates
def test_dropouts_are_predictions():
    """sim.tracker_dropout: a missing sample is a prediction-only step (the chain's path)."""
    ref = assert_same_run(load("case1_aurora", 20.0, tracker_five_dof=False, tracker_dropout=0.15, seed=3))
    assert ref.estimator["predicted_only"] > 50


def test_dropouts_on_a_perfect_tracker():
    assert_same_run(load("case1", 10.0, tracker_dropout=0.2, seed=4))


def first_dropped_seed(p: float) -> int:
    """A seed whose first two tracker samples are missing (random() < p twice; a tracker without
    noise draws nothing else)."""
    def first_two(seed: int) -> bool:
        r = random.Random(seed)
        return r.random() < p and r.random() < p
    return next(s for s in range(10_000) if first_two(s))


def test_no_estimate_before_the_first_pose():
    """The first samples missing: no estimate, nothing reaches the controllers (v_ref 0, s held)."""
    seed = first_dropped_seed(0.3)
    cfg = load("case1", 5.0, tracker_dropout=0.3, seed=seed)
    ref = assert_same_run(cfg)
    assert math.isnan(ref.log["est_err"][0]) and ref.log["vy_ref"][0] == 0.0


def test_nis_gate_rejections():
    """A tight NIS gate on a noisy tracker: outliers rejected by the filter (counted), nis_in_95."""
    cfg = with_est(load("case2_aurora", 20.0, tracker_five_dof=False, tracker_noise_mm=0.08, seed=9),
                   gate_probability=0.9)
    ref = assert_same_run(cfg)
    assert ref.estimator["rejected_gate"] > 5


def test_pose_gate_rejections_are_predictions():
    """The estimator's own pose gate rejects a jump (a prediction step, counted in rejected_poses);
    the controllers' gate sees the estimate, which does not jump."""
    cfg = load("case1", 10.0, tracker_noise_mm=0.3, seed=2)
    cfg = replace(cfg, safety=replace(cfg.safety, max_jump_mm=1.2))
    ref = assert_same_run(cfg)
    assert ref.estimator["rejected_poses"] > 0


@pytest.mark.parametrize("over", [{"latency": 0.04}, {"five_dof": True}, {"latency": 0.1, "history": 0.1},
                                  {"gate_probability": 0.0, "nis_window": 50}],
                         ids=["latency0.04", "five_dof", "latency=history", "no_gate"])
def test_filter_settings(over):
    cfg = load("case1_aurora", 10.0, tracker_five_dof=False, tracker_dropout=0.05)
    assert_same_run(with_est(cfg, **over))


@pytest.mark.parametrize("llc", [{"mode": "ideal"}, {"mode": "pd"}, {"form": "slotine_li", "rbf_layout": "grid"}],
                         ids=["ideal", "pd", "slotine_li+grid"])
def test_estimator_with_llc_readings(llc):
    cfg = load("case1", 8.0)
    assert_same_run(replace(cfg, llc=replace(cfg.llc, **llc)))


def test_batch_with_and_without_the_estimator():
    """Needles with and without the filter, of different latencies and windows, in one batch:
    each equals run() bit for bit and the loop to 1e-9."""
    base = load("case1_aurora", 6.0, tracker_five_dof=False, tracker_dropout=0.1)
    cfgs = [base, with_est(base, enabled=False), with_est(base, latency=0.05, nis_window=7),
            replace(base, sim=replace(base.sim, seed=5)), load("case2", 6.0)]
    cfgs[1] = replace(cfgs[1], sim=replace(cfgs[1].sim, tracker_dropout=0.0))
    got = pbn_fast.run_batch(cfgs, threads=2)
    for cfg, res in zip(cfgs, got):
        one = pbn_fast.run(cfg)
        for c in COLUMNS:
            assert np.array_equal(res.log[c], one.log[c], equal_nan=True), c
        assert res.estimator == one.estimator or (res.estimator is not None and str(res.estimator) == str(one.estimator))
        assert_same(res, loop_run(cfg))


# ---------------------------------------------------------------- full length
MATCHED = {"form": "slotine_li", "kp": 320.0, "kd": 42.0, "lam": 10.0}  # docs/tuning.md §4.1's LLC
PAPER_LLC = {"form": "rate", "kp": 40.0, "kd": 10.0, "lam": 3.5}        # the paper's gains, form rate


def with_llc(cfg, llc):
    return replace(cfg, llc=replace(cfg.llc, **llc))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["case1", "case2", "case1_aurora", "case2_aurora"])
def test_full_length_matched_llc(name):
    """The whole 120 s with the matched slotine_li LLC (the shipped configs' tuning; the Aurora
    configs on a 6-DOF sensor): every column to 1e-9 (~1e-11 here)."""
    cfg = with_llc(load(name, **({"tracker_five_dof": False} if "aurora" in name else {})), MATCHED)
    assert_same_run(cfg)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["case1_aurora", "case2_aurora"])
def test_full_length_paper_llc(name):
    """The paper's rate-form gains amplify round-off (x10 per ~0.6 s at times: the loop against
    itself, test_the_loop_itself_amplifies_one_ulp): 1e-9 for the first 40 s (the loop against
    itself, one ulp of initial error apart, crosses 1e-9 at 42.9 s in case1_aurora with the shipped
    HLC, as the kernel does; 45 s held with the HLC before the approach bound); later an HLC
    saturation flag may flip, the tip stays within 1e-3 mm of the loop's, the counters equal."""
    cfg = with_llc(load(name, tracker_five_dof=False), PAPER_LLC)
    assert kernel_status(cfg)[0] == L.ST_OK
    fast, ref = pbn_fast.run(cfg), loop_run(cfg)
    n = int(40.0 / cfg.sim.control_period)
    for c in COLUMNS:
        err = float(np.nanmax(np.abs(fast.log[c][:n] - ref.log[c][:n]), initial=0.0))
        assert err <= TOL, f"{c} in the first 40 s: {err:.3g}"
    for c in ("x", "y", "z", "est_err"):
        assert float(np.max(np.abs(fast.log[c] - ref.log[c]))) <= 1e-3, c
    assert fast.estimator == ref.estimator


@pytest.mark.slow
@pytest.mark.parametrize("name,horizon", [("case1", 30.0), ("case2", 20.0)])
def test_the_loop_itself_amplifies_one_ulp(name, horizon):
    """Why runs with the paper's LLC gains and the estimator are held to 1e-9 for a limited time:
    pbn.loop.run against itself with the initial error one ulp off leaves 1e-9 mm within
    `horizon` s (the kernel's round-off does the same); with the matched LLC it stays at 1e-15."""
    cfg = load(name, horizon)
    ie = list(cfg.sim.initial_error)
    ie[0] = float(np.nextafter(ie[0], 0.0))
    moved = replace(cfg, sim=replace(cfg.sim, initial_error=tuple(ie)))
    for llc, amplifies in ((PAPER_LLC, True), (MATCHED, False)):
        a, b = loop_run(with_llc(cfg, llc)), loop_run(with_llc(moved, llc))
        d = max(float(np.nanmax(np.abs(a.log[c] - b.log[c]))) for c in ("x", "y", "z", "S1", "S2"))
        assert (d > 1e-9) == amplifies, (llc, d)
