"""`AllocatorStepper`: the allocator's per-input logic on plain values, shared by the allocator
node, the in-process loop and `pbn replay` (through `pbn.chain.StepChain`).

Inputs: "cmd" (delta_pr = (dy, dz) from the LLC) and "joints" (S1..S4 mm, the previous offsets
S_prev), paired by stamp in lockstep, or the newest finite joint state (`latest`, real time).
`add()` returns the (stamp ns, S in mm) targets to publish: the eq. (8)-(9) solution when it is
finite and within the offset and rate bounds (else it is blocked and counted: it never reaches
the actuator), the last output again for a re-sent step, and nothing while halted. An input whose
stamp fails the stamp check (pbn_safety.stamps, per input) is dropped and counted (`stamps`);
it changes nothing. `clock`: the node's monotonic clock (ns) in real time, None in lockstep and
in-process; `safety`: the stamp check's limits (defaults without it).

The rate budget (|S - S_ref| <= rate_max dt) starts from S_ref, our own last published target,
in lockstep (`stamp`) and real time (`latest`) alike: the ros2_control norm (a forward command
controller's limits are relative to the last command). A real actuator's measured offsets lag
the last target (by about one driver period, or by the lag, backlash and delay of the sim's
actuator model, plant.actuator_*); a budget from them would let the segments move at a fraction
of rate_max only (0.36 of it behind a 50 ms lag at 100 Hz) and stop them behind a backlash wider
than 2 rate_max dt. The measured offsets (the step's joint state) are the reference before our
first target and after a halt (the segments may have been moved meanwhile). The offset bounds still hold (the
  box), and the driver node's last line keeps targets within reach of the measured offsets
  (pbn_drivers.limits.CommandGuard) if the actuator stops following.

No rclpy and no messages: the node converts at the ROS boundary (pbn_ros.msgs).
"""

from __future__ import annotations

import math
from typing import Callable

from pbn_interfaces_py.bounds import within_bounds
from pbn_interfaces_py.live import Handover
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.sync import StampSync
from pbn_safety.config import SafetyConfig
from pbn_safety.stamps import StampCheck

from .allocator import AllocationProblem, SegmentAllocator
from .config import AllocatorConfig


class AllocatorStepper:
    def __init__(self, needle: NeedleParams, cfg: AllocatorConfig, dt: float, pairing: str = "stamp",
                 error: Callable[[str], None] | None = None, clock: Callable[[], int] | None = None,
                 safety: SafetyConfig | None = None,
                 applied: Callable[[int, AllocatorConfig, AllocatorConfig], None] | None = None):
        self.needle = needle
        self.alloc = SegmentAllocator(cfg)
        self.live = Handover("allocator", cfg, applied)  # live objective changes, taken at the next step
        self.dt = dt
        self.pairing = pairing
        self.error = error
        self.stamps = StampCheck(safety or SafetyConfig(), clock)
        self.latest_joints = None
        self.sync = StampSync(["cmd", "joints"] if pairing == "stamp" else ["cmd"])
        self.last_ns: int | None = None
        self.last_S: tuple[float, ...] | None = None
        self.rate_ref: tuple[float, ...] | None = None  # our last published target (None: use the joints)
        self.halted = False
        self.limited_now = False
        self.steps = self.blocked = self.limited_steps = 0

    def set_config(self, cfg: AllocatorConfig) -> None:
        """A new live objective (pbn_interfaces_py.live), applied from the next step on; a
        ConfigError names a read-only field that differs (the bounds)."""
        self.live.offer(cfg)

    def on_halt(self, data: bool) -> None:
        self.halted = bool(data)
        if self.halted:
            self.rate_ref = None  # after a halt the budget starts again from the measured offsets

    def add(self, key: str, ns: int, value) -> list[tuple[int, tuple[float, ...]]]:
        if ns == self.last_ns and self.last_S is not None and not (key == "joints" and self.pairing == "latest"):
            # the sim re-sent the step: repeat our output (not for a joint state in real time, which
            # only updates the newest offsets)
            return [] if self.halted else [(self.last_ns, self.last_S)]
        if self.stamps.check(key, ns, commit=False) is not None:
            return []  # an implausible stamp: not a step of ours
        if key == "joints" and self.pairing == "latest":
            if all(math.isfinite(v) for v in value):
                self.stamps.accept()
                self.latest_joints = value
            return []
        self.stamps.accept()
        out = []
        for step_ns, d in self.sync.add(key, ns, value):
            if self.pairing == "latest":
                if self.latest_joints is None:
                    continue
                d["joints"] = self.latest_joints
            off = self.needle.offset_ref
            dy, dz = d["cmd"]
            prev = tuple(d["joints"])
            if self.rate_ref is not None:
                prev = self.rate_ref
            new = self.live.take(step_ns)
            if new is not None:
                self.alloc.set_config(new)
            sol = self.alloc.solve(AllocationProblem((dy * off, dz * off), prev, self.dt))
            self.limited_steps += sol.limited
            self.limited_now = bool(sol.limited)
            self.steps += 1
            ac = self.alloc.config
            if not within_bounds(sol.S, prev, self.dt, ac.b_lower, ac.b_upper, ac.rate_max):
                self.blocked += 1  # never reaches the actuator (cannot happen for a finite request)
                if self.error is not None:
                    self.error(f"blocked an out-of-bounds allocation {sol.S} (from {prev})")
                continue
            self.last_ns, self.last_S = step_ns, tuple(sol.S)
            if not self.halted:
                self.rate_ref = self.last_S
                out.append((step_ns, self.last_S))
        return out
