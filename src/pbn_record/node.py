"""The recorder node: subscribes raw to topics and writes the exact CDR bytes to an MCAP bag.

Parameters (ROS params YAML or `pbn record` flags), `recorder.*` (pbn_record.params):
  output (string, required): the .mcap file;
  topics (string[]): `name:pkg/msg/Type` or `name` (type discovered); empty = every topic (`all`);
  clock_mode (sim | wall): log time = latest /clock (sim) or reception time (wall);
  flush_period (s, default 0.5): the chunk in progress is flushed at least this often;
  compression (zstd | lz4 | none); metadata_json (string): a JSON object stored as the bag's
  `pbn` metadata record (pbn run puts the resolved config, version and command line there).

QoS: the contract topics with the contract's profile; other topics adapt to their publishers as
rosbag2 does (reliable if all are, transient-local if all are), keep-all so nothing is dropped.
SIGINT/SIGTERM: stop taking new topics, drain what has arrived, write the index, exit 0.
Heartbeat: a /diagnostics status `pbn_recorder` every second (messages and topics so far), so
that pbn run sees a hung recorder like any hung node.

Namespace: a recorder started under one (`-r __ns:=/rig_a`, as pbn run starts it under
graph.namespace; `pbn record --namespace`) takes the topic names it is given as the contract's
and records that graph's: `/pbn/tip_pose` is `/rig_a/pbn/tip_pose`, every topic (none given) is
every topic under /rig_a, and of the global topics (/rosout, /parameter_events) only what
/rig_a's nodes published (a log line's logger name, a parameter event's node name). The bag
keeps the names on the wire (what `ros2 bag` would record; `ros2 bag play` puts them back where
they were) and says its namespace in the `pbn` metadata (`namespace`); pbn_record.reader.open_bag
gives readers the contract's names.

No executor: the recorder waits on a wait set of its subscriptions and takes every ready sample
(bytes and sample info) itself, which costs a fraction of the SingleThreadedExecutor's
per-callback machinery (the EventsExecutor cannot deliver the sample info that publish time
needs); benchmarks/bench_record.py has the figures.
"""

from __future__ import annotations

import json
import time

import rclpy
import rclpy.node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.namespace import GLOBAL, contract_name, logger_prefix, wire_name
from pbn_ros import msgs
from pbn_ros.node import publisher
from pbn_ros.ros_params import declare_config
from pbn_ros.sink import run_sink
from pbn_ros.take import RawTaker

from .params import SECTION, TOPICS, RecorderParams
from .recorder import Recorder, RecorderConfig

DISCOVERY_PERIOD = 0.5  # s, for topics whose type is not given
HEARTBEAT_PERIOD = 1.0  # s between the recorder's /diagnostics (pbn run treats a silent recorder as hung)
STATUS = "pbn_recorder"  # its /diagnostics status name
BATCH_PERIOD = 0.005  # s between wake-ups once samples flow (keep-all queues hold them meanwhile)
CONTRACT = {t.name: t for t in tp.ALL + tp.RECORDED_EXTRA}


def qos_dict(q) -> dict:
    """rosbag2's YAML layout of an rclpy QoSProfile."""
    from .rosbag2 import qos_profile

    return qos_profile(q.history.name.lower(), q.depth, q.reliability.name.lower(), q.durability.name.lower(),
                       q.deadline.nanoseconds, q.lifespan.nanoseconds, q.liveliness.name.lower(),
                       q.liveliness_lease_duration.nanoseconds, q.avoid_ros_namespace_conventions)


def parse_topics(items) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for item in items:
        name, _, typ = str(item).partition(":")
        if not name.startswith("/"):
            raise ConfigError(TOPICS, item, "absolute topic names, optionally `:pkg/msg/Type`")
        out[name] = typ or None
    return out


def recorder_config(p: RecorderParams) -> tuple[RecorderConfig, dict[str, str]]:
    """The Recorder's config and the bag's `pbn` metadata (string values) from the parameters."""
    if not p.output:
        raise ConfigError(f"{SECTION}.output", p.output, "a path ending in .mcap")
    try:
        meta = json.loads(p.metadata_json or "{}")
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{SECTION}.metadata_json", "...", f"a JSON object ({exc})") from None
    if not isinstance(meta, dict):
        raise ConfigError(f"{SECTION}.metadata_json", "...", "a JSON object")
    cfg = RecorderConfig(p.output, clock_mode=p.clock_mode, flush_period=p.flush_period, compression=p.compression)
    return cfg, {k: v if isinstance(v, str) else json.dumps(v) for k, v in meta.items()}


class RecorderNode(rclpy.node.Node):
    """Subscribes raw (pbn_ros.take.RawTaker, no executor) and hands every sample to a Recorder."""

    def __init__(self):
        super().__init__("pbn_recorder")
        self.ns = "" if self.get_namespace() == "/" else self.get_namespace()
        self.cfg, meta = recorder_config(declare_config(self, SECTION, RecorderParams))
        if meta or self.ns:
            meta["namespace"] = self.ns
        self.rec = Recorder(self.cfg, meta)
        self.rec.clock_topic = wire_name(self.rec.clock_topic, self.ns)
        self.log_prefix = logger_prefix(self.ns)
        self.wanted = {wire_name(n, self.ns): typ for n, typ in
                       parse_topics([t for t in self.declare_parameter(TOPICS, [""]).value if t]).items()}
        self.record_all = not self.wanted
        self.taker = RawTaker(self)
        self.subs = self.taker.subs
        self.types: dict[str, str] = {}
        self.stopping = False
        self.discovering = self.record_all or any(v is None for v in self.wanted.values())
        self._next_discovery = self._next_beat = 0.0
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self._subscribe_known()
        self.get_logger().info(f"recording {'every topic' if self.record_all else len(self.wanted)} "
                               f"to {self.cfg.output} ({self.cfg.clock_mode} clock)")

    def _subscribe_known(self) -> None:
        for name, typ in self.wanted.items():
            if typ is None and contract_name(name, self.ns) in CONTRACT:
                typ = CONTRACT[contract_name(name, self.ns)].type
            if typ is not None:
                self._subscribe(name, typ)

    def housekeeping(self) -> None:
        """Flush on time; look for new topics when recording by discovery."""
        self.rec.tick(time.time_ns())
        if time.monotonic() >= self._next_beat:
            self._next_beat = time.monotonic() + HEARTBEAT_PERIOD
            msgs.publish_diagnostics(self.pub_diag, self, STATUS, 0, f"recording to {self.cfg.output}", {
                "messages": self.rec.bag.message_count, "topics": len(self.rec.bag.topics)})
        if self.discovering and not self.stopping and time.monotonic() >= self._next_discovery:
            self._next_discovery = time.monotonic() + DISCOVERY_PERIOD
            self._discover()

    def take_ready(self, timeout_s: float) -> int:
        """Wait up to timeout_s for samples, then take and record every sample that is there."""
        return self.taker.take(timeout_s, self._on)

    def _discover(self) -> None:
        for name, types in self.get_topic_names_and_types():
            if name in self.subs or not types or (not self.record_all and name not in self.wanted):
                continue
            if self.record_all and not self._ours(name):
                continue
            self._subscribe(name, types[0])

    def _ours(self, name: str) -> bool:
        """Whether a topic belongs to the recorder's graph: with a namespace, those under it and /rosout."""
        return not self.ns or name.startswith(self.ns + "/") or name in GLOBAL

    def _qos(self, name: str):
        contract = name if name in CONTRACT else contract_name(name, self.ns)
        if contract in CONTRACT:
            return msgs.qos(CONTRACT[contract])
        offers = [i.qos_profile for i in self.get_publishers_info_by_topic(name)]
        reliable = bool(offers) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
        latched = bool(offers) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
        return QoSProfile(history=HistoryPolicy.KEEP_ALL,
                          reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _subscribe(self, name: str, typ: str) -> None:
        cls = msgs.msg_class(tp.Topic(name, typ))
        self.types[name] = typ
        self.taker.add(name, cls, self._qos(name))

    def _register(self, name: str) -> None:
        infos = self.get_publishers_info_by_topic(name)
        th = next((str(i.topic_type_hash) for i in infos if str(i.topic_type_hash).startswith("RIHS")), None)
        self.rec.add_topic(name, self.types[name], [qos_dict(i.qos_profile) for i in infos], th)

    def _on(self, name: str, data: bytes, info: dict) -> None:
        if self.ns and name in GLOBAL and not self._own_global(name, data):
            return  # another graph's log line or parameter event (a global topic)
        if self.rec.bag.channel(name) is None:
            self._register(name)
        self.rec.on_message(name, data, info.get("received_timestamp") or time.time_ns(),
                            info.get("source_timestamp") or 0)

    def _own_global(self, name: str, data: bytes) -> bool:
        """Whether a message of a global topic comes from a node of the recorder's namespace: a
        /rosout line by its logger's name, a /parameter_events event by its node's."""
        from rclpy.serialization import deserialize_message

        msg = deserialize_message(data, msgs.msg_class(tp.Topic(name, self.types[name])))
        if name == tp.ROSOUT.name:
            return msg.name.startswith(self.log_prefix)
        return getattr(msg, "node", "").startswith(self.ns + "/")

    def close(self) -> None:
        for name in self.subs:  # topics subscribed but silent still appear, as in rosbag2
            if self.rec.bag.channel(name) is None:
                self._register(name)
        self.rec.close()
        self.get_logger().info(f"wrote {self.rec.bag.message_count} messages on {len(self.rec.bag.topics)} "
                               f"topics to {self.cfg.output}")


DRAIN_QUIET_S = 0.3  # the drain ends once no sample came for this long,
DRAIN_MAX_S = 5.0    # or after this long (pbn run's stop waits longer: processes.SINK_GRACE_S)


def _drain(node: RecorderNode) -> None:
    """Take what has already arrived (until DRAIN_QUIET_S pass without a sample, at most DRAIN_MAX_S)."""
    node.stopping = True
    end, quiet_since = time.monotonic() + DRAIN_MAX_S, time.monotonic()
    while time.monotonic() < end and time.monotonic() - quiet_since < DRAIN_QUIET_S:
        if node.take_ready(0.02):
            quiet_since = time.monotonic()


def _record(node: RecorderNode, stopped) -> None:
    """Record until stopped, then drain (the index is written by close())."""
    while not stopped():
        if node.take_ready(0.1):
            time.sleep(BATCH_PERIOD)  # let samples accumulate: one wake-up takes many
        node.housekeeping()
    _drain(node)


def main(args=None) -> None:
    run_sink(RecorderNode, _record, args)


if __name__ == "__main__":
    main()
