"""em_tracker node: the measured tip pose, from the sim's ground truth (a lab replaces it).

Republishes /pbn/tip_pose_true as /pbn/tip_pose through the tracker model (pbn_sim.tracker: noise
sim.tracker_noise_mm, sim.tracker_noise_rad, the same as the in-process loop's), same stamp. In lockstep the sim publishes one true pose per tracker
sample, so the tracker rate is the sim's control rate (sim.tracker_rate).
TF (pbn_ros.tf): /tf_static world -> tracker, the identity (the model measures in world), once;
/tf world -> tip with each pose unless the estimator runs (step.use_estimate), which owns `tip` then.

Fault injection (`faults.tracker_*`, off by default): the time t of a sample is its stamp (sim s
since the start; the sim stamps k dt in both clock modes). At the first sample with t >= the
fault's time the tracker sends one bad pose (NaN position, quaternion (0, 0, 0, 2), a jump of
tracker_jump_mm along y, or a position of (1e4, 0, 0) mm) instead of the measured one; during
[tracker_dropout_at, tracker_dropout_at + tracker_dropout_for) it publishes nothing.
"""

from __future__ import annotations

import math

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.step_params import StepParams
from pbn_interfaces_py.units import MM_PER_M
from pbn_ros import msgs, tf
from pbn_ros.node import publisher, run_node, subscription
from pbn_ros.ros_params import declare_config

from .faults import FaultConfig
from .config import SimConfig
from .tracker import TrackerModel


class TrackerNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__(tp.NODE_NAMES["tracker"], **kwargs)
        self.sim = declare_config(self, "sim", SimConfig)
        self.model = TrackerModel(self.sim)
        self.faults = declare_config(self, "faults", FaultConfig)
        fc = self.faults
        # one-shot faults still to inject: (time, name)
        self.pending = sorted((t, name) for t, name in ((fc.tracker_nan_at, "nan"),
                                                         (fc.tracker_bad_quaternion_at, "bad_quaternion"),
                                                         (fc.tracker_jump_at, "jump"),
                                                         (fc.tracker_outside_at, "outside")) if t >= 0)
        self.dropped = self.injected = 0
        self.dropout_logged = False
        self.last = None
        self.pub = publisher(self, tp.TIP_POSE)
        # TF: world -> tracker is the identity (the model measures in world); world -> tip unless the estimator runs
        use_estimate = declare_config(self, "step", StepParams).use_estimate
        self.tf = tf.SourceTF(publisher(self, tp.TF_STATIC), None if use_estimate else publisher(self, tp.TF))
        self.sub = subscription(self, tp.TIP_POSE_TRUE, self.on_true)
        self.samples = 0
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.diag_timer = self.create_timer(1.0, lambda: msgs.publish_diagnostics(
            self.pub_diag, self, tp.NODE_NAMES["tracker"], 0, "simulated" + (" (fault injection)" if self.faults.any else ""),
            {"samples": self.samples, "dropped_samples": self.dropped,
             **({"injected_faults": self.injected} if self.faults.any else {})}))

    def on_true(self, msg) -> None:
        ns = msgs.stamp_to_ns(msg.header.stamp)
        if self.last is not None and ns == self.last[0]:  # a re-sent step: the same sample again
            self.pub.publish(self.last[1])
            return
        if not self.model.perfect:
            sample = self.model.measure(*msgs.read_pose(msg))
            if sample is None:  # a dropout of the tracker model
                self.dropped += 1
                return
            msg = msgs.fill_pose(type(msg)(), *sample, ns)
        if self.pending or self.faults.tracker_dropout_at >= 0:
            msg = self.inject(ns * 1e-9, ns, msg)
            if msg is None:
                return
        self.last = (ns, msg)
        self.samples += 1
        self.pub.publish(msg)
        self.tf.tip(msg)

    def inject(self, t: float, ns: int, msg):
        """The sample to publish at time t (s) with the configured faults applied; None = drop it."""
        fc = self.faults
        if fc.tracker_dropout_at >= 0 and fc.tracker_dropout_at <= t < fc.tracker_dropout_at + fc.tracker_dropout_for:
            if not self.dropout_logged:
                self.dropout_logged = True
                self.injected += 1
                self.get_logger().info(f"injecting fault: tracker dropout, no poses for {fc.tracker_dropout_for:g} s "
                                       f"from t = {t:.3f} s")
            self.dropped += 1
            return None
        if not self.pending or t < self.pending[0][0]:
            return msg
        _, name = self.pending.pop(0)
        p, R = msgs.read_pose(msg)
        bad = msgs.fill_pose(type(msg)(), p, R, ns)
        pos, q = bad.pose.position, bad.pose.orientation
        if name == "nan":
            pos.x = pos.y = pos.z = math.nan
            what = "NaN position"
        elif name == "bad_quaternion":
            q.x, q.y, q.z, q.w = 0.0, 0.0, 0.0, 2.0
            what = "quaternion (0, 0, 0, 2)"
        elif name == "jump":
            pos.y += fc.tracker_jump_mm / MM_PER_M
            what = f"pose displaced by {fc.tracker_jump_mm:g} mm along y"
        else:
            pos.x, pos.y, pos.z = 1e4 / MM_PER_M, 0.0, 0.0
            what = "pose at (1e4, 0, 0) mm, outside the workspace"
        self.injected += 1
        self.get_logger().info(f"injecting fault: {what} at t = {t:.3f} s")
        return bad


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = TrackerNode


def main(args=None) -> None:
    run_node(TrackerNode, args)


if __name__ == "__main__":
    main()
