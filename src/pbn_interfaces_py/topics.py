"""The graph's topic contract: names, message types, QoS, frames and units, in one place.

On the wire everything is SI (REP 103): metres, radians, seconds, rad/s. The cores work in the
paper's millimetres; messages are converted only in `pbn_ros.msgs`.

| topic | type | publisher | content |
|---|---|---|---|
| /clock | rosgraph_msgs/Clock | needle sim (sim-time mode) | simulation time |
| /joint_states | sensor_msgs/JointState | needle sim / actuator driver | segment_1..4 offsets (m), velocities (m/s) |
| /pbn/tip_pose_true | geometry_msgs/PoseStamped | needle sim | ground-truth tip pose (frame `world`) |
| /pbn/realised_command | geometry_msgs/TwistStamped | needle sim | realised commands: angular.z = v_y, angular.y = v_z (rad/s), linear.x = v1 (m/s) |
| /pbn/tip_pose | geometry_msgs/PoseStamped | EM tracker source | measured tip pose (frame `world`) |
| /pbn/tip_state | nav_msgs/Odometry | estimator | filtered tip pose (frame `world`, child `tip`) with covariance; twist in `tip`: linear.x = v1 (m/s), angular.y = v_z, angular.z = v_y (rad/s) with covariance |
| /pbn/command_ref | geometry_msgs/TwistStamped | HLC | reference commands (same layout as realised) |
| /pbn/virtual_target | geometry_msgs/PoseStamped | HLC | the frame {P}(s) (frame `world`) |
| /pbn/tracking_error | geometry_msgs/PoseStamped | HLC | the tip pose expressed in {P}: position = (x_e, y_e, z_e), orientation = R_e (frame `virtual_target`) |
| /pbn/reference_path | nav_msgs/Path | HLC | the whole path, transient-local |
| /pbn/projected_offset_cmd | geometry_msgs/Vector3Stamped | LLC | delta_pr command: y, z dimensionless (x unused) |
| /segment_controller/commands | std_msgs/Float64MultiArray | allocator | segment_1..4 position targets (m), ros2_control forward command controller layout |
| /pbn/segment_targets | sensor_msgs/JointState | allocator | the same targets, stamped with their step (lockstep pairing; names segment_1..4, m) |
| /pbn/markers/path | visualization_msgs/MarkerArray | HLC | the path as a line strip (transient-local), for RViz/Foxglove |
| /pbn/markers/needle | visualization_msgs/MarkerArray | needle sim | the tip's trail as a line strip, 1 Hz |
| /tf | tf2_msgs/TFMessage | tip-state source (estimator, else the EM tracker source), HLC | world -> tip (from /pbn/tip_state, else /pbn/tip_pose), world -> virtual_target (from /pbn/virtual_target); each stamped like the pose it comes from, SI (pbn_ros.tf) |
| /tf_static | tf2_msgs/TFMessage | EM tracker source | world -> tracker, the registration (`tracking.registration`; identity for the sim's tracker, which measures in world), once, transient-local |
| /diagnostics | diagnostic_msgs/DiagnosticArray | every node, 1 Hz | health and counters (latency, late periods, rejected samples, limited allocations) |
| /pbn/start | std_msgs/Empty | pbn run | the insertion starts (the graph is connected) |
| /pbn/halt | std_msgs/Bool | safety supervisor, pbn run, any node that must stop | true: halt (no insertion, segments hold), sticky (pbn_interfaces_py.halt); false: the supervisor's state after a resume, clears nothing (transient-local) |
| /pbn/resume | std_msgs/String | the user (`pbn resume`) | request to leave a halt: a token signed with the run's key (pbn_interfaces_py.authority); unsigned ones are refused |
| /pbn/authority | std_msgs/String | safety supervisor, pbn run | signed tokens (pbn_interfaces_py.authority): the supervisor's resume grants (the only thing that clears a halt), pbn run's heartbeat (20 Hz) |
| /rosout | rcl_interfaces/Log | every node (rclpy) | log lines; recorded so a bag keeps the run's log |
| /parameter_events | rcl_interfaces/ParameterEvent | every node (rclpy) | parameter changes (declarations, live gain changes); recorded so a bag keeps every live change |

Services (std_srvs, names relative to the graph's namespace like the topics):

| service | type | server | what it does |
|---|---|---|---|
| `/pbn/safety/halt` | std_srvs/Trigger | safety supervisor | halt now (anyone may stop the rig; resumable by a signed request); success = halted; message = JSON {state, reason, changed} |
| `/pbn/safety/status` | std_srvs/Trigger | safety supervisor | success = not halted; message = the supervisor's state as JSON {state, reason, since, since_unix, started, final, counters} |
| `/pbn/safety/resume` | std_srvs/Trigger | safety supervisor | the verdict on the latest signed resume request (/pbn/resume), named `<sender>/<seq>` of its token, with the earlier ones (`recent`); success = it left the rig running. The domain is unauthenticated, so a bare call never resumes: with no signed request it answers why and the fix (`pbn resume`) |

Every answer's message is one JSON object whose `auth` is a token signed with the run's key over the
rest (pbn_interfaces_py.authority, kind `verdict`; null without a key): anyone could serve these
names, so `pbn resume` (and `pbn halt|status` when the key is on their machine) take only signed
answers as the supervisor's (pbn_safety.answers).

Every stamped message of one control step carries the stamp of the tip pose it was computed
from, so a node can pair its inputs by stamp (see `StampSync`).

QoS (`pbn_ros.msgs.qos`): reliable; latched topics transient-local, the others volatile. Every
publisher, and every reader that is a sink (the recorder, `pbn run`'s monitor), keeps all
(KEEP_ALL: lockstep loses nothing, a bag has every message). A node's subscription
(`pbn_ros.node.subscription`) of a controller input (`Topic.keep_last` > 0: /joint_states,
/pbn/tip_pose, /pbn/tip_state, /pbn/command_ref, /pbn/projected_offset_cmd) keeps only the last
`CONTROL_DEPTH` samples, so that a flood on one of them (a second publisher at 10 kHz) costs its
readers a bounded queue and cannot starve them: in lockstep at most two samples of a topic are in
flight (a step and its re-send), in real time 10 samples are 0.1 s at 100 Hz, 0.25 s at 40 Hz,
older than anything the controllers should still act on.
/tf and /tf_static keep the last `TF_DEPTH` on every side (`bounded`): viewers (RViz, Foxglove)
read them, and a frozen viewer must never block the writer, which publishes in the control step.
"""

from __future__ import annotations

from dataclasses import dataclass

WORLD_FRAME = "world"
CONTROL_DEPTH = 10  # the history depth of the controllers' input subscriptions (QoS above)
TARGET_FRAME = "virtual_target"


@dataclass(frozen=True)
class Topic:
    name: str
    type: str  # "pkg/msg/Type"
    latched: bool = False
    keep_last: int = 0  # > 0: a node's subscription keeps the last this many samples (QoS above); 0: all
    bounded: int = 0  # > 0: every writer and reader keeps the last this many (a stopped reader never blocks a writer)


CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock")
JOINT_STATES = Topic("/joint_states", "sensor_msgs/msg/JointState", keep_last=CONTROL_DEPTH)
TIP_POSE_TRUE = Topic("/pbn/tip_pose_true", "geometry_msgs/msg/PoseStamped")
REALISED_COMMAND = Topic("/pbn/realised_command", "geometry_msgs/msg/TwistStamped")
TIP_POSE = Topic("/pbn/tip_pose", "geometry_msgs/msg/PoseStamped", keep_last=CONTROL_DEPTH)
TIP_STATE = Topic("/pbn/tip_state", "nav_msgs/msg/Odometry", keep_last=CONTROL_DEPTH)  # the estimator's, robot_localization style
COMMAND_REF = Topic("/pbn/command_ref", "geometry_msgs/msg/TwistStamped", keep_last=CONTROL_DEPTH)
VIRTUAL_TARGET = Topic("/pbn/virtual_target", "geometry_msgs/msg/PoseStamped")
TRACKING_ERROR = Topic("/pbn/tracking_error", "geometry_msgs/msg/PoseStamped")
REFERENCE_PATH = Topic("/pbn/reference_path", "nav_msgs/msg/Path", latched=True)
OFFSET_CMD = Topic("/pbn/projected_offset_cmd", "geometry_msgs/msg/Vector3Stamped", keep_last=CONTROL_DEPTH)
SEGMENT_COMMANDS = Topic("/segment_controller/commands", "std_msgs/msg/Float64MultiArray")
SEGMENT_TARGETS = Topic("/pbn/segment_targets", "sensor_msgs/msg/JointState")
PATH_MARKERS = Topic("/pbn/markers/path", "visualization_msgs/msg/MarkerArray", latched=True)
NEEDLE_MARKERS = Topic("/pbn/markers/needle", "visualization_msgs/msg/MarkerArray")
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
START = Topic("/pbn/start", "std_msgs/msg/Empty", latched=True)
ROSOUT = Topic("/rosout", "rcl_interfaces/msg/Log", latched=True)  # every node's log (rclpy's own publisher)
HALT = Topic("/pbn/halt", "std_msgs/msg/Bool", latched=True)  # true: stop inserting, hold the segments
RESUME = Topic("/pbn/resume", "std_msgs/msg/String")  # a user's signed request to leave a halt
AUTHORITY = Topic("/pbn/authority", "std_msgs/msg/String", bounded=10)  # signed resume grants and pbn run's heartbeat
# (bounded: a frozen node's reader filled pbn run's keep-all writer, whose publish then blocked holding the GIL)
TF_DEPTH = 1000  # /tf, /tf_static history on every side: 5 s of both /tf writers at 100 Hz (a recorder's lag)
TF = Topic("/tf", "tf2_msgs/msg/TFMessage", bounded=TF_DEPTH)  # world -> tip, world -> virtual_target
TF_STATIC = Topic("/tf_static", "tf2_msgs/msg/TFMessage", latched=True, bounded=TF_DEPTH)  # world -> tracker

ALL = (CLOCK, JOINT_STATES, TIP_POSE_TRUE, REALISED_COMMAND, TIP_POSE, TIP_STATE, COMMAND_REF, VIRTUAL_TARGET,
       TRACKING_ERROR, REFERENCE_PATH, OFFSET_CMD, SEGMENT_COMMANDS, SEGMENT_TARGETS, DIAGNOSTICS, PATH_MARKERS, NEEDLE_MARKERS, START,
       HALT, RESUME, AUTHORITY, TF, TF_STATIC)
PARAMETER_EVENTS = Topic("/parameter_events", "rcl_interfaces/msg/ParameterEvent")  # rclpy's own publisher
RECORDED_EXTRA = (ROSOUT, PARAMETER_EVENTS)
RECORDED = ALL + RECORDED_EXTRA  # what `pbn run --record` records

# the graph's roles, in start order, and the node name each role's pbn node has (its /diagnostics status name)
ROLES = ("sim", "tracker", "estimator", "hlc", "llc", "allocator", "safety")
NODE_NAMES = {"sim": "needle_sim", "tracker": "em_tracker", "estimator": "estimator", "hlc": "hlc", "llc": "llc",
              "allocator": "allocator", "safety": "safety"}
TIP_FRAME = "tip"  # the child frame of /pbn/tip_state (the needle tip {N})
TRACKER_FRAME = "tracker"  # the EM tracker's field generator frame; world -> tracker is the registration (/tf_static)


@dataclass(frozen=True)
class Service:
    name: str
    type: str  # "pkg/srv/Type"


HALT_SRV = Service("/pbn/safety/halt", "std_srvs/srv/Trigger")
STATUS_SRV = Service("/pbn/safety/status", "std_srvs/srv/Trigger")
RESUME_SRV = Service("/pbn/safety/resume", "std_srvs/srv/Trigger")
SERVICES = (HALT_SRV, STATUS_SRV, RESUME_SRV)
