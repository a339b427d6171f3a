"""Tracker measurements of the tip pose: residuals and their Jacobians H.

6-DOF (a pose sensor): z = (p_m, R_m) with R_m = R Exp(n), n ~ N(0, sigma_theta^2 I3),
p_m = p + N(0, sigma_p^2 I3). Residual nu = (p_m - p_hat, Log(R_hat^T R_m)); to first order
nu = (dp, dtheta) + noise, so H = [I6 0] (H dx picks dp and dtheta).

5-DOF (a single-coil sensor): position and the needle axis d_m = R_m e1; the roll of R_m is
ignored. u = R_hat^T d_m = e1 + dtheta x e1 = (1, dtheta_z, -dtheta_y) to first order; the
residual on the direction is the rotation vector taking e1 to u, w = e1 x u / |e1 x u| * angle,
whose y and z components are (dtheta_y, dtheta_z) (w_x = 0 always). So H picks dp, dtheta_y,
dtheta_z: roll (dtheta_x) does not enter a single 5-DOF sample.

Both H are rows of the 8x8 identity; `INDEX[dof]` lists them (the filter uses the index
instead of multiplying by H).
"""

from __future__ import annotations

import math

import numpy as np

from . import so3
from .model import E1, N

INDEX = {6: np.array([0, 1, 2, 3, 4, 5]), 5: np.array([0, 1, 2, 4, 5])}


def jacobian(dof: int) -> np.ndarray:
    """H (dof x 8) of the 6-DOF or 5-DOF residual."""
    return np.eye(N)[INDEX[dof]]


def noise(dof: int, sigma_p: float, sigma_theta: float) -> np.ndarray:
    """Diagonal of the measurement covariance (dof,): sigma_p^2 on position, sigma_theta^2 on angles."""
    return np.array([sigma_p ** 2] * 3 + [sigma_theta ** 2] * (dof - 3))


def direction_residual(R_hat: np.ndarray, d_m: np.ndarray) -> np.ndarray:
    """(w_y, w_z) of the rotation vector taking e1 to R_hat^T d_m, in {N} (rad)."""
    u = R_hat.T @ d_m
    wy, wz = -float(u[2]), float(u[1])  # e1 x u = (0, -u_z, u_y)
    s = math.hypot(wy, wz)
    scale = math.atan2(s, float(u[0])) / s if s > 1e-12 else 1.0
    return np.array([wy * scale, wz * scale])


def residual(dof: int, p_hat: np.ndarray, R_hat: np.ndarray, p_m: np.ndarray, R_m: np.ndarray) -> np.ndarray:
    """nu (dof,): the measurement (p_m, R_m) minus its prediction from (p_hat, R_hat)."""
    if dof == 6:
        return np.concatenate((p_m - p_hat, so3.log(R_hat.T @ R_m)))
    return np.concatenate((p_m - p_hat, direction_residual(R_hat, R_m @ E1)))
