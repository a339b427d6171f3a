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

from pbn_interfaces_py.errors import ConfigError

from .config import HLCConfig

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


# the smallest c `check_stability` searches (the lower end of its bracket in pbn_hlc/stability.py)
EQ6_C_MIN = 1e-15


def check_eq6(h: HLCConfig) -> None:
    """Eq. (6) must hold for some c in (0, 1/sqrt2): its left side grows with c from 0, so it is
    violated only when it already exceeds pi/2 - epsilon at the smallest c (huge c2, epsilon at
    pi/2, tiny d). Not certifying the initial error is not a violation (the paper's own start is
    not certified; `pbn simulate` prints that). The error names the one gain whose change fixes it
    with the others as set, the smallest relative change first."""
    cm, bound = EQ6_C_MIN, math.pi / 2 - h.epsilon
    d, dkey = (h.d1, "hlc.d1") if h.d1 <= h.d2 else (h.d2, "hlc.d2")
    if lhs(cm, h.c1, h.c2, d) <= bound:
        return
    r, t_c2 = math.sqrt(cm * h.c1), math.sqrt(cm * h.c2)
    t_asin = math.asin(r / (r + d))
    fixes = []  # (relative change needed, key, value, allowed)
    if t_asin < bound:
        lim = (bound - t_asin) ** 2 / cm
        fixes.append((h.c2 / lim, "hlc.c2", h.c2, f"<= {lim:.6g}"))
    if t_c2 + t_asin < math.pi / 2:
        lim = math.pi / 2 - (t_c2 + t_asin)
        fixes.append(((t_c2 + t_asin) / bound, "hlc.epsilon", h.epsilon, f"<= {lim:.10g} rad"))
    if t_c2 < bound:
        sn = math.sin(bound - t_c2)
        lim_d, lim_c1 = r * (1 - sn) / sn, (d * sn / (1 - sn)) ** 2 / cm
        other = "hlc.d2" if dkey == "hlc.d1" else "hlc.d1"
        both = f" (and {other} too)" if max(h.d1, h.d2) < lim_d else ""
        fixes.append((lim_d / d, dkey, d, f">= {lim_d:.6g} mm{both}"))
        if lim_c1 > 0:
            fixes.append((h.c1 / lim_c1, "hlc.c1", h.c1, f"<= {lim_c1:.6g}"))
    _, key, value, allowed = min(fixes, default=(0, "hlc.c2", h.c2, "smaller"))
    raise ConfigError(key, value, f"{allowed} so that eq. (6) holds for some c in (0, 1/sqrt2) (hlc.c1 = {h.c1:g}, "
                      f"hlc.c2 = {h.c2:g}, min(hlc.d1, hlc.d2) = {d:g} mm, hlc.epsilon = {h.epsilon:.10g} rad; "
                      "see pbn_hlc/stability.py)")
