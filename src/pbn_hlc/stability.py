"""Stability condition eq. (6) of the HLC and the region it certifies.

With V = |r|^2 / c1 + ((theta_e - rho_theta)^2 + (psi_e - rho_psi)^2) / c2, the set V <= c
keeps |r| <= sqrt(c c1) and |theta_e - rho_theta| <= sqrt(c c2); eq. (6),

    sqrt(c c2) + asin( sqrt(c c1) / (sqrt(c c1) + d) ) <= pi/2 - eps,   0 < c < 1/sqrt(2),

then keeps |theta_e| <= pi/2 - eps, where T(theta_e) is invertible and V' < 0. Its left side
grows with c, so the admissible c form an interval (0, c_max]; any start with V(0) <= c_max
converges exponentially (Kaminer et al., appendix of [24]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import brentq

C_UPPER = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class StabilityReport:
    """Largest c satisfying eq. (6), and whether a given initial error lies in V <= c_max."""

    c_max: float
    lhs_at_c_max: float
    bound: float
    d: float
    v0: float | None = None

    @property
    def certifies_start(self) -> bool | None:
        """True if the initial error is inside the certified region V(0) <= c_max."""
        return None if self.v0 is None else self.v0 <= self.c_max

    def text(self) -> str:
        s = (f"eq. (6) holds for 0 < c <= {self.c_max:.4g} (d = {self.d:g} mm): "
             f"|r| <= {math.sqrt(self.c_max):.3g}*sqrt(c1) mm certified")
        if self.v0 is not None:
            s += (f"; initial V(0) = {self.v0:.3g} "
                  + ("is inside" if self.certifies_start else "is OUTSIDE (no guarantee, convergence is empirical)"))
        return s


def lhs(c: float, c1: float, c2: float, d: float) -> float:
    """Left side of eq. (6) for the constant c."""
    r = math.sqrt(c * c1)
    return math.sqrt(c * c2) + math.asin(r / (r + d))


def check_stability(c1: float, c2: float, d1: float, d2: float, epsilon: float,
                    r0: tuple[float, float, float] | None = None,
                    angle_err0: tuple[float, float] | None = None) -> StabilityReport:
    """Largest c in (0, 1/sqrt2) meeting eq. (6) for both d1 and d2 (the smaller d binds)."""
    d = min(d1, d2)
    bound = math.pi / 2 - epsilon
    f = lambda c: lhs(c, c1, c2, d) - bound  # noqa: E731
    c_max = C_UPPER if f(C_UPPER) <= 0 else brentq(f, 1e-15, C_UPPER, xtol=1e-14)
    v0 = None
    if r0 is not None:
        ea = angle_err0 or (0.0, 0.0)
        v0 = sum(v * v for v in r0) / c1 + (ea[0] ** 2 + ea[1] ** 2) / c2
    return StabilityReport(c_max, lhs(c_max, c1, c2, d), bound, d, v0)
