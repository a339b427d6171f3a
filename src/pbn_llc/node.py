"""llc node: reference commands + tip pose + joint states in, projected-offset command out (eqs. 10-12).

Sub /pbn/command_ref, /pbn/tip_pose (for the estimate of the realised commands; with the
estimator, step.use_estimate, its /pbn/tip_state, which carries them), /joint_states
(the offsets the segments reached) and /pbn/halt. Pub /pbn/projected_offset_cmd (Vector3Stamped:
y, z = delta_pr, dimensionless). The per-message logic (pairing, pose gate, zero-order hold on a
rejected input, halts) is `LLCStepper`, on plain values, which the in-process loop and `pbn replay`
run too (pbn.chain); this node converts messages and publishes.

Parameters: needle.*, llc.*, safety.*, control_period (s), joints_pairing (stamp | latest: in
lockstep the sim stamps the joint states with the pose's time; on a rig the newest one is used).
The llc.* gains marked live (kp, kd, gamma, lam, deriv_tau) may be set at run time and take
effect at the next step (pbn_ros.ros_params, README "Changing gains while it runs").
Rejections are counted per reason on /diagnostics (WARN) and logged at most once a second.
"""

from __future__ import annotations

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.step_params import StepParams
from pbn_ros import msgs
from pbn_ros.halt import HaltFollower
from pbn_ros.node import publisher, run_node, subscription
from pbn_ros.ros_params import applied_logger, declare_config, live_if
from pbn_safety.config import SafetyConfig
from pbn_safety.stamps import node_clock

from .config import LLCConfig
from .stepper import LLCStepper

# the plain values LLCStepper takes, per input
READ = {"ref": msgs.read_command, "pose": msgs.read_pose_quaternion, "joints": msgs.joint_positions_or_nan}


class LLCNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__("llc", **kwargs)
        needle = declare_config(self, "needle", NeedleParams)
        step = declare_config(self, "step", StepParams)
        cfg = declare_config(self, "llc", LLCConfig, on_change=live_if(self, step, lambda c: self.core.set_config(c)))  # live gains
        safety = declare_config(self, "safety", SafetyConfig)
        dt, pairing = step.control_period, step.joints_pairing
        self.core = LLCStepper(needle, cfg, safety, dt, pairing, warn=self.get_logger().warning,
                               clock=node_clock(step.clock_mode), applied=applied_logger(self, "llc"))
        self.pub = publisher(self, tp.OFFSET_CMD)
        self.Msg = msgs.msg_class(tp.OFFSET_CMD)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.halt = HaltFollower(self, lambda halted, _reason: self.core.on_halt(halted))  # sticky (pbn_ros.halt)
        pose_topic = tp.TIP_STATE if step.use_estimate else tp.TIP_POSE
        self.read = {**READ, "pose": msgs.read_odometry} if step.use_estimate else READ
        self.subs = [subscription(self, tp.COMMAND_REF, lambda m: self.add("ref", m)),
                     subscription(self, pose_topic, lambda m: self.add("pose", m)),
                     subscription(self, tp.JOINT_STATES, lambda m: self.add("joints", m))]

    def add(self, key: str, msg) -> None:
        value = self.read[key](msg)
        for out in self.core.add(key, msgs.stamp_to_ns(msg.header.stamp), value):
            cmd = self.Msg()
            msgs.ns_to_stamp(out.ns, cmd.header.stamp)
            cmd.header.frame_id = "tip"
            cmd.vector.y, cmd.vector.z = out.dy, out.dz
            self.pub.publish(cmd)

    def publish_diagnostics(self) -> None:
        c = self.core
        lg = c.llc.log()
        line = c.rejection_log.flush(c.rejection_counts())
        if line:
            self.get_logger().warning(line)
        g = c.gate.log()
        g.pop("accepted")
        rejected = g.pop("rejected") + c.rejected_joints
        msgs.publish_diagnostics(self.pub_diag, self, "llc", 1 if rejected or c.stamps.rejected_total else 0, f"mode {c.llc.config.mode}"
                               + (f", {rejected} inputs rejected" if rejected else ""), {
            "steps": c.steps, "limited_steps": c.limited_steps, "held_steps": c.held,
            "halted": int(c.halted), "e_y": lg.get("e_y", 0.0),
            "e_z": lg.get("e_z", 0.0), "adapting": lg.get("adapting", False),
            "rejected_poses": rejected - c.rejected_joints, **g, "rejected_joints": c.rejected_joints,
            **c.stamps.log()})


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = LLCNode


def main(args=None) -> None:
    run_node(LLCNode, args)


if __name__ == "__main__":
    main()
