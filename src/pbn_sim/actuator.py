"""`SegmentActuator`: the segments' drives between the targets the sim accepts (after its
last-line limits, `pbn_drivers.limits`) and the offsets S the segments hold (what the plant
realises through eqs. (9)-(10) and what /joint_states reports). Pure; mm, s.

Per segment, advanced once per plant step h = sim.dt, in this order:

 1. a pure delay of n = round(delay / h) plant steps: the drive sees the target of n steps ago
    (the initial offsets before that);
 2. a first-order lag, tau m' = u - m, discretised exactly for u held over the step:
    m <- m + (1 - exp(-h / tau)) (u - m);
 3. backlash (play) of total width b between the drive m and the segment: the segment moves only
    when the drive is more than b/2 from it, then sits b/2 behind, S <- clamp(S, m - b/2, m + b/2);
    a reversal moves the drive by b before the segment follows.

`step(targets)` returns the offsets at the step's end; the plant holds them over that step (an
error of one step, 1 ms, against tau). Every part is off at 0: then `step` returns the targets
themselves, so an ideal actuator changes no result, bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

Offsets = tuple[float, ...]


def delay_steps(delay: float, dt: float) -> int:
    """A delay (s) in whole plant steps of dt (s)."""
    return int(round(delay / dt))


class SegmentActuator:
    """Delay -> first-order lag -> backlash, per segment; `ideal` when all three are off."""

    def __init__(self, dt: float, tau: float = 0.0, backlash: float = 0.0, delay: float = 0.0,
                 initial: Sequence[float] = (0.0,) * 4):
        if not dt > 0 or tau < 0 or backlash < 0 or delay < 0:
            raise ValueError(f"SegmentActuator needs dt > 0 and tau, backlash, delay >= 0 "
                             f"(got dt={dt}, tau={tau}, backlash={backlash}, delay={delay})")
        self.dt = dt
        self.alpha = 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0
        self.half_play = 0.5 * backlash
        self.delay_steps = delay_steps(delay, dt)
        self.ideal = self.alpha == 1.0 and self.half_play == 0.0 and self.delay_steps == 0
        self.reset(initial)

    def reset(self, initial: Sequence[float]) -> None:
        """Every segment at rest at `initial` (mm), the delay line full of it."""
        S = tuple(float(v) for v in initial)
        self._line: deque[Offsets] = deque([S] * self.delay_steps)
        self._drive = S
        self.offsets: Offsets = S

    def step(self, targets: Sequence[float]) -> Offsets:
        """The offsets (mm) the segments hold at the end of one plant step toward `targets`."""
        if self.ideal:
            self.offsets = tuple(targets)
            return self.offsets
        u = self._delayed(tuple(targets))
        if self.alpha < 1.0:
            a = self.alpha
            u = tuple(m + a * (c - m) for m, c in zip(self._drive, u))
        self._drive = u
        if self.half_play > 0.0:
            b = self.half_play
            u = tuple(min(max(s, m - b), m + b) for s, m in zip(self.offsets, u))
        self.offsets = u
        return u

    def _delayed(self, targets: Offsets) -> Offsets:
        if not self.delay_steps:
            return targets
        self._line.append(targets)
        return self._line.popleft()
