"""High-level path-following controller in the parallel transport frame (eqs. 3-5).

Error model (derived in docs/derivation.md; resolved in {P}):

    x_e' = -s'(1 - k1 y_e - k2 z_e) + v1 cos(th_e) cos(psi_e)
    y_e' = -s' k1 x_e + v1 cos(th_e) sin(psi_e)
    z_e' = -s' k2 x_e - v1 sin(th_e)            (the paper prints +s' k2 x_e: a sign typo)
    [th_e', psi_e']^T = D + T [v_z, v_y]^T,  D = [s' k2 cos(psi_e), -s'(k1 - k2 tan(th_e) sin(psi_e))]
                                             T = diag(1, sec(th_e))   (at phi_e = 0)

Approach angles (eq. 3), with the sign of rho_psi fixed so that V' < 0 (see docs):

    rho_th = asin(z_e / (|z_e| + d1)),   rho_psi = -asin(y_e / (|y_e| + d2))

Virtual target (eq. 4): s' = Ka x_e + v1 cos(th_e) cos(psi_e).  Commands (eq. 5):

    u_th  = -Kb (th_e - rho_th) + (c2/c1) z_e v1 (sin th_e - sin rho_th)/(th_e - rho_th) + rho_th'
    u_psi = -Kc (psi_e - rho_psi) - (c2/c1) y_e v1 cos(th_e) (sin psi_e - sin rho_psi)/(psi_e - rho_psi) + rho_psi'
    [v_z, v_y]_ref = T^-1 ([u_th, u_psi] - D)

With hlc.approach_limit > 0 each channel's approach heading rho + (cross term)/Kb is bounded by it
(`_bounded`; docs/derivation.md, "Approach heading bound").

T^-1 and D are applied in their exact form for any relative roll phi_e (Kaminer et al. [24]);
at phi_e = 0 this is the paper's eq. (5) term by term.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pbn_interfaces_py.live import check_live

from .config import HLCConfig
from .path import ReferencePath


@dataclass(frozen=True)
class TipPose:
    """Measured tip pose: position p (mm, world) and rotation R (row-major 3x3, columns = tip axes)."""

    p: tuple[float, float, float]
    R: tuple[float, ...]


@dataclass(frozen=True)
class HLCCommand:
    """Reference commands (rad/s): v_y steers towards +y_N, v_z is the pitch rate (eq. 1)."""

    vy: float
    vz: float
    saturated: bool
    finished: bool


def _sin_diff_ratio(a: float, b: float) -> float:
    """(sin a - sin b) / (a - b), continuous at a = b (= cos a)."""
    h = 0.5 * (a - b)
    if abs(h) < 1e-8:
        return math.cos(a)
    return math.cos(0.5 * (a + b)) * math.sin(h) / h


class PathFollowingHLC:
    """The HLC as a plain object: reset(), step(pose, dt) -> HLCCommand, log() -> dict.

    Holds the virtual target's arc length s (mm), integrated with eq. (4).
    """

    def __init__(self, config: HLCConfig, path: ReferencePath, v1: float, kmax: float):
        self.path, self.v1, self.kmax = path, float(v1), float(kmax)
        self._use(config)
        self.reset()

    def _use(self, config: HLCConfig) -> None:
        self.config = config
        self._g = config.c2 / config.c1
        rho = config.printed_signs or config.printed_rho_psi
        crs = config.printed_signs or config.printed_cross_term
        self._sy = 1.0 if rho else -1.0   # sign of rho_psi (eq. 3)
        self._sx = 1.0 if crs else -1.0   # sign of the u_psi cross term (eq. 5)
        self._cos = not crs               # the corrected cross term carries cos(theta_e)

    def set_config(self, config: HLCConfig) -> None:
        """New gains from the next step on; s (the virtual target) is kept. Only live fields
        (pbn_interfaces_py.live) may differ: a ConfigError names a read-only one."""
        check_live("hlc", self.config, config)
        self._use(config)

    def reset(self, s0: float = 0.0) -> None:
        self.s = float(s0)
        self._log: dict = {}

    def errors(self, pose: TipPose) -> tuple[float, ...]:
        """(x_e, y_e, z_e, phi_e, theta_e, psi_e) of the tip w.r.t. {P}(s), resolved in {P}."""
        p_p, R_p, _, _ = self.path.lookup(self.s)
        return _errors(pose, p_p, R_p)

    def step(self, pose: TipPose, dt: float) -> HLCCommand:
        """Commands for the measured pose, then advance s by s' dt (dt in s)."""
        c = self.config
        v1 = self.v1
        p_p, R_p, k1, k2 = self.path.lookup(self.s)
        xe, ye, ze, phe, the, pse = _errors(pose, p_p, R_p)
        cth, sth = math.cos(the), math.sin(the)
        cps, sps = math.cos(pse), math.sin(pse)
        sdot = c.ka * xe + v1 * cth * cps                                  # eq. (4)
        # approach angles (eq. 3) and their time derivatives
        gz = ze / (abs(ze) + c.d1)
        gy = ye / (abs(ye) + c.d2)
        rho_t = math.asin(gz)
        rho_p = self._sy * math.asin(gy)
        ze_dot = -sdot * k2 * xe - v1 * sth
        ye_dot = -sdot * k1 * xe + v1 * cth * sps
        qz, qy = abs(ze) + c.d1, abs(ye) + c.d2  # squared as q * q: x ** 2 is libm's pow, not always x * x
        rho_t_dot = c.d1 / (qz * qz * math.sqrt(1.0 - gz * gz)) * ze_dot
        rho_p_dot = self._sy * c.d2 / (qy * qy * math.sqrt(1.0 - gy * gy)) * ye_dot
        et, ep = the - rho_t, pse - rho_p
        cross_t = self._g * ze * v1 * _sin_diff_ratio(the, rho_t)
        u_t = _bounded(-c.kb * et + cross_t + rho_t_dot, the, rho_t, cross_t, c.kb, c.approach_limit)
        cross = cth if self._cos else 1.0
        cross_p = self._sx * self._g * ye * v1 * cross * _sin_diff_ratio(pse, rho_p)
        u_p = _bounded(-c.kc * ep + cross_p + rho_p_dot, pse, rho_p, cross_p, c.kc, c.approach_limit)
        # eq. (5) in exact form: omega_e = Rot(phi_e) [u_t, u_p cos th_e]; v = omega_e + R_N^T omega_P
        cf, sf = math.cos(phe), math.sin(phe)
        wy = cf * u_t + sf * u_p * cth
        wz = -sf * u_t + cf * u_p * cth
        R = pose.R
        # omega_P (world) = s' (-k2 N1 + k1 N2); N1, N2 are columns 1, 2 of R_p
        ox = sdot * (-k2 * R_p[1] + k1 * R_p[2])
        oy = sdot * (-k2 * R_p[4] + k1 * R_p[5])
        oz = sdot * (-k2 * R_p[7] + k1 * R_p[8])
        vz = wy + R[1] * ox + R[4] * oy + R[7] * oz   # tip y axis = column 1 of R
        vy = wz + R[2] * ox + R[5] * oy + R[8] * oz   # tip z axis = column 2 of R
        saturated = False
        if c.saturate:
            vmax = self.kmax * v1
            n = math.hypot(vy, vz)
            if n > vmax:
                vy, vz, saturated = vy * vmax / n, vz * vmax / n, True
        s_prev = self.s
        self.s = min(max(self.s + sdot * dt, self.path.s_min), self.path.s_max)
        finished = self.s >= self.path.length
        self._log = {"s": s_prev, "s_dot": sdot, "xe": xe, "ye": ye, "ze": ze, "phi_e": phe,
                     "theta_e": the, "psi_e": pse, "rho_theta": rho_t, "rho_psi": rho_p,
                     "vy_ref": vy, "vz_ref": vz, "saturated": saturated}
        return HLCCommand(vy, vz, saturated, finished)

    def log(self) -> dict:
        """Internal signals of the last step (mm, rad, rad/s)."""
        return dict(self._log)


def _bounded(u: float, angle: float, rho: float, cross: float, k: float, limit: float) -> float:
    """One channel's command of eq. (5), u = -k (angle - rho) + cross + rho' = -k (angle - a*) + rho',
    with its approach heading a* = rho + cross / k bounded to |a*| <= limit (0: no bound, u as is).

    Beyond the bound the channel steers to it, u = -k (angle - limit sign(a*)): a large error is
    approached at a heading the segments can still unwind before the path (docs/derivation.md,
    "Approach heading bound"), a small one exactly by eq. (5)."""
    if limit <= 0.0:
        return u
    target = rho + cross / k
    if abs(target) <= limit:
        return u
    return -k * (angle - math.copysign(limit, target))


def _errors(pose: TipPose, p_p, R_p) -> tuple[float, ...]:
    """Position error R_P^T (p_N - p_P) and ZYX Euler angles of R_e = R_P^T R_N."""
    dx, dy, dz = pose.p[0] - p_p[0], pose.p[1] - p_p[1], pose.p[2] - p_p[2]
    P = R_p
    xe = P[0] * dx + P[3] * dy + P[6] * dz
    ye = P[1] * dx + P[4] * dy + P[7] * dz
    ze = P[2] * dx + P[5] * dy + P[8] * dz
    N = pose.R
    # needed entries of R_e = P^T N: (0,0), (1,0), (2,0), (2,1), (2,2)
    e00 = P[0] * N[0] + P[3] * N[3] + P[6] * N[6]
    e10 = P[1] * N[0] + P[4] * N[3] + P[7] * N[6]
    e20 = P[2] * N[0] + P[5] * N[3] + P[8] * N[6]
    e21 = P[2] * N[1] + P[5] * N[4] + P[8] * N[7]
    e22 = P[2] * N[2] + P[5] * N[5] + P[8] * N[8]
    the = -math.asin(max(-1.0, min(1.0, e20)))
    return xe, ye, ze, math.atan2(e21, e22), the, math.atan2(e10, e00)
