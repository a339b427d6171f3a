"""The last line of defence before an actuator: offset and rate limits applied to every target.

The allocator already keeps its outputs within the bounds; the driver node applies them again
so that nothing else publishing on /segment_controller/commands (a test tool, a bug, a second
controller) can drive a segment out of range or too fast. Pure; mm, mm/s, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pbn_interfaces_py.bounds import within_bounds
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import spec


@dataclass(frozen=True)
class LastLineLimits:
    """The `limits` parameters of an actuator-side node (`pbn run` gives it the allocator's bounds)."""

    b_lower: float = field(default=0.0, metadata=spec(-1000.0, 1000.0, unit="mm"))
    b_upper: float = field(default=35.0, metadata=spec(-1000.0, 1000.0, unit="mm"))
    rate_max: float = field(default=2.0, metadata=spec(0.0, 1000.0, lo_open=True, unit="mm/s"))

    def __post_init__(self) -> None:
        if self.b_upper <= self.b_lower:
            raise ConfigError("limits.b_upper", self.b_upper, f"> limits.b_lower ({self.b_lower})")

    def apply(self, S_cmd, S_last, dt: float) -> tuple[tuple[float, ...] | None, bool]:
        """(safe targets, clamped?) for command S_cmd after last written S_last over dt (s).
        Non-finite commands give (None, True): hold, write nothing."""
        if len(S_cmd) != len(S_last) or not all(math.isfinite(v) for v in S_cmd):
            return None, True
        if within_bounds(S_cmd, S_last, dt, self.b_lower, self.b_upper, self.rate_max):
            return tuple(S_cmd), False  # (an allocator's output on a bound, to round-off, passes as it is)
        step = self.rate_max * max(dt, 0.0)
        out = []
        for c, last in zip(S_cmd, S_last):
            v = min(max(c, last - step), last + step)
            out.append(min(max(v, self.b_lower), self.b_upper))
        clamped = any(abs(a - b) > 1e-12 for a, b in zip(out, S_cmd))
        return tuple(out), clamped
