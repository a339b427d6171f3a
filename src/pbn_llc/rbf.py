"""Gaussian radial basis functions, eq. (11): g_j(v) = exp(-|v - mu_j|^2 / (2 sigma^2))."""

from __future__ import annotations

import math

import numpy as np


class GaussianRBF:
    """m Gaussian kernels with centres equally spaced on [lo, hi] (rad/s) and width sigma."""

    def __init__(self, m: int, lo: float, hi: float, sigma: float):
        self.centres = np.linspace(lo, hi, m) if m > 1 else np.array([0.5 * (lo + hi)])
        self.sigma = float(sigma)
        self._mu = self.centres.tolist()
        self._k = -0.5 / (sigma * sigma)

    def __len__(self) -> int:
        return len(self._mu)

    def __call__(self, v: float) -> list[float]:
        """g(v) as a list of m floats."""
        k = self._k
        return [math.exp(k * (v - mu) * (v - mu)) for mu in self._mu]

    def regressor(self, vy: float, vz: float) -> np.ndarray:
        """Y (2 x 2m) = [[g(v_y)^T, 0], [0, g(v_z)^T]] as in Sec. II-C."""
        m = len(self)
        Y = np.zeros((2, 2 * m))
        Y[0, :m] = self(vy)
        Y[1, m:] = self(vz)
        return Y
