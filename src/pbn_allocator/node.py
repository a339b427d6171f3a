"""allocator node: projected-offset command + joint states in, segment commands out (eqs. 8-9).

Sub /pbn/projected_offset_cmd, /joint_states (the previous offsets S_prev) and /pbn/halt. Pub
/pbn/segment_targets (JointState, stamped with the step: the lockstep twin) and
/segment_controller/commands (Float64MultiArray, segment_1..4 in m, the ros2_control
forward-command layout; published only when someone listens). The per-message logic (pairing,
the bounds check that blocks an output, halts) is `AllocatorStepper`, on plain values, which the
in-process loop and `pbn replay` run too (pbn.chain); this node converts messages and publishes.

Parameters: needle.*, allocator.*, control_period (s), joints_pairing (stamp | latest); the
objective (allocator.weights, allocator.neutral) may be set at run time (next step; the bounds
are read-only).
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

from .config import AllocatorConfig
from .stepper import AllocatorStepper


class AllocatorNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__("allocator", **kwargs)
        needle = declare_config(self, "needle", NeedleParams)
        step = declare_config(self, "step", StepParams)
        cfg = declare_config(self, "allocator", AllocatorConfig, on_change=live_if(self, step, lambda c: self.core.set_config(c)))  # live objective
        dt, pairing = step.control_period, step.joints_pairing
        self.core = AllocatorStepper(needle, cfg, dt, pairing, error=self.get_logger().error,
                                     clock=node_clock(step.clock_mode),
                                     safety=declare_config(self, "safety", SafetyConfig),
                                     applied=applied_logger(self, "allocator"))
        self.pub = publisher(self, tp.SEGMENT_COMMANDS)
        self.pub_targets = publisher(self, tp.SEGMENT_TARGETS)
        self.JointState = msgs.msg_class(tp.SEGMENT_TARGETS)
        self.Msg = msgs.msg_class(tp.SEGMENT_COMMANDS)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.subs = [subscription(self, tp.OFFSET_CMD, lambda m: self.add("cmd", m)),
                     subscription(self, tp.JOINT_STATES, lambda m: self.add("joints", m))]
        self.halt = HaltFollower(self, lambda halted, _reason: self.core.on_halt(halted))  # sticky (pbn_ros.halt)

    def publish_diagnostics(self) -> None:
        # an infeasible (saturated) request is normal while the segments slew; reported, not an error
        c = self.core
        msgs.publish_diagnostics(self.pub_diag, self, "allocator", 1 if c.blocked or c.stamps.rejected_total else 0,
                               ("halted, " if c.halted else "") + f"backend {c.alloc.config.backend}", {
            "steps": c.steps, "limited_steps": c.limited_steps, "limited_now": int(c.limited_now),
            "blocked_outputs": c.blocked, "halted": int(c.halted), **c.stamps.log()})

    def add(self, key: str, msg) -> None:
        value = (msg.vector.y, msg.vector.z) if key == "cmd" else msgs.joint_positions_or_nan(msg)
        for ns, S in self.core.add(key, msgs.stamp_to_ns(msg.header.stamp), value):
            self.pub_targets.publish(msgs.fill_joint_state(self.JointState(), S, ns))  # first: the sim steps on it
            if self.pub.wanted():  # a rig's forward command controller (or a recorder) listens
                msg_out = self.Msg()
                msgs.segment_command(msg_out, S)
                self.pub.publish(msg_out)


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = AllocatorNode


def main(args=None) -> None:
    run_node(AllocatorNode, args)


if __name__ == "__main__":
    main()
