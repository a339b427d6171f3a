"""needle_sim node: the plant as the graph's actuator + ground truth (a lab replaces it with its driver).

Lockstep (sim time): on /pbn/start it publishes step 0; then, for the segment targets of the
current step (/pbn/segment_targets, the stamped twin of /segment_controller/commands), it
realises the offsets, integrates the plant for one control period (several RK4 steps of sim.dt
with the offsets held) and publishes the next state: /clock, /joint_states, /pbn/tip_pose_true,
plus /pbn/realised_command for the period just simulated. It exits after sim.duration.
"""

from __future__ import annotations

import rclpy.node

from pbn.config import SimConfig
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import JOINT_NAMES, project
from pbn_interfaces_py.node import publisher, run_node, subscription
from pbn_interfaces_py.ros_params import declare_config

from .disturbance import Disturbance
from .plant import NeedleParams, NeedlePlant, rotation


class NeedleSimNode(rclpy.node.Node):
    def __init__(self):
        super().__init__("needle_sim")
        self.needle = declare_config(self, "needle", NeedleParams)
        self.sim = declare_config(self, "sim", SimConfig)
        self.plant = NeedlePlant(self.needle, declare_config(self, "disturbance", Disturbance))
        self.x = tuple(self.declare_parameter("initial_state", [0.0] * 6).value)
        self.every = int(self.declare_parameter("control_every", 1).value)
        self.S = tuple(self.sim.initial_offsets)
        self.k, self.n = 0, int(round(self.sim.duration / self.sim.dt))
        self.started = self.done = False
        self.exit_code = 0
        self.pub_clock = publisher(self, tp.CLOCK)
        self.pub_js = publisher(self, tp.JOINT_STATES)
        self.pub_true = publisher(self, tp.TIP_POSE_TRUE)
        self.pub_real = publisher(self, tp.REALISED_COMMAND)
        self.sub_cmd = subscription(self, tp.SEGMENT_TARGETS, self.on_targets)
        self.sub_start = subscription(self, tp.START, self.on_start)
        self.last_publish = None
        self.timer = self.create_timer(0.25, self.check_resend)
        self.msgs = {t.name: tp.msg_class(t) for t in (tp.CLOCK, tp.JOINT_STATES, tp.TIP_POSE_TRUE, tp.REALISED_COMMAND)}

    def t_ns(self) -> int:
        return int(round(self.k * self.sim.dt * 1e9))

    def on_start(self, _msg) -> None:
        if not self.started:
            self.started = True
            self.publish_state(rates=(0.0,) * 4)

    def check_resend(self) -> None:
        """Lockstep: if the command for the current step does not come, publish the step again.

        DDS may drop the very first messages of a writer whose readers it has not matched yet;
        every downstream node ignores a stamp it has already processed, so a re-send is safe."""
        if self.started and not self.done and self.last_publish is not None:
            now = self.get_clock().now().nanoseconds
            if now - self.last_publish[0] > 1_000_000_000:
                self.get_logger().warning(f"no segment command for step {self.k} after 1 s: re-sending it")
                self.publish_state(self.last_publish[1])

    def publish_state(self, rates) -> None:
        self.last_publish = (self.get_clock().now().nanoseconds, rates)
        ns = self.t_ns()
        clock = self.msgs[tp.CLOCK.name]()
        tp.ns_to_stamp(ns, clock.clock)
        self.pub_clock.publish(clock)
        js = self.msgs[tp.JOINT_STATES.name]()
        tp.ns_to_stamp(ns, js.header.stamp)
        js.name = list(JOINT_NAMES)
        js.position = [s / 1000.0 for s in self.S]
        js.velocity = [r / 1000.0 for r in rates]
        self.pub_js.publish(js)
        x = self.x
        self.pub_true.publish(tp.fill_pose(self.msgs[tp.TIP_POSE_TRUE.name](), x[:3], rotation(*x[3:6]), ns))

    def on_targets(self, msg) -> None:
        """Lockstep: the allocator's stamped targets for the current step (others are duplicates)."""
        if not self.started or self.done or tp.stamp_to_ns(msg.header.stamp) != self.t_ns():
            return
        S = tp.joint_positions_mm(msg)
        off = self.needle.offset_ref
        dy, dz = project(S, off)
        dt = self.sim.dt
        t0 = self.k * dt
        vy, vz = self.plant.commands(t0, dy, dz)
        self.pub_real.publish(tp.fill_command(self.msgs[tp.REALISED_COMMAND.name](), vy, vz, self.needle.v1,
                                              self.t_ns()))
        rates = tuple((a - b) / (self.every * dt) for a, b in zip(S, self.S))
        self.S = S
        for _ in range(self.every):
            if self.k >= self.n:
                break
            self.x = self.plant.step(self.k * dt, self.x, dy, dz, dt)
            self.k += 1
        self.publish_state(rates)  # the final state too: it holds the last step's segment offsets
        if self.k >= self.n:
            self.done = True


def main(args=None) -> None:
    run_node(NeedleSimNode, args)


if __name__ == "__main__":
    main()
