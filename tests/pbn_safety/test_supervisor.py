"""The safety supervisor's state machine (times in s)."""

from __future__ import annotations

import dataclasses

from pbn_safety.config import SafetyConfig
from pbn_safety.supervisor import SafetySupervisor

CFG = SafetyConfig(pose_timeout=0.05)


def test_nothing_is_watched_before_the_start():
    s = SafetySupervisor(CFG)
    assert not s.tick(100.0).halted


def test_poses_within_the_timeout_keep_it_running():
    s = SafetySupervisor(CFG)
    s.start(0.0)
    for k in range(100):
        s.pose(k * 0.01)
        assert not s.tick(k * 0.01 + 0.049).halted


def test_tracker_loss_halts_just_after_the_timeout_and_names_the_cause():
    s = SafetySupervisor(CFG)
    s.start(0.0)
    s.pose(1.0)
    assert not s.tick(1.0499).halted
    d = s.tick(1.0501)
    assert d.halted and d.changed and "tracker loss" in d.reason and "0.05" in d.reason
    assert not s.tick(1.06).changed  # reported once


def test_no_pose_at_all_after_the_start_is_a_loss_too():
    s = SafetySupervisor(CFG)
    s.start(2.0)
    assert s.tick(2.06).halted


def test_manual_resume_needs_fresh_poses_and_a_request():
    s = SafetySupervisor(CFG)
    s.start(0.0)
    s.pose(0.0)
    s.tick(0.1)
    assert s.state == "halted"
    assert s.pose(0.2).halted  # poses back: still halted (manual)
    assert s.resume(0.4).halted and "refused" in s.resume(0.4).reason  # stale again by now
    s.pose(0.5)
    d = s.resume(0.51)
    assert not d.halted and d.changed and s.resumes == 1


def test_auto_resume_when_poses_return():
    s = SafetySupervisor(dataclasses.replace(CFG, resume="auto"))
    s.start(0.0)
    s.pose(0.0)
    s.tick(0.1)
    d = s.pose(0.2)
    assert not d.halted and d.changed


def test_an_external_halt_is_final():
    s = SafetySupervisor(dataclasses.replace(CFG, resume="auto"))
    s.start(0.0)
    d = s.halt("node 'hlc' hung")
    assert d.halted and d.changed
    s.pose(0.01)
    assert s.state == "halted"
    assert s.resume(0.01).halted and "final" in s.resume(0.01).reason


def test_the_end_of_the_insertion_is_not_a_tracker_loss():
    s = SafetySupervisor(CFG)
    s.start(0.0, duration=1.0)
    s.pose(0.99)
    assert not s.tick(1.2).halted


def test_a_stalled_supervisor_defers_its_verdict_by_one_tick():
    """The supervisor's process was descheduled for 0.2 s: its timer and the poses that arrived
    meanwhile become due together. The first tick back must not halt on stale knowledge."""
    s = SafetySupervisor(CFG)  # pose_timeout 0.05 s: a gap > 0.025 s between ticks is a stall
    s.start(0.0)
    for k in range(10):
        s.pose(k * 0.01)
        s.tick(k * 0.01 + 0.005)
    d = s.tick(0.3)  # back after the stall; the queued poses are handled after this tick
    assert not d.halted and s.deferred == 1
    s.pose(0.3)
    assert not s.tick(0.31).halted  # the poses were there: no tracker loss
    # a real loss during a stall is still caught, one tick later
    assert not s.tick(0.6).halted and s.deferred == 2
    d = s.tick(0.61)
    assert d.halted and "tracker loss" in d.reason


def test_a_halt_another_node_announces_is_adopted_and_can_be_resumed_but_not_auto():
    sup = SafetySupervisor(SafetyConfig(resume="auto"))
    sup.start(0.0)
    sup.pose(0.05)
    d = sup.announced()
    assert d.halted and d.changed and "announced on /pbn/halt" in d.reason
    assert not sup.announced().changed  # once
    assert not sup.pose(0.1).changed  # auto resume is for tracker losses only: the cause is elsewhere
    d = sup.resume(0.1)
    assert d.changed and not d.halted
