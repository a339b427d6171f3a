"""The pose gate: NaN/Inf, non-unit quaternions, workspace box and jumps from the last accepted pose."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pbn_safety.config import SafetyConfig
from pbn_safety.gate import JUMP, NAN, QUATERNION, REASONS, WORKSPACE, PoseGate, rotation_angle

CFG = SafetyConfig()
I = (0.0, 0.0, 0.0, 1.0)


def quat(axis, angle):
    n = math.sqrt(sum(a * a for a in axis))
    s = math.sin(angle / 2) / n
    return (axis[0] * s, axis[1] * s, axis[2] * s, math.cos(angle / 2))


def test_accepts_a_good_pose_and_counts():
    g = PoseGate(CFG)
    assert g.check((0.0, 0.0, 0.0), I) is None
    assert g.check((1.0, 0.5, -0.3), quat((0, 1, 0), 0.1)) is None
    assert g.accepted == 2 and g.rejected == {r: 0 for r in REASONS}
    assert g.log() == {"accepted": 2, "rejected": 0, "rejected_nan": 0, "rejected_quaternion": 0,
                       "rejected_workspace": 0, "rejected_jump": 0}


@pytest.mark.parametrize("p, q", [
    ((math.nan, 0, 0), I), ((0, math.inf, 0), I), ((0, 0, -math.inf), I),
    ((0, 0, 0), (math.nan, 0, 0, 1)), ((0, 0, 0), (0, 0, 0, math.inf)),
])
def test_nan_or_inf_anywhere_is_nan(p, q):
    g = PoseGate(CFG)
    assert g.check(p, q) == NAN
    assert g.rejected[NAN] == 1 and g.accepted == 0


@pytest.mark.parametrize("q", [(0, 0, 0, 2), (0, 0, 0, 0), (0, 0, 0, 1 + 1.1e-3), (0.5, 0.5, 0.5, 0.4)])
def test_non_unit_quaternion(q):
    assert PoseGate(CFG).check((0, 0, 0), q) == QUATERNION


def test_quaternion_within_tolerance_passes_and_minus_q_is_the_same_rotation():
    g = PoseGate(CFG)
    assert g.check((0, 0, 0), (0, 0, 0, 1 + 0.9e-3)) is None
    assert g.check((0, 0, 0), (0, 0, 0, -1.0)) is None   # -q: no rotation, no jump


@pytest.mark.parametrize("p", [(1e4, 0, 0), (-50.001, 0, 0), (250.001, 0, 0), (0, 100.5, 0), (0, 0, -100.5)])
def test_outside_the_workspace(p):
    assert PoseGate(CFG).check(p, I) == WORKSPACE


def test_workspace_bounds_are_inclusive():
    g = PoseGate(CFG)
    assert g.reason((-50.0, -100.0, -100.0), I) is None
    assert g.reason((250.0, 100.0, 100.0), I) is None


def test_position_jump_is_measured_from_the_last_accepted_pose():
    g = PoseGate(CFG)  # max_jump_mm = 2
    assert g.check((0, 0, 0), I) is None
    assert g.check((0, 10.0, 0), I) == JUMP            # the outlier
    assert g.check((0, 1.5, 0), I) is None             # next good pose: 1.5 mm from (0,0,0), passes
    assert g.check((0, 3.4, 0), I) is None             # 1.9 mm from (0, 1.5, 0)
    assert g.check((0, 5.5, 0), I) == JUMP             # 2.1 mm
    assert g.rejected[JUMP] == 2 and g.accepted == 3


def test_rotation_jump():
    g = PoseGate(CFG)  # max_jump_rad = 0.2
    assert g.check((0, 0, 0), I) is None
    assert g.check((0, 0, 0), quat((1, 1, 0), 0.25)) == JUMP
    assert g.check((0, 0, 0), quat((1, 1, 0), 0.15)) is None
    assert g.check((0, 0, 0), quat((1, 1, 0), 0.30)) is None   # 0.15 rad from the last accepted


def test_reset_forgets_the_reference_but_keeps_counts():
    g = PoseGate(CFG)
    g.check((0, 0, 0), I)
    assert g.check((0, 50.0, 0), I) == JUMP
    g.reset()
    assert g.check((0, 50.0, 0), I) is None
    assert g.accepted == 2 and g.rejected[JUMP] == 1


def test_rejected_samples_never_move_the_reference():
    g = PoseGate(CFG)
    g.check((0, 0, 0), I)
    for bad in [((math.nan, 0, 0), I), ((0, 0, 0), (0, 0, 0, 2)), ((1e4, 0, 0), I), ((0, 9, 0), I)]:
        assert g.check(*bad) is not None
    assert g.last == ((0.0, 0.0, 0.0), I)


def test_rotation_angle():
    assert rotation_angle(I, I) == 0.0
    assert rotation_angle(I, quat((0, 0, 1), 0.3)) == pytest.approx(0.3, abs=1e-12)
    assert rotation_angle(quat((0, 1, 0), 0.2), quat((0, 1, 0), -0.1)) == pytest.approx(0.3, abs=1e-12)
    assert rotation_angle(I, quat((1, 0, 0), math.pi)) == pytest.approx(math.pi, abs=1e-12)
    q = quat((1, 2, 3), 0.7)
    assert rotation_angle(q, tuple(-v for v in q)) == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------- properties
coord = st.floats(-40.0, 90.0)
unit_axis = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda a: sum(v * v for v in a) > 1e-4)
pose = st.tuples(st.tuples(coord, coord, coord), unit_axis, st.floats(-math.pi, math.pi))


@settings(max_examples=300, deadline=None)
@given(start=pose, steps=st.lists(st.tuples(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),
                                            unit_axis, st.floats(-0.99, 0.99)), max_size=20))
def test_any_finite_pose_in_the_box_within_jump_bounds_is_accepted(start, steps):
    g = PoseGate(CFG)
    p, axis, ang = start
    q = quat(axis, ang)
    assert g.check(p, q) is None
    for dp, ax, frac in steps:
        n = math.sqrt(sum(v * v for v in dp)) or 1.0
        scale = 0.99 * CFG.max_jump_mm / n if n > 1.0 else 0.99 * CFG.max_jump_mm
        p_new = tuple(a + b * scale for a, b in zip(p, dp))
        assume(all(lo <= v <= hi for v, lo, hi in zip(p_new, CFG.workspace_min, CFG.workspace_max)))
        dq = quat(ax, frac * CFG.max_jump_rad)   # rotate by less than the bound
        x1, y1, z1, w1 = q
        x2, y2, z2, w2 = dq
        q_new = (w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                 w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2)
        assert g.check(p_new, q_new) is None
        p, q = p_new, q_new
    assert g.rejected_total == 0


finite_or_not = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=300, deadline=None)
@given(vals=st.lists(st.floats(-10, 10), min_size=7, max_size=7), idx=st.integers(0, 6),
       bad=st.sampled_from([math.nan, math.inf, -math.inf]), warm=st.booleans())
def test_nan_anywhere_is_always_rejected(vals, idx, bad, warm):
    g = PoseGate(CFG)
    if warm:
        g.check((0, 0, 0), I)
    vals[idx] = bad
    assert g.check(tuple(vals[:3]), tuple(vals[3:])) == NAN


@settings(max_examples=300, deadline=None)
@given(seq=st.lists(st.tuples(st.tuples(finite_or_not, finite_or_not, finite_or_not),
                              st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-1.2, 1.2),
                                        st.floats(-1.2, 1.2))), min_size=1, max_size=30),
       max_jump_mm=st.floats(0.01, 50), max_jump_rad=st.floats(0.01, 3.0))
def test_never_accepts_a_jump_beyond_the_bound_from_the_last_accepted(seq, max_jump_mm, max_jump_rad):
    cfg = SafetyConfig(max_jump_mm=max_jump_mm, max_jump_rad=max_jump_rad, quaternion_tol=0.3,
                       workspace_min=(-1e4, -1e4, -1e4), workspace_max=(1e4, 1e4, 1e4))
    g = PoseGate(cfg)
    last = None
    for p, q in seq:
        r = g.check(p, q)
        if r is None:
            assert all(math.isfinite(v) for v in (*p, *q))
            n = math.sqrt(sum(v * v for v in q))
            assert abs(n - 1) <= cfg.quaternion_tol
            qn = tuple(v / n for v in q)
            if last is not None:
                assert math.dist(p, last[0]) <= max_jump_mm
                assert rotation_angle(last[1], qn) <= max_jump_rad
            last = (p, qn)
    assert g.accepted + g.rejected_total == len(seq)


def test_rejection_log_is_rate_limited_and_counts():
    from pbn_safety.gate import RejectionLog

    t = [0.0]
    log = RejectionLog(1.0, clock=lambda: t[0])
    first = log.note("rejected A", {"nan": 1, "jump": 0})
    assert first == "rejected A; rejected so far: nan 1"
    for k in range(5):
        t[0] += 0.1
        assert log.note("rejected B", {"nan": 2 + k}) is None
    t[0] = 1.0
    line = log.note("rejected C", {"nan": 7, "jump": 1})
    assert line == "rejected C (+5 more since the last line); rejected so far: nan 7, jump 1"
    assert log.flush({"nan": 7}) is None              # nothing suppressed
    t[0] = 1.5
    assert log.note("rejected D", {"nan": 8}) is None
    assert log.flush({"nan": 8}) is None              # period not over yet
    t[0] = 2.0
    assert log.flush({"nan": 8}) == "1 more rejected since the last line; rejected so far: nan 8"
    assert log.flush({"nan": 8}) is None
