"""`EstimatorStepper`: the estimator's per-input logic on plain values, shared by the estimator
node, the in-process loop and `pbn replay` (through `pbn.chain.StepChain`).

Inputs, each with the stamp (ns) of its step: "pose" (position mm, quaternion x, y, z, w, as the
tracker sent it) and "joints" (S1..S4 mm, the offsets held over the period that ends at that
stamp). A step whose inputs are complete (paired by stamp in lockstep; in real time each pose
with the newest joint state, `latest`) advances `TipStateEstimator` to the stamp with the input
(v1, delta(S)) and applies the pose; the step's `TipState` is returned for the controllers.
- A pose that fails the pose gate (NaN, non-unit quaternion, outside the workspace, a jump) or
  the filter's own NIS gate is not applied: the step is a prediction (counted), so the
  controllers still get a state and the lockstep goes on; the safety supervisor still halts on
  a tracker loss.
- While halted the needle does not move: the filter goes on with v1 = 0 and nothing is output.
- An input whose stamp fails the stamp check (pbn_safety.stamps, per input: before the last
  accepted one, ahead of the node's clock or too far behind it) is dropped and counted: the
  filter never sees it. A pose whose stamp passes is a step (its stamp is the stream's new
  reference), a prediction if its content fails a gate.
- A re-sent step repeats its output; an older stamp gives nothing.
`clock`: the node's monotonic clock (ns) in real time, None in lockstep and in-process.
No rclpy and no messages: the node converts at the ROS boundary (pbn_ros.msgs).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from pbn_interfaces_py.needle import NeedleParams, project
from pbn_interfaces_py.rotations import quaternion_to_rotation
from pbn_interfaces_py.sync import StampSync
from pbn_safety.config import SafetyConfig
from pbn_safety.gate import PoseGate, RejectionLog
from pbn_safety.stamps import StampCheck

from .config import EstimatorConfig
from .eskf import TipStateEstimator
from .result import TipState


class EstimateOutput(NamedTuple):
    """The filtered tip state for the step of stamp ns."""

    ns: int
    state: TipState


class EstimatorStepper:
    def __init__(self, cfg: EstimatorConfig, needle: NeedleParams, safety: SafetyConfig,
                 pairing: str = "stamp", warn: Callable[[str], None] | None = None,
                 clock: Callable[[], int] | None = None):
        self.needle = needle
        self.filter = TipStateEstimator(cfg, needle)
        self.gate = PoseGate(safety)
        self.stamps = StampCheck(safety, clock)
        self.rejection_log = RejectionLog(1.0)
        self.warn = warn
        self.pairing = pairing
        self.sync = StampSync(["pose", "joints"] if pairing == "stamp" else ["pose"])
        self.latest_joints = None
        self.halted = False
        self.last_out: EstimateOutput | None = None
        self.steps = self.predicted_only = 0

    def on_halt(self, data: bool) -> None:
        """While halted the filter runs with v1 = 0 and outputs nothing; on resume the pose gate
        forgets its jump reference."""
        if self.halted and not data:
            self.gate.reset()
        self.halted = bool(data)

    def _latest_joints(self, key: str) -> bool:
        """A joint state in real time (`latest`): it only updates the newest offsets, never repeats
        an output (it comes with the stamp of the pose just answered; repeating for it sent every
        step twice down the chain)."""
        return key == "joints" and self.pairing == "latest"

    def add(self, key: str, ns: int, value) -> list[EstimateOutput]:
        """The outputs for one input of stamp ns (ns)."""
        if self.last_out is not None and ns <= self.last_out.ns and not self._latest_joints(key):
            return [self.last_out] if ns == self.last_out.ns and not self.halted else []
        reason = self.stamps.check(key, ns)
        if reason is not None:
            self._warn(f"rejected {key} input at t = {ns * 1e-9:.3f} s ({reason})")
            return []
        if key == "joints" and self.pairing == "latest":
            self.latest_joints = value
            return []
        out = []
        for step_ns, d in self.sync.add(key, ns, value):
            joints = d.get("joints", self.latest_joints)
            if joints is None:
                continue
            o = self.step(step_ns, d["pose"], joints)
            if o is not None and not self.halted:
                out.append(o)
        return out

    def step(self, ns: int, pose, S) -> EstimateOutput | None:
        """Advance to the stamp with the offsets S held and apply the pose if it passes the gates."""
        t = ns * 1e-9
        R = self._accepted_rotation(ns, pose)
        if not self.filter.initialised:
            if R is None:
                return None
            self.filter.reset(t, pose[0], R)
        delta = project(S, self.needle.offset_ref)
        self.filter.predict(t, 0.0 if self.halted else self.needle.v1, delta)
        if R is None or not self.filter.update(t, pose[0], R):
            self.predicted_only += 1
        self.steps += 1
        self.last_out = EstimateOutput(ns, self.filter.state())
        return self.last_out

    def _accepted_rotation(self, ns: int, pose):
        """The pose's rotation if it passes the pose gate, else None (counted, logged)."""
        if pose is None:
            return None
        p_mm, q = pose
        reason = self.gate.check(p_mm, q)
        if reason is None:
            return quaternion_to_rotation(*q)
        line = self.rejection_log.note(f"rejected tip pose at t = {ns * 1e-9:.3f} s ({reason}): p = "
                                       f"({p_mm[0]:.4g}, {p_mm[1]:.4g}, {p_mm[2]:.4g}) mm", self.rejection_counts())
        if line and self.warn is not None:
            self.warn(line)
        return None

    def _warn(self, text: str) -> None:
        line = self.rejection_log.note(text, self.rejection_counts())
        if line and self.warn is not None:
            self.warn(line)

    def rejection_counts(self) -> dict[str, int]:
        """Rejected inputs per reason: the pose gate's and the stamp check's."""
        return {**self.gate.rejected, **self.stamps.rejected}
