"""allocator node: projected-offset command + joint states in, segment commands out (eqs. 8-9).

Sub /pbn/projected_offset_cmd and /joint_states (the previous offsets S_prev), paired by stamp.
Pub /segment_controller/commands (Float64MultiArray, segment_1..4 in m, the ros2_control
forward-command layout). The offset and rate bounds hold for every output; an output that is
not finite or not within the bounds is never published (counted as `blocked_outputs`). While
/pbn/halt is true nothing is published: the driver holds the segments.
"""

from __future__ import annotations

import math

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.node import publisher, run_node, subscription
from pbn_interfaces_py.ros_params import declare_config
from pbn_interfaces_py.sync import StampSync
from pbn_sim.plant import NeedleParams

from .allocator import AllocationProblem, SegmentAllocator
from .config import AllocatorConfig


class AllocatorNode(rclpy.node.Node):
    def __init__(self):
        super().__init__("allocator")
        self.needle = declare_config(self, "needle", NeedleParams)
        self.alloc = SegmentAllocator(declare_config(self, "allocator", AllocatorConfig))
        self.dt = float(self.declare_parameter("control_period", 0.01).value)
        self.limited_steps = 0
        self.last_ns: int | None = None
        self.last_msg = None
        # joint states by stamp in lockstep; the newest one on a rig (see the LLC node)
        self.pairing = self.declare_parameter("joints_pairing", "stamp").value
        if self.pairing not in ("stamp", "latest"):
            raise ConfigError("joints_pairing", self.pairing, "stamp or latest")
        self.latest_joints = None
        self.sync = StampSync(["cmd", "joints"] if self.pairing == "stamp" else ["cmd"])
        self.pub = publisher(self, tp.SEGMENT_COMMANDS)
        self.pub_targets = publisher(self, tp.SEGMENT_TARGETS)
        self.JointState = tp.msg_class(tp.SEGMENT_TARGETS)
        self.Msg = tp.msg_class(tp.SEGMENT_COMMANDS)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.steps = 0
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.subs = [subscription(self, tp.OFFSET_CMD, lambda m: self.add("cmd", m)),
                     subscription(self, tp.JOINT_STATES, lambda m: self.add("joints", m))]
        self.halted, self.blocked, self.limited_now = False, 0, False
        self.sub_halt = subscription(self, tp.HALT, self.on_halt)

    def on_halt(self, msg) -> None:
        self.halted = bool(msg.data)

    def publish_diagnostics(self) -> None:
        # an infeasible (saturated) request is normal while the segments slew; reported, not an error
        tp.publish_diagnostics(self.pub_diag, self, "allocator", 1 if self.blocked else 0,
                               ("halted, " if self.halted else "") + f"backend {self.alloc.config.backend}", {
            "steps": self.steps, "limited_steps": self.limited_steps, "limited_now": int(self.limited_now),
            "blocked_outputs": self.blocked, "halted": int(self.halted)})

    def add(self, key: str, msg) -> None:
        ns = tp.stamp_to_ns(msg.header.stamp)
        if ns == self.last_ns and self.last_msg is not None:  # the sim re-sent the step: repeat our output
            self.publish(*self.last_msg)
            return
        if key == "joints" and self.pairing == "latest":
            if all(math.isfinite(v) for v in msg.position):
                self.latest_joints = msg
            return
        for ns, d in self.sync.add(key, ns, msg):
            if self.pairing == "latest":
                if self.latest_joints is None:
                    continue
                d["joints"] = self.latest_joints
            off = self.needle.offset_ref
            v = d["cmd"].vector
            sol = self.alloc.solve(AllocationProblem((v.y * off, v.z * off), tp.joint_positions_mm(d["joints"]),
                                                     self.dt))
            self.limited_steps += sol.limited
            self.limited_now = bool(sol.limited)
            self.steps += 1
            ac = self.alloc.config
            prev = tp.joint_positions_mm(d["joints"])
            if not all(math.isfinite(x) and ac.b_lower - 1e-9 <= x <= ac.b_upper + 1e-9
                       and abs(x - p) <= ac.rate_max * self.dt * (1 + 1e-6) + 1e-9 for x, p in zip(sol.S, prev)):
                self.blocked += 1  # never reaches the actuator (cannot happen for a finite request)
                self.get_logger().error(f"blocked an out-of-bounds allocation {sol.S} (from {prev})")
                continue
            msg = self.Msg()
            tp.segment_command(msg, sol.S)
            self.last_ns, self.last_msg = ns, (msg, tp.fill_joint_targets(self.JointState(), sol.S, ns))
            self.publish(*self.last_msg)

    def publish(self, command, targets) -> None:
        if self.halted:
            return
        self.pub_targets.publish(targets)  # stamped twin first: the sim steps on it
        if self.pub.wanted():  # a rig's forward command controller (or a recorder) listens
            self.pub.publish(command)


def main(args=None) -> None:
    run_node(AllocatorNode, args)


if __name__ == "__main__":
    main()
