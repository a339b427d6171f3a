"""`SafetySupervisor`: decides when the insertion must halt, and when it may go on.

A plain object, stepped with the time (s) by its node; it never reads a clock. States:

    RUNNING --(no accepted pose for pose_timeout)--> HALTED("tracker loss ...")
    HALTED  --(poses fresh again, resume = auto)--> RUNNING
    HALTED  --(resume request while poses are fresh)--> RUNNING
    RUNNING --(a halt announced on /pbn/halt by another node)--> HALTED(reason)
    RUNNING --(a halt requested through the halt service)--> HALTED(reason)
    any     --(halt(reason), e.g. a failed node)--> HALTED(reason), final (no resume)

Only this supervisor's signed resume token clears the other nodes' halts (pbn_interfaces_py.halt);
the node signs one for each RUNNING transition after a halt.

Before `start(t)` nothing is watched (the graph is still connecting), nor after the insertion's
planned end.
"""

from __future__ import annotations

from dataclasses import dataclass

from .config import SafetyConfig

RUNNING, HALTED = "running", "halted"


@dataclass(frozen=True)
class Decision:
    halted: bool
    reason: str
    changed: bool  # the state changed at this call


class SafetySupervisor:
    def __init__(self, cfg: SafetyConfig):
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.state = RUNNING
        self.reason = ""
        self.final = False
        self.started_at: float | None = None
        self.ends_at = float("inf")
        self.last_pose: float | None = None
        self.last_tick: float | None = None
        self.halts = 0
        self.resumes = 0
        self.deferred = 0

    def start(self, t: float, duration: float = float("inf")) -> None:
        """The insertion starts at t (s) and lasts `duration` (s): the pose timeout is watched in
        between (after its end the tracker may stop)."""
        self.started_at = t
        self.ends_at = t + duration

    def pose(self, t: float) -> Decision:
        """An accepted tip pose arrived at t (s)."""
        self.last_pose = t
        if self.state == HALTED and not self.final and self.cfg.resume == "auto" and self.reason.startswith("tracker"):
            return self._go(RUNNING, "poses are back (resume: auto)")
        return self._same()

    def tick(self, t: float) -> Decision:
        """Check the timeouts at time t (s).

        If the previous tick was more than pose_timeout / 2 ago, the supervisor itself was not
        running (its process descheduled). Poses that arrived meanwhile may still be queued behind
        this tick, so the decision is deferred to the next tick (one tick period later) instead of
        halting on stale knowledge."""
        prev, self.last_tick = self.last_tick, t
        if prev is not None and t - prev > self.cfg.pose_timeout / 2:
            self.deferred += 1
            return self._same()
        if self.state == RUNNING and self.started_at is not None and t < self.ends_at:
            since = t - (self.last_pose if self.last_pose is not None and self.last_pose >= self.started_at
                         else self.started_at)
            if since > self.cfg.pose_timeout:
                return self._go(HALTED, f"tracker loss: no accepted tip pose for {since:.3f} s "
                                        f"(safety.pose_timeout = {self.cfg.pose_timeout:g} s)")
        return self._same()

    def resume(self, t: float) -> Decision:
        """A user's resume request at t (s): granted only if poses are fresh and the halt is not final."""
        if self.state == RUNNING:
            return self._same()
        if self.final:
            return Decision(True, self.reason + " (final: no resume)", False)
        if self.last_pose is None or t - self.last_pose > self.cfg.pose_timeout:
            return Decision(True, self.reason + " (resume refused: no fresh tip pose)", False)
        return self._go(RUNNING, "resumed by the user")

    def halt(self, reason: str) -> Decision:
        """A halt from outside (a failed node, shutdown): final."""
        self.final = True
        return self._go(HALTED, reason)

    def announced(self) -> Decision:
        """Another node announced a halt on /pbn/halt (the actuator's own deadline, pbn run, a user):
        adopted, so that the graph's state is one; it may be resumed like a tracker loss."""
        return self.requested("halt announced on /pbn/halt by another node (see its log and /diagnostics)")

    def requested(self, reason: str) -> Decision:
        """A halt asked for by someone (the halt service, `pbn halt`; stopping is always allowed):
        resumable by a signed request, never by `resume: auto`. A halt already in force keeps its
        own reason."""
        if self.state == HALTED:
            return self._same()
        return self._go(HALTED, reason)

    def _go(self, state: str, reason: str) -> Decision:
        changed = state != self.state
        self.state, self.reason = state, reason
        if changed:
            self.halts += state == HALTED
            self.resumes += state == RUNNING
        return Decision(state == HALTED, reason, changed)

    def _same(self) -> Decision:
        return Decision(self.state == HALTED, self.reason, False)

    def log(self) -> dict:
        return {"state": self.state, "reason": self.reason, "halts": self.halts, "resumes": self.resumes,
                "deferred_ticks": self.deferred,
                "final": self.final}
