"""What both tracker source nodes share: the poll timer, stamping with the ROS clock, publishing
the converted pose on /pbn/tip_pose, and the 1 Hz diagnostics timer (status `em_tracker`)."""

from __future__ import annotations

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_ros.node import publisher


class PollingSourceNode(rclpy.node.Node):
    """Subclasses set `self.poller` (with `poll(now_ns) -> (p_mm, R, stamp_ns) | None`) and
    `self.cfg` (a TrackerSourceConfig), then call `start_polling()`; they implement diagnostics()."""

    def start_polling(self) -> None:
        from geometry_msgs.msg import PoseStamped

        self.Msg = PoseStamped
        self.pub = publisher(self, tp.TIP_POSE)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.timer = self.create_timer(1.0 / self.cfg.rate_hz, self.poll)
        self.diag_timer = self.create_timer(1.0, self.diagnostics)

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def poll(self) -> None:
        out = self.poller.poll(self.now_ns())
        if out is not None:
            p, R, stamp = out
            self.pub.publish(msgs.fill_pose(self.Msg(), p, R, stamp))

    def diagnostics(self) -> None:
        raise NotImplementedError
