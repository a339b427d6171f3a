"""`HLCStepper`: the HLC node's per-message logic, without rclpy, shared by the node and `pbn replay`.

Input: /pbn/tip_pose messages with their stamps. `on_pose()` returns the (topic, message) pairs
to publish, /pbn/command_ref first (the LLC waits for it):
- a new pose that passes the pose gate steps `PathFollowingHLC` (eqs. 3-5); the virtual target
  and the tracking error (in the target frame) follow, built only if `wanted(topic)` says so;
- a rejected pose repeats the last command with its own stamp (zero-order hold), so that the
  step still gets its command and the lockstep goes on; the HLC does not step;
- a re-sent step repeats the last outputs; an older stamp, or a re-sent rejected one, gives
  nothing; nothing is produced while halted.
"""

from __future__ import annotations

from collections.abc import Callable

from pbn_interfaces_py import topics as tp
from pbn_ros import msgs
from pbn_safety.config import SafetyConfig
from pbn_safety.gate import PoseGate, RejectionLog
from pbn_interfaces_py.rotations import rotation

from .config import HLCConfig
from .hlc import PathFollowingHLC, TipPose
from .path import ReferencePath


class HLCStepper:
    def __init__(self, cfg: HLCConfig, path: ReferencePath, v1: float, kmax: float, safety: SafetyConfig,
                 dt: float, warn: Callable[[str], None] | None = None):
        self.path = path
        self.hlc = PathFollowingHLC(cfg, path, v1, kmax)
        self.v1 = v1
        self.dt = dt
        self.gate = PoseGate(safety)
        self.rejection_log = RejectionLog(1.0)
        self.warn = warn
        self.last_rejected_ns: int | None = None
        self.last_ns: int | None = None
        self.last_out: list = []
        self.Cmd, self.Pose = msgs.msg_class(tp.COMMAND_REF), msgs.msg_class(tp.VIRTUAL_TARGET)
        self.halted = False
        self.steps = self.saturated = self.held = 0

    def on_halt(self, data: bool) -> None:
        """While halted the HLC does not step (the virtual target waits for the needle); on resume
        the pose gate forgets its jump reference (the tip may have been moved by hand)."""
        if self.halted and not data:
            self.gate.reset()
        self.halted = bool(data)

    def _command(self, vy: float, vz: float, ns: int):
        return msgs.fill_command(self.Cmd(), vy, vz, self.v1, ns)

    def hold(self, ns: int) -> list:
        if not self.last_out:
            return []
        vy, vz = msgs.read_command(self.last_out[0][1])
        self.last_ns, self.last_out = ns, [(tp.COMMAND_REF, self._command(vy, vz, ns))]
        self.held += 1
        return self.last_out

    def on_pose(self, ns: int, msg, wanted: Callable[[tp.Topic], bool] = lambda t: False) -> list:
        """The (topic, message) pairs to publish for a tip pose of stamp ns (ns)."""
        if self.halted:
            return []
        if self.last_ns is not None and ns <= self.last_ns:
            return list(self.last_out) if ns == self.last_ns else []  # re-sent step: repeat; older: drop
        if ns == self.last_rejected_ns:  # a re-sent rejected sample: dropped again, counted once
            return []
        p_mm, q = msgs.read_pose_quaternion(msg)
        reason = self.gate.check(p_mm, q)
        if reason is not None:
            self.last_rejected_ns = ns
            line = self.rejection_log.note(f"rejected tip pose at t = {ns * 1e-9:.3f} s ({reason}): p = "
                                           f"({p_mm[0]:.4g}, {p_mm[1]:.4g}, {p_mm[2]:.4g}) mm, q = "
                                           f"({q[0]:.4g}, {q[1]:.4g}, {q[2]:.4g}, {q[3]:.4g})", self.gate.rejected)
            if line and self.warn is not None:
                self.warn(line)
            return self.hold(ns)
        self.last_ns = ns
        p, R = msgs.read_pose(msg)
        s_before = self.hlc.s
        cmd = self.hlc.step(TipPose(p, R), self.dt)
        self.steps += 1
        self.saturated += cmd.saturated
        out = [(tp.COMMAND_REF, self._command(cmd.vy, cmd.vz, ns))]
        if wanted(tp.VIRTUAL_TARGET):
            p_p, R_p, _, _ = self.path.lookup(s_before)
            out.append((tp.VIRTUAL_TARGET, msgs.fill_pose(self.Pose(), p_p, R_p, ns)))
        if wanted(tp.TRACKING_ERROR):
            lg = self.hlc.log()
            Re = rotation(lg["phi_e"], lg["theta_e"], lg["psi_e"])
            out.append((tp.TRACKING_ERROR, msgs.fill_pose(self.Pose(), (lg["xe"], lg["ye"], lg["ze"]), Re, ns,
                                                        tp.TARGET_FRAME)))
        self.last_out = out
        return out
