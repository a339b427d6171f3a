"""The graph's topic contract: names, message types, QoS, frames and units, in one place.

On the wire everything is SI (REP 103): metres, radians, seconds, rad/s. The cores work in the
paper's millimetres; convert only with the functions below.

| topic | type | publisher | content |
|---|---|---|---|
| /clock | rosgraph_msgs/Clock | needle sim (sim-time mode) | simulation time |
| /joint_states | sensor_msgs/JointState | needle sim / actuator driver | segment_1..4 offsets (m), velocities (m/s) |
| /pbn/tip_pose_true | geometry_msgs/PoseStamped | needle sim | ground-truth tip pose (frame `world`) |
| /pbn/realised_command | geometry_msgs/TwistStamped | needle sim | realised commands: angular.z = v_y, angular.y = v_z (rad/s), linear.x = v1 (m/s) |
| /pbn/tip_pose | geometry_msgs/PoseStamped | EM tracker source | measured tip pose (frame `world`) |
| /pbn/command_ref | geometry_msgs/TwistStamped | HLC | reference commands (same layout as realised) |
| /pbn/virtual_target | geometry_msgs/PoseStamped | HLC | the frame {P}(s) (frame `world`) |
| /pbn/tracking_error | geometry_msgs/PoseStamped | HLC | the tip pose expressed in {P}: position = (x_e, y_e, z_e), orientation = R_e (frame `virtual_target`) |
| /pbn/reference_path | nav_msgs/Path | HLC | the whole path, transient-local |
| /pbn/projected_offset_cmd | geometry_msgs/Vector3Stamped | LLC | delta_pr command: y, z dimensionless (x unused) |
| /segment_controller/commands | std_msgs/Float64MultiArray | allocator | segment_1..4 position targets (m), ros2_control forward command controller layout |
| /pbn/segment_targets | sensor_msgs/JointState | allocator | the same targets, stamped with their step (lockstep pairing; names segment_1..4, m) |
| /pbn/markers/path | visualization_msgs/MarkerArray | HLC | the path as a line strip (transient-local), for RViz/Foxglove |
| /pbn/markers/needle | visualization_msgs/MarkerArray | needle sim | the tip's trail as a line strip, 1 Hz |
| /diagnostics | diagnostic_msgs/DiagnosticArray | every node, 1 Hz | health and counters (latency, late periods, rejected samples, limited allocations) |
| /pbn/start | std_msgs/Empty | pbn run | the insertion starts (the graph is connected) |
| /pbn/halt | std_msgs/Bool | safety supervisor, pbn run | true: halt (no insertion, segments hold); false: run (transient-local) |
| /pbn/resume | std_msgs/Empty | the user (`pbn resume`) | request to leave a halt |
| /rosout | rcl_interfaces/Log | every node (rclpy) | log lines; recorded so a bag keeps the run's log |

Every stamped message of one control step carries the stamp of the tip pose it was computed
from, so a node can pair its inputs by stamp (see `StampSync`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .needle import JOINT_NAMES
from .units import MM_PER_M

WORLD_FRAME = "world"
TARGET_FRAME = "virtual_target"


@dataclass(frozen=True)
class Topic:
    name: str
    type: str  # "pkg/msg/Type"
    latched: bool = False


CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock")
JOINT_STATES = Topic("/joint_states", "sensor_msgs/msg/JointState")
TIP_POSE_TRUE = Topic("/pbn/tip_pose_true", "geometry_msgs/msg/PoseStamped")
REALISED_COMMAND = Topic("/pbn/realised_command", "geometry_msgs/msg/TwistStamped")
TIP_POSE = Topic("/pbn/tip_pose", "geometry_msgs/msg/PoseStamped")
COMMAND_REF = Topic("/pbn/command_ref", "geometry_msgs/msg/TwistStamped")
VIRTUAL_TARGET = Topic("/pbn/virtual_target", "geometry_msgs/msg/PoseStamped")
TRACKING_ERROR = Topic("/pbn/tracking_error", "geometry_msgs/msg/PoseStamped")
REFERENCE_PATH = Topic("/pbn/reference_path", "nav_msgs/msg/Path", latched=True)
OFFSET_CMD = Topic("/pbn/projected_offset_cmd", "geometry_msgs/msg/Vector3Stamped")
SEGMENT_COMMANDS = Topic("/segment_controller/commands", "std_msgs/msg/Float64MultiArray")
SEGMENT_TARGETS = Topic("/pbn/segment_targets", "sensor_msgs/msg/JointState")
PATH_MARKERS = Topic("/pbn/markers/path", "visualization_msgs/msg/MarkerArray", latched=True)
NEEDLE_MARKERS = Topic("/pbn/markers/needle", "visualization_msgs/msg/MarkerArray")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
START = Topic("/pbn/start", "std_msgs/msg/Empty", latched=True)
ROSOUT = Topic("/rosout", "rcl_interfaces/msg/Log", latched=True)  # every node's log (rclpy's own publisher)
HALT = Topic("/pbn/halt", "std_msgs/msg/Bool", latched=True)  # true: stop inserting, hold the segments
RESUME = Topic("/pbn/resume", "std_msgs/msg/Empty")  # a user's request to leave a halt

ALL = (CLOCK, JOINT_STATES, TIP_POSE_TRUE, REALISED_COMMAND, TIP_POSE, COMMAND_REF, VIRTUAL_TARGET,
       TRACKING_ERROR, REFERENCE_PATH, OFFSET_CMD, SEGMENT_COMMANDS, SEGMENT_TARGETS, DIAGNOSTICS, PATH_MARKERS, NEEDLE_MARKERS, START,
       HALT, RESUME)
RECORDED_EXTRA = (ROSOUT,)
RECORDED = ALL + RECORDED_EXTRA  # what `pbn run --record` records


def qos(topic: Topic):
    """QoS of a topic: reliable, keep-all (lockstep loses nothing); latched topics transient-local."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if topic.latched else DurabilityPolicy.VOLATILE)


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


def rotation_to_quaternion(R) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a row-major 3x3 rotation (Shepperd's method)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = R
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    if m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        return (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    if m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        return ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
    return ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)


def quaternion_to_rotation(x: float, y: float, z: float, w: float) -> tuple[float, ...]:
    """Row-major 3x3 rotation of a quaternion (normalised first)."""
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y))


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


def fill_joint_targets(msg, S_mm, stamp_ns: int):
    """JointState of segment targets (m), stamped with the step they answer."""
    ns_to_stamp(stamp_ns, msg.header.stamp)
    msg.name = list(JOINT_NAMES)
    msg.position = [s / MM_PER_M for s in S_mm]
    return msg


def joint_positions_mm(msg) -> tuple[float, ...]:
    """Segment offsets (mm) from a JointState, by joint name."""
    idx = {n: i for i, n in enumerate(msg.name)}
    return tuple(msg.position[idx[n]] * MM_PER_M for n in JOINT_NAMES)


MATCHED = "matched "  # diagnostics key prefix: subscribers DDS has matched to a node's publisher of a topic


def publish_diagnostics(pub, node, name: str, level: int, message: str, values: dict) -> None:
    """One DiagnosticStatus (level 0 OK, 1 WARN, 2 ERROR) with key/values, stamped now; plus
    `matched <topic>` for each of the node's contract publishers."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    values = dict(values)
    for p in getattr(node, "_pbn_publishers", ()):
        values[MATCHED + p._name] = p.get_subscription_count()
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
