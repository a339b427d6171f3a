"""Node-graph figures: lockstep cost per control step beside a bare ping-pong, and real-time latency.

For each layout in VARIANTS (every role its own process; hlc+llc+allocator composed; also
sim+tracker composed):
1. Lockstep (`pbn run --clock sim`) on config/case1.yaml: wall time per control step, p50/p99/
   mean of the sim's own step-to-step times (`step_wall_*` on its /diagnostics).
2. Baseline, measured once in the same run: a ring of five relay processes passing the same
   message types (PoseStamped -> PoseStamped -> TwistStamped -> Vector3Stamped -> JointState ->
   back), one message in flight, the same QoS and executor: the transport cost of one lockstep
   step with no computation. The goal is lockstep <= 1.5 x ring (median against median; the
   mean is printed too).
3. Real time (`--clock wall`) at 200 Hz, on the normal scheduler and with
   graph.realtime_priority (SCHED_FIFO, when this user may): the control periods whose targets
   were late (goal: none), and the pose -> command latency p50/p99/max (goal: p99 <= 2 ms), from
   the tracker's pose publish to the allocator's targets publish (a PBN_TRACE_DIR trace), beside
   the sim's own round trip (its true pose out -> targets in, which adds the sim -> tracker hop).

    .venv/bin/python benchmarks/bench_graph.py [--duration 10] [--wall-duration 20] [--rt 20]
        [--only LABEL ...] [--out ...]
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
VARIANTS = (  # (label, graph.compose)
    ("separate", ()),  # every role its own process (the default)
    ("controllers composed", ("hlc+llc+allocator",)),
    ("world and controllers composed", ("sim+tracker", "hlc+llc+allocator")),
)


def _cls(t: str):
    import importlib

    pkg, _, name = t.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def relay(i: int) -> None:
    """One relay process of the ring: copy the stamp from its input to a new output message."""
    import rclpy

    from pbn_interfaces_py.topics import REALISED_COMMAND
    from pbn_ros.msgs import qos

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
    from pbn_ros.node import make_executor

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

    from pbn_interfaces_py.topics import REALISED_COMMAND
    from pbn_ros.msgs import qos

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


def pose_to_command(rows: list) -> dict:
    """Latency from the tracker starting to publish a pose to the allocator having published the
    targets that answer it (PBN_TRACE_DIR rows; each pose is answered once, before the next)."""
    poses = sorted(r[3] for r in rows if r[0] == "pub" and r[1] == "em_tracker" and r[2] == "/pbn/tip_pose")
    cmds = sorted(r[4] for r in rows if r[0] == "pub" and r[1] == "allocator" and r[2] == "/pbn/segment_targets")
    import bisect

    lat = []
    for i, t in enumerate(poses):
        j = bisect.bisect_left(cmds, t)
        nxt = poses[i + 1] if i + 1 < len(poses) else float("inf")
        if j < len(cmds) and cmds[j] < nxt:
            lat.append((cmds[j] - t) / 1e6)
    lat.sort()
    if not lat:
        return {"samples": 0, "p50_ms": float("nan"), "p99_ms": float("nan"), "max_ms": float("nan")}
    return {"samples": len(lat), "p50_ms": lat[len(lat) // 2], "p99_ms": lat[int(0.99 * (len(lat) - 1))],
            "max_ms": lat[-1]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--relay", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--duration", type=float, default=10.0, help="lockstep run [s of insertion]")
    ap.add_argument("--wall-duration", type=float, default=20.0, help="real-time run at 200 Hz [s]")
    ap.add_argument("--rt", type=int, default=20, help="SCHED_FIFO priority of the real-time runs")
    ap.add_argument("--only", nargs="*", help="variants to run (labels as printed), default all")
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/bench_graph.json"))
    args = ap.parse_args()
    if args.relay is not None:
        return relay(args.relay)

    from pbn.config import load_config
    from pbn.run import check_realtime, environment, run_graph
    from pbn_interfaces_py.errors import ConfigError

    base = load_config(ROOT / "config/case1.yaml")
    base = dataclasses.replace(base, sim=dataclasses.replace(base.sim, duration=args.duration))
    env = environment(base)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
    try:
        check_realtime(args.rt)
        rts = (0, args.rt)
    except ConfigError as exc:
        print(f"(no real-time runs: {exc})")
        rts = (0,)
    res: dict = {}
    rg = None
    for label, compose in VARIANTS:
        if args.only and label not in args.only:
            continue
        cfg = dataclasses.replace(base, graph=dataclasses.replace(base.graph, compose=compose))
        with tempfile.TemporaryDirectory() as d:
            lock = run_graph(cfg, out=Path(d), quiet=True, figures=False).metrics["graph"]
        sd = lock["diagnostics"].get("needle_sim", {})
        if rg is None:  # the baseline, measured between the first graph runs
            rg = ring(2000, env)
            res["ring_5_hops"] = rg
        # the sim's own step-to-step wall times (what the lockstep costs a step, without the
        # monitor's view of it)
        mean = sd.get("step_wall_mean_ms", float("nan"))
        r = res[label] = {"compose": list(compose), "lockstep": {
            "control_steps": lock["control_steps"], "real_time_factor": 1e3 * base.sim.control_period / mean,
            "mean_ms": mean, "p50_ms": sd.get("step_wall_p50_ms"), "p99_ms": sd.get("step_wall_p99_ms")}}
        r["lockstep_over_ring"] = {"p50": r["lockstep"]["p50_ms"] / rg["median_ms"],
                                   "mean": r["lockstep"]["mean_ms"] / rg["median_ms"]}
        for rt in rts:
            wcfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=args.wall_duration,
                                                                     tracker_rate=200.0),
                                       graph=dataclasses.replace(cfg.graph, realtime_priority=rt))
            with tempfile.TemporaryDirectory() as d:
                os.environ["PBN_TRACE_DIR"] = d
                try:
                    wall = run_graph(wcfg, out=Path(d) / "out", quiet=True, figures=False, clock="wall").metrics["graph"]
                finally:
                    del os.environ["PBN_TRACE_DIR"]
                rows = [row for f in Path(d).glob("*.json") for row in json.loads(f.read_text())]
            diag = wall["diagnostics"].get("needle_sim", {})
            r[f"wall_200hz_rt{rt}"] = {"control_periods": wall["control_steps"],
                **{k: diag.get(k) for k in ("steps", "latency_samples", "latency_p50_ms", "latency_p99_ms",
                                            "latency_max_ms", "late_periods")},
                "pose_to_command": pose_to_command(rows)}
    print(f"{'5-hop ring, same message types: median RTT ms':58s} {rg['median_ms']:9.3f}")
    print(f"{'5-hop ring: p99 RTT ms':58s} {rg['p99_ms']:9.3f}")
    for label, _ in VARIANTS:
        if label not in res:
            continue
        r = res[label]
        lk = r["lockstep"]
        print(f"\n{label} (graph.compose: {r['compose'] or '[]'})")
        print(f"  {'lockstep: ms per control step p50 / p99 / mean':56s} {lk['p50_ms']:6.3f} {lk['p99_ms']:6.3f} {lk['mean_ms']:6.3f}")
        print(f"  {'lockstep: real-time factor (100 Hz control)':56s} {lk['real_time_factor']:6.2f}")
        o = r["lockstep_over_ring"]
        print(f"  {'lockstep / ring median: p50 / mean':56s} {o['p50']:6.2f} {o['mean']:6.2f}   goal <= 1.5")
        for rt in rts:
            w = r.get(f"wall_200hz_rt{rt}")
            if not w:
                continue
            tag = f"SCHED_FIFO {rt}" if rt else "normal scheduler"
            pc = w["pose_to_command"]
            print(f"  wall clock 200 Hz, {tag}: {w['control_periods']} periods, {w.get('late_periods')} late   goal 0 late")
            print(f"    {'pose -> command (tracker pose to targets) p50/p99/max':54s} {pc['p50_ms']:6.3f} "
                  f"{pc['p99_ms']:6.3f} {pc['max_ms']:6.3f}   goal p99 <= 2")
            print(f"    {'sim pose -> sim receives targets    p50/p99/max':54s} {w['latency_p50_ms']:6.3f} "
                  f"{w['latency_p99_ms']:6.3f} {w['latency_max_ms']:6.3f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
