"""AllocatorStepper: the allocator's per-input logic on plain values (pairing, the bounds check
that blocks an output, re-sent steps, halts)."""

from __future__ import annotations

import math

from pbn.config import load_config
from pbn_allocator.allocator import AllocationProblem, SegmentAllocator
from pbn_allocator.stepper import AllocatorStepper

from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
DT = 0.01
MS = 10_000_000  # ns
S0 = (1.0, 2.0, 0.5, 0.0)


def stepper(pairing: str = "stamp") -> AllocatorStepper:
    return AllocatorStepper(CFG.needle, CFG.allocator, DT, pairing)


def test_a_paired_step_gives_the_allocators_solution_in_mm():
    s = stepper()
    assert s.add("cmd", 0, (0.2, -0.1)) == []
    (ns, S), = s.add("joints", 0, S0)
    off = CFG.needle.offset_ref
    want = SegmentAllocator(CFG.allocator).solve(AllocationProblem((0.2 * off, -0.1 * off), S0, DT)).S
    assert ns == 0 and S == tuple(want) and s.steps == 1
    ac = CFG.allocator
    assert all(ac.b_lower <= v <= ac.b_upper and abs(v - p) <= ac.rate_max * DT + 1e-12 for v, p in zip(S, S0))


def test_re_sent_steps_repeat_and_halts_publish_nothing():
    s = stepper()
    s.add("cmd", 0, (0.2, -0.1))
    first = s.add("joints", 0, S0)
    assert s.add("cmd", 0, (0.2, -0.1)) == first and s.steps == 1
    s.on_halt(True)
    assert s.add("cmd", MS, (0.2, -0.1)) + s.add("joints", MS, S0) == []


def test_nan_joints_are_blocked_never_published():
    s = stepper()
    s.add("cmd", 0, (0.2, -0.1))
    assert s.add("joints", 0, (math.nan,) * 4) == [] and s.blocked == 1


def test_latest_pairing_ignores_nan_joint_states_and_waits_for_a_finite_one():
    s = stepper("latest")
    assert s.add("joints", 5, (math.nan,) * 4) == []
    assert s.add("cmd", 0, (0.2, -0.1)) == []  # no finite joint state yet
    s.add("joints", 7, S0)
    assert [ns for ns, _ in s.add("cmd", MS, (0.2, -0.1))] == [MS]


def test_inputs_1000_s_ahead_are_dropped_and_the_next_steps_go_on():
    """Issue 17: the allocator's inputs pass the stamp check too."""
    s = stepper()
    assert len(s.add("cmd", 0, (0.0, 0.0)) + s.add("joints", 0, S0)) == 1
    big = 1000 * 10**9
    assert s.add("cmd", big, (0.1, 0.0)) == [] and s.add("joints", big, S0) == []
    assert s.stamps.rejected["stamp_future"] == 2
    out = [o for k in range(1, 5) for o in s.add("cmd", k * MS, (0.0, 0.0)) + s.add("joints", k * MS, S0)]
    assert [ns for ns, _ in out] == [k * MS for k in range(1, 5)] and s.steps == 5


def _rate_ok(S, ref, tol=1e-12):
    r = CFG.allocator.rate_max * DT
    return all(abs(a - b) <= r + tol for a, b in zip(S, ref))


def test_real_time_rate_budget_starts_from_the_last_target_not_the_lagging_measured_offsets():
    """An actuator one period behind: the measured offsets are our target of two steps ago. The
    budget starts from our last target, so the segments move at rate_max, not rate_max / 2."""
    s = stepper("latest")
    r = CFG.allocator.rate_max * DT
    s.add("joints", 0, S0)
    big = (5.0, 5.0)  # saturates: every step uses its whole budget
    (_, S1), = s.add("cmd", MS, big)
    assert _rate_ok(S1, S0) and max(abs(a - b) for a, b in zip(S1, S0)) > r - 1e-9
    s.add("joints", MS, S0)  # the actuator has not moved yet
    (_, S2), = s.add("cmd", 2 * MS, big)
    assert _rate_ok(S2, S1) and max(abs(a - b) for a, b in zip(S2, S1)) > r - 1e-9  # from S1, not S0
    want = SegmentAllocator(CFG.allocator).solve(
        AllocationProblem((5.0 * CFG.needle.offset_ref, 5.0 * CFG.needle.offset_ref), S1, DT)).S
    assert S2 == tuple(want)
    ac = CFG.allocator
    assert all(ac.b_lower <= v <= ac.b_upper for v in S2)


def test_real_time_rate_budget_starts_again_from_the_measured_offsets_after_a_halt():
    s = stepper("latest")
    s.add("joints", 0, S0)
    (_, S1), = s.add("cmd", MS, (5.0, 5.0))
    s.on_halt(True)
    assert s.add("cmd", 2 * MS, (5.0, 5.0)) == []
    moved = (3.0, 3.0, 3.0, 3.0)  # the segments were moved during the halt
    s.add("joints", 2 * MS, moved)
    s.on_halt(False)
    (_, S3), = s.add("cmd", 3 * MS, (5.0, 5.0))
    assert _rate_ok(S3, moved)


def test_lockstep_rate_budget_starts_from_the_last_target_behind_a_lagging_actuator():
    """Lockstep too (issue 14, plant.actuator_*): the sim's segments lag our targets, so the
    budget starts from our last target, not from the step's joint state."""
    s = stepper()
    off = CFG.needle.offset_ref
    big = (5.0, 5.0)
    s.add("cmd", 0, big)
    (_, S1), = s.add("joints", 0, S0)
    s.add("cmd", MS, big)
    (_, S2), = s.add("joints", MS, S0)  # the segments have not moved
    want = SegmentAllocator(CFG.allocator).solve(AllocationProblem((5.0 * off, 5.0 * off), S1, DT)).S
    assert S2 == tuple(want) and S2 != S1


def test_lockstep_rate_budget_starts_again_from_the_joint_state_after_a_halt():
    s = stepper()
    s.add("cmd", 0, (5.0, 5.0))
    s.add("joints", 0, S0)
    s.on_halt(True)
    s.on_halt(False)
    moved = (3.0, 3.0, 3.0, 3.0)
    s.add("cmd", MS, (5.0, 5.0))
    (_, S), = s.add("joints", MS, moved)
    assert _rate_ok(S, moved)
