"""Unmodelled disturbances f(omega) of Sec. III-B, as data.

Each term adds, from `t_start` on (s), to the curvature gradient of one channel (eq. 10):

    sin:   amp * sin(omega t + phase)       cos:  amp * cos(omega t + phase)
    const: amp                             ramp: amp * t       (amp in 1/mm/s)

`amp` in 1/mm, `omega` in rad/s, `phase` in rad, t in s since the insertion started
(absolute time, also for terms that start late).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pbn_interfaces_py.schema import spec

KINDS = ("sin", "cos", "const", "ramp")


@dataclass(frozen=True)
class DisturbanceTerm:
    """One additive term of f_y(t) or f_z(t)."""

    channel: str = field(default="y", metadata=spec(choices=("y", "z")))
    kind: str = field(default="sin", metadata=spec(choices=KINDS))
    amp: float = field(default=0.0, metadata=spec(-1.0, 1.0, unit="1/mm (ramp: 1/mm/s)"))
    omega: float = field(default=0.0, metadata=spec(0.0, 1e4, unit="rad/s"))
    phase: float = field(default=0.0, metadata=spec(-10.0, 10.0, unit="rad"))
    t_start: float = field(default=0.0, metadata=spec(0.0, None, unit="s"))
    label: str = field(default="", metadata=spec(doc="name in the paper, e.g. vy1"))

    def value(self, t: float) -> float:
        """Term value at time t (s), 1/mm."""
        if t < self.t_start:
            return 0.0
        if self.kind == "sin":
            return self.amp * math.sin(self.omega * t + self.phase)
        if self.kind == "cos":
            return self.amp * math.cos(self.omega * t + self.phase)
        if self.kind == "const":
            return self.amp
        return self.amp * t


@dataclass(frozen=True)
class Disturbance:
    """f(omega) = (f_y(t), f_z(t)): a sum of terms, with an optional global scale (for sweeps)."""

    terms: tuple[DisturbanceTerm, ...] = ()
    scale: float = field(default=1.0, metadata=spec(0.0, 100.0))

    def __post_init__(self) -> None:
        # precompiled tuples for the hot loop: (is_y, kind index, amp, omega, phase, t_start)
        object.__setattr__(self, "_fast", tuple(
            (tm.channel == "y", KINDS.index(tm.kind), tm.amp * self.scale, tm.omega, tm.phase, tm.t_start)
            for tm in self.terms))

    def __call__(self, t: float) -> tuple[float, float]:
        """(f_y, f_z) at time t (s), 1/mm."""
        fy = fz = 0.0
        for is_y, kind, amp, om, ph, t0 in self._fast:  # type: ignore[attr-defined]
            if t < t0:
                continue
            if kind == 0:
                v = amp * math.sin(om * t + ph)
            elif kind == 1:
                v = amp * math.cos(om * t + ph)
            elif kind == 2:
                v = amp
            else:
                v = amp * t
            if is_y:
                fy += v
            else:
                fz += v
        return fy, fz
