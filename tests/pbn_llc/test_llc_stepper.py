"""LLCStepper: the LLC's per-input logic on plain values (pairing by stamp or newest joints,
pose gate and NaN joints -> zero-order hold, re-sent steps, halts)."""

from __future__ import annotations

import math

from pbn.config import load_config
from pbn_llc.llc import AdaptiveLLC, LLCObservation
from pbn_llc.stepper import LLCOutput, LLCStepper

from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
DT = 0.01
MS = 10_000_000  # ns
POSE = ((0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
S0 = (1.0, 2.0, 0.5, 0.0)


def stepper(pairing: str = "stamp") -> LLCStepper:
    return LLCStepper(CFG.needle, CFG.llc, CFG.safety, DT, pairing)


def feed(s: LLCStepper, ns: int, ref=(0.01, -0.005), pose=POSE, S=S0) -> list[LLCOutput]:
    return s.add("joints", ns, S) + s.add("pose", ns, pose) + s.add("ref", ns, ref)


def test_a_complete_step_is_the_core_on_the_same_observation():
    s = stepper()
    out, = feed(s, 0)
    # the core alone, on what the stepper derives: the realised delta of S0, no estimate yet, not limited
    core = AdaptiveLLC(CFG.llc, CFG.needle.efm.mean, CFG.needle.v1)
    off = CFG.needle.offset_ref
    from pbn_interfaces_py.needle import project
    dy, dz = project(S0, off)
    want = core.step(LLCObservation(0.01, -0.005, s.est.vy, s.est.vz, dy, dz, False), DT)
    assert out == LLCOutput(0, want.dy, want.dz) and s.steps == 1


def test_inputs_in_any_order_pair_by_stamp():
    # DDS orders each topic, not across topics: the next step's ref may come before this step's joints
    s = stepper()
    assert s.add("ref", 0, (0.0, 0.0)) == [] and s.add("ref", MS, (0.0, 0.0)) == []
    assert s.add("pose", 0, POSE) == [] and s.add("joints", 0, S0) != []
    assert [o.ns for o in s.add("joints", MS, S0) + s.add("pose", MS, POSE)] == [MS]


def test_nan_joints_or_a_rejected_pose_hold_the_last_command_and_are_counted_once():
    s = stepper()
    first, = feed(s, 0)
    held, = feed(s, MS, S=(math.nan,) * 4)
    assert (held.ns, held.dy, held.dz) == (MS, first.dy, first.dz) and s.held == 1 and s.steps == 1
    assert s.rejected_joints == 1
    held2, = feed(s, 2 * MS, pose=((math.nan, 0.0, 0.0), POSE[1]))
    assert held2.ns == 2 * MS and s.held == 2 and s.gate.rejected_total == 1


def test_re_sent_steps_repeat_and_halts_produce_nothing():
    s = stepper()
    out, = feed(s, 0)
    assert s.add("pose", 0, POSE) == [out] and s.steps == 1
    s.on_halt(True)
    assert feed(s, MS) == [] and s.steps == 1
    s.on_halt(False)
    assert [o.ns for o in feed(s, 2 * MS)] == [2 * MS]


def test_latest_pairing_uses_the_newest_joint_state():
    s = stepper("latest")
    assert s.add("joints", 123, S0) == []  # any stamp: kept as the newest
    out = s.add("pose", MS, POSE) + s.add("ref", MS, (0.0, 0.0))
    assert [o.ns for o in out] == [MS]


# ---------------------------------------------------------------- stamps (issue 17)
BIG = 1000 * 1_000_000_000  # +1000 s


def test_inputs_1000_s_ahead_are_dropped_and_the_next_steps_go_on():
    s = stepper()
    feed(s, 0)
    for key, value in (("pose", POSE), ("ref", (0.0, 0.0)), ("joints", S0)):
        assert s.add(key, BIG, value) == []
    assert s.stamps.rejected["stamp_future"] == 3 and s.held == 0 and s.gate.accepted == 1
    outs = [o for k in range(1, 10) for o in feed(s, k * MS)]
    assert [o.ns for o in outs] == [k * MS for k in range(1, 10)] and s.steps == 10 and s.held == 0


def test_a_nan_pose_with_a_huge_stamp_changes_nothing():
    s = stepper()
    feed(s, 0)
    ref = s.gate.last
    assert s.add("pose", 10**6 * BIG, ((math.nan, 0.0, 0.0), POSE[1])) == []
    assert s.gate.last == ref and s.gate.rejected_total == 0 and s.stamps.rejected["stamp_future"] == 1
    assert [o.ns for o in feed(s, MS)] == [MS] and s.steps == 2


def test_an_older_stamp_on_one_input_is_rejected_as_out_of_order():
    s = stepper()
    feed(s, 0)
    feed(s, MS)
    assert s.add("joints", 0, S0) == []  # older than the stream's last accepted stamp (MS)
    assert s.add("ref", MS // 2, (0.0, 0.0)) == [] and s.stamps.rejected["stamp_order"] == 2
    assert [o.ns for o in feed(s, 2 * MS)] == [2 * MS]
