"""Needle plant: kinematic model eq. (1) with the realised commands of eq. (10).

State x = (x, y, z, phi, theta, psi): tip position (mm) and ZYX Euler angles (rad) of the tip
frame {N}. Inputs: the dimensionless projected offsets delta = (delta_y, delta_z) realised by
the segments. The realised commands (rad/s) are, eq. (10) with the EFM eq. (16) as gradient,

    v_y = (K(theta_d) + f_y(t)) delta_y v1,   v_z = (K(theta_d) + f_z(t)) delta_z v1,

theta_d = atan2(delta_z, delta_y). They are the body angular rates of the tip: omega_z = v_y
(steers the tangent towards +y_N), omega_y = v_z (pitch), omega_x = 0 (the paper's
nonholonomic constraint w_x = 0). The ZYX kinematics are

    x' = v1 cos(th) cos(psi),  y' = v1 cos(th) sin(psi),  z' = -v1 sin(th)       (eq. 1)
    th'  = v_z cos(phi) - v_y sin(phi)
    psi' = (v_z sin(phi) + v_y cos(phi)) / cos(th)
    phi' = (v_z sin(phi) + v_y cos(phi)) tan(th)

With phi = 0 these are exactly eq. (1) with the secant on psi' (as printed, the secant sits on
theta'; the paper's own error model, T = diag(1, sec theta_e), and the ZYX rate equations put
it on psi'). phi' is the roll that w_x = 0 implies; eq. (1) drops it. See docs/derivation.md.

The plant may be another needle than the controllers' model (`pbn_sim.plant_config`, the `plant`
section): its own NeedleParams, its own gradient model in place of eq. (16) (`gain`), and a
multiplier of K by insertion depth (`curvature_scale`, tissue layers). By default it is the model.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pbn_interfaces_py.errors import StateError
from pbn_interfaces_py.needle import NeedleParams

from .disturbance import Disturbance

PITCH_LIMIT = math.radians(80.0)  # rad; ZYX Euler angles are singular at +-90 deg


def realised_commands(t: float, delta: tuple[float, float], params: NeedleParams,
                      disturbance: Disturbance, f: tuple[float, float] | None = None,
                      K: float | None = None) -> tuple[float, float]:
    """(v_y, v_z) in rad/s realised by projected offsets delta at time t, eq. (10) + EFM eq. (16).

    f: the disturbance at t if the caller has it already; K: the curvature gradient if the caller
    has it (a true plant's, `NeedlePlant.gain`), else eq. (16) of params."""
    dy, dz = delta
    if K is None:
        K = params.efm.gain_of_offset(dy, dz)
    fy, fz = disturbance(t) if f is None else f
    return (K + fy) * dy * params.v1, (K + fz) * dz * params.v1


def kinematics(x: tuple[float, ...], v1: float, vy: float, vz: float) -> tuple[float, ...]:
    """x' of the state (x, y, z, phi, theta, psi) for insertion speed v1 and commands vy, vz."""
    _, _, _, ph, th, ps = x
    cth, sth = math.cos(th), math.sin(th)
    cph, sph = math.cos(ph), math.sin(ph)
    a = vz * sph + vy * cph
    return (v1 * cth * math.cos(ps), v1 * cth * math.sin(ps), -v1 * sth,
            a * sth / cth, vz * cph - vy * sph, a / cth)


def dynamics(t: float, x: tuple[float, ...], u: tuple[float, float], params: tuple) -> tuple[float, ...]:
    """python-control style f(t, x, u, params): u = delta (dimensionless), params = (NeedleParams, Disturbance)."""
    needle, dist = params
    vy, vz = realised_commands(t, u, needle, dist)
    return kinematics(x, needle.v1, vy, vz)


class NeedlePlant:
    """Fixed-step RK4 integration of `dynamics` (the paper used Simulink's ODE4).

    The projected offsets are held over a step; the disturbance is evaluated at t, t+h/2, t+h.
    `gain`: the gradient model (`gain_of_offset(dy, dz)`; default eq. 16 of params);
    `curvature_scale(depth mm)`: a multiplier of K by insertion depth (None: 1), evaluated at the
    step's start and held over it, as the offsets are. The depth is v1 t unless the caller gives
    it (a sim that halts inserts less than v1 t).
    """

    def __init__(self, params: NeedleParams, disturbance: Disturbance | None = None, *,
                 gain=None, curvature_scale: Callable[[float], float] | None = None):
        self.params = params
        self.disturbance = disturbance or Disturbance()
        self._efm = gain if gain is not None else params.efm
        self.curvature_scale = curvature_scale

    def gain(self, t: float, dy: float, dz: float, depth: float | None = None) -> float:
        """The curvature gradient K (1/mm) of eq. (10) for offsets (dy, dz) at time t (depth: mm)."""
        K = self._efm.gain_of_offset(dy, dz)
        if self.curvature_scale is None:
            return K
        return K * self.curvature_scale(self.params.v1 * t if depth is None else depth)

    def commands(self, t: float, dy: float, dz: float, f: tuple[float, float] | None = None,
                 depth: float | None = None) -> tuple[float, float]:
        """Realised (v_y, v_z) in rad/s at time t for projected offsets (dy, dz); f = disturbance(t) if known."""
        return realised_commands(t, (dy, dz), self.params, self.disturbance, f, self.gain(t, dy, dz, depth))

    def step(self, t: float, x: tuple[float, ...], dy: float, dz: float, h: float,
             f0: tuple[float, float] | None = None, depth: float | None = None) -> tuple[float, ...]:
        """State after one RK4 step of h seconds from x at time t with offsets (dy, dz) held.

        f0: the disturbance at t if the caller has it (saves one evaluation); depth: the insertion
        depth (mm) at t if not v1 t."""
        v1 = self.params.v1
        K = self.gain(t, dy, dz, depth)
        dist = self.disturbance
        fy, fz = dist(t) if f0 is None else f0
        k1 = kinematics(x, v1, (K + fy) * dy * v1, (K + fz) * dz * v1)
        fy, fz = dist(t + 0.5 * h)
        vy, vz = (K + fy) * dy * v1, (K + fz) * dz * v1
        x2 = tuple(a + 0.5 * h * b for a, b in zip(x, k1))
        k2 = kinematics(x2, v1, vy, vz)
        x3 = tuple(a + 0.5 * h * b for a, b in zip(x, k2))
        k3 = kinematics(x3, v1, vy, vz)
        fy, fz = dist(t + h)
        x4 = tuple(a + h * b for a, b in zip(x, k3))
        k4 = kinematics(x4, v1, (K + fy) * dy * v1, (K + fz) * dz * v1)
        xn = tuple(a + h / 6.0 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4))
        if not abs(xn[4]) < PITCH_LIMIT:
            raise StateError(f"tip pitch {math.degrees(xn[4]):.1f} deg left the model's domain "
                             f"(|theta| < {math.degrees(PITCH_LIMIT):.0f} deg); the needle is steering "
                             "off the path: check the initial error and the HLC gains")
        return xn


def rk4_commands(x: tuple[float, ...], v1: float, vy: float, vz: float, h: float) -> tuple[float, ...]:
    """One RK4 step of `kinematics` with the commands (rad/s) themselves held: an ideal inner loop."""
    k1 = kinematics(x, v1, vy, vz)
    k2 = kinematics(tuple(a + 0.5 * h * b for a, b in zip(x, k1)), v1, vy, vz)
    k3 = kinematics(tuple(a + 0.5 * h * b for a, b in zip(x, k2)), v1, vy, vz)
    k4 = kinematics(tuple(a + h * b for a, b in zip(x, k3)), v1, vy, vz)
    return tuple(a + h / 6.0 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4))
