"""The last line of defence before an actuator: offset and rate limits applied to every target.

The allocator already keeps its outputs within the bounds; the driver node applies them again
so that nothing else publishing on /segment_controller/commands (a test tool, a bug, a second
controller) can drive a segment out of range or too fast. Pure; mm, mm/s, s.

`LastLineLimits.apply(S_cmd, S_ref, dt)` clamps a command into the offset box and into
S_ref +- rate_max dt. What S_ref is depends on the actuator:

* The sims (the lockstep `pbn_sim.node`, the in-process loop) realise every target exactly, so
  the offsets they hold are at once the measured offsets and the last accepted command: they pass
  them as S_ref, and nothing below changes their behaviour.
* A real actuator (`pbn_drivers.driver_node`) lags: the offsets it measures trail the last
  command by about one driver period. Limiting a command's rate relative to them cut every
  moving segment to about rate_max / 2 (and clamped the allocator's own outputs). `guard`
  therefore limits relative to the targets the driver wrote at its last period, the ros2_control
  norm (a joint limiter acts on the command, relative to the previous command sent to the
  hardware). Every command of a period is limited relative to that same set, and a period writes
  one set, so several commands within a period (a second publisher) cannot add up: the written
  targets move at most rate_max period per period.
  On its own that reference is not real: if the actuator stops following (stuck, unpowered, a
  servo at its own limit), commands could walk the targets away from the segments at rate_max
  for ever, and whatever frees the actuator would then slew it at its full speed. So the
  reference is pulled into a band around the measured offsets, S_ref = clamp(written,
  S_meas - W, S_meas + W) with W = lag_periods rate_max period: a target is never more than
  (lag_periods + 1) rate_max period (0.06 mm with the defaults) from where the segments are,
  and within W a healthy actuator's lag costs nothing. Before the first write, and after a stop
  (a halt, a stale stop: the worker forgets what it wrote), the reference is the measured offsets.
  The driver node applies this once per period, on its worker (DriverWorker.limit): a command is
  checked and boxed when it arrives and becomes the goal; each period writes the goal approached
  by at most the budget. When two of the allocator's outputs reach the driver within one period
  (the tracker's clock and the driver's drift in phase), the period after, which got none,
  catches up; a limit applied to each command as it came clamped the second for good, and the
  written targets trailed the allocator's while it slewed (a rig rehearsal: 1.4 mm at 45 s).
  Periods held short of the goal are counted (`slewed` on /diagnostics).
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
    lag_periods: float = field(default=2.0, metadata=spec(0.0, 100.0, doc=(
        "a real actuator (driver node): how many periods of motion at rate_max the measured offsets "
        "may trail the last command before the rate reference is pulled back toward them (CommandGuard)")))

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

    def box(self, S_cmd) -> tuple[tuple[float, ...] | None, bool]:
        """(the command clamped into the offset box, clamped?); (None, True) if not finite."""
        return self.apply(S_cmd, S_cmd, 0.0) if all(math.isfinite(v) for v in S_cmd) else (None, True)

    def reference(self, S_meas, S_written, period: float) -> tuple[float, ...]:
        """A real actuator's rate reference: the targets written last (None: none since the start
        or the last stop, then the measured offsets), pulled to within lag_periods rate_max period
        of the measured offsets S_meas."""
        if S_written is None or len(S_written) != len(S_meas):
            return tuple(S_meas)
        w = self.lag_periods * self.rate_max * period
        return tuple(min(max(c, m - w), m + w) for c, m in zip(S_written, S_meas))

    def guard(self, S_cmd, S_meas, S_written, period: float) -> tuple[tuple[float, ...] | None, bool]:
        """`apply` for a real actuator (the driver node): relative to `reference`, over one period."""
        return self.apply(S_cmd, self.reference(S_meas, S_written, period), period)

