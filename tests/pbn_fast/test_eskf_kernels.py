"""The compiled tip-state estimator (pbn_fast.eskf_kernels) against its readable core, pbn_estimator.

Each kernel against the function it mirrors on random states (~1e-12: numpy's products and
inverse go through BLAS/LAPACK, whose summation order the kernels cannot repeat), and whole
lockstep sequences (the poses and joint states pbn.loop.run gave its chain for Case 1 with the
Aurora-like tracker, with dropouts, NIS-gate outliers and pose-gate rejections) against
EstimatorStepper, every estimate to 1e-9 and every counter exactly.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import pbn.loop
from pbn.chain import StepChain
from pbn.config import load_config
from pbn_estimator import measurement, so3
from pbn_estimator.eskf import TipStateEstimator
from pbn_estimator.history import Record
from pbn_estimator.stepper import EstimatorStepper
from pbn_fast import eskf_kernels as E
from pbn_fast import kernels
from pbn_interfaces_py.units import through_metres
from pbn_safety.gate import PoseGate

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
AURORA = load_config(CONFIG_DIR / "case1_aurora.yaml")
TOL = 1e-12      # one kernel against its core
SEQ_TOL = 1e-9   # whole sequences (mm, rad, rad/s)
SETTINGS = settings(max_examples=150, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def close(a, b, tol=TOL):
    return np.allclose(np.asarray(a, dtype=float), np.asarray(b, dtype=float), rtol=tol, atol=tol)


def random_rotation(rng, scale=1.0):
    return so3.exp(rng.normal(0.0, scale, 3))


def random_record(rng, t=0.0):
    """A Record with a random pose, f, an SPD covariance of the filter's magnitudes and an input."""
    A = rng.normal(size=(8, 8)) * np.array([0.1, 0.1, 0.1, 0.005, 0.005, 0.005, 0.005, 0.005])[:, None]
    P = A @ A.T + np.diag([1e-4] * 3 + [1e-6] * 5)
    u = (float(rng.uniform(0.2, 2.0)), float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)))
    return Record(t, rng.normal(0.0, 30.0, 3), random_rotation(rng), rng.normal(0.0, 0.005, 2), P, u)


def to_row(rec: Record) -> np.ndarray:
    row = np.zeros(E.REC_LEN)
    row[E.R_T] = rec.t
    row[E.R_P:E.R_P + 3] = rec.p
    row[E.R_R:E.R_R + 9] = np.asarray(rec.R).reshape(-1)
    row[E.R_F:E.R_F + 2] = rec.f
    row[E.R_C:E.R_C + 64] = rec.P.reshape(-1)
    row[E.R_U:E.R_U + 3] = rec.u
    return row


def same_record(row, rec: Record, tol=TOL) -> bool:
    return (close(row[E.R_T], rec.t, tol) and close(row[E.R_P:E.R_P + 3], rec.p, tol)
            and close(row[E.R_R:E.R_R + 9], np.asarray(rec.R).reshape(-1), tol)
            and close(row[E.R_F:E.R_F + 2], rec.f, tol) and close(row[E.R_C:E.R_C + 64], rec.P.reshape(-1), tol))


def filter_and_params(five_dof: bool, **kw):
    cfg = replace(AURORA.estimator, five_dof=five_dof, **kw)
    ep = E.eskf_pack(cfg, AURORA.needle, AURORA.sim.control_period)[0]
    return TipStateEstimator(cfg, AURORA.needle), ep


# ---------------------------------------------------------------- the copies of kernels.py's helpers
@pytest.mark.parametrize("name", ["through_metres", "rotation_to_quaternion", "quaternion_to_rotation", "project",
                                  "_dl_split", "_dl_mul", "_dl_sum", "hypot", "gain_of_offset"])
def test_copies_are_kernels_own(name):
    """Until these functions move into kernels.py, their helpers are copies of its own."""
    assert inspect.getsource(getattr(E, name).py_func) == inspect.getsource(getattr(kernels, name).py_func)


# ---------------------------------------------------------------- so3
@SETTINGS
@given(st.one_of(st.floats(0.0, 2e-4), st.floats(0.0, 10.0)))
def test_coefficients(a2):
    assert close(E.coefficients(a2), so3.coefficients(a2))
    assert close(E.coefficient_rates(a2), so3.coefficient_rates(a2))


@SETTINGS
@given(seeds, st.sampled_from([1e-4, 0.05, 1.0, 3.0]))
def test_exp_log(seed, scale):
    rng = np.random.default_rng(seed)
    phi = rng.normal(0.0, scale, 3)
    R = so3.exp(phi)
    assert close(E.so3_exp(*phi), R.reshape(-1))
    assert close(E.so3_log(tuple(R.reshape(-1))), so3.log(R), 1e-10)  # (Log near pi: ~1e-8 conditioning)


@SETTINGS
@given(seeds)
def test_log_near_pi(seed):
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    R = so3.exp(axis / np.linalg.norm(axis) * rng.uniform(3.0, math.pi))
    assert close(E.so3_log(tuple(R.reshape(-1))), so3.log(R), 1e-9)


# ---------------------------------------------------------------- measurements
@SETTINGS
@given(seeds, st.sampled_from([1e-6, 0.002, 0.3]))
def test_residuals(seed, scale):
    rng = np.random.default_rng(seed)
    rec = random_record(rng)
    p_m, R_m = rec.p + rng.normal(0.0, 0.1, 3), rec.R @ random_rotation(rng, scale)
    d = (R_m @ measurement.E1)
    assert close(E.direction_residual(tuple(rec.R.reshape(-1)), *d), measurement.direction_residual(rec.R, d))
    z = np.concatenate((p_m, R_m.reshape(-1)))
    for dof in (5, 6):
        nu = np.zeros(dof)
        E.residual(dof, to_row(rec), z, nu)
        assert close(nu, measurement.residual(dof, rec.p, rec.R, p_m, R_m))


# ---------------------------------------------------------------- process model, update
@SETTINGS
@given(seeds, st.sampled_from([1e-3, 0.025, 0.3]), st.booleans())
def test_advance(seed, dt, strong):
    """The exact step (eqs. 1, 10, 16) and P+ = F P F^T + Q dt (TipStateEstimator._advance)."""
    rng = np.random.default_rng(seed)
    flt, ep = filter_and_params(False)
    rec = random_record(rng, t=1.0)
    if strong:  # a strongly curved step (|phi| above so3.SMALL)
        rec.f[:] = rng.uniform(0.5, 2.0, 2)
    u = rec.u
    want = flt._advance(rec, 1.0 + dt, u)
    row, out, wk = to_row(rec), np.zeros(E.REC_LEN), np.zeros(E.WK_LEN)
    E.advance(ep, row, out, 1.0 + dt, *u, wk)
    assert same_record(out, want) and tuple(out[E.R_U:E.R_U + 3]) == u


@SETTINGS
@given(seeds, st.booleans(), st.sampled_from([1e-4, 0.002, 0.05]))
def test_kalman_and_inject(seed, five_dof, scale):
    """Gain, residual, NIS (TipStateEstimator._kalman) and the Joseph-form correction with the
    reset Jacobian (_inject)."""
    rng = np.random.default_rng(seed)
    flt, ep = filter_and_params(five_dof)
    rec = random_record(rng)
    z = (rec.p + rng.normal(0.0, 0.05, 3), rec.R @ random_rotation(rng, scale))
    W, nu, nis = flt._kalman(rec, z)
    row, wk = to_row(rec), np.zeros(E.WK_LEN)
    dof = flt.dof
    got = E.kalman(ep, row, np.concatenate((z[0], z[1].reshape(-1))), wk)
    assert close(got, nis, 1e-11 * max(1.0, nis))
    assert close(wk[E.W_NU:E.W_NU + dof], nu) and close(wk[E.W_W:E.W_W + 8 * dof], W.reshape(-1))
    flt._inject(rec, W, nu)
    E.inject(ep, row, wk)
    assert same_record(row, rec)


@SETTINGS
@given(seeds, st.sampled_from([5, 6]))
def test_invert(seed, n):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    S = A @ A.T + 0.01 * np.eye(n)
    SI = np.zeros(n * n)
    E.invert(S.reshape(-1).copy(), SI, n, np.zeros(n * n))
    assert close(SI.reshape(n, n), np.linalg.inv(S), 1e-10 * np.abs(np.linalg.inv(S)).max())


# ---------------------------------------------------------------- whole lockstep sequences
def record_chain(cfg):
    """(the chain's inputs (ns, pose, S) and its estimates per step, estimator_summary) of pbn.loop.run(cfg)."""
    steps = []

    class Recording(StepChain):
        def step(self, ns, pose, S):
            out = super().step(ns, pose, S)
            steps.append((ns, pose, S, list(out.estimates)))
            return out

    with mock.patch.object(pbn.loop, "StepChain", Recording):
        res = pbn.loop.run(cfg)
    return steps, res.estimator


AURORA_10S = replace(AURORA, sim=replace(AURORA.sim, duration=10.0, tracker_dropout=0.1))


@pytest.fixture(scope="module")
def aurora_run():
    return record_chain(AURORA_10S)


def with_outliers(steps):
    """The sequence with NIS-gate outliers (0.4 mm off: inside the pose gate's 2 mm jump) and
    pose-gate rejections (a 5 mm jump, a NaN)."""
    out = []
    for k, (ns, pose, S, _) in enumerate(steps):
        if pose is not None and k > 20 and k % 37 == 0:
            pose = ((pose[0][0] + 0.4, pose[0][1], pose[0][2]), pose[1])
        elif pose is not None and k > 20 and k % 53 == 0:
            pose = ((pose[0][0], pose[0][1] + 5.0, pose[0][2]), pose[1])
        elif pose is not None and k == 101:
            pose = ((math.nan, pose[0][1], pose[0][2]), pose[1])
        out.append((ns, pose, S, None))
    return out


def drive_python(cfg, steps):
    """EstimatorStepper in lockstep (pose, then the joints of the stamp): the estimates per step and its summary."""
    stepper = EstimatorStepper(cfg.estimator, cfg.needle, cfg.safety)
    outs = []
    for ns, pose, S, _ in steps:
        assert stepper.add("pose", ns, pose) == []
        outs.append(stepper.add("joints", ns, S))
    f = stepper.filter
    summary = None if not f.initialised else {
        **{k: v for k, v in f.log().items() if k in pbn.loop.ESTIMATOR_KEYS},
        "predicted_only": stepper.predicted_only, "rejected_poses": stepper.gate.rejected_total}
    return outs, summary


def drive_kernels(cfg, steps):
    """The kernels on the same sequence, the pose gate run in Python (the caller's part): per step
    (code, p through metres, q, v, the newest record, nis, accepted, st copy); the summary."""
    ep, s, hist, nisr, wk = E.eskf_pack(cfg.estimator, cfg.needle, cfg.sim.control_period)
    gate = PoseGate(cfg.safety)
    outs = []
    for ns, pose, S, _ in steps:
        if pose is None:
            code, p, q = E.POSE_MISSING, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)
        else:
            p, q = pose
            code = E.POSE_OK if gate.check(p, q) is None else E.POSE_REJECTED
        E.eskf_on_pose(s, ns, code, p, q)
        res = E.eskf_on_joints(ep, s, hist, nisr, wk, ns, S)
        assert res[0] >= 0, f"kernel error {s[E.ST_ERR]}"
        rec = hist[E._row(s, hist, int(s[E.ST_N]) - 1)].copy()
        outs.append((res, rec, s.copy()))
    init, upd, gate_rej, stale, pred, poses, frac = E.eskf_summary(s)
    summary = dict(updates=upd, rejected_gate=gate_rej, rejected_stale=stale, predicted_only=pred,
                   rejected_poses=poses, nis_in_95=frac) if init else None
    return outs, summary


def compare(py_outs, k_outs, tol=SEQ_TOL):
    """Every estimate: p, its metres round trip, q, v, R, f, P, NIS, accepted, counts."""
    worst = 0.0
    for k, (py, (res, rec, s)) in enumerate(zip(py_outs, k_outs)):
        assert len(py) == res[0], f"step {k}: {len(py)} estimates, kernel {res[0]}"
        if not py:
            continue
        x = py[0].state
        assert res[1] == through_metres(x.p) or close(res[1], through_metres(x.p), tol), k
        pairs = [(s[E.ST_OUT_P:E.ST_OUT_P + 3], x.p), (res[2], x.q), (res[3], x.v), (rec[E.R_R:E.R_R + 9], x.R),
                 (rec[E.R_F:E.R_F + 2], x.f), (rec[E.R_C:E.R_C + 64], x.cov), (rec[E.R_T], x.t)]
        for a, b in pairs:
            err = float(np.max(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))))
            assert err <= tol, f"step {k}: {a} vs {b}"
            worst = max(worst, err)
        nis = s[E.ST_NIS]
        assert (math.isnan(nis) and math.isnan(x.nis)) or abs(nis - x.nis) <= tol * max(1.0, x.nis), k
        assert {-1.0: None, 0.0: False, 1.0: True}[s[E.ST_ACC]] == x.accepted, k
        assert (s[E.ST_UPDATES], s[E.ST_REJ_GATE], s[E.ST_REJ_STALE]) == tuple(x.counts), k
        assert s[E.ST_OUT_SD] == pytest.approx(math.sqrt(x.pose_cov[0] + x.pose_cov[7] + x.pose_cov[14]), abs=tol)
    return worst


def test_aurora_run_equals_the_chain(aurora_run):
    """Case 1 with the Aurora-like tracker (5-DOF, 25 ms late, 40 Hz) and 10 % dropouts, 10 s: the
    chain's own estimates inside pbn.loop.run and its estimator_summary."""
    steps, summary = aurora_run
    k_outs, k_summary = drive_kernels(AURORA_10S, steps)
    compare([s[3] for s in steps], k_outs)
    assert k_summary == summary
    assert summary["predicted_only"] > 20 and summary["rejected_stale"] == 1  # dropouts; the first sample


@pytest.mark.parametrize("est", [
    {},                                            # as shipped: 5-DOF, latency one period
    {"latency": 0.04},                             # between records: a step split per sample
    {"latency": 0.0, "five_dof": False},           # 6-DOF at the filter's time
    {"gate_probability": 0.0, "nis_window": 50},   # no gate (outliers applied); the window wraps
    {"latency": 0.1, "history": 0.1},              # latency = history (4 periods, the ring's span)
])
def test_sequences_with_outliers(aurora_run, est):
    cfg = replace(AURORA_10S, estimator=replace(AURORA_10S.estimator, **est))
    steps = with_outliers(aurora_run[0])
    py_outs, summary = drive_python(cfg, steps)
    k_outs, k_summary = drive_kernels(cfg, steps)
    compare(py_outs, k_outs)
    assert k_summary == summary
    assert summary["rejected_poses"] >= 5
    if cfg.estimator.gate_probability:
        assert summary["rejected_gate"] >= 5


def test_perfect_tracker_6dof_100hz():
    """Case 1 as shipped (a perfect tracker at 100 Hz, 6-DOF filter, no latency), 3 s."""
    cfg = load_config(CONFIG_DIR / "case1.yaml")
    cfg = replace(cfg, sim=replace(cfg.sim, duration=3.0))
    steps, summary = record_chain(cfg)
    k_outs, k_summary = drive_kernels(cfg, steps)
    compare([s[3] for s in steps], k_outs)
    assert k_summary == summary and summary["updates"] == len(steps)


def test_missing_first_poses_and_errors(aurora_run):
    """No estimate (and nothing counted but the pose gate's) before the first accepted pose; a
    pose without its joints, or joints of another stamp, is an error for the Python path."""
    steps = [(ns, None if k < 3 else pose, S, None) for k, (ns, pose, S, _) in enumerate(aurora_run[0][:40])]
    py_outs, summary = drive_python(AURORA_10S, steps)
    k_outs, k_summary = drive_kernels(AURORA_10S, steps)
    compare(py_outs, k_outs)
    assert k_summary == summary and [len(o) for o in py_outs[:4]] == [0, 0, 0, 1]
    ep, s, hist, nisr, wk = E.eskf_pack(AURORA.estimator, AURORA.needle, AURORA.sim.control_period)
    assert E.eskf_on_joints(ep, s, hist, nisr, wk, 0, (17.5,) * 4)[0] == -1 and s[E.ST_ERR] == E.ERR_ORDER


def test_full_history_is_an_error(aurora_run):
    """A ring too short for the latency says so (ERR_FULL, -1) instead of dropping records;
    history_capacity's never fills (the sequence tests)."""
    cfg = replace(AURORA.estimator, latency=0.1, history=0.1)
    ep, s, _, nisr, wk = E.eskf_pack(cfg, AURORA.needle, AURORA.sim.control_period)
    hist = np.zeros((3, E.REC_LEN))
    codes = []
    for ns, pose, S, _ in aurora_run[0][:10]:
        p, q = pose if pose is not None else ((0.0,) * 3, (0.0,) * 4)
        E.eskf_on_pose(s, ns, E.POSE_OK if pose is not None else E.POSE_MISSING, p, q)
        codes.append(E.eskf_on_joints(ep, s, hist, nisr, wk, ns, S)[0])
    assert -1 in codes and s[E.ST_ERR] == E.ERR_FULL


def test_timing(aurora_run, capsys):
    """Not a gate: the per-step cost of the kernels and of EstimatorStepper, printed."""
    import time

    steps = aurora_run[0]
    t0 = time.perf_counter()
    drive_python(AURORA_10S, steps)
    t_py = (time.perf_counter() - t0) / len(steps)
    ep, s, hist, nisr, wk = E.eskf_pack(AURORA.estimator, AURORA.needle, AURORA.sim.control_period)
    seq = [(ns, E.POSE_MISSING if pose is None else E.POSE_OK, (0.0,) * 3 if pose is None else pose[0],
            (0.0,) * 4 if pose is None else pose[1], S) for ns, pose, S, _ in steps]
    t0 = time.perf_counter()
    for ns, code, p, q, S in seq:
        E.eskf_on_pose(s, ns, code, p, q)
        E.eskf_on_joints(ep, s, hist, nisr, wk, ns, S)
    t_k = (time.perf_counter() - t0) / len(steps)
    with capsys.disabled():
        print(f"\nper lockstep step: EstimatorStepper {t_py * 1e6:.1f} us, kernels (called from Python) {t_k * 1e6:.2f} us")
