"""The orchestrator's own node: waits for the graph, starts the insertion, records what happened.

It subscribes to the ground truth and the controllers' outputs, keeps one row per control step
(paired by stamp), and turns them into the same log columns as the in-process loop so that
`compute_metrics` and `write_figures` work on both.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_interfaces_py.needle import project
from pbn_ros.node import publisher, subscription
from pbn_interfaces_py.rotations import euler_zyx

# (topic, minimum publishers, minimum subscribers besides this monitor) for a connected graph
EXPECTED = ((tp.JOINT_STATES, 1, 2), (tp.TIP_POSE_TRUE, 1, 1), (tp.TIP_POSE, 1, 2), (tp.COMMAND_REF, 1, 1),
            (tp.OFFSET_CMD, 1, 1), (tp.SEGMENT_TARGETS, 1, 1), (tp.START, 0, 1))


RECORDER_NODE = "pbn_recorder"


def make_monitor(cfg, recording: bool = False, statuses: tuple[str, ...] = ()):
    """The orchestrator's node. `statuses`: the pbn nodes whose diagnostics must have reported
    every publisher matched (DDS endpoint matching, writer side) before the graph counts as
    connected; a graph-level view of the endpoints comes earlier, and a writer publishing before
    it has matched a reader drops the sample for that reader.

    The step topics are taken raw (pbn_ros.take.RawTaker, on a second node that no
    executor spins) whenever the orchestrator calls `collect()`, about 50 times a second, and are
    decoded only at the end: the monitor then costs the two cores the lockstep chain runs on a
    fraction of what an executor callback per message did.

    When `recording`, the bag is the record of the run (pbn run computes the metrics from it, as
    `pbn report` does), so the monitor only follows /pbn/tracking_error for the progress bar and
    the stall check: four fewer readers per control step for the publishers to serve."""
    import rclpy
    import rclpy.node

    from pbn_ros.take import RawTaker
    from pbn_record.recorder import cdr_time_ns

    follow = ((tp.TRACKING_ERROR, "err"),) if recording else (
        (tp.TIP_POSE_TRUE, "true"), (tp.TRACKING_ERROR, "err"), (tp.COMMAND_REF, "ref"),
        (tp.REALISED_COMMAND, "real"), (tp.JOINT_STATES, "joints"))
    key_of = {t.name: k for t, k in follow}
    clock_key = "err" if recording else "true"

    class Monitor(rclpy.node.Node):
        def __init__(self):
            super().__init__("pbn_run")
            self.cfg = cfg
            self.raw: dict[str, list[bytes]] = {k: [] for _, k in follow}
            self.last_t = -1.0
            self.pub_start = publisher(self, tp.START)
            self.diagnostics: dict[str, dict] = {}
            self.heard: dict[str, float] = {}  # status name -> time.monotonic() of its last report
            subscription(self, tp.DIAGNOSTICS, self.on_diag)
            self.pub_halt = publisher(self, tp.HALT)
            self.log_node = rclpy.create_node("pbn_run_log", context=self.context)
            self.taker = RawTaker(self.log_node)
            for topic, _ in follow:
                self.taker.add(topic.name, msgs.msg_class(topic), msgs.qos(topic))

        def collect(self) -> int:
            """Take every step message that has arrived (never blocks)."""
            return self.taker.take(0.0, self._on_raw)

        def _on_raw(self, topic: str, data: bytes, info: dict) -> None:
            key = key_of[topic]
            self.raw[key].append(data)
            if key == clock_key:
                t = cdr_time_ns(data)
                if t is not None and t * 1e-9 > self.last_t:
                    self.last_t = t * 1e-9

        @property
        def last_err(self) -> float:
            """|r| (mm) of the newest tracking error."""
            if not self.raw["err"]:
                return float("nan")
            from rclpy.serialization import deserialize_message

            p = deserialize_message(self.raw["err"][-1], msgs.msg_class(tp.TRACKING_ERROR)).pose.position
            return 1000.0 * math.sqrt(p.x ** 2 + p.y ** 2 + p.z ** 2)

        def received(self) -> dict[str, int]:
            return {k: len(v) for k, v in self.raw.items()}

        @property
        def rows(self) -> dict[int, dict]:
            """{stamp ns: {key: message}} of everything taken (decoded now)."""
            from rclpy.serialization import deserialize_message

            rows: dict[int, dict] = {}
            for topic, key in follow:
                cls = msgs.msg_class(topic)
                for data in self.raw[key]:
                    msg = deserialize_message(data, cls)
                    rows.setdefault(msgs.stamp_to_ns(msg.header.stamp), {})[key] = msg
            return rows

        def destroy_node(self) -> None:
            self.log_node.destroy_node()
            super().destroy_node()

        def on_diag(self, msg) -> None:
            import time

            for st in msg.status:
                self.heard[st.name] = time.monotonic()
                self.diagnostics[st.name] = {"level": int.from_bytes(st.level, "little") if isinstance(st.level, bytes)
                                             else int(st.level), "message": st.message,
                                             **{kv.key: _num(kv.value) for kv in st.values}}

        def missing(self) -> list[str]:
            """What the graph still lacks (empty when connected)."""
            out = []
            for name in statuses:
                d = self.diagnostics.get(name)
                if d is None:
                    out.append(f"diagnostics of {name}")
                    continue
                for k, v in d.items():
                    if k.startswith(msgs.MATCHED) and isinstance(v, int):
                        need = self.count_subscribers(k[len(msgs.MATCHED):])
                        if v < need:
                            out.append(f"{k[len(msgs.MATCHED):]}: {name} has matched {v} of {need} subscribers")
            if recording:
                for topic in tp.RECORDED:
                    if not any(i.node_name == RECORDER_NODE for i in self.get_subscriptions_info_by_topic(topic.name)):
                        out.append(f"{topic.name} (recorder not subscribed)")
            for topic, pubs, subs in EXPECTED:
                np_, ns_ = self.count_publishers(topic.name), self.count_subscribers(topic.name)
                own_subs = sum(s.topic_name == topic.name for s in [*self.subscriptions, *self.log_node.subscriptions])
                own_pubs = sum(p.topic_name == topic.name for p in self.publishers)
                if np_ - own_pubs < pubs or ns_ - own_subs < subs:
                    out.append(f"{topic.name} ({np_} publishers, {ns_} subscribers)")
            return out

        def halt(self) -> None:
            """Command a safe stop: /pbn/halt = true (the driver stops inserting and holds)."""
            self.pub_halt.publish(msgs.msg_class(tp.HALT)(data=True))

        def start(self) -> None:
            self.pub_start.publish(msgs.msg_class(tp.START)())

        def log(self) -> dict[str, np.ndarray]:
            return rows_to_log(self.cfg, self.rows)

    return Monitor()


def _num(v: str):
    try:
        return int(v)
    except ValueError:
        try:
            return float(v)
        except ValueError:
            return v


# row keys -> the topic whose message of that step they hold ("meas" only from bags: the measured
# pose, used for the tip path when there is no ground truth)
ROW_TOPICS = {"true": tp.TIP_POSE_TRUE, "err": tp.TRACKING_ERROR, "ref": tp.COMMAND_REF,
              "real": tp.REALISED_COMMAND, "joints": tp.JOINT_STATES, "meas": tp.TIP_POSE}
LIVE_KEYS = ("true", "err", "ref", "real", "joints")  # what the live monitor pairs
LOG_COLUMNS = ("t", "x", "y", "z", "phi", "theta", "psi", "s", "vy_ref", "vz_ref", "vy", "vz", "vy_est", "vz_est",
               "fy", "fz", "dy", "dz", "S1", "S2", "S3", "S4", "hlc_sat", "alloc_limited", "pos_err", "ang_err")
_NAN = float("nan")


def rows_to_log(cfg, rows: dict[int, dict], require: tuple[str, ...] | frozenset[str] = LIVE_KEYS,
                disturbance: bool = True) -> dict[str, np.ndarray]:
    """Log columns (as pbn.loop.COLUMNS, plus pos_err/ang_err) from messages paired by stamp.

    rows: {stamp ns: {key: message}} with the keys of ROW_TOPICS. A row is made for every stamp
    that has all the `require` keys (default: the five the live monitor pairs, i.e. only complete
    steps); any other key a row lacks becomes NaN in its columns. The tip path is the ground truth
    ("true") if the row has it, else the measured pose ("meas"). `disturbance`: fill f_y, f_z
    (dimensionless) from cfg.disturbance(t) (a simulation's model); False -> NaN (e.g. a rig).
    Units: t s, x/y/z mm, angles rad, commands rad/s, S mm, pos_err mm, ang_err rad.
    """
    need = set(require)
    stamps = sorted(s for s, d in rows.items() if d and need <= d.keys())
    out: dict[str, list] = {k: [] for k in LOG_COLUMNS}
    joint_stamps = sorted(s for s, d in rows.items() if "joints" in d)
    next_joints = {a: rows[b]["joints"] for a, b in itertools.pairwise(joint_stamps)}
    for ns in stamps:
        vals = _row(cfg, ns, rows[ns], next_joints, disturbance)
        for k in LOG_COLUMNS:
            out[k].append(vals[k])
    return {k: np.array(v, dtype=float) for k, v in out.items()}


def _row(cfg, ns: int, d: dict, next_joints: dict, disturbance: bool) -> dict[str, float]:
    """One log row (see rows_to_log) from the messages of one step; absent inputs -> NaN."""
    nd = cfg.needle
    t = ns * 1e-9
    vals = dict.fromkeys(LOG_COLUMNS, _NAN)
    vals["t"] = t
    pose = d.get("true", d.get("meas"))
    if pose is not None:
        p, R = msgs.read_pose(pose)
        vals.update(x=p[0], y=p[1], z=p[2])
        vals["phi"], vals["theta"], vals["psi"] = euler_zyx(R)
    if "err" in d:
        r, Re = msgs.read_pose(d["err"])
        vals.update(pos_err=math.sqrt(sum(v * v for v in r)), ang_err=math.acos(max(-1.0, min(1.0, Re[0]))))
    if "ref" in d:
        vy_ref, vz_ref = msgs.read_command(d["ref"])
        vals.update(vy_ref=vy_ref, vz_ref=vz_ref,
                    hlc_sat=float(math.hypot(vy_ref, vz_ref) >= nd.kmax * nd.v1 * (1 - 1e-9)))
    if "real" in d:
        vals["vy"], vals["vz"] = msgs.read_command(d["real"])
    if "joints" in d:
        # S realised for this step = the joint states of the next step (what the allocator sent)
        S = msgs.joint_positions_mm(next_joints.get(ns, d["joints"]))
        vals["dy"], vals["dz"] = project(S, nd.offset_ref)
        vals.update(S1=S[0], S2=S[1], S3=S[2], S4=S[3])
    if disturbance:
        vals["fy"], vals["fz"] = cfg.disturbance(t)
    return vals
