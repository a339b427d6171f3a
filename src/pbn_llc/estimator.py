"""Estimate the realised commands v = (v_y, v_z) from consecutive tip poses.

v_y, v_z are the tip's body angular rates omega_z, omega_y (eq. 1, omega_x = 0). Between two
tracker samples R_a, R_b taken dt apart, the body rotation R_a^T R_b = exp(dt [omega]x) gives

    omega = vee(log(R_a^T R_b)) / dt,

exact for a constant rate over the interval (the plant holds the commands over a step). The
first-order approximation (R_a^T R_b - R_b^T R_a)/(2 dt) is used when the angle is small,
which it always is at tracker rates (|omega| dt < 1e-3 rad).
"""

from __future__ import annotations

import math


def body_rates(Ra, Rb, dt: float) -> tuple[float, float, float]:
    """(omega_x, omega_y, omega_z) in rad/s of the rotation from Ra to Rb (row-major 3x3) over dt."""
    # M = Ra^T Rb; we need its antisymmetric part and trace
    def m(i: int, j: int) -> float:
        return Ra[i] * Rb[j] + Ra[3 + i] * Rb[3 + j] + Ra[6 + i] * Rb[6 + j]

    m12, m21 = m(1, 2), m(2, 1)
    m20, m02 = m(2, 0), m(0, 2)
    m01, m10 = m(0, 1), m(1, 0)
    tr = m(0, 0) + m(1, 1) + m(2, 2)
    wx, wy, wz = 0.5 * (m21 - m12), 0.5 * (m02 - m20), 0.5 * (m10 - m01)
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    angle = math.atan2(s, 0.5 * (tr - 1.0))
    scale = angle / s if s > 1e-12 else 1.0
    return wx * scale / dt, wy * scale / dt, wz * scale / dt


class CommandEstimator:
    """Realised (v_y, v_z) from tracker orientations; holds the last estimate between samples.

    tau (s) > 0 low-passes the estimate (first order): differentiating a noisy orientation
    amplifies its noise by sqrt(2)/dt, so a tracker with noise needs it (the paper assumes a
    filtered tip configuration, Sec. III-B).
    """

    def __init__(self, tau: float = 0.0) -> None:
        self.tau = float(tau)
        self.reset()

    def reset(self) -> None:
        self._R = None
        self._t = None
        self.vy = self.vz = 0.0
        self.valid = False

    def update(self, t: float, R) -> tuple[float, float]:
        """Feed the orientation sampled at time t (s); returns the current (v_y, v_z) estimate."""
        if self._R is not None and t > self._t:
            h = t - self._t
            _, wy, wz = body_rates(self._R, R, h)
            if self.tau > 0 and self.valid:
                a = h / (self.tau + h)
                wz, wy = self.vy + a * (wz - self.vy), self.vz + a * (wy - self.vz)
            self.vy, self.vz, self.valid = wz, wy, True
        self._R, self._t = R, t
        return self.vy, self.vz
