"""driver node: any ActuatorDriver under the graph's topic contract (real time, `--clock wall`).

Parameters: `driver` (`module:Class`, default the simulation `pbn_sim.sim_driver:SimDriver`),
`driver.*` (passed to the driver's constructor), the `needle`, `sim`, `disturbance` and
`allocator` sections (insertion speed, period, limits), `command_timeout` (s).

Every control period (sim.dt x control_every, on the wall clock) it calls driver.update(dt),
reads the measured offsets and publishes /joint_states (and, for a simulated driver,
/pbn/tip_pose_true). Stamps are the time since /pbn/start, the time base of the simulation, so
bags from the rig and from the sim line up. Targets from /segment_controller/commands pass the
last-line limits (pbn_sim.limits) before driver.write_targets. The insertion runs at needle.v1
from /pbn/start until sim.duration, and stops (segments held) while /pbn/halt is true or when no
command came for `command_timeout` (stale); fresh commands resume it.
"""

from __future__ import annotations

import json

import rclpy.node

from pbn.config import SimConfig
from pbn_allocator.config import AllocatorConfig
from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import JOINT_NAMES
from pbn_interfaces_py.node import publisher, run_node, subscription
from pbn_interfaces_py.ros_params import declare_config

from .disturbance import Disturbance
from .driver import DriverError, load_driver
from .limits import LastLineLimits
from .plant import NeedleParams

DEFAULT_DRIVER = "pbn_sim.sim_driver:SimDriver"


class DriverNode(rclpy.node.Node):
    def __init__(self):
        super().__init__("needle_sim")
        self.needle = declare_config(self, "needle", NeedleParams)
        self.sim = declare_config(self, "sim", SimConfig)
        alloc = declare_config(self, "allocator", AllocatorConfig)
        self.limits = LastLineLimits(alloc.b_lower, alloc.b_upper, alloc.rate_max)
        self.every = int(self._param("control_every", 1))
        self.period = self.every * self.sim.dt
        self.command_timeout = float(self._param("command_timeout", 0.2))
        spec = str(self._param("driver", DEFAULT_DRIVER))
        # driver.* parameters: whatever the params file / command line gives (declared here so
        # that they are visible with their values)
        params = {k[len("driver."):]: self.declare_parameter(k, p.value).value
                  for k, p in self._parameter_overrides.items() if k.startswith("driver.")}
        if "params_json" in params:
            params.update(json.loads(params.pop("params_json")))
        context = {"needle": self.needle, "sim": self.sim, "allocator": alloc,
                   "disturbance": declare_config(self, "disturbance", Disturbance),
                   "initial_state": tuple(self._param("initial_state", [0.0] * 6))}
        self.driver = load_driver(spec, params, context)
        self.driver.connect()
        self.driver.enable()
        self.S = tuple(self.driver.read_positions())
        self.k, self.n = 0, int(round(self.sim.duration / self.period))
        self.started = self.done = self.halted = False
        self.stale = True
        self.last_cmd_k: int | None = None
        self.counts = {"commands": 0, "clamped": 0, "rejected": 0, "stale_events": 0}
        self.exit_code = 0
        self.pub_js = publisher(self, tp.JOINT_STATES)
        self.pub_true = publisher(self, tp.TIP_POSE_TRUE)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.JS = tp.msg_class(tp.JOINT_STATES)
        self.Pose = tp.msg_class(tp.TIP_POSE_TRUE)
        subscription(self, tp.SEGMENT_COMMANDS, self.on_command)
        subscription(self, tp.START, self.on_start)
        subscription(self, tp.HALT, self.on_halt)
        self.create_timer(1.0, self.publish_diagnostics)

    def _param(self, name: str, default):
        if not self.has_parameter(name):
            self.declare_parameter(name, default)
        return self.get_parameter(name).value

    # ------------------------------------------------------------------ inputs
    def on_start(self, _msg) -> None:
        if not self.started:
            self.started = True
            self.publish_state()
            self.create_timer(self.period, self.tick)

    def on_halt(self, msg) -> None:
        self.halted = bool(msg.data)
        self._apply_speed()

    def on_command(self, msg) -> None:
        try:
            S_cmd = tp.read_segment_command(msg)
        except ValueError:
            S_cmd = (float("nan"),) * 4
        # the rate budget is per period from the offsets measured at its start, so that several
        # commands within one period (a second publisher) cannot add up
        S, clamped = self.limits.apply(S_cmd, self.S, self.period)
        if S is None:
            self.counts["rejected"] += 1
            return
        self.counts["commands"] += 1
        self.counts["clamped"] += clamped
        self.last_cmd_k = self.k
        if self.stale:
            self.stale = False
            self._apply_speed()
        if not self.halted:
            self.driver.write_targets(S)

    def _apply_speed(self) -> None:
        run = self.started and not self.halted and not self.stale and not self.done
        if run:
            self.driver.set_insertion_speed(self.needle.v1)
        else:
            self.driver.stop()

    # ------------------------------------------------------------------ the period
    def tick(self) -> None:
        if self.done:
            return
        if not self.stale and (self.last_cmd_k is None or (self.k - self.last_cmd_k) * self.period > self.command_timeout):
            self.stale = True
            self.counts["stale_events"] += 1
            self.get_logger().warning(f"no segment command for {self.command_timeout:g} s: insertion stopped, "
                                      "segments held")
            self._apply_speed()
        try:
            self.driver.update(self.period)
            self.S = tuple(self.driver.read_positions())
        except DriverError as exc:
            self.get_logger().error(f"driver fault: {exc}")
            self.exit_code, self.done = 1, True
            self.driver.stop()
            return
        self.k += 1
        self.publish_state()
        if self.k >= self.n:
            self.done = True
            self.driver.stop()
            self.driver.disable()
            self.publish_diagnostics()

    def publish_state(self) -> None:
        ns = int(round(self.k * self.period * 1e9))
        js = self.JS()
        tp.ns_to_stamp(ns, js.header.stamp)
        js.name = list(JOINT_NAMES)
        js.position = [s / 1000.0 for s in self.S]
        pose = self.driver.tip_pose()
        if pose is not None:
            self.pub_true.publish(tp.fill_pose(self.Pose(), pose[0], pose[1], ns))
        self.pub_js.publish(js)

    def publish_diagnostics(self) -> None:
        level = 2 if self.exit_code else 1 if (self.halted or (self.stale and self.started)) else 0
        tp.publish_diagnostics(self.pub_diag, self, "needle_sim", level,
                               f"driver {type(self.driver).__name__}, step {self.k}/{self.n}"
                               + (", HALTED" if self.halted else ", stale" if self.stale and self.started else ""),
                               {"step": self.k, "steps": self.n, "clock_mode": "wall", "halted": int(self.halted),
                                **self.counts})

    def destroy_node(self) -> None:
        try:
            self.driver.stop()
            self.driver.disable()
            self.driver.close()
        finally:
            super().destroy_node()


def main(args=None) -> None:
    run_node(DriverNode, args)


if __name__ == "__main__":
    main()
