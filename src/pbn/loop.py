"""The closed loop in-process: plant -> tracker -> HLC -> LLC -> allocator -> plant (Fig. 1).

The controllers are the nodes' own steppers, composed by `pbn.chain.StepChain`; this loop adds
the plant and the tracker model (pbn_sim) and is the fast reference the graph is checked
against. Per control period (one tracker sample: sim.tracker_rate, or every plant step if 0),
at t_k:

 1. the tracker model samples the true tip pose (optional noise);
 2. the chain steps on that pose and the offsets S the segments hold: the tip-state estimator
    (when estimator.enabled), HLC (eqs. 3-5), LLC (eqs. 10-12), allocator (eqs. 8-9) -> new
    segment targets, which pass the sim's last-line limits (rate relative to the last accepted
    targets);
 3. the plant integrates eq. (1) over the control period in steps of sim.dt. The plant is the
    `plant` section's true needle (`pbn_sim.plant_config`; by default the model, `needle`), and
    its actuator model takes the targets to the offsets S the segments hold, one plant step at a
    time (by default S = the targets, held over the period).

One log row per control step, the values at t_k, as the graph's monitor logs them: the true
state, the virtual target s, the commands, the realised v at t_k (the first plant step's), the
estimate, f(t_k), and the offsets S the segments hold at the period's end (the next
/joint_states; the targets held over [t_k, t_k+1) without an actuator model), with dy, dz their
projection by the model's needle.offset_ref (eq. 9). With llc.mode = ideal the plant realises
v = v_ref exactly.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from pbn_hlc import ReferencePath
from pbn_interfaces_py.needle import project
from pbn_interfaces_py.rotations import euler_zyx, quaternion_to_rotation, rotation, rotation_to_quaternion
from pbn_interfaces_py.units import through_metres
from pbn_sim import NeedlePlant
from pbn_sim.actuator import SegmentActuator
from pbn_sim.plant import rk4_commands
from pbn_sim.tracker import TrackerModel

from .chain import StepChain
from .config import RunConfig, build_path

# columns of the log: one row per control step
COLUMNS = ("t", "x", "y", "z", "phi", "theta", "psi", "s", "vy_ref", "vz_ref", "vy", "vz",
           "vy_est", "vz_est", "fy", "fz", "dy", "dz", "S1", "S2", "S3", "S4", "hlc_sat", "alloc_limited",
           "est_err", "est_sd")  # the estimate's position error |p_est - p_true| and its 1-sigma radius, mm


@dataclass
class RunResult:
    """What a run produced: the log (one row per control step), the path and the config."""

    config: RunConfig
    path: ReferencePath
    log: dict[str, np.ndarray]
    wall_time_s: float
    steps: int
    estimator: dict | None = None  # the tip-state filter's summary (ESTIMATOR_KEYS), when it ran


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
    plant = cfg.plant.plant(nd, cfg.disturbance)
    chain = StepChain(cfg, path)
    tracker = TrackerModel(sc)
    limits = cfg.limits
    x = initial_state(cfg, path)
    S = S_target = tuple(float(v) for v in sc.initial_offsets)  # the segments' offsets, their targets
    actuator = cfg.plant.actuator(sc.dt, S)
    every, dt = sc.control_every, sc.dt
    n_ctrl = -(-sc.steps // every)  # control steps (the last period may be cut at sim.duration)
    report = max(1, n_ctrl // 100)
    rows: list[tuple] = []
    s_virtual = 0.0
    t0 = time.perf_counter()
    for kc in range(n_ctrl):
        k = kc * every
        t = k * dt
        # (the segments' offsets and the targets travel in metres in the graph, as the poses do)
        out = chain.step(round(t * 1e9), _tracker_sample(tracker, x), through_metres(S))
        cmd = out.commands[-1] if out.commands else None
        if out.targets:  # the sim's last-line limits, as the sim node applies them
            S_target = limits.apply(through_metres(out.targets[-1][1]), S_target, sc.control_period)[0] or S_target
        if cmd is not None and cmd.s is not None:
            s_virtual = cmd.s
        est = _estimate_error(out, x)
        row, x, S = _period(plant, actuator, chain, cmd, x, S_target, k, min(every, sc.steps - k), nd.offset_ref)
        rows.append((t, *row[:6], s_virtual, *row[6:], *est))
        if progress is not None and kc % report == 0 and cmd is not None and cmd.errors is not None:
            progress(t, math.sqrt(sum(e * e for e in cmd.errors[:3])))
    wall = time.perf_counter() - t0
    arr = np.array(rows, dtype=float)
    log = {c: arr[:, i] for i, c in enumerate(COLUMNS)}
    return RunResult(cfg, path, log, wall, sc.steps, estimator_summary(chain))


ESTIMATOR_KEYS = ("updates", "rejected_gate", "rejected_stale", "predicted_only", "rejected_poses", "nis_in_95")


def estimator_summary(chain: StepChain) -> dict | None:
    """The filter's counters and the share of its recent NIS inside their 95 % band (None without it)."""
    est = chain.est
    if est is None or not est.filter.initialised:
        return None
    log = est.filter.log()
    d = {**log, "predicted_only": est.predicted_only, "rejected_poses": est.gate.rejected_total}
    return {k: d[k] for k in ESTIMATOR_KEYS}


def _estimate_error(out, x) -> tuple[float, float]:
    """(|p_est - p_true|, sqrt(trace of the position covariance)) in mm of this step's estimate (NaN without)."""
    if not out.estimates:
        return math.nan, math.nan
    st = out.estimates[-1].state
    c = st.pose_cov
    return math.dist(st.p, x[:3]), math.sqrt(c[0] + c[7] + c[14])


def _tracker_sample(tracker: TrackerModel, x):
    """The pose (p mm, q) the chain gets for the true state x, with the doubles the graph's nodes
    get: the sim publishes the true pose in metres (the tracker node reads it back), the
    tracker's sample travels in metres too, and a perfect tracker passes the message on as it is.
    (Round-off, but a filter can amplify it: so the graph equals this loop to the last digit.)"""
    q_true = rotation_to_quaternion(rotation(*x[3:6]))
    if tracker.perfect:
        return through_metres(x[:3]), q_true
    sample = tracker.measure(through_metres(x[:3]), quaternion_to_rotation(*q_true))
    return None if sample is None else (through_metres(sample[0]), rotation_to_quaternion(sample[1]))


def _period(plant: NeedlePlant, actuator: SegmentActuator, chain: StepChain, cmd, x, S_target, k: int,
            steps: int, offset_ref: float):
    """Integrate `steps` plant steps from step k toward the targets S_target (llc.mode ideal:
    v = v_ref); the log row at t_k without t and s (dy, dz by the model's `offset_ref`), the state
    and the segments' offsets at the end."""
    dt = actuator.dt
    t = k * dt
    x0 = x
    f = plant.disturbance(t)
    vy_ref, vz_ref = (cmd.vy, cmd.vz) if cmd is not None else (0.0, 0.0)
    v_est = chain.llc.v_used
    if chain.ideal:
        vy, vz = vy_ref, vz_ref
        for _ in range(steps):
            S = actuator.step(S_target)
            x = rk4_commands(x, plant.params.v1, vy, vz, dt)
    else:
        S, x, (vy, vz) = _integrate(plant, actuator, x, S_target, k, steps, f)
    limited = chain.alloc.limited_now and not chain.ideal
    sat = bool(cmd is not None and cmd.saturated)
    dy, dz = project(S, offset_ref)
    return (*x0, vy_ref, vz_ref, vy, vz, *v_est, *f, dy, dz, *S, sat, limited), x, S


def _integrate(plant: NeedlePlant, actuator: SegmentActuator, x, S_target, k: int, steps: int, f):
    """`steps` RK4 steps of the plant from step k, each with the offsets the actuator holds over
    it (eqs. 9, 10, 1); (the offsets at the end, the state, the realised v of the first step)."""
    dt, off = actuator.dt, plant.params.offset_ref
    S = actuator.step(S_target)
    dy, dz = project(S, off)
    v = plant.commands(k * dt, dy, dz, f)
    for j in range(steps):
        if j:
            S_j = actuator.step(S_target)
            if S_j != S:
                S = S_j
                dy, dz = project(S, off)
        x = plant.step((k + j) * dt, x, dy, dz, dt)
    return S, x, v
