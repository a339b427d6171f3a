"""Experimental Fitting Model of curvature, eq. (16).

The curvature gradient depends on the plane of steering theta (angle of the projected offset
in the needle cross-section, measured from the +y axis towards +z):

    K(theta) = 1/4 alpha1 (sqrt(2) - 2 cos(4 theta)) + alpha2,
    [alpha1, alpha2]^T = [[1/4 (sqrt2 - 2), 1], [1/4 (sqrt2 + 2), 1]]^-1 [Kmin, Kmax]^T

which simplifies to K(theta) = Kmin + (Kmax - Kmin) sin^2(2 theta): Kmax on the segment planes
(2i+1) pi/4 (one forward segment), Kmin on the planes i pi/2 (two forward segments). Units 1/mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ExperimentalFittingModel:
    """K(theta) between kmin (planes i pi/2) and kmax (planes (2i+1) pi/4), in 1/mm."""

    kmin: float
    kmax: float

    def __post_init__(self) -> None:
        if not 0 < self.kmin <= self.kmax:
            raise ValueError(f"EFM needs 0 < kmin <= kmax, got kmin={self.kmin}, kmax={self.kmax}")

    @property
    def alphas(self) -> tuple[float, float]:
        """(alpha1, alpha2) of eq. (16), solved from the 2x2 system as printed."""
        A = np.array([[0.25 * (math.sqrt(2) - 2), 1.0], [0.25 * (math.sqrt(2) + 2), 1.0]])
        a1, a2 = np.linalg.solve(A, [self.kmin, self.kmax])
        return float(a1), float(a2)

    @property
    def mean(self) -> float:
        """Average gradient (Kmin + Kmax)/2: the paper's constant K_i of eq. (10), footnote 1."""
        return 0.5 * (self.kmin + self.kmax)

    def gain(self, theta: float) -> float:
        """Curvature gradient on steering plane theta (rad), closed form of eq. (16)."""
        s = math.sin(2.0 * theta)
        return self.kmin + (self.kmax - self.kmin) * s * s

    def gain_of_offset(self, dy: float, dz: float) -> float:
        """K for a projected offset (dy, dz): sin^2(2 theta) = (2 dy dz / |d|^2)^2, no trig."""
        r2 = dy * dy + dz * dz
        if r2 <= 1e-300:
            return self.kmin
        s = 2.0 * dy * dz / r2
        return self.kmin + (self.kmax - self.kmin) * s * s
