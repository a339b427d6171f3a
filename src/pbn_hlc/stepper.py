"""`HLCStepper`: the HLC's per-sample logic on plain values, shared by the HLC node, the in-process
loop and `pbn replay` (through `pbn.chain.StepChain`).

Input: tip poses (stamp ns, position mm, quaternion x, y, z, w as measured). `on_pose()` returns
an `HLCOutput` (or None):
- a new pose that passes the pose gate steps `PathFollowingHLC` (eqs. 3-5);
- a pose whose stamp fails the stamp check (pbn_safety.stamps: before the last accepted one,
  ahead of the node's clock or too far behind it) gives None and is counted;
- a pose the pose gate rejects repeats the last command with its own stamp (zero-order hold,
  `held`), so that the step still gets its command and the lockstep goes on; the HLC does not
  step;
- a rejected pose changes nothing: not the last stamp, nor the stamp check's or the gate's
  references;
- a re-sent step repeats the last output, a re-sent rejected one its answer (the held command,
  or None); nothing is produced while halted.
`clock`: the node's monotonic clock (ns) in real time, None in lockstep and in-process.
No rclpy and no messages: the node converts at the ROS boundary (pbn_ros.msgs).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from pbn_interfaces_py.live import Handover
from pbn_interfaces_py.rotations import quaternion_to_rotation, rotation
from pbn_safety.config import SafetyConfig
from pbn_safety.gate import PoseGate, RejectionLog
from pbn_safety.stamps import REASONS as STAMP_REASONS, StampCheck

from .config import HLCConfig
from .hlc import PathFollowingHLC, TipPose
from .path import ReferencePath


class HLCOutput(NamedTuple):
    """One step's reference commands (rad/s) with the stamp (ns) of the pose they answer.

    s: arc length (mm) of the virtual target the pose was compared with; errors: the tip pose
    in {P}(s), (x_e, y_e, z_e) mm and (phi_e, theta_e, psi_e) rad; both None when held."""

    ns: int
    vy: float
    vz: float
    saturated: bool = False
    held: bool = False
    s: float | None = None
    errors: tuple[float, ...] | None = None

    @property
    def error_rotation(self) -> tuple[float, ...]:
        """R_e, the tip's rotation in {P} (row-major)."""
        return rotation(*self.errors[3:])


class HLCStepper:
    def __init__(self, cfg: HLCConfig, path: ReferencePath, v1: float, kmax: float, safety: SafetyConfig,
                 dt: float, warn: Callable[[str], None] | None = None, clock: Callable[[], int] | None = None,
                 applied: Callable[[int, HLCConfig, HLCConfig], None] | None = None):
        self.path = path
        self.hlc = PathFollowingHLC(cfg, path, v1, kmax)
        self.live = Handover("hlc", cfg, applied)  # live gain changes, taken at the next step
        self.v1 = v1
        self.dt = dt
        self.gate = PoseGate(safety)
        self.stamps = StampCheck(safety, clock)
        self.rejection_log = RejectionLog(1.0)
        self.warn = warn
        self.last_rejected_ns: int | None = None
        self.last_held: HLCOutput | None = None  # the answer to the last rejected pose
        self.last_ns: int | None = None
        self.last_out: HLCOutput | None = None
        self.halted = False
        self.steps = self.saturated = self.held = 0

    def set_config(self, cfg: HLCConfig) -> None:
        """New live gains (pbn_interfaces_py.live), applied from the next stepped pose on; a
        ConfigError names a read-only field that differs."""
        self.live.offer(cfg)

    def on_halt(self, data: bool) -> None:
        """While halted the HLC does not step (the virtual target waits for the needle); on resume
        the pose gate forgets its jump reference (the tip may have been moved by hand)."""
        if self.halted and not data:
            self.gate.reset()
        self.halted = bool(data)

    def hold(self, ns: int) -> HLCOutput | None:
        """The last command again with stamp ns (None before the first command); the last stamp and
        the last output stay those of the last accepted pose."""
        if self.last_out is None:
            return None
        last = self.last_out
        self.held += 1
        return HLCOutput(ns, last.vy, last.vz, last.saturated, held=True)

    def on_pose(self, ns: int, p_mm, q) -> HLCOutput | None:
        """The output for a tip pose of stamp ns: position p_mm (mm), quaternion q (x, y, z, w)."""
        if self.halted:
            return None
        if ns == self.last_ns:
            return self.last_out  # re-sent step: repeat
        if ns == self.last_rejected_ns:  # a re-sent rejected sample: the same answer, counted once
            return self.last_held
        reason = self.stamps.check("pose", ns, commit=False)
        if reason is None:
            reason = self.gate.check(p_mm, q)
        if reason is not None:
            self._note_rejection(ns, reason, p_mm, q)
            self.last_held = None if reason in STAMP_REASONS else self.hold(ns)
            return self.last_held
        self.stamps.accept()
        self.last_ns = ns
        new = self.live.take(ns)
        if new is not None:
            self.hlc.set_config(new)
        s_before = self.hlc.s
        cmd = self.hlc.step(TipPose(tuple(p_mm), quaternion_to_rotation(*q)), self.dt)
        self.steps += 1
        self.saturated += cmd.saturated
        lg = self.hlc.log()
        errors = (lg["xe"], lg["ye"], lg["ze"], lg["phi_e"], lg["theta_e"], lg["psi_e"])
        self.last_out = HLCOutput(ns, cmd.vy, cmd.vz, cmd.saturated, False, s_before, errors)
        return self.last_out

    def _note_rejection(self, ns: int, reason: str, p_mm, q) -> None:
        self.last_rejected_ns = ns
        line = self.rejection_log.note(f"rejected tip pose at t = {ns * 1e-9:.3f} s ({reason}): p = "
                                       f"({p_mm[0]:.4g}, {p_mm[1]:.4g}, {p_mm[2]:.4g}) mm, q = "
                                       f"({q[0]:.4g}, {q[1]:.4g}, {q[2]:.4g}, {q[3]:.4g})", self.rejection_counts())
        if line and self.warn is not None:
            self.warn(line)

    def rejection_counts(self) -> dict[str, int]:
        """Rejected poses per reason: the pose gate's and the stamp check's."""
        return {**self.gate.rejected, **self.stamps.rejected}
