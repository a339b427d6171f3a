"""TF (/tf, /tf_static) of the graph's frames, made from the pose messages the nodes publish anyway.

Every frame a header names has a transform from `world` (REP 105 style, one tree rooted there):

| frame | parent | from | published by |
|---|---|---|---|
| `tip` | `world` | /pbn/tip_state (child `tip`), else /pbn/tip_pose | the tip-state source: the estimator when it runs, else the EM tracker source |
| `virtual_target` | `world` | /pbn/virtual_target, the frame {P}(s) | HLC |
| `tracker` | `world` | the registration T_world_tracker (`tracking.registration`; identity for the sim's tracker) | EM tracker source, once on /tf_static |

A transform copies its pose message's header (stamp, parent frame) and its SI position and
quaternion, so TF says exactly what the topic says, in the same units, with the same stamp, and
nothing here converts units: the mm -> m conversion stays in `pbn_ros.msgs` (the registration,
a 4x4 matrix in mm, goes through `msgs.fill_pose`). No rclpy: message classes only.
"""

from __future__ import annotations

import math

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import PbnError

from . import msgs


class TFError(PbnError, ValueError):
    """A transform that TF cannot carry (a frame that is its own parent, an unnamed frame)."""


def transform_stamped():
    """An empty geometry_msgs/TransformStamped (the element type of tf2_msgs/TFMessage)."""
    from geometry_msgs.msg import TransformStamped

    return TransformStamped()


def _check(parent: str, child: str) -> None:
    if not parent or not child:
        raise TFError(f"a transform needs a parent and a child frame, got parent {parent!r}, child {child!r}: "
                      "set the message's header.frame_id")
    if parent == child:
        raise TFError(f"frame {child!r} cannot be its own parent: give the transform's child another name")


def _copy(t, header, position, orientation, child: str):
    _check(header.frame_id, child)
    t.header.stamp.sec, t.header.stamp.nanosec = header.stamp.sec, header.stamp.nanosec
    t.header.frame_id, t.child_frame_id = header.frame_id, child
    tr, q = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = position.x, position.y, position.z
    q.x, q.y, q.z, q.w = orientation.x, orientation.y, orientation.z, orientation.w
    return t


def from_pose(msg, child: str):
    """TransformStamped header.frame_id -> `child` of a PoseStamped (the pose of `child` in its frame)."""
    return _copy(transform_stamped(), msg.header, msg.pose.position, msg.pose.orientation, child)


def from_odometry(msg):
    """TransformStamped header.frame_id -> child_frame_id of a nav_msgs/Odometry (its pose)."""
    return _copy(transform_stamped(), msg.header, msg.pose.pose.position, msg.pose.pose.orientation, msg.child_frame_id)


def registration(T_world_tracker_mm, stamp_ns: int = 0):
    """TransformStamped world -> tracker of the registration T_world_tracker (4x4, translation in mm)."""
    rows = [list(map(float, r)) for r in T_world_tracker_mm]
    if len(rows) != 4 or any(len(r) != 4 for r in rows):
        raise TFError(f"the registration must be a 4x4 matrix, got {len(rows)} rows: "
                      "set tracking.registration to 16 numbers, row-major")
    from geometry_msgs.msg import PoseStamped

    R = [rows[i][j] for i in range(3) for j in range(3)]
    pose = msgs.fill_pose(PoseStamped(), [rows[i][3] for i in range(3)], R, stamp_ns)
    return from_pose(pose, tp.TRACKER_FRAME)


IDENTITY = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0))
QUATERNION_TOL = 0.01  # tf2's own rule (BufferCore::setTransform): |q|^2 within 0.01 of 1, else rejected


def usable(t) -> bool:
    """Whether tf2 would accept the transform: a finite translation and rotation, a unit quaternion.
    A tracker's bad sample (NaN, a non-unit quaternion) stays on /pbn/tip_pose, where the pose gate
    counts it, but is not broadcast: every TF listener would log and drop it."""
    tr, q = t.transform.translation, t.transform.rotation
    values = (tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w)
    return all(math.isfinite(v) for v in values) and abs(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0) <= QUATERNION_TOL


def message(*transforms):
    """tf2_msgs/TFMessage of the transforms (what /tf and /tf_static carry)."""
    msg = msgs.msg_class(tp.TF)()
    msg.transforms = list(transforms)
    return msg


def broadcast(pub, *transforms) -> int:
    """Publish the usable transforms as one TFMessage on `pub` (a publisher of /tf or /tf_static);
    return how many were sent. A node asks `pub.wanted()` first, so that nothing is built or sent
    while nobody listens (a publish costs ~35 us even unread)."""
    ok = [t for t in transforms if usable(t)]
    if ok:
        pub.publish(message(*ok))
    return len(ok)


class SourceTF:
    """The TF of a tip-pose source (an EM tracker node): /tf_static world -> tracker once, at
    construction (transient-local: a late viewer or recorder still gets it), and world -> tip with
    every pose (`tip(msg)`) unless the estimator runs and owns `tip` (`tf_pub` None)."""

    def __init__(self, static_pub, tf_pub, T_world_tracker_mm=IDENTITY):
        self.tf_pub = tf_pub
        broadcast(static_pub, registration(T_world_tracker_mm))

    def tip(self, pose_msg) -> None:
        """world -> tip of a /pbn/tip_pose message just published, if anyone listens."""
        if self.tf_pub is not None and self.tf_pub.wanted():
            broadcast(self.tf_pub, from_pose(pose_msg, tp.TIP_FRAME))
