"""`TrackerModel`: the simulated EM tracker, written once for the in-process loop and the
em_tracker node.

A sample of the true tip pose (position mm, row-major rotation) becomes a measurement with white
Gaussian noise: sim.tracker_noise_mm on each position axis and sim.tracker_noise_rad on each ZYX
Euler angle (1-sigma), drawn from one seeded generator (sim.seed) in a fixed order (x, y, z,
phi, theta, psi), so that the loop and the node measure the same sequence. No noise configured:
the true pose unchanged and no draws.
"""

from __future__ import annotations

import random

from pbn_interfaces_py.rotations import euler_zyx, rotation

from .config import SimConfig


class TrackerModel:
    def __init__(self, sim: SimConfig):
        self.sigma_mm = sim.tracker_noise_mm
        self.sigma_rad = sim.tracker_noise_rad
        self.noisy = self.sigma_mm > 0 or self.sigma_rad > 0
        self.seed = sim.seed
        self.reset()

    def reset(self) -> None:
        self.rng = random.Random(self.seed)

    def measure(self, p_mm, R) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        """(position mm, rotation) the tracker reports for the true tip pose (p_mm, R)."""
        if not self.noisy:
            return tuple(p_mm), tuple(R)
        gauss = self.rng.gauss
        p = tuple(v + gauss(0.0, self.sigma_mm) for v in p_mm)
        ph, th, ps = (a + gauss(0.0, self.sigma_rad) for a in euler_zyx(R))
        return p, rotation(ph, th, ps)
