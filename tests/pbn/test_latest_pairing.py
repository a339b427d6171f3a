"""Real-time pairing (`latest`): a joint state that arrives after the step of its stamp was
answered updates the newest offsets and is not taken for a re-sent step (which repeated every
output once more down the chain in wall-clock runs: 6-8 % extra messages, more under load)."""

from __future__ import annotations

from pbn.config import load_config
from pbn_allocator.stepper import AllocatorStepper
from pbn_estimator.stepper import EstimatorStepper
from pbn_llc.stepper import LLCStepper

from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
DT = 0.01
MS = 10_000_000  # ns
POSE = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
S0, S1 = (17.5, 17.5, 17.5, 17.5), (17.6, 17.4, 17.5, 17.5)


def test_the_estimator_answers_a_pose_once_and_keeps_the_late_joint_state():
    s = EstimatorStepper(CFG.estimator, CFG.needle, CFG.safety, "latest")
    s.add("joints", 0, S0)
    assert [o.ns for o in s.add("pose", MS, POSE)] == [MS]
    assert s.add("joints", MS, S1) == []  # came after the answer: no second output
    assert s.latest_joints == S1
    assert [o.ns for o in s.add("pose", MS, POSE)] == [MS]  # a re-sent pose still repeats


def test_the_llc_answers_a_step_once_and_keeps_the_late_joint_state():
    s = LLCStepper(CFG.needle, CFG.llc, CFG.safety, DT, "latest")
    s.add("joints", 0, S0)
    assert s.add("pose", MS, POSE) == []
    assert [o.ns for o in s.add("ref", MS, (0.0, 0.0))] == [MS]
    assert s.add("joints", MS, S1) == []
    assert s.latest_joints == S1


def test_the_allocator_answers_a_step_once_and_keeps_the_late_joint_state():
    s = AllocatorStepper(CFG.needle, CFG.allocator, DT, "latest")
    s.add("joints", 0, S0)
    assert [ns for ns, _ in s.add("cmd", MS, (0.0, 0.0))] == [MS]
    assert s.add("joints", MS, S1) == []
    assert s.latest_joints == S1
    assert [ns for ns, _ in s.add("cmd", MS, (0.0, 0.0))] == [MS]  # a re-sent command still repeats
