"""llc node: reference commands + tip pose + joint states in, projected-offset command out (eqs. 10-12).

Sub /pbn/command_ref, /pbn/tip_pose (for the estimate of the realised commands) and
/joint_states (the offsets the segments reached); the three inputs of a step are paired by
stamp. Pub /pbn/projected_offset_cmd (Vector3Stamped: y, z = delta_pr, dimensionless).

Every tip pose passes the pbn_safety pose gate (`safety.*` params) and every joint state must
have finite positions; a rejected input is dropped before the pairing, so its step never
completes and produces no command. Rejections are counted per reason on /diagnostics (WARN).
"""

from __future__ import annotations

import math

import rclpy.node

from pbn_allocator import is_limited
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.needle import project
from pbn_interfaces_py.node import publisher, run_node, subscription
from pbn_interfaces_py.ros_params import declare_config
from pbn_interfaces_py.sync import StampSync
from pbn_interfaces_py.units import MM_PER_M
from pbn_safety.config import SafetyConfig
from pbn_safety.gate import PoseGate, RejectionLog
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
        self.gate = PoseGate(declare_config(self, "safety", SafetyConfig))
        self.rejected_joints = 0
        self.rejection_log = RejectionLog(1.0)
        self.decided: dict[str, tuple[int, str | None]] = {}   # input -> (stamp, reason) of its last sample
        self.last_request: tuple[float, float] | None = None
        self.last_ns: int | None = None
        self.last_msg = None
        # joint states: paired by stamp in lockstep (the sim stamps them with the pose's time); on a
        # rig (`joints_pairing: latest`, set by pbn run --clock wall) the newest one is used, since a
        # driver cannot know the tip pose's stamp
        self.pairing = self.declare_parameter("joints_pairing", "stamp").value
        if self.pairing not in ("stamp", "latest"):
            raise ConfigError("joints_pairing", self.pairing, "stamp or latest")
        self.latest_joints = None
        self.sync = StampSync(["ref", "pose", "joints"] if self.pairing == "stamp" else ["ref", "pose"])
        self.pub = publisher(self, tp.OFFSET_CMD)
        self.Msg = tp.msg_class(tp.OFFSET_CMD)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.steps = self.limited_steps = 0
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.halted, self.held = False, 0
        self.sub_halt = subscription(self, tp.HALT, self.on_halt)
        self.subs = [subscription(self, tp.COMMAND_REF, lambda m: self.add("ref", m)),
                     subscription(self, tp.TIP_POSE, lambda m: self.add("pose", m)),
                     subscription(self, tp.JOINT_STATES, lambda m: self.add("joints", m))]

    def publish_diagnostics(self) -> None:
        lg = self.llc.log()
        line = self.rejection_log.flush({**self.gate.rejected, "joints": self.rejected_joints})
        if line:
            self.get_logger().warning(line)
        g = self.gate.log()
        g.pop("accepted")
        rejected = g.pop("rejected") + self.rejected_joints
        tp.publish_diagnostics(self.pub_diag, self, "llc", 1 if rejected else 0, f"mode {self.llc.config.mode}"
                               + (f", {rejected} inputs rejected" if rejected else ""), {
            "steps": self.steps, "limited_steps": self.limited_steps, "held_steps": self.held,
            "halted": int(self.halted), "e_y": lg.get("e_y", 0.0),
            "e_z": lg.get("e_z", 0.0), "adapting": lg.get("adapting", False),
            "rejected_poses": rejected - self.rejected_joints, **g, "rejected_joints": self.rejected_joints})

    def rejected_input(self, key: str, ns: int, msg) -> str | None:
        """Why a tip pose (pose gate) or joint state (NaN/Inf positions) is dropped, or None to keep
        it. A re-sent sample (same input, same stamp) gets the same decision and is counted once."""
        if key not in ("pose", "joints"):
            return None
        seen = self.decided.get(key)
        if seen is not None and seen[0] == ns:
            return seen[1]
        if key == "pose":
            p, q = msg.pose.position, msg.pose.orientation
            p_mm = (p.x * MM_PER_M, p.y * MM_PER_M, p.z * MM_PER_M)
            reason = self.gate.check(p_mm, (q.x, q.y, q.z, q.w))
            detail = (f"tip pose ({reason}): p = ({p_mm[0]:.4g}, {p_mm[1]:.4g}, {p_mm[2]:.4g}) mm, "
                      f"q = ({q.x:.4g}, {q.y:.4g}, {q.z:.4g}, {q.w:.4g})")
        else:
            reason = None if all(math.isfinite(v) for v in msg.position) else "joints"
            self.rejected_joints += reason is not None
            detail = f"joint state (NaN/Inf): position = {list(msg.position)} m"
        self.decided[key] = (ns, reason)
        if reason is not None:
            line = self.rejection_log.note(f"rejected {detail} at t = {ns * 1e-9:.3f} s",
                                           {**self.gate.rejected, "joints": self.rejected_joints})
            if line:
                self.get_logger().warning(line)
        return reason

    def add(self, key: str, msg) -> None:
        if self.halted:
            return
        ns = tp.stamp_to_ns(msg.header.stamp)
        if ns == self.last_ns and self.last_msg is not None:  # the sim re-sent the step: repeat our output
            self.pub.publish(self.last_msg)
            return
        if self.rejected_input(key, ns, msg) is not None:
            msg = None  # the step completes without it and holds the last command
        if key == "joints" and self.pairing == "latest":
            self.latest_joints = msg
            return
        for ns, d in self.sync.add(key, ns, msg):
            if self.pairing == "latest":
                d["joints"] = self.latest_joints
            if d["pose"] is None or d["joints"] is None:
                self.hold(ns)
            else:
                self.step(ns, d)

    def hold(self, ns: int) -> None:
        """A step with a rejected input: repeat the last command with its stamp (zero-order hold);
        the LLC core does not step."""
        if self.last_msg is None:
            return
        msg = self.Msg()
        tp.ns_to_stamp(ns, msg.header.stamp)
        msg.header.frame_id = "tip"
        msg.vector.y, msg.vector.z = self.last_msg.vector.y, self.last_msg.vector.z
        self.last_ns, self.last_msg = ns, msg
        self.held += 1
        self.pub.publish(msg)

    def on_halt(self, msg) -> None:
        """While /pbn/halt is true the LLC does not step (no integration, no adaptation); on resume
        the pose gate forgets its jump reference."""
        if self.halted and not msg.data:
            self.gate.reset()
        self.halted = bool(msg.data)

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
