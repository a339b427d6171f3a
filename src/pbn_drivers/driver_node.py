"""driver node: any ActuatorDriver under the graph's topic contract (real time, `--clock wall`).

Parameters: `driver` (`module:Class`, default the simulation `pbn_sim.sim_driver:SimDriver`),
`driver.*` (passed to the driver's constructor), `needle` (insertion speed), `limits` (the
last-line offset and rate limits), `step.control_period` and `step.duration` (s), `command_timeout` (s),
`driver_timeout` (s: a driver call lasting longer is a fault). A simulated driver reads the
config sections it needs through `GraphContext`.

Every driver call runs on the driver's own thread (`DriverWorker`), never on the executor, so
a slow device cannot delay a halt, the stale-command stop or /diagnostics. Every control period
(control_period, on the wall clock) that thread writes the newest targets, calls
driver.update(dt), reads the measured offsets and publishes /joint_states (and, for a simulated
driver, /pbn/tip_pose_true). Stamps are the time since /pbn/start, the time base of the
simulation, so bags from the rig and from the sim line up. Targets from
/segment_controller/commands pass the last-line limits: the offset box when they come, then on
the worker, each period, the rate relative to the targets the last period wrote, kept within
reach of the measured offsets (pbn_drivers.limits; the measured offsets before the first write
and after a stop).
The insertion runs at needle.v1 from /pbn/start until `duration`. It waits (segments held) for
the first command; once commands have flowed, none for `command_timeout` (a hung controller, a
cut link) is a halt of its own, announced on /pbn/halt, and so is pbn run's signed heartbeat
silent for safety.orchestrator_timeout. Every halt is sticky (pbn_ros.halt): only the safety
supervisor's signed resume ends it. A driver call stuck beyond `driver_timeout` or a DriverError ends the process with
exit code 1, and `pbn run` then halts and stops the graph.
"""

from __future__ import annotations

import json

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.step_params import StepParams
from pbn_ros import msgs
from pbn_ros.halt import HaltFollower
from pbn_ros.node import publisher, run_node, subscription
from pbn_ros.ros_params import declare_config
from pbn_safety.config import SafetyConfig

from .driver import load_driver
from .driver_worker import DriverWorker
from .limits import LastLineLimits

DEFAULT_DRIVER = "pbn_sim.sim_driver:SimDriver"



class GraphContext:
    """What a simulated driver's `from_graph` reads: the node's config sections, declared as ROS
    parameters on first use (`config("sim", SimConfig)`), and its `step` parameters."""

    def __init__(self, node: rclpy.node.Node):
        self.node = node
        self.sections: dict[str, object] = {}

    def config(self, section: str, cls):
        """The validated section, declared on the node the first time it is asked for."""
        if section not in self.sections:
            self.sections[section] = declare_config(self.node, section, cls)
        return self.sections[section]

    @property
    def step(self) -> StepParams:
        """The node's `step.*` parameters (initial_state, control_period, ...)."""
        return self.node.step


class DriverNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__(tp.NODE_NAMES["sim"], **kwargs)
        self.graph_context = GraphContext(self)  # (the sections a simulated driver reads too)
        self.needle = self.graph_context.config("needle", NeedleParams)
        self.limits = declare_config(self, "limits", LastLineLimits)
        self.step = declare_config(self, "step", StepParams)
        self.period, self.duration = self.step.control_period, self.step.duration
        self.command_timeout = float(self._param("command_timeout", 0.2))
        spec = str(self._param("driver", DEFAULT_DRIVER))
        # driver.* parameters: whatever the params file / command line gives (declared here so
        # that they are visible with their values)
        params = {k[len("driver."):]: self.declare_parameter(k, p.value).value
                  for k, p in self._parameter_overrides.items() if k.startswith("driver.")}
        if "params_json" in params:
            params.update(json.loads(params.pop("params_json")))
        self.driver = load_driver(spec, params, self.graph_context)
        self.driver_timeout = float(self._param("driver_timeout", 1.0))
        self.k, self.n = 0, int(round(self.duration / self.period))
        self.started = self.done = self.halted = False
        self.stale = True
        self.last_cmd_k: int | None = None
        self.counts = {"commands": 0, "clamped": 0, "rejected": 0, "stale_events": 0}
        self.exit_code = 0
        self.pub_js = publisher(self, tp.JOINT_STATES)
        self.pub_true = publisher(self, tp.TIP_POSE_TRUE)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.linger_for = (self.pub_js, self.pub_true)  # acknowledged before exit (pbn_ros.node._linger)
        self.JS = msgs.msg_class(tp.JOINT_STATES)
        self.Pose = msgs.msg_class(tp.TIP_POSE_TRUE)
        # every driver call happens on the worker's thread (connect and enable too), never here
        self.worker = DriverWorker(self.driver, self.period, self.needle.v1, self.on_state, self.on_fault,
                                   limit=self._slew)
        self.S = self.worker.start()
        subscription(self, tp.SEGMENT_COMMANDS, self.on_command)
        subscription(self, tp.START, self.on_start)
        safety = declare_config(self, "safety", SafetyConfig)
        self.halt = HaltFollower(self, self.on_halt, heartbeat_timeout=safety.orchestrator_timeout, announce=True)
        self.create_timer(1.0, self.publish_diagnostics)
        self.create_timer(0.05, self.watchdog)

    def _param(self, name: str, default):
        """A parameter of this node, declared on first use."""
        if not self.has_parameter(name):
            self.declare_parameter(name, default)
        return self.get_parameter(name).value

    # ------------------------------------------------------------------ inputs (executor thread)
    def on_start(self, _msg) -> None:
        if not self.started:
            self.started = True
            self.publish_state(0, self.S, self.worker.pose)  # (read on the driver's thread in start())
            self.halt.arm()
            self.worker.begin_periods()

    def on_halt(self, halted: bool, reason: str) -> None:
        """The halt latch changed (pbn_ros.halt): a halt stops the insertion and holds the segments
        until the supervisor's signed resume."""
        self.halted = halted
        if halted:
            self.get_logger().error(f"HALT at step {self.k}: {reason}; insertion stopped, segments held")
        else:
            self.get_logger().info(f"resume at step {self.k} (granted by the safety supervisor)")
        self._apply_speed()

    def on_command(self, msg) -> None:
        try:
            S_cmd = msgs.read_segment_command(msg)
        except ValueError:
            S_cmd = (float("nan"),) * 4
        # into the box now; the rate limit is the worker's, per period (DriverWorker.limit)
        S, clamped = self.limits.box(S_cmd)
        if S is not None and not self.halted:  # (while halted: checked, counted, not posted)
            self.worker.post_goal(S)
        if S is None:
            self.counts["rejected"] += 1
            return
        self.counts["commands"] += 1
        self.counts["clamped"] += clamped
        self.last_cmd_k = self.k
        if self.stale:
            self.stale = False
            self._apply_speed()

    def _slew(self, goal, written, measured):
        """The worker's per-period last line: the goal approached from the targets written last
        (the measured offsets before any and after a stop), that reference pulled to within
        limits.lag_periods periods of motion of the measured offsets (pbn_drivers.limits)."""
        return self.limits.guard(goal, measured, written, self.period)

    def _apply_speed(self) -> None:
        self.worker.set_running(self.started and not self.halted and not self.stale and not self.done)

    def watchdog(self) -> None:
        """Stale commands stop the insertion; a driver call that lasts beyond driver_timeout ends
        the run (exit 1: pbn run then commands the safe stop and names this node)."""
        if self.done:
            return
        if (self.started and not self.stale
                and (self.last_cmd_k is None or (self.k - self.last_cmd_k) * self.period > self.command_timeout)):
            self.stale = True
            self.counts["stale_events"] += 1
            self._apply_speed()
            # the commands had been flowing: a hung controller or a cut link, not a slow start
            self.halt.halt(f"no segment command for {self.command_timeout:g} s (command_timeout)")
        busy = self.worker.busy_for()
        if busy > self.driver_timeout:
            self.get_logger().error(f"driver fault: a driver call has not returned for {busy:.2f} s "
                                    f"(driver_timeout = {self.driver_timeout:g} s): check the device and its link")
            self.exit_code, self.done = 1, True

    # ------------------------------------------------------------------ the period (worker thread)
    def on_state(self, k: int, S, pose) -> None:
        self.S = S
        self.k = k
        self.publish_state(k, S, pose)
        if k >= self.n:  # the end: the driver stops for good, no period after this one
            self.done = True
            self.worker.finish()
            self.publish_diagnostics()

    def on_fault(self, exc: Exception) -> None:
        self.get_logger().error(f"driver fault: {exc}")
        self.exit_code, self.done = 1, True

    def publish_state(self, k: int, S, pose) -> None:
        ns = int(round(k * self.period * 1e9))
        js = msgs.fill_joint_state(self.JS(), S, ns)
        if pose is not None:
            self.pub_true.publish(msgs.fill_pose(self.Pose(), pose[0], pose[1], ns))
        self.pub_js.publish(js)

    def publish_diagnostics(self) -> None:
        level = 2 if self.exit_code else 1 if (self.halted or (self.stale and self.started)) else 0
        w = self.worker
        msgs.publish_diagnostics(self.pub_diag, self, tp.NODE_NAMES["sim"], level,
                               f"driver {type(self.driver).__name__}, step {self.k}/{self.n}"
                               + (f", HALTED ({self.halt.latch.reason})" if self.halted
                                  else ", stale" if self.stale and self.started else ""),
                               {"step": self.k, "steps": self.n, "clock_mode": "wall",
                                **self.halt.latch.log(), "halt_reason": self.halt.latch.reason,
                                **self.counts, "slewed": w.slewed, "driver_writes": w.writes, "driver_overruns": w.overruns,
                                "driver_busy_s": w.busy_for()})

    def destroy_node(self) -> None:
        try:
            if not self.worker.close():
                self.get_logger().error("the driver did not stop within 2 s (a call is stuck); the process exit "
                                        "releases the device")
        finally:
            super().destroy_node()


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = DriverNode


def main(args=None) -> None:
    run_node(DriverNode, args)


if __name__ == "__main__":
    main()
