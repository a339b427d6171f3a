"""The closed loop in-process: plant -> tracker -> HLC -> LLC -> allocator -> plant (Fig. 1).

The same cores run inside the ROS nodes; this loop is the fast reference they are checked
against. Per control period dt (s), at time t:

 1. every control period (one tracker sample: sim.tracker_rate, or every step if 0) the
    tracker samples the true tip pose (optional noise) and steps 2-5 run once;
 2. the estimator turns consecutive tracker orientations into realised commands v;
 3. the HLC turns the pose into references v_ref (and advances the virtual target);
 4. the LLC turns (v_ref, v, realised offsets) into a projected-offset command;
 5. the allocator turns it into segment offsets S within offset and rate bounds;
 6. the plant integrates eq. (1) over [t, t + dt] with the offsets S held (every dt).

With llc.mode = ideal, steps 4-5 are skipped and the plant realises v = v_ref exactly.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pbn_allocator import AllocationProblem, SegmentAllocator, is_limited
from pbn_hlc import PathFollowingHLC, ReferencePath, TipPose
from pbn_interfaces_py.needle import project
from pbn_llc import AdaptiveLLC, CommandEstimator, LLCObservation
from pbn_interfaces_py.rotations import euler_zyx, rotation
from pbn_sim import NeedlePlant
from pbn_sim.plant import rk4_commands

from .config import RunConfig, build_path

# columns of the per-step log
COLUMNS = ("t", "x", "y", "z", "phi", "theta", "psi", "s", "vy_ref", "vz_ref", "vy", "vz",
           "vy_est", "vz_est", "fy", "fz", "dy", "dz", "S1", "S2", "S3", "S4", "hlc_sat", "alloc_limited")


@dataclass
class RunResult:
    """What a run produced: the log (one row per control step), the path and the config."""

    config: RunConfig
    path: ReferencePath
    log: dict[str, np.ndarray]
    wall_time_s: float
    steps: int


def initial_state(cfg: RunConfig, path: ReferencePath) -> tuple[float, ...]:
    """Plant state (x, y, z, phi, theta, psi) for sim.initial_error relative to {P}(0)."""
    xe, ye, ze, phe, the, pse = cfg.sim.initial_error
    fr = path.frame(0.0)
    p = fr.p + fr.R @ np.array([xe, ye, ze])
    R = fr.R @ np.array(rotation(phe, the, pse)).reshape(3, 3)
    return (float(p[0]), float(p[1]), float(p[2]), *euler_zyx(R.reshape(-1).tolist()))


def run(cfg: RunConfig, *, path: ReferencePath | None = None,
        progress: Callable[[float, float], None] | None = None) -> RunResult:
    """Run the closed loop for sim.duration seconds. `progress(t, position_error_mm)` is called ~100 times."""
    path = path or build_path(cfg)
    sc, nd = cfg.sim, cfg.needle
    dt = sc.dt
    n = int(round(sc.duration / dt))
    plant = NeedlePlant(nd, cfg.disturbance)
    hlc = PathFollowingHLC(cfg.hlc, path, nd.v1, nd.kmax)
    ideal = cfg.llc.mode == "ideal"
    llc = AdaptiveLLC(cfg.llc, nd.efm.mean, nd.v1)
    alloc = SegmentAllocator(cfg.allocator)
    est = CommandEstimator(cfg.llc.estimator_tau)
    rng = random.Random(sc.seed)
    x = initial_state(cfg, path)
    S = tuple(float(v) for v in sc.initial_offsets)
    off_ref = nd.offset_ref
    dy, dz = project(S, off_ref)
    every_ctrl = sc.control_every
    dt_c = every_ctrl * dt
    noisy = sc.tracker_noise_mm > 0 or sc.tracker_noise_rad > 0
    limited = False
    rows = []
    append = rows.append
    every = max(1, n // 100)
    cmd = None
    t0 = time.perf_counter()
    for k in range(n):
        t = k * dt
        f = plant.disturbance(t)
        fy, fz = f
        if k % every_ctrl == 0:
            # 1-2. tracker sample and command estimate (the controllers run at the tracker rate)
            R = rotation(x[3], x[4], x[5])
            p = (x[0], x[1], x[2])
            if noisy:
                p, R = _noisy(p, x, rng, sc.tracker_noise_mm, sc.tracker_noise_rad)
            pose = TipPose(p, R)
            est.update(t, R)
            # 3. HLC
            cmd = hlc.step(pose, dt_c)
            s_log = hlc._log["s"]
            if not ideal:
                # 4. LLC, 5. allocator
                lc = llc.step(LLCObservation(cmd.vy, cmd.vz, est.vy, est.vz, dy, dz, limited), dt_c)
                d_req = (lc.dy * off_ref, lc.dz * off_ref)
                sol = alloc.solve(AllocationProblem(d_req, S, dt_c))
                S = sol.S
                limited = is_limited(d_req, sol.d_achieved)
                dy, dz = sol.d_achieved[0] / off_ref, sol.d_achieved[1] / off_ref
        # 6. plant over [t, t + dt] with the commands held
        if ideal:
            vy, vz = cmd.vy, cmd.vz
            append((t, *x, s_log, cmd.vy, cmd.vz, vy, vz, est.vy, est.vz, fy, fz,
                    dy, dz, *S, cmd.saturated, False))
            x = rk4_commands(x, nd.v1, vy, vz, dt)
        else:
            vy, vz = plant.commands(t, dy, dz, f)
            append((t, *x, s_log, cmd.vy, cmd.vz, vy, vz, est.vy, est.vz, fy, fz,
                    dy, dz, *S, cmd.saturated, limited))
            x = plant.step(t, x, dy, dz, dt, f)
        if progress is not None and k % every == 0:
            lg = hlc._log
            progress(t, math.sqrt(lg["xe"] ** 2 + lg["ye"] ** 2 + lg["ze"] ** 2))
    wall = time.perf_counter() - t0
    arr = np.array(rows, dtype=float)
    log = {c: arr[:, i] for i, c in enumerate(COLUMNS)}
    return RunResult(cfg, path, log, wall, n)


def _noisy(p, x, rng: random.Random, sig_mm: float, sig_rad: float):
    """Tracker sample with Gaussian position noise and a small random rotation."""
    p = tuple(v + rng.gauss(0.0, sig_mm) for v in p)
    ph, th, ps = (a + rng.gauss(0.0, sig_rad) for a in x[3:6])
    return p, rotation(ph, th, ps)
