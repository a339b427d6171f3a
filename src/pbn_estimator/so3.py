"""The rotation group SO(3) for the error-state filter: hat/vee, Exp, Log and the Jacobians.

Conventions (docs/derivation.md, "Tip-state estimation"): a perturbation is right-multiplicative,
R = R_hat Exp(dtheta), so dtheta is a rotation vector in the tip's own frame {N}.
Exp(phi) = I + sin(a)/a [phi]x + (1 - cos a)/a^2 [phi]x^2 (Rodrigues, a = |phi|);
J_l(phi) = I + (1 - cos a)/a^2 [phi]x + (a - sin a)/a^3 [phi]x^2 and J_r(phi) = J_l(-phi), so
Exp(phi + d) = Exp(phi) Exp(J_r(phi) d) to first order, and the integral
int_0^1 Exp(s phi) ds = J_l(phi). Small angles use Taylor series (no cancellation).
All functions take and return numpy arrays (3-vectors, 3x3 matrices).
"""

from __future__ import annotations

import math

import numpy as np

SMALL = 1e-2  # rad; below it the coefficient functions use their Taylor series


def skew(w) -> np.ndarray:
    """[w]x, the 3x3 matrix with [w]x v = w x v."""
    x, y, z = float(w[0]), float(w[1]), float(w[2])
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def vee(M) -> np.ndarray:
    """The vector of the antisymmetric part of M: vee([w]x) = w."""
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


def coefficients(a2: float) -> tuple[float, float, float]:
    """(sin a / a, (1 - cos a)/a^2, (a - sin a)/a^3) for a^2 = |phi|^2."""
    if a2 < SMALL * SMALL:
        return 1.0 - a2 / 6.0 * (1.0 - a2 / 20.0), 0.5 - a2 / 24.0 * (1.0 - a2 / 30.0), \
            1.0 / 6.0 - a2 / 120.0 * (1.0 - a2 / 42.0)
    a = math.sqrt(a2)
    s, c = math.sin(a), math.cos(a)
    return s / a, (1.0 - c) / a2, (a - s) / (a2 * a)


def exp(phi) -> np.ndarray:
    """Exp(phi): the rotation by |phi| about phi/|phi|, I + A [phi]x + B (phi phi^T - |phi|^2 I)."""
    x, y, z = float(phi[0]), float(phi[1]), float(phi[2])
    a2 = x * x + y * y + z * z
    A, B, _ = coefficients(a2)
    c = 1.0 - B * a2
    return np.array([[c + B * x * x, B * x * y - A * z, B * x * z + A * y],
                     [B * x * y + A * z, c + B * y * y, B * y * z - A * x],
                     [B * x * z - A * y, B * y * z + A * x, c + B * z * z]])


def log(R) -> np.ndarray:
    """Log(R): the rotation vector of R (angle in [0, pi]); inverse of exp."""
    R = np.asarray(R, dtype=float)
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    wx, wy, wz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)  # sin(a) n
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    c = 0.5 * (r00 + r11 + r22 - 1.0)                                     # cos(a)
    angle = math.atan2(s, c)
    if c > -0.99:  # away from pi the antisymmetric part fixes the axis
        k = angle / s if s > 1e-12 else 1.0
        return np.array([wx * k, wy * k, wz * k])
    # near pi: the axis from the symmetric part, R + R^T = 2 cos(a) I + 2 (1 - cos a) n n^T
    M = 0.5 * (R + R.T) - c * np.eye(3)
    i = int(np.argmax(np.diag(M)))
    n = M[i] / np.linalg.norm(M[i])
    if n @ (wx, wy, wz) < 0:
        n = -n
    return n * angle


def left_jacobian(phi) -> np.ndarray:
    """J_l(phi) = int_0^1 Exp(s phi) ds."""
    W = skew(phi)
    _, B, C = coefficients(float(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2))
    return np.eye(3) + B * W + C * (W @ W)


def right_jacobian(phi) -> np.ndarray:
    """J_r(phi) = J_l(-phi): Exp(phi + d) = Exp(phi) Exp(J_r(phi) d) + O(|d|^2)."""
    return left_jacobian(-np.asarray(phi, dtype=float))


def coefficient_rates(a2: float) -> tuple[float, float]:
    """(B'(a)/a, C'(a)/a) of B = (1 - cos a)/a^2, C = (a - sin a)/a^3."""
    if a2 < SMALL * SMALL:
        return -1.0 / 12.0 + a2 / 180.0, -1.0 / 60.0 + a2 / 1260.0
    a = math.sqrt(a2)
    s, c = math.sin(a), math.cos(a)
    return (a * s - 2.0 * (1.0 - c)) / (a2 * a2), ((1.0 - c) * a - 3.0 * (a - s)) / (a2 * a2 * a)


def left_jacobian_rate(phi, v) -> np.ndarray:
    """d/dphi (J_l(phi) v), 3x3: the derivative of the chord int_0^1 Exp(s phi) v ds."""
    phi = np.asarray(phi, dtype=float)
    v = np.asarray(v, dtype=float)
    _, B, C = coefficients(float(phi @ phi))
    dB, dC = coefficient_rates(float(phi @ phi))
    pv = np.cross(phi, v)          # phi x v
    ppv = np.cross(phi, pv)        # phi x (phi x v) = phi (phi.v) - v |phi|^2
    d_ppv = float(phi @ v) * np.eye(3) + np.outer(phi, v) - 2.0 * np.outer(v, phi)
    return -B * skew(v) + dB * np.outer(pv, phi) + C * d_ppv + dC * np.outer(ppv, phi)
