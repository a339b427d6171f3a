"""Can the TRUE needle follow the path at all? (issue 14: infeasible samples apart from failures)

A robustness study that varies the true plant (`plant.kmax_scale`, layers, `efm_shape`) samples
needles that cannot bend as much as the path asks, whatever the controllers do. Such a run is not
a controller failure. The criterion is the one `ReferencePath.check_curvature` applies to the
model when the path is built, applied to the true needle at each depth:

    demand(s) = K_path(s) / (Kmax_true x layer scale(s)),    feasible  <=>  max_s demand(s) <= 1

Kmax_true is the largest gradient of the true EFM over the steering planes (eq. 16: Kmax; the
isotropic shape: (Kmin + Kmax)/2), the layer scale is the plant's at insertion depth s (the tip
is near the virtual target, s ~ v1 t). The disturbances of Sec. III-B are left out: they are what
the controllers are to reject, and a large one is a hard scenario, not an impossible needle.

The reach of the segments, disturbance included (`reach`), asks more: which offsets would a needle
that follows the path exactly need at each depth, and can the segments make them? Such a needle
spins about no axis (w_x = 0, eq. 1), so its frame is a parallel-transport frame: the path's {P}
rolled by the initial roll error phi_e(0). At depth s (time t = s / v1: the virtual target's) the
curvature it must make is (k_Y, k_Z) = (k1, k2) rotated by phi_e(0), and eq. (10) asks of the
dimensionless offsets

    (K(theta_d) + f_y(t)) delta_y = k_Y,    (K(theta_d) + f_z(t)) delta_z = -k_Z,

K the true plant's gradient (eq. 16 or isotropic, times the layer at s), theta_d =
atan2(delta_z, delta_y) (solved by fixed point). Segment offsets in [b_lower, b_upper] give
projected offsets with max(|S1 - S3|, |S4 - S2|) <= b_upper - b_lower, i.e. (eq. 9)
|d_y| + |d_z| <= sqrt(2) (b_upper - b_lower): the reach demand is (|d_y| + |d_z|) over that, and
> 1 means the segments cannot bend the needle as the path asks there. Where they fall short, a
needle that bends as far as it can in the asked direction misses the share 1 - 1/demand of the
path's curvature; `shortfall_mm` is the lateral deviation that leaves at the end of the insertion
(small angles: the double integral of the missed curvature, as a vector in {P}). It is the error
of a follower that does not anticipate; a controller that steers off the path early to make up
for it could end closer, so it is a measure, not a bound. (Checked against the nominal Case 1
run's realised offsets in tests/pbn/test_feasibility.py.)
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from pbn_hlc import ReferencePath


def curvature_demand(cfg, path: ReferencePath) -> tuple[float, float]:
    """(max over the path of K_path / K_true_max, the arc length s in mm where it is largest)."""
    true = cfg.plant.true_needle(cfg.needle)
    kmax = true.efm.kmax if cfg.plant.efm_shape == "sin2" else true.efm.mean
    m = (path.s >= 0.0) & (path.s <= path.length + 1e-9)
    s = path.s[m]
    need = np.hypot(path.k1[m], path.k2[m])
    scale = np.array([cfg.plant.curvature_scale(float(v)) for v in s])
    demand = need / (kmax * scale)
    i = int(np.argmax(demand))
    return float(demand[i]), float(s[i])


def feasibility(cfg, path: ReferencePath | None) -> dict | None:
    """metrics.json's "feasibility": the demand ratio, where, and whether the true needle can follow
    (None without a path: a bag whose path could not be rebuilt)."""
    if path is None:
        return None
    d, at = curvature_demand(cfg, path)
    r = reach(cfg, path)
    return {"curvature_demand": d, "at_mm": at, "feasible": bool(d <= 1.0 + 1e-9),
            "reach_demand": r.demand, "reach_at_mm": r.at_mm, "shortfall_mm": r.shortfall_mm}


REACH_STEP = 0.5  # mm between the depths `reach` looks at
FIXED_POINT_ITERATIONS = 30


class Reach(NamedTuple):
    """The segments' reach along the path (`reach`)."""

    demand: float        # max over depth of the offsets asked / the segments' reach (> 1: out of reach)
    at_mm: float         # the depth (mm) where it is largest
    shortfall_mm: float  # the lateral deviation at the end of a follower that falls short (mm)


def beyond_reach(shortfall_mm, bound_mm: float) -> bool:
    """Whether a follower's shortfall (a number, or None/NaN where unknown: within) is at least
    `bound_mm`: even a needle that follows the path exactly ends that far off."""
    return shortfall_mm is not None and math.isfinite(shortfall_mm) and shortfall_mm >= bound_mm


def body_curvatures(cfg, k1, k2):
    """The path's curvatures (k1, k2) in the frame of a needle following it (the parallel-transport
    frame rolled by the initial roll error phi_e(0)): (k_Y, k_Z), scalars or arrays."""
    a = cfg.sim.initial_error[3]
    ca, sa = math.cos(a), math.sin(a)
    return ca * k1 + sa * k2, -sa * k1 + ca * k2


def offsets_needed(cfg, plant, s: float, k_y: float, k_z: float) -> tuple[float, float]:
    """(delta_y, delta_z) that make body curvatures (k_y, k_z) (1/mm) at depth s (mm), eq. (10)."""
    t = s / plant.params.v1
    fy, fz = cfg.disturbance(t)
    dy, dz = k_y, -k_z
    for _ in range(FIXED_POINT_ITERATIONS):
        K = plant.gain(t, dy, dz, depth=s)
        ny = k_y / (K + fy) if K + fy != 0.0 else math.copysign(math.inf, k_y)
        nz = -k_z / (K + fz) if K + fz != 0.0 else math.copysign(math.inf, -k_z)
        if abs(ny - dy) + abs(nz - dz) <= 1e-14 or not math.isfinite(ny + nz):
            return ny, nz
        dy, dz = ny, nz
    return dy, dz


def reach(cfg, path: ReferencePath, step: float = REACH_STEP) -> Reach:
    """The segments' reach along the path for a needle that follows it exactly (module docstring)."""
    plant = cfg.plant.plant(cfg.needle, cfg.disturbance)
    end = min(path.length, plant.params.v1 * cfg.sim.duration)
    s = np.arange(0.0, end + 1e-9, step)
    k1, k2 = np.interp(s, path.s, path.k1), np.interp(s, path.s, path.k2)
    kY, kZ = body_curvatures(cfg, k1, k2)
    span = math.sqrt(2.0) * (cfg.allocator.b_upper - cfg.allocator.b_lower) / plant.params.offset_ref
    demand = np.empty(len(s))
    for i, (si, ky, kz) in enumerate(zip(s.tolist(), kY.tolist(), kZ.tolist())):
        dy, dz = offsets_needed(cfg, plant, si, ky, kz)
        demand[i] = (abs(dy) + abs(dz)) / span
    missed = 1.0 - 1.0 / np.maximum(demand, 1.0)
    w = (end - s) * missed * step
    w[[0, -1]] *= 0.5  # trapezoid
    i = int(np.argmax(demand))
    return Reach(float(demand[i]), float(s[i]), float(math.hypot(w @ k1, w @ k2)))
