"""Fault injection for tests and drills (the `faults` config section). Times in s of sim time
from the start of the insertion; a negative time disables that fault."""

from __future__ import annotations

from dataclasses import dataclass, field

from pbn_interfaces_py.schema import spec

ROLES_THAT_HANG = ("", "sim", "tracker", "estimator", "hlc", "llc", "allocator", "recorder")


@dataclass(frozen=True)
class FaultConfig:
    tracker_nan_at: float = field(default=-1.0, metadata=spec(-1.0, None, unit="s",
                                  doc="the tracker sends one pose with NaN position at this time"))
    tracker_bad_quaternion_at: float = field(default=-1.0, metadata=spec(-1.0, None, unit="s",
                                             doc="one pose with a non-unit quaternion"))
    tracker_jump_at: float = field(default=-1.0, metadata=spec(-1.0, None, unit="s",
                                   doc="one pose displaced by tracker_jump_mm along y"))
    tracker_jump_mm: float = field(default=10.0, metadata=spec(0.0, 1e4, unit="mm"))
    tracker_outside_at: float = field(default=-1.0, metadata=spec(-1.0, None, unit="s",
                                      doc="one pose far outside the workspace"))
    tracker_dropout_at: float = field(default=-1.0, metadata=spec(-1.0, None, unit="s",
                                      doc="the tracker stops sending poses at this time ..."))
    tracker_dropout_for: float = field(default=0.5, metadata=spec(0.0, 1e5, unit="s", doc="... for this long"))
    hang_role: str = field(default="", metadata=spec(choices=ROLES_THAT_HANG,
                           doc="this node stops responding (busy loop, no heartbeat) at hang_at"))
    hang_at: float = field(default=-1.0, metadata=spec(-1.0, None, unit="s"))
    crash_role: str = field(default="", metadata=spec(choices=ROLES_THAT_HANG,
                            doc="this node raises an exception at crash_at"))
    crash_at: float = field(default=-1.0, metadata=spec(-1.0, None, unit="s"))

    @property
    def any(self) -> bool:
        return any(getattr(self, f) >= 0 for f in ("tracker_nan_at", "tracker_bad_quaternion_at", "tracker_jump_at",
                                                     "tracker_outside_at", "tracker_dropout_at", "hang_at", "crash_at"))
