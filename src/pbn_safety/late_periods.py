"""The real-time actuator's rule on late control periods (pure: no rclpy, no messages).

A control period is late when the segment targets answering the state published at its start
had not arrived when the next period began. Two limits, both over the periods counted since the
first targets (or the last resume):

- `max_run` (safety.max_late_periods) late periods in a row: a loop that cannot keep its period;
- more than `max_fraction` (safety.max_late_fraction) of the last `max_run` periods late: a chain
  that still answers, but at under that fraction of its rate (a flood of a controller input on a
  2-core machine answered 45 % of the periods, never 8 late in a row).

`max_run` = 0 switches both off; `max_fraction` = 1 switches the second off. The periods are
still counted (`late`, `run_max`) for the WARN lines and /diagnostics.
"""

from __future__ import annotations

from collections import deque


class LatePeriods:
    """Counts late periods; step() says why to halt, or None."""

    def __init__(self, max_run: int, max_fraction: float = 1.0):
        if max_run < 0 or not 0.0 < max_fraction <= 1.0:
            raise ValueError(f"max_run >= 0 and 0 < max_fraction <= 1, got {max_run}, {max_fraction}")
        self.max_run, self.max_fraction = max_run, max_fraction
        self.late = self.run_max = 0  # over the whole run
        self.reset()

    def reset(self) -> None:
        """Start counting afresh (after a halt's resume): the run in a row and the window."""
        self.run = 0
        self.window: deque[bool] = deque(maxlen=max(self.max_run, 1))

    def step(self, late: bool) -> str | None:
        """Count one period; the reason to halt if it broke a limit."""
        if late:
            self.late += 1
            self.run += 1
            self.run_max = max(self.run_max, self.run)
        else:
            self.run = 0
        self.window.append(late)
        if not self.max_run:
            return None
        if self.run >= self.max_run:
            return (f"the loop missed {self.run} consecutive control periods: the targets answering a state "
                    f"came after the next period began (safety.max_late_periods = {self.max_run}); the chain "
                    "cannot keep its period on this machine (see benchmarks/bench_graph.py)")
        missed = sum(self.window)
        if len(self.window) == self.max_run and missed > self.max_fraction * self.max_run:
            return (f"the loop missed {missed} of the last {self.max_run} control periods (more than "
                    f"safety.max_late_fraction = {self.max_fraction:g} of safety.max_late_periods = {self.max_run}): "
                    "the chain answers at under that fraction of its rate (starved: a flood or other load)")
        return None
