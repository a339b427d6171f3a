"""hlc node: tip pose in, reference commands out (eqs. 3-5), plus the virtual target and errors.

Sub /pbn/tip_pose (or the estimator's /pbn/tip_state, step.use_estimate); pub /pbn/command_ref, /pbn/virtual_target, /pbn/tracking_error, /tf world -> virtual_target (all with the
pose's stamp) and, once, /pbn/reference_path (transient-local). Every pose passes the
pbn_safety pose gate first (NaN/Inf, non-unit quaternion, outside the workspace, jump from the
last accepted pose; `safety.*` params): a rejected one is dropped and counted per reason on
/diagnostics (WARN), never passed to the controller. The per-message logic (gate, zero-order
hold, re-sent steps, halts) is `HLCStepper`, on plain values, which the in-process loop and
`pbn replay` run too (pbn.chain); this node converts messages and publishes. The hlc.* gains
marked live (c1, c2, ka, kb, kc, d1, d2) may be set at run time and take effect at the next step
(pbn_ros.ros_params, README "Changing gains while it runs").
"""

from __future__ import annotations

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.step_params import StepParams
from pbn_ros import msgs, tf
from pbn_ros.halt import HaltFollower
from pbn_ros.node import publisher, run_node, subscription
from pbn_ros.ros_params import applied_logger, declare_config, live_if
from pbn_safety.config import SafetyConfig
from pbn_safety.stamps import node_clock

from .config import HLCConfig
from .path_config import PathConfig, make_path
from .stepper import HLCStepper


class HLCNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__("hlc", **kwargs)
        needle = declare_config(self, "needle", NeedleParams)
        path_cfg = declare_config(self, "path", PathConfig)
        step = declare_config(self, "step", StepParams)
        dt = step.control_period
        self.path = make_path(path_cfg, needle.kmax, step.base_dir)
        # hlc.* gains are live unless graph.live_gains is false (applied at the next step; pbn_ros.ros_params)
        hlc_cfg = declare_config(self, "hlc", HLCConfig, on_change=live_if(self, step, lambda c: self.core.set_config(c)))
        self.core = HLCStepper(hlc_cfg, self.path, needle.v1, needle.kmax,
                               declare_config(self, "safety", SafetyConfig), dt, warn=self.get_logger().warning,
                               clock=node_clock(step.clock_mode), applied=applied_logger(self, "hlc"))
        self.pubs = {t.name: publisher(self, t) for t in (tp.COMMAND_REF, tp.VIRTUAL_TARGET, tp.TRACKING_ERROR, tp.TF)}
        self.Cmd, self.Pose = msgs.msg_class(tp.COMMAND_REF), msgs.msg_class(tp.VIRTUAL_TARGET)
        self.pub_path = publisher(self, tp.REFERENCE_PATH)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.pub_markers = publisher(self, tp.PATH_MARKERS)
        self.publish_path()
        self.halt = HaltFollower(self, lambda halted, _reason: self.core.on_halt(halted))  # sticky (pbn_ros.halt)
        # the estimator's filtered tip state when there is one, else the tracker's poses
        if step.use_estimate:
            self.read = lambda m: msgs.read_odometry(m)[:2]
            self.sub = subscription(self, tp.TIP_STATE, self.on_pose)
        else:
            self.read = msgs.read_pose_quaternion
            self.sub = subscription(self, tp.TIP_POSE, self.on_pose)
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)

    def on_pose(self, msg) -> None:
        ns = msgs.stamp_to_ns(msg.header.stamp)
        out = self.core.on_pose(ns, *self.read(msg))
        if out is None:
            return
        # the command first (the LLC waits for it); the views only if someone listens
        self.pubs[tp.COMMAND_REF.name].publish(msgs.fill_command(self.Cmd(), out.vy, out.vz, self.core.v1, ns))
        if out.held:
            return
        target_wanted, tf_wanted = self.pubs[tp.VIRTUAL_TARGET.name].wanted(), self.pubs[tp.TF.name].wanted()
        if target_wanted or tf_wanted:  # world -> virtual_target on /tf: the same pose, stamp and units
            p_p, R_p, _, _ = self.path.lookup(out.s)
            target = msgs.fill_pose(self.Pose(), p_p, R_p, ns)
            if target_wanted:
                self.pubs[tp.VIRTUAL_TARGET.name].publish(target)
            if tf_wanted:
                tf.broadcast(self.pubs[tp.TF.name], tf.from_pose(target, tp.TARGET_FRAME))
        if self.pubs[tp.TRACKING_ERROR.name].wanted():
            self.pubs[tp.TRACKING_ERROR.name].publish(
                msgs.fill_pose(self.Pose(), out.errors[:3], out.error_rotation, ns, tp.TARGET_FRAME))

    def publish_diagnostics(self) -> None:
        c = self.core
        lg = c.hlc.log()
        line = c.rejection_log.flush(c.rejection_counts())
        if line:
            self.get_logger().warning(line)
        g = c.gate.log()
        rejected = g.pop("rejected")
        g.pop("accepted")
        msgs.publish_diagnostics(self.pub_diag, self, "hlc", 1 if rejected or c.stamps.rejected_total else 0,
                               f"s = {c.hlc.s:.2f} mm" + (f", {rejected} poses rejected" if rejected else ""), {
                                   "steps": c.steps, "rejected_poses": rejected, **g, **c.stamps.log(),
                                   "saturated_steps": c.saturated, "s_mm": c.hlc.s,
                                   "held_steps": c.held, "halted": int(c.halted),
                                   "position_error_mm": (lg.get("xe", 0) ** 2 + lg.get("ye", 0) ** 2
                                                         + lg.get("ze", 0) ** 2) ** 0.5})

    def publish_path(self) -> None:
        msg = msgs.msg_class(tp.REFERENCE_PATH)()
        msg.header.frame_id = tp.WORLD_FRAME
        Pose = msgs.msg_class(tp.VIRTUAL_TARGET)
        for s in self.path.s[(self.path.s >= 0) & (self.path.s <= self.path.length)][::10]:
            fr = self.path.frame(float(s))
            msg.poses.append(msgs.fill_pose(Pose(), fr.p.tolist(), fr.R.reshape(-1).tolist(), 0))
        self.pub_path.publish(msg)
        self.pub_markers.publish(msgs.line_marker_array(
            [fr.pose.position for fr in msg.poses], "reference_path", (0.1, 0.1, 0.1, 1.0)))


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = HLCNode


def main(args=None) -> None:
    run_node(HLCNode, args)


if __name__ == "__main__":
    main()
