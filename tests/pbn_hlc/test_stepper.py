"""HLCStepper: the HLC node's per-message logic (pose gate, zero-order hold, re-sent steps, halts)."""

from __future__ import annotations

import math

from geometry_msgs.msg import PoseStamped

from pbn.config import load_config, build_path
from pbn_hlc.stepper import HLCStepper
from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
DT = 0.01
MS = 10_000_000  # ns


def stepper() -> HLCStepper:
    return HLCStepper(CFG.hlc, build_path(CFG), CFG.needle.v1, CFG.needle.kmax, CFG.safety, DT)


def pose(ns: int, x_mm: float = 0.0, y_mm: float = 1.0, bad: bool = False) -> PoseStamped:
    m = msgs.fill_pose(PoseStamped(), (x_mm, y_mm, 0.0), (1, 0, 0, 0, 1, 0, 0, 0, 1), ns)
    if bad:
        m.pose.position.x = math.nan
    return m


def cmd(out):
    (topic, msg), = [o for o in out if o[0] is tp.COMMAND_REF]
    return msgs.stamp_to_ns(msg.header.stamp), msgs.read_command(msg)


def test_a_new_pose_steps_and_the_command_comes_first_views_only_if_wanted():
    s = stepper()
    out = s.on_pose(0, pose(0))
    assert [t for t, _ in out] == [tp.COMMAND_REF] and s.steps == 1
    out = s.on_pose(MS, pose(MS, 0.05), wanted=lambda t: True)
    assert [t for t, _ in out] == [tp.COMMAND_REF, tp.VIRTUAL_TARGET, tp.TRACKING_ERROR]
    err = out[2][1]
    assert err.header.frame_id == tp.TARGET_FRAME and msgs.stamp_to_ns(err.header.stamp) == MS


def test_a_rejected_pose_holds_the_last_command_with_its_own_stamp_and_does_not_step():
    s = stepper()
    _, c0 = cmd(s.on_pose(0, pose(0)))
    s_before = s.hlc.s
    ns, c1 = cmd(s.on_pose(MS, pose(MS, bad=True)))
    assert ns == MS and c1 == c0 and s.held == 1 and s.steps == 1 and s.hlc.s == s_before
    assert s.gate.rejected_total == 1
    assert s.on_pose(MS, pose(MS, bad=True)) == [(tp.COMMAND_REF, s.last_out[0][1])]  # re-sent: repeated
    assert s.gate.rejected_total == 1  # ... and counted once


def test_a_jump_is_rejected_and_the_first_rejection_before_any_command_gives_nothing():
    s = stepper()
    assert s.on_pose(0, pose(0, bad=True)) == []
    s.on_pose(MS, pose(MS))
    out = s.on_pose(2 * MS, pose(2 * MS, x_mm=CFG.safety.max_jump_mm * 2))
    assert s.held == 1 and cmd(out)[0] == 2 * MS


def test_re_sent_steps_repeat_older_stamps_are_dropped():
    s = stepper()
    first = s.on_pose(MS, pose(MS))
    assert s.on_pose(MS, pose(MS)) == first and s.steps == 1
    assert s.on_pose(0, pose(0)) == [] and s.steps == 1


def test_halted_nothing_steps_and_resume_forgets_the_jump_reference():
    s = stepper()
    s.on_pose(0, pose(0))
    s.on_halt(True)
    assert s.on_pose(MS, pose(MS)) == [] and s.steps == 1
    s.on_halt(False)  # the tip was moved by hand while halted: the jump check starts afresh
    out = s.on_pose(2 * MS, pose(2 * MS, x_mm=CFG.safety.max_jump_mm * 2))
    assert s.steps == 2 and s.held == 0 and cmd(out)[0] == 2 * MS
