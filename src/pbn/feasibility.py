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
"""

from __future__ import annotations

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
    return {"curvature_demand": d, "at_mm": at, "feasible": bool(d <= 1.0 + 1e-9)}
