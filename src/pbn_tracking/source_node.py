"""What both tracker source nodes share: the poll timer, the time base of the stamps, publishing
the converted pose on /pbn/tip_pose, and the 1 Hz diagnostics timer (status `em_tracker`).
TF (pbn_ros.tf): /tf_static world -> tracker (`tracking.registration`), once; /tf world -> tip
with each pose unless the estimator runs (step.use_estimate), which owns `tip` then.

Time base (tracking.time_base): `insertion` (default) stamps every pose with the time since
/pbn/start, the time base of the driver node and the sim (`source.InsertionTime`), and publishes
nothing before /pbn/start (the device is still polled, so repeats, bad frames and dropouts are
counted and the pyigtl buffer does not go stale); `ros` keeps the source's own stamps (the ROS
clock, or the sender's clock with igtl.stamp: message) from the first sample, for a tracker used
outside pbn run. `stamp_offset_ns` on /diagnostics is the raw stamp at insertion time 0 (raw =
stamp + offset)."""

from __future__ import annotations

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.step_params import StepParams
from pbn_ros import msgs, tf
from pbn_ros.node import publisher, subscription
from pbn_ros.ros_params import declare_config

from .source import InsertionTime


class PollingSourceNode(rclpy.node.Node):
    """Subclasses set `self.poller` (with `poll(now_ns) -> (p_mm, R, stamp_ns) | None`) and
    `self.cfg` (a TrackerSourceConfig), then call `start_polling()`; they implement diagnostics()."""

    def start_polling(self) -> None:
        from geometry_msgs.msg import PoseStamped

        self.Msg = PoseStamped
        self.insertion = (InsertionTime(int(round(self.cfg.latency * 1e9)))
                          if self.cfg.time_base == "insertion" else None)
        if self.insertion is not None:
            subscription(self, tp.START, lambda _m: self.insertion.start(self.now_ns()))
        self.pub = publisher(self, tp.TIP_POSE)
        # TF: world -> tracker is tracking.registration (/tf_static); world -> tip unless the estimator runs
        use_estimate = declare_config(self, "step", StepParams).use_estimate
        self.tf = tf.SourceTF(publisher(self, tp.TF_STATIC), None if use_estimate else publisher(self, tp.TF),
                              self.cfg.T_world_tracker)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.timer = self.create_timer(1.0 / self.cfg.rate_hz, self.poll)
        self.diag_timer = self.create_timer(1.0, self.diagnostics)

    def now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def poll(self) -> None:
        now = self.now_ns()
        out = self.poller.poll(now)
        if out is not None:
            p, R, stamp = out
            if self.insertion is not None:
                stamp = self.insertion.stamp(stamp, now)
                if stamp is None:  # before /pbn/start
                    return
            pose = msgs.fill_pose(self.Msg(), p, R, stamp)
            self.pub.publish(pose)
            self.tf.tip(pose)

    def time_base_values(self) -> dict:
        """Diagnostics: the time base, whether /pbn/start came, the raw stamp at insertion time 0."""
        tb = self.insertion
        if tb is None:
            return {"time_base": "ros"}
        return {"time_base": "insertion", "started": tb.start_ns is not None,
                "stamp_offset_ns": -1 if tb.offset_ns is None else tb.offset_ns}

    def diagnostics(self) -> None:
        raise NotImplementedError
