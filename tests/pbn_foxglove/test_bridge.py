"""The bridge without ROS: a real Foxglove server (foxglove-sdk) and a real WebSocket viewer
(tests/pbn_foxglove/foxglove_client.py). Every channel is advertised with its schema; a viewer
gets the exact bytes at their stamp; the streams are wanted only while someone watches; a latched
topic's last message reaches a viewer that subscribes late."""

from __future__ import annotations

import time

import pytest
from foxglove_client import Viewer
from rclpy.serialization import deserialize_message, serialize_message

from pbn_foxglove.bridge import Bridge
from pbn_foxglove.channels import channel_specs
from pbn_foxglove.endpoint import Endpoint
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import ConfigError
from pbn_ros.msgs import msg_class


@pytest.fixture
def bridge():
    b = Bridge(channel_specs(), Endpoint("127.0.0.1", 0))
    yield b
    b.stop()


def _url(b: Bridge) -> str:
    return f"ws://127.0.0.1:{b.port}"


def _pose(z: float, sec: int) -> bytes:
    m = msg_class(tp.TIP_POSE)()
    m.header.frame_id, m.header.stamp.sec = tp.WORLD_FRAME, sec
    m.pose.position.z = z
    return serialize_message(m)


def _path(n: int) -> bytes:
    m = msg_class(tp.REFERENCE_PATH)()
    m.header.frame_id = tp.WORLD_FRAME
    m.poses = [msg_class(tp.TIP_POSE)() for _ in range(n)]
    return serialize_message(m)


def _until(cond, timeout=5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not cond():
        time.sleep(0.01)
    return cond()


def test_every_topic_is_advertised_with_the_bags_schema(bridge):
    with Viewer(_url(bridge)) as v:
        assert v.server_info["name"] == "pbn"
        assert set(v.channels) == {t.name for t in tp.RECORDED}
        specs = {s.topic: s for s in channel_specs()}
        for topic, ch in v.channels.items():
            assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")
            assert (ch["schemaName"], ch["schema"]) == (specs[topic].schema_name, specs[topic].schema)


def test_with_no_viewer_only_the_latched_topics_are_wanted(bridge):
    assert bridge.wanted() == {t.name for t in tp.ALL if t.latched}


def test_a_viewer_gets_the_exact_bytes_at_their_stamp_while_it_watches(bridge):
    with Viewer(_url(bridge)) as v:
        v.subscribe(tp.TIP_POSE.name)
        assert _until(lambda: tp.TIP_POSE.name in bridge.wanted())
        sent = [_pose(0.001 * k, k) for k in range(1, 6)]
        for data in sent:
            bridge.forward(tp.TIP_POSE.name, data)
        assert v.wait_for({tp.TIP_POSE.name: 5}, 5.0)
        got = v.received(tp.TIP_POSE.name)
        assert [m.data for m in got] == sent
        assert [m.log_time for m in got] == [k * 1_000_000_000 for k in range(1, 6)]
        pose = deserialize_message(got[-1].data, msg_class(tp.TIP_POSE))
        assert pose.header.frame_id == "world" and pose.pose.position.z == pytest.approx(0.005)
        v.unsubscribe(tp.TIP_POSE.name)
        assert _until(lambda: tp.TIP_POSE.name not in bridge.wanted())


def test_a_late_viewer_still_gets_the_latched_path_and_only_the_last_one(bridge):
    bridge.forward(tp.REFERENCE_PATH.name, _path(3))
    bridge.forward(tp.REFERENCE_PATH.name, _path(7))  # a republished path replaces the first
    for _ in range(2):  # a second late viewer too
        with Viewer(_url(bridge)) as v:
            v.subscribe(tp.REFERENCE_PATH.name)
            assert v.wait_for({tp.REFERENCE_PATH.name: 1}, 5.0)
            time.sleep(0.2)
            v.wait_for({tp.REFERENCE_PATH.name: 2}, 0.3)
            got = v.received(tp.REFERENCE_PATH.name)
            assert len(got) == 1
            path = deserialize_message(got[0].data, msg_class(tp.REFERENCE_PATH))
            assert len(path.poses) == 7 and path.header.frame_id == "world"


def test_a_second_server_on_the_same_port_is_a_clear_error(bridge):
    with pytest.raises(ConfigError) as e:
        Bridge(channel_specs(), Endpoint("127.0.0.1", bridge.port))
    assert f"127.0.0.1:{bridge.port}" in str(e.value) and "--foxglove" in str(e.value)
