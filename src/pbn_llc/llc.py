"""Adaptive low-level controller, eqs. (10)-(12).

What u drives (the paper leaves it open; see docs/derivation.md, "LLC"): the LLC's output is
the *rate* of the projected-offset command. Per channel i in (y, z),

    e = v - v_ref,  s = e' + Lambda e,  u = -kp e - kd e' + g(v)^T a_i           (rad/s^2)
    delta_cmd = delta_realised + u / (K v1) dt                                     (eq. 7 inverted)
    a_i' = -Gamma^-1 g(v) s_i                                                      (eq. 12)

K is the nominal gradient (the EFM mean, eq. 10) and delta_realised the projected offset the
segments actually reached (from /joint_states), so the command integrator never winds up
beyond what the rate-limited actuators did. Seen from u the command channel is
v' = (1 + f/K) u + f' delta v1 - ...: an integrator with an unknown gain and an additive
disturbance, which the RBF term learns as a function of v.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import LLCConfig
from .rbf import GaussianRBF


@dataclass(frozen=True)
class LLCObservation:
    """Inputs of one LLC step: references and estimates (rad/s), realised offsets (-)."""

    vy_ref: float
    vz_ref: float
    vy: float
    vz: float
    dy: float
    dz: float
    limited: bool = False  # the allocator could not realise the previous command


@dataclass(frozen=True)
class LLCCommand:
    """Projected-offset command (dimensionless, eq. 7) for the allocator."""

    dy: float
    dz: float


class AdaptiveLLC:
    """PD + RBF adaptive LLC as a plain object: reset(), step(obs, dt), log()."""

    def __init__(self, config: LLCConfig, k_nominal: float, v1: float):
        self.config = config
        self.k_nominal, self.v1 = float(k_nominal), float(v1)
        self.rbf = GaussianRBF(config.n_rbf, config.rbf_min, config.rbf_max, config.sigma)
        m = len(self.rbf)
        h = (config.rbf_max - config.rbf_min) / (m - 1) if m > 1 else 0.0
        self._mu0, self._h = float(self.rbf.centres[0]), h
        self._k = -0.5 / (config.sigma ** 2)
        self._q = math.exp(2.0 * self._k * h * h)
        self.adaptive = config.mode == "adaptive"
        self.reset()

    def reset(self) -> None:
        m = len(self.rbf)
        self._a = [[0.0] * m, [0.0] * m]
        self._e_prev: list[float] | None = None
        self._edot = [0.0, 0.0]
        self._log: dict = {}

    @property
    def weights(self) -> np.ndarray:
        """a_hat as a (2, m) array (row 0: y channel, row 1: z channel)."""
        return np.array(self._a)

    def _g(self, v: float) -> list[float]:
        """RBF vector g(v), eq. (11), by the recurrence g_{j+1} = g_j r_j, r_{j+1} = r_j q (2 exp)."""
        k, h = self._k, self._h
        d = v - self._mu0
        e0, er = k * d * d, k * (h * h - 2.0 * d * h)
        if e0 < -300.0 or er > 300.0:  # far outside the centres: the recurrence would under/overflow
            return [math.exp(k * (v - mu) * (v - mu)) for mu in self.rbf._mu]
        g = math.exp(e0)
        r = math.exp(er)
        out = [g]
        q = self._q
        for _ in range(len(self._a[0]) - 1):
            g *= r
            r *= q
            out.append(g)
        return out

    def step(self, obs: LLCObservation, dt: float) -> LLCCommand:
        """One control period of dt seconds."""
        c = self.config
        e = [obs.vy - obs.vy_ref, obs.vz - obs.vz_ref]
        if self._e_prev is not None and dt > 0:
            alpha = dt / (c.deriv_tau + dt)
            for i in range(2):
                self._edot[i] += alpha * ((e[i] - self._e_prev[i]) / dt - self._edot[i])
        self._e_prev = e
        v = (obs.vy, obs.vz)
        u = [0.0, 0.0]
        s = [0.0, 0.0]
        adapt = self.adaptive and not (c.anti_windup and obs.limited)
        for i in range(2):
            s[i] = self._edot[i] + c.lam * e[i]
            u[i] = -c.kp * e[i] - c.kd * self._edot[i]
            if self.adaptive:
                g = self._g(v[i])
                a = self._a[i]
                u[i] += sum(gj * aj for gj, aj in zip(g, a))
                if adapt:
                    step = -dt / c.gamma * s[i]
                    for j, gj in enumerate(g):
                        a[j] += step * gj
        scale = dt / (self.k_nominal * self.v1)
        cmd = LLCCommand(obs.dy + u[0] * scale, obs.dz + u[1] * scale)
        self._log = {"e_y": e[0], "e_z": e[1], "edot_y": self._edot[0], "edot_z": self._edot[1],
                     "s_y": s[0], "s_z": s[1], "u_y": u[0], "u_z": u[1], "adapting": adapt}
        return cmd

    def log(self) -> dict:
        return dict(self._log)
