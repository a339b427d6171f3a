"""The 3D Slicer sink: the pure core with a fake link (matrices, registration, rate limiting by
stamp, the path's POLYDATA, resending to a new connection), the config's errors, the pyigtl
links of `make_link` against real pyigtl peers (signal handlers untouched, a closed peer is
noticed, connections counted), and end to end: the node as a subprocess on its own ROS domain
streams to a pyigtl client acting as Slicer."""

import math
import os
import signal
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
from graph_helpers import free_port, interrupt

from pbn_interfaces_py.rotations import quaternion_to_rotation
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build
from pbn_tracking.slicer_config import SlicerSinkConfig
from pbn_tracking.slicer_sink import SlicerSink, make_link, pose_matrix_mm

pyigtl = pytest.importorskip("pyigtl")

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000  # a wall-clock-like stamp (ns)
RZ90 = (0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))  # quaternion x y z w
REG = np.array([[0.0, -1.0, 0.0, 100.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, -20.0], [0, 0, 0, 1.0]])  # Rz90, (100, 0, -20) mm


class FakeLink:
    def __init__(self, connected=True, counter=True):
        self.connected, self.sent, self.stopped = connected, [], False
        if counter:
            self.connections = 1 if connected else 0

    def is_connected(self):
        return self.connected

    def send_message(self, msg, wait=True):
        assert wait is False  # the sink never blocks on the link
        self.sent.append(msg)
        return True

    def stop(self):
        self.stopped = True


def sink_with(link=None, **cfg):
    link = link or FakeLink()
    return SlicerSink(SlicerSinkConfig(**cfg), lambda: link, pyigtl), link


def flat(M):
    return tuple(float(v) for v in np.asarray(M).reshape(16))


def decode_polydata(content: bytes):
    """(points N x 3, number of lines, line cell array) of a POLYDATA body (pyigtl cannot unpack it)."""
    npts, _, size_vert, nlines, size_lines, *_ = struct.unpack("> 10I", content[:40])
    off = 40
    points = np.frombuffer(content[off:off + 12 * npts], dtype=">f4").reshape(-1, 3).astype(float)
    off += 12 * npts + size_vert
    return points, nlines, np.frombuffer(content[off:off + size_lines], dtype=">u4").astype(int)


class PolyDataIn(pyigtl.PolyDataMessage):
    def _unpack_content(self, content):
        self.points, self.n_lines, self.lines = decode_polydata(content)


# ---------------------------------------------------------------------- the core
def test_pose_becomes_a_transform_in_mm():
    sink, link = sink_with()
    assert sink.on_tip(T0 + 5 * MS, (0.01, 0.0, 0.0), RZ90)
    (m,) = link.sent
    expected = np.array([[0.0, -1.0, 0.0, 10.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1.0]])
    assert m.message_type == "TRANSFORM" and m.device_name == "NeedleTip"
    assert m.matrix.dtype == np.float32 and np.abs(m.matrix - expected).max() < 1e-6
    assert abs(m.timestamp - (T0 + 5 * MS) / 1e9) < 1e-6
    # on the wire: big-endian float32, column-major rotation then translation (pyigtl packs it)
    back = pyigtl.TransformMessage()
    back.unpack(pyigtl.MessageBase.parse_header(m.pack()[:58]), m.pack()[58:])
    assert np.abs(back.matrix - expected).max() < 1e-6 and back.device_name == "NeedleTip"
    assert abs(back.timestamp - (T0 + 5 * MS) / 1e9) < 1e-5


def test_registration_and_true_tip_device():
    sink, link = sink_with(registration=flat(REG))
    q = (0.1, -0.2, 0.3, 0.9)  # not normalised: the sink normalises
    sink.on_tip(T0, (0.012, -0.034, 0.056), q, true=True)
    (m,) = link.sent
    assert m.device_name == "NeedleTipTrue"
    assert np.abs(m.matrix - REG @ pose_matrix_mm((0.012, -0.034, 0.056), q)).max() < 1e-4
    R = pose_matrix_mm((0, 0, 0), q)[:3, :3]
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12 and abs(np.linalg.det(R) - 1) < 1e-12
    assert np.allclose(m.matrix[:3, 3], REG[:3, :3] @ (12.0, -34.0, 56.0) + REG[:3, 3], atol=1e-4)


def test_rate_limited_by_stamp():
    sink, link = sink_with(rate_hz=30.0)
    for k in range(100):                                           # 100 Hz for 1 s
        sink.on_tip(T0 + 10 * k * MS, (0.0, 0.0, 0.001 * k), (0, 0, 0, 1))
    n = len(link.sent)
    assert n in (30, 31) and sink.skipped_by_rate == 100 - n
    sent_ks = [round(m.matrix[2, 3]) for m in link.sent]
    assert sent_ks[:5] == [0, 3, 7, 10, 13]                      # one per 33.3 ms, 10 % early allowed
    # the true tip has a schedule of its own
    assert sink.on_tip(T0 + 995 * MS, (0, 0, 0), (0, 0, 0, 1), true=True)
    # a jittery 30 Hz source loses nothing
    sink2, link2 = sink_with(rate_hz=30.0)
    rng = np.random.default_rng(1)
    for k in range(60):
        sink2.on_tip(T0 + int(k * 1e9 / 30 + rng.uniform(-1, 1) * MS), (0, 0, 0), (0, 0, 0, 1))
    assert len(link2.sent) == 60 and sink2.skipped_by_rate == 0
    # a stamp that goes back (a replay, a restarted sim clock) is sent and restarts the schedule
    assert sink2.on_tip(T0, (0, 0, 0), (0, 0, 0, 1))
    assert not sink2.on_tip(T0 + 10 * MS, (0, 0, 0), (0, 0, 0, 1))
    # rate 0: every pose
    sink3, link3 = sink_with(rate_hz=0.0)
    for k in range(10):
        sink3.on_tip(T0 + k, (0, 0, 0), (0, 0, 0, 1))
    assert len(link3.sent) == 10


def test_path_is_one_registered_polyline_in_mm():
    sink, link = sink_with(registration=flat(REG))
    pts_m = [(0.0, 0.0, 0.0), (0.001, 0.0, 0.0), (0.002, 0.0005, 0.0), (0.003, 0.001, -0.0002)]
    assert sink.on_path(pts_m, T0)
    (m,) = link.sent
    assert m.message_type == "POLYDATA" and m.device_name == "ReferencePath"
    expected = [REG[:3, :3] @ (np.array(p) * 1000.0) + REG[:3, 3] for p in pts_m]
    assert np.abs(m.points - expected).max() < 1e-4
    assert m.lines.tolist() == [4, 0, 1, 2, 3]
    raw = m.pack()
    points, nlines, lines = decode_polydata(raw[58:])             # header version 1: no extended header
    assert np.abs(points - expected).max() < 1e-4 and nlines == 1 and lines.tolist() == [4, 0, 1, 2, 3]
    assert sink.values()["path_points"] == 4
    assert not sink.on_path([]) and len(link.sent) == 1             # an empty path keeps the shown one
    assert not sink.on_path([(0.0, math.nan, 0.0)]) and sink.bad_paths == 1


def test_nobody_connected_then_a_new_connection_gets_path_and_last_poses():
    link = FakeLink(connected=False)
    sink, _ = sink_with(link)
    assert not sink.on_path([(0, 0, 0), (0.01, 0, 0)])
    for k in range(3):
        assert not sink.on_tip(T0 + 100 * k * MS, (0.001 * k, 0, 0), (0, 0, 0, 1))
    assert not sink.on_tip(T0, (0, 0.002, 0), (0, 0, 0, 1), true=True)
    assert link.sent == [] and sink.not_connected == 5
    sink.poll()
    assert link.sent == []
    link.connected, link.connections = True, 1                    # Slicer connects
    sink.poll()
    kinds = [(m.message_type, m.device_name) for m in link.sent]
    assert kinds == [("POLYDATA", "ReferencePath"), ("TRANSFORM", "NeedleTip"), ("TRANSFORM", "NeedleTipTrue")]
    assert abs(link.sent[1].matrix[0, 3] - 2.0) < 1e-6             # the newest pose
    sink.poll()
    assert len(link.sent) == 3                                      # once per connection
    link.connections = 2                                            # reconnected between two polls
    assert sink.on_tip(T0 + 300 * MS, (0.003, 0, 0), (0, 0, 0, 1))
    assert [m.device_name for m in link.sent[3:]] == ["ReferencePath", "NeedleTip", "NeedleTipTrue"]
    v = sink.values()
    assert v["connections"] == 2 and v["resends"] == 2 and v["not_connected"] == 5 and v["sent"] == 6
    sink.close()
    assert link.stopped


def test_a_link_without_counter_resends_on_rising_edges():
    link = FakeLink(connected=False, counter=False)
    sink, _ = sink_with(link)
    sink.on_path([(0, 0, 0), (0.01, 0, 0)])
    link.connected = True
    sink.poll()
    sink.poll()
    link.connected = False
    sink.poll()
    link.connected = True
    sink.poll()
    assert [m.message_type for m in link.sent] == ["POLYDATA", "POLYDATA"]


def test_bad_poses_are_counted_never_sent():
    sink, link = sink_with()
    assert not sink.on_tip(T0, (math.nan, 0, 0), (0, 0, 0, 1))
    assert not sink.on_tip(T0, (0, 0, 0), (0, 0, 0, 0))
    assert link.sent == [] and sink.bad_poses == 2


@pytest.mark.parametrize("data, key", [
    ({"registration": [2.0] + [0.0] * 4 + [1.0] + [0.0] * 4 + [1.0, 0, 0, 0, 0, 1.0]}, "slicer.registration"),
    ({"registration": [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0]}, "slicer.registration"),
    ({"tip_device": "A" * 21}, "slicer.tip_device"),
    ({"path_device": ""}, "slicer.path_device"),
    ({"true_tip_device": "NeedleTip"}, "slicer.true_tip_device"),
    ({"mode": "both"}, "slicer.mode"),
    ({"port": 0}, "slicer.port"),
    ({"rate_hz": -1.0}, "slicer.rate_hz"),
    ({"host": ""}, "slicer.host"),
])
def test_config_errors_name_the_key(data, key):
    with pytest.raises(ConfigError) as e:
        build(SlicerSinkConfig, data, "slicer")
    assert key in str(e.value), str(e.value)


# ---------------------------------------------------------------------- the pyigtl links
def wait_for(cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def tm(x, name="NeedleTip"):
    T = np.eye(4)
    T[0, 3] = x
    return pyigtl.TransformMessage(T, device_name=name)


def test_sink_server_keeps_signals_notices_closed_clients_and_counts_them():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    srv = make_link(SlicerSinkConfig(port=free_port()), pyigtl)
    clients = []
    try:
        assert {s: signal.getsignal(s) for s in before} == before
        assert not srv.is_connected() and srv.connections == 0
        srv.send_message(tm(-1.0, "Stale"), wait=False)             # queued with nobody connected
        c = pyigtl.OpenIGTLinkClient(port=srv.port)
        clients.append(c)
        assert wait_for(srv.is_connected, 5) and srv.connections == 1
        srv.send_message(tm(1.0), wait=True)
        m = c.wait_for_message("NeedleTip", timeout=5)
        assert m is not None and m.matrix[0, 3] == 1.0
        assert c.wait_for_message("Stale", timeout=0.1) is None     # dropped (pyigtl would deliver it)
        c.stop()
        # pyigtl's own server would spin and stay "connected" until a send fails
        assert wait_for(lambda: not srv.is_connected(), 2)
        c2 = pyigtl.OpenIGTLinkClient(port=srv.port)
        clients.append(c2)
        assert wait_for(lambda: srv.is_connected() and srv.connections == 2, 5)
        srv.send_message(tm(2.0), wait=True)
        assert c2.wait_for_message("NeedleTip", timeout=5).matrix[0, 3] == 2.0
    finally:
        for c in clients:
            c.stop()
        srv.stop()


def test_port_taken_is_an_oserror():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(OSError):
            make_link(SlicerSinkConfig(port=s.getsockname()[1]), pyigtl)


def start_pyigtl_server(port):
    """A plain pyigtl server (Slicer's server connector); its constructor replaces SIGINT/SIGTERM
    handlers: put pytest's back (fine here: no rclpy in this test)."""
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    srv = pyigtl.OpenIGTLinkServer(port=port, local_server=True)
    for s, h in old.items():
        signal.signal(s, h)
    return srv


def test_sink_client_notices_a_closed_server_and_reconnects():
    port = free_port()
    srv = start_pyigtl_server(port)
    cli = make_link(SlicerSinkConfig(mode="client", port=port), pyigtl)
    try:
        assert wait_for(lambda: cli.is_connected() and cli.connections == 1, 5)
        cli.send_message(tm(1.0), wait=True)
        assert srv.wait_for_message("NeedleTip", timeout=5).matrix[0, 3] == 1.0
        srv.stop()
        assert wait_for(lambda: not cli.is_connected(), 2)          # pyigtl's client would not notice
        srv = start_pyigtl_server(port)
        assert wait_for(lambda: cli.is_connected() and cli.connections == 2, 5)
        cli.send_message(tm(3.0), wait=True)
        assert srv.wait_for_message("NeedleTip", timeout=5).matrix[0, 3] == 3.0
    finally:
        cli.stop()
        srv.stop()


# ---------------------------------------------------------------------- end to end
def test_slicer_sink_end_to_end(ros_domain, tmp_path, monkeypatch):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from pbn_interfaces_py import topics as tp

    from pbn_ros import msgs

    monkeypatch.setitem(pyigtl.messages.message_type_to_class_constructor, "POLYDATA", PolyDataIn)
    port = free_port()
    log = tmp_path / "node.log"
    with open(log, "w") as out:
        node = subprocess.Popen(
            [sys.executable, "-m", "pbn_tracking.slicer_node", "--ros-args", "-p", "slicer.mode:=server",
             "-p", f"slicer.port:={port}", "-p", "slicer.registration:=[" + ",".join(map(repr, flat(REG))) + "]"],
            env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=out, stderr=subprocess.STDOUT)
    rclpy.init()
    ros = rclpy.create_node("slicer_sink_test")
    clients = []
    diags = []
    Pose, Path = msgs.msg_class(tp.TIP_POSE), msgs.msg_class(tp.REFERENCE_PATH)
    pub_tip = ros.create_publisher(Pose, tp.TIP_POSE.name, msgs.qos(tp.TIP_POSE))
    pub_path = ros.create_publisher(Path, tp.REFERENCE_PATH.name, msgs.qos(tp.REFERENCE_PATH))
    ros.create_subscription(DiagnosticArray, tp.DIAGNOSTICS.name,
                            lambda m: diags.extend(s for s in m.status if s.name == "slicer_sink"),
                            msgs.qos(tp.DIAGNOSTICS))

    def spin_until(cond, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not cond():
            rclpy.spin_once(ros, timeout_sec=0.005)
        return cond()

    def received(c, device, test):
        """Spin until client c has a message of device passing test (pyigtl keeps the latest only)."""
        got = []

        def check():
            m = c.wait_for_message(device, timeout=0)
            if m is not None and test(m):
                got.append(m)
            return bool(got)

        return got[0] if spin_until(check, 5) else None

    path_m = [(0.0, 0.0, 0.0), (0.01, 0.0, 0.0), (0.02, 0.001, 0.0), (0.03, 0.003, -0.001)]
    path_slicer = [REG[:3, :3] @ (np.array(p) * 1000.0) + REG[:3, 3] for p in path_m]

    def is_path(m):
        return len(m.points) == len(path_m) and np.abs(m.points - path_slicer).max() < 1e-4 and \
            m.n_lines == 1 and m.lines.tolist() == [4, 0, 1, 2, 3]

    try:
        # the node runs (diagnostics) and subscribes; the path is published before Slicer connects
        assert spin_until(lambda: diags and pub_tip.get_subscription_count() and pub_path.get_subscription_count(),
                          10), log.read_text()
        assert diags[-1].level == b"\x01"                            # nobody connected yet
        msg = Path()
        msg.header.frame_id = tp.WORLD_FRAME
        msgs.ns_to_stamp(T0, msg.header.stamp)
        for p in path_m:
            ps = Pose()
            ps.header = msg.header
            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = p
            ps.pose.orientation.w = 1.0
            msg.poses.append(ps)
        pub_path.publish(msg)
        spin_until(lambda: False, 0.2)

        # "Slicer" connects: it gets the latched path at once
        c = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port=port)
        clients.append(c)
        assert received(c, "ReferencePath", is_path) is not None, log.read_text()

        # tip poses, 100 ms apart (under slicer.rate_hz): each arrives as a TRANSFORM, mm, registered
        for k in range(5):
            p = (0.001 * k, -0.002 + 0.0005 * k, 0.05)
            q = (0.0, 0.0, math.sin(0.1 * k), math.cos(0.1 * k))
            expected = REG @ pose_matrix_mm(p, q)
            stamp = T0 + k * 100 * MS
            pub_tip.publish(msgs.fill_pose(Pose(), tuple(v * 1000.0 for v in p),
                                         quaternion_to_rotation(*q), stamp))
            m = received(c, "NeedleTip", lambda m, T=expected: np.abs(m.matrix - T).max() < 1e-4)
            assert m is not None, (k, log.read_text())
            assert abs(m.timestamp - stamp / 1e9) < 1e-5

        # Slicer reconnects: the path and the last pose again
        c.stop()
        c2 = pyigtl.OpenIGTLinkClient(host="127.0.0.1", port=port)
        clients.append(c2)
        assert received(c2, "ReferencePath", is_path) is not None
        assert received(c2, "NeedleTip", lambda m, T=expected: np.abs(m.matrix - T).max() < 1e-4) is not None
        diags.clear()
        assert spin_until(lambda: diags and diags[-1].level == b"\x00", 3)
        v = {kv.key: kv.value for kv in diags[-1].values}
        assert v["connected"] == "True" and int(v["connections"]) == 2 and int(v["sent_tip"]) >= 6, v
        assert int(v["not_connected"]) >= 1 and v["sent_true_tip"] == "0", v
    finally:
        rc = interrupt(node)
        for c in clients:
            c.stop()
        ros.destroy_node()
        rclpy.shutdown()
    assert rc == 0, log.read_text()
