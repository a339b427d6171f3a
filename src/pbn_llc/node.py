"""llc node: reference commands + tip pose + joint states in, projected-offset command out (eqs. 10-12).

Sub /pbn/command_ref, /pbn/tip_pose (for the estimate of the realised commands) and
/joint_states (the offsets the segments reached); the three inputs of a step are paired by
stamp. Pub /pbn/projected_offset_cmd (Vector3Stamped: y, z = delta_pr, dimensionless).
"""

from __future__ import annotations

import rclpy.node

from pbn_allocator import is_limited
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import project
from pbn_interfaces_py.node import publisher, run_node, subscription
from pbn_interfaces_py.ros_params import declare_config
from pbn_interfaces_py.sync import StampSync
from pbn_sim.plant import NeedleParams

from .config import LLCConfig
from .estimator import CommandEstimator
from .llc import AdaptiveLLC, LLCObservation


class LLCNode(rclpy.node.Node):
    def __init__(self):
        super().__init__("llc")
        self.needle = declare_config(self, "needle", NeedleParams)
        cfg = declare_config(self, "llc", LLCConfig)
        self.llc = AdaptiveLLC(cfg, self.needle.efm.mean, self.needle.v1)
        self.dt = float(self.declare_parameter("control_period", 0.01).value)
        self.est = CommandEstimator(cfg.estimator_tau)
        self.last_request: tuple[float, float] | None = None
        self.last_ns: int | None = None
        self.last_msg = None
        self.sync = StampSync(["ref", "pose", "joints"])
        self.pub = publisher(self, tp.OFFSET_CMD)
        self.Msg = tp.msg_class(tp.OFFSET_CMD)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.steps = self.limited_steps = 0
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.subs = [subscription(self, tp.COMMAND_REF, lambda m: self.add("ref", m)),
                     subscription(self, tp.TIP_POSE, lambda m: self.add("pose", m)),
                     subscription(self, tp.JOINT_STATES, lambda m: self.add("joints", m))]

    def publish_diagnostics(self) -> None:
        lg = self.llc.log()
        tp.publish_diagnostics(self.pub_diag, self, "llc", 0, f"mode {self.llc.config.mode}", {
            "steps": self.steps, "limited_steps": self.limited_steps, "e_y": lg.get("e_y", 0.0),
            "e_z": lg.get("e_z", 0.0), "adapting": lg.get("adapting", False)})

    def add(self, key: str, msg) -> None:
        ns = tp.stamp_to_ns(msg.header.stamp)
        if ns == self.last_ns and self.last_msg is not None:  # the sim re-sent the step: repeat our output
            self.pub.publish(self.last_msg)
            return
        for ns, d in self.sync.add(key, ns, msg):
            self.step(ns, d)

    def step(self, ns: int, d: dict) -> None:
        vy_ref, vz_ref = tp.read_command(d["ref"])
        _, R = tp.read_pose(d["pose"])
        vy, vz = self.est.update(ns * 1e-9, R)
        S = tp.joint_positions_mm(d["joints"])
        off = self.needle.offset_ref
        d_real = project(S, 1.0)  # mm
        limited = self.last_request is not None and is_limited(self.last_request, d_real)
        self.steps += 1
        self.limited_steps += limited
        cmd = self.llc.step(LLCObservation(vy_ref, vz_ref, vy, vz, d_real[0] / off, d_real[1] / off, limited),
                            self.dt)
        self.last_request = (cmd.dy * off, cmd.dz * off)
        msg = self.Msg()
        tp.ns_to_stamp(ns, msg.header.stamp)
        msg.header.frame_id = "tip"
        msg.vector.y, msg.vector.z = cmd.dy, cmd.dz
        self.last_ns, self.last_msg = ns, msg
        self.pub.publish(msg)


def main(args=None) -> None:
    run_node(LLCNode, args)


if __name__ == "__main__":
    main()
