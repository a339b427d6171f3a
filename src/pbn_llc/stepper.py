"""`LLCStepper`: the LLC's per-input logic on plain values, shared by the LLC node, the in-process
loop and `pbn replay` (through `pbn.chain.StepChain`).

Inputs, each with the stamp (ns) of the step it belongs to: "ref" (v_y, v_z) rad/s from the HLC,
"pose" (position mm, quaternion x, y, z, w) from the tracker, or (position, quaternion,
(v_y, v_z)) from the tip-state estimator, whose realised commands then replace the LLC's own
estimate from consecutive orientations, "joints" (S1..S4 mm, the offsets
the segments reached). `add()` returns the `LLCOutput`s (delta_pr commands) to publish:
- a step whose inputs are complete is stepped through the estimator and `AdaptiveLLC` (eqs. 10-12);
- an input whose stamp fails the stamp check (pbn_safety.stamps, per input: before the last
  accepted one, ahead of the node's clock or too far behind it) is dropped and counted: it
  never reaches the pairing;
- a step with a rejected input (pose gate, NaN joints) repeats the last command (zero-order hold);
- a rejected input changes nothing (stamp references, the gate's jump reference, the estimate);
- a re-sent step repeats the last output;
- nothing is produced while halted.
Joint states pair by stamp (lockstep) or the newest one is used (`latest`, real time).
`clock`: the node's monotonic clock (ns) in real time, None in lockstep and in-process.
No rclpy and no messages: the node converts at the ROS boundary (pbn_ros.msgs).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

from pbn_allocator import is_limited
from pbn_interfaces_py.live import Handover
from pbn_interfaces_py.needle import NeedleParams, project
from pbn_interfaces_py.rotations import quaternion_to_rotation
from pbn_interfaces_py.sync import StampSync
from pbn_safety.config import SafetyConfig
from pbn_safety.gate import PoseGate, RejectionLog
from pbn_safety.stamps import REASONS as STAMP_REASONS, StampCheck

from .config import LLCConfig
from .estimator import CommandEstimator
from .llc import AdaptiveLLC, LLCObservation


class LLCOutput(NamedTuple):
    """A projected-offset command delta_pr = (dy, dz) (dimensionless) for the step of stamp ns."""

    ns: int
    dy: float
    dz: float


class LLCStepper:
    def __init__(self, needle: NeedleParams, cfg: LLCConfig, safety: SafetyConfig, dt: float,
                 pairing: str = "stamp", warn: Callable[[str], None] | None = None,
                 clock: Callable[[], int] | None = None,
                 applied: Callable[[int, LLCConfig, LLCConfig], None] | None = None):
        self.needle = needle
        self.llc = AdaptiveLLC(cfg, needle.efm.mean, needle.v1)
        self.live = Handover("llc", cfg, applied)  # live gain changes, taken at the next step
        self.dt = dt
        self.est = CommandEstimator(cfg.estimator_tau)
        self.v_used = (0.0, 0.0)  # the realised commands (v_y, v_z) the last step used
        self.gate = PoseGate(safety)
        self.stamps = StampCheck(safety, clock)
        self.rejected_joints = 0
        self.rejection_log = RejectionLog(1.0)
        self.warn = warn
        self.decided: dict[str, tuple[int, str | None]] = {}  # input -> (stamp, reason) of its last sample
        self.last_request: tuple[float, float] | None = None
        self.last_ns: int | None = None
        self.last_out: LLCOutput | None = None
        self.pairing = pairing
        self.latest_joints = None
        self.sync = StampSync(["ref", "pose", "joints"] if pairing == "stamp" else ["ref", "pose"])
        self.halted = False
        self.steps = self.held = self.limited_steps = 0

    def set_config(self, cfg: LLCConfig) -> None:
        """New live gains (pbn_interfaces_py.live), applied from the next step on; a ConfigError
        names a read-only field that differs."""
        self.live.offer(cfg)

    def on_halt(self, data: bool) -> None:
        """While halted nothing steps (no integration, no adaptation); on resume the pose gate
        forgets its jump reference."""
        if self.halted and not data:
            self.gate.reset()
        self.halted = bool(data)

    def rejected_input(self, key: str, ns: int, value) -> str | None:
        """Why an input is dropped (its stamp, for every input; the pose gate for a tip pose; NaN/Inf
        positions for a joint state), or None to keep it. A re-sent sample (same input, same
        stamp) gets the same decision and is counted once."""
        seen = self.decided.get(key)
        if seen is not None and seen[0] == ns:
            return seen[1]
        reason = self.stamps.check(key, ns, commit=False)
        if reason is None and key == "pose":
            reason = self.gate.check(value[0], value[1])
        elif reason is None and key == "joints":
            reason = None if all(map(math.isfinite, value)) else "joints"
            self.rejected_joints += reason is not None
        if reason is None:
            self.stamps.accept()
        self.decided[key] = (ns, reason)
        if reason is not None:
            self._warn_rejected(key, ns, value, reason)
        return reason

    def _warn_rejected(self, key: str, ns: int, value, reason: str) -> None:
        if reason in STAMP_REASONS:
            detail = f"{key} input ({reason})"
        elif key == "pose":
            p_mm, q = value[:2]
            detail = (f"tip pose ({reason}): p = ({p_mm[0]:.4g}, {p_mm[1]:.4g}, {p_mm[2]:.4g}) mm, "
                      f"q = ({q[0]:.4g}, {q[1]:.4g}, {q[2]:.4g}, {q[3]:.4g})")
        else:
            detail = f"joint state (NaN/Inf): offsets = {list(value)} mm"
        line = self.rejection_log.note(f"rejected {detail} at t = {ns * 1e-9:.3f} s", self.rejection_counts())
        if line and self.warn is not None:
            self.warn(line)

    def rejection_counts(self) -> dict:
        return {**self.gate.rejected, "joints": self.rejected_joints, **self.stamps.rejected}

    def add(self, key: str, ns: int, value) -> list[LLCOutput]:
        """The outputs for one input of stamp ns (ns)."""
        if self.halted:
            return []
        if ns == self.last_ns and self.last_out is not None and not (key == "joints" and self.pairing == "latest"):
            # the sim re-sent the step: repeat our output (not for a joint state in real time: it
            # only updates the newest offsets; repeating for it sent every step twice down the chain)
            return [self.last_out]
        reason = self.rejected_input(key, ns, value)
        if reason in STAMP_REASONS:
            return []  # an implausible stamp: not a step of ours
        if reason is not None:
            value = None  # the step completes without it and holds the last command
        if key == "joints" and self.pairing == "latest":
            self.latest_joints = value
            return []
        out = []
        for step_ns, d in self.sync.add(key, ns, value):
            if self.pairing == "latest":
                d["joints"] = self.latest_joints
            m = self.hold(step_ns) if d["pose"] is None or d["joints"] is None else self.step(step_ns, d)
            if m is not None:
                out.append(m)
        return out

    def _output(self, ns: int, dy: float, dz: float) -> LLCOutput:
        self.last_ns, self.last_out = ns, LLCOutput(ns, dy, dz)
        return self.last_out

    def hold(self, ns: int) -> LLCOutput | None:
        """A step with a rejected input: the last command with this stamp; the core does not step."""
        if self.last_out is None:
            return None
        self.held += 1
        return self._output(ns, self.last_out.dy, self.last_out.dz)

    def step(self, ns: int, d: dict) -> LLCOutput:
        vy_ref, vz_ref = d["ref"]
        pose = d["pose"]
        if len(pose) > 2:  # a tip-state estimate with its realised commands (pbn_estimator)
            vy, vz = pose[2]
        else:
            vy, vz = self.est.update(ns * 1e-9, quaternion_to_rotation(*pose[1]))
        self.v_used = (vy, vz)
        S = d["joints"]
        off = self.needle.offset_ref
        d_real = project(S, 1.0)  # mm
        limited = self.last_request is not None and is_limited(self.last_request, d_real)
        self.steps += 1
        self.limited_steps += limited
        new = self.live.take(ns)
        if new is not None:
            self.llc.set_config(new)
        cmd = self.llc.step(LLCObservation(vy_ref, vz_ref, vy, vz, d_real[0] / off, d_real[1] / off, limited),
                            self.dt)
        self.last_request = (cmd.dy * off, cmd.dz * off)
        return self._output(ns, cmd.dy, cmd.dz)
