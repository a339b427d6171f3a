"""A real tracker source's TF: the OpenIGTLink node (a subprocess on its own ROS domain, no
tracker connected) latches world -> tracker = `tracking.registration` on /tf_static for a reader
that comes later, and offers world -> tip on /tf only when no estimator owns `tip`."""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest

from graph_helpers import free_port, interrupt
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.rotations import quaternion_to_rotation
from pbn_ros import msgs

pytest.importorskip("pyigtl")

REG = np.array([[0.0, -1.0, 0.0, 100.0], [1.0, 0.0, 0.0, -20.0], [0.0, 0.0, 1.0, 7.5], [0, 0, 0, 1.0]])  # Rz90, mm


def _start(tmp_path, use_estimate: bool) -> subprocess.Popen:
    flat = "[" + ",".join(repr(float(v)) for v in REG.reshape(16)) + "]"
    return subprocess.Popen(
        [sys.executable, "-m", "pbn_tracking.igtl_node", "--ros-args", "-p", f"igtl.port:={free_port()}",
         "-p", "igtl.reconnect_after:=0.5", "-p", f"tracking.registration:={flat}", "-p", "tracking.time_base:=ros",
         "-p", f"step.use_estimate:={'true' if use_estimate else 'false'}"],
        stdout=open(tmp_path / "node.log", "w"), stderr=subprocess.STDOUT)


@pytest.mark.parametrize("use_estimate", [False, True], ids=["tracker_owns_tip", "estimator_owns_tip"])
def test_the_registration_is_latched_on_tf_static(ros_domain, tmp_path, use_estimate):
    import rclpy

    node = _start(tmp_path, use_estimate)
    rclpy.init()
    try:
        probe = rclpy.create_node("tf_probe")
        end = time.monotonic() + 30
        while time.monotonic() < end and not probe.count_publishers(tp.TF_STATIC.name):
            rclpy.spin_once(probe, timeout_sec=0.05)
        time.sleep(0.5)  # the node has published its one /tf_static message by now: we are a late reader
        got = []
        probe.create_subscription(msgs.msg_class(tp.TF_STATIC), tp.TF_STATIC.name, got.append, msgs.qos(tp.TF_STATIC))
        end = time.monotonic() + 20
        while time.monotonic() < end and not got:
            rclpy.spin_once(probe, timeout_sec=0.05)
        assert got, (tmp_path / "node.log").read_text()
        (t,) = got[0].transforms
        assert (t.header.frame_id, t.child_frame_id) == (tp.WORLD_FRAME, tp.TRACKER_FRAME)
        tr, q = t.transform.translation, t.transform.rotation
        np.testing.assert_allclose((tr.x, tr.y, tr.z), REG[:3, 3] / 1000.0, atol=1e-15)
        np.testing.assert_allclose(np.reshape(quaternion_to_rotation(q.x, q.y, q.z, q.w), (3, 3)), REG[:3, :3],
                                   atol=1e-12)
        # /tf: the node offers world -> tip unless the estimator runs (then the estimator owns it)
        tf_writers = [i for i in probe.get_publishers_info_by_topic(tp.TF.name) if i.node_name == "em_tracker"]
        assert len(tf_writers) == (0 if use_estimate else 1)
        probe.destroy_node()
    finally:
        rclpy.try_shutdown()
        interrupt(node)
