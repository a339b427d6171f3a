"""Shared by the estimator's trajectory tests: the true needle (pbn_sim's plant, eqs. 1, 10, 16),
a noisy tracker, and one filter run over them, with the errors against the truth."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from pbn_estimator import EstimatorConfig, TipState, TipStateEstimator, so3
from pbn_interfaces_py.needle import NeedleParams
from pbn_interfaces_py.rotations import rotation
from pbn_sim.disturbance import Disturbance, DisturbanceTerm
from pbn_sim.plant import NeedlePlant

DT = 0.005        # s, plant and filter step (200 Hz)
EVERY = 5         # steps between tracker samples (40 Hz)
NEEDLE = NeedleParams()
AURORA = (0.05, 0.002)  # mm, rad (1-sigma)
SETTLE = 400      # steps (2 s) before the steady-state figures
# f_y slowly varying, f_z constant (1/mm), the kind of low-frequency tissue disturbance of Case 1
TERMS = (DisturbanceTerm("y", "const", 0.003), DisturbanceTerm("y", "sin", 0.001, 0.05),
         DisturbanceTerm("z", "const", -0.004))


@dataclass(frozen=True)
class Truth:
    t: np.ndarray   # (n,) s
    p: np.ndarray   # (n, 3) mm
    R: np.ndarray   # (n, 3, 3)
    v: np.ndarray   # (n, 2) realised (v_y, v_z), rad/s
    f: np.ndarray   # (n, 2) 1/mm
    delta: np.ndarray  # (n, 2) projected offsets held over the step that ends at each sample


@functools.lru_cache(maxsize=4)
def truth(duration: float = 30.0, delta: tuple[float, float] = (0.5, 0.4), spin: float = 0.0,
          x0: tuple[float, ...] = (0.0, 0.0, 0.0, 0.02, 0.01, -0.03)) -> Truth:
    """The plant integrated at DT, the offsets held over each step: delta, its direction turning
    at `spin` rad/s."""
    dist = Disturbance(TERMS)
    plant = NeedlePlant(NEEDLE, dist)
    n = int(round(duration / DT)) + 1
    t = np.arange(n) * DT
    c, s = np.cos(spin * t), np.sin(spin * t)
    held = np.column_stack((c * delta[0] - s * delta[1], s * delta[0] + c * delta[1]))
    xs, x = [], x0
    for k in range(n):
        xs.append(x)
        x = plant.step(t[k], x, *held[k], DT)
    xs = np.array(xs)
    R = np.array([np.reshape(rotation(*e), (3, 3)) for e in xs[:, 3:]])
    held = np.vstack((held[:1], held[:-1]))  # row k: the offsets of the step (t[k-1], t[k]]
    return Truth(t, xs[:, :3], R, np.array([plant.commands(tk, *d) for tk, d in zip(t, held)]),
                 np.array([dist(tk) for tk in t]), held)


def samples(tr: Truth, sigma_p: float, sigma_theta: float, seed: int, every: int = EVERY) -> list:
    """(step index, p_m, R_m) every `every` steps: isotropic noise, R_m = R Exp(n)."""
    rng = np.random.default_rng(seed)
    return [(k, tr.p[k] + rng.normal(0.0, sigma_p, 3), tr.R[k] @ so3.exp(rng.normal(0.0, sigma_theta, 3)))
            for k in range(0, len(tr.t), every)]


def rms(x) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))


@dataclass
class Run:
    states: list[TipState]  # one per step from step 1
    err_p: np.ndarray       # (n-1, 3) true - estimate, mm (world)
    err_theta: np.ndarray   # (n-1, 3) Log(R_hat^T R_true), rad (tip frame)
    sd: np.ndarray          # (n-1, 6) the filter's own 1-sigma of (p, theta)
    estimator: TipStateEstimator

    def within(self, n_sigma: float = 3.0, start: int = 0) -> float:
        """Fraction of steps on which every pose error component is inside n_sigma of the filter's sigma."""
        err = np.abs(np.hstack((self.err_p, self.err_theta)))[start:]
        return float(np.mean(np.all(err <= n_sigma * self.sd[start:], axis=1)))

    def v_error(self, tr: Truth) -> np.ndarray:
        return np.array([s.v for s in self.states]) - tr.v[1:]


def run(cfg: EstimatorConfig, tr: Truth, meas: list, delay: int = 0) -> Run:
    """The filter over the truth: reset from the first sample, predict every step, each sample
    delivered `delay` steps after it was taken (stamped with its sample time)."""
    est = TipStateEstimator(cfg, NEEDLE)
    k0, p0, R0 = meas[0]
    est.reset(tr.t[k0], p0, R0.ravel())
    due = {k + delay: (k, p, R) for k, p, R in meas[1:]}
    states, ep, et, sd = [], [], [], []
    for k in range(1, len(tr.t)):
        est.predict(tr.t[k], NEEDLE.v1, tr.delta[k])
        if k in due:
            ks, p, R = due[k]
            est.update(tr.t[ks] + cfg.latency * (delay > 0), p, R.ravel())
        s = est.state()
        Rh = np.reshape(s.R, (3, 3))
        states.append(s)
        ep.append(tr.p[k] - s.p)
        et.append(so3.log(Rh.T @ tr.R[k]))
        sd.append(np.sqrt(np.diag(np.reshape(s.cov, (8, 8)))[:6]))
    return Run(states, np.array(ep), np.array(et), np.array(sd), est)
