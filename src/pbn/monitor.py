"""The orchestrator's own node: waits for the graph, starts the insertion, records what happened.

It subscribes to the ground truth and the controllers' outputs, keeps one row per control step
(paired by stamp), and turns them into the same log columns as the in-process loop
(pbn.steplog) so that `compute_metrics` and `write_figures` work on both.

The step topics are taken raw (pbn_ros.take.RawTaker, on a second node that no executor spins)
whenever the orchestrator calls `collect()`, about 50 times a second, and are decoded only at
the end: the monitor then costs the two cores the lockstep chain runs on a fraction of what an
executor callback per message did.

When `recording`, the bag is the record of the run (pbn run computes the metrics from it, as
`pbn report` does), so the monitor only follows /pbn/tracking_error for the progress bar, the
stall check and the insertion's wall time: four fewer readers per control step for the
publishers to serve.

Under graph.namespace the monitor is a node of that namespace like the graph's (`pbn_run` in
/rig_a): its topics are the namespace's, and the graph it waits for is only the nodes there.
"""

from __future__ import annotations

import math
import time

import numpy as np
import rclpy
import rclpy.node
from rclpy.serialization import deserialize_message

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.authority import HEARTBEAT, Signer, Verifier
from pbn_interfaces_py.halt import ORCHESTRATOR
from pbn_interfaces_py.namespace import endpoint_name, wire_name
from pbn_record.recorder import cdr_time_ns
from pbn_ros import msgs
from pbn_ros.node import publisher, subscription
from pbn_ros.take import RawTaker

from .steplog import LIVE_KEYS, ROW_TOPICS, WALL_TIME_KEY, insertion_wall_time_s, number, rows_to_log

# (topic, minimum publishers, minimum subscribers besides this monitor) for a connected graph
EXPECTED = ((tp.JOINT_STATES, 1, 2), (tp.TIP_POSE_TRUE, 1, 1), (tp.TIP_POSE, 1, 2), (tp.COMMAND_REF, 1, 1),
            (tp.OFFSET_CMD, 1, 1), (tp.SEGMENT_TARGETS, 1, 1), (tp.START, 0, 1))
# with the estimator: it and the safety supervisor read the poses, the HLC and the LLC its states
EXPECTED_ESTIMATOR = (*EXPECTED, (tp.TIP_STATE, 1, 2))
SIM_NODE, SIM_TRACKER = "pbn_sim.node", "pbn_sim.tracker_node"


def expected_endpoints(cfg) -> tuple:
    """EXPECTED (or EXPECTED_ESTIMATOR) for this graph's roles: only the sim's tracker reads
    /pbn/tip_pose_true and only the needle sim reads /pbn/segment_targets, so with a real or an
    external tracker (or sim / a driver) nobody else is waited for there; an external actuator
    (a lab's rig) need not publish the true tip at all unless the sim's tracker runs here."""
    g = cfg.graph
    sim_here = "sim" not in g.external
    sim_tracker_here = "tracker" not in g.external and g.tracker.split()[0] == SIM_TRACKER
    out = []
    for topic, pubs, subs in (EXPECTED_ESTIMATOR if cfg.estimator.enabled else EXPECTED):
        if topic is tp.TIP_POSE_TRUE and not sim_tracker_here:
            pubs, subs = (1 if sim_here else 0), 0
        elif topic is tp.SEGMENT_TARGETS and not (sim_here and g.sim.split()[0] == SIM_NODE):
            subs = 0
        out.append((topic, pubs, subs))
    return tuple(out)

RECORDER_NODE = "pbn_recorder"


class Monitor(rclpy.node.Node):
    """The orchestrator's node. `statuses`: the pbn nodes whose diagnostics must have reported
    every publisher matched (DDS endpoint matching, writer side) before the graph counts as
    connected; a graph-level view of the endpoints comes earlier, and a writer publishing before
    it has matched a reader drops the sample for that reader."""

    def __init__(self, cfg, recording: bool = False, statuses: tuple[str, ...] = (), key: bytes | None = None):
        self.namespace = cfg.graph.namespace  # ('' for none: the contract's names as they are)
        super().__init__("pbn_run", namespace=self.namespace or None)
        # the run's key: signs our heartbeat (the actuator halts without it) and checks that a
        # node's /diagnostics status is its own and not a forgery under its name
        self.signer = Signer(key, ORCHESTRATOR) if key is not None else None
        self.verifier = Verifier(key) if key is not None else None
        self.forged: dict[str, int] = {}  # status name -> statuses under it not signed with the key
        self.pub_auth = publisher(self, tp.AUTHORITY)
        self.cfg, self.recording, self.statuses = cfg, recording, statuses
        self.follow = (WALL_TIME_KEY,) if recording else LIVE_KEYS
        self.key_of = {endpoint_name(ROW_TOPICS[k].name): k for k in self.follow}
        # the insertion's progress: the HLC's outputs (a pose's stamp) when recording or when the
        # actuator is another machine's (a rig publishes no true tip), else the sim's true tip
        self.clock_key = WALL_TIME_KEY if recording or "sim" in cfg.graph.external else "true"
        self.raw: dict[str, list[bytes]] = {k: [] for k in self.follow}
        self.published_ns: list[int] = []  # source timestamps of the WALL_TIME_KEY messages
        self.last_t = -1.0
        self.diagnostics: dict[str, dict] = {}
        self.heard: dict[str, float] = {}  # status name -> time.monotonic() of its last report
        self.pub_start = publisher(self, tp.START)
        self.pub_halt = publisher(self, tp.HALT)
        subscription(self, tp.DIAGNOSTICS, self.on_diag)
        self.log_node = rclpy.create_node("pbn_run_log", namespace=self.namespace or None, context=self.context)
        self.taker = RawTaker(self.log_node)
        for key in self.follow:
            self.taker.add(endpoint_name(ROW_TOPICS[key].name), msgs.msg_class(ROW_TOPICS[key]),
                           msgs.qos(ROW_TOPICS[key]))

    # ---------------------------------------------------------------- the step messages
    def collect(self) -> int:
        """Take every step message that has arrived (never blocks)."""
        return self.taker.take(0.0, self._on_raw)

    def _on_raw(self, topic: str, data: bytes, info: dict) -> None:
        key = self.key_of[topic]
        self.raw[key].append(data)
        if key == WALL_TIME_KEY and info.get("source_timestamp"):
            self.published_ns.append(info["source_timestamp"])
        if key == self.clock_key:
            t = cdr_time_ns(data)
            if t is not None and t * 1e-9 > self.last_t:
                self.last_t = t * 1e-9

    @property
    def last_err(self) -> float:
        """|r| (mm) of the newest tracking error."""
        if not self.raw["err"]:
            return float("nan")
        p = deserialize_message(self.raw["err"][-1], msgs.msg_class(tp.TRACKING_ERROR)).pose.position
        return 1000.0 * math.sqrt(p.x ** 2 + p.y ** 2 + p.z ** 2)

    @property
    def insertion_wall_time_s(self) -> float:
        """The insertion's wall time as this node saw it (pbn.steplog.insertion_wall_time_s)."""
        return insertion_wall_time_s(self.published_ns)

    def received(self) -> dict[str, int]:
        return {k: len(v) for k, v in self.raw.items()}

    @property
    def rows(self) -> dict[int, dict]:
        """{stamp ns: {key: message}} of everything taken (decoded now)."""
        rows: dict[int, dict] = {}
        for key in self.follow:
            cls = msgs.msg_class(ROW_TOPICS[key])
            for data in self.raw[key]:
                msg = deserialize_message(data, cls)
                rows.setdefault(msgs.stamp_to_ns(msg.header.stamp), {})[key] = msg
        return rows

    def log(self) -> dict[str, np.ndarray]:
        return rows_to_log(self.cfg, self.rows)

    # ---------------------------------------------------------------- the graph's health
    def heartbeat(self) -> None:
        """Publish our signed heartbeat (/pbn/authority): the actuator side halts when it is silent
        for safety.orchestrator_timeout. Called by HeartbeatThread every 50 ms."""
        if self.signer is not None:
            self.pub_auth.publish(msgs.msg_class(tp.AUTHORITY)(data=self.signer.sign(HEARTBEAT, time.time_ns())))


    def on_diag(self, msg) -> None:
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            if self.verifier is not None and self.verifier.verify(
                    values.pop(msgs.AUTH, ""), time.time_ns(), extra=st.name) is None:
                self.forged[st.name] = self.forged.get(st.name, 0) + 1
                continue  # not this run's node (or a replay): no heartbeat, no state from it
            self.heard[st.name] = time.monotonic()
            level = int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level)
            self.diagnostics[st.name] = {"level": level, "message": st.message,
                                         **{k: number(v) for k, v in values.items()}}

    def missing(self) -> list[str]:
        """What the graph still lacks (empty when connected)."""
        return self._unmatched() + self._recorder_missing() + self._endpoints_missing()

    def _unmatched(self) -> list[str]:
        """Nodes not heard from yet, and publishers that have not matched every subscriber."""
        out = []
        for name in self.statuses:
            d = self.diagnostics.get(name)
            if d is None:
                out.append(f"diagnostics of {name}" + (
                    " (its statuses are not signed with this run's key: a node started outside pbn run "
                    "needs the same key, PBN_HALT_KEY_FILE on both sides, README 'Across machines')"
                    if name in self.forged else ""))
                continue
            for k, v in d.items():
                if k.startswith(msgs.MATCHED) and isinstance(v, int):
                    topic = k[len(msgs.MATCHED):]
                    need = self.count_subscribers(endpoint_name(topic))  # (a contract name: ours in the namespace)
                    if v < need:
                        out.append(f"{topic}: {name} has matched {v} of {need} subscribers")
        return out

    def _recorder_missing(self) -> list[str]:
        if not self.recording:
            return []
        ns = self.namespace or "/"
        return [f"{t.name} (recorder not subscribed)" for t in tp.RECORDED
                if not any(i.node_name == RECORDER_NODE and i.node_namespace == ns
                           for i in self.get_subscriptions_info_by_topic(endpoint_name(t.name)))]

    def _endpoints_missing(self) -> list[str]:
        out = []
        for topic, pubs, subs in expected_endpoints(self.cfg):
            name, wire = endpoint_name(topic.name), wire_name(topic.name, self.namespace)
            np_, ns_ = self.count_publishers(name), self.count_subscribers(name)
            own_subs = sum(s.topic_name == wire for s in [*self.subscriptions, *self.log_node.subscriptions])
            own_pubs = sum(p.topic_name == wire for p in self.publishers)
            if np_ - own_pubs < pubs or ns_ - own_subs < subs:
                out.append(f"{topic.name} ({np_} publishers, {ns_} subscribers)")
        return out

    # ---------------------------------------------------------------- commands to the graph
    def halt(self) -> None:
        """Command a safe stop: /pbn/halt = true (the driver stops inserting and holds)."""
        self.pub_halt.publish(msgs.msg_class(tp.HALT)(data=True))

    def start(self) -> None:
        self.pub_start.publish(msgs.msg_class(tp.START)())

    def destroy_node(self) -> None:
        self.log_node.destroy_node()
        super().destroy_node()


class HeartbeatThread:
    """pbn run's heartbeat on a thread of its own, so that it keeps its 20 Hz while the main loop
    collects and checks; under SCHED_FIFO (graph.realtime_priority) at the chain's priority, since
    on the normal scheduler the real-time chain starved it into a false "orchestrator silent" halt.
    It beats only while the main loop is alive (`alive()` within the last 0.3 s): a hung pbn run
    must go silent."""

    PERIOD, STALE = 0.05, 0.3

    def __init__(self, mon: Monitor, rt_priority: int = 0):
        import threading

        self.mon, self.rt = mon, rt_priority
        self.last_alive = time.monotonic()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="pbn-heartbeat", daemon=True)
        self.thread.start()

    def alive(self) -> None:
        self.last_alive = time.monotonic()

    def _run(self) -> None:
        import os

        if self.rt:
            try:  # (this thread only: pid 0 is the calling thread)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt))
            except OSError:
                pass
        while not self.stop.wait(self.PERIOD):
            if time.monotonic() - self.last_alive < self.STALE:
                try:
                    self.mon.heartbeat()
                except Exception:  # noqa: BLE001 - the context went down with the run's end
                    return

    def close(self) -> None:
        self.stop.set()
        self.thread.join(1.0)
