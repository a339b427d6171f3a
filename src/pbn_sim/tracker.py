"""`TrackerModel`: the simulated EM tracker, written once for the in-process loop and the
em_tracker node.

Each control step the true tip pose (position mm, row-major rotation) goes in and the
measurement the controllers get comes out, in this order:
1. latency: the sample taken `sim.tracker_delay_steps` control periods earlier (the first
   sample until that many have been taken);
2. dropout: with probability sim.tracker_dropout the sample is missing (None);
3. bias: a slowly drifting offset, a random walk of sim.tracker_bias_walk_mm per sqrt(s) on
   each position axis and sim.tracker_bias_walk_rad per sqrt(s) on each ZYX angle;
4. white Gaussian noise: sim.tracker_noise_mm on each position axis, sim.tracker_noise_rad on
   each ZYX Euler angle (1-sigma);
5. 5-DOF (sim.tracker_five_dof): only the position and the needle axis survive; the roll is
   rebuilt with no spin from +y at the first sample (`RollTransport`), as the rig's sources do.
All draws come from one generator seeded with sim.seed, in that order and only for the effects
that are configured, so the loop and the node measure the same sequence and a config without
them draws exactly the white noise it always did.
"""

from __future__ import annotations

import math
import random
from collections import deque

from pbn_interfaces_py.rotations import euler_zyx, rotation
from pbn_tracking.five_dof import RollTransport

from .config import SimConfig

Pose = tuple[tuple[float, float, float], tuple[float, ...]]


class TrackerModel:
    def __init__(self, sim: SimConfig):
        self.cfg = sim
        self.dt = sim.control_period
        self.noisy = sim.tracker_noise_mm > 0 or sim.tracker_noise_rad > 0
        self.drifts = sim.tracker_bias_walk_mm > 0 or sim.tracker_bias_walk_rad > 0
        # a perfect tracker: every sample is the true pose of the step
        self.perfect = not (self.noisy or self.drifts or sim.tracker_delay_steps or sim.tracker_dropout
                            or sim.tracker_five_dof)
        self.reset()

    def reset(self) -> None:
        self.rng = random.Random(self.cfg.seed)
        self.delayed: deque[Pose] = deque(maxlen=self.cfg.tracker_delay_steps + 1)
        self.bias = [0.0] * 6
        self.roll = RollTransport() if self.cfg.tracker_five_dof else None
        self.missing = 0

    def measure(self, p_mm, R) -> Pose | None:
        """The sample the controllers get this control step for the true tip pose (p_mm, R), or None."""
        self.delayed.append((tuple(p_mm), tuple(R)))
        p, R = self.delayed[0]
        sc = self.cfg
        if sc.tracker_dropout > 0 and self.rng.random() < sc.tracker_dropout:
            self.missing += 1
            return None
        if self.drifts:
            self._walk_bias()
        if self.noisy or self.drifts:
            p, R = self._perturb(p, R)
        if self.roll is not None:
            R = tuple(self.roll.frame((R[0], R[3], R[6])).reshape(-1).tolist())
        return p, R

    def _walk_bias(self) -> None:
        gauss, sq = self.rng.gauss, math.sqrt(self.dt)
        s_mm, s_rad = self.cfg.tracker_bias_walk_mm * sq, self.cfg.tracker_bias_walk_rad * sq
        self.bias = [b + gauss(0.0, s_mm if i < 3 else s_rad) for i, b in enumerate(self.bias)]

    def _perturb(self, p, R) -> Pose:
        gauss, b = self.rng.gauss, self.bias
        s_mm, s_rad = self.cfg.tracker_noise_mm, self.cfg.tracker_noise_rad
        if self.noisy:
            p = tuple(v + b[i] + gauss(0.0, s_mm) for i, v in enumerate(p))
            ang = tuple(a + b[3 + i] + gauss(0.0, s_rad) for i, a in enumerate(euler_zyx(R)))
        else:
            p = tuple(v + b[i] for i, v in enumerate(p))
            ang = tuple(a + b[3 + i] for i, a in enumerate(euler_zyx(R)))
        return p, rotation(*ang)
