"""Issue 17 through the real graph: one /pbn/tip_pose stamped +1000 s beside a running wall-clock
graph used to make the HLC drop every later pose (no commands, no halt, diagnostics OK). Now it
is rejected (counted as rejected_stamp_future) and the commands keep flowing."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fault_figures import record

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_ros.bag import decoded

from test_faults import faulty, halts, run_beside

FUTURE_POSE = """
import sys, time
import rclpy
from geometry_msgs.msg import PoseStamped
from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
rclpy.init()
n = rclpy.create_node("rogue_stamp")
pub = n.create_publisher(PoseStamped, tp.TIP_POSE.name, msgs.qos(tp.TIP_POSE))
sent = []
def on_pose(m):  # once the insertion has run 2 s: the same pose again, stamped 1000 s ahead
    ns = msgs.stamp_to_ns(m.header.stamp)
    if not sent and 2_000_000_000 <= ns < 1_000_000_000_000:
        m.header.stamp.sec += 1000
        pub.publish(m)
        sent.append(ns)
        print(f"rogue: sent a pose stamped {ns * 1e-9 + 1000:.3f} s", flush=True)
n.create_subscription(PoseStamped, tp.TIP_POSE.name, on_pose, msgs.qos(tp.TIP_POSE))
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(n, timeout_sec=0.05)
"""


@pytest.mark.graph
@pytest.mark.parametrize("estimator", [False, True], ids=["hlc_reads_poses", "estimator_reads_poses"])
def test_a_pose_stamped_1000_s_ahead_is_rejected_and_commands_keep_flowing(tmp_path, estimator):
    """Without the estimator the HLC and the LLC read /pbn/tip_pose (the measured bug); with it,
    the estimator does."""
    cfg = faulty(6.0)
    cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, enabled=estimator))
    gr, _, b = run_beside(FUTURE_POSE, 40.0, cfg, tmp_path, clock="wall")
    poses = [msgs.stamp_to_ns(m.header.stamp) for _t, m in decoded(b, tp.TIP_POSE.name)]
    rogue = [ns for ns in poses if ns > 500 * 10**9]
    assert len(rogue) == 1, "the rogue pose must be in the bag (it was published during the run)"
    t_rogue = rogue[0] - 1000 * 10**9
    # the HLC answered every real pose after it: the commands' stamps go on to the end, no gap
    cmds = np.array(sorted(msgs.stamp_to_ns(m.header.stamp) for _t, m in decoded(b, tp.COMMAND_REF.name)))
    assert cmds.max() < 500 * 10**9, "no command may carry the rogue stamp"
    after = cmds[cmds > t_rogue]
    period = cfg.sim.control_period
    assert len(after) >= 0.9 * (cfg.sim.duration - t_rogue * 1e-9) / period, (len(after), t_rogue)
    assert np.max(np.diff(cmds)) * 1e-9 < 10 * period
    assert (cmds[-1] - t_rogue) * 1e-9 > cfg.sim.duration - t_rogue * 1e-9 - 0.2
    targets = [msgs.stamp_to_ns(m.header.stamp) for _t, m in decoded(b, tp.SEGMENT_TARGETS.name)]
    assert sum(ns > t_rogue for ns in targets) >= 0.9 * len(after)
    # counted (the HLC and the LLC both read /pbn/tip_pose), and no halt
    d = gr.metrics["graph"]["diagnostics"]
    readers = ("estimator",) if estimator else ("hlc", "llc")
    record("pose stamped +1000 s", rejected=sum(d[r]["rejected_stamp_future"] for r in readers),
           commands_after=len(after), halted=any(data for _t, data in halts(b)))
    for role in readers:
        assert d[role]["rejected_stamp_future"] == 1 and d[role]["level"] == 1, d[role]
    for role in ("estimator", "hlc", "llc", "allocator"):  # nothing else rejected: a real run trips nothing
        if role in d:
            want = 1 if role in readers else 0
            assert (d[role]["rejected_stamp_future"], d[role]["rejected_stamp_old"], d[role]["rejected_stamp_order"]) == (
                want, 0, 0), (role, d[role])
    assert not any(data for _t, data in halts(b))
