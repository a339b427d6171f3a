"""Stamp check: the plausibility check of every input's header stamp, before its content is used.

Pure (no rclpy): the steppers (HLC, LLC, estimator, allocator) call `StampCheck.check` on each
input message with its stamp (ns) and drop the message when it returns a reason; a rejected
message never moves any state (this check's references, the pose gate's jump reference, a
filter, a stepper's last stamp).

Time bases differ per source, so a stamp is never compared with an absolute clock: the sim
stamps k dt (time since the insertion started) in both clock modes, the rig driver the time
since /pbn/start, a real tracker the ROS clock (epoch). Each input stream therefore has its own
references, taken from its ACCEPTED samples only:

- every mode: ORDER, a stamp before the stream's last accepted one. An EQUAL stamp is a re-sent
  lockstep step: it passes, changes nothing, and the stepper repeats its last output.
- real time (a clock is given: the node's monotonic clock, ns): the offset d = stamp - now.
  Its maximum over the accepted samples is the lowest-latency offset, `d_max`. FUTURE: d above
  d_max by more than `safety.stamp_future_tol`; OLD: d below it by more than
  `safety.stamp_max_age`. For OLD the reference may fall at `safety.stamp_drift` (s per s), so a
  source clock running slower than ours, or a sim that lost timer ticks, does not trip it.
- lockstep / in-process (no clock; sim time runs faster than the wall clock): FUTURE, a stamp
  more than `safety.stamp_max_gap` after the stream's last accepted one.

The first sample of a stream (and the first after `reset()`) sets its references. So that a bad
first sample, or a source restarted with a new time base, cannot block a stream for ever: when
all of a stream's samples have been rejected for `safety.stamp_reanchor` seconds (wall clock in
real time, of stamp time in lockstep) and they agree with each other (the same rules, between
consecutive rejected samples), the next such sample is accepted as a new first sample
(`stamp_reanchored`). A single outlier between good samples never re-anchors: each accepted
sample starts the count again.

Stamps and clock values are int ns; the config's times are in s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from .config import SafetyConfig

FUTURE = "stamp_future"  # ahead of the node's clock (real time) or of the last accepted stamp (lockstep)
OLD = "stamp_old"        # too far behind the node's clock (real time)
ORDER = "stamp_order"    # before the last accepted stamp of the stream
REASONS = (FUTURE, OLD, ORDER)

NS = 1_000_000_000


@dataclass
class _Stream:
    last_ns: int | None = None    # last accepted stamp
    d_max: int | None = None      # real time: max of stamp - now over the accepted samples
    d_low: int | None = None      # real time: the same, allowed to fall at the drift rate (OLD)
    d_low_at: int | None = None   # ... the clock value when d_low was set
    run: tuple[int, int | None, int, int | None] | None = None  # rejected since the last acceptance:
    #                               (first stamp, first clock, last stamp, last d)


class StampCheck:
    """Checks the stamps of one node's input streams (named by the caller, e.g. "pose", "joints").

    `check(stream, ns)` returns None when the stamp is plausible, else the reason (FUTURE, OLD or
    ORDER), counted. A plausible stamp becomes the stream's reference at once, or, with
    `commit=False`, only when the caller's own checks also pass and it calls `accept()`.
    `clock`: a function returning the node's monotonic clock in ns (real time), or None
    (lockstep, the in-process loop, replay)."""

    def __init__(self, cfg: SafetyConfig, clock: Callable[[], int] | None = None):
        self.cfg = cfg
        self.clock = clock
        self.future_ns = int(round(cfg.stamp_future_tol * NS))
        self.age_ns = int(round(cfg.stamp_max_age * NS))
        self.gap_ns = int(round(cfg.stamp_max_gap * NS))
        self.reanchor_ns = int(round(cfg.stamp_reanchor * NS))
        self.drift = cfg.stamp_drift
        self.streams: dict[str, _Stream] = {}
        self.rejected: dict[str, int] = {r: 0 for r in REASONS}
        self.reanchored = 0
        self._pending: tuple[_Stream, int, int | None, bool] | None = None

    def reset(self) -> None:
        """Forget every stream's references (the next sample of each is a first sample); the
        counters are kept."""
        self.streams.clear()
        self._pending = None

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def log(self) -> dict:
        """Counters: rejected_<reason> for every reason, and stamp_reanchored."""
        return {**{f"rejected_{r}": n for r, n in self.rejected.items()}, "stamp_reanchored": self.reanchored}

    # ------------------------------------------------------------------ the rules
    def _rule(self, s: _Stream, ns: int, now: int | None) -> str | None:
        if s.last_ns is None:
            return None  # the first sample sets the references
        if ns < s.last_ns:
            return ORDER
        if now is None:
            return FUTURE if ns - s.last_ns > self.gap_ns else None
        d = ns - now
        if d - s.d_max > self.future_ns:
            return FUTURE
        if self._d_low(s, now) - d > self.age_ns:
            return OLD
        return None

    def _d_low(self, s: _Stream, now: int) -> int:
        return s.d_low - int(self.drift * max(0, now - s.d_low_at))

    def _agrees(self, run, ns: int, now: int | None) -> bool:
        """Whether a rejected sample agrees with the previous rejected one (the rules between them)."""
        _, _, last_ns, last_d = run
        if ns <= last_ns:
            return False
        if now is None:
            return ns - last_ns <= self.gap_ns
        d = ns - now
        return -self.age_ns <= d - last_d <= self.future_ns

    def _reanchors(self, s: _Stream, ns: int, now: int | None) -> bool:
        run = s.run
        if run is None or not self._agrees(run, ns, now):
            return False
        first_ns, first_at = run[0], run[1]
        span = ns - first_ns if now is None else now - first_at
        return span >= self.reanchor_ns

    # ------------------------------------------------------------------ the API
    def reason(self, stream: str, ns: int) -> str | None:
        """The rule the stamp breaks (None if it passes), without counting or updating anything."""
        s = self.streams.get(stream)
        if s is None or ns == s.last_ns:
            return None
        now = self.clock() if self.clock is not None else None
        r = self._rule(s, ns, now)
        return None if r is not None and self._reanchors(s, ns, now) else r

    def check(self, stream: str, ns: int, commit: bool = True) -> str | None:
        """None if the stamp ns of a sample of `stream` passes (it becomes the stream's
        reference now, or at `accept()` with commit=False), else the reason, counted. An equal
        stamp (a re-sent step) passes and changes nothing."""
        self._pending = None
        s = self.streams.setdefault(stream, _Stream())
        if ns == s.last_ns:
            return None
        now = self.clock() if self.clock is not None else None
        r = self._rule(s, ns, now)
        reanchor = r is not None and self._reanchors(s, ns, now)
        if r is None or reanchor:
            self._pending = (s, ns, now, reanchor)
            if commit:
                self.accept()
            return None
        self.rejected[r] += 1
        d = None if now is None else ns - now
        s.run = (s.run[0], s.run[1], ns, d) if s.run is not None and self._agrees(s.run, ns, now) else (ns, now, ns, d)
        return r

    def accept(self) -> None:
        """Make the sample the last `check(..., commit=False)` passed its stream's reference (no-op
        if that check rejected it or was an equal stamp)."""
        if self._pending is None:
            return
        s, ns, now, reanchor = self._pending
        self._pending = None
        if reanchor:
            s.last_ns = s.d_max = s.d_low = s.d_low_at = None
            self.reanchored += 1
        s.last_ns = ns
        s.run = None
        if now is not None:
            d = ns - now
            s.d_max = d if s.d_max is None else max(s.d_max, d)
            s.d_low = d if s.d_low is None else max(d, self._d_low(s, now))
            s.d_low_at = now


def node_clock(clock_mode: str) -> Callable[[], int] | None:
    """The clock a node gives its stepper's stamp check: the monotonic clock (ns) in real time
    (`step.clock_mode` wall), None in lockstep (sim time has no wall reference)."""
    import time

    return time.monotonic_ns if clock_mode == "wall" else None
