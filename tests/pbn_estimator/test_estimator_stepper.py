"""EstimatorStepper: the estimator's per-input logic on plain values (stamp pairing, the pose gate,
prediction through rejected or missing samples, halts, re-sent steps)."""

from __future__ import annotations

import math

from pbn.config import load_config
from pbn_estimator.stepper import EstimatorStepper
from pbn_interfaces_py.rotations import rotation, rotation_to_quaternion

from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
MS = 10_000_000  # ns
Q0 = rotation_to_quaternion(rotation(0.0, 0.0, 0.0))
S = (17.5, 17.5, 17.5, 17.5)  # level segments: delta = 0, the needle goes straight along x


def stepper(pairing: str = "stamp") -> EstimatorStepper:
    return EstimatorStepper(CFG.estimator, CFG.needle, CFG.safety, pairing)


def pose(k: int):
    return (CFG.needle.v1 * k * 0.01, 0.0, 0.0), Q0


def test_a_step_needs_its_pose_and_joints_and_tracks_a_straight_insertion():
    s = stepper()
    for k in range(50):
        assert s.add("pose", k * MS, pose(k)) == []
        (out,) = s.add("joints", k * MS, S)
        assert out.ns == k * MS
    st = out.state
    assert math.dist(st.p, pose(49)[0]) < 1e-3 and max(abs(v) for v in st.v) < 1e-9
    assert s.steps == 50 and s.predicted_only == 0


def test_a_rejected_or_missing_pose_is_a_prediction_and_the_step_still_gets_a_state():
    s = stepper()
    for k in range(10):
        s.add("pose", k * MS, pose(k)), s.add("joints", k * MS, S)
    (out,) = s.add("pose", 10 * MS, ((math.nan, 0.0, 0.0), Q0)) + s.add("joints", 10 * MS, S)
    (out2,) = s.add("pose", 11 * MS, None) + s.add("joints", 11 * MS, S)
    assert s.predicted_only == 2 and s.gate.rejected_total == 1
    # predicted along the straight path: v1 * t
    assert abs(out2.state.p[0] - CFG.needle.v1 * 0.11) < 1e-3 and out2.state.p[0] > out.state.p[0]


def test_while_halted_nothing_is_output_and_the_filter_holds_the_tip_still():
    s = stepper()
    for k in range(10):
        s.add("pose", k * MS, pose(k)), s.add("joints", k * MS, S)
    x_halt = s.last_out.state.p[0]
    s.on_halt(True)
    for k in range(10, 30):  # the needle stands still at the halt point
        assert s.add("pose", k * MS, pose(9)) + s.add("joints", k * MS, S) == []
    assert abs(s.filter.state().p[0] - x_halt) < 1e-3  # not the 0.2 mm a running insertion would add
    s.on_halt(False)
    (out,) = s.add("pose", 30 * MS, pose(9)) + s.add("joints", 30 * MS, S)
    assert abs(out.state.p[0] - x_halt) < CFG.needle.v1 * 0.01 + 1e-3  # one period inserting again


def test_re_sent_steps_repeat_older_stamps_give_nothing_and_latest_pairs_the_newest_joints():
    s = stepper()
    s.add("pose", MS, pose(1))
    (out,) = s.add("joints", MS, S)
    assert s.add("pose", MS, pose(1)) == [out] and s.add("joints", 0, S) == []
    latest = stepper("latest")
    assert latest.add("pose", 0, pose(0)) == []  # no joint state yet
    latest.add("joints", 12345, S)
    assert [o.ns for o in latest.add("pose", MS, pose(1))] == [MS]


def test_a_pose_1000_s_ahead_is_dropped_and_the_filter_goes_on():
    """Issue 17: a bogus stamp never reaches the filter (it would predict 1000 s ahead)."""
    s = stepper()
    for k in range(5):
        s.add("pose", k * MS, pose(k))
        s.add("joints", k * MS, S)
    t_before = s.filter.state().p
    assert s.add("pose", 1000 * 10**9, ((math.nan, 0.0, 0.0), Q0)) == []
    assert s.add("joints", 1000 * 10**9, S) == []
    assert s.stamps.rejected["stamp_future"] == 2 and s.filter.state().p == t_before
    for k in range(5, 20):
        s.add("pose", k * MS, pose(k))
        (out,) = s.add("joints", k * MS, S)
        assert out.ns == k * MS
    assert s.steps == 20 and s.predicted_only == 0
