"""estimator node: tracker poses + joint states in, the filtered tip state out (pbn_estimator).

Sub /pbn/tip_pose, /joint_states (the offsets held over the period that ends at their stamp)
and /pbn/halt; pub /pbn/tip_state (nav_msgs/Odometry, frame `world`, child `tip`: the pose with
its covariance, the realised commands v as the twist's angular y/z with theirs; the
robot_localization convention) with the pose's stamp, the same pose as /tf world -> tip, and /diagnostics (the filter's counters,
the last NIS and the share of recent NIS inside their 95 % band, f). The per-input logic (pose
gate, stamp pairing, prediction through rejected samples, halts) is `EstimatorStepper`, on plain
values, which the in-process loop and `pbn replay` run too (pbn.chain).
Parameters: needle.*, estimator.*, safety.*, step.* (joints_pairing).
"""

from __future__ import annotations

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.step_params import StepParams
from pbn_ros import msgs, tf
from pbn_ros.halt import HaltFollower
from pbn_ros.node import publisher, run_node, subscription
from pbn_ros.ros_params import declare_config
from pbn_safety.config import SafetyConfig
from pbn_safety.stamps import node_clock

from .config import EstimatorConfig
from .stepper import EstimatorStepper


class EstimatorNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__("estimator", **kwargs)
        self.needle = declare_config(self, "needle", NeedleParams)
        step = declare_config(self, "step", StepParams)
        self.core = EstimatorStepper(declare_config(self, "estimator", EstimatorConfig), self.needle,
                                     declare_config(self, "safety", SafetyConfig), step.joints_pairing,
                                     warn=self.get_logger().warning, clock=node_clock(step.clock_mode))
        self.Odometry = msgs.msg_class(tp.TIP_STATE)
        self.pub = publisher(self, tp.TIP_STATE)
        self.pub_tf = publisher(self, tp.TF)  # world -> tip, the tip-state source's (pbn_ros.tf)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.subs = [subscription(self, tp.TIP_POSE, lambda m: self.add("pose", m, msgs.read_pose_quaternion(m))),
                     subscription(self, tp.JOINT_STATES, lambda m: self.add("joints", m, msgs.joint_positions_or_nan(m)))]
        self.halt = HaltFollower(self, lambda halted, _reason: self.core.on_halt(halted))  # sticky (pbn_ros.halt)
        self.create_timer(1.0, self.publish_diagnostics)

    def add(self, key: str, msg, value) -> None:
        for out in self.core.add(key, msgs.stamp_to_ns(msg.header.stamp), value):
            st = out.state
            v1 = 0.0 if self.core.halted else self.needle.v1
            state = msgs.fill_odometry(self.Odometry(), st.p, st.q, st.v, v1, st.pose_cov, st.v_cov, out.ns)
            self.pub.publish(state)
            if self.pub_tf.wanted():  # after the state, which the HLC waits for
                tf.broadcast(self.pub_tf, tf.from_odometry(state))

    def publish_diagnostics(self) -> None:
        c, f = self.core, self.core.filter
        log = f.log() if f.initialised else {"nis": [], "nis_in_95": float("nan")}
        line = c.rejection_log.flush(c.rejection_counts())
        if line:
            self.get_logger().warning(line)
        st = c.last_out.state if c.last_out is not None else None
        counts = st.counts._asdict() if st is not None else {}
        gate = c.gate.log()
        gate.pop("accepted"), gate.pop("rejected")
        rejected = c.gate.rejected_total + counts.get("rejected_gate", 0)
        msgs.publish_diagnostics(self.pub_diag, self, "estimator", 1 if rejected or c.stamps.rejected_total else 0,
                                 "filtering" if st is not None else "waiting for the first pose", {
                                     "steps": c.steps, "predicted_only": c.predicted_only, **counts,
                                     "rejected_poses": c.gate.rejected_total, **gate, **c.stamps.log(), "halted": int(c.halted),
                                     "nis": st.nis if st is not None else float("nan"),
                                     "nis_in_95": log["nis_in_95"],
                                     "f_y": st.f[0] if st is not None else 0.0, "f_z": st.f[1] if st is not None else 0.0})


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = EstimatorNode


def main(args=None) -> None:
    run_node(EstimatorNode, args)


if __name__ == "__main__":
    main()
