"""`pbn run --foxglove` end to end: the real graph, the bridge process, and a real WebSocket viewer
(foxglove_client.Viewer) that subscribes, receives messageData frames and decodes their CDR with the
contract's message classes, the same bytes and schemas as the run's bag; a viewer that connects
late still gets the reference path. With no
viewer the live view costs the lockstep graph nothing: its metrics are those of a run without it.
A port in use is refused before any node starts."""

from __future__ import annotations

import json
import socket
import time

import numpy as np
import pytest
from mcap.reader import make_reader
from foxglove_client import Viewer
from graph_helpers import ROOT, free_port, read_until, start_pbn_run
from rclpy.serialization import deserialize_message

from pbn.config import build_path, load_config
from pbn_interfaces_py import topics as tp
from pbn_ros.msgs import msg_class

pytestmark = pytest.mark.graph

TIP, PATH = tp.TIP_POSE.name, tp.REFERENCE_PATH.name
MM = 1000.0


def _connect(url: str, p, timeout: float = 60.0) -> Viewer:
    """A viewer on `url` once the bridge listens (it starts with the graph), while `p` runs."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return Viewer(url, timeout=5.0)
        except OSError:
            if p.poll() is not None or time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _xyz(pose) -> np.ndarray:
    return np.array([pose.position.x, pose.position.y, pose.position.z])


def _stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _finish(p) -> str:
    out = p.communicate(timeout=180)[0]
    assert p.returncode == 0, out[-3000:]
    return out


def test_a_viewer_sees_the_path_and_the_tip_and_a_late_one_still_gets_the_path(tmp_path):
    """Under a namespace too: the bridge reads /rig_a/pbn/... and serves the contract's names."""
    cfg = load_config(ROOT / "config/case1.yaml")
    ref = build_path(cfg)
    port = free_port()
    bag = tmp_path / "run.mcap"
    p = start_pbn_run(tmp_path, "--foxglove", f"127.0.0.1:{port}", "--namespace", "rig_a", "--record", str(bag),
                      duration=20.0)
    try:
        head = read_until(p, "[pbn] started")
        assert f"live view: ws://127.0.0.1:{port}" in head, head
        with _connect(f"ws://127.0.0.1:{port}", p) as v:
            assert set(v.channels) == {t.name for t in tp.RECORDED}
            assert v.channels[TIP]["schemaName"] == "geometry_msgs/msg/PoseStamped"
            v.subscribe(TIP, PATH)
            assert v.wait_for({TIP: 200, PATH: 1}, 120.0), (len(v.received(TIP)), len(v.received(PATH)))
            first_path = v.received(PATH)[0].data
            advertised = {t: v.channels[t]["schema"] for t in (TIP, PATH)}
            tips = [(m.log_time, deserialize_message(m.data, msg_class(tp.TIP_POSE))) for m in v.received(TIP)]
            # a viewer that connects late, long after the HLC published the path once
            with Viewer(f"ws://127.0.0.1:{port}") as late:
                late.subscribe(PATH)
                assert late.wait_for({PATH: 1}, 10.0), "a late viewer did not get the latched path"
                assert late.received(PATH)[0].data == first_path
    finally:
        out = _finish(p)
    # the path: the HLC's (every 10th sample of the configured path), in world, in metres
    path = deserialize_message(first_path, msg_class(tp.REFERENCE_PATH))
    assert path.header.frame_id == tp.WORLD_FRAME
    assert len(path.poses) == len(ref.s[(ref.s >= 0) & (ref.s <= ref.length)][::10]) > 10
    dense = np.array([ref.frame(float(s)).p for s in ref.s]) / MM
    on_path = [np.min(np.linalg.norm(dense - _xyz(q.pose), axis=1)) for q in path.poses]
    assert max(on_path) < 1e-9 and np.allclose(_xyz(path.poses[0].pose), ref.frame(0.0).p / MM, atol=1e-12)
    # the tip: in world, logged at its stamp, stamps in order, near the path, moving along it at v1
    assert all(q.header.frame_id == tp.WORLD_FRAME for _, q in tips)
    assert all(log_time == _stamp(q.header) for log_time, q in tips)
    stamps = np.array([_stamp(q.header) for _, q in tips]) / 1e9
    assert np.all(np.diff(stamps) > 0)
    xyz = np.array([_xyz(q.pose) for _, q in tips])
    dist_mm = np.min(np.linalg.norm(xyz[:, None, :] - dense[None, :, :], axis=2), axis=1) * MM
    start_error_mm = float(np.linalg.norm(cfg.sim.initial_error[:3]))
    assert dist_mm.max() < start_error_mm + 0.5, (dist_mm.max(), start_error_mm)  # + tracker noise (sigma 0.05 mm)
    tangent = ref.frame(0.0).R[:, 0]
    speed = float((xyz[-1] - xyz[0]) @ tangent) * MM / (stamps[-1] - stamps[0])
    assert speed == pytest.approx(cfg.needle.v1, rel=0.2), speed
    assert "[foxglove]" in out and "Foxglove WebSocket server on ws://127.0.0.1" in out
    # what the viewer got is what the bag of the same run holds: the same schema text, the same bytes
    in_bag: dict[str, set[bytes]] = {TIP: set(), PATH: set()}
    with open(bag, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=["/rig_a" + TIP, "/rig_a" + PATH]):
            topic = channel.topic.removeprefix("/rig_a")
            assert schema.data.decode() == advertised[topic]
            in_bag[topic].add(message.data)
    assert {m.data for m in v.received(TIP)} <= in_bag[TIP] and in_bag[PATH] == {first_path}


def _metrics(tmp_path, *extra: str) -> tuple[dict, str]:
    p = start_pbn_run(tmp_path, *extra, duration=4.0)
    out = _finish(p)
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    timing = {"insertion_wall_time_s", "real_time_factor", "graph"}
    return {k: v for k, v in m.items() if k not in timing}, out


def test_with_no_viewer_the_lockstep_metrics_are_those_of_a_run_without_the_live_view(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    plain, _ = _metrics(tmp_path / "a")
    viewed, out = _metrics(tmp_path / "b", "--foxglove", f"0.0.0.0:{free_port()}")
    assert json.dumps(plain, sort_keys=True) == json.dumps(viewed, sort_keys=True)
    assert "foxglove (pid" in out and "not authenticated" in out  # a non-loopback address is warned about


def test_a_port_in_use_is_refused_before_any_node_starts(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        p = start_pbn_run(tmp_path, "--foxglove", f"127.0.0.1:{port}", duration=1.0)
        out = p.communicate(timeout=60)[0]
    assert p.returncode == 2, out
    assert f"127.0.0.1:{port}" in out and "--foxglove" in out and "in use" in out
    assert "[pbn] started" not in out and "Traceback" not in out


def test_the_bridge_alone_refuses_a_bad_address_or_a_port_in_use_with_a_message(ros_domain):
    import subprocess
    import sys

    bad = subprocess.run([sys.executable, "-m", "pbn_foxglove", "--listen", "localhost:http"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "'--listen'" in bad.stderr and "numeric port" in bad.stderr, bad.stderr
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        taken = subprocess.run([sys.executable, "-m", "pbn_foxglove", "--listen", f"127.0.0.1:{port}"],
                               capture_output=True, text=True, timeout=60)
    assert taken.returncode == 2, taken.stderr
    assert f"127.0.0.1:{port}" in taken.stderr and "in use" in taken.stderr and "Traceback" not in taken.stderr
