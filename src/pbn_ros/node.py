"""What every pbn node shares: publisher/subscriber creation from the topic contract, and main().

Nodes are thin adapters: parameters in (`ros_params.declare_config`), topics in/out, the math in
a core. `run_node(cls)` spins one node until it sets `done` or the process gets SIGINT/SIGTERM,
and exits 2 on a configuration error (the message names the key) or 1 on any other failure;
`run_nodes` does the same for several nodes sharing one process (`container.py`).
"""

from __future__ import annotations

import os
import signal
import sys
import time
import traceback

from pbn_interfaces_py.errors import ConfigError, PbnError
from pbn_interfaces_py.namespace import endpoint_name
from pbn_interfaces_py.topics import Topic

from .msgs import msg_class, qos

# messages published per topic by this process; written at exit to $PBN_PUBLISH_COUNTS_DIR/<node>.json
# (<node1>+<node2>.json for a composed process) when that is set (the recording tests compare
# them with the bag)
PUBLISHED: dict[str, int] = {}

# with $PBN_TRACE_DIR set, every publish and subscription callback of pbn's nodes is timed
# (time.perf_counter_ns, CLOCK_MONOTONIC: comparable across processes) and written at exit to
# $PBN_TRACE_DIR/<node>.json as [kind, node, topic, start_ns, end_ns] rows (benchmarks/trace_step.py)
TRACE: list | None = [] if os.environ.get("PBN_TRACE_DIR") else None


class _Publisher:
    """A publisher that goes quiet once the context is shut down (SIGINT races a callback)."""

    def __init__(self, node, topic: Topic):
        self._pub = node.create_publisher(msg_class(topic), endpoint_name(topic.name), qos(topic))
        self._context = node.context
        self._name = topic.name
        self._node = node.get_name()
        PUBLISHED.setdefault(topic.name, 0)

    def publish(self, msg) -> None:
        t0 = time.perf_counter_ns() if TRACE is not None else 0
        try:
            self._pub.publish(msg)
        except Exception:
            if self._context.ok():
                raise
            return
        PUBLISHED[self._name] += 1
        if TRACE is not None:
            TRACE.append(("pub", self._node, self._name, t0, time.perf_counter_ns()))

    @property
    def topic_name(self) -> str:
        return self._pub.topic_name

    def wait_for_all_acked(self, timeout) -> bool:
        """rclpy's: True once every reliable reader acknowledged what was published (`timeout`: a Duration)."""
        return self._pub.wait_for_all_acked(timeout)

    def get_subscription_count(self) -> int:
        """Matched subscribers; 0 once the context is shut down (a timer racing the stop)."""
        try:
            return self._pub.get_subscription_count()
        except Exception:
            if self._context.ok():
                raise
            return 0

    def wanted(self) -> bool:
        """Whether anyone subscribes: a publish costs ~35 us even with no reader (plus ~33 us per
        matched reader, benchmarks in docs/design.md), so optional outputs are built only if wanted."""
        return self.get_subscription_count() > 0


def publisher(node, topic: Topic) -> _Publisher:
    """A publisher of a contract topic, under the node's namespace (the name made relative,
    pbn_interfaces_py.namespace: /pbn/tip_pose is /rig_a/pbn/tip_pose in a node of /rig_a, itself
    with none); the node's diagnostics then report how many subscribers DDS has matched to it
    (`matched <contract name>`), which `pbn run` waits for before it starts."""
    p = _Publisher(node, topic)
    node.__dict__.setdefault("_pbn_publishers", []).append(p)
    return p


def subscription(node, topic: Topic, callback):
    """A subscription of a contract topic, under the node's namespace like `publisher`."""
    if TRACE is not None:
        callback = _traced(callback, node.get_name(), topic.name)
    return node.create_subscription(msg_class(topic), endpoint_name(topic.name), callback,
                                    qos(topic, subscription=True))


def make_executor():
    """The executor of every pbn node: rclpy's EventsExecutor (experimental in Jazzy, several times
    cheaper per callback) unless PBN_EXECUTOR=single asks for the SingleThreadedExecutor. pbn's
    nodes use no sim-time timers (their timers run on the wall clock), so the EventsExecutor's
    sim-time limitations do not apply; docs/design.md has the measurements."""
    if os.environ.get("PBN_EXECUTOR", "events") == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()


def _traced(callback, node: str, topic: str):
    def traced(msg):
        t0 = time.perf_counter_ns()
        callback(msg)
        TRACE.append(("sub", node, topic, t0, time.perf_counter_ns()))

    return traced


def _ignore(signum, frame) -> None:
    pass


def run_node(node_cls, args=None) -> None:
    """main() of a node process: spin `node_cls()` (see run_nodes)."""
    run_nodes([node_cls], args)


def run_nodes(factories, args=None) -> None:
    """Spin the nodes made by `factories` (callables returning an rclpy Node) on one executor
    until one of them sets `done` or the process gets SIGINT/SIGTERM, then exit with the highest
    `exit_code` of the nodes: 2 on a configuration error (the message names the key), 1 on any
    other failure. Several factories make a composed process (`pbn_ros.container`):
    its nodes' messages to each other take Fast DDS's intra-process path."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    # SIGINT/SIGTERM only end the spin (rclpy's handlers shut the context down); our Python-level
    # handler, which rclpy chains to, never raises, so a second signal during the teardown is harmless
    signal.signal(signal.SIGINT, _ignore)
    signal.signal(signal.SIGTERM, _ignore)
    rclpy.init(args=args)
    nodes: list = []
    code = 0
    try:
        for make in factories:
            nodes.append(make())
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        profiler = _profiler()
        try:
            while rclpy.ok() and not any(getattr(n, "done", False) for n in nodes):
                executor.spin_once(timeout_sec=0.1)
        finally:
            if profiler is not None:
                profiler.disable()
                profiler.dump_stats(os.path.join(os.environ["PBN_PROFILE_DIR"], f"{_process_name(nodes)}.prof"))
        code = max(getattr(n, "exit_code", 0) for n in nodes)
        if rclpy.ok():  # finished by itself: the last messages delivered before the writers go
            _linger(nodes, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except ConfigError as exc:
        print(f"config error: {exc}", file=sys.stderr, flush=True)
        code = 2
    except PbnError as exc:  # e.g. a DriverError: the message says what to check
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        code = 1
    except Exception:  # noqa: BLE001 - the orchestrator shows it, named by the node
        if rclpy.ok():
            traceback.print_exc()
            code = 1
        # else: a callback raced the shutdown (publishing on a context SIGINT just invalidated)
    finally:
        if nodes:
            _write_counts(_process_name(nodes))
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    sys.exit(code)


LINGER_MIN_S = 0.5   # a node that finished by itself spins at least this long (late answers, a resend),
LINGER_MAX_S = 2.0   # and until the reliable readers acknowledged its per-step topics, at most this


def _linger(nodes, executor) -> None:
    """Stay until every reliable reader (the recorder, pbn run's monitor) has acknowledged the
    node's per-step messages (its `linger_for` publishers: the sim's and the driver's state): a
    writer destroyed with samples unacknowledged takes them with it, and a starved recorder that
    is a second behind would lose the run's end. Only those: a 1 Hz topic's last sample is
    acknowledged at Fast DDS's next heartbeat, up to 3 s later (ros2/rmw_fastrtps#844). A reader
    that never acknowledges (a frozen viewer) costs at most LINGER_MAX_S, said in the log."""
    import rclpy
    from rclpy.duration import Duration

    end = time.monotonic() + LINGER_MIN_S
    while rclpy.ok() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    deadline = time.monotonic() + LINGER_MAX_S - LINGER_MIN_S
    for node in nodes:
        for pub in getattr(node, "linger_for", ()):
            while rclpy.ok() and not pub.wait_for_all_acked(Duration(seconds=0.1)):
                if time.monotonic() > deadline:
                    node.get_logger().warning(
                        f"{pub.topic_name}: not every reader acknowledged the last messages within "
                        f"{LINGER_MAX_S:g} s of the end (a starved or frozen subscriber); exiting anyway")
                    return
                executor.spin_once(timeout_sec=0)


def _process_name(nodes) -> str:
    """`llc`, or `hlc+llc+allocator` for a composed process (the files it writes are named so)."""
    return "+".join(n.get_name() for n in nodes)


def _profiler():
    """cProfile of the spin loop when $PBN_PROFILE_DIR is set (written there as <node>.prof)."""
    if not os.environ.get("PBN_PROFILE_DIR"):
        return None
    import cProfile

    p = cProfile.Profile()
    p.enable()
    return p


def _write_counts(node_name: str) -> None:
    import json

    d = os.environ.get("PBN_PUBLISH_COUNTS_DIR")
    if d:
        with open(os.path.join(d, f"{node_name}.json"), "w") as f:
            json.dump(PUBLISHED, f)
    if TRACE:
        with open(os.path.join(os.environ["PBN_TRACE_DIR"], f"{node_name}.json"), "w") as f:
            json.dump(TRACE, f)
