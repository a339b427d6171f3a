"""The two-PC recipe (README "Across machines") for real: two network namespaces joined by a veth
pair stand for the controller PC ("a", 10.77.0.1) and the rig PC ("b", 10.77.0.2); see
tests/netns_helpers.py.

- Discovery across the link: SUBNET multicast, and LOCALHOST with ROS_STATIC_PEERS; LOCALHOST
  alone does not cross (each namespace has its own loopback); nothing crosses a cut link.
- The rig rehearsal (slow): on the rig side the example serial driver under the driver node
  against the fake rig on a pty, the OpenIGTLink tracker source reading a pyigtl server fed by
  the needle plant with the Aurora-like tracker model (tests/rig_world.py), and a recorder; on
  the controller side `pbn run` with graph.external: [sim, tracker] (estimator, HLC, LLC,
  allocator, safety). The insertion converges; then the cable is pulled and the rig stops
  inserting by itself (the driver node's command_timeout), read from what the device did.
- The link cut with the simulated driver (SimDriver) as the rig, read from the rig's bag.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from graph_helpers import ROOT, free_port, next_domain
from netns_helpers import PYTHON, NetnsPair, netns_pair, ros_env  # noqa: F401 - netns_pair: the fixture

pytestmark = pytest.mark.graph

TALK = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
n = rclpy.create_node("two_pc_" + sys.argv[1])
got = []
if sys.argv[1] == "talk":
    pub = n.create_publisher(String, "/two_pc", 10)
else:
    n.create_subscription(String, "/two_pc", lambda m: got.append(m.data), 10)
end = time.monotonic() + float(sys.argv[2])
i, matched = 0, None
while time.monotonic() < end and len(got) < 5:
    if sys.argv[1] == "talk":
        pub.publish(String(data=f"m{i}")); i += 1
        if matched is None and pub.get_subscription_count():
            matched = time.monotonic()
        if matched is not None and time.monotonic() > matched + 3.0:
            break  # (the listener has had 30 messages' time)
    rclpy.spin_once(n, timeout_sec=0.1)
print(len(got), flush=True)
"""


def talk_listen(pair: NetnsPair, env_a: dict, env_b: dict, seconds: float = 8.0) -> int:
    """Messages a listener in b got from a talker in a (it stops at 5)."""
    lis = pair.popen("b", [PYTHON, "-c", TALK, "listen", seconds], env=env_b, stdout=subprocess.PIPE, text=True)
    tlk = pair.popen("a", [PYTHON, "-c", TALK, "talk", seconds], env=env_a, stdout=subprocess.DEVNULL)
    out, _ = lis.communicate(timeout=seconds + 60)
    tlk.wait(seconds + 60)
    return int(out.strip() or 0)


@pytest.mark.parametrize("mode", ["subnet", "static_peers", "localhost"])
def test_discovery_across_the_link(netns_pair, mode):
    d = next_domain()
    if mode == "subnet":
        ea, eb = ros_env("SUBNET", d), ros_env("SUBNET", d)
    elif mode == "static_peers":
        ea, eb = (ros_env("LOCALHOST", d, peers=netns_pair.addr["b"]),
                  ros_env("LOCALHOST", d, peers=netns_pair.addr["a"]))
    else:
        ea, eb = ros_env("LOCALHOST", d), ros_env("LOCALHOST", d)
    got = talk_listen(netns_pair, ea, eb, 6.0 if mode == "localhost" else 20.0)
    if mode == "localhost":
        assert got == 0, "localhost discovery must not reach the other host"
        return
    assert got == 5
    netns_pair.cut()
    assert talk_listen(netns_pair, ea, eb, 6.0) == 0, "a cut link carries nothing (no shared-memory path)"
