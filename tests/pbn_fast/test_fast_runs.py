"""Whole runs: pbn_fast.run against pbn.loop.run, every log column to <= 1e-9 (mm, rad, rad/s).

The shipped Case 1 and Case 2 configs enable the tip-state estimator; these runs switch it off, on
both sides (the runs with it: test_fast_estimator.py; the 5-DOF sensor: test_fast_five_dof.py).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import pbn_fast
from pbn.config import build_path, load_config
from pbn.loop import COLUMNS, run as loop_run
from pbn.metrics import compute_metrics
from pbn_fast import kernels as K
from pbn_fast import layout as L
from pbn_fast.pack import pack

CONFIG = Path(__file__).resolve().parents[2] / "config"
TOL = 1e-9


def case(name: str, duration: float | None = 20.0, **sim) -> object:
    cfg = load_config(CONFIG / f"{name}.yaml")
    sc = replace(cfg.sim, **sim) if duration is None else replace(cfg.sim, duration=duration, **sim)
    return replace(cfg, estimator=replace(cfg.estimator, enabled=False), sim=sc)


def kernel_status(cfg) -> tuple[int, int]:
    """run_one's (status, control step) for cfg: ST_OK when the kernel ran the whole run itself."""
    path = build_path(cfg)
    pk = pack(cfg, path)
    arr = np.empty((pk.n_ctrl, L.N_COLUMNS))
    return K.run_one(pk.sp, pk.hp, pk.lp, pk.ap, pk.gp, pk.pp, pk.P, pk.R, pk.K, pk.terms, pk.lay, pk.mu, pk.u,
                     pk.ep, pk.est_st, pk.est_hist, pk.nisr, arr)


def assert_same_run(cfg, tol: float = TOL, kernel: bool = True) -> None:
    """pbn_fast.run(cfg) equals pbn.loop.run(cfg); kernel: the kernel ran it to the end itself
    (not handed back to the loop)."""
    ok, why = pbn_fast.supports(cfg)
    assert ok, why
    if kernel:
        status = kernel_status(cfg)
        assert status[0] == L.ST_OK, f"the kernel left the run: {L.STATUS[status[0]]} at control step {status[1]}"
    fast, ref = pbn_fast.run(cfg), loop_run(cfg)
    assert fast.steps == ref.steps and set(fast.log) == set(COLUMNS)
    for c in COLUMNS:
        a, b = fast.log[c], ref.log[c]
        assert a.shape == b.shape, c
        if c in ("est_err", "est_sd"):
            assert np.isnan(a).all() and np.isnan(b).all()
            continue
        err = float(np.max(np.abs(a - b)))
        assert err <= tol, f"{c}: |fast - loop| = {err:.3g}"
    mf, mr = compute_metrics(fast), compute_metrics(ref)
    for key in ("position_error_mm", "angle_error_rad", "segments"):
        for k, v in mr[key].items():
            assert abs(mf[key][k] - v) <= tol or (np.isnan(v) and np.isnan(mf[key][k])), (key, k)


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_case_20s(name):
    assert_same_run(case(name))


SLOTINE = {"form": "slotine_li", "kp": 320.0, "kd": 42.0, "lam": 10.0}  # study_llc_readings' matched gains


@pytest.mark.parametrize("llc", [{"mode": "pd"}, {"mode": "ideal"}, {"adaptation_guard": "projection"},
                                 {"gamma_reading": "gain", "gamma": 0.2}, {"estimator_tau": 0.02},
                                 {"form": "slotine_li"}, SLOTINE, {**SLOTINE, "gamma_reading": "gain"},
                                 {"rbf_layout": "grid"}, {"rbf_layout": "grid", "n_rbf_grid": 11, "sigma": 0.006},
                                 {**SLOTINE, "rbf_layout": "grid", "gamma_reading": "gain",
                                  "adaptation_guard": "projection"}],
                         ids=lambda d: ",".join(f"{k}={v}" for k, v in d.items()))
def test_llc_readings(llc):
    cfg = case("case1", 10.0)
    assert_same_run(replace(cfg, llc=replace(cfg.llc, **llc)))


@pytest.mark.parametrize("llc", [SLOTINE, {"rbf_layout": "grid"}], ids=["slotine_li", "grid"])
def test_llc_readings_case2_mismatch(llc):
    """The readings on the mismatched plant (the allocator limits: slotine_li's back-calculation).
    (Not bit for bit everywhere: numpy's SIMD exp of the RBFs differs from libm's in the last bit
    for ~5 % of arguments on AVX-512 machines; the grid met it here, 1e-19.)"""
    cfg = load_config(CONFIG / "case2_mismatch.yaml")
    cfg = replace(cfg, estimator=replace(cfg.estimator, enabled=False), sim=replace(cfg.sim, duration=40.0))
    assert_same_run(replace(cfg, llc=replace(cfg.llc, **llc)))


@pytest.mark.parametrize("sim", [
    {"tracker_noise_mm": 0.02, "tracker_noise_rad": 0.002, "seed": 11},
    {"tracker_noise_mm": 0.01, "tracker_bias_walk_mm": 0.005, "tracker_bias_walk_rad": 5e-4,
     "tracker_latency": 0.03, "seed": 12},
    {"tracker_rate": 0.0},            # the controllers at 1 kHz, every plant step
    {"tracker_rate": 40.0, "dt": 0.005},
], ids=["noise", "bias+latency", "1kHz", "40Hz"])
def test_tracker_and_rates(sim):
    assert_same_run(case("case2", 5.0 if sim.get("tracker_rate") == 0.0 else 15.0, **sim))


def test_straight_path_paper_allocator():
    """Eq. (8) as printed (neutral 0), another path, another needle."""
    cfg = case("case1", 10.0)
    cfg = replace(cfg, path=replace(cfg.path, kind="helix", curvature=0.008, torsion=0.02),
                  allocator=replace(cfg.allocator, neutral=0.0), sim=replace(cfg.sim, initial_offsets=(0.0,) * 4),
                  needle=replace(cfg.needle, v1=1.3))
    assert_same_run(cfg)


def test_a_gate_rejection_runs_in_the_loop():
    """A pose the gate rejects is not the kernel's: the run is the loop's, held commands and all."""
    cfg = case("case1", 5.0, tracker_noise_mm=0.5, seed=2)
    cfg = replace(cfg, safety=replace(cfg.safety, max_jump_mm=0.6))
    assert kernel_status(cfg)[0] == L.ST_GATE
    ref = loop_run(cfg)
    fast = pbn_fast.run(cfg)
    for c in COLUMNS[:24]:
        assert np.array_equal(fast.log[c], ref.log[c]), c


def test_unsupported_raises_or_falls_back():
    cfg = load_config(CONFIG / "case1.yaml")
    cfg = replace(cfg, sim=replace(cfg.sim, duration=1.0, tracker_dropout=0.1),
                  estimator=replace(cfg.estimator, enabled=False))
    ok, why = pbn_fast.supports(cfg)
    assert not ok and why.startswith("sim.tracker_dropout = 0.1: the kernel implements a missing sample only"), why
    with pytest.raises(pbn_fast.Unsupported, match="tracker_dropout"):
        pbn_fast.run(cfg)
    res = pbn_fast.run(cfg, fallback=True)
    assert res.log["t"].shape == (100,)  # the loop ran it


@pytest.mark.slow
@pytest.mark.parametrize("name", ["case1", "case2"])
def test_case_full_length(name):
    assert_same_run(case(name, None))
