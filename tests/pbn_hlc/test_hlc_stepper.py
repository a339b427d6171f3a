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
