"""Process model of the tip: the needle's kinematics, eq. (1), driven by eq. (10) with the EFM, eq. (16).

Nominal state: p (3, mm, world), R (tip frame {N} in the world), f = (f_y, f_z) (1/mm).
Input u = (v1 mm/s, delta_y, delta_z), held over a step. Realised commands, eq. (10):

    v_y = (K(theta_d) + f_y) delta_y v1,   v_z = (K(theta_d) + f_z) delta_z v1,

K from the EFM (eq. 16), theta_d = atan2(delta_z, delta_y). Body rates omega = (0, v_z, v_y)
(omega_x = 0: no spinning). Continuous time: p' = v1 R e1, R' = R [omega]x, f' = white noise.

With u and f held, omega is constant over a step of dt and the step is exact (`step`):

    R+ = R Exp(phi),   p+ = p + v1 dt R J_l(phi) e1,   phi = omega dt.

Error state dx = (dp, dtheta, df) with R = R_hat Exp(dtheta). Its transition over the step
(first order in dx, exact in dt; `step`) is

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
_EYE = np.eye(N)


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


def step(p: np.ndarray, R: np.ndarray, omega: np.ndarray, u, dt: float
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p+, R+, F) of one exact step of dt seconds at body rate omega = (0, a/dt, b/dt).

    Written out for omega_x = 0, so that phi = (0, a, b): with the coefficient functions
    A = sin c / c, B = (1 - cos c)/c^2, C = (c - sin c)/c^3 (c = |phi|) and their rates
    dB = B'(c)/c, dC = C'(c)/c, and [phi]x^2 = phi phi^T - c^2 I,
        Exp(phi)    = I + A [phi]x + B [phi]x^2
        J_l(phi) e1 = (1 - C c^2, B b, -B a)
        J_r(phi)    = I - B [phi]x + C [phi]x^2
        G = d(J_l e1)/d phi, columns y and z: (-(2C + dC c^2) a, dB a b, -B - dB a^2) and
            (-(2C + dC c^2) b, B + dB b^2, -dB a b).
    so3's general exp/left_jacobian/right_jacobian/left_jacobian_rate give the same (tested)."""
    v1, dy, dz = u
    a, b = float(omega[1]) * dt, float(omega[2]) * dt
    c2, ab, aa, bb = a * a + b * b, a * b, a * a, b * b
    A, B, C = so3.coefficients(c2)
    dB, dC = so3.coefficient_rates(c2)
    h = v1 * dt
    g0, g1, g2 = h * (1.0 - C * c2), h * B * b, -h * B * a     # the chord v1 dt J_l(phi) e1
    by, bz = dy * v1 * dt, dz * v1 * dt                       # B dt = (d phi/d f_y, d phi/d f_z)
    e = h * (2.0 * C + dC * c2)
    E = ((1.0 - B * c2, -A * b, A * a), (A * b, 1.0 - B * bb, B * ab), (-A * a, B * ab, 1.0 - B * aa))
    # one 3x14 array, R times its first 9 columns at once:
    # -[chord]x (3) | v1 dt G B dt (2) | Exp(phi) (3) | chord (1) | Exp(phi)^T (3) | J_r B dt (2)
    X = np.array([(0.0, g2, -g1, -e * b * by, -e * a * bz, *E[0], g0, E[0][0], E[1][0], E[2][0],
                   -B * a * by, B * b * bz),
                  (-g2, 0.0, g0, h * (B + dB * bb) * by, h * dB * ab * bz, *E[1], g1, E[0][1], E[1][1], E[2][1],
                   C * ab * by, (1.0 - C * bb) * bz),
                  (g1, -g0, 0.0, -h * dB * ab * by, -h * (B + dB * aa) * bz, *E[2], g2, E[0][2], E[1][2], E[2][2],
                   (1.0 - C * aa) * by, C * ab * bz)])
    Y = R @ X[:, 0:9]
    F = _EYE.copy()
    F[0:3, 3:8] = Y[:, 0:5]
    F[3:6, 3:8] = X[:, 9:14]
    return p + Y[:, 8], Y[:, 5:8].copy(), F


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
