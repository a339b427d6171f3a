"""ROS messages of the contract: QoS, message classes, and every conversion between a message
and the cores' plain values (mm on the cores' side, SI on the wire, REP 103).

Units are converted here and nowhere else; the topics themselves are `pbn_interfaces_py.topics`.
"""

from __future__ import annotations

import math

from pbn_interfaces_py.needle import JOINT_NAMES
from pbn_interfaces_py.rotations import quaternion_to_rotation, rotation_to_quaternion
from pbn_interfaces_py.topics import TIP_FRAME, WORLD_FRAME, Topic
from pbn_interfaces_py.units import MM_PER_M


def qos(topic: Topic, subscription: bool = False):
    """QoS of a topic (the contract's choice, `pbn_interfaces_py.topics`): reliable; latched topics
    transient-local. Keep-all (lockstep loses nothing, a bag has everything), except a node's
    subscription (`subscription=True`, what `pbn_ros.node.subscription` asks for) of a controller
    input (`topic.keep_last` > 0), which keeps the last `topic.keep_last` samples: a flood cannot
    starve it. Publishers and the sinks (recorder, pbn run's monitor) ask for the default."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    durability = DurabilityPolicy.TRANSIENT_LOCAL if topic.latched else DurabilityPolicy.VOLATILE
    if topic.bounded > 0:  # every side (topic.bounded): tokens, not data
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topic.bounded,
                          reliability=ReliabilityPolicy.RELIABLE, durability=durability)
    if subscription and topic.keep_last > 0:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topic.keep_last,
                          reliability=ReliabilityPolicy.RELIABLE, durability=durability)
    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=durability)


def msg_class(topic: Topic):
    """The Python message class of a topic."""
    import importlib

    pkg, _, name = topic.type.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


# ------------------------------------------------------------------ conversions (mm <-> m)
def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int, stamp) -> None:
    stamp.sec, stamp.nanosec = divmod(int(ns), 1_000_000_000)


def fill_pose(msg, p_mm, R, stamp_ns: int, frame: str = WORLD_FRAME):
    """PoseStamped from a position in mm and a row-major rotation."""
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (v / MM_PER_M for v in p_mm)
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = rotation_to_quaternion(R)
    return msg


def read_pose(msg) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """(position in mm, row-major rotation) of a PoseStamped."""
    p = msg.pose.position
    q = msg.pose.orientation
    return (p.x * MM_PER_M, p.y * MM_PER_M, p.z * MM_PER_M), quaternion_to_rotation(q.x, q.y, q.z, q.w)


def read_pose_quaternion(msg) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """(position in mm, quaternion x, y, z, w as sent) of a PoseStamped: what the pose gate checks."""
    p, q = msg.pose.position, msg.pose.orientation
    return (p.x * MM_PER_M, p.y * MM_PER_M, p.z * MM_PER_M), (q.x, q.y, q.z, q.w)


# the pose covariance's rows and columns in SI: position mm -> m, rotation rad
_POSE_SCALE = (1.0 / MM_PER_M,) * 3 + (1.0,) * 3


def fill_odometry(msg, p_mm, q, v, v1_mm_s: float, pose_cov_mm, v_cov, stamp_ns: int):
    """nav_msgs/Odometry of a tip-state estimate (robot_localization's convention): the pose of
    `tip` in `world` with its 6x6 covariance (x, y, z, rotations about X, Y, Z; pose_cov_mm in mm
    and rad, row-major), the twist in `tip`: linear.x = v1 (m/s), angular.y = v_z, angular.z = v_y
    (rad/s), with the 2x2 covariance v_cov of (v_y, v_z) in its angular block."""
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.header.frame_id, msg.child_frame_id = WORLD_FRAME, TIP_FRAME
    pos, o = msg.pose.pose.position, msg.pose.pose.orientation
    pos.x, pos.y, pos.z = (c / MM_PER_M for c in p_mm)
    o.x, o.y, o.z, o.w = q
    msg.pose.covariance = [pose_cov_mm[6 * i + j] * _POSE_SCALE[i] * _POSE_SCALE[j] for i in range(6) for j in range(6)]
    t = msg.twist.twist
    t.linear.x, t.angular.y, t.angular.z = v1_mm_s / MM_PER_M, v[1], v[0]
    c = [0.0] * 36
    c[5 * 6 + 5], c[4 * 6 + 4], c[4 * 6 + 5], c[5 * 6 + 4] = v_cov[0], v_cov[3], v_cov[1], v_cov[2]
    msg.twist.covariance = c
    return msg


def read_odometry(msg):
    """(position mm, quaternion x, y, z, w, (v_y, v_z) rad/s) of a tip-state estimate."""
    p, o, w = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.angular
    return (p.x * MM_PER_M, p.y * MM_PER_M, p.z * MM_PER_M), (o.x, o.y, o.z, o.w), (w.z, w.y)


def odometry_position_sd_mm(msg) -> float:
    """sqrt of the trace of an Odometry's position covariance, in mm (the 1-sigma radius)."""
    c = msg.pose.covariance
    return math.sqrt(c[0] + c[7] + c[14]) * MM_PER_M


def fill_command(msg, vy: float, vz: float, v1_mm_s: float, stamp_ns: int, frame: str = "tip"):
    """TwistStamped of commands: angular.z = v_y, angular.y = v_z (rad/s), linear.x = v1 (m/s)."""
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.header.frame_id = frame
    msg.twist.linear.x = v1_mm_s / MM_PER_M
    msg.twist.angular.y = vz
    msg.twist.angular.z = vy
    return msg


def read_command(msg) -> tuple[float, float]:
    """(v_y, v_z) in rad/s."""
    return msg.twist.angular.z, msg.twist.angular.y


def segment_command(msg, S_mm) -> None:
    """Float64MultiArray of segment targets in m, order JOINT_NAMES."""
    msg.data = [s / MM_PER_M for s in S_mm]


def read_segment_command(msg) -> tuple[float, ...]:
    """Segment targets in mm; raises ValueError unless 4 finite values."""
    if len(msg.data) != len(JOINT_NAMES) or not all(math.isfinite(v) for v in msg.data):
        raise ValueError(f"segment command must be {len(JOINT_NAMES)} finite values, got {list(msg.data)}")
    return tuple(v * MM_PER_M for v in msg.data)


def fill_joint_state(msg, S_mm, stamp_ns: int, rates_mm_s=None):
    """JointState of segment offsets or targets (m) and optional rates (m/s), stamped with their step."""
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.name = list(JOINT_NAMES)
    msg.position = [s / MM_PER_M for s in S_mm]
    if rates_mm_s is not None:
        msg.velocity = [r / MM_PER_M for r in rates_mm_s]
    return msg


def joint_positions_mm(msg) -> tuple[float, ...]:
    """Segment offsets (mm) from a JointState, by joint name."""
    idx = {n: i for i, n in enumerate(msg.name)}
    return tuple(msg.position[idx[n]] * MM_PER_M for n in JOINT_NAMES)


def joint_positions_or_nan(msg) -> tuple[float, ...]:
    """`joint_positions_mm`, or NaNs when a segment is missing (what the cores reject as bad joints)."""
    try:
        return joint_positions_mm(msg)
    except (KeyError, IndexError):
        return (math.nan,) * len(JOINT_NAMES)


MATCHED = "matched "  # diagnostics key prefix: subscribers DDS has matched to a node's publisher of a topic
AUTH = "auth"  # diagnostics key: the status's signature (diagnostics_signature)


_DIAG_SIGNERS: dict = {}  # status name -> Signer (None without a key), one per process


def diagnostics_signature(name: str) -> str | None:
    """The `auth` value of a status named `name`: a token signed with the run's key
    (pbn_interfaces_py.authority), so that pbn run counts this heartbeat as the node's own and
    not a forgery under its name; None without a key."""
    import time

    from pbn_interfaces_py.authority import DIAGNOSTICS, Signer, load_key

    if name not in _DIAG_SIGNERS:
        key = load_key()
        _DIAG_SIGNERS[name] = Signer(key, name) if key is not None else None
    signer = _DIAG_SIGNERS[name]
    return signer.sign(DIAGNOSTICS, time.time_ns(), extra=name) if signer is not None else None


def publish_diagnostics(pub, node, name: str, level: int, message: str, values: dict) -> None:
    """One DiagnosticStatus (level 0 OK, 1 WARN, 2 ERROR) with key/values, stamped now; plus
    `matched <topic>` for each of the node's contract publishers, and the signature `auth`."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    values = dict(values)
    for p in getattr(node, "_pbn_publishers", ()):
        values[MATCHED + p._name] = p.get_subscription_count()
    auth = diagnostics_signature(name)
    if auth is not None:
        values[AUTH] = auth
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    st = DiagnosticStatus(level=bytes([level]), name=name, message=message, hardware_id="pbn")
    st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    arr.status = [st]
    pub.publish(arr)


def line_marker_array(points, ns: str, rgba, width_m: float = 0.0005):
    """MarkerArray with one LINE_STRIP in frame `world`; points are Point messages (m) or (x, y, z) in mm."""
    from geometry_msgs.msg import Point
    from visualization_msgs.msg import Marker, MarkerArray

    m = Marker()
    m.header.frame_id = WORLD_FRAME
    m.ns, m.id, m.type, m.action = ns, 0, Marker.LINE_STRIP, Marker.ADD
    m.pose.orientation.w = 1.0
    m.scale.x = width_m
    m.color.r, m.color.g, m.color.b, m.color.a = rgba
    m.points = [p if isinstance(p, Point) else Point(x=p[0] / MM_PER_M, y=p[1] / MM_PER_M, z=p[2] / MM_PER_M)
                for p in points]
    return MarkerArray(markers=[m])
