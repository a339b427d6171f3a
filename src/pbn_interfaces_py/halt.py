"""`HaltLatch`: the one rule every node follows for /pbn/halt — a halt is sticky.

- A `true` on /pbn/halt, from anyone, latches the halt (stopping is always allowed).
- A `false` on /pbn/halt clears nothing: it is counted (`ignored_clears`) and otherwise ignored.
  Only a resume token signed by the safety supervisor (/pbn/authority, pbn_interfaces_py.authority)
  clears a halt, and only a halt that is not final.
- A node may latch a halt of its own (`halt(reason)`, e.g. the actuator when its targets stop).
- The heartbeat watch (the actuator side): once `arm(t)`ed at the insertion's start, a signed
  heartbeat of `pbn run` must arrive every `heartbeat_timeout` seconds, or the latch halts
  ("orchestrator silent"). Armed only with a key (nothing could be verified without one).

Plain object, stepped with the time (s) by its node; it never reads a clock.
"""

from __future__ import annotations

from .authority import HEARTBEAT, RESUME, Verifier

SUPERVISOR = "safety"    # the sender whose resume tokens clear a halt
ORCHESTRATOR = "pbn_run"  # the sender of the heartbeat


class HaltLatch:
    def __init__(self, key: bytes | None, heartbeat_timeout: float | None = None):
        self.verifier = Verifier(key)
        self.heartbeat_timeout = heartbeat_timeout if key is not None else None
        self.halted = self.final = False
        self.reason = ""
        self.halts = self.resumes = self.ignored_clears = 0
        self.armed_at: float | None = None
        self.last_heartbeat: float | None = None

    @property
    def can_resume(self) -> bool:
        return self.verifier.key is not None and not self.final

    def on_halt_msg(self, data: bool) -> bool:
        """A /pbn/halt message; True if the state changed (a new halt)."""
        if data:
            return self.halt("halt requested on /pbn/halt")
        if self.halted:
            self.ignored_clears += 1
        return False

    def halt(self, reason: str, final: bool = False) -> bool:
        """Latch a halt (a final one cannot be resumed); True if the node was not halted yet."""
        self.final = self.final or final
        if self.halted:
            return False
        self.halted, self.reason = True, reason
        self.halts += 1
        return True

    def on_token(self, text: str, t: float, now_ns: int) -> bool:
        """A /pbn/authority message at t (s, the node's monotonic time), now_ns the wall clock
        (for the token's age); True if it cleared the halt."""
        tok = self.verifier.verify(text, now_ns)
        if tok is None:
            return False
        if tok.kind == HEARTBEAT and tok.sender == ORCHESTRATOR:
            self.last_heartbeat = t
        elif tok.kind == RESUME and tok.sender == SUPERVISOR and self.halted and not self.final:
            self.halted, self.reason = False, ""
            self.resumes += 1
            return True
        return False

    def arm(self, t: float) -> None:
        """The insertion starts at t (s): watch the orchestrator's heartbeat from now on."""
        if self.armed_at is None:
            self.armed_at = t

    def check(self, t: float) -> bool:
        """True if the orchestrator's heartbeat has been silent too long (and the latch halted now)."""
        if self.heartbeat_timeout is None or self.armed_at is None or self.halted:
            return False
        last = max(self.armed_at, self.last_heartbeat if self.last_heartbeat is not None else self.armed_at)
        if t - last > self.heartbeat_timeout:
            return self.halt(f"orchestrator silent: no signed heartbeat of pbn run for {t - last:.3f} s "
                             f"(safety.orchestrator_timeout = {self.heartbeat_timeout:g} s)")
        return False

    def log(self) -> dict:
        return {"halted": int(self.halted), "halt_final": int(self.final), "halts": self.halts,
                "resumes": self.resumes, "ignored_clears": self.ignored_clears,
                "rejected_tokens": self.verifier.rejected}
