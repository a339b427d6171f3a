"""The tip-state filter's handling of time: late samples (latency, the history, out of order),
outliers (the NIS gate), dropouts and uneven steps; and its API (reset, step, state, log)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from estimator_helpers import AURORA, EVERY, NEEDLE, SETTLE, rms, run, samples, truth

from pbn_estimator import EstimatorConfig, TipStateEstimator, so3
from pbn_interfaces_py.errors import StateError
from pbn_interfaces_py.rotations import quaternion_to_rotation

DELTA = (0.5, 0.4)


def _filter(cfg=None, t0=0.0) -> TipStateEstimator:
    est = TipStateEstimator(cfg or EstimatorConfig(), NEEDLE)
    tr = truth()
    est.reset(t0, tr.p[0], tr.R[0].ravel())
    return est


def _same(a, b, atol=1e-12) -> bool:
    return all(np.allclose(getattr(a, k), getattr(b, k), atol=atol, rtol=0) for k in ("p", "R", "f", "cov"))


def test_a_tracker_25_ms_late_is_as_accurate_as_an_undelayed_one():
    tr, meas = truth(), samples(truth(), *AURORA, seed=1)
    now = run(EstimatorConfig(), tr, meas)
    late = run(EstimatorConfig(), tr, meas, delay=5)  # each sample arrives 5 steps (25 ms) after it was taken
    for a, b in ((now.err_p, late.err_p), (now.err_theta, late.err_theta), (now.v_error(tr), late.v_error(tr))):
        assert np.all(rms(b[SETTLE:]) <= 1.2 * rms(a[SETTLE:]))
    assert late.within(3.0) >= 0.95 and late.states[-1].counts.rejected_stale == 0
    # the same samples stamped on arrival, with the latency configured: the same filter
    stamped = run(EstimatorConfig(latency=0.025), tr, meas, delay=5)
    assert _same(stamped.states[-1], late.states[-1], atol=1e-9)


def test_a_late_sample_gives_the_state_it_would_have_given_on_time():
    tr = truth()
    meas = samples(tr, *AURORA, seed=3)
    on_time, late = _filter(), _filter()
    k1, p1, R1 = meas[1]
    for k in range(1, 3 * EVERY):
        for est in (on_time, late):
            est.predict(tr.t[k], NEEDLE.v1, DELTA)
        if k == k1:
            assert on_time.update(tr.t[k1], p1, R1.ravel())
    assert late.update(tr.t[k1], p1, R1.ravel())  # 10 steps later
    assert _same(on_time.state(), late.state())


def test_late_samples_between_steps_and_out_of_order_match_the_in_order_filter():
    tr = truth()
    (_, pa, Ra), (_, pb, Rb) = samples(tr, *AURORA, seed=4)[1:3]
    ta, tb = 0.0123, 0.0311  # between the 5 ms steps
    times = [0.005, 0.01, ta, 0.015, 0.02, 0.025, 0.03, tb, 0.035, 0.04]
    in_order, late = _filter(), _filter()
    for t in times:
        in_order.predict(t, NEEDLE.v1, DELTA)
        if t in (ta, tb):
            assert in_order.update(t, *((pa, Ra.ravel()) if t == ta else (pb, Rb.ravel())))
    for t in times:
        if t not in (ta, tb):
            late.predict(t, NEEDLE.v1, DELTA)
    assert late.update(tb, pb, Rb.ravel()) and late.update(ta, pa, Ra.ravel())  # newest first
    assert _same(in_order.state(), late.state(), atol=1e-14)
    assert late.state().counts.updates == 2


def test_a_sample_older_than_the_history_is_rejected_and_counted():
    est = _filter(EstimatorConfig(history=0.1))
    for k in range(1, 101):
        est.predict(k * 0.005, NEEDLE.v1, DELTA)
    before = est.state()
    assert not est.update(0.5 - 0.12, truth().p[0], truth().R[0].ravel())
    s = est.state()
    assert s.counts.rejected_stale == 1 and s.accepted is False and _same(s, before, atol=0)
    assert est.update(0.5 - 0.09, before.p, before.R)  # inside the history


def test_a_5_mm_jump_is_rejected_by_the_gate_and_the_state_does_not_move():
    tr = truth()
    est = _filter()
    for k, p, R in samples(tr, *AURORA, seed=5)[1:41]:  # 1 s of good samples
        for j in range(k - EVERY + 1, k + 1):
            est.predict(tr.t[j], NEEDLE.v1, DELTA)
        assert est.update(tr.t[k], p, R.ravel())
    before = est.state()
    assert not est.update(tr.t[k], p + [0.0, 5.0, 0.0], R.ravel())
    s = est.state()
    assert _same(s, before, atol=0) and s.accepted is False
    assert s.counts.rejected_gate == 1 and s.nis > 1e3
    assert est.update(tr.t[k], p, R.ravel())  # a good one is still taken
    ungated = TipStateEstimator(EstimatorConfig(gate_probability=0.0), NEEDLE)
    ungated.reset(0.0, p, R.ravel())
    assert ungated.update(0.0, p + [0.0, 5.0, 0.0], R.ravel()) and ungated.state().p[1] > p[1] + 1.0


def test_through_a_dropout_the_prediction_stays_close_and_the_covariance_grows():
    tr = truth()
    meas = samples(tr, *AURORA, seed=6)
    gap = (int(10.0 / 0.005), int(10.3 / 0.005))  # steps without samples: 0.3 s
    r = run(EstimatorConfig(), tr, [m for m in meas if not gap[0] < m[0] < gap[1]])
    i0, i1 = gap[0] - 1, gap[1] - 2  # state indices of the last sample before and the step before the next
    sd = r.sd[i0:i1 + 1]
    assert np.all(np.diff(sd, axis=0) > 0) and np.all(sd[-1] > 1.1 * sd[0])   # grows all through the gap
    assert np.abs(r.err_p[i0:i1 + 1]).max() < 0.05 and np.abs(r.err_theta[i0:i1 + 1]).max() < 0.002
    assert r.within(3.0) >= 0.95
    after = r.sd[gap[1] + 40 * EVERY]                                         # 1 s after the gap
    assert np.all(after < sd[-1]) and np.all(after < 1.1 * r.sd[i0])
    assert r.states[-1].counts.updates == len(meas) - 1 - (gap[1] - gap[0]) // EVERY + 1


def test_uneven_steps_and_samples_keep_the_filter_consistent():
    rng = np.random.default_rng(8)
    tr = truth()
    est = _filter()
    k, errs = 0, []
    while k < len(tr.t) - 20:
        k += int(rng.integers(1, 4))  # 5-15 ms steps
        est.predict(tr.t[k], NEEDLE.v1, DELTA)
        if rng.random() < 0.3:
            est.update(tr.t[k], tr.p[k] + rng.normal(0, AURORA[0], 3), (tr.R[k] @ so3.exp(rng.normal(0, AURORA[1], 3))).ravel())
        s = est.state()
        sd = np.sqrt(np.diag(np.reshape(s.cov, (8, 8)))[:6])
        err = np.r_[tr.p[k] - s.p, so3.log(np.reshape(s.R, (3, 3)).T @ tr.R[k])]
        errs.append(np.all(np.abs(err) <= 3 * sd))
    assert np.mean(errs) >= 0.95 and est.state().counts.rejected_gate == 0


def test_the_output_record():
    est = _filter()
    est.predict(0.1, NEEDLE.v1, DELTA)
    s = est.state()
    assert s.t == pytest.approx(0.1) and s.accepted is None and math.isnan(s.nis)
    assert np.allclose(quaternion_to_rotation(*s.q), s.R, atol=1e-12)
    P, R = np.reshape(s.cov, (8, 8)), np.reshape(s.R, (3, 3))
    C = np.reshape(s.pose_cov, (6, 6))  # world axes: the tip-frame rotation block turned by R
    assert np.allclose(C, C.T) and np.all(np.linalg.eigvalsh(C) > 0)
    assert np.allclose(C[3:6, 3:6], R @ P[3:6, 3:6] @ R.T) and np.allclose(C[0:3, 3:6], P[0:3, 3:6] @ R.T)
    assert np.allclose(s.f_cov, P[6:8, 6:8].ravel())
    assert est.update(0.1, s.p, s.R) and est.state().accepted is True and est.state().nis < 1e-12
    log = est.log()
    assert (log["predicts"], log["updates"], log["rejected_gate"], log["rejected_stale"]) == (1, 1, 0, 0)
    assert log["nis_dof"] == 6 and len(log["nis"]) == 1


def test_step_initialises_from_the_first_sample_and_predicts_then_updates():
    tr = truth()
    est = TipStateEstimator(EstimatorConfig(latency=0.01), NEEDLE)
    with pytest.raises(StateError, match="reset"):
        est.state()
    assert est.step(0.0, NEEDLE.v1, DELTA) is None and not est.initialised
    s = est.step(0.02, NEEDLE.v1, DELTA, (0.01, tr.p[0], tr.R[0].ravel()))  # sampled at 0.0
    assert est.initialised and s.t == pytest.approx(0.02) and np.allclose(s.p, tr.p[4], atol=1e-6)
    s = est.step(0.025, NEEDLE.v1, DELTA, (0.03, tr.p[4], tr.R[4].ravel()))
    assert s.accepted is True and s.counts.updates == 1
    assert est.step(0.03, NEEDLE.v1, DELTA).accepted is None
    with pytest.raises(StateError, match="finite"):
        est.update(0.03, (0.0, math.nan, 0.0), tr.R[0].ravel())
    est.reset(1.0, tr.p[0], tr.R[0].ravel())
    assert est.state().counts.updates == 0 and est.log()["predicts"] == 0
