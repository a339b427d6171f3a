"""End to end: a real pyigtl OpenIGTLinkServer streams a straight line of TRANSFORMs at 50 Hz; the
igtl source node (a subprocess on its own ROS domain) must publish exactly those poses (m,
registration applied), with increasing stamps; stopping the server gives counted dropouts and
no NaN pose; a new server on the same port is reconnected to."""

import math
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from graph_helpers import free_port, interrupt

from pbn_interfaces_py.rotations import quaternion_to_rotation

pyigtl = pytest.importorskip("pyigtl")

REG = np.array([[0.0, -1.0, 0.0, 100.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])  # Rz90 + 100 mm x
TIP = np.array([[1.0, 0, 0, 5.0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])                        # tip 5 mm along x
SENSOR_R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])                                               # Rx90


def sensor_T(k):
    T = np.eye(4)
    T[:3, :3] = SENSOR_R
    T[:3, 3] = (10.0 + 0.5 * k, 2.25, -3.125 + 0.01 * k)
    return T


def expected_m(k):
    """World tip position (m) of sample k, from the float32 matrix actually on the wire."""
    T = np.asarray(sensor_T(k), dtype=np.float32).astype(float)
    return (REG @ T @ TIP)[:3, 3] / 1000.0


def start_server(port):
    """A pyigtl server; its constructor replaces SIGINT/SIGTERM handlers: put pytest's back."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    srv = pyigtl.OpenIGTLinkServer(port=port, local_server=True)
    for s, h in old.items():
        signal.signal(s, h)
    return srv


def stream(srv, ks, rate=50.0):
    for k in ks:
        srv.send_message(pyigtl.TransformMessage(sensor_T(k), device_name="Needle"), wait=True)
        time.sleep(1.0 / rate)


def test_igtl_source_end_to_end(ros_domain, tmp_path):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped

    from pbn_interfaces_py import topics as tp

    from pbn_ros import msgs

    port = free_port()
    srv = start_server(port)
    flat = lambda M: "[" + ",".join(repr(float(v)) for v in M.reshape(16)) + "]"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    node = subprocess.Popen(
        [sys.executable, "-m", "pbn_tracking.igtl_node", "--ros-args", "-p", f"igtl.port:={port}",
         "-p", "igtl.device:=Needle", "-p", "igtl.reconnect_after:=0.5", "-p", "tracking.rate_hz:=200.0",
         "-p", "tracking.stale_after:=0.1", "-p", f"tracking.registration:={flat(REG)}",
         "-p", f"tracking.tip_offset:={flat(TIP)}", "-p", "tracking.time_base:=ros"],
        env=env, stdout=open(tmp_path / "node.log", "w"), stderr=subprocess.STDOUT)
    rclpy.init()
    ctx_node = rclpy.create_node("igtl_test")
    poses, diags = [], []
    ctx_node.create_subscription(PoseStamped, tp.TIP_POSE.name, poses.append, msgs.qos(tp.TIP_POSE))
    ctx_node.create_subscription(DiagnosticArray, tp.DIAGNOSTICS.name,
                                 lambda m: diags.extend(s for s in m.status if s.name == "em_tracker"),
                                 msgs.qos(tp.DIAGNOSTICS))
    stop = threading.Event()

    def spin_until(cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            rclpy.spin_once(ctx_node, timeout_sec=0.02)
        return cond()

    try:
        # wait for the node's diagnostics (it runs), its client connection and our subscription match
        assert spin_until(lambda: diags and srv.is_connected() and ctx_node.count_publishers(tp.TIP_POSE.name), 30), \
            (tmp_path / "node.log").read_text()
        n = 100
        t = threading.Thread(target=stream, args=(srv, range(n)))
        t.start()
        spin_until(lambda: not t.is_alive(), 30)
        spin_until(lambda: False, 0.3)
        got = list(poses)
        assert len(got) >= 0.9 * n, f"{len(got)} of {n} poses"
        ks = []
        for m in got:
            p = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
            assert np.isfinite(p).all()
            k = int(round((p[1] - 0.015) / 0.0005))  # world y = tracker x + 5 mm (tip) = 15 + 0.5 k mm
            assert np.abs(p - expected_m(k)).max() < 1e-9, (k, p, expected_m(k))
            q = m.pose.orientation
            R = np.reshape(quaternion_to_rotation(q.x, q.y, q.z, q.w), (3, 3))
            assert np.abs(R - REG[:3, :3] @ SENSOR_R).max() < 1e-6
            assert m.header.frame_id == "world"
            ks.append(k)
        assert ks == sorted(set(ks)) and ks[-1] == n - 1           # each sample once, in order
        stamps = [msgs.stamp_to_ns(m.header.stamp) for m in got]
        assert all(b > a for a, b in zip(stamps, stamps[1:]))

        # the server goes away: no poses, counted dropouts, WARN
        v0 = {kv.key: kv.value for kv in diags[-1].values}  # (the wait before the stream and its end count too)
        srv.stop()
        before = len(poses)
        diags.clear()
        spin_until(lambda: False, 2.0)
        assert len(poses) == before
        last = diags[-1]
        vals = {kv.key: kv.value for kv in last.values}
        assert int(vals["dropouts"]) >= max(1, int(v0["dropouts"])) and vals["bad_frames"] == "0", vals
        assert int(vals["dropped_polls"]) - int(v0["dropped_polls"]) > 150, (v0, vals)  # ~200 Hz x >1 s
        assert int(vals["reconnects"]) >= 1 and last.level == b"\x01", (last.message, vals)

        # a new server on the same port: the node reconnects and publishes again
        srv = start_server(port)
        assert spin_until(srv.is_connected, 10)
        t = threading.Thread(target=stream, args=(srv, range(200, 220)))
        t.start()
        spin_until(lambda: not t.is_alive(), 10)
        spin_until(lambda: False, 0.3)
        new = poses[before:]
        assert len(new) >= 15
        for m in new:
            p = np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])
            k = int(round((p[1] - 0.015) / 0.0005))
            assert 200 <= k < 220 and np.abs(p - expected_m(k)).max() < 1e-9
        assert all(math.isfinite(m.pose.position.x) for m in poses)
    finally:
        stop.set()
        rc = interrupt(node)
        srv.stop()
        ctx_node.destroy_node()
        rclpy.shutdown()
    assert rc == 0, (tmp_path / "node.log").read_text()


def test_igtl_source_stamps_in_insertion_time_and_waits_for_the_start(ros_domain, tmp_path):
    """tracking.time_base: insertion (the default): nothing before /pbn/start, then stamps since
    its reception (as the driver node stamps /joint_states), whatever the sender's clock
    (igtl.stamp: message with a clock in s since the sender booted)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped

    from pbn_interfaces_py import topics as tp
    from pbn_ros import msgs

    port = free_port()
    srv = start_server(port)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    node = subprocess.Popen(
        [sys.executable, "-m", "pbn_tracking.igtl_node", "--ros-args", "-p", f"igtl.port:={port}",
         "-p", "igtl.device:=Needle", "-p", "igtl.stamp:=message", "-p", "tracking.rate_hz:=200.0"],
        env=env, stdout=open(tmp_path / "node.log", "w"), stderr=subprocess.STDOUT)
    rclpy.init()
    n = rclpy.create_node("igtl_start_test")
    poses, diags = [], []
    n.create_subscription(PoseStamped, tp.TIP_POSE.name, lambda m: poses.append((time.monotonic(), m)),
                          msgs.qos(tp.TIP_POSE))
    n.create_subscription(DiagnosticArray, tp.DIAGNOSTICS.name,
                          lambda m: diags.extend(s for s in m.status if s.name == "em_tracker"), msgs.qos(tp.DIAGNOSTICS))
    pub_start = n.create_publisher(msgs.msg_class(tp.START), tp.START.name, msgs.qos(tp.START))
    boot = time.monotonic()

    def send(k):  # the sender's clock: s since "boot", far from the epoch
        srv.send_message(pyigtl.TransformMessage(sensor_T(k), timestamp=100.0 + time.monotonic() - boot,
                                                 device_name="Needle"), wait=True)

    def spin_until(cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            rclpy.spin_once(n, timeout_sec=0.01)
        return cond()

    try:
        assert spin_until(lambda: diags and srv.is_connected() and n.count_publishers(tp.TIP_POSE.name)
                          and n.count_subscribers(tp.START.name), 30), (tmp_path / "node.log").read_text()
        for k in range(20):  # before the start: polled, not published
            send(k)
            spin_until(lambda: False, 0.02)
        assert poses == []
        pub_start.publish(msgs.msg_class(tp.START)())
        t_start = time.monotonic()
        spin_until(lambda: False, 0.2)
        for k in range(20, 120):
            send(k)
            spin_until(lambda: False, 0.02)
        spin_until(lambda: False, 0.3)
        assert len(poses) >= 80, len(poses)
        stamps = np.array([msgs.stamp_to_ns(m.header.stamp) * 1e-9 for _, m in poses])
        recv = np.array([t - t_start for t, _ in poses])
        assert (np.diff(stamps) > 0).all() and stamps[0] >= 0.0
        # insertion time: within a few tens of ms of the time since the start (not 100 s, not the epoch)
        assert np.abs(stamps - recv).max() < 0.1, (stamps[:3], recv[:3])
        spin_until(lambda: any(kv.key == "stamp_offset_ns" and int(kv.value) > 0 for kv in diags[-1].values), 3)
        vals = {kv.key: kv.value for kv in diags[-1].values}
        assert vals["time_base"] == "insertion" and vals["started"] == "True"
        assert abs(int(vals["stamp_offset_ns"]) * 1e-9 - (100.0 + t_start - boot)) < 0.1, vals
    finally:
        rc = interrupt(node)
        srv.stop()
        n.destroy_node()
        rclpy.shutdown()
    assert rc == 0, (tmp_path / "node.log").read_text()
