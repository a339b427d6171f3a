"""em_tracker node: the measured tip pose, from the sim's ground truth (a lab replaces it).

Republishes /pbn/tip_pose_true as /pbn/tip_pose with optional Gaussian noise (sim.tracker_noise_mm,
sim.tracker_noise_rad), same stamp. In lockstep the sim publishes one true pose per tracker
sample, so the tracker rate is the sim's control rate (sim.tracker_rate).
"""

from __future__ import annotations

import random

import rclpy.node

from pbn.config import SimConfig
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.node import publisher, run_node, subscription
from pbn_interfaces_py.ros_params import declare_config

from .plant import euler_zyx, rotation


class TrackerNode(rclpy.node.Node):
    def __init__(self):
        super().__init__("em_tracker")
        self.sim = declare_config(self, "sim", SimConfig)
        self.rng = random.Random(self.sim.seed)
        self.last = None
        self.pub = publisher(self, tp.TIP_POSE)
        self.sub = subscription(self, tp.TIP_POSE_TRUE, self.on_true)
        self.samples = 0
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.diag_timer = self.create_timer(1.0, lambda: tp.publish_diagnostics(
            self.pub_diag, self, "em_tracker", 0, "simulated", {"samples": self.samples}))

    def on_true(self, msg) -> None:
        ns = tp.stamp_to_ns(msg.header.stamp)
        if self.last is not None and ns == self.last[0]:  # a re-sent step: the same sample again
            self.pub.publish(self.last[1])
            return
        sc = self.sim
        if sc.tracker_noise_mm > 0 or sc.tracker_noise_rad > 0:
            p, R = tp.read_pose(msg)
            p = tuple(v + self.rng.gauss(0.0, sc.tracker_noise_mm) for v in p)
            ph, th, ps = (a + self.rng.gauss(0.0, sc.tracker_noise_rad) for a in euler_zyx(R))
            msg = tp.fill_pose(type(msg)(), p, rotation(ph, th, ps), ns)
        self.last = (ns, msg)
        self.samples += 1
        self.pub.publish(msg)


def main(args=None) -> None:
    run_node(TrackerNode, args)


if __name__ == "__main__":
    main()
