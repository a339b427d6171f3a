"""BagWriter output read back by independent readers (rosbags, mcap + mcap_ros2), and recovery
of a file cut short."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from pbn_ros.bag import decoded
from pbn_record.reader import BagError, open_bag, recover, scan
from pbn_record.rosbag2 import qos_profile
from pbn_record.msgdefs import full_text, type_hash
from pbn_record.writer import BagWriter

N = 2000


def _write(path: Path, n: int = N, flush_every: int = 0, compression: str = "zstd") -> list[int]:
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    from geometry_msgs.msg import TwistStamped

    w = BagWriter(path, compression=compression, chunk_size=16 * 1024)
    w.add_topic("/pose", "geometry_msgs/msg/PoseStamped", [qos_profile()])
    # (rclpy's serialize_message pads some sequence-ending types such as JointState with stray
    # bytes that strict readers reject; what a raw subscription receives is exact - see
    # test_record_graph - so the synthetic bags use fixed-size types)
    w.add_topic("/joints", "geometry_msgs/msg/TwistStamped", [qos_profile(durability="transient_local")])
    w.add_metadata("pbn", {"config_yaml": "a: 1\n"})
    pubs = []
    for i in range(n):
        m = PoseStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(i * 1_000_000, 1_000_000_000)
        m.pose.position.x = i * 1e-3
        pubs.append(time.time_ns())
        w.write("/pose", serialize_message(m), i * 1_000_000, pubs[-1])
        if i % 10 == 0:
            tw = TwistStamped()
            tw.twist.angular.z = i * 1e-4
            w.write("/joints", serialize_message(tw), i * 1_000_000, pubs[-1])
        if flush_every and i % flush_every == flush_every - 1:
            w.flush()
    w.close()
    return pubs


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("bag") / "run.mcap"
    _write(p)
    return p


def test_rosbags_anyreader_decodes_every_message(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as r:
        counts: dict[str, int] = {}
        last_x = None
        for conn, _t, raw in r.messages():
            msg = r.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/pose":
                last_x = msg.pose.position.x
        assert counts == {"/pose": N, "/joints": N // 10}
        assert last_x == pytest.approx((N - 1) * 1e-3, abs=0)
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
        assert qos["/joints"][0].durability.name == "TRANSIENT_LOCAL"


def test_mcap_ros2_decoder_decodes_every_message(bag):
    from mcap_ros2.decoder import DecoderFactory

    with open(bag, "rb") as f:
        rd = make_reader(f, decoder_factories=[DecoderFactory()])
        n = sum(1 for _ in rd.iter_decoded_messages())
        summary = rd.get_summary()
    assert n == N + N // 10
    assert summary.statistics.message_count == n and summary.chunk_indexes  # chunked and indexed


def test_layout_is_rosbag2s(bag):
    with open(bag, "rb") as f:
        rd = make_reader(f)
        header, summary = rd.get_header(), rd.get_summary()
        metadata = {m.name: m.metadata for m in rd.iter_metadata()}
    assert header.profile == "ros2"
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {"geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TwistStamped"}
    for name, s in schemas.items():
        assert s.encoding == "ros2msg" and s.data.decode() == full_text(name)
    for ch in summary.channels.values():
        assert ch.message_encoding == "cdr"
        assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert ch.metadata["topic_type_hash"] == type_hash(summary.schemas[ch.schema_id].name)
        assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
    assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
    bm = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    assert bm["version"] == 9 and bm["storage_identifier"] == "mcap" and bm["ros_distro"] == "jazzy"
    assert bm["message_count"] == N + N // 10
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in bm["topics_with_message_count"]} == \
        {"/pose": N, "/joints": N // 10}
    assert bm["duration"]["nanoseconds"] == (N - 1) * 1_000_000
    assert metadata["pbn"] == {"config_yaml": "a: 1\n"}


def test_lz4_and_uncompressed_bags_read_too(tmp_path):
    from rosbags.highlevel import AnyReader

    for c in ("lz4", "none"):
        _write(tmp_path / f"{c}.mcap", n=100, compression=c)
        with AnyReader([tmp_path / f"{c}.mcap"]) as r:
            assert sum(1 for _ in r.messages()) == 110


def test_a_truncated_bag_is_read_up_to_its_last_flushed_chunk_and_recovered(tmp_path):
    from rosbags.highlevel import AnyReader

    p = tmp_path / "cut.mcap"
    _write(p, flush_every=100)  # a chunk per 100 poses
    data = p.read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # as if the recorder was killed mid-write
    s = scan(cut)
    assert not s.complete and s.stopped
    n_pose = s.counts()["/pose"]
    assert 0.4 * N < n_pose < 0.8 * N and n_pose % 100 == 0  # whole chunks only
    out = tmp_path / "recovered.mcap"
    recover(cut, out)
    with AnyReader([out]) as r:
        assert sum(1 for c, _t, _r in r.messages() if c.topic == "/pose") == n_pose
    b = open_bag(out)
    assert b.scan.complete and "pbn" in b.metadata and b.metadata["pbn_recovery"]["stopped"]
    xs = [m.pose.position.x for _t, m in decoded(b, "/pose")]
    assert xs == pytest.approx([i * 1e-3 for i in range(n_pose)])  # in order, nothing invented


def test_not_a_bag_is_a_clear_error(tmp_path):
    f = tmp_path / "x.mcap"
    f.write_text("hello")
    with pytest.raises(BagError, match="not an MCAP file"):
        scan(f)
    with pytest.raises(BagError, match="no bag at"):
        scan(tmp_path / "missing.mcap")
    with pytest.raises(BagError, match="other than the input"):
        _write(tmp_path / "y.mcap", n=10)
        recover(tmp_path / "y.mcap", tmp_path / "y.mcap")
