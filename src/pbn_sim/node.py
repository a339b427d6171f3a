"""needle_sim node: the plant as the graph's actuator + ground truth (a lab replaces it with its driver).

Parameter clock_mode: "sim" (lockstep, below) or "wall" (real time: a timer at the control
period advances the plant with the newest targets held; a period whose targets did not arrive
in time is counted as late; the round trip from its state publish to the targets answering it
is measured and reported on /diagnostics as latency_p50/p99/max_ms).
In lockstep it reports the wall time per control step (step_wall_p50/p99/mean_ms) instead.
Real time is safe as a rig's driver is (pbn_ros.halt, pbn_safety.config): the halt is sticky
until the supervisor's signed resume; the sim inserts nothing before the first targets; it halts
by itself when the newest targets answer a state older than safety.targets_timeout, after
safety.max_late_periods late periods in a row or more than safety.max_late_fraction of the last
that many late (WARNed in the log each second before; pbn_safety.late_periods), and when
pbn run's signed heartbeat is silent for safety.orchestrator_timeout. Every target passes the
driver node's last-line limits (pbn_drivers.limits).

Lockstep (sim time): on /pbn/start it publishes step 0; then, for the segment targets of the
current step (/pbn/segment_targets, the stamped twin of /segment_controller/commands), it
realises the offsets, integrates the plant for one control period (several RK4 steps of sim.dt
with the offsets held) and publishes the next state: /clock, /joint_states, /pbn/tip_pose_true,
plus /pbn/realised_command for the period just simulated. It exits after sim.duration.

The plant is the `plant` section's true needle (`pbn_sim.plant_config`, by default the model
`needle`), as in the in-process loop: its actuator model takes the accepted targets to the offsets
the segments hold, one plant step at a time, and /joint_states reports those. The last-line rate
limit is relative to the last accepted targets (the ros2_control norm; they are the held offsets
without an actuator model). The layers' depth is the arc length inserted (v1 times the plant
steps not halted).
"""

from __future__ import annotations

import time

import rclpy.node

from pbn_drivers.limits import LastLineLimits
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import NeedleParams, project
from pbn_interfaces_py.rotations import rotation
from pbn_interfaces_py.step_params import StepParams
from pbn_ros import msgs
from pbn_ros.halt import HaltFollower
from pbn_ros.node import publisher, run_node, subscription
from pbn_ros.ros_params import declare_config
from pbn_safety.config import SafetyConfig
from pbn_safety.late_periods import LatePeriods

from .disturbance import Disturbance
from .config import SimConfig
from .plant_config import PlantConfig


def summary_ms(samples_ns: list[int]) -> dict[str, float]:
    """p50, p99, max and mean (ms) of durations in ns; NaN for no samples."""
    if not samples_ns:
        return dict.fromkeys(("p50", "p99", "max", "mean"), float("nan"))
    v = sorted(samples_ns)

    def at(q: float) -> float:
        return v[min(len(v) - 1, int(q * len(v)))] * 1e-6

    return {"p50": at(0.5), "p99": at(0.99), "max": v[-1] * 1e-6, "mean": sum(v) / len(v) * 1e-6}


class NeedleSimNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__(tp.NODE_NAMES["sim"], **kwargs)
        self.needle = declare_config(self, "needle", NeedleParams)
        self.sim = declare_config(self, "sim", SimConfig)
        self.limits = declare_config(self, "limits", LastLineLimits)  # the driver node's, the same rule
        self.target_counts = {"clamped_targets": 0, "rejected_targets": 0}
        truth = declare_config(self, "plant", PlantConfig)
        truth.check(self.needle, self.sim.dt)
        self.plant = truth.plant(self.needle, declare_config(self, "disturbance", Disturbance))
        self.inserted_steps = 0  # plant steps not halted: the depth inserted is v1 dt times this
        step = declare_config(self, "step", StepParams)
        self.x = step.initial_state
        self.every = self.sim.control_every
        self.mode = step.clock_mode
        self.pending = None          # wall mode: newest targets (stamp, S) not yet applied
        self.sent_at: dict[int, int] = {}   # stamp -> wall ns when the state was published
        self.latencies: list[int] = []      # pose -> targets, ns
        self.step_walls: list[int] = []     # lockstep: wall ns from one step's targets to the next's
        self.last_advance_ns: int | None = None
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.pub_markers = publisher(self, tp.NEEDLE_MARKERS)
        self.trail: list = []
        self.diag_timer = self.create_timer(1.0, self.publish_diagnostics)
        self.S = self.targets = tuple(self.sim.initial_offsets)  # the segments' offsets, the last accepted targets
        self.actuator = truth.actuator(self.sim.dt, self.S)
        self.k, self.n = 0, self.sim.steps
        self.started = self.done = False
        self.exit_code = 0
        self.pub_clock = publisher(self, tp.CLOCK)
        self.pub_js = publisher(self, tp.JOINT_STATES)
        self.pub_true = publisher(self, tp.TIP_POSE_TRUE)
        self.pub_real = publisher(self, tp.REALISED_COMMAND)
        self.linger_for = (self.pub_clock, self.pub_js, self.pub_true, self.pub_real)  # (pbn_ros.node._linger)
        self.sub_cmd = subscription(self, tp.SEGMENT_TARGETS, self.on_targets)
        self.sub_start = subscription(self, tp.START, self.on_start)
        self.halted, self.halted_steps = False, 0
        safety = declare_config(self, "safety", SafetyConfig)
        # real time: halt when the newest targets answer a state older than this (ns): a hung or
        # starved controller, or a loop that has slid that far behind
        self.targets_timeout_ns = int(round(safety.targets_timeout * 1e9))
        self.answered_ns = -1  # the newest stamp any targets answered (-1: none yet)
        self.start_timeout_ns = max(self.targets_timeout_ns, 1_000_000_000)
        self.waiting_steps = 0  # plant steps held at the start, before the first targets
        self.late_reported = 0
        self.late_rule = LatePeriods(safety.max_late_periods, safety.max_late_fraction)
        self.halt = HaltFollower(self, self.on_halt, announce=True,
                                 heartbeat_timeout=safety.orchestrator_timeout if self.mode == "wall" else None)
        self.last_publish = None
        self.timer = self.create_timer(0.25, self.check_resend)
        self.msgs = {t.name: msgs.msg_class(t) for t in (tp.CLOCK, tp.JOINT_STATES, tp.TIP_POSE_TRUE, tp.REALISED_COMMAND)}

    def on_halt(self, halted: bool, reason: str) -> None:
        """The halt latch changed (pbn_ros.halt): while halted the insertion stops (v1 = 0: the tip
        does not move) and the segments hold their offsets; new targets are ignored until the
        supervisor's signed resume."""
        self.halted = halted
        self.pending = None
        self.late_rule.reset()
        self.answered_ns = self.t_ns()  # (after a resume the targets' age counts from now)
        where = f"at step {self.k} (t = {self.k * self.sim.dt:.3f} s)"
        if self.halted:  # (rclpy: one severity per logging call site)
            self.get_logger().error(f"HALT {where}: {reason}; inserting stopped, segments held")
        else:
            self.get_logger().info(f"resume {where} (granted by the safety supervisor)")

    def t_ns(self) -> int:
        return int(round(self.k * self.sim.dt * 1e9))

    def on_start(self, _msg) -> None:
        if not self.started:
            self.started = True
            self.publish_state(rates=(0.0,) * 4)
            if self.mode == "wall":
                self.halt.arm()
                self.tick_timer = self.create_timer(self.every * self.sim.dt, self.tick)

    def publish_diagnostics(self) -> None:
        if self.trail:
            self.pub_markers.publish(msgs.line_marker_array(self.trail, "needle", (0.0, 0.45, 0.85, 1.0)))
        lat, sw = summary_ms(self.latencies), summary_ms(self.step_walls)
        late_now, self.late_reported = self.late_rule.late - self.late_reported, self.late_rule.late  # since the last report
        if late_now and not self.halted:
            self.get_logger().warning(f"{late_now} late control periods in the last second (at most "
                                      f"{self.late_rule.run_max} in a row; a halt at safety.max_late_periods = {self.late_rule.max_run} in a row or "
                                      f"more than {self.late_rule.max_fraction:g} of them late)")
        level = 2 if self.halted else 1 if late_now else 0
        msgs.publish_diagnostics(self.pub_diag, self, tp.NODE_NAMES["sim"], level,
                               (f"HALTED ({self.halt.latch.reason}), " if self.halted else "")
                               + (f"{late_now} late periods in the last second, " if late_now else "")
                               + f"step {self.k}/{self.n}, {self.mode} clock", {
                                   "step": self.k, "steps": self.n, "clock_mode": self.mode,
                                   **self.halt.latch.log(), "halt_reason": self.halt.latch.reason,
                                   "halted_steps": self.halted_steps, "start_wait_steps": self.waiting_steps,
                                   "late_periods": self.late_rule.late, "late_consecutive_max": self.late_rule.run_max,
                                   "latency_samples": len(self.latencies),
                                   **self.target_counts,
                                   "latency_p50_ms": lat["p50"], "latency_p99_ms": lat["p99"],
                                   "latency_max_ms": lat["max"], "step_wall_p50_ms": sw["p50"],
                                   "step_wall_p99_ms": sw["p99"], "step_wall_mean_ms": sw["mean"]})

    def check_resend(self) -> None:
        """Lockstep: if the command for the current step does not come, publish the step again.

        DDS may drop the very first messages of a writer whose readers it has not matched yet;
        every downstream node ignores a stamp it has already processed, so a re-send is safe."""
        if self.mode == "sim" and self.started and not self.done and self.last_publish is not None:
            now = self.get_clock().now().nanoseconds
            if now - self.last_publish[0] > 1_000_000_000:
                self.get_logger().warning(f"no segment command for step {self.k} after 1 s: re-sending it")
                self.publish_state(self.last_publish[1])

    def publish_state(self, rates) -> None:
        self.last_publish = (self.get_clock().now().nanoseconds, rates)
        ns = self.t_ns()
        self.sent_at.setdefault(ns, self.last_publish[0])
        x = self.x
        # the pose first: the next node of the lockstep chain waits for it (each publish costs
        # ~35 us + ~33 us per reader), the joint states next (the LLC needs them later), /clock
        # only if someone listens
        self.pub_true.publish(msgs.fill_pose(self.msgs[tp.TIP_POSE_TRUE.name](), x[:3], rotation(*x[3:6]), ns))
        self.pub_js.publish(msgs.fill_joint_state(self.msgs[tp.JOINT_STATES.name](), self.S, ns, rates))
        if self.pub_clock.wanted():
            clock = self.msgs[tp.CLOCK.name]()
            msgs.ns_to_stamp(ns, clock.clock)
            self.pub_clock.publish(clock)
        if not self.trail or (x[0] - self.trail[-1][0]) ** 2 + (x[1] - self.trail[-1][1]) ** 2 > 0.25:
            self.trail.append((x[0], x[1], x[2]))  # a point every 0.5 mm of tip travel (mm)

    def on_targets(self, msg) -> None:
        """The allocator's stamped targets: lockstep steps on those of the current step (others are
        duplicates); wall mode keeps the newest for the next tick."""
        ns = msgs.stamp_to_ns(msg.header.stamp)
        if not self.started or self.done:
            return
        sent = self.sent_at.pop(ns, None)
        if sent is not None:
            self.latencies.append(self.get_clock().now().nanoseconds - sent)
        if self.mode == "wall":
            if self.pending is None or ns > self.pending[0]:
                self.pending = (ns, msgs.joint_positions_or_nan(msg))
            if ns <= self.t_ns():  # (a stamp ahead of the sim answers no state of it)
                self.answered_ns = max(self.answered_ns, ns)
            return
        if ns != self.t_ns() or self.halted:
            return
        S = self.within_limits(msgs.joint_positions_or_nan(msg))
        if S is None:
            return  # (the step waits for valid targets; the allocator's come too)
        now = time.perf_counter_ns()
        if self.last_advance_ns is not None:
            self.step_walls.append(now - self.last_advance_ns)
        self.last_advance_ns = now
        self.advance(S)

    def tick(self) -> None:
        """Wall mode: one control period of real time has passed."""
        if self.done:
            return
        if not self.halted and self.answered_ns < 0:  # no targets yet: the chain is starting up
            self.waiting_steps += self.every
            if self.t_ns() > self.start_timeout_ns:
                self.halt.halt(f"no segment targets within {self.start_timeout_ns * 1e-9:g} s of the start")
            self.advance(self.S, halted=True)  # (hold, do not insert)
            return
        reason = None if self.halted else self.deadline_missed()
        if reason:
            self.halt.halt(reason)
        if self.halted:
            self.pending = None
            self.advance(self.S, halted=True)
            return
        S = self.pending[1] if self.pending is not None else self.targets  # else hold the last targets
        self.pending = None
        S = self.within_limits(S) or self.targets
        for old in [s for s in self.sent_at if s < self.t_ns() - 10 * self.every * int(self.sim.dt * 1e9)]:
            del self.sent_at[old]
        self.advance(S)

    def deadline_missed(self) -> str | None:
        """Count this period late if its targets did not come in time; the reason to halt if the
        late periods broke safety.max_late_periods / max_late_fraction (pbn_safety.late_periods),
        or if the newest targets answer a state older than safety.targets_timeout (a hung,
        starved or too slow controller)."""
        # late: the targets answering the last published pose did not arrive in time
        reason = self.late_rule.step(self.pending is None or self.pending[0] < self.t_ns())
        if reason:
            return reason
        age = self.t_ns() - self.answered_ns
        if age > self.targets_timeout_ns:
            return (f"the newest segment targets answer a state {age * 1e-9:.3f} s old (safety.targets_timeout = "
                    f"{self.targets_timeout_ns * 1e-9:g} s): a controller hung, starved or too slow")
        return None

    def within_limits(self, S_cmd):
        """Targets clamped to the offset bounds and the rate per control period from the last
        accepted targets (pbn_drivers.limits, as on the rig); None for non-finite or malformed ones. Counted."""
        S, clamped = self.limits.apply(S_cmd, self.targets, self.every * self.sim.dt)
        if S is None:
            self.target_counts["rejected_targets"] += 1
        else:
            self.target_counts["clamped_targets"] += clamped
        return S

    def advance(self, S, halted: bool = False) -> None:
        """Drive the segments toward targets S (mm) and integrate one control period (halted:
        time passes, the tip and the segments do not move)."""
        ns, S_start, self.targets = self.t_ns(), self.S, S
        v = (0.0, 0.0)  # the realised commands at the period's start
        for j in range(self.every):
            if self.k >= self.n:
                break
            if not halted:
                v = self.plant_step(S, first=j == 0) or v
            elif self.halted:  # (not while waiting for the first targets)
                self.halted_steps += 1
            self.k += 1
        real = msgs.fill_command(self.msgs[tp.REALISED_COMMAND.name](), *v, self.needle.v1, ns)
        rates = tuple((a - b) / (self.every * self.sim.dt) for a, b in zip(self.S, S_start))
        self.publish_state(rates)  # the final state too: it holds the last step's segment offsets
        if self.pub_real.wanted():  # (after the state, which the chain waits for)
            self.pub_real.publish(real)
        if self.k >= self.n:
            self.publish_diagnostics()
            self.done = True

    def plant_step(self, S_target, first: bool) -> tuple[float, float] | None:
        """One plant step of sim.dt at step k: the actuator toward the targets, then eq. (1) with
        the offsets it holds (projected by the true needle, eq. 9); the realised commands at the
        step's start (eq. 10) if `first`."""
        S = self.actuator.step(S_target)
        if first or S != self.S:
            self.S, self.delta = S, project(S, self.plant.params.offset_ref)
        dt = self.sim.dt
        t, depth = self.k * dt, self.needle.v1 * (self.inserted_steps * dt)
        v = self.plant.commands(t, *self.delta, depth=depth) if first else None
        self.x = self.plant.step(t, self.x, *self.delta, dt, depth=depth)
        self.inserted_steps += 1
        return v


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = NeedleSimNode


def main(args=None) -> None:
    run_node(NeedleSimNode, args)


if __name__ == "__main__":
    main()
