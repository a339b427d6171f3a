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


class GaussianRBFGrid:
    """n x n Gaussian kernels over (v_y, v_z): centres on the grid linspace(lo, hi, n)^2 (rad/s),
    g_j(v) = exp(-|v - mu_j|^2 / (2 sigma^2)) with the 2-D distance (eq. 11 with v the vector)."""

    def __init__(self, n: int, lo: float, hi: float, sigma: float):
        axis = GaussianRBF(n, lo, hi, sigma).centres
        my, mz = np.meshgrid(axis, axis, indexing="ij")
        self.centres = np.stack([my.ravel(), mz.ravel()], axis=1)  # (n^2, 2): (mu_y, mu_z)
        self.sigma = float(sigma)
        self._k = -0.5 / (sigma * sigma)

    def __len__(self) -> int:
        return len(self.centres)

    def __call__(self, vy: float, vz: float) -> np.ndarray:
        """g(v) as an array of n^2 floats."""
        d2 = (vy - self.centres[:, 0]) ** 2 + (vz - self.centres[:, 1]) ** 2
        return np.exp(self._k * d2)

    def regressor(self, vy: float, vz: float) -> np.ndarray:
        """Y (2 x 2 n^2) = [[g(v)^T, 0], [0, g(v)^T]]: the paper's Y, the same g in both rows."""
        g = self(vy, vz)
        m = len(self)
        Y = np.zeros((2, 2 * m))
        Y[0, :m] = g
        Y[1, m:] = g
        return Y
