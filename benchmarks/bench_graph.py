"""Node-graph figures: lockstep cost per control step beside a bare ping-pong, and real-time latency.

1. Lockstep (`pbn run --clock sim`): wall time per control step of the five-node graph on
   config/case1.yaml, measured from the start of the insertion to the sim's last step.
2. Baseline in the same run: a ring of five relay processes passing the same message types
   (PoseStamped -> PoseStamped -> TwistStamped -> Vector3Stamped -> JointState -> back), one
   message in flight, the same QoS and executor: the transport cost of one lockstep step with no
   computation.
   The goal is lockstep <= 1.5 x ring.
3. Real time (`--clock wall`) at 200 Hz: pose -> segment-target latency p50/p99/max and the
   control periods whose targets were late, over the whole run (goal: p99 <= 2 ms, none late).

    .venv/bin/python benchmarks/bench_graph.py [--duration 10] [--wall-duration 20] [--out ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RING = [  # (in topic, in type, out topic, out type)
    ("/bench/a", "geometry_msgs/msg/PoseStamped", "/bench/b", "geometry_msgs/msg/PoseStamped"),
    ("/bench/b", "geometry_msgs/msg/PoseStamped", "/bench/c", "geometry_msgs/msg/TwistStamped"),
    ("/bench/c", "geometry_msgs/msg/TwistStamped", "/bench/d", "geometry_msgs/msg/Vector3Stamped"),
    ("/bench/d", "geometry_msgs/msg/Vector3Stamped", "/bench/e", "sensor_msgs/msg/JointState"),
]
RETURN = ("/bench/e", "sensor_msgs/msg/JointState")


def _cls(t: str):
    import importlib

    pkg, _, name = t.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def relay(i: int) -> None:
    """One relay process of the ring: copy the stamp from its input to a new output message."""
    import rclpy

    from pbn_interfaces_py.topics import REALISED_COMMAND, qos

    rclpy.init()
    node = rclpy.create_node(f"relay_{i}")
    tin, cin, tout, cout = RING[i]
    q = qos(REALISED_COMMAND)
    Out = _cls(cout)
    pub = node.create_publisher(Out, tout, q)

    def cb(msg):
        out = Out()
        out.header.stamp = msg.header.stamp
        pub.publish(out)

    node.create_subscription(_cls(cin), tin, cb, q)
    from pbn_interfaces_py.node import make_executor

    ex = make_executor()  # the same executor as the graph's nodes, spun the same way
    ex.add_node(node)
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except Exception:  # noqa: BLE001 - shutdown
        pass


def ring(n: int, env: dict) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from pbn_interfaces_py.topics import REALISED_COMMAND, qos

    procs = [subprocess.Popen([sys.executable, __file__, "--relay", str(i)], env=env) for i in range(len(RING))]
    try:
        rclpy.init()
        node = rclpy.create_node("ring_origin")
        q = qos(REALISED_COMMAND)
        pub = node.create_publisher(_cls(RING[0][1]), RING[0][0], q)
        got = []
        node.create_subscription(_cls(RETURN[1]), RETURN[0], lambda m: got.append(time.perf_counter()), q)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        deadline = time.monotonic() + 30
        while (node.count_subscribers(RING[0][0]) < 1 or node.count_publishers(RETURN[0]) < 1
               or any(node.count_subscribers(t[2]) < 1 for t in RING)) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(1.0)
        Msg = _cls(RING[0][1])
        rtts = []
        for k in range(n + 50):
            got.clear()
            m = Msg()
            m.header.stamp.nanosec = k
            t0 = time.perf_counter()
            pub.publish(m)
            end = time.monotonic() + 2.0
            while not got and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
            if got and k >= 50:
                rtts.append(got[0] - t0)
        node.destroy_node()
        rclpy.shutdown()
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
    rtts.sort()
    return {"round_trips": len(rtts), "median_ms": 1e3 * statistics.median(rtts),
            "p99_ms": 1e3 * rtts[int(0.99 * (len(rtts) - 1))]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--relay", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--duration", type=float, default=10.0, help="lockstep run [s of insertion]")
    ap.add_argument("--wall-duration", type=float, default=20.0, help="real-time run at 200 Hz [s]")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/bench_graph.json"))
    args = ap.parse_args()
    if args.relay is not None:
        return relay(args.relay)

    from pbn.config import load_config
    from pbn.run import environment, run_graph

    cfg = load_config(ROOT / "config/case1.yaml")
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=args.duration))
    env = environment(cfg)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    with tempfile.TemporaryDirectory() as d:
        lock = run_graph(cfg, out=Path(d), quiet=True, figures=False).metrics["graph"]
    per_step_ms = 1e3 * lock["insertion_wall_s"] / lock["control_steps"]
    rg = ring(2000, env)
    wcfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=args.wall_duration, tracker_rate=200.0))
    with tempfile.TemporaryDirectory() as d:
        wall = run_graph(wcfg, out=Path(d), quiet=True, figures=False, clock="wall").metrics["graph"]
    diag = wall["diagnostics"].get("needle_sim", {})
    res = {
        "lockstep": {"control_steps": lock["control_steps"], "ms_per_step": per_step_ms,
                     "real_time_factor": (args.duration / lock["insertion_wall_s"])},
        "ring_5_hops": rg,
        "lockstep_over_ring": per_step_ms / rg["median_ms"],
        "wall_200hz": {k: diag.get(k) for k in ("steps", "latency_samples", "latency_p50_ms", "latency_p99_ms",
                                                 "latency_max_ms", "late_periods")},
    }
    print(f"{'figure':48s} {'value':>10s}  goal")
    print("-" * 72)
    print(f"{'lockstep graph: ms per control step':48s} {per_step_ms:10.3f}")
    print(f"{'lockstep graph: real-time factor (100 Hz ctrl)':48s} {res['lockstep']['real_time_factor']:10.2f}")
    print(f"{'5-hop ring, same message types: median RTT ms':48s} {rg['median_ms']:10.3f}")
    print(f"{'5-hop ring: p99 RTT ms':48s} {rg['p99_ms']:10.3f}")
    print(f"{'lockstep / ring':48s} {res['lockstep_over_ring']:10.2f}  <= 1.5")
    for k, goal in (("latency_p50_ms", ""), ("latency_p99_ms", "<= 2"), ("latency_max_ms", ""),
                    ("late_periods", "0")):
        v = diag.get(k)
        print(f"{'wall clock 200 Hz: ' + k:48s} {v if v is not None else float('nan'):10.3f}  {goal}")
    print(f"{'wall clock 200 Hz: control periods':48s} {int(wall['control_steps']):10d}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
