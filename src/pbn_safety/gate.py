"""Pose gate: the plausibility check every measured tip pose passes before a controller sees it.

Pure (no rclpy): the HLC and LLC nodes call `PoseGate.check` on each /pbn/tip_pose sample and
drop the sample when it returns a reason.

Units: positions in mm (the cores' unit, i.e. after `topics.read_pose`), angles in rad,
quaternions (x, y, z, w) as they arrive (not normalised by the sender).
"""

from __future__ import annotations

import math

from .config import SafetyConfig

NAN = "nan"                # a NaN or Inf anywhere in position or quaternion
QUATERNION = "quaternion"  # | |q| - 1 | > quaternion_tol
WORKSPACE = "workspace"    # position outside [workspace_min, workspace_max]
JUMP = "jump"              # too far (mm) or too much rotated (rad) from the last accepted pose
REASONS = (NAN, QUATERNION, WORKSPACE, JUMP)


def rotation_angle(q1: tuple[float, ...], q2: tuple[float, ...]) -> float:
    """Angle (rad, in [0, pi]) of the rotation between two unit quaternions (x, y, z, w); q and -q
    are the same rotation. Computed as 2 atan2(|q1* q2 vector part|, |q1 . q2|), accurate near 0."""
    x1, y1, z1, w1 = q1
    x2, y2, z2, w2 = q2
    dot = x1 * x2 + y1 * y2 + z1 * z2 + w1 * w2
    # vector part of conj(q1) * q2
    vx = w1 * x2 - x1 * w2 - (y1 * z2 - z1 * y2)
    vy = w1 * y2 - y1 * w2 - (z1 * x2 - x1 * z2)
    vz = w1 * z2 - z1 * w2 - (x1 * y2 - y1 * x2)
    return 2.0 * math.atan2(math.sqrt(vx * vx + vy * vy + vz * vz), abs(dot))


class PoseGate:
    """Accepts or rejects tip pose samples (rules checked in this order):

    1. NAN: any component of the position or quaternion is NaN or Inf;
    2. QUATERNION: | |q| - 1 | > cfg.quaternion_tol;
    3. WORKSPACE: the position (mm) is outside the box [cfg.workspace_min, cfg.workspace_max] (bounds included);
    4. JUMP: the distance (mm) to the last ACCEPTED position exceeds cfg.max_jump_mm, or the rotation
       angle (rad) from the last accepted orientation exceeds cfg.max_jump_rad.

    The jump reference is the last accepted pose, so one outlier is rejected and the next good
    pose passes. The first sample (and the first after `reset()`) has no reference: rules 1-3 only.
    """

    def __init__(self, cfg: SafetyConfig):
        self.cfg = cfg
        self.accepted = 0
        self.rejected: dict[str, int] = {r: 0 for r in REASONS}
        self.last: tuple[tuple[float, float, float], tuple[float, float, float, float]] | None = None

    def reset(self) -> None:
        """Forget the jump reference (e.g. after a tracker loss); the counters are kept."""
        self.last = None

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def reason(self, p_mm: tuple[float, float, float], q_xyzw: tuple[float, float, float, float]) -> str | None:
        """The rule a sample breaks (None if it passes), without counting or updating the reference."""
        return self._reason(p_mm, q_xyzw)[0]

    def _reason(self, p_mm, q_xyzw) -> tuple[str | None, float]:
        """(reason, |q|): the rule a sample breaks and the norm of its quaternion."""
        cfg = self.cfg
        if not all(map(math.isfinite, (*p_mm, *q_xyzw))):
            return NAN, math.nan
        n = math.sqrt(sum(v * v for v in q_xyzw))
        if abs(n - 1.0) > cfg.quaternion_tol:
            return QUATERNION, n
        if not all(lo <= v <= hi for v, lo, hi in zip(p_mm, cfg.workspace_min, cfg.workspace_max)):
            return WORKSPACE, n
        if self.last is not None:
            p0, q0 = self.last
            if math.dist(p_mm, p0) > cfg.max_jump_mm:
                return JUMP, n
            if rotation_angle(q0, tuple(v / n for v in q_xyzw)) > cfg.max_jump_rad:
                return JUMP, n
        return None, n

    def check(self, p_mm: tuple[float, float, float], q_xyzw: tuple[float, float, float, float]) -> str | None:
        """None if the sample is accepted (it becomes the jump reference), else the reason
        (NAN, QUATERNION, WORKSPACE or JUMP); counts either way."""
        r, n = self._reason(p_mm, q_xyzw)
        if r is None:
            self.last = (tuple(float(v) for v in p_mm), tuple(v / n for v in q_xyzw))
            self.accepted += 1
        else:
            self.rejected[r] += 1
        return r

    def log(self) -> dict:
        """Counters: accepted, rejected (total) and rejected_<reason> for every reason."""
        return {"accepted": self.accepted, "rejected": self.rejected_total,
                **{f"rejected_{r}": n for r, n in self.rejected.items()}}


class RejectionLog:
    """Rate limit of the nodes' rejection warnings: at most one line per `period` seconds (monotonic
    clock), each carrying the running counts. `note(text)` returns the line to log now, or None."""

    def __init__(self, period: float = 1.0, clock=None):
        import time

        self.period = period
        self.clock = clock or time.monotonic
        self.next_at = -math.inf
        self.suppressed = 0

    def note(self, text: str, counts: dict[str, int]) -> str | None:
        now = self.clock()
        if now < self.next_at:
            self.suppressed += 1
            return None
        self.next_at = now + self.period
        extra = f" (+{self.suppressed} more since the last line)" if self.suppressed else ""
        self.suppressed = 0
        return f"{text}{extra}; rejected so far: " + ", ".join(f"{k} {v}" for k, v in counts.items() if v)

    def flush(self, counts: dict[str, int]) -> str | None:
        """A summary of the rejections suppressed since the last line, once the period is over
        (call it periodically, e.g. with the diagnostics), so every rejection reaches the log."""
        now = self.clock()
        if not self.suppressed or now < self.next_at:
            return None
        n, self.suppressed = self.suppressed, 0
        self.next_at = now + self.period
        return f"{n} more rejected since the last line; rejected so far: " + ", ".join(
            f"{k} {v}" for k, v in counts.items() if v)
