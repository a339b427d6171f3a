"""hlc node: tip pose in, reference commands out (eqs. 3-5), plus the virtual target and errors.

Sub /pbn/tip_pose; pub /pbn/command_ref, /pbn/virtual_target, /pbn/tracking_error (all with the
pose's stamp) and, once, /pbn/reference_path (transient-local). Every pose passes the
pbn_safety pose gate first (NaN/Inf, non-unit quaternion, outside the workspace, jump from the
last accepted pose; `safety.*` params): a rejected one is dropped and counted per reason on
/diagnostics (WARN), never passed to the controller.
"""

from __future__ import annotations

import rclpy.node

from pbn.config import PathConfig, make_path
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.node import publisher, run_node, subscription
from pbn_interfaces_py.ros_params import declare_config
from pbn_safety.config import SafetyConfig
from pbn_safety.gate import PoseGate, RejectionLog
from pbn_interfaces_py.units import MM_PER_M
from pbn_sim.plant import NeedleParams, rotation

from .config import HLCConfig
from .hlc import PathFollowingHLC, TipPose


class HLCNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__("hlc", **kwargs)
        needle = declare_config(self, "needle", NeedleParams)
        path_cfg = declare_config(self, "path", PathConfig)
        base_dir = self.declare_parameter("base_dir", ".").value
        self.dt = float(self.declare_parameter("control_period", 0.01).value)
        self.path = make_path(path_cfg, needle.kmax, base_dir)
        self.hlc = PathFollowingHLC(declare_config(self, "hlc", HLCConfig), self.path, needle.v1, needle.kmax)
        self.v1 = needle.v1
        self.gate = PoseGate(declare_config(self, "safety", SafetyConfig))
        self.rejection_log = RejectionLog(1.0)
        self.last_rejected_ns: int | None = None
        self.last_ns: int | None = None
        self.last_out: list = []
        self.pub_cmd = publisher(self, tp.COMMAND_REF)
        self.pub_target = publisher(self, tp.VIRTUAL_TARGET)
        self.pub_err = publisher(self, tp.TRACKING_ERROR)
        self.pub_path = publisher(self, tp.REFERENCE_PATH)
        self.types = {t.name: tp.msg_class(t) for t in (tp.COMMAND_REF, tp.VIRTUAL_TARGET, tp.REFERENCE_PATH)}
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.pub_markers = publisher(self, tp.PATH_MARKERS)
        self.steps = self.saturated = 0
        self.publish_path()
        self.halted, self.held = False, 0
        self.sub_halt = subscription(self, tp.HALT, self.on_halt)
        self.sub = subscription(self, tp.TIP_POSE, self.on_pose)
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)

    def publish_diagnostics(self) -> None:
        lg = self.hlc.log()
        line = self.rejection_log.flush(self.gate.rejected)
        if line:
            self.get_logger().warning(line)
        g = self.gate.log()
        rejected = g.pop("rejected")
        g.pop("accepted")
        tp.publish_diagnostics(self.pub_diag, self, "hlc", 1 if rejected else 0,
                               f"s = {self.hlc.s:.2f} mm" + (f", {rejected} poses rejected" if rejected else ""), {
                                   "steps": self.steps, "rejected_poses": rejected, **g,
                                   "saturated_steps": self.saturated, "s_mm": self.hlc.s,
                                   "held_steps": self.held, "halted": int(self.halted),
                                   "position_error_mm": (lg.get("xe", 0) ** 2 + lg.get("ye", 0) ** 2
                                                         + lg.get("ze", 0) ** 2) ** 0.5})

    def publish_path(self) -> None:
        msg = self.types[tp.REFERENCE_PATH.name]()
        msg.header.frame_id = tp.WORLD_FRAME
        Pose = tp.msg_class(tp.VIRTUAL_TARGET)
        for s in self.path.s[(self.path.s >= 0) & (self.path.s <= self.path.length)][::10]:
            fr = self.path.frame(float(s))
            msg.poses.append(tp.fill_pose(Pose(), fr.p.tolist(), fr.R.reshape(-1).tolist(), 0))
        self.pub_path.publish(msg)
        self.pub_markers.publish(tp.line_marker_array(
            [fr.pose.position for fr in msg.poses], "reference_path", (0.1, 0.1, 0.1, 1.0)))

    def on_halt(self, msg) -> None:
        """While /pbn/halt is true the HLC does not step (the virtual target waits for the needle);
        on resume the pose gate forgets its jump reference (the tip may have been moved by hand)."""
        if self.halted and not msg.data:
            self.gate.reset()
        self.halted = bool(msg.data)

    def hold(self, ns: int) -> None:
        """A rejected sample: repeat the last command with this step's stamp (zero-order hold), so
        that the step still gets its command and the lockstep goes on; the HLC does not step."""
        if not self.last_out:
            return
        held = self.types[tp.COMMAND_REF.name]()
        vy, vz = tp.read_command(self.last_out[0][1])
        tp.fill_command(held, vy, vz, self.v1, ns)
        self.last_ns, self.last_out = ns, [(self.pub_cmd, held)]
        self.held += 1
        self.pub_cmd.publish(held)

    def on_pose(self, msg) -> None:
        if self.halted:
            return
        ns = tp.stamp_to_ns(msg.header.stamp)
        if self.last_ns is not None and ns <= self.last_ns:
            if ns == self.last_ns:  # the sim re-sent the step: repeat our outputs, do not step again
                for pub, m in self.last_out:
                    pub.publish(m)
            return
        if ns == self.last_rejected_ns:  # a re-sent rejected sample: dropped again, counted once
            return
        q = msg.pose.orientation
        p_mm = tuple(v * MM_PER_M for v in (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z))
        reason = self.gate.check(p_mm, (q.x, q.y, q.z, q.w))
        if reason is not None:
            self.last_rejected_ns = ns
            self.hold(ns)
            line = self.rejection_log.note(f"rejected tip pose at t = {ns * 1e-9:.3f} s ({reason}): p = "
                                           f"({p_mm[0]:.4g}, {p_mm[1]:.4g}, {p_mm[2]:.4g}) mm, q = "
                                           f"({q.x:.4g}, {q.y:.4g}, {q.z:.4g}, {q.w:.4g})", self.gate.rejected)
            if line:
                self.get_logger().warning(line)
            return
        self.last_ns = ns
        p, R = tp.read_pose(msg)
        s_before = self.hlc.s
        cmd = self.hlc.step(TipPose(p, R), self.dt)
        self.steps += 1
        self.saturated += cmd.saturated
        p_p, R_p, _, _ = self.path.lookup(s_before)
        Pose = self.types[tp.VIRTUAL_TARGET.name]
        lg = self.hlc.log()
        Re = rotation(lg["phi_e"], lg["theta_e"], lg["psi_e"])
        # the command first (the LLC waits for it); the views only if someone listens
        self.last_out = [(self.pub_cmd, tp.fill_command(self.types[tp.COMMAND_REF.name](), cmd.vy, cmd.vz, self.v1, ns))]
        self.pub_cmd.publish(self.last_out[0][1])
        for pub, make in ((self.pub_target, lambda: tp.fill_pose(Pose(), p_p, R_p, ns)),
                          (self.pub_err, lambda: tp.fill_pose(Pose(), (lg["xe"], lg["ye"], lg["ze"]), Re, ns,
                                                              tp.TARGET_FRAME))):
            if pub.wanted():
                self.last_out.append((pub, make()))
                pub.publish(self.last_out[-1][1])


# the node class `pbn_interfaces_py.container` (graph.compose) instantiates
NODE = HLCNode

def main(args=None) -> None:
    run_node(HLCNode, args)


if __name__ == "__main__":
    main()
