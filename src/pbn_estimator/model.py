"""Process model of the tip: the needle's kinematics, eq. (1), driven by eq. (10) with the EFM, eq. (16).

Nominal state: p (3, mm, world), R (tip frame {N} in the world), f = (f_y, f_z) (1/mm).
Input u = (v1 mm/s, delta_y, delta_z), held over a step. Realised commands, eq. (10):

    v_y = (K(theta_d) + f_y) delta_y v1,   v_z = (K(theta_d) + f_z) delta_z v1,

K from the EFM (eq. 16), theta_d = atan2(delta_z, delta_y). Body rates omega = (0, v_z, v_y)
(omega_x = 0: no spinning). Continuous time: p' = v1 R e1, R' = R [omega]x, f' = white noise.

With u and f held, omega is constant over a step of dt and the step is exact:

    R+ = R Exp(phi),   p+ = p + v1 dt R J_l(phi) e1,   phi = omega dt.

Error state dx = (dp, dtheta, df) with R = R_hat Exp(dtheta). Its transition over the step
(first order in dx, exact in dt; `transition`) is

    dp+     = dp - v1 dt R [J_l(phi) e1]x dtheta + v1 dt^2 R G(phi) B df
    dtheta+ = Exp(phi)^T dtheta + J_r(phi) B dt df
    df+     = df

with B = d omega / d f = [[0, 0], [0, delta_z v1], [delta_y v1, 0]] and G = d(J_l(phi) e1)/d phi.
The continuous-time A of dx' = A dx (`error_dynamics`) is its dt -> 0 limit,
A = [[0, -v1 R [e1]x, 0], [0, -[omega]x, B], [0, 0, 0]].
"""

from __future__ import annotations

import numpy as np

from pbn_interfaces_py.efm import ExperimentalFittingModel

from . import so3

N = 8  # error-state dimension: dp (0:3), dtheta (3:6), df (6:8)
E1 = np.array([1.0, 0.0, 0.0])  # the needle axis in {N}


def gain(efm: ExperimentalFittingModel, u) -> float:
    """K(theta_d) of eq. (16) for the input's projected offset (1/mm)."""
    return efm.gain_of_offset(u[1], u[2])


def commands(u, f, K: float) -> tuple[float, float]:
    """(v_y, v_z) in rad/s, eq. (10)."""
    v1, dy, dz = u
    return (K + float(f[0])) * dy * v1, (K + float(f[1])) * dz * v1


def body_rates(u, f, K: float) -> np.ndarray:
    """omega = (0, v_z, v_y) in rad/s: the tip's angular velocity in {N}."""
    vy, vz = commands(u, f, K)
    return np.array([0.0, vz, vy])


def input_matrix(u) -> np.ndarray:
    """B = d omega / d f (3x2): f_y scales omega_z = v_y, f_z scales omega_y = v_z."""
    v1, dy, dz = u
    return np.array([[0.0, 0.0], [0.0, dz * v1], [dy * v1, 0.0]])


def propagate(p: np.ndarray, R: np.ndarray, omega: np.ndarray, v1: float, dt: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """(p+, R+) after dt seconds at constant body rate omega and insertion speed v1 (exact)."""
    phi = omega * dt
    return p + (v1 * dt) * (R @ (so3.left_jacobian(phi) @ E1)), R @ so3.exp(phi)


def transition(R: np.ndarray, omega: np.ndarray, u, dt: float) -> np.ndarray:
    """F (8x8): dx+ = F dx over the step from nominal rotation R (before the step)."""
    v1 = u[0]
    phi = omega * dt
    B = input_matrix(u)
    F = np.eye(N)
    F[0:3, 3:6] = -(v1 * dt) * (R @ so3.skew(so3.left_jacobian(phi) @ E1))
    F[0:3, 6:8] = (v1 * dt * dt) * (R @ so3.left_jacobian_rate(phi, E1) @ B)
    F[3:6, 3:6] = so3.exp(phi).T
    F[3:6, 6:8] = dt * (so3.right_jacobian(phi) @ B)
    return F


def error_dynamics(R: np.ndarray, omega: np.ndarray, u) -> np.ndarray:
    """A (8x8) of the continuous-time error dynamics dx' = A dx."""
    A = np.zeros((N, N))
    A[0:3, 3:6] = -u[0] * (R @ so3.skew(E1))
    A[3:6, 3:6] = -so3.skew(omega)
    A[3:6, 6:8] = input_matrix(u)
    return A


def process_noise(q_p: float, q_theta: float, q_f: float, dt: float) -> np.ndarray:
    """Diagonal of Q (8,) over dt: white-noise densities times dt (first order in dt)."""
    return dt * np.array([q_p] * 3 + [q_theta] * 3 + [q_f] * 2)
