"""Node-graph figures: lockstep cost per control step beside a bare ping-pong, and real time
beside its floor.

Default: for each layout in VARIANTS (every role its own process; estimator+hlc+llc+allocator
composed; also sim+tracker composed):
1. Lockstep (`pbn run --clock sim`) on config/case1.yaml: wall time per control step, p50/p99/
   mean of the sim's own step-to-step times (`step_wall_*` on its /diagnostics).
2. Baseline, measured once in the same run: a ring of five relay processes passing the same
   message types (PoseStamped -> PoseStamped -> TwistStamped -> Vector3Stamped -> JointState ->
   back), one message in flight, the same QoS and executor: the transport cost of one lockstep
   step with no computation. The goal is lockstep <= 1.5 x ring (median against median; the
   mean is printed too).
3. Real time (`--clock wall`) at 200 Hz, on the normal scheduler and with
   graph.realtime_priority (SCHED_FIFO, when this user may): the control periods whose targets
   were late, and the pose -> command latency p50/p99/max, from the tracker's pose publish to
   the allocator's targets publish (a PBN_TRACE_DIR trace), beside the sim's own round trip.

`--realtime` (issue 18; writes docs/realtime.md with `--docs`): for each layout in RT_LAYOUTS,
each rate of `--rates` (100 Hz, the tuned configs; 40 Hz, an Aurora's) and each scheduler, for
`--rt-duration` s (120):
- the floor: the wall-clock chain's six hops (sim -> tracker -> estimator -> hlc -> llc ->
  allocator -> sim, the same message types and QoS, pbn's executor) with no computation,
  driven by a timer at the same rate, in the same processes as the layout puts the roles
  (`floor_process`); late periods and round trip counted as the sim counts them;
- then the graph itself: Case 1 through `pbn run --clock wall`, the late periods and the
  state -> targets round trip from the sim's /diagnostics, the final error, and any halt.
Goals: at 100 Hz <= 1 % late and round trip p99 <= 10 ms; at 40 Hz no late period and no halt.

    .venv/bin/python benchmarks/bench_graph.py [--duration 10] [--wall-duration 20] [--rt 20]
        [--only LABEL ...] [--out ...]
    .venv/bin/python benchmarks/bench_graph.py --realtime [--rates 100 40] [--rt-duration 120]
        [--sched normal|fifo|both] [--only LABEL ...] [--docs [docs/realtime.md]]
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
    ("controllers composed", ("estimator+hlc+llc+allocator",)),
    ("world and controllers composed", ("sim+tracker", "estimator+hlc+llc+allocator")),
)


def _stop(procs) -> None:
    """SIGTERM each process still running, then SIGKILL what has not exited 5 s later."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(5)
        except subprocess.TimeoutExpired:
            p.kill()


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
        _stop(procs)
    rtts.sort()
    return {"round_trips": len(rtts), "median_ms": 1e3 * statistics.median(rtts),
            "p99_ms": 1e3 * rtts[int(0.99 * (len(rtts) - 1))]}


# ---------------------------------------------------------------- the wall-clock floor
# the real-time chain's messages, hop by hop (role, in topic, in type, out topic, out type): the
# same types as sim -> tracker -> estimator -> hlc -> llc -> allocator -> sim, no computation
FLOOR_HOPS = (
    ("tracker", "/floor/true", "geometry_msgs/msg/PoseStamped", "/floor/pose", "geometry_msgs/msg/PoseStamped"),
    ("estimator", "/floor/pose", "geometry_msgs/msg/PoseStamped", "/floor/state", "nav_msgs/msg/Odometry"),
    ("hlc", "/floor/state", "nav_msgs/msg/Odometry", "/floor/ref", "geometry_msgs/msg/TwistStamped"),
    ("llc", "/floor/ref", "geometry_msgs/msg/TwistStamped", "/floor/delta", "geometry_msgs/msg/Vector3Stamped"),
    ("allocator", "/floor/delta", "geometry_msgs/msg/Vector3Stamped", "/floor/targets", "sensor_msgs/msg/JointState"),
)
FLOOR_ROLES = ("sim",) + tuple(h[0] for h in FLOOR_HOPS)


def floor_groups(compose: tuple[str, ...]) -> list[tuple[str, ...]]:
    """The floor's processes for a graph layout: the composed groups (restricted to the chain's
    roles), every other chain role alone."""
    groups = [tuple(r for r in g.split("+") if r in FLOOR_ROLES) for g in compose]
    groups = [g for g in groups if g]
    done = {r for g in groups for r in g}
    return groups + [(r,) for r in FLOOR_ROLES if r not in done]


class FloorOrigin:
    """The floor's "sim": a wall-clock timer at the control period publishes stamp k; a period
    whose answer (stamp k back from the last hop) has not come by the next tick is late, as the
    sim counts it (pbn_sim.node tick); the round trip is publish -> answer received."""

    def __init__(self, node, period: float, periods: int, q):
        self.node, self.period, self.periods = node, period, periods
        self.pub = node.create_publisher(_cls(FLOOR_HOPS[0][2]), FLOOR_HOPS[0][1], q)
        node.create_subscription(_cls(FLOOR_HOPS[-1][4]), FLOOR_HOPS[-1][3], self.on_answer, q)
        self.Msg = _cls(FLOOR_HOPS[0][2])
        self.k = -1          # < 0: probing until one round trip proves every hop matched
        self.sent: dict[int, int] = {}
        self.answered = -1
        self.answered_probe: int | None = None  # when the first probe came back
        self.late = 0
        self.rtts: list[int] = []
        self.done = False
        self.timer = node.create_timer(period, self.tick)

    def tick(self) -> None:
        if self.k < 0:  # probe (step -2, never counted) until the chain answers, then 1 s more
            if self.answered_probe is None or time.perf_counter_ns() < self.answered_probe + 1_000_000_000:
                if self.answered_probe is None:
                    self._send(-2)
                return  # (probes still queued behind the first answer arrive meanwhile)
            self.k = 0
        if self.k > 0 and self.answered < self.k - 1:
            self.late += 1
        if self.k >= self.periods:
            self.done = True
            return
        self._send(self.k)
        self.k += 1

    def _send(self, k: int) -> None:
        m = self.Msg()
        m.header.frame_id = str(k)
        self.sent[k] = time.perf_counter_ns()
        self.pub.publish(m)

    def on_answer(self, msg) -> None:
        k = int(msg.header.frame_id)
        t0 = self.sent.pop(k, None)
        if k == -2:
            if self.answered_probe is None:
                self.answered_probe = time.perf_counter_ns()
            return
        if t0 is not None:
            self.rtts.append(time.perf_counter_ns() - t0)
        self.answered = max(self.answered, k)

    def result(self) -> dict:
        v = sorted(self.rtts)

        def at(q: float) -> float:
            return v[min(len(v) - 1, int(q * len(v)))] * 1e-6 if v else float("nan")

        return {"periods": self.periods, "late_periods": self.late, "latency_samples": len(v),
                "latency_p50_ms": at(0.5), "latency_p99_ms": at(0.99), "latency_max_ms": v[-1] * 1e-6 if v else float("nan")}


def floor_process(roles: list[str], period: float, periods: int, result: str | None) -> None:
    """One process of the floor: a relay node per chain role in `roles` (copy the frame id, which
    carries the step, to a new message of the next type) and the origin if `sim` is among them,
    all on one executor (pbn_ros.node.make_executor), spun as the nodes spin."""
    import rclpy

    from pbn_interfaces_py.topics import REALISED_COMMAND
    from pbn_ros.msgs import qos
    from pbn_ros.node import make_executor

    rclpy.init()
    q = qos(REALISED_COMMAND)  # reliable, keep-all: the chain's QoS
    ex = make_executor()
    origin = None
    for role, tin, cin, tout, cout in FLOOR_HOPS:
        if role not in roles:
            continue
        node = rclpy.create_node(f"floor_{role}")
        Out = _cls(cout)
        pub = node.create_publisher(Out, tout, q)

        def cb(msg, pub=pub, Out=Out):
            out = Out()
            out.header.frame_id = msg.header.frame_id
            pub.publish(out)

        node.create_subscription(_cls(cin), tin, cb, q)
        ex.add_node(node)
    if "sim" in roles:
        node = rclpy.create_node("floor_sim")
        origin = FloorOrigin(node, period, periods, q)
        ex.add_node(node)
    try:
        while rclpy.ok() and not (origin is not None and origin.done):
            ex.spin_once(timeout_sec=0.1)
    except Exception:  # noqa: BLE001 - SIGTERM at the end of the run
        pass
    if origin is not None and result:
        Path(result).write_text(json.dumps(origin.result()))


def wall_floor(compose: tuple[str, ...], rate: float, duration: float, rt: int, env: dict) -> dict:
    """The floor of the wall-clock loop for a layout: the same message chain with no computation,
    driven by a timer at the same rate, in the same processes as the graph's chain (SCHED_FIFO
    `rt` when > 0, as graph.realtime_priority sets it), for `duration` s."""
    def pre() -> None:
        if rt:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt))

    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "floor.json"
        procs = []
        for g in floor_groups(compose):
            argv = [sys.executable, __file__, "--floor", ",".join(g), "--period", str(1.0 / rate),
                    "--periods", str(round(duration * rate))]
            if "sim" in g:
                argv += ["--result", str(out)]
            procs.append(subprocess.Popen(argv, env=env, preexec_fn=pre))  # noqa: PLW1509 - one system call
        origin = next(p for p, g in zip(procs, floor_groups(compose)) if "sim" in g)
        try:
            origin.wait(duration + 120)
        finally:
            _stop(procs)
        return json.loads(out.read_text()) if out.exists() else {}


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


# ---------------------------------------------------------------- real time beside its floor
RT_LAYOUTS = (  # (label, graph.compose) of the real-time runs
    ("separate", ()),
    ("controllers composed", ("estimator+hlc+llc+allocator",)),
    ("world and controllers composed", ("sim+tracker", "estimator+hlc+llc+allocator")),
    ("chain in one process", ("sim+tracker+estimator+hlc+llc+allocator",)),
)


class _HaltLines:
    """A stderr that passes everything on and keeps the first line that reports a HALT with its
    cause (which node halted, and why), not a node following another's halt on /pbn/halt."""

    ECHOES = ("announced on /pbn/halt", "halt requested on /pbn/halt")

    def __init__(self, stream):
        self.stream, self.first = stream, None

    def write(self, text: str) -> int:
        if self.first is None and "HALT" in text and not any(e in text for e in self.ECHOES):
            self.first = text.strip()[:300]
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()

    def __getattr__(self, name: str):  # fileno (faulthandler), isatty, encoding, ...: the stream's
        return getattr(self.stream, name)


def wall_graph(base, compose: tuple[str, ...], rate: float, duration: float, rt: int) -> dict:
    """`pbn run --clock wall` of Case 1 at `rate` Hz for `duration` s in a layout: the late
    periods and the state -> targets round trip as the sim counts them (its /diagnostics), the
    final position error, and the failure if the run did not end normally (e.g. a halt)."""
    from pbn.processes import GraphError
    from pbn.run import run_graph

    cfg = dataclasses.replace(base, sim=dataclasses.replace(base.sim, duration=duration, tracker_rate=rate),
                              graph=dataclasses.replace(base.graph, compose=compose, realtime_priority=rt))
    failure = None
    halts = _HaltLines(sys.stderr)  # the nodes' output comes through pbn run's stderr
    sys.stderr = halts
    with tempfile.TemporaryDirectory() as d:
        try:
            m = run_graph(cfg, out=Path(d), quiet=True, figures=False, clock="wall").metrics
        except GraphError as exc:
            failure = str(exc)
            f = Path(d) / "metrics.json"
            m = json.loads(f.read_text()) if f.exists() else {}
        finally:
            sys.stderr = halts.stream
    diag = m.get("graph", {}).get("diagnostics", {}).get("needle_sim", {})
    return {"periods": round(duration * rate), "failure": failure, "halt_line": halts.first,
            "final_error_mm": m.get("position_error_mm", {}).get("final"),
            **{k: diag.get(k) for k in ("late_periods", "latency_samples", "latency_p50_ms", "latency_p99_ms",
                                        "latency_max_ms", "late_run_max")}}


def realtime(args, base, env: dict, rts: tuple[int, ...]) -> dict:
    """Every layout x rate x scheduler: the floor, then the graph, back to back (same machine state)."""
    res = {"duration_s": args.wall_duration, "cpus": os.cpu_count(), "runs": []}
    for label, compose in RT_LAYOUTS:
        if args.only and label not in args.only:
            continue
        for rate in args.rates:
            for rt in rts:
                floor = wall_floor(compose, rate, args.wall_duration, rt, env)
                graph = wall_graph(base, compose, rate, args.wall_duration, rt)
                run = {"layout": label, "compose": list(compose), "rate_hz": rate, "rt": rt, "floor": floor,
                       "graph": graph, "load_avg": os.getloadavg()[0]}
                res["runs"].append(run)
                print(rt_line(run), flush=True)
    return res


def _f(v, fmt: str = "{:.1f}") -> str:
    return fmt.format(v) if isinstance(v, (int, float)) and v == v else "n/a"


def rt_line(run: dict) -> str:
    g, f = run["graph"], run["floor"]
    sched = f"FIFO {run['rt']}" if run["rt"] else "normal"
    halt = f"  FAILED: {g['failure'][:80]}" if g.get("failure") else ""
    return (f"{run['layout']:32s} {run['rate_hz']:5.0f} Hz {sched:8s} | graph late {g.get('late_periods')}/{g['periods']}"
            f" rt p50/p99/max {_f(g.get('latency_p50_ms'))}/{_f(g.get('latency_p99_ms'))}/{_f(g.get('latency_max_ms'))} ms"
            f" | floor late {f.get('late_periods')}/{f.get('periods')} rt {_f(f.get('latency_p50_ms'))}/"
            f"{_f(f.get('latency_p99_ms'))}/{_f(f.get('latency_max_ms'))} ms | load {run['load_avg']:.1f}{halt}")


def realtime_markdown(res: dict, command: str) -> str:
    """docs/realtime.md from the results (bench_graph.py --realtime --docs): nothing hand-typed."""
    lines = [
        "# Real time on a small machine (generated)",
        "",
        f"Written by `python benchmarks/bench_graph.py --realtime --docs` ({time.strftime('%Y-%m-%d %H:%M')}, "
        f"{res['cpus']} CPUs) from the runs of `{command}`; do not edit by hand.",
        "",
        "Case 1 (`config/case1.yaml`, the estimator on, no recorder) through `pbn run --clock wall`, one row per "
        "run, in the order run. **graph**: the late periods and the state -> targets round trip "
        "(six hops: tracker, estimator, HLC, LLC, allocator, back) as the sim counts them on /diagnostics. "
        "**floor**, measured just before in the same run: the same message chain (the same message types, "
        "QoS, executor and processes as the layout) with no computation, driven by a timer at the same "
        "rate; what the platform itself costs. Goals: at 100 Hz <= 1 % late and p99 <= 10 ms; at 40 Hz "
        "0 late and no halt. `load` is the 1-minute load average after the row (other work on the machine).",
        "",
        "| layout (`graph.compose`) | rate, duration | scheduler | graph late periods | graph round trip p50 / p99 / max (ms) "
        "| floor late | floor round trip p50 / p99 / max (ms) | final error (mm) | load | halt |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in res["runs"]:
        g, f = r["graph"], r["floor"]
        comp = "[" + ", ".join(r["compose"]) + "]" if r["compose"] else "[] (one per role)"
        n = g["periods"]
        late = g.get("late_periods")
        pct = f" ({100 * late / n:.2f} %)" if isinstance(late, int) and n else ""
        lines.append(
            f"| {r['layout']} `{comp}` | {r['rate_hz']:g} Hz, {n / r['rate_hz']:g} s | {'SCHED_FIFO ' + str(r['rt']) if r['rt'] else 'normal'} "
            f"| {late} of {n}{pct} | {_f(g.get('latency_p50_ms'))} / {_f(g.get('latency_p99_ms'))} / "
            f"{_f(g.get('latency_max_ms'))} | {f.get('late_periods')} of {f.get('periods')} | "
            f"{_f(f.get('latency_p50_ms'))} / {_f(f.get('latency_p99_ms'))} / {_f(f.get('latency_max_ms'))} | "
            f"{_f(g.get('final_error_mm'), '{:.4f}')} | {r['load_avg']:.1f} | {'yes (below)' if g.get('failure') else 'no'} |")
    halts = [r for r in res["runs"] if r["graph"].get("failure")]
    if halts:
        lines += ["", "Runs that ended early (the late periods and round trips above are those until then):", ""]
        lines += [f"- {r['layout']}, {r['rate_hz']:g} Hz, {'SCHED_FIFO ' + str(r['rt']) if r['rt'] else 'normal'}: "
                  f"{r['graph']['failure']}" + (f" First halt line: `{r['graph']['halt_line']}`" if r["graph"].get("halt_line") else "")
                  for r in halts]
    lk = res.get("lockstep")
    if lk:
        lines += ["", f"Lockstep (`--clock sim`), same graph, one process per role: {_f(lk['p50_ms'], '{:.2f}')} ms "
                  f"per whole step at the median, p99 {_f(lk['p99_ms'], '{:.2f}')} ms (the sim's own step_wall_*)."]
    return "\n".join(lines) + "\n"


def realtime_main(args) -> None:
    """--realtime: the table of docs/realtime.md (and the lockstep step beside it), printed, saved
    as JSON and, with --docs, written as markdown."""
    import shlex

    from pbn.config import load_config
    from pbn.run import check_realtime, environment, run_graph
    from pbn_interfaces_py.errors import ConfigError

    out = Path(args.out or ROOT / "benchmarks/results/bench_graph_realtime.json")
    command = "python benchmarks/bench_graph.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    if args.from_json:
        parts = [json.loads(Path(f).read_text()) for f in args.from_json]
        res = {**parts[0], "runs": [r for p in parts for r in p["runs"]],
               "lockstep": next((p["lockstep"] for p in parts if p.get("lockstep")), None),
               "commands": [p.get("command", "?") for p in parts]}
        command = "; ".join(res["commands"])
    else:
        args.wall_duration = args.rt_duration
        base = load_config(ROOT / "config/case1.yaml")
        env = environment(base)
        os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID")})
        rts = {"normal": (0,), "fifo": (args.rt,), "both": (0, args.rt)}[args.sched]
        if any(rts):
            try:
                check_realtime(args.rt)
            except ConfigError as exc:
                print(f"(no SCHED_FIFO runs: {exc})")
                rts = tuple(r for r in rts if not r) or (0,)
        res = realtime(args, base, env, rts)
        lcfg = dataclasses.replace(base, sim=dataclasses.replace(base.sim, duration=10.0))
        with tempfile.TemporaryDirectory() as d:
            sd = run_graph(lcfg, out=Path(d), quiet=True, figures=False).metrics["graph"]["diagnostics"]["needle_sim"]
        res["lockstep"] = {"p50_ms": sd.get("step_wall_p50_ms"), "p99_ms": sd.get("step_wall_p99_ms")}
        res["command"] = command
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {out}")
    print("\n".join(rt_line(r) for r in res["runs"]))
    if res.get("lockstep"):
        print(f"lockstep, one process per role: {_f(res['lockstep']['p50_ms'], '{:.2f}')} ms per step (p50)")
    if args.docs:
        Path(args.docs).write_text(realtime_markdown(res, command))
        print(f"wrote {args.docs}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--relay", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--duration", type=float, default=10.0, help="lockstep run [s of insertion]")
    ap.add_argument("--wall-duration", type=float, default=20.0, help="real-time run at 200 Hz [s]")
    ap.add_argument("--rt", type=int, default=20, help="SCHED_FIFO priority of the real-time runs")
    ap.add_argument("--only", nargs="*", help="variants to run (labels as printed), default all")
    ap.add_argument("--out", default=None, help="results JSON (default benchmarks/results/bench_graph[_realtime].json)")
    ap.add_argument("--realtime", action="store_true",
                    help="the real-time table instead: every layout x --rates x scheduler, each beside its floor")
    ap.add_argument("--rates", type=float, nargs="*", default=[100.0, 40.0], help="--realtime: control rates [Hz]")
    ap.add_argument("--rt-duration", type=float, default=120.0, help="--realtime: each run [s]")
    ap.add_argument("--sched", choices=("normal", "fifo", "both"), default="both", help="--realtime: schedulers")
    ap.add_argument("--docs", nargs="?", const=str(ROOT / "docs/realtime.md"), default=None,
                    help="--realtime: also write the table to docs/realtime.md (or the path given)")
    ap.add_argument("--from-json", nargs="+", help="--realtime --docs: write the docs from these results files "
                    "(their rows one after the other), run nothing")
    ap.add_argument("--floor", help=argparse.SUPPRESS)    # (a process of the floor: its roles)
    ap.add_argument("--period", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--periods", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.relay is not None:
        return relay(args.relay)
    if args.floor is not None:
        return floor_process(args.floor.split(","), args.period, args.periods, args.result)
    if args.realtime:
        return realtime_main(args)
    args.out = args.out or str(ROOT / "benchmarks/results/bench_graph.json")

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
