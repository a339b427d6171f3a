"""pbn_ros.tf: the transforms say what the pose topics say (frames, stamp, SI values), the
registration lands as world -> tracker, and nothing tf2 would reject is broadcast."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.rotations import quaternion_to_rotation, rotation
from pbn_ros import msgs, tf

P_MM = (12.5, -3.25, 80.0)
R = rotation(0.3, -0.2, 1.1)  # ZYX angles, row-major
STAMP_NS = 4_123_456_789


class FakePublisher:
    """A pbn_ros.node publisher: records what is published; `listeners` decides `wanted()`."""

    def __init__(self, listeners: int = 1):
        self.listeners, self.sent = listeners, []

    def wanted(self) -> bool:
        return self.listeners > 0

    def publish(self, msg) -> None:
        self.sent.append(msg)


def _pose(p=P_MM, R_=R, frame=tp.WORLD_FRAME):
    return msgs.fill_pose(PoseStamped(), p, R_, STAMP_NS, frame)


def _rotate(q, v):
    """v rotated by the unit quaternion q = (x, y, z, w)."""
    return np.reshape(quaternion_to_rotation(*q), (3, 3)) @ np.asarray(v, float)


def test_a_pose_becomes_the_transform_of_its_child_in_its_frame():
    pose = _pose()
    t = tf.from_pose(pose, tp.TIP_FRAME)
    assert (t.header.frame_id, t.child_frame_id) == (tp.WORLD_FRAME, tp.TIP_FRAME)
    assert msgs.stamp_to_ns(t.header.stamp) == STAMP_NS
    tr, q = t.transform.translation, t.transform.rotation
    # SI on the wire: the position in metres, exactly the pose message's numbers
    assert (tr.x, tr.y, tr.z) == (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z)
    assert (tr.x, tr.y, tr.z) == pytest.approx([c / 1000.0 for c in P_MM], abs=1e-15)
    o = pose.pose.orientation
    assert (q.x, q.y, q.z, q.w) == (o.x, o.y, o.z, o.w)
    np.testing.assert_allclose(np.reshape(quaternion_to_rotation(q.x, q.y, q.z, q.w), -1), R, atol=1e-12)


def test_the_virtual_target_frame_places_the_tracking_error():
    """/pbn/tracking_error is the tip in `virtual_target`: composed with world -> virtual_target
    it must give the tip in world, which is what a viewer does with the two."""
    target_p, target_R = (5.0, 1.0, 40.0), rotation(0.1, 0.2, -0.4)
    Rp = np.reshape(target_R, (3, 3))
    tip_world = np.asarray(P_MM)
    err_p = Rp.T @ (tip_world - np.asarray(target_p))
    t = tf.from_pose(_pose(target_p, target_R), tp.TARGET_FRAME)
    tr, q = t.transform.translation, t.transform.rotation
    placed = _rotate((q.x, q.y, q.z, q.w), err_p / 1000.0) + (tr.x, tr.y, tr.z)
    np.testing.assert_allclose(placed, tip_world / 1000.0, atol=1e-12)


def test_an_odometry_becomes_world_to_its_child_frame():
    q = (0.1, -0.2, 0.3, math.sqrt(1 - 0.14))
    odom = msgs.fill_odometry(Odometry(), P_MM, q, (0.01, -0.02), 1.0, [0.0] * 36, [0.0] * 4, STAMP_NS)
    t = tf.from_odometry(odom)
    assert (t.header.frame_id, t.child_frame_id) == (tp.WORLD_FRAME, tp.TIP_FRAME)
    assert msgs.stamp_to_ns(t.header.stamp) == STAMP_NS
    p = odom.pose.pose.position
    assert (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z) == (p.x, p.y, p.z)
    r = t.transform.rotation
    assert (r.x, r.y, r.z, r.w) == q


def test_the_registration_is_world_to_tracker():
    assert tf.registration(tf.IDENTITY).transform.translation.x == 0.0
    ident = tf.registration(tf.IDENTITY).transform.rotation
    assert (ident.x, ident.y, ident.z, ident.w) == (0.0, 0.0, 0.0, 1.0)
    T = np.eye(4)
    T[:3, :3] = np.reshape(rotation(0.0, 0.0, math.pi / 2), (3, 3))
    T[:3, 3] = (10.0, 20.0, 30.0)  # mm
    t = tf.registration(T)
    assert (t.header.frame_id, t.child_frame_id) == (tp.WORLD_FRAME, tp.TRACKER_FRAME)
    tr, q = t.transform.translation, t.transform.rotation
    # a point given in the tracker's frame lands where T_world_tracker puts it (in metres)
    p_tracker_mm = np.array([3.0, -4.0, 5.0])
    want = (T[:3, :3] @ p_tracker_mm + T[:3, 3]) / 1000.0
    got = _rotate((q.x, q.y, q.z, q.w), p_tracker_mm / 1000.0) + (tr.x, tr.y, tr.z)
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_a_registration_that_is_not_4x4_is_refused_naming_the_key():
    with pytest.raises(tf.TFError, match="tracking.registration"):
        tf.registration([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("parent, child", [("", tp.TIP_FRAME), (tp.WORLD_FRAME, ""), (tp.WORLD_FRAME, tp.WORLD_FRAME)])
def test_a_transform_without_two_distinct_frames_is_refused(parent, child):
    with pytest.raises(tf.TFError, match="frame"):
        tf.from_pose(_pose(frame=parent), child)


@pytest.mark.parametrize("bad, ok", [
    (dict(x=math.nan), False), (dict(z=math.inf), False), (dict(qw=2.0, qx=0.0, qy=0.0, qz=0.0), False),
    (dict(qw=0.0, qx=0.0, qy=0.0, qz=0.0), False), (dict(qw=math.nan), False),
    (dict(), True), (dict(qw=1.004, qx=0.0, qy=0.0, qz=0.0), True)])  # tf2 accepts |q|^2 within 0.01 of 1
def test_only_what_tf2_accepts_is_usable(bad, ok):
    t = tf.from_pose(_pose(), tp.TIP_FRAME)
    tr, q = t.transform.translation, t.transform.rotation
    for k, v in bad.items():
        setattr(q, k[1], v) if k.startswith("q") else setattr(tr, k, v)
    assert tf.usable(t) is ok


def test_broadcast_sends_the_usable_transforms_as_one_message():
    pub = FakePublisher()
    good, bad = tf.from_pose(_pose(), tp.TIP_FRAME), tf.from_pose(_pose(), tp.TARGET_FRAME)
    bad.transform.translation.x = math.nan
    assert tf.broadcast(pub, good, bad) == 1
    assert len(pub.sent) == 1 and type(pub.sent[0]).__name__ == "TFMessage"
    assert [t.child_frame_id for t in pub.sent[0].transforms] == [tp.TIP_FRAME]
    assert tf.broadcast(pub, bad) == 0 and len(pub.sent) == 1  # nothing usable: nothing sent


def test_the_message_is_the_contract_type():
    m = tf.message(tf.registration(tf.IDENTITY))
    assert isinstance(m, msgs.msg_class(tp.TF)) and msgs.msg_class(tp.TF) is msgs.msg_class(tp.TF_STATIC)


def test_a_source_sends_the_registration_once_and_the_tip_only_when_it_owns_it():
    static, dyn = FakePublisher(listeners=0), FakePublisher(listeners=0)
    src = tf.SourceTF(static, dyn, tf.IDENTITY)
    # /tf_static goes out at once, listened to or not: it is transient-local, a late reader gets it
    assert [t.child_frame_id for m in static.sent for t in m.transforms] == [tp.TRACKER_FRAME]
    src.tip(_pose())
    assert dyn.sent == []  # nobody listens: nothing built or sent
    dyn.listeners = 1
    pose = _pose()
    src.tip(pose)
    (m,) = dyn.sent
    (t,) = m.transforms
    assert (t.header.frame_id, t.child_frame_id, msgs.stamp_to_ns(t.header.stamp)) == (tp.WORLD_FRAME, tp.TIP_FRAME, STAMP_NS)
    bad = _pose()
    bad.pose.position.x = math.nan  # a tracker fault: stays on /pbn/tip_pose, not on /tf
    src.tip(bad)
    assert len(dyn.sent) == 1
    owned_by_estimator = tf.SourceTF(FakePublisher(), None)
    owned_by_estimator.tip(pose)  # no /tf publisher at all: no error, nothing sent


def test_the_cdr_of_a_tf_message_decodes_with_the_installed_schema():
    """What rclpy serializes with the built tf2_msgs is what an independent reader (rosbags)
    decodes from the .msg text a bag stores (pbn_record.msgdefs): the type support is right."""
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from pbn_record.msgdefs import full_text

    store = get_typestore(Stores.EMPTY)
    text = full_text(tp.TF.type)
    types = {}
    root, *deps = text.split("=" * 80 + "\n")
    types.update(get_types_from_msg(root, tp.TF.type))
    for d in deps:
        head, _, body = d.partition("\n")
        types.update(get_types_from_msg(body, head.removeprefix("MSG: ").strip()))
    store.register(types)
    m = tf.message(tf.from_pose(_pose(), tp.TIP_FRAME), tf.registration(tf.IDENTITY))
    out = store.deserialize_cdr(bytes(serialize_message(m)), tp.TF.type)
    assert [t.child_frame_id for t in out.transforms] == [tp.TIP_FRAME, tp.TRACKER_FRAME]
    t0 = out.transforms[0]
    assert (t0.header.stamp.sec, t0.header.stamp.nanosec) == divmod(STAMP_NS, 1_000_000_000)
    assert t0.transform.translation.x == pytest.approx(P_MM[0] / 1000.0, abs=1e-15)


def test_tf_qos_never_lets_a_frozen_viewer_block_the_control_step():
    """Keep-last on every side (a keep-all writer blocks once a stopped reader's history is full),
    reliable, and /tf_static transient-local so a late viewer or recorder still gets the tracker."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

    for topic, durability in ((tp.TF, DurabilityPolicy.VOLATILE), (tp.TF_STATIC, DurabilityPolicy.TRANSIENT_LOCAL)):
        for q in (msgs.qos(topic), msgs.qos(topic, subscription=True)):
            assert (q.history, q.depth, q.reliability, q.durability) == (
                HistoryPolicy.KEEP_LAST, tp.TF_DEPTH, ReliabilityPolicy.RELIABLE, durability), topic.name
    assert tp.TF_DEPTH >= 100  # tf2_ros's own listener depth: a viewer's reader is no shallower than ours
