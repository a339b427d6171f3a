"""Schema text and type hashes as rosbag2 builds them from the installed .msg files."""

from __future__ import annotations

import pytest

from pbn_interfaces_py import topics as tp
from pbn_record import msgdefs
from pbn_record.msgdefs import DELIMITER, DefinitionNotFound, dependencies, full_text, type_hash


def test_dependencies_follow_rosbag2s_rule():
    text = "# comment Foo bar\nstd_msgs/Header header\nPose[] poses\nfloat64[36] covariance\nuint8 OK=0\nstring<=10 s\n"
    # same-package types get the package; primitives, constants and comments are skipped; sorted
    assert dependencies(text, "geometry_msgs") == ["geometry_msgs/Pose", "std_msgs/Header"]


def test_pose_stamped_full_text_is_root_then_each_dependency_once_depth_first():
    text = full_text("geometry_msgs/msg/PoseStamped")
    assert text.startswith(msgdefs.msg_text("geometry_msgs/msg/PoseStamped"))
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert headers == ["MSG: geometry_msgs/Pose", "MSG: geometry_msgs/Point", "MSG: geometry_msgs/Quaternion",
                       "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert text.count(DELIMITER) == len(headers)
    # each block after a delimiter is the verbatim .msg file
    for block in text.split("\n" + DELIMITER)[1:]:
        first, _, body = block.partition("\n")
        pkg, name = first[len("MSG: "):].split("/")
        assert msgdefs.msg_text(f"{pkg}/msg/{name}").startswith(body) or body.startswith(
            msgdefs.msg_text(f"{pkg}/msg/{name}"))


def test_a_type_used_twice_is_defined_once():
    text = full_text("visualization_msgs/msg/MarkerArray")  # Marker uses Header, Pose, Point, ColorRGBA...
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert len(headers) == len(set(headers))
    assert "MSG: std_msgs/Header" in headers and "MSG: geometry_msgs/Point" in headers


@pytest.mark.parametrize("topic", tp.RECORDED, ids=lambda t: t.name)
def test_every_recorded_type_has_a_definition_and_a_hash(topic):
    assert full_text(topic.type).startswith(msgdefs.msg_text(topic.type))  # (std_msgs/Empty's is empty)
    assert type_hash(topic.type).startswith("RIHS01_") and len(type_hash(topic.type)) == 7 + 64


def test_the_hash_is_the_one_the_middleware_reports():
    # the value rmw_fastrtps reports for geometry_msgs/msg/PoseStamped in Jazzy
    from rclpy.type_hash import TypeHash  # noqa: F401 - rclpy computes the same from the .json
    from geometry_msgs.msg import PoseStamped  # noqa: F401

    assert type_hash("geometry_msgs/msg/PoseStamped") == \
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"


def test_a_missing_type_says_where_it_looked_and_how_to_fix_it():
    with pytest.raises(DefinitionNotFound, match="AMENT_PREFIX_PATH"):
        full_text("no_such_pkg/msg/Thing")
    with pytest.raises(DefinitionNotFound, match="pkg/msg/Type"):
        full_text("justaname")
