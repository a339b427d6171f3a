"""The contract's topics as Foxglove channels: every recorded topic, the schema a bag holds (byte
for byte), latched ones re-sent, and the log time from the message's own stamp."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader
from rclpy.serialization import serialize_message

from pbn_foxglove.channels import (ChannelSpec, LogClock, cached, channel_spec, channel_specs, first_field_type,
                                   starts_with_time)
from pbn_interfaces_py import topics as tp
from pbn_record.writer import BagWriter
from pbn_ros.msgs import msg_class


def test_every_recorded_topic_is_a_channel_in_the_contract_order():
    specs = channel_specs()
    assert [s.topic for s in specs] == [t.name for t in tp.RECORDED]
    assert [s.schema_name for s in specs] == [t.type for t in tp.RECORDED]


def test_the_schemas_are_byte_for_byte_what_a_bag_holds(tmp_path):
    bag = tmp_path / "b.mcap"
    w = BagWriter(bag)
    for t in tp.RECORDED:
        w.add_topic(t.name, t.type)
    w.close()
    with open(bag, "rb") as f:
        summary = make_reader(f).get_summary()
    in_bag = {s.name: (s.encoding, s.data) for s in summary.schemas.values()}
    for s in channel_specs():
        assert in_bag[s.schema_name] == ("ros2msg", s.schema.encode()), s.topic
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}


def test_the_latched_graph_topics_are_cached_and_rosout_is_streamed():
    latched = {s.topic for s in channel_specs() if s.latched}
    assert latched == {t.name for t in tp.ALL if t.latched}
    assert {tp.REFERENCE_PATH.name, tp.PATH_MARKERS.name, tp.HALT.name, tp.START.name} <= latched
    assert not cached(tp.ROSOUT) and tp.ROSOUT.latched  # a log, not a state
    assert tp.TIP_POSE.name not in latched


@pytest.mark.parametrize("topic, stamped", [
    (tp.TIP_POSE, True), (tp.TIP_STATE, True), (tp.REFERENCE_PATH, True), (tp.JOINT_STATES, True), (tp.CLOCK, True),
    (tp.PATH_MARKERS, False), (tp.SEGMENT_COMMANDS, False), (tp.START, False), (tp.HALT, False),
    (tp.DIAGNOSTICS, False), (tp.ROSOUT, False)])  # the last two: their node's clock, not the graph's time base
def test_which_messages_carry_the_log_time(topic, stamped):
    assert channel_spec(topic).stamped is stamped


def test_the_first_field_skips_comments_and_constants():
    assert first_field_type("# a comment\n\nuint8 OK=0  # constant\nstd_msgs/Header header\nfloat64 x\n") == \
        "std_msgs/Header"
    assert first_field_type("") == "" and not starts_with_time("")
    assert starts_with_time("builtin_interfaces/Time clock\n")
    assert not starts_with_time("visualization_msgs/Marker[] markers\n")


def _cdr(topic, sec=0, nsec=0):
    msg = msg_class(topic)()
    if hasattr(msg, "header"):
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
    return serialize_message(msg)


def test_a_stamped_message_is_logged_at_its_stamp_and_others_at_the_latest_one():
    clock, pose, markers = LogClock(), channel_spec(tp.TIP_POSE), channel_spec(tp.NEEDLE_MARKERS)
    assert clock.log_time(markers, _cdr(tp.NEEDLE_MARKERS)) == 0  # nothing stamped seen yet
    assert clock.log_time(pose, _cdr(tp.TIP_POSE, 2, 500)) == 2_000_000_500
    assert clock.log_time(markers, _cdr(tp.NEEDLE_MARKERS)) == 2_000_000_500
    assert clock.log_time(pose, _cdr(tp.TIP_POSE, 1, 0)) == 1_000_000_000  # its own, even if older
    assert clock.log_time(markers, _cdr(tp.NEEDLE_MARKERS)) == 2_000_000_500  # the latest never goes back
    diag = channel_spec(tp.DIAGNOSTICS)
    assert clock.log_time(diag, _cdr(tp.DIAGNOSTICS, 1_797_000_000, 0)) == 2_000_000_500  # wall stamp ignored


def test_a_spec_refuses_a_relative_topic_or_a_short_type():
    with pytest.raises(ValueError, match="absolute"):
        ChannelSpec("pbn/x", "std_msgs/msg/Bool", "bool data\n", False, False)
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        ChannelSpec("/x", "std_msgs/Bool", "bool data\n", False, False)
