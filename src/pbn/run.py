"""`pbn run`: start the node graph, wait until it is connected, run the insertion, stop in order.

`GraphRun` does it in steps: `prepare()` (environment, params files, rclpy and the monitor),
`start()`, `wait_connected()`, `run_insertion()`, `stop()` and `result()` (metrics, figures,
report.html through pbn.outputs); `run()` chains them. `run_graph(...)` is the one call.

Every role is its own OS process (pbn.graph.node_specs), unless graph.compose groups some into
one; their output is prefixed with the role (`hlc+llc+allocator` for a group). The processes
and their stop order are pbn.processes.
Exit: 0 on success or Ctrl-C, 1 if a node died or the lockstep stalled (the message names the
node), 2 on invalid configuration.
"""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from pbn_interfaces_py.authority import load_key
from pbn_interfaces_py.errors import ConfigError, PbnError
from pbn_interfaces_py.namespace import validate_namespace
from pbn_interfaces_py.schema import build, to_dict
from pbn_interfaces_py.topics import NODE_NAMES
from pbn_sim.config import SimConfig

from .analysis import count_steps
from .config import RunConfig, build_path
from .graph import NodeSpec, namespace_args, node_specs, pbn_statuses, write_params
from .loop import ESTIMATOR_KEYS, RunResult
from .metrics import compute_metrics
from .outputs import show, write_outputs
from .processes import (PROFILE_ENV, RECORDER, GraphError, Proc, check_realtime, claim_domain, environment,  # noqa: F401
                        start_processes, stop_all, stop_in_order)
from .progress import insertion_bar

if TYPE_CHECKING:
    from pbn_foxglove.endpoint import Endpoint

ROLE_OF_STATUS = {**{v: k for k, v in NODE_NAMES.items()}, "pbn_recorder": RECORDER}
ROS_ENV = ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "ROS_STATIC_PEERS", PROFILE_ENV)
DRAIN_S = 0.5         # after the sim finished, the monitor takes what is in flight at least this long,
DRAIN_IDLE_S = 2.0    # and on until the last step is in, unless nothing new came for this long,
DRAIN_MAX_S = 30.0    # or for this long at most (CI: a starved pbn run was 0.8 s of steps behind)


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


def check_options(cfg: RunConfig, clock: str, record: Path | None) -> None:
    """ConfigError for what `pbn run` cannot do with these options (before anything starts)."""
    if clock == "sim" and cfg.faults.tracker_dropout_at >= 0:
        raise ConfigError("faults.tracker_dropout_at", cfg.faults.tracker_dropout_at,
                          "-1 with --clock sim (tracker loss is detected in real time: use --clock wall)")
    if record is not None and record.suffix != ".mcap":
        raise ConfigError("--record", str(record), "a file name ending in .mcap")
    if record is not None:  # its folder (prepare creates it if missing) must be writable, before any node starts
        from .outputs import check_dir

        check_dir(record.parent, "--record")
        if record.is_dir():
            raise ConfigError("--record", str(record), "a bag file name; this is a folder")
    if clock == "wall" and cfg.graph.realtime_priority:
        check_realtime(cfg.graph.realtime_priority)


def recorder_spec(cfg: RunConfig, bag: Path, param_dir: Path, clock: str, argv: list[str] | None) -> NodeSpec:
    """The recorder process of `pbn run --record`: every topic of the contract (plus /rosout),
    the run's provenance as the bag's `pbn` metadata."""
    from pbn_interfaces_py.topics import RECORDED
    from pbn_record.params import recorder_params

    from .provenance import provenance

    params = recorder_params(str(bag), clock, [f"{t.name}:{t.type}" for t in RECORDED],
                             metadata_json=json.dumps(provenance(cfg, clock=clock, argv=argv)))
    f = write_params(param_dir, RECORDER, params)
    return NodeSpec(RECORDER, (sys.executable, "-u", "-m", "pbn_record.node", "--ros-args", "--params-file", str(f),
                               *namespace_args(cfg.graph.namespace)), params)


def foxglove_spec(endpoint: Endpoint, namespace: str = "") -> NodeSpec:
    """The live-view process of `pbn run --foxglove`: every recorded topic on a Foxglove WebSocket
    server (pbn_foxglove), under the graph's namespace; like the recorder it starts with the graph
    and stops last."""
    from .processes import FOXGLOVE

    ros = ("--ros-args", *namespace_args(namespace)) if namespace else ()
    return NodeSpec(FOXGLOVE, (sys.executable, "-u", "-m", "pbn_foxglove", "--listen", str(endpoint), *ros), {})


@dataclass
class GraphResult:
    """What `pbn run` produced: the metrics (as in metrics.json) and the recorded log."""

    metrics: dict
    result: RunResult | None


class GraphRun:
    """One `pbn run`. The metrics are written to out/metrics.json. With `record`, a recorder
    process writes every topic to that MCAP bag; it starts first and stops last. `domain`
    (`--domain`) wins over graph.domain_id and ROS_DOMAIN_ID (pbn.processes.domain_choice);
    `namespace` (`--namespace`) over graph.namespace: the whole graph runs under it."""

    def __init__(self, cfg: RunConfig, *, out: Path, duration: float | None = None, quiet: bool = False,
                 figures: bool = True, clock: str = "sim", record: Path | None = None, foxglove: Endpoint | None = None,
                 argv: list[str] | None = None, domain: int | None = None, namespace: str | None = None):
        if duration is not None:
            cfg = replace(cfg, sim=build(SimConfig, {**to_dict(cfg.sim), "duration": duration}, "sim"))
        if namespace is not None:
            cfg = replace(cfg, graph=replace(cfg.graph, namespace=validate_namespace(namespace, "--namespace")))
        self.domain_arg = domain
        self.cfg, self.out, self.quiet, self.figures, self.clock = cfg, out, quiet, figures, clock
        self.record, self.argv = record, argv
        self.foxglove = foxglove
        if foxglove is not None:  # no foxglove-sdk, or a port in use, is refused here, before any node starts
            from pbn_foxglove.endpoint import check_port_free

            from ._optional import require

            require("foxglove", "foxglove", "pbn run --foxglove")
            check_port_free(foxglove)
        self.path = build_path(cfg)
        check_options(cfg, clock, record)
        self.procs: list[Proc] = []
        self.hung: list[Proc] = []
        self.sim_proc: Proc | None = None
        self.interrupted, self.failure = False, None
        self.last_t = -1.0
        self.t_wall = time.perf_counter()

    # ---------------------------------------------------------------- the whole run
    def run(self) -> GraphResult:
        """prepare, start, wait_connected, run_insertion, stop (always), result; raises
        GraphError (after writing what ran) if a node died, hung or the lockstep stalled."""
        try:
            self.prepare()
        except BaseException:
            if hasattr(self, "domain"):
                self.domain.release()
            raise
        from rclpy.executors import ExternalShutdownException

        try:
            self.start()
            self.wait_connected()
            self.run_insertion()
        except (KeyboardInterrupt, ExternalShutdownException):
            self.interrupted = True
            print("\n[pbn] interrupted: stopping the graph", file=sys.stderr, flush=True)
        except GraphError as exc:
            self.failure = str(exc)
        finally:
            self.stop()
        result = self.result()
        if self.failure:
            raise GraphError(self.failure)
        return result

    # ---------------------------------------------------------------- steps
    def prepare(self) -> None:
        """The environment (also exported here), the processes' specs and params files, rclpy,
        the signal handlers and the monitor node; nothing is started."""
        self.domain = claim_domain(self.cfg, self.domain_arg)  # (released in stop(), or by the kernel if we die)
        self.env = environment(self.cfg, self.domain.domain)
        key = load_key(self.env)
        if key is not None:
            self.domain.write_key(key.hex())  # for `pbn resume --domain N` (pbn.processes.key_file_for)
        os.environ.update({k: self.env[k] for k in ROS_ENV if k in self.env})
        self.tmp = tempfile.TemporaryDirectory(prefix="pbn-run-")
        self.specs = node_specs(self.cfg, Path(self.tmp.name), self.clock, self.path)
        if self.record is not None:
            self.record.parent.mkdir(parents=True, exist_ok=True)
            self.specs.append(recorder_spec(self.cfg, self.record, Path(self.tmp.name), self.clock, self.argv))
        if self.foxglove is not None:
            self._add_foxglove()
        print(self._banner(), flush=True)
        self._init_ros()

    def start(self) -> None:
        """Start every process (the recorder, if any, with them), once no other pbn graph is seen
        on the domain."""
        self._check_domain_empty()
        self.t_wall = time.perf_counter()
        rt = self.cfg.graph.realtime_priority if self.clock == "wall" else 0
        start_processes(self.specs, self.env, rt, into=self.procs)
        print("[pbn] started " + ", ".join(f"{p.spec.role} (pid {p.p.pid})" for p in self.procs), flush=True)
        self.sim_proc = next((p for p in self.procs if p.spec.plays("sim")), None)

    def wait_connected(self) -> None:
        """Until every expected publisher and subscriber is there and every writer has matched its
        readers (see pbn.monitor); GraphError if a node exits or graph.connect_timeout passes."""
        deadline = time.monotonic() + self.cfg.graph.connect_timeout
        while self.mon.missing() or self._foxglove_missing():
            self._spin_for(0.0, then=self.stop_request.check)
            dead = self._dead()
            if dead:
                raise GraphError(f"node '{dead.spec.role}' exited with code {dead.p.returncode} before "
                                 "the graph was connected (see its log lines above)")
            if time.monotonic() > deadline:
                raise GraphError(f"graph not connected after {self.cfg.graph.connect_timeout:g} s; missing: "
                                 + "; ".join(self.mon.missing() + self._foxglove_missing()))
        self._spin_for(0.2, then=self.stop_request.check)
        self._check_no_twins()
        print("[pbn] graph connected; insertion starts", flush=True)

    def run_insertion(self) -> None:
        """Start the insertion and watch it until the sim finishes: progress, dead or hung nodes,
        injected faults, a stalled lockstep; then take what is still in flight."""
        self.mon.start()
        bar = insertion_bar(round(self.cfg.sim.duration), self.quiet)
        self.last_progress, injected, next_check = time.monotonic(), set(), 0.0
        while True:
            self.ex.spin_once(timeout_sec=0.02)
            self.mon.collect()
            self.beat.alive()
            now = time.monotonic()
            if now < next_check:  # one callback per message: check the rest 50 times a second, not each time
                continue
            next_check = now + 0.02
            self.stop_request.check()
            self._progress(bar)
            if self._finished():
                break
            inject_faults(self.cfg, self.procs, self.last_t, injected)
            self._check_heartbeats(now)
            self._check_stall()
        self._drain()
        bar.n = bar.total
        bar.close()
        self._check_not_halted()

    def stop(self) -> None:
        """Safe stop first after a failure or Ctrl-C (/pbn/halt = true), kill hung nodes, stop the
        rest in order, then keep the monitor's log and diagnostics and shut rclpy down."""
        if (self.failure or self.interrupted) and self.procs:
            self.mon.halt()
            self._spin_for(0.1, timeout=0.02)
        for p in self.hung:  # a hung node cannot take SIGINT: kill it at once
            p.p.kill()
        stop_in_order(self.procs)  # (our handler only sets a flag: a second Ctrl-C cannot orphan nodes)
        self.total_wall = time.perf_counter() - self.t_wall
        self.mon.collect()  # what arrived since the loop's last look
        self.log, self.diagnostics = self.mon.log(), dict(self.mon.diagnostics)
        self.forged = dict(self.mon.forged)
        if self.forged:
            print("[pbn] warning: ignored /diagnostics statuses not signed with this run's key (another process "
                  "on the domain, or a node started without the key): "
                  + ", ".join(f"{k} x{v}" for k, v in sorted(self.forged.items())), file=sys.stderr, flush=True)
        self.insertion_wall = self.mon.insertion_wall_time_s
        self._close_ros()
        self.tmp.cleanup()
        self.domain.release()

    def result(self) -> GraphResult:
        """Metrics (from the bag when recorded, else from the monitor's log) written with the
        figures (and report.html when recorded) to `out`; the table and the timing line printed.
        GraphError saying why (e.g. every pose rejected by the gate, with the nodes' counts) if a
        run that was neither interrupted nor failed produced no control steps."""
        metrics, result, bag_run = self._from_bag() if self.record is not None else self._from_monitor()
        if metrics is None:
            if self.failure or self.interrupted:
                return GraphResult({}, result)
            from .analysis import no_steps_reason

            raise GraphError(no_steps_reason(self.cfg, self.diagnostics))
        self._check_whole(metrics)
        metrics["graph"] = self._graph_metrics(result)
        runs = [bag_run] if bag_run is not None else []
        done = write_outputs(self.out, metrics, [result], labels=[r.label for r in runs], figures=self.figures,
                             html_runs=runs)
        timing = timing_line(self.clock, self.diagnostics.get(NODE_NAMES["sim"], {}))
        show(metrics, done, [timing] if timing else [])
        return GraphResult(metrics, result)

    # ---------------------------------------------------------------- helpers
    def _banner(self) -> str:
        env, g = self.env, self.cfg.graph
        clock = "sim (lockstep)" if self.clock == "sim" else "wall (real time)"
        fifo = f", SCHED_FIFO {g.realtime_priority} on the control chain" if self.clock == "wall" and g.realtime_priority else ""
        source = {"picked": "picked for this run", "ROS_DOMAIN_ID": "from the environment's ROS_DOMAIN_ID"}.get(
            self.domain.source, f"from {self.domain.source}")
        ns = f"namespace {g.namespace}" if g.namespace else "no namespace"
        return (f"[pbn] {self.cfg.name}: {len(self.specs)} processes, ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']} ({source}), "
                f"{ns}, discovery {env['ROS_AUTOMATIC_DISCOVERY_RANGE']}, clock {clock}{fifo}")

    def _foxglove_missing(self) -> list[str]:
        """With --foxglove: the live view's bridge until it reads the latched topics (its server
        listens by then), so that a viewer that connects at once sees the whole insertion."""
        if self.foxglove is None:
            return []
        from pbn_foxglove.node import NODE_NAME
        from pbn_interfaces_py.namespace import endpoint_name
        from pbn_interfaces_py.topics import REFERENCE_PATH

        ns = self.cfg.graph.namespace or "/"
        subs = self.mon.get_subscriptions_info_by_topic(endpoint_name(REFERENCE_PATH.name))
        if any(i.node_name == NODE_NAME and i.node_namespace == ns for i in subs):
            return []
        return [f"the live view's bridge ({NODE_NAME} not subscribed to {REFERENCE_PATH.name})"]

    def _add_foxglove(self) -> None:
        from pbn_foxglove.endpoint import exposure_warning

        self.specs.append(foxglove_spec(self.foxglove, self.cfg.graph.namespace))
        print(f"[pbn] live view: {self.foxglove.url} (Foxglove: Open connection -> Foxglove WebSocket)", flush=True)
        if exposure_warning(self.foxglove):
            print(f"[pbn] {exposure_warning(self.foxglove)}", file=sys.stderr, flush=True)

    def _init_ros(self) -> None:
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from pbn_ros.node import make_executor

        from .monitor import HeartbeatThread, Monitor

        # Ctrl-C must reach us as KeyboardInterrupt (to stop the graph in order), not shut rclpy down;
        # SIGTERM (e.g. from a supervisor) and SIGHUP (the terminal closed) are treated the same way
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.stop_request = _StopRequest()
        self.prev_signals = {s: signal.signal(s, self.stop_request) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
        self.statuses = pbn_statuses(self.cfg) + (("pbn_recorder",) if self.record is not None else ())
        self.mon = Monitor(self.cfg, recording=self.record is not None, statuses=self.statuses,
                           key=load_key(self.env))
        self.beat = HeartbeatThread(self.mon, self.cfg.graph.realtime_priority if self.clock == "wall" else 0)
        self.ex = make_executor()
        self.ex.add_node(self.mon)

    def _close_ros(self) -> None:
        import rclpy

        self.beat.close()
        self.mon.destroy_node()
        rclpy.try_shutdown()
        for s, handler in self.prev_signals.items():
            signal.signal(s, handler)

    def _spin_for(self, seconds: float, timeout: float = 0.05, then=None) -> None:
        """Spin the monitor for `seconds` (at least once), calling `then()` after each spin."""
        end = time.monotonic() + seconds
        while True:
            self.ex.spin_once(timeout_sec=timeout)
            self.beat.alive()
            if then is not None:
                then()
            if time.monotonic() >= end:
                return

    def _where(self) -> str:
        ns = self.cfg.graph.namespace
        return f"ROS_DOMAIN_ID={self.env['ROS_DOMAIN_ID']}" + (f" under namespace {ns}" if ns else "")

    def _names_here(self) -> list[str]:
        """The node names on the domain in our namespace (another namespace's graph is no concern:
        its names never meet ours, pbn_interfaces_py.namespace)."""
        ns = self.cfg.graph.namespace or "/"
        return [n for n, n_ns in self.mon.get_node_names_and_namespaces() if n_ns == ns]

    def _check_domain_empty(self, seconds: float = 0.3) -> None:
        """GraphError if nodes of a pbn graph are already on our domain and namespace (another
        machine's, or one not started by pbn run): two graphs there would drive each other."""
        self._spin_for(seconds)
        ours = set(NODE_NAMES.values()) - {NODE_NAMES[r] for r in self.cfg.graph.external}
        there = sorted(set(self._names_here()) & ours)
        if there:
            raise GraphError(f"{self._where()} already has pbn nodes ({', '.join(there)}): another graph runs there; "
                             "stop it, or choose another domain (--domain, graph.domain_id) or namespace (--namespace)")

    def _check_no_twins(self) -> None:
        """GraphError if a node name of our graph appears twice in our namespace (discovery is
        complete by now): a second graph, or an impostor, on this domain."""
        names = self._names_here()
        twins = sorted({n for n in NODE_NAMES.values() if names.count(n) > 1})
        if twins:
            raise GraphError(f"{self._where()} has two nodes named {', '.join(twins)}: another graph (or an "
                             "impostor) runs there; stop it, or choose another domain (--domain, graph.domain_id) "
                             "or namespace (--namespace)")

    def _dead(self) -> Proc | None:
        return next((p for p in self.procs if p.p.poll() is not None), None)

    def _progress(self, bar) -> None:
        if self.mon.last_t > self.last_t:
            self.last_t, self.last_progress = self.mon.last_t, time.monotonic()
            bar.set_postfix_str(f"depth {self.last_t * self.cfg.needle.v1:.1f} mm, |r| = {self.mon.last_err:.3f} mm",
                                refresh=False)
            bar.update(min(round(self.last_t, 2), bar.total) - bar.n)  # redraws at most every mininterval

    def _finished(self) -> bool:
        """True when the sim exited 0 (or, with an external sim, the last step arrived); GraphError
        if any node died."""
        sim = self.sim_proc
        if sim is not None and sim.p.poll() is not None and sim.p.returncode == 0:
            return True
        dead = self._dead()
        if dead is not None and dead is sim and sim.p.returncode == 0:
            return True  # (it finished between the two looks: not a death)
        if dead is not None:
            raise GraphError(f"node '{dead.spec.role}' died with exit code {dead.p.returncode} "
                             f"at t = {max(self.last_t, 0):.2f} s (see its log lines above)")
        return sim is None and self.last_t >= self._last_step_t

    @property
    def _last_step_t(self) -> float:
        """A tip pose stamped at least this late (s) is the run's last step's."""
        return self.cfg.sim.duration - self.cfg.sim.dt * 1.5

    def _drain(self) -> None:
        """Take what is still in flight once the sim finished: DRAIN_S, then until the last step's
        tip pose is in (a starved monitor can be many steps behind the graph), unless nothing new
        comes for DRAIN_IDLE_S, at most DRAIN_MAX_S (a log still without its end: `result`)."""
        self._spin_for(DRAIN_S, then=self.mon.collect)
        last_step = self._last_step_t
        start = heard = time.monotonic()
        seen = self.mon.last_t
        while self.mon.last_t < last_step:
            now = time.monotonic()
            if now - heard > DRAIN_IDLE_S or now - start > DRAIN_MAX_S:
                break
            self._spin_for(0.05, then=self.mon.collect)
            if self.mon.last_t > seen:
                seen, heard = self.mon.last_t, time.monotonic()
        self.last_t = max(self.last_t, self.mon.last_t)

    def _check_whole(self, metrics: dict) -> None:
        """GraphError if a run that finished has a log without its end (the bag's, or the monitor's
        without --record): metrics of part of a run would be wrong, not just short."""
        if self.failure or self.interrupted:
            return
        got, want = metrics["sim_time_s"], self.cfg.sim.duration
        if got < want - 1.5 * self.cfg.sim.control_period:
            where = f"the bag {self.record}" if self.record is not None else "pbn run's monitor"
            raise GraphError(f"the sim ran {want:g} s but {where} holds the steps up to t = {got:.3f} s only (its "
                             f"readers fell behind and lost the end: a starved machine?); no metrics written")

    def _check_heartbeats(self, now: float) -> None:
        timeout = self.cfg.safety.heartbeat_timeout
        for name in self.statuses:
            silent = now - self.mon.heard.get(name, now)
            if silent > timeout:
                role = ROLE_OF_STATUS[name]
                self.hung.extend(p for p in self.procs if p.spec.plays(role))
                raise GraphError(f"node '{role}' hung: no heartbeat on /diagnostics for {silent:.1f} s "
                                 f"(safety.heartbeat_timeout = {timeout:g} s) at t = {max(self.last_t, 0):.2f} s")

    def _check_stall(self) -> None:
        stall = self.cfg.graph.stall_timeout
        if self.clock == "sim" and time.monotonic() - self.last_progress > stall:
            raise GraphError(f"lockstep stalled at t = {max(self.last_t, 0):.2f} s (received {self.mon.received()}): "
                             f"no new tip pose for {stall:g} s")

    def _check_not_halted(self) -> None:
        """GraphError if the insertion ended halted, by the supervisor's word or by the actuator's
        own (its latch's reason on /diagnostics, e.g. its targets deadline): said as it happened."""
        d = self.mon.diagnostics
        safety, actuator = d.get("safety", {}), d.get(NODE_NAMES["sim"], {})
        own = actuator.get("halt_reason") if actuator.get("halted") == 1 else None
        if safety.get("state") == "halted" or own:
            why = safety.get("message", "?") if safety.get("state") == "halted" else "the supervisor saw no halt"
            raise GraphError(f"the insertion ended HALTED: {why}" + (f"; the actuator: {own}" if own else "")
                             + " (the segments held; see /diagnostics and the log)")

    def _from_monitor(self):
        """(metrics, RunResult, None) from the monitor's log; Nones if no step was logged."""
        if len(self.log["t"]) <= 1:
            return None, None, None
        est = self.diagnostics.get("estimator")
        result = RunResult(self.cfg, self.path, self.log, self.insertion_wall,
                           count_steps(self.cfg, float(self.log["t"][-1])),
                           {k: est[k] for k in ESTIMATOR_KEYS if k in est} if est else None)
        return compute_metrics(result), result, None

    def _from_bag(self):
        """(metrics, RunResult, analysis.Run) of the recorded run, from its bag; Nones if unreadable."""
        from .analysis import load_run

        bag, rec = self.record, next((p for p in self.procs if p.spec.role == RECORDER), None)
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
        return dict(run.metrics), run.result, run

    def _graph_metrics(self, result: RunResult) -> dict:
        """metrics.json's `graph` key. insertion_wall_s: the insertion's wall time as the monitor
        measured it live (the top-level insertion_wall_time_s is the bag's when recorded: the
        same quantity); total_wall_time_s: from starting the processes to the last one stopped."""
        return {"clock": self.clock, "control_steps": len(result.log["t"]), "interrupted": self.interrupted,
                "failure": self.failure, "diagnostics": self.diagnostics, "forged_statuses": self.forged,
                "insertion_wall_s": self.insertion_wall,
                "total_wall_time_s": self.total_wall}


def run_graph(cfg: RunConfig, *, out: Path, duration: float | None = None, quiet: bool = False,
              figures: bool = True, clock: str = "sim", record: Path | None = None, foxglove: Endpoint | None = None,
              argv: list[str] | None = None, domain: int | None = None, namespace: str | None = None) -> GraphResult:
    """Run the graph (GraphRun(...).run()); the metrics are also written to out/metrics.json."""
    return GraphRun(cfg, out=out, duration=duration, quiet=quiet, figures=figures, clock=clock, record=record,
                    foxglove=foxglove,
                    argv=argv, domain=domain, namespace=namespace).run()
