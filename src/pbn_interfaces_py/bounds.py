"""When segment offsets are within their bounds: the one check the allocator's output test and the
actuator side's last-line limits share, with the same numerical slack (a QP solution sits on a
bound to within solver round-off; it must not count as a violation nor be clamped)."""

from __future__ import annotations

import math

OFFSET_SLACK_MM = 1e-9      # absolute, on the offset bounds and on the rate budget
RATE_SLACK = 1e-6           # relative, on the rate budget rate_max * dt


def within_bounds(S, S_prev, dt: float, b_lower: float, b_upper: float, rate_max: float) -> bool:
    """S (mm) finite, inside [b_lower, b_upper] and at most rate_max dt from S_prev, to the slack."""
    budget = rate_max * max(dt, 0.0) * (1 + RATE_SLACK) + OFFSET_SLACK_MM
    return len(S) == len(S_prev) and all(
        math.isfinite(x) and b_lower - OFFSET_SLACK_MM <= x <= b_upper + OFFSET_SLACK_MM and abs(x - p) <= budget
        for x, p in zip(S, S_prev))
