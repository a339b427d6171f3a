"""Segment allocator, eqs. (8)-(9): projected offset -> four segment offsets.

    min_S 1/2 (S - n)^T Q (S - n)   s.t.  B S = d,   b_lower <= S_i <= b_upper,   |S_i - S_i,prev| <= rate_max dt

n = `neutral` (mm) is 0 in eq. (8) as printed. B S depends only on the differences S1 - S3 and
S2 - S4, so n only chooses the common mode; a neutral inside the range lets both segments of
a pair move (doubling the rate at which the projected offset can change) instead of pinning
one of them at b_lower.

d (mm) is the requested projected offset (delta_pr * offset_ref). With the segments on the
diagonals (eq. 9), B S = d splits into two independent pairs: in the coordinates
a = (d_y + d_z)/sqrt2, b = (d_z - d_y)/sqrt2 it reads S1 - S3 = a, S2 - S4 = b.

When the box makes B S = d infeasible the allocator returns the closest feasible S
(min |B S - d|, then min S^T Q S) and flags it; S never leaves the box.
Backends: `qpsolvers` (any of its solvers, DAQP by default) or `closed_form` (exact, for the
diagonal Q used here); tests check that the two agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pbn_interfaces_py.errors import SolverError
from pbn_interfaces_py.live import check_live
from pbn_interfaces_py.needle import B

from .config import AllocatorConfig

_R2 = 1.0 / math.sqrt(2.0)


@dataclass(frozen=True)
class AllocationProblem:
    """One allocation: requested projected offset d (mm), previous offsets (mm), period dt (s)."""

    d: tuple[float, float]
    s_prev: tuple[float, float, float, float]
    dt: float


@dataclass(frozen=True)
class AllocationSolution:
    """Segment offsets S (mm) and what was achieved."""

    S: tuple[float, float, float, float]
    d_achieved: tuple[float, float]
    feasible: bool  # True if B S = d exactly (within 1e-9 mm)

    @property
    def limited(self) -> bool:
        return not self.feasible


LIMIT_TOL_MM = 1e-9


def is_limited(d_requested, d_achieved) -> bool:
    """True if the allocation did not realise the request (by more than 1e-9 mm)."""
    return math.hypot(d_achieved[0] - d_requested[0], d_achieved[1] - d_requested[1]) > LIMIT_TOL_MM


def closest_reachable(d, lo, hi) -> tuple[tuple[float, float], bool]:
    """The reachable projected offset closest to d (mm) for segment boxes [lo, hi], and whether d itself is.

    In the rotated coordinates a = S1 - S3, b = S2 - S4 the reachable set is the rectangle
    [lo1 - hi3, hi1 - lo3] x [lo2 - hi4, hi2 - lo4]; the rotation is orthonormal, so clipping a and
    b is the Euclidean projection of d.
    """
    a, b = (d[0] + d[1]) * _R2, (d[1] - d[0]) * _R2
    ac = min(max(a, lo[0] - hi[2]), hi[0] - lo[2])
    bc = min(max(b, lo[1] - hi[3]), hi[1] - lo[3])
    exact = abs(ac - a) <= 1e-12 and abs(bc - b) <= 1e-12
    return ((ac - bc) * _R2, (ac + bc) * _R2), exact


class SegmentAllocator:
    """Plain object: solve(problem) -> AllocationSolution. Stateless; the caller keeps S_prev."""

    def __init__(self, config: AllocatorConfig):
        if config.backend == "qpsolvers":
            import qpsolvers  # the solver name was checked by AllocatorConfig

            self._solve_qp = qpsolvers.solve_qp
        self._use(config)

    def _use(self, config: AllocatorConfig) -> None:
        self.config = config
        self.Q = np.diag(config.weights)
        self._w = tuple(config.weights)

    def set_config(self, config: AllocatorConfig) -> None:
        """A new objective (weights, neutral) from the next solve on. Only live fields
        (pbn_interfaces_py.live) may differ: a ConfigError names a read-only one (the bounds)."""
        check_live("allocator", self.config, config)
        self._use(config)

    def box(self, s_prev, dt: float) -> tuple[list[float], list[float]]:
        """Per-segment bounds (lo, hi) in mm combining offset and rate limits."""
        c = self.config
        r = c.rate_max * dt
        lo, hi = [], []
        for sp in s_prev:
            a, b = max(c.b_lower, sp - r), min(c.b_upper, sp + r)
            if a > b:  # previous offset beyond the bounds (e.g. a new config): move back at full rate
                a = b = sp - r if sp > c.b_upper else sp + r
            lo.append(a)
            hi.append(b)
        return lo, hi

    def solve(self, problem: AllocationProblem) -> AllocationSolution:
        if self.config.backend == "closed_form":
            return self._closed_form(problem)
        return self._qp(problem)

    # ------------------------------------------------------------ backends
    def _closed_form(self, pb: AllocationProblem) -> AllocationSolution:
        lo, hi = self.box(pb.s_prev, pb.dt)
        dy, dz = pb.d
        ta, tb = (dy + dz) * _R2, (dz - dy) * _R2
        w = self._w
        n0 = self.config.neutral
        S = [0.0] * 4
        feasible = True
        for (i, j), t in (((0, 2), ta), ((1, 3), tb)):
            # S_i - S_j = t with S_i in [lo_i, hi_i], S_j in [lo_j, hi_j]
            tc = min(max(t, lo[i] - hi[j]), hi[i] - lo[j])
            if abs(tc - t) > 1e-12:
                feasible = False
            sj = n0 - w[i] * tc / (w[i] + w[j])  # minimiser of w_i (S_i - n)^2 + w_j (S_j - n)^2
            sj = min(max(sj, max(lo[j], lo[i] - tc)), min(hi[j], hi[i] - tc))
            S[i], S[j] = sj + tc, sj
        return self._finish(S, lo, hi, pb.d, feasible)

    def _qp(self, pb: AllocationProblem) -> AllocationSolution:
        lo, hi = self.box(pb.s_prev, pb.dt)
        # the closest reachable request is known in closed form (see module docstring): solve one
        # equality-constrained QP for it instead of failing first and solving a second QP
        d_c, feasible = closest_reachable(pb.d, lo, hi)
        # solve in the increment x = (S - S_prev) / r, r = rate_max dt, so that the QP is O(1)
        # whatever dt (DAQP's tolerances are absolute, ~1e-8 of the variables)
        sp = pb.s_prev
        r = max(self.config.rate_max * pb.dt, 1e-12)
        n0, w = self.config.neutral, self._w
        lo_x = np.array([(a - s) / r for a, s in zip(lo, sp)])
        hi_x = np.array([(b - s) / r for b, s in zip(hi, sp)])
        b_x = np.array([(d_c[0] - _R2 * (sp[0] - sp[1] - sp[2] + sp[3])) / r,     # (d_c - B S_prev) / r
                        (d_c[1] - _R2 * (sp[0] + sp[1] - sp[2] - sp[3])) / r])
        q_x = np.array([wi * (s - n0) / r for wi, s in zip(w, sp)])
        x = self._solve_qp(self.Q, q_x, A=B, b=b_x, lb=lo_x, ub=hi_x, solver=self.config.solver)
        if x is None:  # d_c on the boundary of the reachable set: fall back to least squares
            x = self._solve_qp(B.T @ B + 1e-9 * self.Q, -B.T @ b_x, lb=lo_x, ub=hi_x, solver=self.config.solver)
            if x is None:
                raise SolverError(f"qpsolvers/{self.config.solver} failed on a box-constrained least-squares "
                                  f"problem with lb={lo}, ub={hi}; try allocator.backend: closed_form")
        # DAQP may return points ~1e-6 (of x) outside its bounds: clip first, then polish the equality
        S = [min(max(s + r * v, a), b) for s, v, a, b in zip(sp, x.tolist(), lo, hi)]
        # polish the equality below DAQP's absolute tolerance (~1e-7 of x): put the residual of
        # each pair S_i - S_j = t on a member that stays inside its box
        dc = d_c
        for (i, j), tc in (((0, 2), (dc[0] + dc[1]) * _R2), ((1, 3), (dc[1] - dc[0]) * _R2)):
            res = tc - (S[i] - S[j])
            if lo[i] <= S[i] + res <= hi[i]:
                S[i] += res
            elif lo[j] <= S[j] - res <= hi[j]:
                S[j] -= res
        return self._finish(S, lo, hi, pb.d, feasible)

    @staticmethod
    def _finish(S, lo, hi, d, feasible: bool) -> AllocationSolution:
        # solver tolerances can leave 1e-12 mm outside the box: the box is a hard guarantee
        S = tuple(min(max(s, a), b) for s, a, b in zip(S, lo, hi))
        da = (_R2 * (S[0] - S[1] - S[2] + S[3]), _R2 * (S[0] + S[1] - S[2] - S[3]))  # B S, eq. (9)
        if feasible and math.hypot(da[0] - d[0], da[1] - d[1]) > 1e-9:
            feasible = False
        return AllocationSolution(S, da, feasible)
