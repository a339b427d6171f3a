"""HLCStepper: the HLC's per-sample logic on plain values (pose gate, zero-order hold, re-sent
steps, halts)."""

from __future__ import annotations

import math

from pbn.config import build_path, load_config
from pbn_hlc.stepper import HLCOutput, HLCStepper

from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
DT = 0.01
MS = 10_000_000  # ns
Q = (0.0, 0.0, 0.0, 1.0)


def stepper() -> HLCStepper:
    return HLCStepper(CFG.hlc, build_path(CFG), CFG.needle.v1, CFG.needle.kmax, CFG.safety, DT)


def pose(x_mm: float = 0.0, y_mm: float = 1.0, bad: bool = False):
    return (math.nan if bad else x_mm, y_mm, 0.0), Q


def test_a_new_pose_steps_with_its_stamp_target_and_errors():
    s = stepper()
    out = s.on_pose(0, *pose())
    assert isinstance(out, HLCOutput) and out.ns == 0 and not out.held and s.steps == 1
    assert out.s == 0.0 and len(out.errors) == 6
    assert abs(out.errors[1] - 1.0) < 0.05  # the tip 1 mm along y of the path's start
    out2 = s.on_pose(MS, *pose(0.05))
    assert out2.ns == MS and out2.s > 0.0 and s.steps == 2


def test_a_rejected_pose_holds_the_last_command_with_its_own_stamp_and_does_not_step():
    s = stepper()
    c0 = s.on_pose(0, *pose())
    s_before = s.hlc.s
    c1 = s.on_pose(MS, *pose(bad=True))
    assert c1.ns == MS and (c1.vy, c1.vz) == (c0.vy, c0.vz) and c1.held and c1.errors is None
    assert s.held == 1 and s.steps == 1 and s.hlc.s == s_before
    assert s.gate.rejected_total == 1
    assert s.on_pose(MS, *pose(bad=True)) is c1  # re-sent: repeated ...
    assert s.gate.rejected_total == 1  # ... and counted once


def test_a_jump_is_rejected_and_the_first_rejection_before_any_command_gives_nothing():
    s = stepper()
    assert s.on_pose(0, *pose(bad=True)) is None
    s.on_pose(MS, *pose())
    out = s.on_pose(2 * MS, *pose(x_mm=CFG.safety.max_jump_mm * 2))
    assert s.held == 1 and out.held and out.ns == 2 * MS


def test_re_sent_steps_repeat_older_stamps_are_dropped():
    s = stepper()
    first = s.on_pose(MS, *pose())
    assert s.on_pose(MS, *pose()) is first and s.steps == 1
    assert s.on_pose(0, *pose()) is None and s.steps == 1


def test_halted_nothing_steps_and_resume_forgets_the_jump_reference():
    s = stepper()
    s.on_pose(0, *pose())
    s.on_halt(True)
    assert s.on_pose(MS, *pose()) is None and s.steps == 1
    s.on_halt(False)  # the tip was moved by hand while halted: the jump check starts afresh
    out = s.on_pose(2 * MS, *pose(x_mm=CFG.safety.max_jump_mm * 2))
    assert s.steps == 2 and s.held == 0 and out.ns == 2 * MS


# ---------------------------------------------------------------- stamps (issue 17)
BIG = 1000 * 1_000_000_000  # +1000 s
EPOCH = 1_765_000_000 * 1_000_000_000


def test_a_pose_1000_s_ahead_is_rejected_and_the_good_poses_after_it_are_accepted():
    """The measured bug: one pose stamped +1000 s made the HLC drop every later real pose."""
    s = stepper()
    s.on_pose(0, *pose())
    assert s.on_pose(BIG, *pose(0.05)) is None  # no output with a bogus stamp, no hold either
    assert s.stamps.rejected["stamp_future"] == 1 and s.held == 0 and s.last_ns == 0
    outs = [s.on_pose(k * MS, *pose(0.05 * k)) for k in range(1, 20)]
    assert all(o is not None and not o.held and o.ns == k * MS for k, o in zip(range(1, 20), outs))
    assert s.steps == 20 and s.stamps.rejected_total == 1
    assert s.on_pose(BIG, *pose(1.0)) is None and s.stamps.rejected["stamp_future"] == 1  # re-sent: counted once


def test_a_nan_pose_with_a_huge_epoch_stamp_changes_nothing():
    s = stepper()
    s.on_pose(0, *pose())
    gate_ref = s.gate.last
    assert s.on_pose(EPOCH, *pose(bad=True)) is None
    assert s.last_ns == 0 and s.gate.last == gate_ref and s.held == 0
    outs = [s.on_pose(k * MS, *pose(0.05 * k)) for k in range(1, 10)]
    assert all(o is not None and not o.held for o in outs) and s.steps == 10


def test_a_gate_rejected_pose_holds_but_does_not_advance_the_last_stamp():
    """The held branch used to set last_ns to the rejected sample's stamp: a NaN pose stamped
    far ahead (within the stamp limits here: real time off) then blocked every later pose."""
    s = stepper()
    c0 = s.on_pose(0, *pose())
    held = s.on_pose(50 * MS, *pose(bad=True))  # 0.5 s ahead: a plausible stamp, a bad pose
    assert held.held and held.ns == 50 * MS and s.last_ns == 0 and s.last_out == c0
    assert s.on_pose(50 * MS, *pose(bad=True)) == held and s.held == 1  # re-sent: the same answer
    out = s.on_pose(MS, *pose(0.05))
    assert out is not None and not out.held and out.ns == MS and s.steps == 2


def test_real_time_a_pose_ahead_of_the_clock_is_rejected():
    clock = [7_000_000_000]
    s = HLCStepper(CFG.hlc, build_path(CFG), CFG.needle.v1, CFG.needle.kmax, CFG.safety, DT, clock=lambda: clock[0])
    assert s.on_pose(EPOCH, *pose()) is not None
    clock[0] += MS
    assert s.on_pose(EPOCH + MS + BIG, *pose(0.05)) is None and s.stamps.rejected["stamp_future"] == 1
    assert s.on_pose(EPOCH + MS, *pose(0.05)).ns == EPOCH + MS
    clock[0] += 2_000_000_000
    assert s.on_pose(EPOCH + 2 * MS, *pose(0.1)) is None and s.stamps.rejected["stamp_old"] == 1
