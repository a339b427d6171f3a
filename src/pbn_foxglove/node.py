"""The bridge node (`python -m pbn_foxglove [--listen HOST:PORT]`): the graph's topics, raw, to
a Foxglove WebSocket server (pbn_foxglove.bridge); a thin rclpy adapter.

It takes raw CDR samples without an executor (pbn_ros.take.RawTaker, like the recorder) and
keeps its subscriptions in step with `Bridge.wanted()`: the latched topics always (reliable,
transient-local, so it holds their last message from the start), a stream only while a viewer
subscribes to it, and then best effort, last 10: a slow viewer or bridge can never hold back a
publisher of the control loop. It subscribes under the wire names (pbn_interfaces_py.namespace:
relative, so `-r __ns:=/rig_a` applies; /rosout global) and serves the contract names, so one
Foxglove layout fits every graph.

Exit: 0 on SIGINT/SIGTERM, 2 on a configuration error (a port in use: the message names it and
the fix), 1 on any other failure.
"""

from __future__ import annotations

import argparse
import sys
import time

import rclpy
import rclpy.node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.namespace import endpoint_name
from pbn_ros import msgs
from pbn_ros.sink import run_sink
from pbn_ros.take import RawTaker

from .bridge import Bridge
from .channels import channel_specs
from .endpoint import Endpoint, exposure_warning, parse_endpoint

NODE_NAME = "pbn_foxglove"
SYNC_PERIOD = 0.1  # s between checks of what the viewers subscribe to
STREAM_DEPTH = 10  # a stream's reader keeps the last this many samples (best effort)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STREAM_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)


class FoxgloveNode(rclpy.node.Node):
    def __init__(self, endpoint: Endpoint):
        super().__init__(NODE_NAME)
        self.contract = {t.name: t for t in tp.RECORDED}
        self.topic_of = {endpoint_name(t): t for t in self.contract}
        self.bridge = Bridge(channel_specs(tp.RECORDED), endpoint)
        self.taker = RawTaker(self)
        self._next_sync = 0.0
        self.sync()
        shown = Endpoint(endpoint.host, self.bridge.port)
        self.get_logger().info(f"Foxglove WebSocket server on {shown.url} ({len(self.contract)} topics): "
                               "Foxglove app, Open connection -> Foxglove WebSocket")
        if exposure_warning(endpoint):
            self.get_logger().warning(exposure_warning(endpoint))

    def sync(self) -> None:
        """Subscribe to what is wanted now, and drop the streams no viewer watches any more."""
        want = {endpoint_name(t) for t in self.bridge.wanted()}
        for name in want - self.taker.subs.keys():
            topic = self.contract[self.topic_of[name]]
            self.taker.add(name, msgs.msg_class(topic), LATCHED_QOS if self.bridge.specs[topic.name].latched
                           else STREAM_QOS)
        for name in self.taker.subs.keys() - want:
            self.destroy_subscription(self.taker.subs.pop(name))

    def spin_once(self, timeout_s: float) -> None:
        self.taker.take(timeout_s, self._on)
        if time.monotonic() >= self._next_sync:
            self._next_sync = time.monotonic() + SYNC_PERIOD
            self.sync()

    def _on(self, name: str, data: bytes, info: dict) -> None:
        self.bridge.forward(self.topic_of[name], data)

    def close(self) -> None:
        self.bridge.stop()


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m pbn_foxglove",
                                 description="serve the graph's topics to Foxglove (WebSocket, unauthenticated)")
    ap.add_argument("--listen", default="", metavar="HOST:PORT", help="where to listen (default localhost:8765)")
    return ap.parse_args(argv)


def _serve(node: FoxgloveNode, stopped) -> None:
    while not stopped():
        node.spin_once(SYNC_PERIOD)


def main(args=None) -> None:
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if args is None else args
    try:
        endpoint = parse_endpoint(parse_args(remove_ros_args(argv)[1:]).listen)
    except ConfigError as exc:  # named as this command's option
        print(f"config error: {ConfigError('--listen', exc.value, exc.allowed)}", file=sys.stderr, flush=True)
        sys.exit(2)
    run_sink(lambda: FoxgloveNode(endpoint), _serve, argv)


