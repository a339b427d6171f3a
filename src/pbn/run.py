"""`pbn run`: start the node graph, wait until it is connected, run the insertion, stop in order.

Every role is its own OS process (pbn.graph.node_specs), unless graph.compose groups some into
one; their output is prefixed with the role (`hlc+llc+allocator` for a group).
Isolation: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID of its own unless
graph.domain_id says otherwise. Shutdown (end, Ctrl-C or a failure): the sim/driver first, then
the others in reverse start order, each SIGINT -> SIGTERM -> SIGKILL after timeouts.
Exit: 0 on success or Ctrl-C, 1 if a node died or the lockstep stalled (the message names the
node), 2 on invalid configuration.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path

from pbn_interfaces_py.errors import PbnError
from pbn_interfaces_py.schema import build, to_dict
from pbn_interfaces_py.topics import NODE_NAMES
from pbn_sim.config import SimConfig

from .config import RunConfig, build_path
from .graph import NodeSpec, node_specs, pbn_statuses, write_params
from .loop import RunResult
from .metrics import compute_metrics, format_table


class GraphError(PbnError):
    """A node of the graph died, or the graph did not connect or stalled."""


class Proc:
    def __init__(self, spec: NodeSpec, env: dict, rt_priority: int = 0):
        self.spec = spec
        python = spec.argv[0] == sys.executable

        def pre() -> None:  # in the child, before exec
            if rt_priority:  # so that every thread it starts (DDS's too) inherits it
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
            if python:
                # a pbn node sets its SIGINT handler first thing in run_node; until then (imports,
                # ~0.5 s) a SIGINT from a stop would print a KeyboardInterrupt traceback per node,
                # burying the one error that matters. Ignored there, SIGTERM ends it 1 s later.
                signal.signal(signal.SIGINT, signal.SIG_IGN)

        self.p = subprocess.Popen(spec.argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, bufsize=1, preexec_fn=pre)  # noqa: PLW1509 - pre() only
        # makes two lock-free system calls (sched_setscheduler, signal), nothing that could wait on a
        # lock another thread held at fork
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self) -> None:
        for line in self.p.stdout:  # type: ignore[union-attr]
            sys.stderr.write(f"[{self.spec.role}] {line}")



def stop_all(procs: list[Proc], grace: float = 1.0) -> None:
    """Stop the graph in order: SIGINT to each (in the given order), then SIGTERM, then SIGKILL
    to whatever is still alive after `grace` seconds per stage."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in procs if p.p.poll() is None]
        if not alive:
            break
        for p in alive:
            try:
                p.p.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(p.p.poll() is None for p in alive):
            time.sleep(0.01)
    for p in procs:
        p.p.wait()
        p.thread.join(1.0)


def _from_bag(bag: Path, rec: Proc | None, wall: float):
    """(metrics, RunResult, report.Run) of a recorded run, from its bag; Nones if unreadable."""
    from .report import load_run

    if rec is not None and rec.p.returncode == 0:
        print(f"[pbn] recorded {bag} (pbn report {bag})", flush=True)
    elif rec is not None:
        print(f"[pbn] warning: the recorder exited with code {rec.p.returncode}; `pbn bag recover {bag}` "
              "rewrites what it wrote into a complete bag", file=sys.stderr, flush=True)
    try:
        run = load_run(bag)
    except PbnError as exc:
        print(f"[pbn] no metrics: {exc}", file=sys.stderr, flush=True)
        return None, None, None
    result = replace(run.result, wall_time_s=wall)
    metrics = dict(run.metrics)  # (the insertion's own wall time is metrics["graph"]["insertion_wall_s"])
    metrics["wall_time_s"] = wall
    metrics["real_time_factor"] = result.steps * result.config.sim.dt / wall if wall > 0 else None
    return metrics, result, run


ROLE_OF_STATUS = {v: k for k, v in NODE_NAMES.items()}


def timing_line(clock: str, sim: dict) -> str:
    """One line of the graph's timing from the sim's (or driver's) last diagnostics, '' if absent:
    lockstep wall time per step, or real-time late periods and the sim's round trip (its state
    publish -> the targets answering it, five hops through tracker, HLC, LLC and allocator)."""
    def ms(k: str) -> str:
        v = sim.get(k)
        return f"{v:.2f}" if isinstance(v, (int, float)) and math.isfinite(v) else "n/a"

    if clock == "sim" and "step_wall_p50_ms" in sim:
        return f"[pbn] lockstep: {ms('step_wall_p50_ms')} / {ms('step_wall_p99_ms')} ms per control step (p50 / p99)"
    if clock == "wall" and "late_periods" in sim:
        return (f"[pbn] real time: {sim['late_periods']} late periods; state -> targets round trip p50 / p99 / max "
                f"{ms('latency_p50_ms')} / {ms('latency_p99_ms')} / {ms('latency_max_ms')} ms")
    return ""


def inject_faults(cfg: RunConfig, procs: list[Proc], t: float, done: set[str]) -> None:
    """faults.hang_role / crash_role: freeze (SIGSTOP: alive, silent, deaf) or abort (SIGABRT) that
    node's process once the insertion reaches hang_at / crash_at (s of sim time)."""
    f = cfg.faults
    for kind, role, at, sig in (("hang", f.hang_role, f.hang_at, signal.SIGSTOP),
                                ("crash", f.crash_role, f.crash_at, signal.SIGABRT)):
        if role and at >= 0 and t >= at and kind not in done:
            done.add(kind)
            for p in procs:
                if p.spec.plays(role):
                    print(f"[pbn] injecting fault: {kind} of '{role}' at t = {t:.2f} s", file=sys.stderr, flush=True)
                    p.p.send_signal(sig)


class _StopRequest:
    """SIGINT/SIGTERM handler that only sets a flag: raising from inside rclpy's C++ executor turns
    the interrupt into an opaque RuntimeError, so the loops check the flag themselves."""

    def __init__(self):
        self.requested = False

    def __call__(self, signum, frame) -> None:
        self.requested = True

    def check(self) -> None:
        if self.requested:
            raise KeyboardInterrupt


CHAIN_ROLES = ("sim", "tracker", "hlc", "llc", "allocator")  # the pose -> command path


def check_realtime(priority: int) -> None:
    """Fail before any process starts if SCHED_FIFO at `priority` is not permitted (probed on
    this process, which then returns to the normal scheduler)."""
    from pbn_interfaces_py.errors import ConfigError

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        raise ConfigError("graph.realtime_priority", priority, (
            f"0, or a priority this user may take ({exc.strerror}): run as root, or grant it with "
            "`ulimit -r 99` / '@realtime - rtprio 99' in /etc/security/limits.conf (README 'Real-time priority')")) from exc
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def environment(cfg: RunConfig) -> dict:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = cfg.graph.discovery.upper()  # (only the config opts into a network)
    if cfg.graph.static_peers:
        env["ROS_STATIC_PEERS"] = ";".join(cfg.graph.static_peers)
    # Linux: domains above 101 collide with the ephemeral port range (ROS 2 docs, "The ROS_DOMAIN_ID")
    dom = cfg.graph.domain_id if cfg.graph.domain_id >= 0 else 1 + os.getpid() % 100
    env["ROS_DOMAIN_ID"] = str(dom)
    env["PYTHONUNBUFFERED"] = "1"
    return env


@dataclass
class GraphRun:
    """What `pbn run` produced: the metrics (as in metrics.json) and the recorded log."""

    metrics: dict
    result: RunResult | None


def recorder_spec(cfg: RunConfig, bag: Path, param_dir: Path, clock: str, argv: list[str] | None) -> NodeSpec:
    """The recorder process of `pbn run --record`: every topic of the contract (plus /rosout),
    the run's provenance as the bag's `pbn` metadata."""
    from pbn_interfaces_py.topics import RECORDED

    from .provenance import provenance

    params = {"output": str(bag), "clock_mode": clock, "flush_period": 0.5,
              "topics": [f"{t.name}:{t.type}" for t in RECORDED],
              "metadata_json": json.dumps(provenance(cfg, clock=clock, argv=argv))}
    f = write_params(param_dir, "recorder", params)
    return NodeSpec("recorder", (sys.executable, "-u", "-m", "pbn_record.node", "--ros-args", "--params-file", str(f)),
                    params)


def run_graph(cfg: RunConfig, *, out: Path, duration: float | None = None, quiet: bool = False,
              figures: bool = True, clock: str = "sim", record: Path | None = None,
              argv: list[str] | None = None) -> GraphRun:
    """Run the graph; the metrics are also written to out/metrics.json. With `record`, a recorder
    process writes every topic to that MCAP bag; it starts first and stops last."""
    if duration is not None:
        cfg = replace(cfg, sim=build(SimConfig, {**to_dict(cfg.sim), "duration": duration}, "sim"))
    path = build_path(cfg)
    if clock == "sim" and cfg.faults.tracker_dropout_at >= 0:
        from pbn_interfaces_py.errors import ConfigError

        raise ConfigError("faults.tracker_dropout_at", cfg.faults.tracker_dropout_at,
                          "-1 with --clock sim (tracker loss is detected in real time: use --clock wall)")
    if record is not None and record.suffix != ".mcap":
        from pbn_interfaces_py.errors import ConfigError

        raise ConfigError("--record", str(record), "a file name ending in .mcap")
    if clock == "wall" and cfg.graph.realtime_priority:
        check_realtime(cfg.graph.realtime_priority)
    env = environment(cfg)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_STATIC_PEERS")
                       if k in env})
    import rclpy
    from tqdm import tqdm

    from pbn_ros.node import make_executor

    from .monitor import make_monitor

    tmp = tempfile.TemporaryDirectory(prefix="pbn-run-")
    specs = node_specs(cfg, Path(tmp.name), clock)
    if record is not None:
        record.parent.mkdir(parents=True, exist_ok=True)
        specs = specs + [recorder_spec(cfg, record, Path(tmp.name), clock, argv)]
    print(f"[pbn] {cfg.name}: {len(specs)} processes, ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, "
          f"discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}, clock "
          + ("sim (lockstep)" if clock == "sim" else "wall (real time)")
          + (f", SCHED_FIFO {cfg.graph.realtime_priority} on the control chain"
             if clock == "wall" and cfg.graph.realtime_priority else ""), flush=True)
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    # Ctrl-C must reach us as KeyboardInterrupt (to stop the graph in order), not shut rclpy down;
    # SIGTERM (e.g. from a supervisor) is treated the same way
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = _StopRequest()
    prev_int = signal.signal(signal.SIGINT, stop)
    prev_term = signal.signal(signal.SIGTERM, stop)
    mon = make_monitor(cfg, recording=record is not None, statuses=pbn_statuses(cfg))
    ex = make_executor()
    ex.add_node(mon)
    procs: list[Proc] = []
    hung: list[Proc] = []
    interrupted = False
    failure: str | None = None
    loop_wall = float("nan")
    t_wall = time.perf_counter()
    try:
        rt = cfg.graph.realtime_priority if clock == "wall" else 0
        procs = [Proc(s, env, rt if any(s.plays(r) for r in CHAIN_ROLES) else 0) for s in specs]
        print("[pbn] started " + ", ".join(f"{p.spec.role} (pid {p.p.pid})" for p in procs), flush=True)
        sim_proc = next((p for p in procs if p.spec.plays("sim")), None)
        # 1. wait until every expected publisher and subscriber is there
        deadline = time.monotonic() + cfg.graph.connect_timeout
        while mon.missing():
            ex.spin_once(timeout_sec=0.05)
            stop.check()
            dead = [p for p in procs if p.p.poll() is not None]
            if dead:
                raise GraphError(f"node '{dead[0].spec.role}' exited with code {dead[0].p.returncode} before "
                                 "the graph was connected (see its log lines above)")
            if time.monotonic() > deadline:
                raise GraphError(f"graph not connected after {cfg.graph.connect_timeout:g} s; missing: "
                                 + "; ".join(mon.missing()))
        settle = time.monotonic() + 0.2  # (every writer has matched its readers: see make_monitor)
        while time.monotonic() < settle:
            ex.spin_once(timeout_sec=0.05)
            stop.check()
        print("[pbn] graph connected; insertion starts", flush=True)
        mon.start()
        t_start = time.perf_counter()
        # 2. run until the sim finishes
        total = cfg.sim.duration
        bar = tqdm(total=round(total), unit="s", desc="insertion", disable=quiet,
                   mininterval=0.5 if sys.stderr.isatty() else 5.0,
                   bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} s sim [{elapsed}<{remaining}] {postfix}")
        last_progress, last_t = time.monotonic(), -1.0
        next_check = 0.0
        statuses = pbn_statuses(cfg)
        injected: set[str] = set()
        while True:
            ex.spin_once(timeout_sec=0.02)
            mon.collect()
            now = time.monotonic()
            if now < next_check:  # one callback per message: check the rest 50 times a second, not each time
                continue
            next_check = now + 0.02
            stop.check()
            if mon.last_t > last_t:
                last_t, last_progress = mon.last_t, time.monotonic()
                bar.set_postfix_str(f"depth {last_t * cfg.needle.v1:.1f} mm, |r| = {mon.last_err:.3f} mm",
                                    refresh=False)
                bar.update(min(round(last_t, 2), bar.total) - bar.n)  # redraws at most every mininterval
            dead = [p for p in procs if p.p.poll() is not None]
            if sim_proc is not None and sim_proc in dead and sim_proc.p.returncode == 0:
                break
            if dead:
                raise GraphError(f"node '{dead[0].spec.role}' died with exit code {dead[0].p.returncode} "
                                 f"at t = {max(last_t, 0):.2f} s (see its log lines above)")
            inject_faults(cfg, procs, last_t, injected)
            for name in statuses:
                silent = now - mon.heard.get(name, now)
                if silent > cfg.safety.heartbeat_timeout:
                    role = ROLE_OF_STATUS[name]
                    hung.extend(p for p in procs if p.spec.plays(role))
                    raise GraphError(f"node '{role}' hung: no heartbeat on /diagnostics for {silent:.1f} s "
                                     f"(safety.heartbeat_timeout = {cfg.safety.heartbeat_timeout:g} s) "
                                     f"at t = {max(last_t, 0):.2f} s")
            if sim_proc is None and last_t >= total - cfg.sim.dt * 1.5:
                break
            if clock == "sim" and time.monotonic() - last_progress > cfg.graph.stall_timeout:
                raise GraphError(f"lockstep stalled at t = {max(last_t, 0):.2f} s (received {mon.received()}): no new tip pose for "
                                 f"{cfg.graph.stall_timeout:g} s")
        loop_wall = time.perf_counter() - t_start
        # drain what is still in flight
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
            mon.collect()
        bar.n = bar.total
        bar.close()
        safety = mon.diagnostics.get("safety", {})
        if safety.get("state") == "halted":
            raise GraphError(f"the insertion ended HALTED by the safety supervisor: {safety.get('message', '?')} "
                             "(the segments held; see /diagnostics and the log)")
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
        print("\n[pbn] interrupted: stopping the graph", file=sys.stderr, flush=True)
    except GraphError as exc:
        failure = str(exc)
    finally:
        if (failure or interrupted) and procs:
            # safe stop first: /pbn/halt = true (stop inserting, hold the segments), then the processes
            mon.halt()
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
        for p in hung:  # a hung node cannot take SIGINT: kill it at once
            p.p.kill()
        # the sim/driver first (no more actuation), then the others in reverse start order; the
        # recorder last, once nothing else publishes
        graph = [p for p in procs if p.spec.role != "recorder"]
        sim_first = [p for p in graph if p.spec.plays("sim")] + [p for p in reversed(graph) if not p.spec.plays("sim")]
        stop_all(sim_first)  # (our handler only sets a flag: a second Ctrl-C cannot orphan nodes)
        stop_all([p for p in procs if p.spec.role == "recorder"], grace=3.0)
        wall = time.perf_counter() - t_wall
        mon.collect()  # what arrived since the loop's last look
        log = mon.log()
        diagnostics = dict(mon.diagnostics)
        mon.destroy_node()
        rclpy.try_shutdown()
        signal.signal(signal.SIGINT, prev_int)
        signal.signal(signal.SIGTERM, prev_term)
        tmp.cleanup()
    out.mkdir(parents=True, exist_ok=True)
    rec = next((p for p in procs if p.spec.role == "recorder"), None)
    metrics, result, bag_run = None, None, None
    if record is not None:
        metrics, result, bag_run = _from_bag(record, rec, wall)
    elif len(log["t"]) > 1:
        from .report import count_steps

        result = RunResult(cfg, path, log, wall, count_steps(cfg, float(log["t"][-1])))
        metrics = compute_metrics(result)
    if metrics is not None:
        metrics["graph"] = {"clock": clock, "control_steps": len(result.log["t"]), "interrupted": interrupted,
                            "failure": failure, "diagnostics": diagnostics,
                            "insertion_wall_s": loop_wall}
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        wrote = [out / "metrics.json"]
        if figures:
            from .plots import write_figures

            figs = write_figures(result, out)
            if bag_run is not None:  # the page `pbn report` would write for this bag
                from .report import write_html

                wrote.append(write_html([bag_run], [bag_run.label], figs, out / "report.html"))
            wrote.append(f"{len(figs)} figures")
        print(format_table(metrics))
        timing = timing_line(clock, diagnostics.get("needle_sim", {}))
        if timing:
            print(timing)
        print(f"[pbn] wrote {', '.join(map(str, wrote))} in {out}" if figures else f"[pbn] wrote {wrote[0]}", flush=True)
    if failure:
        raise GraphError(failure)
    return GraphRun(metrics or {}, result)
