"""Micro- and closed-loop benchmarks of the numerical core, against a plain-numpy baseline.

What it measures (wall-clock, ``time.perf_counter``; warm-up first, then the median of several
repeats; the garbage collector is off inside the component timings, as in ``timeit``):

1. Components, microseconds per call, on realistic Case 1 states:
   ``NeedlePlant.step`` (RK4, with the Case 1 disturbance of config/case1.yaml, all terms active),
   ``PathFollowingHLC.step``, ``AdaptiveLLC.step`` (mode adaptive and pd), and
   ``SegmentAllocator.solve`` with backend ``qpsolvers`` (DAQP) and ``closed_form``, beside a
   bare ``daqp.solve`` and a bare ``qpsolvers.solve_qp`` on the same problem, for a rate-feasible
   and a rate-infeasible allocation (S_prev inside [0, 35] mm, dt = 1 ms, rate_max = 2 mm/s), and
   the tip-state estimator's prediction and prediction + update.
2. The in-process closed loop ``pbn.loop.run`` on config/case1.yaml shortened to ``--duration``
   seconds: microseconds per 1 kHz control step and the real-time factor
   (RTF = simulated seconds / wall seconds), for llc.mode adaptive, pd and ideal and for
   allocator.backend qpsolvers and closed_form, with the tip-state estimator off (the baseline has
   none) and, once, on (a tracker sample every step: its worst case). Note: in the first ~20 s of Case 1 the segments
   are rate-limited on every step (column "QP limited"), so there the anti-windup freezes the
   adaptation; pass e.g. --duration 40 to
   include unlimited steps.
3. A baseline in the same run: the same control step (tracker, command estimator, HLC, LLC,
   allocator, RK4 plant) written the plain way with numpy arrays + ``qpsolvers.solve_qp``. It
   is checked to follow the same trajectory as ``pbn.loop.run``, and the tables show the
   speed-up of each measurement over its baseline counterpart. The target is <= 50 us per
   1 kHz control step including the QP (a plain numpy loop with qpsolvers takes ~170 us).

The compiled path (pbn_fast, issue 15) is measured by benchmarks/bench_fast.py: a minimal numba
loop of the same step (the floor) beside pbn.loop.run, pbn_fast.run and pbn_fast.run_batch, every
figure a ratio to the floor measured in the same run.

Run from the repository root:

    .venv/bin/python benchmarks/bench_core.py            # full, ~40 s
    .venv/bin/python benchmarks/bench_core.py --quick    # shorter runs, fewer repeats, ~7 s

Results are printed as a table and written as JSON to --out
(default benchmarks/results/bench_core.json, git-ignored).
"""

from __future__ import annotations

import argparse
import copy
import ctypes
import gc
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import daqp
import numpy as np
import qpsolvers
import yaml

from pbn import loop
from pbn.config import RunConfig, build_path, parse_config
from pbn_allocator import AllocationProblem, SegmentAllocator
from pbn_hlc import PathFollowingHLC, ReferencePath, TipPose
from pbn_interfaces_py.needle import B, project
from pbn_llc import AdaptiveLLC, LLCObservation
from pbn_interfaces_py.rotations import rotation
from pbn_sim import NeedlePlant

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = ROOT / "config" / "case1.yaml"
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "bench_core.json"
GOAL_US = 50.0          # target: us per 1 kHz control step, including the QP
ISSUE_BASELINE_US = 170.0  # what the issue quotes for a plain numpy loop with qpsolvers

# representative states (mm, s): offsets inside [0, 35] mm, t after every disturbance term started
S_PREV = (12.0, 7.5, 3.0, 5.5)
T_BENCH = 25.0


# ======================================================================= timing harness
def time_call(fn: Callable[[], Any], *, repeat: int, target_s: float, warmup: int = 200) -> dict:
    """us per call of fn(): warm-up, calibrate the calls per repeat to ~target_s, median of repeats."""
    for _ in range(warmup):
        fn()
    t0 = time.perf_counter()
    for _ in range(20):
        fn()
    per = max((time.perf_counter() - t0) / 20, 1e-8)
    number = max(20, int(target_s / per))
    was = gc.isenabled()
    gc.disable()
    try:
        us = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            us.append((time.perf_counter() - t0) / number * 1e6)
    finally:
        if was:
            gc.enable()
    return {"median_us": statistics.median(us), "min_us": min(us), "max_us": max(us),
            "calls_per_repeat": number, "repeats": repeat}


# ======================================================================= plain-numpy baseline
def rot_np(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi) as a 3x3 array."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    Rz = np.array([[cp, -sp, 0.0], [sp, cp, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cf, -sf], [0.0, sf, cf]])
    return Rz @ Ry @ Rx


class NpPlant:
    """Eq. (1) + EFM + disturbance with numpy arrays; RK4 like NeedlePlant.step."""

    _KINDS = {"sin": 0, "cos": 1, "const": 2, "ramp": 3}

    def __init__(self, cfg: RunConfig):
        nd, dist = cfg.needle, cfg.disturbance
        self.v1, self.kmin, self.kmax = nd.v1, nd.kmin, nd.kmax
        tm = dist.terms
        self.is_y = np.array([t.channel == "y" for t in tm], float)
        self.kind = np.array([self._KINDS[t.kind] for t in tm])
        self.amp = np.array([t.amp for t in tm], float) * dist.scale
        self.om = np.array([t.omega for t in tm], float)
        self.ph = np.array([t.phase for t in tm], float)
        self.t0 = np.array([t.t_start for t in tm], float)

    def disturbance(self, t: float) -> np.ndarray:
        arg = self.om * t + self.ph
        v = np.where(self.kind == 0, self.amp * np.sin(arg),
                     np.where(self.kind == 1, self.amp * np.cos(arg),
                              np.where(self.kind == 2, self.amp, self.amp * t)))
        v = np.where(t >= self.t0, v, 0.0)
        return np.array([v @ self.is_y, v @ (1.0 - self.is_y)])

    def gain(self, d: np.ndarray) -> float:
        r2 = d @ d
        if r2 <= 1e-300:
            return self.kmin
        s = 2.0 * d[0] * d[1] / r2
        return self.kmin + (self.kmax - self.kmin) * s * s

    def commands(self, t: float, d: np.ndarray) -> np.ndarray:
        return (self.gain(d) + self.disturbance(t)) * d * self.v1

    @staticmethod
    def kinematics(x: np.ndarray, v1: float, v: np.ndarray) -> np.ndarray:
        ph, th, ps = x[3], x[4], x[5]
        vy, vz = v[0], v[1]
        a = vz * np.sin(ph) + vy * np.cos(ph)
        return np.array([v1 * np.cos(th) * np.cos(ps), v1 * np.cos(th) * np.sin(ps), -v1 * np.sin(th),
                         a * np.tan(th), vz * np.cos(ph) - vy * np.sin(ph), a / np.cos(th)])

    def step(self, t: float, x: np.ndarray, d: np.ndarray, h: float) -> np.ndarray:
        K, v1 = self.gain(d), self.v1
        k1 = self.kinematics(x, v1, (K + self.disturbance(t)) * d * v1)
        vm = (K + self.disturbance(t + 0.5 * h)) * d * v1
        k2 = self.kinematics(x + 0.5 * h * k1, v1, vm)
        k3 = self.kinematics(x + 0.5 * h * k2, v1, vm)
        k4 = self.kinematics(x + h * k3, v1, (K + self.disturbance(t + h)) * d * v1)
        return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def step_ideal(self, x: np.ndarray, v: np.ndarray, h: float) -> np.ndarray:
        v1 = self.v1
        k1 = self.kinematics(x, v1, v)
        k2 = self.kinematics(x + 0.5 * h * k1, v1, v)
        k3 = self.kinematics(x + 0.5 * h * k2, v1, v)
        k4 = self.kinematics(x + h * k3, v1, v)
        return x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class NpEstimator:
    """Body rates from consecutive orientations, omega = vee(log(Ra^T Rb)) / dt."""

    def __init__(self) -> None:
        self.R = None
        self.t = None
        self.v = np.zeros(2)

    def update(self, t: float, R: np.ndarray) -> np.ndarray:
        if self.R is not None and t > self.t:
            M = self.R.T @ R
            w = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
            s = np.linalg.norm(w)
            angle = np.arctan2(s, 0.5 * (np.trace(M) - 1.0))
            w = w * (angle / s if s > 1e-12 else 1.0) / (t - self.t)
            self.v = np.array([w[2], w[1]])
        self.R, self.t = R, t
        return self.v


class NpHLC:
    """Eqs. (3)-(5) with numpy arrays; path lookup on the path's own tables."""

    def __init__(self, cfg: RunConfig, path: ReferencePath):
        self.c, self.v1, self.kmax = cfg.hlc, cfg.needle.v1, cfg.needle.kmax
        self.g = self.c.c2 / self.c.c1
        self.sy = 1.0 if self.c.printed_signs else -1.0
        self.P, self.R, self.K = path.p, path.R, np.stack([path.k1, path.k2], axis=1)
        self.s0, self.ds, self.n = float(path.s[0]), float(path.s[1] - path.s[0]), len(path.s)
        self.s_min, self.s_max, self.length = path.s_min, path.s_max, path.length
        self.s = 0.0

    def lookup(self, s: float):
        u = (s - self.s0) / self.ds
        if u <= 0.0:
            i, u = 0, 0.0
        elif u >= self.n - 1:
            i, u = self.n - 2, 1.0
        else:
            i = int(u)
            u -= i
        h = self.ds
        Ra, Rb = self.R[i], self.R[i + 1]
        u2, u3 = u * u, u ** 3
        p = ((2 * u3 - 3 * u2 + 1) * self.P[i] + (u3 - 2 * u2 + u) * h * Ra[:, 0]
             + (-2 * u3 + 3 * u2) * self.P[i + 1] + (u3 - u2) * h * Rb[:, 0])
        Rl = (1.0 - u) * Ra + u * Rb
        T = Rl[:, 0] / np.linalg.norm(Rl[:, 0])
        N1 = Rl[:, 1] - (Rl[:, 1] @ T) * T
        N1 = N1 / np.linalg.norm(N1)
        k = (1.0 - u) * self.K[i] + u * self.K[i + 1]
        return p, np.column_stack([T, N1, np.cross(T, N1)]), k[0], k[1]

    def step(self, p: np.ndarray, R: np.ndarray, dt: float) -> tuple[np.ndarray, bool]:
        c, v1 = self.c, self.v1
        p_p, R_p, k1, k2 = self.lookup(self.s)
        xe, ye, ze = R_p.T @ (p - p_p)
        Re = R_p.T @ R
        the = -np.arcsin(np.clip(Re[2, 0], -1.0, 1.0))
        phe, pse = np.arctan2(Re[2, 1], Re[2, 2]), np.arctan2(Re[1, 0], Re[0, 0])
        cth, sth = np.cos(the), np.sin(the)
        sdot = c.ka * xe + v1 * cth * np.cos(pse)
        gz, gy = ze / (abs(ze) + c.d1), ye / (abs(ye) + c.d2)
        rho_t, rho_p = np.arcsin(gz), self.sy * np.arcsin(gy)
        ze_dot = -sdot * k2 * xe - v1 * sth
        ye_dot = -sdot * k1 * xe + v1 * cth * np.sin(pse)
        rho_t_dot = c.d1 / ((abs(ze) + c.d1) ** 2 * np.sqrt(1.0 - gz * gz)) * ze_dot
        rho_p_dot = self.sy * c.d2 / ((abs(ye) + c.d2) ** 2 * np.sqrt(1.0 - gy * gy)) * ye_dot
        u_t = -c.kb * (the - rho_t) + self.g * ze * v1 * _sdr(the, rho_t) + rho_t_dot
        cross = cth if not c.printed_signs else 1.0
        u_p = -c.kc * (pse - rho_p) + self.sy * self.g * ye * v1 * cross * _sdr(pse, rho_p) + rho_p_dot
        w = np.array([[np.cos(phe), np.sin(phe)], [-np.sin(phe), np.cos(phe)]]) @ np.array([u_t, u_p * cth])
        om_p = sdot * (-k2 * R_p[:, 1] + k1 * R_p[:, 2])
        v = np.array([w[1] + R[:, 2] @ om_p, w[0] + R[:, 1] @ om_p])   # (vy, vz)
        sat = False
        if c.saturate:
            n, vmax = np.linalg.norm(v), self.kmax * v1
            if n > vmax:
                v, sat = v * (vmax / n), True
        self.s = min(max(self.s + sdot * dt, self.s_min), self.s_max)
        return v, sat


def _sdr(a: float, b: float) -> float:
    """(sin a - sin b) / (a - b), continuous at a = b."""
    h = 0.5 * (a - b)
    return np.cos(a) if abs(h) < 1e-8 else np.cos(0.5 * (a + b)) * np.sin(h) / h


class NpLLC:
    """PD + RBF LLC (eqs. 10-12) with the (2, m) weights and the RBF vector as numpy arrays."""

    def __init__(self, cfg: RunConfig):
        c = self.c = cfg.llc
        m = c.n_rbf
        self.mu = np.linspace(c.rbf_min, c.rbf_max, m) if m > 1 else np.array([0.5 * (c.rbf_min + c.rbf_max)])
        self.k = -0.5 / c.sigma ** 2
        self.a = np.zeros((2, m))
        self.adaptive = c.mode == "adaptive"
        self.scale_den = cfg.needle.efm.mean * cfg.needle.v1
        self.e_prev = None
        self.edot = np.zeros(2)

    def step(self, v_ref: np.ndarray, v: np.ndarray, d: np.ndarray, limited: bool, dt: float) -> np.ndarray:
        c = self.c
        e = v - v_ref
        if self.e_prev is not None and dt > 0:
            self.edot = self.edot + dt / (c.deriv_tau + dt) * ((e - self.e_prev) / dt - self.edot)
        self.e_prev = e
        s = self.edot + c.lam * e
        u = -c.kp * e - c.kd * self.edot
        if self.adaptive:
            G = np.exp(self.k * (v[:, None] - self.mu[None, :]) ** 2)
            u = u + np.sum(G * self.a, axis=1)
            if not (c.anti_windup and limited):
                self.a += (-dt / c.gamma * s)[:, None] * G
        return d + u * (dt / self.scale_den)


class NpAllocator:
    """Eq. (8) with qpsolvers.solve_qp (same fallback as SegmentAllocator._qp)."""

    def __init__(self, cfg: RunConfig):
        c = self.c = cfg.allocator
        self.Q = np.diag(c.weights)
        self.q = np.zeros(4)
        self.P_ls = B.T @ B + 1e-9 * self.Q

    def solve(self, d: np.ndarray, s_prev: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
        c = self.c
        r = c.rate_max * dt
        lo, hi = np.maximum(c.b_lower, s_prev - r), np.minimum(c.b_upper, s_prev + r)
        if np.any(lo > hi):
            bad = lo > hi
            back = np.where(s_prev > c.b_upper, s_prev - r, s_prev + r)
            lo, hi = np.where(bad, back, lo), np.where(bad, back, hi)
        x = qpsolvers.solve_qp(self.Q, self.q, A=B, b=d, lb=lo, ub=hi, solver=c.solver)
        feasible = x is not None
        if x is None:
            x = qpsolvers.solve_qp(self.P_ls, -B.T @ d, lb=lo, ub=hi, solver=c.solver)
        S = np.clip(x, lo, hi)
        da = B @ S
        return S, da, feasible and np.linalg.norm(da - d) <= 1e-9


def run_baseline(cfg: RunConfig, path: ReferencePath) -> dict:
    """The closed loop of pbn.loop.run with the numpy components above (tracker every step, no noise)."""
    sc, nd = cfg.sim, cfg.needle
    if sc.tracker_rate > 0 or sc.tracker_noise_mm > 0 or sc.tracker_noise_rad > 0:
        raise SystemExit("the numpy baseline models a noiseless tracker sampled every step (as in case1)")
    dt, n = sc.dt, int(round(sc.duration / sc.dt))
    plant, hlc, llc, alloc, est = NpPlant(cfg), NpHLC(cfg, path), NpLLC(cfg), NpAllocator(cfg), NpEstimator()
    ideal = cfg.llc.mode == "ideal"
    x = np.array(loop.initial_state(cfg, path))
    S = np.array(sc.initial_offsets, float)
    off_ref = nd.offset_ref
    d = B @ S / off_ref
    limited = False
    rows = []
    append = rows.append
    t0 = time.perf_counter()
    for k in range(n):
        t = k * dt
        R = rot_np(x[3], x[4], x[5])
        v = est.update(t, R)
        s_prev = hlc.s
        v_ref, sat = hlc.step(x[:3], R, dt)
        f = plant.disturbance(t)
        if ideal:
            append((t, *x, s_prev, *v_ref, *v_ref, *v, *f, *d, *S, sat, False))
            x = plant.step_ideal(x, v_ref, dt)
        else:
            cmd = llc.step(v_ref, v, d, limited, dt)
            S, da, feasible = alloc.solve(cmd * off_ref, S, dt)
            limited = not feasible
            d = da / off_ref
            vr = plant.commands(t, d)
            append((t, *x, s_prev, *v_ref, *vr, *v, *f, *d, *S, sat, limited))
            x = plant.step(t, x, d, dt)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "steps": n, "log": np.array(rows, dtype=float)}


# ======================================================================= configs and problems
def make_config(data: dict, *, duration: float, mode: str = "adaptive", backend: str = "qpsolvers",
                base_dir: str = ".", name: str = "case1", estimator: bool = False) -> RunConfig:
    """Case 1 with overrides, re-validated through pbn.config.parse_config (the tip-state estimator
    off unless asked: the numpy baseline has none)."""
    d = copy.deepcopy(data)
    d.setdefault("estimator", {})["enabled"] = estimator
    d.setdefault("sim", {})["duration"] = duration
    d["sim"]["tracker_rate"] = 0.0  # controllers at the plant rate: the 1 kHz control step of the goal
    d.setdefault("llc", {})["mode"] = mode
    d.setdefault("allocator", {})["backend"] = backend
    return parse_config(d, name=name, base_dir=base_dir)


def allocation_problems(cfg: RunConfig) -> dict[str, AllocationProblem]:
    """A rate-feasible and a rate-infeasible allocation from S_PREV with the config's dt."""
    dt = cfg.sim.dt
    r = cfg.allocator.rate_max * dt                      # 2 um per 1 ms step
    Sp = np.array(S_PREV)
    step = np.array([0.5, -0.75, 0.25, 0.6]) * r        # reachable within one step
    d_feas = B @ (Sp + step)
    d_infeas = B @ Sp + np.array([0.5, -0.3])            # 0.58 mm away: ~200x the one-step reach
    return {"feasible": AllocationProblem(tuple(d_feas.tolist()), S_PREV, dt),
            "rate-infeasible": AllocationProblem(tuple(d_infeas.tolist()), S_PREV, dt)}


def bare_daqp_solver(alloc: SegmentAllocator,
                     pb: AllocationProblem) -> tuple[Callable[[], Any], Callable[[], Any]]:
    """Two closures on pre-built arrays: daqp.solve of eq. (8) and, for infeasible problems, the
    same call followed by the least-squares fallback (what SegmentAllocator does)."""
    lo, hi = (np.array(v) for v in alloc.box(pb.s_prev, pb.dt))
    d = np.array(pb.d)
    H, f = alloc.Q, np.zeros(4)
    # simple bounds first (the first 4 entries of bupper/blower), then the rows of A; sense 5 = equality
    bu, bl = np.concatenate([hi, d]), np.concatenate([lo, d])
    sense = np.array([0, 0, 0, 0, 5, 5], dtype=ctypes.c_int)
    P, q = B.T @ B + 1e-9 * alloc.Q, -B.T @ d
    A0 = np.zeros((0, 4))
    s0 = np.zeros(4, dtype=ctypes.c_int)

    def eq_only():
        return daqp.solve(H, f, B, bu, bl, sense)

    def with_fallback():
        x, _, flag, _ = daqp.solve(H, f, B, bu, bl, sense)
        if flag <= 0:
            x, _, flag, _ = daqp.solve(P, q, A0, hi, lo, s0)
        return x, flag

    return eq_only, with_fallback


def bare_qpsolvers_solver(alloc: SegmentAllocator, pb: AllocationProblem) -> Callable[[], Any]:
    lo, hi = (np.array(v) for v in alloc.box(pb.s_prev, pb.dt))
    d = np.array(pb.d)
    H, f = alloc.Q, np.zeros(4)
    P, q = B.T @ B + 1e-9 * alloc.Q, -B.T @ d
    solver = alloc.config.solver

    def call():
        x = qpsolvers.solve_qp(H, f, A=B, b=d, lb=lo, ub=hi, solver=solver)
        if x is None:
            x = qpsolvers.solve_qp(P, q, lb=lo, ub=hi, solver=solver)
        return x

    return call


# ======================================================================= benchmark sections
def bench_components(data: dict, base_dir: str, path: ReferencePath, repeat: int,
                     target_s: float) -> tuple[list, dict]:
    cfg = make_config(data, duration=1.0, base_dir=base_dir)
    nd = cfg.needle
    dt = cfg.sim.dt
    off_ref = nd.offset_ref
    rows: list[dict] = []
    checks: dict = {}

    def add(group: str, name: str, fn, base_fn=None, base_name: str = "", note: str = ""):
        r = time_call(fn, repeat=repeat, target_s=target_s)
        row = {"group": group, "name": name, **r, "note": note}
        if base_fn is not None:
            b = time_call(base_fn, repeat=repeat, target_s=target_s)
            row.update(baseline_name=base_name, baseline_median_us=b["median_us"],
                       speedup=b["median_us"] / r["median_us"])
        rows.append(row)
        print(f"  {group:<12} {name:<44} {r['median_us']:9.2f} us", flush=True)

    add("harness", "empty call (closure overhead)", lambda: None)

    # realistic state: Case 1 initial error, offsets S_PREV, t = 25 s (every disturbance term on)
    x0 = loop.initial_state(cfg, path)
    dy, dz = project(S_PREV, off_ref)
    plant = NeedlePlant(nd, cfg.disturbance)
    npplant = NpPlant(cfg)
    xa, da = np.array(x0), np.array([dy, dz])
    xn = plant.step(T_BENCH, x0, dy, dz, dt)
    xn_np = npplant.step(T_BENCH, xa, da, dt)
    checks["plant_step_max_abs_diff_vs_numpy"] = float(np.max(np.abs(np.array(xn) - xn_np)))
    add("plant", "NeedlePlant.step (RK4, Case 1 disturbance)", lambda: plant.step(T_BENCH, x0, dy, dz, dt),
        lambda: npplant.step(T_BENCH, xa, da, dt), "numpy RK4")

    # HLC at the initial pose (s reset before each call so every call sees the same state)
    hlc = PathFollowingHLC(cfg.hlc, path, nd.v1, nd.kmax)
    nphlc = NpHLC(cfg, path)
    pose = TipPose((x0[0], x0[1], x0[2]), rotation(x0[3], x0[4], x0[5]))
    pa, Ra = np.array(pose.p), np.array(pose.R).reshape(3, 3)
    c1 = hlc.step(pose, dt)
    v_np, _ = nphlc.step(pa, Ra, dt)
    checks["hlc_step_max_abs_diff_vs_numpy"] = float(np.max(np.abs(np.array([c1.vy, c1.vz]) - v_np)))

    def hlc_call():
        hlc.s = 0.0
        return hlc.step(pose, dt)

    def nphlc_call():
        nphlc.s = 0.0
        return nphlc.step(pa, Ra, dt)

    add("hlc", "PathFollowingHLC.step", hlc_call, nphlc_call, "numpy HLC")

    # LLC: references/estimates of the order of Kmax v1 (rad/s), adapting (not limited)
    obs = LLCObservation(0.011, -0.006, 0.0095, -0.0052, dy, dz, False)
    vr, vv, dd = np.array([obs.vy_ref, obs.vz_ref]), np.array([obs.vy, obs.vz]), np.array([dy, dz])
    for mode in ("adaptive", "pd"):
        c = make_config(data, duration=1.0, mode=mode, base_dir=base_dir)
        llc = AdaptiveLLC(c.llc, nd.efm.mean, nd.v1)
        npllc = NpLLC(c)
        add("llc", f"AdaptiveLLC.step (mode {mode})", lambda llc=llc: llc.step(obs, dt),
            lambda npllc=npllc: npllc.step(vr, vv, dd, False, dt), f"numpy LLC ({mode})")

    # allocator
    a_qp = SegmentAllocator(cfg.allocator)
    a_cf = SegmentAllocator(make_config(data, duration=1.0, backend="closed_form", base_dir=base_dir).allocator)
    npalloc = NpAllocator(cfg)
    for label, pb in allocation_problems(cfg).items():
        sol_qp, sol_cf = a_qp.solve(pb), a_cf.solve(pb)
        eq_only, with_fb = bare_daqp_solver(a_qp, pb)
        x_bare, flag = with_fb()
        qps = bare_qpsolvers_solver(a_qp, pb)
        d_arr, sp_arr = np.array(pb.d), np.array(pb.s_prev)
        S_np, _, feas_np = npalloc.solve(d_arr, sp_arr, pb.dt)
        checks[f"alloc_{label}"] = {
            "feasible_qpsolvers": sol_qp.feasible, "feasible_closed_form": sol_cf.feasible,
            "feasible_numpy": bool(feas_np), "daqp_eq_exitflag": int(eq_only()[2]),
            "max_abs_dS_closed_form_vs_qpsolvers_mm": float(np.max(np.abs(np.subtract(sol_cf.S, sol_qp.S)))),
            "max_abs_dS_bare_daqp_vs_qpsolvers_mm": float(np.max(np.abs(np.clip(
                x_bare, *map(np.array, a_qp.box(pb.s_prev, pb.dt))) - np.array(sol_qp.S)))),
            "max_abs_dS_bare_qpsolvers_vs_allocator_mm": float(np.max(np.abs(qps() - np.array(sol_qp.S)))),
            "max_abs_dS_numpy_vs_allocator_mm": float(np.max(np.abs(S_np - np.array(sol_qp.S)))),
            "S_qpsolvers_mm": list(sol_qp.S), "d_requested_mm": list(pb.d),
            "d_achieved_mm": list(sol_qp.d_achieved)}
        g = "alloc/feas" if label == "feasible" else "alloc/infeas"
        add(g, "SegmentAllocator.solve (qpsolvers/daqp)", lambda pb=pb: a_qp.solve(pb),
            lambda d_arr=d_arr, sp_arr=sp_arr, dtt=pb.dt: npalloc.solve(d_arr, sp_arr, dtt), "numpy + solve_qp")
        add(g, "SegmentAllocator.solve (closed_form)", lambda pb=pb: a_cf.solve(pb),
            lambda d_arr=d_arr, sp_arr=sp_arr, dtt=pb.dt: npalloc.solve(d_arr, sp_arr, dtt), "numpy + solve_qp")
        if label == "feasible":
            add(g, "bare daqp.solve (eq. 8, prebuilt arrays)", eq_only)
        else:
            add(g, "bare daqp.solve (eq. 8: infeasible, flag<=0)", eq_only,
                note="detects infeasibility only")
            add(g, "bare daqp.solve x2 (eq. 8 + LS fallback)", with_fb)
        add(g, "bare qpsolvers.solve_qp" + (" x2 (+ LS fallback)" if label != "feasible" else ""), qps)
    add_estimator(add, cfg, x0, dy, dz)
    return rows, checks


def add_estimator(add, cfg: RunConfig, x0, dy: float, dz: float) -> None:
    """The tip-state estimator: a prediction over one 1 kHz step, an update with a 6-DOF pose, and
    both with the output record (what the chain calls once per tracker sample)."""
    from pbn_estimator import EstimatorConfig, TipStateEstimator

    est = TipStateEstimator(EstimatorConfig(enabled=True), cfg.needle)
    R0 = rotation(x0[3], x0[4], x0[5])
    est.reset(0.0, x0[:3], R0)
    clock = {"t": 0.0}

    def predict():
        clock["t"] += cfg.sim.dt
        est.predict(clock["t"], cfg.needle.v1, (dy, dz))

    def step():
        predict()
        est.update(clock["t"], x0[:3], R0)
        return est.state()

    add("estimator", "TipStateEstimator.predict (one step)", predict)
    add("estimator", "TipStateEstimator predict + update + state", step)


def bench_loop(data: dict, base_dir: str, path: ReferencePath, duration: float, repeat: int) -> tuple[list, dict]:
    """pbn.loop.run variants and the numpy baseline; repeats are interleaved round-robin so slow
    drifts of the machine (frequency, neighbours) spread evenly over all variants."""
    variants = [("pbn", "adaptive", "qpsolvers"), ("pbn", "adaptive", "closed_form"), ("pbn", "pd", "qpsolvers"),
                ("pbn", "pd", "closed_form"), ("pbn", "ideal", "-"), ("pbn+estimator", "adaptive", "qpsolvers"),
                ("numpy", "adaptive", "numpy+qpsolvers"), ("numpy", "pd", "numpy+qpsolvers"),
                ("numpy", "ideal", "-")]
    cfgs, walls, logs, steps = {}, {}, {}, {}
    for v in variants:
        kind, mode, backend = v
        cfg = make_config(data, duration=duration, mode=mode, estimator=kind == "pbn+estimator",
                          backend=backend if backend == "closed_form" else "qpsolvers", base_dir=base_dir)
        cfgs[v] = cfg
        walls[v] = []
        warm = replace(cfg, sim=replace(cfg.sim, duration=min(0.2, duration)))  # warm-up run
        loop.run(warm, path=path) if kind != "numpy" else run_baseline(warm, path)
    for rep in range(repeat):
        for v in variants:
            if v[0] != "numpy":
                res = loop.run(cfgs[v], path=path)
                walls[v].append(res.wall_time_s)
                logs[v], steps[v] = res.log, res.steps
            else:
                res = run_baseline(cfgs[v], path)
                walls[v].append(res["wall_s"])
                logs[v] = {c: res["log"][:, i] for i, c in enumerate(loop.COLUMNS[:res["log"].shape[1]])}
                steps[v] = res["steps"]
        print(f"  round {rep + 1}/{repeat} (us/step): " + ", ".join(
            f"{v[0]}/{v[1]}/{v[2]} {walls[v][-1] / steps[v] * 1e6:.0f}" for v in variants), flush=True)
    rows: list[dict] = []
    checks: dict = {}
    base = {v[1]: v for v in variants if v[0] == "numpy"}
    for v in variants:
        kind, mode, backend = v
        us = [w / steps[v] * 1e6 for w in walls[v]]
        med = statistics.median(us)
        b = base[mode]
        b_med = statistics.median(walls[b]) / steps[b] * 1e6
        name = (f"pbn.loop.run (llc {mode}, alloc {backend})" if kind == "pbn"
                else f"pbn.loop.run (llc {mode}, alloc {backend}, estimator)" if kind == "pbn+estimator"
                else f"numpy + qpsolvers loop (llc {mode})")
        rows.append({"group": "baseline" if kind == "numpy" else "pbn.loop", "name": name, "mode": mode,
                     "backend": backend, "median_us": med, "min_us": min(us), "max_us": max(us),
                     "steps": steps[v], "repeats": repeat, "rtf": duration / statistics.median(walls[v]),
                     "baseline_name": f"numpy + qpsolvers loop (llc {mode})", "baseline_median_us": b_med,
                     "speedup": b_med / med, "meets_goal": med <= GOAL_US,
                     "alloc_limited_fraction": float(np.mean(logs[v]["alloc_limited"]))})
        if kind == "pbn" and backend != "closed_form":
            lp, lb = logs[v], logs[b]
            def dmax(cols):
                return max(float(np.max(np.abs(lp[c] - lb[c]))) for c in cols)
            checks[f"loop_vs_numpy_baseline_{mode}"] = {
                "max_abs_dpos_mm": dmax(("x", "y", "z")), "max_abs_dangle_rad": dmax(("phi", "theta", "psi")),
                "max_abs_dS_mm": dmax(("S1", "S2", "S3", "S4")), "max_abs_dv_rad_s": dmax(("vy", "vz")),
                "same_limited_flags": bool(np.array_equal(lp["alloc_limited"], lb["alloc_limited"])),
                "tip_travel_mm": float(np.linalg.norm([lp[c][-1] - lp[c][0] for c in ("x", "y", "z")]))}
    return rows, checks


# ======================================================================= output
def fmt_table(headers: list[str], rows: list[list[str]], align: str) -> str:
    w = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)]
    def line(cells):
        return "  ".join(c.ljust(w[i]) if align[i] == "l" else c.rjust(w[i]) for i, c in enumerate(cells)).rstrip()
    sep = "  ".join("-" * x for x in w)
    return "\n".join([line(headers), sep, *(line(r) for r in rows)])


def report(comp: list, loops: list, checks: dict, meta: dict) -> str:
    out = []
    out.append(f"bench_core  |  python {meta['python']}  numpy {meta['numpy']}  qpsolvers {meta['qpsolvers']}  "
               f"daqp {meta['daqp']}  |  {meta['machine']}  |  {meta['cpu_count']} CPUs")
    out.append(f"config {meta['config']}, dt = {meta['dt_s'] * 1e3:g} ms, loop duration {meta['duration_s']:g} s "
               f"({meta['steps']} steps); {'quick' if meta['quick'] else 'full'} mode")
    out.append("")
    out.append(f"1. Components: us per call (median of {comp[0]['repeats']} repeats after warm-up; min..max; "
               "speed-up = numpy baseline / this)")
    hdr = ["group", "call", "median us", "min us", "max us", "calls/rep", "numpy baseline us", "speed-up"]
    rr = []
    for r in comp:
        rr.append([r["group"], r["name"], f"{r['median_us']:.2f}", f"{r['min_us']:.2f}", f"{r['max_us']:.2f}",
                   str(r["calls_per_repeat"]),
                   f"{r['baseline_median_us']:.2f}" if "baseline_median_us" in r else "",
                   f"{r['speedup']:.1f}x" if "speedup" in r else ""])
    out.append(fmt_table(hdr, rr, "llrrrrrr"))
    out.append("")
    out.append(f"2./3. Closed loop, Case 1, {meta['duration_s']:g} s at 1 kHz: us per control step (median of "
               f"{loops[0]['repeats']} runs; RTF = simulated s / wall s; "
               f"goal <= {GOAL_US:g} us/step incl. the QP)")
    hdr = ["run", "llc", "allocator", "median us/step", "min", "max", "RTF", "vs numpy baseline", "goal",
           "QP limited"]
    rr = []
    for r in loops:
        is_b = r["group"] == "baseline"
        run = "numpy baseline" if is_b else "pbn.loop.run" + (" +estimator" if "estimator" in r["name"] else "")
        rr.append([run, r["mode"], r["backend"],
                   f"{r['median_us']:.1f}", f"{r['min_us']:.1f}", f"{r['max_us']:.1f}", f"{r['rtf']:.1f}x",
                   "1.0x (ref)" if is_b else f"{r['speedup']:.2f}x",
                   "ok" if r["meets_goal"] else "miss",
                   f"{100 * r['alloc_limited_fraction']:.0f} %" if r["mode"] != "ideal" else "-"])
    out.append(fmt_table(hdr, rr, "lllrrrrrlr"))
    out.append(f"(QP limited = share of steps whose allocation was rate/range-limited: eq. 8 infeasible, "
               f"so the qpsolvers backend solves twice; issue: a plain numpy loop with qpsolvers takes "
               f"~{ISSUE_BASELINE_US:g} us/step, goal <= {GOAL_US:g} us/step)")
    out.append("")
    out.append("Checks (same computation):")
    for k, v in checks.items():
        if isinstance(v, dict):
            v = {kk: vv for kk, vv in v.items() if not isinstance(vv, list)}
            v = ", ".join(f"{kk}={_short(vv)}" for kk, vv in v.items())
        else:
            v = _short(v)
        out.append(f"  {k}: {v}")
    return "\n".join(out)


def _short(v) -> str:
    return f"{v:.2e}" if isinstance(v, float) else str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT,
                    help=f"JSON output (default {DEFAULT_OUT.relative_to(ROOT)})")
    ap.add_argument("--quick", action="store_true", help="2 s loop runs and fewer repeats (~7 s)")
    ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                    help="run configuration (default config/case1.yaml)")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds per closed-loop run (default 10, --quick 2)")
    args = ap.parse_args(argv)
    duration = args.duration if args.duration is not None else (2.0 if args.quick else 10.0)
    rep_comp, target_s, rep_loop = (3, 0.02, 2) if args.quick else (7, 0.05, 3)

    t_start = time.perf_counter()
    data = yaml.safe_load(args.config.read_text())
    base_dir = str(args.config.resolve().parent)
    cfg = make_config(data, duration=duration, base_dir=base_dir, name=args.config.stem)
    path = build_path(cfg)
    print("components ...", flush=True)
    comp, checks = bench_components(data, base_dir, path, rep_comp, target_s)
    print("closed loop ...", flush=True)
    loops, lchecks = bench_loop(data, base_dir, path, duration, rep_loop)
    checks.update(lchecks)
    meta = {"python": platform.python_version(), "numpy": np.__version__, "qpsolvers": qpsolvers.__version__,
            "daqp": _version("daqp"),
            "machine": f"{platform.system()} {platform.machine()} {platform.processor()}".strip(),
            "cpu_count": os.cpu_count(), "config": str(args.config), "dt_s": cfg.sim.dt, "duration_s": duration,
            "steps": int(round(duration / cfg.sim.dt)), "quick": args.quick, "goal_us_per_step": GOAL_US,
            "issue_baseline_us_per_step": ISSUE_BASELINE_US, "S_prev_mm": list(S_PREV), "t_bench_s": T_BENCH,
            "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "argv": sys.argv[1:]}
    text = report(comp, loops, checks, meta)
    meta["total_runtime_s"] = time.perf_counter() - t_start
    print()
    print(text)
    print(f"\ntotal runtime {meta['total_runtime_s']:.1f} s")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps({"meta": meta, "components": comp, "loop": loops, "checks": checks},
                                   indent=2, default=_json_default) + "\n")
    print(f"wrote {args.out}")
    return 0


def _version(dist: str) -> str:
    try:
        from importlib.metadata import version
        return version(dist)
    except Exception:  # pragma: no cover
        return "?"


def _json_default(o):
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


if __name__ == "__main__":
    raise SystemExit(main())
